"""Design of the internal-model filters, one at a time (SPEC §5.2–5.3).

The filters are cascaded, ``u = K e · Π G_i`` with ``G_i = 1/(1 − F_i)``
(product form, ``docs/filters.md``). They are designed in the order of
``operation.filter_frequencies`` (the harmonics as listed, then the
fundamental if ``imc_fundamental``): filter ``i`` is checked against the loop
that already contains filters ``0 … i−1``, because adding ``G_i`` to that loop
gives ``1 + T_{i−1} R_i = 0`` with ``T_{i−1}`` that loop's closed-loop response.

``T_{i−1}`` follows from the P loop's ``T_P`` at the same frequency by loop
algebra, ``L = T_P/(1 − T_P)``, ``T_{i−1} = L G/(1 + L G)`` with
``G = Π_{j<i} G_j(e^{jω_iT})`` the earlier filters' exact discrete factor, so
only the P loop is linearised and probed: an intermediate loop need not be
stable on its own (on the Nucor caster the 8.7 Hz filter alone destabilises
the 12.2 Hz resonance pole, which the 13.05 Hz filter then damps again).

- ``imc_topology = "plain"``: ``φ_i = 0``; a filter where ``Re T_{i−1} ≤ 0``
  is refused (:class:`ConditionViolated`), with the suggestion of the
  modified topology.
- ``imc_topology = "modified"``: ``φ_i = arg T_{i−1}(jω_i)``, so the pole
  moves by ``−ζω_i |T_{i−1}|``.

``−ζω T`` is a first-order estimate, good while ``ζω`` is small against the
distance over which ``T`` changes. Near a lightly damped loop pole (the
beam's resonance) or at high harmonics it can be wrong either way, so the
design is also checked exactly: the closed-loop poles of the
orbit-linearised plant under the law up to each filter
(:meth:`~moldosc.analysis.condition.LinearLoop.poles`), reported per stage;
the complete design is refused if one of its poles grows.

Phases given in ``operation.imc_phases`` are used as they are (a design made
on the plant itself); the checks still apply.

With a ``frequency_schedule`` the filters follow the reference with the
phases designed at its initial frequency, so the exact check is repeated
over the schedule's range (:data:`SCHEDULE_POINTS` reference frequencies,
each with the P loop linearised along its own orbit).
"""

from __future__ import annotations

import cmath
import dataclasses
import json
import math

import numpy as np

from moldosc import _core
from moldosc.analysis.condition import ConditionCheck, ProbeResponse, describe_loop, linear_loop, probe_response
from moldosc.analysis.tracking_loop import LEARNT_SHARE, tracking_poles
from moldosc.beam import lever_ratio, tracking_response
from moldosc.config import TRACKING_CONTROLLER, PlantConfig
from moldosc.errors import ConfigError

__all__ = ["ConditionViolated", "FilterDesign", "FilterStage", "design_filters"]


#: Fewest reference frequencies at which a scheduled design is checked.
SCHEDULE_POINTS = 9
#: Largest ratio between neighbouring frequencies checked: a loop pole crossing into the right half plane does so
#: over a band of a few per cent (the testbed's mold-tracking loop: stable to 5.2 Hz, unstable from 5.3 Hz), which
#: nine points across 4.6 … 30 Hz jumped over.
SCHEDULE_STEP = 1.02
#: Most frequencies checked (a schedule over ×50 in frequency).
SCHEDULE_MOST_POINTS = 200


def schedule_frequencies(lo: float, hi: float) -> list[float]:
    """The reference frequencies [Hz] a design is checked at across ``lo … hi``: at least
    :data:`SCHEDULE_POINTS`, none further apart than :data:`SCHEDULE_STEP`."""
    count = max(SCHEDULE_POINTS, math.ceil(math.log(hi / lo) / math.log(SCHEDULE_STEP)) + 1)
    if count > SCHEDULE_MOST_POINTS:
        raise ConditionViolated(f"a frequency schedule over {lo:g} … {hi:g} Hz (×{hi / lo:.3g}): the design is checked "
                                f"every {100 * (SCHEDULE_STEP - 1):g} %, at most {SCHEDULE_MOST_POINTS} frequencies, "
                                "and one design does not hold over so wide a range; narrow the schedule")
    return [float(f) for f in np.geomspace(lo, hi, count)]


