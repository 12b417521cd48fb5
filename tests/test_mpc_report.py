"""The report's Monte Carlo: the batched linear and nonlinear MPCs each on its sample budget."""

from __future__ import annotations

import pytest

from segctrl.report import ReportOptions, build_report
from segctrl.report.builder import SECTIONS

pytest.importorskip("osqp")
pytest.importorskip("casadi")


def _montecarlo(tmp_path, **options):
    sections = [s for s in SECTIONS if s[1].endswith(":montecarlo_section")]
    opts = ReportOptions(fast=True, svg=False, animation=False, strict=True, workers=0,
                         controllers=("lqr", "mpc_linear", "mpc_nonlinear"), **options)
    res = build_report(out_dir=tmp_path / "r", options=opts, quiet=True, sections=sections)
    return res.summary["sections"]["montecarlo"], (res.out_dir / "index.html").read_text()


def test_nonlinear_samples_default_to_samples_within_the_budget(tmp_path, monkeypatch):
    from segctrl.report.sections import montecarlo

    monkeypatch.setitem(montecarlo.SAMPLE_BUDGETS, "mpc_nonlinear", 1)
    mc, html = _montecarlo(tmp_path, samples=3)
    assert ReportOptions().nonlinear_samples is None
    assert mc["samples_run"] == {"lqr": 3, "lqr+kalman": 3, "mpc_linear": 3, "mpc_linear+kalman": 3,
                                 "mpc_nonlinear": 1}
    assert {k: v["samples"] for k, v in mc["controllers"].items()} == mc["samples_run"]
    assert mc["budget_limited"] == ["mpc_nonlinear"]
    assert "the first 1 of the same samples (what the report" in html


def test_the_default_report_runs_every_sample_of_both_mpcs(tmp_path):
    """The default budgets cover the default count: both MPCs on all 1,000 samples."""
    from segctrl.report.sections import montecarlo

    from segctrl.report.context import REPORT_SAMPLES

    n = REPORT_SAMPLES
    assert n == 1000 and ReportOptions().samples is None  # decided by the build: REPORT_SAMPLES
    assert montecarlo.BATCHED_SAMPLE_BUDGET >= n and montecarlo.SAMPLE_BUDGETS["mpc_nonlinear"] >= n
    mc, _ = _montecarlo(tmp_path, samples=3)
    assert mc["samples_run"] == {"lqr": 3, "lqr+kalman": 3, "mpc_linear": 3, "mpc_linear+kalman": 3,
                                 "mpc_nonlinear": 3}
    assert mc["budget_limited"] == []


def test_the_batched_mpc_has_its_own_budget(tmp_path, monkeypatch):
    from segctrl.report.sections import montecarlo

    monkeypatch.setitem(montecarlo.SAMPLE_BUDGETS, "mpc_nonlinear", 1)
    monkeypatch.setattr(montecarlo, "BATCHED_SAMPLE_BUDGET", 2)
    mc, html = _montecarlo(tmp_path, samples=3)
    assert mc["samples_run"] == {"lqr": 3, "lqr+kalman": 3, "mpc_linear": 2, "mpc_linear+kalman": 3,
                                 "mpc_nonlinear": 1}
    assert sorted(mc["budget_limited"]) == ["mpc_linear", "mpc_nonlinear"]
    assert "linear MPC [F_T+beta] the first 2 of the same samples (what the report" in html


def test_explicit_nonlinear_samples_set_both_mpcs(tmp_path):
    mc, html = _montecarlo(tmp_path, samples=3, nonlinear_samples=2)
    assert mc["samples_run"] == {"lqr": 3, "lqr+kalman": 3, "mpc_linear": 2, "mpc_linear+kalman": 2,
                                 "mpc_nonlinear": 2}
    assert mc["budget_limited"] == []
    assert "the first 2 of the same samples (--nonlinear-samples)" in html


def test_the_linear_mpc_on_its_sensors_has_its_own_budget(tmp_path, monkeypatch):
    """On the estimate the linear MPC limit-cycles and its QP iterates: the report runs fewer samples of it
    (SENSOR_BATCHED_SAMPLE_BUDGET, the first N of the same samples) and says so."""
    from segctrl.report.sections import montecarlo

    monkeypatch.setattr(montecarlo, "SENSOR_BATCHED_SAMPLE_BUDGET", 1)
    mc, html = _montecarlo(tmp_path, samples=3)
    assert mc["samples_run"]["mpc_linear+kalman"] == 1 and mc["samples_run"]["mpc_linear"] == 3
    assert "mpc_linear+kalman" in mc["budget_limited"]
    assert "the first 1 of the same samples (what the report" in html
