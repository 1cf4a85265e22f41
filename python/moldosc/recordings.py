"""Reading plant recordings (CSV, MATLAB .mat, HDF5) into named signals.

A recording holds columns (CSV), variables (.mat) or datasets (HDF5). A
column is chosen by name; a unit in the name (``piston [mm]``, or an HDF5
``unit`` attribute) converts it to SI. Time comes from a column named
``time`` or ``t`` or, if there is none, from the sample rate the caller gives.

What a recording may hold is decided here, once, for every format. Each
format's reader only turns the file into named arrays, and says why it left
out what it could not use; the rules below apply to whatever it returns.

* The file is a regular, readable file (not a directory or a FIFO).
* A column is a real vector of at least :data:`MIN_SAMPLES` samples. NaN (an
  empty cell, ``NaN``) is a missing sample; ``±inf`` is refused, with the
  line (CSV) or sample where it is.
* A CSV file is UTF-8 text (a byte-order mark is ignored) with one header row
  of unique column names, then rows of exactly as many cells, separated by
  ``,`` (or ``;`` or a tab, if the header uses that instead), each cell a
  number with a decimal point or empty; ``#`` starts a comment line.
* A .mat or HDF5 entry that is not such a vector (complex, a matrix, text, a
  single value, a struct) is not a column; the reason is shown if it is asked
  for. Nor is an HDF5 dataset whose data lie in other files (external storage,
  virtual datasets) or an external link: only the file given is read.
* An HDF5 entry with a ``MATLAB_class`` attribute (a v7.3 MAT-file is HDF5) is
  a MATLAB variable: only the numeric classes (double, single, int*, uint*)
  may be signals; char, logical, cell, struct (and the datasets a struct
  holds), objects are not, nor MATLAB's own ``#refs#`` storage, and a
  variable marked ``MATLAB_empty`` is empty (it stores its dimensions).
* Signals used together have one sample each per time step (equal length).
* A time column is in seconds unless its unit says otherwise (``time [ms]``,
  ``time [us]``, an HDF5 ``unit`` attribute). Its sample rate lies within
  :data:`MIN_RATE_HZ` … :data:`MAX_RATE_HZ`, the rates ``--rate`` allows; one
  without a unit must step by less than 1 (a step of 1 or more is 1 Hz
  sampling or slower as seconds: the ticks of a millisecond or microsecond
  clock, taken as seconds, would scale every frequency by 1000 or 10⁶), else
  it is refused with a request for its unit, never read as seconds.
* A time column increases strictly and lies on a uniform grid: every time is
  within :data:`JITTER_LIMIT` sample periods of ``t₀ + k·Δt``. Whole missing
  samples (gaps) are allowed and become NaN, up to :data:`MAX_MISSING` of the
  record.
* A signal's values are plausible for what it is (:data:`SIGNAL_LIMITS`): a
  position of a mold oscillator within ±1 m, an acceleration within
  ±1000 m/s², which also keeps every sum of squares the analysis forms finite;
  and, unless it is zero, some value above :data:`SIGNAL_FLOOR`.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import io
import math
import re
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path

import numpy as np

from moldosc.errors import ConfigError, plain_number
from moldosc.io import check_input_file
from moldosc.limits import check_memory

__all__ = ["Recording", "Sampling", "check_signal", "read_recording", "sample_times", "uniform_sampling"]

#: Factors to SI of the units a recording may use.
UNIT_FACTORS = {
    "m": 1.0, "mm": 1e-3, "um": 1e-6, "µm": 1e-6, "μm": 1e-6, "s": 1.0, "ms": 1e-3, "us": 1e-6, "µs": 1e-6,
    "μs": 1e-6,
    "m/s": 1.0, "mm/s": 1e-3, "m/s^2": 1.0, "m/s2": 1.0, "mm/s^2": 1e-3, "mm/s2": 1e-3, "g": 9.80665,
    "Pa": 1.0, "kPa": 1e3, "MPa": 1e6, "bar": 1e5, "psi": 6894.757293168361, "N": 1.0, "kN": 1e3,
}
ACCELERATION_UNITS = {"m/s^2", "m/s2", "mm/s^2", "mm/s2", "g"}
#: The units a column of each kind may declare (a declared unit of another quantity is refused, not converted).
KIND_UNITS = {
    "position": {"m", "mm", "um", "µm", "μm"},
    "acceleration": ACCELERATION_UNITS,
    "pressure": {"Pa", "kPa", "MPa", "bar", "psi"},
    "force": {"N", "kN"},
    "time": {"s", "ms", "us", "µs", "μs"},
}
TIME_NAMES = ("time", "t")

#: Fewest samples a column holds.
MIN_SAMPLES = 2

#: Most samples of one column (a corrupt .mat or HDF5 header may claim any size).
MAX_SAMPLES = 50_000_000

#: Memory the careful CSV reader takes per byte of file at most (Python strings per cell; measured
#: 798 MB peak for a 33 MB, 1e6-row file of three columns).
CSV_MEMORY_PER_BYTE = 25

#: Largest distance of a recorded time from the uniform grid, in sample periods.
JITTER_LIMIT = 0.25

#: Largest share of a record's samples that may be missing (NaN or in gaps of the time column).
MAX_MISSING = 0.5

#: Largest magnitude (SI) of each kind of signal, and its unit.
_SMALLEST_THING = {"position": "a motion", "acceleration": "an acceleration", "pressure": "a pressure",
                   "force": "a force"}
SIGNAL_LIMITS = {"position": (1.0, "m"), "acceleration": (1000.0, "m/s²"), "pressure": (1e9, "Pa"),
                 "force": (1e8, "N")}

#: Below this largest magnitude (SI) a signal that is not zero is no measurement of a mold oscillator: a
#: picometre, or a picometre per second squared, is a millionth of what its sensors resolve (an LVDT ~1 µm);
#: such values come from a wrong unit or from numbers that are not the signal (a tester's 1e-303 m sine).
SIGNAL_FLOOR = 1e-12

_NAME_UNIT = re.compile(r"^\s*(.*?)\s*\[([^\]]*)\]\s*$")

#: Text of a location in a recording: sample index (0-based) → "line 17" or "sample 17".
Where = Callable[[int], str]


def _sample(i: int) -> str:
    return f"sample {i + 1}"


def _split_unit(label: str) -> tuple[str, str | None]:
    m = _NAME_UNIT.match(label)
    return (m.group(1), m.group(2).strip()) if m else (label.strip(), None)


def _short(text: object, limit: int = 60) -> str:
    """``text`` on one line, at most ``limit`` characters (file contents and parser messages)."""
    flat = " ".join(str(text).split())
    return flat if len(flat) <= limit else flat[: limit - 1] + "…"


@contextlib.contextmanager
def _reading(path: Path, kind: str) -> Iterator[None]:
    """Whatever a format's library raises on bad bytes, as one line naming the file."""
    try:
        yield
    except ConfigError:
        raise
    except MemoryError:
        raise ConfigError(f"{path}: too large to read into memory") from None
    except Exception as exc:  # noqa: BLE001 - scipy.io and h5py raise many unrelated types on bad bytes
        raise ConfigError(f"{path}: not a readable {kind} file ({_short(exc, 120) or type(exc).__name__})") from None


