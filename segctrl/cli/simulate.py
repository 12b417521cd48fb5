"""``segctrl simulate``: one run on the plant (the report's open loop, or a design's controller).

With a design that has a ``[controller]`` table, one closed loop on the nonlinear plant
(:func:`segctrl.simulate.closedloop.simulate`), its scenario from the design's
``[scenario]`` table overridden by the options; with ``--open-loop``, the report's
constant-input run.
"""

from __future__ import annotations

import argparse
from typing import Any

from segctrl.cli import UsageError
from segctrl.cli.common import add_command, add_json_arg, design_from_args, emit_json, float_arg
from segctrl.cli.plant_option import add_plant_arg, plant_name, run_open_loop_on_plant

__all__ = ["add_rider_args", "register", "rider_from_args", "rider_warnings", "run"]


def register(sub: Any) -> None:
    p = add_command(
        sub, "simulate",
        help="simulate one run: a design's controller in closed loop, or --open-loop",
        description="Simulate the transporter on the nonlinear plant. With a design that has a "
                    "[controller] table: one closed loop (controller at its dt with zero-order "
                    "hold, RK4 at --substep), scenario from the design's [scenario] table and the "
                    "options below. With --open-loop: constant thrust F_T (N) and lean beta (rad) "
                    "from rest until the rider tips (|theta| >= pi/2) or --t-end.")
    p.add_argument("--open-loop", action="store_true", help="constant thrust and lean, no feedback")
    p.add_argument("--thrust", type=float_arg("--thrust"), help="constant thrust F_T (N), with --open-loop")
    p.add_argument("--beta", type=float_arg("--beta"), help="constant lean offset beta (rad), with --open-loop")
    p.add_argument("--theta0", type=float_arg("--theta0"), default=None, help="initial pitch (rad)")
    p.add_argument("--t-end", type=float_arg("--t-end"), default=None,
                   help="final time (s); default: the design's [scenario] (closed loop, else 10 s), 30 s open loop")
    p.add_argument("--push", action="append", default=None, metavar="FORCE,DURATION,TIME",
                   help="push on the rider's COM: force (N), duration (s), start time (s); repeatable; "
                        "replaces the design's pushes")
    p.add_argument("--speed-command", type=float_arg("--speed-command"), default=None, metavar="M_S",
                   help="constant speed command (m/s), replacing the design's")
    p.add_argument("--speed-max", type=float_arg("--speed-max"), default=None, metavar="M_S",
                   help="top speed (m/s) of the run's verdict (runaway above it, +15 %% during the run); "
                        "default: the design's [scenario] speed_max, else 20 km/h = 5.556 m/s")
    p.add_argument("--plant-set", action="append", default=[], metavar="NAME=VALUE",
                   help="perturb the simulated plant only: the controller stays designed for the design's "
                        "transporter (how a Monte Carlo sample runs; --set redesigns it), e.g. rider_mass=95")
    p.add_argument("--scenario-set", action="append", default=[], metavar="KEY=VALUE",
                   help="set a [scenario] key (TOML value), e.g. x_dot0=0.3, delay_steps=2, noise_seed=7, "
                        "'noise_std=[0, 0.02, 0.003, 0.01]', thrust_max=300")
    p.add_argument("--excite", type=float_arg("--excite"), default=None, metavar="AMPLITUDE_N",
                   help="add a pseudo-random binary thrust dither of this amplitude (N, 0 to 50; +-A, its sign "
                        "drawn every 0.1 s from the noise seed) to the controller's command, before the actuator "
                        "limits: an excitation for segctrl identify (20 N keeps designs/lqg.toml's verdict ok)")
    p.add_argument("--method", choices=("rk4", "solve_ivp"), default="rk4",
                   help="closed loop: fixed-step RK4 (default) or the solve_ivp reference")
    p.add_argument("--substep", type=float_arg("--substep"), default=1e-3, help="RK4 step (s), default 0.001")
    p.add_argument("--model", choices=("nonlinear", "linear"), default="nonlinear",
                   help="open-loop plant model: nonlinear eqs. 1-2 (default) or linearized section 3.4")
    add_plant_arg(p)
    from segctrl.estimation.registry import ESTIMATOR_TYPES

    p.add_argument("--estimator", choices=ESTIMATOR_TYPES, default=None,
                   help="state estimator on the sensors (gyro, accelerometer, wheel encoders), overriding the "
                        "design's [estimator]; none: the states plus the scenario's noise")
    add_rider_args(p, "run the closed loop with a rider in it (the design's [rider] table, else the default rider): "
                      "he leans to ride his wish (added to beta); the verdict follows his wish; default run: "
                      "the wish, then its tracking and settling judged")
    p.add_argument("--save-trajectory", metavar="FILE.csv",
                   help="write t, states and inputs as CSV (with --rider also rider_wish, m/s)")
    p.add_argument("--plot", metavar="FILE.png", help="save the time responses (PNG or SVG)")
    add_json_arg(p, run)


