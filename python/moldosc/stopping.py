"""Stop signals that are not lost.

A stop signal (Ctrl-C, SIGTERM, SIGHUP) is raised as an exception in the
main thread at the next bytecode. If that bytecode belongs to a finalizer
or a weakref callback (h5py's objects have many), Python prints "Exception
ignored in …" and goes on: the command then finished and wrote its outputs
as if no signal had come (a tester saw this in ~60 % of SIGTERMs during an
HDF5 write). The handler therefore also records the signal, and
:func:`checkpoint` raises a recorded one again: the output writers call it
before they commit a result, and the CLI after a command returns.
"""

from __future__ import annotations

import contextlib
import signal
from collections.abc import Iterator
from types import FrameType

__all__ = ["Stopped", "checkpoint", "clear", "handle", "quiet_unraisable", "saving"]

_pending: list[int] = []


class Stopped(KeyboardInterrupt):
    """A stop signal other than SIGINT, raised in the main thread.

    Being a :class:`KeyboardInterrupt`, it unwinds everything that Ctrl-C
    unwinds, the same way: ``finally`` blocks remove temporary outputs,
    ``serve`` writes its recording.
    """

    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


def _exception(signum: int) -> KeyboardInterrupt:
    return KeyboardInterrupt() if signum == signal.SIGINT else Stopped(signum)


def handle(signum: int, frame: FrameType | None) -> None:
    """The signal handler: record the signal, then raise it."""
    _pending.append(signum)
    raise _exception(signum)


def checkpoint() -> None:
    """Raise a stop signal that was recorded (and may have been swallowed by a finalizer)."""
    if _pending:
        raise _exception(_pending[0])


def clear() -> None:
    _pending.clear()


@contextlib.contextmanager
def saving() -> Iterator[None]:
    """Inside, the stops recorded so far do not hold up the writers: what a stop leaves to save (a sweep's
    finished rows) is committed. A new stop inside stops that too; the earlier ones are recorded again after."""
    saved = list(_pending)
    _pending.clear()
    try:
        yield
    finally:
        _pending[:0] = saved


def quiet_unraisable(hook):
    """An ``unraisablehook`` that drops the stop exceptions this module records (they are raised again at
    the next checkpoint) and passes everything else to ``hook``."""

    def unraisable(info) -> None:
        if isinstance(info.exc_value, KeyboardInterrupt) and _pending:
            return
        hook(info)

    return unraisable
