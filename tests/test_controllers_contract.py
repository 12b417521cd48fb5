"""One contract suite over every controller (tests/controller_cases.py lists them)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from controller_cases import CASES

from segctrl.controllers.base import Controller, DiscreteLinearForm

IDS = [c[0] for c in CASES]


@pytest.fixture(params=CASES, ids=IDS)
def case(request):
    name, make, feedback = request.param
    return name, make(), feedback


def _measurements(n: int = 40, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.normal(0.0, [0.2, 0.3, 0.05, 0.2], size=(n, 4))


def test_is_a_controller_with_dt_and_limits(case):
    _, ctrl, _ = case
    assert isinstance(ctrl, Controller)
    assert isinstance(ctrl.name, str) and ctrl.name
    assert 0 < ctrl.dt <= 1
    assert ctrl.limits_.thrust_max > 0 and ctrl.limits_.beta_max > 0


#: Feedback controllers whose output is low-pass filtered after its limit (the Refloat firmware's
#: 0.8/0.2 filter of the clamped current): a few large measurements approach the bound, and the
#: share of it they must reach.
FILTERED_OUTPUT = {"refloat": 0.5}


def test_step_returns_finite_pair_within_limits(case):
    """The controller's own step output, small and large measurements: large ones drive every
    feedback controller to a bound, so a step that returns more than its limits is seen."""
    from controller_cases import assert_within_limits

    _, ctrl, feedback = case
    ctrl.reset()
    outs = []
    ys = np.vstack((_measurements(), 10 * _measurements(seed=3)))
    for k, y in enumerate(ys):
        u = ctrl.step(y, k * ctrl.dt, 0.5)
        assert isinstance(u, np.ndarray) and u.shape == (2,)
        outs.append(u.copy())
    outs = np.array(outs)
    assert_within_limits(outs, ctrl.limits_)
    if feedback:  # some input reaches its bound: the limits were exercised, not avoided
        reach = np.abs(outs).max(axis=0) / np.array([ctrl.limits_.thrust_max, ctrl.limits_.beta_max])
        assert reach.max() >= FILTERED_OUTPUT.get(ctrl.name, 1.0 - 1e-6)


def test_reset_makes_runs_repeatable(case):
    _, ctrl, _ = case
    ys = _measurements(seed=1)
    ctrl.reset()
    first = [ctrl.step(y, k * ctrl.dt, 1.0) for k, y in enumerate(ys)]
    ctrl.reset()
    second = [ctrl.step(y, k * ctrl.dt, 1.0) for k, y in enumerate(ys)]
    np.testing.assert_array_equal(np.array(first), np.array(second))


def test_linear_form_reproduces_step(case):
    """Running the DiscreteLinearForm by hand (with the same clipping) equals step()."""
    _, ctrl, _ = case
    form = ctrl.linear_form()
    if form is None:
        pytest.skip("nonlinear controller")
    assert isinstance(form, DiscreteLinearForm)
    assert form.dt == ctrl.dt
    nz = form.n_states
    assert form.Ac.shape == (nz, nz) and form.Bc.shape == (nz, 5) and form.Cc.shape == (2, nz)
    assert form.Dc.shape == (2, 5) and form.u0.shape == (2,) and form.Aw.shape == (nz, 2)
    ys = _measurements(seed=2) * 3  # large enough to saturate some inputs
    ctrl.reset()
    z = form.z0.copy()
    upper = ctrl.limits_.upper
    for k, y in enumerate(ys):
        r = 1.0 if k > 10 else 0.0
        w = np.concatenate((y, [r]))
        u = form.output(z, w)
        u_sat = np.clip(u, -upper, upper)
        z = form.update(z, w, u, u_sat)
        np.testing.assert_allclose(ctrl.step(y, k * ctrl.dt, r), u_sat, rtol=1e-12, atol=1e-9)


def test_summary_is_json(case):
    _, ctrl, _ = case
    s = ctrl.summary()
    text = json.dumps(s, allow_nan=False)
    back = json.loads(text)
    assert back["controller"] == ctrl.name and "gains" in back and back["dt"] == ctrl.dt


def test_feedback_closed_loop_is_stable(case):
    """Sampled loop (plant ZOH at dt + controller form) passes segctrl.analysis.assert_stable.

    Plant states the controller does not read (x for speed trackers, x and x_dot for a PID
    on beta) keep their open-loop pole at z = 1 -- position (and speed) are not regulated
    by those designs -- so the assertion applies to the rest (the regulated loop), with a
    minimum decay rate of 0.3 1/s; the full loop must consist of exactly those poles plus z = 1.
    """
    _, ctrl, feedback = case
    form = ctrl.linear_form()
    if form is None:
        pytest.skip("nonlinear controller")
    from segctrl.analysis import assert_stable, closed_loop_poles
    from segctrl.analysis.assertions import StabilityAssertionError
    from segctrl.controllers.common import regulated_loop
    from segctrl.linearization import upright_closed_form

    plant = upright_closed_form()
    reg, dropped = regulated_loop(plant.discretize(form.dt), form)
    reg_poles = np.linalg.eigvals(reg)
    full = closed_loop_poles(plant, form).poles
    np.testing.assert_allclose(np.sort(np.abs(full)), np.sort(np.abs(np.r_[reg_poles, np.ones(len(dropped))])),
                               atol=1e-7)
    if feedback:
        assert_stable(reg_poles, dt=form.dt, min_decay=0.3)
        assert dropped in ([], ["x"], ["x", "x_dot"])
    else:
        with pytest.raises(StabilityAssertionError):
            assert_stable(reg_poles, dt=form.dt)  # the report's open loop: the saddle stays


def test_feedback_stays_upright_30s_on_nonlinear_plant(case):
    """Nonlinear plant through the closed-loop engine (ZOH at dt), 30 s, in one batch: from theta0 =
    0.1 rad, and from theta0 = 0.1 rad with a 150 N, 0.2 s push on the rider at t = 5 s.

    RK4 at 5 ms instead of the engine's 1 ms default to keep the suite fast: the closed loops'
    fastest plant modes are ~10 rad/s, where RK4 at 5 ms is accurate to ~1e-6 rad
    (test_rk4_step_does_not_matter checks it on the LQR)."""
    from controller_cases import assert_within_limits, replay_step
    from engine_support import StepOnly

    from segctrl.simulate.closedloop import Push, Scenario, simulate_batch

    _, ctrl, feedback = case
    scenarios = [Scenario(t_end=30.0, theta0=0.1),
                 Scenario(t_end=30.0, theta0=0.1, pushes=(Push(150.0, 0.2, 5.0),))]
    # a stepped controller (no linear form) runs through a recorder of its own outputs (the same
    # per-run engine path); a linear one runs in the batch kernel and is stepped afterwards on the
    # recorded measurements
    stepped = ctrl.linear_form() is None
    runner = StepOnly(ctrl, name=ctrl.name) if stepped else ctrl
    res = simulate_batch(runner, scenarios=scenarios, keep_trajectories=True, engine="numpy", substep=5e-3)
    if feedback:
        assert not np.any(res.metrics["tipped"]) and np.allclose(res.metrics["time_upright"], 30.0)
        tail = res.states[:, -100:]  # settled at its equilibrium pitch by the end
        assert np.all(np.ptp(tail[..., 2], axis=1) < 1e-3) and np.max(np.abs(tail[..., 3])) < 1e-2
        assert np.max(np.abs(tail[..., 2])) < 0.06
        for i in range(len(scenarios)):
            own = runner.outputs(i) if stepped else replay_step(ctrl, res.measurements[i], res.reference[i])
            assert len(own) == res.inputs.shape[1]
            assert_within_limits(own, ctrl.limits_)  # what the controller asked for, not the clipped record
            np.testing.assert_allclose(res.inputs[i], own, rtol=1e-7, atol=1e-9)  # nothing was clipped away
            assert res.metrics["peak_thrust"][i] == pytest.approx(np.abs(own[:-1, 0]).max(), rel=1e-7)
    else:
        assert np.all(res.metrics["tipped"])


def test_engine_runs_the_linear_form_like_step(case):
    """The closed-loop engine's batch kernel (form matrices, no per-controller code) equals the
    plain controller.step loop, on the nonlinear plant with a push and a speed command."""
    from controller_cases import run_closed_loop

    from segctrl.simulate.closedloop import Push, Scenario, simulate

    _, ctrl, _ = case
    scenario = Scenario(t_end=3.0, theta0=0.05, pushes=(Push(100.0, 0.2, 1.0),), speed_command=0.5)
    res = simulate(ctrl, scenario=scenario)
    ref = run_closed_loop(ctrl, theta0=0.05, t_end=3.0, push=(100.0, 0.2, 1.0), speed=lambda t: 0.5, substeps=10)
    n = min(len(ref["states"]), len(res.states) - 1) - 1  # the open loop tips: compare until the tip
    # engine row k+1 is the state after sample k (row 0 is the initial state)
    np.testing.assert_allclose(res.states[1:n + 1], ref["states"][:n], rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(res.inputs[:n], ref["inputs"][:n], rtol=1e-7, atol=1e-9)


def test_rk4_step_does_not_matter():
    from segctrl.controllers.pid import PIDBeta
    from segctrl.simulate.closedloop import Push, Scenario, simulate_batch

    for ctrl in (CASES[0][1](), PIDBeta()):
        sc = Scenario(t_end=4.0, theta0=0.1, pushes=(Push(150.0, 0.2, 2.0),))
        fine = simulate_batch(ctrl, scenarios=[sc], keep_trajectories=True, engine="numpy", substep=1e-3)
        coarse = simulate_batch(ctrl, scenarios=[sc], keep_trajectories=True, engine="numpy", substep=5e-3)
        assert np.max(np.abs(fine.states[0, :, 2] - coarse.states[0, :, 2])) < 1e-5


def test_numba_engine_runs_a_nonzero_setpoint_like_numpy():
    """A PID on beta with a nonzero pitch setpoint (bz != 0) gives the same runs on both batch kernels."""
    pytest.importorskip("numba", reason="numba not installed")
    from segctrl.controllers.pid import PIDBeta
    from segctrl.simulate.closedloop import Scenario, simulate_batch

    ctrl = PIDBeta(thrust=40.0, setpoint=0.03)
    assert np.any(ctrl.linear_form().bz != 0)
    sc = [Scenario(t_end=3.0, theta0=0.05), Scenario(t_end=3.0, theta0=-0.05)]
    a = simulate_batch(ctrl, scenarios=sc, keep_trajectories=True, engine="numpy", substep=5e-3)
    b = simulate_batch(ctrl, scenarios=sc, keep_trajectories=True, engine="numba", substep=5e-3)
    np.testing.assert_allclose(b.states, a.states, rtol=1e-9, atol=1e-12)
    assert abs(a.states[0, -1, 2] - 0.03) < 1e-3


_LINEAR_CASES = [c for c in CASES if c[0] not in ("mpc_linear", "mpc_nonlinear")]


@pytest.mark.parametrize(("name", "make"), [(c[0], c[1]) for c in _LINEAR_CASES], ids=[c[0] for c in _LINEAR_CASES])
def test_step_stays_within_limits_for_any_measurement(name, make):
    """The law for every finite measurement and speed command: the controller's own step output is
    finite and within its limits, along a whole sequence (integrators and anti-windup included)."""
    from controller_cases import assert_within_limits
    from hypothesis import given, settings
    from hypothesis import strategies as st
    from hypothesis.extra.numpy import arrays

    ctrl = make()
    scale = np.array([50.0, 20.0, 1.5, 20.0])  # m, m/s, rad (|theta| < pi/2), rad/s
    rows = arrays(np.float64, st.tuples(st.integers(1, 30), st.just(4)),
                  elements=st.floats(-1.0, 1.0, allow_nan=False))

    @settings(max_examples=40, deadline=None, derandomize=True)
    @given(ys=rows, r=st.floats(-10.0, 10.0, allow_nan=False))
    def law(ys, r):
        ctrl.reset()
        assert_within_limits([ctrl.step(y * scale, k * ctrl.dt, r) for k, y in enumerate(ys)], ctrl.limits_)

    law()


# ----------------------------------------------------------------------------- construction
def _same(a, b) -> bool:
    """Parameters equal as given: the same object, or equal values (arrays element-wise)."""
    if a is b:
        return True
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return type(a) is type(b) and len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return np.shape(a) == np.shape(b) and bool(np.array_equal(a, b))
    return type(a) is type(b) and bool(a == b)


def _assert_round_trip(obj) -> None:
    """scikit-learn's construction contract: clone and rebuild from get_params give back get_params."""
    params = obj.get_params()
    assert _same(obj.clone().get_params(), params)
    assert _same(type(obj)(**params).get_params(), params)