class _NotASignal(ConfigError):
    """What a column read when asked for turned out to be (complex numbers), told as its reason."""

    def __init__(self, reason: str):
        super().__init__(reason)
        self.reason = reason


#: Memory HDF5 takes per chunk while it reads a chunked dataset (its chunk index and cache), measured with
#: `/usr/bin/time -f %M` reading 2·10⁵ samples stored in chunks of one: 790 MB above the interpreter's.
HDF5_BYTES_PER_CHUNK = 4096


class _Stored(Mapping[str, np.ndarray]):
    """Columns of a file read when first asked for.

    A file may hold far more than a command uses (an HDF5 file of a hundred
    datasets, or one whose compressed chunks decode to gigabytes): only what
    is asked for is decoded, each after checking the memory its declared size
    needs.
    """

    def __init__(self, source: str, sizes: dict[str, int], load: Callable[[str], np.ndarray],
                 chunks: dict[str, int] | None = None):
        self._source, self._sizes, self._load = source, sizes, load
        self._chunks = chunks or {}
        self._loaded: dict[str, np.ndarray] = {}

    def __getitem__(self, name: str) -> np.ndarray:
        if name not in self._loaded:
            size, chunks = self._sizes[name], self._chunks.get(name, 0)
            # The chunks are named where their index is a good part of the need.
            stored = f", in {chunks} chunks" if HDF5_BYTES_PER_CHUNK * chunks > 0.1 * 8.0 * size else ""
            check_memory(8.0 * size + HDF5_BYTES_PER_CHUNK * chunks,
                         f"{self._source}: column {name!r} ({size} samples{stored})",
                         "this recording is larger than this machine can analyse at once: cut it into shorter parts"
                         + (" or store it in larger chunks" if stored else ""))
            self._loaded[name] = self._load(name)
        return self._loaded[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._sizes)

    def __len__(self) -> int:
        return len(self._sizes)


