"""What the machine can do, checked before the work that needs it.

A computation whose size follows from the input (a dense matrix of the
model, a recording of the run) is refused up front when it cannot fit, with
the estimate in the message, instead of ending in an allocation failure
minutes later.
"""

from __future__ import annotations

import logging
import os
import resource
import threading
from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

from moldosc.errors import ConfigError

__all__ = ["LONG_WORK_S", "announce_long_work", "available_memory", "check_disk", "check_memory", "existing_folder",
           "interruptible", "work_in_progress"]

#: Work estimated to take longer than this [s] is announced before it starts (:func:`announce_long_work`).
LONG_WORK_S = 10.0

#: The logger long work is announced on; the CLI shows it on stderr, a library user decides.
work_log = logging.getLogger("moldosc.work")

_WORKER = "moldosc-work"

_T = TypeVar("_T")


def _proc_kib(path: str, field: str) -> int | None:
    try:
        with open(path, encoding="ascii") as f:
            for line in f:
                if line.startswith(field):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


def available_memory() -> int | None:
    """Bytes this process can still allocate: the system's ``MemAvailable``
    (what it gives without swapping), or less under an address-space limit
    (``ulimit -v``), which an allocation hits first; None where unknown."""
    available = _proc_kib("/proc/meminfo", "MemAvailable:")
    soft, _ = resource.getrlimit(resource.RLIMIT_AS)
    if soft != resource.RLIM_INFINITY:
        used = _proc_kib("/proc/self/status", "VmSize:") or 0
        room = max(0, soft - used)
        available = room if available is None else min(available, room)
    return available


def existing_folder(path: str | os.PathLike) -> Path:
    """The folder ``path`` is (or an output at ``path`` goes into), else the nearest one above it that
    exists: the missing ones are made when the output is written, on that folder's file system."""
    folder = Path(os.path.abspath(os.fspath(path)))
    while not folder.is_dir() and folder != folder.parent:
        folder = folder.parent
    return folder


def check_disk(where: str | os.PathLike, needed_bytes: float, what: str, hint: str, key: str | None = None) -> None:
    """Refuse ``what`` when the file system of ``where`` (a folder, or an output's path: see
    :func:`existing_folder`) has less free space than ``needed_bytes``."""
    folder = existing_folder(where)
    try:
        stat = os.statvfs(folder)
    except OSError:
        return  # the output check reports an unusable folder
    free = stat.f_bavail * stat.f_frsize
    if needed_bytes > free:
        raise ConfigError(f"{what} needs up to {needed_bytes / 1e6:.3g} MB, more than the {free / 1e6:.3g} MB free "
                          f"in {os.fspath(folder)!r}: {hint}", key=key)


def check_memory(needed_bytes: float, what: str, hint: str, key: str | None = None) -> None:
    """Refuse ``what`` (a phrase naming the work and its size) when it needs more memory than there is.

    Raises
    ------
    ConfigError
        ``"{what} needs N GB, more than the M GB of memory available: {hint}"``, keyed by ``key``.
    """
    available = available_memory()
    if available is not None and needed_bytes > available:
        raise ConfigError(f"{what} needs {needed_bytes / 1e9:.3g} GB, more than the {available / 1e9:.3g} GB of "
                          f"memory available: {hint}", key=key)


def announce_long_work(seconds: float, what: str, hint: str) -> None:
    """Say, before it starts, that ``what`` takes about ``seconds`` (when more than :data:`LONG_WORK_S`).

    Work that fits the machine is not refused for its length, but nobody
    should wait minutes without knowing why: the estimate, the way to stop
    (a stop signal ends it at once) and ``hint``, how to make it shorter.
    """
    if seconds > LONG_WORK_S:
        span = (f"{seconds:.0f} s" if seconds < 120 else f"{seconds / 60:.2g} min" if seconds < 7200
                else f"{seconds / 3600:.3g} h")
        work_log.info("%s: about %s of work here (Ctrl-C stops it); %s", what, span, hint)


def interruptible(call: Callable[[], _T]) -> _T:
    """``call()`` in a worker thread, so that a stop signal is not held up by it.

    Python runs signal handlers in the main thread between bytecodes; one
    long call into a library that releases the GIL (NumPy's LAPACK: a dense
    eigen-analysis of minutes) would otherwise keep Ctrl-C and SIGTERM
    waiting until it returns. The main thread waits for it in 50 ms slices, takes
    the signal at once; the worker is a daemon and ends with the process.
    Outside the main thread it is a plain call.
    """
    if threading.current_thread() is not threading.main_thread():
        return call()
    outcome: dict[str, object] = {}
    done = threading.Event()

    def work() -> None:
        try:
            outcome["value"] = call()
        except BaseException as error:  # re-raised in the caller's thread
            outcome["error"] = error
        finally:
            done.set()

    # Not Thread.join: a signal raised inside join(timeout) marks the thread
    # stopped while it still runs (CPython 3.11), hiding it from work_in_progress.
    threading.Thread(target=work, name=_WORKER, daemon=True).start()
    while not done.wait(0.05):
        pass
    if "error" in outcome:
        raise outcome["error"]  # type: ignore[misc]
    return outcome["value"]  # type: ignore[return-value]


def work_in_progress() -> bool:
    """Whether a call that :func:`interruptible` gave up waiting for is still running."""
    return any(thread.name == _WORKER and thread.is_alive() for thread in threading.enumerate())
