"""Diagnosis of measured piston and mold motion (SPEC §6.6–6.7).

From a recording of the piston position and the mold position (or the mold
acceleration): whether there is a periodic oscillation at all, where its
start-up transient ends, the fundamental, the harmonics each signal carries,
their mold/piston amplification, the velocity distortion, whether the beam's
resonance is being excited, which filter frequencies to use and, where the
data allow it, the technical condition.

Method. The input is first checked (:mod:`moldosc.recordings`): a uniform
time axis, plausible values, at most half the samples missing. The
fundamental is the piston's strongest spectral line, refined by maximising
the least-squares fit of a sinusoid. Unless the part to analyse is given,
the start-up transient is found from sliding-window harmonics
(:mod:`moldosc.analysis.steady`) and left out. The harmonics are fitted by
least squares over the largest whole number of periods at the end of the
part analysed, with missing samples (NaN) left out, so gaps, offsets and a
non-integer record length cost nothing. Harmonics above
:data:`NYQUIST_FRACTION` of the Nyquist frequency are not analysed (the
output says so). An acceleration record is turned into position harmonics
by ``X_k = −A_k/(kω)²``. Velocity harmonics are ``kω X_k``; the velocity
shown in the plots is the position differentiated by a Savitzky–Golay filter
(smoothing and derivative in one, as the sources differentiated their
encoder signals).

Evidence. Every line has an SNR: its amplitude over the local noise floor of
the residual spectrum (:class:`moldosc.analysis.harmonics.NoiseFloor`). A
line is *significant* when its SNR is at least :data:`SNR_THRESHOLD`. There
is a periodic oscillation when the fundamental is significant in both the
piston and the mold; a resonance is excited when a harmonic, significant in
both, reaches the mold amplified beyond :data:`RESONANCE_FACTOR` × the
fundamental's ratio and adds :data:`VELOCITY_SHARE` to the mold velocity's
distortion; a filter is recommended at a significant mold harmonic that adds
that much; a free (non-harmonic) line in the mold's residual spectrum, the
resonance's own frequency ringing, is reported when it is significant and
adds that much too. Nothing is claimed below the threshold.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from moldosc.analysis.harmonics import (
    NYQUIST_FRACTION,
    Harmonic,
    HarmonicAnalysis,
    NoiseFloor,
    harmonic_analysis,
    noise_floor,
)
from moldosc.analysis.steady import WINDOW_PERIODS, Settling, settling
from moldosc.errors import ConfigError
from moldosc.limits import announce_long_work, check_memory
from moldosc.recordings import MAX_MISSING, check_oscillation, check_signal, uniform_sampling

__all__ = ["Diagnosis", "FreeLine", "diagnose_signals"]

#: Fewest whole periods a diagnosis accepts: a noise floor between harmonics needs them ≥ 8 bins apart
#: (each harmonic's Hann main lobe takes 2 bins on either side).
MIN_PERIODS = 8

#: Most harmonic orders ``orders`` may ask for.
MAX_ORDERS = 50

#: A line is significant when it stands this many times above the local noise floor (20 dB).
SNR_THRESHOLD = 10.0

#: A harmonic is "amplified by a resonance" when its mold/piston ratio exceeds
#: the fundamental's by this factor.
RESONANCE_FACTOR = 3.0

#: A harmonic (or free line) is worth a filter when it adds this much to the mold velocity's THD.
VELOCITY_SHARE = 0.01

#: Fewest usable samples of a signal.
MIN_USABLE = 16


@dataclasses.dataclass(frozen=True)
class FreeLine:
    """A non-harmonic line of the mold: frequency [Hz], amplitude [m], SNR and velocity share."""

    frequency_hz: float
    amplitude: float
    snr: float
    velocity_share: float

    def to_dict(self) -> dict:
        return {"frequency_hz": self.frequency_hz, "amplitude_m": self.amplitude, "snr": self.snr,
                "velocity_share": self.velocity_share}


@dataclasses.dataclass(frozen=True)
class Diagnosis:
    """What a recording says about the oscillator.

    Attributes
    ----------
    periodic
        Whether the piston and the mold show a significant fundamental; if
        not, ``no_oscillation`` says why and nothing else is claimed.
    fundamental_hz
        Estimated oscillation frequency (the piston's strongest line).
    record_s, span_s, span_from
        The record's time span; the part analysed and how it was chosen
        (``given``: ``start``/``end``; ``settled``: the start-up transient
        left out; ``whole``: no transient found).
    settling
        The evidence of the transient search (None if ``start`` was given).
    periods, window_s
        Whole periods analysed and their time span (the end of ``span_s``).
    sample_rate_hz, missing_fraction, gap_samples
        Sample rate, the share of samples missing in the window (NaN or in
        gaps of the time column) and the gaps' samples in the whole record.
    piston, mold
        Harmonics of the positions (the mold's from its acceleration if
        ``mold_from == "acceleration"``).
    snr
        Per signal, each harmonic's SNR against the local noise floor.
    dropped_orders
        Orders asked for but above :data:`NYQUIST_FRACTION` of the Nyquist frequency.
    amplification
        ``(order, f, |X_m/X_p|)`` per harmonic (NaN where the piston's amplitude is 0).
    velocity_thd
        THD of the piston's and the mold's velocity (from ``kω X_k`` of the
        significant harmonics; NaN, None in JSON, where none is significant).
    resonant_orders
        Significant harmonics amplified beyond :data:`RESONANCE_FACTOR` × the fundamental's ratio.
    free_line
        The largest significant non-harmonic line of the mold that the beam
        amplifies beyond the piston's (a mode ringing), or None.
    piston_line
        The largest significant non-harmonic line of the piston (a second
        oscillation, not a harmonic of f₀, which the harmonics leave out), or None.
    recommended_hz
        Filter frequencies: significant mold harmonics adding ≥ :data:`VELOCITY_SHARE`
        to the mold velocity THD, largest first.
    reference_t
        ``T = X_p/R`` at the fundamental, if a reference was recorded with a significant fundamental.
    """

    source: str
    periodic: bool
    no_oscillation: str | None
    fundamental_hz: float
    record_s: tuple[float, float]
    span_s: tuple[float, float]
    span_from: str
    settling: Settling | None
    periods: int
    window_s: tuple[float, float]
    sample_rate_hz: float
    missing_fraction: float
    gap_samples: int
    piston: HarmonicAnalysis
    mold: HarmonicAnalysis
    mold_from: str
    snr: dict[str, list[float]]
    dropped_orders: list[int]
    amplification: list[tuple[int, float, float]]
    velocity_thd: dict[str, float]
    resonant_orders: list[int]
    free_line: FreeLine | None
    piston_line: FreeLine | None
    recommended_hz: list[float]
    reference_t: complex | None
    signals: dict[str, np.ndarray] = dataclasses.field(repr=False)

    @property
    def resonance_excited(self) -> bool:
        return bool(self.resonant_orders)

    @property
    def transient_s(self) -> float:
        """Length of the start-up transient left out (0 if none or if the span was given)."""
        return self.span_s[0] - self.record_s[0] if self.span_from == "settled" else 0.0

    def significant(self, signal: str, order: int) -> bool:
        """Whether harmonic ``order`` of ``signal`` (``piston``, ``mold``) stands above the threshold."""
        return self.snr[signal][order - 1] >= SNR_THRESHOLD

    def to_dict(self) -> dict:
        """The diagnosis as JSON-ready data (finite numbers or None throughout)."""
        pair = lambda z: None if z is None else [z.real, z.imag]  # noqa: E731
        finite = lambda v: float(v) if math.isfinite(v) else None  # noqa: E731

        def lines(signal: str, analysis: HarmonicAnalysis) -> list[dict]:
            return [h.to_dict() | {"snr": finite(s), "significant": s >= SNR_THRESHOLD}
                    for h, s in zip(analysis.harmonics, self.snr[signal])]

        return {
            "source": self.source,
            "periodic": self.periodic,
            "no_oscillation": self.no_oscillation,
            "snr_threshold": SNR_THRESHOLD,
            "fundamental_hz": self.fundamental_hz,
            "record_s": list(self.record_s),
            "analysed_s": list(self.span_s),
            "span_from": self.span_from,
            "transient_s": self.transient_s,
            "settling": None if self.settling is None else self.settling.to_dict(self.record_s[0]),
            "periods": self.periods,
            "window_s": list(self.window_s),
            "sample_rate_hz": self.sample_rate_hz,
            "missing_fraction": self.missing_fraction,
            "gap_samples": self.gap_samples,
            "mold_from": self.mold_from,
            "piston": lines("piston", self.piston),
            "mold": lines("mold", self.mold),
            "dropped_orders": self.dropped_orders,
            "amplification": [{"order": k, "frequency_hz": f, "ratio": finite(r),
                               "significant": self.significant("piston", k) and self.significant("mold", k)}
                              for k, f, r in self.amplification],
            "velocity_thd": {k: finite(v) for k, v in self.velocity_thd.items()},
            "resonance_excited": self.resonance_excited,
            "resonant_orders": self.resonant_orders,
            "free_line": None if self.free_line is None else self.free_line.to_dict(),
            "piston_line": None if self.piston_line is None else self.piston_line.to_dict(),
            "recommended_filter_hz": self.recommended_hz,
            "T_data_fundamental": pair(self.reference_t),
        }


def _usable(label: str, x: np.ndarray) -> None:
    """A signal over the part analysed: enough samples, not all equal."""
    finite = np.isfinite(x)
    if finite.sum() < MIN_USABLE:
        raise ConfigError(f"{label}: {int(finite.sum())} usable samples (not NaN) in the part analysed; at least "
                          f"{MIN_USABLE} are needed: no usable signal")
    missing = 1.0 - finite.mean()
    if missing > MAX_MISSING:
        raise ConfigError(f"{label}: {100 * missing:.1f} % of the samples in the part analysed are missing (NaN or "
                          f"gaps in the time); at most {100 * MAX_MISSING:g} % may be: no usable signal")
    if np.ptp(x[finite]) == 0:
        raise ConfigError(f"{label}: constant ({x[finite][0]:g}) in the part analysed: no usable signal")


#: A second oscillation of the piston at least this share of the fundamental's amplitude leaves no claim about
#: the harmonics of f₀ (resonance, filters): the fit cannot separate them from it.
SECOND_TONE_SHARE = 0.1

#: Memory the analysis takes beyond the recording, per sample of the record's grid and per harmonic order
#: analysed (the least-squares bases of the whole record, their solver's copies, padded spectra). Measured
#: with `/usr/bin/time -f %M moldosc diagnose` on 10⁶ samples: 490 MB at 2 orders, 678 MB at 6, 1341 MB at 20,
#: less ~100 MB of interpreter and libraries: ~300 B + 47 B per order, given here with ~10 % to spare.
ANALYSIS_BYTES_PER_SAMPLE = 330
ANALYSIS_BYTES_PER_SAMPLE_ORDER = 52

#: Its time on the 2-core development machine, the same way: 8.7 s at 2 orders, 15 s at 6, 45 s at 20.
ANALYSIS_SECONDS_PER_SAMPLE = 4.5e-6
ANALYSIS_SECONDS_PER_SAMPLE_ORDER = 2.0e-6


def estimate_fundamental(t: np.ndarray, x: np.ndarray, orders: int = 1) -> float:
    """The strongest line of ``x`` above two cycles per record, refined by the
    best least-squares fit of a fundamental and its harmonics 2…``orders``
    (harmonics left out of the fit would pull a single sinusoid off its frequency)."""
    # 0.4 s each to import: only where they are used, not by every command that loads the analyses.
    import scipy.fft
    import scipy.optimize
    import scipy.signal

    ok = np.isfinite(x) & np.isfinite(t)
    dt = float(np.median(np.diff(t[ok])))
    grid = np.arange(t[ok][0], t[ok][-1], dt)
    y = np.interp(grid, t[ok], x[ok])
    y = scipy.signal.detrend(y) * np.hanning(y.size)
    n = scipy.fft.next_fast_len(8 * y.size, real=True)  # padding interpolates; a fast length keeps it cheap
    spec = np.abs(np.fft.rfft(y, n))
    f = np.fft.rfftfreq(n, dt)
    spec[f < 2.0 / (grid[-1] - grid[0])] = 0.0  # below two cycles per record: drift, not oscillation
    guess = f[int(np.argmax(spec))]
    if guess <= 0:
        raise ConfigError("no oscillation found in the piston signal")
    ts, xs = t[ok], x[ok]
    trend = ts - ts.mean()

    def misfit(freq: float, order_count: int) -> float:
        w = 2 * np.pi * freq * ts
        columns = [np.ones_like(w), trend]
        for k in range(1, order_count + 1):
            columns += [np.cos(k * w), np.sin(k * w)]
        basis = np.column_stack(columns)
        coef, *_ = np.linalg.lstsq(basis, xs, rcond=None)
        return float(np.sum((xs - basis @ coef) ** 2))

    span = 1.0 / (ts[-1] - ts[0])
    best = scipy.optimize.minimize_scalar(misfit, bounds=(guess - span, guess + span), method="bounded", args=(1,),
                                          options={"xatol": 1e-7 * guess})
    f0 = float(best.x)
    if orders > 1:
        best = scipy.optimize.minimize_scalar(misfit, bounds=(f0 - 0.1 * span, f0 + 0.1 * span), method="bounded",
                                              args=(orders,), options={"xatol": 1e-9 * f0})
        f0 = float(best.x)
    return f0


def savgol_velocity(t: np.ndarray, x: np.ndarray, fundamental_hz: float, orders: int) -> np.ndarray:
    """``dx/dt`` by a cubic Savitzky–Golay filter about 1/8 of the highest
    analysed harmonic's period long (NaN where the position is)."""
    import scipy.signal

    ok = np.isfinite(x)
    dt = float(np.median(np.diff(t)))
    filled = np.interp(t, t[ok], x[ok])
    # At least 5 points for a cubic; at most the record (an odd number of samples).
    window = min(max(5, int(1.0 / (8 * orders * fundamental_hz * dt)) | 1), (t.size - 1) // 2 * 2 + 1)
    v = scipy.signal.savgol_filter(filled, window, 3, deriv=1, delta=dt)
    v[~ok] = np.nan
    return v


def _from_acceleration(acc: HarmonicAnalysis) -> HarmonicAnalysis:
    harmonics = []
    for h in acc.harmonics:
        w = 2 * math.pi * h.frequency_hz
        phase = (h.phase_deg + 180.0 + 180.0) % 360.0 - 180.0
        harmonics.append(Harmonic(h.order, h.frequency_hz, h.amplitude / w**2, phase))
    return HarmonicAnalysis(acc.fundamental_hz, acc.window_s, float("nan"), harmonics, float("nan"))


def _largest_line(floor: NoiseFloor, analysis: HarmonicAnalysis, top_hz: float) -> FreeLine | None:
    """The largest line of a residual between ``f₀/2`` and ``top_hz``, away from the harmonics, if it is
    significant and adds at least :data:`VELOCITY_SHARE` to the velocity (as a harmonic would)."""
    f, amp = floor.spectrum.frequency_hz, floor.spectrum.amplitude
    band = floor.noise_bins & (f > 0.5 * analysis.fundamental_hz) & (f < top_hz)
    if not band.any():
        return None
    i = int(np.argmax(np.where(band, amp, 0.0)))
    snr = floor.snr(float(f[i]), float(amp[i]))
    share = float(f[i] / analysis.fundamental_hz * amp[i] / analysis.amplitude(1))
    if snr < SNR_THRESHOLD or share < VELOCITY_SHARE:
        return None
    return FreeLine(float(f[i]), float(amp[i]), snr, share)


def _free_line(floor: NoiseFloor, analysis: HarmonicAnalysis, top_hz: float, piston: NoiseFloor,
               base_ratio: float) -> FreeLine | None:
    """The mold's :func:`_largest_line`, if it is the beam's own.

    The beam's own: amplified from the piston's residual at that frequency by
    more than :data:`RESONANCE_FACTOR` × the fundamental's ratio, the rule a
    resonant harmonic meets. A line the piston carries as well (harmonics of
    a square reference beyond the fitted orders, folded about the Nyquist
    frequency; a hum in both sensors) passes through the lever, not a mode.
    """
    line = _largest_line(floor, analysis, top_hz)
    if line is None:
        return None
    # What the piston has there: its residual, or its floor where it has no line.
    at_piston = max(float(np.interp(line.frequency_hz, piston.spectrum.frequency_hz, piston.spectrum.amplitude)),
                    piston.at(line.frequency_hz))
    return line if line.amplitude > RESONANCE_FACTOR * base_ratio * at_piston else None


def _span(record: tuple[float, float], start: float | None, end: float | None, dt: float) -> tuple[float, float]:
    """``[start, end)`` checked against the record (defaults: its ends)."""
    r0, r1 = record
    for key, value in (("start", start), ("end", end)):
        if value is not None and not math.isfinite(value):
            raise ConfigError(f"{key} = {value}: must be a finite time in seconds", key=key)
    lo = r0 if start is None else float(start)
    hi = r1 if end is None else float(end)
    spans = f"the recording spans {r0:.6g}–{r1:.6g} s"
    if start is not None and not r0 - 0.5 * dt <= lo < r1:
        raise ConfigError(f"start = {lo:g} s: outside the recording ({spans}); allowed: {r0:.6g} ≤ start < "
                          f"{r1:.6g}", key="start")
    if end is not None and not r0 < hi <= r1 + 0.5 * dt:
        raise ConfigError(f"end = {hi:g} s: outside the recording ({spans}); allowed: {r0:.6g} < end ≤ {r1:.6g}",
                          key="end")
    if hi <= lo:
        raise ConfigError(f"end = {hi:g} s: must come after the start ({lo:g} s)", key="end")
    return lo, hi


def _periods(f0: float, lo: float, hi: float, prefix: str, what: str) -> int:
    held = (hi - lo) * f0
    periods = int(math.floor(held + 1e-9))
    if periods < MIN_PERIODS:
        raise ConfigError(f"{prefix}{what} ({lo:.6g}–{hi:.6g} s) holds {held:.2f} periods of {f0:.4g} Hz (the "
                          f"piston's strongest line); at least {MIN_PERIODS} whole periods are needed")
    return periods


def _snr(floor: NoiseFloor, analysis: HarmonicAnalysis) -> list[float]:
    return [floor.snr(h.frequency_hz, h.amplitude) for h in analysis.harmonics]


def diagnose_signals(t: np.ndarray, piston: np.ndarray, mold: np.ndarray, *, mold_is_acceleration: bool = False,
                     reference: np.ndarray | None = None, orders: int = 6, source: str = "",
                     start: float | None = None, end: float | None = None) -> Diagnosis:
    """Diagnose sampled piston and mold signals (SI units, NaN = missing).

    Parameters
    ----------
    t, piston, mold, reference
        Sample times [s] (uniform, gaps allowed), positions [m] (the mold's
        acceleration [m/s²] if ``mold_is_acceleration``), the reference [m].
    orders
        Harmonic orders 1…``orders`` analysed (those above
        :data:`NYQUIST_FRACTION` of the Nyquist frequency are dropped).
    source
        The recording's name, for messages.
    start, end
        The part to analyse [s]; without ``start`` the start-up transient is
        found and left out.

    Raises
    ------
    ConfigError
        For input the analysis cannot use, in one line saying what is allowed.
    """
    prefix = f"{source}: " if source else ""
    label = lambda name: prefix + name  # noqa: E731
    t, piston, mold = (np.asarray(a, float) for a in (t, piston, mold))
    if not (t.shape == piston.shape == mold.shape) or t.ndim != 1:
        raise ConfigError(f"{label('signals')}: time, piston and mold must be 1-D and equally long (got {t.shape}, "
                          f"{piston.shape}, {mold.shape})")
    if not (isinstance(orders, int | np.integer) and 1 <= orders <= MAX_ORDERS):
        raise ConfigError(f"orders = {orders}: must be a whole number from 1 to {MAX_ORDERS}", key="orders")
    sampling = uniform_sampling(t, label("time"))
    samples = sampling.time.size
    what = f"diagnosing {samples} samples with orders 1…{orders}"
    shorter = "analyse a part of the record (--start/--end) or fewer orders (--orders)"
    check_memory(samples * (ANALYSIS_BYTES_PER_SAMPLE + ANALYSIS_BYTES_PER_SAMPLE_ORDER * orders), what, shorter)
    announce_long_work(samples * (ANALYSIS_SECONDS_PER_SAMPLE + ANALYSIS_SECONDS_PER_SAMPLE_ORDER * orders), what,
                       shorter)
    check_signal(piston, "position", label("piston"))
    check_signal(mold, "acceleration" if mold_is_acceleration else "position", label("mold"))
    if reference is not None:
        reference = np.asarray(reference, float)
        if reference.shape != t.shape:
            raise ConfigError(f"{label('reference')}: {reference.size} samples for {t.size} times")
        check_signal(reference, "position", label("reference"))
        reference = sampling.place(reference)
    tg, dt = sampling.time, sampling.dt
    p, m = sampling.place(piston), sampling.place(mold)
    record = (float(tg[0]), float(tg[-1] + dt))
    lo, hi = _span(record, start, end, dt)
    what = "the part analysed" if start is not None or end is not None else "the record"
    what = what if prefix else what.capitalize()

    def inside(a: float, b: float) -> np.ndarray:
        return (tg >= a - 0.5 * dt) & (tg < b - 0.5 * dt)

    sel = inside(lo, hi)
    _usable(label("piston"), p[sel])
    _usable(label("mold"), m[sel])
    f0 = estimate_fundamental(tg[sel], p[sel])
    nyquist = 0.5 / dt
    limit = NYQUIST_FRACTION * nyquist
    periods = _periods(f0, lo, hi, prefix, what)
    # Is there an oscillation at all? The fundamental against the noise around it, before anything else
    # (the strongest line of noise can lie anywhere, up to the Nyquist frequency).
    probe = harmonic_analysis(tg, p, f0, periods=periods, end=hi, orders=(1,))
    oscillates = _snr(noise_floor(tg, p, probe), probe)[0] >= SNR_THRESHOLD
    if oscillates:
        check_oscillation(f0, dt, label("piston"))
    if oscillates and f0 > limit:
        raise ConfigError(f"{label('piston')}: its strongest line, {f0:.4g} Hz, lies above "
                          f"{100 * NYQUIST_FRACTION:g} % of the Nyquist frequency ({nyquist:.4g} Hz) of the "
                          f"{1 / dt:.6g} Hz sampling; record at least {f0 / (0.5 * NYQUIST_FRACTION):.4g} Hz")
    span_from, found = ("given" if start is not None else "whole"), None
    if oscillates and start is None:
        kept = max(1, min(orders, int(limit // f0)))
        to_position = 1.0 / (2 * math.pi * f0 * np.arange(1, kept + 1)) ** 2
        found = settling(tg, {"piston": p, "mold": m}, f0, kept, lo, hi,
                         {"mold": to_position} if mold_is_acceleration else None)
        if found.start_s > lo:
            lo, span_from = found.start_s, "settled"
            sel = inside(lo, hi)
            if (hi - lo) * f0 < MIN_PERIODS:
                raise ConfigError(f"{prefix}the harmonics keep changing until {lo:.4g} s (windows of "
                                  f"{WINDOW_PERIODS} periods differ beyond the tolerance), leaving "
                                  f"fewer than {MIN_PERIODS} settled periods before {hi:.4g} s; give start (and end) "
                                  "to analyse a part anyway", key="start")
            _usable(label("piston"), p[sel])
            _usable(label("mold"), m[sel])
            what = "the settled part"
    # The fundamental is always fitted (if it is noise above the limit, to say so); harmonics up to the limit.
    order_list = tuple(k for k in range(1, orders + 1) if k == 1 or k * f0 <= limit)
    # The final frequency: over the part analysed, with the harmonics in the fit.
    f0 = estimate_fundamental(tg[sel], p[sel], len(order_list))
    order_list = tuple(k for k in order_list if k == 1 or k * f0 <= limit)
    periods = _periods(f0, lo, hi, prefix, what)
    dropped = list(range(len(order_list) + 1, orders + 1))
    pa = harmonic_analysis(tg, p, f0, periods=periods, end=hi, orders=order_list)
    m_raw = harmonic_analysis(tg, m, f0, periods=periods, end=hi, orders=order_list)
    top = min((len(order_list) + 0.5) * f0, limit)
    floors = {"piston": noise_floor(tg, p, pa, fmax_hz=top + f0), "mold": noise_floor(tg, m, m_raw, fmax_hz=top + f0)}
    snr = {"piston": _snr(floors["piston"], pa), "mold": _snr(floors["mold"], m_raw)}
    ma = _from_acceleration(m_raw) if mold_is_acceleration else m_raw
    window = inside(pa.window_s[0], pa.window_s[1])
    missing = float(np.mean(~np.isfinite(p[window]) | ~np.isfinite(m[window])))
    amplification = [(hp.order, hp.frequency_hz, hm.amplitude / hp.amplitude if hp.amplitude > 0 else math.nan)
                     for hp, hm in zip(pa.harmonics, ma.harmonics)]

    def vel_thd(a: HarmonicAnalysis, name: str) -> float:
        # From the harmonics the data show (SNR ≥ threshold): one below the noise floor is the noise's, not the
        # oscillator's (a tester's record of noise gave "THD 8.58 %" with no harmonic above it). None shown: NaN.
        shown = [h for h in a.harmonics[1:] if snr[name][h.order - 1] >= SNR_THRESHOLD]
        if not shown or not a.harmonics[0].amplitude > 0:
            return math.nan
        return math.sqrt(sum((h.order * h.amplitude) ** 2 for h in shown)) / a.harmonics[0].amplitude

    periodic = snr["piston"][0] >= SNR_THRESHOLD and snr["mold"][0] >= SNR_THRESHOLD
    why = None
    if not periodic:
        name = "piston" if snr["piston"][0] < SNR_THRESHOLD else "mold"
        h = (pa if name == "piston" else m_raw).harmonic(1)
        unit = "m/s²" if name == "mold" and mold_is_acceleration else "m"
        why = (f"the {name}'s {'strongest line' if name == 'piston' else 'line at the piston’s frequency'} "
               f"({h.frequency_hz:.4g} Hz, {h.amplitude:.3g} {unit}) stands {snr[name][0]:.3g}× above the local "
               f"noise floor; a line counts from {SNR_THRESHOLD:g}×")
    sig = lambda name, k: snr[name][k - 1] >= SNR_THRESHOLD  # noqa: E731
    base_ratio = amplification[0][2]
    m1 = ma.harmonics[0].amplitude
    resonant = [k for k, _, r in amplification[1:] if periodic and sig("piston", k) and sig("mold", k)
                and r > RESONANCE_FACTOR * base_ratio and ma.harmonic(k).amplitude * k > VELOCITY_SHARE * m1]
    shares = sorted(((h.order * h.amplitude / m1, h.frequency_hz) for h in ma.harmonics[1:]
                     if periodic and sig("mold", h.order)), reverse=True)
    recommended = [f for share, f in shares if share >= VELOCITY_SHARE]
    free = (None if mold_is_acceleration or not periodic
            else _free_line(floors["mold"], m_raw, top, floors["piston"], base_ratio))
    # A second oscillation the piston makes (another tone of the reference, a hum): not a harmonic of f₀, so
    # the harmonic analysis does not describe it; it is named rather than left in the residual.
    other = _largest_line(floors["piston"], pa, top) if periodic else None
    if other is not None and other.amplitude >= SECOND_TONE_SHARE * pa.amplitude(1):
        # A second oscillation that large leaks into the fitted harmonics of f₀ (they are not orthogonal to it
        # over the window): their amplitudes, ratios and the advice drawn from them describe the mixture. A
        # tester's 4.6 + 6.1 Hz record without harmonics got "recommended: 9.195 Hz".
        resonant, recommended = [], []
    t_data = None
    if periodic and reference is not None and np.isfinite(reference[window]).sum() > MIN_USABLE:
        r = harmonic_analysis(tg, reference, f0, periods=periods, end=hi, orders=(1,))
        if noise_floor(tg, reference, r).snr(f0, r.amplitude(1)) >= SNR_THRESHOLD:
            t_data = pa.harmonic(1).phasor / r.harmonic(1).phasor
    part = inside(lo, hi)
    velocity = {"piston": savgol_velocity(tg[part], p[part], f0, len(order_list))}
    if not mold_is_acceleration:
        velocity["mold"] = savgol_velocity(tg[part], m[part], f0, len(order_list))
    signals = {"time": tg[part], "piston": p[part], "mold": m[part],
               **{f"{k}_velocity": v for k, v in velocity.items()}}
    return Diagnosis(source, periodic, why, f0, record, (lo, hi), span_from, found, periods, pa.window_s, 1.0 / dt,
                     missing, sampling.gap_samples, pa, ma, "acceleration" if mold_is_acceleration else "position",
                     snr, dropped, amplification, {"piston": vel_thd(pa, "piston"), "mold": vel_thd(ma, "mold")},
                     resonant, free, other, recommended, t_data, signals)
