"""The parameter space of a sweep: which configuration keys vary, over what.

Every form is text a user types after ``KEY=``, one grammar for the three
commands that take them (``sweep --grid``, ``sweep --sample``,
``robustness --vary``):

* a **range** ``LOW:HIGH``, each end a number with or without a unit
  (``0.75GPa:1.8GPa``), a change relative to nominal (``-50%:+20%``, or
  ``±10%`` / ``+-10%`` for a symmetric one) or a factor of nominal
  (``x0.5:x3``);
* a **grid** ``RANGE:COUNT``: COUNT evenly spaced values, both ends included;
* a **distribution** (``--sample``): a range (uniform over it),
  ``uniform(LOW,HIGH)`` (the same), or ``normal(MEAN,SD)``, ``normal(±P%)``
  (mean at nominal, standard deviation P % of it).

Samples come from SciPy's quasi-Monte Carlo generators (scrambled Sobol,
Latin hypercube) or plain pseudo-random numbers, all seeded: a seed gives the
same points on every machine, whatever runs them afterwards.
"""

from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Sequence
from typing import Any, Literal

import numpy as np

from moldosc.config import PlantConfig
from moldosc.errors import ConfigError, plain_number
from moldosc.fields import Quantity
from moldosc.units import to_si

__all__ = ["Axis", "Distribution", "KeyInfo", "ParameterSpace", "key_info", "parse_distribution", "parse_grid",
           "parse_range",
           "parse_value"]

#: Sections whose numbers a sweep may vary (calibration records how a preset was tuned, not the plant).
SWEPT_SECTIONS = ("beam", "servo", "operation", "discretization", "end_stops")
#: Keys that preparation decides: a sample replacing them would be undone or contradict the design.
PREPARED_KEYS = {
    "operation.match_resonance": "the nominal plant is matched once; vary beam.mold_mass (or the beam) instead",
    "operation.imc_phases": "the filters' phases are designed (at nominal, or per sample with --design each)",
}
#: The most points a sweep may ask for: each is a simulation (hours of work on a cluster at this size).
MAX_POINTS = 1_000_000
METHODS = ("sobol", "lhs", "random")


@dataclasses.dataclass(frozen=True)
class KeyInfo:
    """A configuration key a sweep can vary: ``section.name``, its SI unit and whether it counts."""

    key: str
    section: str
    name: str
    unit: str
    integer: bool


def key_info(key: str) -> KeyInfo:
    """The numeric configuration key ``key`` (dotted, as ``--set``), or a :class:`ConfigError` naming it."""
    path = key.split(".")
    if len(path) != 2 or not all(path):
        raise ConfigError(f"{key!r}: a swept key is section.name, e.g. beam.mold_mass", key="key")
    section, name = path
    if section not in SWEPT_SECTIONS:
        raise ConfigError(f"{key!r}: unknown section {section!r}; a sweep varies {', '.join(SWEPT_SECTIONS)}",
                          key="key")
    annotation = PlantConfig.model_fields[section].annotation
    # end_stops is optional (EndStopsConfig | None): its section's model is the member that is not None.
    model: Any = next(a for a in getattr(annotation, "__args__", (annotation,)) if a is not type(None))
    fields = model.model_fields
    if name not in fields:
        raise ConfigError(f"{key!r}: {section} has no key {name!r}; its keys are {', '.join(fields)}", key="key")
    if key in PREPARED_KEYS:
        raise ConfigError(f"{key!r} cannot be swept: {PREPARED_KEYS[key]}", key="key")
    field = fields[name]
    quantity = next((m for m in field.metadata if isinstance(m, Quantity)), None)
    if field.annotation is int:
        return KeyInfo(key, section, name, "1", True)
    if field.annotation is not float:
        raise ConfigError(f"{key!r} is not a number; a sweep varies numeric keys", key="key")
    return KeyInfo(key, section, name, quantity.unit if quantity else "1", False)


