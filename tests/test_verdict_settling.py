"""Settling, loop stability and the too-short runs of the verdict (segctrl.simulate.verdict), on the engine."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from segctrl.simulate.closedloop import simulate, simulate_batch
from segctrl.simulate.scenario import BatchScenario, Push, Scenario

SETTLE_KEYS = ("settle_theta_amplitude", "settle_thrust_amplitude", "settle_window", "speed_growth")


@pytest.fixture(scope="module")
def lqr():
    from segctrl.controllers import controller_from_design
    from segctrl.design import load_design

    d = load_design("designs/lqr.toml")
    return d, controller_from_design(d)


def _numba():
    pytest.importorskip("numba")


# ----------------------------------------------------------------------------- the limit cycle
@pytest.mark.parametrize("delay", [12, 13])
def test_a_limit_cycle_past_the_delay_margin_fails_not_settled(lqr, delay):
    """``segctrl simulate lqr --theta0 0.05 --t-end 30 --scenario-set delay_steps=12`` oscillates for ever
    (+-0.070 rad, +-400 N) without tipping: it was ok, it fails not_settled (and its loop is unstable)."""
    _numba()
    d, c = lqr
    sc = Scenario(t_end=30.0, theta0=0.05, delay_steps=delay)
    b = simulate_batch(c, d.params, BatchScenario.from_scenario(sc), engine="numba")
    v = b.verdict()
    assert not b.metrics["tipped"][0] and not v["ok"][0] and v["not_settled"][0] and v["unstable_loop"][0]
    assert not v["runaway"][0] and not v["overspeed"][0]
    assert b.metrics["settle_theta_amplitude"][0] > 0.06 and b.metrics["settle_thrust_amplitude"][0] == 400.0
    assert b.metrics["loop_spectral_radius"][0] > 1.0
    assert b.ok_fraction == 0.0


def test_the_limit_cycle_with_a_10_kN_thrust_fails_too(lqr):
    _numba()
    d, c = lqr
    sc = Scenario(t_end=12.0, theta0=0.05, delay_steps=12, limits={"thrust_max": 10000.0})
    v = simulate_batch(c, d.params, sc, engine="numba").verdict()
    assert v["not_settled"][0] and not v["ok"][0]


def test_within_the_delay_margin_the_same_run_settles(lqr):
    _numba()
    d, c = lqr
    b = simulate_batch(c, d.params, [Scenario(t_end=12.0, theta0=0.05, delay_steps=k) for k in (0, 10)],
                       engine="numba")
    assert b.verdict()["ok"].all() and (b.metrics["loop_spectral_radius"] < 1).all()


# ----------------------------------------------------------------------------- an unstable linear loop
@pytest.fixture(scope="module")
def unstable():
    """The LQR's gain with an unexcited controller state at z = 1.14: a closed-loop pole at |z| = 1.14."""
    from segctrl.controllers import LQR
    from segctrl.controllers.statespace import StateSpaceController

    K = LQR().linear_form().Dc[:1, :4]
    return StateSpaceController(Ac=[[1.14]], Bc=np.zeros((1, 5)), Cc=np.zeros((1, 1)), Dc=np.hstack((K, [[0.0]])),
                                drives="F_T")


def test_an_unstable_loop_from_rest_is_not_ok(unstable):
    res = simulate(unstable, scenario=Scenario(t_end=1.0))
    v = res.verdict()
    assert res.metrics["max_abs_theta"] == 0.0, "from rest nothing excites the unstable mode"
    assert v["failed"] == ["unstable_loop"] and not v["ok"] and not res.ok
    assert res.metrics["loop_spectral_radius"] == pytest.approx(1.14, rel=1e-9)


@pytest.mark.parametrize("engine", ["numpy", "numba"])
def test_an_unstable_loop_fails_in_a_batch(unstable, engine):
    if engine == "numba":
        _numba()
    b = simulate_batch(unstable, scenarios=BatchScenario(n=3, t_end=2.0), engine=engine)
    assert b.verdict()["unstable_loop"].all() and b.ok_fraction == 0.0


