"""Monte Carlo on sensors: sensor uncertainties and faults as [uncertainty] keys (drawn after the
existing stream, so existing campaigns are unchanged), per-run sensor tables, per-estimator runs."""

from __future__ import annotations

import math

import numpy as np

from segctrl.design import DesignContext, parse_design
from segctrl.params import TransporterParams
from segctrl.robustness.sampling import draw_samples
from segctrl.robustness.uncertainty import parse_uncertainty
from segctrl.sensors import SENSOR_COLUMNS, SensorSet

BASE = {"rider_mass": {"dist": "uniform", "low": 45.0, "high": 100.0},
        "theta0": {"dist": "uniform", "low": -0.05, "high": 0.05}}


def test_sensor_keys_leave_the_existing_stream_unchanged():
    ctx = DesignContext("t.toml", "uncertainty")
    a = draw_samples(parse_uncertainty(BASE, ctx), TransporterParams(), 7, range(20))
    more = {**BASE, "gyro_bias": {"dist": "normal", "mean": 0.0, "std": 0.01},
            "encoder_counts": {"dist": "integers", "low": 30, "high": 120}}
    b = draw_samples(parse_uncertainty(more, ctx), TransporterParams(), 7, range(20))
    for key in a.columns:
        np.testing.assert_array_equal(a.columns[key], b.columns[key])
    assert np.std(b.columns["gyro_bias"]) > 0.003
    assert set(np.unique(b.columns["encoder_counts"])) <= set(range(30, 121))


def test_sampled_sensor_values_reach_the_kernel_table():
    p = TransporterParams()
    cols = {"gyro_bias": np.array([0.01, -0.02]), "encoder_counts": np.array([30, 120]),
            "imu_tilt": np.array([0.0, 0.02]), "encoder_dropout_time": np.array([1.0, 2.0]),
            "encoder_dropout_length": np.array([0.5, 0.1]), "accel_full_scale": np.array([5.0, 20.0]),
            "rider_mass": np.array([60.0, 80.0])}
    t = SensorSet().table(2, 0.01, p, 0.0, cols)
    c = SENSOR_COLUMNS.index
    np.testing.assert_allclose(t[:, c("gyro_bias")], [0.01, -0.02])
    np.testing.assert_allclose(t[:, c("enc_step")], 2 * math.pi * p.wheel_radius / np.array([30, 120]))
    np.testing.assert_allclose(t[:, c("sin_tilt")], np.sin([0.0, 0.02]))
    np.testing.assert_allclose(t[:, c("dropout_end")], [1.5, 2.1])
    np.testing.assert_allclose(t[:, c("acc_max")], [5.0, 20.0])


def test_campaign_per_estimator(tmp_path):
    from segctrl.robustness.campaign import campaign_controllers, run_campaign

    text = """
[controller]
type = "lqr"
[uncertainty]
rider_mass = { dist = "uniform", low = 45.0, high = 100.0 }
gyro_bias = { dist = "normal", mean = 0.0, std = 0.02 }
encoder_dropout_time = 1.0
encoder_dropout_length = 0.5
"""
    design = parse_design(text, "mc.toml")
    ctrls = campaign_controllers(design, None, ["none", "kalman"])
    assert ctrls[0] == "design" and ctrls[1][0] == "lqr+kalman"
    res = run_campaign(design, samples=6, seed=3, controllers=ctrls, store=tmp_path / "mc.sqlite")
    assert set(res.controllers) == {"lqr", "lqr+kalman"}
    assert res.controllers["lqr"]["upright_fraction"] == 1.0


def test_a_design_on_its_estimator_is_that_loop_in_a_campaign():
    """``--controllers lqg`` is the LQG loop (its Kalman filter on its sensors), as ``segctrl simulate lqg``
    runs it; ``--estimator kalman`` uses the named design's [estimator] settings (recovery 30 N), and
    a design without one gets the estimator's defaults (recovery 0)."""
    from segctrl.design import load_design
    from segctrl.estimation.loop import OutputFeedback
    from segctrl.robustness.campaign import campaign_controllers, resolve_controllers

    d = load_design("designs/robust.toml")
    lqg, lqr = (c.build(d.params) for c in resolve_controllers(d, ["lqg", "lqr"]))
    assert isinstance(lqg, OutputFeedback) and lqg.estimator.get_params()["recovery"] == 30.0
    assert lqg.sensors().encoder.counts_per_rev == 90 and not isinstance(lqr, OutputFeedback)
    out = dict(e for e in campaign_controllers(d, ["lqg", "lqr"], ["kalman"]))
    assert out["lqg+kalman"].estimator.get_params()["recovery"] == 30.0
    assert out["lqr+kalman"].estimator.get_params()["recovery"] == 0.0
    np.testing.assert_array_equal(out["lqg+kalman"].controller.linear_form().Dc, lqg.controller.linear_form().Dc)
