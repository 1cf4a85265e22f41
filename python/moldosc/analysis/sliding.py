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
    shorten as the frequency rises) and advance by ``step_periods``. All
    windows come from one pass over the record: running sums of the normal
    equations' products, taken at the windows' edges, give each window's
    normal equations as a difference, and one batched solve fits them all.
    Over whole periods the regressors are nearly orthogonal, so the normal
    equations lose nothing a per-window least squares would keep (1e-12 of
    the fundamental against it, ``tests/test_harmonics.py``).
    """
    t, x, phase = (np.asarray(a, float) for a in (t, x, phase))
    cycles = phase / (2 * np.pi)
    starts = np.arange(cycles[0], cycles[-1] - window_periods, step_periods)
    # Over less than two periods the harmonic columns are far from orthogonal, and the normal equations would
    # square their condition (0.5 periods: 1e-3 of the fundamental lost).
    if window_periods < MIN_NORMAL_PERIODS or not np.all(np.isfinite(x)) or np.any(np.diff(cycles) < 0):
        return _window_by_window(t, x, phase, cycles, starts, orders, window_periods)
    # The mean column takes the signal's offset; without it first, a large offset (1e3 beside 3e-3) cancels
    # in the running sums.
    x = x - x.mean()
    # The phase rises, so each window is a run of samples [first, end).
    first = np.searchsorted(cycles, starts, side="left")
    end = np.searchsorted(cycles, starts + window_periods, side="left")
    edges, where = np.unique(np.concatenate([first, end]), return_inverse=True)
    # Time from the record's start: the sums of t² stay small beside the windows' own.
    gram, moment = _running_sums(t - t[0], phase, x, orders, edges)
    at_first, at_end = where[: first.size], where[first.size:]
    coef = np.linalg.solve(gram[at_end] - gram[at_first], (moment[at_end] - moment[at_first])[..., None])[..., 0]
    last = end - 1
    duration = t[last] - t[first]
    with np.errstate(invalid="ignore", divide="ignore"):
        freqs = np.where(duration > 0, (phase[last] - phase[first]) / (2 * np.pi * duration), np.nan)
        # The window's mean time from the sums: the 1 and t columns' entries.
        centres = t[0] + (gram[at_end, 0, 1] - gram[at_first, 0, 1]) / (gram[at_end, 0, 0] - gram[at_first, 0, 0])
    return SlidingHarmonics(centres, freqs, np.hypot(coef[:, 2::2], coef[:, 3::2]))


#: Shortest window (reference periods) fitted through the normal equations; shorter ones window by window.
MIN_NORMAL_PERIODS = 2.0


def _running_sums(tau: np.ndarray, th: np.ndarray, x: np.ndarray, orders: int,
                  edges: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``Σ_{n<e} r_n r_nᵀ`` and ``Σ_{n<e} r_n x_n`` at each edge ``e`` (ascending sample indices),
    ``r_n = [1, τ_n, cos θ_n, sin θ_n, …, cos Kθ_n, sin Kθ_n]``: one product per stretch between edges."""
    size = 2 * orders + 2
    gram = np.zeros((edges.size, size, size))
    moment = np.zeros((edges.size, size))
    for k, (lo, hi) in enumerate(zip(np.concatenate([[0], edges[:-1]]), edges)):
        basis = np.column_stack([np.ones(hi - lo), tau[lo:hi], _harmonic_columns(th[lo:hi], orders)])
        gram[k] = basis.T @ basis
        moment[k] = basis.T @ x[lo:hi]
    return np.cumsum(gram, axis=0), np.cumsum(moment, axis=0)


def _harmonic_columns(th: np.ndarray, orders: int) -> np.ndarray:
    """``[cos θ, sin θ, …, cos Kθ, sin Kθ]`` along a new last axis."""
    angle = th[..., None] * np.arange(1, orders + 1)
    return np.stack([np.cos(angle), np.sin(angle)], axis=-1).reshape(*th.shape, 2 * orders)


def _window_by_window(t, x, phase, cycles, starts, orders, window_periods) -> SlidingHarmonics:
    """A record with gaps (NaN) or a phase that falls back: each window's own samples by least squares."""
    centres, freqs, amps = [], [], []
    for c0 in starts:
        sel = (cycles >= c0) & (cycles < c0 + window_periods) & np.isfinite(x)
        ts, th = t[sel], phase[sel]
        columns = [np.ones_like(ts), ts - ts.mean(), _harmonic_columns(th, orders)]
        coef, *_ = np.linalg.lstsq(np.column_stack(columns), x[sel], rcond=None)
        amps.append(np.hypot(coef[2::2], coef[3::2]))
        centres.append(ts.mean())
        freqs.append((th[-1] - th[0]) / (2 * np.pi * (ts[-1] - ts[0])) if ts.size > 1 else np.nan)
    return SlidingHarmonics(np.array(centres), np.array(freqs), np.array(amps).reshape(-1, orders))
