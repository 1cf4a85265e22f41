"""Physical quantities in configuration values.

A value is either a plain number, taken in the field's documented SI unit, or
a string with a unit (``"200 GPa"``, ``"34.5 in"``), converted with pint and
checked for the right dimension. Frequencies convert between cycles (Hz,
rpm) and radians (rad/s); a bare ``1/s`` (``s^-1``), which says neither, is
refused for a frequency key.
"""

from __future__ import annotations

import functools
import math
import re

from moldosc.errors import plain_number

__all__ = ["to_si"]


@functools.cache
def _registry():
    import pint

    return pint.UnitRegistry()


def _turns(quantity) -> tuple[float, int]:
    """``quantity`` in root units with every cycle written as an angle: its
    magnitude and the exponent of the radian in it.

    pint (like SI) counts the radian as dimensionless, so on its own it takes
    ``1 Hz`` for ``1 rad/s`` and ``600 rpm`` for ``62.8 Hz``. A hertz is one
    cycle, 2π rad, per second; written so, cycles and radians convert.
    """
    cycles = sum(exponent for name, exponent in quantity.unit_items() if name.endswith("hertz"))
    root = quantity.to_root_units()
    radians = dict(root.unit_items()).get("radian", 0)
    return float(root.magnitude) * (2 * math.pi) ** cycles, radians + cycles


def _convert(quantity, target, value: object, unit: str) -> float:
    """The magnitude of ``quantity`` in ``target`` (same dimension), cycles and radians told apart."""
    have, have_angle = _turns(quantity)
    want, want_angle = _turns(target)
    if have_angle == want_angle:
        return have / want
    if have_angle == 0:
        # A bare 1/s (s^-1) counts neither cycles nor radians: 1/s would be 1 Hz for a key in Hz and 1 rad/s
        # (0.16 Hz) for a key in rad/s. Which one is meant is for the user to say.
        raise ValueError(f"{value!r} does not say cycles or radians (a bare 1/s is 1 Hz or 1 rad/s); expected "
                         f"{unit}: write the frequency in Hz or rad/s")
    raise ValueError(f"{value!r} is an angle to the power {have_angle} (radians or cycles), expected {unit}")


#: A quantity as written in a configuration: a number, then a unit of letters joined by ``*``, ``.``, ``/``,
#: spaces and parentheses, with small exponents (``m^2/(s*Pa^0.5)``, ``1/s``). Anything else (pint would
#: evaluate ``9**9**9 kg`` or read ``1 kg; 2`` as 2) is refused before pint sees it.
_QUANTITY = re.compile(r"\s*([+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?)\s*(.*?)\s*")
_UNIT = re.compile(r"(?:1\s*/\s*)?[(\s]*[A-Za-zµμΩ°%_]+(?:(?:\^|\*\*)-?\d{1,2}(?:\.\d{1,3})?)?[)\s]*"
                   r"(?:(?:\s*[*/·.]\s*|\s+)[(\s]*[A-Za-zµμΩ°%_]+(?:(?:\^|\*\*)-?\d{1,2}(?:\.\d{1,3})?)?[)\s]*){0,7}")


#: Words pint reads as constants rather than units (π, Euler's number as the elementary charge's symbol, the
#: speed of light): in a unit string they multiply the number silently.
_CONSTANTS = frozenset({"pi", "π", "e", "c", "elementary_charge", "speed_of_light"})


def _number_and_unit(value: str) -> tuple[float, str]:
    match = _QUANTITY.fullmatch(value)
    if match is None or len(value) > 80:
        raise ValueError(f"cannot read {value[:60]!r} as a quantity: expected a number and a unit, e.g. '200 GPa'")
    number, unit = match.groups()
    if unit and (not _UNIT.fullmatch(unit) or unit.count("(") != unit.count(")")):
        raise ValueError(f"cannot read {value!r} as a quantity: {unit!r} is not a unit (letters joined by * and /, "
                         "small exponents), e.g. '200 GPa', '1.2 m/min'")
    constant = next((word for word in re.findall(r"[A-Za-zµμΩ°%_]+", unit) if word in _CONSTANTS), None)
    if constant is not None:
        # pint reads these as physical constants: '2pi Hz' was 6.283 Hz, '4.6e Hz' a current.
        raise ValueError(f"cannot read {value!r} as a quantity: {constant!r} is a constant, not a unit; write the "
                         "number itself (e.g. '6.283 Hz', '4.6 Hz')")
    return plain_number(number), unit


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
        magnitude, unit_text = _number_and_unit(value)
        try:
            quantity = magnitude * ureg.Quantity(1.0, unit_text or "dimensionless")
        except Exception as exc:  # pint raises several unrelated types
            raise ValueError(f"cannot read {value!r} as a quantity ({exc})") from None
        target = ureg.Quantity(1.0, unit) if unit != "1" else ureg.Quantity(1.0)
        if quantity.dimensionality != target.dimensionality:
            raise ValueError(
                f"{value!r} has dimension {quantity.dimensionality}, expected {unit}"
            )
        number = _convert(quantity, target, value, unit)
    else:
        raise ValueError(f"expected a number in {unit} or a string with a unit")
    if not math.isfinite(number):
        raise ValueError(f"expected a finite value in {unit}")
    return number
