r"""The ``[controller]`` table of a design file.

::

    [controller]
    type = "lqr"                  # one of CONTROLLER_TYPES (segctrl.controllers.registry)
    dt = 0.01                     # sample time (s), every type
    inputs = "F_T"                # then the type's own keyword settings...
    max_state = [1.0, 1.0, 0.1, 0.5]
    [controller.limits]           # optional InputLimits fields, every type
    thrust_max = 400.0
    [controller.pushback]         # optional: tilt back before the motor runs out, every type
    duty = 0.8                    # (segctrl.controllers.pushback)

The table is parsed by the controller class registered under ``type``: its class
attribute ``SETTINGS`` maps each keyword to ``(kind, description)``, kind one of
``"number"``, ``"bool"``, ``"str"``, ``"array"`` (a number, a list of numbers or a
list of lists), ``"poles"`` (a list of numbers or ``[re, im]`` pairs) or ``"limits"``
(a table of InputLimits fields), and its class attribute ``CONSTRAINTS`` maps a scalar
setting to its range or choices (an ``Interval``, ``Choice`` or ``Flag`` of
:mod:`segctrl.validation`), declared once beside ``SETTINGS``. :func:`parse_settings`
checks keys (suggesting the closest valid one), types, and each declared constraint (the
message is the Python check's, after the file and table); the limits are checked by
:class:`~segctrl.controllers.base.InputLimits`; the remaining values (matrices, poles) by
the controller when it is built (:func:`segctrl.controllers.controller_from_design`).

The table is read by the class's ``settings_from_table(table, ctx) -> dict``
(:meth:`segctrl.controllers.base.Controller.settings_from_table`: by ``SETTINGS``); a
type with settings this scheme cannot express overrides it (the MPC types do); it
receives the table without ``type`` and a :class:`~segctrl.design.DesignContext`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from segctrl.controllers.common import COMMON_CONSTRAINTS
from segctrl.controllers.input_limits import LIMIT_CONSTRAINTS, InputLimits
from segctrl.controllers.pushback import parse_pushback_table
from segctrl.controllers.registry import CONTROLLER_TYPES, controller_class
from segctrl.design import DesignContext, check_keys, get_number
from segctrl.errors import ControllerError, DesignError, suggest
from segctrl.validation import Choice, Flag, Interval, SettingError

__all__ = ["COMMON_SETTINGS", "ControllerSettingsError", "ControllerSpec", "parse_controller_table",
           "parse_settings"]

#: Settings every controller type accepts.
COMMON_SETTINGS: dict[str, tuple[str, str]] = {
    "dt": ("number", "sample time (s), default 0.01"),
    "limits": ("limits", "actuator limits: thrust_max (N), beta_max (rad), thrust_rate_max (N/s), "
                         "beta_rate_max (rad/s)"),
}
LIMIT_KEYS = tuple(LIMIT_CONSTRAINTS)


class ControllerSettingsError(ControllerError, DesignError):
    """A ``[controller]`` table is malformed: both a ControllerError and a DesignError."""


@dataclass(frozen=True)
class ControllerSpec:
    """A parsed ``[controller]`` table: the type and its keyword settings."""

    type: str
    settings: dict[str, Any] = field(default_factory=dict)
    #: ``[controller.pushback]`` (:class:`~segctrl.controllers.pushback.PushbackSettings`), or None
    pushback: Any = None

    def build(self, plant: Any = None) -> Any:
        """The controller, designed for ``plant`` (TransporterParams, LinearModel or None)."""
        return controller_class(self.type)(plant, **self.settings)


def _error(ctx: DesignContext, key: str | None, message: str) -> ControllerSettingsError:
    return ControllerSettingsError(str(ctx.error(key, message)))


def _array(value: Any, key: str, ctx: DesignContext) -> Any:
    def ok(v: Any) -> bool:
        return isinstance(v, (int, float)) and not isinstance(v, bool)

    if ok(value):
        return float(value)
    if isinstance(value, list) and all(ok(v) for v in value):
        return [float(v) for v in value]
    if isinstance(value, list) and value and all(isinstance(r, list) and all(ok(v) for v in r) for r in value):
        if len({len(r) for r in value}) != 1:
            raise _error(ctx, key, "rows of a matrix must have equal lengths")
        return [[float(v) for v in r] for r in value]
    raise _error(ctx, key, f"expected a number, a list of numbers or a list of rows, got {value!r}")


def _poles(value: Any, key: str, ctx: DesignContext) -> list[complex]:
    if not isinstance(value, list) or not value:
        raise _error(ctx, key, f"expected a list of poles (numbers or [re, im] pairs), got {value!r}")
    out = []
    for v in value:
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            out.append(complex(float(v), 0.0))
        elif isinstance(v, list) and len(v) == 2 and all(isinstance(a, (int, float)) and not isinstance(a, bool)
                                                         for a in v):
            out.append(complex(float(v[0]), float(v[1])))
        else:
            raise _error(ctx, key, f"pole {v!r}: expected a number or an [re, im] pair")
    return out


def setting_kind(constraint: Any) -> str:
    """The design-file kind a constraint implies: ``"bool"``, ``"str"`` or ``"number"`` (``"array"`` if none)."""
    if isinstance(constraint, Flag):
        return "bool"
    if isinstance(constraint, Choice):
        return "str"
    if isinstance(constraint, Interval):
        return "number"
    return "array"


def parse_settings(schema: Mapping[str, tuple[str, str]], table: Mapping[str, Any],
                   ctx: DesignContext, constraints: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Check keys and types of ``table`` against ``schema`` (plus :data:`COMMON_SETTINGS`).

    A setting with a declared constraint (``constraints``, the class's ``CONSTRAINTS``, plus
    the common ``dt``) is also checked against it here, with the message the Python check
    gives after the file and table; ``limits`` is checked by
    :class:`~segctrl.controllers.base.InputLimits` itself.
    """
    full = {**COMMON_SETTINGS, **schema}
    declared = {**COMMON_CONSTRAINTS, **(constraints or {})}
    try:
        check_keys(table, list(full), ctx)
    except DesignError as exc:
        raise ControllerSettingsError(str(exc)) from None
    out: dict[str, Any] = {}
    for key, value in table.items():
        kind = full[key][0]
        constraint = declared.get(key)
        if constraint is not None and kind in ("number", "bool", "str"):
            if constraint.problem(value) is not None:
                raise _error(ctx, None, constraint.message(key, value))
            out[key] = constraint.check(key, value)
        elif kind == "number":
            try:
                out[key] = get_number(table, key, ctx)
            except DesignError as exc:
                raise ControllerSettingsError(str(exc)) from None
        elif kind == "bool":
            if not isinstance(value, bool):
                raise _error(ctx, key, f"expected true or false, got {value!r}")
            out[key] = value
        elif kind == "str":
            if not isinstance(value, str):
                raise _error(ctx, key, f"expected a string, got {value!r}")
            out[key] = value
        elif kind == "array":
            out[key] = _array(value, key, ctx)
        elif kind == "poles":
            out[key] = _poles(value, key, ctx)
        elif kind == "limits":
            if not isinstance(value, dict):
                raise _error(ctx, key, "expected a table [controller.limits]")
            try:
                InputLimits.from_mapping(value)
            except SettingError as exc:
                raise _error(ctx, None, str(exc)) from None
            out[key] = {k: float(v) for k, v in value.items()}
        else:  # pragma: no cover - a schema bug, not user input
            raise TypeError(f"unknown setting kind {kind!r} for {key!r}")
    return out


def parse_controller_table(table: Mapping[str, Any], ctx: DesignContext) -> ControllerSpec:
    """Parser of the ``[controller]`` table (registered in :data:`segctrl.design.SECTION_PARSERS`)."""
    if "type" not in table:
        raise _error(ctx, "type", f"missing; one of {', '.join(CONTROLLER_TYPES)}")
    kind = table["type"]
    if not isinstance(kind, str) or kind not in CONTROLLER_TYPES:
        hint = suggest(kind, CONTROLLER_TYPES) if isinstance(kind, str) else ""
        raise _error(ctx, "type", f"unknown controller type {kind!r}{hint}; valid: {', '.join(CONTROLLER_TYPES)}")
    cls = controller_class(kind)
    rest = {k: v for k, v in table.items() if k not in ("type", "pushback")}
    pushback = None if "pushback" not in table else parse_pushback_table(table["pushback"], ctx)
    return ControllerSpec(kind, cls.settings_from_table(rest, ctx), pushback)

