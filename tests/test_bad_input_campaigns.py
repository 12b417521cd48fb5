"""Bad input to the Monte Carlo, sweep and recovery commands: refused in one line, or a warning.

Each CLI case runs in-process in a fresh folder (tiny campaigns: 4-6 samples of a few seconds)
and checks the exit code, the stderr lines and, for refusals, that no store was written.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from segctrl.cli import main
from segctrl.design import parse_design
from segctrl.errors import ParameterError
from segctrl.robustness.uncertainty import UncertaintySpec
from segctrl.sweep import parse_axis, run_sweep

TINY = """
name = "tiny"
[controller]
type = "lqr"
inputs = "F_T"
discrete = true
dt = 0.01
max_state = [1.0, 1.0, 0.1, 0.5]
max_input = [100.0]

[uncertainty]
rider_mass = { dist = "uniform", low = 41.5, high = 111.5 }
theta0 = { dist = "uniform", low = -0.1, high = 0.1 }

[montecarlo]
samples = 4
seed = 5
t_end = 6.5
controllers = ["design"]
"""

#: The same campaign with nothing that moves a run off its equilibrium.
STILL = TINY.replace('name = "tiny"', 'name = "still"').replace(
    'theta0 = { dist = "uniform", low = -0.1, high = 0.1 }\n', "noise_theta = 0.002\n")


@pytest.fixture
def folder(tmp_path, monkeypatch):
    """A fresh working folder holding tiny.toml and still.toml."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "tiny.toml").write_text(TINY)
    (tmp_path / "still.toml").write_text(STILL)
    return tmp_path


def _run(capsys, *argv: str) -> tuple[int, str, list[str]]:
    rc = main(list(argv))
    cap = capsys.readouterr()
    assert "Traceback" not in cap.err, cap.err
    return rc, cap.out, [line for line in cap.err.splitlines() if line]


def _refused(capsys, argv: list[str], *fragments: str) -> str:
    rc, _, err = _run(capsys, *argv)
    assert rc == 2, err
    assert len(err) == 1 and err[0].startswith("segctrl: error: "), err
    for frag in fragments:
        assert frag in err[0], f"{frag!r} not in {err[0]}"
    return err[0]


def _stores(root: Path) -> list[str]:
    return sorted(p.name for p in root.glob("*.sqlite"))


# ----------------------------------------------------------------------------- --controllers / --estimator
@pytest.mark.parametrize("argv, fragments", [
    (["--controllers", ""], ["--controllers ''", "no controller"]),
    (["--controllers", " , "], ["--controllers ' , '", "no controller"]),
    (["--estimator", ""], ["--estimator ''", "no estimator"]),
    (["--controllers", "lqr+kalmn"], ["lqr+kalmn", "'kalmn' is no estimator", "did you mean 'kalman'",
                                      "--controllers lqr --estimator kalman"]),
    (["--controllers", "lqr+none"], ["lqr+none", "without '+none'"]),
    (["--controllers", "lqr+kalman", "--estimator", "none"], ["lqr+kalman", "--controllers lqr --estimator none"]),
    (["--plot", "x.png"], ["--plot x.png", "--rerun IDX"]),
    (["--rerun", "1", "--estimator", "kalman"], ["--estimator kalman", "--controllers lqr+kalman"]),
    (["--rerun", "1", "--workers", "2", "--resume"], ["--rerun 1", "--resume, --workers"]),
])
def test_montecarlo_names_refused(folder, capsys, argv, fragments):
    _refused(capsys, ["montecarlo", "tiny.toml", *argv], *fragments)
    assert _stores(folder) == []


def test_joined_label_is_the_campaign_on_that_estimator(folder, capsys):
    """``--controllers lqr+kalman`` (what the summaries print) runs what ``--controllers lqr --estimator
    kalman`` runs, under the same label, with the same results."""
    out = []
    for i, extra in enumerate((["--controllers", "lqr+kalman"], ["--controllers", "lqr", "--estimator", "kalman"],
                               ["--controllers", "lqr", "--estimators", "kalman"])):
        rc, stdout, err = _run(capsys, "montecarlo", "tiny.toml", "--store", f"s{i}.sqlite", "--json", *extra)
        assert rc == 0, err
        out.append(json.loads(stdout)["controllers"])
    assert list(out[0]) == list(out[1]) == list(out[2]) == ["lqr+kalman"]
    for key in ("ok_fraction", "percentiles"):
        assert out[0]["lqr+kalman"][key] == out[1]["lqr+kalman"][key] == out[2]["lqr+kalman"][key]