def _registered_controllers() -> list[tuple[str, str]]:
    """(type, case id) of every case of a registered type (the cases are named after their type)."""
    from segctrl.controllers.registry import CONTROLLER_TYPES

    return [(kind, c[0]) for kind in CONTROLLER_TYPES for c in CASES if c[0] == kind or c[0].startswith(f"{kind}_")]


def test_every_registered_controller_has_a_case():
    from segctrl.controllers.registry import CONTROLLER_TYPES

    assert {kind for kind, _ in _registered_controllers()} == set(CONTROLLER_TYPES)


@pytest.mark.parametrize(("kind", "cid"), _registered_controllers(), ids=[c for _, c in _registered_controllers()])
def test_construction_round_trips_the_parameters(kind, cid):
    make = {c[0]: c[1] for c in CASES}[cid]
    _assert_round_trip(make())


@pytest.mark.parametrize("name", ["first_order", "complementary", "kalman", "ekf"])
def test_every_registered_estimator_round_trips_its_parameters(name):
    from segctrl.estimation.registry import ESTIMATOR_TYPES, estimator_class
    from segctrl.params import TransporterParams

    assert set(ESTIMATOR_TYPES) == {"none", "first_order", "complementary", "kalman", "ekf"}
    est = estimator_class(name)(TransporterParams(), dt=0.01)
    _assert_round_trip(est)
    _assert_round_trip(est.clone(beta=0.02))


