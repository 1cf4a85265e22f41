"""Nonlinear simulations that confirm a bound found by the linearised poles.

At a varied plant the design's loop is run twice, with its filters and under
P control alone, and two things are measured:

* the **growth rate** of the piston's motion at the frequency of the pole
  that crosses: its amplitude fitted window by window (the harmonics of the
  reference fitted beside it) and the slope of its logarithm over the later
  part of the run; it has the sign of the pole's real part where the
  linearisation holds (decays inside a stability bound, grows outside);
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
from moldosc.sweeps.evaluate import closed_loop_poles, plant_at

__all__ = ["confirm", "growth_rate"]

#: Window of the amplitude fit, in periods of the slower of the two frequencies fitted.
WINDOW_PERIODS = 10
#: The share of the run, from its end, whose windows the slope is fitted to (the start-up transient is left out).
LATER_PART = 0.6


def growth_rate(t: np.ndarray, x: np.ndarray, frequency_hz: float, fundamental_hz: float,
                orders: int = 6) -> float:
    """Slope [1/s] of ``ln |amplitude of x at frequency_hz|`` over the later part of the record.

    Each window fits a mean, the harmonics of ``fundamental_hz`` (those not
    within 5 % of ``frequency_hz``, which the component itself stands for)
    and the component; the slope is a least-squares line through the
    logarithms of its amplitudes.
    """
    window = WINDOW_PERIODS / min(frequency_hz, fundamental_hz)
    frequencies = [frequency_hz] + [k * fundamental_hz for k in range(1, orders + 1)
                                    if abs(k * fundamental_hz - frequency_hz) > 0.05 * frequency_hz]
    starts = np.arange(t[0] + (1 - LATER_PART) * (t[-1] - t[0]), t[-1] - window, window / 2)
    centres, logs = [], []
    for a in starts:
        inside = (t >= a) & (t < a + window)
        tw = t[inside]
        columns = [np.ones_like(tw)]
        for f in frequencies:
            columns += [np.cos(2 * np.pi * f * tw), np.sin(2 * np.pi * f * tw)]
        coef, *_ = np.linalg.lstsq(np.stack(columns, axis=1), x[inside], rcond=None)
        amplitude = math.hypot(coef[1], coef[2])
        if amplitude > 0:
            centres.append(a + window / 2)
            logs.append(math.log(amplitude))
    if len(centres) < 2:
        return math.nan
    return float(np.polyfit(centres, logs, 1)[0])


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
    pole = complex(closed_loop_poles(plant, "imc")[0])
    pole_hz = abs(pole.imag) / (2 * math.pi)
    out: dict[str, Any] = {"changes": changes, "duration_s": duration_s, "pole_real": pole.real, "pole_hz": pole_hz}
    try:
        with_filters = _mold_harmonics(plant, "imc", duration_s)
    except SimulationDiverged as exc:
        out.update(diverged=str(exc), decays=False, measured_rate=None, harmonic_ratio=None)
        return out
    s = with_filters["signals"]
    rate = growth_rate(s["time"], s["piston"], pole_hz if pole_hz > 0 else plant.operation.reference_frequency,
                       plant.operation.reference_frequency)
    try:
        p_only = _mold_harmonics(plant, "p", duration_s)["amplitude"]
        ratio = max((with_filters["amplitude"][f] / p_only[f] for f in p_only if p_only[f] > 0), default=None)
    except SimulationDiverged:
        ratio = None
    out.update(diverged=None, measured_rate=rate, decays=bool(rate < 0), harmonic_ratio=ratio)
    return out
