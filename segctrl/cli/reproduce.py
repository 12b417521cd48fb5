"""``segctrl reproduce``: the report's Table 2, report vs segctrl."""

from __future__ import annotations

import argparse
from typing import Any

from segctrl.cli.common import add_command, add_json_arg, emit_json

__all__ = ["register", "run"]


def register(sub: Any) -> None:
    p = add_command(
        sub, "reproduce", design=None,
        help="reproduce the report's Table 2 (open-loop tipping)",
        description="Run every thrust of the report's Table 2 (beta = 0.1 rad, "
                    "from rest, linearized model of section 3.4) and compare.")
    add_json_arg(p, run)


def run(args: argparse.Namespace) -> int:
    from segctrl.reproduce import TABLE2_BETA, reproduce_table2

    rows = reproduce_table2()
    if args.json:
        emit_json({"table": "Table 2", "beta": TABLE2_BETA, "model": "linear",
                   "rows": [r.to_dict() for r in rows], "all_ok": all(r.ok for r in rows)})
        return 0
    print(f"Table 2 of the report: open loop, beta = {TABLE2_BETA} rad, from rest, linearized model")
    head = (f"{'F_T (N)':>10} | {'x report':>9} {'x segctrl':>10} {'rel':>8} | "
            f"{'t report':>8} {'t segctrl':>9} {'dt':>7} | {'theta':>6} {'segctrl':>8} {'direction':>9} | ok")
    print(head)
    print("-" * len(head))
    for r in rows:
        print(f"{r.thrust:>10.5f} | {r.report_x:>9.4f} {r.x:>10.4f} {r.rel_x:>+8.2%} | "
              f"{r.report_time:>8.2f} {r.time:>9.4f} {r.d_time:>+7.3f} | {r.report_theta:>+6.2f} "
              f"{r.theta:>+8.4f} {r.direction:>9} | {'yes' if r.ok else 'NO'}")
    n_ok = sum(r.ok for r in rows)
    print(f"{n_ok}/{len(rows)} rows within tolerance (x: 1%, 2% for the 86.07x rows; t: 0.02 s; sign of theta)")
    return 0
