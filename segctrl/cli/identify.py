"""``segctrl identify``: the vehicle's parameters from a ride log (grey-box estimation, with error bars)."""

from __future__ import annotations

import argparse
import math
import sys
from typing import Any

from segctrl.cli.common import add_command, add_json_arg, emit_json

__all__ = ["register", "run"]


def register(sub: Any) -> None:
    p = add_command(
        sub, "identify", design=None,
        help="estimate transporter parameters from a ride log (with 95 %% intervals)",
        description="Fit chosen [transporter] parameters of the nonlinear plant to a ride log (CSV as segctrl "
                    "simulate --save-trajectory writes it: t, F_T, beta, rider_lean and the measured channels) by "
                    "prediction-error estimation over 1 s shooting intervals (casadi, IPOPT), on the design's "
                    "sensor model, the gyro and accelerometer biases estimated beside them. Reports the "
                    "estimates, HAC standard errors and 95 %% intervals, the fit's and the held-out last 20 %%'s "
                    "NRMSE, the residuals' whiteness and which parameters the log identifies.")
    p.add_argument("log", metavar="LOG.csv", help="the ride log")
    p.add_argument("--design", dest="design_opt", default=None, metavar="DESIGN",
                   help="the design the log was ridden on (its sensors; its transporter is the starting point)")
    p.add_argument("--params", required=True, metavar="NAME[,NAME...]",
                   help="the [transporter] parameters to estimate, e.g. rider_mass,com_height")
    p.add_argument("--bounds", default="", metavar="NAME=LO:HI,...",
                   help="search ranges (default: rider_mass 30:150 kg, com_height 0.5:1.5 m, ...)")
    p.add_argument("--columns", default="", metavar="NAME=COLUMN,...",
                   help="the log's names for our columns, e.g. F_T=motor_force,gyro=imu_rate")
    p.add_argument("--out", default=None, metavar="IDENTIFIED.toml",
                   help="write the design with the identified estimates")
    p.add_argument("--plot", default=None, metavar="FILE.png", help="measured against predicted, per channel")
    add_json_arg(p, run)


def _pairs(flag: str, text: str) -> dict[str, str]:
    from segctrl.errors import ParameterError

    out: dict[str, str] = {}
    for item in [s.strip() for s in text.split(",") if s.strip()]:
        name, eq, value = item.partition("=")
        if not eq or not name.strip() or not value.strip():
            raise ParameterError(f"{flag} {item!r}: expected NAME=VALUE")
        out[name.strip()] = value.strip()
    return out


def _bounds(text: str) -> dict[str, tuple[float, float]]:
    from segctrl.errors import ParameterError

    out = {}
    for name, value in _pairs("--bounds", text).items():
        lo, colon, hi = value.partition(":")
        try:
            pair = (float(lo), float(hi))
        except ValueError:
            pair = (math.nan, math.nan)
        if not colon or not all(math.isfinite(v) for v in pair):
            raise ParameterError(f"--bounds {name}={value}: expected NAME=LOW:HIGH (numbers)")
        out[name] = pair
    return out


def _identified_text(design: Any, estimates: dict[str, float | None], source: str) -> str:
    from segctrl import toml_text

    doc = {k: v for k, v in dict(design.raw).items()}
    table = dict(doc.get("transporter", {}))
    table.update({k: float(f"{v:.6g}") for k, v in estimates.items() if v is not None})
    doc["transporter"] = table
    doc["name"] = f"{design.name}-identified"
    doc["description"] = f"{design.name} with transporter parameters identified from {source}"
    return toml_text.dumps(doc)


def run(args: argparse.Namespace) -> int:
    from segctrl.design import load_design, parse_design
    from segctrl.identification import identify
    from segctrl.io import atomic_write_text, check_writable

    design = load_design(args.design_opt)
    bounds = _bounds(args.bounds)
    columns = _pairs("--columns", args.columns)
    for path, what in ((args.out, "design file"), (args.plot, "plot")):
        if path:
            check_writable(path, what)
    res = identify(args.log, design, args.params, bounds=bounds, columns=columns)
    if args.out:
        text = _identified_text(design, res.estimates, args.log)
        parse_design(text, source=args.out)  # what is written must load
        atomic_write_text(args.out, text)
    if args.plot:
        res.plot(path=args.plot)
    if args.json:
        emit_json(res.to_json())
        return 0
    for note in res.notes:
        if note.startswith("warning"):
            print(note, file=sys.stderr)
    print(f"identified on {design.name} from {args.log} ({res.elapsed_s:.1f} s):")
    for name in res.params:
        v, ci = res.estimates[name], res.ci95[name]
        if v is None or ci is None:
            print(f"  {name:14s} not identifiable: {res.reasons[name]}")
        else:
            print(f"  {name:14s} {v:.5g}  (95 %: {ci[0]:.5g} .. {ci[1]:.5g}, std {res.std_errors[name]:.3g})")
    for k, v in res.nuisance.items():
        print(f"  {k:14s} {v:.4g} (nuisance)")
    fmt = ", ".join(f"{c} {res.nrmse['fit'][c]:.3g}/{res.nrmse['validation'].get(c, math.nan):.3g}"
                    for c in res.channels)
    print(f"  nrmse fit/validation: {fmt}")
    print(f"  residuals white: {res.residual_whiteness['white']}")
    if args.out:
        print(f"  wrote {args.out}")
    return 0
