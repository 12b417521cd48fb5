"""Closed-loop engine: RK4 vs solve_ivp, batch vs single, tips, limits, delay, noise, metrics."""

from __future__ import annotations

import numpy as np
import pytest
from engine_support import SpeedPI, StateFeedback, StepOnly, dlqr_gain

from segctrl.controllers.base import DiscreteLinearForm, InputLimits, LinearController
from segctrl.errors import ParameterError
from segctrl.params import BatchParams, TransporterParams
from segctrl.plant.ideal import IdealPlant
from segctrl.plant.protocol import PlantBase
from segctrl.simulate.closedloop import BatchScenario, Push, Scenario, simulate, simulate_batch
from segctrl.simulate.openloop import simulate_open_loop


@pytest.fixture(scope="module")
def lqr() -> StateFeedback:
    return StateFeedback(dlqr_gain())


class ConstantInput(LinearController):
    """The report's open loop as a linear form: u = u0."""

    name = "constant"

    def __init__(self, thrust: float, beta: float, dt: float = 0.01) -> None:
        self.dt = dt
        self.limits = InputLimits()
        self.form_ = DiscreteLinearForm(Ac=np.zeros((0, 0)), Bc=np.zeros((0, 5)), Cc=np.zeros((2, 0)),
                                        Dc=np.zeros((2, 5)), u0=[thrust, beta], dt=dt)


def test_rk4_agrees_with_solve_ivp_10s(lqr):
    # The requirement: max |theta| difference < 1e-6 rad over 10 s (with a push whose edges fall on the grid).
    sc = Scenario(t_end=10.0, theta0=0.1, pushes=[Push(120.0, 0.2, 4.0)])
    a = simulate(lqr, scenario=sc)
    b = simulate(lqr, scenario=sc, method="solve_ivp")
    assert a.t.shape == b.t.shape
    assert np.max(np.abs(a.states[:, 2] - b.states[:, 2])) < 1e-6
    assert np.max(np.abs(a.states - b.states)) < 1e-6
    assert a.metrics["max_abs_theta"] == pytest.approx(b.metrics["max_abs_theta"], abs=1e-6)


def test_rk4_vs_solve_ivp_off_grid_push_and_slope(lqr):
    # Push edges inside a substep: the substep-average push keeps the impulse exact, so the
    # trajectories still agree closely (the difference is local to the substep).
    sc = Scenario(t_end=5.0, theta0=-0.05, pushes=[Push(-90.0, 0.1234, 1.00017)], slope=0.05)
    a = simulate(lqr, scenario=sc)
    b = simulate(lqr, scenario=sc, method="solve_ivp")
    assert np.max(np.abs(a.states[:, 2] - b.states[:, 2])) < 1e-6


def test_lqr_upright_30s_from_tilt_and_through_push(lqr):
    r = simulate(lqr, scenario=Scenario(t_end=30.0, theta0=0.1, pushes=[Push(150.0, 0.2, 10.0)]))
    assert not r.tipped
    assert r.metrics["time_upright"] == 30.0
    assert abs(r.states[-1, 2]) < 1e-3
    assert r.metrics["max_abs_theta"] >= 0.1
    assert r.t[-1] == pytest.approx(30.0)


def test_open_loop_tip_time_matches_event_simulator():
    # The report's open loop F_T = 86.07374 N, beta = 0.1 rad tips; the engine's tip time (interpolated
    # inside the 1 ms substep) must match the event-located time of the independent open-loop simulator.
    ref = simulate_open_loop(thrust=86.07374, beta=0.1, t_end=30.0)
    assert ref.tip is not None
    ctrl = ConstantInput(86.07374, 0.1)
    res = simulate(ctrl, scenario=Scenario(t_end=30.0))
    assert res.tipped
    assert res.metrics["time_upright"] == pytest.approx(ref.tip.time, abs=2e-4)
    assert res.metrics["tip_direction"] == (1 if ref.tip.direction == "forward" else -1)
    assert res.metrics["max_abs_theta"] == pytest.approx(np.pi / 2)
    assert res.states[-1, 2] == pytest.approx(ref.tip.theta, abs=1e-9)
    assert res.states[-1, 0] == pytest.approx(ref.tip.x, abs=1e-3)
    assert res.metrics["settling_time"] == np.inf
    ivp = simulate(ctrl, scenario=Scenario(t_end=30.0), method="solve_ivp")
    assert ivp.metrics["time_upright"] == pytest.approx(ref.tip.time, abs=1e-6)