@dataclasses.dataclass(frozen=True)
class Recording:
    """Columns of a recording as stored, with the unit each declares
    (converted to SI when a column is asked for).

    Attributes
    ----------
    source
        The file, as named in messages.
    columns, units
        Each column (1-D float, NaN = missing sample) and its declared unit.
    skipped
        Entries of the file that are not columns, with the reason.
    lines
        The file line of each row (CSV), so messages can point at it.
    """

    source: str
    columns: Mapping[str, np.ndarray]
    units: dict[str, str | None]
    skipped: dict[str, str] = dataclasses.field(default_factory=dict)
    lines: np.ndarray | None = None

    def names(self) -> list[str]:
        return list(self.columns)

    def where(self, i: int) -> str:
        """Where row ``i`` (0-based) is in the file."""
        return f"line {int(self.lines[i])}" if self.lines is not None and 0 <= i < self.lines.size else _sample(i)

    def get(self, name: str, what: str, kind: str | None = None) -> np.ndarray:
        """Column ``name`` in SI, or a clear error.

        ``what`` says what it is for (in messages); ``kind`` (a key of
        :data:`SIGNAL_LIMITS`) checks its values are plausible for it.
        """
        key = self._key(name)
        if key is None:
            reason = self._skipped_reason(name)
            if reason is not None:
                raise ConfigError(f"{self.source}: {reason[0]!r} cannot be the {what}: {reason[1]}")
            there = ", ".join(self.names()) or "(none)"
            unusable = f"; not signals: {', '.join(self.skipped)}" if self.skipped else ""
            raise ConfigError(f"{self.source}: no column {name!r} for the {what}; available: {there}{unusable}")
        try:
            values = self.columns[key]
        except _NotASignal as exc:
            raise ConfigError(f"{self.source}: {key!r} cannot be the {what}: {exc.reason}") from None
        label = f"{self.source}: column {key!r}"
        infinite = np.isinf(values)
        if infinite.any():
            i = int(np.argmax(infinite))
            raise ConfigError(f"{label}, {self.where(i)}: {values[i]} is not a measurement; allowed: finite "
                              "numbers (an empty cell or NaN marks a missing sample)")
        unit = self.units.get(key)
        if kind is not None and unit not in (None, "", "-") and unit in UNIT_FACTORS and unit not in KIND_UNITS[kind]:
            raise ConfigError(f"{label} declares its unit [{unit}], which is not a unit of a {kind}, but it is asked "
                              f"for as the {what}; allowed: {', '.join(sorted(KIND_UNITS[kind]))} (is it the right "
                              "column?)")
        si = _to_si(values, unit, key, self.source)
        if kind in SIGNAL_LIMITS:
            check_signal(si, kind, label, self.where)
        return si

    def select(self, wanted: Sequence[tuple[str, str, str | None]]) -> list[np.ndarray]:
        """The columns ``(name, what, kind)`` asked for, checked to be distinct and sampled together."""
        taken: dict[str, str] = {}
        for name, what, _ in wanted:
            key = self._key(name) or name
            if key in taken:
                raise ConfigError(f"{self.source}: column {key!r} is asked for as the {taken[key]} and as the {what}: "
                                  "each signal needs its own column")
            taken[key] = what
        got = [(name, self.get(name, what, kind)) for name, what, kind in wanted]
        first_name, first = got[0]
        for name, values in got[1:]:
            if values.size != first.size:
                raise ConfigError(f"{self.source}: column {self._key(name)!r} has {values.size} samples but "
                                  f"{self._key(first_name)!r} has {first.size}: signals recorded together have "
                                  "one sample each per time step")
        return [values for _, values in got]

    def unit(self, name: str) -> str | None:
        key = self._key(name)
        return self.units.get(key) if key else None

    def has(self, name: str) -> bool:
        return self._key(name) is not None

    def _key(self, name: str) -> str | None:
        return _lookup(name, list(self.columns), self.source)

    def _skipped_reason(self, name: str) -> tuple[str, str] | None:
        key = _lookup(name, list(self.skipped), self.source)
        return None if key is None else (key, self.skipped[key])

    def time_or_none(self) -> np.ndarray | None:
        key = self.time_key()
        return None if key is None else self.get(key, "time", "time")

    def time_key(self) -> str | None:
        for name in TIME_NAMES:
            if self.has(name):
                return self._key(name)
        return None


def _lookup(name: str, keys: list[str], source: str) -> str | None:
    """The key ``name`` stands for: itself, or the one key equal to it ignoring
    case, or whose last HDF5 path part is (``piston`` finds ``signals/piston``)."""
    if name in keys:
        return name
    wanted = name.strip().lower()
    found = [k for k in keys if k.lower() == wanted or k.rsplit("/", 1)[-1].lower() == wanted]
    if len(found) > 1:
        raise ConfigError(f"{source}: {name!r} could be any of {', '.join(map(repr, found))}: give the full name")
    return found[0] if found else None


def _to_si(values: np.ndarray, unit: str | None, label: str, source: str) -> np.ndarray:
    if unit is None or unit in ("", "-"):
        return values
    factor = UNIT_FACTORS.get(unit)
    if factor is None:
        raise ConfigError(f"{source}: column {label!r} has unit [{_short(unit, 20)}], which is not one of: "
                          f"{', '.join(UNIT_FACTORS)}")
    with np.errstate(over="ignore"):  # a value beyond float range becomes inf, which check_signal refuses
        return values * factor


def check_signal(values: np.ndarray, kind: str, label: str, where: Where = _sample) -> None:
    """Refuse values a signal of ``kind`` (``position``, ``acceleration``) cannot have."""
    limit, unit = SIGNAL_LIMITS[kind]
    with np.errstate(invalid="ignore"):
        beyond = ~(np.abs(values) <= limit) & ~np.isnan(values)
    if beyond.any():
        i = int(np.argmax(beyond))
        article = "an" if kind[0] in "aeiou" else "a"
        raise ConfigError(f"{label}, {where(i)}: {values[i]:.6g} {unit} is not {article} {kind} of a mold oscillator; "
                          f"allowed: |value| ≤ {limit:g} {unit} (is the unit right? name it, e.g. `piston [mm]`)")
    largest = float(np.nanmax(np.abs(values))) if np.isfinite(values).any() else 0.0
    if 0.0 < largest < SIGNAL_FLOOR:
        raise ConfigError(f"{label}: its largest value is {largest:.3g} {unit}, below {SIGNAL_FLOOR:g} {unit}: no "
                          f"sensor resolves {_SMALLEST_THING[kind]} that small (is "
                          "the unit right? name it, e.g. `piston [mm]`); a signal that does not move is zero")


