"""A filter case: the same plant run under P control and under P + its
internal-model filters, summarised side by side (what `reproduce` reports)."""

from __future__ import annotations

import dataclasses

from moldosc.analysis.summary import OscillationSummary, summarize
from moldosc.analysis.tracking import FundamentalTracking, fundamental_tracking
from moldosc.analysis.tuning import TuningResult
from moldosc.config import PlantConfig
from moldosc.simulate import SimulationResult, match_resonance, simulate

__all__ = ["FilterCase", "run_filter_case"]


@dataclasses.dataclass(frozen=True)
class FilterCase:
    """Both runs of a case and their summaries.

    Attributes
    ----------
    plant : PlantConfig
        As given (the report's beam sections analyse it).
    matched : PlantConfig
        As simulated, after ``operation.match_resonance``.
    plain, filtered : SimulationResult
        Under P control and under P + the filters of ``operation``.
    plain_summary, filtered_summary : OscillationSummary
        Over the last 10 whole periods of each run.
    tracking : FundamentalTracking
        The filter's effect on ``x_p/r`` at the fundamental, measured and predicted.
    """

    plant: PlantConfig
    matched: PlantConfig
    matching: TuningResult | None
    plain: SimulationResult
    filtered: SimulationResult
    plain_summary: OscillationSummary
    filtered_summary: OscillationSummary
    tracking: FundamentalTracking

    @property
    def runs(self) -> list[tuple[str, SimulationResult, OscillationSummary]]:
        return [("P control", self.plain, self.plain_summary),
                ("P + internal-model filter", self.filtered, self.filtered_summary)]


def run_filter_case(plant: PlantConfig, duration: float | None = None) -> FilterCase:
    """Match the resonance (if asked), then simulate with and without the filters."""
    op = plant.operation
    matched, matching = match_resonance(plant)
    plain = simulate(matched.with_section("operation", controller="p"), duration, matched=True)
    filtered = simulate(matched.with_section("operation", controller="imc"), duration, matched=True)
    s_p, s_f = (summarize(r.signals, op.reference_frequency, op.casting_speed) for r in (plain, filtered))
    tracking = fundamental_tracking(s_p.piston.position, s_f.piston.position, op.reference_amplitude,
                                    list(op.imc_frequencies), op.imc_zeta, op.control_rate)
    return FilterCase(plant, matched, matching, plain, filtered, s_p, s_f, tracking)
