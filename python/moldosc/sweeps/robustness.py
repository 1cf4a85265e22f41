"""Robustness of a filter design: how far the plant may drift before it fails.

The filters are designed once, at the design plant (nominal, as the sources
do, or another point given), and held fixed (frequencies following the
reference, phases, ζ) while the plant varies. At a varied plant the loop is
judged twice:

* **stable**: by its exact closed-loop poles, the loop linearised on the orbit
  of the loop that runs (with its filters): every pole in the left half plane,
  and a steady oscillation to linearise on (not one that leaves the stroke).
  Where the spool reaches its limit every period no linearisation describes
  the loop (its Jacobian averaged across the limit's kink), so that loop is
  judged by its nonlinear run: **saturated**, and stable when the piston's
  departure from periodic motion decays (a class of its own in the answer,
  never counted as unstable for saturating alone);
* **removed**: stable, and, by two nonlinear runs of ``within`` seconds (the
  time a caster gives it: by default the length ``simulate`` runs the nominal
  plant), the mold's harmonic at each filter frequency over the last 10
  periods at least 10× below what P control alone leaves there. The slowest
  pole's ``t₁₀ = ln 10 / −Re p`` says why it is not (measured: at
  ``t₁₀ = within / 1.5`` the runs still found the harmonic only 7.7× down, the
  filter's mode starting above P control's level: the poles alone are not the
  criterion).

For each varied quantity alone, the band around nominal where both hold is
found by a scan and bisection to 0.1 % of its range, with what limits it
(one of :data:`CAUSES`, and in words which pole crosses, near what, or what
the runs found); jointly, over samples
of the whole box, the fraction that fails and the worst case (a bounded search
from the worst samples); and all of it for each ζ asked. Each stability bound
is confirmed by nonlinear runs on both sides of it (:mod:`moldosc.sweeps.confirm`);
a removal bound is the runs' own verdict. The work runs as Dask tasks
(:mod:`moldosc.sweeps.cluster`).
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from moldosc.analysis.freqresp import resonance
from moldosc.analysis.harmonics import harmonic_analysis
from moldosc.beam import beam_model
from moldosc.config import PlantConfig, validate_plant
from moldosc.design import ConditionViolated, design_filters
from moldosc.errors import ConfigError
from moldosc.prepare import match_resonance
from moldosc.progress import ProgressReport, silent
from moldosc.sweeps.cluster import open_engine
from moldosc.sweeps.confirm import (
    REMOVAL_FACTOR,
    Departure,
    check_harmonic_filters,
    confirm,
    confirmation,
    departure,
    harmonic_ratio,
)
from moldosc.sweeps.evaluate import LoopPoles, check_values, loop_poles, one_blas_thread, plant_at
from moldosc.sweeps.space import Distribution, ParameterSpace, key_info, nominal_value, parse_range, parse_value

__all__ = ["RobustnessResult", "Verdict", "robustness", "verdict"]

#: Bisection stops at this share of a quantity's range.
TOLERANCE = 1e-3
#: Evenly spaced points between nominal and a range's end, checked before the bisection: a band that closes
#: and opens again along the way is not mistaken for one that holds up to the end.
SCAN_POINTS = 8
#: The nonlinear runs that confirm a stability bound stand where the linearised growth rate is at least this
#: [1/s] (8× in amplitude over 40 s), found in steps of CONFIRM_STEP of the range, at most CONFIRM_STEPS of them.
DECISIVE_RATE = 0.05
CONFIRM_STEP = 0.005
CONFIRM_STEPS = 10
#: The confirming runs last this many time constants 1/|growth| at the rates they stand at, within bounds [s].
CONFIRM_TIME_CONSTANTS = 5.0
CONFIRM_MAX_S = 120.0
#: Samples of the joint study by default, and starts of the worst-case search.
DEFAULT_SAMPLES = 256
WORST_STARTS = 3
WORST_EVALUATIONS = 80
#: The growth rate [1/s] the worst-case search gives a plant whose P loop leaves its orbit (a finite stand-in for
#: "unstable beyond measure", so that the search can compare).
OFF_ORBIT = 1e3


#: Why a varied plant fails, as each bound's ``limited_by`` names it (``range``: the bound is the range's end;
#: ``not a plant``: the configuration's rules refuse the value).
CAUSES = ("unstable pole", "saturated and not periodic", "leaves the stroke", "harmonic not removed", "range",
          "not a plant")


def badness(entry: dict[str, Any]) -> float:
    """How unstable a verdict's entry is, for ordering: its growth rate; where none is measured, inf for a loop
    that fails (off the orbit, or it failed) and −inf for one that settles to rounding."""
    growth = entry.get("growth_real")
    if growth is None:
        return -math.inf if entry.get("stable") else math.inf
    return float(growth)


@dataclasses.dataclass(frozen=True)
class Verdict:
    """The fixed design at one varied plant.

    Where the spool saturates every period on the orbit, no linearisation describes the loop (its poles are
    averaged across the limit's kink): the loop is judged by its nonlinear run instead, stable when the piston's
    departure from periodic motion decays (``departure``), and its removal by the harmonic ratio as everywhere.
    """

    plant: PlantConfig
    loop: LoopPoles
    within_s: float
    #: The mold's harmonic with the filters over under P control after ``within_s`` (None: not simulated, or no
    #: run to measure it in: ``run_error`` says why).
    ratio: float | None = None
    run_error: str | None = None
    #: The filtered run's departure from periodic motion (measured where the orbit saturates; None elsewhere, or
    #: where that run stopped).
    departure: Departure | None = None
    #: The filtered run's piston fundamental over the reference amplitude (None: not run): near a resonance, or
    #: with the valve at its limit, the design may hold while the oscillator no longer makes its stroke.
    following: float | None = None

    @functools.cached_property
    def resonance_hz(self) -> float:
        """The varied beam's resonance [Hz], found when asked (a bisection's inner steps never ask: 13 ms each)."""
        try:
            return resonance(beam_model(self.plant)).frequency_hz
        except ConfigError:
            return math.nan  # no peak in the searched band: the quantity engineers think in does not exist there

    @property
    def pole(self) -> complex:
        """The loop's fastest-growing pole."""
        return complex(self.loop.poles[0])

    @property
    def saturated(self) -> bool:
        """The spool reaches its limit every period of the orbit."""
        return self.loop.orbit == "saturated"

    @property
    def stable(self) -> bool:
        """The loop settles to a periodic motion: by its poles on a smooth orbit, by the nonlinear run where the
        orbit saturates."""
        if self.saturated:
            return self.departure is not None and self.departure.decays
        return self.loop.stable

    @property
    def growth(self) -> float:
        """How fast the slowest motion grows [1/s]: the fastest pole's real part, the measured departure's rate
        where the orbit saturates (−inf at rounding), inf where the loop leaves the stroke or its run stops."""
        if self.saturated:
            if self.departure is None or (self.departure.rate is not None and math.isnan(self.departure.rate)):
                return math.inf
            return -math.inf if self.departure.rate is None else self.departure.rate
        return math.inf if self.loop.orbit != "steady" else self.pole.real

    @property
    def t10_s(self) -> float:
        """Time for the slowest motion to fall by :data:`REMOVAL_FACTOR` [s] (inf where it does not fall)."""
        if not self.stable:
            return math.inf
        return 0.0 if self.growth == -math.inf else math.log(REMOVAL_FACTOR) / -self.growth

    @property
    def removed(self) -> bool:
        """Stable, and the harmonic :data:`REMOVAL_FACTOR` × below P control's after ``within_s`` (simulated)."""
        return self.stable and self.ratio is not None and self.ratio <= 1 / REMOVAL_FACTOR

    @property
    def cause(self) -> str | None:
        """Which of :data:`CAUSES` the plant fails by (None where the harmonic is removed, or not judged)."""
        if self.loop.orbit == "diverged":
            return "leaves the stroke"
        if not self.stable:
            return "saturated and not periodic" if self.saturated else "unstable pole"
        # Judged (a ratio, or a run that could not give one) and not 10× down.
        if not self.removed and (self.ratio is not None or self.run_error is not None):
            return "harmonic not removed"
        return None

    def to_dict(self) -> dict[str, Any]:
        finite = (lambda x: x if math.isfinite(x) else None)
        out = {"pole_real": self.pole.real, "pole_hz": abs(self.pole.imag) / (2 * math.pi),
               "p_pole_real": float(self.loop.p_poles[0].real), "orbit": self.loop.orbit,
               "orbit_error": self.loop.orbit_error, "saturated": self.saturated,
               "stable": self.stable, "t10_s": finite(self.t10_s),
               "removed": self.removed, "cause": self.cause, "harmonic_ratio": self.ratio,
               "run_error": self.run_error, "resonance_hz": self.resonance_hz, "growth_real": finite(self.growth),
               "piston_following": self.following}
        out.update(self.departure.to_dict() if self.departure is not None else
                   {"departure_rate": None, "departure_final_m": None, "departure_measured": False})
        return out


