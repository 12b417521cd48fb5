"""The batched linear MPC (all runs of a chunk at once) against the per-run path, and in campaigns."""

from __future__ import annotations

import dataclasses
from collections import Counter

import numpy as np
import pytest
from mc_support import mpc_campaign

from segctrl.controllers.mpc_batch import BatchLinearMPC
from segctrl.controllers.mpc_linear import LinearMPC
from segctrl.design import parse_design
from segctrl.params import TransporterParams

pytest.importorskip("osqp")

#: A small MPC campaign: 2 s runs, riders, pushes strong enough to make the QP bind, noise, delay.
MPC_DESIGN = mpc_campaign("mpc_linear", 50, "mc_mpc")


#: OSQP solved tightly: the per-run reference of the exact (active-set) batched solver
TIGHT_OSQP = {"eps_abs": 1e-10, "eps_rel": 1e-10, "max_iter": 200000}


def _policy_vs_controllers(mpc_kwargs: dict, n: int = 6, steps: int = 12, seed: int = 3,
                           single_kwargs: dict | None = None):
    """Step a BatchLinearMPC and n independent LinearMPCs (``mpc_kwargs`` updated by ``single_kwargs``)
    on the same measurements; both outputs."""
    params = TransporterParams()
    template = LinearMPC(params, time_limit=0, **mpc_kwargs)
    policy = template.batch_policy()
    singles = [LinearMPC(params, time_limit=0, **{**mpc_kwargs, **(single_kwargs or {})}) for _ in range(n)]
    rng = np.random.default_rng(seed)
    policy.reset(n)
    for c in singles:
        c.reset()
    got, want = [], []
    for k in range(steps):
        y = rng.normal(scale=[0.3, 0.5, 0.12, 0.4], size=(n, 4))
        y[0] *= 0.05                                # one run near upright: the LQR plan is feasible
        if k == 4:
            y[1, 2] = np.nan                        # a non-finite measurement: hold the target input
        r = rng.uniform(-1.0, 1.0, size=n)
        lean = float(rng.uniform(-0.05, 0.05))
        w = np.column_stack([y, r])
        policy.set_rider_lean(lean)
        got.append(policy.command(w, k * template.dt))
        row = []
        for i, c in enumerate(singles):
            c.set_rider_lean(lean)
            row.append(c.step(y[i], k * template.dt, float(r[i])))
        want.append(np.array(row))
    return policy, singles, np.array(got), np.array(want)


@pytest.mark.parametrize("kwargs", [{}, {"inputs": "F_T"}, {"limits": {"thrust_rate_max": 2000.0}}],
                         ids=["F_T+beta", "F_T", "rate-bound"])
def test_batched_first_moves_equal_the_per_run_path(kwargs):
    policy, singles, got, want = _policy_vs_controllers({**kwargs, "batch_qp": "osqp"})
    assert policy.summary()["qp_solver"] == "osqp"
    # both solve the same QPs from the same warm starts: equal to far below the solver tolerance
    np.testing.assert_allclose(got[..., 0], want[..., 0], atol=1e-6, rtol=0)   # N
    np.testing.assert_allclose(got[..., 1], want[..., 1], atol=1e-9, rtol=0)   # rad
    assert policy.qp_steps_ > 0 and policy.unconstrained_steps_ > 0  # both branches ran
    assert policy.unconstrained_steps_ + policy.qp_steps_ + 1 == policy.steps_  # + the non-finite one
    assert policy.fallbacks_ == sum(c.fallbacks_ for c in singles) == 1
    assert policy.fallback_reasons_ == sum((c.fallback_reasons_ for c in singles), Counter())


@pytest.mark.parametrize("kwargs", [{}, {"inputs": "F_T"}, {"limits": {"thrust_rate_max": 2000.0}},
                                    {"terminal": "Q"}], ids=["F_T+beta", "F_T", "rate-bound", "no-shortcut"])