# --- the time axis -------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Sampling:
    """A uniform time axis and where the recorded rows sit on it.

    Attributes
    ----------
    time
        Every grid sample's time: the recorded time where there is a row,
        ``t₀ + k·Δt`` in a gap.
    index
        Grid index of each recorded row.
    dt
        Sample period [s].
    jitter
        Largest distance of a recorded time from the grid [sample periods].
    """

    time: np.ndarray
    index: np.ndarray
    dt: float
    jitter: float

    @property
    def rate_hz(self) -> float:
        return 1.0 / self.dt

    @property
    def gap_samples(self) -> int:
        """Grid samples without a row (the time column's gaps)."""
        return self.time.size - self.index.size

    def place(self, values: np.ndarray) -> np.ndarray:
        """``values`` (one per row) on the grid, NaN in the gaps."""
        out = np.full(self.time.size, np.nan)
        out[self.index] = values
        return out


def uniform_sampling(t: np.ndarray, label: str = "time", where: Where = _sample) -> Sampling:
    """The uniform grid a time column lies on, or a :class:`ConfigError`
    naming the row that breaks it (see the module's rules)."""
    t = np.asarray(t, float)
    if t.ndim != 1 or t.size < MIN_SAMPLES:
        raise ConfigError(f"{label}: {t.size} samples; a recording needs at least {MIN_SAMPLES}")
    unknown = ~np.isfinite(t)
    if unknown.any():
        i = int(np.argmax(unknown))
        raise ConfigError(f"{label}, {where(i)}: time is {'missing' if np.isnan(t[i]) else t[i]}; every sample "
                          "needs its time")
    step = np.diff(t)
    back = step <= 0
    if back.any():
        i = int(np.argmax(back))
        raise ConfigError(f"{label}, {where(i + 1)}: t = {t[i + 1]:.9g} s does not come after {t[i]:.9g} s "
                          f"({where(i)}); times must increase strictly")
    dt = float(np.median(step))
    nominal = 1.0 / dt  # the rate messages name: the fitted grid of times far off it says little
    span = float(t[-1] - t[0]) / dt
    if not span + 1 <= t.size / (1 - MAX_MISSING):
        i = int(np.argmax(step))
        raise ConfigError(f"{label}, {where(i + 1)}: a gap of {step[i]:.6g} s ({float(step[i]) / dt:.6g} sample "
                          "periods) "
                          f"after {where(i)}; with the record's gaps, more than {100 * MAX_MISSING:g} % of its "
                          f"{1 / dt:.6g} Hz samples would be missing (allowed: {100 * MAX_MISSING:g} %)")
    # The grid: each step as a whole number of sample periods (1, or more across a gap), then Δt and t₀ by
    # least squares over those numbers, twice (the second pass rounds the gaps with the fitted Δt). A clock
    # a little off its nominal rate is still uniform; a time off the grid shows in the fit.
    t0 = float(t[0])
    for _ in range(2):
        k = np.concatenate([[0.0], np.cumsum(np.maximum(np.rint(step / dt), 1.0))])
        if t.size > 2:
            dt, t0 = (float(c) for c in np.polyfit(k, t, 1))
    k = np.rint((t - t0) / dt)
    off = np.abs(t - (t0 + k * dt)) / dt
    worst = int(np.argmax(off))
    if off[worst] > JITTER_LIMIT:
        raise ConfigError(f"{label}, {where(worst)}: t = {t[worst]:.9g} s is {off[worst]:.2f} sample periods off a "
                          f"uniform grid (the median step: {nominal:.6g} Hz); allowed: {JITTER_LIMIT:g} (uniform "
                          "sampling; whole missing samples are fine)")
    if np.any(np.diff(k) < 1):
        i = int(np.argmax(np.diff(k) < 1))
        raise ConfigError(f"{label}: {where(i)} and {where(i + 1)} ({t[i]:.9g} s, {t[i + 1]:.9g} s) fall on "
                          f"one sample period of a uniform grid (the median step: {nominal:.6g} Hz); sampling must "
                          "be uniform")
    index = (k - k[0]).astype(np.int64)
    grid = t0 + (k[0] + np.arange(index[-1] + 1)) * dt
    grid[index] = t
    return Sampling(grid, index, float(dt), float(off[worst]))


def regular_sampling(length: int, rate_hz: float) -> Sampling:
    """``length`` samples at ``rate_hz`` from t = 0."""
    return Sampling(np.arange(length) / rate_hz, np.arange(length), 1.0 / rate_hz, 0.0)


#: Sample rates a recording of an oscillator may have (the control rates of the configuration's range).
MIN_RATE_HZ, MAX_RATE_HZ = 1.0, 1e7


#: The slowest sampling a time column without a unit is taken as seconds at: a mold oscillates at 0.5 to
#: 10 Hz and its harmonics up to 6 need ~10× that; slower "seconds" are a sample index or milliseconds
#: (a tester's 0.5 ms ticks read as 2 Hz gave f₀ = 0.0046 Hz). A slow recording in seconds says `time [s]`.
UNITLESS_MIN_RATE_HZ = 20.0


