"""Nonlinear simulations that confirm a bound found by the linearised poles.

At a varied plant the design's loop is run twice, with its filters and under
P control alone, and two things are measured:

* the **growth rate** of the motion that is not periodic: the piston
  position less itself a whole number of periods earlier,
  ``d(t) = x(t) − x(t − kT)`` (:func:`steady_lag`), cancels the steady
  oscillation with all its harmonics and leaves the free response of the
  loop's modes; the slope of ``ln rms d`` over periods in the later part of
  the run is the slowest mode's real part, negative inside a stability bound
  and positive outside it where the linearisation holds;
* whether the spool **saturates** in the last fifth of the run;
* the **harmonic ratio**: the mold's amplitude at each filter frequency over
  the last 10 periods, with the filters over under P control (the removal
  asks for ≤ 1/10).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from moldosc.analysis.harmonics import harmonic_analysis
from moldosc.config import PlantConfig
from moldosc.engine import build_spec, run
from moldosc.errors import ConfigError, SimulationDiverged
from moldosc.sweeps.evaluate import SATURATED, loop_poles, plant_at

__all__ = ["CONFIRMATION_RULE", "Departure", "check_harmonic_filters", "confirm", "confirmation", "departure",
           "growth_rate", "harmonic_ratio", "steady_lag"]

#: The harmonic counts as removed at this many times below P control's (moldosc.sweeps.robustness's rule).
REMOVAL_FACTOR = 10.0
#: The share of the run, from its end, whose periods the slope is fitted to (the start-up transient is left out).
LATER_PART = 0.6
#: Below this RMS [m] (numerical residue of a periodic motion) a period's departure says nothing.
FLOOR_M = 1e-13
#: The share of the run, from its end, whose spool travel tells a saturated steady oscillation.
SATURATION_PART = 0.2

#: The longest lag :func:`steady_lag` looks for, in reference periods.
MAX_LAG_PERIODS = 64


def steady_lag(fundamental_hz: float, step_s: float) -> float:
    """The shortest whole number of reference periods that is also a whole number of control steps [s].

    A sampled loop's steady motion repeats only after both: at 4.6 Hz and 2 kHz a period is 434.78 steps, and
    ``x(t) − x(t − T)`` over one period keeps a floor of 5e-8 m that is no mode at all; 23 periods (5 s,
    10 000 steps) cancel to rounding. Where none up to :data:`MAX_LAG_PERIODS` fits, the one that comes
    closest.
    """
    periods = np.arange(1, MAX_LAG_PERIODS + 1)
    steps = periods / (fundamental_hz * step_s)
    miss = np.abs(steps - np.round(steps))
    k = int(periods[np.argmax(miss < 1e-6)] if (miss < 1e-6).any() else periods[np.argmin(miss)])
    return k / fundamental_hz


@dataclasses.dataclass(frozen=True)
class Departure:
    """How a run's piston departs from periodic motion over the later part of the run.

    ``rate`` [1/s] is the slope of ``ln rms d`` (see the module), None where fewer than 3 periods rise above the
    rounding floor :data:`FLOOR_M` (the motion repeats to rounding), NaN where the run holds fewer than 3 periods
    after the lag (nothing measured); ``final_m`` is the RMS of ``d`` over the last period [m].
    """

    rate: float | None
    final_m: float

    @property
    def measured(self) -> bool:
        """Whether the run held enough periods to measure the rate at all."""
        return not (self.rate is not None and math.isnan(self.rate))

    @property
    def decays(self) -> bool:
        """The run settles to a periodic motion: its departure falls (or is at rounding already); not where nothing
        was measured."""
        return self.rate is None or self.rate < 0

    def to_dict(self) -> dict[str, Any]:
        def number(x: float | None) -> float | None:
            return None if x is None or not math.isfinite(x) else x

        return {"departure_rate": number(self.rate), "departure_final_m": number(self.final_m),
                "departure_measured": self.measured}


def departure(t: np.ndarray, x: np.ndarray, fundamental_hz: float) -> Departure:
    """The :class:`Departure` of ``x`` from periodic motion: ``x(t) − x(t − lag)``, ``lag`` the
    :func:`steady_lag`, per period of the reference over the later part of the record."""
    from scipy.interpolate import CubicSpline

    dt = float(t[1] - t[0])
    lag = steady_lag(fundamental_hz, dt)
    # Between samples where the lag is not whole steps: a cubic's error (dt⁴ x⁗/384) stays far below a line's.
    shifted = CubicSpline(t, x)(np.clip(t - lag, t[0], None))
    late = t >= max(t[0] + lag, t[-1] - LATER_PART * (t[-1] - t[0]))
    d, tl = (x - shifted)[late], t[late]
    per = max(1, int(round(1.0 / (fundamental_hz * dt))))
    count = d.size // per
    if count < 3:
        return Departure(math.nan, math.nan)  # too short to tell: neither decaying nor at rounding
    rms = np.sqrt(np.mean(d[: count * per].reshape(count, per) ** 2, axis=1))
    centres = tl[: count * per].reshape(count, per).mean(axis=1)
    keep = rms > FLOOR_M
    rate = float(np.polyfit(centres[keep], np.log(rms[keep]), 1)[0]) if keep.sum() >= 3 else None
    return Departure(rate, float(rms[-1]))


def growth_rate(t: np.ndarray, x: np.ndarray, fundamental_hz: float) -> float:
    """The :func:`departure`'s rate [1/s] (NaN where the motion repeats to rounding)."""
    rate = departure(t, x, fundamental_hz).rate
    return math.nan if rate is None else rate


