"""`segctrl design` / `segctrl simulate` with the MPC designs, and the [controller] table of an MPC."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from controller_cases import assert_within_limits

from segctrl.cli import main
from segctrl.controllers.registry import controller_from_design
from segctrl.design import load_design, parse_design
from segctrl.errors import ControllerError, DesignError

ROOT = Path(__file__).resolve().parents[1]
DESIGNS = {"mpc_linear": ROOT / "designs" / "mpc_linear.toml", "mpc_nonlinear": ROOT / "designs" / "mpc_nonlinear.toml"}


@pytest.mark.parametrize("kind", list(DESIGNS))
def test_design_json_reports_local_poles_solve_time_and_fallbacks(kind, capsys):
    assert main(["design", str(DESIGNS[kind]), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["controller"] == kind and out["stable"] is True
    assert out["solve_time_median_ms"] > 0 and out["fallbacks"] == 0
    assert out["closed_loop_poles"] and out["closed_loop_poles_abs_max"] < 1.0
    assert out["gains"]["K_fallback"]


def _record_steps(monkeypatch, kind: str) -> list[np.ndarray]:
    """Record every output of the design's controller class's own ``step`` (the engine clips what it records)."""
    from segctrl.controllers.registry import controller_class

    cls = controller_class(kind)
    real = cls.step
    own: list[np.ndarray] = []

    def step(self, *args, **kwargs):
        u = real(self, *args, **kwargs)
        own.append(np.array(u, dtype=float, copy=True))
        return u

    monkeypatch.setattr(cls, "step", step)
    return own


@pytest.mark.parametrize("kind", list(DESIGNS))
def test_simulate_json_adds_solve_time_and_fallbacks(kind, capsys, monkeypatch):
    own = _record_steps(monkeypatch, kind)
    args = ["simulate", str(DESIGNS[kind]), "--theta0", "0.15", "--t-end", "4", "--push", "200,0.2,2", "--json"]
    assert main(args) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["controller"] == kind and out["tipped"] is False
    limits = controller_from_design(load_design(DESIGNS[kind])).limits_
    assert limits.thrust_max == 400.0
    assert len(own) == 201  # 200 samples in 4 s and the command at t_end
    assert_within_limits(own, limits)  # what the MPC asked for, not the engine's clipped record
    # the JSON's peak thrust is the controller's own: nothing above 400 N was clipped away
    assert out["peak_thrust"] == pytest.approx(np.abs(np.array(own)[:-1, 0]).max(), rel=1e-9)
    assert out["solve_time_median_ms"] > 0 and out["fallbacks"] == 0


def test_design_file_settings_reach_the_controller():
    ctrl = controller_from_design(load_design(DESIGNS["mpc_linear"]))
    assert ctrl.settings.horizon == 50 and isinstance(ctrl.settings.horizon, int)
    assert ctrl.dt == 0.02 and ctrl.limits_.thrust_rate_max == 10000.0
    d = parse_design('[controller]\ntype = "mpc_linear"\ninputs = "F_T"\nmax_state = [1, 1, 0.1, 0.5]\n'
                     'max_input = [400]\n', "bryson.toml")
    ctrl = controller_from_design(d)
    assert ctrl.model_.Q[2, 2] == pytest.approx(100.0) and ctrl.model_.R[0, 0] == pytest.approx(1 / 400**2)


@pytest.mark.parametrize(("text", "match"), [
    ('type = "mpc_linear"\nhorizon = 0',
     r"bad\.toml: \[controller\]: horizon = 0 samples: must be in \[1, 1000\] samples"),
    ('type = "mpc_linear"\nhorizon = 2.5', r"horizon = 2.5 samples: must be an integer in \[1, 1000\] samples"),
    ('type = "mpc_nonlinear"\nR = [1e-5, -1]', r"R = .*positive definite"),
    ('type = "mpc_linear"\n[controller.limits]\nbeta_max = 2.0', r"limits.beta_max = 2.0 rad: must be in \(0, pi/2\)"),
    ('type = "mpc_linear"\nhorizn = 5', r"horizn: unknown key \(did you mean 'horizon'\?\)"),
    ('type = "mpc_nonlinear"\nsolver = "osqp"', r"solver = 'osqp'"),
])
def test_bad_mpc_table(text, match):
    with pytest.raises((ControllerError, DesignError), match=match):
        controller_from_design(parse_design("[controller]\n" + text + "\n", "bad.toml"))


def test_bad_mpc_design_on_the_command_line_is_one_line_exit_2(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text('[controller]\ntype = "mpc_linear"\nQ = [1, -1, 1, 1]\n')
    assert main(["simulate", str(bad), "--json"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "positive semidefinite" in err and "Traceback" not in err


def test_text_output_names_solver_statistics(capsys):
    assert main(["design", str(DESIGNS["mpc_linear"])]) == 0
    assert "local closed-loop poles" in capsys.readouterr().out
    assert main(["simulate", str(DESIGNS["mpc_linear"]), "--theta0", "0.1", "--t-end", "2"]) == 0
    out = capsys.readouterr().out
    assert "upright for 2.00 s" in out and "0 fallbacks to the LQR input" in out