def test_batch_matches_single_runs_and_chunking_is_invisible(lqr):
    masses = np.array([45.0, 60.0, 80.0, 110.0, 51.5])
    params = BatchParams.stack([TransporterParams(rider_mass=m) for m in masses])
    bs = BatchScenario(n=5, t_end=3.0, theta0=[0.1, -0.2, 0.05, 0.15, 0.9], noise_std=[0, 0.01, 0.002, 0.01],
                       noise_seed=np.arange(5), delay_steps=[0, 1, 2, 0, 0])
    full = simulate_batch(lqr, params, bs, engine="numpy", keep_trajectories=True)
    chunked = simulate_batch(lqr, params, bs, engine="numpy", chunk_size=2)
    for key, v in full.metrics.items():
        np.testing.assert_array_equal(v, chunked.metrics[key], err_msg=key)
    assert full.metrics["tipped"].tolist() == [False, False, False, False, True]
    for i in range(5):
        single = simulate(lqr, params[i], bs.scenario(i))
        for key in ("max_abs_theta", "settling_time", "peak_thrust", "speed_error", "control_energy", "time_upright"):
            assert single.metrics[key] == pytest.approx(full.metrics[key][i], rel=1e-12, abs=1e-12), key
        run = full.run(i)
        n = min(len(run.t), len(single.t))
        np.testing.assert_allclose(run.states[:n], single.states[:n], rtol=0, atol=1e-12)


def test_step_path_equals_linear_kernel(lqr):
    # A controller without a linear form goes through controller.step run by run; same closed loop.
    sc = BatchScenario(n=2, t_end=2.0, theta0=[0.1, -0.15], push_force=[[80.0]], push_duration=[[0.1]],
                       push_time=[[0.5]])
    lin = simulate_batch(lqr, None, sc, engine="numpy")
    step = simulate_batch(StepOnly(lqr), None, sc)
    assert step.engine == "step"
    for key in ("max_abs_theta", "peak_thrust", "control_energy", "settling_time"):
        np.testing.assert_allclose(step.metrics[key], lin.metrics[key], rtol=1e-12, atol=1e-12)


def test_thrust_saturation_and_rate_limit_hold_exactly():
    K = dlqr_gain()
    ctrl = StateFeedback(K, limits=InputLimits(thrust_max=150.0, thrust_rate_max=3000.0))
    r = simulate(ctrl, scenario=Scenario(t_end=5.0, theta0=0.12))
    F = r.inputs[:, 0]
    assert np.max(np.abs(F)) <= 150.0
    assert r.metrics["peak_thrust"] == pytest.approx(150.0)
    assert np.max(np.abs(np.diff(F[:-1]))) <= 3000.0 * 0.01 + 1e-9
    assert r.metrics["time_saturated"] > 0
    # a scenario override tightens it further, and without limits the same start is never saturated
    r2 = simulate(ctrl, scenario=Scenario(t_end=5.0, theta0=0.12, limits={"thrust_max": 100.0}))
    assert np.max(np.abs(r2.inputs[:, 0])) <= 100.0
    free = simulate(StateFeedback(K, limits=InputLimits(thrust_max=1e6)), scenario=Scenario(t_end=5.0, theta0=0.12))
    assert free.metrics["time_saturated"] == 0.0
    assert free.metrics["peak_thrust"] > 150.0


def test_delay_shifts_measurements_by_k_samples(lqr):
    k = 3
    r = simulate(lqr, scenario=Scenario(t_end=2.0, theta0=0.05, delay_steps=k))
    np.testing.assert_array_equal(r.measurements[k:], r.states[:-k])
    np.testing.assert_array_equal(r.measurements[:k], np.tile(r.states[0], (k, 1)))
    # a long enough delay destabilizes the loop
    slow = simulate(lqr, scenario=Scenario(t_end=10.0, theta0=0.05, delay_steps=25))
    assert slow.tipped or slow.metrics["max_abs_theta"] > 0.3


def test_noise_is_seeded_and_has_the_requested_std(lqr):
    std = (0.0, 0.02, 0.003, 0.01)
    a = simulate(lqr, scenario=Scenario(t_end=10.0, noise_std=std, noise_seed=7))
    b = simulate(lqr, scenario=Scenario(t_end=10.0, noise_std=std, noise_seed=7))
    c = simulate(lqr, scenario=Scenario(t_end=10.0, noise_std=std, noise_seed=8))
    np.testing.assert_array_equal(a.measurements, b.measurements)
    assert not np.array_equal(a.measurements, c.measurements)
    e = a.measurements - a.states
    np.testing.assert_array_equal(e[:, 0], 0.0)
    for j in (1, 2, 3):
        assert np.std(e[:, j]) == pytest.approx(std[j], rel=0.1)
        assert abs(np.mean(e[:, j])) < 4 * std[j] / np.sqrt(len(e))


