"""A non-sinusoidal case (SPEC §7): one plant and its intended waveform under
each way of controlling it, side by side, with the mold-tracking law's model
put wrong and its reference frequency scheduled (what `reproduce` reports for
a plant whose ``operation.waveform`` is not the sinusoid).

The controllers compared:

- P control of the waveform;
- the sources' internal-model filters (``operation.imc_frequencies``), which
  remove the harmonics the waveform intends;
- piston-referenced tracking: an internal model at every order 1 … K, so the
  *piston* follows the waveform (and the beam amplifies its harmonics);
- mold-referenced tracking from the beam model alone, and with the
  correction learnt from the measured mold position (``mold-tracking``).
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np

from moldosc.analysis.settling import default_duration
from moldosc.analysis.sliding import reference_phase
from moldosc.analysis.summary import OscillationSummary, summarize_run
from moldosc.analysis.tuning import TuningResult
from moldosc.analysis.waveform import CycleErrors, cycle_errors
from moldosc.beam import lever_ratio
from moldosc.config import TRACKING_CONTROLLER, PlantConfig
from moldosc.design import FilterDesign
from moldosc.engine import RunSpec
from moldosc.engine import run as run_spec
from moldosc.errors import CORE_ERRORS, ConfigError
from moldosc.prepare import Prepared, match_resonance, prepare
from moldosc.simulate import SimulationResult, simulate_prepared

__all__ = ["MODEL_ERROR", "WaveformCase", "WaveformRun", "run_waveform_case"]

#: The mold mass of the plant, relative to the model the mold-tracking law was designed on, in the
#: model-error runs (SPEC §7 issue: the mold 10 % lighter than modelled).
MODEL_ERROR = 0.9

#: The scheduled run: hold the frequency, ramp it by this share over RAMP_S, hold again.
SCHEDULE_STEP = 5.0 / 4.6
RAMP_S = 20.0


@dataclasses.dataclass(frozen=True)
class WaveformRun:
    """One controller's run: its result and summary, or why there is none.

    Attributes
    ----------
    label, key : str
        For people, and for files and JSON.
    result, summary
        None where the design refused the controller or the run stopped.
    stopped : str or None
        The design's refusal or the run's stop, in the core's words.
    design : FilterDesign or None
    """

    label: str
    key: str
    result: SimulationResult | None
    summary: OscillationSummary | None
    stopped: str | None = None
    design: FilterDesign | None = None

    def to_dict(self) -> dict:
        return {"label": self.label, "stopped": self.stopped,
                "summary": None if self.summary is None else self.summary.to_dict(),
                "design": None if self.design is None else self.design.to_dict()}


@dataclasses.dataclass(frozen=True)
class WaveformCase:
    """The runs of a non-sinusoidal case.

    Attributes
    ----------
    plant, matched : PlantConfig
        As given, and as simulated (mold mass matched).
    lever : float
        ``H(0)`` of the beam model: the intended mold motion is ``H(0) (r − r̄)``.
    runs : list of WaveformRun
        P, the sources' filters, piston-referenced, mold-referenced (model), mold-referenced (measured).
    model_error : list of WaveformRun
        The two mold-referenced laws designed on the model, run on the plant with the mold mass times
        :data:`MODEL_ERROR`.
    scheduled : WaveformRun
        The measured mold-referenced law through a frequency ramp, with its per-cycle errors.
    schedule_errors : CycleErrors or None
    """

    plant: PlantConfig
    matched: PlantConfig
    matching: TuningResult | None
    lever: float
    runs: list[WaveformRun]
    model_error: list[WaveformRun]
    scheduled: WaveformRun
    schedule_errors: CycleErrors | None
    schedule: list[tuple[float, float]]

    @property
    def tracking(self) -> WaveformRun:
        """The plant's own law as configured: mold-referenced with the mold measured, or from the beam model
        alone where ``operation.tracking_adaptation_rate`` is false."""
        return self.runs[4] if self.matched.operation.tracking_adaptation_rate is not None else self.runs[3]


def _run(label: str, key: str, make, own: bool = False) -> WaveformRun:
    """A run, or its refusal/stop as data (a controller that cannot do the job is a finding here). The plant's
    own law (``own``) refused by its design is the case's failure: that refusal is raised."""
    try:
        prepared: Prepared = make()
    except ConfigError as exc:
        if own:
            raise
        return WaveformRun(label, key, None, None, str(exc))
    try:
        result = simulate_prepared(prepared)
    except (ConfigError, *CORE_ERRORS) as exc:
        return WaveformRun(label, key, None, None, str(exc), prepared.design)
    return WaveformRun(label, key, result, summarize_run(result), None, prepared.design)


