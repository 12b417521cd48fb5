"""The [controller] design table, the registry and `segctrl design`."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from segctrl.controllers.registry import CONTROLLER_TYPES, controller_class, controller_from_design
from segctrl.design import load_design, parse_design
from segctrl.errors import ControllerError, DesignError

ROOT = Path(__file__).resolve().parents[1]
DESIGNS = sorted(p for p in (ROOT / "designs").glob("*.toml")
                 if "controller" in load_design(p).sections
                 and load_design(p).section("controller").type in CONTROLLER_TYPES)


def test_registry_classes_have_the_protocol():
    from segctrl.controllers.base import Controller

    for kind in CONTROLLER_TYPES:
        cls = controller_class(kind)
        assert issubclass(cls, Controller) and cls.name == kind


@pytest.mark.parametrize("path", DESIGNS, ids=[p.stem for p in DESIGNS])
def test_every_design_builds(path):
    d = load_design(path)
    ctrl = controller_from_design(d)
    assert ctrl.name == d.section("controller").type


def test_open_loop_design_is_the_reports_setting():
    ctrl = controller_from_design(load_design(ROOT / "designs" / "open_loop.toml"))
    np.testing.assert_array_equal(ctrl.step(np.zeros(4), 0.0), [86.07374, 0.1])


def test_lqr_design_matches_class():
    from segctrl.controllers.lq import LQR

    ctrl = controller_from_design(load_design(ROOT / "designs" / "lqr.toml"))
    np.testing.assert_allclose(ctrl.K_, LQR(max_state=[1, 1, 0.1, 0.5], max_input=[100]).K_)


def test_design_uses_the_files_transporter():
    d = parse_design('[transporter]\nrider_mass = 100\n[controller]\ntype = "lqr"\n', "heavy.toml")
    from segctrl.controllers.lq import LQR
    from segctrl.params import TransporterParams

    np.testing.assert_allclose(controller_from_design(d).K_, LQR(TransporterParams(rider_mass=100)).K_)


@pytest.mark.parametrize("text,match", [
    ('[controller]\ninputs = "F_T"', r"\[controller\] type: missing"),
    ('[controller]\ntype = "lqrr"', r"unknown controller type 'lqrr' \(did you mean 'lqr'\?\)"),
    ('[controller]\ntype = 3', "unknown controller type 3"),
    ('[controller]\ntype = "lqr"\nQQ = [1, 1, 1, 1]', r"QQ: unknown key \(did you mean 'Q'\?\)"),
    ('[controller]\ntype = "lqr"\ninputs = 3', r"inputs = 3: must be one of F_T, beta, F_T\+beta"),
    ('[controller]\ntype = "lqr"\ndt = "x"', r"dt = 'x': expected a number in \(0, 1\] s"),
    ('[controller]\ntype = "lqr"\nQ = [[1, 2], [1]]', r"Q: rows of a matrix"),
    ('[controller]\ntype = "lqr"\nQ = "diag"', r"Q: expected a number"),
    ('[controller]\ntype = "lqr"\ndiscrete = 1', r"discrete = 1: expected true or false"),
    ('[controller]\ntype = "lqr"\n[controller.limits]\nthrust_mx = 3', r"did you mean 'thrust_max'"),
    ('[controller]\ntype = "lqr"\n[controller.limits]\nthrust_max = -3', r"limits.thrust_max = -3 N: must be > 0 N"),
])
def test_bad_controller_table(text, match):
    with pytest.raises(ControllerError, match=match) as info:
        parse_design(text, "bad.toml")
    assert isinstance(info.value, DesignError) and "bad.toml" in str(info.value)


@pytest.mark.parametrize("text,match", [
    ('[controller]\ntype = "lqr"\ninputs = "beta"', r"bad\.toml: \[controller\] inputs = 'beta'.*F_T"),
    ('[controller]\ntype = "lqr"\nQ = [1, -1, 1, 1]\nR = [1e-4]', r"bad\.toml: \[controller\] Q is not positive"),
    ('[controller]\ntype = "lqr"\nQ = [1, 1, 1, 1]\nR = 0.0', r"R is not positive definite"),
])
def test_bad_values_fail_at_build_naming_file_and_field(text, match):
    d = parse_design(text, "bad.toml")
    with pytest.raises(ControllerError, match=match):
        controller_from_design(d)


def test_no_controller_table():
    with pytest.raises(ControllerError, match=r"no \[controller\] table.*lqr"):
        controller_from_design(load_design(None))


def test_cli_design_json(capsys):
    from segctrl.cli import main

    assert main(["design", str(ROOT / "designs" / "lqr.toml"), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["controller"] == "lqr" and out["stable"] is True
    assert len(out["gains"]["K"][0]) == 4
    poles = [complex(p["re"], p["im"]) for p in out["closed_loop_poles"]]
    assert len(poles) == 4 and max(abs(p) for p in poles) < 1
    from segctrl.controllers.lq import LQR

    np.testing.assert_allclose(sorted(np.abs(poles)), sorted(np.abs(LQR().poles_)), rtol=1e-9)


def test_cli_design_text(capsys):
    from segctrl.cli import main

    assert main(["design", str(ROOT / "designs" / "pid_beta.toml")]) == 0
    out = capsys.readouterr().out
    assert "closed-loop poles" in out and "x and x_dot not fed back" in out and "margins at plant input beta" in out


def test_cli_design_errors(tmp_path, capsys):
    from segctrl.cli import main

    bad = tmp_path / "bad.toml"
    bad.write_text('[controller]\ntype = "lqr"\ninputs = "beta"\n')
    assert main(["design", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert len(err.strip().splitlines()) == 1 and "F_T" in err
