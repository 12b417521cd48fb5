"""On the slip plant the speed metrics use the true ground speed, not the wheel encoder's reading."""

from __future__ import annotations

import numpy as np
import pytest

from segctrl.controllers.lq import LQR
from segctrl.params import TransporterParams
from segctrl.plant import SlipParams, SlipPlant
from segctrl.simulate import Push, Scenario, simulate


@pytest.mark.parametrize("method", ["rk4", "solve_ivp"])
def test_speed_error_is_the_rms_of_the_true_speed_error(method):
    p = TransporterParams()
    # ice: the wheel skids under the push, so the encoder and the ground disagree
    plant = SlipPlant(p, SlipParams(friction_static=0.0625, friction_kinetic=0.05))
    sc = Scenario(t_end=3.0, theta0=0.05, pushes=(Push(300.0, 0.3, 0.5),), speed_command=0.5)
    res = simulate(LQR(p), p, sc, plant=plant, method=method)
    applied = slice(0, len(res.t) - 1)
    true_err = np.sqrt(np.mean((res.states[applied, 1] - res.reference[applied]) ** 2))
    meas_err = np.sqrt(np.mean((res.measurements[applied, 1] - res.reference[applied]) ** 2))
    assert res.metrics["speed_error"] == pytest.approx(true_err, rel=1e-9)
    assert abs(true_err - meas_err) > 1e-3  # the two differ here: the test can tell them apart
