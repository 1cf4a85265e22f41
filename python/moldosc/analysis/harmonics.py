"""Spectra and harmonics of oscillation signals (SPEC §6.5).

Everything is computed over a window of whole periods of the fundamental, so
each harmonic ``k f₀`` falls on the window's own frequency grid and does not
leak into its neighbours. Amplitudes and phases come from a least-squares fit
of ``mean + Σ_k a_k cos(2π k f₀ t) + b_k sin(2π k f₀ t)`` on that window,
which stays exact when the period is not a whole number of samples; the
magnitude spectrum is a Hann-windowed discrete-time Fourier transform scaled
so a sinusoid of amplitude ``A`` reads ``A`` at its frequency, evaluated on
any grid (that is how zoomed views get their resolution).

Whether a line is there at all is judged against the noise around it: the
residual spectrum (what the harmonic fit leaves, Hann-windowed) gives each
frequency a local noise floor, the median of its amplitude within ``±f₀/2``
with the harmonics' own bins left out; a line's SNR is its amplitude over
that floor (:class:`NoiseFloor`).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import scipy.fft

from moldosc.errors import ConfigError
from moldosc.limits import check_memory

__all__ = [
    "Harmonic",
    "HarmonicAnalysis",
    "NoiseFloor",
    "Spectrum",
    "harmonic_analysis",
    "noise_floor",
    "resolvable_orders",
    "spectrum",
    "whole_period_window",
]

#: Harmonics above this share of the Nyquist frequency are not analysed (their fit aliases).
NYQUIST_FRACTION = 0.8

#: Orders fitted and reported by default: the fundamental and harmonics 2…6.
DEFAULT_ORDERS = tuple(range(1, 7))


@dataclasses.dataclass(frozen=True)
class Harmonic:
    """One harmonic ``k f₀``: amplitude [signal unit] and phase [deg] of
    ``A cos(2π k f₀ t + φ)`` on the record's own time axis ``t``."""

    order: int
    frequency_hz: float
    amplitude: float
    phase_deg: float

    def to_dict(self, unit: str = "m") -> dict:
        return {
            "order": self.order,
            "frequency_hz": self.frequency_hz,
            f"amplitude_{unit}": self.amplitude,
            "phase_deg": self.phase_deg,
        }

    @property
    def phasor(self) -> complex:
        return self.amplitude * complex(math.cos(math.radians(self.phase_deg)), math.sin(math.radians(self.phase_deg)))


@dataclasses.dataclass(frozen=True)
class HarmonicAnalysis:
    """Mean, harmonics and distortion of one signal over one window.

    Attributes
    ----------
    fundamental_hz : float
        ``f₀``.
    window_s : tuple of float
        Start and end of the window (whole periods of ``f₀``).
    mean : float
        The signal's mean over the window.
    harmonics : list of Harmonic
        Orders :data:`DEFAULT_ORDERS` unless asked otherwise.
    residual_rms : float
        RMS of what the fit leaves (noise, higher harmonics, transients).
    """

    fundamental_hz: float
    window_s: tuple[float, float]
    mean: float
    harmonics: list[Harmonic]
    residual_rms: float

    def amplitude(self, order: int) -> float:
        return self.harmonic(order).amplitude

    def harmonic(self, order: int) -> Harmonic:
        """The harmonic of ``order``.

        Raises
        ------
        ConfigError
            An order not analysed (a bare KeyError before; the library's refusals are ConfigErrors).
        """
        for h in self.harmonics:
            if h.order == order:
                return h
        raise ConfigError(f"harmonic(): order = {order!r}: not analysed; the analysed orders are "
                          f"{', '.join(str(h.order) for h in self.harmonics) or 'none'}", key="order")

    @property
    def thd(self) -> float:
        """Total harmonic distortion ``√(Σ_{k≥2} A_k²) / A_1`` over the analysed orders."""
        fundamental = self.amplitude(1)
        rest = math.sqrt(sum(h.amplitude**2 for h in self.harmonics if h.order >= 2))
        return rest / fundamental if fundamental > 0 else math.inf


