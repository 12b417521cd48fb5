"""The ``--plant ideal|slip`` option shared by the subcommands that run a plant."""

from __future__ import annotations

import argparse
from typing import Any

from segctrl.cli.common import emit_json

__all__ = ["add_plant_arg", "plant_name", "run_open_loop_on_plant"]


def add_plant_arg(parser: argparse.ArgumentParser) -> None:
    """Add ``--plant {ideal,slip}`` (default: the design's ``[plant]`` type, else ideal)."""
    from segctrl.plant.registry import PLANT_TYPES

    parser.add_argument("--plant", choices=PLANT_TYPES, default=None,
                        help="plant model: 'ideal' (the report's no-slip eqs. 1-2) or 'slip' (wheel slip, "
                             "rolling resistance, motor torque-speed limit); default: the design's [plant] "
                             "type, else ideal")


def plant_name(args: argparse.Namespace, design: Any) -> str:
    """The plant chosen by ``--plant`` or the design's ``[plant]`` table."""
    from segctrl.plant.registry import plant_spec

    return getattr(args, "plant", None) or plant_spec(design).type


def run_open_loop_on_plant(args: argparse.Namespace, design: Any, *, theta0: float, t_end: float) -> int:
    """``simulate --open-loop`` on the plant named by ``--plant`` (fixed step), with slip metrics."""
    from segctrl.cli import UsageError
    from segctrl.plant.registry import plant_from_design, plant_spec
    from segctrl.simulate.plant_openloop import simulate_open_loop_plant

    if getattr(args, "model", "nonlinear") != "nonlinear":
        raise UsageError("simulate: --model linear is the ideal plant's linearization; drop it with --plant slip")
    name = plant_name(args, design)
    plant = plant_from_design(design, name)
    step = float(plant.max_step or 1e-3)
    res, row = simulate_open_loop_plant(plant, thrust=args.thrust, beta=args.beta, theta0=theta0,
                                        t_end=t_end, step=step)
    if args.save_trajectory:
        res.to_csv(args.save_trajectory)
    if args.plot:
        import numpy as np

        from segctrl.plotting.slipplot import plot_slip_open_loop

        plot_slip_open_loop(res, wheel_radius=float(np.mean(plant.params.wheel_radius)), path=args.plot)
    summary = {"design": design.name, "controller": "open_loop", "plant": name, "thrust": args.thrust,
               "beta": args.beta, "theta0": theta0, **res.summary(), **row, "step": step,
               "plant_params": {**plant_spec(design).to_dict(), "type": name} if name == "slip" else None}
    if args.json:
        emit_json(summary)
        return 0
    tip = res.tip
    if tip is None:
        print(f"upright until t = {summary['t_end']:.3f} s, x = {summary['final_x']:.4f} m")
    else:
        print(f"tipped {tip.direction} at t = {tip.time:.4f} s, x = {tip.x:.4f} m, theta = {tip.theta:+.4f} rad")
    if name == "slip":
        if row["slip_time"] > 0:
            print(f"wheels slipped for {row['slip_time']:.3f} s from t = {row['slip_onset_time']:.3f} s "
                  f"(theta = {row['slip_onset_theta']:+.3f} rad); max slip speed {row['max_slip_speed']:.3f} m/s")
        else:
            print(f"wheels rolled without slipping (max slip speed {row['max_slip_speed']:.4f} m/s)")
    return 0


def closed_loop_plant(args: argparse.Namespace, design: Any, scenario: Any,
                      plant_set: list[str] | tuple[str, ...] = ()) -> tuple[Any, Any, Any]:
    """Plant for ``simulate`` (closed loop): ``(plant or None, params, scenario)``.

    ``plant_set`` (``--plant-set NAME=VALUE``) perturbs the simulated plant only, with
    transporter or slip-plant names. For the ideal plant ``plant`` is None (the engine's
    default path, compiled kernel and all); for the slip plant the scenario's slope moves
    to the plant (the engine wants it in one place).
    """
    from segctrl.cli import UsageError
    from segctrl.params import TransporterParams, parse_assignments
    from segctrl.plant.registry import apply_assignments, plant_spec
    from segctrl.plant.slip import SlipPlant
    from segctrl.plant.slip_params import SlipParams

    changes = parse_assignments(list(plant_set)) if plant_set else {}
    perturbed = apply_assignments(design, changes) if changes else design
    name = plant_name(args, design)
    if name == "ideal":
        if any(k in SlipParams.names() for k in changes):
            raise UsageError("simulate: --plant-set of slip-plant parameters needs --plant slip")
        return None, perturbed.params, scenario
    if set(changes) - set(TransporterParams.names()) - set(SlipParams.names()):  # pragma: no cover
        raise UsageError("simulate: unknown --plant-set name")
    slip = plant_spec(perturbed).slip
    slope = scenario.slope if scenario.slope != 0.0 else slip.slope
    plant = SlipPlant(perturbed.params, slip, slope=slope)
    return plant, perturbed.params, scenario.replace(slope=0.0)
