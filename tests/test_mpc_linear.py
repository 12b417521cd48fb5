"""Linear MPC on OSQP: LQR equivalence, constraints on the nonlinear plant, fallback, settings."""

from __future__ import annotations

import numpy as np
import pytest
from controller_cases import assert_within_limits, run_closed_loop

from segctrl.controllers.base import InputLimits
from segctrl.controllers.mpc_linear import LinearMPC
from segctrl.errors import ControllerError

pytest.importorskip("osqp")

F_MAX = 400.0


def closed_loop(ctrl, params, theta0, t_end, *, push=(0.0, 0.0, 0.0), speed_command=None):
    """One engine run at 1 ms RK4 substeps: (states after each sample, applied inputs, the
    controller's own outputs, tipped). Bounds are asserted on the own outputs: the engine
    clips what it applies and records."""
    speed = None if speed_command is None else (lambda t: speed_command)
    res = run_closed_loop(ctrl, theta0=theta0, t_end=t_end, push=push, speed=speed,
                          substeps=round(ctrl.dt / 1e-3), params=params)
    return res["states"], res["inputs"], res["outputs"], res["tipped"]


@pytest.fixture(scope="module")
def mpc() -> LinearMPC:
    # time_limit=0: no wall-clock fallbacks, so the tests are deterministic on a loaded machine
    return LinearMPC(time_limit=0)


def _unconstrained_gain(ctrl: LinearMPC, eps: float = 1e-4) -> np.ndarray:
    """The MPC's first move as a linear map of the state, probed at tiny states."""
    K = np.zeros((ctrl.settings.n_inputs, 4))
    for j in range(4):
        e = np.zeros(4)
        e[j] = eps
        ctrl.reset()
        K[:, j] = -ctrl.step(e, 0.0)[ctrl.settings.input_index] / eps
    return K


@pytest.mark.parametrize("shortcut", [False, True], ids=["osqp", "shortcut"])
@pytest.mark.parametrize("inputs", ["F_T", "F_T+beta"])
def test_first_move_equals_lqr_with_inactive_constraints(inputs, shortcut, params):
    ctrl = LinearMPC(params, inputs=inputs, time_limit=0, unconstrained_shortcut=shortcut)
    rng = np.random.default_rng(5)
    for _ in range(5):
        y = rng.normal(scale=[0.05, 0.05, 0.01, 0.02])
        ctrl.reset()
        u = ctrl.step(y, 0.0)[ctrl.settings.input_index]
        u_lqr = -ctrl.K_ @ y
        assert np.all(np.abs(u_lqr) < 0.5 * ctrl.model_.u_bound)  # constraints inactive
        np.testing.assert_allclose(u, u_lqr, atol=1e-6, rtol=0)
    assert ctrl.fallbacks_ == 0


def test_dare_gain_matches_python_control_dlqr(params):
    import control

    ctrl = LinearMPC(params, inputs="F_T", time_limit=0)
    K, _, _ = control.dlqr(ctrl.model_.A, ctrl.model_.B, ctrl.model_.Q, ctrl.model_.R)
    np.testing.assert_allclose(ctrl.K_, K, rtol=1e-8)


def test_terminal_weight_q_does_not_stabilize_but_dare_does(params):
    # the measured case: Q = I, R = 1e-4, N = 50, thrust only, P_N = Q -> |eig| = 1.007
    kw = dict(inputs="F_T", Q=[1.0, 1.0, 1.0, 1.0], R=[1e-4], time_limit=0,
              limits=InputLimits(thrust_max=1e6))
    A, B = LinearMPC(params, **kw).model_.A, LinearMPC(params, **kw).model_.B
    rho_q = np.abs(np.linalg.eigvals(A - B @ _unconstrained_gain(LinearMPC(params, terminal="Q", **kw)))).max()
    rho_dare = np.abs(np.linalg.eigvals(A - B @ _unconstrained_gain(LinearMPC(params, **kw)))).max()
    assert rho_q == pytest.approx(1.0075, abs=5e-4)
    assert rho_dare < 0.99


