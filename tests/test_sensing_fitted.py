"""A transporter without some sensors: ``[sensors] fitted = [...]``.

An estimator that needs a sensor the design does not have is refused in one line (exit 2) naming
the estimator, the missing sensor and what is allowed; an observer on a fitted set that is not
detectable names the unobservable modes; one that is detectable (a Kalman filter on gyro +
encoders, no accelerometer) runs, and does not read the sensor that is not there.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from segctrl.cli import main
from segctrl.errors import ControllerError, DesignError, ParameterError
from segctrl.estimation import estimator_class, with_estimator
from segctrl.sensors import Accelerometer, SensorSet

ROOT = Path(__file__).resolve().parents[1]
LQR = (ROOT / "designs" / "lqr.toml").read_text()


def _design(tmp_path, fitted, estimator=None, extra=""):
    text = LQR + f"\n[sensors]\nfitted = {json.dumps(fitted)}\n" + extra
    if estimator is not None:
        text += f'\n[estimator]\ntype = "{estimator}"\n'
    path = tmp_path / f"fitted_{estimator or 'none'}.toml"
    path.write_text(text)
    return path


def _refused(capsys, argv, *fragments):
    code = main([str(a) for a in argv])
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.startswith("segctrl: error: ") and err.count("\n") == 1 and "Traceback" not in err, err
    for frag in fragments:
        assert frag in err, (frag, err)
    return err


def test_sensor_set_fitted_is_validated_and_canonical():
    s = SensorSet(fitted=("encoder", "gyro"))
    assert s.fitted == ("gyro", "encoder") and s.has("gyro") and not s.has("accelerometer")
    assert s.missing(("gyro", "accelerometer", "encoder")) == ["accelerometer"]
    assert SensorSet().fitted == ("gyro", "accelerometer", "encoder")
    for bad, needle in ((("gyroo",), "did you mean 'gyro'"), ((), "at least one"), (("gyro", "gyro"), "twice"),
                        ("gyro", "list of sensor names")):
        with pytest.raises(ParameterError, match=needle):
            SensorSet(fitted=bad)


@pytest.mark.parametrize("estimator,fitted,missing", [
    ("complementary", ["gyro", "encoder"], "needs the accelerometer"),
    ("complementary", ["gyro", "accelerometer"], "needs the encoder"),
    ("complementary", ["gyro"], "needs the accelerometer and the encoder"),
    ("first_order", ["gyro", "encoder"], "needs the accelerometer"),
    ("first_order", ["accelerometer", "encoder"], "needs the gyro"),
])
def test_an_estimator_needing_a_missing_sensor_is_refused(capsys, tmp_path, estimator, fitted, missing):
    path, plain = _design(tmp_path, fitted, estimator), _design(tmp_path, fitted)
    for argv in (["simulate", path, "--t-end", "1"], ["design", path],
                 ["simulate", plain, "--estimator", estimator, "--t-end", "1"]):
        _refused(capsys, argv, str(argv[1]), f"[estimator] {estimator}", f"{estimator} {missing}",
                 f"fitted = {fitted!r}", "complementary needs gyro, accelerometer and encoder",
                 "first_order needs gyro and accelerometer", "kalman and ekf run on any fitted sensors")


def test_first_order_without_encoder_refuses_a_controller_that_feeds_back_speed(capsys, tmp_path):
    path = _design(tmp_path, ["gyro", "accelerometer"], "first_order")
    _refused(capsys, ["simulate", path, "--t-end", "1"], "controller lqr feeds back x, x_dot",
             "first_order cannot estimate without the encoder")
    est = estimator_class("first_order")(sensors=SensorSet(fitted=("gyro", "accelerometer")))
    assert est.estimated_states() == (False, False, True, True)
    form = est.linear_form()
    assert not np.any(form.Ce[:2]) and not np.any(form.De[:2])  # hands on zeros for x and x_dot


@pytest.mark.parametrize("estimator", ["kalman", "ekf"])
@pytest.mark.parametrize("fitted,modes", [
    (["gyro", "accelerometer"], "eigenvalue 1 (multiplicity 2), direction +1 x"),
    (["accelerometer", "encoder"], "eigenvalue 1, direction +1 gyro_bias"),
    (["gyro"], "unobservable modes: eigenvalue 1"),
])
def test_an_observer_on_an_undetectable_fitted_set_names_the_modes(capsys, tmp_path, estimator, fitted, modes):
    path = _design(tmp_path, fitted, estimator)
    _refused(capsys, ["simulate", path, "--t-end", "1"], f"[estimator] {estimator}", "not detectable",
             "unobservable modes", modes)


@pytest.mark.parametrize("estimator", ["kalman", "ekf"])
def test_an_observer_channel_of_a_missing_sensor_is_refused(capsys, tmp_path, estimator):
    path = _design(tmp_path, ["gyro", "encoder"], None,
                   f'\n[estimator]\ntype = "{estimator}"\nchannels = ["encoder", "gyro", "accel_t"]\n')
    _refused(capsys, ["simulate", path, "--t-end", "1"], f"{estimator} needs the accelerometer",
             "fitted = ['gyro', 'encoder']")


def test_a_sensor_table_of_a_sensor_not_fitted_is_refused(capsys, tmp_path):
    path = _design(tmp_path, ["gyro", "encoder"], "kalman", "\n[sensors.accelerometer]\nheight = 0.2\n")
    _refused(capsys, ["simulate", path, "--t-end", "1"], "[sensors] accelerometer", "not fitted")
    for value, needle in (('"gyro"', "not a list"), ('["gyro", "sonar"]', "'sonar'"), ("[]", "at least one")):
        bad = tmp_path / "bad.toml"
        bad.write_text(LQR + f"\n[sensors]\nfitted = {value}\n")
        _refused(capsys, ["simulate", bad, "--t-end", "1"], "[sensors] fitted", needle, "gyro, accelerometer, encoder")


def test_kalman_on_gyro_and_encoders_is_detectable_and_runs(capsys, tmp_path):
    """No accelerometer: the tilt is observable through the wheels' motion (the pendulum couples them)."""
    path = _design(tmp_path, ["gyro", "encoder"], "kalman")
    assert main(["simulate", str(path), "--t-end", "5", "--theta0", "0.05", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["estimator"] == "kalman" and d["ok"]
    assert 0.0 < d["estimation_rms_theta"] < np.deg2rad(1.0)
    assert main(["design", str(path), "--json"]) == 0
    of = json.loads(capsys.readouterr().out)["output_feedback"]
    assert of["stable"] and of["margins"]["F_T"]["phase_margin_deg"] > 30.0
    est = estimator_class("kalman")(sensors=SensorSet(fitted=("gyro", "encoder")))
    assert est.channels_ == ("encoder", "gyro") and est.summary()["channels"] == ["encoder", "gyro"]
    assert not np.any(est.linear_form().Be[:, 2:]) and not np.any(est.linear_form().De[:, 2:])


@pytest.mark.parametrize("estimator", ["kalman", "ekf"])
def test_an_observer_does_not_read_a_sensor_that_is_not_fitted(estimator):
    """The accelerometer's readings (here a 3 m/s^2 bias) change nothing when it is not fitted."""
    from segctrl.controllers.lq import LQR as LQRController
    from segctrl.params import TransporterParams
    from segctrl.simulate.closedloop import simulate
    from segctrl.simulate.scenario import Scenario

    p = TransporterParams()
    runs = []
    for bias in (0.0, 3.0):
        for fitted in (("gyro", "encoder"), ("gyro", "accelerometer", "encoder")):
            sensors = SensorSet(accelerometer=Accelerometer(bias=bias), fitted=fitted)
            loop = with_estimator(LQRController(p), estimator, plant=p, sensors=sensors)
            runs.append(simulate(loop, p, Scenario(t_end=2.0, theta0=0.05, noise_seed=4)))
    without = [r.states for r in runs[0::2]]
    with_acc = [r.states for r in runs[1::2]]
    np.testing.assert_array_equal(without[0], without[1])
    assert np.max(np.abs(with_acc[0] - with_acc[1])) > 1e-4  # the fitted accelerometer's bias does act


def test_the_api_refuses_with_controller_and_design_errors():
    with pytest.raises(ControllerError, match="complementary needs the encoder"):
        with_estimator(_lqr(), "complementary", sensors=SensorSet(fitted=("gyro", "accelerometer")))
    from segctrl.design import parse_design

    with pytest.raises(DesignError, match=r"\[sensors\] fitted"):
        parse_design('[sensors]\nfitted = ["gyro", "lidar"]\n', "x.toml").section("sensors")


def _lqr():
    from segctrl.controllers.lq import LQR as LQRController

    return LQRController()