def _with_plant_mass(run: WaveformRun, factor: float, label: str) -> WaveformRun:
    """``run``'s spec (its controller designed on the model) on a plant whose mold mass is ``factor`` times."""
    assert run.result is not None
    data = json.loads(run.result.spec.text)
    data["plant"]["beam"]["mold_mass"] *= factor
    # No origin: the configuration describes the model the controller was designed on, not this plant.
    spec = RunSpec.from_text(json.dumps(data))
    key = f"{run.key}_lighter"
    try:
        plain = run_spec(spec, run.result.config)
        result = SimulationResult(**{f.name: getattr(plain, f.name) for f in dataclasses.fields(plain)})
    except (ConfigError, *CORE_ERRORS) as exc:
        return WaveformRun(label, key, None, None, str(exc))
    return WaveformRun(label, key, result, summarize_run(result), None, run.design)


def run_waveform_case(plant: PlantConfig, duration: float | None = None) -> WaveformCase:
    """Match the resonance, then run every controller on the waveform of ``plant``."""
    op = plant.operation
    if op.waveform.kind == "sinusoidal":
        raise ConfigError("operation.waveform.kind = \"sinusoidal\": the waveform case compares the controllers of "
                          "a non-sinusoidal waveform; reproduce a sinusoidal plant as a filter case", key="waveform")
    if op.controller != TRACKING_CONTROLLER:
        raise ConfigError(f"operation.controller = {op.controller!r}: the waveform case runs the plant's "
                          f"mold-tracking law against the others; set operation.controller = "
                          f"\"{TRACKING_CONTROLLER}\"", key="controller")
    matched, matching = match_resonance(plant)
    f0 = op.reference_frequency
    orders = [k * f0 for k in range(2, op.tracking_orders + 1)]
    model_only = matched.with_section("operation", tracking_adaptation_rate=None)
    measured = op.tracking_adaptation_rate is not None

    def prepared(p: PlantConfig, kind: str) -> Prepared:
        return prepare(p, controller=kind, matched=True, duration=duration)

    runs = [
        _run("P control", "p", lambda: prepared(matched, "p")),
        _run("sources' filters", "imc",
             lambda: prepared(matched.with_section("operation", controller="imc", imc_fundamental=False), "imc")),
        _run("piston-referenced tracking", "piston_tracking",
             lambda: prepared(matched.with_section("operation", controller="imc", imc_frequencies=orders,
                                                   imc_fundamental=True), "imc")),
        _run("mold-referenced tracking (beam model)", "mold_tracking_model",
             lambda: prepared(model_only, TRACKING_CONTROLLER), own=not measured),
        _run("mold-referenced tracking (mold measured)", "mold_tracking",
             lambda: prepared(matched, TRACKING_CONTROLLER), own=True) if measured else
        WaveformRun("mold-referenced tracking (mold measured)", "mold_tracking", None, None,
                    "not run: the mold is not measured (operation.tracking_adaptation_rate = false)"),
    ]
    model_error = []
    for run in runs[3:]:
        label = f"{run.label}, mold {100 * (1 - MODEL_ERROR):.0f} % lighter than modelled"
        model_error.append(_with_plant_mass(run, MODEL_ERROR, label) if run.result is not None
                           else dataclasses.replace(run, label=label, key=f"{run.key}_lighter"))
    # Held as long as the unscheduled run lasts, so the ramp starts from the converged loop.
    own = runs[4] if measured else runs[3]
    hold = own.result.duration_s if own.result is not None else default_duration(matched)
    schedule = [(0.0, f0), (hold, f0), (hold + RAMP_S, f0 * SCHEDULE_STEP)]
    end = hold + RAMP_S + hold
    scheduled_plant = matched.with_section("operation", frequency_schedule=[list(p) for p in schedule])
    scheduled = _run(f"mold-referenced tracking, {f0:g} → {f0 * SCHEDULE_STEP:.3g} Hz over {RAMP_S:g} s",
                     "mold_tracking_scheduled", lambda: prepare(scheduled_plant, matched=True, duration=end))
    errors = None
    lever = lever_ratio(matched)
    if scheduled.result is not None:
        s = scheduled.result.signals
        errors = cycle_errors(s["time"], s["mold"], s["reference"], reference_phase(s["time"], schedule, f0), lever,
                              2 * op.reference_amplitude * abs(lever))
    return WaveformCase(plant, matched, matching, lever, runs, model_error, scheduled, errors, schedule)


def largest_cycle_error(errors: CycleErrors, after_s: float) -> float:
    """The largest per-cycle RMS error after ``after_s`` [share of the stroke]."""
    sel = errors.time >= after_s
    return float(np.max(errors.rms[sel])) if np.any(sel) else float("nan")
