"""A Refloat firmware tune in the loop: the XML, the law at its loop rate, the drive's conversions, every command."""

from __future__ import annotations

import json
import math
import pickle
from pathlib import Path

import numpy as np
import pytest

from segctrl.controllers.refloat import Refloat, check_loop_rate
from segctrl.controllers.refloat_batch import RefloatPolicy
from segctrl.controllers.refloat_config import MODELLED, RefloatTune, read_tune
from segctrl.errors import ParameterError, SegctrlError
from segctrl.params import TransporterParams
from tests.cli_support import run_main

ROOT = Path(__file__).resolve().parents[1]
TUNE = ROOT / "examples" / "refloat_transporter.xml"
DESIGN = ROOT / "examples" / "refloat_transporter.toml"


@pytest.fixture(scope="module")
def ctrl() -> Refloat:
    return Refloat(TransporterParams(), config=str(TUNE))


def _tune_file(tmp_path: Path, text: str, name: str = "t.xml") -> Path:
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


# ------------------------------------------------------------------ the file
def test_the_example_tune_reads_with_its_units_and_ignored_settings():
    t = read_tune(TUNE)
    assert (t.kp, t.ki, t.kp2, t.ki_limit, t.hertz) == (6.0, 0.002, 1.2, 30.0, 500.0)
    assert (t.tiltback_duty, t.tiltback_duty_angle, t.tiltback_speed) == (0.7, 4.0, 18.0)
    assert t.ignored == ("atr_strength_up", "torquetilt_strength")
    w = t.warning()
    assert w is not None and "atr_strength_up, torquetilt_strength" in w and "modelled" in w


def test_lights_and_haptics_are_counted_not_listed(tmp_path):
    t = read_tune(_tune_file(tmp_path, "<RefloatConfig><kp>10</kp><leds.on>1</leds.on><haptic.duty.strength>0"
                                       "</haptic.duty.strength></RefloatConfig>"))
    assert t.ignored == () and t.ignored_other == 2 and t.kp == 10.0


@pytest.mark.parametrize(("text", "match"), [
    ("this is not xml", "not an XML file"),
    ("<VescConfig><kp>1</kp></VescConfig>", "root element <VescConfig>"),
    ("<RefloatConfig><kp_typo>1</kp_typo></RefloatConfig>", "unknown element <kp_typo>"),
    ("<RefloatConfig><kp>50</kp></RefloatConfig>", r"<kp> = 50.*\[0, 40\]"),
    ("<RefloatConfig><hertz>20</hertz></RefloatConfig>", "<hertz>"),
    ("<RefloatConfig><ki>fast</ki></RefloatConfig>", "<ki> = 'fast': expected a number"),
    ("<RefloatConfig><kp>1</kp><kp>2</kp></RefloatConfig>", "<kp> given twice"),
])
def test_bad_firmware_files_name_the_element(tmp_path, text, match):
    with pytest.raises(ParameterError, match=match):
        read_tune(_tune_file(tmp_path, text))


def test_a_loop_rate_the_plant_step_cannot_represent_is_refused():
    assert check_loop_rate(500.0) == pytest.approx(0.002)
    assert check_loop_rate(1000.0) == pytest.approx(0.001)
    with pytest.raises(ParameterError, match=r"<hertz> = 832 Hz.*not a whole multiple of the plant's 1 ms"):
        check_loop_rate(832.0)
    with pytest.raises(ParameterError, match="<hertz> = 4000 Hz"):
        check_loop_rate(4000.0)  # 0.25 ms: shorter than the step


@pytest.mark.parametrize(("body", "needle"), [
    ("not xml at all", "not an XML file"),
    ("<RefloatConfig><kp2>9</kp2></RefloatConfig>", "<kp2> = 9"),
    ("<RefloatConfig><hertz>832</hertz></RefloatConfig>", "<hertz> = 832 Hz"),
    ("<RefloatConfig><atr_strenght_up>1</atr_strenght_up></RefloatConfig>", "unknown element <atr_strenght_up>"),
])
def test_bad_firmware_file_in_a_design_is_one_line_exit_2(capsys, tmp_path, body, needle):
    _tune_file(tmp_path, body, "tune.xml")
    design = tmp_path / "d.toml"
    design.write_text('name = "d"\n[controller]\ntype = "refloat"\nconfig = "tune.xml"\n', encoding="utf-8")
    r = run_main(capsys, "design", str(design))
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], r.stderr


