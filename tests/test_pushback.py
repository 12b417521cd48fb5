"""Pushback: the tilt-back law any balancing controller carries, the rider who feels it, designs/ride_pushback.toml
holding a rider inside the envelope where designs/ride.toml nosedives, and the nosedive Monte Carlo.

The rides run on the slip plant (the envelope's motor) at RK4 substeps of the controller's 10 ms sample time
(the rides' top speeds agree with 1 ms and 5 ms within 0.02 km/h)."""

from __future__ import annotations

import json
import pickle

import numpy as np
import pytest
from cli_support import run_main

from segctrl.controllers.pushback import DutyMeter, PushbackLaw, PushbackSettings
from segctrl.controllers.pushback_wrapper import Pushback
from segctrl.controllers.registry import controller_from_design
from segctrl.design import load_design, shipped_designs
from segctrl.envelope import EnvelopeGrid, envelope, nosedive_fractions, pushback_study, ride_summary
from segctrl.errors import ControllerError, ParameterError
from segctrl.plant.ideal import IdealPlant
from segctrl.plant.registry import plant_spec
from segctrl.rider.batch import RiderBatch
from segctrl.rider.settings import RiderSettings
from segctrl.robustness.campaign import resolve_controllers
from segctrl.robustness.metrics import wilson_interval
from segctrl.simulate.closedloop import simulate, simulate_batch, single_run_setup
from segctrl.simulate.kernel import LinearPolicy, StepPolicy, run_numpy
from segctrl.simulate.pushback import PushbackPolicy, with_pushback
from segctrl.simulate.scenario import Scenario

SUB = 0.01  # one substep per 10 ms sample
RUNS = 6


@pytest.fixture(scope="module")
def design():
    return load_design(shipped_designs()["ride_pushback"])


@pytest.fixture(scope="module")
def study(design):
    return pushback_study(design, RUNS, seed=3, substep=SUB)


@pytest.fixture(scope="module")
def flat_limit(design):
    """The envelope of the design's balance law on the flat for its rider's mass: (speed limit, nosedive) km/h."""
    ctrl = controller_from_design(design)  # the envelope judges its balance law (without the pushback)
    m = float(design.params.rider_mass)
    env = envelope(ctrl, design.params, EnvelopeGrid((0.0, 8.0, 16.0, 20.0, 24.0), (0.0,), (m,)),
                   slip=plant_spec(design), push_steps=1, rounds=1, substep=SUB)
    return float(env.speed_limit_kmh[0, 0]), float(env.nosedive_speed_kmh[0, 0])


# ------------------------------------------------------------------ the rides (the design's claim)
def test_with_pushback_the_rider_who_wishes_30_kmh_is_held_inside_the_envelope(study, flat_limit):
    limit, nose = flat_limit
    r = ride_summary(study["with_pushback"])
    assert study["wish_kmh"] == 30.0 and limit > 15.0
    assert r["ok"] and not r["tipped"]
    assert r["max_speed_kmh"] < limit < nose  # below the speed limit of the envelope, and so the nosedive speed


def test_without_pushback_the_same_rider_nosedives(study, flat_limit):
    r = ride_summary(study["without_pushback"])
    assert r["nosedive"] and r["tip_direction"] == 1 and not r["ok"]
    assert r["max_speed_kmh"] > flat_limit[1]  # he rode past the nosedive speed, and the base could not follow


def test_without_pushback_is_designs_ride_toml(design):
    """The ride without pushback is the controller of designs/ride.toml: the same [controller] table."""
    ride = load_design(shipped_designs()["ride"]).section("controller")
    own = design.section("controller")
    assert own.pushback is not None and ride.pushback is None
    assert (own.type, own.settings) == (ride.type, ride.settings)
    assert design.section("rider") == load_design(shipped_designs()["ride"]).section("rider")


def test_the_platform_tilts_back_and_the_rider_slows(study, design):
    kp = design.section("controller").settings["outer_kp"]  # theta_ref = -kp v: the riding pitch
    angle = design.section("controller").pushback.angle
    off = {k: study[k].states[0, :, 2] + kp * study[k].states[0, :, 1] for k in ("with_pushback", "without_pushback")}
    assert np.nanmin(off["with_pushback"]) < -0.8 * angle  # nose up by the tilt, beyond the riding pitch
    assert np.nanmin(off["without_pushback"]) > -0.01  # no tilt: never nose up beyond it
    assert np.nanmax(study["with_pushback"].wish[0]) < 0.6 * 30.0 / 3.6  # his wish capped once he felt it


