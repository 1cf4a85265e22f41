"""How well the mold follows the intended waveform (SPEC §7, non-sinusoidal
oscillation).

The intended mold motion is the lever's image of the reference,
``x_m* = H(0) (r − r̄)`` (``H(0)`` the beam's static mold per piston
displacement, −1 for a lever pivoted in its middle), so the intended mold
stroke is ``|H(0)| × 2 × reference_amplitude``. The casting metrics of the
intended motion are computed by the same code as the actual ones
(:func:`~moldosc.analysis.casting.casting_metrics`), on the intended
velocity sampled finely; for the skewed waveform they agree with the closed
form :func:`~moldosc.analysis.casting.skewed_negative_strip_time`.
"""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np

from moldosc import _core
from moldosc.analysis.casting import CastingMetrics, casting_metrics
from moldosc.analysis.harmonics import DEFAULT_ORDERS, HarmonicAnalysis, harmonic_analysis, whole_period_window
from moldosc.config import WaveformConfig
from moldosc.errors import ConfigError

__all__ = ["CycleErrors", "WaveformError", "cycle_errors", "intended_casting", "intended_mold", "waveform_error"]

#: Samples per period of the intended motion: t_N to 1e-6 of a period (the crossings are interpolated).
INTENDED_SAMPLES = 4000


def intended_mold(waveform: WaveformConfig, amplitude: float, lever: float, frequency_hz: float,
                  t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Intended mold displacement from rest and velocity at times ``t`` (a constant frequency) [m, m/s]."""
    theta = 2 * math.pi * frequency_hz * np.asarray(t, float)
    w, slope = _core.waveform_values(json.dumps(waveform.to_spec()), theta)
    return lever * amplitude * w, lever * amplitude * 2 * math.pi * frequency_hz * slope


def intended_casting(waveform: WaveformConfig, amplitude: float, lever: float, frequency_hz: float,
                     casting_speed: float, periods: int = 10) -> CastingMetrics:
    """The casting metrics of the intended mold motion."""
    t = np.arange((periods + 2) * INTENDED_SAMPLES) / (INTENDED_SAMPLES * frequency_hz)
    _, v = intended_mold(waveform, amplitude, lever, frequency_hz, t)
    return casting_metrics(t, v, frequency_hz, casting_speed, periods=periods)


@dataclasses.dataclass(frozen=True)
class WaveformError:
    """The mold's departure from the intended waveform over whole periods.

    Attributes
    ----------
    stroke_m : float
        The intended mold stroke (peak to peak) [m].
    rms, peak : float
        RMS and largest ``|x_m − x̄_m − x_m*|`` over the window, as shares of the stroke.
    harmonics : HarmonicAnalysis
        The error's content at the harmonics of the reference frequency.
    """

    stroke_m: float
    rms: float
    peak: float
    harmonics: HarmonicAnalysis

    def to_dict(self) -> dict:
        return {"stroke_m": self.stroke_m, "rms_of_stroke": self.rms, "max_of_stroke": self.peak,
                "harmonics": [h.to_dict("m") for h in self.harmonics.harmonics]}


def waveform_error(t: np.ndarray, mold: np.ndarray, reference: np.ndarray, frequency_hz: float, lever: float,
                   stroke_m: float, *, periods: int = 10, end: float | None = None,
                   orders: tuple[int, ...] = DEFAULT_ORDERS) -> WaveformError:
    """:class:`WaveformError` of a record over its last ``periods`` whole periods (means removed)."""
    if not stroke_m > 0:
        raise ConfigError(f"stroke {stroke_m} m: the waveform error is relative to the intended stroke, which must "
                          "be > 0")
    # One mask for both signals: a gap in either leaves the sample out of both (apart, they would misalign).
    inside = whole_period_window(t, frequency_hz, periods, end) & np.isfinite(mold) & np.isfinite(reference)
    if np.count_nonzero(inside) < 8:
        raise ConfigError(f"only {np.count_nonzero(inside)} usable samples in the waveform error's window")
    mw, rw = mold[inside], reference[inside]
    error = (mw - mw.mean()) - lever * (rw - rw.mean())
    signal = np.full_like(t, np.nan, dtype=float)
    signal[inside] = error
    spectrum = harmonic_analysis(t, signal, frequency_hz, periods=periods, end=end, orders=orders)
    return WaveformError(stroke_m, float(np.sqrt(np.mean(error ** 2)) / stroke_m),
                         float(np.abs(error).max() / stroke_m), spectrum)


@dataclasses.dataclass(frozen=True)
class CycleErrors:
    """The waveform error cycle by cycle (a frequency schedule changes the period).

    Attributes
    ----------
    time : ndarray
        Middle of each whole cycle of the reference's phase [s].
    frequency_hz : ndarray
        Cycles per second over it.
    rms, peak : ndarray
        RMS and largest error within the cycle (means of the cycle removed), shares of the stroke.
    """

    time: np.ndarray
    frequency_hz: np.ndarray
    rms: np.ndarray
    peak: np.ndarray


def cycle_errors(t: np.ndarray, mold: np.ndarray, reference: np.ndarray, phase: np.ndarray, lever: float,
                 stroke_m: float) -> CycleErrors:
    """:class:`CycleErrors` over every whole cycle of ``phase`` (``θ = 2π∫f``, rad) in the record."""
    cycle = np.floor(np.asarray(phase) / (2 * math.pi)).astype(np.int64)
    starts = np.flatnonzero(np.diff(cycle)) + 1
    mids, freqs, rms, peak = [], [], [], []
    for a, b in zip(starts, starts[1:]):
        m, r = mold[a:b], reference[a:b]
        e = (m - m.mean()) - lever * (r - r.mean())
        mids.append(0.5 * (t[a] + t[b - 1]))
        freqs.append((phase[b] - phase[a]) / (2 * math.pi * (t[b] - t[a])))
        rms.append(math.sqrt(float(np.mean(e ** 2))) / stroke_m)
        peak.append(float(np.abs(e).max()) / stroke_m)
    return CycleErrors(np.array(mids), np.array(freqs), np.array(rms), np.array(peak))