# ----------------------------------------------------------------------------- stores
def test_default_stores_do_not_collide_and_are_announced(folder, capsys):
    """Two campaigns on one design without --store (the README's order) each get their own store,
    named on stderr; the same command again finds its own (nothing recomputed)."""
    rc, _, err = _run(capsys, "montecarlo", "tiny.toml", "--controllers", "design,open_loop")
    assert rc == 0, err
    first = [line for line in err if line.startswith("segctrl: store '")]
    assert len(first) == 1 and _stores(folder) == [first[0].split("'")[1]]
    rc, _, err = _run(capsys, "montecarlo", "tiny.toml", "--controllers", "type:open_loop")
    assert rc == 0, err  # before: "already exists and its campaign differs in controller ..."
    assert len(_stores(folder)) == 2
    rc, out, err = _run(capsys, "montecarlo", "tiny.toml", "--controllers", "design,open_loop")
    assert rc == 0 and "ran 0 runs" in out and "the stored result" in out, (out, err)
    assert len(_stores(folder)) == 2
    rc, out, err = _run(capsys, "montecarlo", "tiny.toml", "--store", "named.sqlite")
    assert rc == 0 and not any(line.startswith("segctrl: store") for line in err), err


def test_resume_without_samples_continues_the_stored_count(folder, capsys):
    rc, _, err = _run(capsys, "montecarlo", "tiny.toml", "--samples", "6", "--store", "s.sqlite", "--workers", "2")
    assert rc == 0
    assert any(line.startswith("warning: --workers 2 is ignored with --executor serial") for line in err), err
    rc, out, err = _run(capsys, "montecarlo", "tiny.toml", "--store", "s.sqlite", "--resume", "--json")
    assert rc == 0, err
    d = json.loads(out)
    assert d["samples"] == 6 and d["ran"] == 0 and d["controllers"]["lqr"]["samples"] == 6  # not [montecarlo]'s 4
    assert any("continuing the 6 samples of store 's.sqlite'" in line for line in err), err
    rc, out, err = _run(capsys, "montecarlo", "tiny.toml", "--store", "s.sqlite", "--resume", "--samples", "3",
                        "--json")
    assert rc == 0 and json.loads(out)["samples"] == 3
    said = [w for w in json.loads(out)["warnings"] if "first 3 of the 6 samples" in w]
    assert said and said[0] in err


# ----------------------------------------------------------------------------- a campaign that cannot fail
def test_undisturbed_campaign_warns(folder, capsys):
    rc, out, err = _run(capsys, "montecarlo", "still.toml", "--store", "s.sqlite", "--json")
    assert rc == 0, err
    said = [w for w in json.loads(out)["warnings"] if w.startswith("warning: every sample starts at rest")]
    assert len(said) == 1 and said[0] in err
    rc, out, err = _run(capsys, "montecarlo", "tiny.toml", "--store", "t.sqlite", "--json")
    assert rc == 0 and not [w for w in json.loads(out)["warnings"] if "starts at rest" in w]


@pytest.mark.parametrize("extra, still", [
    ("", True),
    ("[scenario]\nslope = 0.02\n", False),
    ("[scenario]\nspeed_command = [[1.0, 2.0]]\n", False),
    ("[scenario]\nspeed_command = 1.5\nx_dot0 = 1.5\n", True),  # cruising: at rest in its own frame
    ("[scenario]\npushes = [[50.0, 0.2, 1.0]]\n", False),
])
def test_undisturbed_reads_scenario(extra, still):
    from segctrl.robustness.campaign import base_scenario, undisturbed

    design = parse_design(STILL + extra)
    spec = design.section("uncertainty") or UncertaintySpec()
    assert undisturbed(spec, base_scenario(design, 6.5)) is still


def test_undisturbed_reads_uncertainty():
    from segctrl.robustness.campaign import base_scenario, undisturbed

    for key in ("x_dot0 = 0.3", "speed_command = { dist = \"uniform\", low = 0.0, high = 1.0 }",
                "pushes = 1\npush_force = 40.0\npush_duration = 0.2\npush_time = 1.0", "gyro_bias = 0.01"):
        design = parse_design(STILL.replace("noise_theta = 0.002", key))
        assert not undisturbed(design.section("uncertainty"), base_scenario(design, 6.5)), key


# ----------------------------------------------------------------------------- sweeps
@pytest.mark.parametrize("text, fragments", [
    ("0:150:1", ["'0:150:1'", "drops HI = 150", "0:150:151"]),
    ("0:1:0.1", ["not a step", "0:1:11"]),
    ("5:5:3", ["repeats one value 3 times"]),
    ("0:150", ["expected LO:HI:N"]),
    ("0:150:501", ["1..500"]),
])
def test_axis_refused(text, fragments):
    with pytest.raises(ParameterError) as err:
        parse_axis("thrust", text)
    for frag in fragments:
        assert frag in str(err.value)


def test_axis_grammar():
    warnings: list[str] = []
    assert parse_axis("thrust", "0:150:31", warnings)[[0, 1, -1]].tolist() == [0.0, 5.0, 150.0]  # HI included
    assert parse_axis("thrust", "5:5:1", warnings).tolist() == [5.0]
    assert warnings == []
    assert np.allclose(parse_axis("thrust", "0:150:10", warnings), np.linspace(0, 150, 10))
    assert len(warnings) == 1 and "spaced 16.67 N" in warnings[0] and "'0:150:16'" in warnings[0]
    parse_axis("thrust", "1,1,2", warnings)
    assert "repeats a value" in warnings[-1]


