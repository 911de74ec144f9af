"""The limits of settings dataclasses, each declared once next to its field, checked by one function.

A field takes its default and its limit from one of the helpers (:func:`limited`, :func:`positive`,
:func:`non_negative`, :func:`gain`, :func:`speed`, :func:`flag`, :func:`one_of`); the limit is kept in the
field's metadata; a field the caller must give has :data:`REQUIRED` as its default
(``lat_deg: float = limited(REQUIRED, -90.0, 90.0)``). The dataclass's ``__post_init__`` calls
:func:`check_limits` with the prefix its messages start with (``"AdrcParams."``, ``"planner "``, ...), which
checks every limited field in declaration order and raises :class:`~swarmctl.errors.ConfigError` naming the
field, the rule and the value::

    @dataclass(frozen=True)
    class PlannerParams:
        speed_mps: float = positive(2.0)

        def __post_init__(self) -> None:
            check_limits(self, "planner ")
    # PlannerParams(speed_mps=0) -> "planner speed_mps must be a finite number > 0, got 0"

Pure: numpy only (the control package uses it).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from numbers import Real
from typing import Any, TypeVar, overload

import numpy as np

from swarmctl.errors import ConfigError

__all__ = [
    "REQUIRED",
    "Gain",
    "Limit",
    "axis_values",
    "check_limits",
    "flag",
    "gain",
    "limited",
    "ned_axes",
    "ned_property",
    "non_negative",
    "one_of",
    "positive",
    "speed",
]

T = TypeVar("T")

Gain = float | tuple[float, float, float]
"""A gain for all three axes, or one per axis (north, east, down)."""

_KEY = "swarmctl.limit"

REQUIRED: Any = dataclasses.MISSING
"""The default of a limited field that has none: the caller must give it."""


def axis_values(value: Gain, name: str, owner: str) -> np.ndarray:
    """A gain for all axes or per axis, as a (3,) float array; ConfigError naming the field otherwise."""
    try:
        array = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ConfigError(
            f"{owner}.{name} must be a number or a 3-tuple (north, east, down), got {value!r}"
        ) from exc
    if array.ndim == 0:
        return np.full(3, float(array))
    if array.shape != (3,):
        raise ConfigError(f"{owner}.{name} must be a number or a 3-tuple (north, east, down), got {value!r}")
    return array


def ned_axes(horizontal: float, vertical: float) -> np.ndarray:
    """A setting given for the horizontal and the vertical axes as a (3,) float array (north, east, down)."""
    return np.array([horizontal, horizontal, vertical], dtype=float)


class ned_property:
    """A read-only (3,) array attribute (north, east, down) of a settings class, from its fields ``<name>_xy``
    and ``<name>_z``: ``vel_p = ned_property()`` is ``ned_axes(self.vel_p_xy, self.vel_p_z)``."""

    def __init__(self, doc: str | None = None) -> None:
        self.__doc__ = doc
        self.name = ""

    def __set_name__(self, owner: type, name: str) -> None:
        self.name = name

    @overload
    def __get__(self, obj: None, owner: type | None = None) -> ned_property: ...

    @overload
    def __get__(self, obj: object, owner: type | None = None) -> np.ndarray: ...

    def __get__(self, obj: object | None, owner: type | None = None) -> ned_property | np.ndarray:
        if obj is None:
            return self
        return ned_axes(getattr(obj, f"{self.name}_xy"), getattr(obj, f"{self.name}_z"))


def _is_number(value: object) -> bool:
    return isinstance(value, Real) and not isinstance(value, bool)


@dataclass(frozen=True)
class Limit:
    """What a field allows. ``kind``: ``number`` (a finite real), ``gain`` (a :data:`Gain`, every axis
    checked), ``speed`` (a number, then a finite speed > 0), ``flag`` (a bool), ``choice`` (one of
    ``allowed``: strings, or other values such as enum members). ``rule`` overrides the generated wording after
    "must be"; ``message`` the whole message (formatted with ``prefix``, ``name`` and ``value``)."""

    kind: str = "number"
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False
    unit: str = ""
    integer: bool = False
    optional: bool = False
    allowed: tuple[object, ...] = ()
    rule: str | None = None
    message: str | None = None

    def bound(self) -> str:
        """The range in words: ``> 0``, ``>= 0``, ``< 1``, ``> 0 and <= 5``."""
        parts = []
        if self.low is not None:
            parts.append(f"{'>' if self.low_open else '>='} {self.low:g}")
        if self.high is not None:
            parts.append(f"{'<' if self.high_open else '<='} {self.high:g}")
        text = " and ".join(parts)
        return f"{text} {self.unit}".rstrip() if self.unit else text

    def within(self, value: np.ndarray | float) -> bool:
        """Whether ``value`` (a number or an array, every element) is finite and inside the bounds."""
        if isinstance(value, Real):  # a scalar: no array needed (settings are built often, e.g. per telemetry fix)
            number = float(value)
            return (
                math.isfinite(number)
                and (self.low is None or (number > self.low if self.low_open else number >= self.low))
                and (self.high is None or (number < self.high if self.high_open else number <= self.high))
            )
        array = np.asarray(value, dtype=float)
        ok = np.isfinite(array)
        if self.low is not None:
            ok &= (array > self.low) if self.low_open else (array >= self.low)
        if self.high is not None:
            ok &= (array < self.high) if self.high_open else (array <= self.high)
        return bool(ok.all())

    def check(self, value: object, name: str, prefix: str, plain: bool) -> None:
        """ConfigError unless ``value`` is allowed; ``plain``: the generated rule is the bound alone."""
        if self.optional and value is None:
            return
        if self.kind == "flag":
            if not isinstance(value, bool):
                self._fail(value, name, prefix, "true or false")
        elif self.kind == "choice":
            if value not in self.allowed:
                raise ConfigError(
                    self.message.format(prefix=prefix, name=name, value=value)
                    if self.message
                    else f"{prefix}{name} {value!r} is not allowed; use one of {', '.join(map(str, self.allowed))}"
                )
        elif self.kind == "gain":
            # Gain fields belong to classes whose prefix is "Owner.", the owner axis_values names.
            array = axis_values(value, name, prefix.rstrip("."))  # type: ignore[arg-type]
            if not self.within(array):
                self._fail(value, name, prefix, f"finite and {self.bound()} on every axis")
        elif self.kind == "speed":
            if not _is_number(value):
                self._fail(value, name, prefix, "a number (m/s)")
            if not self.within(value):  # type: ignore[arg-type]
                self._fail(value, name, prefix, f"a finite speed {self.bound()} m/s")
        elif not (
            _is_number(value)
            and (not self.integer or isinstance(value, (int, np.integer)))
            and self.within(value)  # type: ignore[arg-type]
        ):
            self._fail(value, name, prefix, self._number_rule(plain))

    def _number_rule(self, plain: bool) -> str:
        """``a finite number > 0``, ``an integer >= 1``, ``a finite number`` (no bound); ``plain``: ``> 0``."""
        bound = self.bound()
        if plain and bound and not self.integer:
            return bound
        return f"{'an integer' if self.integer else 'a finite number'} {bound}".rstrip()

    def _fail(self, value: object, name: str, prefix: str, rule: str) -> None:
        if self.message is not None:
            raise ConfigError(self.message.format(prefix=prefix, name=name, value=value))
        raise ConfigError(f"{prefix}{name} must be {self.rule or rule}, got {value!r}")


def _field(default: T, limit: Limit) -> T:
    return dataclasses.field(default=default, metadata={_KEY: limit})


def limited(
    default: T,
    low: float | None = None,
    high: float | None = None,
    *,
    low_open: bool = False,
    high_open: bool = False,
    unit: str = "",
    integer: bool = False,
    optional: bool = False,
    rule: str | None = None,
    message: str | None = None,
) -> T:
    """A field holding a finite number within ``[low, high]`` (``low_open``/``high_open``: strict); ``None``
    is allowed too if ``optional``; an int if ``integer``."""
    limit = Limit("number", low, high, low_open, high_open, unit, integer, optional, rule=rule, message=message)
    return _field(default, limit)


def positive(default: T, *, message: str | None = None) -> T:
    """A field holding a finite number > 0."""
    return limited(default, 0.0, low_open=True, message=message)


def non_negative(default: T, *, message: str | None = None) -> T:
    """A field holding a finite number >= 0."""
    return limited(default, 0.0, message=message)


def gain(
    default: T, low: float = 0.0, high: float | None = None, *, zero: bool = False, rule: str | None = None
) -> T:
    """A :data:`Gain` field (a number or a 3-tuple), every axis finite and > ``low`` (>= with ``zero``) and,
    given ``high``, < ``high``."""
    limit = Limit("gain", low, high, low_open=not zero, high_open=high is not None, rule=rule)
    return _field(default, limit)


def speed(default: T) -> T:
    """A speed field (m/s): a number, finite and > 0."""
    return _field(default, Limit("speed", 0.0, low_open=True))


def flag(default: T) -> T:
    """A field that is true or false."""
    return _field(default, Limit("flag"))


def one_of(default: T, allowed: Sequence[object], *, message: str | None = None) -> T:
    """A field whose value is one of ``allowed`` (strings, or enum members and the like, named by ``str``)."""
    return _field(default, Limit("choice", allowed=tuple(allowed), message=message))


def check_limits(settings: Any, prefix: str, *, plain: bool = False) -> None:
    """ConfigError at the first field of the dataclass ``settings`` whose value its limit does not allow.

    Messages read ``{prefix}{field} must be {rule}, got {value!r}``; ``plain``: a number's rule is only its
    bound (``> 0``), else ``a finite number > 0``."""
    cls = type(settings)
    limits = _LIMITS.get(cls)
    if limits is None:
        fields = dataclasses.fields(cls)
        limits = _LIMITS[cls] = tuple((item.name, item.metadata[_KEY]) for item in fields if _KEY in item.metadata)
    for name, limit in limits:
        limit.check(getattr(settings, name), name, prefix, plain)


_LIMITS: dict[type, tuple[tuple[str, Limit], ...]] = {}
"""Per dataclass, its limited fields in declaration order with their limits (read once)."""


def parse_assignments(items: Sequence[str], option: str) -> dict[str, float]:
    """``NAME=VALUE`` command-line items (a repeated ``option``) as a mapping; a ConfigError names the item
    that is not one."""
    values: dict[str, float] = {}
    for item in items:
        name, sep, value = item.partition("=")
        try:
            number = float(value)
        except ValueError:
            sep = ""
        if not sep or not name.strip() or not math.isfinite(number):
            raise ConfigError(f"{option} {item!r}: expected NAME=VALUE with a finite number")
        values[name.strip()] = number
    return values
