"""The nonlinear MPC stepped for a chunk of runs at once, against the per-run SQP reference.

Measured (nonlinear plant, the shipped design's settings and limits): max |theta| difference
of the batched closed loops from the per-run casadi SQP's on the report's ride 1.2e-10 rad,
from 0.3 rad 2e-12, from 0.4 rad 8e-13 (both recover, with the same one LQR fallback), a
300 N x 0.3 s push 2e-11 rad.
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("casadi")
pytest.importorskip("numba")

from hypothesis import given, settings
from hypothesis import strategies as st
from mc_support import mpc_campaign

from segctrl.controllers.mpc_nonlinear import NonlinearMPC
from segctrl.params import TransporterParams
from segctrl.simulate.closedloop import simulate, simulate_batch
from segctrl.simulate.scenario import Push, Scenario

#: The shipped design's limits (designs/mpc_nonlinear.toml): with input-rate bounds.
LIMITS = {"thrust_max": 400.0, "beta_max": 0.35, "thrust_rate_max": 10000.0, "beta_rate_max": 3.0}


@pytest.fixture(scope="module")
def nmpc() -> NonlinearMPC:
    return NonlinearMPC(time_limit=0, limits=LIMITS)


def _batch(mpc):
    from segctrl.controllers.mpc_nonlinear_batch import BatchNonlinearMPC

    return BatchNonlinearMPC(mpc)


def _assert_close(u, u_ref, tol_thrust, tol_beta):
    """Thrust (N) and lean (rad) commands equal within the given tolerances."""
    d = np.abs(np.asarray(u) - np.asarray(u_ref))
    assert d[0] <= tol_thrust and d[1] <= tol_beta, (u, u_ref, d)


def _reference_step(mpc, w):
    """One per-run step from a fresh reset: input, solution and multipliers of casadi's SQP."""
    mpc.reset()
    u = mpc.step(w[:4], 0.0, w[4])
    return (u, *mpc.warm_start())


@pytest.mark.parametrize("w", [[0.0, 0.0, 0.05, 0.0, 0.0], [0.1, 0.2, -0.03, 0.1, 0.5],
                               [-0.3, -0.4, 0.06, -0.1, -0.5]])
def test_newton_step_is_the_sqp_solution_with_its_multipliers(nmpc, w):
    w = np.array(w)
    pol = _batch(nmpc)
    pol.reset(1)
    u = pol.command(w[None, :], 0.0)[0]
    assert pol.newton_steps_ == 1 and pol.sqp_steps_ == 0
    u_ref, w_ref, lg_ref, lx_ref = _reference_step(nmpc, w)
    _assert_close(u, u_ref, 1e-6, 1e-9)  # N, rad: the SQP's own tolerance
    assert np.abs(pol.w[0] - w_ref).max() < 1e-8
    # the multipliers, in casadi's convention, are the SQP's (its warm start after a Newton step)
    scale = 1.0 + np.abs(lg_ref).max()
    assert np.abs(pol.lam_g[0] - lg_ref).max() < 1e-7 * scale
    assert np.abs(pol.lam_x[0] - lx_ref).max() < 1e-7 * scale


def test_held_inputs_are_the_sqp_solution(nmpc):
    w = np.array([0.0, 0.0, 0.25, 0.5, 0.0])  # the thrust and lean bounds bind
    pol = _batch(nmpc)
    pol.reset(1)
    u = pol.command(w[None, :], 0.0)[0]
    assert pol.newton_steps_ == 1 and pol.sqp_steps_ == 0
    u_ref, w_ref, lg_ref, lx_ref = _reference_step(nmpc, w)
    np.testing.assert_allclose(u, u_ref, rtol=0, atol=1e-9)  # at the bounds
    assert np.abs(pol.w[0] - w_ref).max() < 1e-8
    held = np.flatnonzero(np.abs(lx_ref[nmpc.solver_problem().iu.ravel()]) > 1e-6)
    assert held.size > 2  # several stages held at a bound, with their multipliers
    scale = 1.0 + np.abs(lg_ref).max()
    assert np.abs(pol.lam_g[0] - lg_ref).max() < 1e-7 * scale
    assert np.abs(pol.lam_x[0] - lx_ref).max() < 1e-7 * scale


