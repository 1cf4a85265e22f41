"""The library's arguments checked against the signatures of its functions (issue 31).

A call of a public function with a wrong type, a misspelt keyword, a missing or
an extra positional argument, or NaN where a finite number is meant, would
otherwise end deep inside in a bare ``TypeError``, ``KeyError`` or
``AttributeError``, or in a NaN result. :func:`checked` wraps a function so
that its call is first bound to the function's own signature and each argument
given is checked against its annotation; what does not fit raises a one-line
:class:`~moldosc.errors.ConfigError` naming the function, the argument (also as
``.key``), the value and what is allowed, before any work. The façade
(``moldosc/__init__.py``) applies it to every function it exports; a class's
methods (``FdBeam.static_sag``) are decorated where they are defined.

What an annotation allows:

* ``float``: a real number, not a bool, finite; ``int``: an integer, not a bool,
  within 64 bits (what NumPy and the core take); ``bool``: True or False;
* ``str``; ``Path``: any ``os.PathLike`` (``str | Path`` takes both);
* ``np.ndarray``: a non-empty 1-D NumPy array of real numbers (NaN elements are
  the functions' own business: measured records have gaps);
* ``Sequence[X]``, ``list[X]``, ``tuple[X, ...]``: a list, tuple or other sequence
  of X (never a string, which would be a sequence of characters, nor an array);
  ``tuple[X, Y]``: that many items; ``dict[K, V]``: a mapping;
* ``Literal[...]``: one of its values; ``X | None``: X or None;
* a class: an instance (a Protocol: an object with its members); a
  ``Callable``: anything callable; ``Any``, ``object``: anything.

Arguments left out (their defaults) are not checked, and nothing is converted:
a correct call reaches the function with the very objects it was given.
"""

from __future__ import annotations

import collections.abc as cabc
import difflib
import functools
import inspect
import math
import numbers
import os
import reprlib
import types
import typing
from collections.abc import Callable
from pathlib import PurePath
from typing import Any, ParamSpec, TypeVar

import numpy as np

from moldosc.errors import ConfigError

__all__ = ["Check", "Rule", "above", "at_least", "between", "checked", "one_of", "shown"]

P = ParamSpec("P")
R = TypeVar("R")


def _a(name: str) -> str:
    """``name`` with its article, as said (an FdBeam, a PlantConfig)."""
    return ("an " if name[0] in "AEIOU" or name[:2] == "Fd" else "a ") + name


def _either(texts: list[str]) -> str:
    """``a, b or c``."""
    return texts[0] if len(texts) == 1 else ", ".join(texts[:-1]) + " or " + texts[-1]


#: Where a user gets an object of a class an argument wants (said after "must be a …").
HOW_TO_GET = {
    "PlantConfig": "moldosc.load_plant(...) or moldosc.load_preset(name)",
    "BeamConfig": "a plant's .beam",
    "RunSpec": "moldosc.build_spec(plant) or moldosc.read_spec(path)",
    "FilterDesign": "moldosc.design_filters(plant)",
    "FdBeam": "moldosc.beam_model(plant, 'fd', n)",
    "AnalyticBeam": "moldosc.beam_model(plant, 'analytic')",
    "BeamModel": "moldosc.beam_model(plant)",
    "ParameterSpace": "moldosc.space_of(plant, ...)",
}

_REPR = reprlib.Repr()
_REPR.maxstring = 40
_REPR.maxother = 40
_REPR.maxlist = _REPR.maxtuple = _REPR.maxdict = _REPR.maxset = 4


def shown(value: object) -> str:
    """``value`` as an error message quotes it: a short ``repr`` (an array by its shape and type)."""
    if isinstance(value, np.ndarray):
        return f"array(shape={value.shape}, dtype={value.dtype})"
    text = _REPR.repr(value)  # (a __repr__ that fails is shown as <Type instance at …> by reprlib)
    # reprlib marks a cut with "..."; a long repr of an object it does not know is cut here.
    return text if len(text) <= 80 else text[:80] + "…"


