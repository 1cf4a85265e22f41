"""The solvers a user would pick instead of moldosc's own, on the same model.

Each peer integrates the full plant right-hand side of the core (the same
equations moldosc integrates) across every control period with the command
held, restarting at each sample as a zero-order hold requires; the control
law runs here in Python, written from its formulas (docs/simulation.md).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import scipy.sparse as sp
from scipy.integrate import solve_ivp

from moldosc import _core
from moldosc.beam import FdBeam
from moldosc.config import PlantConfig

__all__ = ["DiscreteLaw", "PEERS", "external_plant", "run_peer", "tolerances"]


class DiscreteLaw:
    """``u = K Π (1 + R_d,i) e`` with the pre-warped Tustin resonators, in
    direct form I: ``q_k = g (v_k − v_{k−2}) − a₁ q_{k−1} − q_{k−2}``."""

    def __init__(self, gain: float, filters_hz: list[float], zeta: float, rate_hz: float):
        self.gain = gain
        self.sections: list[dict[str, Any]] = []
        for f in filters_hz:
            w, T = 2 * math.pi * f, 1.0 / rate_hz
            c = w / math.tan(w * T / 2)
            self.sections.append({"g": 2 * zeta * w * c / (c * c + w * w), "a1": 2 * (w * w - c * c) / (c * c + w * w),
                                  "v": [0.0, 0.0], "q": [0.0, 0.0]})

    def settle(self, error: float) -> None:
        """Rest state for a constant error (every resonator output 0)."""
        for s in self.sections:
            s["v"], s["q"] = [error, error], [0.0, 0.0]

    def __call__(self, error: float) -> float:
        v = error
        for s in self.sections:
            q = s["g"] * (v - s["v"][1]) - s["a1"] * s["q"][0] - s["q"][1]
            s["v"], s["q"] = [v, s["v"][0]], [q, s["q"][0]]
            v = v + q
        return self.gain * v


def external_plant(plant: PlantConfig) -> _core.Simulation:
    """The full-model plant of ``plant`` with the command set from outside (for its right-hand side)."""
    from moldosc.engine import simulation_of

    return simulation_of(plant.with_section("operation", integrator="rk4"), controller="none")


def tolerances(nq: int, size: int, rtol: float) -> np.ndarray:
    """Absolute tolerances per state kind, scaled with ``rtol``: positions
    around 1 mm, velocities around 0.1 m/s, pressures around 10 MPa."""
    atol = np.full(size, 1e-3 * rtol)
    atol[nq : 2 * nq] = 1e-1 * rtol
    atol[2 * nq + 1] = 1e-1 * rtol
    atol[2 * nq + 2 : 2 * nq + 4] = 1e7 * rtol
    atol[2 * nq + 5] = 1e-1 * rtol
    return atol


def _banded_order(nq: int) -> np.ndarray:
    """A permutation that makes the Jacobian banded: hydraulic states first
    (the piston couples to the first beam unknowns), then each q_i beside q̇_i."""
    order = [2 * nq + k for k in range(6)]
    for i in range(nq):
        order += [i, nq + i]
    return np.array(order)


def _bands(jac: np.ndarray) -> tuple[int, int]:
    rows, cols = np.nonzero(jac)
    return int(np.max(rows - cols, initial=0)), int(np.max(cols - rows, initial=0))


def run_peer(name: str, plant: PlantConfig, x0: np.ndarray, steps: int, rtol: float) -> dict[str, np.ndarray]:
    """Piston and mold position at every sample of ``steps`` control periods."""
    op = plant.operation
    held = external_plant(plant)
    nq = held.beam_dofs
    mold_dof = FdBeam(plant.beam, plant.discretization.n, plant.discretization.model).mold_dof
    law = DiscreteLaw(op.gain, list(op.imc_frequencies) if op.controller == "imc" else [], op.imc_zeta,
                      op.control_rate)
    law.settle(-x0[2 * nq])
    period = 1.0 / op.control_rate
    atol = tolerances(nq, x0.size, rtol)
    jac = held.jacobian(0.0, x0)
    pattern = (np.abs(jac) > 0).astype(float)
    perm = _banded_order(nq)
    inverse = np.argsort(perm)
    lband, uband = _bands(jac[np.ix_(perm, perm)])
    xp, xm = np.empty(steps), np.empty(steps)
    y = x0.copy()
    solver = None
    if name == "cvode":
        from sksundae.cvode import CVODE

        def rhs_perm(t, yp_in, out):
            out[:] = held.rhs(t, yp_in[inverse])[perm]

        solver = CVODE(rhs_perm, rtol=rtol, atol=atol[perm], linsolver="band", lband=lband, uband=uband,
                       max_num_steps=100000)
    for k in range(steps):
        t = k * period
        r = op.reference_amplitude * math.sin(2 * math.pi * op.reference_frequency * t)
        held.set_command(law(r - y[2 * nq]))
        xp[k], xm[k] = y[2 * nq], y[mold_dof]
        if name == "scipy-bdf":
            sol = solve_ivp(lambda t, x: held.rhs(t, x), (t, t + period), y, method="BDF", rtol=rtol, atol=atol,
                            jac_sparsity=sp.csr_matrix(pattern))
            y = sol.y[:, -1]
        elif name == "scipy-lsoda":
            sol = solve_ivp(lambda t, x: held.rhs(t, x[inverse])[perm], (t, t + period), y[perm], method="LSODA",
                            rtol=rtol, atol=atol[perm], lband=lband, uband=uband)
            y = sol.y[:, -1][inverse]
        elif name == "cvode":
            assert solver is not None
            solver.init_step(t, y[perm])
            out = solver.step(t + period, tstop=t + period)
            y = np.asarray(out.y)[inverse] if np.ndim(out.y) == 1 else np.asarray(out.y)[-1][inverse]
        else:
            raise ValueError(f"unknown peer {name!r}")
        if name != "cvode" and not sol.success:
            raise RuntimeError(f"{name} failed at t = {t:.4f} s: {sol.message}")
    return {"piston": xp, "mold": xm}


#: The peers, by their benchmark names.
PEERS = ("scipy-bdf", "scipy-lsoda", "cvode")
