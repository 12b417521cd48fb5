"""``segctrl envelope``: where balance runs out over speed, slope and rider mass."""

from __future__ import annotations

import argparse
from typing import Any

from segctrl.cli.common import add_command, add_json_arg, count_arg, design_from_args, emit_json, float_arg

__all__ = ["register", "run"]


def _floats(flag: str) -> Any:
    """argparse type: a comma-separated list of numbers (``0,4,8``)."""
    def parse(text: str) -> tuple[float, ...]:
        try:
            vals = tuple(float(t) for t in text.split(",") if t.strip())
        except ValueError:
            raise argparse.ArgumentTypeError(f"{flag} {text!r}: expected comma-separated numbers") from None
        if not vals:
            raise argparse.ArgumentTypeError(f"{flag} {text!r}: empty; give at least one number")
        return vals
    return parse


def register(sub: Any) -> None:
    p = add_command(
        sub, "envelope", design="required",
        help="where balance runs out: headroom, largest push and speed limit over speed, slope and rider mass",
        description="For a design that follows a speed command, on the slip plant's motor envelope (stall torque, "
                    "no-load speed, battery sag): over a grid of speed, slope and rider mass, the thrust steady "
                    "riding needs, the thrust the motor gives at that speed, the headroom between them and the "
                    "largest push (0.2 s) recovered there (the recovery search of 'segctrl recovery', run at "
                    "speed); per slope and mass the nosedive speed (headroom gone) and the speed limit (the "
                    "reference push still recovered). A design that holds position (designs/lqr.toml) is "
                    "refused. Default grid: 8 speeds x 3 slopes x 3 masses, about 60-90 s on one core; "
                    "--quick: 4 speeds, 3 push levels, no refinement.")
    p.add_argument("--plant", choices=("slip",), default="slip",
                   help="plant with the motor envelope (only 'slip': the ideal plant has no torque-speed limit)")
    p.add_argument("--speeds", type=_floats("--speeds"), default=None, metavar="KMH,...",
                   help="speeds (km/h, >= 0, increasing; default 0,4,...,28)")
    p.add_argument("--slopes", type=_floats("--slopes"), default=None, metavar="PERCENT,...",
                   help="slopes (percent, uphill positive, |slope| < 100; default -10,0,10)")
    p.add_argument("--masses", type=_floats("--masses"), default=None, metavar="KG,...",
                   help="rider masses (kg, the plant's rider_mass: rider plus handlebar; default the design's "
                        "rider_mass range low, middle, high, else 51.5,81.5,111.5: riders of 50, 80, 110 kg)")
    p.add_argument("--sag", type=float_arg("--sag"), default=0.0,
                   help="battery sag: fraction of the battery voltage lost, in [0, 1) (default 0)")
    p.add_argument("--push-max", type=float_arg("--push-max"), default=None,
                   help="largest push probed (N; default 600)")
    p.add_argument("--push-steps", type=count_arg("--push-steps", 1), default=None,
                   help="push grid steps from 0 (default 6)")
    p.add_argument("--rounds", type=count_arg("--rounds", 0), default=None,
                   help="bisection rounds of each push bracket and speed limit (default 2)")
    p.add_argument("--reference-push", type=float_arg("--reference-push"), default=None,
                   help="push of the speed limit (N for 0.2 s; default 150)")
    p.add_argument("--quick", action="store_true",
                   help="coarse: speeds 0,8,16,24, push grid of 3 steps, no push refinement")
    p.add_argument("--no-push", action="store_true", help="the thrust balance only (no closed-loop runs)")
    p.add_argument("--plot", metavar="FILE.png", default=None, help="save the safe-region figure")
    p.add_argument("--rides", action="store_true",
                   help="also ride: the design's rider wishing for --wish km/h on the slip plant, with and without "
                        "the design's [controller.pushback] (JSON \"pushback_rides\")")
    p.add_argument("--montecarlo", type=count_arg("--montecarlo", 1), default=None, metavar="N",
                   help="also N riders (delay, gain, lag, mass sampled) on slopes -5..10 %% with battery sag 0..0.2, "
                        "wishing for --wish km/h, with and without the pushback: the fraction of nosedives "
                        "(tipped forward) with 95 %% Wilson intervals (JSON \"nosedive_montecarlo\")")
    p.add_argument("--wish", type=float_arg("--wish"), default=None, metavar="KMH",
                   help="the rider's wished speed of --rides and --montecarlo (km/h; default 30)")
    p.add_argument("--seed", type=count_arg("--seed", 0), default=0, help="seed of --montecarlo (default 0)")
    p.add_argument("--substep", type=float_arg("--substep"), default=None, metavar="S",
                   help="RK4 substep of --rides and --montecarlo (s; default 0.005)")
    add_json_arg(p, run, help='print one JSON object: "grid", "headroom_N", "max_push_N", "nosedive_speed_kmh", '
                              '"speed_limit_kmh" and more')


def _masses(design: Any) -> tuple[float, ...] | None:
    """The design's rider_mass range (low, middle, high), if its uncertainty gives one."""
    u = design.section("uncertainty")
    dist = None if u is None else u.dists.get("rider_mass")
    if dist is None or "low" not in dist.args or "high" not in dist.args:
        return None
    lo, hi = float(dist.args["low"]), float(dist.args["high"])
    return (lo, 0.5 * (lo + hi), hi)


