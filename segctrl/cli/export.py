"""``segctrl export``: a design's controller as a C99 library or as MATLAB data and a script."""

from __future__ import annotations

import argparse
from typing import Any

from segctrl.cli.common import add_command, add_json_arg, design_from_args, emit_json

__all__ = ["register", "run"]


def register(sub: Any) -> None:
    p = add_command(
        sub, "export", design="required",
        help="write the design's controller as C code (--target c) or MATLAB data (--target matlab)",
        description="--target c: a self-contained C99 library NAME.h/NAME.c with NAME_init, NAME_reset and "
                    "NAME_step (measurements and speed command in, [F_T, beta] out, limits and anti-windup as "
                    "the engine applies them), an example main loop and a README; every linear controller (on its "
                    "sensors with a linear [estimator]), the linear MPC (by default segctrl's own solver: the "
                    "condensed QP by the warm-started dual active-set method, the C standard library only, no "
                    "dynamic memory; --mpc-solver osqp: around OSQP's embedded code) and the nonlinear "
                    "MPC (by default segctrl's own SQP with its Riccati QP, the C standard library only, no dynamic "
                    "memory; --mpc-solver casadi: casadi's generated SQP). "
                    "--target matlab: NAME.mat (plant, controller Ac, Bc, Cc, Dc, dt, gains, limits, "
                    "parameters) and NAME_closed_loop.m rebuilding them as ss objects.")
    p.add_argument("--target", choices=("c", "matlab"), required=True, help="what to write")
    p.add_argument("--out", metavar="DIR", required=True,
                   help="output folder (created if missing; '.' for the current one, an empty path is refused)")
    p.add_argument("--precision", choices=("double", "single"), default=None,
                   help="C arithmetic and I/O type (--target c; default double)")
    p.add_argument("--mpc-solver", default=None, metavar="SOLVER",
                   help="the MPCs' C (--target c): active_set (default: segctrl's own solvers; the linear MPC's dual "
                        "active-set method on the condensed QP, the nonlinear MPC's SQP), osqp (the linear MPC only: "
                        "OSQP's embedded code, the reference) or casadi (the nonlinear MPC only: casadi's generated "
                        "SQP, the reference); other controllers ignore it")
    p.add_argument("--output-units", choices=("thrust", "wheel_torque", "motor_current"), default="thrust",
                   help="the C library's first output (--target c, linear controllers): thrust F_T (N, default), "
                        "wheel_torque = F_T R (N m) or motor_current = F_T R / k_t (A; k_t the [plant] "
                        "torque_constant, else 1.2 N m/A); the conversion is stated in the header and README")
    p.add_argument("--name", metavar="NAME", help="file and symbol prefix (default: the design's name; a name that "
                   "is not a C identifier is renamed to one, with a warning)")
    p.add_argument("--force", action="store_true",
                   help="replace files in the output folder that differ from the export's (without it such a "
                        "file -- your own, or an earlier export of other settings -- is refused and nothing is "
                        "written; files equal to the export's are left as they are)")
    add_json_arg(p, run)


def run(args: argparse.Namespace) -> int:
    import sys

    from segctrl.export.c_export import check_mpc_solver
    from segctrl.export.common import check_out_dir

    check_out_dir(args.out, "--out")  # before the design is even loaded
    if args.mpc_solver is not None:
        check_mpc_solver(args.mpc_solver)
    warnings = []
    if args.target != "c" and args.precision is not None:
        warnings.append(f"warning: --precision {args.precision} applies to --target c only; ignored for "
                        f"--target {args.target}")
    if args.target != "c" and args.mpc_solver is not None:
        warnings.append(f"warning: --mpc-solver {args.mpc_solver} applies to --target c only; ignored for "
                        f"--target {args.target}")
    if args.target != "c" and args.output_units != "thrust":
        warnings.append(f"warning: --output-units {args.output_units} applies to --target c only; ignored for "
                        f"--target {args.target}")
    for w in warnings:  # known before any work
        print(w, file=sys.stderr)
    design = design_from_args(args)
    if args.target == "c" and args.output_units != "thrust":  # the thrust's path is untouched (its golden C)
        from segctrl.export.units import export_c_in_units

        info = export_c_in_units(design, args.out, args.output_units, precision=args.precision or "double",
                                 name=args.name, force=args.force)
    elif args.target == "c":
        from segctrl.export.c_export import export_c

        info = export_c(design, args.out, precision=args.precision or "double", name=args.name, force=args.force,
                        mpc_solver=args.mpc_solver or "active_set")
    else:
        from segctrl.export.matlab import export_matlab

        info = export_matlab(design, args.out, name=args.name, force=args.force)
    for w in info["warnings"]:
        print(w, file=sys.stderr)
    info["warnings"] = warnings + info["warnings"]
    if args.json:
        emit_json(info)
        return 0
    what = f"C library ({info['precision']} precision)" if args.target == "c" else "MATLAB data and script"
    print(f"design {design.name}: controller {info['controller']} ({info['n_states']} states, dt = {info['dt']:g} s) "
          f"written as {what}:")
    for f in info["files"]:
        print(f"  {f}")
    return 0
