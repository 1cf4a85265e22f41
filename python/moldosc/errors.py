"""Exceptions of moldosc.

Every error a user can cause derives from :class:`MoldoscError`; the CLI turns
them into a one-line message and exit status 2 instead of a traceback.
"""

from moldosc._core import ParameterError as _CoreParameterError
from moldosc._core import SimulationDiverged, SingularSystemError

__all__ = [
    "MoldoscError",
    "ConfigError",
    "OutputError",
    "TuningError",
    "ParameterError",
    "SimulationDiverged",
    "SingularSystemError",
    "quoted",
]


class MoldoscError(Exception):
    """Base class of the errors moldosc reports to its user."""


class ConfigError(MoldoscError, ValueError):
    """A preset, configuration file, override or argument is invalid.

    ``key`` names the configuration key or library argument at fault
    (``operation.gain``, ``duration``), so that a front end can show it as
    its own flag; the message itself names the key, never a flag.
    """

    def __init__(self, message: str, key: str | None = None):
        # One line, whatever a message quotes (a parser's text, a file's contents): the CLI prints it as is.
        super().__init__(" ".join(str(message).split()))
        self.key = key


class OutputError(MoldoscError, OSError):
    """A result could not be written (a full disk, permissions changed while
    running); nothing half-written is left behind."""


class TuningError(MoldoscError, ValueError):
    """A parameter-matching target cannot be reached."""


def quoted(value: object, limit: int = 60) -> str:
    """A value the user gave, as it goes into an error message.

    Parameters
    ----------
    value
        The value (a string is shown as it is, anything else as ``str``).
    limit
        Characters kept; a longer value is cut and ends in ``…``.

    Returns
    -------
    str
        ``repr`` of the (cut) text: newlines and other unprintable characters
        are escaped, so an echoed value never breaks a one-line message, and
        a huge one never floods it.
    """
    text = value if isinstance(value, str) else str(value)
    if len(text) > limit:
        text = text[:limit] + "…"
    return repr(text)


def plain_number(text: str) -> float:
    """``text`` as a number written in ASCII digits, sign, point and exponent (or ``inf``/``nan``).

    Python's ``float`` also reads ``1_0`` as 10 and the digits of other
    scripts (``١٥``, ``１５``) as 15: in a recording's cell or a flag these
    are typing or encoding errors, not numbers, and are refused here as
    ``0x10`` is.

    Raises
    ------
    ValueError
        Whatever is not such a number.
    """
    if not text.isascii() or "_" in text:
        raise ValueError(f"not a number: {text[:40]!r}")
    return float(text)


def printable(text: str, limit: int = 2000) -> str:
    """``text`` for a terminal: control characters escaped (an escape sequence echoed from a file would
    recolour or rewrite the user's terminal; a newline would break the one-line form), cut to ``limit``."""
    shown = "".join(c if c.isprintable() else repr(c)[1:-1] for c in text[:limit])
    return shown + ("…" if len(text) > limit else "")


#: Raised by the core for a parameter or argument outside the model's range.
ParameterError = _CoreParameterError

#: Errors of the core that the CLI reports like its own.
CORE_ERRORS = (_CoreParameterError, SingularSystemError, SimulationDiverged)
