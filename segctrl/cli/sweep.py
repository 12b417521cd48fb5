"""``segctrl sweep``: distance before tipping over a parameter grid, on the ideal and slip plants."""

from __future__ import annotations

import argparse
from typing import Any

from segctrl.cli.common import add_command, add_json_arg, design_from_args, emit_json, float_arg

__all__ = ["register", "run"]


def register(sub: Any) -> None:
    from segctrl.sweep import AXES, DEFAULT_FIXED, GRIDS

    p = add_command(
        sub, "sweep", help="open-loop parameter sweep: distance before tipping as heat maps",
        description="Run the report's open loop (constant F_T, beta) over a 2-D grid, like its SimulationX "
                    "Variant Wizard, on the ideal and/or slip plant, all grid points as one batch. "
                    "Axis options take LO:HI:N (N values from LO to HI, both included: 0:150:31 is steps of 5; "
                    "N counts values, it is no step), a list V1,V2,... or (off the grid) one value.")
    p.add_argument("--grid", choices=tuple(GRIDS), default="thrust-beta",
                   help="which two quantities to vary (default thrust-beta)")
    for name, (unit, (lo, hi, n), text) in AXES.items():
        fixed = DEFAULT_FIXED.get(name)
        extra = f"; off the grid: one value, default {fixed!r}" if fixed is not None else ""
        p.add_argument(f"--{name.replace('_', '-')}", dest=name, metavar="LO:HI:N",
                       help=f"{text} ({unit}); on the grid default {lo:g}:{hi:g}:{n}{extra}")
    p.add_argument("--theta0", type=float_arg("--theta0"), default=0.0, help="initial pitch (rad), default 0")
    p.add_argument("--plant", choices=("ideal", "slip", "both"), default="both",
                   help="plant(s) to sweep (default both)")
    p.add_argument("--t-end", type=float_arg("--t-end"), default=10.0, help="run length (s), default 10")
    p.add_argument("--step", type=float_arg("--step"), default=1e-3,
                   help="fixed integration step (s), default 0.001 (RK4 ideal, ROS2 slip)")
    p.add_argument("--metric", choices=("distance", "tip_time", "max_slip_speed", "slip_time"),
                   default="distance", help="heat-map quantity (default distance)")
    p.add_argument("--plot", metavar="FILE.png", help="save the heat maps (PNG or SVG)")
    p.add_argument("--csv", metavar="FILE.csv", help="write one row per plant and grid point")
    add_json_arg(p, run, help="print one JSON object (grids and summary)")


def _axis_text(name: str, values: Any) -> str:
    """``"thrust 0..150 N (31 values, step 5)"``: what an axis holds, spacing included."""
    from segctrl.sweep import AXES

    unit = "" if AXES[name][0] == "-" else " " + AXES[name][0]
    if values.size == 1:
        return f"{name} {values[0]:g}{unit}"
    steps = set(round(float(d), 9) for d in values[1:] - values[:-1])
    step = f", step {steps.pop():.4g}" if len(steps) == 1 else ""
    return f"{name} {values[0]:g}..{values[-1]:g}{unit} ({values.size} values{step})"


def run(args: argparse.Namespace) -> int:
    import sys

    from segctrl.cli import UsageError
    from segctrl.errors import ParameterError
    from segctrl.plant.registry import plant_spec
    from segctrl.sweep import AXES, GRIDS, SLIP_ONLY_METRICS, parse_axis, plant_lacks, run_sweep

    plants = ("ideal", "slip") if args.plant == "both" else (args.plant,)
    if args.metric in SLIP_ONLY_METRICS and plant_lacks(args.metric, plants):
        raise UsageError(f"--metric {args.metric}: the {args.plant} plant's wheels never slip ({args.metric} is 0 "
                         "at every grid point); map distance or tip_time, or sweep --plant slip or both")
    warnings: list[str] = []
    if args.metric != "distance" and not args.plot:
        warnings.append(f"warning: --metric {args.metric} picks the heat map's quantity, and without --plot no "
                        "map is drawn (--json and --csv hold every metric)")
    design = design_from_args(args)
    on_grid = GRIDS[args.grid]
    axes: dict[str, Any] = {}
    fixed: dict[str, float] = {}
    for name in AXES:
        text = getattr(args, name)
        if text is None:
            continue
        try:
            values = parse_axis(name, text, warnings)
        except ParameterError as exc:
            raise UsageError(f"--{name.replace('_', '-')}: {exc}") from None
        if name in on_grid:
            axes[name] = values
        elif name in ("thrust", "beta") and values.size == 1:
            fixed[name] = float(values[0])
        else:
            raise UsageError(f"sweep: --{name.replace('_', '-')} is not on the {args.grid} grid; "
                             f"give one value (thrust, beta) or choose another --grid")
    res = run_sweep(args.grid, design.params, plant_spec(design).params_for("slip"), axes=axes, fixed=fixed,
                    theta0=args.theta0, plants=plants, t_end=args.t_end, step=args.step)
    for line in warnings:
        print(line, file=sys.stderr)
    if args.plot:
        res.plot(args.plot, metric=args.metric)
    if args.csv:
        res.to_csv(args.csv)
    if args.json:
        emit_json({"design": design.name, **res.to_dict(), "warnings": warnings})
        return 0
    print(f"{args.grid} sweep: {res.x.size} x {res.y.size} grid, t_end = {res.t_end:g} s; "
          f"{_axis_text(res.x_name, res.x)}; {_axis_text(res.y_name, res.y)}")
    for name, s in res.summary().items():
        best = s["max_distance_before_tipping"]
        where = "none tipped" if best is None else (
            f"max distance before tipping {best['distance']:.3f} m at {res.x_name} = {best[res.x_name]:g}, "
            f"{res.y_name} = {best[res.y_name]:g}")
        print(f"  {name}: {where}; upright {100 * s['upright_fraction']:.1f}%, "
              f"wheels slipped in {100 * s['slip_fraction']:.1f}% of runs ({s['elapsed_s']:.1f} s)")
    return 0
