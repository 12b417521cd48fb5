"""The report's "Sensing and estimation" section: the ride estimates, the margins with the
estimator in the loop, and the Monte Carlo per estimator."""

from __future__ import annotations

import json

import numpy as np
import pytest

from segctrl.report import ReportOptions, build_report
from segctrl.report.builder import SECTIONS

SENSING = [s for s in SECTIONS if s[1].endswith("sensing_section")]


def test_sensing_section(tmp_path):
    assert SENSING and SENSING[0][0] == "Sensing and estimation"
    from segctrl.report.sections.sensing import STEPPED_MC_SAMPLES

    opts = ReportOptions(samples=STEPPED_MC_SAMPLES + 2, controllers=("lqr",), fast=True, svg=False, strict=True,
                         workers=0)
    build_report(out_dir=tmp_path / "r", options=opts, quiet=True, sections=SENSING)
    sec = json.loads((tmp_path / "r" / "summary.json").read_text())["sections"]["sensing"]
    ride = sec["ride"]
    for name in ("complementary", "kalman"):
        assert np.rad2deg(ride[name]["estimation_rms_theta"]) <= 0.5
    assert ride["ekf"]["estimation_rms_theta"] <= ride["kalman"]["estimation_rms_theta"] * 1.5
    assert np.rad2deg(ride["accelerometer"]["estimation_rms_theta"]) > 2.0
    m = {row["loop"]: row for row in sec["margins"]}
    assert m["dLQR + Kalman filter (LQG)"]["disk_margin"]["alpha"] < m["dLQR, full state"]["disk_margin"]["alpha"]
    mc = sec["montecarlo"]
    # the linear estimators on all the report's samples, the stepped EKF on the first STEPPED_MC_SAMPLES
    assert mc["samples"] == STEPPED_MC_SAMPLES + 2
    n = STEPPED_MC_SAMPLES + 2
    assert {k: v["samples"] for k, v in mc["controllers"].items()} == {
        "lqr": n, "lqr+complementary": n, "lqr+kalman": n, "lqr+ekf": STEPPED_MC_SAMPLES}
    assert 0.0 <= mc["controllers"]["lqr+ekf"]["ok_fraction"] <= 1.0


def test_report_estimator_option_runs_the_controllers_on_sensors(tmp_path):
    import pytest

    from segctrl.errors import ParameterError
    from segctrl.report.catalog import controller_entries, rebuild_args, rebuild_controller
    from segctrl.report.context import ReportContext

    with pytest.raises(ParameterError, match="estimator"):
        ReportOptions(estimator="kalmann")
    from segctrl.design import default_design

    opts = ReportOptions(samples=0, controllers=("lqr", "open_loop"), estimator="kalman", workers=0)
    ctx = ReportContext(designs=[default_design()], options=opts, out_dir=tmp_path)
    entries = {e.key: e for e in controller_entries(ctx)}
    lqr = entries["lqr"]
    assert lqr.controller.sensors() is not None and lqr.label.endswith("+ kalman")
    assert entries["open_loop"].controller.sensors() is None  # a constant input reads nothing
    twin = rebuild_controller(rebuild_args(lqr))  # how the workers get it: on sensors too
    assert twin.sensors() is not None
    np.testing.assert_array_equal(twin.linear_form().Ac, lqr.controller.linear_form().Ac)


def test_controller_section_of_a_loop_on_sensors_shows_the_output_feedback_loop(tmp_path):
    from segctrl.controllers.common import plant_model
    from segctrl.controllers.lq import LQR
    from segctrl.estimation import with_estimator
    from segctrl.estimation.analysis import output_feedback
    from segctrl.params import TransporterParams

    ctrl_sections = [s for s in SECTIONS if s[1].endswith("controller_sections")]
    opts = ReportOptions(samples=0, controllers=("lqr",), estimator="kalman", fast=True, svg=False, workers=0)
    build_report(out_dir=tmp_path / "r", options=opts, quiet=True, sections=ctrl_sections)
    sec = json.loads((tmp_path / "r" / "summary.json").read_text())["sections"]["controller-lqr"]
    p = TransporterParams(rider_mass=51.5)
    model, _ = plant_model(p)
    expect = output_feedback(with_estimator(LQR(p), "kalman", plant=p), model, p)
    assert sec["margins"]["F_T"]["disk_margin"]["alpha"] == pytest.approx(
        expect["margins"]["F_T"]["disk_margin"]["alpha"], rel=1e-6)
    assert sec["stable"] is True
    # the margin floor's words are segctrl design's (DesignAnalysis.warnings) for the same loop
    from segctrl.design import load_design
    from segctrl.design_analysis import analyze_design

    shipped = analyze_design(load_design("lqr"), estimator="kalman")
    assert sec["warnings"] == shipped.warnings and sec["warnings"]