def nominal_value(plant: PlantConfig, info: KeyInfo) -> float:
    section = getattr(plant, info.section)
    if section is None:
        raise ConfigError(f"{info.key!r}: the plant has no [{info.section}] section to vary", key="key")
    return float(getattr(section, info.name))


def _number(text: str, info: KeyInfo, whole: str) -> float:
    try:
        return plain_number(text.strip())
    except ValueError:
        pass  # not a bare number: a number with its unit
    try:
        return to_si(text.strip(), info.unit)
    except ValueError as exc:
        raise ConfigError(f"{info.key}={whole}: {text.strip()!r}: {exc}", key="key") from None


def _end(text: str, nominal: float, info: KeyInfo, whole: str) -> float:
    """One end of a range: absolute, ``±P%`` relative or ``xF`` a factor of ``nominal``."""
    t = text.strip()
    if t.endswith("%"):
        if not re.fullmatch(r"[+-]\d+(\.\d*)?(e[+-]?\d+)?%", t):
            raise ConfigError(f"{info.key}={whole}: {t!r}: a relative end is signed, e.g. -20% or +10%", key="key")
        return nominal * (1.0 + float(t[:-1]) / 100.0)
    if t[:1] in ("x", "×"):
        factor = t[1:]
        if not re.fullmatch(r"\d+(\.\d*)?(e[+-]?\d+)?", factor):
            raise ConfigError(f"{info.key}={whole}: {t!r}: a factor is x and a positive number, e.g. x0.5", key="key")
        return nominal * float(factor)
    return _number(t, info, whole)


def parse_value(key: str, text: str, nominal: float) -> float:
    """One value of ``key``: absolute (with a unit or not), ``+P%`` relative to or ``xF`` a factor of ``nominal``."""
    return _end(text, nominal, key_info(key), text)


#: ``±P%`` (or ``+-P%``, ``+/-P%``): P percent either side of nominal.
_SYMMETRIC = re.compile(r"\s*(?:±|\+-|\+/-)\s*(\d+(?:\.\d*)?)\s*%\s*")


def _ends(info: KeyInfo, text: str, nominal: float) -> tuple[float, float]:
    """The two ends of a range as written (``±P%``: low first), checked finite and different."""
    symmetric = _SYMMETRIC.fullmatch(text)
    if symmetric:
        p = float(symmetric.group(1)) / 100.0
        first, second = nominal * (1 - p), nominal * (1 + p)
    else:
        parts = text.strip().split(":")
        if len(parts) != 2:
            raise ConfigError(f"{info.key}={text}: a range is LOW:HIGH (2000:2400, -20%:+10%, x0.5:x3) or ±P%",
                              key="key")
        first, second = (_end(p, nominal, info, text) for p in parts)
    if not (math.isfinite(first) and math.isfinite(second)):
        raise ConfigError(f"{info.key}={text}: both ends must be finite numbers ({first:g} and {second:g} given)",
                          key="key")
    if first == second:
        raise ConfigError(f"{info.key}={text}: the range {first:g} … {second:g} must have two different ends",
                          key="key")
    return first, second


def parse_range(key: str, text: str, nominal: float) -> tuple[float, float]:
    """``LOW:HIGH``, ``±P%`` (``+-P%``) or ``xA:xB`` around ``nominal``: the two ends, low first."""
    first, second = _ends(key_info(key), text, nominal)
    return min(first, second), max(first, second)


@dataclasses.dataclass(frozen=True)
class Axis:
    """A grid axis: ``key`` takes ``count`` evenly spaced values from ``start`` to ``stop`` [SI], both included.

    Kept as its three numbers, not its values: a sweep's specification travels with every batch and is stored
    beside its table, and a million values made each 45 MB.
    """

    key: str
    start: float
    stop: float
    count: int

    @property
    def values(self) -> np.ndarray:
        return np.linspace(self.start, self.stop, self.count)