# ------------------------------------------------------------------ the Monte Carlo
def test_nosedive_fractions_with_wilson_intervals(study):
    mc = nosedive_fractions(study)
    assert mc["runs"] == RUNS and set(mc["sampled"]) == {"slope_percent", "battery_sag", "rider_mass_kg", "riders"}
    for key in ("with_pushback", "without_pushback"):
        f = mc[key]
        assert f["fraction"] == f["nosedives"] / RUNS
        assert f["wilson95"] == list(wilson_interval(f["nosedives"], RUNS))
    assert mc["without_pushback"]["nosedives"] == RUNS
    assert mc["with_pushback"]["nosedives"] < mc["without_pushback"]["nosedives"]
    sag = study["sag"]
    assert sag[0] == 0.0 and np.all((sag[1:] >= 0.0) & (sag[1:] < 0.2)) and np.ptp(sag[1:]) > 0


def test_each_run_measures_duty_on_its_own_battery(study):
    ctrl = controller_from_design(load_design(shipped_designs()["ride_pushback"]))
    w0 = ctrl.pushback()[1].no_load_speed
    policy = with_pushback(LinearPolicy(ctrl.linear_form()), ctrl.clone(no_load_speed=w0 * (1.0 - study["sag"])),
                           slice(1, 3))
    assert isinstance(policy, PushbackPolicy)
    assert np.allclose(policy.meter.no_load_speed, w0 * (1.0 - study["sag"][1:3]))


# ------------------------------------------------------------------ the law
def _law(n=1, **kw):
    s = PushbackSettings(**{"duty": 0.8, "duty_release": 0.7, "angle": 0.06, "rate": 0.1, **kw})
    return PushbackLaw(s, DutyMeter(0.1, 40.0, 50.0), 0.01, n)


def test_duty_is_back_emf_plus_the_current_against_the_battery():
    m = DutyMeter(0.1, 40.0, 50.0)  # v0 = R w0 = 5 m/s; tau_s / R = 400 N
    assert m.duty(2.5, 0.0) == pytest.approx(0.5)
    assert m.duty(-2.5, 100.0) == pytest.approx(0.75)
    assert DutyMeter(0.1, np.inf, np.inf).duty(3.0, 100.0) == pytest.approx(0.0)


def test_the_tilt_engages_at_its_rate_and_releases_with_hysteresis():
    law = _law()
    for _ in range(30):  # duty 0.84: engaged, 0.001 rad per 10 ms
        law.update(np.array([4.2]))
    assert law.active[0] and law.tilt[0] == pytest.approx(0.03)
    for _ in range(60):
        law.update(np.array([4.2]))
    assert law.tilt[0] == pytest.approx(0.06)  # held at the angle
    for _ in range(100):  # duty 0.74: between release and engage, still engaged (hysteresis)
        law.update(np.array([3.7]))
    assert law.active[0] and law.tilt[0] == pytest.approx(0.06)
    for _ in range(20):  # duty 0.6: released, back at the same rate
        law.update(np.array([3.0]))
    assert not law.active[0] and law.tilt[0] == pytest.approx(0.04)


def test_the_current_term_engages_it_standing_still_uphill_and_a_speed_threshold_too():
    law = _law()
    law.applied(np.array([330.0]))  # 330 N of 400: duty 0.825
    law.update(np.array([0.0]))
    assert law.active[0]
    law = _law(duty=1.0, duty_release=0.9, speed_kmh=10.0)
    law.update(np.array([10.0 / 3.6]))
    assert law.active[0] and law.settings.speed_release_kmh == pytest.approx(9.0)