#: The fundamentals a recording of a mold oscillator may show [Hz]: casters and mock-ups oscillate at 0.5 to
#: 10 Hz; this band leaves a decade of margin below and above. A line outside it is the time axis in another
#: unit than its header says (milliseconds under `time [s]` put a 4.6 Hz oscillation at 0.0046 Hz).
OSCILLATION_BAND_HZ = (0.05, 100.0)


def check_oscillation(frequency_hz: float, step_s: float, label: str) -> None:
    """Refuse a fundamental the recording shows outside :data:`OSCILLATION_BAND_HZ` (the time unit is wrong):
    the one rule of every command that reads a recording's oscillation (``diagnose``, ``friction``)."""
    lo, hi = OSCILLATION_BAND_HZ
    if not lo <= frequency_hz <= hi:
        raise ConfigError(f"{label}: its oscillation is at {frequency_hz:.4g} Hz with samples {step_s:.6g} s apart, "
                          f"outside the {lo:g} to {hi:g} Hz a mold oscillates at: is the time column in the unit "
                          "its header says? (milliseconds under `time [s]` read 4.6 Hz as 0.0046 Hz; name the unit, "
                          "e.g. `time [ms]`)", key="time")


def last_run(t: np.ndarray) -> int:
    """The first sample of a recording's last run: a session reset (time again from the start) or restored (time
    again from a saved state) while it was recorded (``serve --record``) jumps back from the latest time so far
    to one not before the record's start, and what follows the last such jump is one run (0 without one). A
    record in reverse, or a time repeated, is no reset: the sampling's own check names it."""
    t = np.asarray(t, float)
    if t.size < 2 or not np.isfinite(t).all():
        return 0
    half = 0.5 * float(np.median(np.abs(np.diff(t))))
    latest = np.maximum.accumulate(t)[:-1]
    back = np.flatnonzero((np.diff(t) < 0) & (t[:-1] >= latest) & (t[:-1] > t[0] + half) & (t[1:] >= t[0] - half)) + 1
    return int(back[-1]) if back.size else 0


def sample_times(recording: Recording, rate_hz: float | None, length: int) -> np.ndarray:
    """The recording's time column (checked to be a uniform time axis), or ``k / rate_hz``; of a recording
    whose session was reset, see :func:`last_run` (the caller keeps the signals from there)."""
    key = recording.time_key()
    if key is None:
        if rate_hz is None:
            # A time-named entry that is not a column (an external link, text) is said, not passed over.
            unusable = [f"{name!r} is {why}" for name, why in recording.skipped.items()
                        if name.rsplit("/", 1)[-1].lower() in TIME_NAMES]
            raise ConfigError(f"{recording.source}: no time column ({' or '.join(TIME_NAMES)})"
                              + (f"; {'; '.join(unusable)}" if unusable else "") + "; give the sample rate",
                              key="sample_rate")
        if not (math.isfinite(rate_hz) and MIN_RATE_HZ <= rate_hz <= MAX_RATE_HZ):
            raise ConfigError(f"sample_rate = {rate_hz:g} Hz: must be from {MIN_RATE_HZ:g} to {MAX_RATE_HZ:g} Hz, the "
                              "rates an oscillator's signals are recorded at", key="sample_rate")
        return regular_sampling(length, rate_hz).time
    if rate_hz is not None:
        raise ConfigError(f"sample_rate = {rate_hz:g} Hz: {recording.source} has a time column, which sets the "
                          "sampling; leave the rate out", key="sample_rate")
    t = recording.get(key, "time", "time")
    if t.size != length:
        raise ConfigError(f"{recording.source}: the time column {key!r} has {t.size} samples but the signals have "
                          f"{length}: signals recorded together have one sample each per time step")
    label = f"{recording.source}: column {key!r}"
    first = last_run(t)
    dt = uniform_sampling(t[first:], label, lambda i: recording.where(i + first)).dt
    unit = recording.unit(key)
    ask = ("give its unit (a CSV header such as `time [ms]` or `time [us]`, an HDF5 `unit` attribute) or write it "
           "in seconds")
    if unit in (None, "", "-") and 1 / dt < UNITLESS_MIN_RATE_HZ:
        raise ConfigError(f"{label} has no unit and steps by {dt:.6g} (the median step): as seconds that is "
                          f"{1 / dt:.3g} Hz sampling, below the {UNITLESS_MIN_RATE_HZ:g} Hz that shows an "
                          f"oscillator's harmonics (a sample index, or clock ticks in ms or us?); {ask}")
    rate = 1 / dt
    if not MIN_RATE_HZ * (1 - 1e-9) <= rate <= MAX_RATE_HZ * (1 + 1e-9):
        shown = "s" if unit in (None, "", "-") else unit
        step = dt / UNIT_FACTORS.get(shown, 1.0)
        raise ConfigError(f"{label}: a median step of {step:.6g} {shown} is {rate:.3g} Hz sampling; allowed: "
                          f"{MIN_RATE_HZ:g} to {MAX_RATE_HZ:g} Hz, the rates an oscillator's signals are recorded at "
                          "(is the time unit right? name it, e.g. `time [ms]`)")
    return t


# --- the formats ---------------------------------------------------------------------------------------------


