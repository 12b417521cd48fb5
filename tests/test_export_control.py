"""python-control interop: LinearModel.to_control and Controller.to_control close the same loop as `segctrl design`."""

from __future__ import annotations

import numpy as np
import pytest

control = pytest.importorskip("control")

from segctrl.controllers.registry import controller_from_design  # noqa: E402
from segctrl.design import load_design  # noqa: E402
from segctrl.design_analysis import analyze_design  # noqa: E402
from segctrl.errors import ControllerError  # noqa: E402
from segctrl.linearization import upright_closed_form  # noqa: E402

LINEAR_DESIGNS = ["lqr", "lqi_speed", "pid_beta", "pid_cascade", "pole_placement", "robust", "open_loop"]


def match_poles(a: np.ndarray, b: np.ndarray) -> float:
    """Largest distance after pairing each pole of a with its nearest unused pole of b."""
    assert len(a) == len(b)
    left = list(b)
    worst = 0.0
    for p in a:
        j = int(np.argmin([abs(p - q) for q in left]))
        worst = max(worst, abs(p - left.pop(j)))
    return worst


def test_linear_model_names():
    sys = upright_closed_form().to_control()
    assert sys.state_labels == ["x", "x_dot", "theta", "theta_dot"]
    assert sys.input_labels == ["F_T", "beta"]
    assert sys.output_labels == ["x", "x_dot", "theta", "theta_dot"]
    assert sys.dt == 0
    disc = upright_closed_form().discretize(0.01).to_control("plant")
    assert disc.dt == 0.01 and disc.name == "plant"


def test_controller_names_and_matrices():
    ctrl = controller_from_design(load_design("pid_cascade"))
    form = ctrl.linear_form()
    sys = ctrl.to_control()
    assert sys.input_labels == ["x", "x_dot", "theta", "theta_dot", "speed_command"]
    assert sys.output_labels == ["F_T", "beta"]
    assert sys.dt == form.dt
    for mine, theirs in ((form.Ac, sys.A), (form.Bc, sys.B), (form.Cc, sys.C), (form.Dc, sys.D)):
        np.testing.assert_array_equal(mine, theirs)


@pytest.mark.parametrize("name", LINEAR_DESIGNS)
def test_closed_loop_poles_match_design(name):
    design = load_design(name)
    ctrl = controller_from_design(design)
    plant = upright_closed_form(design.params).discretize(ctrl.dt).to_control("plant")
    loop = control.interconnect([plant, ctrl.to_control()], inplist=["speed_command"],
                                outlist=["x", "x_dot", "theta", "theta_dot"])
    ours = np.array([complex(p["re"], p["im"]) for p in analyze_design(design).to_json()["closed_loop_poles"]])
    theirs = np.linalg.eigvals(loop.A)
    assert match_poles(theirs, ours) < 1e-9


def test_mpc_has_no_state_space():
    ctrl = controller_from_design(load_design("mpc_linear"))
    with pytest.raises(ControllerError, match="not linear"):
        ctrl.to_control()
