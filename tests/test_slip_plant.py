"""The slip plant: reduction to the ideal plant, Newton checks of N and F_f, step refinement, skidding."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from segctrl.plant.ideal import IdealPlant
from segctrl.plant.slip import SLIP_SPEED_THRESHOLD, SlipPlant, friction_coefficient, motor_torque
from segctrl.plant.slip_params import SlipParams
from segctrl.simulate.openloop import simulate_open_loop
from segctrl.simulate.plant_openloop import open_loop_batch, simulate_open_loop_plant

#: High friction, no motor limit, no rolling resistance, a sharp friction law.
RIGID = dict(friction_static=1.5, friction_kinetic=1.5, rolling_resistance=0.0,
             motor_stall_torque=math.inf, motor_no_load_speed=math.inf)
#: The report's SimulationX test (section 3.6): theta0 = 0.05, beta = -0.08, F_T = 80 N.
SIMX = dict(thrust=80.0, beta=-0.08, theta0=0.05)


def _fixed(plant, u, s0, t_end, h):
    s = np.array(s0, dtype=float)
    out = [s]
    for _ in range(round(t_end / h)):
        s = plant.step(s, u, 0.0, h)
        out.append(s)
    return np.arange(len(out)) * h, np.array(out)


@pytest.mark.parametrize("vreg, tol_x, tol_theta", [(1e-4, 1e-4, 4e-4), (1e-5, 1e-5, 4e-5)])
def test_reduces_to_ideal_plant_table2_run(params, vreg, tol_x, tol_theta):
    """Report Table 2 run (F_T = 86.07374 N, beta = 0.1) up to the ideal tip: same x, theta."""
    u = np.array([86.07374, 0.1])
    tip = simulate_open_loop(params, thrust=u[0], beta=u[1]).tip
    t_end = math.floor(tip.time * 100) / 100  # 2.73 s, theta already 1.5 rad
    ref = simulate_open_loop(params, thrust=u[0], beta=u[1], t_end=t_end, n_points=2001)
    plant = SlipPlant(params, SlipParams(**RIGID, regularization_speed=vreg, stribeck_speed=10 * vreg))
    t, s = _fixed(plant, u, plant.initial_state(), t_end, 1e-3)
    x_ref = np.interp(t, ref.t, ref.states[:, 0])
    th_ref = np.interp(t, ref.t, ref.states[:, 2])
    assert abs(s[-1, 2]) > 1.4  # compared through most of the fall
    assert np.max(np.abs(s[:, 0] - x_ref)) < tol_x
    assert np.max(np.abs(s[:, 2] - th_ref)) < tol_theta
    # and the wheel rolls: encoder x equals ground x
    assert np.max(np.abs(params.wheel_radius * s[:, 4] - s[:, 0])) < 10 * tol_x


def test_rolling_rhs_equals_ideal_in_the_limit(params):
    """On a rolling wheel with the micro-slip that carries the ideal contact force, accelerations agree."""
    rng = np.random.default_rng(3)
    ideal = IdealPlant(params)
    q = SlipParams(**RIGID, regularization_speed=1e-6, stribeck_speed=1e-5)
    plant = SlipPlant(params, q)
    for _ in range(20):
        s4 = rng.normal(0, [1, 1, 0.3, 0.5])
        u = np.array([rng.uniform(-150, 150), rng.uniform(-0.2, 0.2)])
        xdd, thdd = ideal.rhs(s4, u)[[1, 3]]
        f_contact = u[0] - params.wheel_inertia / params.wheel_radius**2 * xdd
        s6 = np.r_[s4, 0.0, s4[1] / params.wheel_radius]
        for _ in range(30):  # the normal force depends on the friction: iterate to the fixed point
            n = plant.forces(s6, u)["normal"]
            # micro-slip v_s with -mu tanh(v_s / v_reg) N = f_contact
            v_s = -q.regularization_speed * np.arctanh(f_contact / (1.5 * n))
            s6 = np.r_[s4, 0.0, (s4[1] - v_s) / params.wheel_radius]
        d = plant.rhs(s6, u)
        assert d[1] == pytest.approx(xdd, rel=1e-6, abs=1e-9)
        assert d[3] == pytest.approx(thdd, rel=1e-6, abs=1e-9)
        assert d[5] * params.wheel_radius == pytest.approx(xdd, rel=1e-4, abs=1e-6)


def test_normal_and_contact_force_obey_newton(params):
    """Independent check: N = (M+Mu) g + Mu * yG'' and F_f = d/dt(total horizontal momentum)."""
    q = SlipParams(friction_kinetic=0.1, friction_static=0.125)
    plant = SlipPlant(params, q)
    u = np.array([SIMX["thrust"], SIMX["beta"]])
    sol = solve_ivp(lambda t, s: plant.rhs(s, u), (0, 1.0), plant.initial_state(SIMX["theta0"]),
                    method="Radau", rtol=1e-10, atol=1e-10, dense_output=True)
    t = np.linspace(0.05, 0.95, 181)
    h = 1e-4
    S = [sol.sol(t + k * h).T for k in (-1, 0, 1)]
    phi = [s[:, 2] + u[1] for s in S]
    y_g = [params.com_height * np.cos(p) for p in phi]
    ydd = (y_g[2] - 2 * y_g[1] + y_g[0]) / h**2
    mom = [(params.base_mass + params.rider_mass) * s[:, 1]
           + params.rider_mass * params.com_height * np.cos(p) * s[:, 3] for s, p in zip(S, phi, strict=True)]
    dmom = (mom[2] - mom[0]) / (2 * h)
    f = plant.forces(S[1], np.tile(u, (len(t), 1)))
    n_newton = (params.base_mass + params.rider_mass) * params.gravity + params.rider_mass * ydd
    assert np.max(np.abs(f["normal"] - n_newton)) < 1e-3 * 848
    assert np.max(np.abs(f["friction"] - dmom)) < 1e-3 * 100
    assert f["normal"].min() < 0.9 * 848  # N really changes with the rider's motion


@settings(max_examples=200, deadline=None)
@given(st.floats(-10, 10), st.floats(0.01, 1.5), st.floats(0.0, 1.0))
def test_friction_law_bounded_and_dissipative(v, mu_s, frac):
    q = SlipParams(friction_static=mu_s, friction_kinetic=max(mu_s * frac, 1e-3))
    c = float(friction_coefficient(v, q))
    assert abs(c) <= mu_s + 1e-12
    assert c * v <= 0.0  # friction power on the slip is never positive


@settings(max_examples=200, deadline=None)
@given(st.floats(-400 * 0.127, 400 * 0.127), st.floats(-80, 80))
def test_motor_torque_inside_envelope(cmd, w):
    q = SlipParams()
    tau, _ = motor_torque(cmd, w, q)
    ts, w0 = q.motor_stall_torque, q.motor_no_load_speed
    assert -ts * min(1, 1 + w / w0) - 1e-9 <= tau <= ts * min(1, 1 - w / w0) + 1e-9
    if w > w0:  # above no-load speed the motor can only brake
        assert tau <= 0


@pytest.mark.parametrize("mu_k, mu_s", [(0.05, 0.0625), (0.1, 0.125)])
def test_step_refinement_and_radau(params, mu_k, mu_s):
    """ROS2 at 1 ms against 0.25 ms and against scipy's Radau (rtol 1e-10) on skidding runs."""
    plant = SlipPlant(params, SlipParams(friction_kinetic=mu_k, friction_static=mu_s))
    u = np.array([SIMX["thrust"], SIMX["beta"]])
    s0 = plant.initial_state(SIMX["theta0"])
    sol = solve_ivp(lambda t, s: plant.rhs(s, u), (0, 1.0), s0, method="Radau",
                    rtol=1e-10, atol=1e-10, dense_output=True)
    t1, s1 = _fixed(plant, u, s0, 1.0, 1e-3)
    _, s2 = _fixed(plant, u, s0, 1.0, 2.5e-4)
    ref1 = sol.sol(t1).T
    slip_ref = params.wheel_radius * ref1[:, 5] - ref1[:, 1]
    assert np.max(np.abs(slip_ref)) > 1.0  # the case skids
    for s in (s1, s2[::4]):
        err = np.abs(s - ref1)
        assert err[:, 0].max() < 2e-3       # x (m)
        assert err[:, 2].max() < 3e-3       # theta (rad)
        slip = params.wheel_radius * s[:, 5] - s[:, 1]
        assert np.max(np.abs(slip - slip_ref)) < 0.05  # m/s, of up to 5 m/s
    # refining the step changes the tip outcome by millimetres
    a = simulate_open_loop_plant(plant, **SIMX, step=1e-3)[1]
    b = simulate_open_loop_plant(plant, **SIMX, step=2.5e-4)[1]
    assert abs(a["distance"] - b["distance"]) < 5e-3
    assert abs(a["tip_time"] - b["tip_time"]) < 5e-3
    assert abs(a["slip_time"] - b["slip_time"]) < 0.02
    assert abs(a["max_slip_speed"] - b["max_slip_speed"]) < 0.02 * b["max_slip_speed"]