def test_upright_30s_from_0p15_thrust_bound_exact(mpc, params):
    x, u, own, tipped = closed_loop(mpc, params, 0.15, 30.0)
    assert not tipped
    assert_within_limits(own, mpc.limits_)  # F_MAX and beta_max, as the MPC returned them
    assert mpc.limits_.thrust_max == F_MAX
    assert np.abs(own[:, 0]).max() > 0.9 * F_MAX  # the bound is reached, not avoided
    np.testing.assert_array_equal(u, own[:len(u)])  # nothing left for the actuator limits to clip
    assert abs(x[-1, 2]) < 1e-3 and abs(x[-1, 0]) < 0.05
    assert mpc.fallbacks_ == 0


def test_upright_through_push(mpc, params):
    x, _u, own, tipped = closed_loop(mpc, params, 0.0, 10.0, push=(300.0, 0.2, 1.0))
    assert not tipped
    assert np.abs(x[:, 2]).max() > 0.02  # the push did something
    assert abs(x[-1, 2]) < 1e-3
    assert_within_limits(own, mpc.limits_)


def test_soft_theta_bound_held_within_margin(params):
    # thrust only, a tight pitch bound and a hard push (unknown to the MPC): the QP stays
    # feasible and |theta| exceeds the soft bound by at most 0.005 rad
    push = (400.0, 0.3, 0.5)
    ctrl = LinearMPC(params, inputs="F_T", theta_max=0.1, time_limit=0)
    free = LinearMPC(params, inputs="F_T", theta_max=1.5, time_limit=0)
    x, _u, own, _ = closed_loop(ctrl, params, 0.0, 5.0, push=push)
    xf, _, _, _ = closed_loop(free, params, 0.0, 5.0, push=push)
    assert np.abs(xf[:, 2]).max() > 0.3          # without the bound theta goes much further
    assert np.abs(x[:, 2]).max() <= 0.1 + 0.005
    assert_within_limits(own, ctrl.limits_)
    assert ctrl.fallbacks_ == 0


def test_infeasible_start_beyond_soft_bound(params):
    # theta0 beyond theta_max: the slack keeps the QP feasible; no fallback, recovers
    ctrl = LinearMPC(params, theta_max=0.1, time_limit=0)
    ctrl.reset()
    ctrl.step(np.array([0.0, 0.0, 0.2, 0.0]), 0.0)
    assert ctrl.fallbacks_ == 0
    assert ctrl.predicted()["slack"].max() > 0.05
    x, _u, _own, tipped = closed_loop(ctrl, params, 0.2, 8.0)
    assert not tipped and abs(x[-1, 2]) < 1e-3
    assert ctrl.fallbacks_ == 0


def test_unrecoverable_start_gives_bounded_finite_inputs(params):
    ctrl = LinearMPC(params, inputs="F_T", time_limit=0)
    _, _, own, tipped = closed_loop(ctrl, params, 1.0, 3.0)
    assert tipped
    assert_within_limits(own, ctrl.limits_)  # finite, and within F_MAX as the MPC returned them


def test_speed_tracking(params):
    ctrl = LinearMPC(params, time_limit=0)
    x, _u, _own, tipped = closed_loop(ctrl, params, 0.0, 15.0, speed_command=3.0)
    assert not tipped
    assert x[-1, 1] == pytest.approx(3.0, abs=0.01)
    assert abs(x[-1, 2]) < 1e-3


def test_rider_lean_as_measured_disturbance(params):
    from segctrl.plant.ideal import ideal_rhs

    lean = 0.05
    ctrl = LinearMPC(params, inputs="F_T", time_limit=0)
    ctrl.reset()
    s = np.zeros(4)
    h = ctrl.dt / 10
    for k in range(500):
        u = ctrl.step(s, k * ctrl.dt, lean=lean)
        ua = u + np.array([0.0, lean])  # the engine adds the lean to beta
        for _ in range(10):
            k1 = ideal_rhs(s, ua, params)
            k2 = ideal_rhs(s + h / 2 * k1, ua, params)
            k3 = ideal_rhs(s + h / 2 * k2, ua, params)
            k4 = ideal_rhs(s + h * k3, ua, params)
            s = s + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    # the rider's angle phi = theta + lean returns to zero and the vehicle comes to rest
    assert s[2] == pytest.approx(-lean, abs=1e-3)
    assert abs(s[1]) < 1e-2 and abs(u[0]) < 1.0


