"""The nonlinear MPC's compiled SQP on every constraint: input boxes, input-rate bounds, soft pitch bound.

Against casadi ``sqpmethod`` converged tightly (tol 1e-12): the solution, the first move and the
multipliers (casadi's convention) where the rate bounds between stages bind, where the pitch goes
beyond its soft bound (a positive slack), and where both do; the compiled SQP, not casadi, takes
these steps. Measured: first moves within 4e-10 of the range (thrust / 400 N, lean / 0.35 rad),
decision vectors within 4e-10 (scaled units), multipliers within 6e-11 of their largest.
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("casadi")
pytest.importorskip("numba")

from segctrl.controllers.mpc_nonlinear import NonlinearMPC

#: The shipped design's limits (designs/mpc_nonlinear.toml): with input-rate bounds.
LIMITS = {"thrust_max": 400.0, "beta_max": 0.35, "thrust_rate_max": 10000.0, "beta_rate_max": 3.0}
#: Relative to each input's range.
RANGE = np.array([400.0, 0.35])

#: (state and command, last applied input or None): beyond the pitch bound; the rate bounds
#: binding from a last input far from the plan's; both; near upright.
CASES = [([0.0, 0.0, 0.35, 0.5, 0.0], None), ([0.0, 0.0, 0.29, 0.8, 0.0], None),
         ([0.1, 1.0, -0.2, -1.0, 1.0], [300.0, 0.3]), ([0.0, 0.0, 0.05, 0.0, 0.0], [-100.0, -0.15]),
         ([-0.2, -0.5, 0.12, 0.9, -0.5], [-250.0, 0.2])]


@pytest.fixture(scope="module")
def pair() -> tuple[NonlinearMPC, NonlinearMPC]:
    return (NonlinearMPC(time_limit=0, limits=LIMITS),
            NonlinearMPC(time_limit=0, limits=LIMITS, solver="sqpmethod", tol=1e-12, max_iter=100))


def _compiled(mpc, w, u_prev):
    pol = mpc.batch_policy()
    pol.reset(1)
    if u_prev is not None:
        pol.first = False
        pol.u_prev = np.array([u_prev])
    u = pol.command(np.array([w]), 0.0)[0]
    return pol, u


def _reference(ref, w, u_prev):
    ref.reset()
    if u_prev is not None:
        ref._first = False
        ref._u_prev = np.array(u_prev)
    u = ref.step(np.array(w[:4]), 0.0, w[4])
    return (u, *ref.warm_start())


@pytest.mark.parametrize(("w", "u_prev"), CASES)
def test_every_constraint_is_the_tight_sqp_solution(pair, w, u_prev):
    fast, ref = pair
    pol, u = _compiled(fast, w, u_prev)
    assert pol.newton_steps_ == 1 and pol.sqp_steps_ == 0  # casadi's SQP did not run
    u_ref, w_ref, lg_ref, lx_ref = _reference(ref, w, u_prev)
    assert np.max(np.abs(u - u_ref) / RANGE) < 1e-8
    assert np.abs(pol.w[0] - w_ref).max() < 1e-8
    scale = 1.0 + np.abs(lg_ref).max()
    assert np.abs(pol.lam_g[0] - lg_ref).max() < 1e-8 * scale
    assert np.abs(pol.lam_x[0] - lx_ref).max() < 1e-8 * scale


def test_the_cases_bind_the_rate_and_pitch_bounds(pair):
    """The battery is what it claims: rate bounds between stages and positive slacks bind."""
    fast, _ = pair
    pb = fast.solver_problem()
    rates, slacks = 0, 0
    for w, u_prev in CASES:
        pol, _ = _compiled(fast, w, u_prev)
        sol = pol.w[0]
        U = sol[pb.iu]
        rates += int(np.sum(np.abs(np.diff(U, axis=0)) >= pb.rate_scaled - 1e-9))
        slacks += int(np.sum(sol[pb.ie] > 1e-9))
        # every bound met
        assert np.all(np.abs(np.diff(U, axis=0)) <= pb.rate_scaled + 1e-9)
        assert np.all(np.abs(U) <= 1.0 + 1e-12)
        theta = sol[pb.ix[1:, 2]]
        assert np.all(np.abs(theta) <= pb.theta_max_scaled + sol[pb.ie] + 1e-9)
    assert rates >= 3 and slacks >= 10


def test_closed_loop_beyond_the_pitch_bound_needs_no_casadi(pair):
    """A run from past the soft pitch bound, stepped one sample at a time: every step compiled."""
    fast, ref = pair
    fast.reset()
    y = np.array([0.0, 0.0, 0.31, 0.4])
    u = fast.step(y, 0.0, 0.0)
    ref.reset()
    u_ref = ref.step(y, 0.0, 0.0)
    assert fast.newton_steps_ == 1
    assert np.max(np.abs(u - u_ref) / RANGE) < 1e-8
    y2 = np.array([0.0, 0.05, 0.30, 0.2])
    u2, u2_ref = fast.step(y2, fast.dt, 0.0), ref.step(y2, ref.dt, 0.0)  # warm started, rate-bounded
    assert fast.newton_steps_ == 2
    assert np.max(np.abs(u2 - u2_ref) / RANGE) < 1e-8
