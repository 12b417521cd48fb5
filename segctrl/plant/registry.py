"""Choosing a plant: registered names, ``module:Class`` paths, the ``[plant]`` table, ``--set``.

A design file may carry a ``[plant]`` table::

    [plant]
    type = "slip"              # a registered name (PLANT_TYPES), or "package.module:Class"
    friction_kinetic = 0.05    # the plant's own parameters
    friction_static = 0.0625
    slope = 0.02               # every plant: the ground slope (rad)

``type`` names a plant class: one of the registered names (:data:`PLANTS`: the shipped
``"ideal"`` and ``"slip"``, or one added with :func:`register_plant`), or a user's class
as ``"package.module:Class"``, imported from ``PYTHONPATH``, the working directory or the
design file's folder. Every plant is handled the same way: its class declares its own
parameters as a frozen dataclass in its ``parameters`` attribute (fields with defaults,
ranges as :class:`~segctrl.validation.Interval`, read by ``constraints()``; see
:class:`~segctrl.params.ValueFields`), and the rest of the table is read into it with
the same validation as every other design table. ``slope`` belongs to every plant.

Keys declared by another registered plant are accepted too (and kept), so that the CLI's
``--plant NAME`` can switch the plant of a design whose table describes both; each plant
takes the keys it declares. ``--set NAME=VALUE`` reaches transporter and plant parameters
alike (:func:`apply_assignments`).
"""

from __future__ import annotations

import dataclasses
import importlib
import math
import os
import sys
import tomllib
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from segctrl.constants import MAX_SLOPE
from segctrl.design import Design, parse_design
from segctrl.errors import ParameterError, SegctrlError, suggest
from segctrl.params import TransporterParams, ValueFields
from segctrl.plant.ideal import IdealPlant
from segctrl.plant.motor import MOTOR_TERMS, motor_envelope
from segctrl.plant.protocol import Plant
from segctrl.plant.slip import SlipPlant
from segctrl.validation import Interval

__all__ = [
    "DEFAULT_PLANT",
    "PLANTS",
    "PLANT_TYPES",
    "SLOPE_CONSTRAINT",
    "PlantSpec",
    "apply_assignments",
    "design_with_plant",
    "engine_plant_factory",
    "make_plant",
    "parse_plant_table",
    "plant_class",
    "plant_factory",
    "plant_from_design",
    "plant_spec",
    "register_plant",
]

#: Registered plant names -> plant classes (:func:`register_plant` adds one).
PLANTS: dict[str, type] = {"ideal": IdealPlant, "slip": SlipPlant}
#: The registered names, for ``--plant`` and messages.
PLANT_TYPES: tuple[str, ...] = tuple(PLANTS)
#: The plant of a design without a ``[plant]`` table: the engine's own (compiled kernel).
DEFAULT_PLANT = "ideal"
#: The ground slope every plant takes (rad).
SLOPE_CONSTRAINT = Interval(-MAX_SLOPE, MAX_SLOPE, closed="neither", unit="rad", low_text="-pi/4",
                            high_text="pi/4")


def register_plant(name: str, cls: type) -> None:
    """Register a plant class under ``name`` (then ``--plant name``, ``[plant] type = "name"``)."""
    global PLANT_TYPES
    if not isinstance(cls, type):
        raise ParameterError(f"register_plant({name!r}): expected a plant class, got {type(cls).__name__}")
    PLANTS[name] = cls
    PLANT_TYPES = tuple(PLANTS)


def _import_path(path: str, search: tuple[str, ...]) -> Any:
    """``module:Class`` imported from sys.path, then from the folders ``search``."""
    module, _, attr = path.partition(":")
    try:
        mod = importlib.import_module(module)
    except ModuleNotFoundError as exc:
        if exc.name is None or not module.startswith(exc.name):
            raise  # the module exists, something it imports does not
        extra = [d for d in search if d not in sys.path]
        sys.path[:0] = extra
        try:
            mod = importlib.import_module(module)
        except ModuleNotFoundError:
            raise ParameterError(f"plant type = {path!r}: no module '{module}' on PYTHONPATH, in the working "
                                 f"directory or beside the design") from None
        finally:
            for d in extra:
                sys.path.remove(d)
    obj: Any = mod
    for part in attr.split("."):
        try:
            obj = getattr(obj, part)
        except AttributeError:
            raise ParameterError(f"plant type = {path!r}: module '{module}' has no '{attr}'") from None
    return obj


