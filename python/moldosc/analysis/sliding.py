"""Harmonics of an oscillation whose frequency changes (SPEC §5.4): amplitudes
of each order and THD over time, in windows that slide along the signal.

With a time-varying reference frequency the harmonic of order ``k`` is the
component along ``cos kθ(t)`` and ``sin kθ(t)``, ``θ`` the reference phase
(``2π ∫ f dt``). Each window (a few periods) fits those regressors by least
squares, which is exact for a chirp and needs no resampling.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from moldosc.tables import SCHEDULE

__all__ = ["SlidingHarmonics", "reference_phase", "sliding_harmonics"]


def reference_phase(t: np.ndarray, schedule: list[tuple[float, float]] | None, frequency_hz: float) -> np.ndarray:
    """``θ(t) = 2π ∫₀ᵗ f dt`` of a piecewise-linear schedule ``[(t, f), ...]``
    (constant ``frequency_hz`` if None), on the samples ``t``."""
    t = np.ascontiguousarray(t, dtype=float)
    points = [(0.0, frequency_hz)] if schedule is None else [(t_s, f_hz) for t_s, f_hz in schedule]
    return SCHEDULE(points, t)[1]


@dataclasses.dataclass(frozen=True)
class SlidingHarmonics:
    """Amplitudes ``amplitude[:, k-1]`` of orders ``k = 1 … K`` at window
    centres ``time``, and the THD ``sqrt(Σ_{k≥2} A_k²)/A_1``."""

    time: np.ndarray
    frequency_hz: np.ndarray
    amplitude: np.ndarray

    @property
    def thd(self) -> np.ndarray:
        return np.sqrt(np.sum(self.amplitude[:, 1:] ** 2, axis=1)) / self.amplitude[:, 0]

    def order(self, k: int) -> np.ndarray:
        return self.amplitude[:, k - 1]


def sliding_harmonics(t: np.ndarray, x: np.ndarray, phase: np.ndarray, orders: int = 6,
                      window_periods: float = 4.0, step_periods: float = 1.0) -> SlidingHarmonics:
    """Harmonic amplitudes of ``x`` along the reference phase ``phase``.

    Windows span ``window_periods`` reference periods (in phase, so they
    shorten as the frequency rises) and advance by ``step_periods``.
    """
    t, x, phase = (np.asarray(a, float) for a in (t, x, phase))
    cycles = phase / (2 * np.pi)
    starts = np.arange(cycles[0], cycles[-1] - window_periods, step_periods)
    centres, freqs, amps = [], [], []
    for c0 in starts:
        sel = (cycles >= c0) & (cycles < c0 + window_periods) & np.isfinite(x)
        ts, th = t[sel], phase[sel]
        cols = [np.ones_like(ts), ts - ts.mean()]
        for k in range(1, orders + 1):
            cols += [np.cos(k * th), np.sin(k * th)]
        coef, *_ = np.linalg.lstsq(np.column_stack(cols), x[sel], rcond=None)
        amps.append(np.hypot(coef[2::2], coef[3::2]))
        centres.append(ts.mean())
        freqs.append((th[-1] - th[0]) / (2 * np.pi * (ts[-1] - ts[0])) if ts.size > 1 else np.nan)
    return SlidingHarmonics(np.array(centres), np.array(freqs), np.array(amps).reshape(-1, orders))
