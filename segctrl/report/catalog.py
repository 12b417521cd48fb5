"""Which controllers a report covers, and building each one once per build.

With design files named on the command line, the report covers each design that has a
``[controller]`` table, plus an open loop as the baseline when none of them is an open loop:
the report's (F_T = 86.07374 N, beta = 0.1 rad) on the report's transporter, and on another
transporter (the first design's) the same recipe for that vehicle: the constant thrust tuned to
travel the report's 10 m at beta = 0.1 rad on its linear model (:func:`open_loop_thrust`). With none, it covers every
controller of :data:`~segctrl.report.context.DEFAULT_CONTROLLERS`, read from the
shipped designs (the package data ``segctrl.designs``, built from the repository's
``designs/`` folder). A controller whose design file is missing, or whose type is not
registered on this build, is listed with the reason and rendered as "not available".
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from segctrl.analysis import tune_thrust
from segctrl.controllers.open_loop import REPORT_BETA, REPORT_THRUST, OpenLoop
from segctrl.controllers.registry import CONTROLLER_TYPES, controller_from_design
from segctrl.design import Design, load_design, parse_design, shipped_designs_folder
from segctrl.errors import ParameterError, suggest
from segctrl.estimation import with_estimator
from segctrl.params import TransporterParams
from segctrl.report.context import (
    DEFAULT_CONTROLLERS,
    DESIGN_FILES,
    ReportContext,
    is_controller_entry,
    object_controller,
    object_label,
    report_controller_key,
    report_design_model,
)

__all__ = ["DESIGN_FILES", "TASK_BETA", "TASK_DISTANCE", "ControllerEntry", "controller_entries", "designs_dir",
           "inputs_text", "open_loop_thrust", "rebuild_args", "rebuild_controller", "tuned_thrust", "with_inputs"]

#: The report's Task: 10 m before tipping at beta = 0.1 rad on the linear model.
TASK_DISTANCE = 10.0
TASK_BETA = REPORT_BETA

#: Labels used in tables and figures.
LABELS = {"open_loop": "open loop (report)", "pid_beta": "PID on beta", "pid_cascade": "cascade PID",
          "lqr": "LQR", "lqi": "LQI (speed)", "mpc_linear": "linear MPC", "mpc_nonlinear": "nonlinear MPC",
          "mpc_linear_thrust": "linear MPC", "mpc_nonlinear_thrust": "nonlinear MPC"}


def inputs_text(actuators: tuple[str, ...] | list[str]) -> str:
    """The plant inputs a controller moves (:meth:`~segctrl.controllers.base.Controller.actuators`), in
    words: ``F_T`` (thrust alone: the transporter as built), ``F_T+beta``, ``beta`` (the thrust held
    constant), ``none`` (both held constant)."""
    if not actuators:
        return "none"
    return "+".join(actuators)


def with_inputs(label: str, controller: Any) -> str:
    """``label [inputs]``: every table, figure and sentence of the report names what a controller moves."""
    return f"{label} [{inputs_text(controller.actuators())}]"


@dataclass
class ControllerEntry:
    """One controller of the report.

    Attributes
    ----------
    key : str
        Unique key (the design's name, or the default controller name).
    label : str
        Human-readable label.
    design : Design or None
    controller : Controller or None
        Built for the design's transporter; None if unavailable.
    params : TransporterParams
        The transporter it is designed for and evaluated on.
    unavailable : str or None
        Why it is not available.
    error : str or None
        The design or build error, if building it failed.
    from_object : bool
        A controller object given in Python (no design file holds it).
    model : TransporterParams, Plant or None
        What the controller was designed for (:func:`~segctrl.report.context.report_design_model`);
        None: ``params``.
    plant : PlantSpec or None
        The report's plant it was designed for (None: the ideal plant at ``params``).
    cause : Exception or None
        The exception behind ``error`` (a :class:`~segctrl.errors.SegctrlError`: bad input).
    """

    key: str
    label: str
    design: Design | None
    controller: Any
    params: Any
    unavailable: str | None = None
    error: str | None = None
    from_object: bool = False
    model: Any = None
    plant: Any = None
    cause: Exception | None = None

    @property
    def ok(self) -> bool:
        """True if the controller was built."""
        return self.controller is not None

    @property
    def type(self) -> str:
        """The controller's type name ("lqr", "open_loop", ...)."""
        if self.controller is not None:
            return str(self.controller.name)
        return self.key


def designs_dir() -> Path | None:
    """The folder of the shipped designs (package data ``segctrl.designs``), or None if missing."""
    folder = shipped_designs_folder()
    return folder if folder.is_dir() else None


def _registered(kind: str) -> bool:
    return kind in CONTROLLER_TYPES


def _build(key: str, label: str, design: Design, params: Any, ctx: ReportContext,
           estimator: str | None = None) -> ControllerEntry:
    try:
        model = ctx.design_model(design, params)  # the report's plant's design model
        ctrl = controller_from_design(design, model)
        label = with_inputs(label, ctrl)
        spec = design.section("estimator")
        name = estimator if estimator is not None else (spec.type if spec is not None else "none")
        if name != "none" and ctrl.name != "open_loop":  # the loop on the sensors, through the estimator
            settings = spec.settings if spec is not None and spec.type == name else {}
            ctrl = with_estimator(ctrl, name, plant=model, sensors=design.section("sensors"), settings=settings)
            label = f"{label} + {name}"
    except Exception as exc:  # a refused design is shown in the report, not a crash
        return ControllerEntry(key, label, design, None, params, error=f"{type(exc).__name__}: {exc}", cause=exc)
    return ControllerEntry(key, label, design, ctrl, params, model=model, plant=ctx.plant_spec)


def _from_file(name: str, path: Path, params: Any, ctx: ReportContext,
               estimator: str | None = None) -> ControllerEntry:
    label = LABELS.get(name, name)
    if not path.is_file():
        return ControllerEntry(name, label, None, None, params,
                               unavailable=f"the shipped design {path.name} is missing from this installation")
    try:
        kind = tomllib.loads(path.read_text(encoding="utf-8")).get("controller", {}).get("type")
    except (OSError, tomllib.TOMLDecodeError) as exc:
        return ControllerEntry(name, label, None, None, params, error=f"{path}: {exc}")
    if kind is not None and not _registered(str(kind)):
        return ControllerEntry(name, label, None, None, params,
                               unavailable=f"controller type '{kind}' is not registered on this build")
    design = load_design(path)
    return _build(name, label, design, params, ctx, estimator)


def _object_entry(entry: Any, ctx: ReportContext) -> ControllerEntry:
    """A controller object given in Python: used as designed, evaluated on the report's transporter."""
    ctrl = object_controller(entry)
    key = object_label(entry)
    label = key if isinstance(entry, tuple) else LABELS.get(key, key)
    return ControllerEntry(key, with_inputs(label, ctrl), None, ctrl, ctx.params, from_object=True)


def _entries(ctx: ReportContext) -> list[ControllerEntry]:
    given = ctx.options.controllers or ()
    objects = [_object_entry(c, ctx) for c in given if is_controller_entry(c)]
    named = tuple(c for c in given if isinstance(c, str))
    user = [d for d in ctx.designs if d.section("controller") is not None]
    if user or (objects and not named):
        out = []
        for d in user:
            kind = d.section("controller").type
            out.append(_build(d.name, f"{d.name} ({kind})", d, d.params, ctx, ctx.options.estimator))
        out += objects
        if not any(e.type == "open_loop" for e in out):
            out.insert(0, _baseline(ctx))
        return _unique(out)
    names = tuple(report_controller_key(n) for n in named) or DEFAULT_CONTROLLERS
    folder = designs_dir()
    out = []
    for name in names:
        if name == "open_loop" and (folder is None or not (folder / DESIGN_FILES[name]).is_file()):
            out.append(_baseline(ctx))
            continue
        if name not in DESIGN_FILES:
            raise ParameterError(f"unknown controller '{name}'{suggest(name, DESIGN_FILES)}; "
                                 f"valid: {', '.join(DESIGN_FILES)}")
        if folder is None:
            out.append(ControllerEntry(name, LABELS.get(name, name), None, None, ctx.params,
                                       unavailable="the shipped designs (segctrl.designs) are missing"))
            continue
        out.append(_from_file(name, folder / DESIGN_FILES[name], ctx.params, ctx, ctx.options.estimator))
    return _unique(out + objects)


def _unique(entries: list[ControllerEntry]) -> list[ControllerEntry]:
    keys = [e.key for e in entries]
    dup = sorted({k for k in keys if keys.count(k) > 1})
    if dup:
        raise ParameterError(f"controllers: two controllers named {', '.join(map(repr, dup))}; give a controller "
                             "object its own label as a (label, controller) pair")
    return entries


def tuned_thrust(ctx: ReportContext) -> Any:
    """The thrust tuned for the report's Task on the report's transporter's linear model
    (:func:`segctrl.analysis.tune_thrust`: :data:`TASK_DISTANCE` before tipping at :data:`TASK_BETA`),
    computed once per build."""
    return ctx.cached("catalog:tuned_thrust", lambda: tune_thrust(ctx.params, TASK_DISTANCE, TASK_BETA, "linear"))


def open_loop_thrust(ctx: ReportContext) -> float:
    """The baseline open loop's constant thrust (N): the report's hand-tuned 86.07374 N on the report's
    transporter; on another one, the thrust tuned for that vehicle the same way (:func:`tuned_thrust`),
    so that the open loop shown is this vehicle's, not the report's."""
    if ctx.params == TransporterParams():
        return REPORT_THRUST
    return float(tuned_thrust(ctx).thrust)


def _baseline(ctx: ReportContext) -> ControllerEntry:
    """The open loop of the report's transporter (the report's best setting), or of the first design's
    vehicle (:func:`open_loop_thrust`): a controller object, which no design file holds."""
    if ctx.params == TransporterParams():
        ctrl = OpenLoop(ctx.params)
        return ControllerEntry("open_loop", with_inputs(LABELS["open_loop"], ctrl), None, ctrl, ctx.params)
    label = f"open loop ({ctx.design.name})"
    try:
        ctrl = OpenLoop(ctx.params, thrust=open_loop_thrust(ctx), beta=TASK_BETA)
    except Exception as exc:  # a vehicle no constant thrust suits: shown in the report, not a crash
        return ControllerEntry("open_loop", label, None, None, ctx.params, error=f"{type(exc).__name__}: {exc}")
    return ControllerEntry("open_loop", with_inputs(label, ctrl), None, ctrl, ctx.params, from_object=True)


def controller_entries(ctx: ReportContext) -> list[ControllerEntry]:
    """The report's controllers, built once per build (cached in the context)."""
    return ctx.cached("controller_entries", lambda: _entries(ctx))


def rebuild_args(e: ControllerEntry) -> tuple[Any, ...] | None:
    """What a worker process needs to build ``e``'s controller again: (design text, source, name,
    params, the report's PlantSpec or None); for a controller object ({"class": "module:Class",
    "params": get_params()}, "python", key, params); None for a controller that no design holds (e.g. the
    class-default open loop)."""
    if not e.ok:
        return None
    if e.from_object or e.controller.sensors() is not None:  # a loop on sensors travels as its object
        klass = type(e.controller)
        spec = {"class": f"{klass.__module__}:{klass.__qualname__}", "params": e.controller.get_params()}
        return (spec, "python", e.key, e.params)
    if e.design is None:
        return None
    return (e.design.text, e.design.source, e.design.name, e.params, e.plant)


def rebuild_controller(args: tuple[Any, ...]) -> Any:
    """The controller of :func:`rebuild_args`, built in this process (a new one, reset)."""
    text, source, name, params = args[:4]
    spec = args[4] if len(args) > 4 else None
    if isinstance(text, dict):  # a controller object: its class and parameters
        import importlib

        module, _, qualname = text["class"].partition(":")
        klass: Any = importlib.import_module(module)
        for part in qualname.split("."):
            klass = getattr(klass, part)
        return klass(**text["params"])

    design = parse_design(text, source=source, name=name)
    return controller_from_design(design, params if spec is None else report_design_model(design, params, spec))
