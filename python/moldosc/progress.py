"""Progress of long work: a callback the computation calls, a bar the command line draws.

The computations take a :data:`ProgressReport` (``report(fraction_done, what_now)``) and know nothing of
terminals; a stage of a larger job passes on :func:`within` its share. The command line draws the bar
(rich) on standard error when it is a terminal, and stays silent with ``--json`` or in a pipe or a log.
"""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Callable, Iterator

__all__ = ["ProgressReport", "silent", "terminal_progress", "within"]

#: ``report(fraction, what)``: the share of the work done so far (0 … 1) and what is being done now.
ProgressReport = Callable[[float, str], None]


def silent(fraction: float, what: str) -> None:
    """The report of work nobody watches."""


def within(report: ProgressReport, start: float, stop: float, prefix: str = "") -> ProgressReport:
    """A stage's report: its own 0 … 1 is ``start`` … ``stop`` of ``report``'s, its text after ``prefix``."""
    return lambda fraction, what: report(start + (stop - start) * fraction, f"{prefix}{what}")


@contextlib.contextmanager
def terminal_progress(title: str, quiet: bool = False) -> Iterator[ProgressReport]:
    """A progress bar on standard error while the block runs, cleared at its end; :func:`silent` when
    ``quiet`` or when standard error is not a terminal."""
    if quiet or not sys.stderr.isatty():
        yield silent
        return
    from rich.console import Console
    from rich.progress import BarColumn, Progress, TaskProgressColumn, TextColumn, TimeElapsedColumn

    columns = (TextColumn("{task.description}"), BarColumn(), TaskProgressColumn(), TimeElapsedColumn())
    with Progress(*columns, console=Console(file=sys.stderr, force_terminal=True), transient=True) as bar:
        task = bar.add_task(title, total=1.0)

        def report(fraction: float, what: str) -> None:
            bar.update(task, completed=min(max(fraction, 0.0), 1.0), description=f"{title}: {what}")

        yield report