def resolvable_orders(
    t: np.ndarray, fundamental_hz: float, orders: tuple[int, ...] = DEFAULT_ORDERS
) -> tuple[int, ...]:
    """The ``orders`` whose frequency ``k f₀`` lies below :data:`NYQUIST_FRACTION` of the record's
    Nyquist frequency.

    A harmonic at or above half the sample rate is aliased onto a lower
    frequency: a record cannot show it, and a fit would report another line;
    close below it, the window's finite length still folds its lobes back.
    """
    nyquist = 0.5 / float(np.median(np.diff(t)))
    return tuple(k for k in orders if k * fundamental_hz < NYQUIST_FRACTION * nyquist)


def whole_period_window(t: np.ndarray, fundamental_hz: float, periods: int, end: float | None = None) -> np.ndarray:
    """Boolean mask of the samples in the last ``periods`` whole periods up to ``end``.

    Raises
    ------
    ConfigError
        If the record is shorter than ``periods`` periods.
    """
    if not (fundamental_hz > 0 and math.isfinite(fundamental_hz)):
        raise ConfigError(f"fundamental frequency {fundamental_hz} Hz: must be finite and > 0")
    dt = float(np.median(np.diff(t)))
    stop = float(t[-1]) + dt if end is None else end
    start = stop - periods / fundamental_hz
    if start < float(t[0]) - 0.5 * dt:
        raise ConfigError(
            f"the record ({t[-1] - t[0] + dt:.4g} s) is shorter than {periods} periods of "
            f"{fundamental_hz:g} Hz ({periods / fundamental_hz:.4g} s)"
        )
    # Half-open [start, stop) with a half-sample tolerance: an integer number
    # of samples as close as possible to the whole-period span.
    return (t >= start - 0.5 * dt) & (t < stop - 0.5 * dt)


def _windowed(t, x, fundamental_hz, periods, end) -> tuple[np.ndarray, np.ndarray]:
    """The samples of the last ``periods`` whole periods, NaN gaps left out."""
    mask = whole_period_window(t, fundamental_hz, periods, end) & np.isfinite(x)
    return t[mask], x[mask]


def _window_start(t, fundamental_hz, periods, end) -> float:
    """Time of the window's first sample, present or missing (a gap at the start does not move the window)."""
    inside = np.flatnonzero(whole_period_window(t, fundamental_hz, periods, end))
    return float(t[inside[0]]) if inside.size else math.nan


def _enough(usable: int, needed: int, fundamental_hz: float, periods: int) -> None:
    """Refuse a window with fewer than ``needed`` usable samples, naming the arguments that make it (a
    fundamental far above the sampling leaves no sample in its periods; an empty window gave an IndexError)."""
    if usable < needed:
        raise ConfigError(f"only {usable} usable samples in the analysis window of periods = {periods} of "
                          f"fundamental_hz = {fundamental_hz:g} Hz; at least {needed} are needed: a longer "
                          "window or a record with fewer gaps", key="fundamental_hz")


def check_record(t: np.ndarray, **signals: np.ndarray) -> None:
    """Refuse a record the analyses cannot read: signals of another length than the time ``t``, or a time that
    does not increase (a reversed or constant axis), each named with what it is."""
    t = np.asarray(t)
    for name, values in signals.items():
        if np.shape(values) != t.shape:
            raise ConfigError(f"{name} has {np.size(values)} samples but t has {t.size}: a signal has one sample "
                              "at each time", key=name)
    finite = t[np.isfinite(t)]
    back = np.flatnonzero(np.diff(finite) <= 0)
    if t.size < 2 or back.size:
        where = "fewer than 2 times" if t.size < 2 else (
            f"t[{back[0] + 1}] = {finite[back[0] + 1]:.9g} s does not come after the time before it")
        raise ConfigError(f"t: {where}; the times of a record increase strictly", key="t")