class Check:
    """What one annotation allows.

    Attributes
    ----------
    allowed : str
        The allowed values, said after "must be" (``a finite number``).
    many : str
        The same in the plural, for a sequence's items (``finite numbers``).
    """

    allowed = "anything"
    many = "values"

    def problem(self, value: object) -> str | None:
        """``None`` when ``value`` fits, else what it must be (``must be …``)."""
        return None if self.fits(value) else f"must be {self.allowed}"

    def fits(self, value: object) -> bool:
        return True


#: Python's integers have no bound; NumPy and the core take 64 bits (10**30 became an object array, or an
#: OverflowError in the core's conversion).
INT64 = 2**63


class _Real(Check):
    allowed, many = "a finite number", "finite numbers"

    def fits(self, value: object) -> bool:
        # float first: the common case, without the ABC's slower isinstance.
        if type(value) is float:
            return math.isfinite(value)
        if isinstance(value, int):
            return not isinstance(value, bool) and -INT64 <= value < INT64
        return isinstance(value, numbers.Real) and not isinstance(value, np.bool_) and math.isfinite(value)

    def problem(self, value: object) -> str | None:
        if self.fits(value):
            return None
        if isinstance(value, int) and not isinstance(value, bool):
            return f"must be {self.allowed}: an integer within 64 bits (this one has {value.bit_length()}), or a float"
        return f"must be {self.allowed}"


class _Integer(Check):
    allowed, many = "an integer (64 bits)", "integers"

    def fits(self, value: object) -> bool:
        if type(value) is int:
            return -INT64 <= value < INT64
        return isinstance(value, int | np.integer) and not isinstance(value, bool | np.bool_) and bool(
            -INT64 <= value < INT64)


class _Bool(Check):
    allowed, many = "True or False", "booleans"

    def fits(self, value: object) -> bool:
        return isinstance(value, bool | np.bool_)


class _Instance(Check):
    def __init__(self, cls: type, allowed: str | None = None, many: str | None = None):
        self.cls = cls
        name = cls.__name__
        self.allowed = allowed or _a(name) + (f" ({HOW_TO_GET[name]})" if name in HOW_TO_GET else "")
        self.many = many or f"{name} objects"

    def fits(self, value: object) -> bool:
        return isinstance(value, self.cls)


class _Protocol(Check):
    """A ``typing.Protocol`` that is not runtime-checkable: an object with every member it declares."""

    def __init__(self, cls: type):
        self.members = sorted({name for klass in cls.__mro__[:-1] if klass is not typing.Protocol
                               for name in (*vars(klass), *getattr(klass, "__annotations__", {}))
                               if not name.startswith("_")})
        name = cls.__name__
        words = "".join(" " + w.lower() if w.isupper() else w for w in name).strip()
        self.allowed = f"a {words}" + (f" ({HOW_TO_GET[name]})" if name in HOW_TO_GET else "")
        self.many = f"{words}s"

    def fits(self, value: object) -> bool:
        return all(hasattr(value, m) for m in self.members)


class _Array(Check):
    allowed, many = "a non-empty 1-D NumPy array of real numbers", "arrays"

    def problem(self, value: object) -> str | None:
        if not isinstance(value, np.ndarray):
            return f"must be {self.allowed} (np.asarray(...) of a list)"
        if value.dtype.kind not in "iuf":
            return f"must be {self.allowed}, not of {value.dtype}"
        if value.ndim != 1:
            return f"must be {self.allowed}, not {value.ndim}-D"
        if value.size == 0:
            return f"must be {self.allowed}, not empty"
        return None


class _Literal(Check):
    def __init__(self, choices: tuple[object, ...]):
        self.choices = choices
        self.allowed = "one of " + ", ".join(repr(c) for c in choices)
        self.many = "values each " + self.allowed

    def fits(self, value: object) -> bool:
        # The type too: True == 1, but a flag is not a choice of numbers.
        return any(type(value) is type(c) and value == c for c in self.choices)


