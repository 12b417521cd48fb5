"""MATLAB export: the .mat file round-trips through scipy.io.loadmat to the same matrices; the .m script names them."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.io import loadmat

from segctrl.cli import main
from segctrl.controllers.common import sampled_closed_loop_matrix
from segctrl.controllers.registry import controller_from_design
from segctrl.design import load_design
from segctrl.linearization import upright_closed_form


@pytest.mark.parametrize("design", ["lqr", "pid_cascade", "pid_beta", "open_loop"])
def test_mat_round_trip(design, tmp_path, capsys):
    assert main(["export", design, "--target", "matlab", "--out", str(tmp_path), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    d = load_design(design)
    ctrl = controller_from_design(d)
    form = ctrl.linear_form()
    S = loadmat(tmp_path / f"{info['name']}.mat")
    for key in ("Ac", "Bc", "Cc", "Dc", "Aw"):
        np.testing.assert_array_equal(S[key], getattr(form, key), err_msg=key)
        assert S[key].shape == getattr(form, key).shape
    for key in ("u0", "bz", "z0"):
        np.testing.assert_array_equal(S[key].reshape(-1), getattr(form, key), err_msg=key)
    assert S["dt"].item() == form.dt
    plant = upright_closed_form(d.params)
    np.testing.assert_array_equal(S["plant_A"], plant.A)
    np.testing.assert_array_equal(S["plant_B"], plant.B)
    np.testing.assert_array_equal(S["plant_Ad"], plant.discretize(form.dt).A)
    poles = np.linalg.eigvals(sampled_closed_loop_matrix(plant.discretize(form.dt), form))
    np.testing.assert_allclose(np.sort_complex(S["closed_loop_poles"].reshape(-1)), np.sort_complex(poles))
    lim = S["limits"][0, 0]
    assert lim["thrust_max"].item() == ctrl.limits_.thrust_max and lim["beta_max"].item() == ctrl.limits_.beta_max
    par = S["parameters"][0, 0]
    for k, v in d.params.to_dict().items():
        assert par[k].item() == v
    assert [str(s[0]) for s in S["state_names"].reshape(-1)] == ["x", "x_dot", "theta", "theta_dot"]
    script = (tmp_path / f"{info['name']}_closed_loop.m").read_text()
    for text in (f"load('{info['name']}.mat')", "ss(S.Ac, S.Bc, S.Cc, S.Dc, S.dt", "c2d(P, S.dt, 'zoh')",
                 "feedback(Pd, K(:, 1:4), +1)", "pole(CL)"):
        assert text in script


def test_gains_struct(tmp_path):
    assert main(["export", "lqr", "--target", "matlab", "--out", str(tmp_path)]) == 0
    S = loadmat(tmp_path / "lqr.mat")
    K = controller_from_design(load_design("lqr")).summary()["gains"]["K"]
    np.testing.assert_array_equal(np.atleast_2d(S["gains"][0, 0]["k"]), np.atleast_2d(K))


@pytest.mark.parametrize("design", ["lqg", "complementary"])
def test_loop_on_sensors_mat_round_trip_and_poles(design, tmp_path, capsys):
    """The loop on the estimator: its form on the sensor vector, the linearized sensors, and the closed loop's poles
    equal to ``segctrl design --json`` and to the loop closed in python-control as the .m script closes it."""
    import control

    from segctrl.estimation.settings import loop_from_design

    assert main(["export", design, "--target", "matlab", "--out", str(tmp_path), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    S = loadmat(tmp_path / f"{info['name']}.mat")
    d = load_design(design)
    loop = loop_from_design(d)
    form = loop.linear_form()
    for key in ("Ac", "Bc", "Cc", "Dc", "Aw"):
        np.testing.assert_array_equal(S[key], getattr(form, key), err_msg=key)
    assert str(S["measurement"][0]) == "sensors"
    assert [str(s[0]) for s in S["controller_inputs"].reshape(-1)] == ["encoder", "gyro", "accel_t", "accel_n",
                                                                       "speed_command"]
    plant = upright_closed_form(d.params)
    C, D, _ = loop.sensors().linear_output(plant, d.params.gravity, theta_star=-float(loop.estimator.beta))
    np.testing.assert_array_equal(S["sensor_C"], C)
    np.testing.assert_array_equal(S["sensor_D"], D)
    stored = np.sort_complex(S["closed_loop_poles"].reshape(-1))
    assert main(["design", design, "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    of_poles = rep["output_feedback"]["closed_loop_poles"]
    designed = np.sort_complex(np.array([complex(p["re"], p["im"]) for p in of_poles]))
    np.testing.assert_allclose(stored, designed, atol=1e-12)
    # as the .m script: the sampled plant with the last input as two more states, closed through K(:, 1:4)
    Pd = plant.discretize(form.dt)
    Pa = control.ss(np.block([[Pd.A, np.zeros((4, 2))], [np.zeros((2, 6))]]), np.vstack((Pd.B, np.eye(2))),
                    np.hstack((S["sensor_C"], S["sensor_D"])), np.zeros((4, 2)), form.dt)
    K = control.ss(S["Ac"], S["Bc"], S["Cc"], S["Dc"], S["dt"].item())
    CL = control.feedback(Pa, K[:, :4], sign=+1)
    np.testing.assert_allclose(np.sort_complex(control.poles(CL)), stored, atol=1e-8)
    script = (tmp_path / f"{info['name']}_closed_loop.m").read_text()
    assert "[S.sensor_C, S.sensor_D]" in script and "feedback(Pa, K(:, 1:4), +1)" in script
