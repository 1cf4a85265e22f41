"""Physical quantities in configuration values.

A value is either a plain number, taken in the field's documented SI unit, or
a string with a unit (``"200 GPa"``, ``"34.5 in"``), converted with pint and
checked for the right dimension.
"""

from __future__ import annotations

import functools
import math

__all__ = ["to_si"]


@functools.cache
def _registry():
    import pint

    return pint.UnitRegistry()


def to_si(value: object, unit: str) -> float:
    """Return ``value`` in ``unit``, accepting numbers and strings with units.

    Raises
    ------
    ValueError
        If the string does not parse, has the wrong dimension, or the value
        is not a finite real number. The message says which unit is expected.
    """
    if isinstance(value, bool):
        raise ValueError(f"expected a number in {unit} or a string with a unit, got a boolean")
    if isinstance(value, (int, float)):
        try:
            number = float(value)
        except OverflowError:  # a TOML integer has no size limit
            raise ValueError(f"too large a number in {unit} (beyond 1.8e308)") from None
    elif isinstance(value, str):
        ureg = _registry()
        try:
            quantity = ureg.Quantity(value)
        except Exception as exc:  # pint raises several unrelated types
            raise ValueError(f"cannot read {value!r} as a quantity ({exc})") from None
        target = ureg.Quantity(1.0, unit) if unit != "1" else ureg.Quantity(1.0)
        if quantity.dimensionality != target.dimensionality:
            raise ValueError(
                f"{value!r} has dimension {quantity.dimensionality}, expected {unit}"
            )
        number = float(quantity.to(target.units).magnitude)
    else:
        raise ValueError(f"expected a number in {unit} or a string with a unit")
    if not math.isfinite(number):
        raise ValueError(f"expected a finite value in {unit}")
    return number