class ConditionViolated(ConfigError):
    """A filter whose loop fails the technical condition."""


@dataclasses.dataclass(frozen=True)
class FilterStage:
    """One filter of the design and the loop it was checked against.

    Attributes
    ----------
    check
        ``T`` at the filter's frequency of the loop with the earlier filters.
    phase_deg
        Compensation phase φ of this filter (0 for the plain topology).
    pole_near, pole_max
        Exact closed-loop poles [1/s] of the linearised loop with the filters
        up to this one: the one nearest ``jω`` and the fastest-growing one.
    """

    check: ConditionCheck
    phase_deg: float
    pole_near: complex
    pole_max: complex

    @property
    def frequency_hz(self) -> float:
        return self.check.frequency_hz

    @property
    def root_shift(self) -> complex:
        """First-order estimate of this filter's pole shift [1/s]."""
        return self.check.root_shift(math.radians(self.phase_deg))

    def to_dict(self) -> dict:
        pair = lambda z: [z.real, z.imag]  # noqa: E731
        return self.check.to_dict() | {"phase_deg": self.phase_deg, "root_shift": pair(self.root_shift),
                                       "pole_near": pair(self.pole_near), "pole_max": pair(self.pole_max)}


@dataclasses.dataclass(frozen=True)
class FilterDesign:
    """The designed plant (``operation.imc_phases`` filled in) and its stages."""

    plant: PlantConfig
    topology: str
    stages: list[FilterStage]
    #: ``(reference frequency [Hz], fastest exact pole [1/s])`` over a frequency schedule's range.
    schedule_poles: list[tuple[float, complex]] = dataclasses.field(default_factory=list)
    #: The mold-tracking law's loop with its learning: ``(reference frequency [Hz], least damped exact pole
    #: [1/s])`` at the design frequency (and across a schedule); empty for the other laws.
    tracking_poles: list[tuple[float, complex]] = dataclasses.field(default_factory=list)

    def to_dict(self) -> dict:
        poles = lambda pairs: [{"reference_hz": f, "pole_max": [p.real, p.imag]} for f, p in pairs]  # noqa: E731
        return {"topology": self.topology, "stages": [s.to_dict() for s in self.stages],
                "schedule_poles": poles(self.schedule_poles), "tracking_poles": poles(self.tracking_poles)}


def _with_filters(plant: PlantConfig, freqs: list[float], phases: list[float]) -> PlantConfig:
    if not freqs:
        return plant.with_section("operation", controller="p", imc_phases=None, imc_fundamental=False)
    return plant.with_section("operation", controller="imc", imc_frequencies=freqs, imc_fundamental=False,
                              imc_phases=phases)


def _through_filters(t_p: complex, g: complex) -> complex:
    """``T`` of the loop ``L G`` from the P loop's ``T_P = L/(1 + L)``."""
    loop = t_p / (1.0 - t_p) * g
    return loop / (1.0 + loop)


