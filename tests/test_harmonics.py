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


def _chirp_record(gap: bool = False):
    from moldosc.analysis.sliding import reference_phase

    t = np.arange(0.0, 30.0, 1 / 2000.0)
    phase = reference_phase(t, [(0.0, 4.6), (8.0, 4.6), (20.0, 9.2)], 4.6)
    x = 3e-3 * np.cos(phase + 0.2) + 2e-5 * np.cos(2 * phase - 1.0) + 1e-6 * np.sin(5 * phase) + 1e-4 * t / 30
    if gap:
        x[5000] = np.nan
    return t, x, phase


def test_sliding_harmonics_read_each_order_of_a_chirp():
    """Amplitudes of orders 1, 2, 5 along a frequency ramp, the others zero, the drift taken by the mean
    and slope columns; the window frequency follows the schedule."""
    from moldosc.analysis.sliding import sliding_harmonics

    t, x, phase = _chirp_record()
    found = sliding_harmonics(t, x, phase)
    expected = np.array([3e-3, 2e-5, 0.0, 0.0, 1e-6, 0.0])
    assert np.max(np.abs(found.amplitude - expected)) < 1e-12 * 3e-3
    ramp = (found.time > 8.5) & (found.time < 19.5)
    assert np.allclose(found.frequency_hz[ramp], 4.6 + 4.6 * (found.time[ramp] - 8) / 12, rtol=1e-3)


def test_sliding_harmonics_from_running_sums_equal_each_windows_least_squares():
    """The one-pass fit against a least squares per window (the path a record with a gap takes)."""
    from moldosc.analysis import sliding

    t, x, phase = _chirp_record()
    fast = sliding.sliding_harmonics(t, x, phase)
    cycles = phase / (2 * np.pi)
    starts = np.arange(cycles[0], cycles[-1] - 4.0, 1.0)
    slow = sliding._window_by_window(t, x, phase, cycles, starts, 6, 4.0)
    assert np.max(np.abs(fast.amplitude - slow.amplitude)) < 1e-12 * 3e-3
    assert np.allclose(fast.time, slow.time, rtol=0, atol=1e-9)
    assert np.allclose(fast.frequency_hz, slow.frequency_hz, rtol=1e-12)
    t, x, phase = _chirp_record(gap=True)
    with_gap = sliding.sliding_harmonics(t, x, phase)
    assert np.max(np.abs(with_gap.amplitude - fast.amplitude)) < 1e-9 * 3e-3


def test_the_spectrum_by_chirp_z_is_the_direct_sum():
    """Uniform samples and grid (the chirp-z transform) against the direct sum the uneven record takes."""
    from moldosc.analysis import harmonics

    t = np.arange(0.0, 6.0, 1 / 5000.0)
    x = 3e-3 * np.cos(2 * np.pi * 4.6 * t + 0.3) + 1e-6 * np.cos(2 * np.pi * 9.2 * t)
    for grid in (np.linspace(0.0, 40.0, 401), np.linspace(4.0, 5.2, 1201)):
        fast = spectrum(t, x, 4.6, periods=10, frequency_hz=grid)
        tw, xw = harmonics._windowed(t, x, 4.6, 10, None)
        window = np.hanning(tw.size + 2)[1:-1]
        direct = np.exp(-2j * np.pi * np.outer(grid, tw - tw[0])) @ (window * (xw - xw.mean()))
        assert np.max(np.abs(fast.amplitude - 2 / window.sum() * np.abs(direct))) < 1e-10 * 3e-3
    assert harmonics._uniform_step(np.array([0.0, 1.0, 2.5]), 1e-9) is None


def test_sliding_harmonics_keep_their_digits_with_an_offset_and_short_windows():
    """A 1e3 offset beside a 3e-3 fundamental, and half-period windows (fitted window by window: the normal
    equations would square their condition), against the per-window least squares."""
    from moldosc.analysis import sliding

    t, x, phase = _chirp_record()
    x = x + 1e3
    cycles = phase / (2 * np.pi)
    for periods in (4.0, 0.5):
        found = sliding.sliding_harmonics(t, x, phase, window_periods=periods)
        starts = np.arange(cycles[0], cycles[-1] - periods, 1.0)
        each = sliding._window_by_window(t, x, phase, cycles, starts, 6, periods)
        # The samples carry ε·1e3 = 1.1e-13 of rounding themselves (the running sums had lost 2.5e-9).
        assert np.max(np.abs(found.amplitude - each.amplitude)) < 4 * np.finfo(float).eps * 1e3, periods


def test_a_record_the_analyses_cannot_read_is_one_line_naming_it():
    """Signals of another length than the time, a constant or reversed time, and a casting speed outside the
    configuration's range ended in bare numpy errors, a ZeroDivisionError, or results with exit 0."""
    import moldosc
    from moldosc.analysis.casting import CASTING_SPEED_RANGE
    from moldosc.config import load_preset

    t = np.arange(0, 4, 5e-4)
    x = 3e-3 * np.sin(2 * np.pi * 4.6 * t)
    v = np.gradient(x, t)
    cases = [(lambda: moldosc.harmonic_analysis(t, x[:-1], 4.6), "x has 7999 samples but t has 8000"),
             (lambda: moldosc.spectrum(t, x[:100], 4.6), "x has 100 samples"),
             (lambda: moldosc.casting_metrics(t, np.ones(3), 4.6, 0.02), "mold_velocity has 3 samples"),
             (lambda: moldosc.harmonic_analysis(np.ones(t.size), x, 4.6), "the times of a record increase"),
             (lambda: moldosc.harmonic_analysis(t[::-1], x, 4.6), "t[1] = 3.999 s does not come after"),
             (lambda: moldosc.casting_metrics(t, v, 4.6, 4.0), "casting_speed = 4 m/s: outside 1e-05 … 1 m/s")]
    for call, words in cases:
        with pytest.raises(moldosc.MoldoscError) as err:
            call()
        assert words in str(err.value) and "\n" not in str(err.value)
    # The analyses' casting speeds are the configuration's.
    plant = load_preset("nucor-testbed")
    low, high = CASTING_SPEED_RANGE
    for inside in (low, high):
        plant.with_section("operation", casting_speed=inside)
    for outside in (0.99 * low, 1.01 * high):
        with pytest.raises(moldosc.ConfigError):
            plant.with_section("operation", casting_speed=outside)
