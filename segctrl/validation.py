"""One validator for every setting: constraints declared once, checked in one place.

A setting's constraint is a value -- an :class:`Interval` for a number, a :class:`Choice`
for a name -- declared once beside the setting (parameter tables, controller settings,
scenario fields, uncertain keys). The same declaration serves the Python API, design
files (TOML) and the command line, and produces the error message: the parameter, the
value, its unit and the allowed range, e.g. ::

    >>> Interval(0, 500, closed="right", unit="kg").check("rider_mass", -3)
    Traceback (most recent call last):
    ...
    segctrl.errors.ParameterError: rider_mass = -3 kg: must be in (0, 500] kg

Front ends only add where the value came from: a design file prefixes its file, table and
key; the CLI its option (``--samples``).
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

from segctrl.errors import ControllerError, ParameterError, SegctrlError, suggest

__all__ = [
    "Choice",
    "Flag",
    "Interval",
    "SettingError",
    "check_known",
    "check_setting",
    "format_number",
    "invalid_examples",
    "is_number",
    "shown",
]

_CLOSED = ("both", "left", "right", "neither")


class SettingError(ControllerError, ParameterError):
    """A controller's or an actuator limit's setting is out of its declared range.

    Both a :class:`~segctrl.errors.ControllerError` (the controllers raise it) and a
    :class:`~segctrl.errors.ParameterError` (every out-of-range value is one).
    """


def format_number(x: float) -> str:
    """A bound or value as text: ``3`` for 3.0, ``inf``, else the shortest exact repr."""
    x = float(x)
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    if x.is_integer() and abs(x) < 1e16:
        return str(int(x))
    return repr(x)


def shown(value: Any) -> str:
    """A value as a message shows it: its repr, numpy scalars as the Python number."""
    if isinstance(value, numbers.Number) and hasattr(value, "item"):
        value = value.item()
    return repr(value)


def is_number(value: Any) -> bool:
    """True for a real number: int, float or a numpy scalar, but not a bool."""
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


@dataclass(frozen=True)
class Interval:
    """An allowed range of a number (a real or an integer), with its unit.

    Parameters
    ----------
    low, high : float
        Bounds; ``-inf``/``inf`` for none.
    closed : {"both", "left", "right", "neither"}
        Which bounds belong to the range (an infinite bound never does).
    integer : bool
        Only integral values (returned as ``int``).
    finite : bool
        Reject ``inf`` (NaN is always rejected). With ``finite=False`` an infinite
        value is accepted where the range reaches it, e.g. a limit ``inf`` meaning none.
    unit : str
        Unit for messages ("kg", "rad/s"); "" or "-" for none.
    low_text, high_text : str
        Text for a bound in messages (``"pi/2"``), instead of its digits.
    error : type of SegctrlError
        Error raised by :meth:`check` (default :class:`~segctrl.errors.ParameterError`).
    """

    low: float = -math.inf
    high: float = math.inf
    closed: str = "both"
    integer: bool = False
    finite: bool = True
    unit: str = ""
    low_text: str = ""
    high_text: str = ""
    error: type[SegctrlError] = ParameterError

    def __post_init__(self) -> None:
        if self.closed not in _CLOSED:
            raise ValueError(f"Interval closed = {self.closed!r}{suggest(str(self.closed), _CLOSED)}: "
                             f"must be one of {', '.join(_CLOSED)}")
        if math.isnan(self.low) or math.isnan(self.high) or self.low > self.high:
            raise ValueError(f"Interval bounds low = {self.low!r}, high = {self.high!r}: need low <= high")

    # -- the range ------------------------------------------------------------------------------
    @property
    def low_open(self) -> bool:
        """True if ``low`` itself is excluded."""
        return self.closed in ("right", "neither") or math.isinf(self.low)

    @property
    def high_open(self) -> bool:
        """True if ``high`` itself is excluded."""
        return self.closed in ("left", "neither") or math.isinf(self.high)

    def _in_range(self, v: float) -> bool:
        if math.isinf(v):
            # an infinite value is in range when the range is unbounded on that side
            return not self.finite and (self.high == math.inf if v > 0 else self.low == -math.inf)
        ok_lo = v > self.low if self.low_open else v >= self.low
        ok_hi = v < self.high if self.high_open else v <= self.high
        return ok_lo and ok_hi

    def contains(self, value: Any) -> bool:
        """True if :meth:`check` accepts ``value``."""
        return self.problem(value) is None

    def contains_range(self, lo: float, hi: float) -> bool:
        """True if every value of the closed interval [lo, hi] is in the range."""
        return self._in_range(float(lo)) and self._in_range(float(hi))

    def _unit(self) -> str:
        return f" {self.unit}" if self.unit and self.unit != "-" else ""

    def describe(self) -> str:
        """The range as text: ``> 0 kg``, ``<= 1``, ``in (0, 500] kg``, ``any number``."""
        lo = self.low_text or format_number(self.low)
        hi = self.high_text or format_number(self.high)
        unit = self._unit()
        if math.isinf(self.low) and math.isinf(self.high):
            return "any number" + (f" ({self.unit})" if unit else "")
        if math.isinf(self.high):
            return f"{'>' if self.low_open else '>='} {lo}{unit}"
        if math.isinf(self.low):
            return f"{'<' if self.high_open else '<='} {hi}{unit}"
        return f"in {'(' if self.low_open else '['}{lo}, {hi}{')' if self.high_open else ']'}{unit}"

    def interval_text(self) -> str:
        """The range in interval notation, ``(0, inf) kg``, whatever its bounds."""
        lo = self.low_text or format_number(self.low)
        hi = self.high_text or format_number(self.high)
        return f"{'(' if self.low_open else '['}{lo}, {hi}{')' if self.high_open else ']'}{self._unit()}"

    # -- checking -------------------------------------------------------------------------------
    def problem(self, value: Any) -> str | None:
        """What is wrong with ``value`` (``"must be > 0 kg"``), or None if it is allowed."""
        kind = "an integer" if self.integer else "a number"
        if not is_number(value):
            bounded = not (math.isinf(self.low) and math.isinf(self.high))
            return f"expected {kind}" + (f" {self.describe()}" if bounded else self._unit_paren())
        v = float(value)
        if math.isnan(v) or (math.isinf(v) and self.finite):
            return "must be finite" + (f" and {self.describe()}"
                                       if not (math.isinf(self.low) and math.isinf(self.high)) else "")
        if self.integer and not (math.isinf(v) or v.is_integer()):
            return f"must be an integer {self.describe()}".replace(" any number", "")
        if not self._in_range(v):
            return f"must be {self.describe()}"
        return None

    def _unit_paren(self) -> str:
        return f" ({self.unit})" if self._unit() else ""

    def message(self, name: str, value: Any) -> str:
        """The error message for ``name = value`` (assumes :meth:`problem` is not None)."""
        unit = self._unit() if is_number(value) else ""
        return f"{name} = {shown(value)}{unit}: {self.problem(value)}"

    def check(self, name: str, value: Any, *, error: type[SegctrlError] | None = None) -> Any:
        """Return ``value`` coerced (``float``, or ``int`` if ``integer``), or raise.

        Parameters
        ----------
        name : str
            The parameter's name, for the message.
        value : number
            The value to check.
        error : type of SegctrlError, optional
            Raise this instead of the interval's own error class.

        Raises
        ------
        SegctrlError
            (the chosen subclass) naming the parameter, the value, the unit and the range.
        """
        reason = self.problem(value)
        if reason is not None:
            raise (error or self.error)(self.message(name, value))
        if self.integer and isinstance(value, numbers.Integral):
            return int(value)  # exactly: a 64-bit seed does not survive a round trip through float
        v = float(value)
        return int(v) if self.integer and math.isfinite(v) else v

    def parse(self, name: str, text: str, *, error: type[SegctrlError] | None = None) -> Any:
        """Like :meth:`check` for a value given as text (a command-line argument)."""
        cls = error or self.error
        try:
            value: float | int = int(text) if self.integer else float(text)
        except (TypeError, ValueError):
            if self.integer:
                try:
                    as_float = float(text)
                except (TypeError, ValueError):
                    as_float = None
                if as_float is not None and math.isfinite(as_float) and as_float.is_integer():
                    return self.check(name, int(as_float), error=error)
            kind = "an integer" if self.integer else "a number"
            raise cls(f"{name} = {text!r}: is not {kind}"
                      + (f" (expected {kind} {self.describe()})"
                         if not (math.isinf(self.low) and math.isinf(self.high)) else "")) from None
        return self.check(name, value, error=error)


@dataclass(frozen=True)
class Flag:
    """A boolean setting: ``True`` or ``False`` only (not 0, 1 or ``"true"``).

    Parameters
    ----------
    error : type of SegctrlError
        Error raised by :meth:`check`.
    """

    error: type[SegctrlError] = ParameterError

    def problem(self, value: Any) -> str | None:
        """What is wrong with ``value``, or None if it is a bool."""
        return None if isinstance(value, (bool, np_bool_types())) else "expected true or false"

    def message(self, name: str, value: Any) -> str:
        """The error message for ``name = value``."""
        return f"{name} = {shown(value)}: expected true or false"

    def check(self, name: str, value: Any, *, error: type[SegctrlError] | None = None) -> bool:
        """Return ``value`` as a bool, else raise naming the setting."""
        if self.problem(value) is not None:
            raise (error or self.error)(self.message(name, value))
        return bool(value)


def np_bool_types() -> tuple[type, ...]:
    """numpy's bool scalar type (imported lazily: this module does not need numpy otherwise)."""
    import numpy as np

    return (np.bool_,)


