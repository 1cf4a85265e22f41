"""What every command shares: argument types, the error form, outputs, plants.

No physics here. Every error a user can cause ends in one line on stderr and
exit status 2 (argparse's own convention for bad arguments).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import NoReturn

import numpy as np

from moldosc.config import PlantConfig, load_plant, parse_override
from moldosc.errors import ConfigError, plain_number, printable
from moldosc.io import atomic_paths, check_output_dir, check_output_path, check_replaceable, is_stdout
from moldosc.limits import check_disk
from moldosc.tables import CONTROLLER_KINDS, MODAL_MAX_CELLS, SPECTRAL_MAX_DEGREE

EXIT_USAGE = 2

#: Exit status of an analysis whose answer is "no" (an unstable model, a violated condition),
#: so that scripts can branch on it; 2 stays the status of bad input.
EXIT_NEGATIVE = 1

#: Controller kinds with a law of their own (the external one is `serve --controller external`).
LAW_KINDS = [k for k, (_, _, external) in CONTROLLER_KINDS.items() if not external]

#: Library argument names → the flags that may set them, for error messages; an error names a flag
#: only where the command that failed has it (:func:`message`).
FLAGS = {
    "duration": "--duration",
    "frequency": "--frequency",
    "controller": "--controller",
    "rate_hz": "--rate",
    "watchdog_s": "--watchdog",
    "udp": "--udp",
    "udp_key": "--udp-key",
    "udp_allow": "--udp-allow",
    "cpu": "--cpu",
    "realtime": "--realtime",
    "allow_remote": "--allow-remote",
    "out": "--out",
    "param": "--param",
    "target": "--target-resonance / --target-peak-gain",
    "operation.match_resonance": "--match-resonance",
    # Configuration keys that a command's own flag sets (named only where the command has the flag).
    "operation.gain": "--gain",
    "operation.imc_zeta": "--imc-zeta",
    "operation.imc_frequencies": "--imc-frequencies",
    "operation.control_rate": "--rate",
    "operation.casting_speed": "--casting-speed",
    "operation.reference_amplitude": "--ref-amplitude",
    "operation.reference_frequency": "--ref-frequency",
    "operation.integrator": "--integrator",
    "discretization.n": "--n",
    "discretization.model": "--model",
    "cells": "--n",
    "users": "--users",
    "endpoint": "--opcua",
    "config_file": "--config",
    "override": "--set",
    "sample_rate": "--rate",
    "spec": "--spec",
    "orders": "--orders",
    "repeat": "--repeat",
    "points": "--points",
    "fmax": "--fmax",
    "fmin": "--fmin",
    "probe_amplitude": "--probe-amplitude",
    "cert_dir": "--cert-dir",
    "record": "--record",
    "start": "--start",
    "end": "--end",
    "grid": "--grid",
    "sample": "--sample",
    "samples": "--samples",
    "seed": "--seed",
    "method": "--method",
    "metric": "--metric",
    "design": "--design",
    "scheduler": "--scheduler",
    "tls_dir": "--tls-dir",
    "trusted_cluster": "--trusted-cluster",
    "workers": "--workers",
    "resume": "--resume",
    "vary": "--vary",
    "design_at": "--design-at",
    "within": "--within",
    "report": "--report",
    "zeta": "--zeta",
}


def message(exc: Exception, options: Iterable[str] = ()) -> str:
    """The error in one line; a library argument's key is shown with its flag
    when it is one of ``options``, the flags of the command that failed (the
    library's ``fmax`` is ``--fmax`` in `freqresp`, but a resonance matching
    inside `simulate` that failed must not send the user to a flag it lacks)."""
    text = printable(str(exc))
    key = getattr(exc, "key", None)
    if key in FLAGS and set(FLAGS[key].split(" / ")) & set(options):
        return f"{FLAGS[key]}: {text}"
    return text


def positive_float(text: str) -> float:
    try:
        value = plain_number(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (np.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"{text!r}: must be a finite number > 0")
    return value


def seconds(text: str) -> float:
    """A time [s] given on the command line: a finite number."""
    try:
        value = plain_number(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number of seconds") from None
    if not np.isfinite(value):
        raise argparse.ArgumentTypeError(f"{text!r}: must be a finite number of seconds")
    return value


def non_negative_seconds(text: str) -> float:
    """A time [s] from the start of a recording: finite and ≥ 0."""
    value = seconds(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"{text!r}: must be a finite number of seconds >= 0")
    return value


def whole_number(text: str, low: int, high: int | None, name: str = "") -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if value < low or (high is not None and value > high):
        allowed = f"from {low} to {high}" if high is not None else f"≥ {low}"
        raise argparse.ArgumentTypeError(f"{name}{value}: must be a whole number {allowed}")
    return value


def positive_int(text: str) -> int:
    return whole_number(text, 1, None)


def cells(text: str) -> int:
    return whole_number(text, 4, 20000, "n = ")


#: What ``--n`` allows, for the help of every command that has it (the models' own limits are checked with
#: the model: the modal integrator's cells, the spectral degree).
CELLS_HELP = (f"cells per half beam, 4 to 20000 (at most {MODAL_MAX_CELLS} for fd with the modal-etd2 integrator; "
              f"spectral: the polynomial degree, at most {SPECTRAL_MAX_DEGREE})")


def _listed(text: str, item: Callable[[str], float], example: str) -> list:
    """A comma-separated list: every entry given (no empty one between commas), each once."""
    parts = text.split(",")
    if not text.strip() or any(not part.strip() for part in parts):
        raise argparse.ArgumentTypeError(f"{text!r}: give values separated by single commas, e.g. {example}")
    values = [item(part) for part in parts]
    repeated = sorted({v for v in values if values.count(v) > 1})
    if repeated:
        raise argparse.ArgumentTypeError(f"{text!r}: {', '.join(f'{v:g}' for v in repeated)} given twice; give "
                                         "each value once")
    return values


def cell_list(text: str) -> list[int]:
    return _listed(text, cells, "20,35,100")


def frequency_list(text: str) -> list[float]:
    return _listed(text, positive_float, "9.2 or 8.7,13.05")


def version() -> str:
    from moldosc import _core

    return _core.__version__


class _Once(argparse.Action):
    """An option given once: argparse keeps the last of ``--csv a --csv b`` without a word (the first
    output is silently not written), and ``--json --json`` is a slip, not a louder request."""

    def __call__(self, parser, namespace, values, option_string=None):
        seen = namespace.__dict__.setdefault("_given", set())
        if self.dest in seen:
            parser.error(f"{option_string} given twice; give it once")
        seen.add(self.dest)
        super().__call__(parser, namespace, values, option_string)


class _StoreOnce(_Once, argparse._StoreAction):
    """A value option given once."""


class _FlagOnce(_Once, argparse._StoreTrueAction):
    """A switch given once."""


class Parser(argparse.ArgumentParser):
    """argparse with the project's error form: one line, then where the options are listed;
    an option that takes one value may be given once."""

    def add_argument(self, *args, **kwargs):
        if args and args[0].startswith("-") and kwargs.get("action", "store") == "store":
            kwargs["action"] = _StoreOnce
        elif args and args[0].startswith("-") and kwargs.get("action") == "store_true":
            kwargs["action"] = _FlagOnce
        return super().add_argument(*args, **kwargs)

    def parse_known_args(self, args=None, namespace=None):
        parsed, rest = super().parse_known_args(args, namespace)
        # A subcommand's parser finishes first: its flags are the ones its errors may name, and its
        # --help is where an unknown option sends the user.
        if not hasattr(parsed, "option_strings"):
            parsed.option_strings = frozenset(self._option_string_actions)
            parsed.innermost_parser = self
        return parsed, rest

    def parse_args(self, args=None, namespace=None):
        parsed, rest = self.parse_known_args(args, namespace)
        if rest:
            getattr(parsed, "innermost_parser", self).error(f"unrecognized arguments: {' '.join(rest)}")
        return parsed

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message}\n  (`{self.prog} --help` lists the options)\n")


@dataclasses.dataclass(frozen=True)
class Output:
    """An output a command declares (:func:`output_argument`)."""

    dest: str
    flag: str
    folder: bool
    suffixes: tuple[str, ...] | None
    #: ``-`` (:data:`moldosc.io.STDOUT`) sends it to standard output.
    stdout: bool
    #: A folder output's file names (every one it may write), checked against the folder before any work.
    files: tuple[str, ...] = ()
    #: Free space [bytes] the output needs at most, checked before any work (0: not known up front).
    room: int = 0


def output_argument(p: argparse.ArgumentParser, flag: str, metavar: str, help: str, *, folder: bool = False,
            suffixes: tuple[str, ...] | None = None, required: bool = False, default: str | None = None,
            stdout: bool = False, files: tuple[str, ...] = (), room: int = 0) -> None:
    """An output argument; every one is checked before the command starts (:func:`check_outputs`).

    ``stdout``: the value ``-`` writes the output to standard output; the command then prints
    nothing else there (:func:`stdout_taken`, :func:`say`). ``files``: the names a folder output
    may write, so that one of them squatted in an existing folder (a directory, link or special
    file of that name) is refused before the work, not after it. ``room``: the free space [bytes] it needs
    at most, checked before the work (a full disk found after 16 s of `reproduce` lost them).
    """
    if stdout:
        metavar, help = f"{metavar}|-", f"{help} (- : to standard output, instead of the printed summary)"
    action = p.add_argument(flag, metavar=metavar, help=help, required=required, default=default)
    outputs = list(p.get_default("outputs") or [])
    p.set_defaults(outputs=[*outputs, Output(action.dest, flag, folder, suffixes, stdout, files, room)])


def _stdout_outputs(args) -> list[str]:
    """The flags of this command's outputs that were given ``-`` (and accept it)."""
    return [o.flag for o in getattr(args, "outputs", []) if o.stdout and is_stdout(getattr(args, o.dest))]


