"""What every command shares: argument types, the error form, outputs, plants.

No physics here. Every error a user can cause ends in one line on stderr and
exit status 2 (argparse's own convention for bad arguments).
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
from typing import NoReturn

import numpy as np

from moldosc.config import PlantConfig, load_plant
from moldosc.errors import ConfigError
from moldosc.io import check_output_dir, check_output_path
from moldosc.tables import CONTROLLER_KINDS

EXIT_USAGE = 2

#: Exit status of an analysis whose answer is "no" (an unstable model, a violated condition),
#: so that scripts can branch on it; 2 stays the status of bad input.
EXIT_NEGATIVE = 1

#: Controller kinds with a law of their own (the external one is `serve --controller external`).
LAW_KINDS = [k for k, (_, _, external) in CONTROLLER_KINDS.items() if not external]

#: Library argument names → the flags that set them, for error messages.
FLAGS = {
    "duration": "--duration",
    "frequency": "--frequency",
    "controller": "--controller",
    "rate_hz": "--rate",
    "watchdog_s": "--watchdog",
    "udp": "--udp",
    "allow_remote": "--allow-remote",
    "out": "--out",
    "param": "--param",
    "target": "--target-resonance / --target-peak-gain",
    "cells": "--n",
    "users": "--users",
    "endpoint": "--opcua",
    "config_file": "--config",
    "override": "--set",
    "sample_rate": "--rate",
    "spec": "--spec",
    "start": "--start",
    "end": "--end",
    "orders": "--orders",
}


def message(exc: Exception) -> str:
    """The error in one line; a library argument's key is shown with its flag."""
    text = str(exc)
    key = getattr(exc, "key", None)
    if key in FLAGS:
        return f"{FLAGS[key]}: {text}"
    return text


def positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (np.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"{text!r}: must be a finite number > 0")
    return value


def cells(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if not 4 <= value <= 20000:
        raise argparse.ArgumentTypeError(f"n = {value}: must be an integer from 4 to 20000")
    return value


def cell_list(text: str) -> list[int]:
    return [cells(part) for part in text.split(",") if part.strip()]


def frequency_list(text: str) -> list[float]:
    values = [positive_float(part) for part in text.split(",") if part.strip()]
    if not values:
        raise argparse.ArgumentTypeError("give at least one frequency, e.g. 9.2 or 8.7,13.05")
    return values


def version() -> str:
    from moldosc import _core

    return _core.__version__


class Parser(argparse.ArgumentParser):
    """argparse with the project's error form: one line, then where the options are listed."""

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message}\n  (`{self.prog} --help` lists the options)\n")


def output_argument(p: argparse.ArgumentParser, flag: str, metavar: str, help: str, *, folder: bool = False,
            suffixes: tuple[str, ...] | None = None, required: bool = False, default: str | None = None) -> None:
    """An output argument; every one is checked before the command starts (:func:`check_outputs`)."""
    action = p.add_argument(flag, metavar=metavar, help=help, required=required, default=default)
    outputs = list(p.get_default("outputs") or [])
    p.set_defaults(outputs=[*outputs, (action.dest, flag, folder, suffixes)])


def check_outputs(args) -> None:
    """Refuse unusable output paths before any work (the rule is :mod:`moldosc.io`'s)."""
    # The command's inputs: no output may replace one.
    inputs = {resolved(getattr(args, name)): flag for name, flag in (("spec", "--spec"), ("config", "--config"),
                                                                      ("file", "the recording"))
              if getattr(args, name, None)}
    seen: dict[Path, str] = {}
    for dest, flag, folder, suffixes in getattr(args, "outputs", []):
        value = getattr(args, dest)
        if value is None:
            continue
        path = check_output_dir(value, flag) if folder else check_output_path(value, flag, suffixes)
        where = resolved(path)
        for taken, by in ((inputs, "the input"), (seen, "the output")):
            if where in taken:
                raise ConfigError(f"{flag} = {str(value)!r} is {by} {taken[where]} too: give each file its own name")
        seen[where] = flag


def resolved(path) -> Path:
    return Path(os.path.abspath(os.path.expanduser(os.fspath(path))))


def plant_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("preset", nargs="?", help="preset name (see `moldosc presets`)")
    override_arguments(p)


def override_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", metavar="FILE.toml", help="a plant file (may start from a preset with base = ...)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override one parameter, e.g. --set beam.mold_mass=2300 (repeatable)")


def plant_of(args) -> PlantConfig:
    return load_plant(args.preset, args.config, args.overrides)


def print_json(data) -> None:
    print(json.dumps(data, indent=2))