def plant_class(name: str, *, where: str | None = None) -> type:
    """The plant class of a ``[plant] type``: a registered name or ``"package.module:Class"``.

    Parameters
    ----------
    name : str
        One of :data:`PLANT_TYPES`, or a class path ``"package.module:Class"``.
    where : str, optional
        The design file's path: its folder is searched too for a ``module:Class``.

    Raises
    ------
    ParameterError
        Naming the type, the value and what is allowed.
    """
    if not isinstance(name, str):
        raise ParameterError(f"plant type = {name!r}: expected a plant name ({', '.join(PLANTS)}) or "
                             "'package.module:Class'")
    if name in PLANTS:
        return PLANTS[name]
    if ":" not in name:
        raise ParameterError(f"plant type = {name!r}{suggest(name, tuple(PLANTS))}: must be one of "
                             f"{', '.join(PLANTS)}, or a class 'package.module:Class'")
    search = [os.getcwd()]
    if where and where not in ("<string>", "<builtin default>"):
        search.append(str(Path(where).resolve().parent))
    cls = _import_path(name, tuple(search))
    if not isinstance(cls, type):
        raise ParameterError(f"plant type = {name!r}: is {type(cls).__name__}, not a plant class (segctrl.plant.Plant; "
                             "subclass segctrl.plant.PlantBase or IdealPlant)")
    try:
        params_cls = cls.parameters  # type: ignore[attr-defined]
    except AttributeError:
        raise ParameterError(f"plant type = {name!r}: {cls.__name__} declares no 'parameters' (segctrl.plant.Plant; "
                             "subclass segctrl.plant.PlantBase or IdealPlant for the defaults)") from None
    if params_cls is not None and not (isinstance(params_cls, type) and issubclass(params_cls, ValueFields)):
        raise ParameterError(f"plant type = {name!r}: its parameters = {params_cls!r} must be a frozen dataclass "
                             "deriving segctrl.params.ValueFields")
    return cls


def _declared(cls: type) -> tuple[str, ...]:
    """The names of the parameters ``cls`` declares (its ``parameters`` dataclass's fields)."""
    params_cls = cls.parameters  # type: ignore[attr-defined]
    return () if params_cls is None else tuple(params_cls.names())


def _constraint(name: str, classes: Iterator[type]) -> Interval | None:
    if name == "slope":
        return SLOPE_CONSTRAINT
    for cls in classes:
        if name in _declared(cls):
            return cls.parameters.constraints()[name]  # type: ignore[attr-defined, no-any-return]
    return None


def _own_params(cls: type, values: Mapping[str, Any]) -> Any:
    """The plant's parameter object from the values it declares (defaults for the rest), or None."""
    params_cls = cls.parameters  # type: ignore[attr-defined]
    if params_cls is None:
        return None
    names = params_cls.names()
    return params_cls(**{k: v for k, v in values.items() if k in names})


