"""The coupled plant under P and internal-model control: the Nucor testbed case
of SPEC §1 and the physics a simulation must respect."""


import numpy as np
import pytest

from moldosc import _core
from moldosc.analysis.casting import sinusoid_negative_strip_time
from moldosc.beam import FdBeam
from moldosc.errors import SimulationDiverged
from moldosc.simulate import SIGNAL_UNITS, default_duration, simulate


def _order(summary, body, k):
    return getattr(summary, body).position.amplitude(k)


def test_piston_harmonic_is_tiny_and_the_beam_amplifies_it(testbed_case):
    """SPEC §1: ≈0.02–0.05 mm at the piston, amplified 30–40× at the mold."""
    s = testbed_case.plain.summary
    piston, mold = _order(s, "piston", 2), _order(s, "mold", 2)
    assert 0.005e-3 < piston < 0.1e-3, piston
    assert mold > 20 * piston, mold / piston
    assert s.piston.position.harmonic(2).frequency_hz == pytest.approx(9.2)


def test_filter_removes_the_resonant_harmonic_and_keeps_tracking(testbed_case):
    p, f = testbed_case.plain.summary, testbed_case.filtered.summary
    assert _order(f, "piston", 2) < _order(p, "piston", 2) / 20
    assert _order(f, "mold", 2) < _order(p, "mold", 2) / 10
    for body in ("piston", "mold"):
        change = _order(f, body, 1) / _order(p, body, 1) - 1
        assert abs(change) < 0.05, (body, change)
    # The fundamental moves as the linear loop predicts from the filter's phase.
    t = testbed_case.tracking.to_dict()
    assert t["amplitude_change"] == pytest.approx(t["amplitude_change_predicted"], abs=0.005)
    assert t["phase_shift_deg"] == pytest.approx(t["phase_shift_predicted_deg"], abs=0.5)
    assert p.settled and f.settled


def test_filter_restores_the_casting_metrics_of_a_sinusoid(testbed_case):
    """With the harmonic gone, t_N is the closed form of the mold's own stroke;
    with it, the distorted velocity moves t_N far from that value."""
    vc = testbed_case.plant.operation.casting_speed
    f0 = testbed_case.plant.operation.reference_frequency
    for summary, close in ((testbed_case.filtered.summary, True), (testbed_case.plain.summary, False)):
        stroke = 2 * summary.mold.position.amplitude(1)
        expected = sinusoid_negative_strip_time(stroke, f0, vc)
        measured = summary.casting.negative_strip_time
        assert (abs(measured / expected - 1) < 0.01) == close, (measured, expected)


def test_start_is_the_static_equilibrium_holding_the_weight(testbed_case):
    """a (P_A − P_B) + F_b = (m + m_end) g at t = 0, and the mold at its sag."""
    plant = testbed_case.matched
    s = testbed_case.plain.result.signals
    beam = FdBeam(plant.beam, plant.discretization.n, plant.discretization.model)
    moving = plant.servo.piston_mass + beam.piston_end_mass
    net = plant.servo.piston_area * (s["pressure_a"][0] - s["pressure_b"][0])
    assert net + s["beam_force"][0] == pytest.approx(moving * plant.beam.gravity, abs=1e-6 * abs(net))
    assert s["beam_force"][0] == pytest.approx(plant.beam.mold_mass * plant.beam.gravity, rel=2e-3)
    assert s["mold"][0] == pytest.approx(beam.static_sag(s["piston"][0]).mold_m, rel=1e-9)


def _orifice_flow_a(servo, spool, pa):
    """q_A of SPEC §3 written out here (outside the laminar band)."""
    c, d = servo.orifice_coefficient, servo.underlap
    supply = np.maximum(d + spool, 0) * np.sqrt(servo.supply_pressure - pa)
    tank = np.maximum(d - spool, 0) * np.sqrt(pa - servo.tank_pressure)
    return c * (supply - tank)


