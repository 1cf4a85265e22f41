"""What the live view shows, computed from samples: the traces of a time window decimated per pixel column,
the negative strip, and, once a second, the spectra, the harmonics and ``t_N`` per cycle.

Data objects only (JSON-ready dicts): the page draws them. The same functions serve the running loop
(:mod:`moldosc.serve.web.sources`) and a recording's replay, so a recording replayed shows what the
session showed and what ``simulate``'s summary computes (:func:`~moldosc.analysis.casting.casting_metrics`).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from moldosc.analysis.casting import casting_metrics, positive_intervals
from moldosc.analysis.harmonics import harmonic_analysis, resolvable_orders, spectrum
from moldosc.errors import ConfigError
from moldosc.serve.controls import finite_number, shown
from moldosc.serve.decimate import column_extremes

__all__ = ["ANALYSIS_PERIODS", "MAX_WINDOW_S", "MIN_COLUMNS", "MIN_WINDOW_S", "History", "Plot", "ViewRequest",
           "analysis_of", "check_view", "traces_of"]

#: Whole periods the spectra, harmonics and ``t_N`` are computed over (as ``simulate``'s summary).
ANALYSIS_PERIODS = 10
#: Harmonic orders in the table, and the spectrum's span in harmonics.
ORDERS = tuple(range(1, 11))
#: The window a page may ask for [s]: from a few cycles' detail to what the history holds.
MIN_WINDOW_S, MAX_WINDOW_S = 0.05, 60.0
#: Fewest and most pixel columns a page may ask for: a plot narrower than 16 shows nothing readable; 4096 is a
#: 4K screen's width (each column costs the server a decimation per frame).
MIN_COLUMNS, MAX_PAGE_COLUMNS = 16, 4096
#: The traces are sent as whole multiples of this [m, m/s]: 1 nm, finer than any sensor of the plant. Whole
#: numbers are half the bytes of full floats, and a browser parses them faster (a 10 s window of 1 kHz data
#: dropped paints when sent as floats).
TRACE_UNIT = 1e-9
#: Decimals of the negative strip's times [s].
DECIMALS = 9

#: The channels a view uses (of ``_core.Realtime.recorded_channels()``).
CHANNELS = ("time", "reference", "piston", "mold", "mold_velocity")


@dataclasses.dataclass(frozen=True)
class ViewRequest:
    """What one page asks for: its window [s] and the plots' width [pixel columns]."""

    window_s: float = 2.0
    columns: int = 600


def check_view(window_s: object, columns: object) -> ViewRequest:
    """A page's request, checked: ConfigError naming the field, its value and what is allowed."""
    window = finite_number(window_s)
    if window is None or not MIN_WINDOW_S <= window <= MAX_WINDOW_S:
        raise ConfigError(f"window_s = {shown(window_s)}: allowed {MIN_WINDOW_S:g} … {MAX_WINDOW_S:g} s (the "
                          "history the view keeps)", key="window_s")
    if isinstance(columns, bool) or not isinstance(columns, int) or not MIN_COLUMNS <= columns <= MAX_PAGE_COLUMNS:
        raise ConfigError(f"columns = {shown(columns)}: a whole number of pixel columns, {MIN_COLUMNS} … "
                          f"{MAX_PAGE_COLUMNS}", key="columns")
    return ViewRequest(window, columns)


class History:
    """The newest ``seconds`` of samples of :data:`CHANNELS`, in time order.

    Stored in an array twice the length, shifted down when full, so appending is a copy of the new block and
    reading a window is a view. Where time goes back (the loop was reset or restored), before a block or inside
    one drained across the reset, the history starts afresh from there: times mixed from two runs would put
    two crossings at one time (and the frequency estimate divided by zero).
    """

    def __init__(self, rate_hz: float, seconds: float = MAX_WINDOW_S):
        self.capacity = int(math.ceil(rate_hz * seconds)) + 1
        self._data = np.empty((len(CHANNELS), 2 * self.capacity))
        self._start = self._end = 0

    def __len__(self) -> int:
        return self._end - self._start

    def clear(self) -> None:
        self._start = self._end = 0

    def append(self, block: np.ndarray) -> None:
        """Add samples (``len(CHANNELS)`` rows, time first)."""
        n = block.shape[1]
        if n == 0:
            return
        if len(self) and block[0, 0] <= self._data[0, self._end - 1]:
            self.clear()
        back = np.flatnonzero(np.diff(block[0]) <= 0)
        if back.size:
            block = block[:, back[-1] + 1:]
            n = block.shape[1]
            self.clear()
        if n >= self.capacity:
            block, n = block[:, -self.capacity:], self.capacity
            self.clear()
        if self._end + n > self._data.shape[1]:
            keep = min(len(self), self.capacity - n)
            self._data[:, :keep] = self._data[:, self._end - keep:self._end]
            self._start, self._end = 0, keep
        self._data[:, self._end:self._end + n] = block
        self._end += n
        self._start = max(self._start, self._end - self.capacity)

    def signals(self) -> dict[str, np.ndarray]:
        """Each channel's samples (views: read them before the next append)."""
        return {name: self._data[i, self._start:self._end] for i, name in enumerate(CHANNELS)}


