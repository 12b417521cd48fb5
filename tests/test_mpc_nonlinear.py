"""Nonlinear MPC (casadi, multiple shooting): stabilization, agreement, recovery, fallback."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("casadi")

from controller_cases import assert_within_limits, run_closed_loop

from segctrl.controllers.mpc_linear import LinearMPC
from segctrl.controllers.mpc_nonlinear import NonlinearMPC
from segctrl.errors import ControllerError
from segctrl.recovery import is_recovered, max_recoverable_theta0

F_MAX = 400.0


def closed_loop(ctrl, params, theta0, t_end, *, push=(0.0, 0.0, 0.0)):
    """One engine run at 1 ms RK4 substeps: (states after each sample, applied inputs, the
    controller's own outputs, tipped). Bounds are asserted on the own outputs: the engine
    clips what it applies and records."""
    res = run_closed_loop(ctrl, theta0=theta0, t_end=t_end, push=push, substeps=round(ctrl.dt / 1e-3),
                          params=params)
    return res["states"], res["inputs"], res["outputs"], res["tipped"]


@pytest.fixture(scope="module")
def nmpc() -> NonlinearMPC:
    return NonlinearMPC(time_limit=0)


def test_upright_30s_from_0p15_thrust_bound_exact(nmpc, params):
    x, u, own, tipped = closed_loop(nmpc, params, 0.15, 30.0)
    assert not tipped
    assert nmpc.limits_.thrust_max == F_MAX
    assert_within_limits(own, nmpc.limits_)  # F_MAX and beta_max, as the MPC returned them
    assert np.abs(own[:, 0]).max() > 0.9 * F_MAX
    np.testing.assert_array_equal(u, own[:len(u)])  # nothing left for the actuator limits to clip
    assert np.abs(x[:, 2]).max() <= nmpc.settings.theta_max
    assert abs(x[-1, 2]) < 1e-3 and abs(x[-1, 0]) < 0.05
    assert nmpc.fallbacks_ == 0


def test_upright_through_push(nmpc, params):
    x, _u, own, tipped = closed_loop(nmpc, params, 0.0, 8.0, push=(300.0, 0.2, 1.0))
    assert not tipped and abs(x[-1, 2]) < 1e-3
    assert_within_limits(own, nmpc.limits_)


def test_soft_theta_bound_held_within_margin(params):
    # a 320 N push: the pitch reaches the bound (max |theta| = 0.1 rad) and the MPC holds it.
    # At 350 N the bound is only just feasible at 400 N (= F_max): three SQP solves near
    # t = 0.9 s fail or not depending on the last bits of the LQR gains and the plant
    # integration (they fail with OpenBLAS's Haswell kernels, not with its SkylakeX ones), and
    # then the LQR fallback, not the MPC, overshoots the bound. casadi's SQP alone: with the compiled
    # SQP taking the steps before the bound binds (solver = "newton"), the last bits differ and at
    # 315-320 N one to three of those solves fail (max |theta| 0.1008 rad, within the margin)
    ctrl = NonlinearMPC(params, inputs="F_T", theta_max=0.1, time_limit=0, solver="sqpmethod")
    x, _u, own, tipped = closed_loop(ctrl, params, 0.0, 4.0, push=(320.0, 0.3, 0.5))
    assert not tipped and ctrl.fallbacks_ == 0
    assert 0.1 - 1e-3 <= np.abs(x[:, 2]).max() <= 0.1 + 0.005  # the bound binds, and holds
    assert_within_limits(own, ctrl.limits_)


@pytest.mark.parametrize("inputs", ["F_T", "F_T+beta"])
def test_agrees_with_linear_mpc_near_upright(inputs, params):
    lin = LinearMPC(params, inputs=inputs, horizon=30, time_limit=0)
    non = NonlinearMPC(params, inputs=inputs, horizon=30, time_limit=0)
    for y in ([0.0, 0.0, 0.005, 0.0], [0.02, -0.01, -0.003, 0.01]):
        lin.reset()
        non.reset()
        ul, un = lin.step(np.array(y), 0.0), non.step(np.array(y), 0.0)
        # O(|x|^2) model difference: agree to 1 % of the move (and 0.05 N)
        np.testing.assert_allclose(un[0], ul[0], rtol=1e-2, atol=0.05)
        np.testing.assert_allclose(un[1], ul[1], rtol=1e-2, atol=1e-4)
    xl, _, _, _ = closed_loop(lin, params, 0.02, 3.0)
    xn, _, _, _ = closed_loop(non, params, 0.02, 3.0)
    assert np.abs(xl[:, 2] - xn[:, 2]).max() < 2e-4


@pytest.mark.parametrize("solver", ["rti", "ipopt"])
def test_other_solvers_stabilize(solver, params):
    ctrl = NonlinearMPC(params, solver=solver, time_limit=0, max_iter=100)
    x, _u, own, tipped = closed_loop(ctrl, params, 0.15, 3.0)
    assert not tipped and abs(x[-1, 2]) < 5e-3
    assert_within_limits(own, ctrl.limits_)
    assert ctrl.fallbacks_ == 0


def test_mpcs_recover_where_lqr_fails_up_to_the_thrust_limit(params):
    # thrust only at F_max = 400 N. Measured largest recoverable tilts (5 s, 1e-3 rad):
    # LQR 0.337, linear MPC 0.432, nonlinear MPC 0.432 rad. No controller can do better than
    # atan(F_max / (a1 g)) = 0.435 rad: beyond it even full thrust cannot hold the pitch.
    bound = np.arctan(F_MAX / (params.a1 * params.gravity))
    assert bound == pytest.approx(0.4350, abs=1e-4)
    non = NonlinearMPC(params, inputs="F_T", time_limit=0)
    lin = LinearMPC(params, inputs="F_T", time_limit=0)
    lqr = lin.fallback_controller()
    assert is_recovered(non, params, 0.40) and is_recovered(lin, params, 0.40)
    assert not is_recovered(lqr, params, 0.40)
    assert not is_recovered(non, params, bound + 0.005)


def test_max_recoverable_theta0_brackets_the_boundary(params):
    lqr = LinearMPC(params, inputs="F_T", time_limit=0).fallback_controller()
    res = max_recoverable_theta0(lqr, params, lo=0.2, hi=0.5, tolerance=4e-3)
    assert 0.2 < res.theta0_max < 0.5 and res.tolerance <= 4e-3
    assert is_recovered(lqr, params, res.theta0_max)
    assert not is_recovered(lqr, params, res.theta0_max + res.tolerance + 1e-4)
    assert res.to_dict()["thrust_max"] == F_MAX
    with pytest.raises(ControllerError, match="bracket"):
        max_recoverable_theta0(lqr, params, lo=0.5, hi=0.2)


class _FailingSolver:
    """Stands in for the casadi solver: returns NaN and reports failure."""

    def __init__(self, solver):
        self._solver = solver

    def __call__(self, **kwargs):
        out = self._solver(**kwargs)
        out["x"] = out["x"] * np.nan
        return out

    def stats(self):
        return {"success": False, "return_status": "forced failure", "iter_count": 0}


def test_forced_solver_failure_falls_back_to_lqr(params):
    ctrl = NonlinearMPC(params, time_limit=0, solver="sqpmethod")  # casadi's solver on every step
    ctrl.solver_ = _FailingSolver(ctrl.solver_)
    ctrl.reset()
    y = np.array([0.0, 0.0, 0.02, 0.0])
    u = ctrl.step(y, 0.0)
    np.testing.assert_allclose(u, np.clip(-ctrl.K_ @ y, -ctrl.model_.u_bound, ctrl.model_.u_bound))
    assert ctrl.fallbacks_ == 1 and ctrl.fallback_reasons_["non-finite solution"] == 1
    _x, _u, _own, tipped = closed_loop(ctrl, params, 0.1, 3.0)
    # 150 samples in 3 s; the engine also computes (records, does not apply) the command at t_end
    assert not tipped and ctrl.summary()["fallbacks"] == 151


def test_sqp_failure_status_falls_back(params):
    # one SQP iteration from a cold start at a large tilt cannot converge (casadi's SQP on every step)
    ctrl = NonlinearMPC(params, max_iter=1, time_limit=0, solver="sqpmethod")
    ctrl.reset()
    u = ctrl.step(np.array([0.0, 0.0, 0.3, 0.0]), 0.0)
    assert ctrl.fallbacks_ == 1 and np.all(np.abs(u) <= ctrl.model_.u_bound)


def test_infeasible_start_beyond_soft_bound(params):
    ctrl = NonlinearMPC(params, theta_max=0.1, time_limit=0)
    x, _, _, tipped = closed_loop(ctrl, params, 0.2, 5.0)
    assert not tipped and abs(x[-1, 2]) < 1e-3
    assert ctrl.fallbacks_ == 0


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"horizon": 0}, r"horizon = 0 samples: must be in \[1, 1000\] samples"),
        ({"solver": "osqp"}, "solver = 'osqp'.*must be one of newton, sqpmethod, ipopt, rti"),
        ({"rk4_steps": 0}, "rk4_steps = 0"),
        ({"Q": [1.0, 1.0, -5.0, 1.0]}, "positive semidefinite"),
        ({"tol": -1.0}, "tol = -1.0: must be > 0"),
    ],
)
def test_bad_settings_raise_clear_errors(kwargs, match, params):
    with pytest.raises(ControllerError, match=match):
        NonlinearMPC(params, **kwargs)
