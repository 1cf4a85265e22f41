"""Parameter matching (SPEC §6.4): the one parameter that puts a model's
resonance at a target frequency, or its peak gain at a target value."""

from __future__ import annotations

import dataclasses
import math

from moldosc.analysis.freqresp import resonance
from moldosc.beam import beam_model, shear_cutoff_hz
from moldosc.config import BeamConfig, PlantConfig
from moldosc.errors import ConfigError, TuningError
from moldosc.limits import announce_long_work

__all__ = ["TUNABLE", "TuningResult", "tune"]

#: Parameters the matching can move, with the unit of their value.
TUNABLE = {"mold_mass": "kg", "inertia_factor": "-", "mold_damping": "N·s/m"}

#: The search never leaves this factor range around the starting value.
_SPAN = 1e3


@dataclasses.dataclass(frozen=True)
class TuningResult:
    """Outcome of a parameter matching.

    Attributes
    ----------
    param : str
        The beam parameter that was moved.
    value : float
        Its matched value (unit in :data:`TUNABLE`).
    achieved : float
        The resonance [Hz] or peak gain [-] the matched model has.
    target : float
        What was asked for.
    quantity : str
        ``"resonance_hz"`` or ``"peak_gain"``.
    model : str
        Label of the model that was matched.
    """

    param: str
    value: float
    achieved: float
    target: float
    quantity: str
    model: str

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


#: Frequency-response points a tuning evaluates (measured: a mold-mass matching of the testbed on spectral
#: n = 40 evaluated 7905 in 118 calls), for the announcement of a long one.
TUNE_POINTS = 8000


def tune(
    plant: PlantConfig,
    param: str,
    *,
    target_resonance_hz: float | None = None,
    target_peak_gain: float | None = None,
    model: str = "analytic",
    n: int | None = None,
    rtol: float = 1e-10,
) -> TuningResult:
    """Find the value of ``param`` that meets one target.

    The target quantity (dominant resonance or its peak gain) is monotonic in
    each tunable parameter; the search brackets a sign change on a log scale
    within a factor 1000 of the plant's value, then refines with Brent's
    method. A target that no value in that range reaches raises
    :class:`~moldosc.errors.TuningError` with the range that was reachable.
    """
    if param not in TUNABLE:
        raise ConfigError(f"param = {param!r}: must be one of {', '.join(TUNABLE)}", key="param")
    if target_resonance_hz is not None and target_peak_gain is None:
        target, quantity = target_resonance_hz, "resonance_hz"
    elif target_peak_gain is not None and target_resonance_hz is None:
        target, quantity = target_peak_gain, "peak_gain"
    else:
        raise ConfigError("give exactly one of target_resonance_hz or target_peak_gain", key="target")
    if not (math.isfinite(target) and target > 0):
        raise ConfigError(f"target {quantity} = {target}: must be > 0", key="target")
    cutoff = shear_cutoff_hz(plant.beam)
    if quantity == "resonance_hz" and target >= cutoff:
        raise ConfigError(f"target resonance = {target:g} Hz: must be below {cutoff:.5g} Hz, the cut-off of this "
                          "beam's shear spectrum (above it the Timoshenko model no longer describes the structure)",
                          key="target")
    start = getattr(plant.beam, param)
    if start <= 0:
        # A zero damping cannot be scaled: start the log search from a light one.
        start = 1.0
    fmax = min(max(60.0, 4.0 * target), cutoff) if quantity == "resonance_hz" else 60.0

    beam_values = plant.beam.model_dump()
    first = beam_model(plant, model, n)
    announce_long_work(TUNE_POINTS * first.seconds_per_point, f"tuning {param} on {first.label}",
                       "fewer cells (--n), an fd model, or no matching (--no-match-resonance) take less")

    def measure(log_value: float) -> float:
        # A trial value is a beam to measure, validated as a beam; the plant's own checks (the servo holding
        # the weight) are for the answer, which is validated as a plant below.
        trial = BeamConfig.model_validate(beam_values | {param: math.exp(log_value)})
        beam = beam_model(plant.model_copy(update={"beam": trial}), model, n)
        peak = resonance(beam, fmax=fmax)
        return peak.frequency_hz if quantity == "resonance_hz" else peak.gain

    def residual(log_value: float) -> float:
        return math.log(measure(log_value) / target)

    x0 = math.log(start)
    ends = {+1: (x0, residual(x0)), -1: (x0, residual(x0))}
    reached = [math.exp(ends[1][1]) * target]
    bracket = None
    step = math.log(2.0)
    while bracket is None and ends:
        for direction in list(ends):
            x_prev, r_prev = ends[direction]
            x = x_prev + direction * step
            if abs(x - x0) > math.log(_SPAN):
                del ends[direction]
                continue
            try:
                r = residual(x)
            except ConfigError:  # no resonance left in the search window
                del ends[direction]
                continue
            reached.append(math.exp(r) * target)
            if r * r_prev <= 0:
                bracket = (min(x, x_prev), max(x, x_prev))
                break
            ends[direction] = (x, r)
    if bracket is None:
        raise TuningError(
            f"target {quantity} = {target:g} cannot be reached by {param} in "
            f"{start / _SPAN:g}…{start * _SPAN:g} {TUNABLE[param]}: the model gives "
            f"{min(reached):.6g}…{max(reached):.6g}"
        )
    from scipy.optimize import brentq  # 0.4 s to import: only where it is used

    log_value = brentq(residual, *bracket, xtol=1e-14, rtol=rtol)
    value = math.exp(log_value)
    # The dominant resonance can jump from one mode to another between two values (a light mold lets a
    # higher beam mode dominate): brentq then "converges" on the jump. Only a value that meets the target is
    # an answer.
    reached_there = measure(log_value)
    if not abs(reached_there / target - 1.0) <= 1e-6:
        lo, hi = (math.exp(x) for x in bracket)
        raise TuningError(
            f"target {quantity} = {target:g} cannot be reached by {param}: the model's dominant resonance jumps "
            f"past it between {lo:.6g} and {hi:.6g} {TUNABLE[param]} (from {measure(bracket[0]):.6g} to "
            f"{measure(bracket[1]):.6g}: another mode takes over)")
    try:
        tuned = plant.with_beam(**{param: value})
    except ConfigError as exc:
        raise TuningError(f"{param} = {value:.6g} {TUNABLE[param]} meets the target {quantity} = {target:g}, but "
                          f"not as a plant: {exc}") from None
    label = beam_model(tuned, model, n).label
    return TuningResult(param, value, reached_there, target, quantity, label)
