"""The sensing section's figure: tilt estimate vs truth on the ride with a 1 deg/s gyro bias, one panel
per estimator, written as PNG and SVG, its lines the estimates the loops used (checked against a
direct run of each loop and of its estimator)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from segctrl.report import ReportOptions, build_report
from segctrl.report.builder import SECTIONS
from segctrl.report.sections import sensing

SENSING = [s for s in SECTIONS if s[1].endswith("sensing_section")]
PANELS = ("accelerometer only", "first-order filter", "complementary filter", "Kalman filter", "EKF")


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    """The section built alone (8 Monte Carlo samples), the figure it drew kept for inspection."""
    out = tmp_path_factory.mktemp("sensing") / "r"
    figures = []
    original = sensing.tilt_figure

    def spy(traces):
        fig = original(traces)
        figures.append(fig)
        return fig

    mp = pytest.MonkeyPatch()
    mp.setattr(sensing, "tilt_figure", spy)
    try:
        opts = ReportOptions(samples=8, controllers=("lqr",), fast=True, svg=True, strict=True, workers=0)
        build_report(out_dir=out, options=opts, quiet=True, sections=SENSING)
    finally:
        mp.undo()
    assert len(figures) == 1
    return out, figures[0]


def _direct(name):
    """The ride with a 1 deg/s gyro bias of the LQI on ``name``, run directly: (t, theta, theta_hat) (s, deg).

    The single-run engine (not the section's batch kernel), and the estimator stepped by hand on
    the run's recorded sensor vectors and applied inputs.
    """
    from segctrl.controllers.registry import controller_from_design
    from segctrl.design import load_design
    from segctrl.estimation import with_estimator
    from segctrl.sensors import SensorSet
    from segctrl.simulate.closedloop import simulate
    from segctrl.simulate.named_scenarios import named_scenarios as scenarios

    d = load_design("lqi_speed")
    loop = with_estimator(controller_from_design(d), name, plant=d.params,
                          sensors=SensorSet().with_gyro_bias(np.deg2rad(1.0)))
    res = simulate(loop, d.params, scenarios()["ride"])
    n = len(res.t) - 1 if res.metrics["tipped"] else len(res.t)  # a tipped run ends with a row at the tip
    t, states, meas, inputs = res.t[:n], res.states[:n], res.measurements[:n], res.inputs[:n]
    est = loop.estimator
    est.reset()
    hat = []
    for y, u in zip(meas, inputs, strict=True):
        hat.append(est.estimate(y)[2])
        est.advance(u)
    acc = np.arctan2(-meas[:, 2], meas[:, 3])
    return t, np.rad2deg(states[:, 2]), np.rad2deg(np.array(hat)), np.rad2deg(acc)


def test_the_figure_is_written_as_png_and_svg(built):
    out, _ = built
    for suffix in ("png", "svg"):
        f = out / "figures" / f"sensing_tilt.{suffix}"
        assert f.is_file() and f.stat().st_size > 10_000, f
    assert (out / "figures" / "sensing_tilt.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "sensing_tilt.png" in (out / "index.html").read_text()
    summary = json.loads((out / "summary.json").read_text())["sections"]["sensing"]
    assert all("trace" not in v for v in summary["ride"].values())  # the traces stay out of the summary


def test_the_figure_has_a_panel_per_estimator(built):
    _, fig = built
    axes = [a for a in fig.axes if a.get_visible()]
    titles = [a.get_title() for a in axes]
    assert [t.split(":")[0] for t in titles] == list(PANELS)
    for a in axes:
        assert [line.get_label() for line in a.lines] == ["truth", "estimate"]


@pytest.mark.parametrize("name,panel", [("kalman", "Kalman filter"), ("complementary", "complementary filter"),
                                        ("first_order", "first-order filter"), ("ekf", "EKF")])
def test_the_plotted_lines_are_the_estimates_the_loop_used(built, name, panel):
    _, fig = built
    ax = next(a for a in fig.axes if a.get_title().startswith(panel + ":"))
    truth, estimate = ax.lines
    t, theta, hat, _ = _direct(name)
    np.testing.assert_allclose(truth.get_xdata(), t, rtol=0, atol=1e-12)
    np.testing.assert_allclose(truth.get_ydata(), theta, rtol=0, atol=1e-6)  # deg; batch vs single engine
    np.testing.assert_allclose(estimate.get_ydata(), hat, rtol=0, atol=1e-6)
    rms = float(np.sqrt(np.mean((theta - hat) ** 2)))
    assert ax.get_title() == f"{panel}: error RMS {rms:.3g} deg"


def test_the_accelerometer_panel_reads_the_kalman_run(built):
    _, fig = built
    ax = next(a for a in fig.axes if a.get_title().startswith("accelerometer only:"))
    truth, estimate = ax.lines
    _, theta, _, acc = _direct("kalman")
    np.testing.assert_allclose(truth.get_ydata(), theta, rtol=0, atol=1e-6)
    np.testing.assert_allclose(estimate.get_ydata(), acc, rtol=0, atol=1e-6)
    assert np.sqrt(np.mean((theta - acc) ** 2)) > 2.0  # deg: the acceleration error shows


def test_accuracy_targets_on_the_ride(built):
    """Complementary and Kalman tilt error RMS <= 0.5 deg, EKF <= Kalman, the accelerometer alone far off."""
    out, _ = built
    ride = json.loads((out / "summary.json").read_text())["sections"]["sensing"]["ride"]
    rms = {k: np.rad2deg(v["estimation_rms_theta"]) for k, v in ride.items()}
    assert rms["complementary"] <= 0.5 and rms["kalman"] <= 0.5
    assert rms["ekf"] <= rms["kalman"]
    assert rms["accelerometer"] > 2.0
