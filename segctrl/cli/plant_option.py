"""The ``--plant`` option shared by the subcommands that run a plant."""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np

from segctrl.cli import UsageError
from segctrl.cli.common import emit_json
from segctrl.errors import ParameterError, suggest
from segctrl.params import TransporterParams, parse_assignments
from segctrl.plant.registry import (
    PLANTS,
    apply_assignments,
    engine_plant_factory,
    plant_class,
    plant_from_design,
    plant_spec,
)
from segctrl.simulate.plant_openloop import simulate_open_loop_plant

__all__ = ["add_plant_arg", "closed_loop_plant", "plant_name", "run_open_loop_on_plant"]


def _plant_type(text: str) -> str:
    """argparse type of ``--plant``: a registered name or ``package.module:Class``, checked."""
    names = tuple(PLANTS)  # the registered names now (register_plant may have added some)
    if ":" not in text and text not in names:
        raise argparse.ArgumentTypeError(f"invalid choice: {text!r}{suggest(text, names)} (choose from "
                                         f"{', '.join(map(repr, names))}, or 'package.module:Class')")
    try:
        plant_class(text)
    except ParameterError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


def add_plant_arg(parser: argparse.ArgumentParser) -> None:
    """Add ``--plant NAME`` (default: the design's ``[plant]`` type, else the ideal plant)."""
    parser.add_argument("--plant", type=_plant_type, default=None, metavar="PLANT",
                        help=f"plant model: one of {', '.join(PLANTS)} (the report's no-slip eqs. 1-2 is "
                             "'ideal'), or a plant class 'package.module:Class'; default: the design's [plant] "
                             "type, else ideal")


def plant_name(args: argparse.Namespace, design: Any) -> str:
    """The plant chosen by ``--plant`` or the design's ``[plant]`` table."""
    return args.plant or plant_spec(design).type


def run_open_loop_on_plant(args: argparse.Namespace, design: Any, *, theta0: float, t_end: float) -> int:
    """``simulate --open-loop`` on the plant named by ``--plant`` (fixed step), with its own metrics."""
    name = plant_name(args, design)
    if args.model != "nonlinear":
        raise UsageError(f"simulate: --model linear is the ideal plant's linearization; drop it with --plant {name}")
    plant = plant_from_design(design, name)
    step = float(plant.max_step or 1e-3)
    res, row = simulate_open_loop_plant(plant, thrust=args.thrust, beta=args.beta, theta0=theta0,
                                        t_end=t_end, step=step)
    if args.save_trajectory:
        res.to_csv(args.save_trajectory)
    if args.plot:
        from segctrl.plotting.slipplot import plot_slip_open_loop  # matplotlib only when plotting (start-up)

        plot_slip_open_loop(res, wheel_radius=float(np.mean(plant.params.wheel_radius)), path=args.plot)
    own = plant_spec(design).params_for(name)
    summary = {"design": design.name, "controller": "open_loop", "plant": name, "thrust": args.thrust,
               "beta": args.beta, "theta0": theta0, **res.summary(), **row, "step": step,
               "plant_params": None if own is None else {"type": name, **own.to_dict()}}
    if args.json:
        emit_json(summary)
        return 0
    tip = res.tip
    if tip is None:
        print(f"upright until t = {summary['t_end']:.3f} s, x = {summary['final_x']:.4f} m")
    else:
        print(f"tipped {tip.direction} at t = {tip.time:.4f} s, x = {tip.x:.4f} m, theta = {tip.theta:+.4f} rad")
    for line in plant.metrics_text(row):
        print(line)
    return 0


def _declared(cls: type) -> tuple[str, ...]:
    """Names of the parameters a plant class declares (its ``parameters`` dataclass)."""
    return () if cls.parameters is None else tuple(cls.parameters.names())  # type: ignore[attr-defined]


def closed_loop_plant(args: argparse.Namespace, design: Any, scenario: Any,
                      plant_set: list[str] | tuple[str, ...] = ()) -> tuple[Any, Any, Any]:
    """Plant for ``simulate`` (closed loop): ``(plant or None, params, scenario)``.

    ``plant_set`` (``--plant-set NAME=VALUE``) perturbs the simulated plant only, with
    transporter names or the names of the plant's own parameters. For the engine's default
    plant (the ideal plant) ``plant`` is None (the engine's default path, compiled kernel and
    all; the table's slope, if any, goes to the scenario); for every other plant the
    scenario's slope moves to the plant (the engine wants it in one place).
    """
    changes = parse_assignments(list(plant_set)) if plant_set else {}
    perturbed = apply_assignments(design, changes) if changes else design
    name = plant_name(args, design)
    spec = plant_spec(perturbed)
    own = _declared(plant_class(name, where=spec.source))
    foreign = sorted(k for k in changes if k not in TransporterParams.names() and k not in own and k != "slope")
    if foreign:
        owners = [n for n, cls in PLANTS.items() if foreign[0] in _declared(cls)]
        hint = f"; it needs --plant {owners[0]}" if owners else ""
        raise UsageError(f"simulate: --plant-set {', '.join(foreign)}: not a parameter of the {name} plant{hint}")
    if engine_plant_factory(perturbed, name) is None:
        if scenario.slope == 0.0 and spec.slope != 0.0:
            scenario = scenario.replace(slope=spec.slope)
        return None, perturbed.params, scenario
    plant = plant_from_design(perturbed, name, slope=scenario.slope if scenario.slope != 0.0 else None)
    return plant, perturbed.params, scenario.replace(slope=0.0)
