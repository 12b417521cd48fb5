"""The Plant protocol, the one source of the ideal equations, and the one closed-loop simulator."""

from __future__ import annotations

import math
import pathlib
import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from segctrl.constants import TIP_ANGLE
from segctrl.controllers.lq import LQR
from segctrl.controllers.open_loop import OpenLoop
from segctrl.errors import ParameterError
from segctrl.params import BatchParams, TransporterParams
from segctrl.plant import IdealPlant, NullMonitor, Plant, PlantBase, SlipPlant
from segctrl.plant.slip_params import SlipParams
from segctrl.simulate import simulate, simulate_batch
from segctrl.simulate.closedloop import BatchScenario, Scenario
from segctrl.simulate.kernel import IdealBatchRHS
from segctrl.simulate.openloop import simulate_open_loop
from segctrl.simulate.plant_openloop import open_loop_batch, simulate_open_loop_plant

SLIPPERY = SlipParams(friction_kinetic=0.05, friction_static=0.0625)


class LinearPlant(PlantBase):
    """A third plant written here: the report's linearized model (section 3.4) as a Plant.

    Only the required members are written; step (RK4), monitor, take and kernel_form are
    PlantBase's defaults.
    """

    name = "linear"

    def __init__(self, params: TransporterParams | BatchParams | None = None) -> None:
        self.params = params if params is not None else TransporterParams()

    def rhs(self, s, u, push=0.0):
        p = self.params
        A, B, C, E = p.a1, p.coupling, p.pitch_inertia, p.gravity_torque
        det = A * C - B * B
        forcing = E * (s[..., 2] + u[..., 1])
        xdd = (C * u[..., 0] - B * forcing) / det
        thdd = (A * forcing - B * u[..., 0]) / det
        return np.stack((s[..., 1], xdd, s[..., 3], thdd), axis=-1)

    def measure(self, s):
        return s

    def initial_state(self, theta0=0.0, x_dot0=0.0):
        return np.array([0.0, x_dot0, theta0, 0.0])


# ----------------------------------------------------------------------------- the protocol
def test_both_plants_and_a_third_implement_the_protocol():
    assert isinstance(IdealPlant(), Plant)
    assert isinstance(SlipPlant(), Plant)
    assert isinstance(LinearPlant(), Plant)
    assert not isinstance(object(), Plant)
    third = LinearPlant()
    assert isinstance(third.monitor(3), NullMonitor) and third.monitor(3).result() == {}
    assert third.kernel_form(0.0) is None and third.max_step is None and third.ivp_method == "DOP853"
    assert isinstance(IdealPlant().kernel_form(0.0), IdealBatchRHS)
    assert SlipPlant().kernel_form(0.0) is None


def test_a_non_plant_is_refused_naming_the_protocol():
    with pytest.raises(ParameterError, match="Plant protocol"):
        simulate(LQR(TransporterParams()), plant=object())


def test_default_dynamics_checks_shapes_and_serves_one_state_or_a_batch():
    plant = LinearPlant()
    s, u = np.array([0.0, 0.1, 0.05, 0.0]), np.array([10.0, 0.02])
    one = plant.dynamics(0.0, s, u)
    assert one.shape == (4,)
    np.testing.assert_array_equal(plant.dynamics(0.0, np.tile(s, (3, 1)), u), np.tile(one, (3, 1)))
    with pytest.raises(ValueError, match=r"expected \(4,\) or \(n, 4\)"):
        plant.dynamics(0.0, np.zeros(6), u)


def test_third_plant_runs_through_simulate_batch_and_the_open_loop():
    """The linear plant, untouched segctrl code: closed loop one run and a batch, and the open loop."""
    p = TransporterParams()
    lqr = LQR(p)
    sc = Scenario(t_end=3.0, theta0=0.05)
    lin = simulate(lqr, p, sc, plant=LinearPlant(p))
    nonlin = simulate(lqr, p, sc)
    assert not lin.metrics["tipped"]
    np.testing.assert_allclose(lin.states[:, 2], nonlin.states[:, 2], atol=2e-4)  # small angles: close
    batch = simulate_batch(lqr, p, BatchScenario.from_scenario(sc, 2), plant_factory=lambda q, slope: LinearPlant(q))
    assert batch.engine == "numpy"
    np.testing.assert_array_equal(batch.metrics["max_abs_theta"], lin.metrics["max_abs_theta"])
    # open loop: the linear model's tip matches its solve_ivp reference (event-located)
    ref = simulate_open_loop(p, thrust=86.07374, beta=0.1, model="linear", t_end=10.0)
    res, _ = open_loop_batch(LinearPlant(p), 86.07374, 0.1, t_end=10.0, step=1e-3)
    assert res.tipped[0] and ref.tip is not None
    assert res.tip_time[0] == pytest.approx(ref.tip.time, abs=1e-6)
    assert res.distance[0] == pytest.approx(ref.tip.x, abs=1e-5)


