"""The closed-loop response ``T(jω)`` (r → x_p) and the technical condition
of SPEC §5.2, from the model and from a probing simulation.

Closing an internal-model filter around a loop whose closed-loop response
is ``T`` moves its pole to ``jω − ζω e^{−jφ} T(jω)`` (``φ = 0`` for the
sources' filter), so the plain filter is stable iff ``Re T(jω) > 0``.

``T`` is that of the loop the filter will be added to, running its nominal
oscillation. The valve is strongly nonlinear over the stroke (underlap,
square-root orifices), so its linearisation at rest is a poor stand-in: on
the testbed at 9.2 Hz it gives ``T = 1.11 − 0.26j`` where the running loop
has ``0.32 − 0.82j``. The *model* value here is therefore the reduced
plant's Jacobian averaged over one period of the steady orbit (the
describing-function linearisation of the periodic motion), discretised with
the zero-order hold and closed with the exact discrete control law. The
*simulation* value adds a small probe ``ε cos(ωt + ψ)`` to the reference and
fits the piston's difference from the unprobed run at ``ω``. The orbit makes
the loop periodically time-varying, so the response to the probe depends
slightly on its phase ``ψ``: ``Y(ψ) = ε (T e^{jψ} + A e^{−jψ})``. Two probes
(``ψ = 0, −90°``) give both ``T`` and the phase-sensitive part ``A``; the
slow phasor dynamics of the filter are stable iff ``Re T > 0`` and
``|A| < |T|``.
"""

from __future__ import annotations

import cmath
import dataclasses
import math

import numpy as np
import scipy.linalg

from moldosc.analysis.settling import default_duration
from moldosc.config import PlantConfig
from moldosc.engine import simulation_of
from moldosc.errors import ConfigError
from moldosc.tables import MODAL_INTEGRATOR, MODAL_SCHEMES, SCHEMES

__all__ = ["ConditionCheck", "LinearLoop", "ProbeResponse", "check_condition", "linear_loop", "probe_response"]

#: Default probe amplitude [m]: 1/300 of the nominal stroke, linear to 0.1 % there.
PROBE_AMPLITUDE = 1e-5

#: Largest probe, as a share of the reference amplitude: T is the loop linearised about its orbit, so the probe
#: must be small against the orbit (a tester's 10 mm probe on the 3 mm reference gave T = −0.011−0.030j
#: against the model's 0.331−0.825j, and a "VIOLATED" the model does not support).
PROBE_CEILING = 0.1

#: Reference periods the probe fit uses, at the end of the run.
FIT_PERIODS = 10

#: Smallest probe, relative to the half stroke. The probe's response is the difference of two runs, each
#: carrying rounding errors of ~1e-16 of the stroke per step, accumulated over the settling run's steps: at
#: 1e-9 of the stroke they stay below 0.1 % of the response (measured: T to 1e-4 at 1e-14 m on the testbed,
#: 4 % off at 1e-17 m).
PROBE_FLOOR = 1e-9


def _loop_simulation(plant: PlantConfig, probe=None):
    """The loop of ``plant`` on the reduced plant (the linearisation needs it)."""
    model = plant.discretization.model
    if not SCHEMES[model]:
        raise ConfigError(f"discretization.model = {model!r}: the technical condition needs a beam model with a "
                          f"modal reduction ({', '.join(MODAL_SCHEMES)})")
    if plant.operation.timing != "discrete":
        # A continuous law is analysed through its discrete twin at the output rate: the pre-warped
        # resonators agree with it exactly at the filter frequencies.
        plant = plant.with_section("operation", timing="discrete")
    return simulation_of(plant, integrator=MODAL_INTEGRATOR, probe=probe)


def _settle_steps(plant: PlantConfig, period: float) -> int:
    return max(1, round(default_duration(plant) / period))