def stdout_taken(args) -> bool:
    """Whether an output goes to standard output: then nothing else may (the summary is not printed)."""
    return bool(_stdout_outputs(args))


def last_run_of(args, t, signals):
    """``(t, signals)`` of a recording's last run (:func:`moldosc.recordings.last_run`), said on stderr where its
    session was reset; the whole recording otherwise."""
    from moldosc.recordings import last_run

    first = last_run(t)
    if not first:
        return t, list(signals)
    print(f"{args.file}: the session was reset or restored while recording (at sample {first}, time "
          f"{float(t[first - 1]):.6g} s → {float(t[first]):.6g} s): analysing its last run, samples {first} … "
          f"{len(t) - 1}", file=sys.stderr)
    return t[first:], [values[first:] for values in signals]


def say(args, text: str) -> None:
    """A message for the user: on standard output, or on stderr where an output holds standard output."""
    print(text, file=sys.stderr if stdout_taken(args) else sys.stdout)


def check_folder_output(value: str | os.PathLike, flag: str, files: Sequence[str] = (), room: int = 0) -> Path:
    """A folder output checked before the work: usable as a folder (:func:`moldosc.io.check_output_dir`), none
    of ``files`` squatted in it (:func:`moldosc.io.check_replaceable`), ``room`` bytes free for it."""
    path = check_output_dir(value, flag)
    check_replaceable(path, files, str(value))
    if room:
        check_disk(path, room, f"{flag} {value}", "free space or write elsewhere", key=flag.lstrip("-"))
    return path