def add_rider_args(p: Any, help_text: str) -> None:
    """The options ``--rider``, ``--rider-delay S`` and ``--rider-speed KMH``."""
    p.add_argument("--rider", action="store_true", help=help_text)
    p.add_argument("--rider-delay", type=float_arg("--rider-delay"), default=None, metavar="S",
                   help="with --rider: the rider's delay (s), overriding his [rider] delay (0 to 1 s)")
    p.add_argument("--rider-speed", type=float_arg("--rider-speed"), default=None, metavar="KMH",
                   help="with --rider: the rider's wished top speed (km/h), overriding [rider] top_speed_kmh")


def rider_from_args(args: argparse.Namespace, design: Any) -> Any:
    """The rider of ``--rider`` (the design's ``[rider]``, else the defaults, with the overrides); None without.

    Raises
    ------
    UsageError
        ``--rider-delay``/``--rider-speed`` without ``--rider``, or a value the rider cannot have
        (one line naming the option, the value and the range).
    """
    from segctrl.errors import ParameterError
    from segctrl.rider.settings import rider_settings

    given = [(opt, v) for opt, v in (("--rider-delay", args.rider_delay), ("--rider-speed", args.rider_speed))
             if v is not None]
    if not args.rider:
        if given:
            raise UsageError(f"{given[0][0]} {given[0][1]:g}: sets the rider of --rider; give --rider too")
        return None
    rider = rider_settings(design)
    for (opt, value), key in zip(given, [{"--rider-delay": "delay", "--rider-speed": "top_speed_kmh"}[o]
                                         for o, _ in given], strict=True):
        try:
            rider = rider.replace(**{key: value})
        except ParameterError as exc:
            raise UsageError(f"{opt} {value:g}: {exc}") from None
    return rider


def rider_warnings(rider: Any, speed_max: float) -> list[str]:
    """The warning of a rider who wishes more than the vehicle's top speed ``speed_max`` (m/s)."""
    from segctrl.rider.wish import wish_knots

    wished = max(abs(rider.top_speed_kmh) / 3.6, float(max(abs(v) for v in wish_knots(rider)[1])))
    if wished <= speed_max:
        return []
    return [f"warning: the rider wishes {3.6 * wished:g} km/h ({wished:.3f} m/s), beyond the vehicle's top speed "
            f"speed_max = {speed_max:.3f} m/s: his speed is judged against his wish capped to it (the rider a speed "
            "limiter is for)"]


def run(args: argparse.Namespace) -> int:
    design = design_from_args(args)
    if args.open_loop and (args.rider or args.rider_delay is not None or args.rider_speed is not None):
        raise UsageError("simulate: --rider is for the closed loop, not --open-loop")
    args.rider_settings = rider_from_args(args, design)  # checked before the controller is designed
    if args.rider_settings is not None and args.method != "rk4":
        raise UsageError("simulate: --rider runs with --method rk4 (the rider leans at every RK4 substep)")
    if args.open_loop:
        if args.plant_set or args.scenario_set or args.excite is not None:
            raise UsageError("simulate: --plant-set, --scenario-set and --excite are for the closed loop, "
                             "not --open-loop")
        return _run_open_loop(args, design)
    if args.thrust is not None or args.beta is not None:
        raise UsageError("simulate: --thrust and --beta go with --open-loop")
    if design.section("controller") is None:
        raise UsageError(f"simulate: design '{design.source}' has no [controller] table; give a design with one "
                         "(e.g. designs/lqr.toml) or --open-loop --thrust F --beta B")
    if args.model != "nonlinear":
        raise UsageError("simulate: --model linear is for --open-loop; the closed loop runs on the nonlinear plant")
    return _run_closed_loop(args, design)