def test_the_open_loop_is_unstable():
    """The constant-input loop is the unstable plant."""
    from segctrl.controllers.open_loop import OpenLoop

    res = simulate(OpenLoop(), scenario=Scenario(t_end=0.5))
    assert res.metrics["loop_spectral_radius"] > 1.0 and "unstable_loop" in res.verdict()["failed"]


@pytest.fixture(scope="module")
def lqg():
    from segctrl.design import load_design
    from segctrl.estimation.settings import loop_from_design

    d = load_design("designs/lqg.toml")
    return d, loop_from_design(d, None)


def test_a_loop_on_sensors_is_judged_by_its_poles_with_the_run_delay(lqg):
    """The loop on the sensors: stable up to its delay margin (frequency domain, at the plant
    input), unstable one sample past it; without the sensors it is not evaluated."""
    from segctrl.estimation.analysis import output_feedback
    from segctrl.linearization import upright_closed_form
    from segctrl.simulate.loop import loop_spectral_radius

    d, loop = lqg
    form = loop.linear_form()
    assert math.isnan(loop_spectral_radius(form, d.params))
    margin = output_feedback(loop, upright_closed_form(d.params), d.params)["margins"]["F_T"]["delay_margin_s"]
    last = math.floor(margin / form.dt)  # the last whole sample within the margin
    radii = [loop_spectral_radius(form, d.params, k, loop.sensors()) for k in (0, last, last + 1)]
    assert max(radii[:2]) < 1.0 < radii[2]


def test_a_loop_on_sensors_past_its_delay_margin_is_not_ok(lqg):
    d, loop = lqg
    b = simulate_batch(loop, d.params, [Scenario(t_end=2.0, delay_steps=k) for k in (0, 12)], engine="numpy")
    v = b.verdict()
    assert v["unstable_loop"].tolist() == [False, True] and not v["ok"][1]
    single = simulate(loop, d.params, Scenario(t_end=1.0, delay_steps=12))
    assert single.metrics["loop_spectral_radius"] == pytest.approx(b.metrics["loop_spectral_radius"][1], rel=1e-12)
    assert "unstable_loop" in single.verdict()["failed"]


# ----------------------------------------------------------------------------- the settling window
def test_the_deadline_follows_the_last_disturbance():
    sc = [Scenario(t_end=16.0, speed_command=[(1.0, 3.0), (7.0, 5.5)], pushes=(Push(120.0, 0.3, 12.0),)),
          Scenario(t_end=16.0, theta0=0.2), Scenario(t_end=16.0, speed_command=[(0.0, 1.0), (4.0, 1.0)]),
          Scenario(t_end=16.0, pushes=(Push(0.0, 1.0, 9.0), Push(30.0, 0.2, 2.0)))]
    bs = BatchScenario.from_scenarios(sc)
    assert bs.last_disturbance(np.arange(1601) * 0.01) == pytest.approx([12.3, 0.0, 0.0, 2.2])
    assert bs.settle_start(0.01, 1600).tolist() == [1730, 500, 500, 720]
    late = BatchScenario.from_scenario(Scenario(t_end=5.0, pushes=(Push(50.0, 0.2, 6.0), Push(50.0, 2.0, 4.0)),
                                                speed_command=[(0.0, 1.0), (7.0, 2.0)]))
    assert late.last_disturbance(np.arange(501) * 0.01) == pytest.approx([5.0])  # the one push still on at the end
    lean = BatchScenario.from_scenario(Scenario(t_end=10.0, rider_lean=([0.0, 2.0, 3.0], [0.0, 0.0, 0.05])))
    assert lean.last_disturbance(np.arange(1001) * 0.01)[0] == pytest.approx(3.0)