def test_compiled_active_set_first_moves_equal_the_per_run_path(kwargs):
    """The default batched solver (the condensed QP, dual active set) against per-run OSQP."""
    policy, singles, got, want = _policy_vs_controllers(kwargs)
    assert policy.summary()["qp_solver"] == "active_set" and policy.qp_steps_ > 0
    # against the per-run path at its own tolerances (eps 1e-5 scaled, polish): within them
    np.testing.assert_allclose(got[..., 0], want[..., 0], atol=0.01, rtol=0)   # N
    np.testing.assert_allclose(got[..., 1], want[..., 1], atol=1e-4, rtol=0)   # rad
    assert policy.fallbacks_ == sum(c.fallbacks_ for c in singles) == 1
    assert policy.fallback_reasons_ == sum((c.fallback_reasons_ for c in singles), Counter())
    # against OSQP solved tightly: the active-set solution is exact (where OSQP's polish can fail)
    _, tight, _, exact = _policy_vs_controllers(kwargs, single_kwargs=TIGHT_OSQP)
    np.testing.assert_allclose(got[..., 0], exact[..., 0], atol=1e-7, rtol=0)   # N
    np.testing.assert_allclose(got[..., 1], exact[..., 1], atol=1e-10, rtol=0)  # rad
    assert sum(c.fallbacks_ for c in tight) == 1
    if "terminal" in kwargs:
        assert policy.unconstrained_steps_ == 0  # no LQR-plan shortcut: every finite step is a QP


def test_batched_solver_failures_fall_back_like_the_per_run_path():
    # one OSQP iteration, no warm start: every QP fails "maximum iterations reached"
    policy, singles, got, want = _policy_vs_controllers({"max_iter": 1, "warm_start": "none", "batch_qp": "osqp"})
    np.testing.assert_allclose(got, want, atol=1e-9, rtol=0)
    assert policy.fallbacks_ == sum(c.fallbacks_ for c in singles) > 1
    assert policy.fallback_reasons_ == sum((c.fallback_reasons_ for c in singles), Counter())
    assert any("maximum iterations" in k for k in policy.fallback_reasons_)


def test_compiled_solver_failures_fall_back_like_the_per_run_path(monkeypatch):
    """An active-set solve that stops at its iteration limit gives the LQR fallback, counted, as OSQP's does."""
    from segctrl.controllers import mpc_batch

    real = mpc_batch.condensed_qp

    def limited(mpc):
        cq = real(mpc)
        cq.qp.max_iter = 0  # no iteration allowed: every QP with a violated constraint stops
        return cq

    monkeypatch.setattr(mpc_batch, "condensed_qp", limited)
    policy, singles, got, want = _policy_vs_controllers({"max_iter": 1, "warm_start": "none"})
    assert policy.summary()["qp_solver"] == "active_set"
    np.testing.assert_allclose(got, want, atol=1e-9, rtol=0)
    assert policy.fallbacks_ == sum(c.fallbacks_ for c in singles) == policy.qp_steps_ + 1 > 2
    assert policy.fallback_reasons_ == sum((c.fallback_reasons_ for c in singles), Counter())


def test_time_limited_mpc_is_not_batched():
    assert LinearMPC(time_limit=0.01).batch_policy() is None
    assert isinstance(LinearMPC(time_limit=0).batch_policy(), BatchLinearMPC)


def _batch_inputs(design, indices):
    from segctrl.robustness.campaign import base_scenario, batch_inputs
    from segctrl.robustness.sampling import draw_samples

    spec = design.section("uncertainty")
    samples = draw_samples(spec, design.params, 11, np.asarray(indices))
    return batch_inputs(samples, spec, base_scenario(design, 2.0))