def design_filters(plant: PlantConfig, simulate: bool = False) -> FilterDesign:
    """Design (or check) every filter of ``plant.operation`` in sequence.

    Parameters
    ----------
    plant
        Mold mass already matched (``moldosc.prepare.match_resonance``).
    simulate
        Also measure the P loop's ``T`` at each filter frequency by probing
        simulations (3 runs each); the design then uses the measured values.

    Raises
    ------
    ConditionViolated
        Where a filter's first-order pole shift is not into the left half
        plane (for the plain topology: ``Re T ≤ 0``), or where the complete
        design's linearised loop has a growing pole.
    """
    op = plant.operation
    freqs = op.filter_frequencies
    given = plant
    plant = _linearised_on(plant)
    p_loop = _with_filters(plant, [], [])
    orbit, rest = linear_loop(p_loop, "orbit"), linear_loop(p_loop, "rest")
    phases: list[float] = []
    stages = []
    for i, f in enumerate(freqs):
        earlier = _with_filters(plant, freqs[:i], phases)
        law = orbit.with_law_of(earlier)
        # Π G_j of the earlier filters at f: their law over the plain gain.
        g = complex(law.controller_response(f)[0]) / op.gain
        t_p = complex(orbit.closed_loop(f)[0])
        t_rest = _through_filters(complex(rest.closed_loop(f)[0]), g)
        probe = None
        if simulate:
            measured = probe_response(p_loop, f)
            probe = ProbeResponse(f, measured.amplitude, _through_filters(measured.t, g),
                                  measured.a if i == 0 else None)
        check = ConditionCheck(f, _through_filters(t_p, g), t_rest, probe, describe_loop(earlier), op.imc_zeta)
        t = check.best
        if op.imc_phases is not None:
            phase = op.imc_phases[i]
        elif op.imc_topology == "modified":
            phase = math.degrees(cmath.phase(t))
        else:
            phase = 0.0
        poles = orbit.with_law_of(_with_filters(plant, freqs[:i + 1], phases + [phase])).poles()
        near = poles[np.argmin(np.abs(np.abs(poles.imag) - 2 * math.pi * f))]
        stage = FilterStage(check, phase, complex(near), complex(poles[0]))
        phase_sensitive = probe is not None and probe.a is not None and abs(probe.a) >= abs(probe.t)
        if stage.root_shift.real >= 0 or phase_sensitive:
            if phase == 0.0:
                msg = check.explanation()
            else:
                msg = (f"with the compensation phase φ = {phase:.1f}° the pole would move by "
                       f"{stage.root_shift.real:+.3f} {stage.root_shift.imag:+.3f}j 1/s (T = {t.real:.4f} "
                       f"{t.imag:+.4f}j); leave operation.imc_phases out to design φ = arg T")
            raise ConditionViolated(f"filter at {f:g} Hz refused: for the loop {check.loop}, {msg}")
        phases.append(phase)
        stages.append(stage)
    if stages and stages[-1].pole_max.real >= 0:
        worst = stages[-1].pole_max
        hint = ("use the modified topology (operation.imc_topology = \"modified\") or a smaller operation.imc_zeta"
                if op.imc_topology == "plain" else "try a smaller operation.imc_zeta")
        raise ConditionViolated(
            f"filters at {', '.join(f'{f:g}' for f in freqs)} Hz refused: each passes the technical condition, "
            f"but the linearised loop with all of them has a growing pole at {worst.real:+.3f} {worst.imag:+.3f}j "
            f"1/s ({abs(worst.imag) / (2 * math.pi):.2f} Hz; the first-order estimate −ζωT misses it because ζω is "
            f"not small against how fast T changes there): {hint}")
    designed = given.with_section("operation", imc_phases=phases) if freqs else given
    tracking = _tracking_poles(designed) if op.controller == TRACKING_CONTROLLER else []
    return FilterDesign(designed, op.imc_topology, stages, _schedule_poles(designed), tracking)