def _number(cell: str) -> float:
    text = cell.strip()
    return math.nan if not text or text.lower() == "nan" else plain_number(text)


#: A number written with a decimal comma (``1,5``, ``-0,25e-3``).
_DECIMAL_COMMA = re.compile(r"\s*[+-]?\d+,\d+(?:[eE][+-]?\d+)?\s*")
_DECIMAL_COMMA_HINT = " (decimal commas? use a point as decimal separator)"


def _decimal_comma_hint(cells: list[str], delimiter: str, columns: int) -> str:
    """The hint for a row that does not parse, when its cells look like numbers with decimal commas:
    a cell ``1,5`` (quoted, or between ``;``/tabs), or a ``,``-separated row split at its decimal commas
    (more cells than columns, each of digits, or with another separator inside: ``1,5;2,5``)."""
    if any(_DECIMAL_COMMA.fullmatch(c) for c in cells):
        return _DECIMAL_COMMA_HINT
    if delimiter == ",":
        line = ",".join(cells)
        digits = all(re.fullmatch(r"\s*[+-]?\d+(?:[eE][+-]?\d+)?\s*", c) for c in cells)
        if re.search(r"\d,\d+[;\t]", line) or (len(cells) > columns and digits):
            return _DECIMAL_COMMA_HINT
    return ""


def _read_csv(path: Path) -> Recording:
    size = path.stat().st_size
    check_memory(CSV_MEMORY_PER_BYTE * size, f"reading {path} ({size / 1e6:.3g} MB of text)",
                 "cut the recording into shorter parts, or save it as HDF5")
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read ({exc.strerror or exc})") from None
    try:
        text = raw.decode("utf-8-sig")  # Excel starts its UTF-8 files with a byte-order mark
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path}: not a text file (byte {exc.start} is not UTF-8); a CSV recording is UTF-8 "
                          "text with a header row") from None
    if "\x00" in text:
        raise ConfigError(f"{path}: not a text file (NUL byte at offset {text.index(chr(0))}); a CSV recording is "
                          "UTF-8 text with a header row")
    lines = text.splitlines()
    start = next((i for i, s in enumerate(lines) if s.strip() and not s.lstrip().startswith("#")), None)
    first = "" if start is None else lines[start]
    # The separator is the header's: a comma, else a semicolon (European spreadsheets), else a tab.
    delimiter = next((d for d in ",;\t" if d in first), ",")
    if start is not None and '"' not in first:
        fast = _plain_table(path, lines, start, delimiter)
        if fast is not None:
            return fast
    reader = csv.reader(io.StringIO(text), delimiter=delimiter)
    header: list[str] | None = None
    header_line = 0
    rows: list[list[str]] = []
    row_lines: list[int] = []
    try:
        for row in reader:
            if row and row[0].lstrip().startswith("#"):
                continue
            if header is None:
                if row and any(c.strip() for c in row):
                    header, header_line = row, reader.line_num
                continue
            if len(row) != len(header):
                if not row:
                    row = [""] * len(header)  # an empty line inside the data: a sample with every value missing
                else:
                    hint = _decimal_comma_hint(row, delimiter, len(header))
                    raise ConfigError(f"{path}, line {reader.line_num}: {len(row)} cells, but the header "
                                      f"(line {header_line}) names {len(header)} columns{hint}; every row has one "
                                      "cell per column (an empty cell is a missing sample)")
            rows.append(row)
            row_lines.append(reader.line_num)
    except csv.Error as exc:
        raise ConfigError(f"{path}, line {reader.line_num}: not CSV ({_short(exc)})") from None
    # Empty lines at the end are the file's end, not samples.
    while rows and not any(c.strip() for c in rows[-1]):
        rows.pop()
        row_lines.pop()
    if header is None:
        raise ConfigError(f"{path}: empty; a CSV recording has a header row (e.g. `time [s],piston [mm],mold [mm]`) "
                          "and rows of numbers")
    names = [_split_unit(label) for label in header]
    _check_header(path, header, header_line, names)
    if len(rows) < MIN_SAMPLES:
        raise ConfigError(f"{path}: {len(rows)} row{'s' if len(rows) != 1 else ''} of data after the header; a "
                          f"recording needs at least {MIN_SAMPLES}")
    data = np.empty((len(rows), len(header)))
    for i, row in enumerate(rows):
        for j, cell in enumerate(row):
            try:
                data[i, j] = _number(cell)
            except ValueError:
                hint = _decimal_comma_hint(row, delimiter, len(header))
                raise ConfigError(f"{path}, line {row_lines[i]}, column {names[j][0]!r}: {_short(cell, 30)!r} is "
                                  f"not a number{hint}; allowed: a number, or an empty cell or NaN for a missing "
                                  "sample") from None
    columns = {name: data[:, j].copy() for j, (name, _) in enumerate(names)}
    units = {name: unit for name, unit in names}
    return Recording(str(path), columns, units, lines=np.array(row_lines))