def test_open_loop_compaction_through_take_changes_nothing():
    """Tipped runs leave the working set (Plant.take on per-run parameters) with identical results."""
    n = 24
    masses = np.linspace(20.0, 60.0, n)
    bp = BatchParams(**{k: (masses if k == "base_mass" else np.full(n, v))
                        for k, v in TransporterParams().to_dict().items()})
    thrust = np.linspace(60.0, 110.0, n)  # tips spread over 1.5 - 3 s: several compactions (every 0.4 s)
    for plant in (LinearPlant(bp), IdealPlant(bp)):
        compact, _ = open_loop_batch(plant, thrust, 0.1, t_end=4.0, step=2e-3)
        full, _ = open_loop_batch(plant, thrust, 0.1, t_end=4.0, step=2e-3, record=True)  # never compacts
        assert np.ptp(compact.tip_time[compact.tipped]) > 0.8
        np.testing.assert_array_equal(compact.tip_time, full.tip_time)
        np.testing.assert_array_equal(compact.final_state, full.final_state)
    sub = LinearPlant(bp).take(np.array([3, 5]))
    np.testing.assert_array_equal(sub.params.base_mass, masses[[3, 5]])


# ----------------------------------------------------------------------------- one source of the equations
angles = st.floats(-1.5, 1.5)


@settings(max_examples=60, deadline=None)
@given(th=angles, thd=st.floats(-5, 5), F=st.floats(-400, 400), beta=st.floats(-0.3, 0.3),
       push=st.floats(-300, 300), slope=st.floats(-0.7, 0.7), mass=st.floats(10, 100))
def test_accelerations_solve_the_mass_matrix(th, thd, F, beta, push, slope, mass):
    """Law: [[a1, b cos(phi+a)], [b cos(phi+a), c]] @ [x'', th''] = [f1, f2] (eqs. 1-2 with push, slope)."""
    p = TransporterParams(base_mass=mass)
    plant = IdealPlant(p, slope=slope)
    d = plant.dynamics(0.0, [0.0, 0.3, th, thd], [F, beta], push)
    phi = th + beta
    b, a1, c = p.coupling, p.a1, p.pitch_inertia
    f1 = F + push * math.cos(slope) + b * math.sin(phi + slope) * thd**2 - p.total_weight * math.sin(slope)
    f2 = b * p.gravity * math.sin(phi) + push * p.com_height * math.cos(phi)
    m12 = b * math.cos(phi + slope)
    assert a1 * d[1] + m12 * d[3] == pytest.approx(f1, rel=1e-12, abs=1e-9)
    assert m12 * d[1] + c * d[3] == pytest.approx(f2, rel=1e-12, abs=1e-9)


@settings(max_examples=30, deadline=None)
@given(th=angles, thd=st.floats(-5, 5), F=st.floats(-400, 400), beta=st.floats(-0.3, 0.3),
       push=st.floats(-300, 300), slope=st.floats(-0.7, 0.7))
def test_numpy_paths_are_one_function_bitwise(th, thd, F, beta, push, slope):
    """IdealPlant.rhs and the engine's IdealBatchRHS compute the same bits (one function, one order)."""
    p = TransporterParams()
    s, u = np.array([[0.1, 0.2, th, thd]]), np.array([[F, beta]])
    a = IdealPlant(p, slope=slope).rhs(s, u, push)
    b = IdealBatchRHS(p, np.array([slope])).rhs(s, u, np.array([push]))
    np.testing.assert_array_equal(a, b)


def test_casadi_and_numba_paths_agree_with_numpy():
    pytest.importorskip("casadi")
    rng = np.random.default_rng(7)
    plant = IdealPlant(slope=0.05)
    f = plant.casadi_rhs()
    consts = IdealBatchRHS(plant.params, np.array([0.05])).constants(1)[0]
    try:
        from segctrl.simulate.interval_numba import _rhs as numba_rhs
    except ImportError:  # pragma: no cover - numba not installed
        numba_rhs = None
    for _ in range(20):
        s = rng.normal(0, [1, 1, 0.5, 1])
        u = np.array([rng.uniform(-300, 300), rng.uniform(-0.3, 0.3)])
        ref = plant.rhs(s, u)
        np.testing.assert_allclose(np.asarray(f(s, u)).ravel(), ref, rtol=1e-13, atol=1e-12)
        if numba_rhs is not None:
            got = numba_rhs(s[1], s[2], s[3], u[0], u[1], 0.0, consts)
            np.testing.assert_allclose(got, ref, rtol=1e-13, atol=1e-12)