def _mold_harmonics(plant: PlantConfig, controller: str, duration_s: float) -> dict[str, Any]:
    result = run(build_spec(plant, controller=controller, duration_s=duration_s), plant)
    s = result.signals
    f0 = plant.operation.reference_frequency
    amplitude = {}
    for f in plant.operation.filter_frequencies:
        order = round(f / f0)
        fit = harmonic_analysis(s["time"], s["mold"], f0, periods=10, orders=(order,))
        amplitude[f] = fit.harmonics[0].amplitude
    return {"signals": s, "amplitude": amplitude}


def check_harmonic_filters(plant: PlantConfig) -> None:
    """The removal is judged at the filters' harmonics of the reference: every filter must sit on one."""
    f0 = plant.operation.reference_frequency
    for f in plant.operation.filter_frequencies:
        if abs(f / f0 - round(f / f0)) > 1e-6 or round(f / f0) < 1:
            raise ConfigError(f"operation.imc_frequencies: {f:g} Hz is not a harmonic of the reference "
                              f"{f0:g} Hz; the removal a robustness study judges is at the reference's harmonics",
                              key="operation.imc_frequencies")


def harmonic_ratio(plant: PlantConfig, duration_s: float) -> tuple[float | None, str | None, dict[str, Any] | None]:
    """The mold's largest amplitude at a filter frequency after ``duration_s`` (the last 10 periods) with the
    filters, over the same under P control: ``(ratio, why none, the filtered run's signals)``."""
    try:
        with_filters = _mold_harmonics(plant, "imc", duration_s)
    except SimulationDiverged as exc:
        return None, f"with the filters: {exc}", None
    try:
        p_only = _mold_harmonics(plant, "p", duration_s)["amplitude"]
    except SimulationDiverged as exc:
        return None, f"under P control: {exc}", with_filters["signals"]
    ratio = max((with_filters["amplitude"][f] / p_only[f] for f in p_only if p_only[f] > 0), default=None)
    return ratio, None if ratio is not None else "no harmonic under P control to compare", with_filters["signals"]


def confirm(design: PlantConfig, changes: dict[str, float], duration_s: float) -> dict[str, Any]:
    """The nonlinear check of ``design``'s fixed filters on the plant with ``changes`` (see the module), with runs
    of ``duration_s``."""
    plant = plant_at(design, changes)
    found = loop_poles(plant, "imc")
    pole = complex(found.poles[0])
    out: dict[str, Any] = {"changes": changes, "duration_s": duration_s, "pole_real": float(pole.real),
                           "pole_hz": abs(pole.imag) / (2 * math.pi), "orbit": found.orbit,
                           "growth_real": None if found.orbit != "steady" else float(pole.real)}
    ratio, why, signals = harmonic_ratio(plant, duration_s)
    if signals is None:
        out.update(diverged=why, measured_rate=None, measured=False, saturated=None, harmonic_ratio=None)
        return out
    late = signals["time"] >= (1 - SATURATION_PART) * duration_s
    found_departure = departure(signals["time"], signals["piston"], plant.operation.reference_frequency)
    rate = found_departure.rate
    out.update(diverged=None, measured_rate=None if rate is None or math.isnan(rate) else rate,
               measured=found_departure.measured,
               saturated=bool(np.abs(signals["spool"][late]).max() >= SATURATED * plant.servo.spool_limit),
               harmonic_ratio=ratio)
    return out


#: A measured rate [1/s] tells decay or growth only if it changes the departure by at least this factor (in its
#: logarithm) over the run: +1.7e-6 1/s over 120 s, 2e-4, is no growth any run can show.
DISCERNIBLE_LOG_CHANGE = 0.1

#: How a stability bound's confirming runs are judged (the JSON and the report carry this text).
CONFIRMATION_RULE = ("confirmed when the piston's departure from periodic motion, measured in the nonlinear run with "
                     "the filters, decays inside the bound (rate·duration ≤ −0.1, or at rounding) and grows outside "
                     "it (rate·duration ≥ +0.1, or the run stops), as the bound says; a rate nearer zero, or not "
                     "measured, confirms nothing")


def _side_sign(run: dict[str, Any] | None) -> str:
    """What a confirming run measured: ``decays``, ``grows``, ``stops``, ``flat`` (a rate no run of its length
    tells from zero) or ``unmeasured``."""
    if not run:
        return "unmeasured"
    if run.get("diverged"):
        return "stops"
    if not run.get("measured", True):
        return "unmeasured"
    rate = run.get("measured_rate")
    if rate is None:
        return "decays"  # the departure is at rounding
    change = rate * float(run.get("duration_s") or 0.0)
    return "decays" if change <= -DISCERNIBLE_LOG_CHANGE else "grows" if change >= DISCERNIBLE_LOG_CHANGE else "flat"


def confirmation(inside: dict[str, Any] | None, outside: dict[str, Any] | None) -> dict[str, Any]:
    """The verdict on a stability bound from its two confirming runs (:data:`CONFIRMATION_RULE`), with both
    measurements: ``{"inside_measured", "outside_measured", "inside_rate", "outside_rate", "rule", "confirmed"}``."""
    seen_in, seen_out = _side_sign(inside), _side_sign(outside)
    return {"inside_measured": seen_in, "outside_measured": seen_out,
            "inside_rate": (inside or {}).get("measured_rate"), "outside_rate": (outside or {}).get("measured_rate"),
            "rule": CONFIRMATION_RULE,
            "confirmed": seen_in == "decays" and seen_out in ("grows", "stops")}