def test_rate_limits_respected(params):
    lim = InputLimits(thrust_rate_max=2000.0, beta_rate_max=1.0)
    ctrl = LinearMPC(params, limits=lim, time_limit=0)
    _x, _u, own, tipped = closed_loop(ctrl, params, 0.1, 5.0)
    assert not tipped
    du = np.abs(np.diff(own, axis=0))  # the MPC's own moves, before the engine's rate clipping
    assert du[:, 0].max() <= 2000.0 * ctrl.dt + 1e-9
    assert du[:, 1].max() <= 1.0 * ctrl.dt + 1e-9
    assert ctrl.fallbacks_ == 0


def test_slip_limit_tightens_thrust_bound(params):
    ctrl = LinearMPC(params, slip_mu=0.2, time_limit=0)
    bound = 0.2 * (params.base_mass + params.rider_mass) * params.gravity
    assert ctrl.model_.u_bound[0] == pytest.approx(bound)
    _, _, own, _ = closed_loop(ctrl, params, 0.15, 2.0)
    assert np.abs(own[:, 0]).max() <= bound + 1e-9
    assert np.abs(own[:, 0]).max() > 0.9 * bound


def test_forced_solver_failure_falls_back_to_lqr(params):
    # one OSQP iteration, no warm start: every solve ends "maximum iterations reached" (OSQP's step:
    # the default active-set step's failures are tests/test_mpc_step_compiled.py's)
    ctrl = LinearMPC(params, max_iter=1, warm_start="none", time_limit=0, unconstrained_shortcut=False,
                     solver="osqp")
    ctrl.reset()
    y = np.array([0.01, 0.0, 0.02, 0.0])
    u = ctrl.step(y, 0.0)
    assert ctrl.fallbacks_ == 1
    assert "maximum iterations" in next(iter(ctrl.fallback_reasons_))
    np.testing.assert_allclose(u, np.clip(-ctrl.K_ @ y, -ctrl.model_.u_bound, ctrl.model_.u_bound))
    _x, _u, _own, tipped = closed_loop(ctrl, params, 0.1, 5.0)
    # 250 samples in 5 s; the engine also computes (records, does not apply) the command at t_end
    assert not tipped and ctrl.fallbacks_ == 251
    assert ctrl.summary()["fallbacks"] == 251


def test_non_finite_solution_and_measurement_fall_back(params, monkeypatch):
    ctrl = LinearMPC(params, time_limit=0)
    ctrl.reset()
    monkeypatch.setattr(ctrl, "_solve", lambda *a: (np.array([np.nan, 0.0]), "solved"))
    u = ctrl.step(np.array([0.0, 0.0, 0.05, 0.0]), 0.0)
    assert np.all(np.isfinite(u)) and ctrl.fallback_reasons_["non-finite solution"] == 1
    u = ctrl.step(np.array([0.0, np.nan, 0.05, 0.0]), 0.02)
    assert np.all(np.isfinite(u)) and ctrl.fallback_reasons_["non-finite measurement"] == 1


def test_time_limit_falls_back(params):
    ctrl = LinearMPC(params, time_limit=1e-9)
    u = ctrl.step(np.array([0.0, 0.0, 0.05, 0.0]), 0.0)
    assert ctrl.fallbacks_ == 1 and np.all(np.isfinite(u))
    assert "time limit" in next(iter(ctrl.fallback_reasons_))  # OSQP's or the wall-clock check


