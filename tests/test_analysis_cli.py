"""`segctrl analyze` sections and `segctrl tune-thrust` through the CLI."""

import json

import pytest

from segctrl.cli import main


def test_analyze_json_sections(capsys):
    assert main(["analyze", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    for key in ("states", "inputs", "A", "B", "open_loop_poles", "report_errata"):  # foundation keys kept
        assert key in out
    assert set(out["controllability"]) == {"F_T", "beta", "F_T+beta"}
    assert set(out["observability"]) >= {"theta", "theta+theta_dot", "x", "x+theta", "x+theta+theta_dot"}
    for entry in out["controllability"].values():
        assert isinstance(entry["rank"], int) and isinstance(entry["controllable"], bool)
        assert isinstance(entry["stabilizable"], bool)
        for m in entry["uncontrollable_modes"]:
            assert {"re", "im", "direction"} <= set(m)
    beta = out["controllability"]["beta"]
    assert beta["rank"] == 2 and beta["controllable"] is False and beta["stabilizable"] is False
    assert [m["re"] for m in beta["uncontrollable_modes"]] == [0.0, 0.0]
    for name, entry in out["observability"].items():
        assert entry["observable"] is (name.startswith("x")) and isinstance(entry["detectable"], bool)
        assert all({"re", "im", "direction"} <= set(m) for m in entry["unobservable_modes"])
    assert set(out["transfer_functions"]) == {"F_T->theta", "F_T->x", "beta->theta", "beta->x"}
    assert out["transfer_functions"]["F_T->x"]["non_minimum_phase"] is True
    assert any("beta can balance" in s and "cannot regulate speed or position" in s
               for s in out["design_implications"])
    kinds = [m["kind"] for m in out["modes"]["modes"]]
    assert kinds == ["stable", "marginal", "unstable"]


def test_analyze_text_is_readable(capsys):
    assert main(["analyze", "--set", "rider_mass=80"]) == 0
    text = capsys.readouterr().out
    for heading in ("Open-loop modes:", "Controllability", "Observability:", "Transfer functions:",
                    "Design implications:", "NON-MINIMUM PHASE"):
        assert heading in text
    assert max(len(line) for line in text.splitlines() if not line.startswith("      ")) < 400


def test_tune_thrust_cli_json(capsys):
    assert main(["tune-thrust", "--target-distance", "10", "--beta", "0.1", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["thrust"] == pytest.approx(86.0737279, abs=1e-6)
    assert out["tip_x"] == pytest.approx(10.0, abs=1e-8) and out["tip_time"] == pytest.approx(4.302, abs=1e-3)
    assert out["equilibrium_thrust"] == pytest.approx(86.07294243, abs=1e-8)
    assert out["precision"]["dx_dF_m_per_N"] < -1000


def test_tune_thrust_text_and_bad_input(capsys):
    assert main(["tune-thrust", "--target-distance", "3", "--beta", "0.1", "--model", "nonlinear",
                 "--side", "forward"]) == 0
    assert "tips forward" in capsys.readouterr().out
    assert main(["tune-thrust", "--target-distance", "-3", "--beta", "0.1"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "target_distance" in err and "Traceback" not in err
    assert main(["tune-thrust", "--target-distance", "3", "--beta", "abc"]) == 2
    assert "--beta" in capsys.readouterr().err