@pytest.mark.parametrize("batch_qp", ["active_set", "osqp"])
def test_engine_batches_the_linear_mpc_and_matches_single_runs(batch_qp):
    from segctrl.controllers.mpc_linear import LinearMPC
    from segctrl.simulate.closedloop import simulate, simulate_batch

    design = parse_design(MPC_DESIGN.replace('inputs = "F_T+beta"', f'inputs = "F_T+beta"\nbatch_qp = "{batch_qp}"'),
                          source="mc_mpc.toml")
    ctrl = design.section("controller").build(design.params)
    assert ctrl.settings.batch_qp == batch_qp
    # the exact active-set solver's closed loops are the per-run path's with OSQP solved tightly (at its
    # default tolerances OSQP's polish fails on a few steps of run 3, 0.9 N off the exact first move)
    single = ctrl if batch_qp == "osqp" else LinearMPC(**{**ctrl.get_params(), **TIGHT_OSQP})
    params, bs = _batch_inputs(design, range(4))
    res = simulate_batch(ctrl, params, bs, chunk_size=4, keep_trajectories=True)
    assert res.engine == "batch"
    for i in range(4):
        one = simulate(single, params[i], bs.scenario(i))  # the per-run path (controller.step)
        assert bool(res.metrics["tipped"][i]) == bool(one.metrics["tipped"])
        k = len(one.t) - int(one.metrics["tipped"])
        np.testing.assert_allclose(res.inputs[i, :k, 0], one.inputs[:k, 0], atol=1e-3 if batch_qp == "osqp" else 1e-6,
                                   rtol=0)
        np.testing.assert_allclose(res.metrics["max_abs_theta"][i], one.metrics["max_abs_theta"], atol=1e-8)
    # a run's result does not depend on the other runs of its chunk
    again = simulate_batch(ctrl, _slice(params, 2, 4), bs.take(slice(2, 4)), chunk_size=2)
    for key in ("max_abs_theta", "time_upright", "peak_thrust", "control_energy", "final_x"):
        np.testing.assert_array_equal(again.metrics[key], res.metrics[key][2:4])


def _slice(params, a, b):
    from segctrl.params import PARAMETER_DOCS, BatchParams

    return BatchParams(**{f: np.asarray(getattr(params, f))[a:b] for f in PARAMETER_DOCS})


def _rows(path, label):
    from segctrl.robustness.store import ResultStore

    with ResultStore.open(path) as db:
        return db.rows(label)


def test_mpc_campaign_is_batched_and_identical_on_every_executor(tmp_path):
    from segctrl.robustness import campaign
    from segctrl.robustness.campaign import run_campaign
    from segctrl.robustness.executors import ProcessExecutor

    src = tmp_path / "mc_mpc.toml"
    src.write_text(MPC_DESIGN)
    design = parse_design(MPC_DESIGN, source=str(src))
    serial = run_campaign(design, store=tmp_path / "serial.sqlite")
    assert serial.ran == 6 and campaign.BATCH_CHUNK >= 3
    with ProcessExecutor(2) as ex:
        run_campaign(design, store=tmp_path / "proc.sqlite", executor=ex)
    ref = _rows(tmp_path / "serial.sqlite", "mpc_linear")
    assert len(ref) == 6
    assert _rows(tmp_path / "proc.sqlite", "mpc_linear") == ref
    distributed = pytest.importorskip("distributed", reason="dask.distributed not installed")
    from segctrl.robustness.executors import DaskExecutor

    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None) as cluster, distributed.Client(cluster) as client:
        run_campaign(design, store=tmp_path / "dask.sqlite", executor=DaskExecutor(client=client))
    assert _rows(tmp_path / "dask.sqlite", "mpc_linear") == ref


def test_mpc_campaign_chunks(tmp_path, monkeypatch):
    from segctrl.robustness import campaign
    from segctrl.robustness.campaign import run_campaign

    chunks = []
    real = campaign.run_task
    monkeypatch.setattr(campaign, "run_task", lambda task: chunks.append(len(task["indices"])) or real(task))
    monkeypatch.setattr(campaign, "BATCH_CHUNK", 4)
    design = parse_design(MPC_DESIGN.replace("t_end = 2.0", "t_end = 0.2"), source="mc_mpc.toml")
    run_campaign(design, store=tmp_path / "c.sqlite", chunk_size=100)
    assert chunks == [4, 2]  # the batch chunk, not the stepped controllers' NONLINEAR_CHUNK