@dataclass(frozen=True)
class Choice:
    """A name that must be one of ``options``; a near miss gets a did-you-mean hint.

    Parameters
    ----------
    options : tuple of str
        The allowed names.
    error : type of SegctrlError
        Error raised by :meth:`check`.
    """

    options: tuple[str, ...]
    error: type[SegctrlError] = ParameterError

    def problem(self, value: Any) -> str | None:
        """What is wrong with ``value``, or None if it is one of the options."""
        if isinstance(value, str) and value in self.options:
            return None
        return f"must be one of {', '.join(self.options)}"

    def message(self, name: str, value: Any) -> str:
        """The error message for ``name = value``."""
        hint = suggest(value, self.options) if isinstance(value, str) else ""
        return f"{name} = {shown(value)}{hint}: must be one of {', '.join(self.options)}"

    def check(self, name: str, value: Any, *, error: type[SegctrlError] | None = None) -> str:
        """Return ``value`` if it is one of the options, else raise naming the setting."""
        if not isinstance(value, str) or value not in self.options:
            raise (error or self.error)(self.message(name, value))
        return value


def check_known(keys: Iterable[str], valid: Iterable[str], *, what: str = "key",
                error: type[SegctrlError] = ParameterError) -> None:
    """Reject the first of ``keys`` not in ``valid``, suggesting the closest valid name.

    Raises
    ------
    SegctrlError
        ``unknown <what> 'rider_mas' (did you mean 'rider_mass'?); valid: ...``
    """
    names = list(valid)
    for key in keys:
        if key not in names:
            raise error(f"unknown {what} '{key}'{suggest(str(key), names)}; valid: {', '.join(names)}")


