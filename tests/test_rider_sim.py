"""The rider in the simulated loop: his wish, his delayed lean, his ride on the nonlinear plant, and the CLI."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
from cli_support import run_main

from segctrl.design import load_design, parse_design
from segctrl.estimation.settings import loop_from_design
from segctrl.rider.batch import RiderBatch, lean_response
from segctrl.rider.settings import RiderSettings
from segctrl.rider.wish import RIDE_ACCEL, START_HOLD, STOP_RADIUS, WishBatch, initial_speed, wish_end, wish_knots
from segctrl.simulate.closedloop import simulate, simulate_batch
from segctrl.simulate.scenario import BatchScenario, Scenario, rider_scenario

H = 0.01  # the controller's period: a delay of 0.155 s is 15.5 of them


def rider(**kw) -> RiderSettings:
    """An explicit rider (the tests do not depend on the default gains)."""
    base = dict(delay=0.155, gain=0.05, lead=0.0, lag=0.0, neuromuscular=0.1, lean_max=0.35, lean_rate_max=5.0)
    return RiderSettings(**{**base, **kw})


def analytic(r: RiderSettings, t: np.ndarray, e: float, e_rate: float) -> np.ndarray:
    """Y_p's response to steps e and e' at 0, shifted by the delay: K (e + T_L e') through the two lags."""
    s = np.clip(t - r.delay, 0.0, None)
    a, b = r.lag, r.neuromuscular
    if a == 0.0:
        shape = 1.0 - np.exp(-s / b)
    else:
        shape = 1.0 - (a * np.exp(-s / a) - b * np.exp(-s / b)) / (a - b)
    return np.where(t >= r.delay, r.gain * (e + r.lead * e_rate) * shape, 0.0)


# --------------------------------------------------------------------------- the rider alone
@pytest.mark.parametrize("lag", [0.0, 0.3])
def test_the_rider_alone_leans_as_yp_shifted_by_a_fractional_delay(lag):
    r = rider(lead=0.5, lag=lag)
    t = np.arange(300) * H
    lean = lean_response(r, np.full(t.size, 1.0), np.full(t.size, 0.4), H)
    err = np.max(np.abs(lean - analytic(r, t, 1.0, 0.4)))
    assert err < 1e-4  # the linear interpolation between two periods: 1e-3 of the lean
    # 0.155 s is neither 0.15 nor 0.16 s: rounding the delay to the period would be seen
    for other in (0.15, 0.16):
        assert np.max(np.abs(lean - analytic(r.replace(delay=other), t, 1.0, 0.4))) > 8 * err


def test_before_the_delay_the_rider_does_not_move_and_the_body_limits_act_after_it():
    r = rider(lean_max=0.02, lean_rate_max=0.1)
    t = np.arange(200) * H
    lean = lean_response(r, np.full(t.size, 1.0), np.zeros(t.size), H)
    assert np.all(lean[t <= r.delay] == 0.0) and lean[t > r.delay + H].min() > 0.0
    assert np.max(np.diff(lean)) <= 0.1 * H * (1 + 1e-12)  # the rate limit
    assert lean.max() == pytest.approx(0.02)  # the angle limit
    assert np.max(np.abs(lean_response(rider(), -np.ones(50), np.zeros(50), H))) <= 0.35


def test_riders_of_a_batch_each_have_their_own_delay():
    riders = [rider(delay=d) for d in (0.0, 0.004, 0.155, 0.25)]
    batch = RiderBatch(riders, H)
    t = np.arange(60) * H
    out = np.array([batch.act(g, np.tile([1.0, 0.0], (4, 1))) for g in range(t.size)])
    for i, r in enumerate(riders):
        assert np.max(np.abs(out[:, i] - analytic(r, t, 1.0, 0.0))) < 2e-4


# --------------------------------------------------------------------------- the wish
def test_the_default_wish_sets_off_cruises_and_stops_at_a_comfortable_acceleration():
    r = RiderSettings(top_speed_kmh=18.0)
    times, speeds = wish_knots(r)
    assert speeds.max() == pytest.approx(5.0) and speeds[0] == speeds[-1] == 0.0
    slopes = np.diff(speeds) / np.where(np.diff(times) > 0, np.diff(times), 1)
    assert np.max(np.abs(slopes)) == pytest.approx(RIDE_ACCEL)
    assert times[1] == START_HOLD and wish_end(r) == times[-1]
    w = WishBatch.of([r])
    v, rate = w.evaluate(START_HOLD + 2.0, np.zeros(1), np.zeros(1))
    assert v[0] == pytest.approx(2 * RIDE_ACCEL) and rate[0] == pytest.approx(RIDE_ACCEL)


def test_an_explicit_profile_is_piecewise_linear_and_held_at_its_ends():
    r = RiderSettings(speed_profile=((1.0, 0.0), (3.0, 7.2), (5.0, 7.2)))
    w = WishBatch.of([r, r.replace(speed_profile=((0.0, 3.6),))])
    v, rate = w.evaluate(2.0, np.zeros(2), np.zeros(2))
    assert v.tolist() == pytest.approx([1.0, 1.0]) and rate.tolist() == pytest.approx([1.0, 0.0])
    v, rate = w.evaluate(9.0, np.zeros(2), np.zeros(2))
    assert v.tolist() == pytest.approx([2.0, 1.0]) and rate.tolist() == [0.0, 0.0]


def test_a_distance_wish_brakes_on_the_curve_that_stops_at_the_target_and_stays_there():
    r = RiderSettings(wish="distance", distance=100.0, top_speed_kmh=18.0)
    w = WishBatch.of([r])
    v, _ = w.evaluate(30.0, np.array([0.0]), np.array([0.0]))
    assert v[0] == pytest.approx(5.0)  # set off and at the top speed, far from the target
    v, rate = w.evaluate(30.0, np.array([98.0]), np.array([2.0]))
    assert v[0] == pytest.approx(np.sqrt(2 * RIDE_ACCEL * 2.0)) and rate[0] == pytest.approx(-RIDE_ACCEL * 2.0 / v[0])
    v, _ = w.evaluate(31.0, np.array([100.0 - STOP_RADIUS / 2]), np.array([0.4]))
    assert v[0] == 0.0 and w.arrived[0]
    v, _ = w.evaluate(32.0, np.array([98.0]), np.array([0.0]))  # arrived: he stays
    assert v[0] == 0.0


def test_a_stop_from_speed_starts_at_the_top_speed_with_the_wish_zero():
    r = RiderSettings(wish="stop", top_speed_kmh=10.8)
    assert initial_speed(r) == pytest.approx(3.0)
    assert wish_knots(r)[1].tolist() == [0.0]
    sc = rider_scenario(Scenario(), r)
    assert sc.x_dot0 == pytest.approx(3.0) and sc.t_end > wish_end(r) + sc.settle_time + sc.settle_hold
    assert bool(BatchScenario.from_scenario(sc).commanded[0])


# --------------------------------------------------------------------------- the rider on the plant
FREE = """
name = "free"
description = "dLQR that barely holds position or speed: the lean of a rider turns into speed"
[controller]
type = "lqr"
inputs = "F_T"
discrete = true
dt = 0.01
max_state = [1000.0, 1000.0, 0.1, 0.5]
max_input = [100.0]
[controller.limits]
thrust_max = 400.0
beta_max = 0.35
"""
WISH = ((0.0, 0.0), (1.0, 7.2))  # 2 m/s from 1 s on


@pytest.fixture(scope="module")
def rides():
    free = parse_design(FREE, source="free")
    lqr = load_design("designs/lqr.toml")
    r = rider(delay=0.15, gain=0.08, lead=0.5, speed_profile=WISH)
    sc = rider_scenario(Scenario(), r, t_end=6.0)
    return {name: simulate(loop_from_design(d, None), d.params, sc) for name, d in (("free", free), ("lqr", lqr))}


def test_the_rider_accelerates_a_vehicle_that_turns_lean_into_speed_toward_his_wish(rides):
    res = rides["free"]
    v, t = res.states[:, 1], res.t
    assert res.wish is not None and res.wish[-1] == pytest.approx(2.0)
    assert v[t >= 5.5].min() > 1.3 and v.max() < 2.3  # toward the wish, not beyond it
    assert np.all(np.diff(v[(t > 1.5) & (t < 6.0)]) > -1e-3)  # speeds up as he asks
    assert res.lean[(t > 0.3) & (t < 1.1)].min() > 0.02  # by leaning forward (the wish ramps up to 1 s)
    assert res.summary()["speed_tracking_rms"] < 0.5


def test_a_vehicle_that_holds_its_position_fights_the_rider(rides):
    res = rides["lqr"]
    assert abs(res.states[-1, 1]) < 0.5 and res.lean.max() > 0.05  # he leans, it does not go
    s = res.summary()
    assert "speed_tracking" in s["failed"] and s["speed_tracking_rms"] > 1.0


def test_the_vehicles_lean_input_and_the_riders_lean_add(rides):
    res = rides["free"]
    assert np.all(res.inputs[:, 1] == 0.0)  # an F_T design: beta is all the rider's
    assert res.lean.max() > 0.0


def test_the_wish_is_capped_at_the_vehicles_top_speed_in_the_verdict():
    free = parse_design(FREE, source="free")
    r = rider(gain=0.08, lead=0.5, speed_profile=WISH)
    sc = rider_scenario(Scenario(speed_max=1.0), r, t_end=5.0)
    res = simulate(loop_from_design(free, None), free.params, sc)
    assert res.wish.max() == pytest.approx(2.0)  # his wish as he wishes it
    # the tracking is of min(wish, 1 m/s): with a speed beyond 1 m/s the error would be smaller uncapped
    v = res.states[:, 1]
    late = res.t >= 4.0 - 1e-9
    capped = np.sqrt(np.mean((v[late][:-1] - 1.0) ** 2))
    assert res.metrics["speed_tracking_rms"] == pytest.approx(capped, rel=0.05)


def test_a_batch_under_riders_is_its_runs_one_by_one():
    free = parse_design(FREE, source="free")
    ctrl = loop_from_design(free, None)
    riders = [rider(delay=d, gain=0.08, speed_profile=WISH) for d in (0.1, 0.2)]
    scs = [rider_scenario(Scenario(), r, t_end=2.0) for r in riders]
    batch = simulate_batch(ctrl, free.params, scs, keep_trajectories=True)
    assert batch.engine == "numpy"  # the compiled kernel holds the input over the interval: not under riders
    for i, sc in enumerate(scs):
        one = simulate(ctrl, free.params, sc)
        assert batch.metrics["final_speed"][i] == pytest.approx(one.metrics["final_speed"], rel=1e-12)
        np.testing.assert_allclose(batch.run(i).wish, one.wish)
    assert batch.metrics["final_speed"][1] != batch.metrics["final_speed"][0]  # each rider his own delay


def test_without_a_rider_nothing_changes():
    free = parse_design(FREE, source="free")
    ctrl = loop_from_design(free, None)
    sc = Scenario(t_end=1.0, theta0=0.05)
    res = simulate(ctrl, free.params, sc)
    assert res.wish is None and "rider" not in sc.to_dict() and "rider_wish" not in res.to_pandas()
    assert BatchScenario.from_scenario(sc).riders is None
    # a rider who cannot lean (a limit of 1e-12 rad) leaves the run as it was, on the rider's own path
    still = simulate(ctrl, free.params, sc.replace(rider=rider(lean_max=1e-12)))
    np.testing.assert_allclose(still.states, res.states, atol=1e-9)


def test_the_reference_integrator_refuses_a_rider():
    from segctrl.errors import ParameterError

    free = parse_design(FREE, source="free")
    with pytest.raises(ParameterError, match="rk4"):
        simulate(loop_from_design(free, None), free.params, rider_scenario(Scenario(), rider(), t_end=0.5),
                 method="solve_ivp")


# --------------------------------------------------------------------------- the CLI
def test_simulate_rider_json_and_trajectory(capsys, tmp_path):
    csv_path = tmp_path / "ride.csv"
    out = run_main(capsys, "simulate", "designs/lqr.toml", "--rider", "--rider-delay", "0.2", "--rider-speed", "25",
                   "--t-end", "1.5", "--json", "--save-trajectory", str(csv_path))
    assert out.returncode == 0, out.stderr
    d = json.loads(out.stdout)
    assert d["rider"]["delay"] == 0.2 and d["rider"]["top_speed_kmh"] == 25.0
    assert d["scenario"]["rider"]["delay"] == 0.2 and d["t_end"] == pytest.approx(1.5)
    assert any("beyond the vehicle's top speed" in w for w in d["warnings"])  # 25 km/h > 20 km/h: legal, warned
    assert "beyond the vehicle's top speed" in out.stderr
    with open(csv_path) as f:
        head = next(csv.reader(f))
    assert {"rider_wish", "rider_lean", "x_dot", "F_T", "beta"} <= set(head)


def test_simulate_rider_text_verdict_names_the_wish(capsys):
    out = run_main(capsys, "simulate", "designs/lqr.toml", "--rider", "--rider-delay", "0.12", "--rider-speed", "12",
                   "--t-end", "1.0")
    assert out.returncode == 0, out.stderr
    assert "verdict:" in out.stdout and "speed tracking of the rider's wish not evaluated" in out.stdout
    assert "rider (delay 0.12 s" in out.stdout and "wished 0 -> 12 km/h -> stop" in out.stdout


@pytest.mark.parametrize(("args", "words"), [
    (("--rider-delay", "0.2"), "--rider-delay 0.2: sets the rider of --rider"),
    (("--rider-speed", "10"), "--rider-speed 10: sets the rider of --rider"),
    (("--rider", "--rider-delay", "-0.1"), "rider delay = -0.1 s: must be in [0, 1] s"),
    (("--rider", "--rider-delay", "1.5"), "rider delay = 1.5 s: must be in [0, 1] s"),
    (("--rider", "--rider-speed", "120"), "rider top_speed_kmh = 120.0 km/h: must be in [-90, 90] km/h"),
    (("--rider", "--method", "solve_ivp"), "--rider runs with --method rk4"),
    (("--rider", "--open-loop", "--thrust", "1", "--beta", "0"), "--rider is for the closed loop"),
])
def test_simulate_rider_bad_input_is_one_line_and_exit_2(capsys, monkeypatch, args, words):
    import segctrl.estimation.settings as settings

    def never(*a, **k):  # refused before the controller is designed
        raise AssertionError("designed a controller for bad input")

    monkeypatch.setattr(settings, "loop_from_design", never)
    out = run_main(capsys, "simulate", "designs/lqr.toml", *args)
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and words in lines[0], out.stderr