@pytest.mark.parametrize("argv, fragments", [
    (["--thrust", "0:150:1"], ["--thrust", "0:150:151"]),
    (["--grid", "friction-thrust", "--plant", "ideal"], ["friction", "ideal", "--plant slip or both"]),
    (["--metric", "slip_time", "--plant", "ideal"], ["--metric slip_time", "never slip"]),
    (["--metric", "max_slip_speed", "--plant", "ideal", "--plot", "m.png"], ["--metric max_slip_speed"]),
])
def test_sweep_refused(folder, capsys, argv, fragments):
    _refused(capsys, ["sweep", *argv], *fragments)
    assert not list(folder.glob("*.png"))


def test_sweep_friction_on_ideal_refused_in_python():
    with pytest.raises(ParameterError, match="friction"):
        run_sweep("friction-thrust", plants=("ideal",))


def test_sweep_metric_without_plot_warns(folder, capsys):
    rc, out, err = _run(capsys, "sweep", "--thrust", "80,90", "--beta", "0,0.1", "--plant", "ideal",
                        "--t-end", "0.05", "--metric", "tip_time", "--json")
    assert rc == 0, err
    assert err == json.loads(out)["warnings"] and "without --plot" in err[0]


# ----------------------------------------------------------------------------- recovery
def test_recovery_push_max_named(folder, capsys):
    _refused(capsys, ["recovery", "lqr", "--kind", "push", "--push-max", "1e9"], "--push-max 1e+09", "10000 N")


def test_recovery_bad_criterion_is_one_line(folder, capsys):
    """A bad value among options that would also warn: the error alone."""
    _refused(capsys, ["recovery", "lqr", "--push-duration", "0"], "push_duration", "0.0")


# ----------------------------------------------------------------------------- --rerun against a store
def test_rerun_takes_the_stores_seed_and_checks_it(folder, capsys):
    rc, _, err = _run(capsys, "montecarlo", "tiny.toml", "--seed", "9", "--store", "s.sqlite")
    assert rc == 0, err
    rc, out, err = _run(capsys, "montecarlo", "tiny.toml", "--rerun", "2", "--store", "s.sqlite", "--json")
    assert rc == 0, err
    d = json.loads(out)  # the store's seed 9, not [montecarlo] seed 5: the very sample the store holds
    assert d["stored_metrics"]["max_abs_theta"] == pytest.approx(d["metrics"]["max_abs_theta"], rel=1e-9)
    _refused(capsys, ["montecarlo", "tiny.toml", "--rerun", "2", "--store", "s.sqlite", "--seed", "5"],
             "--seed 5", "seed 9")
    _refused(capsys, ["montecarlo", "tiny.toml", "--rerun", "2", "--store", "gone.sqlite"],
             "--store gone.sqlite", "does not exist")
    _refused(capsys, ["montecarlo", "still.toml", "--rerun", "2", "--store", "s.sqlite"],
             "--store s.sqlite", "another design")
    rc, out, err = _run(capsys, "montecarlo", "tiny.toml", "--rerun", "2", "--store", "s.sqlite",
                        "--controllers", "open_loop")
    assert rc == 0 and len(err) == 1 and err[0].startswith("warning: store s.sqlite holds no run of 'open_loop'")


@pytest.mark.parametrize("times, share", [
    ("push_time = { dist = \"uniform\", low = 1.0, high = 5.0 }", None),
    ("push_time = { dist = \"uniform\", low = 4.5, high = 8.5 }", "50.0%"),
    ("push_time = 7.0", "100.0%"),
])
def test_pushes_after_the_end_warn(times, share):
    from segctrl.robustness.campaign import base_scenario, late_pushes

    design = parse_design(TINY.replace("[montecarlo]", f"pushes = 1\npush_force = 50.0\npush_duration = 0.2\n"
                                                       f"{times}\n[montecarlo]"))
    lines = late_pushes(design.section("uncertainty"), base_scenario(design, 6.5))
    assert (lines == []) if share is None else (len(lines) == 1 and f"push_time: {share} of the pushes" in lines[0])
    design = parse_design(TINY + "[scenario]\npushes = [[50.0, 0.2, 7.0]]\n")
    (line,) = late_pushes(design.section("uncertainty"), base_scenario(design, 6.5))
    assert line.startswith("warning: [scenario] push at 7 s starts at or after the runs' end (t_end = 6.5 s)")


def test_sweep_plot_of_a_slip_metric_without_slip_refused(tmp_path):
    res = run_sweep("thrust-beta", axes={"thrust": np.array([80.0]), "beta": np.array([0.1])}, plants=("ideal",),
                    t_end=0.02)
    with pytest.raises(ParameterError, match="metric = 'slip_time'"):
        res.plot(str(tmp_path / "m.png"), metric="slip_time")
    assert not (tmp_path / "m.png").exists()