# ------------------------------------------------------------------ the law
def test_the_local_form_is_the_law_near_upright(ctrl):
    """Small measurements (no clamp, no pushback, no booster): the step equals its DiscreteLinearForm to rounding."""
    rng = np.random.default_rng(4)
    form = ctrl.local_linear_form()
    ctrl.reset()
    z = form.z0.copy()
    for k in range(200):
        y = np.r_[0.0, 0.0, 1e-3 * rng.standard_normal(2)]
        w = np.r_[y, 0.0]
        u_form = form.output(z, w)
        z = form.update(z, w, u_form, u_form)
        assert ctrl.step(y, k * ctrl.dt) == pytest.approx(u_form, rel=1e-9, abs=1e-12)


def test_the_conversions_are_the_drives(ctrl):
    c = ctrl.conversions()
    assert c["thrust_per_amp_N"] == pytest.approx(1.2 / 0.127)  # tau = k_t I, F = tau / R
    assert c["current_max_A"] * c["thrust_per_amp_N"] == pytest.approx(400.0)  # thrust_max R / k_t
    # a forward fall (theta > 0, nose down in the firmware's frame) asks for forward current
    ctrl.reset()
    assert ctrl.step(np.array([0.0, 0.0, 0.05, 0.0]), 0.0)[0] > 0


def test_duty_pushback_tilts_the_nose_up_at_its_rate(ctrl):
    """At 4.5 m/s the duty |omega|/omega_0 = 0.79 > 0.7: the setpoint rises at 3 deg/s to 4 deg, nose up."""
    ctrl.reset()
    steps = round(1.0 / ctrl.dt)
    for k in range(steps):
        ctrl.step(np.array([0.0, 4.5, 0.0, 0.0]), k * ctrl.dt)
    assert ctrl.duty(4.5, 0.0) == pytest.approx(4.5 / (0.127 * 45.0))
    p = ctrl.batch_policy()
    p.reset(1)
    for k in range(3 * steps):
        u = p.command(np.array([[0.0, 4.5, 0.0, 0.0, 0.0]]), k * ctrl.dt)
    assert p.setpoint[0] == pytest.approx(4.0)   # the pushback angle, reached after 4/3 s
    assert u[0, 0] > 0  # level board below a nose-up setpoint: the firmware drives to raise the nose
    # below the thresholds (slow, little current: the board at its setpoint) it returns at 1 deg/s
    p.current[:], p.i[:] = 0.0, 0.0
    for k in range(steps):
        p.command(np.array([[0.0, 1.0, -math.radians(p.setpoint[0]), 0.0, 0.0]]), k * ctrl.dt)
    assert p.setpoint[0] == pytest.approx(3.0)


def test_integral_limit_and_booster(tmp_path):
    t = _tune_file(tmp_path, "<RefloatConfig><kp>0</kp><kp2>0</kp2><ki>0.5</ki><ki_limit>7</ki_limit>"
                             "<hertz>500</hertz><booster_current>20</booster_current><booster_angle>2</booster_angle>"
                             "<booster_ramp>2</booster_ramp><tiltback_duty>1</tiltback_duty></RefloatConfig>")
    c = Refloat(TransporterParams(), config=str(t))
    p = c.batch_policy()
    p.reset(1)
    for k in range(2000):
        p.command(np.array([[0.0, 0.0, math.radians(5.0), 0.0, 0.0]]), k * c.dt)
    assert p.i[0] == pytest.approx(7.0)         # clamped at ki_limit
    assert p.booster[0] == pytest.approx(20.0, rel=1e-6)   # 5 deg > 2 + 2: the full booster
    assert p.current[0] == pytest.approx(27.0, rel=1e-6)


def test_batched_runs_equal_single_runs(ctrl):
    rng = np.random.default_rng(0)
    W = rng.standard_normal((50, 3, 5)) * np.array([1, 3, 0.2, 1, 0])
    batch = ctrl.batch_policy()
    batch.reset(3)
    ub = np.array([batch.command(W[k], k * ctrl.dt) for k in range(50)])
    for j in range(3):
        ctrl.reset()
        us = np.array([ctrl.step(W[k, j, :4], k * ctrl.dt) for k in range(50)])
        assert np.array_equal(us, ub[:, j])


def test_parameters_round_trip(ctrl):
    params = ctrl.get_params()
    assert params["config"] == str(TUNE)
    twin = pickle.loads(pickle.dumps(ctrl))
    assert twin.tune_ == ctrl.tune_ and twin.dt == ctrl.dt == 0.002
    assert ctrl.clone(torque_constant=2.4).thrust_per_amp_ == pytest.approx(2 * ctrl.thrust_per_amp_)
    with pytest.raises(SegctrlError, match=r"dt = 0\.01 s: the tune's loop rate sets it"):
        Refloat(config=str(TUNE), dt=0.01)


