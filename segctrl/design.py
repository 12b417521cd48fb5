"""Design files: TOML descriptions of a transporter, its controller and its scenarios.

A design file has a few top-level keys and one table per concern::

    name = "default"                 # optional; the file stem otherwise
    description = "..."              # optional free text
    [transporter]                    # TransporterParams fields, all optional
    rider_mass = 51.5

Later layers add their own tables (``[controller]``, ``[scenario]``,
``[uncertainty]``, ...). Each table is parsed by a function registered in
:data:`SECTION_PARSERS` as ``"module:function"``, imported only when a file uses
that table, so the schema grows without this module knowing the details. A parser
receives ``(table, ctx)`` -- the raw dict and a :class:`DesignContext` for error
messages -- and returns the parsed object.

Files are read with :mod:`tomllib`: no eval, no pickle. Unknown keys are rejected
naming the key and the closest valid one; wrong types and out-of-range values name
the file, the key and the problem.
"""

from __future__ import annotations

import importlib
import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from segctrl.errors import DesignError, ParameterError, suggest
from segctrl.params import PARAMETER_CONSTRAINTS, PARAMETER_DOCS, TransporterParams
from segctrl.validation import Interval, is_number, shown

__all__ = [
    "SECTION_PARSERS",
    "Design",
    "DesignContext",
    "check_keys",
    "check_value",
    "default_design",
    "describe_design",
    "design_catalog",
    "get_number",
    "load_design",
    "parse_design",
    "shipped_designs",
    "shipped_designs_folder",
]

TOP_LEVEL_KEYS = ("name", "description")

#: table name -> "module:function" parsing it; extended by later layers.
SECTION_PARSERS: dict[str, str] = {
    "transporter": "segctrl.design:_parse_transporter",
    "controller": "segctrl.controllers.settings:parse_controller_table",
    "scenario": "segctrl.simulate.scenario_table:parse_scenario_table",
    "uncertainty": "segctrl.robustness.uncertainty:parse_uncertainty",
    "montecarlo": "segctrl.robustness.campaign:parse_montecarlo",
    "plant": "segctrl.plant.registry:parse_plant_table",
    "analysis": "segctrl.analysis.settings:parse_analysis_table",
    "sensors": "segctrl.estimation.settings:parse_sensors_table",
    "estimator": "segctrl.estimation.settings:parse_estimator_table",
    "rider": "segctrl.rider.settings:parse_rider_table",
}


@dataclass(frozen=True)
class DesignContext:
    """Where a table came from, for error messages: ``file.toml [table] key: ...``."""

    source: str
    table: str

    def error(self, key: str | None, message: str) -> DesignError:
        """A DesignError naming the file, table and key."""
        where = f"[{self.table}]" + (f" {key}" if key else "")
        return DesignError(f"{self.source}: {where}: {message}")


def check_keys(table: Mapping[str, Any], valid: tuple[str, ...] | list[str], ctx: DesignContext) -> None:
    """Reject keys of ``table`` not in ``valid``, suggesting the closest valid key."""
    for key in table:
        if key not in valid:
            raise ctx.error(key, f"unknown key{suggest(key, valid)}; valid: {', '.join(valid)}")


def get_number(
    table: Mapping[str, Any], key: str, ctx: DesignContext, default: float | None = None,
    *, minimum: float | None = None, maximum: float | None = None, strict: bool = False,
) -> float | None:
    """Read a number from a table, checking type and range; ``default`` if absent.

    ``strict`` excludes the minimum itself; the value must be finite.
    """
    if key not in table:
        return default
    low = -math.inf if minimum is None else minimum
    high = math.inf if maximum is None else maximum
    return check_value(table, key, Interval(low, high, closed="right" if strict else "both"), ctx)


def check_value(table: Mapping[str, Any], key: str, constraint: Interval, ctx: DesignContext) -> Any:
    """``table[key]`` checked against ``constraint``; a DesignError naming the file, table and key."""
    value = table[key]
    reason = constraint.problem(value)
    if reason is not None:
        if not is_number(value):
            raise ctx.error(key, f"{reason}, got {type(value).__name__} {shown(value)}")
        raise ctx.error(key, f"{shown(value if constraint.integer else float(value))} {reason}")
    return constraint.check(key, value)


