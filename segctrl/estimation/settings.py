"""The ``[sensors]`` and ``[estimator]`` tables of a design file, and a design's loop on sensors.

::

    [sensors.gyro]                # Gyro fields (segctrl.sensors.model), all optional
    bias = 0.01745                # rad/s
    [sensors.accelerometer]       # Accelerometer fields
    height = 0.1                  # m
    [sensors.encoder]             # WheelEncoder fields
    counts_per_rev = 90
    [sensors.faults]              # SensorFaults fields

    [sensors]                     # or, for a transporter without some sensors:
    fitted = ["gyro", "encoder"]  # the sensors it has (default all: gyro, accelerometer, encoder)

    [estimator]
    type = "kalman"               # one of ESTIMATOR_TYPES
    form = "current"              # then the type's SETTINGS

A design without ``[sensors]`` uses the default sensor set whenever an estimator other than
``none`` is chosen. ``fitted`` lists the sensors the transporter has; a sensor left out has no
table of its own, and an estimator that needs it is refused (naming it and what is allowed).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import Any

import segctrl.controllers as controllers
from segctrl.design import DesignContext, check_keys
from segctrl.errors import ControllerError, DesignError, SegctrlError, suggest
from segctrl.estimation.registry import ESTIMATOR_TYPES, estimator_class, with_estimator
from segctrl.linearization import design_model
from segctrl.params import TransporterParams
from segctrl.plant.registry import plant_from_design
from segctrl.sensors.model import SENSOR_NAMES, SENSOR_TABLES, SensorSet

__all__ = ["EstimatorSpec", "design_plant", "loop_from_design", "parse_estimator_table", "parse_sensors_table"]

def parse_sensors_table(table: Mapping[str, Any], ctx: DesignContext) -> SensorSet:
    """A :class:`SensorSet` from a ``[sensors]`` table (sub-tables per sensor, ``fitted`` the sensors it has)."""
    check_keys(table, [*SENSOR_TABLES, "fitted"], ctx)
    parts: dict[str, Any] = {}
    if "fitted" in table:
        fitted = table["fitted"]
        if not isinstance(fitted, list):
            raise ctx.error("fitted", f"{fitted!r} is not a list: give the sensors fitted, some of "
                                      f"{', '.join(SENSOR_NAMES)} (e.g. fitted = [\"gyro\", \"encoder\"])")
        try:
            parts["fitted"] = SensorSet(fitted=tuple(fitted)).fitted
        except SegctrlError as exc:
            raise ctx.error("fitted", str(exc)) from None
        for name in SENSOR_NAMES:
            if name in table and name not in parts["fitted"]:
                raise ctx.error(name, f"the {name} is not fitted (fitted = {list(parts['fitted'])}): remove "
                                      f"[sensors.{name}] or add \"{name}\" to fitted")
    for name, sub in table.items():
        if name == "fitted":
            continue
        if not isinstance(sub, dict):
            raise ctx.error(name, f"must be a table ([sensors.{name}])")
        cls = SENSOR_TABLES[name]
        valid = [f.name for f in fields(cls)]
        check_keys(sub, valid, DesignContext(ctx.source, f"sensors.{name}"))
        try:
            parts[name] = cls(**sub)
        except SegctrlError as exc:
            raise ctx.error(name, str(exc)) from None
    return SensorSet(**parts)


@dataclass(frozen=True)
class EstimatorSpec:
    """A parsed ``[estimator]`` table: the type and its keyword settings."""

    type: str
    settings: dict[str, Any] = field(default_factory=dict)


def parse_estimator_table(table: Mapping[str, Any], ctx: DesignContext) -> EstimatorSpec:
    """An :class:`EstimatorSpec` from an ``[estimator]`` table (keys checked against the type's SETTINGS)."""
    kind = table.get("type")
    if kind is None:
        raise ctx.error("type", f"missing; one of {', '.join(ESTIMATOR_TYPES)}")
    if kind not in ESTIMATOR_TYPES:
        raise ctx.error("type", f"{kind!r}{suggest(str(kind), ESTIMATOR_TYPES)}: must be one of "
                                f"{', '.join(ESTIMATOR_TYPES)}")
    rest = {k: v for k, v in table.items() if k != "type"}
    valid = [] if kind == "none" else list(estimator_class(kind).SETTINGS)
    check_keys(rest, valid, ctx)
    if "channels" in rest:
        rest["channels"] = tuple(rest["channels"]) if isinstance(rest["channels"], list) else rest["channels"]
    return EstimatorSpec(kind, rest)


def design_plant(design: Any) -> Any:
    """What a design's estimator is designed for: the design's transporter, or its plant object.

    The transporter for a plant whose design model is the closed form (the shipped plants);
    the plant object for a plant with its own equations (a user's), so that the estimator's
    model is their linearization (:func:`~segctrl.linearization.design_linear_model`), with
    the transporter's gravity and wheel radius.
    """
    model = design_model(design)
    return model if isinstance(model, TransporterParams) else plant_from_design(design)


def loop_from_design(design: Any, estimator: str | None = None) -> Any:
    """The design's controller, on its estimator (``estimator`` overrides the ``[estimator]`` table).

    Returns the controller itself for "none" (the states plus the scenario's noise).

    Raises
    ------
    ControllerError
        An estimator that cannot be designed (settings, an undetectable sensor set, a dt mismatch),
        naming the design file.
    """
    controller = controllers.controller_from_design(design)
    spec = design.section("estimator")
    name = estimator if estimator is not None else (spec.type if spec is not None else "none")
    if name not in ESTIMATOR_TYPES:
        raise ControllerError(f"estimator '{name}'{suggest(str(name), ESTIMATOR_TYPES)}: must be one of "
                              f"{', '.join(ESTIMATOR_TYPES)}")
    settings = spec.settings if spec is not None and spec.type == name else {}
    try:
        return with_estimator(controller, name, plant=design_plant(design), sensors=design.section("sensors"),
                              settings=settings)
    except (ControllerError, DesignError) as exc:
        raise ControllerError(f"{design.source}: [estimator] {name}: {exc}") from None
