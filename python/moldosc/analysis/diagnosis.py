"""Diagnosis of measured piston and mold motion (SPEC §6.6–6.7).

From a recording of the piston position and the mold position (or the mold
acceleration): the fundamental, the harmonics each signal carries, their
mold/piston amplification, the velocity distortion, whether the beam's
resonance is being excited, which filter frequencies to use and, where the
data allow it, the technical condition.

Method. The fundamental is the piston's strongest spectral line, refined by
maximising the least-squares fit of a sinusoid. The harmonics are fitted by
least squares over the largest whole number of periods at the end of the
record, with missing samples (NaN) left out, so gaps, offsets and a
non-integer record length cost nothing. An acceleration record is turned
into position harmonics by ``X_k = −A_k/(kω)²``. Velocity harmonics are
``kω X_k``; the velocity shown in the plots is the position differentiated
by a Savitzky–Golay filter (smoothing and derivative in one, as the sources
differentiated their encoder signals). A resonance is excited when a
harmonic reaches the mold amplified well beyond the lever's ratio at the
fundamental; a free (non-harmonic) line in the mold's residual spectrum
shows the resonance's own frequency.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import scipy.optimize
import scipy.signal

from moldosc.analysis.harmonics import Harmonic, HarmonicAnalysis, harmonic_analysis
from moldosc.errors import ConfigError

__all__ = ["Diagnosis", "diagnose_signals"]

#: Fewest whole periods a diagnosis accepts.
MIN_PERIODS = 4

#: A harmonic is "amplified by a resonance" when its mold/piston ratio exceeds
#: the fundamental's by this factor.
RESONANCE_FACTOR = 3.0

#: A harmonic is worth a filter when it adds this much to the mold velocity's THD.
VELOCITY_SHARE = 0.01


@dataclasses.dataclass(frozen=True)
class Diagnosis:
    """What a recording says about the oscillator.

    Attributes
    ----------
    fundamental_hz
        Estimated oscillation frequency.
    periods, window_s
        Whole periods analysed and their time span.
    sample_rate_hz, missing_fraction
        Median sample rate and the share of samples left out (NaN).
    piston, mold
        Harmonics of the positions (the mold's from its acceleration if
        ``mold_from == "acceleration"``).
    amplification
        ``(order, f, |X_m/X_p|)`` per harmonic.
    velocity_thd
        THD of the piston's and the mold's velocity (from ``kω X_k``).
    resonant_orders
        Harmonics amplified beyond :data:`RESONANCE_FACTOR` × the fundamental's ratio.
    free_line
        ``(f, amplitude)`` of the largest non-harmonic line of the mold, or None.
    recommended_hz
        Filter frequencies: harmonics adding ≥ :data:`VELOCITY_SHARE` to the
        mold velocity THD, largest first.
    reference_t
        ``T = X_p/R`` at the fundamental, if a reference was recorded.
    """

    source: str
    fundamental_hz: float
    periods: int
    window_s: tuple[float, float]
    sample_rate_hz: float
    missing_fraction: float
    piston: HarmonicAnalysis
    mold: HarmonicAnalysis
    mold_from: str
    amplification: list[tuple[int, float, float]]
    velocity_thd: dict[str, float]
    resonant_orders: list[int]
    free_line: tuple[float, float] | None
    recommended_hz: list[float]
    reference_t: complex | None
    signals: dict[str, np.ndarray] = dataclasses.field(repr=False)

    @property
    def resonance_excited(self) -> bool:
        return bool(self.resonant_orders)

    def to_dict(self) -> dict:
        pair = lambda z: None if z is None else [z.real, z.imag]  # noqa: E731
        return {
            "source": self.source,
            "fundamental_hz": self.fundamental_hz,
            "periods": self.periods,
            "window_s": list(self.window_s),
            "sample_rate_hz": self.sample_rate_hz,
            "missing_fraction": self.missing_fraction,
            "mold_from": self.mold_from,
            "piston": [h.to_dict() for h in self.piston.harmonics],
            "mold": [h.to_dict() for h in self.mold.harmonics],
            "amplification": [{"order": k, "frequency_hz": f, "ratio": r} for k, f, r in self.amplification],
            "velocity_thd": self.velocity_thd,
            "resonance_excited": self.resonance_excited,
            "resonant_orders": self.resonant_orders,
            "free_line": None if self.free_line is None else {"frequency_hz": self.free_line[0],
                                                              "amplitude_m": self.free_line[1]},
            "recommended_filter_hz": self.recommended_hz,
            "T_data_fundamental": pair(self.reference_t),
        }


def _usable(name: str, t: np.ndarray, x: np.ndarray) -> None:
    finite = np.isfinite(x)
    if finite.sum() < 16:
        raise ConfigError(f"the {name} signal has {int(finite.sum())} usable samples (not NaN): no usable signal")
    if np.ptp(x[finite]) == 0:
        raise ConfigError(f"the {name} signal is constant ({x[finite][0]:g}): no usable signal")


def estimate_fundamental(t: np.ndarray, x: np.ndarray) -> float:
    """The strongest line of ``x``, refined by the best single-sinusoid fit."""
    ok = np.isfinite(x) & np.isfinite(t)
    dt = float(np.median(np.diff(t[ok])))
    grid = np.arange(t[ok][0], t[ok][-1], dt)
    y = np.interp(grid, t[ok], x[ok])
    y = scipy.signal.detrend(y) * np.hanning(y.size)
    n = 8 * y.size
    spec = np.abs(np.fft.rfft(y, n))
    f = np.fft.rfftfreq(n, dt)
    spec[f < 2.0 / (grid[-1] - grid[0])] = 0.0  # below two cycles per record: drift, not oscillation
    guess = f[int(np.argmax(spec))]
    if guess <= 0:
        raise ConfigError("no oscillation found in the piston signal")

    def misfit(freq):
        w = 2 * np.pi * freq * t[ok]
        basis = np.column_stack([np.ones_like(w), t[ok] - t[ok].mean(), np.cos(w), np.sin(w)])
        coef, *_ = np.linalg.lstsq(basis, x[ok], rcond=None)
        return float(np.sum((x[ok] - basis @ coef) ** 2))

    span = 1.0 / (t[ok][-1] - t[ok][0])
    best = scipy.optimize.minimize_scalar(misfit, bounds=(guess - span, guess + span), method="bounded",
                                          options={"xatol": 1e-7 * guess})
    return float(best.x)


def savgol_velocity(t: np.ndarray, x: np.ndarray, fundamental_hz: float, orders: int) -> np.ndarray:
    """``dx/dt`` by a cubic Savitzky–Golay filter about 1/8 of the highest
    analysed harmonic's period long (NaN where the position is)."""
    ok = np.isfinite(x)
    dt = float(np.median(np.diff(t)))
    filled = np.interp(t, t[ok], x[ok])
    window = max(5, int(1.0 / (8 * orders * fundamental_hz * dt)) | 1)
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


