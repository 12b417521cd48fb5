"""The compiled kernel equals the numpy kernel; chunking and threads are invisible; import stays light."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from engine_support import SpeedPI, StateFeedback, dlqr_gain

from segctrl.controllers.base import InputLimits
from segctrl.params import BatchParams, TransporterParams
from segctrl.simulate.closedloop import BatchScenario, simulate_batch

numba = pytest.importorskip("numba", reason="numba is an optional accelerator")


def _everything_batch(n: int = 12) -> tuple[BatchParams, BatchScenario]:
    rng = np.random.default_rng(3)
    params = BatchParams.stack([TransporterParams(rider_mass=m, com_height=h)
                                for m, h in zip(rng.uniform(40, 110, n), rng.uniform(0.8, 1.1, n), strict=True)])
    bs = BatchScenario(
        n=n, t_end=4.0, theta0=rng.uniform(-0.4, 0.4, n), x_dot0=rng.uniform(-1, 1, n),
        slope=rng.uniform(-0.05, 0.05, n),
        push_force=rng.uniform(-150, 150, (n, 2)), push_duration=rng.uniform(0, 0.3, (n, 2)),
        push_time=rng.uniform(0, 3, (n, 2)), noise_std=[0.0, 0.01, 0.002, 0.01], noise_seed=np.arange(n) * 7,
        delay_steps=rng.integers(0, 4, n), speed_times=[0.0, 1.5], speed_values=rng.uniform(0, 2, (n, 2)),
        rider_lean=([0.0, 2.0, 3.0], [0.0, 0.0, 0.03]), thrust_max=np.where(np.arange(n) % 3 == 0, 200.0, np.nan))
    return params, bs


@pytest.mark.parametrize("kind", ["static_gain", "integrator_with_antiwindup", "constant_state_term"])
def test_numba_equals_numpy_on_every_feature(kind):
    K = dlqr_gain()
    limits = InputLimits(thrust_rate_max=6000.0, beta_rate_max=1.0)
    if kind == "static_gain":
        ctrl = StateFeedback(K, limits=limits)
    else:  # bz: the constant term of the state update (a PID's setpoint)
        ctrl = SpeedPI(K, ki=-5.0, aw=0.02, limits=limits, bz=0.004 if kind == "constant_state_term" else 0.0)
    params, bs = _everything_batch()
    a = simulate_batch(ctrl, params, bs, engine="numba", keep_trajectories=True)
    b = simulate_batch(ctrl, params, bs, engine="numpy", keep_trajectories=True)
    assert a.engine == "numba" and b.engine == "numpy"
    assert 0 < a.metrics["tipped"].sum() < bs.n  # both outcomes are exercised
    assert np.any(a.metrics["time_saturated"] > 0)
    np.testing.assert_array_equal(a.metrics["tipped"], b.metrics["tipped"])
    for key in ("time_upright", "max_abs_theta", "peak_thrust", "peak_beta", "time_saturated", "speed_error",
                "control_energy", "final_x", "final_speed"):
        np.testing.assert_allclose(a.metrics[key], b.metrics[key], rtol=1e-9, atol=1e-9, err_msg=key)
    np.testing.assert_array_equal(np.isnan(a.states), np.isnan(b.states))
    np.testing.assert_allclose(a.states, b.states, rtol=0, atol=1e-9)
    np.testing.assert_allclose(a.measurements, b.measurements, rtol=0, atol=1e-9)


def test_numba_results_do_not_depend_on_chunk_or_threads():
    ctrl = StateFeedback(dlqr_gain())
    params, bs = _everything_batch(10)
    ref = simulate_batch(ctrl, params, bs, engine="numba")
    for chunk in (1, 3, 7):
        other = simulate_batch(ctrl, params, bs, engine="numba", chunk_size=chunk)
        for key, v in ref.metrics.items():
            np.testing.assert_array_equal(v, other.metrics[key], err_msg=f"{key} chunk={chunk}")
    old = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        single = simulate_batch(ctrl, params, bs, engine="numba")
    finally:
        numba.set_num_threads(old)
    for key, v in ref.metrics.items():
        np.testing.assert_array_equal(v, single.metrics[key], err_msg=key)
    # one run alone equals the same run inside the batch
    alone = simulate_batch(ctrl, params[4], bs.take(slice(4, 5)), engine="numba")
    for key, v in ref.metrics.items():
        np.testing.assert_array_equal(v[4:5], alone.metrics[key], err_msg=key)


def test_auto_engine_picks_numba_for_linear_batches():
    res = simulate_batch(StateFeedback(dlqr_gain()), None, BatchScenario(n=2, t_end=0.5))
    assert res.engine == "numba"


def test_single_run_and_import_do_not_load_numba():
    here = str(Path(__file__).resolve().parent)
    code = (f"import sys; sys.path.insert(0, {here!r}); import segctrl, segctrl.simulate; "
            "from engine_support import StateFeedback, dlqr_gain; "
            "from segctrl.simulate import simulate, Scenario; "
            "r = simulate(StateFeedback(dlqr_gain()), scenario=Scenario(t_end=1.0)); "
            "print('numba' in sys.modules, r.tipped)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.split() == ["False", "False"]


DESIGNS = sorted((Path(__file__).resolve().parents[1] / "designs").glob("*.toml"))


@pytest.mark.parametrize("path", DESIGNS, ids=[p.stem for p in DESIGNS])
def test_every_linear_design_runs_the_same_in_both_kernels(path):
    from segctrl.controllers import controller_from_design
    from segctrl.design import load_design

    design = load_design(path)
    if design.section("controller") is None:
        pytest.skip("no [controller]")
    ctrl = controller_from_design(design)
    if ctrl.linear_form() is None:
        pytest.skip(f"{ctrl.name} has no linear form (runs through controller.step)")
    if ctrl.pushback() is not None:
        pytest.skip("a pushback runs in numpy only (its law wraps the controller's policy)")
    bs = BatchScenario(n=3, t_end=3.0, theta0=[0.1, -0.05, 0.2], speed_values=[[0.0], [1.0], [0.5]],
                       push_force=[[80.0]], push_duration=0.2, push_time=1.0)
    a = simulate_batch(ctrl, design.params, bs, engine="numba")
    b = simulate_batch(ctrl, design.params, bs, engine="numpy")
    for key in ("time_upright", "max_abs_theta", "peak_thrust", "peak_beta", "control_energy", "speed_error"):
        np.testing.assert_allclose(a.metrics[key], b.metrics[key], rtol=1e-9, atol=1e-9, err_msg=key)


@pytest.mark.parametrize("theta0", [0.1, 0.45], ids=["upright", "tips"])
def test_stepped_single_run_compiled_interval_equals_numpy_substeps(monkeypatch, theta0):
    # A stepped controller (no linear form, e.g. an MPC) on the ideal plant integrates each interval in one
    # compiled call; it must be the numpy substep loop to rounding: pushes, slope, rider lean, limits, a tip.
    from engine_support import StepOnly

    import segctrl.simulate.kernel as kernel
    from segctrl.simulate.closedloop import Push, Scenario, simulate

    ctrl = StepOnly(StateFeedback(dlqr_gain(), limits=InputLimits(thrust_max=250.0, thrust_rate_max=8000.0)))
    sc = Scenario(t_end=4.0, theta0=theta0, slope=0.02, pushes=(Push(90.0, 0.137, 0.503), Push(-60.0, 0.2, 2.0)),
                  rider_lean=([0.0, 1.0, 2.0], [0.0, 0.0, 0.02]), speed_command=[(0.0, 0.0), (1.0, 0.5)])
    fast = simulate(ctrl, None, sc)
    monkeypatch.setattr(kernel, "_single_run_interval", lambda *a: None)
    slow = simulate(ctrl, None, sc)
    assert fast.tipped == slow.tipped == (theta0 > 0.3)
    assert fast.states.shape == slow.states.shape
    np.testing.assert_allclose(fast.states, slow.states, rtol=0, atol=1e-12)
    for key, v in slow.metrics.items():
        np.testing.assert_allclose(fast.metrics[key], v, rtol=1e-12, atol=1e-12, err_msg=key)