def _scenario(args: argparse.Namespace, design: Any) -> Any:
    from segctrl.simulate.scenario import Push, Scenario

    scenario = design.section("scenario") or Scenario()
    if args.scenario_set:  # merged into the design's [scenario] table and parsed (validated) as one
        import tomllib

        from segctrl.design import DesignContext
        from segctrl.simulate.scenario_table import parse_scenario_table

        table = dict(design.raw.get("scenario", {}))
        for item in args.scenario_set:
            key, eq, text = item.partition("=")
            try:
                if not eq:
                    raise tomllib.TOMLDecodeError("no '='")
                table[key.strip()] = tomllib.loads(f"v = {text}")["v"]
            except tomllib.TOMLDecodeError:
                raise UsageError(f"--scenario-set '{item}': expected KEY=VALUE with a TOML value") from None
        scenario = parse_scenario_table(table, DesignContext("--scenario-set", "scenario"))
    changes: dict[str, Any] = {}
    if args.t_end is not None:
        changes["t_end"] = args.t_end
    if args.theta0 is not None:
        changes["theta0"] = args.theta0
    if args.push is not None:
        changes["pushes"] = tuple(Push.parse(text) for text in args.push)
    if args.speed_command is not None:
        changes["speed_command"] = args.speed_command
    if getattr(args, "speed_max", None) is not None:
        changes["speed_max"] = args.speed_max
    excite = getattr(args, "excite", None)
    if excite is not None:
        from segctrl.errors import ParameterError
        from segctrl.simulate.scenario import SCENARIO_CONSTRAINTS

        try:
            SCENARIO_CONSTRAINTS["thrust_dither"].check("thrust_dither", excite)
        except ParameterError as exc:
            raise UsageError(f"--excite {excite:g}: {exc}") from None
        if getattr(args, "method", "rk4") != "rk4":
            raise UsageError("simulate: --excite runs with --method rk4 (the dither is added on the engine's loop)")
        changes["thrust_dither"] = excite
    scenario = scenario.replace(**changes) if changes else scenario
    rider = getattr(args, "rider_settings", None)
    if rider is not None:  # the ride's own length unless --t-end; a stop from speed starts at his top speed
        from segctrl.simulate.scenario import rider_scenario

        scenario = rider_scenario(scenario, rider, t_end=args.t_end)
    return scenario


