"""The registry of controller types, and building a controller from a design file.

:data:`CONTROLLER_TYPES` maps a design file's ``[controller] type`` to the class, as
``"module:Class"`` imported only when used. To add a type (as ``"mpc_linear"`` /
``"mpc_nonlinear"`` were added), add one line here, and give the class

- ``name`` (the type string), and the protocol of :class:`segctrl.controllers.base.Controller`;
- an ``__init__(self, plant=None, *, dt=..., limits=None, <every setting as a keyword>)``,
  storing each parameter under its own name (``get_params`` / ``clone`` / pickling read
  them back by the signature), validating every setting and raising
  :class:`~segctrl.errors.ControllerError` naming the field; learned state ends in ``_``;
- a class attribute ``SETTINGS = {"key": (kind, "description"), ...}`` (kinds in
  :mod:`segctrl.controllers.settings`), or, for settings that scheme cannot express, an
  override of the classmethod ``settings_from_table(table, ctx) -> dict`` (its default
  on :class:`~segctrl.controllers.base.Controller` parses the table by ``SETTINGS``);
- a numpydoc "Parameters" section listing ``plant`` and every keyword.

The contract tests (tests/test_controllers_contract.py, tests/test_controllers_params.py)
then run over the new type as soon as it is listed in ``CASES``; the signature, the
settings table and the docstring must name the same settings.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from segctrl.design import Design, design_catalog, load_design, shipped_designs
from segctrl.errors import ControllerError, DesignError, suggest
from segctrl.linearization import design_model
from segctrl.params import TransporterParams
from segctrl.plant.motor import thrust_limit
from segctrl.plant.registry import plant_from_design, plant_spec

__all__ = ["CONTROLLER_TYPES", "DRIVE_SETTINGS", "TYPE_PREFIX", "NamedController", "controller_class",
           "controller_from_design", "drive_settings", "resolve_controller_name", "thrust_limit_note"]

#: design-file type -> "module:Class".
CONTROLLER_TYPES: dict[str, str] = {
    "lqr": "segctrl.controllers.lq:LQR",
    "lqi": "segctrl.controllers.lqi:LQI",
    "pole_placement": "segctrl.controllers.placement:PolePlacement",
    "pid_beta": "segctrl.controllers.pid:PIDBeta",
    "pid_cascade": "segctrl.controllers.cascade:CascadePID",
    "open_loop": "segctrl.controllers.open_loop:OpenLoop",
    "mpc_linear": "segctrl.controllers.mpc_linear:LinearMPC",
    "mpc_nonlinear": "segctrl.controllers.mpc_nonlinear:NonlinearMPC",
    "statespace": "segctrl.controllers.statespace:StateSpaceController",
    "refloat": "segctrl.controllers.refloat:Refloat",
}


#: The wrapper that carries ``[controller.pushback]`` (imported when used, as the types are).
PUSHBACK_WRAPPER = "segctrl.controllers.pushback_wrapper:Pushback"

#: How a bare controller type is spelled where a controller is named (``type:pid_beta``): the type
#: with its class defaults. A name without it is a design (``pid_beta``: designs/pid_beta.toml).
TYPE_PREFIX = "type:"


@dataclass(frozen=True)
class NamedController:
    """What a controller name on the command line (or in ``[montecarlo] controllers``) means.

    Attributes
    ----------
    label : str
        The name of its row in tables, JSON and stores: the design's name, ``type:KIND`` for a
        bare type, or the own design's controller type for ``design``.
    type : str
        The registered controller type.
    settings : dict
        The ``[controller]`` settings (empty: the type's class defaults).
    source : str or None
        The design file the settings come from (None: a bare type).
    design : Design or None
        That design (None: a bare type).
    """

    label: str
    type: str
    settings: dict[str, Any] = field(default_factory=dict)
    source: str | None = None
    design: Design | None = None


def resolve_controller_name(name: str, own: Design | None = None) -> NamedController:
    """The one meaning of a controller name, in every command that takes one.

    - ``design``: the ``[controller]`` table of ``own`` (the command's DESIGN);
    - ``type:KIND``: the registered controller type KIND with its class defaults (no design);
    - a shipped design's name (``pid_beta``, ``lqr``; ``segctrl designs``) or a design file
      PATH (an existing file of that name wins, as for DESIGN): that design's ``[controller]``
      table -- so ``pid_beta`` is designs/pid_beta.toml at 86.07374 N, as in ``segctrl
      simulate pid_beta``, never the type's default thrust of 0 N.

    Raises
    ------
    DesignError
        An unknown name (a bare type name gets the hint ``type:KIND``), or a design without a
        ``[controller]`` table.
    """
    if name == "design":
        spec = own.section("controller") if own is not None else None
        if spec is None:
            where = own.source if own is not None else "the built-in default design"
            raise DesignError(f"{where}: no [controller] table for 'design'; name the controllers to run "
                              f"(a shipped design: {', '.join(shipped_designs())}; or {TYPE_PREFIX}KIND)")
        assert own is not None  # spec came from it
        return NamedController(spec.type, spec.type, drive_settings(own, spec.type, dict(spec.settings)),
                               own.source, own)
    if name.startswith(TYPE_PREFIX):
        kind = name[len(TYPE_PREFIX):]
        if kind not in CONTROLLER_TYPES:
            types = ", ".join(TYPE_PREFIX + k for k in CONTROLLER_TYPES)
            raise DesignError(f"controllers: '{name}': unknown controller type "
                              f"'{kind}'{suggest(kind, CONTROLLER_TYPES)}; types: {types}")
        return NamedController(name, kind)
    shipped = shipped_designs()
    if name.endswith(".toml") or Path(name).is_file() or name in shipped:
        other = load_design(name)
        spec = other.section("controller")
        if spec is None:
            raise DesignError(f"controllers: '{name}' ({other.source}): that design has no [controller] table")
        label = other.name if name not in shipped or Path(name).is_file() else name
        return NamedController(label, spec.type, drive_settings(other, spec.type, dict(spec.settings)),
                               other.source, other)
    valid = ["design", *shipped]
    hint = (f" ('{name}' is a controller type: its class defaults are '{TYPE_PREFIX}{name}'"
            + "".join(f", the shipped design of that type '{d}'" for d in _designs_of_type(name)) + ")"
            if name in CONTROLLER_TYPES else suggest(name, valid))
    raise DesignError(f"controllers: unknown controller '{name}'{hint}; valid: {', '.join(valid)}, a design "
                      f"file PATH.toml, or {TYPE_PREFIX}KIND (a bare controller type: "
                      f"{', '.join(CONTROLLER_TYPES)})")


def _designs_of_type(kind: str) -> list[str]:
    return [row["name"] for row in design_catalog() if row["controller"] == kind]


def controller_class(kind: str) -> Any:
    """The class registered as ``kind``."""
    if kind not in CONTROLLER_TYPES:
        raise ControllerError(f"unknown controller type {kind!r}{suggest(kind, CONTROLLER_TYPES)}; "
                              f"valid: {', '.join(CONTROLLER_TYPES)}")
    module, _, name = CONTROLLER_TYPES[kind].partition(":")
    return getattr(importlib.import_module(module), name)


def controller_from_design(design: Any, model: Any = None) -> Any:
    """Build the controller of a design's ``[controller]`` table.

    Parameters
    ----------
    design : Design
        A parsed design file with a ``[controller]`` table.
    model : TransporterParams, LinearModel or Plant, optional
        The plant to design for. If omitted: the design's transporter for a plant whose design
        model is the closed form (:func:`~segctrl.linearization.design_model`: the shipped
        plants), else the design's plant object itself (a user's plant), so that every
        controller is designed on the linearization of its equations
        (:func:`~segctrl.linearization.design_linear_model`) and an MPC, which also needs the
        transporter, gets both.

    Returns
    -------
    Controller

    Raises
    ------
    ControllerError
        No ``[controller]`` table, or settings the controller refuses (the message names
        the design file and the field).
    """
    spec = design.section("controller")
    if spec is None:
        raise ControllerError(f"{design.source}: no [controller] table; add one with type = one of "
                              f"{', '.join(CONTROLLER_TYPES)}")
    if model is None:
        # the linearization layer sits above the controllers' module-level imports (CONTRIBUTING.md)

        model = design_model(design)
        if not isinstance(model, TransporterParams):  # a plant with its own equations
            model = plant_from_design(design)
    try:
        ctrl = controller_class(spec.type)(model, **drive_settings(design, spec.type, spec.settings))
        return ctrl if spec.pushback is None else carry_pushback(ctrl, spec.pushback, design)
    except ControllerError as exc:
        raise ControllerError(f"{design.source}: [controller] {exc}") from None


#: Settings a controller type may declare (in its ``SETTINGS``) that its design's ``[plant]`` table
#: fills when the ``[controller]`` table gives none: the drive in motor terms
#: (:mod:`segctrl.plant.motor`) and the slip plant's motor envelope.
DRIVE_SETTINGS: dict[str, str] = {"torque_constant": "torque_constant", "current_max": "phase_current_max",
                                  "motor_stall_torque": "motor_stall_torque",
                                  "motor_no_load_speed": "motor_no_load_speed"}


def drive_settings(design: Any, kind: str, settings: dict[str, Any]) -> dict[str, Any]:
    """The ``[controller]`` settings with what the design's drive determines.

    * ``limits.thrust_max``: where the ``[plant]`` table gives a torque limit in motor terms
      (``wheel_torque_max``, or ``torque_constant`` with ``phase_current_max``) and
      ``[controller.limits]`` gives no ``thrust_max``, the thrust limit follows from it,
      F_max = tau_s / R (:func:`segctrl.plant.motor.thrust_limit`), for every controller type;
    * the :data:`DRIVE_SETTINGS` a type declares and the table leaves out, from the ``[plant]``
      table (its motor terms, or the slip plant's envelope they set).

    Returns
    -------
    dict
        The settings to build the controller with (``settings`` itself when nothing changes).
    """
    spec = plant_spec(design)
    drive = dict(spec.drive)
    values = dict(spec.values)
    out = dict(settings)
    declared = controller_class(kind).SETTINGS
    for key, source in DRIVE_SETTINGS.items():
        value = drive.get(source, values.get(source))
        if key in declared and key not in out and value is not None:
            out[key] = float(value)
    limits = dict(out.get("limits") or {})
    stall = values.get("motor_stall_torque")
    if stall is not None and "thrust_max" not in limits and (
            "wheel_torque_max" in drive or "phase_current_max" in drive):
        limits["thrust_max"] = thrust_limit(float(stall), float(design.params.wheel_radius))
        out["limits"] = limits
    return out if out != settings else settings


def thrust_limit_note(design: Any) -> str | None:
    """One line saying where the controller's thrust limit comes from, when the motor terms set it."""
    spec = plant_spec(design)
    ctrl = design.section("controller")
    drive = dict(spec.drive)
    stall = spec.values.get("motor_stall_torque")
    if stall is None or ("wheel_torque_max" not in drive and "phase_current_max" not in drive):
        return None
    if ctrl is not None and "thrust_max" in dict(ctrl.settings.get("limits") or {}):
        return None
    R = float(design.params.wheel_radius)
    terms = ", ".join(f"{k} = {v:g}" for k, v in drive.items() if k in ("wheel_torque_max", "torque_constant",
                                                                          "phase_current_max"))
    return (f"thrust_max = {thrust_limit(float(stall), R):.4g} N from the motor terms ({terms}): stall torque "
            f"{float(stall):.4g} N m / wheel radius {R:g} m")


def carry_pushback(controller: Any, settings: Any, design: Any) -> Any:
    """``controller`` carrying the pushback ``settings``, its duty measured on the design's motor
    envelope (the slip plant's stall torque and loaded no-load speed, :mod:`segctrl.plant.motor`)."""
    motor = plant_spec(design).params_for("slip")
    module, _, name = PUSHBACK_WRAPPER.partition(":")
    wrapper = getattr(importlib.import_module(module), name)
    return wrapper(controller, settings=settings, wheel_radius=float(design.params.wheel_radius),
                   stall_torque=float(motor.motor_stall_torque), no_load_speed=float(motor.motor_no_load_speed))