def test_rider_lean_adds_to_beta():
    # A constant rider lean of 0.1 rad on top of beta = 0 is the report's beta = 0.1 open loop.
    lean = simulate(ConstantInput(86.07374, 0.0), scenario=Scenario(t_end=20.0, rider_lean=([0.0, 1.0], [0.1, 0.1])))
    act = simulate(ConstantInput(86.07374, 0.1), scenario=Scenario(t_end=20.0))
    assert lean.metrics["time_upright"] == act.metrics["time_upright"]
    np.testing.assert_array_equal(lean.states, act.states)
    np.testing.assert_array_equal(lean.lean[:-1], 0.1)
    assert lean.metrics["peak_beta"] == 0.0 and act.metrics["peak_beta"] == pytest.approx(0.1)


def test_speed_tracking_with_integral_action():
    K = dlqr_gain(Q=np.diag([0.0, 1.0, 100.0, 10.0]))
    ctrl = SpeedPI(K, ki=-20.0, aw=0.0)
    sc = Scenario(t_end=30.0, speed_command=[(1.0, 3.0), (15.0, 5.5)])
    r = simulate(ctrl, scenario=sc)
    assert not r.tipped
    v = r.states[:, 1]
    assert v[np.searchsorted(r.t, 14.9)] == pytest.approx(3.0, abs=0.05)
    assert v[-1] == pytest.approx(5.5, abs=0.05)
    np.testing.assert_array_equal(r.reference[r.t < 1.0 - 1e-9], 0.0)
    assert r.reference[-1] == 5.5


def test_metrics_match_their_definitions(lqr):
    sc = Scenario(t_end=6.0, theta0=0.1, speed_command=0.5, pushes=[Push(100, 0.1, 2.0)])
    r = simulate(lqr, scenario=sc)
    m, th = r.metrics, r.states[:, 2]
    out = np.flatnonzero(np.abs(th) > sc.settle_band)
    assert m["settling_time"] == pytest.approx(r.t[out[-1] + 1])
    applied = slice(0, len(r.t) - 1)
    assert m["peak_thrust"] == pytest.approx(np.max(np.abs(r.inputs[applied, 0])))
    assert m["control_energy"] == pytest.approx(np.sum(r.inputs[applied, 0] ** 2) * 0.01)
    assert m["speed_error"] == pytest.approx(np.sqrt(np.mean((r.states[applied, 1] - 0.5) ** 2)))
    assert m["max_abs_theta"] >= np.max(np.abs(th)) - 1e-15
    assert m["final_x"] == r.states[-1, 0]
    never = simulate(lqr, scenario=Scenario(t_end=1.0, theta0=0.0))
    assert never.metrics["settling_time"] == 0.0


def test_other_plant_through_numpy_path(lqr):
    class Augmented(PlantBase):
        """The ideal plant plus a fifth state integrating |F_T| (exercises a non-canonical plant state)."""

        n_states = 5

        def __init__(self) -> None:
            self.inner = IdealPlant()
            self.params = self.inner.params

        def rhs(self, s, u, push=0.0):
            return np.column_stack((self.inner.rhs(s[:, :4], u, push), np.abs(u[:, 0])))

        def measure(self, s):
            return s[:, :4]

        def initial_state(self, theta0=0.0, x_dot0=0.0):
            return np.array([0.0, x_dot0, theta0, 0.0, 0.0])

    sc = Scenario(t_end=2.0, theta0=0.1, pushes=[Push(50, 0.1, 1.0)])
    fast = simulate(lqr, scenario=sc)
    aug = simulate(lqr, scenario=sc, plant=Augmented())
    np.testing.assert_allclose(aug.states, fast.states, rtol=0, atol=1e-12)
    assert aug.plant_states.shape == (len(aug.t), 5)
    assert aug.plant_states[-1, 4] == pytest.approx(np.sum(np.abs(fast.inputs[:-1, 0])) * 0.01, rel=1e-9)
    batch = simulate_batch(lqr, None, BatchScenario.from_scenario(sc, 3), plant_factory=lambda p, slope: Augmented())
    assert batch.engine == "numpy"
    np.testing.assert_allclose(batch.metrics["max_abs_theta"], fast.metrics["max_abs_theta"], rtol=1e-12)


def test_bad_arguments_raise_clear_errors(lqr):
    with pytest.raises(ParameterError, match="substep"):
        simulate(lqr, scenario=Scenario(t_end=1.0), substep=0.003)
    with pytest.raises(ParameterError, match="method"):
        simulate(lqr, method="euler")
    with pytest.raises(ParameterError, match="params have 2 runs but scenarios 3"):
        simulate_batch(lqr, BatchParams.stack([TransporterParams()] * 2), BatchScenario(n=3))
    with pytest.raises(ParameterError, match="chunk_size"):
        simulate_batch(lqr, None, None, chunk_size=0)
    with pytest.raises(ParameterError, match="engine"):
        simulate_batch(lqr, None, None, engine="gpu")
    with pytest.raises(ParameterError, match="Plant protocol"):
        simulate(lqr, scenario=Scenario(slope=0.1), plant=object())
