"""The report judges each linear state-feedback controller also on its sensors: its Monte Carlo loop
``<key>+kalman`` on the same samples, its margins on the sensors, and the recommendation's words."""

from __future__ import annotations

import importlib.util
import json
import sys
from dataclasses import replace
from pathlib import Path

import pytest

from segctrl.report import ReportOptions, build_report
from segctrl.report.builder import SECTIONS

ROOT = Path(__file__).resolve().parents[1]
KEEP = ("montecarlo_section", "recommendation_section")


@pytest.fixture(scope="module")
def summary(tmp_path_factory):
    opts = ReportOptions(samples=3, fast=True, svg=False, animation=False, strict=True, workers=0,
                         controllers=("open_loop", "lqr", "lqi"))
    res = build_report(out_dir=tmp_path_factory.mktemp("sens") / "r", options=opts, quiet=True,
                       sections=[s for s in SECTIONS if s[1].split(":")[1] in KEEP])
    return res.summary["sections"], (res.out_dir / "index.html").read_text()


def test_each_state_feedback_controller_runs_on_its_sensors_on_the_same_samples(summary):
    mc = summary[0]["montecarlo"]
    assert mc["samples_run"] == {"open_loop": 3, "lqr": 3, "lqi": 3, "lqr+kalman": 3, "lqi+kalman": 3}
    assert set(mc["controllers"]) == set(mc["samples_run"])  # the open loop has no loop on sensors
    assert {k: (v["controller"], v["estimator"]) for k, v in mc["on_sensors"].items()} == {
        "lqr+kalman": ("lqr", "kalman"), "lqi+kalman": ("lqi", "kalman")}


def test_the_loops_on_sensors_are_those_of_montecarlo_estimator(summary, tmp_path):
    """The same loop and samples as ``segctrl montecarlo --estimator kalman`` (common random numbers)."""
    from segctrl.report.sections.montecarlo import campaign_design
    from segctrl.robustness import run_campaign
    from segctrl.robustness.campaign import campaign_controllers

    mc = summary[0]["montecarlo"]
    design = campaign_design(type("Ctx", (), {"designs": []})())
    names = campaign_controllers(design, [str(ROOT / "designs" / "lqr.toml")], ["kalman"])
    res = run_campaign(design, samples=3, seed=mc["seed"], controllers=names, store=tmp_path / "s.sqlite")
    assert res.controllers["lqr+kalman"]["upright_fraction"] == mc["controllers"]["lqr+kalman"]["upright_fraction"]
    assert res.controllers["lqr+kalman"]["ok_fraction"] == mc["controllers"]["lqr+kalman"]["ok_fraction"]


def test_margins_on_the_sensors_are_the_output_feedback_ones(summary):
    """The shipped LQG's numbers (designs/lqg.toml: the dLQR on the Kalman filter of the default sensors)."""
    m = summary[0]["montecarlo"]["on_sensors"]["lqr+kalman"]
    assert m["stable"] is True
    f = m["margins"]["F_T"]
    assert f["gain_margin_lower_db"] == pytest.approx(-1.81, abs=0.01)
    assert f["gain_margin_upper_db"] == pytest.approx(2.69, abs=0.01)
    assert f["delay_margin_s"] == pytest.approx(0.0214, abs=2e-4)


def test_the_page_and_the_recommendation_say_how_each_fares_on_its_sensors(summary):
    sections, html = summary
    assert "loop on the sensors" in html
    rec = sections["recommendation"]
    words = " ".join(rec["verdict"])
    assert "on the sensors the transporter has" in words
    for key in ("lqr", "lqi"):
        text = rec["controllers"][key]["on_sensors"]
        assert text.startswith("on its sensors through the Kalman filter") and "% " in text
        assert text in words
    assert rec["controllers"]["open_loop"]["on_sensors"] is None


def test_benchmark_json_lists_the_loops_on_sensors(monkeypatch, capsys, tmp_path):
    import segctrl.report as report

    real = report.build_report

    def small(*, out_dir, options, quiet):
        opts = replace(options, samples=2, controllers=("open_loop", "lqr"), fast=True, animation=False,
                       workers=0)
        return real(out_dir=out_dir, options=opts, quiet=quiet,
                    sections=[s for s in SECTIONS if s[1].endswith(":montecarlo_section")])

    monkeypatch.setattr(report, "build_report", small)
    monkeypatch.syspath_prepend(str(ROOT / "benchmarks"))
    spec = importlib.util.spec_from_file_location("bench_report", ROOT / "benchmarks" / "report.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    assert bench.main(["--json", "--quick", "--out", str(tmp_path / "out")]) in (0, None, 1)
    out = json.loads(capsys.readouterr().out)
    assert out["mc_samples_run"] == {"open_loop": 2, "lqr": 2, "lqr+kalman": 2}
    sys.modules.pop("bench_report", None)


@pytest.fixture(scope="module")
def mpc_summary(tmp_path_factory):
    pytest.importorskip("osqp")
    opts = ReportOptions(samples=3, fast=True, svg=False, animation=False, strict=True, workers=0,
                         controllers=("open_loop", "mpc_linear_thrust", "mpc_nonlinear"))
    res = build_report(out_dir=tmp_path_factory.mktemp("sens_mpc") / "r", options=opts, quiet=True,
                       sections=[s for s in SECTIONS if s[1].split(":")[1] in KEEP])
    return res.summary["sections"]


def test_a_linear_mpc_runs_on_its_sensors_and_is_analysed_by_its_local_law(mpc_summary):
    """The linear MPC runs batched on the Kalman filter's estimate; its loop on the sensors is its local
    law (the fallback dLQR near upright) through the estimator; the nonlinear MPC is left out (budget)."""
    from segctrl.report.sections.montecarlo import SENSOR_LOOP_SKIPPED

    mc = mpc_summary["montecarlo"]
    assert "mpc_linear_thrust+kalman" in mc["samples_run"] and "mpc_nonlinear" in SENSOR_LOOP_SKIPPED
    assert not any(k.startswith("mpc_nonlinear+") for k in mc["samples_run"])
    info = mc["on_sensors"]["mpc_linear_thrust+kalman"]
    assert info["local"] is True and info["stable"] is True and info["spectral_radius"] < 1.0
    assert info["margins"]["F_T"]["delay_margin_s"] > 0
    text = mpc_summary["recommendation"]["controllers"]["mpc_linear_thrust"]["on_sensors"]
    assert text.startswith("on its sensors through the Kalman filter") and "local linear loop" in text