def _run_closed_loop(args: argparse.Namespace, design: Any) -> int:
    from segctrl.simulate.closedloop import simulate

    scenario = _scenario(args, design)
    from segctrl.estimation.settings import loop_from_design

    controller = loop_from_design(design, args.estimator)
    if controller.sensors() is not None and args.method != "rk4":
        raise UsageError("simulate: --method solve_ivp feeds back the states; an estimator runs with --method rk4")
    from segctrl.cli.plant_option import closed_loop_plant

    model, plant, scenario = closed_loop_plant(args, design, scenario, args.plant_set)
    res = simulate(controller, plant, scenario, method=args.method, substep=args.substep, plant=model)
    if args.save_trajectory:
        res.to_csv(args.save_trajectory)
    if args.plot:
        res.plot(args.plot, title=f"{design.name}: {res.controller}")
    from segctrl.estimation.replay import estimation_metrics
    from segctrl.simulate.verdict import VerdictCriteria

    summary = {"design": design.name, **res.summary(), "dt": res.dt, "substep": args.substep,
               "scenario": scenario.to_dict(), "criteria": VerdictCriteria.of(scenario).to_dict(sources=True),
               **estimation_metrics(res, controller)}
    ctrl_summary = controller.summary()  # per-run solver statistics of optimizing controllers (MPC)
    summary.update({k: ctrl_summary[k] for k in ("solve_time_median_ms", "fallbacks") if k in ctrl_summary})
    import sys

    summary["warnings"] = [*summary["warnings"], *input_warnings(scenario, controller, design.params)]
    if scenario.rider is not None:
        from segctrl.rider.wish import wish_end

        summary["rider"] = {**scenario.rider.to_dict(), "wish_end_s": wish_end(scenario.rider),
                            "speed_cap_m_s": scenario.speed_max}
        summary["warnings"] += rider_warnings(scenario.rider, scenario.speed_max)
    for line in summary["warnings"]:
        print(line, file=sys.stderr)
    if args.json:
        emit_json(summary)
    else:
        m = res.metrics
        if m["tipped"]:
            side = "forward" if m["tip_direction"] > 0 else "backward"
            print(f"{res.controller}: tipped {side} at t = {m['time_upright']:.3f} s "
                  f"(peak F_T = {m['peak_thrust']:.1f} N)")
        else:
            print(f"{res.controller}: upright for {m['time_upright']:.2f} s; "
                  f"max |theta| = {m['max_abs_theta']:.4f} rad, "
                  f"settling time = {m['settling_time']:.2f} s, peak F_T = {m['peak_thrust']:.1f} N, "
                  f"saturated {100 * m['time_saturated']:.1f}% of the time")
        print(_verdict_line(summary, scenario))
        if scenario.rider is not None:
            print(_rider_line(res, scenario.rider))
        if summary["estimator"] != "none":
            print(f"estimator {summary['estimator']}: pitch error RMS {summary['estimation_rms_theta']:.5f} rad "
                  f"(max {summary['estimation_max_theta']:.5f} rad), speed error RMS "
                  f"{summary['estimation_rms_speed']:.4f} m/s (max {summary['estimation_max_speed']:.4f} m/s)")
        if "slip_time" in m:
            print(f"wheels slipped for {m['slip_time']:.3f} s ({int(m['slip_events'])} events), "
                  f"max slip speed {m['max_slip_speed']:.3f} m/s; ground x = {m['ground_x']:.3f} m")
        if "solve_time_median_ms" in summary:
            print(f"solver: median {summary['solve_time_median_ms']:.3f} ms per step, "
                  f"{summary['fallbacks']} fallbacks to the LQR input")
    return 0


def input_warnings(scenario: Any, controller: Any, params: Any) -> list[str]:
    """"warning: ..." lines for inputs that are legal but have no effect or cannot succeed.

    A push that starts at or after the end of the run never acts; an initial tilt beyond the
    dynamic tilt bound of the controller's limits (:func:`segctrl.recovery.controller_tilt_bound`)
    cannot be recovered by any input within them.
    """
    out = [f"warning: push {p.force:g} N at t = {p.time:g} s starts after the run ends (t_end = "
           f"{scenario.t_end:g} s): it has no effect" for p in scenario.pushes if p.time >= scenario.t_end]
    if scenario.theta0:
        from segctrl.recovery import controller_tilt_bound

        bound = controller_tilt_bound(controller, params)
        if abs(scenario.theta0) > bound:
            out.append(f"warning: theta0 = {scenario.theta0:g} rad is beyond the tilt bound {bound:.4f} rad of the "
                       "controller's limits (atan(thrust_max / (a1 g)), + beta_max when it drives beta): no input "
                       "within them brings the rider back")
    return out


