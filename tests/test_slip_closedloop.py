"""The slip plant through the closed-loop engine: its own stepper, slip metrics, CLI --plant slip."""

from __future__ import annotations

import json

import numpy as np
import pytest

from segctrl.cli import main
from segctrl.controllers import controller_from_design
from segctrl.design import load_design
from segctrl.plant.registry import make_plant, plant_factory
from segctrl.plant.slip import SLIP_SPEED_THRESHOLD
from segctrl.plant.slip_params import SlipParams
from segctrl.simulate.closedloop import simulate, simulate_batch
from segctrl.simulate.scenario import Scenario

ICE = SlipParams(friction_kinetic=0.05, friction_static=0.0625)


@pytest.fixture(scope="module")
def lqr():
    d = load_design("designs/lqr.toml")
    return d, controller_from_design(d)


def test_engine_steps_the_slip_plant_with_ros2_matching_radau(lqr):
    """RK4 at 1 ms would diverge on the stiff friction law; the engine uses the plant's step."""
    d, c = lqr
    plant = make_plant("slip", d.params, SlipParams())
    sc = Scenario(theta0=0.1, t_end=0.5)
    a = simulate(c, d.params, sc, plant=plant)
    b = simulate(c, d.params, sc, plant=plant, method="solve_ivp")  # Radau (plant.ivp_method)
    assert np.all(np.isfinite(a.plant_states))
    assert np.max(np.abs(a.plant_states[:, 2] - b.plant_states[:, 2])) < 1e-5
    assert np.max(np.abs(a.plant_states[:, 0] - b.plant_states[:, 0])) < 1e-5


def test_lqr_on_dry_ground_rolls_and_balances(lqr):
    d, c = lqr
    res = simulate(c, d.params, Scenario(theta0=0.1, t_end=3.0), plant=make_plant("slip", d.params))
    m = res.metrics
    assert not m["tipped"] and m["max_abs_theta"] <= 0.1 + 1e-9
    assert m["slip_time"] == 0.0 and m["max_slip_speed"] < SLIP_SPEED_THRESHOLD
    assert abs(res.plant_states[-1, 2]) < 0.02
    ideal = simulate(c, d.params, Scenario(theta0=0.1, t_end=3.0))
    # the same controller on the two plants: close (rolling resistance and motor limit differ)
    assert np.max(np.abs(res.states[:, 2] - ideal.states[:, 2])) < 0.02


def test_lqr_on_ice_skids_and_tips(lqr):
    """The ideal-model LQR demands ~320 N from a 0.1 rad tilt; mu_s N = 53 N on ice: the wheels spin."""
    d, c = lqr
    res = simulate(c, d.params, Scenario(theta0=0.1, t_end=3.0), plant=make_plant("slip", d.params, ICE))
    m = res.metrics
    assert m["tipped"] and m["slip_time"] > 0.9 * m["time_upright"] and m["max_slip_speed"] > 3.0
    assert m["final_x_meas"] > 5 * abs(m["ground_x"])  # the encoder thinks the vehicle drove away
    assert m["final_x"] == m["ground_x"]  # final_x is the true base position


def test_batch_with_plant_factory_has_slip_metrics(lqr):
    d, c = lqr
    scs = [Scenario(theta0=th, t_end=1.0) for th in (0.0, 0.05, 0.1)]
    out = simulate_batch(c, d.params, scs, plant_factory=plant_factory("slip", ICE))
    assert out.metrics["slip_time"].shape == (3,)
    assert out.metrics["slip_time"][0] == 0.0            # nothing demanded, nothing slips
    assert out.metrics["slip_time"][2] > 0.5 and out.metrics["slip_events"][2] >= 1


def test_cli_closed_loop_slip_json(capsys):
    assert main(["simulate", "designs/lqr.toml", "--plant", "slip", "--theta0", "0.1", "--t-end", "1",
                 "--set", "friction_kinetic=0.05", "--set", "friction_static=0.0625", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["max_slip_speed"] > 1.0 and out["slip_time"] > 0.5
    assert main(["simulate", "designs/lqr.toml", "--plant", "slip", "--t-end", "1", "--theta0", "0.1",
                 "--plant-set", "friction_kinetic=0.05", "--plant-set", "friction_static=0.0625", "--json"]) == 0
    out2 = json.loads(capsys.readouterr().out)
    assert out2["slip_time"] == pytest.approx(out["slip_time"])
    assert main(["simulate", "designs/lqr.toml", "--t-end", "1", "--plant-set", "friction_kinetic=0.05"]) == 2
    assert "--plant slip" in capsys.readouterr().err


def test_cli_closed_loop_text_reports_slip(capsys):
    assert main(["simulate", "designs/lqr.toml", "--plant", "slip", "--theta0", "0.1", "--t-end", "1",
                 "--set", "friction_kinetic=0.05", "--set", "friction_static=0.0625"]) == 0
    assert "wheels slipped for" in capsys.readouterr().out
