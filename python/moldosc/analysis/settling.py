"""How long a run must last: the beam's settling time plus the windows the
summary compares (the default duration of ``simulate``, probes and cases)."""

from __future__ import annotations

import math

from moldosc.analysis.modes import lowest_modes
from moldosc.beam import FdBeam
from moldosc.config import TRACKING_CONTROLLER, PlantConfig
from moldosc.errors import ConfigError

__all__ = ["MAX_ORDER", "SETTLING_TIME_CONSTANTS", "SUMMARY_PERIODS", "default_duration"]

#: Whole reference periods of each window the summary compares.
SUMMARY_PERIODS = 10

#: Settling allowance of the default duration, in time constants of the slowest relevant mode.
SETTLING_TIME_CONSTANTS = 6.0

#: Highest harmonic order analysed (and the band whose modes set the duration).
MAX_ORDER = 6


def default_duration(plant: PlantConfig, law_decay: float | None = None) -> float:
    """Long enough for the beam to settle, then two summary windows.

    The settling part is :data:`SETTLING_TIME_CONSTANTS` time constants
    ``1/σ`` of the slowest-decaying beam mode below the
    :data:`MAX_ORDER`-th harmonic of the reference (or the first mode, if
    higher): the modes the reference and its harmonics excite. Then
    ``2 × SUMMARY_PERIODS`` periods follow, and the total is rounded up to
    whole periods. The fast-decaying upper modes are not waited for. With
    ``law_decay`` [1/s] (the control law's slowest pole, from its design) as
    many of its time constants are added.
    """
    d = plant.discretization
    beam = FdBeam(plant.beam, min(d.n, 50), d.model)
    f_ref = plant.operation.reference_frequency
    first = lowest_modes(beam, 0.0, at_least=1)
    if not first:
        raise ConfigError("duration: the beam model has no oscillatory mode to derive a duration from; give one",
                          key="duration")
    # Up to twice the band in natural frequency: a mode left out has ζ > 0.87 (damped ≤ band < natural/2)
    # and decays at ζω_n > 2π·1.7·band, far faster than the first mode.
    found = lowest_modes(beam, 2 * max(MAX_ORDER * f_ref, first[0].damped_frequency_hz))
    # The band from the same eigenvalues it is compared with (another search differs in the last digits).
    band = max(MAX_ORDER * f_ref, found[0].damped_frequency_hz)
    decay = min(-m.eigenvalue.real for m in found if m.damped_frequency_hz <= band)
    if decay <= 0:
        raise ConfigError("duration: the beam model has an undamped or unstable mode; give one", key="duration")
    seconds = SETTLING_TIME_CONSTANTS / decay + 2 * SUMMARY_PERIODS / f_ref
    op = plant.operation
    if law_decay is not None:
        # The control law's own slowest pole (the design's): as many of its time constants.
        seconds += SETTLING_TIME_CONSTANTS / law_decay
    elif op.controller == TRACKING_CONTROLLER and op.tracking_adaptation_rate is not None:
        # Before the design: the learning's slowest pole is about μ/2 on the shipped plants at μ = 0.3 1/s
        # (testbed −0.146, caster −0.300 1/s); prepare() sizes the run from the design's own pole.
        seconds += SETTLING_TIME_CONSTANTS * 2 / op.tracking_adaptation_rate
    duration = math.ceil(seconds * f_ref - 1e-9) / f_ref
    schedule = plant.operation.frequency_schedule
    if schedule is not None:
        # The schedule's last change, then the summary windows at its final frequency.
        f_end = schedule[-1][1]
        duration = max(duration, schedule[-1][0] + 2 * SUMMARY_PERIODS / f_end)
    return duration
