"""Harmonic analysis, spectra and casting metrics against signals with known answers."""

import math

import numpy as np
import pytest

from moldosc.analysis.casting import casting_metrics, sinusoid_negative_strip_time
from moldosc.analysis.harmonics import harmonic_analysis, spectrum
from moldosc.errors import ConfigError

F0 = 4.6
RATE = 2000.0  # 434.78 samples per period: not a whole number


def _signal(t, amplitudes, phases_deg, mean=0.0):
    x = np.full_like(t, mean)
    for k, (a, p) in enumerate(zip(amplitudes, phases_deg), start=1):
        x += a * np.cos(2 * np.pi * k * F0 * t + np.radians(p))
    return x


def test_harmonics_of_a_known_signal_with_gaps():
    t = np.arange(0.0, 4.0, 1 / RATE)
    amps, phases = [3e-3, 3e-5, 0, 1e-5, 0, 2e-6], [-90, 40, 0, -120, 0, 10]
    x = _signal(t, amps, phases, mean=-2e-3)
    x[::97] = np.nan  # missing samples
    h = harmonic_analysis(t, x, F0, periods=10)
    assert h.mean == pytest.approx(-2e-3, abs=1e-15)
    for got, a, p in zip(h.harmonics, amps, phases):
        assert got.amplitude == pytest.approx(a, abs=1e-15)
        if a:
            assert got.phase_deg == pytest.approx(p, abs=1e-8)
    assert h.thd == pytest.approx(math.hypot(3e-5, 1e-5, 2e-6) / 3e-3, rel=1e-9)
    assert h.window_s[1] - h.window_s[0] == pytest.approx(10 / F0)


def test_velocity_thd_weights_harmonics_by_their_order():
    t = np.arange(0.0, 4.0, 1 / RATE)
    x = _signal(t, [3e-3, 3e-5], [0, 0])
    v = np.gradient(x, t, edge_order=2)
    hx, hv = harmonic_analysis(t, x, F0), harmonic_analysis(t, v, F0)
    assert hv.thd == pytest.approx(2 * hx.thd, rel=1e-3)


def test_spectrum_reads_the_amplitude_of_each_harmonic():
    t = np.arange(0.0, 4.0, 1 / RATE)
    x = _signal(t, [3e-3, 3e-5], [-90, 0], mean=1.0)
    s = spectrum(t, x, F0, periods=10, points_per_bin=1)
    f1, a1 = s.peak_in(4, 5)
    f2, a2 = s.peak_in(8.5, 10)
    assert (f1, f2) == (pytest.approx(F0), pytest.approx(2 * F0))
    assert a1 == pytest.approx(3e-3, rel=1e-3) and a2 == pytest.approx(3e-5, rel=2e-2)
    zoom = spectrum(t, x, F0, periods=10, frequency_hz=np.linspace(8, 10, 401))
    # Within a tenth of the 0.46 Hz bin: the fundamental's sidelobes lean on the small peak.
    assert zoom.peak_in(8, 10)[0] == pytest.approx(2 * F0, abs=0.046)


def test_too_short_a_record_is_refused():
    t = np.arange(0.0, 1.0, 1 / RATE)
    with pytest.raises(ConfigError, match="shorter than 10 periods"):
        harmonic_analysis(t, np.sin(t), F0)


@pytest.mark.parametrize("stroke_mm, vc_m_min", [(6.0, 1.2), (8.0, 1.8), (3.0, 0.9)])
def test_negative_strip_time_of_a_sinusoid_matches_the_closed_form(stroke_mm, vc_m_min):
    """SPEC §6.8: t_N = arccos(v_c/(π s f))/(π f) for a sinusoid of stroke s."""
    t = np.arange(0.0, 5.0, 1 / 20000)
    s, vc = stroke_mm * 1e-3, vc_m_min / 60
    v = math.pi * s * F0 * np.cos(2 * math.pi * F0 * t + 0.7)
    m = casting_metrics(t, v, F0, vc)
    expected = sinusoid_negative_strip_time(s, F0, vc)
    assert m.negative_strip_time == pytest.approx(expected, rel=1e-6)
    assert m.positive_strip_time == pytest.approx(1 / F0 - expected, rel=1e-6)
    assert m.negative_strip_ratio == pytest.approx(expected * F0, rel=1e-6)
    assert m.mark_pitch == pytest.approx(vc / F0)
    d = m.to_dict()
    assert d["cycles"] == 10 and d["split_cycles"] == 0 and d["negative_strip_time_spread_s"] < 1e-6


def test_a_distorted_velocity_splits_the_negative_strip():
    """A strong second harmonic puts a bump into the downstroke: two negative
    strip intervals per cycle, the distortion SPEC §6.8 asks to report."""
    t = np.arange(0.0, 5.0, 1 / 20000)
    w = 2 * math.pi * F0
    v = 0.1 * np.cos(w * t) + 0.09 * np.cos(2 * w * t)
    m = casting_metrics(t, v, F0, 0.02)
    assert list(m.intervals_per_cycle) == [2] * 10
    assert m.to_dict()["split_cycles"] == 10
