"""The thrust dither (``Scenario.thrust_dither``, ``simulate --excite``): an identification excitation."""

from __future__ import annotations

import numpy as np
import pytest

from segctrl.design import load_design
from segctrl.errors import ParameterError
from segctrl.estimation.settings import loop_from_design
from segctrl.simulate.closedloop import simulate, simulate_batch, single_run_setup
from segctrl.simulate.kernel import StepPolicy, run_numpy
from segctrl.simulate.scenario import BatchScenario, Scenario


@pytest.fixture(scope="module")
def lqg():
    design = load_design("designs/lqg.toml")
    return design, loop_from_design(design, None)


def test_dither_grid_binary_held_and_seeded():
    bs = BatchScenario.from_scenarios([Scenario(t_end=3.0, thrust_dither=20.0, noise_seed=s) for s in (1, 1, 2)])
    d = bs.dither_on_grid(0.01, 300)
    assert d.shape == (3, 301)
    assert set(np.unique(d)) == {-20.0, 20.0}
    assert np.array_equal(d[0], d[1])  # the same seed: the same dither
    assert not np.array_equal(d[0], d[2])
    blocks = d[0].reshape(-1)[:300].reshape(30, 10)  # held 0.1 s = 10 samples
    assert np.all(blocks == blocks[:, :1])
    assert 0.25 < np.mean(np.diff(blocks[:, 0]) != 0) < 0.75  # a sign drawn afresh each hold
    assert BatchScenario.from_scenario(Scenario(t_end=3.0)).dither_on_grid(0.01, 300) is None


def test_dither_in_applied_thrust_deterministic(lqg, tmp_path):
    design, c = lqg
    base = simulate(c, design.params, Scenario(t_end=1.0, noise_seed=4))
    a = simulate(c, design.params, Scenario(t_end=1.0, noise_seed=4, thrust_dither=20.0))
    b = simulate(c, design.params, Scenario(t_end=1.0, noise_seed=4, thrust_dither=20.0))
    assert np.array_equal(a.inputs, b.inputs) and np.array_equal(a.states, b.states)
    d = BatchScenario.from_scenario(a.scenario).dither_on_grid(0.01, 100)[0]
    # the first command sees the same measurement: the applied F_T differs by the dither exactly
    assert a.inputs[0, 0] - base.inputs[0, 0] == pytest.approx(d[0], abs=1e-9)
    assert abs(a.inputs[0, 0] - base.inputs[0, 0]) == pytest.approx(20.0)
    assert not np.allclose(a.inputs[:, 0], base.inputs[:, 0])
    a.to_csv(str(tmp_path / "a.csv"))  # what --save-trajectory writes: the applied F_T, the dither in it
    import csv

    logged = np.array([float(r["F_T"]) for r in csv.DictReader((tmp_path / "a.csv").open())])
    np.testing.assert_allclose(logged, a.inputs[:, 0], rtol=1e-12)


def test_zero_amplitude_byte_identical(lqg):
    design, c = lqg
    a = simulate(c, design.params, Scenario(t_end=1.0, noise_seed=2))
    b = simulate(c, design.params, Scenario(t_end=1.0, noise_seed=2, thrust_dither=0.0, dither_hold=0.3))
    for name in ("inputs", "states", "measurements"):
        assert np.array_equal(getattr(a, name), getattr(b, name))
    assert Scenario(thrust_dither=0.0).to_dict() == Scenario().to_dict()
    ba = simulate_batch(c, design.params, Scenario(t_end=0.5), keep_trajectories=True, engine="numpy")
    bb = simulate_batch(c, design.params, Scenario(t_end=0.5, thrust_dither=0.0), keep_trajectories=True,
                        engine="numpy")
    assert np.array_equal(ba.inputs, bb.inputs) and np.array_equal(ba.states, bb.states)


def test_verdict_ok_at_the_documented_amplitude(lqg):
    design, c = lqg
    res = simulate(c, design.params, Scenario(t_end=7.0, thrust_dither=20.0, noise_seed=1))
    assert res.ok, res.verdict()["failed"]
    assert res.metrics["settle_thrust_amplitude"] > 20.0  # the bands were judged with the dither on


def test_limits_respected(lqg):
    design, c = lqg
    sc = Scenario(t_end=1.0, thrust_dither=50.0, limits={"thrust_max": 40.0, "thrust_rate_max": 2000.0})
    res = simulate(c, design.params, sc)
    f = res.inputs[:, 0]
    assert np.max(np.abs(f)) <= 40.0 + 1e-12
    assert np.max(np.abs(np.diff(f))) <= 2000.0 * 0.01 + 1e-9
    assert res.metrics["time_saturated"] > 0


def test_batch_equals_stepped(lqg):
    """The linear form (the Kalman filter joined to the LQR, numpy batch) and the stepped loop (its
    ``applied`` told the input with the dither) give the same run; numba is bypassed with a dither."""
    design, c = lqg
    scs = [Scenario(t_end=1.5, thrust_dither=20.0, noise_seed=s, theta0=0.02) for s in (5, 6)]
    batch = simulate_batch(c, design.params, scs, keep_trajectories=True)
    assert batch.engine == "numpy"
    for i, sc in enumerate(scs):
        setup, plant = single_run_setup(c, design.params, sc)
        out = run_numpy(setup, plant, StepPolicy(c), record=True)
        np.testing.assert_allclose(out["inputs"][0], batch.inputs[i], atol=1e-7)
        np.testing.assert_allclose(out["states"][0], batch.states[i], atol=1e-9)


def test_per_run_path_with_dither(lqg):
    """A loop without a linear form (the EKF) runs one run at a time: each as alone."""
    design, _ = lqg
    ekf = loop_from_design(design, "ekf")
    scs = [Scenario(t_end=0.6, thrust_dither=20.0, noise_seed=s) for s in (1, 2)]
    batch = simulate_batch(ekf, design.params, scs, keep_trajectories=True)
    assert batch.engine == "step"
    one = simulate(ekf, design.params, scs[1])
    np.testing.assert_array_equal(one.inputs, batch.inputs[1])


@pytest.mark.parametrize("value", [-1.0, 50.5, float("nan")])
def test_amplitude_range(value):
    with pytest.raises(ParameterError, match="thrust_dither"):
        Scenario(thrust_dither=value)


def test_numba_refused_and_solve_ivp_refused():
    design = load_design("designs/lqr.toml")
    from segctrl.controllers import controller_from_design

    c = controller_from_design(design)
    with pytest.raises(ParameterError, match="thrust dither"):
        simulate_batch(c, design.params, Scenario(t_end=0.2, thrust_dither=10.0), engine="numba")
    with pytest.raises(ParameterError, match="thrust_dither"):
        simulate(c, design.params, Scenario(t_end=0.2, thrust_dither=10.0), method="solve_ivp")


def test_cli_excite(tmp_path, capsys):
    from segctrl.cli import main

    assert main(["simulate", "designs/lqr.toml", "--excite", "60", "--t-end", "1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--excite 60" in err[0] and "[0, 50]" in err[0]
    out = tmp_path / "run.csv"
    assert main(["simulate", "designs/lqr.toml", "--excite", "20", "--t-end", "1", "--save-trajectory",
                 str(out), "--json"]) == 0
    import csv

    rows = list(csv.DictReader(out.open()))
    f = np.array([float(r["F_T"]) for r in rows])
    assert np.max(np.abs(f)) >= 19.0  # from rest, the thrust is the dither (and the loop's answer to it)
