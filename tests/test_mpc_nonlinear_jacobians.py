"""The compiled SQP's shooting intervals and Jacobians against casadi's, the NLP's own.

:func:`segctrl.controllers.mpc_nonlinear_newton._intervals` propagates three tangent
columns (theta, theta_dot, thrust) and derives the lean's column from the theta column; the
reference is casadi's algorithmic derivative of the NLP's interval function
(``NonlinearMPC.interval_``), independent of the compiled code.
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("casadi")
pytest.importorskip("numba")

import casadi as ca
from hypothesis import given, settings
from hypothesis import strategies as st

from segctrl.controllers.mpc_nonlinear import NonlinearMPC
from segctrl.controllers.mpc_nonlinear_batch import newton_problem
from segctrl.controllers.mpc_nonlinear_newton import _intervals, _workspace

SETTINGS = {"F_T+beta": {}, "F_T": {"inputs": "F_T"}, "rk4 x2": {"rk4_steps": 2}}


@pytest.fixture(scope="module", params=list(SETTINGS))
def case(request):
    mpc = NonlinearMPC(time_limit=0, **SETTINGS[request.param])
    F = mpc.interval_
    xb, ub, d = ca.SX.sym("x", 4), ca.SX.sym("u", F.size1_in(1)), ca.SX.sym("d")
    y = F(xb, ub, d)
    jac = ca.Function("J", [xb, ub, d], [y, ca.jacobian(y, xb), ca.jacobian(y, ub)])
    return mpc, newton_problem(mpc), jac


def _compiled(pr, X, U, d, idx):
    N, nu = U.shape
    FX, A, B = np.zeros((N, 4)), np.zeros((N, 4, 4)), np.zeros((N, 4, nu))
    _intervals(X, U, idx, d, pr["sx"], pr["su"], nu, pr["h"], pr["n_rk4"], pr["k"], FX, A, B,
               _workspace(N))
    return FX, A, B


@settings(max_examples=15, deadline=None, derandomize=True)
@given(seed=st.integers(0, 2**32 - 1), d=st.floats(-0.2, 0.2))
def test_intervals_and_jacobians_are_casadis(case, seed, d):
    mpc, pr, jac = case
    N, nu = mpc.solver_problem().iu.shape
    rng = np.random.default_rng(seed)
    # scaled states and inputs over the NLP's range: |theta| up to 0.4 rad, inputs within bounds
    X = rng.uniform(-1.0, 1.0, (N, 4)) * np.array([2.0, 2.0, 0.4, 3.0]) / pr["sx"]
    U = rng.uniform(-1.0, 1.0, (N, nu))
    FX, A, B = _compiled(pr, X, U, d, np.arange(N, dtype=np.int64))
    for kk in range(N):
        y, Ar, Br = (np.asarray(v) for v in jac(X[kk], U[kk], d))
        np.testing.assert_allclose(FX[kk], y.ravel(), rtol=0, atol=1e-13)
        np.testing.assert_allclose(A[kk], Ar, rtol=0, atol=1e-12 * (1.0 + np.abs(Ar).max()))
        np.testing.assert_allclose(B[kk], Br, rtol=0, atol=1e-12 * (1.0 + np.abs(Br).max()))


def test_each_interval_is_the_same_alone_and_with_the_others(case):
    """Stage by stage across the horizon or alone: the same bits (a run's numbers are its own)."""
    mpc, pr, _ = case
    N, nu = mpc.solver_problem().iu.shape
    rng = np.random.default_rng(3)
    X = rng.uniform(-0.5, 0.5, (N, 4))
    U = rng.uniform(-1.0, 1.0, (N, nu))
    FX, A, B = _compiled(pr, X, U, 0.05, np.arange(N, dtype=np.int64))
    some = np.array([N - 1, 0, 7], dtype=np.int64)
    FXs, As, Bs = _compiled(pr, X, U, 0.05, some)
    np.testing.assert_array_equal(FXs[some], FX[some])
    np.testing.assert_array_equal(As[some], A[some])
    np.testing.assert_array_equal(Bs[some], B[some])
    for kk in (0, 11):
        FX1, A1, B1 = _compiled(pr, X, U, 0.05, np.array([kk], dtype=np.int64))
        np.testing.assert_array_equal(FX1[kk], FX[kk])
        np.testing.assert_array_equal(A1[kk], A[kk])
        np.testing.assert_array_equal(B1[kk], B[kk])
