"""Filter design for real casters (SPEC §5.2–5.4): the technical condition,
several filters in sequence, the modified topology, the fundamental's
internal model and frequency scheduling."""

import json
import math

import numpy as np
import pytest

from moldosc.analysis.condition import check_condition, linear_loop
from moldosc.analysis.harmonics import harmonic_analysis
from moldosc.analysis.sliding import reference_phase, sliding_harmonics
from moldosc.cli import main
from moldosc.design import ConditionViolated, design_filters
from moldosc.engine import simulation_of
from moldosc.errors import ConfigError, SimulationDiverged
from moldosc.prepare import match_resonance
from moldosc.simulate import simulate


@pytest.fixture(scope="module")
def matched(testbed):
    return match_resonance(testbed)[0]


@pytest.fixture(scope="module")
def caster():
    from moldosc.config import load_preset

    return match_resonance(load_preset("nucor-caster"))[0]


def test_condition_json_model_and_probe_agree(capsys):
    assert main(["condition", "nucor-testbed", "--frequency", "9.2", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) >= {"frequency_hz", "T_model", "T_sim", "satisfied"} and out["frequency_hz"] == 9.2
    model, sim = complex(*out["T_model"]), complex(*out["T_sim"])
    # The orbit-averaged linearisation predicts what the probes measure on the running loop.
    assert abs(model - sim) < 0.02 * abs(sim)
    assert out["satisfied"] is True and sim.real > 0
    # The rest-point linearisation is far off: the valve's flow gain doubles
    # inside the underlap, where the loop never stays while oscillating.
    rest = complex(*out["T_model_rest"])
    assert abs(rest - sim) > 0.5


def test_a_loop_holding_a_filter_tracks_exactly_at_its_frequency(matched):
    # The internal model: infinite loop gain at ω, so T(jω) = 1 by model and by probe.
    loop = design_filters(matched.with_section("operation", controller="imc")).plant
    check = check_condition(loop, 9.2)
    assert check.t_model == 1.0 and abs(check.t_sim - 1.0) < 1e-4


def test_probe_is_linear_and_nearly_phase_independent(matched):
    p_loop = matched.with_section("operation", controller="p")
    small = check_condition(p_loop, 9.2).probe
    from moldosc.analysis.condition import probe_response

    large = probe_response(p_loop, 9.2, amplitude=4e-5)
    assert abs(large.t - small.t) < 0.01 * abs(small.t)
    assert abs(small.a) < 0.1 * abs(small.t)


def test_probed_t_at_the_fundamental_matches_the_p_run(testbed_case):
    # x_p/r of the P run itself (harmonic 1) is T at the fundamental.
    t_run = testbed_case.tracking.t_p
    t_probe = check_condition(testbed_case.matched.with_section("operation", controller="p"), 4.6).t_sim
    assert abs(t_probe - t_run) < 0.005


def test_sequential_design_uses_the_loop_with_the_earlier_filters(matched):
    plant = matched.with_section("operation", controller="imc", imc_fundamental=True)
    design = design_filters(plant, simulate=True)
    assert [s.frequency_hz for s in design.stages] == [9.2, 4.6]
    second = design.stages[1].check
    assert "9.2 Hz" in second.loop
    # T of the loop P + 9.2 Hz filter, derived from the P loop's probe by loop
    # algebra, equals a probe of that loop itself.
    first_only = design.plant.with_section("operation", imc_fundamental=False,
                                           imc_phases=design.plant.operation.imc_phases[:1])
    direct = check_condition(first_only, 4.6).t_sim
    assert abs(second.t_sim - direct) < 0.01
    # At the fundamental T is smooth, so the first-order shift −ζωT is close to the exact pole.
    stage = design.stages[1]
    assert stage.pole_near.real == pytest.approx(stage.root_shift.real, rel=0.1)


def test_fundamental_internal_model_tracks_the_stroke_exactly(testbed_case):
    exact = testbed_case.fundamental.summary.piston.position.harmonic(1)
    plain = testbed_case.filtered.summary.piston.position.harmonic(1)
    amplitude = testbed_case.plant.operation.reference_amplitude
    ratio = exact.phasor / (-1j * amplitude)
    assert abs(abs(ratio) - 1) < 1e-4 and abs(math.degrees(np.angle(ratio))) < 0.01
    assert abs(plain.amplitude / amplitude - 1) > 0.01
    # ... and the 9.2 Hz harmonic stays removed.
    assert testbed_case.fundamental.summary.mold.position.amplitude(2) < 0.01 * (
        testbed_case.plain.summary.mold.position.amplitude(2))


def test_plain_filter_where_re_t_is_negative_is_refused_and_is_unstable(matched):
    # The testbed's 6th harmonic, 27.6 Hz, lies beyond the P loop's bandwidth: Re T < 0.
    plant = matched.with_section("operation", controller="imc", imc_frequencies=[27.6])
    with pytest.raises(ConditionViolated, match=r"Re T = -0\.\d+ ≤ 0.*modified topology"):
        simulate(plant, matched=True)
    # Forced through the core, the plain filter loop indeed runs away.
    sim = simulation_of(plant.with_section("operation", imc_phases=[0.0]))
    with pytest.raises(SimulationDiverged, match="end of its stroke"):
        sim.run(round(12.0 / sim.period))


def test_modified_topology_is_stable_and_removes_the_harmonic(matched):
    plant = matched.with_section("operation", controller="imc", imc_frequencies=[27.6], imc_topology="modified")
    result = simulate(plant, matched=True)
    stage = result.design.stages[0]
    t = stage.check.t_model
    assert t.real < 0 and stage.phase_deg == pytest.approx(math.degrees(np.angle(t)))
    # The rotated residue moves the pole by −ζω|T|, real and negative.
    assert stage.root_shift.real == pytest.approx(-0.1 * 2 * math.pi * 27.6 * abs(t))
    assert abs(stage.root_shift.imag) < 1e-9 and stage.pole_max.real < 0
    plain = simulate(matched.with_section("operation", controller="p"), matched=True)
    amp = lambda r, sig: harmonic_analysis(r.signals["time"], r.signals[sig], 4.6, periods=10).amplitude(6)  # noqa: E731
    assert amp(result, "piston") < 1e-3 * amp(plain, "piston")
    # At the mold the floor is the start transient's free decay leaking into
    # the 10-period fit (0.01 µm), not the harmonic.
    assert amp(result, "mold") < 0.05 * amp(plain, "mold")


def test_caster_removes_both_harmonics_in_the_modified_topology(caster):
    result = simulate(caster.with_section("operation", controller="imc"), matched=True)
    plain = simulate(caster.with_section("operation", controller="p"), matched=True)
    assert result.config.operation.imc_topology == "modified"
    assert [s.frequency_hz for s in result.design.stages] == [8.7, 13.05]
    for order in (2, 3):
        for sig in ("piston", "mold"):
            amp = [harmonic_analysis(r.signals["time"], r.signals[sig], 4.35, periods=10).amplitude(order)
                   for r in (plain, result)]
            assert amp[1] < 1e-2 * amp[0], (order, sig, amp)


def test_exact_poles_catch_what_the_first_order_estimate_misses(matched):
    # At 23 Hz Re T > 0, yet the linearised loop with the plain filter has a growing pole.
    plant = matched.with_section("operation", controller="imc", imc_frequencies=[23.0])
    loop = linear_loop(matched.with_section("operation", controller="p"))
    assert loop.closed_loop(23.0)[0].real > 0
    with pytest.raises(ConditionViolated, match="growing pole"):
        design_filters(plant)


def _scheduled(plant, schedule, duration, **op):
    f0 = schedule[0][1]
    config = plant.with_section("operation", reference_frequency=f0, frequency_schedule=schedule, **op)
    result = simulate(config, duration, matched=True)
    s = result.signals
    phase = reference_phase(s["time"], schedule, f0)
    settled = lambda h: h.time > 8.0  # noqa: E731
    velocity = sliding_harmonics(s["time"], s["mold_velocity"], phase)
    position = sliding_harmonics(s["time"], s["mold"], phase)
    m = settled(velocity)
    return velocity.thd[m], position.order(2)[m]


@pytest.mark.parametrize("name, schedule, duration", [
    ("±0.05 Hz steps", [[0, 4.6], [12, 4.6], [12, 4.65], [18, 4.65], [18, 4.6], [24, 4.6], [24, 4.55]], 30.0),
    ("ramp 3.5 → 5 Hz", [[0, 3.5], [12, 3.5], [42, 5.0]], 48.0),
])
def test_scheduled_filters_follow_the_reference_bumplessly(matched, name, schedule, duration):
    f0 = schedule[0][1]
    thd_p, h2_p = _scheduled(matched, schedule, duration, controller="p")
    thd_f, h2_f = _scheduled(matched, schedule, duration, controller="imc", imc_frequencies=[2 * f0])
    thd_fixed, h2_fixed = _scheduled(matched, schedule, duration, controller="imc", imc_frequencies=[2 * f0],
                                     imc_follow_reference=False)
    # Distortion bounded throughout, and no transient above what P alone shows.
    assert thd_f.max() < 0.05 and thd_f.max() < 0.1 * thd_p.max(), name
    assert h2_f.max() < 0.05 * h2_p.max(), name
    # A filter left at its first frequency does worse.
    assert h2_fixed.max() > 2 * h2_f.max(), name


def test_reference_phase_is_the_integral_of_the_schedule():
    schedule = [[0, 4.6], [2, 4.6], [2, 4.65], [3, 5.0]]
    t = np.linspace(0, 4, 40001)
    phase = reference_phase(t, schedule, 4.6)
    f = np.gradient(phase, t) / (2 * np.pi)
    expected = np.interp(t, [0, 2, 2 + 1e-12, 3], [4.6, 4.6, 4.65, 5.0])
    inside = (np.abs(t - 2) > 1e-3) & (np.abs(t - 3) > 1e-3)  # central differences across the kinks
    assert np.max(np.abs(f - expected)[inside]) < 1e-6
    assert np.max(np.abs(np.diff(phase))) < 2 * np.pi * 5.0 * 1e-4 * 1.01  # continuous


def test_schedule_and_phases_are_validated(matched):
    with pytest.raises(ConfigError, match="frequency_schedule starts at 4 Hz but reference_frequency is 4.6 Hz"):
        matched.with_section("operation", frequency_schedule=[[0, 4.0], [1, 5.0]])
    with pytest.raises(ConfigError, match="times must be in increasing order"):
        matched.with_section("operation", frequency_schedule=[[0, 4.6], [2, 5.0], [1, 4.0]])
    with pytest.raises(ConfigError, match="imc_phases has 2 values for 1 filters"):
        matched.with_section("operation", imc_phases=[0.0, 10.0])


def test_a_schedule_beyond_the_designs_range_is_refused_and_would_diverge(caster):
    # The caster's filters, phased at 4.35 Hz, destabilise the 12.4 Hz resonance pole below ≈ 3.9 Hz.
    schedule = [[0, 4.35], [12, 4.35], [42, 3.5]]
    with pytest.raises(ConditionViolated,
                       match=r"cannot follow the reference over its frequencies: at a reference of 3\.\d+ Hz"):
        simulate(caster.with_section("operation", controller="imc", frequency_schedule=schedule), 45.0,
                 matched=True)
    inside = design_filters(caster.with_section("operation", controller="imc",
                                                frequency_schedule=[[0, 4.35], [12, 4.35], [42, 5.0]]))
    assert all(p.real < 0 for _, p in inside.schedule_poles) and len(inside.schedule_poles) == 9
    # What the check predicts: at 3.6 Hz the scaled filters run the piston to its stroke.
    phases = inside.plant.operation.imc_phases
    at = caster.with_section("operation", controller="imc", reference_frequency=3.6, imc_frequencies=[7.2, 10.8],
                             imc_phases=phases)
    sim = simulation_of(at)
    with pytest.raises(SimulationDiverged, match="end of its stroke"):
        sim.run(round(30.0 / sim.period))