#: A declared constraint of one setting.
Constraint = Interval | Choice | Flag


def check_setting(constraints: Any, name: str, value: Any, *, prefix: str = "",
                  error: type[SegctrlError] | None = SettingError) -> Any:
    """``value`` checked against ``constraints[name]`` (returned as is when none is declared).

    Parameters
    ----------
    constraints : mapping of str to Interval, Choice or Flag
        The declarations (a class's ``CONSTRAINTS``).
    name : str
        The setting.
    value : object
        Its value; ``None`` is passed through (the setting's "not given").
    prefix : str
        Put before the name in the message (``"limits."``).
    error : type of SegctrlError, optional
        The error class (default :class:`SettingError`).
    """
    constraint = constraints.get(name)
    if constraint is None or value is None:
        return value
    return constraint.check(prefix + name, value, error=error)


def invalid_examples(constraint: Constraint) -> list[tuple[str, Any]]:
    """Values a constraint must refuse, each with what it tests: below, above, wrong type, NaN.

    Generated from the declaration (for the contract tests): a value just outside each
    finite bound (the bound itself when excluded), ``inf`` where the range is finite-only,
    a string for a number, a number for a name or a bool, NaN for a number, and an integer
    range's half-way value.
    """
    out: list[tuple[str, Any]] = []
    if isinstance(constraint, Interval):
        c = constraint
        if math.isfinite(c.low):
            out.append(("below", c.low if c.low_open else c.low - max(1.0, abs(c.low)) * 0.5))
        if math.isfinite(c.high):
            out.append(("above", c.high if c.high_open else c.high + max(1.0, abs(c.high)) * 0.5))
        if c.integer:  # an integer setting's out-of-range value as an integer (as a TOML file gives it)
            out = [(what, int(v)) if float(v).is_integer() else (what, v) for what, v in out]
        if c.finite:
            out.append(("infinite", math.inf))
        out.append(("wrong type", "1"))
        out.append(("NaN", math.nan))
        if c.integer:
            mid = (max(c.low, 0.0) if math.isfinite(c.low) else 0.0) + 1.5
            out.append(("not integral", mid))
        return [(what, v) for what, v in out if not c.contains(v)]
    if isinstance(constraint, Choice):
        wrong = (constraint.options[0] + "x") if constraint.options else "x"
        return [("not an option", wrong), ("wrong type", 1.0)]
    if isinstance(constraint, Flag):
        return [("wrong type", "true"), ("wrong type", 1)]
    raise TypeError(f"not a constraint: {constraint!r}")  # pragma: no cover - a declaration bug