class _Sequence(Check):
    """A list, tuple or other sequence of items of ``item``, never a string nor an array."""

    def __init__(self, item: Check, length: int | None = None, items: tuple[Check, ...] = ()):
        self.item, self.length, self.items = item, length, items
        if items:
            self.allowed = f"a sequence of {len(items)} " + (item.many if len(set(map(type, items))) == 1 else "items")
        else:
            self.allowed = f"a list of {item.many}"
        self.many = "sequences"

    def problem(self, value: object) -> str | None:
        # An array is no list: its truth value and `in` differ (`if not ns` raised), so it is refused by name.
        if isinstance(value, np.ndarray):
            return f"must be {self.allowed}, not an array (.tolist() makes one)"
        if isinstance(value, str | bytes) or not isinstance(value, cabc.Sequence):
            return f"must be {self.allowed}"
        if self.items and len(value) != len(self.items):
            return f"must be {self.allowed}, not of {len(value)}"
        for i, v in enumerate(value):
            why = (self.items[i] if self.items else self.item).problem(v)
            if why is not None:
                return f"must be {self.allowed} (item {i} = {shown(v)} {why})"
        return None


class _Mapping(Check):
    def __init__(self, key: Check, value: Check):
        self.key, self.value = key, value
        self.allowed = f"a dict of {value.many} by {key.many}"
        self.many = "dicts"

    def problem(self, value: object) -> str | None:
        if not isinstance(value, cabc.Mapping):
            return f"must be {self.allowed}"
        for k, v in value.items():
            why = self.key.problem(k)
            if why is not None:
                return f"must be {self.allowed} (key {shown(k)} {why})"
            why = self.value.problem(v)
            if why is not None:
                return f"must be {self.allowed} ({shown(k)} = {shown(v)} {why})"
        return None


class _Union(Check):
    def __init__(self, options: list[Check]):
        self.options = options
        self.nullable = any(isinstance(o, _None) for o in options)
        # list[str] | tuple[str, ...] read alike: each allowed text once.
        self.alike = len({o.allowed for o in options if not isinstance(o, _None)}) == 1
        rest = list(dict.fromkeys(o.allowed for o in options if not isinstance(o, _None)))
        self.allowed = _either(rest + (["None"] if self.nullable else []))
        self.many = self.allowed

    def problem(self, value: object) -> str | None:
        if value is None and self.nullable:
            return None
        reasons = []
        for option in self.options:
            if not isinstance(option, _None):
                why = option.problem(value)
                if why is None:
                    return None
                reasons.append(why)
        # One kind of alternative (X | None): its own reason says more (which item, which dtype).
        return reasons[0] + (" or None" if self.nullable else "") if self.alike else f"must be {self.allowed}"


class _None(Check):
    allowed, many = "None", "None"

    def fits(self, value: object) -> bool:
        return value is None


class _Callable(Check):
    allowed, many = "callable", "callables"

    def fits(self, value: object) -> bool:
        return callable(value)


def check_of(annotation: Any) -> Check:
    """The :class:`Check` of a resolved annotation (anything it does not know: no check)."""
    origin, args = typing.get_origin(annotation), typing.get_args(annotation)
    if annotation is Any or annotation is object:
        return Check()  # (Any is a class since Python 3.11, which isinstance refuses)
    if annotation is float:
        return _Real()
    if annotation is int:
        return _Integer()
    if annotation is bool:
        return _Bool()
    if annotation is None or annotation is type(None):
        return _None()
    if annotation is np.ndarray or origin is np.ndarray:
        return _Array()
    if annotation is str:
        return _Instance(str, "a string", "strings")
    if isinstance(annotation, type) and issubclass(annotation, PurePath):
        return _Instance(os.PathLike, "a path", "paths")
    if origin is typing.Annotated:
        return check_of(args[0])
    if origin is typing.Literal:
        return _Literal(args)
    if origin is typing.Union or origin is types.UnionType:
        return _Union([check_of(a) for a in args])
    if origin is cabc.Callable:
        return _Callable()
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            return _Sequence(check_of(args[0]))
        items = tuple(check_of(a) for a in args)
        return _Sequence(items[0], len(items), items) if items else Check()
    if origin in (list, cabc.Sequence, cabc.MutableSequence, cabc.Collection, cabc.Iterable) and args:
        return _Sequence(check_of(args[0]))
    if origin in (dict, cabc.Mapping, cabc.MutableMapping) and len(args) == 2:
        return _Mapping(check_of(args[0]), check_of(args[1]))
    if isinstance(annotation, type):
        if getattr(annotation, "_is_protocol", False) and not getattr(annotation, "_is_runtime_protocol", False):
            return _Protocol(annotation)
        return _Instance(annotation)
    return Check()


