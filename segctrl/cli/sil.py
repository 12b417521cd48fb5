"""``segctrl sil``: the generated C controller compiled and run in the loop beside the Python controller."""

from __future__ import annotations

import argparse
from typing import Any

from segctrl.cli.common import add_command, add_json_arg, design_from_args, emit_json
from segctrl.validation import Interval

__all__ = ["register", "run"]


def _substep(text: str) -> float:
    from segctrl.errors import SegctrlError

    try:
        return Interval(0.0, 1.0, closed="right", unit="s").parse("substep", text)
    except SegctrlError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def register(sub: Any) -> None:
    p = add_command(
        sub, "sil", design="required",
        help="software in the loop: compile the generated C controller and compare it with Python",
        description="Generate the design's C controller (as segctrl export --target c), compile it with the "
                    "system C compiler ($CC, refused if it names no program; else cc, gcc or clang) into a "
                    "shared library, load it and run the "
                    "closed loop on the nonlinear plant with it in place of the Python controller, on the "
                    "report's tilt, push and ride scenarios; report the largest input and pitch differences "
                    "and both step costs. Targets: double precision <= 1e-9 rad and inputs <= 1e-9; "
                    "single precision (float only, compensated sums, the encoder as its int32 count) <= 1e-4 rad; "
                    "replay_max_input_diff: the compiled controller on the Python loop's own readings; the MPCs "
                    "(OSQP's embedded solver, casadi's SQP) <= 1e-6 rad, and on 500 random states inside the design's "
                    "constraint set the same LQR fallbacks as Python and inputs within 0.05 N (1e-4 rad); the linear "
                    "MPC's default C (the active-set QP) against the Python step of the same algorithm: inputs "
                    "within 1e-9 relative, 1e-9 rad, the same fallbacks, and within 1e-6 relative of OSQP solved "
                    "to 1e-10 on the random states. A "
                    "design with a linear [estimator] runs with the design's sensors in the loop, the C step "
                    "reading them (inputs then to 1e-9 of the largest applied input); the EKF is refused (not "
                    "linear).")
    p.add_argument("--precision", choices=("double", "single"), default="double",
                   help="C arithmetic (default double)")
    p.add_argument("--mpc-solver", default="active_set", metavar="SOLVER",
                   help="the MPCs' C: active_set (default: segctrl's own solvers, each held to the Python step of "
                        "the same algorithm to 1e-9 relative; the linear MPC's also to OSQP solved to 1e-10 within "
                        "1e-6 relative), osqp (the linear MPC: OSQP's embedded code against the design's Python MPC) "
                        "or casadi (the nonlinear MPC: casadi's generated SQP against the Python step on casadi's SQP)")
    p.add_argument("--substep", type=_substep, default=1e-3, metavar="S",
                   help="the engine's RK4 step (s), dividing dt; default 0.001")
    add_json_arg(p, run)


def run(args: argparse.Namespace) -> int:
    from segctrl.export.build import find_compiler
    from segctrl.export.c_export import check_mpc_solver
    from segctrl.export.sil import run_sil

    check_mpc_solver(args.mpc_solver)
    find_compiler()  # a CC that names no program, or no compiler at all: refused before any work
    design = design_from_args(args)
    rep = run_sil(design, precision=args.precision, substep=args.substep, mpc_solver=args.mpc_solver)
    if args.json:
        emit_json(rep)
        return 0 if rep["passed"] else 1
    t = rep["targets"]
    print(f"design {rep['design']}: controller {rep['controller']} compiled ({rep['precision']} precision, "
          f"{rep['compiler']}), .text {rep['text_bytes']} bytes")
    for name, p in rep["per_scenario"].items():
        print(f"  {name:<5} max |dtheta| {p['max_theta_diff']:.3g} rad, max |dF_T| {p['max_input_diff_thrust']:.3g} N, "
              f"max |dbeta| {p['max_input_diff_beta']:.3g} rad{' (tipped in both)' if p['tipped'] else ''}"
              + (f", encoder readings differ at {p['encoder_diff_samples']} samples" if "encoder_diff_samples" in p
                 else "")
              + (f", LQR fallbacks Python {p['fallbacks']['python']} / C {p['fallbacks']['c']}" if "fallbacks" in p
                 else ""))
    limit = "stated" if t["max_input_diff"] is None else f"<= {t['max_input_diff']:g}"
    if t.get("input_diff_relative"):
        limit += (f" of the largest applied input; relative {rep['max_input_diff_relative']:.3g}, "
                  + ("segctrl's own solver against the Python step of the same algorithm" if "mpc_solver" in rep
                     else "the loop on the sensors"))
    print(f"max_theta_diff {rep['max_theta_diff']:.3g} rad (target <= {t['max_theta_diff']:g}), "
          f"max_input_diff {rep['max_input_diff']:.3g} (target {limit}): {'PASS' if rep['passed'] else 'FAIL'}")
    radius = rep.get("controller_spectral_radius")
    unstable = radius is not None and radius > 1.0
    print(f"replay_max_input_diff {rep['replay_max_input_diff']:.3g} (the compiled controller fed the Python loop's "
          "readings, open loop)" + (f": diverges, the controller is unstable by itself (|eig(Ac)| {radius:.3g})"
                                     if unstable else ""))
    for name, tight in rep.get("tight_python", {}).items():
        print(f"  {name:<5} against the Python MPC solved to 1e-10 (the QP's optimum): compiled max |dtheta| "
              f"{tight['max_theta_diff']:.3g} rad, max |du| {tight['max_input_diff']:.3g}; the design's Python MPC "
              f"{tight['python_max_theta_diff']:.3g} rad")
    bat = rep.get("random_states")
    if bat is not None:
        bt = bat["targets"]
        if "max_input_diff_relative" in bt:  # the active-set C against the Python step of the same algorithm
            limits = (f"max relative |du| {bat['max_input_diff_relative']:.3g} (<= {bt['max_input_diff_relative']:g})"
                      + (f", against OSQP solved to 1e-10 {bat['tight_max_input_diff_relative']:.3g} "
                         f"(<= {bt['tight_max_input_diff_relative']:g})" if "tight_max_input_diff_relative" in bt
                         else ""))
        else:
            limits = (f"max |dF_T| {bat['max_input_diff']:.3g} N (<= {bt['max_input_diff']:g}), max |dbeta| "
                      f"{bat['max_input_diff_beta']:.3g} rad (<= {bt['max_input_diff_beta']:g})")
        print(f"random states: {bat['n']} inside the constraint set (pairs from a reset): LQR fallbacks C "
              f"{bat['fallbacks_c']} / Python {bat['fallbacks_python']} (must be equal), {limits}: "
              f"{'PASS' if bat['passed'] else 'FAIL'}")
    same = rep.get("python_step_ns_active_set")
    print(f"step cost (mean per step, median of repeats): C {rep['step_ns_median']:.1f} ns, Python "
          f"{rep['python_step_ns_median']:.0f} ns" + (f" (the same algorithm in Python {same:.0f} ns)" if same else "")
          + " (this machine)")
    return 0 if rep["passed"] else 1