def harmonic_analysis(
    t: np.ndarray,
    x: np.ndarray,
    fundamental_hz: float,
    *,
    periods: int = 10,
    end: float | None = None,
    orders: tuple[int, ...] = DEFAULT_ORDERS,
) -> HarmonicAnalysis:
    """Least-squares harmonics of ``x(t)`` over the last ``periods`` whole periods.

    Samples that are NaN are left out of the fit (measured data may have gaps).
    """
    check_record(t, x=x)
    nyquist = 0.5 / float(np.median(np.diff(t)))
    above = sorted(k for k in orders if k * fundamental_hz >= nyquist)
    if above:
        raise ConfigError(f"harmonic {above[0]} of {fundamental_hz:g} Hz ({above[0] * fundamental_hz:g} Hz) is at or "
                          f"above the record's Nyquist frequency {nyquist:g} Hz: it cannot be measured; analyse "
                          f"orders below {nyquist / fundamental_hz:.3g} or record faster", key="orders")
    tw, xw = _windowed(t, x, fundamental_hz, periods, end)
    _enough(tw.size, 2 * len(orders) + 2, fundamental_hz, periods)
    t0 = _window_start(t, fundamental_hz, periods, end)
    w = 2 * math.pi * fundamental_hz * tw
    columns = [np.ones_like(tw)]
    for k in orders:
        columns += [np.cos(k * w), np.sin(k * w)]
    basis = np.column_stack(columns)
    coef, *_ = np.linalg.lstsq(basis, xw, rcond=None)
    residual = xw - basis @ coef
    harmonics = []
    for i, k in enumerate(orders):
        a, b = coef[1 + 2 * i], coef[2 + 2 * i]
        # a cos + b sin = A cos(θ + φ) with A = |a − j b|, φ = arg(a − j b).
        z = complex(a, -b)
        harmonics.append(Harmonic(k, k * fundamental_hz, abs(z), math.degrees(math.atan2(z.imag, z.real))))
    return HarmonicAnalysis(
        fundamental_hz,
        (t0, t0 + periods / fundamental_hz),
        float(coef[0]),
        harmonics,
        float(np.sqrt(np.mean(residual**2))),
    )


@dataclasses.dataclass(frozen=True)
class Spectrum:
    """Amplitude spectrum of one signal: ``amplitude[i]`` at ``frequency_hz[i]``."""

    frequency_hz: np.ndarray
    amplitude: np.ndarray
    window_s: tuple[float, float]

    def peak_in(self, f_lo: float, f_hi: float) -> tuple[float, float]:
        """``(frequency, amplitude)`` of the largest value in ``[f_lo, f_hi]``."""
        sel = (self.frequency_hz >= f_lo) & (self.frequency_hz <= f_hi)
        if not sel.any():
            raise ConfigError(f"no spectrum points in {f_lo:g}…{f_hi:g} Hz")
        i = np.argmax(np.where(sel, self.amplitude, -np.inf))
        return float(self.frequency_hz[i]), float(self.amplitude[i])


def spectrum(
    t: np.ndarray,
    x: np.ndarray,
    fundamental_hz: float,
    *,
    periods: int = 10,
    end: float | None = None,
    frequency_hz: np.ndarray | None = None,
    fmax_hz: float | None = None,
    points_per_bin: int = 8,
) -> Spectrum:
    """Hann-windowed amplitude spectrum over the last ``periods`` whole periods.

    The mean is removed first. By default the grid runs from 0 to ``fmax_hz``
    (default: 8 harmonics) with ``points_per_bin`` points per ``1/T_window``;
    pass ``frequency_hz`` for a zoomed view on any grid.
    """
    check_record(t, x=x)
    tw, xw = _windowed(t, x, fundamental_hz, periods, end)
    _enough(tw.size, 2, fundamental_hz, periods)
    xw = xw - xw.mean()
    window = np.hanning(tw.size + 2)[1:-1]
    span = periods / fundamental_hz
    if frequency_hz is None:
        fmax = fmax_hz if fmax_hz is not None else 8 * fundamental_hz
        points = fmax * span * points_per_bin
        # The grid, the transform's work and the amplitudes: about 32 bytes a point (fmax_hz = 1e300 asked for
        # more points than an array can hold, a ValueError from NumPy).
        check_memory(32.0 * points, f"a spectrum of {points:.3g} points (fmax_hz = {fmax:g} Hz, points_per_bin = "
                     f"{points_per_bin})", "a lower fmax_hz or fewer points_per_bin", key="fmax_hz")
        frequency_hz = np.linspace(0.0, fmax, int(math.ceil(points)) + 1)
    frequency_hz = np.asarray(frequency_hz, dtype=float)
    amplitude = (2.0 / window.sum()) * np.abs(_dtft(tw - tw[0], window * xw, frequency_hz))
    return Spectrum(frequency_hz, amplitude, (float(tw[0]), float(tw[0]) + span))