def test_the_stepped_path_and_the_batched_path_run_the_same_law(design):
    """Pushback.step (a controller stepped one run at a time) and PushbackPolicy around the linear form
    give the same run (ideal plant, from 5 m/s: duty 0.87, engaged until the vehicle has slowed)."""
    ctrl = controller_from_design(design)
    sc = Scenario(t_end=2.0, x_dot0=5.0)
    runs, tilts = [], []
    for policy in (StepPolicy(ctrl), with_pushback(LinearPolicy(ctrl.linear_form()), ctrl)):
        setup, _ = single_run_setup(ctrl, design.params, sc, substep=SUB)
        tilt = []
        policy.set_upright = lambda alive, p=policy, out=tilt: out.append(  # type: ignore[method-assign]
            None if p.tilt_back() is None else float(p.tilt_back()[0]))
        runs.append(run_numpy(setup, IdealPlant(design.params), policy, record=True))
        tilts.append(np.array([np.nan if v is None else v for v in tilt]))
    assert np.allclose(runs[0]["states"], runs[1]["states"], atol=1e-9)
    assert np.allclose(tilts[0][1:], tilts[1][1:])
    assert np.nanmax(tilts[1]) == pytest.approx(0.06) and tilts[1][-1] < 0.06  # engaged to the angle, released
    plain = simulate(ctrl.without_pushback(), design.params, sc, substep=SUB)
    pushed = simulate(ctrl, design.params, sc, substep=SUB)
    assert pushed.states[-1, 2] < plain.states[-1, 2] - 0.03  # the platform nose up by the tilt


def test_the_engine_runs_the_pushback_in_numpy_even_for_a_linear_law(design):
    ctrl = controller_from_design(design)
    b = simulate_batch(ctrl, design.params, [Scenario(t_end=0.5, x_dot0=5.0)] * 2)
    assert b.engine == "numpy"
    with pytest.raises(ParameterError, match="pushback"):
        simulate(ctrl, design.params, Scenario(t_end=0.1), method="solve_ivp")
    with pytest.raises(ParameterError, match="does not run a pushback"):
        simulate_batch(ctrl, design.params, [Scenario(t_end=0.1)], engine="numba")


def test_the_wrapper_is_a_controller_with_the_capability_declared(design):
    ctrl = controller_from_design(design)
    law = ctrl.without_pushback()
    assert isinstance(ctrl, Pushback) and law.pushback() is None and law.tilt_back() == 0.0
    assert law.without_pushback() is law
    assert ctrl.linear_form() is law.linear_form() and ctrl.tracks_speed == law.tracks_speed
    twin = pickle.loads(pickle.dumps(ctrl))
    assert twin.pushback()[0] == ctrl.pushback()[0] and twin.stall_torque == ctrl.stall_torque
    assert ctrl.summary()["pushback"]["angle"] == 0.06
    with pytest.raises(ControllerError, match="without pushback"):
        Pushback(ctrl, settings=PushbackSettings(), wheel_radius=0.127, stall_torque=50.8, no_load_speed=45.0)


def test_montecarlo_runs_the_design_with_its_pushback(design):
    (choice,) = resolve_controllers(design, ["design"])
    assert choice.build(design.params).pushback() is not None


# ------------------------------------------------------------------ the rider who feels it
def test_the_rider_caps_his_wish_at_his_speed_while_tilted_and_keeps_it():
    rider = RiderSettings(speed_profile=((0.0, 30.0),))
    batch = RiderBatch([rider, rider], 0.01)
    batch.step(0, 0.0, np.zeros(2), np.array([4.0, 4.0]))
    assert np.allclose(batch.wish, 30.0 / 3.6)
    batch.feel_tilt(np.array([0.01, 0.0]))  # the first rider feels a tilt
    batch.step(1, 0.01, np.zeros(2), np.array([4.0, 4.0]))
    batch.step(2, 0.02, np.zeros(2), np.array([3.5, 3.5]))
    assert batch.wish[0] == pytest.approx(3.5) and batch.wish[1] == pytest.approx(30.0 / 3.6)
    batch.feel_tilt(np.array([0.0, 0.0]))  # released: he keeps the limit
    batch.step(3, 0.03, np.zeros(2), np.array([3.8, 3.8]))
    assert batch.wish[0] == pytest.approx(3.5)
    batch.feel_tilt(None)  # no pushback in the loop: nothing changes
    batch.step(4, 0.04, np.zeros(2), np.array([3.8, 3.8]))
    assert batch.wish[0] == pytest.approx(3.5)