class Rule:
    """A limit on a value that its type already fits (``periods`` at least 1), said after "must be".

    Parameters
    ----------
    test
        True when the value is allowed.
    allowed
        What is allowed (``at least 1``).
    """

    def __init__(self, test: Callable[[Any], bool], allowed: str):
        self.test, self.allowed = test, allowed

    def problem(self, value: object) -> str | None:
        if isinstance(value, cabc.Sequence) and not isinstance(value, str):
            # A sequence's items each (orders: each at least 1).
            for i, v in enumerate(value):
                if not self.allows(v):
                    return f"must hold values {self.allowed} (item {i} = {shown(v)})"
            return None
        return None if self.allows(value) else f"must be {self.allowed}"

    def allows(self, value: object) -> bool:
        try:
            return bool(self.test(value))
        except TypeError:
            # A rule on a parameter without annotation sees any value: one it cannot compare is not allowed.
            return False


def at_least(low: float) -> Rule:
    """Values ``≥ low``."""
    return Rule(lambda v: v >= low, f"at least {low:g}")


def above(low: float) -> Rule:
    """Values ``> low``."""
    return Rule(lambda v: v > low, f"> {low:g}")


def between(low: float, high: float) -> Rule:
    """Values from ``low`` to ``high``."""
    return Rule(lambda v: low <= v <= high, f"from {low:g} to {high:g}")


class _OneOf(Rule):
    def __init__(self, choices: Callable[[], list[str]], what: str):
        super().__init__(lambda v: v in choices(), what)
        self.choices = choices

    def problem(self, value: object) -> str | None:
        names = self.choices()
        return None if value in names else f"must be {self.allowed}: {', '.join(names)}"


def one_of(choices: Callable[[], list[str]], what: str) -> Rule:
    """A name among ``choices()`` (asked at each call: the list may grow), the choices listed after ``what``."""
    return _OneOf(choices, what)


def _hints(func: Callable[..., Any], params: list[inspect.Parameter]) -> dict[str, Any]:
    """The resolved annotations of ``func``'s parameters; one that names what its module does not hold (a name
    imported only for the type checker, or in a function's scope) is left unchecked, never an error of the call."""
    try:
        return typing.get_type_hints(func)
    except (NameError, TypeError, AttributeError):
        pass
    found: dict[str, Any] = {}
    for p in params:
        try:
            found[p.name] = typing.get_type_hints(_Single(p.annotation, func))["x"]
        except (NameError, TypeError, AttributeError, SyntaxError):
            continue
    return found


class _Single:
    """One annotation as ``typing.get_type_hints`` reads a function's: in that function's module."""

    def __init__(self, annotation: Any, func: Callable[..., Any]):
        self.__annotations__ = {} if annotation is inspect.Parameter.empty else {"x": annotation}
        self.__globals__ = getattr(func, "__globals__", {})
        self.__module__ = func.__module__