def check_outputs(args) -> None:
    """Refuse unusable output paths before any work (the rule is :mod:`moldosc.io`'s)."""
    # Standard output holds one thing.
    on_stdout = [f"{flag} -" for flag in _stdout_outputs(args)] + (["--json"] if getattr(args, "json", False) else [])
    if len(on_stdout) > 1:
        raise ConfigError(f"{' and '.join(on_stdout)} would both write to standard output: give "
                          f"{on_stdout[0].split()[0]} a file name, or leave out {on_stdout[1].split()[0]}")
    # The command's inputs: no output may replace one.
    inputs = {resolved(getattr(args, name)): flag for name, flag in (("spec", "--spec"), ("config", "--config"),
                                                                      ("file", "the recording"))
              if getattr(args, name, None)}
    seen: dict[Path | tuple[int, int], str] = {}
    for o in getattr(args, "outputs", []):
        value = getattr(args, o.dest)
        if value is None:
            continue
        path = (check_folder_output(value, o.flag, o.files, o.room) if o.folder
                else check_output_path(value, o.flag, o.suffixes, stdout=o.stdout))
        if path is None:
            continue  # standard output
        if o.room and not o.folder:
            check_disk(path, o.room, f"{o.flag} {value}", "free space or write elsewhere", key=o.dest)
        where = resolved(path)
        for taken, by in ((inputs, "the input"), (seen, "the output")):
            if where in taken:
                raise ConfigError(f"{o.flag} = {str(value)!r} is {by} {taken[where]} too: give each file its own "
                                  "name")
        seen[where] = o.flag


