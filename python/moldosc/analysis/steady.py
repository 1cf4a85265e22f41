"""Where a recording's oscillation has settled: the start-up transient found
from the harmonics of sliding windows.

A recording that starts with the machine starts with a transient: the
amplitude builds up, the beam's modes ring. Its harmonics are not those of
the steady oscillation, so a diagnosis over the whole record would mix the
two. Windows of :data:`WINDOW_PERIODS` periods, one period apart, each get
their harmonic amplitudes (least squares, with a mean and a trend). The
later half of the record is the reference: its median amplitudes, and their
spread (the scatter of differences between windows that do not overlap:
1.4826 × their median absolute deviation / √2, the standard deviation of
Gaussian scatter; a drift does not count), or the amplitudes' standard error
from the residual of the windows' fits, if larger (an order that only noise
makes scatters with a Rayleigh tail the differences underrate). A window is
*unsettled* when any amplitude of any signal differs from the reference by
more than :data:`TOLERANCE` × that signal's fundamental amplitude or
:data:`SPREAD_FACTOR` × the spread, whichever is larger (noise alone moves
amplitudes by the spread). The steady part begins with the window after the
last unsettled one.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

__all__ = ["SPREAD_FACTOR", "TOLERANCE", "WINDOW_PERIODS", "Settling", "settling"]

#: Periods of each sliding window.
WINDOW_PERIODS = 4

#: Change of a harmonic amplitude, as a share of the fundamental's, that still counts as settled: an
#: amplitude that builds up (or a mode that rings down) is settled within about 3.5 time constants.
TOLERANCE = 0.03

#: Changes up to this many times the reference part's spread are noise, not a transient.
SPREAD_FACTOR = 5.0

#: Fewest windows that allow a judgement (a later half with windows that do not overlap).
MIN_WINDOWS = 3 * WINDOW_PERIODS


@dataclasses.dataclass(frozen=True)
class Settling:
    """Where the oscillation settles, and the evidence.

    Attributes
    ----------
    start_s
        Start of the steady part (the record's start if nothing changes).
    checked
        False if the record is too short to judge (fewer than
        :data:`MIN_WINDOWS` windows); ``start_s`` is then the record's start.
    window_start_s
        Start of each window.
    amplitude, reference, limit
        Per signal: amplitudes ``[window, order]``, the reference amplitudes
        and the allowed change per order.
    unsettled
        Mask of the windows that differ from the reference beyond the limit.
    """

    start_s: float
    checked: bool
    window_start_s: np.ndarray
    amplitude: dict[str, np.ndarray]
    reference: dict[str, np.ndarray]
    limit: dict[str, np.ndarray]
    unsettled: np.ndarray

    def to_dict(self, record_start_s: float) -> dict:
        return {
            "start_s": self.start_s,
            "transient_s": self.start_s - record_start_s,
            "checked": self.checked,
            "window_periods": WINDOW_PERIODS,
            "tolerance": TOLERANCE,
            "spread_factor": SPREAD_FACTOR,
            "unsettled_windows": int(self.unsettled.sum()),
        }


def _window_amplitudes(t: np.ndarray, x: np.ndarray, f0: float, orders: int, t0: float) -> np.ndarray:
    """Amplitudes of orders 1…``orders`` of ``x`` on ``[t0, t0 + WINDOW_PERIODS/f0)``, then the standard error
    an amplitude has from the fit's residual (NaN if too few samples).

    ``t`` ascends: the window is a slice found by bisection, so that the
    thousands of windows of a long record cost their own samples, not the record's.
    """
    lo, hi = np.searchsorted(t, (t0, t0 + WINDOW_PERIODS / f0), side="left")
    t, x = t[lo:hi], x[lo:hi]
    sel = np.isfinite(x)
    if sel.sum() < 2 * (2 * orders + 2):
        return np.full(orders + 1, np.nan)
    ts = t[sel]
    w = 2 * math.pi * f0 * ts
    columns = [np.ones_like(ts), ts - ts.mean()]
    for k in range(1, orders + 1):
        columns += [np.cos(k * w), np.sin(k * w)]
    basis = np.column_stack(columns)
    # Normal equations: the columns are nearly orthogonal over whole periods, and this is many small fits.
    try:
        coef = np.linalg.solve(basis.T @ basis, basis.T @ x[sel])
    except np.linalg.LinAlgError:
        coef, *_ = np.linalg.lstsq(basis, x[sel], rcond=None)
    # The standard error of each cosine and sine coefficient, from the fit's residual: σ √(2/N).
    dof = max(ts.size - basis.shape[1], 1)
    error = math.sqrt(float(np.sum((x[sel] - basis @ coef) ** 2)) / dof * 2.0 / ts.size)
    return np.append(np.hypot(coef[2::2], coef[3::2]), error)


def settling(t: np.ndarray, signals: dict[str, np.ndarray], fundamental_hz: float, orders: int,
             start_s: float, end_s: float, weights: dict[str, np.ndarray] | None = None) -> Settling:
    """Find where ``signals`` (sampled at ``t``) settle within ``[start_s, end_s)``.

    Parameters
    ----------
    t, signals
        Sample times (ascending) and the signals (NaN = missing).
    fundamental_hz, orders
        The oscillation and the harmonic orders 1…``orders`` compared.
    start_s, end_s
        The part of the record searched.
    weights
        Per signal, a factor on each order's amplitude before comparing (an
        acceleration's ``1/(kω)²``, so that it is judged as the position it is).
    """
    f0 = fundamental_hz
    count = int(math.floor((end_s - start_s) * f0 + 1e-9)) - WINDOW_PERIODS + 1
    starts = start_s + np.arange(max(count, 0)) / f0
    names = list(signals)
    weights = weights or {}
    fits = {name: np.array([_window_amplitudes(t, x, f0, orders, s) for s in starts]).reshape(-1, orders + 1)
            for name, x in signals.items()}
    amplitude = {name: fit[:, :orders] * weights.get(name, np.ones(orders)) for name, fit in fits.items()}
    # A window inside a gap of the record has no amplitudes: it is neither evidence nor reference.
    valid = np.all([np.all(np.isfinite(a), axis=1) for a in amplitude.values()], axis=0)
    later = (starts >= 0.5 * (start_s + end_s)) & valid
    first = np.flatnonzero(later)
    pairs = first[(first + WINDOW_PERIODS < starts.size)]
    pairs = pairs[later[np.minimum(pairs + WINDOW_PERIODS, starts.size - 1)]]
    if starts.size < MIN_WINDOWS or pairs.size < 2:
        empty = {name: np.full(orders, np.nan) for name in names}
        return Settling(start_s, False, starts, amplitude, empty, empty, np.zeros(starts.size, bool))
    reference, limit = {}, {}
    unsettled = np.zeros(starts.size, bool)
    for name in names:
        a = amplitude[name]
        ref = np.median(a[later], axis=0)
        # The scatter noise gives amplitudes: from differences of windows that do not overlap, so that a
        # slow drift (a record that never settles) does not count as scatter.
        apart = a[pairs + WINDOW_PERIODS] - a[pairs]
        spread = 1.4826 * np.median(np.abs(apart - np.median(apart, axis=0)), axis=0) / math.sqrt(2)
        # An order the noise alone makes (Rayleigh-distributed, heavier-tailed than the scatter of
        # differences shows) is judged against the noise too: the amplitudes' standard error in the fits.
        noise = np.median(fits[name][later, orders]) * weights.get(name, np.ones(orders))
        allowed = np.maximum(TOLERANCE * ref[0], SPREAD_FACTOR * np.maximum(spread, noise))
        reference[name], limit[name] = ref, allowed
        unsettled |= valid & np.any(np.abs(np.nan_to_num(a) - ref) > allowed, axis=1)
    last = np.flatnonzero(unsettled)
    steady = start_s if last.size == 0 else float(start_s + (last[-1] + 1) / f0)
    return Settling(steady, True, starts, amplitude, reference, limit, unsettled)
