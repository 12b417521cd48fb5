"""Result objects (pandas, CSV, run(i), plots) and memory bounded by the chunk size."""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest
from engine_support import StateFeedback, StepOnly, dlqr_gain
from hypothesis import given, settings
from hypothesis import strategies as st

from segctrl.errors import SegctrlError
from segctrl.params import BatchParams, TransporterParams
from segctrl.simulate.closedloop import BatchScenario, Push, Scenario, simulate, simulate_batch
from segctrl.simulate.metrics import METRIC_NAMES
from segctrl.simulate.openloop import OpenLoopResult
from segctrl.simulate.results import ClosedLoopResult


@pytest.fixture(scope="module")
def lqr() -> StateFeedback:
    return StateFeedback(dlqr_gain())


def test_closed_loop_result_exports(lqr, tmp_path):
    r = simulate(lqr, scenario=Scenario(t_end=1.0, theta0=0.05, noise_std=(0, 0, 0.001, 0)))
    df = r.to_pandas()
    assert list(df.columns[:7]) == ["t", "x", "x_dot", "theta", "theta_dot", "F_T", "beta"]
    assert {"rider_lean", "speed_command", "theta_meas"} <= set(df.columns)
    assert len(df) == 101
    path = tmp_path / "r.csv"
    r.to_csv(str(path))
    back = np.loadtxt(path, delimiter=",", skiprows=1)
    np.testing.assert_array_equal(back[:, 3], r.states[:, 2])
    s = r.summary()
    assert set(METRIC_NAMES) <= set(s) and s["t_end"] == 1.0
    fig = r.plot(str(tmp_path / "r.png"))
    assert (tmp_path / "r.png").stat().st_size > 10_000
    # the F_T panel shows the +-limit lines
    ys = {round(float(line.get_ydata()[0]), 6) for line in fig.axes[2].lines[1:]}
    assert ys == {400.0, -400.0}


def test_batch_result_exports_and_run_reconstruction(lqr, tmp_path):
    params = BatchParams.stack([TransporterParams(rider_mass=m) for m in (50.0, 90.0, 70.0)])
    bs = BatchScenario(n=3, t_end=2.0, theta0=[0.1, 0.95, -0.1], push_force=[[0.0], [0.0], [60.0]],
                       push_duration=0.1, push_time=0.5)
    res = simulate_batch(lqr, params, bs, keep_trajectories=True, engine="numpy")
    df = res.to_pandas()
    assert len(df) == 3 and {"theta0", "rider_mass", *METRIC_NAMES} <= set(df.columns)
    np.testing.assert_array_equal(df["rider_mass"], [50.0, 90.0, 70.0])
    assert df["tipped"].tolist() == [False, True, False]
    assert res.upright_fraction == pytest.approx(2 / 3)
    tipped = res.run(1)
    assert np.all(np.isfinite(tipped.states)) and tipped.t[-1] < res.metrics["time_upright"][1]
    assert res.run(2).scenario.pushes == (Push(60.0, 0.1, 0.5),)
    from segctrl.plotting.closedloop import plot_batch_theta

    plot_batch_theta(res, path=str(tmp_path / "b.png"))
    assert (tmp_path / "b.png").stat().st_size > 5_000
    no_traj = simulate_batch(lqr, params, bs, engine="numpy")
    with pytest.raises(SegctrlError, match="keep_trajectories"):
        no_traj.run(0)


def test_step_path_keeps_trajectories(lqr):
    bs = BatchScenario(n=2, t_end=0.5, theta0=[0.1, -0.1])
    a = simulate_batch(StepOnly(lqr), None, bs, keep_trajectories=True)
    b = simulate_batch(lqr, None, bs, keep_trajectories=True, engine="numpy")
    np.testing.assert_allclose(a.states, b.states, rtol=0, atol=1e-12)


@pytest.mark.parametrize("engine", ["numpy", "numba"])
def test_memory_is_bounded_by_the_chunk_not_by_n(lqr, engine):
    if engine == "numba":
        pytest.importorskip("numba")
    rng = np.random.default_rng(0)

    def peak(n: int) -> int:
        bs = BatchScenario(n=n, t_end=0.2, theta0=rng.uniform(-0.1, 0.1, n))
        simulate_batch(lqr, None, bs, chunk_size=256, engine=engine)  # warm (compile) outside the measurement
        tracemalloc.start()
        simulate_batch(lqr, None, bs, chunk_size=256, engine=engine)
        _, top = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        return top

    small, large = peak(512), peak(8192)
    # 16x the runs: only the per-run metric arrays grow (~100 bytes a run), not the working set
    assert large < small + 8192 * 400


@settings(max_examples=25, deadline=None)
@given(k=st.integers(1, 6), n_states=st.sampled_from([4, 6]), seed=st.integers(0, 2**32 - 1),
       scale=st.sampled_from([1e-300, 1e-12, 1.0, 1e12, 1e300]))
def test_time_series_csv_is_the_dataframe_to_the_last_bit(tmp_path_factory, k, n_states, seed, scale):
    """Open and closed loop: to_csv writes exactly the columns and values of to_pandas."""
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.uniform(0.0, 1.0, k))
    names = tuple(f"s{i}" for i in range(n_states))
    results = [
        OpenLoopResult(t=t, states=scale * rng.standard_normal((k, n_states)), inputs=rng.standard_normal((k, 2)),
                       tip=None, model="nonlinear", state_names=names),
        ClosedLoopResult(t=t, states=scale * rng.standard_normal((k, 4)), inputs=rng.standard_normal((k, 2)),
                         measurements=rng.standard_normal((k, 4)), reference=rng.standard_normal(k),
                         lean=rng.standard_normal(k), metrics={"tipped": False}),
    ]
    path = tmp_path_factory.mktemp("csv") / "r.csv"
    for r in results:
        r.to_csv(str(path))
        header, *rows = path.read_text().splitlines()
        df = r.to_pandas()
        assert header.split(",") == list(df.columns)
        back = np.array([[float(v) for v in row.split(",")] for row in rows])
        np.testing.assert_array_equal(back, df.to_numpy())
