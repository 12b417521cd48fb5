"""``segctrl recovery``: JSON keys, the text table, one-line errors (exit 2); the MPC tools' wrappers."""

from __future__ import annotations

import json

import pytest

from segctrl.cli import main


def _json(capsys, *argv):
    assert main(["recovery", *argv, "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def test_tilt_json_keys_and_values(capsys):
    d = _json(capsys, "lqr", "--steps", "10")
    assert {"kind", "max_recovered", "first_failure", "criterion", "probes"} <= d.keys()
    assert d["kind"] == "tilt" and d["monotone"] is True
    c = d["criterion"]
    assert (c["time"], c["theta_band"], c["rate_band"]) == (4.0, 0.05, 0.2)
    assert c["speed_max"] == pytest.approx(20 / 3.6) and "push_duration" not in c
    probes = d["probes"]
    assert all({"value", "recovered", "tipped"} <= p.keys() for p in probes)
    values = [p["value"] for p in probes]
    assert values == sorted(values) and values[0] == 0.0
    # the definition: every probe up to max_recovered recovered, first_failure did not
    assert all(p["recovered"] for p in probes if p["value"] <= d["max_recovered"])
    assert not next(p for p in probes if p["value"] == d["first_failure"])["recovered"]
    assert d["max_recovered"] < d["first_failure"] <= d["bound"] * 1.1 + 1e-12


def test_push_json_carries_the_push(capsys):
    d = _json(capsys, "lqr", "--kind", "push", "--steps", "8", "--push-duration", "0.3", "--push-time", "0.5")
    assert d["kind"] == "push" and d["criterion"]["push_duration"] == 0.3 and d["criterion"]["push_time"] == 0.5
    assert d["criterion"]["t_end"] == pytest.approx(0.5 + 0.3 + 4.0 + 1.0)
    assert d["probes"][-1]["value"] == 2000.0 and d["bound"] is None


def test_criterion_options_change_the_verdict(capsys):
    loose = _json(capsys, "lqr", "--steps", "10", "--theta-band", "0.2", "--rate-band", "1.0")
    strict = _json(capsys, "lqr", "--steps", "10", "--theta-band", "0.001")
    assert strict["max_recovered"] < loose["max_recovered"]


def test_text_output_is_one_table(capsys):
    assert main(["recovery", "lqr", "--steps", "4"]) == 0
    out = capsys.readouterr().out
    assert "largest recovered:" in out and "first failure:" in out and "dynamic tilt bound" in out
    assert "value (rad)" in out and "recovered" in out


@pytest.mark.parametrize("argv, fragment", [
    (["recovery", "lqr", "--time", "-1"], "time = -1.0 s: must be a finite number > 0"),
    (["recovery", "lqr", "--kind", "spin"], "invalid choice"),
    (["recovery", "no_such_design"], "no_such_design"),
    (["recovery", "lqr", "--steps", "0"], "steps"),
])
def test_errors_are_one_line_exit_2(capsys, argv, fragment):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert fragment in err and len(err.splitlines()) == 1 and err.startswith("segctrl")


def test_is_recovered_and_max_recoverable_theta0_use_the_one_definition(params):
    from segctrl.controllers.lq import LQR
    from segctrl.recovery import RecoveryCriterion, evaluate, is_recovered, max_recoverable_theta0

    lqr = LQR(params)
    for theta0 in (0.2, 0.38, 0.4):
        assert is_recovered(lqr, params, theta0) == evaluate(lqr, params, "tilt", [theta0])[0].recovered
    res = max_recoverable_theta0(lqr, params, lo=0.2, hi=0.5, tolerance=4e-3)
    assert res.monotone and 0 < res.tolerance < 4e-3
    assert res.first_failure == pytest.approx(res.theta0_max + res.tolerance)
    assert is_recovered(lqr, params, res.theta0_max) and not is_recovered(lqr, params, res.first_failure)
    assert is_recovered(lqr, params, 0.2, criterion=RecoveryCriterion()) == is_recovered(lqr, params, 0.2)
    for removed in ("substep", "t_end", "theta_tol", "rate_tol"):  # the old aliases are gone, not ignored
        with pytest.raises(TypeError, match=removed):
            is_recovered(lqr, params, 0.2, **{removed: 1.0})
    for removed in ("substep", "t_end"):
        with pytest.raises(TypeError, match=removed):
            max_recoverable_theta0(lqr, params, **{removed: 1.0})


def test_plant_slip_runs_the_slip_plant(capsys):
    """--plant slip probes the slip plant: its first failure tips there and recovers on the ideal plant."""
    from segctrl.controllers.registry import controller_from_design
    from segctrl.design import load_design
    from segctrl.plant.registry import plant_from_design
    from segctrl.recovery import RecoveryCriterion
    from segctrl.simulate.closedloop import simulate

    slip = _json(capsys, "lqr", "--steps", "10", "--plant", "slip")
    ideal = _json(capsys, "lqr", "--steps", "10")
    assert (slip["plant"], ideal["plant"]) == ("slip", "ideal")
    fail = slip["first_failure"]
    assert fail < ideal["max_recovered"]  # the wheels slip before the ideal plant's limit
    design = load_design("lqr")
    ctrl = controller_from_design(design)
    scenario = RecoveryCriterion().scenario("tilt", fail)
    on_slip = simulate(ctrl, design.params, scenario, plant=plant_from_design(design, "slip"))
    ctrl.reset()
    on_ideal = simulate(ctrl, design.params, scenario)
    assert on_slip.metrics["tipped"] and not on_ideal.metrics["tipped"]


def test_push_options_with_a_tilt_are_warned_about(capsys):
    assert main(["recovery", "lqr", "--steps", "4", "--push-max", "500", "--json"]) == 0
    cap = capsys.readouterr()
    d = json.loads(cap.out)
    line = "warning: --push-max set the push probes; ignored with --kind tilt"
    assert cap.err.strip() == line and d["warnings"] == [line]
    assert main(["recovery", "lqr", "--kind", "push", "--steps", "4", "--push-max", "500", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["warnings"] == [] and d["probes"][-1]["value"] == 500.0
