"""Field metadata of the configuration models: physical quantities with
their unit and range, names from the core's tables, and the strict base of
every section (no unknown keys, no infinities)."""

from __future__ import annotations

import dataclasses
from typing import Any

from pydantic import AfterValidator, BaseModel, ConfigDict
from pydantic_core import core_schema

from moldosc.units import to_si


@dataclasses.dataclass(frozen=True)
class Quantity:
    """Metadata of a physical quantity field: ``Annotated[float, quantity(unit, lo, hi), Field(...)]``.

    The value is converted to SI from ``unit`` (or from a string with its own
    unit), then checked against ``[lo, hi]``: the span of oscillators the
    model is built for, from bench mockups to the heaviest slab casters, wide
    by orders of magnitude on purpose. A value outside is a slip (a unit, an
    exponent), never a plant, and would give a silently meaningless result.
    """

    unit: str
    lo: float
    hi: float

    def __get_pydantic_core_schema__(self, source: Any, handler: Any) -> core_schema.CoreSchema:
        return core_schema.no_info_before_validator_function(self.validate, handler(source))

    def validate(self, value: object) -> float:
        number = to_si(value, self.unit)
        if not self.lo <= number <= self.hi:
            unit = "" if self.unit == "1" else f" {self.unit}"
            given = f" (it is {number:g}{unit})" if isinstance(value, str) else ""
            raise ValueError(f"outside {self.lo:g} … {self.hi:g}{unit}, the range of oscillators this model is "
                             f"built for{given}")
        return number


def quantity(unit: str, lo: float, hi: float) -> Quantity:
    return Quantity(unit, lo, hi)


def one_of(what: str, names: tuple[str, ...]) -> AfterValidator:
    """Validates a name against the core's ``names`` (one of its tables)."""

    def check(name: str) -> str:
        if name not in names:
            raise ValueError(f"unknown {what}; available: {', '.join(names)}")
        return name

    return AfterValidator(check)


class Section(BaseModel):
    # No infinities or NaN anywhere (TOML writes them `inf`, `nan`): a range check alone lets inf through.
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)