def test_a_sensor_fault_is_a_disturbance():
    from segctrl.sensors.model import SENSOR_COLUMNS
    from segctrl.simulate.closedloop import sensor_faults_end

    tab = np.zeros((3, len(SENSOR_COLUMNS)))
    col = SENSOR_COLUMNS.index
    tab[:, col("dropout_time")] = math.inf
    tab[0, col("bias_step")], tab[0, col("bias_step_time")] = 0.01, 4.0
    tab[1, col("dropout_time")], tab[1, col("dropout_end")] = 2.0, 3.5
    assert sensor_faults_end(tab, 10.0).tolist() == [4.0, 3.5, 0.0]


def _from_trajectory(res, start_k):
    """The settling amplitudes recomputed from the recorded trajectory (applied samples k >= start_k)."""
    k = np.arange(len(res.t) - 1)
    sel = k[k >= start_k]
    th, f = res.states[sel, 2], res.inputs[sel, 0]
    return 0.5 * (th.max() - th.min()), 0.5 * (f.max() - f.min()), sel.size * res.dt


def test_the_accumulators_match_the_trajectory(lqr):
    d, c = lqr
    sc = Scenario(t_end=5.0, theta0=0.05, pushes=(Push(80.0, 0.2, 0.5),), noise_std=(0.0, 0.02, 0.003, 0.01),
                  noise_seed=3, delay_steps=2, settle_time=2.0)
    res = simulate(c, d.params, sc)
    th, f, window = _from_trajectory(res, 270)
    assert res.metrics["settle_theta_amplitude"] == pytest.approx(th, rel=1e-12)
    assert res.metrics["settle_thrust_amplitude"] == pytest.approx(f, rel=1e-12)
    assert res.metrics["settle_window"] == pytest.approx(window, rel=1e-12)
    v_end, v_hold = abs(res.metrics["final_speed"]), abs(res.states[400, 1])
    assert res.metrics["speed_growth"] == pytest.approx(v_end - v_hold, rel=1e-9, abs=1e-12)


def test_numba_and_numpy_agree_on_the_settling_metrics(lqr):
    """The compiled kernel and the numpy kernel compute the new metrics alike (and so does a single run)."""
    _numba()
    d, c = lqr
    scs = [Scenario(t_end=6.5, theta0=0.05, delay_steps=12), Scenario(t_end=6.5, theta0=1.3),
           Scenario(t_end=6.5, pushes=(Push(150.0, 0.3, 0.2),), noise_std=(0.0, 0.02, 0.003, 0.01), noise_seed=5,
                    delay_steps=1),
           Scenario(t_end=6.5, pushes=(Push(100.0, 0.2, 1.0),))]  # deadline 6.2 s: not judged
    a = simulate_batch(c, d.params, scs, engine="numpy")
    b = simulate_batch(c, d.params, scs, engine="numba")
    for key in (*SETTLE_KEYS, "loop_spectral_radius"):
        np.testing.assert_allclose(b.metrics[key], a.metrics[key], rtol=1e-9, atol=1e-9, equal_nan=True,
                                   err_msg=key)
    one = simulate(c, d.params, scs[2])
    for key in SETTLE_KEYS:
        assert one.metrics[key] == pytest.approx(a.metrics[key][2], rel=1e-9, abs=1e-12), key
    va, vb = a.verdict(), b.verdict()
    for key in va:
        assert va[key].tolist() == vb[key].tolist(), key
    assert vb["not_settled"].tolist() == [True, False, False, False]
    assert vb["settle_unjudged"].tolist() == [False, False, False, True]  # the tipped run is not judged either
    assert math.isnan(b.metrics["settle_theta_amplitude"][1]) and math.isnan(b.metrics["speed_growth"][1])


