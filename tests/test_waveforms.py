"""The oscillation waveforms (SPEC §7): closed forms, continuity, the harmonic
series, the casting metrics of the intended motion and the refusals."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import scipy.integrate

from moldosc import _core
from moldosc.analysis.casting import sinusoid_negative_strip_time, skewed_negative_strip_time
from moldosc.analysis.waveform import intended_casting
from moldosc.config import WaveformConfig, load_preset
from moldosc.engine import build_spec
from moldosc.errors import ConfigError

SHAPES = {
    "sinusoidal": {"kind": "sinusoidal"},
    "skewed": {"kind": "skewed", "alpha": 0.24},
    "skewed-negative": {"kind": "skewed", "alpha": -0.4},
    "harmonics": {"kind": "harmonics", "terms": [{"order": 1, "amplitude": 1.0, "phase_deg": 0.0},
                                                 {"order": 3, "amplitude": 0.2, "phase_deg": 40.0}]},
    "table": {"kind": "table", "samples": [0.0, 0.9, 1.0, 0.4, -0.3, -1.0, -0.8, -0.2]},
}


def values(spec: dict, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return _core.waveform_values(json.dumps(spec), np.asarray(theta, float))


@pytest.mark.parametrize("name", SHAPES)
def test_every_shape_is_periodic_zero_mean_and_two_peak_to_peak(name):
    theta = np.linspace(0, 2 * np.pi, 200_001)[:-1]
    w, _ = values(SHAPES[name], theta)
    shifted, _ = values(SHAPES[name], theta + 2 * np.pi)
    assert np.max(np.abs(shifted - w)) < 1e-12
    assert abs(w.mean()) < 1e-9
    assert w.max() - w.min() == pytest.approx(2.0, abs=1e-8)
    lo, hi, _ = _core.waveform_extent(json.dumps(SHAPES[name]))
    assert (lo, hi) == pytest.approx((w.min(), w.max()), abs=1e-8)


@pytest.mark.parametrize("name", SHAPES)
def test_position_and_velocity_are_continuous(name):
    """Between phases h apart, w moves by at most max|w'| h and w' by at most max|w''| h: no jump of either,
    dead centres included (where the skewed shape's halves meet)."""
    h = 1e-6
    theta = np.linspace(0, 2 * np.pi, 20_001)
    w0, d0 = values(SHAPES[name], theta)
    w1, d1 = values(SHAPES[name], theta + h)
    assert np.max(np.abs(w1 - w0)) <= np.max(np.abs(d0)) * h * 1.01
    curvature = np.max(np.abs(np.diff(d0) / np.diff(theta)))
    assert np.max(np.abs(d1 - d0)) <= 2 * curvature * h
    # The slope is the derivative of the position (central differences).
    numeric = (values(SHAPES[name], theta + h)[0] - values(SHAPES[name], theta - h)[0]) / (2 * h)
    assert np.max(np.abs(numeric - d0)) < 1e-5


def test_the_skewed_mold_rises_for_one_plus_alpha_halves_of_the_period():
    """Through the lever (x_m = −x_p) the mold rises for T(1+α)/2 and falls for T(1−α)/2."""
    for alpha in (-0.3, 0.0, 0.24, 0.5):
        theta = np.linspace(0, 2 * np.pi, 400_001)[:-1]
        _, slope = values({"kind": "skewed", "alpha": alpha}, theta)
        rising = np.mean(-slope > 0)
        assert rising == pytest.approx((1 + alpha) / 2, abs=1e-4)


def _skewed_sine_coefficient(alpha: float, k: int) -> float:
    """b_k of the piston shape (odd: a sine series), by quadrature of its two closed-form halves."""
    top = math.pi * (1 - alpha) / 2
    rise = lambda th: math.sin(th / (1 - alpha)) * math.sin(k * th)  # noqa: E731
    fall = lambda th: math.cos((th - top) / (1 + alpha)) * math.sin(k * th)  # noqa: E731
    a = scipy.integrate.quad(rise, 0, top, limit=200, epsabs=1e-14)[0]
    b = scipy.integrate.quad(fall, top, math.pi, limit=200, epsabs=1e-14)[0]
    return 2 / math.pi * (a + b)


def test_the_skewed_series_reproduces_the_waveform():
    alpha, orders = 0.24, 200
    spec = {"kind": "skewed", "alpha": alpha}
    p = _core.waveform_harmonics(json.dumps(spec), orders)
    # Against an independent quadrature of the closed form: w = Σ b_k sin kθ = Σ Re(−j b_k e^{jkθ}).
    for k in (1, 2, 3, 5, 11, 40):
        assert p[k] == pytest.approx(-1j * _skewed_sine_coefficient(alpha, k), abs=1e-10)
    theta = np.linspace(0.01, 2 * np.pi, 997)
    series = np.real(sum(p[k] * np.exp(1j * k * theta) for k in range(1, orders + 1)))
    w, _ = values(spec, theta)
    # A jump of curvature: the coefficients fall as k^-3, the tail beyond K as K^-2.
    assert np.max(np.abs(series - w)) < 1e-4
    assert abs(p[0]) < 1e-12


def test_harmonic_and_table_shapes_keep_what_the_user_gave():
    spec = SHAPES["harmonics"]
    p = _core.waveform_harmonics(json.dumps(spec), 4)
    scale = abs(p[1])
    assert abs(p[3]) / scale == pytest.approx(0.2, rel=1e-12)
    assert np.angle(p[3] / -1j) == pytest.approx(math.radians(40.0), abs=1e-12)
    assert abs(p[2]) == 0.0 and abs(p[4]) == 0.0
    table = SHAPES["table"]
    samples = np.array(table["samples"])
    theta = 2 * np.pi * np.arange(samples.size) / samples.size
    w, _ = values(table, theta)
    # The spline passes through the samples, centred and scaled to a peak to peak of 2.
    ratio = (w[1:] - w[0]) / (samples[1:] - samples[0])
    assert np.max(ratio) - np.min(ratio) < 1e-12
    sine = {"kind": "table", "samples": list(np.sin(2 * np.pi * np.arange(64) / 64))}
    theta = np.linspace(0, 2 * np.pi, 1001)
    assert np.max(np.abs(values(sine, theta)[0] - np.sin(theta))) < 1e-5


def test_intended_negative_strip_time_has_the_closed_form():
    stroke, f, vc = 6e-3, 4.6, 0.02
    for alpha in (0.0, 0.1, 0.24, 0.4):
        metrics = intended_casting(WaveformConfig(kind="skewed", alpha=alpha), stroke / 2, -1.0, f, vc)
        assert metrics.negative_strip_time == pytest.approx(skewed_negative_strip_time(stroke, f, vc, alpha),
                                                            rel=1e-6)
        assert metrics.peak_down_velocity == pytest.approx(math.pi * stroke * f / (1 - alpha), rel=1e-6)
        assert metrics.peak_up_velocity == pytest.approx(math.pi * stroke * f / (1 + alpha), rel=1e-6)
    assert skewed_negative_strip_time(stroke, f, vc, 0.0) == sinusoid_negative_strip_time(stroke, f, vc)
    # Skewing the down-stroke shorter shortens the negative strip (the point of the waveform).
    assert skewed_negative_strip_time(stroke, f, vc, 0.24) < 0.8 * sinusoid_negative_strip_time(stroke, f, vc)


def test_negative_strip_distance_of_the_sinusoid():
    """∫(−v − v_c) dt over the strip: s·sqrt(1 − k²) − v_c t_N with k = v_c/(π s f)."""
    stroke, f, vc = 6e-3, 4.6, 0.02
    metrics = intended_casting(WaveformConfig(), stroke / 2, -1.0, f, vc)
    k = vc / (math.pi * stroke * f)
    expected = stroke * math.sqrt(1 - k * k) - vc * sinusoid_negative_strip_time(stroke, f, vc)
    assert metrics.negative_strip_distance == pytest.approx(expected, rel=1e-5)


def test_a_sinusoidal_spec_is_written_as_before():
    """No waveform key for the sinusoid: every spec written before reads and digests the same."""
    spec = build_spec(load_preset("nucor-testbed"))
    assert "waveform" not in spec.data["reference"]
    skewed = load_preset("nucor-testbed").with_section("operation", waveform={"kind": "skewed", "alpha": 0.24})
    assert build_spec(skewed).data["reference"]["waveform"] == {"kind": "skewed", "alpha": 0.24}


@pytest.mark.parametrize(("waveform", "words"), [
    ({"kind": "skewed"}, "waveform.alpha: missing"),
    ({"kind": "skewed", "alpha": 0.99}, "alpha: 0.99: must be within [-0.95, 0.95]"),
    ({"kind": "sinusoidal", "alpha": 0.2}, "waveform.alpha: given, but the sinusoidal waveform has no alpha"),
    ({"kind": "harmonics", "terms": [[1, 1.0, 0.0], [1, 0.5, 0.0]]}, "terms[1].order: 1: must be not the order"),
    ({"kind": "harmonics", "terms": [[0, 1.0, 0.0]]}, "terms[0].order: 0"),
    ({"kind": "harmonics", "terms": [[2, 0.0, 0.0]]}, "all amplitudes 0"),
    ({"kind": "table", "samples": [1.0, 1.0, 1.0, 1.0]}, "samples: a constant"),
    ({"kind": "table", "samples": [1.0, 2.0]}, "samples: 2 values"),
    # A table of 1.5 periods: a jump where it wraps (cos), or a kink (sin: the value meets, the slope does not).
    ({"kind": "table", "samples": list(np.cos(3 * np.pi * np.arange(100) / 100))},
     "samples: a table that jumps by 1.9956 where it wraps (last -0.9956 to first 1.0000"),
    ({"kind": "table", "samples": list(np.sin(3 * np.pi * np.arange(20) / 20))}, "a table that kinks where it wraps"),
    ({"kind": "square"}, "kind"),
])
def test_bad_waveforms_are_refused_by_key(waveform, words):
    with pytest.raises(ConfigError) as err:
        load_preset("nucor-testbed").with_section("operation", waveform=waveform)
    assert words in str(err.value)
    assert "\n" not in str(err.value).strip()


def test_the_sampled_reference_must_carry_its_shape():
    """A harmonic above Nyquist, or a fast half-stroke over fewer than 10 samples, is refused up front."""
    plant = load_preset("nucor-testbed")
    high = plant.with_section("operation", waveform={"kind": "harmonics", "terms": [[1, 1.0, 0.0], [300, 0.1, 0.0]]})
    with pytest.raises(_core.ParameterError, match=r"terms\[1\]\.order.*Nyquist"):
        _core.Simulation(build_spec(high, duration_s=1.0).text)
    slow = plant.with_section("operation", control_rate=200.0, modal_cutoff=100.0,
                              waveform={"kind": "skewed", "alpha": 0.95})
    with pytest.raises(_core.ParameterError, match="fast half-stroke"):
        _core.Simulation(build_spec(slow, duration_s=1.0).text)


def test_a_waveform_reaching_past_the_stroke_is_refused():
    """The table's peak lies further from its mean than half the stroke: the reach uses the shape's extent."""
    spike = {"kind": "table", "samples": [0.0] * 15 + [1.0]}
    with pytest.raises(ConfigError, match="waveform reaches"):
        load_preset("nucor-testbed").with_section("operation", reference_amplitude=10e-3, waveform=spike)


@pytest.mark.parametrize(("waveform", "words"), [
    ({"kind": "skewed", "alpha": "0.2"}, "alpha"),
    ({"kind": "skewed", "alpha": True}, "alpha"),
    ({"kind": "table", "samples": [True, False, True, False]}, "samples"),
    ({"kind": "harmonics", "terms": [[-2, 1.0, 0.0]]}, "terms[0].order: -2: must be a whole number in 1..=1000"),
    ({"kind": "harmonics", "terms": [[2, 1.0, 0.0]]}, "fundamental is 0.000 of its largest harmonic (order 2)"),
    ({"kind": "table", "samples": [0.0, 1.0, 0.0, -1.0] * 2}, "fundamental"),
])
def test_types_and_shapes_without_a_fundamental_are_refused(waveform, words):
    """No string or boolean read as a number, and a shape of period T/k is an oscillation at k f, not at f."""
    with pytest.raises(ConfigError) as err:
        load_preset("nucor-testbed").with_section("operation", waveform=waveform)
    assert words in str(err.value)


def test_a_table_at_the_edge_of_the_floating_point_range_keeps_its_shape():
    big = [0.0, 1.7e308, 0.0, -1.7e308]
    plant = load_preset("nucor-testbed").with_section("operation", waveform={"kind": "table", "samples": big})
    assert plant.operation.waveform.extent() == pytest.approx((-1.0, 1.0), abs=1e-6)
    with pytest.raises(ConfigError, match="tracking_orders"):
        load_preset("nucor-testbed").with_section("operation", tracking_orders=True)


def test_harmonic_amplitudes_at_the_ends_of_the_floating_point_range_keep_their_shape():
    """Only the ratios of the amplitudes matter: 1e308 and 1e-308 give the shape 1 and 0.5 give."""
    shapes = [[[1, a, 0.0], [2, 0.5 * a, 30.0]] for a in (1.0, 1e308, 1e-308)]
    extents = [load_preset("nucor-testbed").with_section(
        "operation", waveform={"kind": "harmonics", "terms": terms}).operation.waveform.extent() for terms in shapes]
    assert extents[1] == pytest.approx(extents[0], rel=1e-12) and extents[2] == pytest.approx(extents[0], rel=1e-12)