@pytest.mark.parametrize("cid", ["lqr", "lqi", "pole_placement", "pid_beta", "pid_cascade", "open_loop",
                                 "statespace", "mpc_linear", "mpc_nonlinear"])
def test_limits_are_stored_as_given(cid):
    """A limits dict stays that dict (get_params, clone, rebuild); the typed InputLimits is ``limits_``."""
    from segctrl.controllers.base import InputLimits

    given = {"thrust_max": 300.0}
    ctrl = {c[0]: c[1] for c in CASES}[cid]().clone(limits=given)
    assert ctrl.get_params()["limits"] is given and ctrl.limits is given
    assert isinstance(ctrl.limits_, InputLimits) and ctrl.limits_.thrust_max == 300.0
    _assert_round_trip(ctrl)


def test_lqr_limits_dict_is_kept():
    from segctrl.controllers.lq import LQR

    assert LQR(limits={"thrust_max": 300.0}).get_params()["limits"] == {"thrust_max": 300.0}
    assert LQR().get_params()["limits"] is None and LQR().limits_.thrust_max == 400.0


def test_fallback_lqr_stores_its_parameters_as_given():
    from segctrl.controllers.mpc_common import FallbackLQR

    given = {"thrust_max": 300.0}
    fb = FallbackLQR(np.array([[-10.0, -20.0, -300.0, -50.0]]), [0], 0.01, given)
    assert fb.get_params()["limits"] is given and fb.limits_.thrust_max == 300.0
    _assert_round_trip(fb)
    ctrl = {c[0]: c[1] for c in CASES}["mpc_linear"]()
    _assert_round_trip(ctrl.fallback_controller())