class _Plan:
    """How a function's calls are bound and checked: the signature read at decoration (a rule for no parameter
    is a mistake found at import), the annotations on first use (then, a method's class or a forward reference
    may not exist yet)."""

    def __init__(self, func: Callable[..., Any], rules: dict[str, Rule]):
        # A constructor is called as its class: FdBeam(), not FdBeam.__init__().
        self.name = func.__qualname__.removesuffix(".__init__")
        signature = inspect.signature(func)
        params = list(signature.parameters.values())
        kinds = inspect.Parameter
        if any(p.kind in (kinds.VAR_POSITIONAL, kinds.VAR_KEYWORD) for p in params):
            raise TypeError(f"{self.name}: checked() binds fixed signatures only")
        unknown = set(rules) - {p.name for p in params}
        if unknown:
            raise TypeError(f"{self.name}: rules for no parameter: {sorted(unknown)}")
        self.positional = [p.name for p in params if p.kind in (kinds.POSITIONAL_ONLY, kinds.POSITIONAL_OR_KEYWORD)]
        self.keywords = {p.name for p in params if p.kind != kinds.POSITIONAL_ONLY}
        self.required = [p.name for p in params if p.default is inspect.Parameter.empty]
        self.names = [p.name for p in params if p.name != "self"]
        self.func, self.params, self.rules = func, params, rules
        self.checks: dict[str, Check] | None = None

    def _checks(self) -> dict[str, Check]:
        if self.checks is None:
            hints = _hints(self.func, self.params)
            self.checks = {p.name: check_of(hints[p.name]) for p in self.params if p.name in hints}
        return self.checks

    def fail(self, message: str, key: str) -> ConfigError:
        return ConfigError(f"{self.name}(): {message}", key=key)

    def takes(self) -> str:
        return f"it takes {', '.join(self.names)}" if self.names else "it takes no arguments"

    def check(self, args: tuple[Any, ...], kwargs: dict[str, Any]) -> None:
        """Raise :class:`ConfigError` for the first argument that does not bind or fit; return otherwise."""
        if len(args) > len(self.positional):
            shown_names = [n for n in self.positional if n != "self"]
            given = len(args) - (len(self.positional) - len(shown_names))
            rest = [n for n in self.names if n not in self.positional]
            raise self.fail(f"takes {len(shown_names)} positional arguments ({', '.join(shown_names)}) but "
                            f"{given} were given" + (f"; give {', '.join(rest)} by keyword" if rest else ""),
                            self.name)
        for name in kwargs:
            if name not in self.keywords:
                near = difflib.get_close_matches(name, self.names, n=2, cutoff=0.6)
                hint = f"did you mean {' or '.join(repr(n) for n in near)}? " if near else ""
                raise self.fail(f"no argument {name!r}: {hint}{self.takes()}", name)
            if name in self.positional[: len(args)]:
                raise self.fail(f"{name} given twice, by position and by keyword", name)
        for name in self.required:
            if name not in kwargs and name not in self.positional[: len(args)]:
                raise self.fail(f"missing argument {name}; {self.takes()}", name)
        checks = self.checks if self.checks is not None else self._checks()
        for name, value in (*zip(self.positional, args), *kwargs.items()):
            check = checks.get(name)
            why = check.problem(value) if check is not None else None
            rule = self.rules.get(name)
            if why is None and rule is not None and value is not None:
                why = rule.problem(value)
            if why is not None:
                raise self.fail(f"{name} = {shown(value)}: {why}", name)


def checked(func: Callable[P, R], /, **rules: Rule) -> Callable[P, R]:
    """``func`` with its arguments checked before it runs.

    Parameters
    ----------
    func
        A function with annotated parameters (no ``*args`` or ``**kwargs``).
    **rules
        Limits on parameters' values beyond their types, by name (``periods=at_least(1)``).

    Returns
    -------
    Callable
        The same signature (for mypy, ``inspect.signature`` and ``help``): a call that binds and whose
        arguments fit runs ``func`` with them unchanged and returns what it returns; any exception ``func``
        raises passes through as it is.

    Raises
    ------
    ConfigError
        On a call: an unknown keyword (with the nearest valid names), a missing, extra or repeated argument,
        or an argument its annotation or rule does not allow (named as ``.key``); one line.
    """
    plan = _Plan(func, rules)

    @functools.wraps(func)
    def call(*args: P.args, **kwargs: P.kwargs) -> R:
        plan.check(args, kwargs)
        return func(*args, **kwargs)

    return call