def parse_grid(text: str, plant: PlantConfig) -> Axis:
    """``KEY=RANGE:COUNT`` (see the module) as an axis."""
    key, values = _split(text, "--grid")
    info = key_info(key)
    head, sep, count_text = values.rpartition(":")
    if not sep or not re.fullmatch(r"\d+", count_text.strip()) or not (":" in head or "%" in head):
        raise ConfigError(f"--grid {text}: expected KEY=START:STOP:COUNT (COUNT a whole number of values)",
                          key="grid")
    count = int(count_text)
    if not 2 <= count <= MAX_POINTS:
        raise ConfigError(f"--grid {text}: COUNT = {count}: a grid axis has 2 … {MAX_POINTS} values", key="grid")
    start, stop = _ends(info, head, nominal_value(plant, info))
    axis = Axis(key, float(start), float(stop), count)
    if info.integer:
        grid = axis.values
        if not np.all(grid == np.round(grid)):
            raise ConfigError(f"--grid {text}: {key} takes whole numbers; {count} values from {start:g} to {stop:g} "
                              f"give {grid[1]:g}", key="grid")
    return axis


@dataclasses.dataclass(frozen=True)
class Distribution:
    """How ``key`` is sampled: ``kind`` ``uniform`` over ``[a, b]`` or ``normal`` with mean ``a`` and SD ``b``."""

    key: str
    kind: Literal["uniform", "normal"]
    a: float
    b: float

    def from_unit(self, u: np.ndarray) -> np.ndarray:
        """Map points of the unit interval onto this distribution."""
        if self.kind == "uniform":
            return self.a + (self.b - self.a) * u
        from scipy.stats import norm

        return self.a + self.b * norm.ppf(u)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def parse_distribution(text: str, plant: PlantConfig) -> Distribution:
    """``KEY=DIST`` (see the module)."""
    key, body = _split(text, "--sample")
    info = key_info(key)
    nominal = nominal_value(plant, info)
    if info.integer:
        raise ConfigError(f"--sample {text}: {key} takes whole numbers; vary it with --grid", key="sample")
    call = re.fullmatch(r"\s*(uniform|normal)\s*\((.*)\)\s*", body)
    if call is None:
        low, high = parse_range(key, body, nominal)
        return Distribution(key, "uniform", low, high)
    kind, inner = call.groups()
    args = inner.split(",")
    if kind == "uniform":
        if len(args) != 2:
            raise ConfigError(f"--sample {text}: uniform(LOW,HIGH) takes two ends", key="sample")
        low, high = parse_range(key, f"{args[0]}:{args[1]}", nominal)
        return Distribution(key, "uniform", low, high)
    relative = _SYMMETRIC.fullmatch(inner)
    if relative:
        mean, sd = nominal, abs(nominal) * float(relative.group(1)) / 100.0
    elif len(args) == 2:
        mean = _number(args[0], info, body)
        sd_text = args[1].strip()
        sd = abs(mean) * float(sd_text[:-1]) / 100.0 if re.fullmatch(r"\d+(\.\d*)?%", sd_text) \
            else _number(sd_text, info, body)
    else:
        raise ConfigError(f"--sample {text}: normal(MEAN,SD) or normal(±P%)", key="sample")
    if not (math.isfinite(mean) and math.isfinite(sd) and sd > 0):
        raise ConfigError(f"--sample {text}: the standard deviation must be a finite number > 0", key="sample")
    return Distribution(key, "normal", mean, sd)


def _split(text: str, flag: str) -> tuple[str, str]:
    key, sep, body = text.partition("=")
    if not sep or not key.strip() or not body.strip():
        raise ConfigError(f"{flag} {text!r}: expected KEY=…, e.g. beam.mold_mass=±10%", key=flag.lstrip("-"))
    return key.strip(), body.strip()


