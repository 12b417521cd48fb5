"""An MPC on a linear estimator runs batched (EstimatedPolicy) and decides as when stepped run by run."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from segctrl.controllers.registry import controller_from_design
from segctrl.design import load_design
from segctrl.estimation import with_estimator
from segctrl.estimation.batch import EstimatedPolicy
from segctrl.estimation.loop import OutputFeedback
from segctrl.simulate.closedloop import is_batched, simulate_batch
from segctrl.simulate.named_scenarios import named_scenarios

pytest.importorskip("osqp")
ROOT = Path(__file__).resolve().parents[1]


def test_linear_mpc_on_kalman_batched_equals_stepped(monkeypatch):
    d = load_design(ROOT / "designs" / "mpc_linear.toml")
    loop = with_estimator(controller_from_design(d), "kalman", plant=d.params)
    assert loop.linear_form() is None and isinstance(loop.batch_policy(), EstimatedPolicy) and is_batched(loop)
    # an actuator weaker than the controller's own limit, as in the campaigns (battery sag): the estimator
    # is told the input the actuator applied, in both paths
    sc = named_scenarios()["tilt"].replace(t_end=1.5, limits={"thrust_max": 150.0})
    batched = simulate_batch(loop, d.params, sc, keep_trajectories=True)
    assert batched.engine == "batch"
    monkeypatch.setattr(OutputFeedback, "batch_policy", lambda self: None)
    stepped = simulate_batch(loop, d.params, sc, keep_trajectories=True)
    assert stepped.engine == "step"
    np.testing.assert_allclose(batched.inputs, stepped.inputs, atol=1e-6, equal_nan=True)
    np.testing.assert_allclose(batched.states, stepped.states, atol=1e-9, equal_nan=True)


def test_an_ekf_loop_has_no_batch_policy():
    d = load_design(ROOT / "designs" / "mpc_linear.toml")
    loop = with_estimator(controller_from_design(d), "ekf", plant=d.params)
    assert loop.batch_policy() is None


def test_a_linear_loop_on_kalman_stepped_equals_its_joined_form_under_a_weak_actuator(monkeypatch):
    """The estimator predicts with the input the actuator applied (here 150 N, under the controller's
    400 N), stepped (the engine tells the loop) as in the joined linear form (its anti-windup term)."""
    from segctrl.estimation.settings import loop_from_design

    d = load_design(ROOT / "designs" / "lqg.toml")
    loop = loop_from_design(d, None)
    sc = named_scenarios()["tilt"].replace(t_end=3.0, theta0=0.1, limits={"thrust_max": 150.0})
    joined = simulate_batch(loop, d.params, sc, keep_trajectories=True, engine="numpy")
    assert np.nanmax(np.abs(joined.inputs[..., 0])) == 150.0 and not joined.metrics["tipped"][0], \
        "the weak actuator saturates, and the loop recovers"
    monkeypatch.setattr(OutputFeedback, "linear_form", lambda self: None)
    monkeypatch.setattr(OutputFeedback, "batch_policy", lambda self: None)
    stepped = simulate_batch(loop, d.params, sc, keep_trajectories=True)
    assert stepped.engine == "step"
    np.testing.assert_allclose(stepped.inputs, joined.inputs, atol=1e-6, equal_nan=True)
    np.testing.assert_allclose(stepped.states, joined.states, atol=1e-9, equal_nan=True)
