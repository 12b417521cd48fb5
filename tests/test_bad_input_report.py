"""segctrl report: options checked together, before any work; a user's vehicle gets its own open loop
and its own campaign seed (or a warning that they are overridden).

No test here builds a report: the build is replaced by a function that fails the test if it is
called, so every refusal and warning is shown to come before any work.
"""

from __future__ import annotations

import pytest

import segctrl.report as report_pkg
from segctrl.cli import main
from segctrl.controllers.open_loop import REPORT_THRUST
from segctrl.design import default_design, load_design
from segctrl.errors import ParameterError, SegctrlError
from segctrl.report import ReportContext, ReportOptions, build_report

QUICK = ["--samples", "0", "--fast", "--no-svg", "--no-animation", "--workers", "0"]

MY_DESIGN = """
name = "mine"
description = "a user's own vehicle"

[transporter]
base_mass = 50.0
rider_mass = 80.0
com_height = 0.8
wheel_radius = 0.2

[controller]
type = "lqr"
inputs = "F_T"
discrete = true
dt = 0.01
max_state = [1.0, 1.0, 0.1, 0.5]
max_input = [100.0]

[uncertainty]
rider_mass = { dist = "uniform", low = 60.0, high = 100.0 }
theta0 = { dist = "uniform", low = -0.1, high = 0.1 }

[montecarlo]
samples = 100
seed = 2026
t_end = 5.0
"""


class _Stop(SegctrlError):
    """Raised by the stand-in build: the checks passed and the build was reached."""


@pytest.fixture
def no_build(monkeypatch):
    """The report's build replaced: calling it raises _Stop (exit 2, 'segctrl: error: built')."""
    calls = []

    def fake(*args, **kwargs):
        calls.append((args, kwargs))
        raise _Stop("built")

    monkeypatch.setattr(report_pkg, "build_report", fake)
    return calls


@pytest.fixture
def my_design(tmp_path):
    path = tmp_path / "MY_DESIGN.toml"
    path.write_text(MY_DESIGN, encoding="utf-8")
    return path


