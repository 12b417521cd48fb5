"""``segctrl recovery``: a design's largest recovered tilt or push, and its first failure."""

from __future__ import annotations

import argparse
from typing import Any

from segctrl.cli.common import add_command, add_json_arg, count_arg, design_from_args, emit_json, float_arg
from segctrl.cli.plant_option import add_plant_arg, plant_name

__all__ = ["register", "run"]


def register(sub: Any) -> None:
    p = add_command(
        sub, "recovery", design="required",
        help="largest recovered tilt (rad) or push (N) of a design's controller, and the first failure",
        description="Probe a grid of initial tilts (rad, from rest: 0 to the dynamic bound atan(F_max/(a1 g)) "
                    "(+ beta_max with the lean) and one step past it) or pushes (N, forward on the rider's "
                    "COM) on the nonlinear plant with the actuator limits. A probe recovered when the rider "
                    "stays upright, |x_dot| stays within the top speed and does not keep growing (no "
                    "runaway), and by TIME s after the disturbance "
                    "|theta| and |theta_dot| are back within their bands for the last HOLD s of the run "
                    "(position drift does not count). Prints the largest value below which every probe "
                    "recovered, the first failure, and every probe; the interval between them is refined "
                    "only while no probe above a failure recovers. An MPC runs probe by probe (8 steps and "
                    "3 bisections, about 12 runs of a few seconds each).")
    p.add_argument("--kind", choices=("tilt", "push"), default="tilt", help="disturbance probed (default tilt)")
    p.add_argument("--time", type=float_arg("--time"), default=None,
                   help="seconds after the disturbance by which the rider is balanced again (default 4)")
    p.add_argument("--theta-band", type=float_arg("--theta-band"), default=None,
                   help="|theta| band of 'balanced' (rad; default 0.05)")
    p.add_argument("--rate-band", type=float_arg("--rate-band"), default=None,
                   help="|theta_dot| band of 'balanced' (rad/s; default 0.2)")
    p.add_argument("--speed-max", type=float_arg("--speed-max"), default=None,
                   help="bound on |x_dot| over the run (m/s; default 5.556, 20 km/h)")
    p.add_argument("--accel-max", type=float_arg("--accel-max"), default=None,
                   help="largest growth of |x_dot| over the last HOLD s (m/s^2; default 0.2): no runaway")
    p.add_argument("--hold", type=float_arg("--hold"), default=None,
                   help="seconds the balanced state must last after TIME (default 1)")
    p.add_argument("--push-duration", type=float_arg("--push-duration"), default=None,
                   help="duration of the push (s; default 0.2)")
    p.add_argument("--push-time", type=float_arg("--push-time"), default=None,
                   help="start of the push (s; default 1)")
    p.add_argument("--push-max", type=float_arg("--push-max"), default=None,
                   help="largest push probed (N; default 2000)")
    p.add_argument("--steps", type=count_arg("--steps", 1), default=None,
                   help="grid steps (default 40 for a linear controller, 8 for an MPC)")
    add_plant_arg(p)
    add_json_arg(p, run, help='print one JSON object: "kind", "max_recovered", "first_failure", "criterion", '
                              '"probes" and more')


def _criterion(args: argparse.Namespace) -> Any:
    from segctrl.recovery import RecoveryCriterion

    names = {"time": "time", "theta_band": "theta_band", "rate_band": "rate_band", "speed_max": "speed_max",
             "accel_max": "accel_max", "hold": "hold", "push_duration": "push_duration", "push_time": "push_time"}
    given = {field: getattr(args, attr) for attr, field in names.items() if getattr(args, attr) is not None}
    return RecoveryCriterion(**given)


def run(args: argparse.Namespace) -> int:
    import sys

    from segctrl.constants import MAX_PUSH_FORCE
    from segctrl.controllers.registry import controller_from_design
    from segctrl.plant.registry import plant_factory, plant_from_design, plant_spec
    from segctrl.recovery import PUSH_MAX, recovery_boundary

    design = design_from_args(args)
    warnings = []
    if args.kind == "tilt":
        ignored = [opt for opt, attr in (("--push-max", "push_max"), ("--push-duration", "push_duration"),
                                         ("--push-time", "push_time")) if getattr(args, attr) is not None]
        if ignored:
            warnings.append(f"warning: {', '.join(ignored)} set the push probes; ignored with --kind tilt")
    push_max = PUSH_MAX if args.push_max is None else args.push_max
    if args.kind == "push" and push_max > MAX_PUSH_FORCE:  # the probes' own bound, named by its option
        from segctrl.cli import UsageError

        raise UsageError(f"--push-max {push_max:g} N: must be <= {MAX_PUSH_FORCE:g} N (the weight of the heaviest "
                         "transporter and rider: segctrl.constants)")
    crit = _criterion(args)  # a bad criterion is refused before any warning is printed
    for w in warnings:
        print(w, file=sys.stderr)
    ctrl = controller_from_design(design)
    name = plant_name(args, design)
    plant = factory = None
    if name != "ideal":  # the ideal plant is the engine's default (compiled kernel)
        plant = plant_from_design(design, name)
        factory = plant_factory(name, plant_spec(design))
    res = recovery_boundary(ctrl, design.params, args.kind, crit, steps=args.steps, push_max=push_max,
                            plant=plant, plant_factory=factory)
    out = {"design": design.name, "controller": ctrl.name, "plant": name, **res.to_dict(), "warnings": warnings}
    for legacy in ("value", "bracket"):
        out.pop(legacy, None)
    if args.json:
        emit_json(out)
        return 0
    unit = "rad" if args.kind == "tilt" else "N"
    digits = 4 if args.kind == "tilt" else 1

    def fmt(v: Any) -> str:
        return "none" if v is None else f"{v:.{digits}f} {unit}"

    print(f"{design.name} ({ctrl.name}): {args.kind} recovery on the {name} plant")
    print(f"recovered = {crit.describe(args.kind)}")
    if res.bound is not None:
        print(f"dynamic tilt bound: {res.bound:.4f} rad (no tilt beyond it can be recovered)")
    print(f"largest recovered: {fmt(res.max_recovered)}; first failure: {fmt(res.first_failure)}; "
          f"monotone: {'yes' if res.monotone else 'no (probes above the first failure recovered)'}; "
          f"{res.runs} runs ({res.method})")
    print(f"{'value (' + unit + ')':>14}  {'recovered':<9}  {'tipped':<6}  failed")
    for p in res.probes:
        print(f"{p.value:>14.{digits + 2}f}  {'yes' if p.recovered else 'no':<9}  {'yes' if p.tipped else 'no':<6}  "
              f"{', '.join(p.failed) or '-'}")
    return 0