def _free_line(t, x, analysis: HarmonicAnalysis) -> tuple[float, float] | None:
    """Largest line of the mold's residual (harmonics removed) between 0.5 f₀ and the highest harmonic."""
    t0, t1 = analysis.window_s
    sel = (t >= t0) & (t < t1) & np.isfinite(x)
    ts, xs = t[sel], x[sel]
    if ts.size < 64:
        return None
    model = np.full_like(xs, analysis.mean)
    for h in analysis.harmonics:
        model += h.amplitude * np.cos(2 * np.pi * h.frequency_hz * ts + math.radians(h.phase_deg))
    resid = xs - model
    dt = float(np.median(np.diff(ts)))
    grid = np.arange(ts[0], ts[-1], dt)
    y = np.interp(grid, ts, resid)
    window = np.hanning(y.size)
    n = 8 * y.size
    amp = 2 * np.abs(np.fft.rfft(y * window, n)) / window.sum()
    f = np.fft.rfftfreq(n, dt)
    f0 = analysis.fundamental_hz
    top = max(h.frequency_hz for h in analysis.harmonics)
    band = (f > 0.5 * f0) & (f < top)
    # Away from the harmonics (what is left there is fit leakage, not a line).
    bin_hz = 1.0 / (grid[-1] - grid[0])
    band &= np.min(np.abs(f[:, None] - f0 * np.arange(1, len(analysis.harmonics) + 1)), axis=1) > 2 * bin_hz
    if not band.any():
        return None
    i = int(np.argmax(np.where(band, amp, 0.0)))
    noise = float(np.median(amp[band]))
    if amp[i] < 10 * noise:
        return None
    return float(f[i]), float(amp[i])


