"""A filter case: the same plant run under P control, under P + its
internal-model filters and, optionally, with an internal model at the
fundamental as well, summarised side by side (what `reproduce` reports)."""

from __future__ import annotations

import dataclasses

from moldosc.analysis.summary import OscillationSummary, summarize_run
from moldosc.analysis.tracking import FundamentalTracking, fundamental_tracking
from moldosc.analysis.tuning import TuningResult
from moldosc.config import PlantConfig
from moldosc.design import FilterDesign
from moldosc.prepare import Prepared, match_resonance, prepare
from moldosc.scheduling import ScheduleStudy, scheduling_studies
from moldosc.simulate import SimulationResult, simulate_prepared

__all__ = ["CaseRun", "FilterCase", "run_filter_case"]


@dataclasses.dataclass(frozen=True)
class CaseRun:
    """One run of a case and its summary over the last 10 whole periods."""

    label: str
    result: SimulationResult
    summary: OscillationSummary


@dataclasses.dataclass(frozen=True)
class FilterCase:
    """The runs of a case.

    Attributes
    ----------
    plant : PlantConfig
        As given (the report's beam sections analyse it).
    matched : PlantConfig
        As simulated, after ``operation.match_resonance``.
    plain, filtered : CaseRun
        Under P control and under P + the filters of ``operation``.
    fundamental : CaseRun or None
        As ``filtered`` with an internal model at the reference frequency added.
    design : FilterDesign
        The filters' design and condition checks (T measured by probing too).
    tracking : FundamentalTracking
        The filters' effect on ``x_p/r`` at the fundamental, measured and predicted.
    scheduling : list of ScheduleStudy
        P and the filters through reference-frequency changes (empty if not asked).
    """

    plant: PlantConfig
    matched: PlantConfig
    matching: TuningResult | None
    plain: CaseRun
    filtered: CaseRun
    fundamental: CaseRun | None
    design: FilterDesign
    tracking: FundamentalTracking
    scheduling: list[ScheduleStudy] = dataclasses.field(default_factory=list)

    @property
    def runs(self) -> list[CaseRun]:
        return [r for r in (self.plain, self.filtered, self.fundamental) if r is not None]


def run_filter_case(plant: PlantConfig, duration: float | None = None, with_fundamental: bool = True,
                    with_scheduling: bool = False) -> FilterCase:
    """Match the resonance (if asked), design the filters, then simulate
    with and without them (and with the fundamental's internal model, and
    through the standard frequency schedules)."""
    op = plant.operation
    matched, matching = match_resonance(plant)
    harmonics = matched.with_section("operation", controller="imc", imc_fundamental=False, imc_phases=None)
    filters = prepare(harmonics, matched=True, measure=True, duration=duration)
    design = filters.design
    assert design is not None, "an imc plant is always designed"
    kind = "modified-topology filters" if op.imc_topology == "modified" else "internal-model filter"

    def run(label: str, prepared: Prepared) -> CaseRun:
        result = simulate_prepared(prepared)
        return CaseRun(label, result, summarize_run(result))

    plain = run("P control", prepare(matched, controller="p", matched=True, duration=duration))
    filtered = run(f"P + {kind}", filters)
    fundamental = None
    if with_fundamental:
        with_model = harmonics.with_section("operation", imc_fundamental=True)
        fundamental = run(f"P + {kind} + fundamental", prepare(with_model, matched=True, duration=duration))
    d_op = design.plant.operation
    tracking = fundamental_tracking(plain.summary.piston.position, filtered.summary.piston.position,
                                    op.reference_amplitude, d_op.filter_frequencies, d_op.imc_zeta,
                                    d_op.control_rate, d_op.imc_phases)
    studies = []
    if with_scheduling:
        studies = scheduling_studies(plain.result.config, design.plant, (plain.label, filtered.label))
    return FilterCase(plant, matched, matching, plain, filtered, fundamental, design, tracking, studies)