def test_compiled_chunk_interval_equals_the_numpy_substeps(monkeypatch):
    """The batched MPC's plant intervals in one compiled call give the kernel's numpy substeps' numbers."""
    pytest.importorskip("numba")
    from segctrl.simulate.closedloop import simulate_batch

    design = parse_design(MPC_DESIGN, source="mc_mpc.toml")
    ctrl = design.section("controller").build(design.params)
    params, bs = _batch_inputs(design, range(5))
    bs = dataclasses.replace(bs, theta0=np.array([0.05, -0.1, 1.2, 0.0, 0.15]))  # run 2 tips: located alike
    fast = simulate_batch(ctrl, params, bs, chunk_size=5, keep_trajectories=True)
    monkeypatch.setattr(BatchLinearMPC, "compiled_interval", False)
    slow = simulate_batch(ctrl, params, bs, chunk_size=5, keep_trajectories=True)
    for key in ("tipped", "time_upright", "max_abs_theta", "peak_thrust", "final_x", "final_speed"):
        np.testing.assert_allclose(fast.metrics[key], slow.metrics[key], rtol=1e-9, atol=1e-9, err_msg=key)
    assert fast.metrics["tipped"].tolist() == [False, False, True, False, False]
    np.testing.assert_allclose(fast.states, slow.states, rtol=0, atol=1e-9)


def test_tipped_runs_are_not_solved(monkeypatch):
    from segctrl.simulate.closedloop import simulate_batch

    design = parse_design(MPC_DESIGN, source="mc_mpc.toml")
    ctrl = design.section("controller").build(design.params)
    params, bs = _batch_inputs(design, range(3))
    bs = dataclasses.replace(bs, theta0=np.array([0.05, 1.2, 0.0]))  # run 1 tips
    made = []
    real = type(ctrl).batch_policy
    monkeypatch.setattr(type(ctrl), "batch_policy", lambda self: made.append(real(self)) or made[-1])
    res = simulate_batch(ctrl, params, bs, chunk_size=3)
    assert res.metrics["tipped"].tolist() == [False, True, False]
    K = round(2.0 / ctrl.dt)
    tipped_steps = int(res.metrics["time_upright"][1] // ctrl.dt) + 1  # commands before the tip
    assert made[-1].steps_ == 2 * (K + 1) + tipped_steps


class _Shadow(BatchLinearMPC):
    """The compiled active-set policy, with per-run OSQP (the reference) stepped on the same samples."""

    def __init__(self, mpc):
        super().__init__(mpc)
        self.ref = BatchLinearMPC(LinearMPC(**{**mpc.get_params(), "batch_qp": "osqp", **TIGHT_OSQP}))
        self.diffs: list = []

    def reset(self, n):
        super().reset(n)
        if hasattr(self, "ref"):
            self.ref.reset(n)

    def set_rider_lean(self, lean):
        super().set_rider_lean(lean)
        self.ref.set_rider_lean(lean)

    def set_upright(self, alive):
        super().set_upright(alive)
        self.ref.set_upright(alive)

    def command(self, w, t):
        qp_before = self.qp_steps_
        out = super().command(w, t)
        ref = self.ref.command(w, t)
        live = self.upright
        if self.qp_steps_ > qp_before:
            self.diffs.append(np.abs(out - ref)[live].max(axis=0))
        return out


def test_compiled_solver_equals_per_run_osqp_on_every_step_of_a_campaign(monkeypatch):
    """Every sample of a small MPC campaign: the compiled QP's commands against per-run OSQP's (solved
    tightly) on the same measurements; the same steps solved, the same fallbacks. (At OSQP's default
    eps 1e-5 its polish fails on a few steps, up to 1 N off the exact first move.)"""
    from segctrl.simulate.closedloop import simulate_batch

    design = parse_design(MPC_DESIGN, source="mc_mpc.toml")
    ctrl = design.section("controller").build(design.params)
    made = []
    monkeypatch.setattr(type(ctrl), "batch_policy", lambda self: made.append(_Shadow(self)) or made[-1])
    params, bs = _batch_inputs(design, range(6))
    simulate_batch(ctrl, params, bs, chunk_size=6)
    policy = made[-1]
    assert policy.qp_steps_ > 20 and len(policy.diffs) > 10
    worst = np.max(policy.diffs, axis=0)
    assert worst[0] < 1e-6 and worst[1] < 1e-9, worst  # N, rad
    assert policy.summary()["qp_solver"] == "active_set" and policy.ref.summary()["qp_solver"] == "osqp"
    for key in ("steps", "unconstrained_steps", "qp_steps", "fallbacks", "fallback_reasons"):
        assert policy.summary()[key] == policy.ref.summary()[key], key