@dataclasses.dataclass(frozen=True)
class Plot:
    """What the traces mean beyond the samples: the strand's speed and the intended mold motion."""

    #: ``v_c`` [m/s]: below ``−v_c`` the mold moves down faster than the strand (negative strip).
    casting_speed: float
    #: ``H(0)``: the intended mold motion is ``H(0) · r`` about the mold's mean (drawn when the waveform is not a
    #: sinusoid).
    lever: float
    #: Whether the intended mold motion is drawn (a non-sinusoidal reference).
    intended: bool
    #: The filters' frequencies at the design's reference frequency, and whether they follow the reference.
    filter_frequencies: tuple[float, ...]
    design_frequency_hz: float
    filters_follow: bool


def _whole(values: np.ndarray) -> list:
    """JSON-ready: in :data:`TRACE_UNIT` as whole numbers, NaN as None (uPlot draws a gap)."""
    finite = np.isfinite(values)
    whole = np.rint(np.where(finite, values, 0.0) / TRACE_UNIT).astype(np.int64).tolist()
    if finite.all():
        return whole
    return [v if ok else None for v, ok in zip(whole, finite.tolist())]


def _strips(t: np.ndarray, v: np.ndarray, casting_speed: float) -> list[list[float]]:
    """Intervals where the mold moves down faster than the strand (``v < −v_c``), ends interpolated (the
    casting metrics' own rule); one still open at an end of the window is cut there."""
    first, last = float(t[0]), float(t[-1])
    return [[round(max(a, first), DECIMALS), round(min(b, last), DECIMALS)]
            for a, b in positive_intervals(t, -v - casting_speed)]


def traces_of(signals: dict[str, np.ndarray], end: float, view: ViewRequest, plot: Plot) -> dict:
    """The window ``[end − window_s, end)`` of ``signals`` for a page ``view.columns`` wide: per trace the least
    and largest sample in each column (so every peak survives; in ``unit``, whole numbers), and the negative
    strip's intervals [s]."""
    start = end - view.window_s
    t = signals["time"]
    lo, hi = np.searchsorted(t, [start, end])
    t, window = t[lo:hi], {name: values[lo:hi] for name, values in signals.items()}
    traces = {}
    names = [("piston", window["piston"]), ("mold", window["mold"]), ("reference", window["reference"]),
             ("mold_velocity", window["mold_velocity"])]
    if plot.intended and t.size:
        # About the mold's mean, as the waveform error compares them (the static sag is not the waveform's).
        ref, mold = window["reference"], window["mold"]
        names.append(("intended", plot.lever * (ref - np.nanmean(ref)) + np.nanmean(mold)))
    for name, values in names:
        ext = column_extremes(t, values, start, end, view.columns)
        traces[name] = {"low": _whole(ext.low), "high": _whole(ext.high)}
    return {"start": start, "end": end, "columns": view.columns, "unit": TRACE_UNIT, "traces": traces,
            "strips": _strips(t, window["mold_velocity"], plot.casting_speed) if t.size > 1 else []}


def analysis_of(signals: dict[str, np.ndarray], frequency_hz: float, plot: Plot) -> dict | None:
    """Spectra (log magnitude, the last :data:`ANALYSIS_PERIODS` periods) of piston and mold, the harmonics
    table with the filters' frequencies marked, and ``t_N`` of each of those cycles; None until the history
    holds a period more than that (the cycles are aligned on a period before the window)."""
    t = signals["time"]
    if t.size < 8 or not (math.isfinite(frequency_hz) and frequency_hz > 0):
        return None
    period = 1.0 / frequency_hz
    if float(t[-1] - t[0]) < (ANALYSIS_PERIODS + 1.5) * period:
        return None
    orders = resolvable_orders(t, frequency_hz, ORDERS)
    if 1 not in orders:
        return None
    scale = frequency_hz / plot.design_frequency_hz if plot.filters_follow else 1.0
    filters = [f * scale for f in plot.filter_frequencies]
    end = float(t[-1]) + float(np.median(np.diff(t[-16:])))
    try:
        fit = {name: harmonic_analysis(t, signals[name], frequency_hz, periods=ANALYSIS_PERIODS, end=end,
                                       orders=orders) for name in ("piston", "mold")}
        spectra = {name: spectrum(t, signals[name], frequency_hz, periods=ANALYSIS_PERIODS, end=end,
                                  fmax_hz=(max(orders) + 0.5) * frequency_hz, points_per_bin=4)
                   for name in ("piston", "mold")}
        casting = casting_metrics(t, signals["mold_velocity"], frequency_hz, plot.casting_speed,
                                  periods=ANALYSIS_PERIODS)
    except ConfigError:
        return None  # not yet whole periods of usable samples (the loop was just reset)
    harmonics = []
    for k in orders:
        f = k * frequency_hz
        marked = any(abs(g - f) <= 0.02 * frequency_hz for g in filters)
        harmonics.append({"order": k, "frequency_hz": f, "piston_m": fit["piston"].amplitude(k),
                          "mold_m": fit["mold"].amplitude(k), "filter": marked})
    floor = 1e-12  # a log axis has no zero: 1 pm, far below any resolution
    return {
        "frequency_hz": frequency_hz,
        "spectrum": {"frequency_hz": spectra["piston"].frequency_hz.tolist(),
                     "piston": np.maximum(spectra["piston"].amplitude, floor).tolist(),
                     "mold": np.maximum(spectra["mold"].amplitude, floor).tolist()},
        "filters_hz": filters,
        "harmonics": harmonics,
        "negative_strip": {"cycles": casting.negative_strip_times.tolist(),
                           "mean_s": casting.negative_strip_time,
                           "intervals_per_cycle": casting.intervals_per_cycle.tolist()},
    }