def _verdict_line(summary: dict[str, Any], scenario: Any) -> str:
    """The run's verdict in one line."""
    from segctrl.simulate.verdict import UNSTABLE_RADIUS

    rms = summary["speed_tracking_rms"]
    what = "no speed command" if scenario.rider is None else "speed tracking of the rider's wish not evaluated"
    tracking = what if rms is None else f"speed tracking RMS {rms:.3f} m/s (tolerance " \
        f"{scenario.tracking_tolerance:g} m/s)"
    if scenario.rider is not None and rms is not None:
        tracking += (f" of the rider's wish capped at {scenario.speed_max:.3f} m/s, on its plateaus "
                     f"{scenario.tracking_settle_time:g} s after each change")
    head = "ok" if summary["ok"] else f"NOT ok (failed: {', '.join(summary['failed'])})"
    if summary["settled"] is None:
        settling = "settling not judged"
    else:
        settling = (f"{'settled' if summary['settled'] else 'NOT settled'}: theta +-"
                    f"{summary['settle_theta_amplitude']:.4f} rad (band {scenario.settle_theta_band:g}), F_T +-"
                    f"{summary['settle_thrust_amplitude']:.1f} N (band {scenario.settle_thrust_band:g}) from "
                    f"{scenario.settle_time:g} s after the last disturbance")
    rho = summary.get("loop_spectral_radius")
    loop = "" if rho is None else \
        f"; linear loop {'UNSTABLE' if rho > UNSTABLE_RADIUS else 'stable'} (|z| max {rho:.4f})"
    return (f"verdict: {head}; max |x_dot| = {summary['max_speed']:.3f} m/s (top speed {scenario.speed_max:.3f} "
            f"m/s + {100 * scenario.speed_overshoot:g} %), {tracking}; {settling}{loop}; saturation beside it: "
            f"{100 * summary['time_saturated']:.1f}% of the time")


def _rider_line(res: Any, rider: Any) -> str:
    """What the rider did, in one line."""
    import numpy as np

    wish = {"profile": "a speed profile", "distance": f"to ride {rider.distance:g} m and stop",
            "stop": f"to stop from {rider.top_speed_kmh:g} km/h"}[rider.wish]
    if rider.wish == "profile":
        wish = (f"0 -> {rider.top_speed_kmh:g} km/h -> stop" if rider.speed_profile is None
                else f"the speed profile up to {3.6 * float(np.max(np.abs(res.wish))):g} km/h")
    v = res.states[:, 1]
    went = (f"went from {float(v[0]):.2f} to {float(v[-1]):.2f} m/s" if rider.wish == "stop" else
            f"reached {float(np.max(np.abs(v))):.2f} m/s of his {float(np.max(np.abs(res.wish))):.2f} m/s")
    return (f"rider (delay {rider.delay:g} s, gain {rider.gain:g} rad/(m/s)): wished {wish}; leaned up to "
            f"{float(np.max(np.abs(res.lean))):.3f} rad (limit {rider.lean_max:g}); the vehicle {went}, "
            f"ended at x = {float(res.states[-1, 0]):.2f} m")


def _run_open_loop(args: argparse.Namespace, design: Any) -> int:
    if args.thrust is None or args.beta is None:
        raise UsageError("simulate --open-loop: --thrust F (N) and --beta B (rad) are required")
    from segctrl.simulate.openloop import simulate_open_loop

    theta0 = 0.0 if args.theta0 is None else args.theta0
    t_end = 30.0 if args.t_end is None else args.t_end
    if plant_name(args, design) != "ideal":
        return run_open_loop_on_plant(args, design, theta0=theta0, t_end=t_end)
    res = simulate_open_loop(design.params, thrust=args.thrust, beta=args.beta, theta0=theta0,
                             t_end=t_end, model=args.model)
    if args.save_trajectory:
        res.to_csv(args.save_trajectory)
    if args.plot:
        res.plot(args.plot)
    summary = {"design": design.name, "controller": "open_loop", "thrust": args.thrust,
               "beta": args.beta, "theta0": theta0, **res.summary()}
    if args.json:
        emit_json(summary)
    else:
        model = "linearized model (the report's section 3.4)" if args.model == "linear" else "nonlinear plant"
        head = f"open loop, F_T = {args.thrust:.5f} N, beta = {args.beta:g} rad, {model}: "
        if res.tip is None:
            print(head + f"upright until t = {summary['t_end']:.3f} s, x = {summary['final_x']:.4f} m")
        else:
            t = res.tip
            print(head + f"tipped {t.direction} at t = {t.time:.4f} s, x = {t.x:.4f} m, theta = {t.theta:+.4f} rad")
    return 0