def test_protocol(ctrl):
    from segctrl.controllers.registry import CONTROLLER_TYPES

    assert "refloat" in CONTROLLER_TYPES
    assert ctrl.linear_form() is None and ctrl.local_linear_form() is not None
    assert ctrl.actuators() == ("F_T",) and ctrl.tracks_speed is False and ctrl.ridden and "rider" in ctrl.speed_note
    assert isinstance(ctrl.batch_policy(), RefloatPolicy)
    assert set(RefloatTune().to_dict()) >= set(MODELLED)


# ------------------------------------------------------------------ the drive in motor terms
def test_thrust_limit_follows_from_the_motor_terms():
    from segctrl.controllers.registry import controller_from_design, thrust_limit_note
    from segctrl.design import parse_design

    text = ('name = "hb"\n[controller]\ntype = "lqi"\ninputs = "F_T"\n[plant]\ntype = "slip"\n'
            'wheel_torque_max = 30.0\n')
    d = parse_design(text)
    assert controller_from_design(d).limits_.thrust_max == pytest.approx(30.0 / 0.127)
    assert "from the motor terms (wheel_torque_max = 30)" in thrust_limit_note(d)
    given = parse_design(text.replace('[plant]', '[controller.limits]\nthrust_max = 200.0\n[plant]'))
    assert controller_from_design(given).limits_.thrust_max == 200.0 and thrust_limit_note(given) is None
    assert thrust_limit_note(parse_design('name = "x"\n[controller]\ntype = "lqr"\n')) is None


# ------------------------------------------------------------------ every command
def test_design_reports_the_local_margins_and_the_warning(capsys):
    r = run_main(capsys, "design", str(DESIGN), "--json")
    assert r.returncode == 0, r.stderr
    rep = json.loads(r.stdout)
    assert rep["controller"] == "refloat" and rep["dt"] == 0.002
    m = rep["local_margins"]
    assert m["phase_margin_deg"] == pytest.approx(56.25, abs=0.05) and rep["local_stable"]
    assert m["gain_crossover_rad_s"] == pytest.approx(9.08, abs=0.05)
    assert rep["limits"]["thrust_max"] == pytest.approx(42.0 * 1.2 / 0.127)
    assert "motor terms" in rep["limits"]["thrust_max_from"]
    assert any("atr_strength_up" in w for w in rep["warnings"])
    assert "warning:" in r.stderr and "not modelled (ignored)" in r.stderr


def test_simulate_catches_a_tilt(capsys):
    r = run_main(capsys, "simulate", str(DESIGN), "--theta0", "0.1", "--t-end", "3", "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["time_upright"] == pytest.approx(3.0) and out["upright"] and out["settling_time"] < 1.0
    assert out["peak_thrust"] < 396.9  # within the current limit times k_t / R


def test_envelope_thrust_balance_and_honest_refusal(capsys):
    r = run_main(capsys, "envelope", str(DESIGN), "--no-push", "--speeds", "0,10,20,30", "--slopes", "0,10",
                 "--json")
    assert r.returncode == 0, r.stderr
    env = json.loads(r.stdout)
    lqi = json.loads(run_main(capsys, "envelope", "lqi_speed", "--no-push", "--speeds", "0,10,20,30", "--slopes",
                              "0,10", "--json").stdout)
    # the nosedive is the motor's: the tune's drive (50.4 N m, 45 rad/s) against the default (50.8 N m)
    np.testing.assert_allclose(env["nosedive_speed_kmh"], lqi["nosedive_speed_kmh"], atol=0.15)
    assert env["thrust_max_N"] == pytest.approx(396.85, abs=0.01)
    refused = run_main(capsys, "envelope", str(DESIGN), "--quick")
    assert refused.returncode == 2 and len(refused.stderr.strip().splitlines()) == 1
    assert "the rider leans to ride" in refused.stderr and "--no-push" in refused.stderr


def test_the_engine_batches_it(ctrl):
    """Monte Carlo's path: the engine steps the policy for a chunk of runs, each run equal to its single run."""
    from segctrl.simulate import Scenario, simulate
    from segctrl.simulate.closedloop import is_batched, simulate_batch

    assert is_batched(ctrl)
    scen = [Scenario(t_end=1.0, theta0=0.1), Scenario(t_end=1.0, theta0=-0.05)]
    b = simulate_batch(ctrl, TransporterParams(), scen, keep_trajectories=True)
    one = simulate(ctrl, TransporterParams(), scen[1])
    np.testing.assert_allclose(b.states[1][-1], one.states[-1], rtol=1e-9, atol=1e-12)
    assert not np.any(b.metrics["tipped"])