def _plain_table(path: Path, lines: list[str], start: int, delimiter: str) -> Recording | None:
    """A CSV file that is a plain table read at the speed of NumPy's parser, else None.

    Plain: below the header, no comment, quote or empty line, every cell a
    number. That is what loggers and spreadsheets write, and it reads ~10×
    faster than :func:`_read_csv`'s careful reader (~5 s for a million rows),
    which reads everything else and gives the messages that point at a line.
    """
    header = lines[start].split(delimiter)
    body = lines[start + 1:]
    while body and not body[-1].strip():
        body.pop()
    if len(body) < MIN_SAMPLES or any(not row.strip() or "#" in row or '"' in row for row in body):
        return None
    try:
        data = np.loadtxt(body, delimiter=delimiter, ndmin=2, dtype=float, comments=None)
    except ValueError:
        return None
    if data.shape[1] != len(header):
        return None
    names = [_split_unit(label) for label in header]
    _check_header(path, header, start + 1, names)
    columns = {name: np.ascontiguousarray(data[:, j]) for j, (name, _) in enumerate(names)}
    return Recording(str(path), columns, {name: unit for name, unit in names},
                     lines=np.arange(start + 2, start + 2 + data.shape[0]))


def _check_header(path: Path, header: list[str], line: int, names: list[tuple[str, str | None]]) -> None:
    def numeric(cell: str) -> bool:
        try:
            _number(cell)
        except ValueError:
            return False
        return bool(cell.strip())

    if all(numeric(c) for c in header):
        raise ConfigError(f"{path}, line {line}: numbers where the header should be; a CSV recording starts with a "
                          "row of column names such as `time [s],piston [mm],mold [mm]` (a line starting with # "
                          "is a comment)")
    seen: dict[str, int] = {}
    for j, (name, _) in enumerate(names):
        if not name:
            raise ConfigError(f"{path}, line {line}: column {j + 1} of the header has no name; every column needs one")
        if name in seen:
            raise ConfigError(f"{path}, line {line}: columns {seen[name] + 1} and {j + 1} are both named {name!r}; "
                              "column names must be unique")
        seen[name] = j


def _not_a_signal(kind: str, shape: tuple[int, ...]) -> str | None:
    """Why an array of dtype kind ``kind`` and ``shape`` is not a column (None: it is one)."""
    if kind == "c":
        return "complex numbers; a signal is real"
    if kind not in "fiu":
        return "not numbers"
    size = math.prod(shape)
    long = [n for n in shape if n != 1]
    if size <= 1:
        return "a single value, not a signal" if size else "empty"
    if len(long) != 1:
        return f"a {'×'.join(map(str, shape))} array; a signal is a vector (1×N or N×1)"
    if size > MAX_SAMPLES:
        return f"{size} samples; at most {MAX_SAMPLES} are read"
    return None


#: MATLAB classes whose variables may be signals (``whosmat`` names them before anything is loaded).
_MAT_NUMERIC = {"double", "single", "int8", "uint8", "int16", "uint16", "int32", "uint32", "int64", "uint64"}


def _matlab_class_reason(kind: str) -> str | None:
    """Why a MATLAB variable of class ``kind`` is not a column (None: a numeric class, which may be one)."""
    if kind in _MAT_NUMERIC:
        return None
    return "true/false values, not numbers" if kind == "logical" else f"a MATLAB {_short(kind, 20)}, not numbers"


#: Groups of a MATLAB v7.3 file that hold MATLAB's own storage (cell contents, objects), not variables.
_MATLAB_INTERNAL = ("#refs#", "#subsystem#")


def _text_attribute(value: object) -> object:
    if isinstance(value, np.ndarray) and value.size == 1:
        value = value.ravel()[0]
    return value.decode("utf-8", errors="replace") if isinstance(value, bytes) else value


def _read_mat(path: Path) -> Recording:
    import scipy.io

    try:
        declared = scipy.io.whosmat(path)
    except NotImplementedError:
        # MATLAB v7.3 files are HDF5.
        return _read_hdf5(path)
    skipped: dict[str, str] = {}
    sizes: dict[str, int] = {}
    for name, shape, kind in declared:
        reason = _matlab_class_reason(kind) or _not_a_signal("f", tuple(shape))
        if reason is None:
            sizes[name] = math.prod(shape)
        else:
            skipped[name] = reason

    def load(name: str) -> np.ndarray:
        # One variable at a time: a v5 file's variables may be compressed, and one that decodes to
        # gigabytes beside the signals is never read.
        with _reading(path, "MATLAB"):
            value = np.asarray(scipy.io.loadmat(path, squeeze_me=True, variable_names=[name])[name])
        reason = _not_a_signal(value.dtype.kind, value.shape)
        if reason is not None:
            raise _NotASignal(reason)
        return value.astype(float).ravel()

    return Recording(str(path), _Stored(str(path), sizes, load), dict.fromkeys(sizes), skipped)


def open_hdf5(path: str | Path):
    """``h5py.File(path, "r")``; a file a writer left open (a streamed recording whose server was killed:
    ``NAME.*.part``) is opened as a SWMR reader, which reads it up to the writer's last flush."""
    import h5py

    try:
        return h5py.File(path, "r")
    except OSError as exc:
        if "already open for write" not in str(exc):
            raise
        return h5py.File(path, "r", swmr=True)


