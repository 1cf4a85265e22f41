"""How the internal-model filter changes tracking at the fundamental.

The filter puts ``G(z) = 1/(1 − F_d(z))`` into the loop. Its phase at the
reference frequency is small but not zero, so the fundamental of the piston
moves a little. From the P loop's measured closed-loop response
``T_P = X_p/R`` at ``ω_r`` the linear prediction is

    L = T_P / (1 − T_P),   T_IMC = L G / (1 + L G),

which :func:`fundamental_tracking` compares with the filtered run.
"""

from __future__ import annotations

import cmath
import dataclasses
import math

import numpy as np

from moldosc import _core
from moldosc.analysis.harmonics import HarmonicAnalysis

__all__ = ["FundamentalTracking", "fundamental_tracking", "loop_factor"]


def loop_factor(frequency_hz: float, filters_hz: list[float], zeta: float, rate_hz: float,
                phases_deg: list[float] | None = None) -> complex:
    """``Π 1/(1 − F_d,i)`` of the discrete filters at ``frequency_hz``."""
    g = 1.0 + 0j
    for f, phase in zip(filters_hz, phases_deg or [0.0] * len(filters_hz)):
        _, fd = _core.imc_filter_response(f, zeta, rate_hz, np.array([frequency_hz]), phase)
        g /= 1.0 - complex(fd[0])
    return g


@dataclasses.dataclass(frozen=True)
class FundamentalTracking:
    """Closed-loop response ``x_p/r`` at the fundamental, with and without the filter."""

    frequency_hz: float
    t_p: complex
    t_imc: complex
    t_imc_predicted: complex

    @staticmethod
    def _change(a: complex, b: complex) -> tuple[float, float]:
        ratio = b / a
        return abs(ratio) - 1.0, math.degrees(cmath.phase(ratio))

    def to_dict(self) -> dict:
        amp, phase = self._change(self.t_p, self.t_imc)
        amp_pred, phase_pred = self._change(self.t_p, self.t_imc_predicted)
        return {
            "frequency_hz": self.frequency_hz,
            "T_p": [self.t_p.real, self.t_p.imag],
            "T_imc": [self.t_imc.real, self.t_imc.imag],
            "T_imc_predicted": [self.t_imc_predicted.real, self.t_imc_predicted.imag],
            "amplitude_change": amp,
            "amplitude_change_predicted": amp_pred,
            "phase_shift_deg": phase,
            "phase_shift_predicted_deg": phase_pred,
        }


def fundamental_tracking(
    piston_p: HarmonicAnalysis,
    piston_imc: HarmonicAnalysis,
    reference_amplitude: float,
    filters_hz: list[float],
    zeta: float,
    rate_hz: float,
    phases_deg: list[float] | None = None,
) -> FundamentalTracking:
    """Measured and predicted effect of the filter on ``x_p/r`` at ``f₀``.

    The reference is ``A sin(2π f₀ t) = A cos(2π f₀ t − 90°)``, whose phasor
    is ``−jA`` on the time axis the harmonic phases use.
    """
    f0 = piston_p.fundamental_hz
    r = -1j * reference_amplitude
    t_p = piston_p.harmonic(1).phasor / r
    t_imc = piston_imc.harmonic(1).phasor / r
    loop = t_p / (1.0 - t_p) * loop_factor(f0, filters_hz, zeta, rate_hz, phases_deg)
    return FundamentalTracking(f0, t_p, t_imc, loop / (1.0 + loop))
