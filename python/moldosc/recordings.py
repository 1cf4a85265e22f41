"""Reading plant recordings (CSV, MATLAB .mat, HDF5) into named signals.

A recording holds columns (CSV), variables (.mat) or datasets (HDF5). A
column is chosen by name; a unit in the name (``piston [mm]``, or an HDF5
``unit`` attribute) converts it to SI. Time comes from a column named
``time`` or ``t`` or, if there is none, from the sample rate the caller gives.
"""

from __future__ import annotations

import csv
import dataclasses
import math
import re
from pathlib import Path

import numpy as np

from moldosc.errors import ConfigError

__all__ = ["Recording", "read_recording"]

#: Factors to SI of the units a recording may use.
UNIT_FACTORS = {
    "m": 1.0, "mm": 1e-3, "um": 1e-6, "µm": 1e-6, "s": 1.0, "ms": 1e-3,
    "m/s": 1.0, "mm/s": 1e-3, "m/s^2": 1.0, "m/s2": 1.0, "mm/s^2": 1e-3, "mm/s2": 1e-3, "g": 9.80665,
}
ACCELERATION_UNITS = {"m/s^2", "m/s2", "mm/s^2", "mm/s2", "g"}
TIME_NAMES = ("time", "t")

_NAME_UNIT = re.compile(r"^\s*(.*?)\s*\[([^\]]*)\]\s*$")


def _split_unit(label: str) -> tuple[str, str | None]:
    m = _NAME_UNIT.match(label)
    return (m.group(1), m.group(2).strip()) if m else (label.strip(), None)


@dataclasses.dataclass(frozen=True)
class Recording:
    """Columns of a recording as stored, with the unit each declares
    (converted to SI when a column is asked for)."""

    source: str
    columns: dict[str, np.ndarray]
    units: dict[str, str | None]

    def names(self) -> list[str]:
        return list(self.columns)

    def get(self, name: str, what: str) -> np.ndarray:
        """Column ``name`` in SI, or a clear error listing what there is."""
        key = self._key(name)
        if key is None:
            raise ConfigError(f"{self.source}: no column {name!r} for the {what}; available: "
                              f"{', '.join(self.names()) or '(none)'}")
        return _to_si(self.columns[key], self.units.get(key), key, self.source)

    def unit(self, name: str) -> str | None:
        key = self._key(name)
        return self.units.get(key) if key else None

    def has(self, name: str) -> bool:
        return self._key(name) is not None

    def _key(self, name: str) -> str | None:
        if name in self.columns:
            return name
        # Accept the bare name of `piston [m]`, an HDF5 path's last part, any case.
        wanted = name.strip().lower()
        for key in self.columns:
            if key.lower() == wanted or key.rsplit("/", 1)[-1].lower() == wanted:
                return key
        return None

    def time_or_none(self) -> np.ndarray | None:
        for name in TIME_NAMES:
            if self.has(name):
                return self.get(name, "time")
        return None


def _to_si(values: np.ndarray, unit: str | None, label: str, source: str) -> np.ndarray:
    if unit is None or unit in ("", "-"):
        return values
    factor = UNIT_FACTORS.get(unit)
    if factor is None:
        raise ConfigError(f"{source}: column {label!r} has unit [{unit}], which is not one of: "
                          f"{', '.join(UNIT_FACTORS)}")
    return values * factor


def _read_csv(path: Path) -> Recording:
    try:
        with open(path, newline="", encoding="utf-8") as f:
            rows = list(csv.reader(f))
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: cannot read ({exc})") from None
    rows = [r for r in rows if r and not r[0].lstrip().startswith("#")]
    if len(rows) < 2:
        raise ConfigError(f"{path}: needs a header row and at least one row of data")
    header = rows[0]
    data = np.full((len(rows) - 1, len(header)), np.nan)
    for i, row in enumerate(rows[1:]):
        for j, cell in enumerate(row[: len(header)]):
            try:
                data[i, j] = float(cell) if cell.strip() else np.nan
            except ValueError:
                # Anything unreadable is a missing sample, like an empty cell.
                data[i, j] = np.nan
    columns, units = {}, {}
    for j, label in enumerate(header):
        name, unit = _split_unit(label)
        columns[name] = data[:, j]
        units[name] = unit
    return Recording(str(path), columns, units)


def _read_mat(path: Path) -> Recording:
    import scipy.io

    try:
        content = scipy.io.loadmat(path, squeeze_me=True)
    except NotImplementedError:
        # MATLAB v7.3 files are HDF5.
        return _read_hdf5(path)
    except (OSError, ValueError) as exc:
        raise ConfigError(f"{path}: not a readable MATLAB file ({exc})") from None
    columns: dict[str, np.ndarray] = {}
    units: dict[str, str | None] = {}
    for name, value in content.items():
        if name.startswith("__"):
            continue
        arr = np.asarray(value)
        if arr.dtype.kind in "fiu" and arr.ndim == 1 and arr.size > 1:
            columns[name] = arr.astype(float)
            units[name] = None
    return Recording(str(path), columns, units)


def _read_hdf5(path: Path) -> Recording:
    import h5py

    columns, units = {}, {}
    try:
        with h5py.File(path, "r") as f:
            def visit(name, obj):
                if isinstance(obj, h5py.Dataset) and obj.dtype.kind in "fiu" and obj.size > 1:
                    arr = np.asarray(obj[()], float).squeeze()
                    if arr.ndim == 1:
                        unit = obj.attrs.get("unit")
                        unit = unit.decode() if isinstance(unit, bytes) else unit
                        columns[name] = arr
                        units[name] = unit
            f.visititems(visit)
    except OSError as exc:
        raise ConfigError(f"{path}: not a readable HDF5 file ({exc})") from None
    return Recording(str(path), columns, units)


def read_recording(path: str | Path) -> Recording:
    """Read a ``.csv``, ``.mat`` or ``.h5``/``.hdf5`` recording."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: no such file")
    suffix = path.suffix.lower()
    readers = {".csv": _read_csv, ".txt": _read_csv, ".mat": _read_mat, ".h5": _read_hdf5, ".hdf5": _read_hdf5}
    if suffix not in readers:
        raise ConfigError(f"{path}: unknown recording type {suffix!r}; use .csv, .mat, .h5 or .hdf5")
    recording = readers[suffix](path)
    if not recording.columns:
        raise ConfigError(f"{path}: no numeric columns found")
    return recording


def is_acceleration(unit: str | None) -> bool:
    return unit in ACCELERATION_UNITS


def sample_times(recording: Recording, rate_hz: float | None, length: int) -> np.ndarray:
    """The recording's time column, or ``k / rate_hz``."""
    t = recording.time_or_none()
    if t is None:
        if rate_hz is None:
            raise ConfigError(f"{recording.source}: no time column ({' or '.join(TIME_NAMES)}); give the sample rate",
                              key="sample_rate")
        if not (math.isfinite(rate_hz) and rate_hz > 0):
            raise ConfigError(f"sample_rate = {rate_hz}: must be a finite number of Hz > 0", key="sample_rate")
        return np.arange(length) / rate_hz
    if rate_hz is not None:
        raise ConfigError(f"sample_rate = {rate_hz:g} Hz: {recording.source} has a time column, which sets the "
                          "sampling; leave the rate out", key="sample_rate")
    return t
