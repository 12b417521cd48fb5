"""``segctrl designs``: the design files shipped with segctrl, usable by name as DESIGN."""

from __future__ import annotations

import argparse
from typing import Any

from segctrl.cli.common import add_command, add_json_arg, emit_json

__all__ = ["register", "run"]


def register(sub: Any) -> None:
    p = add_command(
        sub, "designs", design=None,
        help="list the shipped designs (usable by name wherever a DESIGN is asked)",
        description="List the design files shipped with segctrl: name, controller type and "
                    "description. Any DESIGN argument accepts one of these names "
                    "(segctrl design lqr); an existing file of that name wins.")
    add_json_arg(p, run, help='print a JSON list of {"name", "controller", "description"} objects')


def run(args: argparse.Namespace) -> int:
    from segctrl.design import design_catalog

    rows = design_catalog()
    if args.json:
        emit_json(rows)
        return 0
    width = max((len(r["name"]) for r in rows), default=4)
    kind_width = max((len(r["controller"] or "-") for r in rows), default=10)
    for r in rows:
        print(f"{r['name']:<{width}}  {r['controller'] or '-':<{kind_width}}  {r['description']}")
    return 0