def test_second_order_while_rolling(params):
    """Where the solution is smooth (a gripping tire, the stiff slip mode active) ROS2 converges at order 2."""
    plant = SlipPlant(params, SlipParams())
    u = np.array([SIMX["thrust"], SIMX["beta"]])
    s0 = plant.initial_state(SIMX["theta0"])
    sol = solve_ivp(lambda t, s: plant.rhs(s, u), (0, 0.8), s0, method="Radau",
                    rtol=1e-11, atol=1e-12, dense_output=True)
    errs = []
    for h in (4e-3, 2e-3, 1e-3):
        t, s = _fixed(plant, u, s0, 0.8, h)
        errs.append(np.max(np.abs(s[:, 2] - sol.sol(t)[2])))
    assert errs[0] / errs[1] > 3.0 and errs[1] / errs[2] > 3.0
    assert errs[2] < 1e-5


def test_report_simulationx_finding_skid_at_005_rolls_at_01(params):
    """Section 3.6/4.2: sliding friction 0.05 skids the wheels; 0.1 and above roll while the rider is up."""
    mu_k = np.array([0.05, 0.1, 0.2, 0.8])
    from segctrl.plant.slip_params import BatchSlipParams

    q = BatchSlipParams.broadcast(SlipParams(), friction_kinetic=mu_k, friction_static=1.25 * mu_k)
    res, _ = open_loop_batch(SlipPlant(params, q), SIMX["thrust"], SIMX["beta"], SIMX["theta0"], n=4,
                             t_end=5.0)
    assert res.tipped.all()
    # 0.05: the thrust (80 N) exceeds mu_s N = 0.0625 * 848 N = 53 N: skids from the start, all run long
    assert res.slip_onset_time[0] < 0.01
    assert res.slip_time[0] > 0.95 * res.tip_time[0]
    assert res.max_slip_speed[0] > 3.0
    # 0.1 and above: the wheels roll while the rider is near upright (slip, if any, starts only when
    # the falling rider unloads the wheels, |theta| > 0.3 rad)
    for i in (1, 2, 3):
        assert np.isnan(res.slip_onset_time[i]) or abs(res.slip_onset_theta[i]) > 0.3
    assert res.slip_time[3] == 0.0 and res.max_slip_speed[3] < SLIP_SPEED_THRESHOLD
    # ground distance: skidding loses ground
    assert res.distance[0] < res.distance[3] - 0.1