def _refused(capsys, argv, *needles):
    assert main(["report", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert "built" not in err[0], err[0]  # refused before the build
    for n in needles:
        assert n in err[0], err[0]
    return err[0]


@pytest.mark.parametrize("argv, needles", [
    (["--seed", "-3"], ("--seed", "-3", ">= 0")),
    (["--seed", "x"], ("--seed", "'x'")),
    (["--controllers", ""], ("--controllers", "''", "names no controller")),
    (["--controllers", " , "], ("--controllers", "names no controller")),
    (["--controllers", "lqr,lqr"], ("controllers", "'lqr' is given twice")),
    (["--controllers", "lqi,lqi_speed"], ("controllers", "'lqi' and 'lqi_speed' are the same design")),
    (["--out", ""], ("--out", "''", "empty path")),
    (["lqr", "lqr"], ("DESIGN 'lqr'", "given twice")),
    ([""], ("DESIGN ''", "names no design")),
    (["lqr", "--controllers", "pid_beta"], ("controllers = 'pid_beta'", "(lqr)", "segctrl report lqr pid_beta")),
    (["--workers", "999"], ("--workers 999", "at most")),
])
def test_bad_options_are_refused_before_any_work(capsys, no_build, tmp_path, argv, needles):
    out = [] if "--out" in argv else ["--out", str(tmp_path / "r")]
    _refused(capsys, [*argv, *out, "--fast"], *needles)
    assert not no_build
    assert not (tmp_path / "r").exists()


def test_two_design_files_of_one_name_are_refused(capsys, no_build, tmp_path):
    copy = tmp_path / "my_lqr.toml"
    copy.write_text(load_design("lqr").text, encoding="utf-8")  # a copy whose name was not changed
    line = _refused(capsys, ["lqr", str(copy), *QUICK], "my_lqr.toml", "its name 'lqr'", "'name' key")
    assert "lqr.toml" in line
    assert not no_build


def test_a_design_named_like_the_open_loop_baseline_is_refused(capsys, no_build, tmp_path):
    other = tmp_path / "other.toml"
    other.write_text(load_design("lqr").text.replace('name = "lqr"', 'name = "open_loop"'), encoding="utf-8")
    _refused(capsys, [str(other), *QUICK], "other.toml", "'open_loop'", "baseline", "lqr")
    assert not no_build


def test_the_python_build_refuses_a_design_twice_before_any_folder(tmp_path):
    d = load_design("lqr")
    with pytest.raises(ParameterError, match="given twice"):
        build_report([d, d], out_dir=tmp_path / "r", options=ReportOptions(samples=0), quiet=True)
    with pytest.raises(ParameterError, match="empty path"):
        build_report(out_dir="", options=ReportOptions(samples=0), quiet=True)
    assert list(tmp_path.iterdir()) == []


def test_report_options_refuse_a_negative_seed():
    with pytest.raises(ParameterError, match=r"seed = -3: must be an integer >= 0"):
        ReportOptions(seed=-3)


def _warned(capsys, argv):
    """stderr lines of a run whose checks pass: the warnings, then the stand-in build's stop."""
    assert main(["report", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1] == "segctrl: error: built", err  # the warnings came first, the build was reached
    return err[:-1]


def test_nonlinear_samples_without_an_mpc_is_warned(capsys, no_build, tmp_path):
    (w,) = _warned(capsys, ["--controllers", "lqr,pid_beta", "--nonlinear-samples", "50", "--out", str(tmp_path / "r")])
    assert w.startswith("warning: --nonlinear-samples 50 has no effect")
    (w,) = _warned(capsys, ["lqr", "--nonlinear-samples", "50", "--out", str(tmp_path / "r")])
    assert w.startswith("warning: --nonlinear-samples 50 has no effect")
    assert _warned(capsys, ["mpc_linear", "--nonlinear-samples", "50", "--out", str(tmp_path / "r")]) == []


def test_nonlinear_samples_above_samples_is_warned(capsys, no_build, tmp_path):
    (w,) = _warned(capsys, ["--samples", "10", "--nonlinear-samples", "50", "--out", str(tmp_path / "r")])
    assert w.startswith("warning: --nonlinear-samples 50 is above --samples 10") and "mpc_linear" in w
    assert _warned(capsys, ["--samples", "10", "--nonlinear-samples", "5", "--out", str(tmp_path / "r")]) == []


def test_a_seed_over_the_designs_is_warned_and_its_samples_not_used(capsys, no_build, my_design, tmp_path):
    ws = _warned(capsys, [str(my_design), "--seed", "3", "--out", str(tmp_path / "r")])
    assert any(w.startswith("warning: --seed 3 overrides the [montecarlo] seed 2026") for w in ws), ws
    assert any("not the [montecarlo] samples = 100" in w and "--samples 100" in w for w in ws), ws
    assert _warned(capsys, [str(my_design), "--seed", "2026", "--samples", "100", "--out", str(tmp_path / "r")]) == []


def test_the_shipped_campaign_on_another_vehicle_is_warned(capsys, no_build, my_design, tmp_path):
    no_mc = tmp_path / "no_mc.toml"
    no_mc.write_text(MY_DESIGN.split("[uncertainty]")[0], encoding="utf-8")
    (w,) = _warned(capsys, [str(no_mc), "--samples", "5", "--out", str(tmp_path / "r")])
    assert w.startswith("warning: no design has an [uncertainty] table") and "robust.toml" in w
    assert _warned(capsys, [str(no_mc), "--samples", "0", "--out", str(tmp_path / "r")]) == []  # no Monte Carlo


def test_controllers_beside_a_design_without_a_controller_run_on_its_transporter(capsys, no_build, tmp_path):
    vehicle = tmp_path / "vehicle.toml"
    vehicle.write_text(MY_DESIGN.split("[controller]")[0], encoding="utf-8")  # a transporter, no [controller]
    argv = [str(vehicle), "--controllers", "lqr,pid_beta", "--samples", "0", "--out", str(tmp_path / "r")]
    assert _warned(capsys, argv) == []
    (_, kwargs), = no_build
    assert kwargs["options"].controllers == ("lqr", "pid_beta")


def test_a_design_whose_controller_cannot_be_designed_is_refused_before_the_sections(capsys, monkeypatch, tmp_path):
    from segctrl.report import builder

    def no_section(*args):
        raise AssertionError("a section ran")

    monkeypatch.setattr(builder, "_run_section", no_section)
    bad = tmp_path / "bad.toml"  # beta alone cannot regulate speed: segctrl design refuses it too
    bad.write_text('name = "bad"\n[controller]\ntype = "lqr"\ninputs = "beta"\n'
                   'max_state = [1.0, 1.0, 0.1, 0.5]\nmax_input = [0.3]\n', encoding="utf-8")
    _refused(capsys, [str(bad), *QUICK, "--out", str(tmp_path / "r")], "bad.toml", "inputs = 'beta'",
             "LQR impossible")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.toml"]  # no report, no partial folder


def test_an_estimator_for_an_open_loop_alone_is_warned(capsys, no_build, tmp_path):
    (w,) = _warned(capsys, ["--controllers", "open_loop", "--estimator", "kalman", "--out", str(tmp_path / "r")])
    assert w.startswith("warning: --estimator kalman has no effect")


def test_a_folder_of_the_users_is_never_written_into(capsys, no_build, tmp_path):
    folder = tmp_path / "mine"
    (folder / "figures").mkdir(parents=True)
    (folder / "index.html").write_text("my page", encoding="utf-8")
    (folder / "figures" / "holiday.png").write_bytes(b"png")
    _refused(capsys, ["--out", str(folder), "--fast"], "--out", "mine", "not a segctrl report", "index.html")
    with pytest.raises(SegctrlError, match=r"report folder .* holds files that are not a segctrl report"):
        build_report(out_dir=folder, options=ReportOptions(samples=0), quiet=True)
    assert (folder / "index.html").read_text(encoding="utf-8") == "my page"
    assert (folder / "figures" / "holiday.png").read_bytes() == b"png"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mine"]  # no partial folder either


def test_a_previous_report_or_an_empty_folder_is_written_into(tmp_path):
    from segctrl.report.builder import check_out_folder

    check_out_folder(tmp_path / "new")
    (tmp_path / "empty").mkdir()
    check_out_folder(tmp_path / "empty")
    old = tmp_path / "old"
    old.mkdir()
    (old / "summary.json").write_text('{"report": "default", "segctrl_version": "0"}', encoding="utf-8")
    (old / "index.html").write_text("<html>", encoding="utf-8")
    check_out_folder(old)


def test_check_report_args_is_the_commands_own_check(no_build, my_design):
    from segctrl.cli.report import check_report_args

    with pytest.raises(SegctrlError, match=r"--samples.*-5"):
        check_report_args(["--samples", "-5"])
    with pytest.raises(SegctrlError, match="unrecognized arguments: --bogus"):
        check_report_args(["--bogus"])
    with pytest.raises(SegctrlError, match="given twice"):
        check_report_args(["lqr"], designs=["lqr"])
    with pytest.raises(SegctrlError, match="not used beside designs"):
        check_report_args(["--controllers", "lqr"], designs=[str(my_design)])
    assert check_report_args(["--samples", "50", "--fast"]) == []
    (w,) = check_report_args(["--nonlinear-samples", "5"], designs=["lqr"])
    assert w.startswith("warning: --nonlinear-samples 5 has no effect")
    assert not no_build


def test_the_seed_is_the_campaign_designs_unless_given(my_design):
    from segctrl.report.builder import check_report

    mine = load_design(my_design)
    assert check_report([mine], ReportOptions())[0].seed == 2026
    assert check_report([mine], ReportOptions(seed=5))[0].seed == 5
    assert check_report([default_design()], ReportOptions())[0].seed == 7  # the report's default campaign
    assert check_report([load_design("lqr")], ReportOptions())[0].seed == 7
    assert check_report([mine], ReportOptions())[0].samples == 1000
    ctx = ReportContext(designs=[mine], options=ReportOptions(samples=0), out_dir=my_design.parent)
    assert ctx.options.seed == 2026


def _probe_section(ctx):
    """A section of the test's own: what the build decided (the open loop beside the design, the seed)."""
    from segctrl.report.catalog import controller_entries
    from segctrl.report.document import Section
    from segctrl.report.sections.montecarlo import _choice

    ol = next(e for e in controller_entries(ctx) if e.key == "open_loop")
    sec = Section("probe", "probe")
    sec.summary.update(thrust=ol.controller.thrust, beta=ol.controller.beta, label=ol.label,
                       same_params=ol.params == ctx.params, seed=ctx.options.seed,
                       campaign_object=_choice(ol) == ("open_loop", ol.controller))
    return sec


@pytest.fixture(scope="module")
def mine_build(tmp_path_factory):
    """The smallest build of a user's design: the probe and the Monte Carlo on 4 samples."""
    folder = tmp_path_factory.mktemp("mine")
    (folder / "MY_DESIGN.toml").write_text(MY_DESIGN, encoding="utf-8")
    design = load_design(folder / "MY_DESIGN.toml")
    opts = ReportOptions(samples=4, nonlinear_samples=2, fast=True, svg=False, animation=False, workers=0,
                         strict=True)  # nonlinear_samples: no MPC here, a warning in summary.json
    res = build_report([design], out_dir=folder / "r", options=opts, quiet=True,
                       sections=[("probe", f"{__name__}:_probe_section"),
                                 ("Monte Carlo robustness", "segctrl.report.sections.montecarlo:montecarlo_section")])
    return design, res.summary


def test_the_open_loop_beside_a_users_design_is_that_vehicles(mine_build):
    from segctrl.report.catalog import TASK_BETA, TASK_DISTANCE
    from segctrl.simulate.openloop import simulate_open_loop

    design, summary = mine_build
    probe = summary["sections"]["probe"]
    assert probe["beta"] == TASK_BETA
    # the report's recipe on this vehicle: the Task's 10 m before tipping, on its linear model
    run = simulate_open_loop(design.params, thrust=probe["thrust"], beta=TASK_BETA, model="linear")
    assert abs(run.tip.x) == pytest.approx(TASK_DISTANCE, abs=0.01)
    assert abs(probe["thrust"] - REPORT_THRUST) > 10.0  # not the report's 86.07374 N
    assert probe["same_params"] and "mine" in probe["label"]
    assert probe["campaign_object"]  # the Monte Carlo runs this open loop, not the shipped open_loop.toml
    assert "open loop (mine)" in summary["sections"]["montecarlo"]["labels"]["open_loop"]


def test_a_users_campaign_runs_on_its_own_seed(mine_build):
    _, summary = mine_build
    assert summary["sections"]["probe"]["seed"] == 2026
    assert summary["sections"]["montecarlo"]["seed"] == 2026 and summary["options"]["seed"] == 2026
    (w,) = summary["warnings"]  # samples and seed not overridden: only the one about nonlinear_samples
    assert w.startswith("warning: --nonlinear-samples 2 has no effect")


def test_the_report_transporter_keeps_the_reports_open_loop(tmp_path):
    from segctrl.report.catalog import controller_entries

    ctx = ReportContext(designs=[load_design("lqr")], options=ReportOptions(samples=0, fast=True), out_dir=tmp_path)
    ol = next(e for e in controller_entries(ctx) if e.key == "open_loop")
    assert ol.controller.thrust == REPORT_THRUST and ol.label.startswith("open loop (report)")
    assert not ol.from_object