def write_outputs(outputs: Sequence[tuple[str | None, Callable | None]],
                  before_stdout: Callable[[], object] | None = None) -> None:
    """Write each ``(destination, write)`` whose destination is given (``write`` may be None where
    it is not).

    The files first, all or none, so that a file that cannot be written leaves nothing on standard
    output: each ``write`` writes atomically itself (through :func:`moldosc.io.atomic_path`), so one
    file is written straight to its path, several through :func:`moldosc.io.atomic_paths` (``write``
    gets the temporary path; one temporary inside another only where it takes two); then
    ``before_stdout()`` (messages about the files, on stderr: a reader that stops reading standard
    output must not lose them) and the output that is ``-`` (``write`` gets standard output).
    """
    given = [(dest, write) for dest, write in outputs if dest is not None and write is not None]
    files = [(dest, write) for dest, write in given if not is_stdout(dest)]
    if len(files) == 1:
        [(dest, write)] = files
        write(dest)
    elif files:
        with atomic_paths([dest for dest, _ in files]) as temporaries:
            for tmp, (_, write) in zip(temporaries, files):
                write(tmp)
    for dest, write in given:
        if is_stdout(dest):
            if before_stdout is not None:
                before_stdout()
            write(sys.stdout)


def resolved(path) -> Path | tuple[int, int]:
    """What a path names: an existing file by its device and inode (a hard link to an input is that
    input), otherwise the path with links followed."""
    text = os.path.realpath(os.path.expanduser(os.fspath(path)))
    try:
        st = os.stat(text)
    except OSError:
        return Path(text)
    return (st.st_dev, st.st_ino)


def plant_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("preset", nargs="?", help="preset name (see `moldosc presets`)")
    override_arguments(p)


def override_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", metavar="FILE.toml", help="a plant file (may start from a preset with base = ...)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override one parameter, e.g. --set beam.mold_mass=2300 (repeatable)")


def plant_of(args) -> PlantConfig:
    return load_plant(args.preset, args.config, args.overrides)


def refuse_set_of_flag_keys(args, keys: dict[str, str]) -> None:
    """Refuse a ``--set`` of a key that a flag of this command decides (``keys``: key → flag): the flag
    (or its default) would win without a word."""
    for text in args.overrides:
        key = ".".join(parse_override(text)[0])
        if key in keys:
            raise ConfigError(f"{text!r}: {keys[key]} decides {key} in this command; give {keys[key]} instead",
                              key="override")


def beam_choice(args, plant: PlantConfig, default_model: str) -> tuple[str, int | None]:
    """The beam model and cells an analysis command evaluates.

    Its ``--model``/``--n``, or the same setting given as ``--set
    discretization.model=…``/``discretization.n=…`` (one setting, two
    spellings: a ``--set`` is never ignored), else ``default_model`` and the
    model's own cells. Both spellings of one setting together are refused, as
    :func:`moldosc.config.load_plant` refuses any key given twice.
    """
    overridden = {".".join(parse_override(text)[0]) for text in args.overrides}
    chosen: dict[str, object] = {}
    for flag, key in (("--model", "model"), ("--n", "n")):
        flag_value = getattr(args, key, None)
        if flag_value is not None and f"discretization.{key}" in overridden:
            raise ConfigError(f"discretization.{key} is given by {flag} {flag_value} and by --set: give it once",
                              key="override")
        chosen[key] = flag_value if flag_value is not None else (
            getattr(plant.discretization, key) if f"discretization.{key}" in overridden else None)
    model = str(chosen["model"] or default_model)
    if model == "analytic" and args.n is None and chosen["n"] is not None:
        raise ConfigError(f"discretization.n = {chosen['n']}: the analytic model this command evaluates has no "
                          "cells; name a discretized model with --model to evaluate it at n cells", key="override")
    return model, chosen["n"]  # type: ignore[return-value]


def print_json(data) -> None:
    print(json.dumps(data, indent=2))
