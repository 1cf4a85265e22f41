"""Closed-loop simulation of the plant: thin calls into the core's stepper.

:func:`simulate` runs a :class:`~moldosc.config.PlantConfig` as its
``[operation]`` section says (reference, controller, rate, start) and returns
a :class:`SimulationResult`: every recorded signal, the configuration actually
simulated (after resonance matching) and how it was integrated. Analyses
(:mod:`moldosc.analysis.harmonics`, :mod:`moldosc.analysis.casting`) and
plots consume that object; nothing here prints or plots.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import time
from pathlib import Path

import numpy as np

from moldosc import _core
from moldosc.analysis.modes import modes
from moldosc.analysis.tuning import TuningResult, tune
from moldosc.beam import FdBeam
from moldosc.config import PlantConfig
from moldosc.errors import ConfigError
from moldosc.io import atomic_path

__all__ = ["SIGNAL_UNITS", "SimulationResult", "default_duration", "match_resonance", "simulate"]

#: Recorded signals and their units (the core's channel order).
SIGNAL_UNITS = {
    "time": "s",
    "reference": "m",
    "piston": "m",
    "piston_velocity": "m/s",
    "mold": "m",
    "mold_velocity": "m/s",
    "pressure_a": "Pa",
    "pressure_b": "Pa",
    "spool": "m",
    "beam_force": "N",
    "command": "m",
    "filter_output": "m",
    "flow_a": "m^3/s",
    "flow_b": "m^3/s",
}

#: Whole reference periods of each window the summary compares.
SUMMARY_PERIODS = 10

#: Settling allowance of the default duration, in time constants of the slowest relevant mode.
SETTLING_TIME_CONSTANTS = 6.0

#: Highest harmonic order analysed (and the band whose modes set the duration).
MAX_ORDER = 6


@dataclasses.dataclass(frozen=True)
class SimulationResult:
    """Signals of one simulation and what produced them.

    Attributes
    ----------
    config : PlantConfig
        The configuration simulated (mold mass already matched, if asked).
    signals : dict of str to ndarray
        One array per channel of :data:`SIGNAL_UNITS`, sampled every control
        period (continuous timing: every output period) from ``t = 0``.
    matching : TuningResult or None
        The resonance matching applied before the run.
    substeps : int
        Integrator substeps per sample period.
    integrator : str
        Name of the integrator; ``integrator_order`` its declared order.
    wall_s : float
        Wall-clock time of the integration itself.
    """

    config: PlantConfig
    signals: dict[str, np.ndarray]
    matching: TuningResult | None
    substeps: int
    integrator: str
    integrator_order: int
    wall_s: float
    #: The filter design the run used (None under P control).
    design: object = None

    @property
    def time(self) -> np.ndarray:
        return self.signals["time"]

    @property
    def duration_s(self) -> float:
        t = self.signals["time"]
        return float(t[-1] + (t[1] - t[0])) if t.size > 1 else 0.0

    @property
    def sample_rate_hz(self) -> float:
        return float(self.config.operation.control_rate)

    @property
    def label(self) -> str:
        op = self.config.operation
        if op.controller == "p":
            return f"P (K = {op.gain:g})"
        freqs = ", ".join(f"{f:g}" for f in op.filter_frequencies)
        kind = "modified-topology filters" if op.imc_topology == "modified" else "IMC filter"
        return f"P + {kind} (K = {op.gain:g}, ζ = {op.imc_zeta:g}, ω = 2π·{freqs} Hz)"

    def metadata(self) -> dict:
        """Everything but the signals, JSON-ready."""
        return {
            "config": json.loads(self.config.model_dump_json()),
            "matching": self.matching.to_dict() if self.matching else None,
            "substeps": self.substeps,
            "integrator": self.integrator,
            "integrator_order": self.integrator_order,
            "wall_s": self.wall_s,
            "duration_s": self.duration_s,
            "filter_design": self.design.to_dict() if self.design is not None else None,
            "units": SIGNAL_UNITS,
        }

    def to_hdf5(self, path: str | Path, summary: dict | None = None) -> Path:
        """Write all signals (``/signals/NAME``, with units) and the full
        configuration (JSON attributes) to ``path``, atomically."""
        import h5py

        with atomic_path(path) as tmp:
            with h5py.File(tmp, "w") as f:
                group = f.create_group("signals")
                for name, values in self.signals.items():
                    ds = group.create_dataset(name, data=values, compression="gzip", shuffle=True)
                    ds.attrs["unit"] = SIGNAL_UNITS[name]
                f.attrs["moldosc_version"] = _core.__version__
                f.attrs["metadata"] = json.dumps(self.metadata())
                if summary is not None:
                    f.attrs["summary"] = json.dumps(summary)
        return Path(path)

    def to_csv(self, path: str | Path) -> Path:
        """Write all signals as CSV columns named ``NAME [unit]``, atomically."""
        with atomic_path(path) as tmp:
            with open(tmp, "w", newline="", encoding="utf-8") as f:
                writer = csv.writer(f)
                writer.writerow([f"{name} [{SIGNAL_UNITS[name]}]" for name in self.signals])
                writer.writerows(np.column_stack(list(self.signals.values())).tolist())
        return Path(path)


def match_resonance(plant: PlantConfig) -> tuple[PlantConfig, TuningResult | None]:
    """Apply ``operation.match_resonance``: the mold mass that puts the
    discretized beam's resonance at the target (the sources' per-n matching)."""
    target = plant.operation.match_resonance
    if target is None:
        return plant, None
    d = plant.discretization
    result = tune(plant, "mold_mass", target_resonance_hz=target, model=d.model, n=d.n)
    return plant.with_beam(mold_mass=result.value), result


def default_duration(plant: PlantConfig) -> float:
    """Long enough for the beam to settle, then two summary windows.

    The settling part is :data:`SETTLING_TIME_CONSTANTS` time constants
    ``1/σ`` of the slowest-decaying beam mode below the
    :data:`MAX_ORDER`-th harmonic of the reference (or the first mode, if
    higher): the modes the reference and its harmonics excite. Then
    ``2 × SUMMARY_PERIODS`` periods follow, and the total is rounded up to
    whole periods. The fast-decaying upper modes are not waited for.
    """
    d = plant.discretization
    found = modes(FdBeam(plant.beam, min(d.n, 50), d.model)).modes
    if not found:
        raise ConfigError("the beam model has no oscillatory mode to derive a duration from; give --duration")
    f_ref = plant.operation.reference_frequency
    band = max(MAX_ORDER * f_ref, found[0].damped_frequency_hz)
    decay = min(-m.eigenvalue.real for m in found if m.damped_frequency_hz <= band)
    if decay <= 0:
        raise ConfigError("the beam model has an undamped or unstable mode; give --duration")
    seconds = SETTLING_TIME_CONSTANTS / decay + 2 * SUMMARY_PERIODS / f_ref
    duration = math.ceil(seconds * f_ref - 1e-9) / f_ref
    schedule = plant.operation.frequency_schedule
    if schedule is not None:
        # The schedule's last change, then the summary windows at its final frequency.
        f_end = schedule[-1][1]
        duration = max(duration, schedule[-1][0] + 2 * SUMMARY_PERIODS / f_end)
    return duration


def _core_simulation(
    plant: PlantConfig,
    max_step: float | None = None,
    controller: str | None = None,
    *,
    integrator: str | None = None,
    probe: tuple[float, float, float] | None = None,
) -> _core.Simulation:
    """The core's simulation of ``plant``.

    ``controller="none"`` leaves the spool command to the caller
    (``set_command``) instead of the preset's law; ``integrator`` replaces
    the configured one; ``probe = (amplitude m, frequency Hz, phase deg)``
    adds ``amplitude·cos(2π f t + phase)`` to the reference. The filters are
    ``operation.filter_frequencies`` with ``operation.imc_phases`` (0 where
    not given: see :func:`moldosc.design.design_filters`).
    """
    op = plant.operation
    schedule = [tuple(p) for p in op.frequency_schedule] if op.frequency_schedule is not None else None
    return _core.Simulation(
        beam=plant.beam.to_core(),
        n=plant.discretization.n,
        scheme=plant.discretization.model,
        servo=plant.servo.to_core(),
        spool_dynamics=plant.servo.spool_dynamics,
        controller=controller or op.controller,
        gain=op.gain,
        imc_frequencies_hz=op.filter_frequencies,
        imc_zeta=op.imc_zeta,
        timing=op.timing,
        rate_hz=op.control_rate,
        reference_amplitude=op.reference_amplitude,
        reference_frequency_hz=op.reference_frequency,
        reference_offset=0.0,
        start=op.start,
        initial_pressures=(plant.servo.initial_pressure, plant.servo.initial_pressure),
        integrator=integrator or op.integrator,
        max_step=max_step,
        modal_cutoff_hz=op.modal_cutoff,
        imc_phases_deg=list(op.imc_phases or []),
        frequency_schedule=schedule,
        probe=probe,
        filters_follow_reference=op.imc_follow_reference,
    )


def simulate(plant: PlantConfig, duration: float | None = None, *, matched: bool = False,
             design=None) -> SimulationResult:
    """Run ``plant`` as its ``[operation]`` section says.

    Parameters
    ----------
    plant
        The configuration; ``operation.match_resonance`` is applied first
        unless ``matched`` says it already was.
    duration
        Simulated seconds; default :func:`default_duration`.
    design : moldosc.design.FilterDesign, optional
        The filters' design already made for ``plant`` (which is then
        ``design.plant``); without it an ``imc`` plant is designed here.

    Raises
    ------
    moldosc.errors.SimulationDiverged
        If the run leaves the model's domain; the message names the time.
    moldosc.design.ConditionViolated
        If a filter fails the technical condition (plain topology).
    """
    from moldosc.design import design_filters

    matching = None
    if not matched:
        plant, matching = match_resonance(plant)
    if design is not None:
        plant = design.plant
    elif plant.operation.controller == "imc":
        design = design_filters(plant)
        plant = design.plant
    if duration is None:
        duration = default_duration(plant)
    if not (math.isfinite(duration) and duration > 0):
        raise ConfigError(f"--duration {duration}: must be a finite number of seconds > 0")
    sim = _core_simulation(plant)
    steps = max(1, round(duration / sim.period))
    start = time.perf_counter()
    data = sim.run(steps)
    wall = time.perf_counter() - start
    signals = {name: np.ascontiguousarray(row) for name, row in zip(_core.Simulation.channels(), data)}
    return SimulationResult(plant, signals, matching, sim.substeps, sim.integrator, sim.integrator_order, wall, design)
