"""What the machine can do, checked before the work that needs it.

A computation whose size follows from the input (a dense matrix of the
model, a recording of the run) is refused up front when it cannot fit, with
the estimate in the message, instead of ending in an allocation failure
minutes later.
"""

from __future__ import annotations

from moldosc.errors import ConfigError

__all__ = ["available_memory", "check_memory"]


def available_memory() -> int | None:
    """Bytes the system can give without swapping (Linux ``MemAvailable``), or None where unknown."""
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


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
