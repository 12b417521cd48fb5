"""Recovery: the one definition, the grid and its monotonicity, the dynamic tilt bound, the LQR's numbers."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from segctrl.errors import ParameterError
from segctrl.recovery import (
    Probe,
    RecoveryCriterion,
    evaluate,
    find_boundary,
    probe_grid,
    recovery_boundary,
    tilt_bound,
)


def _traj(theta, theta_dot=None, x_dot=None, dt=0.01, t_end=5.0):
    t = np.arange(round(t_end / dt) + 1) * dt
    s = np.zeros((1, t.size, 4))
    s[0, :, 2] = theta(t)
    s[0, :, 3] = np.gradient(s[0, :, 2], dt) if theta_dot is None else theta_dot(t)
    if x_dot is not None:
        s[0, :, 1] = x_dot(t)
    return t, s


# --- the definition, on textbook trajectories -------------------------------------------

def test_a_damped_oscillation_into_the_band_recovers():
    crit = RecoveryCriterion()  # 4 s, 0.05 rad, 0.2 rad/s, 1 s hold
    t, s = _traj(lambda t: 0.3 * np.exp(-1.5 * t) * np.cos(4.0 * t), x_dot=lambda t: 2.0 * np.exp(-t))
    ok, failed = crit.judge("tilt", t, s, np.array([False]))
    assert ok[0] and failed == [[]]


def test_position_drift_does_not_count_but_a_lean_held_outside_the_band_does():
    crit = RecoveryCriterion()
    # balanced, base still rolling back slowly: recovered
    t, s = _traj(lambda t: 0.2 * np.exp(-2.0 * t), x_dot=lambda t: 0.3 + 0 * t)
    s[0, :, 0] = 0.3 * t  # 1.5 m away at the end
    assert crit.judge("tilt", t, s, np.array([False]))[0][0]
    # a lean of 0.1 rad held to the end: upright, but not recovered
    t, s = _traj(lambda t: 0.1 + 0 * t)
    ok, failed = crit.judge("tilt", t, s, np.array([False]))
    assert not ok[0] and failed == [["band"]]


def test_a_slow_fall_through_the_band_at_the_deadline_is_not_recovered():
    # inside the band at t = 4 s but leaving it in the hold window
    crit = RecoveryCriterion()
    t, s = _traj(lambda t: 0.01 * np.exp(2.0 * (t - 4.0)))
    assert abs(s[0, 400, 2]) < 0.05 < abs(s[0, -1, 2])
    assert not crit.judge("tilt", t, s, np.array([False]))[0][0]


def test_runaway_and_tip_fail_with_their_names():
    crit = RecoveryCriterion()
    t, s = _traj(lambda t: 0.0 * t, x_dot=lambda t: 1.5 * t)  # balanced, 7.5 m/s at the end
    ok, failed = crit.judge("tilt", t, s, np.array([False]))
    assert not ok[0] and failed == [["speed", "runaway"]]
    # beyond the top speed early on, at rest by the end: still not recovered
    t, s = _traj(lambda t: 0.0 * t, x_dot=lambda t: 7.0 * np.exp(-t))
    ok, failed = crit.judge("tilt", t, s, np.array([False]))
    assert not ok[0] and failed == [["speed"]]
    # balanced and below top speed, but accelerating at 1 m/s^2 (PID on beta at a constant thrust)
    t, s = _traj(lambda t: 0.0 * t, x_dot=lambda t: 1.0 * t)
    ok, failed = crit.judge("tilt", t, s, np.array([False]))
    assert not ok[0] and failed == [["runaway"]]
    # braking back towards rest at 1 m/s^2 is the position loop, not a runaway
    t, s = _traj(lambda t: 0.0 * t, x_dot=lambda t: -np.maximum(4.0 - t, 0.5))
    assert crit.judge("tilt", t, s, np.array([False]))[0][0]
    ok, failed = crit.judge("tilt", t, s * np.nan, np.array([True]))
    assert not ok[0] and failed == [["tipped"]]


def test_push_window_starts_after_the_push():
    crit = RecoveryCriterion(push_time=1.0, push_duration=0.2, time=4.0, hold=1.0)
    assert crit.disturbance_end("push") == pytest.approx(1.2) and crit.t_end("push") == pytest.approx(6.2)
    assert crit.t_end("tilt") == pytest.approx(5.0)
    # outside the band until 5.0 s: recovered for a push (deadline 5.2 s), not for a tilt (4 s)
    t, s = _traj(lambda t: np.where(t < 5.0, 0.1, 0.0), theta_dot=lambda t: 0 * t, t_end=6.2)
    assert crit.judge("push", t, s, np.array([False]))[0][0]
    assert not crit.judge("tilt", t, s, np.array([False]))[0][0]


@pytest.mark.parametrize("field, value", [("time", 0.0), ("theta_band", -0.1), ("rate_band", math.nan),
                                          ("speed_max", math.inf), ("hold", "1"), ("push_time", -1.0),
                                          ("accel_max", 0.0),
                                          ("theta_band", 2.0)])
def test_criterion_rejects_bad_values_naming_them(field, value):
    with pytest.raises(ParameterError, match=field):
        RecoveryCriterion(**{field: value})


def test_engine_cases_lqr_recovers_open_loop_does_not(params):
    from segctrl.controllers.lq import LQR
    from segctrl.controllers.open_loop import OpenLoop

    lqr = evaluate(LQR(params), params, "tilt", [0.1, 0.2])
    assert [p.recovered for p in lqr] == [True, True]
    ol = evaluate(OpenLoop(), params, "tilt", [0.1])[0]
    assert not ol.recovered and ol.tipped and ol.failed == ("tipped",)


# --- the grid and its monotonicity ---------------------------------------------------------

def _pred(ok):
    calls = []

    def ev(values):
        calls.append(list(values))
        return [Probe(v, bool(ok(v)), not ok(v)) for v in values]
    return ev, calls


def test_monotone_predicate_is_bracketed_and_refined():
    ev, calls = _pred(lambda v: v < 0.37)
    r = find_boundary(ev, np.linspace(0.0, 1.0, 11), refine_points=1, refine_rounds=4)
    assert r.monotone and r.max_recovered < 0.37 <= r.first_failure
    assert r.first_failure - r.max_recovered == pytest.approx(0.1 / 2**4)
    assert len(calls) == 5 and r.runs == 15  # the grid, then one value per round


def test_non_monotone_predicate_is_reported_honestly_and_not_refined():
    # recovers below 0.3 and again in (0.5, 0.65): a bisection from [0, 1] would land in either
    ev, calls = _pred(lambda v: v < 0.3 or 0.5 < v < 0.65)
    r = find_boundary(ev, np.linspace(0.0, 1.0, 11), refine_points=1, refine_rounds=5)
    assert r.max_recovered == pytest.approx(0.2) and r.first_failure == pytest.approx(0.3)
    assert not r.monotone and r.non_monotone == pytest.approx([0.6])
    assert len(calls) == 1  # no refinement on a non-monotone grid


def test_refinement_stops_when_it_finds_non_monotonicity():
    # monotone on the coarse grid, a failing island inside (0.2, 0.3) at 0.225-0.235
    ev, calls = _pred(lambda v: v < 0.3 and not 0.225 <= v <= 0.235)
    r = find_boundary(ev, np.linspace(0.0, 1.0, 11), refine_points=9, refine_rounds=3)
    assert not r.monotone and r.first_failure == pytest.approx(0.23) and r.max_recovered == pytest.approx(0.22)
    assert len(calls) == 2


def test_nothing_recovered_and_everything_recovered():
    r = find_boundary(_pred(lambda v: False)[0], [0.0, 0.5, 1.0], refine_points=1, refine_rounds=3)
    assert r.max_recovered is None and r.first_failure == 0.0 and r.to_dict()["value"] == 0.0
    r = find_boundary(_pred(lambda v: True)[0], [0.0, 0.5, 1.0], refine_points=1, refine_rounds=3)
    assert r.max_recovered == 1.0 and r.first_failure is None and r.runs == 3


@settings(max_examples=60, deadline=None)
@given(threshold=st.floats(0.0, 1.0), n=st.integers(1, 30), rounds=st.integers(0, 4), pts=st.integers(1, 5))
def test_boundary_brackets_any_threshold(threshold, n, rounds, pts):
    r = find_boundary(_pred(lambda v: v < threshold)[0], np.linspace(0.0, 1.0, n + 1),
                      refine_points=pts, refine_rounds=rounds)
    assert r.monotone
    assert r.max_recovered is None or r.max_recovered < threshold
    assert r.first_failure is None or r.first_failure >= threshold
    assert all(p.recovered == (p.value < threshold) for p in r.probes)


# --- the dynamic tilt bound ------------------------------------------------------------------

@settings(max_examples=300, deadline=None)
@given(frac=st.floats(1e-6, 1.0 - 1e-6), thrust=st.floats(-1.0, 1.0), beta=st.floats(-1.0, 1.0),
       sign=st.sampled_from([-1.0, 1.0]), f_max=st.floats(10.0, 3000.0), beta_max=st.floats(0.0, 0.5),
       rider=st.floats(40.0, 150.0))
def test_beyond_the_bound_the_pitch_accelerates_away_for_every_admissible_input(frac, thrust, beta, sign, f_max,
                                                                                beta_max, rider):
    from segctrl.params import TransporterParams
    from segctrl.plant.ideal import accelerations

    p = TransporterParams(rider_mass=rider)
    bound = tilt_bound(f_max, p, beta_max)
    if bound >= math.pi / 2 - 1e-9:
        return
    theta = sign * (bound + frac * (math.pi / 2 - bound))
    _, theta_dd = accelerations(0.0, theta, 0.0, thrust * f_max, beta * beta_max, p)
    assert np.sign(theta_dd) == np.sign(theta)


def test_the_bound_is_tight_inside_it_an_input_holds_the_lean(params):
    # just inside: F_T = F_max with the lean at beta_max reverses the pitch acceleration
    from segctrl.plant.ideal import accelerations

    bound = tilt_bound(400.0, params, 0.35)
    _, thdd = accelerations(0.0, bound - 1e-3, 0.0, 400.0, -0.35, params)
    assert thdd < 0
    assert tilt_bound(math.inf, params) == pytest.approx(math.pi / 2)


def test_tilt_grid_ends_one_step_past_the_bound(params):
    from segctrl.controllers.lq import LQR

    lqr = LQR(params)
    bound = tilt_bound(lqr.limits_.thrust_max, params)  # F_T only: no beta_max
    g = probe_grid("tilt", lqr, params, steps=10)
    assert len(g) == 12 and g[10] == pytest.approx(bound) and g[11] == pytest.approx(1.1 * bound)


# --- the LQR of designs/lqr.toml ---------------------------------------------------------

@pytest.fixture(scope="module")
def lqr_design():
    from segctrl.controllers.registry import controller_from_design
    from segctrl.design import load_design

    d = load_design("lqr")
    return controller_from_design(d), d.params


def test_lqr_tilt_boundary(lqr_design):
    """designs/lqr.toml, default criterion, 40 steps + one sub-grid of 19: computed
    max_recovered 0.39207 rad, first_failure 0.39261 rad (the band: still falling back at
    4 s), tips from 0.3948 rad; the dynamic bound is 0.43503 rad. The old criterion (6 s,
    0.01 rad settled) passed to 0.3175 rad only, failing non-monotonically from 0.32 rad."""
    ctrl, p = lqr_design
    r = recovery_boundary(ctrl, p, "tilt")
    assert r.monotone and r.bound == pytest.approx(math.atan(400.0 / (p.a1 * p.gravity)))
    assert r.max_recovered == pytest.approx(0.39207, abs=5e-5)
    assert r.first_failure == pytest.approx(0.39261, abs=5e-5)
    first_tip = min(q.value for q in r.probes if q.tipped)
    assert r.first_failure < first_tip < r.bound
    # the two ends alone, by the same definition
    again = evaluate(ctrl, p, "tilt", [r.max_recovered, r.first_failure, 0.3935])
    assert [q.recovered for q in again] == [True, False, False]
    # every probe below the old criterion's false failures 0.32-0.393 rad recovers now
    assert all(q.recovered for q in r.probes if q.value <= r.max_recovered)


def test_lqr_push_boundary(lqr_design):
    """designs/lqr.toml, 0.2 s forward push at 1 s: computed max_recovered 707.5 N, first_failure
    710 N (0 .. 2000 N in 40 steps, one sub-grid of 19: 2.5 N resolution)."""
    ctrl, p = lqr_design
    r = recovery_boundary(ctrl, p, "push")
    assert r.monotone and r.max_recovered == pytest.approx(707.5) and r.first_failure == pytest.approx(710.0)
    assert r.resolution == pytest.approx(2.5)


def test_stepped_path_judges_like_the_batch_path(lqr_design):
    """A controller without a linear form goes probe by probe: same verdicts as the batch engine."""
    ctrl, p = lqr_design

    stepped_ctrl = copy.deepcopy(ctrl)
    stepped_ctrl.linear_form = lambda: None  # the engine then steps it run by run

    values = [0.2, 0.392, 0.3935, 0.42]
    batch = evaluate(ctrl, p, "tilt", values)
    stepped = evaluate(stepped_ctrl, p, "tilt", values)
    assert [q.recovered for q in stepped] == [q.recovered for q in batch] == [True, True, False, False]
    assert [q.failed for q in stepped] == [q.failed for q in batch]
