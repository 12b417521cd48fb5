"""The CLI on sensors: --estimator, the simulate --json keys, design --json output_feedback, the
shipped LQG and complementary designs, and bad sensor/estimator settings (one line, exit 2)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from segctrl.cli import main

ROOT = Path(__file__).resolve().parents[1]


def _run(capsys, *argv):
    code = main(list(argv))
    out = capsys.readouterr()
    return code, out.out, out.err


def test_simulate_json_has_estimation_keys(capsys):
    code, out, _ = _run(capsys, "simulate", str(ROOT / "designs" / "lqg.toml"), "--t-end", "3", "--theta0", "0.05",
                        "--json")
    assert code == 0
    d = json.loads(out)
    assert d["estimator"] == "kalman"
    for key in ("estimation_rms_theta", "estimation_max_theta", "estimation_rms_speed", "estimation_max_speed"):
        assert 0.0 <= d[key] < 0.5
    code, out, _ = _run(capsys, "simulate", str(ROOT / "designs" / "lqr.toml"), "--t-end", "1", "--json")
    assert json.loads(out)["estimator"] == "none"


def test_estimator_override_on_simulate(capsys):
    code, out, _ = _run(capsys, "simulate", str(ROOT / "designs" / "lqr.toml"), "--t-end", "2",
                        "--estimator", "complementary", "--json")
    assert code == 0 and json.loads(out)["estimator"] == "complementary"


def test_design_json_output_feedback(capsys):
    code, out, _ = _run(capsys, "design", str(ROOT / "designs" / "lqg.toml"), "--json")
    assert code == 0
    d = json.loads(out)
    of = d["output_feedback"]
    assert set(of) >= {"closed_loop_poles", "stable", "margins"}
    assert of["stable"] is True
    # the estimator costs margin: LQR alone vs LQG at the plant input
    lqr = d["margins"]["per_input"]["F_T"]
    lqg = of["margins"]["F_T"]
    assert lqg["disk_margin"]["alpha"] < lqr["disk_margin"]["alpha"]
    assert lqg["gain_margin_upper_db"] < lqr["gain_margin_upper_db"]
    assert max(abs(complex(p["re"], p["im"])) for p in of["closed_loop_poles"]) < 1.0


def test_loop_transfer_recovery_knob():
    """q adds q^2 fictitious F_T noise along the whole input path (the state and the accelerometer, which
    reads the held input): at the plant input the LQR's margins come back, with all three sensors; with
    the encoder and the gyro alone (no input term in the readings) the state alone carries it."""
    from segctrl.controllers.common import plant_model
    from segctrl.controllers.lq import LQR
    from segctrl.estimation import estimator_class, with_estimator
    from segctrl.estimation.analysis import output_feedback
    from segctrl.params import TransporterParams

    slow, fast = estimator_class("kalman")(), estimator_class("kalman")(recovery=300.0)
    assert np.any(fast.H_) and not np.any(slow.H_)
    assert not np.allclose(fast.M_, slow.M_)
    p = TransporterParams()
    model, _ = plant_model(p)

    def margins(settings):
        return output_feedback(with_estimator(LQR(p), "kalman", plant=p, settings=settings), model, p)["margins"]["F_T"]

    plain, recovered = margins({}), margins({"recovery": 300.0})
    gyro_encoder = margins({"recovery": 1e4, "channels": ("encoder", "gyro")})
    assert plain["Ms"] > 4.0 and recovered["Ms"] < 1.2
    for m in (recovered, gyro_encoder):
        assert m["gain_margin_lower_db"] < -8.0 and m["gain_margin_upper_db"] > 26.0
        assert m["phase_margin_deg"] > 60.0 and len(m["crossovers"]["gain"]) == 1


@pytest.mark.parametrize("table,needle", [
    ("[sensors.gyro]\nnoise_density = -1.0\n", "noise_density"),
    ("[sensors.encoder]\ncounts_per_rev = 0\n", "counts_per_rev"),
    ("[sensors.gyro]\nnoise_densty = 1.0\n", "did you mean 'noise_density'"),
    ("[estimator]\ntype = \"kalmann\"\n", "did you mean 'kalman'"),
    ("[estimator]\ntype = \"kalman\"\nchannels = [\"gyro\", \"accel_t\"]\n", "unobservable modes"),
])
def test_bad_sensor_and_estimator_settings_exit_2(capsys, tmp_path, table, needle):
    text = (ROOT / "designs" / "lqr.toml").read_text() + "\n" + table
    f = tmp_path / "bad.toml"
    f.write_text(text)
    code, _, err = _run(capsys, "simulate", str(f), "--t-end", "1")
    assert code == 2
    assert needle in err
    assert len(err.strip().splitlines()) == 1


def test_ride_with_gyro_bias_accuracy():
    """Targets: on the 0 -> 3 -> 5.5 m/s ride with a 1 deg/s gyro bias, tilt error RMS <= 0.5 deg for
    the compensated complementary filter and the Kalman filter; the accelerometer alone is far off."""
    from segctrl.controllers.registry import controller_from_design
    from segctrl.design import load_design
    from segctrl.estimation import with_estimator
    from segctrl.estimation.replay import accelerometer_tilt, estimation_metrics
    from segctrl.sensors import SensorSet
    from segctrl.simulate.closedloop import simulate
    from segctrl.simulate.named_scenarios import named_scenarios as scenarios

    d = load_design(str(ROOT / "designs" / "lqi_speed.toml"))
    ctrl = controller_from_design(d)
    sens = SensorSet().with_gyro_bias(np.deg2rad(1.0))
    ride = scenarios()["ride"]
    for name in ("complementary", "kalman"):
        loop = with_estimator(ctrl, name, plant=d.params, sensors=sens)
        res = simulate(loop, d.params, ride)
        m = estimation_metrics(res, loop)
        assert not res.metrics["tipped"]
        assert np.rad2deg(m["estimation_rms_theta"]) <= 0.5, name
    acc_err = res.states[:, 2] - accelerometer_tilt(res.measurements)
    assert np.rad2deg(np.sqrt(np.mean(acc_err ** 2))) > 2.0
