"""The engine: a run specification in, the core's simulation, signals out.

A :class:`RunSpec` is the core's run specification (``moldosc-core``'s
``spec`` module) in its JSON text form: plant, controller, reference, solver,
start and duration, everything a run needs, small, picklable and independent
of the machine. :func:`build_spec` writes the spec of a configured plant *as
it is* (no resonance matching, no filter design: that is
:mod:`moldosc.prepare`); :func:`run` runs one and returns a :class:`RunResult`.
The spec is read and checked by the core, never by Python, so there is one
reader for every language.

This module knows the configuration below it and nothing above it.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import sys
import time
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from moldosc import _core
from moldosc.beam import lever_ratio, tracking_response
from moldosc.config import TRACKING_CONTROLLER, PlantConfig, validate_plant
from moldosc.errors import ConfigError, SingularSystemError
from moldosc.io import TEXT_INPUT_BYTES, check_input_file, write_csv, write_hdf5, write_text
from moldosc.limits import announce_long_work, check_disk, check_memory, existing_folder, interruptible
from moldosc.tables import CHANNEL_UNITS, CONTROLLER_KINDS, EXTERNAL_CONTROLLER, MODAL_INTEGRATOR, SECONDS_PER_VALUE

__all__ = ["SIGNAL_UNITS", "RunResult", "RunSpec", "build_spec", "core_simulation", "read_spec", "run", "runnable",
           "simulation_of"]

#: Sections of a configuration that describe the plant (what ``RunSpec.with_plant_changes`` may change).
PLANT_SECTIONS = ("beam", "servo", "discretization", "end_stops", "friction")

#: Recorded signals and their units (the core's channel table).
SIGNAL_UNITS: dict[str, str] = CHANNEL_UNITS


@dataclasses.dataclass(frozen=True)
class RunSpec:
    """One run, as the core's normalised JSON text (see the module docs).

    ``origin`` is the configuration the spec was prepared from, kept so that
    analyses of its result (casting speed, harmonics, labels) have it; the
    run itself reads only :attr:`text`.
    """

    text: str
    origin: dict[str, Any] | None = None

    def __post_init__(self) -> None:
        # Whatever constructs one, the text is the core's: checked and normalised.
        object.__setattr__(self, "text", _core.normalize_spec(self.text))

    def __hash__(self) -> int:
        return hash((self.text, json.dumps(self.origin, sort_keys=True)))

    @classmethod
    def from_text(cls, text: str, origin: dict[str, Any] | None = None) -> RunSpec:
        """Checked and normalised by the core."""
        return cls(text, origin)

    @property
    def data(self) -> dict[str, Any]:
        return json.loads(self.text)

    @property
    def digest(self) -> str:
        return _core.spec_digest(self.text)

    @property
    def duration_s(self) -> float | None:
        return self.data.get("duration_s")

    def without_end_stops(self) -> RunSpec:
        """This run as offline studies take it: it ends where the piston reaches the stroke end."""
        data = self.data
        data["plant"].pop("end_stops", None)
        return RunSpec.from_text(json.dumps(data), self.origin)

    def with_duration(self, duration_s: float) -> RunSpec:
        """The same run for another number of simulated seconds."""
        return RunSpec.from_text(json.dumps(self.data | {"duration_s": duration_s}), self.origin)

    def with_plant_changes(self, overrides: Sequence[str]) -> RunSpec:
        """This run on its plant changed by ``overrides`` (``section.key=value`` of :data:`PLANT_SECTIONS`), with
        its controller, filters, reference, solver and duration kept exactly as written: a design checked on
        another plant than the one it was made for (a sweep's row, a drifted caster).

        Keys of the run and its design (``operation.*``), a spec without its configuration, and a plant change
        that would change the controller as the spec writes it (the mold-tracking law's model is the plant's) are
        refused, naming the key."""
        from moldosc.config import apply_overrides, parse_override

        keys = [".".join(parse_override(text)[0]) for text in overrides]
        for key in keys:
            if key.split(".")[0] not in PLANT_SECTIONS:
                sections = ", ".join(PLANT_SECTIONS)
                raise ConfigError(f"{key}: with --spec only the plant's sections may change ({sections}); the "
                                  "rest, the operation above all (reference, controller, filters, rate), is the run "
                                  "and the design the spec holds as written: prepare a new spec for it (simulate "
                                  "PRESET --set … --write-spec)", key="override")
        config = self.config()
        if config is None:
            raise ConfigError("--set with --spec changes the plant of the configuration stored with the spec; this "
                              "spec has none (origin null): write it with `moldosc simulate … --write-spec`",
                              key="override")
        # A section the plant has not (friction: None) is one a --set starts, as in a configuration file.
        tables = {k: v for k, v in config.model_dump(mode="json").items() if v is not None}
        changed = validate_plant(apply_overrides(tables, overrides), "the spec's configuration with --set")
        data = self.data
        rebuilt = _rebuilt(changed, data, data["controller"]["kind"]).data
        moved = _first_difference({k: v for k, v in rebuilt.items() if k != "plant"},
                                  {k: v for k, v in data.items() if k != "plant"})
        if moved is not None:
            raise ConfigError(f"--set {', '.join(keys)} with --spec would change {moved} of the run as written (the "
                              "design depends on the plant there); prepare a new spec for the changed plant instead",
                              key="override")
        data["plant"] = rebuilt["plant"]
        return RunSpec.from_text(json.dumps(data), changed.model_dump(mode="json"))

    def config(self) -> PlantConfig | None:
        """The configuration of :attr:`origin`, validated (None without one)."""
        return None if self.origin is None else validate_plant(self.origin, "the spec's origin")

    def check_origin(self) -> None:
        """Refuse an origin that describes another run than the spec: the
        analyses read it (reference frequency, casting speed, labels), so
        the spec written again from it must be the spec itself."""
        config = self.config()
        if config is None:
            return
        data = self.data
        kind = data["controller"]["kind"]
        if kind != EXTERNAL_CONTROLLER and kind != config.operation.controller:
            raise ConfigError(f"origin: operation.controller = {config.operation.controller!r} but the spec's "
                              f"controller.kind is {kind!r}: the analyses would describe another run")
        # The external kind runs no law of the configuration's: the rest of the spec must still agree.
        rebuilt = _rebuilt(config, data, kind)
        if rebuilt.text != self.text:
            key = _first_difference(rebuilt.data, data) or "(top level)"
            raise ConfigError(f"origin: the configuration stored with the spec disagrees with it at {key}; "
                              "edit both alike, or write the spec again from the configuration")

    def to_json(self) -> str:
        """The file form: the spec and its origin."""
        return json.dumps({"spec": json.loads(self.text), "origin": self.origin}, indent=2) + "\n"

    def write(self, path: str | Path) -> Path:
        """The file form to ``path``, atomically."""
        return write_text(path, self.to_json())


def _rebuilt(config: PlantConfig, data: dict[str, Any], controller: str) -> RunSpec:
    """The spec ``config`` gives under ``controller`` with the solver, probe and duration of the spec ``data``."""
    probe = data["reference"].get("probe")
    return build_spec(config, controller=controller, max_step=data["solver"]["max_step"],
                      probe=None if probe is None else (probe["amplitude"], probe["frequency_hz"], probe["phase_deg"]),
                      duration_s=data["duration_s"])


def _first_difference(a: Any, b: Any, key: str = "") -> str | None:
    """The dotted key of the first place where ``a`` and ``b`` differ."""
    if isinstance(a, dict) and isinstance(b, dict):
        for k in list(a) + [k for k in b if k not in a]:
            found = _first_difference(a.get(k), b.get(k), f"{key}.{k}" if key else k)
            if found:
                return found
        return None
    if isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        for i, (x, y) in enumerate(zip(a, b)):
            found = _first_difference(x, y, f"{key}[{i}]")
            if found:
                return found
        return None
    return None if a == b else key


def read_spec(path: str | Path) -> RunSpec:
    """A spec from a ``--write-spec`` JSON file or from a result file
    (``simulate --out`` / ``serve --record`` HDF5, which store theirs)."""
    hdf5 = Path(path).suffix.lower() in (".h5", ".hdf5")
    path = check_input_file(path, "spec", None if hdf5 else TEXT_INPUT_BYTES)
    if hdf5:
        from moldosc.recordings import open_hdf5

        too_large = (f"spec file {path}: its spec attribute holds {{}} bytes; a run specification is read whole as "
                     f"text and may have at most {TEXT_INPUT_BYTES} ({TEXT_INPUT_BYTES // 2**20} MiB), as a spec "
                     "JSON file")
        try:
            with open_hdf5(path) as f:  # a killed `serve --record`'s .part.h5 as well
                if "spec" not in f.attrs:
                    raise ConfigError(f"spec file {path}: this result file stores no run specification")
                attribute = f.attrs.get_id("spec")
                # A fixed-size text's size is known before reading it; a variable-length one's only after.
                if not attribute.get_type().is_variable_str() and attribute.get_storage_size() > TEXT_INPUT_BYTES:
                    raise ConfigError(too_large.format(attribute.get_storage_size()))
                stored = f.attrs.get("spec")
        except OSError as exc:
            raise ConfigError(f"spec file {path}: cannot read as HDF5 ({exc})") from None
        if isinstance(stored, (bytes, np.bytes_)):
            try:
                stored = bytes(stored).decode("utf-8")
            except UnicodeDecodeError:
                raise ConfigError(f"spec file {path}: its spec attribute is not UTF-8 text") from None
        text = str(stored)
        if len(text.encode("utf-8", errors="surrogatepass")) > TEXT_INPUT_BYTES:
            raise ConfigError(too_large.format(len(text.encode("utf-8", errors="surrogatepass"))))
        return _spec_from_file_text(text, path)
    try:
        text = path.read_text(encoding="utf-8-sig")  # a byte-order mark, as some editors write, is dropped
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"spec file {path}: cannot read ({exc})") from None
    return _spec_from_file_text(text, path)


def _no_duplicates(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    keys = [k for k, _ in pairs]
    repeated = sorted({k for k in keys if keys.count(k) > 1})
    if repeated:
        raise ValueError(f"key {repeated[0]!r} given twice")
    return dict(pairs)


def _no_constant(name: str) -> None:
    raise ValueError(f"{name} is not a number a run can use (JSON has no {name})")


class _OutOfRange(ValueError):
    """A JSON number beyond a double's range (Python would read 1e400 as inf, which no run can use)."""

    def __init__(self, token: str):
        super().__init__(token)
        self.token = token


def _finite_float(token: str) -> float:
    value = float(token)
    if not math.isfinite(value):
        raise _OutOfRange(token)
    return value


def _double_int(token: str) -> int:
    value = int(token)
    if abs(value) > sys.float_info.max:
        raise _OutOfRange(token)
    return value


def _number_position(text: str, token: str) -> str:
    """``line L column C (char P)`` of the first number ``token`` in the JSON ``text`` outside its strings."""
    in_string = escaped = False
    for i, c in enumerate(text):
        if in_string:
            in_string = escaped or c != '"'
            escaped = not escaped and c == "\\"
        elif c == '"':
            in_string = True
        elif text.startswith(token, i) and (i == 0 or text[i - 1] in " \t\r\n,:[{"):
            line = text.count("\n", 0, i) + 1
            return f"line {line} column {i - (text.rfind(chr(10), 0, i) + 1) + 1} (char {i})"
    return "unknown position"


def _spec_from_file_text(text: str, path: Path) -> RunSpec:
    try:
        data = json.loads(text, object_pairs_hook=_no_duplicates, parse_constant=_no_constant,
                          parse_float=_finite_float, parse_int=_double_int)
    except json.JSONDecodeError as exc:
        raise ConfigError(f"spec file {path}: not JSON ({exc})") from None
    except _OutOfRange as exc:
        shown = exc.token if len(exc.token) <= 30 else exc.token[:29] + "…"
        raise ConfigError(f"spec file {path}: the number {shown} at {_number_position(text, exc.token)} is out of "
                          f"the range of a double (magnitude at most {sys.float_info.max:.4g})") from None
    except ValueError as exc:  # the hooks' refusals; integers beyond the digit limit
        raise ConfigError(f"spec file {path}: not a valid spec file ({' '.join(str(exc).split())[:120]})") from None
    except RecursionError:
        raise ConfigError(f"spec file {path}: nested deeper than any spec is; not a spec file") from None
    if not (isinstance(data, dict) and "spec" in data):
        raise ConfigError(f"spec file {path}: expected {{\"spec\": …, \"origin\": …}} as a written spec has it")
    extra = sorted(set(data) - {"spec", "origin"})
    if extra:
        raise ConfigError(f"spec file {path}: unknown key {extra[0]!r} beside spec and origin")
    origin = data.get("origin")
    if origin is not None and not isinstance(origin, dict):
        raise ConfigError(f"spec file {path}: `origin` must be a table or null")
    try:
        spec = RunSpec(json.dumps(data["spec"]), origin)
    except _core.ParameterError as exc:
        raise ConfigError(f"spec file {path}: {exc}") from None
    spec.check_origin()
    return spec


def build_spec(
    plant: PlantConfig,
    *,
    controller: str | None = None,
    integrator: str | None = None,
    max_step: float | None = None,
    probe: tuple[float, float, float] | None = None,
    duration_s: float | None = None,
    external_force: bool = False,
) -> RunSpec:
    """The spec of ``plant`` as configured.

    ``controller`` replaces ``operation.controller`` (``"none"``: the caller
    sets the spool command each step); ``integrator`` the configured one;
    ``probe = (amplitude m, frequency Hz, phase deg)`` adds
    ``amplitude·cos(2π f t + phase)`` to the reference. The filters are
    ``operation.filter_frequencies`` with ``operation.imc_phases`` (0 where
    not given: :mod:`moldosc.design` designs them). ``external_force``
    adds the input ``F_ext`` on the mold (0 at the start).
    """
    op = plant.operation
    kind = controller or op.controller
    filters = []
    if kind in CONTROLLER_KINDS and CONTROLLER_KINDS[kind][0]:  # a kind with filters (the core refuses others)
        phases = list(op.imc_phases or [0.0] * len(op.filter_frequencies))
        filters = [{"frequency_hz": f, "zeta": op.imc_zeta, "phase_deg": p}
                   for f, p in zip(op.filter_frequencies, phases)]
    schedule = ([list(p) for p in op.frequency_schedule] if op.frequency_schedule is not None
                else [[0.0, op.reference_frequency]])
    start: dict[str, Any] = {"kind": op.start}
    if op.start == "pressures":
        start |= {"pressure_a": plant.servo.initial_pressure, "pressure_b": plant.servo.initial_pressure}
    spec = {
        "format": 1,
        "name": plant.name,
        "plant": {
            "beam": plant.beam.model_dump(),
            "scheme": plant.discretization.model,
            "n": plant.discretization.n,
            "servo": plant.servo.model_dump(exclude={"spool_dynamics", "initial_pressure"}),
            "spool_dynamics": plant.servo.spool_dynamics,
            **({"end_stops": plant.end_stops.to_spec()}
               if plant.end_stops is not None and plant.end_stops.model == "contact" else {}),
            **({"friction": plant.friction.to_spec(op.casting_speed)} if plant.friction is not None else {}),
            **({"external_force": 0.0} if external_force else {}),
        },
        "controller": {
            "kind": kind,
            "timing": op.timing,
            "rate_hz": op.control_rate,
            "gain": None if kind == EXTERNAL_CONTROLLER else op.gain,
            "filters": filters,
            "follow_reference": op.imc_follow_reference,
            **({"tracking": _tracking_spec(plant, schedule, stepped=duration_s is None)}
               if kind == TRACKING_CONTROLLER else {}),
        },
        "reference": {
            "kind": "oscillation",
            "amplitude": op.reference_amplitude,
            "offset": 0.0,
            "frequency_schedule": schedule,
            "probe": None if probe is None else dict(zip(("amplitude", "frequency_hz", "phase_deg"), probe)),
            **({} if op.waveform.kind == "sinusoidal" else {"waveform": op.waveform.to_spec()}),
        },
        "solver": {"integrator": integrator or op.integrator, "max_step": max_step,
                   "modal_cutoff_hz": op.modal_cutoff},
        "start": start,
        "duration_s": duration_s,
    }
    try:
        return RunSpec.from_text(json.dumps(spec), json.loads(plant.model_dump_json()))
    except _core.ParameterError as exc:
        arguments = {"probe": probe, "duration_s": duration_s, "max_step": max_step, "integrator": integrator,
                     "controller": controller}
        key = _argument_at_fault(str(exc), {k for k, v in arguments.items() if v is not None})
        if key is None:
            raise  # the plant's own (validated as a configuration): the core's words name its key
        raise ConfigError(f"{key} = {arguments[key]!r}: {str(exc).removeprefix('run specification: ')}",
                          key=key) from None


#: The spec's keys each argument of :func:`build_spec` fills.
_SPEC_KEYS = {"reference.probe": "probe", "duration_s": "duration_s", "solver.max_step": "max_step",
              "solver.integrator": "integrator", "controller.kind": "controller"}


def _argument_at_fault(message: str, given: set[str]) -> str | None:
    """The argument of :func:`build_spec` the core's refusal of the spec (``run specification: `KEY`: …``) is
    about: the one that filled KEY; with a probe, any refusal of the reference (the plant's own reference passed
    its configuration's checks, so the probe's amplitude is what no longer fits the stroke)."""
    if not message.startswith("run specification: `"):
        return None
    path = message.removeprefix("run specification: `").partition("`")[0]
    for prefix, argument in _SPEC_KEYS.items():
        if (path == prefix or path.startswith(prefix + ".")) and argument in given:
            return argument
    return "probe" if "probe" in given and path.startswith("reference.") else None


def _tracking_spec(plant: PlantConfig, schedule: list[list[float]], stepped: bool) -> dict[str, Any]:
    """The mold-tracking law's model: the lever and the beam's response at its orders over the scales the
    schedule reaches (a stepped run's: the frequencies an operator may set, ``served_frequencies``)."""
    op = plant.operation
    frequencies = [f_hz for _, f_hz in schedule] + (list(op.served_frequencies()) if stepped else [])
    scales = [f_hz / op.reference_frequency for f_hz in frequencies]
    measured = op.tracking_adaptation_rate is not None
    return {
        "lever": lever_ratio(plant),
        "response": tracking_response(plant, op.tracking_orders, (min([1.0, *scales]), max([1.0, *scales]))),
        "adaptation_rate_per_s": op.tracking_adaptation_rate,
        "estimation_rate_per_s": op.tracking_estimation_rate if measured else None,
    }


def core_simulation(spec: RunSpec) -> _core.Simulation:
    """The core's simulation of ``spec``, at its initial state.

    Building reduces a large beam to its modes (seconds to minutes at big n,
    without the GIL): in a worker, so that a stop signal does not wait for it.
    """
    try:
        return interruptible(lambda: _core.Simulation(spec.text))
    except SingularSystemError as exc:
        if spec.data["solver"]["integrator"] != MODAL_INTEGRATOR:
            raise
        # The modal reduction's eigen-solver failing is a property of the beam it was given (modes spread over
        # too many decades: a beam far stiffer, shorter or lighter than any oscillator's), not a fault of the run.
        beam = spec.data["plant"]["beam"]
        shown = ", ".join(f"beam.{k} = {beam[k]:g}" for k in ("youngs_modulus", "half_length", "density") if k in beam)
        raise ConfigError(f"{MODAL_INTEGRATOR} could not reduce this beam to its modes ({exc}): its parameters "
                          f"({shown}) may be far from a real oscillator's; check them, or use operation.integrator = "
                          "\"rk4\"", key="operation.integrator") from None


def simulation_of(plant: PlantConfig, **spec_options: Any) -> _core.Simulation:
    """``core_simulation(build_spec(plant, ...))``: a loop to step by hand."""
    return core_simulation(build_spec(plant, **spec_options))


@dataclasses.dataclass(frozen=True)
class RunResult:
    """Signals of one run and what produced them.

    Attributes
    ----------
    config : PlantConfig
        The configuration the spec was prepared from (mold mass matched,
        filters designed, if asked).
    spec : RunSpec
        What ran; it re-runs bit for bit.
    signals : dict of str to ndarray
        One array per channel of :data:`SIGNAL_UNITS`, sampled every control
        period (continuous timing: every output period) from ``t = 0``.
    substeps : int
        Integrator substeps per sample period.
    integrator : str
        Name of the integrator; ``integrator_order`` its declared order.
    wall_s : float
        Wall-clock time of the integration itself.
    """

    config: PlantConfig
    spec: RunSpec
    signals: dict[str, np.ndarray]
    substeps: int
    integrator: str
    integrator_order: int
    wall_s: float

    @property
    def time(self) -> np.ndarray:
        return self.signals["time"]

    @property
    def duration_s(self) -> float:
        t = self.signals["time"]
        return float(t[-1] + (t[1] - t[0])) if t.size > 1 else 0.0

    @property
    def sample_rate_hz(self) -> float:
        return float(self.spec.data["controller"]["rate_hz"])

    @property
    def label(self) -> str:
        op = self.config.operation
        if op.controller == "p":
            return f"P (K = {op.gain:g})"
        if op.controller == TRACKING_CONTROLLER:
            learnt = ("beam model alone" if op.tracking_adaptation_rate is None
                      else f"learnt from the mold at μ = {op.tracking_adaptation_rate:g} 1/s")
            return (f"mold-referenced tracking of orders 1–{op.tracking_orders} (K = {op.gain:g}, ζ = {op.imc_zeta:g}, "
                    f"{learnt})")
        freqs = ", ".join(f"{f:g}" for f in op.filter_frequencies)
        kind = "modified-topology filters" if op.imc_topology == "modified" else "IMC filter"
        return f"P + {kind} (K = {op.gain:g}, ζ = {op.imc_zeta:g}, ω = 2π·{freqs} Hz)"

    def metadata(self) -> dict[str, Any]:
        """Everything but the signals, JSON-ready."""
        return {
            "config": json.loads(self.config.model_dump_json()),
            "substeps": self.substeps,
            "integrator": self.integrator,
            "integrator_order": self.integrator_order,
            "wall_s": self.wall_s,
            "duration_s": self.duration_s,
            "units": SIGNAL_UNITS,
        }

    def to_hdf5(self, path: str | Path, summary: dict | None = None) -> Path:
        """Write all signals (``/signals/NAME``, with units), the spec
        (attribute ``spec``, with ``spec_origin``) and the metadata (JSON
        attributes) to ``path``, atomically."""
        def build(f) -> None:
            group = f.create_group("signals")
            for name, values in self.signals.items():
                ds = group.create_dataset(name, data=values, compression="gzip", shuffle=True)
                ds.attrs["unit"] = SIGNAL_UNITS[name]
            f.attrs["moldosc_version"] = _core.__version__
            f.attrs["spec"] = self.spec.to_json()
            f.attrs["metadata"] = json.dumps(self.metadata())
            if summary is not None:
                f.attrs["summary"] = json.dumps(summary)

        return write_hdf5(path, build)

    def to_csv_rows(self) -> Iterator[list]:
        """The header (every signal as ``NAME [unit]``), then one row per sample.

        Made a block of rows at a time: a row of Python floats takes ~4× the
        memory of the samples, so the whole table at once would be the run's
        largest allocation.
        """
        yield [f"{name} [{SIGNAL_UNITS[name]}]" for name in self.signals]
        columns = list(self.signals.values())
        for start in range(0, len(columns[0]) if columns else 0, CSV_BLOCK_ROWS):
            yield from np.column_stack([c[start:start + CSV_BLOCK_ROWS] for c in columns]).tolist()

    def to_csv(self, target: str | os.PathLike | TextIO) -> None:
        """Write :meth:`to_csv_rows` to a path (atomically) or an open text stream."""
        write_csv(target, self.to_csv_rows())


#: Rows of a run's CSV made at once (:meth:`RunResult.to_csv_rows`).
CSV_BLOCK_ROWS = 4096

#: Copies of the recording alive at once while a run's signals are handed over (the core's, NumPy's rows).
RECORDING_COPIES = 2


#: Bytes per sample of the summary's window that its harmonic fits take (a basis of a mean, a trend and six
#: harmonics, 14 columns, and the solver's copies of it); measured: `simulate --rate 1e6 --duration 3` peaks at
#: 1.20 GB (`/usr/bin/time -f %M`), the recording's two copies 0.67 GB of it.
SUMMARY_BYTES_PER_SAMPLE = 14 * 8 * 3

#: Periods of the lowest reference frequency one of the summary's fits spans (its windows are fitted one at a
#: time: 10 periods, and one more for the casting metrics).
SUMMARY_PERIODS = 11


def _check_recording_fits(spec: RunSpec, duration_s: float, rate_hz: float) -> None:
    """Refuse, before the run, a recording and its summary larger than the memory there is."""
    samples = duration_s * rate_hz
    reference = spec.data.get("reference", {})
    lowest = min((f for _, f in reference.get("frequency_schedule", [])), default=None)
    window = duration_s if not lowest else min(duration_s, SUMMARY_PERIODS / lowest)
    check_memory(samples * len(SIGNAL_UNITS) * 8 * RECORDING_COPIES + window * rate_hz * SUMMARY_BYTES_PER_SAMPLE,
                 f"the recording of duration = {duration_s:g} s at {rate_hz:g} Hz ({samples:.3g} samples of "
                 f"{len(SIGNAL_UNITS)} channels) and its summary", "shorten the run or lower the rate",
                 key="duration")


#: Bytes a sample of one signal takes: in the HDF5 file 7 (gzip with shuffle took 5.33 on the testbed's run,
#: 8 uncompressed), in the CSV 25 (``repr`` of a double is at most 24 characters, then a separator; 18.1 on the
#: same run): within 1.4× of what is written.
FILE_BYTES_PER_CELL = {"hdf5": 7, "csv": 25}


def check_recording_files(spec: RunSpec, hdf5: str | None, table: str | None) -> None:
    """Refuse, before the run, result files larger than the free space where they go.

    Files on one file system share its free space, so their sizes add up there.
    """
    if spec.duration_s is None:
        return
    cells = spec.duration_s * spec.data["controller"]["rate_hz"] * len(SIGNAL_UNITS)
    needed: dict[int, tuple[Path, float, list[str]]] = {}
    for path, kind, flag in ((hdf5, "hdf5", "--out"), (table, "csv", "--csv")):
        if not path or path == "-":
            continue
        folder = existing_folder(path)
        device = os.stat(folder).st_dev
        _, total, flags = needed.get(device, (folder, 0.0, []))
        needed[device] = (folder, total + cells * FILE_BYTES_PER_CELL[kind], [*flags, flag])
    for folder, total, flags in needed.values():
        check_disk(folder, total, f"{' and '.join(flags)} of {spec.duration_s:g} s at "
                   f"{spec.data['controller']['rate_hz']:g} Hz", "free space, write elsewhere or shorten the run",
                   key=flags[0].lstrip("-"))


def runnable(spec: RunSpec) -> _core.Simulation:
    """The core's simulation of ``spec`` if it can run as a batch run (a
    duration, a control law, a recording that fits in memory), else the
    reason as a :class:`ConfigError`."""
    duration = spec.duration_s
    if duration is None:
        raise ConfigError("duration_s: the spec has no duration (it was made for a stepped run); give one",
                          key="duration")
    if spec.data["controller"]["kind"] == EXTERNAL_CONTROLLER:
        raise ConfigError(f"controller.kind = {EXTERNAL_CONTROLLER!r}: the command comes from outside at every step; "
                          "a batch run needs a control law (p, imc)", key="controller")
    _check_recording_fits(spec, duration, spec.data["controller"]["rate_hz"])
    return core_simulation(spec)


#: Wall time a piece of a run takes between the moments Python can act on Ctrl-C or SIGTERM (the core runs
#: without the interpreter; a signal waits for it to return).
CHUNK_SECONDS = 0.25

def _run_interruptibly(sim: _core.Simulation, steps: int) -> np.ndarray:
    """``sim.run(steps)`` in pieces of about :data:`CHUNK_SECONDS`, into one array.

    The pieces continue one state, so the record is the one ``sim.run(steps)``
    gives, bit for bit; a stop signal takes effect between them.
    """
    per_step = max(1, sim.substeps) * max(1, len(sim.state)) * SECONDS_PER_VALUE
    announce_long_work(steps * per_step, f"the run of {steps} steps ({sim.integrator}, {len(sim.state)} state "
                       f"values, {sim.substeps} substeps per step)", "a shorter run, fewer cells or the modal "
                       "integrator take less")
    chunk = max(1, int(CHUNK_SECONDS / per_step))
    out = np.empty((len(_core.Simulation.channels()), steps))
    for begin in range(0, steps, chunk):
        end = min(steps, begin + chunk)
        out[:, begin:end] = sim.run(end - begin)
    return out


def run(spec: RunSpec, config: PlantConfig | None = None) -> RunResult:
    """Run ``spec`` for its ``duration_s``; ``config`` defaults to its origin."""
    sim = runnable(spec)
    duration = float(spec.data["duration_s"])  # present: runnable checked it
    config = config if config is not None else spec.config()
    if config is None:
        raise ConfigError("origin: the spec carries no configuration to analyse its result with")
    steps = max(1, round(duration / sim.period))
    start = time.perf_counter()
    data = _run_interruptibly(sim, steps)
    wall = time.perf_counter() - start
    signals = {name: np.ascontiguousarray(row) for name, row in zip(_core.Simulation.channels(), data)}
    return RunResult(config, spec, signals, sim.substeps, sim.integrator, sim.integrator_order, wall)