@dataclasses.dataclass(frozen=True)
class LinearLoop:
    """A linear model of a loop: the plant ``(J, b, c)`` sampled with a
    zero-order hold (``Φ, Γ``) and the exact discrete control law
    ``x⁺ = A x + B e, u = C·x + D e`` (from the core)."""

    plant: PlantConfig
    phi: np.ndarray
    gamma: np.ndarray
    output: np.ndarray
    period: float
    law: tuple[np.ndarray, np.ndarray, np.ndarray, float]
    #: The largest spool travel [m] over the period the Jacobian was averaged on (None: linearised at rest).
    orbit_spool_peak: float | None = None
    #: ``c_m`` with ``δx_m = c_m · δY``, averaged like the Jacobian (the row a law measuring the mold reads).
    mold_output: np.ndarray | None = None

    @staticmethod
    def sampled(jacobian, b, period) -> tuple[np.ndarray, np.ndarray]:
        n = jacobian.shape[0]
        aug = np.zeros((n + 1, n + 1))
        aug[:n, :n] = jacobian * period
        aug[:n, n] = b * period
        e = scipy.linalg.expm(aug)
        return e[:n, :n], e[:n, n]

    def _z(self, frequency_hz) -> np.ndarray:
        return np.exp(2j * np.pi * np.atleast_1d(np.asarray(frequency_hz, float)) * self.period)

    def plant_response(self, frequency_hz) -> np.ndarray:
        """``P(e^{jωT})``: piston per metre of held spool command."""
        eye = np.eye(self.phi.shape[0])
        return np.array([self.output @ np.linalg.solve(z * eye - self.phi, self.gamma) for z in self._z(frequency_hz)])

    def controller_response(self, frequency_hz) -> np.ndarray:
        """``C(e^{jωT})`` (infinite at a filter's own frequency)."""
        a, b, c, d = self.law
        eye = np.eye(a.shape[0])
        out: list[np.ndarray | complex] = []
        for z in self._z(frequency_hz):
            try:
                out.append(d + (c @ np.linalg.solve(z * eye - a, b) if b.size else 0.0))
            except np.linalg.LinAlgError:
                out.append(complex(np.inf))
        return np.array(out, dtype=complex)

    def closed_loop(self, frequency_hz) -> np.ndarray:
        """``T = CP/(1 + CP)`` at ``frequency_hz`` (1 where a filter already sits)."""
        loop = self.controller_response(frequency_hz) * self.plant_response(frequency_hz)
        with np.errstate(invalid="ignore"):
            return np.where(np.isfinite(loop), loop / (1.0 + loop), 1.0 + 0j)

    def with_law_of(self, plant: PlantConfig) -> LinearLoop:
        """The same linear plant under the control law of ``plant``."""
        return dataclasses.replace(self, plant=plant, law=_loop_simulation(plant).controller_state_space())

    def poles(self) -> np.ndarray:
        """Closed-loop poles as ``s = ln(z)/T`` [1/s], fastest-growing first."""
        a, b, c, d = self.law
        phi, gamma, out = self.phi, self.gamma, self.output
        top = np.hstack([phi - d * np.outer(gamma, out), np.outer(gamma, c)])
        bottom = np.hstack([-np.outer(b, out), a])
        z = np.linalg.eigvals(np.vstack([top, bottom]))
        with np.errstate(divide="ignore", invalid="ignore"):  # a pole at z = 0 (a pure delay) is s = -inf
            s = np.log(z.astype(complex)) / self.period
        return s[np.argsort(-s.real)]


def linear_loop(plant: PlantConfig, where: str = "orbit", with_mold: bool = False) -> LinearLoop:
    """Linearise the loop of ``plant``: ``where="orbit"`` averages the
    Jacobian over the last period of its steady oscillation, ``"rest"``
    takes it at the static equilibrium; ``with_mold`` adds the mold's row."""
    sim = _loop_simulation(plant)
    law = sim.controller_state_space()
    if where == "rest":
        jac, b, c = sim.linearization()
        mold = sim.mold_linearization(sim.state, float(sim.snapshot()["command"])) if with_mold else None
    elif where == "orbit":
        sim.run(_settle_steps(plant, sim.period))
        per_period = max(1, round(1.0 / (plant.operation.reference_frequency * sim.period)))
        jac = b = mold = 0.0
        spool = 0.0
        for _ in range(per_period):
            state = sim.state.copy()
            step = sim.step()
            spool = max(spool, abs(step["spool"]))
            j_k, b_k, c = sim.linearization(state, step["command"])
            jac, b = jac + j_k / per_period, b + b_k / per_period
            if with_mold:
                mold = mold + sim.mold_linearization(state, step["command"]) / per_period
    else:
        raise ValueError(f"where = {where!r}: use 'orbit' or 'rest'")
    phi, gamma = LinearLoop.sampled(jac, b, sim.period)
    return LinearLoop(plant, phi, gamma, c, sim.period, law, spool if where == "orbit" else None,
                      np.asarray(mold) if with_mold else None)


@dataclasses.dataclass(frozen=True)
class ProbeResponse:
    """``T`` and the probe-phase-sensitive part ``A`` measured by simulation."""

    frequency_hz: float
    amplitude: float
    t: complex
    #: None where ``T`` was derived from another loop's measurement.
    a: complex | None


