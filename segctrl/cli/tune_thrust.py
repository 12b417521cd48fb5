"""``segctrl tune-thrust``: the constant F_T that tips the rider at a target distance."""

from __future__ import annotations

import argparse
from typing import Any

from segctrl.cli.common import add_command, add_json_arg, design_from_args, emit_json, float_arg

__all__ = ["register", "run"]


def register(sub: Any) -> None:
    p = add_command(
        sub, "tune-thrust",
        help="find the open-loop F_T (N) that tips the rider after a distance",
        description="Root-find the constant thrust F_T (N) at constant lean beta (rad) "
                    "whose open-loop run tips after --target-distance metres (the "
                    "report's hand tuning of Table 2), and state the precision the "
                    "integrator supports.")
    p.add_argument("--target-distance", type=float_arg("--target-distance"), required=True, metavar="METRES",
                   help="distance travelled before the tip (m), > 0")
    p.add_argument("--beta", type=float_arg("--beta"), required=True, metavar="RAD",
                   help="constant lean offset beta (rad), non-zero")
    p.add_argument("--model", choices=("linear", "nonlinear"), default="linear",
                   help="linearized section 3.4 model (default, the report's Task) or nonlinear eqs. 1-2")
    p.add_argument("--side", choices=("backward", "forward"), default="backward",
                   help="F_T above F* (tips backward, default, as Table 2) or below (tips forward)")
    add_json_arg(p, run)


def run(args: argparse.Namespace) -> int:
    from segctrl.analysis.tuning import tune_thrust

    design = design_from_args(args)
    res = tune_thrust(design.params, args.target_distance, args.beta, args.model, side=args.side)
    if args.json:
        emit_json({"design": design.name, **res.to_dict()})
    else:
        print(res.to_text())
    return 0