def verdict(design: PlantConfig, changes: dict[str, float], within_s: float, simulate: bool = True) -> Verdict:
    """The design's filters (held fixed) on ``design``'s plant with ``changes``: the linearised loop, and with
    ``simulate`` the harmonic's removal by nonlinear runs (with the filters and under P control). A loop whose
    orbit saturates is run whatever ``simulate`` says: the run is the only judge of its stability."""
    plant = plant_at(design, changes)
    loop = loop_poles(plant, "imc")
    ratio = why = found = following = None
    saturated = loop.orbit == "saturated"
    if saturated or (simulate and loop.stable):
        ratio, why, signals = harmonic_ratio(plant, within_s)
        if signals is not None:  # None: the filtered run itself stopped
            f0 = plant.operation.reference_frequency
            if saturated:
                found = departure(signals["time"], signals["piston"], f0)
            fundamental = harmonic_analysis(signals["time"], signals["piston"], f0, periods=10, orders=(1,))
            following = fundamental.harmonics[0].amplitude / plant.operation.reference_amplitude
    return Verdict(plant, loop, within_s, ratio, why, found, following)


@dataclasses.dataclass(frozen=True)
class Study:
    """A robustness study as one serializable value: the varied plant's nominal, each ζ's design, the ranges."""

    preset: str
    designs: dict[str, dict[str, Any]]  # ζ (text) → the nominal plant carrying that ζ's designed filters
    ranges: dict[str, tuple[float, float]]
    nominal: dict[str, float]
    within_s: float

    def to_json(self) -> str:
        return json.dumps(dataclasses.asdict(self), sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> Study:
        data = json.loads(text)
        data["ranges"] = {k: tuple(v) for k, v in data["ranges"].items()}
        return cls(**data)

    def design(self, zeta: str) -> PlantConfig:
        return _design_plant(self.to_json(), zeta)


@functools.lru_cache(maxsize=16)
def _design_plant(study_text: str, zeta: str) -> PlantConfig:
    return validate_plant(json.loads(study_text)["designs"][zeta], f"design at ζ = {zeta}")


def _side(study: Study, zeta: str, key: str, side: str, criterion: str) -> dict[str, Any]:
    """The bound of ``key`` on ``side`` (``low``/``high``) where ``criterion`` (``removed``/``stable``) stops."""
    design = study.design(zeta)
    nominal = study.nominal[key]
    end = study.ranges[key][0 if side == "low" else 1]
    width = study.ranges[key][1] - study.ranges[key][0]

    def judge(x: float) -> Verdict | None:
        try:
            return verdict(design, {key: x}, study.within_s, simulate=criterion == "removed")
        except ConfigError:
            return None  # not a plant (the rules of the configuration): a bound as well

    def ok(v: Verdict | None) -> bool:
        return v is not None and bool(getattr(v, criterion))

    good, good_v = nominal, judge(nominal)
    if not ok(good_v):
        return {"bound": None, "limited_by": _cause(good_v),
                "limit": f"fails at nominal ({_mechanism(good_v, design, criterion)})", "evaluations": 1}
    bad = bad_v = None
    evaluations = 1
    for x in np.linspace(nominal, end, SCAN_POINTS + 1)[1:]:
        v = judge(float(x))
        evaluations += 1
        if not ok(v):
            bad, bad_v = float(x), v
            break
        good, good_v = float(x), v
    assert good_v is not None  # nominal passed, and only passing verdicts replace it
    if bad is None:
        return {"bound": end, "limited_by": "range", "limit": "holds up to the end of the range",
                "evaluations": evaluations, "at_bound": good_v.to_dict()}
    while abs(bad - good) > TOLERANCE * width:
        mid = 0.5 * (good + bad)
        v = judge(mid)
        evaluations += 1
        if ok(v):
            good, good_v = mid, v
        else:
            bad, bad_v = mid, v
    assert good_v is not None
    out = {"bound": good, "outside": bad, "limited_by": _cause(bad_v), "limit": _mechanism(bad_v, design, criterion),
           "evaluations": evaluations, "at_bound": good_v.to_dict(),
           "beyond": bad_v.to_dict() if bad_v is not None else None}
    direction = 1.0 if end > nominal else -1.0
    within = study.within_s
    if criterion == "removed":
        # Simulated already, on both sides of the bound: those runs are its confirmation.
        return out
    inside, outside = (lambda v: v.growth <= -DECISIVE_RATE), (lambda v: v.growth >= DECISIVE_RATE)
    points = [_decisive(judge, good, good_v, -direction, width, inside, nominal),
              _decisive(judge, bad, bad_v, direction, width, outside, end)]
    out["confirm_at"] = [[x, _confirm_duration(v, within)] for x, v in points]
    return out


def _decisive(judge, x: float, v: Verdict | None, direction: float, width: float, enough,
              limit: float) -> tuple[float, Verdict | None]:
    """From ``x``, steps of :data:`CONFIRM_STEP` of the range towards ``direction`` (at most
    :data:`CONFIRM_STEPS`, never past ``limit``) until the verdict there is decisive (``enough``): a bound's own
    neighbours grow or decay at ±0.001 1/s, which no run of minutes tells apart from zero."""
    for _ in range(CONFIRM_STEPS):
        if v is None or not math.isfinite(v.growth) or enough(v):
            return x, v
        step = x + direction * CONFIRM_STEP * width
        if (step - limit) * direction > 0:
            return x, v
        x, v = step, judge(step)
    return x, v


#: The longest removal time a study takes: each judgement is two runs of it, recorded whole.
MAX_WITHIN_S = 600.0


def _check_within(within: float, plant: PlantConfig, ranges: dict[str, tuple[float, float]]) -> None:
    """The removal is judged over the last 10 periods of a run of ``within``: it must hold them and one more, at
    the lowest reference frequency the study reaches."""
    from moldosc.analysis.settling import SUMMARY_PERIODS

    lowest = ranges.get("operation.reference_frequency", (plant.operation.reference_frequency,))[0]
    shortest = (SUMMARY_PERIODS + 1) / lowest
    if not shortest <= within <= MAX_WITHIN_S:
        raise ConfigError(f"within = {within:g} s: the removal is judged over the last {SUMMARY_PERIODS} periods of "
                          f"{lowest:g} Hz and one more, so {shortest:.3g} … {MAX_WITHIN_S:g} s", key="within")


def _confirm_duration(v: Verdict | None, within_s: float) -> float:
    """Runs over :data:`CONFIRM_TIME_CONSTANTS` of the growth rate where they stand (within ``within_s`` …
    :data:`CONFIRM_MAX_S`)."""
    if v is None or not math.isfinite(v.growth) or v.growth == 0:
        return within_s
    return float(min(max(within_s, CONFIRM_TIME_CONSTANTS / abs(v.growth)), CONFIRM_MAX_S))


def _cause(v: Verdict | None) -> str:
    """The one of :data:`CAUSES` a failing verdict names."""
    if v is None:
        return "not a plant"
    return v.cause or "harmonic not removed"


def _mechanism(v: Verdict | None, design: PlantConfig, criterion: str) -> str:
    """What fails, in words: the pole that crosses (and what it sits near), the saturated run that does not
    repeat, the loop that leaves the stroke, the harmonic not removed, or the plant that is not one."""
    if v is None:
        return "the configuration's rules (not a plant there)"
    if v.loop.orbit == "diverged":
        return f"no steady oscillation to linearise on: {v.loop.orbit_error}"
    pole = v.pole
    f = abs(pole.imag) / (2 * math.pi)
    near = _nearest_feature(f, design, v.resonance_hz)
    saturates = "the spool saturates every period"
    if v.saturated and not v.stable:
        if v.departure is None:
            return f"{saturates} and the run with the filters stops ({v.run_error})"
        rate = v.departure.rate
        measured = "not measured (too short a run)" if rate is not None and math.isnan(rate) else \
            f"grows at {rate:+.3g} 1/s"
        return f"{saturates} and the motion does not repeat: the piston's departure from periodic motion {measured}"
    if not v.stable:
        return f"the pole at {f:.3g} Hz{near} crosses into the right half plane (Re p = {pole.real:+.3g} 1/s)"
    if v.ratio is None:
        return f"no run to judge the removal by ({v.run_error})"
    if v.saturated:
        return (f"{saturates}, the motion repeats (departure decaying at {v.growth:+.3g} 1/s), but the harmonic is "
                f"only {1 / v.ratio:.4g}× below P control (not 10×) after {v.within_s:.3g} s")
    return (f"the harmonic is only {1 / v.ratio:.4g}× below P control (not 10×) after {v.within_s:.3g} s: the "
            f"slowest pole, at {f:.3g} Hz{near}, decays at {pole.real:+.3g} 1/s (t10 = {v.t10_s:.3g} s)")


def _nearest_feature(f: float, design: PlantConfig, resonance_hz: float) -> str:
    features = [(g, f"the filter at {g:g} Hz") for g in design.operation.filter_frequencies]
    if math.isfinite(resonance_hz):
        features.append((resonance_hz, f"the beam resonance at {resonance_hz:.3g} Hz"))
    if f < 1e-9 or not features:
        return " (real)" if f < 1e-9 else ""
    g, what = min(features, key=lambda item: abs(item[0] - f))
    return f", near {what}" if abs(g - f) <= 0.2 * g else ""


def _joint(study: Study, zeta: str, unit_points: Sequence[Sequence[float]]) -> list[dict[str, Any]]:
    """Verdicts at points of the unit box (each coordinate 0 … 1 across its key's range)."""
    design = study.design(zeta)
    out = []
    for u in unit_points:
        changes = _changes(study, u)
        try:
            v = verdict(design, changes, study.within_s)
            out.append({"changes": changes, **v.to_dict()})
        except ConfigError as exc:
            out.append({"changes": changes, "error": str(exc), "stable": False, "removed": False,
                        "saturated": False, "cause": "not a plant", "growth_real": None})
    return out


def _changes(study: Study, u: Sequence[float]) -> dict[str, float]:
    return {k: lo + (hi - lo) * float(x) for (k, (lo, hi)), x in zip(study.ranges.items(), u)}


def _worst(study: Study, zeta: str, start: Sequence[float]) -> dict[str, Any]:
    """The largest real part of the fastest pole found inside the box from ``start`` (a bounded search)."""
    from scipy.optimize import minimize

    design = study.design(zeta)

    def growth(u: np.ndarray) -> float:
        try:
            growth = verdict(design, _changes(study, np.clip(u, 0, 1)), study.within_s).growth
        except ConfigError:
            return -OFF_ORBIT  # not a plant: the worst of all (the bound search names it)
        return -min(growth, OFF_ORBIT)

    found = minimize(growth, np.asarray(start, float), method="Powell", bounds=[(0, 1)] * len(start),
                     options={"maxfev": WORST_EVALUATIONS, "xtol": TOLERANCE})
    changes = _changes(study, np.clip(found.x, 0, 1))
    try:
        v = verdict(design, changes, study.within_s)
        return {"changes": changes, **v.to_dict(), "evaluations": int(found.nfev)}
    except ConfigError as exc:
        return {"changes": changes, "error": str(exc), "evaluations": int(found.nfev)}


def study_task(study_text: str, job: tuple) -> tuple[tuple, Any]:
    """One piece of a study, as a worker runs it: ``(job, result)``."""
    with one_blas_thread():
        return job, _study_piece(Study.from_json(study_text), job)


def _study_piece(study: Study, job: tuple) -> Any:
    kind, zeta, *rest = job
    if kind == "side":
        return _side(study, zeta, *rest)
    if kind == "joint":
        return _joint(study, zeta, rest[0])
    if kind == "worst":
        return _worst(study, zeta, rest[0])
    if kind == "confirm":
        key, value, duration_s = rest
        return confirm(study.design(zeta), {key: value}, duration_s)
    raise ValueError(f"unknown job {kind!r}")


@dataclasses.dataclass(frozen=True)
class RobustnessResult:
    """A finished study: per ζ the bounds, the joint fractions, the worst case and the confirmations."""

    preset: str
    keys: list[str]
    ranges: dict[str, tuple[float, float]]
    nominal: dict[str, float]
    within_s: float
    samples: int
    by_zeta: list[dict[str, Any]]
    engine: str
    wall_s: float

    def to_dict(self) -> dict[str, Any]:
        first = self.by_zeta[0]
        return {"preset": self.preset, "ranges": {k: list(v) for k, v in self.ranges.items()},
                "nominal": self.nominal, "within_s": self.within_s, "samples": self.samples,
                "bounds": first.get("bounds"), "fraction_unstable": first.get("fraction_unstable"),
                "fraction_saturated": first.get("fraction_saturated"),
                "fraction_not_removed": first.get("fraction_not_removed"), "worst_case": first.get("worst_case"),
                "by_zeta": self.by_zeta, "engine": self.engine, "wall_s": self.wall_s}


def _designs(plant: PlantConfig, design_at: dict[str, float], zetas: Sequence[float]) -> dict[str, Any]:
    """Each ζ's design at the design plant, carried onto the nominal plant (or the reason it is refused)."""
    out: dict[str, Any] = {}
    at = plant_at(plant, design_at) if design_at else plant
    for zeta in zetas:
        key = f"{zeta:g}"
        try:
            designed = design_filters(at.with_section("operation", controller="imc", imc_zeta=zeta, imc_phases=None))
        except ConditionViolated as exc:
            out[key] = str(exc)
            continue
        phases = designed.plant.operation.imc_phases
        out[key] = plant.with_section("operation", controller="imc", imc_zeta=zeta,
                                      imc_phases=phases).model_dump(mode="json")
    return out


def robustness(plant: PlantConfig, vary: Sequence[str], *, zetas: Sequence[float] | None = None,
               design_at: Sequence[str] = (), samples: int = DEFAULT_SAMPLES, seed: int = 0,
               within: float | None = None, scheduler: Any = "local", workers: int | None = None,
               progress: ProgressReport = silent) -> RobustnessResult:
    """The robustness study of ``plant``'s filter design.

    Parameters
    ----------
    plant
        The nominal plant (its mold mass matched first if it asks for it).
    vary
        ``KEY=RANGE`` (:func:`moldosc.sweeps.space.parse_range`), e.g. ``beam.mold_mass=±20%``.
    zetas
        The filter dampings to study (default: ``operation.imc_zeta``); the first is the top-level answer.
    design_at
        ``KEY=VALUE`` changes of the plant the filters are designed at (default: the nominal itself).
    samples
        Sobol samples of the joint study (a power of 2).
    within
        Seconds the harmonic has to fall 10× (default: the nominal run's length, as ``simulate`` runs it).
    """
    from moldosc.analysis.settling import default_duration

    clock = time.perf_counter()
    plant, _ = match_resonance(plant)
    plant = plant.with_section("operation", match_resonance=None, controller="imc", imc_phases=None)
    check_harmonic_filters(plant)
    ranges: dict[str, tuple[float, float]] = {}
    nominal: dict[str, float] = {}
    for text in vary:
        key, sep, body = text.partition("=")
        key = key.strip()
        if not sep or not body.strip():
            raise ConfigError(f"--vary {text!r}: expected KEY=RANGE, e.g. beam.mold_mass=±20%", key="vary")
        info = key_info(key)
        if key in ranges:
            raise ConfigError(f"--vary {key} is given twice: give each key once", key="vary")
        nominal[key] = nominal_value(plant, info)
        low, high = parse_range(key, body, nominal[key])
        if not low <= nominal[key] <= high:
            raise ConfigError(f"--vary {text}: the range {low:g} … {high:g} must hold the nominal {nominal[key]:g}",
                              key="vary")
        check_values(plant, key, (low, high))
        ranges[key] = (low, high)
    if not ranges:
        raise ConfigError("give at least one --vary KEY=RANGE", key="vary")
    changes_at = {}
    for text in design_at:
        key, sep, body = text.partition("=")
        key = key.strip()
        if not sep or not body.strip():
            raise ConfigError(f"--design-at {text!r}: expected KEY=VALUE, e.g. beam.mold_mass=+10%", key="design_at")
        try:
            changes_at[key] = parse_value(key, body, nominal_value(plant, key_info(key)))
            plant_at(plant, {key: changes_at[key]})
        except ConfigError as exc:
            raise ConfigError(f"--design-at {text}: not a plant to design at: {exc}", key="design_at") from None
    zetas = list(zetas) if zetas else [plant.operation.imc_zeta]
    twice = sorted({f"{z:g}" for z in zetas if sum(f"{y:g}" == f"{z:g}" for y in zetas) > 1})
    if twice:
        raise ConfigError(f"zeta = {', '.join(twice)} is given twice: give each ζ once", key="zeta")
    if within is not None:
        _check_within(within, plant, ranges)
    if samples < 1 or samples & (samples - 1):
        raise ConfigError(f"samples = {samples}: the joint study draws a scrambled Sobol set, balanced only for a "
                          f"power of 2 (e.g. {1 << max(0, samples.bit_length() - 1)} or {1 << samples.bit_length()})",
                          key="samples")
    designs = _designs(plant, changes_at, zetas)
    refused = {z: reason for z, reason in designs.items() if isinstance(reason, str)}
    within_s = within if within is not None else default_duration(
        validate_plant(next((d for d in designs.values() if not isinstance(d, str)), plant.model_dump()), "design"))
    space = ParameterSpace(distributions=tuple(Distribution(k, "uniform", lo, hi) for k, (lo, hi) in ranges.items()),
                           samples=samples, method="sobol", seed=seed)
    unit = space.unit_points()
    study = Study(plant.name, {z: d for z, d in designs.items() if not isinstance(d, str)}, ranges, nominal, within_s)
    text = study.to_json()
    jobs: list[tuple] = []
    for zeta in study.designs:
        for key in ranges:
            for side in ("low", "high"):
                for criterion in ("removed", "stable"):
                    jobs.append(("side", zeta, key, side, criterion))
        for chunk in np.array_split(np.arange(samples), max(1, samples // 32)):
            jobs.append(("joint", zeta, tuple(tuple(float(x) for x in unit[i]) for i in chunk)))
    with open_engine(scheduler, workers) as engine:
        engine.announce(f"the robustness study of {len(ranges)} quantities at {len(study.designs)} ζ")
        results = _run_jobs(engine, text, jobs, progress, 0.0, 0.7)
        second: list[tuple] = []
        for zeta in study.designs:
            joint = [r for job, rs in results.items() if job[0] == "joint" and job[1] == zeta for r in rs]
            worst = sorted(range(len(joint)), key=lambda i: -badness(joint[i]))[:WORST_STARTS]
            for i in worst:
                u = [(joint[i]["changes"][k] - lo) / (hi - lo) for k, (lo, hi) in ranges.items()]
                second.append(("worst", zeta, tuple(u)))
            for key in ranges:
                for side in ("low", "high"):
                    found = results[("side", zeta, key, side, "stable")]
                    for where, duration in found.get("confirm_at", ()):
                        second.append(("confirm", zeta, key, float(where), float(duration)))
        results.update(_run_jobs(engine, text, second, progress, 0.7, 1.0))
        description = engine.description
    by_zeta = [_zeta_summary(study, zeta, results, ranges) for zeta in study.designs]
    by_zeta += [{"zeta": float(z), "refused": reason} for z, reason in refused.items()]
    by_zeta.sort(key=lambda entry: zetas.index(float(entry["zeta"])) if float(entry["zeta"]) in zetas else 0)
    return RobustnessResult(plant.name, list(ranges), ranges, nominal, within_s, samples, by_zeta, description,
                            time.perf_counter() - clock)


def _run_jobs(engine, text: str, jobs: list[tuple], progress: ProgressReport, start: float,
              stop: float) -> dict[tuple, Any]:
    def failed(job: tuple, reason: str) -> tuple[tuple, Any]:
        if job[0] == "joint":
            return job, [{"error": reason, "stable": False, "removed": False, "saturated": False, "cause": None,
                          "growth_real": None} for _ in job[2]]
        return job, {"error": reason}

    results: dict[tuple, Any] = {}
    for job, result in engine.map(study_task, text, jobs, failed):
        results[job] = result
        progress(start + (stop - start) * len(results) / max(1, len(jobs)), f"{len(results)}/{len(jobs)} pieces")
    return results


def _zeta_summary(study: Study, zeta: str, results: dict[tuple, Any], ranges) -> dict[str, Any]:
    design = study.design(zeta)
    with one_blas_thread():
        nominal = verdict(design, {}, study.within_s)
    bounds: dict[str, Any] = {}
    confirmations = []
    for key in ranges:
        entry: dict[str, Any] = {}
        for side in ("low", "high"):
            removed = results[("side", zeta, key, side, "removed")]
            stable = results[("side", zeta, key, side, "stable")]
            entry[side] = removed.get("bound")
            entry[f"{side}_limited_by"] = removed.get("limited_by", "not a plant" if "error" in removed else None)
            entry[f"{side}_limit"] = removed.get("limit", removed.get("error"))
            entry[f"stable_{side}"] = stable.get("bound")
            entry[f"stable_{side}_limited_by"] = stable.get("limited_by", "not a plant" if "error" in stable else None)
            entry[f"stable_{side}_limit"] = stable.get("limit", stable.get("error"))
            at = removed.get("at_bound") or {}
            entry[f"resonance_hz_{side}"] = at.get("resonance_hz")
            entry[f"{side}_saturated"] = bool(at.get("saturated"))
            entry[f"{side}_piston_following"] = at.get("piston_following")
            if stable.get("confirm_at"):
                inside, outside = (results.get(("confirm", zeta, key, float(x), float(d)))
                                   for x, d in stable["confirm_at"])
                confirmations.append({"key": key, "side": side, "mechanism": stable.get("limited_by"),
                                      "inside": inside, "outside": outside, **confirmation(inside, outside)})
        limits = [entry["low_limited_by"], entry["high_limited_by"]]
        entry["limited_by"] = "; ".join(f"{s}: {m}" for s, m in zip(("low", "high"), limits) if m != "range") \
            or "range"
        bounds[key] = entry
    joint = [r for job, rs in results.items() if job[0] == "joint" and job[1] == zeta for r in rs]
    worst = [r for job, r in results.items() if job[0] == "worst" and job[1] == zeta]
    worst_case = max(worst + joint, key=badness) if worst or joint else None
    return {"zeta": float(zeta), "phases_deg": list(design.operation.imc_phases or []), "nominal": nominal.to_dict(),
            "bounds": bounds, "samples": len(joint),
            "fraction_unstable": sum(not r["stable"] for r in joint) / max(1, len(joint)),
            "fraction_saturated": sum(bool(r.get("saturated")) and r["stable"] for r in joint) / max(1, len(joint)),
            "causes": {cause: sum(r.get("cause") == cause for r in joint) for cause in CAUSES
                       if any(r.get("cause") == cause for r in joint)},
            "fraction_not_removed": sum(not r["removed"] for r in joint) / max(1, len(joint)),
            "worst_case": worst_case, "confirmations": confirmations}
