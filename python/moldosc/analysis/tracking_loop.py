"""Exact closed-loop poles of the mold-tracking law's loop, its learning from
the mold included (SPEC §5.2's check extended to the law of SPEC §7).

The law (``crates/moldosc-core/src/control/tracking.rs``) is linear but for
its estimate ``κ = H̃/Ĥ`` of the beam's response over the model's. About the
converged orbit with the model exact (``c = 0``, the demodulated errors ``E``
0, ``κ = 1``) each order linearises, in the law's update order, to

    E_p' = (1 − β) E_p + 2β e^{−ikθ} e_p,     E_m' likewise with e_m
    ζ'   = (1 − β q) ζ + β q ((ρ/H(0)) δM̄ − δX̄),           ζ = ρP δκ
    c'   = (1 − μT) c − μT ζ'

with ``δX̄ = δc − E_p'``, ``δM̄ = −E_m'``, ``β = λT``, ``q = 1/(1 + ε²)``
(``ε`` relative) and ``δgoal = −ρP δκ`` (``κ = H̃/Ĥ``, 1 at the fixed
point). Every state is a phasor in the waveform's rotating frame;
multiplied by ``e^{ikθ}`` they rotate by ``e^{jkωT}`` per sample, a linear
time-invariant system, closed here with the orbit-linearised plant
(piston and mold rows) and the law's internal models.
"""

from __future__ import annotations

import numpy as np

from moldosc.analysis.condition import LinearLoop

#: The law's estimate regularisation, a share of ``|H(0) P_k|`` (``ESTIMATE_FLOOR`` in tracking.rs).
ESTIMATE_FLOOR = 0.1
#: Orders with less intended content than this share of the largest are not learnt (``LEARNT_SHARE``).
LEARNT_SHARE = 0.01

__all__ = ["ESTIMATE_FLOOR", "LEARNT_SHARE", "tracking_poles"]


def _complex_block(w: complex) -> np.ndarray:
    """The real 2 × 2 matrix of multiplication by ``w``."""
    return np.array([[w.real, -w.imag], [w.imag, w.real]])


def tracking_poles(loop: LinearLoop, frequency_hz: float, ratios: list[complex], lever: float,
                   rates: tuple[float, float] | None, learnt: list[bool] | None = None) -> np.ndarray:
    """Closed-loop poles ``s = ln(z)/T`` [1/s], fastest-growing first.

    Parameters
    ----------
    loop
        The plant linearised on its orbit with the mold row (``linear_loop(..., with_mold=True)``) under
        the law's internal models (``with_law_of`` the twin with the same filters).
    frequency_hz
        The reference frequency; order ``k`` rotates at ``k`` times it.
    ratios
        ``ρ_k = H(0)/Ĥ(jkω)`` for ``k = 1 … K``.
    lever
        ``H(0)``.
    rates
        ``(μ, λ)`` [1/s], or None where the mold is not measured (the loop is then the internal models'
        alone: the corrected reference is a feedforward).
    learnt
        Which orders the law learns (``LEARNT_SHARE``); default all.
    """
    a, b, c, d = loop.law
    phi, gamma, piston, period = loop.phi, loop.gamma, loop.output, loop.period
    n_y, n_l = phi.shape[0], a.shape[0]
    orders = [k for k in range(len(ratios)) if learnt is None or learnt[k]] if rates is not None else []
    n = n_y + n_l + 8 * len(orders)
    if rates is not None and loop.mold_output is None:
        raise ValueError("the loop was linearised without the mold's row (linear_loop(..., with_mold=True))")
    base = n_y + n_l
    # e_p = Σ Re c_k − c·Y as a row over the whole state; e_m = −c_m·Y.
    e_p = np.zeros(n)
    e_p[:n_y] = -piston
    for j in range(len(orders)):
        e_p[base + 8 * j + 6] = 1.0
    e_m = np.zeros(n)
    if rates is not None:
        e_m[:n_y] = -np.asarray(loop.mold_output)
    u = np.zeros(n)
    u[n_y:base] = c
    u += d * e_p
    m = np.zeros((n, n))
    m[:n_y, :n_y] = phi
    m[:n_y] += np.outer(gamma, u)
    m[n_y:base, n_y:base] = a
    m[n_y:base] += np.outer(b, e_p)
    if rates is not None:
        mu, lam = rates
        beta, step = lam * period, mu * period
        q = 1.0 / (1.0 + ESTIMATE_FLOOR ** 2)
        for j, k in enumerate(orders):
            i = base + 8 * j
            turn = _complex_block(np.exp(2j * np.pi * (k + 1) * frequency_hz * period))
            rows = {}
            for name, at, signal in (("p", i, e_p), ("m", i + 2, e_m)):
                new = np.zeros((2, n))
                new[:, at:at + 2] = (1 - beta) * np.eye(2)
                new[0] += 2 * beta * signal
                rows[name] = new
            correction = np.zeros((2, n))
            correction[:, i + 6:i + 8] = np.eye(2)
            zeta = np.zeros((2, n))
            zeta[:, i + 4:i + 6] = (1 - beta * q) * np.eye(2)
            zeta += beta * q * (-_complex_block(ratios[k] / lever) @ rows["m"] - correction + rows["p"])
            m[i:i + 2] = turn @ rows["p"]
            m[i + 2:i + 4] = turn @ rows["m"]
            m[i + 4:i + 6] = turn @ zeta
            m[i + 6:i + 8] = turn @ ((1 - step) * correction - step * zeta)
    eig = np.linalg.eigvals(m)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.log(eig.astype(complex)) / period
    return s[np.argsort(-s.real)]
