"""The studio on sensors (no web framework): estimator and sensor settings, the output-feedback
loop exactly as ``segctrl design`` reports it, the responses and Monte Carlo through the estimator."""

from __future__ import annotations

import json
import tomllib

import numpy as np
import pytest

from segctrl.cli import main
from segctrl.studio.model import StudioSession, linear_views, quick_montecarlo, recompute, responses
from segctrl.toml_text import dumps


def _cli(capsys, *args) -> dict:
    assert main(["design", *map(str, args), "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def _json(obj):
    return json.loads(json.dumps(obj, default=float))


def test_kalman_views_are_segctrl_design_output_feedback_and_save_reproduces_them(tmp_path, capsys):
    s = StudioSession("lqr", start_dir=tmp_path)
    assert s.estimator_type == "none" and s.loop is s.controller
    assert linear_views(s.design, s.controller, s.loop)["output_feedback"] is None
    assert s.switch_estimator("kalman") is None
    assert s.estimator_type == "kalman" and s.loop.estimator.name == "kalman" and s.is_linear
    views = linear_views(s.design, s.controller, s.loop)
    of = _json(views["report"]["output_feedback"])
    # the shipped LQR with --estimator kalman: the same loop, the same numbers, the same warnings
    cli = _cli(capsys, "lqr", "--estimator", "kalman")
    assert cli["output_feedback"] == of
    assert views["report"]["warnings"] == cli["warnings"] == views["output_feedback"]["warnings"]
    assert any("phase margin" in w for w in cli["warnings"])  # the Kalman filter without recovery: below the floor
    assert s.set_many({"estimator.force_noise": "35.0", "sensors.gyro.bias": "0.02",
                       "sensors.encoder.counts_per_rev": "360"}) is None
    views = linear_views(s.design, s.controller, s.loop)
    of2 = _json(views["report"]["output_feedback"])
    assert of2 != of
    saved = s.save("kalman.toml")
    doc = tomllib.loads(saved.read_text())
    assert doc["estimator"] == {"type": "kalman", "force_noise": 35.0}
    assert doc["sensors"] == {"gyro": {"bias": 0.02}, "encoder": {"counts_per_rev": 360}}
    cli = _cli(capsys, saved)
    assert cli["output_feedback"] == of2 and cli["gains"] == _json(views["report"]["gains"])
    assert cli["margins"] == _json(views["report"]["margins"])      # the state-feedback margins beside them
    # the page's data: poles in z and s of the same loop, Bode of each driven input
    ofv = views["output_feedback"]
    assert ofv["poles"]["z_re"] == [p["re"] for p in of2["closed_loop_poles"]]
    assert set(ofv["bode"]) == set(of2["margins"]) == {"F_T"}


def test_the_output_feedback_loop_agrees_with_python_control():
    """Independent checks: the separation principle (the dLQR's poles from python-control are
    poles of the loop with its Kalman filter) and the Bode data (python-control's response of
    the broken loop)."""
    import control
    from scipy.signal import cont2discrete

    from segctrl.estimation.analysis import output_feedback_loop
    from segctrl.linearization import upright_closed_form

    s = StudioSession("lqr")
    assert s.switch_estimator("kalman") is None
    views = linear_views(s.design, s.controller, s.loop)
    lin = upright_closed_form(s.design.params)
    Ad, Bd, *_ = cont2discrete((np.asarray(lin.A), np.asarray(lin.B)[:, :1], np.eye(4), np.zeros((4, 1))), 0.01,
                               method="zoh")
    K, _, _ = control.dlqr(Ad, Bd, np.diag(1 / np.array([1.0, 1.0, 0.1, 0.5]) ** 2), np.array([[1 / 100.0**2]]))
    lqr_poles = np.linalg.eigvals(Ad - Bd @ K)
    of_poles = np.array([complex(p["re"], p["im"]) for p in views["report"]["output_feedback"]["closed_loop_poles"]])
    for p in lqr_poles:
        assert np.min(np.abs(of_poles - p)) < 1e-6, (p, of_poles)
    C, D, _ = s.loop.sensors().linear_output(lin, s.design.params.gravity, theta_star=0.0)
    L = output_feedback_loop(lin, C, D, s.loop.linear_form(), 0)
    w = np.array(views["output_feedback"]["bode"]["F_T"]["omega"])[::40]
    want = 20 * np.log10(np.abs(np.asarray(control.frequency_response(L, w).complex).reshape(-1)))
    np.testing.assert_allclose(np.array(views["output_feedback"]["bode"]["F_T"]["mag_db"])[::40], want, atol=1e-6)


@pytest.mark.parametrize("kind", ["first_order", "complementary", "kalman", "ekf"])
def test_every_estimator_shows_its_settings_with_units_and_ranges(kind):
    from segctrl.estimation.registry import estimator_class

    s = StudioSession("lqr")
    assert s.switch_estimator(kind) is None
    by = {x.name: x for x in s.settings()}
    for key in estimator_class(kind).SETTINGS:
        assert f"estimator.{key}" in by
    assert "gyro constant bias, in [-1, 1] rad/s" in by["sensors.gyro.bias"].doc
    assert by["sensors.gyro.bias"].value == repr(np.pi / 180 * 0.5)
    assert "accelerometer noise density, in [1e-12, 1] m/s^2/sqrt(Hz)" in by["sensors.accelerometer.noise_density"].doc
    assert s.switch_estimator("none") is None and "estimator" not in s.doc
    assert not any(n.startswith(("estimator.", "sensors.")) for n in (x.name for x in s.settings()))


#: (estimator, setting, the range its doc states, a value just outside it, the bound itself or a value inside)
BOUNDS = [
    ("kalman", "estimator.force_noise", "(N), in [0, 1000000] N", "-1e-9", "0.0"),
    ("kalman", "estimator.lean_noise", "(rad), in [0, pi/2] rad", "-1e-9", "0.0"),
    ("kalman", "estimator.bias_walk", "(rad/s/sqrt(s)), in (0, 1] rad/s/sqrt(s)", "0.0", "1e-6"),
    ("kalman", "estimator.recovery", "in [0, 1000000] N", "-1e-9", "0.0"),
    ("kalman", "estimator.channels", "at least one", "[]", '["encoder", "gyro"]'),
    ("complementary", "estimator.crossover", "(rad/s), at most 1/dt, in (0, 100000] rad/s", "0.0",
     "100.0"),  # dt = 0.01 s
    ("complementary", "estimator.crossover", "(rad/s), at most 1/dt, in (0, 100000] rad/s", "100.5", "0.5"),
    ("complementary", "estimator.bias_bandwidth", "(rad/s), at most the crossover; 0: none, in [0, 100000] rad/s",
     "1.01", "1.0"),
    ("complementary", "estimator.speed_bandwidth", "(rad/s), at most 1/dt, in (0, 100000] rad/s", "100.5", "100.0"),
    ("first_order", "estimator.crossover", "(rad/s), at most 1/dt: alpha = tau / (tau + dt), in (0, 100000] rad/s",
     "0.0", "100.0"),
    ("ekf", "estimator.n_sub", "in [1, 100] steps", "101", "1"),
    ("kalman", "sensors.gyro.bias", "gyro constant bias, in [-1, 1] rad/s", "1.0001", "-1.0"),
    ("kalman", "sensors.gyro.noise_density", "noise density, in [1e-12, 0.1] rad/s/sqrt(Hz)", "0.0", "1e-9"),
    ("kalman", "sensors.gyro.bias_random_walk", "bias random walk, in [0, 1] rad/s/sqrt(s)", "-1e-9", "0.0"),
    ("kalman", "sensors.accelerometer.bias", "on both axes, in [-5, 5] m/s^2", "-5.0001", "5.0"),
    ("kalman", "sensors.accelerometer.height", "above the axle, in [-2, 2] m", "2.0001", "-2.0"),
    ("kalman", "sensors.encoder.counts_per_rev", "in [1, 100000000] counts/rev", "0", "1"),
]


@pytest.mark.parametrize(("kind", "name", "stated", "refused", "accepted"), BOUNDS)
def test_the_stated_ranges_are_the_checked_ones(kind, name, stated, refused, accepted):
    s = StudioSession("lqr")
    assert s.switch_estimator(kind) is None
    assert stated in {x.name: x.doc for x in s.settings()}[name]
    text = s.toml()
    error = s.set(name, refused)
    assert error is not None and "\n" not in error and s.toml() == text
    assert s.set(name, accepted) is None, s.set(name, accepted)


def test_a_bad_estimator_or_sensor_value_is_the_cli_message(tmp_path, capsys):
    path = tmp_path / "mine.toml"
    s = StudioSession("lqr", start_dir=tmp_path)
    assert s.switch_estimator("kalman") is None
    path.write_text(s.toml())
    s = StudioSession(path, start_dir=tmp_path)
    gains = s.controller.K_.copy()
    text = s.toml()
    for name, value in (("estimator.force_noise", "-1"), ("sensors.gyro.bias", "5"),
                        ("estimator.form", '"bogus"'), ("estimator.channels", '["gyro"]'),
                        ("sensors.encoder.counts_per_rev", "0"), ("estimator.nonsense", "1")):
        error = s.set(name, value)
        assert error is not None and "\n" not in error
        assert s.toml() == text and np.array_equal(s.controller.K_, gains)
        doc = tomllib.loads(text)
        *tables, key = name.split(".")
        t = doc
        for p in tables:
            t = t.setdefault(p, {})
        t[key] = tomllib.loads(f"v = {value}")["v"]
        bad = tmp_path / "bad.toml"
        bad.write_text(dumps(doc))
        assert main(["design", str(bad)]) == 2
        cli = capsys.readouterr().err.strip().removeprefix("segctrl: error: ")
        assert error == cli.replace(str(bad), str(path))
    assert "must be one of none, first_order" in s.switch_estimator("kalmann")
    assert s.estimator_type == "kalman"


def test_responses_run_on_the_sensors_through_the_estimator():
    from segctrl.estimation.replay import estimation_metrics
    from segctrl.simulate.closedloop import simulate
    from segctrl.simulate.named_scenarios import named_scenarios as scenarios

    s = StudioSession("lqr")
    on_states = responses(s.design, s.loop)["runs"]["tilt"]
    assert "theta_hat" not in on_states
    assert s.switch_estimator("kalman") is None
    r = responses(s.design, s.loop)
    tilt = r["runs"]["tilt"]
    single = simulate(s.loop, s.design.params, scenarios()["tilt"])     # one run, stepped, not the batch engine
    assert tilt["verdict"] == single.verdict()
    want = estimation_metrics(single, s.loop)            # compiled batch kernel vs numpy: rounding only
    assert tilt["estimation"]["estimator"] == want.pop("estimator") == "kalman"
    assert {k: tilt["estimation"][k] for k in want} == pytest.approx(want, rel=1e-9)
    assert tilt["theta"] != on_states["theta"]
    assert len(tilt["theta_hat"]) == len(tilt["t"])
    # the estimate drawn is the one the loop used: its error is the metric segctrl simulate reports
    err = np.array(tilt["theta"]) - np.array(tilt["theta_hat"])
    assert np.sqrt(np.mean(err ** 2)) == pytest.approx(want["estimation_rms_theta"], rel=1e-9)
    assert 0 < tilt["estimation"]["estimation_rms_theta"] < 0.05
    # the gyro bias the filter does not see moves the loop
    assert s.set("sensors.gyro.bias", "0.1") is None
    assert responses(s.design, s.loop)["runs"]["tilt"]["theta"] != tilt["theta"]


def test_recompute_hands_the_state_feedback_views_before_the_output_feedback():
    s = StudioSession("lqg")
    calls = []
    views, resp = recompute(s.design, s.controller, s.loop, on_views=lambda v: calls.append(("views", v)),
                            on_output_feedback=lambda of: calls.append(("of", of)))
    assert [c[0] for c in calls] == ["views", "of"]
    assert "output_feedback" not in calls[0][1]["report"]
    assert views["report"]["output_feedback"] == calls[1][1]["report"]
    assert "estimation" in resp["runs"]["ride"]


def test_quick_montecarlo_on_the_estimator_is_the_campaign_with_that_estimator(tmp_path):
    from segctrl.design import load_design
    from segctrl.robustness import run_campaign
    from segctrl.robustness.campaign import campaign_controllers

    s = StudioSession("robust")
    assert s.switch_estimator("kalman") is None
    mc = quick_montecarlo(s.design, s.loop, samples=60, chunk=30)
    robust = load_design("robust")          # segctrl montecarlo robust --estimator kalman, the same samples
    res = run_campaign(robust, samples=60, controllers=campaign_controllers(robust, ["design"], ["kalman"]),
                       store=tmp_path / "mc.sqlite")
    (summary,) = res.controllers.values()
    assert mc["samples"] == 60
    assert mc["ok_fraction"] == summary["ok_fraction"] and mc["upright_fraction"] == summary["upright_fraction"]