def _read_hdf5(path: Path) -> Recording:
    import h5py

    sizes: dict[str, int] = {}
    chunk_counts: dict[str, int] = {}
    stored: dict[str, str | bytes] = {}
    units: dict[str, str | None] = {}
    skipped: dict[str, str] = {}
    with path.open("rb") as raw:
        matlab = raw.read(6) == b"MATLAB"  # a v7.3 MAT-file: HDF5 after MATLAB's 512-byte header
    # A dataset or group with a MATLAB_class attribute is a MATLAB variable (in a .mat file, or one saved as
    # .h5): only the numeric classes may be signals; text (char), cells, structs, logical and objects are
    # not, nor the datasets a struct or object holds, nor MATLAB's own storage (#refs#) in a MAT-file. An
    # empty variable (MATLAB_empty) is stored as its dimensions: not two samples.
    classed: dict[str, str] = {}
    datasets: list[tuple[str, str | bytes, int, int, str | None, str | None]] = []
    with open_hdf5(path) as f:
        def visit(raw_name, obj):
            # h5py gives a name that is not UTF-8 as bytes
            name = raw_name.decode("utf-8", errors="replace") if isinstance(raw_name, bytes) else raw_name
            kind = obj.attrs.get("MATLAB_class")
            reason = None
            if kind is not None:
                kind = _text_attribute(kind)
                reason = _matlab_class_reason(kind if isinstance(kind, str) else "class of no name")
                if isinstance(obj, h5py.Group):
                    classed[name] = reason or f"a MATLAB {kind} stored as a group, not numbers"
                    return
            if not isinstance(obj, h5py.Dataset):
                return
            if reason is None and kind is not None and obj.attrs.get("MATLAB_empty", 0):
                reason = "empty (MATLAB_empty)"
            # An empty dataspace has no shape; only what can be a signal is read (a corrupt file may claim
            # a dataset of any size).
            if reason is None:
                reason = "empty" if obj.shape is None else _not_a_signal(obj.dtype.kind, obj.shape)
            # Data kept in other files (external storage, a virtual dataset's sources) is not this file's:
            # reading it would open whatever the file names, a FIFO or a device included.
            if obj.external or obj.is_virtual:
                reason = reason or "its data lie in other files (external or virtual dataset); not read"
            unit = _text_attribute(obj.attrs.get("unit"))
            if unit is not None and not isinstance(unit, str):
                reason = reason or "its unit attribute is not text"
                unit = None
            size = 0 if reason is not None else math.prod(obj.shape)
            chunks = (math.prod(-(-extent // side) for extent, side in zip(obj.shape, obj.chunks))
                      if size and obj.chunks else 0)
            datasets.append((name, raw_name, size, chunks, unit, reason))
        f.visititems(visit)

        def link(raw_name, target):
            # Not followed (visititems does not cross into other files): named, so that a column asked for by
            # the link's name is not just "missing".
            if isinstance(target, h5py.ExternalLink):
                name = raw_name.decode("utf-8", errors="replace") if isinstance(raw_name, bytes) else raw_name
                to = f"{_short(target.path, 40)!r} in {_short(target.filename, 40)!r}"
                skipped[name] = f"an external link (to {to}); only the file given is read"
        f.visititems_links(link)
    for name, raw_name, size, chunks, unit, reason in datasets:
        parts = name.split("/")
        if matlab and parts[0] in _MATLAB_INTERNAL:
            continue
        if any("/".join(parts[:i]) in classed for i in range(1, len(parts))):
            continue  # a field of a struct (or an object's member): the struct is listed, not its parts
        if reason is None:
            sizes[name], chunk_counts[name], stored[name], units[name] = size, chunks, raw_name, unit
        else:
            skipped[name] = reason
    skipped.update(classed)

    def load(name: str) -> np.ndarray:
        with _reading(path, "HDF5"), open_hdf5(path) as f:
            return np.asarray(f[stored[name]][()], dtype=float).ravel()

    return Recording(str(path), _Stored(str(path), sizes, load, chunk_counts), units, skipped)


#: Each suffix's reader and the format's name in messages.
_READERS = {".csv": (_read_csv, "CSV"), ".txt": (_read_csv, "CSV"), ".mat": (_read_mat, "MATLAB"),
            ".h5": (_read_hdf5, "HDF5"), ".hdf5": (_read_hdf5, "HDF5")}


def read_recording(path: str | Path) -> Recording:
    """Read a ``.csv``, ``.mat`` or ``.h5``/``.hdf5`` recording.

    Raises
    ------
    ConfigError
        For anything the module's rules refuse, in one line naming the file
        (and the line, column or variable).
    """
    path = check_input_file(path)
    suffix = path.suffix.lower()
    if suffix not in _READERS:
        raise ConfigError(f"{path}: unknown recording type {_short(suffix, 20)!r}; use .csv, .mat, .h5 or .hdf5")
    reader, kind = _READERS[suffix]
    if path.stat().st_size == 0:
        raise ConfigError(f"{path}: empty file (0 bytes); a recording holds signals")
    with _reading(path, kind):
        recording = reader(path)
    if not recording.columns:
        why = "; ".join(f"{k}: {v}" for k, v in recording.skipped.items())
        unusable = f" ({_short(why, 200)})" if why else ""
        raise ConfigError(f"{path}: no numeric columns found{unusable}; a recording holds signals "
                          "as numeric vectors")
    return recording


def is_acceleration(unit: str | None) -> bool:
    return unit in ACCELERATION_UNITS