@dataclasses.dataclass(frozen=True)
class ParameterSpace:
    """The points of a sweep: a full grid of ``axes``, or ``samples`` draws of ``distributions``."""

    axes: tuple[Axis, ...] = ()
    distributions: tuple[Distribution, ...] = ()
    samples: int = 0
    method: str = "sobol"
    seed: int = 0

    def __post_init__(self) -> None:
        if bool(self.axes) == bool(self.distributions):
            raise ConfigError("give grid axes (--grid) or sampled keys (--sample), one of the two", key="grid")
        keys = self.keys
        twice = sorted({k for k in keys if keys.count(k) > 1})
        if twice:
            raise ConfigError(f"{', '.join(twice)} is varied twice: give each key once", key="key")
        if self.distributions:
            if self.method not in METHODS:
                raise ConfigError(f"method = {self.method!r}: one of {', '.join(METHODS)}", key="method")
            if not 1 <= self.samples <= MAX_POINTS:
                raise ConfigError(f"samples = {self.samples}: 1 … {MAX_POINTS}", key="samples")
            if self.method == "sobol" and self.samples & (self.samples - 1):
                raise ConfigError(f"samples = {self.samples}: a Sobol sequence is balanced only for a power of 2 "
                                  f"(e.g. {1 << max(0, self.samples.bit_length() - 1)} or "
                                  f"{1 << self.samples.bit_length()}); give one, or method lhs or random",
                                  key="samples")
            if not 0 <= self.seed < 2**63:
                raise ConfigError(f"seed = {self.seed}: 0 … 2**63 - 1", key="seed")
        elif math.prod(a.count for a in self.axes) > MAX_POINTS:
            raise ConfigError(f"the grid has {math.prod(a.count for a in self.axes)} points; at most "
                              f"{MAX_POINTS}", key="grid")

    @property
    def keys(self) -> list[str]:
        return [a.key for a in self.axes] + [d.key for d in self.distributions]

    @property
    def is_grid(self) -> bool:
        return bool(self.axes)

    def points(self) -> np.ndarray:
        """Every point, one row each, columns in the order of :attr:`keys` [SI]."""
        if self.axes:
            mesh = np.meshgrid(*[a.values for a in self.axes], indexing="ij")
            return np.stack([m.ravel() for m in mesh], axis=1)
        return np.stack([d.from_unit(u) for d, u in zip(self.distributions, self.unit_points().T)], axis=1)

    def unit_points(self) -> np.ndarray:
        """The samples in the unit cube, before each distribution's map."""
        from scipy.stats import qmc

        d = len(self.distributions)
        if self.method == "random":
            return np.random.default_rng(self.seed).random((self.samples, d))
        engine = qmc.Sobol(d, scramble=True, seed=self.seed) if self.method == "sobol" \
            else qmc.LatinHypercube(d, seed=self.seed)
        return engine.random(self.samples)

    def to_dict(self) -> dict[str, Any]:
        if self.axes:
            return {"grid": [dataclasses.asdict(a) for a in self.axes]}
        return {"sample": [d.to_dict() for d in self.distributions], "samples": self.samples, "method": self.method,
                "seed": self.seed}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ParameterSpace:
        if "grid" in data:
            return cls(axes=tuple(Axis(**a) for a in data["grid"]))
        return cls(distributions=tuple(Distribution(**d) for d in data["sample"]), samples=data["samples"],
                   method=data["method"], seed=data["seed"])


def space_of(plant: PlantConfig, grids: Sequence[str] = (), samples_of: Sequence[str] = (), samples: int = 0,
             method: str = "sobol", seed: int = 0) -> ParameterSpace:
    """A :class:`ParameterSpace` from the command line's forms.

    Relative forms (``±10%``, ``x0.5``) are relative to the nominal plant as it runs: with its mold mass matched
    where the configuration asks for it (``operation.match_resonance``), as the sweep matches it.
    """
    from moldosc.prepare import match_resonance

    plant = match_resonance(plant)[0]
    if grids and samples_of:
        raise ConfigError("--grid and --sample together: a sweep is a grid or a sample, not both", key="grid")
    if samples_of and not samples:
        raise ConfigError("--sample needs --samples N, the number of draws", key="samples")
    if grids and samples:
        raise ConfigError(f"--samples {samples} with --grid: a grid's points are its axes' product", key="samples")
    return ParameterSpace(tuple(parse_grid(g, plant) for g in grids),
                          tuple(parse_distribution(s, plant) for s in samples_of), samples, method, seed)
