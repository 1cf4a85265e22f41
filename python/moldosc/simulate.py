"""Closed-loop simulation of a configured plant.

:func:`simulate` prepares ``plant`` (:func:`moldosc.prepare.prepare`:
resonance matched, filters designed) and runs its spec on the engine;
:func:`simulate_spec` re-runs a spec as it is (``moldosc simulate --spec``).
Both return a :class:`SimulationResult`: every recorded signal, the spec and
the configuration simulated, and how it was prepared. Analyses
(:mod:`moldosc.analysis.harmonics`, :mod:`moldosc.analysis.casting`) and
plots consume that object; nothing here prints or plots.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from moldosc.analysis.settling import default_duration
from moldosc.analysis.tuning import TuningResult
from moldosc.config import PlantConfig
from moldosc.design import FilterDesign
from moldosc.engine import SIGNAL_UNITS, RunResult, RunSpec, run
from moldosc.prepare import Prepared, match_resonance, prepare

__all__ = ["SIGNAL_UNITS", "SimulationResult", "default_duration", "match_resonance", "simulate", "simulate_prepared",
           "simulate_spec"]


@dataclasses.dataclass(frozen=True)
class SimulationResult(RunResult):
    """A :class:`~moldosc.engine.RunResult` with how its plant was prepared.

    Attributes
    ----------
    matching : TuningResult or None
        The resonance matching applied before the run.
    design : FilterDesign or None
        The filter design the run used (None under P control).
    """

    matching: TuningResult | None = None
    design: FilterDesign | None = None

    def metadata(self) -> dict[str, Any]:
        return super().metadata() | {
            "matching": self.matching.to_dict() if self.matching else None,
            "filter_design": self.design.to_dict() if self.design is not None else None,
        }


def simulate(plant: PlantConfig, duration: float | None = None, *, matched: bool = False,
             design: FilterDesign | None = None) -> SimulationResult:
    """Run ``plant`` as its ``[operation]`` section says.

    Parameters
    ----------
    plant
        The configuration; ``operation.match_resonance`` is applied first
        unless ``matched`` says it already was.
    duration
        Simulated seconds; default :func:`default_duration`.
    design
        The filters' design already made for ``plant`` (which is then
        ``design.plant``); without it an ``imc`` plant is designed here.

    Raises
    ------
    moldosc.errors.SimulationDiverged
        If the run leaves the model's domain; the message names the time.
    moldosc.design.ConditionViolated
        If a filter fails the technical condition (plain topology).
    """
    return simulate_prepared(prepare(plant, matched=matched, design=design, duration=duration))


def simulate_prepared(prepared: Prepared) -> SimulationResult:
    """Run a prepared plant."""
    result = run(prepared.spec, prepared.plant)
    return SimulationResult(**_fields(result), matching=prepared.matching, design=prepared.design)


def simulate_spec(spec: RunSpec) -> SimulationResult:
    """Run ``spec`` exactly as written (the same spec gives the same signals, bit for bit)."""
    return SimulationResult(**_fields(run(spec)))


def _fields(result: RunResult) -> dict[str, Any]:
    return {f.name: getattr(result, f.name) for f in dataclasses.fields(RunResult)}
