"""The slip-limited MPC's demonstration: on ice the slip constraint prevents the skid an unconstrained design has."""

from __future__ import annotations

from pathlib import Path

import pytest

from segctrl.controllers import controller_from_design
from segctrl.design import load_design, parse_design
from segctrl.plant.registry import make_plant
from segctrl.plant.slip import SLIP_SPEED_THRESHOLD
from segctrl.plant.slip_params import SlipParams
from segctrl.simulate.closedloop import simulate
from segctrl.simulate.scenario import Scenario

pytest.importorskip("osqp", reason="the linear MPC needs osqp")

ICE = SlipParams(friction_kinetic=0.05, friction_static=0.0625)   # the report's sliding 0.05
SCENARIO = Scenario(theta0=0.1, t_end=3.0)


def _mpc(slip_mu: float | None):
    path = Path("designs/mpc_linear.toml")
    text = path.read_text()
    if slip_mu is not None:
        assert "# slip_mu = " in text
        text = text.replace("# slip_mu = ", f"slip_mu = {slip_mu}  # ", 1)
    d = parse_design(text, source=str(path))
    return d, controller_from_design(d)


def test_slip_constraint_prevents_skidding_on_ice():
    lqr_design = load_design("designs/lqr.toml")
    lqr = simulate(controller_from_design(lqr_design), lqr_design.params, SCENARIO,
                   plant=make_plant("slip", lqr_design.params, ICE)).metrics
    d, free = _mpc(None)
    unconstrained = simulate(free, d.params, SCENARIO, plant=make_plant("slip", d.params, ICE)).metrics
    d, con = _mpc(0.05)  # |F_T| <= 0.05 (M + Mu) g = 42.4 N
    constrained = simulate(con, d.params, SCENARIO, plant=make_plant("slip", d.params, ICE)).metrics
    # the ideal-model LQR on F_T alone skids all the way and tips
    assert lqr["tipped"] and lqr["slip_time"] > 0.9 * lqr["time_upright"]
    # the MPC without the constraint stays up (it also leans beta) but its wheels spin most of the run
    assert unconstrained["slip_time"] > 1.0 and unconstrained["max_slip_speed"] > 1.0
    # with it: thrust within mu N, no slip, upright
    assert constrained["peak_thrust"] <= 0.05 * (35 + 51.5) * 9.81 + 1e-6
    assert not constrained["tipped"]
    assert constrained["slip_time"] == 0.0 and constrained["max_slip_speed"] < SLIP_SPEED_THRESHOLD