def test_oil_volume_balance_of_chamber_a(testbed_case):
    """∫ q_A dt = a Δx_p + ∫ V_A(x_p)/β dP_A: valve flow fills the growing
    chamber and compresses its oil (flows recomputed from the recorded spool
    and pressures with the orifice law, integrated by the trapezoidal rule).

    A property of the model's equations, checked on the full model with rk4;
    modal-etd2 keeps it only to its time-step error (6.7e-4 of the gross flow
    at one step per 0.5 ms period, where the spool crosses the underlap kinks)."""
    plant = testbed_case.matched.with_section("operation", controller="p", integrator="rk4")
    servo = plant.servo
    s = simulate(plant, 4.0, matched=True).signals
    sel = s["time"] >= s["time"][-1] - 2.0
    t, xp, pa, spool = s["time"][sel], s["piston"][sel], s["pressure_a"][sel], s["spool"][sel]
    q = _orifice_flow_a(servo, spool, pa)
    np.testing.assert_allclose(q, s["flow_a"][sel], rtol=1e-9, atol=1e-12)
    inflow = np.trapezoid(q, t)
    volume = servo.dead_volume_a + servo.piston_area * (servo.half_stroke + xp)
    stored = servo.piston_area * (xp[-1] - xp[0]) + np.trapezoid(volume / servo.bulk_modulus, pa)
    scale = np.trapezoid(np.abs(q), t)
    assert abs(inflow - stored) < 2e-4 * scale, (inflow, stored, scale)


def test_default_duration_waits_six_time_constants_of_the_resonant_mode(testbed_case):
    plant = testbed_case.matched
    f0 = plant.operation.reference_frequency
    duration = default_duration(plant)
    # The resonant mode (9.2 Hz, ζ ≈ 0.0125) decays with σ ≈ 0.72 /s.
    from moldosc.analysis.modes import modes

    first = modes(FdBeam(plant.beam, plant.discretization.n)).modes[0]
    assert first.damped_frequency_hz == pytest.approx(9.2, rel=2e-3)
    tau = -1 / first.eigenvalue.real
    assert 6 * tau + 20 / f0 <= duration + 1e-6 < 6 * tau + 21 / f0
    assert duration * f0 == pytest.approx(round(duration * f0))
    assert testbed_case.plain.result.duration_s == pytest.approx(duration, abs=1e-3)


def test_recorded_signals_and_their_units(testbed_case):
    s = testbed_case.plain.result.signals
    assert list(s) == _core.Simulation.channels() == list(SIGNAL_UNITS)
    dt = np.diff(s["time"])
    assert np.allclose(dt, 1 / 2000, rtol=1e-9)
    # u = K (e + q), the filter output is zero without filters.
    gain = testbed_case.plain.result.config.operation.gain
    np.testing.assert_allclose(s["command"], gain * (s["reference"] - s["piston"]), rtol=1e-12, atol=1e-15)
    assert not s["filter_output"].any()
    f = testbed_case.filtered.result.signals
    np.testing.assert_allclose(f["command"], gain * (f["reference"] - f["piston"] + f["filter_output"]),
                               rtol=1e-9, atol=1e-15)
    assert np.all(np.abs(s["spool"]) <= testbed_case.matched.servo.spool_limit)


def test_unstable_sampling_stops_with_the_time_and_the_cause(testbed):
    plant = testbed.with_section("operation", control_rate=10.0)
    with pytest.raises(SimulationDiverged, match=r"simulation stopped at t = \d+\.\d+ s: the piston reached the end"):
        simulate(plant, 3.0)


def test_snapshot_restore_round_trip(testbed):
    from moldosc.engine import simulation_of

    sim = simulation_of(testbed.with_section("operation", controller="imc"))
    sim.run(50)
    saved = sim.snapshot()
    first = sim.run(50)
    sim.restore(saved)
    assert sim.time == pytest.approx(saved["time"])
    np.testing.assert_array_equal(sim.run(50), first)
    with pytest.raises(ValueError, match="snapshot"):
        sim.restore({**saved, "state": saved["state"][:-1]})


def test_discrete_filter_is_one_at_its_frequency():
    for f, rate in ((9.2, 2000.0), (13.05, 1000.0), (8.7, 250.0)):
        cont, disc = _core.imc_filter_response(f, 0.1, rate, np.array([f, 0.5 * f]))
        assert abs(disc[0] - 1) < 1e-9 and abs(cont[0] - 1) < 1e-12
        # Away from ω the discrete filter only approximates the continuous one.
        assert abs(disc[1] - cont[1]) < 0.05 * abs(cont[1])


def test_rest_pressures_start_settles_to_the_equilibrium(testbed):
    """SPEC §3: from P_A = P_B = 10.34 MPa the servo must find the weight."""
    plant = testbed.with_section("operation", start="pressures", reference_amplitude=0.0, match_resonance=None)
    settled = simulate(plant, 3.0).signals
    rest = simulate(plant.with_section("operation", start="equilibrium"), 0.01).signals
    for key in ("pressure_a", "pressure_b"):
        assert settled[key][0] == pytest.approx(10.34e6)
        assert settled[key][-1] == pytest.approx(rest[key][0], rel=5e-3)
    assert settled["piston"][-1] == pytest.approx(rest["piston"][0], abs=1e-6)