def _parse_transporter(table: Mapping[str, Any], ctx: DesignContext) -> TransporterParams:
    check_keys(table, list(PARAMETER_DOCS), ctx)
    values = {key: check_value(table, key, PARAMETER_CONSTRAINTS[key], ctx) for key in table}
    try:
        return TransporterParams(**values)
    except ParameterError as exc:
        raise ctx.error(None, str(exc)) from None


@dataclass(frozen=True)
class Design:
    """A parsed design file.

    Attributes
    ----------
    name : str
        Design name (the ``name`` key, or the file stem).
    params : TransporterParams
        The transporter.
    sections : dict
        Parsed tables other than ``[transporter]``, by table name.
    raw : dict
        The TOML document as read.
    text : str
        The file verbatim (stored with Monte Carlo results).
    source : str
        Path of the file, or ``"<builtin default>"``.
    """

    name: str
    params: TransporterParams
    sections: dict[str, Any] = field(default_factory=dict)
    raw: dict[str, Any] = field(default_factory=dict)
    text: str = ""
    source: str = "<builtin default>"
    description: str = ""

    def section(self, name: str, default: Any = None) -> Any:
        """A parsed table, or ``default`` if the file has none."""
        return self.sections.get(name, default)

    def text_differences(self) -> list[str]:
        """What differs between this design and its own ``text`` parsed again.

        A design changed in code (``dataclasses.replace`` of its sections or parameters,
        :meth:`with_params`) keeps the text it was read from; anything that re-parses the text
        (Monte Carlo workers, stores) would then run the text's design, not this one.

        Returns
        -------
        list of str
            ``"transporter"`` and the names of the tables whose values differ; empty if none.
        """
        try:
            again = parse_design(self.text, source=self.source, name=self.name)
        except Exception:  # text that no longer parses differs everywhere
            return ["transporter", *sorted(self.sections)]
        out = [] if _same(self.params, again.params) else ["transporter"]
        out += [k for k in sorted(set(self.sections) | set(again.sections))
                if not _same(self.sections.get(k), again.sections.get(k))]
        return out

    def with_params(self, **changes: float) -> Design:
        """A copy with some transporter parameters replaced (the CLI's ``--set``)."""
        from dataclasses import replace

        return replace(self, params=self.params.replace(**changes))


def _same(a: Any, b: Any) -> bool:
    """Value equality of two parsed tables (False where equality is undefined, e.g. arrays)."""
    try:
        return bool(a == b)
    except Exception:
        return False


def parse_design(text: str, source: str = "<string>", name: str | None = None) -> Design:
    """Parse design-file text.

    Raises
    ------
    DesignError
        Malformed TOML, unknown keys or tables, wrong types or values.
    """
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise DesignError(f"{source}: malformed TOML: {exc}") from None
    valid = list(TOP_LEVEL_KEYS) + list(SECTION_PARSERS)
    for key, value in raw.items():
        if key not in valid:
            raise DesignError(f"{source}: unknown key or table '{key}'{suggest(key, valid)}; "
                              f"valid: {', '.join(valid)}")
        if key in SECTION_PARSERS and not isinstance(value, dict):
            raise DesignError(f"{source}: '{key}' must be a table ([{key}])")
        if key in TOP_LEVEL_KEYS and not isinstance(value, str):
            raise DesignError(f"{source}: '{key}' must be a string")
    sections: dict[str, Any] = {}
    for key, value in raw.items():
        if key in SECTION_PARSERS:
            module, _, func = SECTION_PARSERS[key].partition(":")
            parser = getattr(importlib.import_module(module), func)
            sections[key] = parser(value, DesignContext(source, key))
    params = sections.pop("transporter", TransporterParams())
    design_name = raw.get("name") or name or Path(source).stem
    return Design(name=design_name, params=params, sections=sections, raw=raw, text=text,
                  source=source, description=raw.get("description", ""))