# ------------------------------------------------------------------ bad input
BAD = [("angle", "0.5", "angle = 0.5 rad: must be in (0, 0.35] rad"),
       ("angle", "0", "angle = 0 rad: must be in (0, 0.35] rad"),
       ("duty", "1.2", "duty = 1.2: must be in (0, 1]"),
       ("rate", "-1", "rate = -1 rad/s: must be in (0, 2] rad/s"),
       ("speed_kmh", "200", "speed_kmh = 200 km/h: must be in (0, 180] km/h"),
       ("duty_release", "0.9", "duty_release = 0.9: must be below duty = 0.8"),
       ("nose", "1", "[controller.pushback] nose: unknown key")]


@pytest.mark.parametrize(("key", "value", "said"), BAD)
def test_bad_pushback_is_one_line_and_exit_2(capsys, tmp_path, design, key, value, said):
    lines = [ln for ln in design.text.splitlines() if not ln.startswith(f"{key} ")]
    lines.insert(lines.index("[controller.pushback]") + 1, f"{key} = {value}")
    path = tmp_path / "bad.toml"
    path.write_text("\n".join(lines) + "\n")
    r = run_main(capsys, "simulate", str(path))
    assert r.returncode == 2 and r.stdout == ""
    err = r.stderr.strip()
    assert err.startswith("segctrl: error: ") and "\n" not in err and said in err and "[controller.pushback]" in err


def test_hysteresis_inverted_in_python_names_both():
    with pytest.raises(ParameterError, match=r"speed_release_kmh = 12.0 km/h: must be below speed_kmh = 10.0"):
        PushbackSettings(speed_kmh=10.0, speed_release_kmh=12.0)


def test_bad_ride_options_are_refused_before_any_run(capsys):
    for args, said in ((("--wish", "0"), "--wish = 0.0 km/h: must be in (0, 90] km/h"),
                       (("--montecarlo", "0"), "--montecarlo"), (("--substep", "0.5"), "--substep = 0.5 s")):
        r = run_main(capsys, "envelope", "designs/ride_pushback.toml", "--rides", *args)
        assert r.returncode == 2 and said in r.stderr and r.stderr.count("\n") == 1


def test_cli_rides_json_keys(capsys, monkeypatch, study):
    monkeypatch.setattr("segctrl.envelope.pushback_study", lambda *a, **k: study)  # the module's rides, not again
    r = run_main(capsys, "envelope", "designs/ride_pushback.toml", "--no-push", "--speeds", "0,20", "--slopes", "0",
                 "--masses", "51.5", "--rides", "--substep", "0.01", "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["pushback"]["duty"] == 0.8
    rides = out["pushback_rides"]
    assert rides["with_pushback"]["ok"] and rides["without_pushback"]["nosedive"]
    assert "nosedive_montecarlo" not in out
    r = run_main(capsys, "envelope", "designs/ride_pushback.toml", "--no-push", "--speeds", "0,20", "--slopes", "0",
                 "--masses", "51.5", "--montecarlo", str(RUNS), "--json")
    mc = json.loads(r.stdout)["nosedive_montecarlo"]
    assert set(mc["with_pushback"]) == {"nosedives", "fraction", "wilson95", "tipped_backward", "ok", "max_speed_kmh"}
    assert mc["runs"] == RUNS and "pushback_rides" not in json.loads(r.stdout)


@pytest.mark.parametrize("target", [("c",), ("c", "--output-units", "wheel_torque"), ("matlab",)])
def test_an_export_says_the_pushback_is_left_out(capsys, tmp_path, target):
    """The exported law is the balance law alone: a design carrying a pushback is told so (stderr and JSON),
    one without is not."""
    r = run_main(capsys, "export", "designs/ride_pushback.toml", "--target", *target, "--out", str(tmp_path / "pb"),
                 "--json")
    assert r.returncode == 0, r.stderr
    said = [w for w in json.loads(r.stdout)["warnings"] if "pushback" in w]
    assert len(said) == 1 and "without it" in said[0] and said[0] in r.stderr, (r.stderr, said)
    r = run_main(capsys, "export", "designs/ride.toml", "--target", *target, "--out", str(tmp_path / "plain"), "--json")
    assert r.returncode == 0 and "pushback" not in r.stderr and not any(
        "pushback" in w for w in json.loads(r.stdout)["warnings"]), r.stderr