def run(args: argparse.Namespace) -> int:
    from segctrl.controllers.registry import controller_from_design
    from segctrl.envelope import (
        DEFAULT_MASSES_KG,
        DEFAULT_PUSH_MAX,
        DEFAULT_PUSH_STEPS,
        DEFAULT_ROUNDS,
        DEFAULT_SLOPES_PERCENT,
        DEFAULT_SPEEDS_KMH,
        PUSHBACK_WISH_KMH,
        REFERENCE_PUSH,
        SUBSTEP,
        WISH_KMH,
        EnvelopeGrid,
        envelope,
        nosedive_fractions,
        pushback_study,
        refuse,
        ride_summary,
    )
    from segctrl.plant.registry import plant_spec

    design = design_from_args(args)
    riding = args.rides or args.montecarlo is not None
    wish = PUSHBACK_WISH_KMH if args.wish is None else float(WISH_KMH.check("--wish", args.wish))
    substep = 5e-3 if args.substep is None else float(SUBSTEP.check("--substep", args.substep))
    speeds = args.speeds or ((0.0, 8.0, 16.0, 24.0) if args.quick else DEFAULT_SPEEDS_KMH)
    grid = EnvelopeGrid(speeds, args.slopes or DEFAULT_SLOPES_PERCENT,
                        args.masses or _masses(design) or DEFAULT_MASSES_KG)  # checked before any run
    ctrl = controller_from_design(design)
    if riding:  # the rides need a design that follows a speed: refused before the envelope's runs
        refuse(ctrl)
    steps = args.push_steps or (3 if args.quick else DEFAULT_PUSH_STEPS)
    rounds = args.rounds if args.rounds is not None else (0 if args.quick else DEFAULT_ROUNDS)
    env = envelope(ctrl, design.params, grid, slip=plant_spec(design), sag=args.sag,
                   push_max=DEFAULT_PUSH_MAX if args.push_max is None else args.push_max, push_steps=steps,
                   rounds=rounds, reference_push=REFERENCE_PUSH if args.reference_push is None else
                   args.reference_push, push=not args.no_push)
    if args.plot:
        from segctrl.plotting.envelope import plot_envelope  # matplotlib only when plotting

        plot_envelope(grid.speed_kmh, grid.slope_percent, grid.rider_mass_kg, env.headroom_N, env.max_push_N,
                      env.nosedive_speed_kmh, env.speed_limit_kmh, reference_push_N=env.reference_push_N,
                      top_speed_kmh=env.extra["top_speed_kmh"], path=args.plot,
                      title=f"{design.name}: where balance runs out (slip plant, sag {env.sag:g})")
    out = {"design": design.name, "controller": ctrl.name, "plant": args.plant, **env.to_dict(),
           # the envelope is the balance law's; a pushback on top is what keeps the rider inside it
           "pushback": None if ctrl.pushback() is None else ctrl.pushback()[0].to_dict()}
    if riding:
        study = pushback_study(design, args.montecarlo or 0, seed=args.seed, wish_kmh=wish, substep=substep)
        if args.rides:
            out["pushback_rides"] = {"wish_kmh": wish, "substep_s": substep, **{
                k: None if study[k] is None else ride_summary(study[k]) for k in ("with_pushback", "without_pushback")}}
        if args.montecarlo is not None:
            out["nosedive_montecarlo"] = nosedive_fractions(study)
    if args.json:
        emit_json(out)
        return 0
    print(f"{design.name} ({ctrl.name}) on the slip plant: F_max {env.extra['thrust_max_N']:g} N, motor "
          f"{env.extra['motor_stall_torque_Nm']:g} N m stall, no-load {env.extra['motor_no_load_speed_rad_s']:.1f} "
          f"rad/s (sag {env.sag:g}); {env.runs} runs in {env.seconds:.1f} s")

    def fmt(v: Any) -> str:
        return "beyond grid" if v is None else f"{v:.1f} km/h"

    print(f"{'slope (%)':>9}  {'rider (kg)':>10}  {'nosedive':>12}  {'speed limit':>12}")
    for i, s in enumerate(grid.slope_percent):
        for j, m in enumerate(grid.rider_mass_kg):
            print(f"{s:>9g}  {m:>10g}  {fmt(out['nosedive_speed_kmh'][i][j]):>12}  "
                  f"{fmt(out['speed_limit_kmh'][i][j]) if not args.no_push else '-':>12}")
    for key, label in (("with_pushback", "with pushback"), ("without_pushback", "without pushback")):
        r = out.get("pushback_rides", {}).get(key)
        if r is not None:
            what = "ok" if r["ok"] else ("nosedive" if r["nosedive"] else "failed")
            print(f"ride {label}, wishing {wish:g} km/h: {what}, max speed {r['max_speed_kmh']:.1f} km/h")
    mc: dict[str, Any] = out.get("nosedive_montecarlo") or {}
    for key, label in (("with_pushback", "with pushback"), ("without_pushback", "without pushback")):
        f = mc.get(key)
        if f is not None:
            print(f"Monte Carlo {label}: {f['nosedives']} nosedives in {mc['runs']} runs = {100 * f['fraction']:.1f} % "
                  f"(95 % Wilson {100 * f['wilson95'][0]:.1f}-{100 * f['wilson95'][1]:.1f} %)")
    return 0