@dataclass(frozen=True)
class PlantSpec:
    """The parsed ``[plant]`` table: which plant, and the parameter values it gave.

    Attributes
    ----------
    type : str
        A registered plant name or ``"package.module:Class"``.
    values : dict
        The table's other keys, each checked against the parameter that declares it.
    source : str
        The design file (its folder is searched for a ``module:Class``).
    """

    type: str = DEFAULT_PLANT
    values: Mapping[str, Any] = field(default_factory=dict)
    source: str = field(default="<string>", compare=False)
    #: The motor terms the table gave (the motor envelope in ``values`` follows from them).
    drive: Mapping[str, float] = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        self.plant_class  # noqa: B018 - the type must name a plant class

    @property
    def plant_class(self) -> Any:
        """The plant class of :attr:`type`."""
        return plant_class(self.type, where=self.source)

    @property
    def params(self) -> Any:
        """The parameters of this table's plant (its ``parameters`` dataclass), or None."""
        return self.params_for(self.type)

    def params_for(self, name: str) -> Any:
        """The parameters of plant ``name`` from this table's values (its defaults for the rest), or None."""
        return _own_params(plant_class(name, where=self.source), self.values)

    @property
    def slope(self) -> float:
        """Ground slope (rad); 0 if the table gives none."""
        return float(self.values.get("slope", 0.0))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: ``{"type": ..., **the plant's parameters}`` (all of them, defaults included)."""
        own = self.params
        return {"type": self.type, **({"slope": self.slope} if own is None else {}),
                **({} if own is None else own.to_dict()), **({"drive": dict(self.drive)} if self.drive else {})}

    def with_values(self, **changes: Any) -> PlantSpec:
        """A copy with some values changed (checked as the table's are)."""
        return _spec(self.type, {**self.values, **changes}, self.source) if not self.drive else \
            dataclasses.replace(_spec(self.type, {**self.values, **changes}, self.source), drive=self.drive)


def _spec(kind: str, values: Mapping[str, Any], source: str) -> PlantSpec:
    """A checked PlantSpec: every key declared by the plant (or a registered one), values validated.

    Motor terms (:data:`segctrl.plant.motor.MOTOR_TERMS`: wheel torque, torque constant, phase
    current, battery voltage and sag, no-load speed) become the slip plant's
    ``motor_stall_torque`` and ``motor_no_load_speed`` (:func:`segctrl.plant.motor.motor_envelope`);
    given beside the quantity they set, they are refused.
    """
    terms = {k: v for k, v in values.items() if k in MOTOR_TERMS}
    if terms:
        derived = motor_envelope(terms)
        both = sorted(k for k in derived if k in values)
        if both:
            raise ParameterError(f"{both[0]} = {values[both[0]]!r}: also set by the motor terms "
                                 f"({', '.join(sorted(terms))}); give one or the other")
        values = {**{k: v for k, v in values.items() if k not in MOTOR_TERMS}, **derived}
    cls = plant_class(kind, where=source)
    classes = [cls, *(c for c in PLANTS.values() if c is not cls)]
    valid = ["slope", *_declared(cls), *MOTOR_TERMS]
    for c in classes[1:]:
        valid += [n for n in _declared(c) if n not in valid]
    checked: dict[str, Any] = {}
    for key, value in values.items():
        constraint = _constraint(key, iter(classes))
        if constraint is None:
            raise ParameterError(f"unknown plant parameter '{key}'{suggest(key, valid)}; valid: {', '.join(valid)}")
        if isinstance(value, str) and value.strip().lower() in ("inf", "+inf") and not constraint.finite:
            value = math.inf
        checked[key] = constraint.check(key, value)
    for c in classes:  # relations between fields (friction_kinetic <= friction_static)
        if set(_declared(c)) & set(checked):
            _own_params(c, checked)
    return PlantSpec(type=kind, values=checked, source=source, drive=dict(terms))


def _values_of(plant_params: Any) -> dict[str, Any]:
    """A plant's parameter values as a dict: from a PlantSpec, a parameter object or a mapping."""
    if plant_params is None:
        return {}
    if isinstance(plant_params, PlantSpec):
        return dict(plant_params.values)
    if isinstance(plant_params, Mapping):
        return dict(plant_params)
    if isinstance(plant_params, ValueFields):
        return plant_params.to_dict()
    return {}


def make_plant(name: str = DEFAULT_PLANT, params: Any = None, plant_params: Any = None,
               slope: Any = None) -> Any:
    """Build a plant by name or class path.

    Parameters
    ----------
    name : str
        A registered name (:data:`PLANT_TYPES`) or ``"package.module:Class"``.
    params : TransporterParams or BatchParams, optional
        Physical parameters (report defaults if omitted).
    plant_params : optional
        The plant's own parameters: its parameter object (e.g. a
        :class:`~segctrl.plant.slip_params.SlipParams` or its batch form), a
        :class:`PlantSpec`, or a mapping of values; each plant takes what it declares and
        ``slope``. Defaults if omitted.
    slope : float or array of shape (n,), optional
        Ground slope (rad); overrides the one in ``plant_params``.

    Returns
    -------
    Plant
    """
    cls = plant_class(name, where=plant_params.source if isinstance(plant_params, PlantSpec) else None)
    params_cls = cls.parameters  # type: ignore[attr-defined]
    values: dict[str, Any] = {}
    if isinstance(plant_params, (PlantSpec, Mapping)) or (
            isinstance(plant_params, ValueFields) and not (params_cls and isinstance(plant_params, params_cls))):
        values = _values_of(plant_params)
        own: Any = _own_params(cls, values)
    elif plant_params is None or params_cls is None:
        own = None if params_cls is None else params_cls()
    else:  # the plant's own parameter object (or its batch form), as given
        own = plant_params
    if slope is None and "slope" in values:
        slope = values["slope"]
    p = params if params is not None else TransporterParams()
    plant = cls(p, slope=slope) if params_cls is None else cls(p, own, slope=slope)
    if not isinstance(plant, Plant):
        raise ParameterError(f"plant type = {name!r}: {cls.__name__} does not implement the Plant protocol "
                             "(segctrl.plant.Plant; inherit segctrl.plant.PlantBase for the defaults)")
    return plant


def plant_factory(name: str = DEFAULT_PLANT, plant_params: Any = None) -> Callable[..., Any]:
    """``factory(params, slope) -> plant`` for the batch engine's ``plant_factory=``.

    ``slope`` may be an array of shape (n,) (one slope per run) for a plant that takes one
    (``per_run_slope``).
    """
    cls = plant_class(name, where=plant_params.source if isinstance(plant_params, PlantSpec) else None)

    def factory(params: Any, slope: Any = None) -> Any:
        if slope is not None:
            arr = np.atleast_1d(np.asarray(slope, dtype=float))
            if np.all(arr == arr[0]):
                # one slope for the chunk; 0 (no scenario slope) keeps the plant's own
                slope = None if arr[0] == 0.0 else float(arr[0])
            elif not cls.per_run_slope:  # type: ignore[attr-defined]
                raise ParameterError(f"the {name} plant takes one slope per batch; "
                                     f"use a plant with per-run slopes ({', '.join(_per_run_plants())})")
            else:
                slope = arr
        return make_plant(name, params, plant_params, slope)

    return factory


def _per_run_plants() -> list[str]:
    return [n for n, c in PLANTS.items() if c.per_run_slope]  # type: ignore[attr-defined]


# ---------------------------------------------------------------------- designs
def parse_plant_table(table: Mapping[str, Any], ctx: Any) -> PlantSpec:
    """Parser of the ``[plant]`` design table (registered in ``SECTION_PARSERS``)."""
    kind = table.get("type", DEFAULT_PLANT)
    try:
        plant_class(kind, where=ctx.source)
    except ParameterError as exc:
        raise ctx.error("type", str(exc)) from None
    except SegctrlError:
        raise
    except Exception as exc:  # the user's module failed to import
        raise ctx.error("type", f"{kind!r}: importing it failed: {type(exc).__name__}: {exc}") from None
    values = {k: v for k, v in table.items() if k != "type"}
    try:
        return _spec(kind, values, ctx.source)
    except ParameterError as exc:
        key = next((k for k in values if str(exc).startswith((f"{k} ", f"unknown plant parameter '{k}'"))), None)
        raise ctx.error(key, str(exc)) from None


def plant_spec(design: Any) -> PlantSpec:
    """The design's ``[plant]`` table, or the default :class:`PlantSpec` (ideal plant)."""
    spec = design.section("plant") if isinstance(design, Design) else None
    return spec if isinstance(spec, PlantSpec) else PlantSpec()


def plant_from_design(design: Any, name: str | None = None, slope: Any = None) -> Any:
    """Build the design's plant, ``name`` (the CLI's ``--plant``) overriding its ``type``."""
    spec = plant_spec(design)
    return make_plant(name or spec.type, design.params, spec, slope)


def engine_plant_factory(design: Any, name: str | None = None) -> Callable[..., Any] | None:
    """The batch engine's ``plant_factory`` for the design's plant; None for the engine's default plant.

    The default plant (:data:`DEFAULT_PLANT`, exactly that class) runs on the engine's own
    path, with its compiled kernel; every other plant -- a subclass included -- through the
    factory, its own equations.
    """
    spec = plant_spec(design)
    kind = name or spec.type
    if plant_class(kind, where=spec.source) is PLANTS[DEFAULT_PLANT]:
        return None
    return plant_factory(kind, spec)


def apply_assignments(design: Any, changes: Mapping[str, float]) -> Any:
    """Apply ``--set`` changes: transporter names to ``params``, plant parameter names to ``[plant]``.

    Raises
    ------
    ParameterError
        For a name that is neither, with the closest valid one; for a bad value, naming it.
    """
    tnames = TransporterParams.names()
    trans = {k: v for k, v in changes.items() if k in tnames}
    plant = {k: v for k, v in changes.items() if k not in tnames}
    if trans:
        design = design.with_params(**trans)
    if plant:
        spec = plant_spec(design)
        try:
            spec = spec.with_values(**plant)
        except ParameterError as exc:
            if str(exc).startswith("unknown plant parameter"):
                bad = next(k for k in plant if str(exc).startswith(f"unknown plant parameter '{k}'"))
                valid = (*tnames, *_valid_plant_names(spec))
                raise ParameterError(f"unknown parameter '{bad}'{suggest(bad, valid)}; "
                                     f"valid: {', '.join(valid)}") from None
            raise
        design = dataclasses.replace(design, sections={**design.sections, "plant": spec})
    return design


def _valid_plant_names(spec: PlantSpec) -> list[str]:
    names = ["slope", *_declared(spec.plant_class)]
    for c in PLANTS.values():
        names += [n for n in _declared(c) if n not in names]
    return names


def _header_table(line: str) -> str | None:
    """The dotted name of the table a TOML header line opens (``[plant]``, ``[[a.b]]``), else None.

    The line is read by :mod:`tomllib` itself; a value line or a line inside an array is
    not a header.
    """
    text = line.strip()
    if not text.startswith("["):
        return None
    try:
        doc: Any = tomllib.loads(text)
    except tomllib.TOMLDecodeError:
        return None
    path = []
    while isinstance(doc, dict) and len(doc) == 1:
        key = next(iter(doc))
        path.append(key)
        doc = doc[key]
        if isinstance(doc, list) and doc:
            doc = doc[0]
    return ".".join(path) if path else None


def _toml(value: Any) -> str:
    """One value of a ``[plant]`` table as TOML (strings, numbers; ``inf`` is TOML's own)."""
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    v = float(value)
    if math.isinf(v):
        return "inf" if v > 0 else "-inf"
    return repr(v)


def design_with_plant(design: Any, name: str | None = None) -> Any:
    """The design re-parsed from text whose ``[plant]`` table is the design's current plant.

    Campaign workers re-parse the design *text*, so a plant chosen with ``--plant`` or
    changed with ``--set`` must be written into it: the old ``[plant]`` table (if any) is
    cut out of the text and a table with ``type = name`` (or the current type) and the
    current values is appended; the rest of the text stays as written.
    """
    spec = plant_spec(design)
    kind = name or spec.type
    spec = _spec(kind, spec.values, design.source)
    out: list[str] = []
    skipping = False
    for line in design.text.splitlines():
        table = _header_table(line)
        if table is not None:
            skipping = table == "plant" or table.startswith("plant.")
        if not skipping:
            out.append(line)
    lines = ["", "[plant]", f"type = {_toml(kind)}"]
    lines += [f"{k} = {_toml(v)}" for k, v in spec.values.items()]
    text = "\n".join(out + lines) + "\n"
    return parse_design(text, source=design.source, name=design.name)