def _tracking_poles(plant: PlantConfig) -> list[tuple[float, complex]]:
    """The least damped exact pole of the mold-tracking loop, its learning from the mold included, at the design
    frequency and across a schedule's range; refuses a design with a growing one
    (:mod:`moldosc.analysis.tracking_loop`)."""
    op = plant.operation
    assert op.imc_phases is not None  # the stages were designed
    lever = lever_ratio(plant)
    rates = None if op.tracking_adaptation_rate is None else (op.tracking_adaptation_rate,
                                                              op.tracking_estimation_rate)
    harmonics = np.abs(_core.waveform_harmonics(json.dumps(op.waveform.to_spec()), op.tracking_orders))[1:]
    learnt = list(harmonics >= LEARNT_SHARE * harmonics.max())
    points = [p[1] for p in op.frequency_schedule] if op.frequency_schedule else [op.reference_frequency]
    lo, hi = min(points), max(points)
    out = []
    for f_ref in [op.reference_frequency] if hi == lo else schedule_frequencies(lo, hi):
        scale = f_ref / op.reference_frequency
        at = _linearised_on(plant.with_section("operation", reference_frequency=f_ref, frequency_schedule=None))
        loop = linear_loop(_with_filters(at, [], []), "orbit", with_mold=rates is not None)
        loop = loop.with_law_of(_with_filters(at, [f * scale for f in op.filter_frequencies], list(op.imc_phases)))
        table = tracking_response(plant, op.tracking_orders, (scale, scale))
        ratios = [lever / complex(t[0][1], t[0][2]) for t in table]
        pole = complex(tracking_poles(loop, f_ref, ratios, lever, rates, learnt)[0])
        out.append((float(f_ref), pole))
        if pole.real >= 0:
            learning = ("with the correction learnt from the mold at operation.tracking_adaptation_rate = "
                        f"{op.tracking_adaptation_rate:g} 1/s " if rates else "")
            hint = "fewer operation.tracking_orders or a smaller operation.imc_zeta"
            if rates:
                hint = f"a smaller operation.tracking_adaptation_rate, {hint}"
            raise ConditionViolated(
                f"the mold-tracking loop {learning}at a reference of {f_ref:.4g} Hz has a growing pole at "
                f"{pole.real:+.3f} {pole.imag:+.3f}j 1/s ({abs(pole.imag) / (2 * math.pi):.2f} Hz): {hint}")
    return out


def _linearised_on(plant: PlantConfig) -> PlantConfig:
    """The plant whose orbit the design linearises: at the schedule's first frequency (the phases are designed
    there; a schedule's later frequencies are checked on their own orbits). The mold-tracking law runs the piston
    nearly sinusoidally (it asks the piston for the intended harmonics divided by the beam's response, 1/39 of the
    2nd on the testbed), so it is designed on the sinusoidal orbit of its stroke; P control of the skewed
    reference itself, whose mold resonates, is another orbit altogether."""
    op = plant.operation
    changes: dict = {}
    if op.frequency_schedule is not None:
        changes["frequency_schedule"] = None
    if op.controller == TRACKING_CONTROLLER and op.waveform.kind != "sinusoidal":
        changes["waveform"] = {"kind": "sinusoidal"}
    return plant.with_section("operation", **changes) if changes else plant


def _schedule_poles(plant: PlantConfig) -> list[tuple[float, complex]]:
    """The fastest exact pole at reference frequencies across the schedule,
    filters moved with the reference; refuses a design unstable anywhere."""
    op = plant.operation
    if op.frequency_schedule is None or not op.imc_follow_reference or not op.filter_frequencies:
        return []
    assert op.imc_phases is not None  # a design sets the phases of its filters
    lo, hi = (f([p[1] for p in op.frequency_schedule]) for f in (min, max))
    if hi == lo:
        return []
    out = []
    for f_ref in schedule_frequencies(lo, hi):
        scale = f_ref / op.reference_frequency
        at = _linearised_on(plant.with_section("operation", reference_frequency=f_ref, frequency_schedule=None))
        p_loop = _with_filters(at, [], [])
        scaled = _with_filters(at, [f * scale for f in op.filter_frequencies], list(op.imc_phases))
        pole = complex(linear_loop(p_loop).with_law_of(scaled).poles()[0])
        out.append((float(f_ref), pole))
        if pole.real >= 0:
            raise ConditionViolated(
                f"the filters at {', '.join(f'{f:g}' for f in op.filter_frequencies)} Hz (phases designed at "
                f"{op.reference_frequency:g} Hz) cannot follow the reference over its frequencies: at a reference "
                f"of {f_ref:.3g} Hz the linearised loop has a growing pole at {pole.real:+.3f} {pole.imag:+.3f}j 1/s; "
                "narrow the "
                "range of frequencies (the schedule's, or serve's band), design where it holds, or use a smaller "
                "operation.imc_zeta")
    return out
