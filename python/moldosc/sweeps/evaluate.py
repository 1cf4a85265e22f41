"""One sample of a sweep: the plant at a point of the space, run and measured.

A sweep travels as one :class:`SweepSpec` (JSON text, a few kB): the nominal
configuration as prepared (mold mass matched, filters designed), the space,
the metrics and how the filters are treated. A task is that text and a batch
of ``(sample, values)``; :func:`evaluate` turns each into one row. Whatever
happens to a sample, it gets its row: ``status`` says what (``ok``,
``diverged``, ``refused`` by the design, ``invalid`` configuration,
``failed`` for anything else) and ``error`` the message.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import re
from collections.abc import Sequence
from typing import Any

import numpy as np

from moldosc.analysis.condition import linear_loop
from moldosc.analysis.freqresp import resonance
from moldosc.analysis.harmonics import DEFAULT_ORDERS
from moldosc.analysis.summary import summarize_run
from moldosc.beam import beam_model
from moldosc.config import TRACKING_CONTROLLER, PlantConfig, validate_plant
from moldosc.design import ConditionViolated, design_filters
from moldosc.engine import RunSpec, build_spec, run
from moldosc.errors import ConfigError, SimulationDiverged
from moldosc.sweeps.space import ParameterSpace, key_info
from moldosc.tables import CONTROLLER_KINDS

__all__ = ["METRICS", "STATUSES", "LoopPoles", "SweepSpec", "check_values", "evaluate", "evaluate_batch", "loop_poles",
           "metrics_for", "p_loop_of", "plant_at"]

#: What a sample's ``status`` may be.
STATUSES = ("ok", "diverged", "refused", "invalid", "failed")

#: Metric name → (its columns with their units, what it is).
METRICS: dict[str, tuple[tuple[tuple[str, str], ...], str]] = {
    "harmonics": (tuple((f"{body}_h{k}_m", "m") for body in ("piston", "mold") for k in DEFAULT_ORDERS),
                  "harmonic amplitudes of piston and mold position over the last 10 periods"),
    "thd": ((("piston_velocity_thd", "1"), ("mold_velocity_thd", "1")),
            "total harmonic distortion of the piston and mold velocity"),
    "strip": ((("negative_strip_s", "s"), ("negative_strip_ratio", "1")),
              "the mold's negative strip time t_N and its share of the period"),
    "poles": ((("pole_max_real", "1/s"), ("pole_max_hz", "Hz"), ("p_pole_max_real", "1/s"), ("stable", "bool"),
               ("orbit_error", ""), ("poles_real", "1/s"), ("poles_imag", "1/s")),
              "the exact closed-loop poles of the loop linearised on its orbit (the largest real part is the "
              "stability margin), and the P loop's alone"),
    "resonance": ((("resonance_hz", "Hz"),), "the beam's resonance (piston → mold peak) of the sample's plant"),
    "waveform": ((("waveform_rms", "1"), ("waveform_max", "1"), ("intended_negative_strip_s", "s"),
                  ("negative_strip_error", "1")),
                 "the mold's error against the intended motion H(0)(r − r̄), RMS and largest as shares of the "
                 "stroke, the intended t_N and the actual one's relative error"),
}
#: The keys of a SweepSpec's JSON text.
SPEC_KEYS = {"format", "preset", "base", "space", "metrics", "controller", "design", "duration_s"}
def metrics_for(controller: str) -> list[str]:
    """Every metric a sweep of ``controller`` can take (the default)."""
    return [m for m in METRICS if not (m == "poles" and controller == TRACKING_CONTROLLER)]


#: The metrics that need the nonlinear run.
SIMULATED = ("harmonics", "thd", "strip", "waveform")
#: Columns every row has, whatever the metrics.
STATUS_COLUMNS = (("sample", "1"), ("seed", "1"), ("status", ""), ("error", ""), ("diverged_at_s", "s"))


@dataclasses.dataclass(frozen=True)
class SweepSpec:
    """Everything a sweep's samples need, as one serializable value.

    Attributes
    ----------
    preset
        The name the nominal plant came from (a label).
    base
        The nominal configuration as prepared (``PlantConfig.model_dump``):
        mold mass matched, ``operation.match_resonance`` off (samples are
        not matched again), filters' phases designed.
    space
        The points.
    metrics
        Names of :data:`METRICS`.
    controller
        The control law run (``p`` or ``imc``).
    design
        ``nominal``: the filters designed at nominal are held fixed (the sources' practice); ``each``: every
        sample is designed again (a design that refuses the sample records it as ``refused``).
    duration_s
        Simulated seconds of each run.
    """

    preset: str
    base: dict[str, Any]
    space: ParameterSpace
    metrics: tuple[str, ...]
    controller: str
    design: str
    duration_s: float

    def __post_init__(self) -> None:
        unknown = [m for m in self.metrics if m not in METRICS]
        if unknown or not self.metrics:
            raise ConfigError(f"metric = {', '.join(unknown) or '(none)'}: choose from {', '.join(METRICS)}",
                              key="metric")
        if self.controller == TRACKING_CONTROLLER and "poles" in self.metrics:
            raise ConfigError("metric = poles with controller = 'mold-tracking': that law is not linear in the error "
                              "alone (it learns the beam's response), so the sample's loop has no state space to "
                              "take poles of; its design reports the loop's exact poles (moldosc simulate); leave "
                              "poles out", key="metric")
        if self.design not in ("nominal", "each"):
            raise ConfigError(f"design = {self.design!r}: nominal or each", key="design")
        if self.design == "each" and not CONTROLLER_KINDS[self.controller][0]:
            raise ConfigError(f"design = 'each' with controller = {self.controller!r}: that loop has no filters to "
                              "design; sweep the filters' loop (controller imc) or leave the design out", key="design")

    def to_json(self) -> str:
        return json.dumps({"format": "moldosc-sweep/1", "preset": self.preset, "base": self.base,
                           "space": self.space.to_dict(), "metrics": list(self.metrics),
                           "controller": self.controller, "design": self.design, "duration_s": self.duration_s},
                          sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> SweepSpec:
        """The spec of :meth:`to_json`'s text; anything else is a :class:`ConfigError` (``ValueError``)."""
        try:
            data = json.loads(text)
        except ValueError as exc:
            raise ConfigError(f"not JSON ({exc})", key="format") from None
        if not isinstance(data, dict) or data.get("format") != "moldosc-sweep/1":
            raise ConfigError("not a moldosc sweep's specification (format moldosc-sweep/1)", key="format")
        if set(data) != SPEC_KEYS:
            raise ConfigError(f"its keys are {', '.join(sorted(data))}, not a sweep specification's "
                              f"({', '.join(sorted(SPEC_KEYS))})", key="format")
        try:
            spec = cls(str(data["preset"]), dict(data["base"]), ParameterSpace.from_dict(data["space"]),
                       tuple(str(m) for m in data["metrics"]), str(data["controller"]), str(data["design"]),
                       float(data["duration_s"]))
        except (TypeError, ValueError, KeyError, AttributeError) as exc:
            raise ConfigError(f"not a sweep specification ({type(exc).__name__}: {exc})", key="format") from None
        if spec.to_json() != json.dumps(data, sort_keys=True):
            raise ConfigError("not a sweep specification as moldosc writes it (its values differ on reading)",
                              key="format")
        return spec

    @property
    def columns(self) -> list[tuple[str, str]]:
        """Every column of the table with its unit, in order."""
        keys = [(k, key_info(k).unit) for k in self.space.keys]
        return [*STATUS_COLUMNS[:2], *keys, *STATUS_COLUMNS[2:],
                *(c for m in METRICS if m in self.metrics for c in METRICS[m][0])]

    @functools.cached_property
    def nominal(self) -> PlantConfig:
        return validate_plant(json.loads(json.dumps(self.base)), f"{self.preset} (nominal)")


def plant_at(nominal: PlantConfig, changes: dict[str, float]) -> PlantConfig:
    """``nominal`` with ``changes`` (dotted key → SI value), validated.

    A reference frequency moves the filters with it where they follow the
    reference (``operation.imc_follow_reference``), and a frequency schedule
    with it: the casting speed that changes the oscillation frequency keeps
    the filters on its harmonics, as the frequency scheduling does.
    """
    data = nominal.model_dump()
    for key, value in changes.items():
        section, name = key.split(".")
        if data.get(section) is None:
            raise ConfigError(f"{key}: the plant has no [{section}] section to vary", key=key)
        if name == "n" and section == "discretization":
            value = int(round(value))
        data[section][name] = value
    op, f_nominal = data["operation"], nominal.operation.reference_frequency
    if "operation.reference_frequency" in changes and nominal.operation.imc_follow_reference:
        scale = op["reference_frequency"] / f_nominal
        if "operation.imc_frequencies" not in changes:
            op["imc_frequencies"] = [f * scale for f in nominal.operation.imc_frequencies]
        if nominal.operation.frequency_schedule is not None:
            op["frequency_schedule"] = [[t, f * scale] for t, f in nominal.operation.frequency_schedule]
    return validate_plant(data, f"{nominal.name} at the sample")


def check_values(nominal: PlantConfig, key: str, values) -> None:
    """``key`` at each of ``values`` alone is a valid plant (else a :class:`ConfigError` naming the key and the
    value): a range that makes a parameter non-physical is refused before any work."""
    for value in values:
        try:
            plant_at(nominal, {key: float(value)})
        except ConfigError as exc:
            raise ConfigError(f"{key} = {value:g} (an end of the range): {exc}", key=key) from None


def p_loop_of(plant: PlantConfig) -> PlantConfig:
    """The plant under P control alone (the loop the filters are designed on)."""
    return plant.with_section("operation", controller="p", imc_phases=None, imc_fundamental=False)


@dataclasses.dataclass(frozen=True)
class LoopPoles:
    """The exact poles of a loop and of the P loop beneath it, fastest-growing first [1/s].

    ``orbit`` says whether the loop reached a steady oscillation to linearise on: ``steady``; ``diverged`` (it
    left the stroke on the way: linearised at rest instead); ``saturated`` (the spool sits at its limit every
    period, where no linearisation describes the loop). ``orbit_error`` says how, where it is not steady; the
    loop then counts as unstable whatever its poles say.
    """

    poles: np.ndarray
    p_poles: np.ndarray
    orbit: str
    orbit_error: str | None

    @property
    def stable(self) -> bool:
        """The loop that runs is stable (the P loop beneath it may not be: the filters can hold it)."""
        return bool(self.orbit == "steady" and self.poles[0].real < 0)


def loop_poles(plant: PlantConfig, controller: str) -> LoopPoles:
    """The poles of ``plant``'s loop under ``controller``, and of its P loop alone, linearised on the orbit of the
    loop that runs.

    The design linearises on the P loop's orbit, the only one it has; a plant that drifted from the design runs
    with its filters, and where its P loop alone is unstable (the filters can hold it) the P loop's orbit is
    not reached and a linearisation on it means nothing (found: poles jumping by 1/s between plants 1 % apart).
    """
    running = plant.with_section("operation", controller=controller)
    orbit, orbit_error = "steady", None
    try:
        loop = linear_loop(running)
    except SimulationDiverged as exc:
        loop, orbit, orbit_error = linear_loop(running, "rest"), "diverged", str(exc)
    else:
        limit = plant.servo.spool_limit
        if loop.orbit_spool_peak is not None and loop.orbit_spool_peak >= SATURATED * limit:
            # Averaged across the limit's kink the Jacobian describes no loop (found: a pole jumping from -0.42 to
            # +0.06 1/s between mold masses 0.1 % apart, where the orbit's command jumped from 0.8 to 3.6 mm).
            orbit, orbit_error = "saturated", (f"the spool reaches its limit servo.spool_limit = {limit:g} m in "
                                               "steady oscillation: the servo saturates every period")
    poles = loop.poles()
    p_poles = poles if controller == "p" else loop.with_law_of(p_loop_of(plant)).poles()
    return LoopPoles(poles, p_poles, orbit, orbit_error)


#: A spool at this share of its limit on the orbit is saturated.
SATURATED = 0.999

_STOPPED_AT = re.compile(r"stopped at t = ([0-9.eE+-]+) s")


def empty_row(spec: SweepSpec, index: int, values: Sequence[float]) -> dict[str, Any]:
    row: dict[str, Any] = {name: None for name, _ in spec.columns}
    row.update(sample=index, seed=spec.space.seed, status="ok")
    row.update(zip(spec.space.keys, (float(v) for v in values)))
    return row


def evaluate(spec: SweepSpec, index: int, values: Sequence[float]) -> dict[str, Any]:
    """The row of sample ``index`` at ``values`` (in the order of the space's keys)."""
    row = empty_row(spec, index, values)
    try:
        _measure(spec, dict(zip(spec.space.keys, (float(v) for v in values))), row)
    except ConfigError as exc:
        row.update(status="invalid" if not isinstance(exc, ConditionViolated) else "refused", error=str(exc))
    except SimulationDiverged as exc:
        found = _STOPPED_AT.search(str(exc))
        row.update(status="diverged", error=str(exc), diverged_at_s=float(found.group(1)) if found else None)
    except Exception as exc:  # noqa: BLE001 (a sample's failure is its row's, never the sweep's)
        row.update(status="failed", error=f"{type(exc).__name__}: {exc}")
    return row


def _measure(spec: SweepSpec, changes: dict[str, float], row: dict[str, Any]) -> None:
    plant = plant_at(spec.nominal, changes)
    metrics = spec.metrics
    if "resonance" in metrics:
        row["resonance_hz"] = resonance(beam_model(plant)).frequency_hz
    has_filters = CONTROLLER_KINDS[spec.controller][0]
    if has_filters and spec.design == "each":
        plant = design_filters(plant.with_section("operation", controller=spec.controller, imc_phases=None)).plant
    if "poles" in metrics:
        found = loop_poles(plant, spec.controller)
        top = complex(found.poles[0])
        row.update(pole_max_real=top.real, pole_max_hz=abs(top.imag) / (2 * math.pi),
                   p_pole_max_real=float(found.p_poles[0].real), stable=found.stable, orbit_error=found.orbit_error,
                   poles_real=[float(p.real) for p in found.poles], poles_imag=[float(p.imag) for p in found.poles])
    if not any(m in metrics for m in SIMULATED):
        return
    run_spec = build_spec(plant, controller=spec.controller, duration_s=spec.duration_s)
    if spec.controller == TRACKING_CONTROLLER and spec.design == "nominal":
        # Held at nominal like the filters' phases: the law's beam model is the nominal plant's, not the sample's.
        data = run_spec.data
        data["controller"]["tracking"] = _nominal_tracking(spec.to_json())
        run_spec = RunSpec.from_text(json.dumps(data), run_spec.origin)
    result = run(run_spec, plant)
    summary = summarize_run(result)
    if "harmonics" in metrics:
        for body, signal in (("piston", summary.piston), ("mold", summary.mold)):
            for h in signal.position.harmonics:
                row[f"{body}_h{h.order}_m"] = h.amplitude
    if "thd" in metrics:
        row.update(piston_velocity_thd=summary.piston.velocity.thd, mold_velocity_thd=summary.mold.velocity.thd)
    if "strip" in metrics:
        t_n = summary.casting.negative_strip_time
        row.update(negative_strip_s=t_n, negative_strip_ratio=t_n * summary.fundamental_hz)
    if "waveform" in metrics and summary.waveform_error is not None and summary.intended is not None:
        intended = summary.intended.negative_strip_time
        row.update(waveform_rms=summary.waveform_error.rms, waveform_max=summary.waveform_error.peak,
                   intended_negative_strip_s=intended,
                   negative_strip_error=summary.casting.negative_strip_time / intended - 1 if intended > 0 else None)


@functools.lru_cache(maxsize=4)
def _nominal_tracking(spec_text: str) -> dict[str, Any]:
    """The mold-tracking law's model (lever, beam response) of a sweep's nominal plant, made once per sweep."""
    spec = _parsed(spec_text)
    nominal = build_spec(spec.nominal, controller=spec.controller, duration_s=spec.duration_s)
    return nominal.data["controller"]["tracking"]


def evaluate_batch(spec_text: str, batch: Sequence[tuple[int, Sequence[float]]]) -> list[dict[str, Any]]:
    """The rows of a batch of samples (the unit of work a worker receives)."""
    spec = _parsed(spec_text)
    with one_blas_thread():
        return [evaluate(spec, index, values) for index, values in batch]


def one_blas_thread():
    """Linear algebra on one thread while samples are computed, wherever they are.

    OpenBLAS splits some products across threads, and the sums then round differently: a sample's pole moved
    by 2e-12 1/s between this process (2 threads) and a Dask worker (1, as Dask starts them). One thread
    everywhere makes a sample's row the same on any engine; the parallelism is the workers'.
    """
    from threadpoolctl import threadpool_limits

    return threadpool_limits(limits=1, user_api="blas")


@functools.lru_cache(maxsize=4)
def _parsed(spec_text: str) -> SweepSpec:
    """The spec of a batch, parsed once per worker process (a sweep sends the same text with every batch)."""
    return SweepSpec.from_json(spec_text)