def test_the_first_rate_bound_is_held_as_the_sqp_does(nmpc):
    pol = _batch(nmpc)
    pol.reset(1)
    pol.first = False
    pol.u_prev = np.array([[-100.0, -0.15]])  # 200 N per sample at most: the first thrust is held
    w = np.array([0.0, 0.0, 0.05, 0.0, 0.0])
    u = pol.command(w[None, :], 0.0)[0]
    assert pol.newton_steps_ == 1
    nmpc.reset()
    nmpc._first = False
    nmpc._u_prev = np.array([-100.0, -0.15])
    u_ref = nmpc.step(w[:4], 0.0, 0.0)
    assert u[0] == pytest.approx(100.0) and u_ref[0] == pytest.approx(100.0)
    _assert_close(u, u_ref, 1e-6, 1e-9)
    rate0 = nmpc.solver_problem().g_rate0
    sl = slice(rate0, rate0 + 2)
    lam_g = nmpc.warm_start()[1]
    np.testing.assert_allclose(pol.lam_g[0][sl], lam_g[sl], rtol=1e-6, atol=1e-8)
    assert lam_g[rate0] > 0  # the rate row, not the bound, holds it


def test_a_binding_pitch_bound_is_the_compiled_sqps_too(nmpc):
    w = np.array([0.0, 0.0, 0.35, 0.5, 0.0])  # beyond the soft pitch bound: the slack is positive
    pol = _batch(nmpc)
    pol.reset(1)
    u = pol.command(w[None, :], 0.0)[0]
    assert pol.newton_steps_ == 1 and pol.sqp_steps_ == 0
    u_ref, w_ref, lg_ref, _ = _reference_step(nmpc, w)
    _assert_close(u, u_ref, 1e-6, 1e-9)
    assert np.abs(pol.w[0] - w_ref).max() < 1e-8
    assert np.abs(pol.lam_g[0] - lg_ref).max() < 1e-7 * (1.0 + np.abs(lg_ref).max())


@pytest.mark.parametrize("kw", [{"inputs": "F_T"}, {"rk4_steps": 2}, {"limits": None}])
def test_newton_step_other_settings(kw):
    mpc = NonlinearMPC(time_limit=0, **kw)
    pol = _batch(mpc)
    w = np.array([[0.05, 0.1, 0.04, 0.05, 0.2]])
    pol.reset(1)
    u = pol.command(w, 0.0)[0]
    assert pol.newton_steps_ == 1
    u_ref, w_ref, _, _ = _reference_step(mpc, w[0])
    _assert_close(u, u_ref, 1e-6, 1e-9)
    assert np.abs(pol.w[0] - w_ref).max() < 1e-8


@settings(max_examples=25, deadline=None, derandomize=True)
@given(theta=st.floats(-0.2, 0.2), theta_dot=st.floats(-0.5, 0.5), x_dot=st.floats(-1.0, 1.0),
       r=st.floats(-1.5, 1.5))
def test_any_state_newton_solves_is_the_sqp_first_move(nmpc, theta, theta_dot, x_dot, r):
    """Wherever the compiled Gauss-Newton accepts a step, its first move is the converged SQP's."""
    w = np.array([0.0, x_dot, theta, theta_dot, r])
    pol = _batch(nmpc)
    pol.reset(1)
    u = pol.command(w[None, :], 0.0)[0]
    u_ref = _reference_step(nmpc, w)[0]
    _assert_close(u, u_ref, 1e-5, 1e-8)


def _scenarios():
    from segctrl.simulate.named_scenarios import named_scenarios as scenarios

    return {"ride": scenarios()["ride"], "tilt 0.3": Scenario(t_end=3.0, theta0=0.3),
            "tilt 0.4": Scenario(t_end=3.0, theta0=0.4),
            "push": Scenario(t_end=4.0, pushes=(Push(300.0, 0.3, 1.0),))}


@pytest.mark.parametrize("name", ["ride", "tilt 0.3", "tilt 0.4", "push"])
def test_batched_closed_loop_is_the_per_run_sqp(name):
    p = TransporterParams()
    scenario = _scenarios()[name]
    per_run = NonlinearMPC(p, time_limit=0, limits=LIMITS)
    ref = simulate(per_run, p, scenario)  # per run: casadi's SQP every step
    ctrl = NonlinearMPC(p, time_limit=0, limits=LIMITS)
    policies = []
    make = ctrl.batch_policy
    ctrl.batch_policy = lambda: policies.append(make()) or policies[-1]
    res = simulate_batch(ctrl, p, scenario, keep_trajectories=True)
    assert res.engine == "batch"
    run = res.run(0)
    assert not ref.metrics["tipped"] and not run.metrics["tipped"]
    assert run.states.shape == ref.states.shape
    assert np.abs(run.states[:, 2] - ref.states[:, 2]).max() < 1e-8  # rad; measured <= 1.2e-10
    summary = policies[0].summary()
    assert summary["newton_steps"] > 0.9 * summary["steps"]
    assert summary["fallback_reasons"] == dict(per_run.fallback_reasons_)  # the same fallbacks, counted
    if name == "tilt 0.4":
        assert summary["sqp_steps"] == 0  # beyond the soft pitch bound: the compiled SQP too