def test_one_tip_angle_in_the_package():
    """No module defines its own pi/2 tip angle: they import segctrl.constants.TIP_ANGLE."""
    from segctrl import simulate as sim

    assert sim.TIP_ANGLE is TIP_ANGLE or sim.TIP_ANGLE == TIP_ANGLE
    root = pathlib.Path(__file__).resolve().parents[1] / "segctrl"
    pattern = re.compile(r"^\s*(_?TIP(_ANGLE)?|HALF_PI)\s*=\s*.*pi\s*/\s*2", re.MULTILINE)
    offenders = [str(f.relative_to(root)) for f in root.rglob("*.py")
                 if f.name != "constants.py" and pattern.search(f.read_text())]
    assert offenders == [] or offenders == ["robustness/uncertainty.py"]  # a key bound, not a tip test


# ----------------------------------------------------------------------------- one simulator, one slip account
def test_open_loop_and_closed_loop_open_loop_controller_agree_on_the_slip_plant():
    """The open loop is the engine's loop: OpenLoop on simulate gives the same run and slip metrics."""
    plant = SlipPlant(None, SLIPPERY)
    _, row = simulate_open_loop_plant(plant, thrust=80.0, beta=-0.08, theta0=0.05, t_end=3.0, step=1e-3)
    cl = simulate(OpenLoop(thrust=80.0, beta=-0.08), scenario=Scenario(t_end=3.0, theta0=0.05), plant=plant)
    m = cl.metrics
    assert row["tipped"] and m["tipped"]
    assert m["time_upright"] == pytest.approx(row["tip_time"], abs=1e-12)
    assert m["slip_time"] == pytest.approx(row["slip_time"], abs=1e-12)
    assert m["max_slip_speed"] == pytest.approx(row["max_slip_speed"], rel=1e-12)
    assert m["slip_events"] == row["slip_events"] == 1
    assert m["ground_x"] == pytest.approx(row["distance"], rel=1e-12)


def test_slip_time_counts_the_tip_step_up_to_the_tip():
    """One slip interval from onset to the tip: slip_time = tip_time - (onset - h), never past the tip."""
    h = 1e-3
    plant = SlipPlant(None, SLIPPERY)
    res, _ = open_loop_batch(plant, 80.0, -0.08, 0.05, t_end=3.0, step=h)
    assert res.tipped[0] and res.slip_events[0] == 1
    frac = (res.tip_time[0] - np.floor(res.tip_time[0] / h) * h) / h
    assert 0.0 < frac < 1.0  # the tip falls inside a step
    assert res.slip_time[0] == pytest.approx(res.tip_time[0] - (res.slip_onset_time[0] - h), abs=1e-12)
    assert res.slip_time[0] <= res.tip_time[0]
    assert res.slip_onset_theta[0] == pytest.approx(0.05, abs=1e-3)


def test_ideal_plant_has_no_slip_metrics_in_the_open_loop():
    res, _ = open_loop_batch(IdealPlant(), [60.0, 110.0], 0.1, t_end=5.0)
    assert np.all(res.slip_time == 0) and np.all(np.isnan(res.slip_onset_time))
    assert list(res.direction) == [1, -1]  # too little thrust tips forward, too much backward
    assert np.all(np.abs(res.final_state[:, 2]) == pytest.approx(TIP_ANGLE))


@settings(max_examples=80, deadline=None)
@given(old=st.floats(0.0, TIP_ANGLE * (1 - 1e-9)), over=st.floats(1e-9, 2.0), sign=st.sampled_from([-1.0, 1.0]),
       x=st.floats(-10, 10), dx=st.floats(-1, 1))
def test_tip_crossing_lands_on_the_tip_angle(old, over, sign, x, dx):
    """Law: a step from |theta| < pi/2 to |theta| >= pi/2 (same side) is cut where |theta| = pi/2."""
    from segctrl.simulate.kernel import tip_crossing

    s = np.array([[x, 0.0, sign * old, 0.0]])
    s_new = np.array([[x + dx, 1.0, sign * (TIP_ANGLE + over), 2.0]])
    idx, frac = tip_crossing(s, s_new, s_new[:, 2].copy(), np.array([old]), np.array([True]))
    assert list(idx) == [0] and 0.0 <= frac[0] <= 1.0
    assert abs(s_new[0, 2]) == pytest.approx(TIP_ANGLE, rel=1e-12)
    assert s_new[0, 0] == pytest.approx(x + frac[0] * dx, abs=1e-12)
    upright, _ = tip_crossing(s, s.copy(), s[:, 2].copy(), np.array([old]), np.array([True]))
    assert upright.size == 0
