"""The technical condition of a prepared loop (``moldosc condition``) and at
the filter frequencies a diagnosis recommends (``moldosc diagnose --preset``):
preparation first, then :func:`moldosc.analysis.condition.check_condition`."""

from __future__ import annotations

from moldosc.analysis.condition import PROBE_AMPLITUDE, ConditionCheck, check_condition
from moldosc.analysis.diagnosis import Diagnosis
from moldosc.config import PlantConfig
from moldosc.prepare import match_resonance, prepare

__all__ = ["diagnosis_conditions", "loop_condition"]


def loop_condition(plant: PlantConfig, frequency_hz: float, loop: str = "p", *, simulate: bool = True,
                   probe_amplitude: float = PROBE_AMPLITUDE) -> tuple[PlantConfig, ConditionCheck]:
    """``T(jω)`` at ``frequency_hz`` of the loop ``plant`` runs under the
    controller kind ``loop`` (``p``, or ``imc`` with its filters designed),
    mold mass matched; returns the prepared plant and the check."""
    prepared = prepare(plant, controller=loop, batch=False)
    check = check_condition(prepared.plant, frequency_hz, simulate=simulate, probe_amplitude=probe_amplitude)
    return prepared.plant, check


def diagnosis_conditions(diagnosis: Diagnosis, plant: PlantConfig) -> list[ConditionCheck]:
    """The condition at each recommended frequency, for the model ``plant``
    run under P control at the recording's frequency and piston amplitude."""
    matched, _ = match_resonance(plant)
    at = matched.with_section("operation", controller="p", reference_frequency=diagnosis.fundamental_hz,
                              reference_amplitude=diagnosis.piston.amplitude(1), frequency_schedule=None)
    return [check_condition(at, f) for f in diagnosis.recommended_hz]