def diagnose_signals(t: np.ndarray, piston: np.ndarray, mold: np.ndarray, *, mold_is_acceleration: bool = False,
                     reference: np.ndarray | None = None, orders: int = 6, source: str = "") -> Diagnosis:
    """Diagnose sampled piston and mold signals (SI units, NaN = missing)."""
    t, piston, mold = (np.asarray(a, float) for a in (t, piston, mold))
    if not (t.shape == piston.shape == mold.shape) or t.ndim != 1:
        raise ConfigError(f"time, piston and mold must be 1-D and equally long (got {t.shape}, {piston.shape}, "
                          f"{mold.shape})")
    good_t = np.isfinite(t)
    if good_t.sum() < 16 or np.any(np.diff(t[good_t]) <= 0):
        raise ConfigError("the time column must increase strictly (NaN rows aside)")
    t, piston, mold = t[good_t], piston[good_t], mold[good_t]
    if reference is not None:
        reference = np.asarray(reference, float)[good_t]
    _usable("piston", t, piston)
    _usable("mold", t, mold)
    f0 = estimate_fundamental(t, piston)
    dt = float(np.median(np.diff(t)))
    periods = int(math.floor((t[-1] + dt - t[0]) * f0 + 1e-9))
    if periods < MIN_PERIODS:
        raise ConfigError(f"the record holds {(t[-1] + dt - t[0]) * f0:.2f} periods of {f0:.4g} Hz; "
                          f"at least {MIN_PERIODS} whole periods are needed")
    nyquist = 0.5 / dt
    orders = max(1, min(orders, int((0.8 * nyquist) // f0)))
    order_list = tuple(range(1, orders + 1))
    p = harmonic_analysis(t, piston, f0, periods=periods, orders=order_list)
    m_raw = harmonic_analysis(t, mold, f0, periods=periods, orders=order_list)
    m = _from_acceleration(m_raw) if mold_is_acceleration else m_raw
    amplification = [(hp.order, hp.frequency_hz, hm.amplitude / hp.amplitude if hp.amplitude > 0 else math.inf)
                     for hp, hm in zip(p.harmonics, m.harmonics)]

    def vel_thd(a: HarmonicAnalysis) -> float:
        return math.sqrt(sum((h.order * h.amplitude) ** 2 for h in a.harmonics[1:])) / a.harmonics[0].amplitude

    base_ratio = amplification[0][2]
    m1 = m.harmonics[0].amplitude
    resonant = [k for k, _, r in amplification[1:] if r > RESONANCE_FACTOR * base_ratio
                and m.harmonic(k).amplitude * k > VELOCITY_SHARE * m1]
    shares = sorted(((h.order * h.amplitude / m1, h.frequency_hz) for h in m.harmonics[1:]), reverse=True)
    recommended = [f for share, f in shares if share >= VELOCITY_SHARE]
    free = None if mold_is_acceleration else _free_line(t, mold, m)
    t_data = None
    if reference is not None and np.isfinite(reference).sum() > 16:
        r = harmonic_analysis(t, reference, f0, periods=periods, orders=(1,))
        if r.amplitude(1) > 0:
            t_data = p.harmonic(1).phasor / r.harmonic(1).phasor
    velocity = {"piston": savgol_velocity(t, piston, f0, orders)}
    if not mold_is_acceleration:
        velocity["mold"] = savgol_velocity(t, mold, f0, orders)
    signals = {"time": t, "piston": piston, "mold": mold, **{f"{k}_velocity": v for k, v in velocity.items()}}
    missing = float(np.mean(~np.isfinite(piston) | ~np.isfinite(mold)))
    return Diagnosis(source, f0, periods, p.window_s, 1.0 / dt, missing,
                     p, m, "acceleration" if mold_is_acceleration else "position", amplification,
                     {"piston": vel_thd(p), "mold": vel_thd(m)}, resonant, free, recommended, t_data, signals)
