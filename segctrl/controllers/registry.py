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
from typing import Any

from segctrl.errors import ControllerError, suggest
from segctrl.linearization import design_model
from segctrl.params import TransporterParams
from segctrl.plant.registry import plant_from_design

__all__ = ["CONTROLLER_TYPES", "controller_class", "controller_from_design"]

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
}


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
        return spec.build(model)
    except ControllerError as exc:
        raise ControllerError(f"{design.source}: [controller] {exc}") from None
