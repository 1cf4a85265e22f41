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

import math
from typing import Any

import numpy as np

from moldosc.analysis.harmonics import harmonic_analysis
from moldosc.config import PlantConfig
from moldosc.engine import build_spec, run
from moldosc.errors import SimulationDiverged
from moldosc.sweeps.evaluate import SATURATED, loop_poles, plant_at

__all__ = ["confirm", "confirmed", "growth_rate", "steady_lag"]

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


def growth_rate(t: np.ndarray, x: np.ndarray, fundamental_hz: float) -> float:
    """Slope [1/s] of ``ln rms(x(t) − x(t − lag))`` per period of the reference over the later part of the
    record, ``lag`` the :func:`steady_lag` (NaN where fewer than 3 periods rise above :data:`FLOOR_M`)."""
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
        return math.nan
    rms = np.sqrt(np.mean(d[: count * per].reshape(count, per) ** 2, axis=1))
    centres = tl[: count * per].reshape(count, per).mean(axis=1)
    keep = rms > FLOOR_M
    if keep.sum() < 3:
        return math.nan
    return float(np.polyfit(centres[keep], np.log(rms[keep]), 1)[0])


def _mold_harmonics(plant: PlantConfig, controller: str, duration_s: float) -> dict[str, Any]:
    result = run(build_spec(plant, controller=controller, duration_s=duration_s), plant)
    s = result.signals
    f0 = plant.operation.reference_frequency
    amplitude = {}
    for f in plant.operation.filter_frequencies:
        order = f / f0
        if abs(order - round(order)) < 1e-9 and round(order) >= 1:
            fit = harmonic_analysis(s["time"], s["mold"], f0, periods=10, orders=[int(round(order))])
            amplitude[f] = fit.harmonics[0].amplitude
    return {"signals": s, "amplitude": amplitude}


def confirm(design: PlantConfig, changes: dict[str, float], duration_s: float) -> dict[str, Any]:
    """The nonlinear check of ``design``'s fixed filters on the plant with ``changes`` (see the module)."""
    plant = plant_at(design, changes)
    found = loop_poles(plant, "imc")
    pole = complex(found.poles[0])
    out: dict[str, Any] = {"changes": changes, "duration_s": duration_s, "pole_real": float(pole.real),
                           "pole_hz": abs(pole.imag) / (2 * math.pi), "orbit": found.orbit,
                           "growth_real": None if found.orbit != "steady" else float(pole.real)}
    try:
        with_filters = _mold_harmonics(plant, "imc", duration_s)
    except SimulationDiverged as exc:
        out.update(diverged=str(exc), measured_rate=None, saturated=None, harmonic_ratio=None)
        return out
    s = with_filters["signals"]
    late = s["time"] >= (1 - SATURATION_PART) * duration_s
    rate = growth_rate(s["time"], s["piston"], plant.operation.reference_frequency)
    try:
        p_only = _mold_harmonics(plant, "p", duration_s)["amplitude"]
        ratio = max((with_filters["amplitude"][f] / p_only[f] for f in p_only if p_only[f] > 0), default=None)
    except SimulationDiverged:
        ratio = None
    out.update(diverged=None, measured_rate=rate if math.isfinite(rate) else None,
               saturated=bool(np.abs(s["spool"][late]).max() >= SATURATED * plant.servo.spool_limit),
               harmonic_ratio=ratio)
    return out


def confirmed(mechanism: str, inside: dict[str, Any] | None, outside: dict[str, Any] | None) -> bool:
    """Whether the runs at both sides of a bound show what the linearisation said limits it: the spool saturating
    outside and not inside, or (a pole crossing, or the loop leaving the stroke) the departure from periodic
    motion decaying inside and growing outside."""
    if not inside or not outside or inside.get("diverged"):
        return False
    if mechanism == "saturated":
        return not inside["saturated"] and bool(outside.get("diverged") or outside["saturated"])
    decays = inside["measured_rate"] is None or inside["measured_rate"] < 0  # None: no departure above rounding
    grows = bool(outside.get("diverged")) or (outside["measured_rate"] is not None and outside["measured_rate"] > 0)
    return decays and grows
