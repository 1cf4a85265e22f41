"""The core's simulation against SciPy's Radau on the same right-hand side.

Radau (implicit, order 5, A-stable) is an independent integrator; it gets the
core's right-hand side and Jacobian and tight tolerances. The discrete case
also re-implements the controller in Python (``DiscreteLaw``), from the
formulas in docs/simulation.md.
"""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from moldosc import _core
from moldosc.beam import FdBeam
from moldosc.benchmarks.peers import DiscreteLaw, external_plant
from moldosc.engine import simulation_of
from moldosc.prepare import match_resonance

#: Agreement asked of the simulation: 1 nm on piston and mold positions.
POSITION_TOL_M = 1e-9


@pytest.fixture(scope="module")
def matched(testbed):
    """The testbed, matched, integrated by rk4 on the full model (what these tests check)."""
    return match_resonance(testbed)[0].with_section("operation", integrator="rk4")


def _tolerances(sim, x0):
    nq = sim.beam_dofs
    atol = np.full(x0.size, 1e-11)  # positions [m], controller states
    atol[nq : 2 * nq] = 1e-8  # beam velocities [m/s, rad/s]
    atol[2 * nq + 1] = 1e-8  # piston velocity
    atol[2 * nq + 2 : 2 * nq + 4] = 1e-4  # pressures [Pa]
    atol[2 * nq + 5] = 1e-8  # spool velocity
    return atol


def _radau(sim, x0, t_span, t_eval, rtol):
    sol = solve_ivp(lambda t, x: sim.rhs(t, x), t_span, x0, method="Radau", t_eval=t_eval, rtol=rtol,
                    atol=_tolerances(sim, x0), jac=lambda t, x: sim.jacobian(t, x))
    assert sol.status == 0, sol.message
    return sol


def _positions(sim, plant, states):
    nq = sim.beam_dofs
    mold_dof = FdBeam(plant.beam, plant.discretization.n, plant.discretization.model).mold_dof
    return states[2 * nq], states[mold_dof]


def _continuous_case(matched, duration, rtol):
    plant = matched.with_section("operation", controller="imc", timing="continuous")
    sim = simulation_of(plant)
    x0 = sim.state.copy()
    data = sim.run(round(duration / sim.period))
    channels = _core.Simulation.channels()
    t = data[channels.index("time")]
    sol = _radau(simulation_of(plant), x0, (0.0, t[-1]), t, rtol)
    xp, xm = _positions(sim, plant, sol.y)
    return (np.abs(xp - data[channels.index("piston")]).max(), np.abs(xm - data[channels.index("mold")]).max())


def test_continuous_loop_agrees_with_radau(matched):
    err_p, err_m = _continuous_case(matched, 0.1, 1e-8)
    assert err_p < POSITION_TOL_M and err_m < POSITION_TOL_M, (err_p, err_m)


@pytest.mark.slow
def test_continuous_loop_agrees_with_radau_over_one_second(matched):
    err_p, err_m = _continuous_case(matched, 1.0, 1e-9)
    assert err_p < POSITION_TOL_M and err_m < POSITION_TOL_M, (err_p, err_m)


@pytest.mark.parametrize("controller", ["p", "imc"])
def test_discrete_loop_agrees_with_radau_and_a_python_controller(matched, controller):
    plant = matched.with_section("operation", controller=controller)
    op = plant.operation
    sim = simulation_of(plant)
    x0 = sim.state.copy()
    steps = 200
    data = sim.run(steps)
    channels = _core.Simulation.channels()
    # The reference: Radau across each hold interval, the command from Python.
    held = external_plant(plant)
    nq = sim.beam_dofs
    law = DiscreteLaw(op.gain, list(op.imc_frequencies) if controller == "imc" else [], op.imc_zeta,
                      op.control_rate)
    law.settle(-x0[2 * nq])  # rest state for the start's constant error (r(0) = 0)
    x, period = x0.copy(), 1.0 / op.control_rate
    xp_ref, xm_ref = [], []
    mold_dof = FdBeam(plant.beam, plant.discretization.n, plant.discretization.model).mold_dof
    for k in range(steps):
        t = k * period
        e = op.reference_amplitude * math.sin(2 * math.pi * op.reference_frequency * t) - x[2 * nq]
        held.set_command(law(e))
        xp_ref.append(x[2 * nq])
        xm_ref.append(x[mold_dof])
        x = _radau(held, x, (t, t + period), None, 1e-9).y[:, -1]
    err_p = np.abs(np.array(xp_ref) - data[channels.index("piston")]).max()
    err_m = np.abs(np.array(xm_ref) - data[channels.index("mold")]).max()
    assert err_p < POSITION_TOL_M and err_m < POSITION_TOL_M, (err_p, err_m)


def test_modal_etd2_agrees_with_rk4_on_the_testbed_case(matched):
    """The default integrator (modal reduction, ETD2) against rk4 on the full
    model: the issue's accuracy target is 1 µm on piston and mold."""
    plant = matched.with_section("operation", controller="imc")
    steps = 4000  # 2 s
    full = simulation_of(plant).run(steps)
    modal = simulation_of(plant.with_section("operation", integrator="modal-etd2")).run(steps)
    channels = _core.Simulation.channels()
    for name in ("piston", "mold"):
        k = channels.index(name)
        assert np.abs(full[k] - modal[k]).max() < 1e-6, name


@pytest.mark.slow
def test_quick_benchmark_prints_every_row():
    from moldosc.benchmarks import run_bench

    result = run_bench(quick=True, repeat=1, progress=lambda fraction, what: None).to_dict()
    solvers = [(r["solver"], r["n"]) for r in result["rows"]]
    assert ("modal-etd2", 35) in solvers and ("rk4", 35) in solvers
    assert {"scipy-bdf", "scipy-lsoda", "cvode"} <= {s for s, _ in solvers}
    for row in result["rows"]:
        assert {"solver", "n", "wall_s", "realtime_factor", "max_err_xm_m", "max_err_xp_m", "peak_mem_mb"} <= set(row)
        if row["solver"] == "modal-etd2":
            assert row["max_err_xm_m"] < 1e-6 and row["max_err_xp_m"] < 1e-6