def shipped_designs() -> dict[str, Path]:
    """The design files shipped with segctrl, by name (file stem), in name order.

    They are the repository's ``designs/`` folder, installed as the package data
    ``segctrl.designs`` (found with :mod:`importlib.resources`, so a wheel installed anywhere
    has them). Values are the files' paths.
    """
    folder = shipped_designs_folder()
    files = [f for f in folder.iterdir() if f.name.endswith(".toml") and f.is_file()]
    return {f.name.removesuffix(".toml"): f for f in sorted(files, key=lambda f: f.name)}


def shipped_designs_folder() -> Path:
    """The folder of the shipped designs: the package data ``segctrl.designs``.

    segctrl imported from a source checkout (its ``pyproject.toml`` beside the package) reads
    that checkout's ``designs/``, even when another checkout is installed in editable mode.
    """
    checkout = Path(__file__).resolve().parents[1]
    if (checkout / "pyproject.toml").is_file() and (checkout / "designs" / "__init__.py").is_file():
        return checkout / "designs"
    try:
        folder = resources.files("segctrl.designs")
    except ModuleNotFoundError:
        # segctrl imported from a source checkout that is not installed (PYTHONPATH): the folder
        # the installed package data is built from
        return Path(__file__).resolve().parents[1] / "designs"
    if isinstance(folder, Path):
        return folder
    # not a plain folder (e.g. a namespace package's MultiplexedPath): its files are real paths
    for child in folder.iterdir():
        if isinstance(child, Path) and child.name.endswith(".toml"):
            return child.parent
    raise DesignError("the shipped designs (package data segctrl.designs) hold no design file")


def _shipped_design(name: str) -> Design | None:
    stem = name.removesuffix(".toml")
    if "/" in stem or "\\" in stem:
        return None
    file = shipped_designs().get(stem)
    if file is None:
        return None
    return parse_design(file.read_text(encoding="utf-8"), source=str(file), name=stem)


def describe_design(text: str) -> str:
    """A design's one-line description: its ``description`` key, else its first comment line."""
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError:
        raw = {}
    if isinstance(raw.get("description"), str) and raw["description"].strip():
        return raw["description"].strip()
    for line in text.splitlines():
        if line.strip().startswith("#"):
            return line.strip().lstrip("#").strip()
    return ""


def design_catalog() -> list[dict[str, str]]:
    """Name, controller type ("" if none) and description of every shipped design."""
    out = []
    for name, file in shipped_designs().items():
        text = file.read_text(encoding="utf-8")
        try:
            controller = tomllib.loads(text).get("controller", {}).get("type", "")
        except (tomllib.TOMLDecodeError, AttributeError):
            controller = ""
        out.append({"name": name, "controller": str(controller or ""), "description": describe_design(text)})
    return out


def load_design(path: str | Path | None = None) -> Design:
    """Load a design file, a shipped design by name, or the built-in default if ``path`` is None.

    Parameters
    ----------
    path : str, Path or None
        A design file; or the name of a shipped design (``"lqr"``, ``"mpc_linear"``; see
        :func:`shipped_designs`) -- an existing file of that name wins.

    Raises
    ------
    DesignError
        An empty name, neither a file nor a shipped design, an unreadable file, or any problem
        :func:`parse_design` finds.
    """
    if path is None:
        return default_design()
    if not str(path).strip():  # Path("") is the current folder: not taken for a design
        raise DesignError(f"design {str(path)!r}: empty: give a design file or a shipped design's name "
                          f"({', '.join(shipped_designs())})")
    p = Path(path)
    if not p.exists():
        shipped = _shipped_design(str(path))
        if shipped is not None:
            return shipped
        names = list(shipped_designs())
        raise DesignError(f"design file '{path}' does not exist and is not a shipped design"
                          f"{suggest(str(path).removesuffix('.toml'), names)}; shipped: {', '.join(names)}")
    if p.is_dir():
        raise DesignError(f"design file '{path}' is a directory")
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise DesignError(f"design file '{path}' cannot be read: {exc}") from None
    return parse_design(text, source=str(path), name=p.stem)


def default_design() -> Design:
    """The report's transporter, from the shipped design ``default``."""
    text = shipped_designs()["default"].read_text(encoding="utf-8")
    return parse_design(text, source="<builtin default>", name="default")
