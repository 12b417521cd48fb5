"""Helpers shared by the subcommands: design loading, --set, JSON output."""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import Any

import numpy as np

from segctrl.design import Design, load_design
from segctrl.params import parse_assignments

__all__ = ["add_design_args", "count_arg", "design_from_args", "emit_json", "float_arg", "to_jsonable"]


def add_design_args(parser: argparse.ArgumentParser, *, optional: bool = True) -> None:
    """Add the DESIGN positional (optional: the built-in default) and ``--set``."""
    parser.add_argument("design", nargs="?" if optional else None, metavar="DESIGN",
                        help="design file (TOML); the report's transporter if omitted")
    parser.add_argument("--set", dest="set_", action="append", default=[], metavar="NAME=VALUE",
                        help="override a transporter or slip-plant parameter, e.g. --set rider_mass=80 (kg), "
                             "--set friction_kinetic=0.05")


def design_from_args(args: argparse.Namespace) -> Design:
    """Load the design named on the command line and apply ``--set`` overrides."""
    design = load_design(getattr(args, "design", None))
    changes = parse_assignments(getattr(args, "set_", []) or [])
    if not changes:
        return design
    from segctrl.plant.registry import apply_assignments  # transporter and slip-plant names

    return apply_assignments(design, changes)


def to_jsonable(obj: Any) -> Any:
    """Convert numpy scalars/arrays, complex numbers and non-finite floats for JSON."""
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, (np.bool_,)):
        return bool(obj)
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (complex, np.complexfloating)):
        return {"re": to_jsonable(float(obj.real)), "im": to_jsonable(float(obj.imag))}
    if isinstance(obj, (float, np.floating)):
        value = float(obj)
        if math.isnan(value):
            return None
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return value
    return obj


def emit_json(obj: Any) -> None:
    """Print one JSON object on stdout."""
    json.dump(to_jsonable(obj), sys.stdout, indent=2)
    sys.stdout.write("\n")


def count_arg(name: str) -> Any:
    """argparse type: an integer >= 0, with an error naming the option."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} '{text}' is not an integer") from None
        if value < 0:
            raise argparse.ArgumentTypeError(f"{name} {value} must be >= 0")
        return value

    return parse


def float_arg(name: str) -> Any:
    """argparse type: a finite float, with an error naming the option."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} '{text}' is not a number") from None
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"{name} '{text}' is not finite")
        return value

    return parse
