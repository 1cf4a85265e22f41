"""The ``moldosc`` command: parses arguments, calls the library, prints.

No physics here. Each module registers its commands (``register(sub)``) and
holds their functions; :mod:`moldosc.cli.common` holds what they share. Every
error a user can cause ends in one line on stderr and exit status 2.
"""

from __future__ import annotations

import argparse
import sys

from moldosc.cli import diagnose, jobs, model, serve, simulate
from moldosc.cli.common import EXIT_USAGE, Parser, check_outputs, message, version
from moldosc.errors import CORE_ERRORS, MoldoscError

__all__ = ["build_parser", "main"]


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(prog="moldosc", description="Software testbed for mold oscillation systems.")
    parser.add_argument("--version", action="version", version=f"moldosc {version()}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for commands in (model, simulate, diagnose, serve, jobs):
        commands.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        check_outputs(args)
        code = args.func(args)
    except (MoldoscError, *CORE_ERRORS) as exc:
        print(f"moldosc {args.command}: error: {message(exc)}", file=sys.stderr)
        return EXIT_USAGE
    except BrokenPipeError:
        return 0
    except KeyboardInterrupt:
        print(f"moldosc {args.command}: interrupted", file=sys.stderr)
        return 130
    return code or 0