def _fit_phasor(t: np.ndarray, y: np.ndarray, f: float, f_ref: float) -> complex:
    """Phasor ``c`` with ``y ≈ Re(c e^{j2πft})`` by least squares, fitted
    together with a mean and the side bands ``f ± k f_ref`` (k ≤ 3) that the
    periodic orbit mixes the probe into."""
    freqs = [f]
    for k in (1, 2, 3):
        for g in (f - k * f_ref, f + k * f_ref):
            if abs(g) > 1e-6 and all(abs(abs(g) - h) > 1e-6 for h in freqs):
                freqs.append(abs(g))
    cols = [np.ones_like(t)]
    for g in freqs:
        cols += [np.cos(2 * np.pi * g * t), np.sin(2 * np.pi * g * t)]
    coef, *_ = np.linalg.lstsq(np.column_stack(cols), y, rcond=None)
    return complex(coef[1], -coef[2])


def _check_probe(plant: PlantConfig, amplitude: float) -> None:
    floor = PROBE_FLOOR * plant.servo.half_stroke
    if not (math.isfinite(amplitude) and amplitude >= floor):
        raise ConfigError(f"probe amplitude {amplitude:g} m: must be at least {floor:.3g} m ({PROBE_FLOOR:g} of the "
                          "half stroke): a smaller response drowns in the rounding errors of the two runs it is the "
                          "difference of", key="probe_amplitude")
    reference = plant.operation.reference_amplitude
    ceiling = PROBE_CEILING * (reference if reference > 0 else plant.servo.half_stroke)
    if amplitude > ceiling:
        raise ConfigError(f"probe amplitude {amplitude:g} m: at most {ceiling:.3g} m ({PROBE_CEILING:g} of the "
                          f"{'reference amplitude' if reference > 0 else 'half stroke'}): the probe measures the loop "
                          "linearised about its orbit, and a larger one drives it out of that linear range",
                          key="probe_amplitude")


def probe_response(plant: PlantConfig, frequency_hz: float, amplitude: float = PROBE_AMPLITUDE) -> ProbeResponse:
    """Measure ``T(jω)`` of the loop ``plant`` runs by probing its reference.

    Three runs of the settling time plus :data:`FIT_PERIODS` periods: without
    probe, with ``ε cos ωt`` and with ``ε sin ωt``. The piston's differences
    from the first are fitted over the last periods.
    """
    _check_probe(plant, amplitude)
    f_ref = plant.operation.reference_frequency
    # The three runs differ only in the probe: one settling time serves all.
    steps = _settle_steps(plant, 1.0 / plant.operation.control_rate)
    traces = []
    for probe in (None, (amplitude, frequency_hz, 0.0), (amplitude, frequency_hz, -90.0)):
        data = _loop_simulation(plant, probe).run(steps)
        traces.append((data[0], data[2]))
    t = traces[0][0]
    window = t >= t[-1] - FIT_PERIODS / f_ref
    y0, y1 = (_fit_phasor(t[window], x[window] - traces[0][1][window], frequency_hz, f_ref) / amplitude
              for _, x in traces[1:])
    # Y(ψ) = T e^{jψ} + A e^{−jψ}: ψ = 0 gives T + A, ψ = −90° gives −jT + jA.
    return ProbeResponse(frequency_hz, amplitude, (y0 + 1j * y1) / 2, (y0 - 1j * y1) / 2)