def test_runs_do_not_depend_on_their_chunk(nmpc):
    p = TransporterParams()
    scs = [Scenario(t_end=1.5, theta0=0.1), Scenario(t_end=1.5, theta0=0.35, x_dot0=0.5),
           Scenario(t_end=1.5, theta0=-0.2, pushes=(Push(-350.0, 0.2, 0.5),))]
    together = simulate_batch(nmpc, p, scs, keep_trajectories=True)
    for i, sc in enumerate(scs):
        alone = simulate_batch(nmpc, p, sc, keep_trajectories=True)
        np.testing.assert_array_equal(alone.states[0], together.states[i])
        np.testing.assert_array_equal(alone.inputs[0], together.inputs[i])


def test_fallbacks_counted_as_the_per_run_path(monkeypatch):
    mpc = NonlinearMPC(time_limit=0, limits=LIMITS)
    pol = _batch(mpc)
    pol.reset(3)
    w = np.array([[0.0, 0.0, 0.2, 1.4, 0.0],       # left to casadi's SQP (a rate/box corner), forced to fail
                  [0.0, 0.0, np.nan, 0.0, 0.0],    # non-finite measurement
                  [0.0, 0.0, 0.02, 0.0, 0.0]])     # Newton
    monkeypatch.setattr(NonlinearMPC, "_solve_once", lambda self, *a: (None, "forced failure"))
    u = pol.command(w, 0.0)
    assert pol.fallback_reasons_ == {"forced failure": 1, "non-finite measurement": 1}
    assert pol.fallbacks_ == 2 and pol.newton_steps_ == 1
    assert not pol.has_prev[0] and pol.has_prev[2]
    xs, us = mpc.model_.target(0.0, 0.0)
    lqr = np.clip(us - mpc.K_ @ (w[0, :4] - xs), -mpc.model_.u_bound, mpc.model_.u_bound)
    np.testing.assert_allclose(u[0], lqr)  # the saturated LQR law, as MPCBase.step
    assert np.all(np.isfinite(u))


def test_batch_policy_only_for_the_converged_sqp():
    assert NonlinearMPC(time_limit=0).batch_policy() is not None
    assert NonlinearMPC(time_limit=0, solver="rti").batch_policy() is None
    assert NonlinearMPC(time_limit=0.01).batch_policy() is None


#: A small nonlinear-MPC campaign: 2 s runs, riders, pushes that make bounds bind, noise, delay.
NMPC_DESIGN = mpc_campaign("mpc_nonlinear", 30, "mc_nmpc")


def _rows(path, label):
    from segctrl.robustness.store import ResultStore

    with ResultStore.open(path) as db:
        return db.rows(label)


def test_campaign_is_batched_and_identical_on_every_executor(tmp_path):
    from segctrl.design import parse_design
    from segctrl.robustness.campaign import run_campaign
    from segctrl.robustness.executors import ProcessExecutor

    src = tmp_path / "mc_nmpc.toml"
    src.write_text(NMPC_DESIGN)
    design = parse_design(NMPC_DESIGN, source=str(src))
    serial = run_campaign(design, store=tmp_path / "serial.sqlite")
    assert serial.ran == 6
    ref = _rows(tmp_path / "serial.sqlite", "mpc_nonlinear")
    assert len(ref) == 6
    run_campaign(design, store=tmp_path / "one_chunk.sqlite", chunk_size=6)
    assert _rows(tmp_path / "one_chunk.sqlite", "mpc_nonlinear") == ref
    with ProcessExecutor(2) as ex:
        run_campaign(design, store=tmp_path / "proc.sqlite", executor=ex)
    assert _rows(tmp_path / "proc.sqlite", "mpc_nonlinear") == ref
    distributed = pytest.importorskip("distributed", reason="dask.distributed not installed")
    from segctrl.robustness.executors import DaskExecutor

    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None) as cluster, distributed.Client(cluster) as client:
        run_campaign(design, store=tmp_path / "dask.sqlite", executor=DaskExecutor(client=client))
    assert _rows(tmp_path / "dask.sqlite", "mpc_nonlinear") == ref