@settings(max_examples=15, deadline=None)
@given(st.floats(0.0, 4.0), st.floats(0.0, 2.0), st.floats(-200.0, 200.0))
def test_window_and_deadline_property(settle_time, push_time, force):
    """The settling window starts at the last disturbance plus settle_time and runs to the end, whatever they are."""
    sc = Scenario(t_end=5.0, pushes=(Push(force, 0.2, push_time),), settle_time=settle_time)
    bs = BatchScenario.from_scenario(sc)
    last = push_time + 0.2 if force != 0.0 else 0.0
    start = int(bs.settle_start(0.01, 500)[0])
    assert start == math.ceil((last + settle_time) / 0.01 - 1e-9)
    from segctrl.simulate.verdict import VerdictCriteria

    assert VerdictCriteria.of(sc).settle_time == settle_time


# ----------------------------------------------------------------------------- shipped designs stay ok
@pytest.mark.parametrize("name", ["lqr", "complementary", "pid_cascade"])
def test_shipped_designs_settle_on_the_report_scenarios(name):
    """The slowest shipped recovery (complementary filter on its sensors, 0.2 rad tilt) is within the bands;
    the steps settle; the ride ends too soon after its push to be judged (counted apart, not failed)."""
    _numba()
    from segctrl.design import load_design
    from segctrl.estimation.settings import loop_from_design
    from segctrl.simulate.named_scenarios import named_scenarios

    d = load_design(f"designs/{name}.toml")
    scs = named_scenarios()
    runs = [scs[k] for k in ("tilt", "push_step", "speed_step", "ride")]
    b = simulate_batch(loop_from_design(d, None), d.params, runs)
    v = b.verdict()
    assert not v["not_settled"].any() and not v["unstable_loop"].any(), b.metrics["settle_theta_amplitude"]
    assert v["ok"][0] and v["ok"][1] and v["settle_unjudged"].tolist() == [False, False, False, True]


def test_the_ride_ends_too_soon_to_judge_and_says_so():
    from segctrl.simulate.verdict import VerdictCriteria, verdict

    m = {"tipped": False, "max_speed": 6.5, "final_speed": 5.5, "speed_tracking_rms": 0.1, "settle_window": 0.0,
         "settle_theta_amplitude": math.nan, "settle_thrust_amplitude": math.nan}
    v = verdict(m, VerdictCriteria(), commanded=True)
    assert v["failed"] == ["overspeed"] and v["settled"] is None
    assert any("settling not judged" in w for w in v["warnings"])


def test_the_robust_campaign_judges_every_run():
    """designs/robust.toml's pushes end early enough for settling to be judged in every run."""
    from segctrl.design import load_design
    from segctrl.simulate.verdict import SETTLE_HOLD, SETTLE_TIME

    d = load_design("designs/robust.toml")
    spec, mc = d.section("uncertainty").to_dict(), d.section("montecarlo")
    last = spec["push_time"]["high"] + spec["push_duration"]["high"]
    assert last + SETTLE_TIME + SETTLE_HOLD <= mc.t_end + 1e-9


def test_an_mpc_is_judged_by_its_local_law():
    """The linear MPC near upright is its fallback dLQR (the DARE gain): its loop with the run's delay
    is stable up to 3 samples and unstable from 4, which the nonlinear run confirms (it stops settling
    at 4 samples of delay and tips at 5)."""
    pytest.importorskip("osqp")
    from segctrl.controllers import controller_from_design
    from segctrl.design import load_design
    from segctrl.simulate.loop import loop_spectral_radius

    d = load_design("designs/mpc_linear_thrust.toml")
    c = controller_from_design(d)
    assert c.linear_form() is None and c.local_linear_form() is not None
    radii = [loop_spectral_radius(c.local_linear_form(), d.params, k) for k in (3, 4)]
    assert radii[0] <= 1.0 + 1e-9 < radii[1]
    runs = [simulate(c, d.params, Scenario(t_end=12.0, theta0=0.05, delay_steps=k)) for k in (3, 4)]
    assert runs[0].verdict()["ok"] and runs[0].metrics["loop_spectral_radius"] == pytest.approx(radii[0])
    v = runs[1].verdict()
    assert not runs[1].metrics["tipped"] and set(v["failed"]) == {"not_settled", "unstable_loop"}