def test_summary_reports_timing_and_fallbacks(mpc, params):
    closed_loop(mpc, params, 0.05, 1.0)
    s = mpc.summary()
    assert s["controller"] == "mpc_linear" and s["fallbacks"] == 0
    assert s["solve_time_median_ms"] > 0 and s["steps"] == 51  # 50 samples + the command at t_end
    assert s["tolerances"]["eps_abs"] == mpc.settings.eps_abs


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"horizon": 0}, r"horizon = 0 samples: must be in \[1, 1000\] samples"),
        ({"horizon": 2.5}, "horizon = 2.5 samples: must be an integer"),
        ({"Q": [1.0, -1.0, 1.0, 1.0]}, "Q = .*positive semidefinite"),
        ({"R": [1e-5, -1.0]}, "R = .*positive definite"),
        ({"R": [1e-5]}, "R has 1 entries: expected 2"),
        ({"theta_max": 2.0}, r"theta_max = 2.0 rad: must be in \(0, pi/2\) rad"),
        ({"theta_max": 0.0}, r"theta_max = 0.0 rad: must be in \(0, pi/2\)"),
        ({"limits": {"thrust_max": -400.0}}, r"limits.thrust_max = -400.0 N: must be > 0"),
        ({"limits": {"beta_max": 2.0}}, r"limits.beta_max = 2.0 rad: must be in \(0, pi/2\) rad"),
        ({"limits": {"thrust_max": float("inf")}}, "limits.thrust_max = inf N: must be finite and > 0 N"),
        ({"slack_l1": -1.0}, "slack_l1 = -1.0: must be >= 0"),
        ({"dt": -0.01}, r"dt = -0.01 s: must be in \(0, 1\] s"),
        ({"inputs": "beta"}, "inputs = 'beta'.*must be one of F_T, F_T\\+beta"),
        ({"horizn": 5}, "unknown setting 'horizn'.*did you mean 'horizon'"),
        ({"eps_abs": 0.0}, "eps_abs = 0.0: must be > 0"),
        ({"warm_start": "hot"}, "warm_start = 'hot'"),
    ],
)
def test_bad_settings_raise_clear_errors(kwargs, match, params):
    with pytest.raises(ControllerError, match=match):
        LinearMPC(params, **kwargs)


def test_unconstrained_shortcut_is_the_qp_optimum_and_only_when_feasible(params):
    # The LQR plan is taken only when it meets every constraint; then it equals OSQP's answer
    # (to OSQP's polished accuracy), and where a constraint binds, OSQP runs.
    rng = np.random.default_rng(11)
    on = LinearMPC(params, time_limit=0)
    off = LinearMPC(params, time_limit=0, unconstrained_shortcut=False)
    taken = skipped = 0
    for scale in (0.02, 0.05, 0.2, 0.5):
        for _ in range(6):
            y = rng.normal(scale=[0.2, 0.3, scale, 2 * scale])
            u_prev = rng.uniform(-1, 1, 2) * on.model_.u_bound * 0.5
            for c in (on, off):
                c.reset()
                c.step(y, 0.0)  # first step (no rate row), then one with the previous input set
                c._u_prev = u_prev.copy()
                c._first = False
            before = on.unconstrained_steps_
            a, b = on.step(y, 0.02), off.step(y, 0.02)
            if on.unconstrained_steps_ > before:
                taken += 1
                np.testing.assert_allclose(a, b, atol=1e-6 * np.maximum(on.model_.u_bound, 1.0).max(), rtol=0)
            else:
                skipped += 1
                plan = on.predicted()
                assert plan is not None  # OSQP planned it
    assert taken > 0 and skipped > 0  # both branches exercised
    assert off.unconstrained_steps_ == 0 and off.summary()["unconstrained_steps"] == 0


def test_shortcut_off_with_a_terminal_weight_other_than_dare(params):
    ctrl = LinearMPC(params, terminal="Q", time_limit=0)
    ctrl.reset()
    ctrl.step(np.array([0.0, 0.0, 0.01, 0.0]), 0.0)
    assert ctrl.unconstrained_steps_ == 0  # with P = Q the unconstrained optimum is not the LQR plan


def test_settings_with_changes_validates_and_names_unknown_settings():
    from segctrl.controllers.mpc_settings import LinearMPCSettings, NonlinearMPCSettings

    s = LinearMPCSettings()
    assert s.with_changes(horizon=10).horizon == 10 and s.horizon == 50
    with pytest.raises(ControllerError, match=r"unknown MPC setting 'horizn' \(did you mean 'horizon'\?\)"):
        s.with_changes(horizn=10)
    with pytest.raises(ControllerError, match="horizon = 0"):
        s.with_changes(horizon=0)
    assert s.time_limit_s == 0.0 and s.with_changes(time_limit=0.02).time_limit_s == 0.02
    assert NonlinearMPCSettings(time_limit=0.5).time_limit_s == 0.5