def test_encoder_measurement_lies_when_skidding(params):
    plant = SlipPlant(params, SlipParams(friction_kinetic=0.05, friction_static=0.0625))
    res, row = simulate_open_loop_plant(plant, **SIMX)
    y = plant.measure(res.states)
    assert y.shape == (len(res.t), 4)
    assert y[-1, 0] > 3 * res.states[-1, 0]     # encoder distance >> ground distance
    assert np.allclose(y[:, 2:], res.states[:, 2:4])
    assert row["slip_events"] >= 1


def test_interface_shapes_and_checks(params):
    plant = SlipPlant(params)
    assert plant.n_states == 6 and plant.state_names[:4] == ("x", "x_dot", "theta", "theta_dot")
    s0 = plant.initial_state(0.1, 2.0)
    assert s0[5] * params.wheel_radius == pytest.approx(2.0)
    batch = np.tile(s0, (5, 1))
    assert plant.rhs(batch, np.zeros((5, 2))).shape == (5, 6)
    assert plant.step(batch, np.zeros((5, 2)), 0.0, 1e-3).shape == (5, 6)
    assert plant.dynamics(0.0, s0, [0.0, 0.0]).shape == (6,)
    with pytest.raises(ValueError, match="state has shape"):
        plant.dynamics(0.0, np.zeros(4), [0.0, 0.0])
    with pytest.raises(ValueError, match="slope"):
        SlipPlant(params, slope=2.0)


def test_slope_holds_with_thrust(params):
    """On a 0.05 rad slope the motor holds the vehicle with F_T = (M+Mu) g sin(alpha)."""
    alpha = 0.05
    plant = SlipPlant(params, SlipParams(rolling_resistance=0.0), slope=alpha)
    f_hold = (params.base_mass + params.rider_mass) * params.gravity * np.sin(alpha)
    u = np.array([f_hold, 0.0])  # rider upright relative to the true vertical
    _, s = _fixed(plant, u, plant.initial_state(), 1.0, 1e-3)
    assert np.max(np.abs(s[:, 0])) < 1e-4 and np.max(np.abs(s[:, 2])) < 1e-4
    _, s = _fixed(plant, np.array([0.0, 0.0]), plant.initial_state(), 0.5, 1e-3)
    assert s[-1, 1] < -0.5  # without it the vehicle rolls down the slope