@dataclasses.dataclass(frozen=True)
class ConditionCheck:
    """The technical condition at one frequency for one loop.

    Attributes
    ----------
    frequency_hz
        Where the filter would go.
    t_model, t_rest
        ``T(jω)`` of the orbit-averaged and of the rest-point linearisation.
    probe
        The simulated ``T`` and ``A`` (None if not asked for).
    loop
        The controller the filter is added to, in words.
    """

    frequency_hz: float
    t_model: complex
    t_rest: complex
    probe: ProbeResponse | None
    loop: str
    zeta: float

    @property
    def t_sim(self) -> complex | None:
        return self.probe.t if self.probe else None

    @property
    def satisfied(self) -> bool:
        """``Re T > 0`` for the model and, if measured, for the simulation
        (with ``|A| < |T|``): the plain filter is stable."""
        ok = self.t_model.real > 0
        if self.probe is not None:
            ok = ok and self.probe.t.real > 0 and (self.probe.a is None or abs(self.probe.a) < abs(self.probe.t))
        return ok

    @property
    def best(self) -> complex:
        """The value a design should use: measured if available, else the model's."""
        return self.t_sim if self.t_sim is not None else self.t_model

    def root_shift(self, phase_rad: float = 0.0) -> complex:
        """Predicted move of the filter's pole, ``−ζω e^{−jφ} T`` [1/s]."""
        return -self.zeta * 2 * math.pi * self.frequency_hz * cmath.exp(-1j * phase_rad) * self.best

    def explanation(self) -> str:
        t = self.best
        shift = self.root_shift()
        if self.satisfied:
            return (f"Re T = {t.real:.4g} > 0: the filter's pole moves by {shift.real:.3g} {shift.imag:+.3g}j 1/s "
                    f"(it settles with τ = {-1 / shift.real:.3g} s), into the left half plane; the plain filter is "
                    "stable")
        return (f"Re T = {t.real:.4g} ≤ 0 (T = {t.real:.4g} {t.imag:+.4g}j, arg T = "
                f"{math.degrees(cmath.phase(t)):.1f}°): the plain filter's pole would move by {shift.real:+.3f} "
                f"{shift.imag:+.3f}j 1/s, into the right half plane, and the loop would go unstable. Use the "
                f"modified topology (operation.imc_topology = \"modified\"), which rotates the filter by arg T so "
                f"the pole moves by −ζω|T| = {-self.zeta * 2 * math.pi * self.frequency_hz * abs(t):.3f} 1/s")

    def to_dict(self) -> dict:
        pair = lambda z: None if z is None else [z.real, z.imag]  # noqa: E731
        return {
            "frequency_hz": self.frequency_hz,
            "T_model": pair(self.t_model),
            "T_sim": pair(self.t_sim),
            "satisfied": self.satisfied,
            "T_model_rest": pair(self.t_rest),
            "A_sim": pair(self.probe.a if self.probe else None),
            "zeta": self.zeta,
            "loop": self.loop,
            "explanation": self.explanation(),
        }


def describe_loop(plant: PlantConfig) -> str:
    op = plant.operation
    if op.controller == "p":
        return f"P (K = {op.gain:g})"
    phases = op.imc_phases or [0.0] * len(op.filter_frequencies)
    parts = ", ".join(f"{f:g} Hz (φ = {p:.1f}°)" for f, p in zip(op.filter_frequencies, phases))
    return f"P (K = {op.gain:g}) + filters at {parts}"


def check_condition(plant: PlantConfig, frequency_hz: float, simulate: bool = True,
                    probe_amplitude: float = PROBE_AMPLITUDE) -> ConditionCheck:
    """``T(jω)`` at ``frequency_hz`` of the loop ``plant`` runs (its
    controller, filters and reference), from the model and, if
    ``simulate``, from probing simulations."""
    if not (math.isfinite(frequency_hz) and 0 < frequency_hz < plant.operation.control_rate / 2):
        raise ConfigError(f"frequency = {frequency_hz} Hz: must be > 0 and below half the control rate "
                          f"({plant.operation.control_rate / 2:g} Hz)", key="frequency")
    lowest = plant.operation.reference_frequency / FIT_PERIODS
    if simulate and frequency_hz < lowest:
        # The probe's response is fitted over the last FIT_PERIODS reference periods: it needs a period in them.
        raise ConfigError(f"frequency = {frequency_hz:g} Hz: a probe must complete a period in the {FIT_PERIODS} "
                          f"reference periods it is measured over: at least {lowest:g} Hz (or --no-simulate)",
                          key="frequency")
    if simulate:
        _check_probe(plant, probe_amplitude)
    try:
        t_model = complex(linear_loop(plant, "orbit").closed_loop(frequency_hz)[0])
        t_rest = complex(linear_loop(plant, "rest").closed_loop(frequency_hz)[0])
    except np.linalg.LinAlgError:
        # e^{jωT} rounds to 1: the piston integrates the valve's flow, a pole of the plant at 0 Hz.
        rate = plant.operation.control_rate
        raise ConfigError(f"frequency = {frequency_hz:g} Hz: indistinguishable from 0 Hz at the {rate:g} Hz control "
                          "rate, where the plant has a pole (the piston integrates the valve's flow): give a "
                          "frequency where a filter could go", key="frequency") from None
    probe = probe_response(plant, frequency_hz, probe_amplitude) if simulate else None
    return ConditionCheck(frequency_hz, t_model, t_rest, probe, describe_loop(plant), plant.operation.imc_zeta)