def _uniform_step(values: np.ndarray, tolerance: float) -> float | None:
    """The step of ``values`` if each lies within ``tolerance`` of a uniform grid, else None."""
    if values.size < 2:
        return None
    step = (values[-1] - values[0]) / (values.size - 1)
    grid = values[0] + step * np.arange(values.size)
    return float(step) if step > 0 and np.max(np.abs(values - grid)) <= tolerance else None


#: Phase [rad] a sample time's distance from the uniform grid may turn the highest frequency by for the chirp-z
#: transform (which takes the grid's times): its amplitudes then stay within 1e-9 of the direct sum's.
CZT_PHASE_TOLERANCE = 1e-9

#: Values of the direct sum's phase matrix at a time (frequencies × samples): 64 MB.
DIRECT_SUM_BLOCK = 4_000_000


def _dtft(tau: np.ndarray, x: np.ndarray, frequency_hz: np.ndarray) -> np.ndarray:
    """``Σ_n x_n exp(−2πj f τ_n)`` at each ``f``: a chirp-z transform (O((N + M) log)) where the samples
    and the frequencies are uniform, the direct sum where a gap or jitter makes the samples uneven."""
    top = float(np.max(np.abs(frequency_hz), initial=0.0))
    jitter = CZT_PHASE_TOLERANCE / (2 * np.pi * top) if top > 0 else math.inf
    dt = _uniform_step(tau, jitter)
    df = _uniform_step(frequency_hz, 1e-9 * float(np.ptp(frequency_hz)) / max(frequency_hz.size - 1, 1))
    if dt is not None and df is not None:
        import scipy.signal  # 0.4 s to import: only where it is used

        return scipy.signal.czt(x, m=frequency_hz.size, w=np.exp(-2j * np.pi * df * dt),
                                a=np.exp(2j * np.pi * frequency_hz[0] * dt))
    out = np.empty(frequency_hz.size, dtype=complex)
    # Blocks of frequencies keep the phase matrix small for long records.
    block = max(1, DIRECT_SUM_BLOCK // max(tau.size, 1))
    for lo in range(0, frequency_hz.size, block):
        out[lo : lo + block] = np.exp(-2j * np.pi * np.outer(frequency_hz[lo : lo + block], tau)) @ x
    return out


#: Bins (``1/T_window``) on each side of a harmonic left out of a noise floor: the Hann main lobe.
FLOOR_EXCLUDED_BINS = 2.0

#: Fewest spectrum points a noise floor is the median of.
FLOOR_MIN_POINTS = 8

#: The floor never goes below this share of the signal's RMS: the analysis's own resolution (a
#: fundamental estimated to ~1e-10 of itself leaves lines that small in noise-free data).
FLOOR_PRECISION = 1e-9


@dataclasses.dataclass(frozen=True)
class NoiseFloor:
    """The residual spectrum of a harmonic fit and the local noise floor it gives.

    Attributes
    ----------
    spectrum : Spectrum
        Hann amplitude spectrum of the residual over the fit's window (a
        sinusoid of amplitude ``A`` reads ``A``).
    fundamental_hz : float
        ``f₀``; bins within :data:`FLOOR_EXCLUDED_BINS` of a multiple of it are
        harmonics, not noise.
    minimum : float
        The floor's lower bound (:data:`FLOOR_PRECISION` × the signal's RMS).
    """

    spectrum: Spectrum
    fundamental_hz: float
    minimum: float

    @property
    def noise_bins(self) -> np.ndarray:
        """Mask of the spectrum points that are neither a harmonic's bins nor below ``f₀/2`` (drift)."""
        f = self.spectrum.frequency_hz
        f0 = self.fundamental_hz
        span = self.spectrum.window_s[1] - self.spectrum.window_s[0]
        nearest = np.maximum(np.rint(f / f0), 1.0) * f0
        return (f >= 0.5 * f0) & (np.abs(f - nearest) > FLOOR_EXCLUDED_BINS / span)

    def at(self, frequency_hz: float) -> float:
        """The median residual amplitude within ``±f₀/2`` of ``frequency_hz`` (harmonic bins left out),
        widened until it holds :data:`FLOOR_MIN_POINTS` points."""
        f = self.spectrum.frequency_hz
        noise = self.noise_bins
        half = 0.5 * self.fundamental_hz
        while True:
            sel = noise & (np.abs(f - frequency_hz) <= half)
            if sel.sum() >= FLOOR_MIN_POINTS or half > f[-1]:
                break
            half *= 2
        if not sel.any():
            return self.minimum
        return max(float(np.median(self.spectrum.amplitude[sel])), self.minimum)

    def snr(self, frequency_hz: float, amplitude: float) -> float:
        """``amplitude`` over the floor at ``frequency_hz``."""
        return amplitude / self.at(frequency_hz)


def noise_floor(t: np.ndarray, x: np.ndarray, analysis: HarmonicAnalysis, *, fmax_hz: float | None = None,
                padding: int = 4) -> NoiseFloor:
    """The residual of ``analysis`` (fitted on ``x(t)``) over its window, as a :class:`NoiseFloor`.

    ``t`` is a uniform grid (NaN samples of ``x`` are missing and count as
    zero residual). A linear trend is removed first, so slow drift does not
    leak into the floor; ``padding`` interpolates the spectrum (FFT length
    ``padding ×`` the window's samples).
    """
    t0, t1 = analysis.window_s
    dt = float(np.median(np.diff(t)))
    inside = (t >= t0 - 0.5 * dt) & (t < t1 - 0.5 * dt)
    tw, xw = t[inside], x[inside]
    present = np.isfinite(xw)
    w = 2 * math.pi * analysis.fundamental_hz * tw
    model = np.full_like(tw, analysis.mean)
    for h in analysis.harmonics:
        z = h.phasor
        model += z.real * np.cos(h.order * w) - z.imag * np.sin(h.order * w)
    residual = np.where(present, xw - model, 0.0)
    if present.sum() >= 2:
        trend = np.polyfit(tw[present] - tw[0], residual[present], 1)
        residual[present] -= np.polyval(trend, tw[present] - tw[0])
    window = np.hanning(tw.size + 2)[1:-1]
    # Zero padding only interpolates the spectrum: pad to a length FFTs are fast at (a window of whole periods
    # often has a large prime factor, which made one transform of a 500 s record take a second).
    n = scipy.fft.next_fast_len(int(padding * tw.size), real=True)
    amplitude = 2.0 * np.abs(np.fft.rfft(window * residual, n)) / max(float(window[present].sum()), 1e-300)
    frequency = np.fft.rfftfreq(n, dt)
    if fmax_hz is not None:
        keep = frequency <= fmax_hz
        frequency, amplitude = frequency[keep], amplitude[keep]
    rms = float(np.sqrt(np.mean(xw[present] ** 2))) if present.any() else 0.0
    return NoiseFloor(Spectrum(frequency, amplitude, analysis.window_s), analysis.fundamental_hz,
                      max(FLOOR_PRECISION * rms, 1e-300))
