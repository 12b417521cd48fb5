"""PID on beta, the cascade PID, and the PID block: tuning checked by independent margins."""

from __future__ import annotations

import math

import numpy as np
import pytest
from controller_cases import run_closed_loop

from segctrl.controllers.cascade import CascadePID
from segctrl.controllers.pid import PIDBeta, PIDGains, pid_block
from segctrl.errors import ControllerError
from segctrl.linearization import upright_closed_form
from segctrl.params import TransporterParams

REPORT_THRUST = 86.07374


def _pc_margins(L):
    """Phase margin and gain crossover of a discrete SISO python-control loop, from python-control's
    own frequency response on a dense grid (ct.margin's polynomial method is unreliable on these
    unstable loops: it warns and falls back). Requires a single gain crossover."""
    w = np.logspace(-2, np.log10(0.999 * np.pi / L.dt), 20000)
    mag = np.abs(L(np.exp(1j * w * L.dt)))
    cross = np.nonzero(np.diff(np.sign(mag - 1.0)))[0]
    assert len(cross) == 1, w[cross]
    from scipy.optimize import brentq

    wc = brentq(lambda x: abs(L(np.exp(1j * x * L.dt))) - 1.0, w[cross[0]], w[cross[0] + 1], xtol=1e-12)
    pm = 180.0 + np.degrees(np.angle(L(np.exp(1j * wc * L.dt))))
    return (pm + 180.0) % 360.0 - 180.0, wc


def _pid_loop(gains, channel):
    """python-control loop C(z) G(z): PID block (from -theta) times the ZOH pitch plant theta/u_channel."""
    import control as ct

    d = upright_closed_form().discretize(0.01)
    blk = pid_block(gains, 0.01)
    # controller from the measured (theta, theta_dot), negated: the loop is broken at the plant input
    C = ct.ss(blk["A"], -np.column_stack((blk["By"], blk["Byd"])), blk["C"].reshape(1, -1),
              [[-blk["dy"], -blk["dyd"]]], 0.01)
    G = ct.ss(d.A[2:, 2:], d.B[2:, [channel]], np.eye(2), 0, 0.01)  # theta block (x, x_dot do not act)
    return C * G


@pytest.mark.parametrize("derivative", ["rate", "error"])
@pytest.mark.parametrize("wc,pm", [(10.0, 45.0), (12.0, 50.0), (18.0, 55.0)])
def test_pid_beta_autotune_hits_crossover_and_phase_margin(wc, pm, derivative):
    c = PIDBeta(crossover=wc, phase_margin=pm, derivative=derivative)
    pm_got, wc_got = _pc_margins(_pid_loop(c.gains_, 1))
    assert pm_got == pytest.approx(pm, abs=0.05) and wc_got == pytest.approx(wc, rel=1e-3)


def test_pid_beta_margins_agree_with_the_analysis_layer():
    from segctrl.analysis import input_loop, loop_margins

    c = PIDBeta()
    m = loop_margins(input_loop(upright_closed_form(), c.form_, "beta"), discrete_dt=c.dt)
    assert m.phase_margin_deg == pytest.approx(50.0, abs=0.05)
    assert m.gain_crossover_rad_s == pytest.approx(12.0, rel=1e-3)
    assert m.delay_margin_s > 5 * c.dt


@pytest.mark.parametrize("derivative", ["rate", "error"])
def test_cascade_inner_loop_hits_its_targets(derivative):
    """The inner PD alone (outer loop open) has the requested crossover and phase margin."""
    c = CascadePID(inner_crossover=10.0, inner_phase_margin=60.0, inner_derivative=derivative)
    pm, wc = _pc_margins(_pid_loop(c.inner_, 0))
    assert pm == pytest.approx(60.0, abs=0.05) and wc == pytest.approx(10.0, rel=1e-3)


def test_pid_beta_balances_with_the_thrust_held_and_cannot_regulate_speed():
    p = TransporterParams()
    c = PIDBeta(thrust=REPORT_THRUST)
    res = run_closed_loop(c, theta0=0.1, t_end=30.0)
    assert not res["tipped"]
    U, X, t = res["inputs"], res["states"], res["t"]
    np.testing.assert_array_equal(U[:, 0], REPORT_THRUST)  # thrust held at every step
    assert abs(X[-1, 2]) < 1e-4  # balanced upright
    phi = math.atan(REPORT_THRUST / (p.a1 * p.gravity))
    assert U[-1, 1] == pytest.approx(phi, abs=1e-4)  # at the equilibrium lean
    # ... and accelerating for ever at g tan(phi): beta alone cannot regulate speed
    late = t > 20
    accel = np.polyfit(t[late], X[late, 1], 1)[0]
    assert accel == pytest.approx(p.gravity * math.tan(phi), rel=1e-3)


def test_pid_beta_at_zero_thrust_keeps_the_speed_a_push_gives():
    res = run_closed_loop(PIDBeta(), theta0=0.0, t_end=15.0, push=(150.0, 0.2, 1.0))
    X = res["states"]
    assert not res["tipped"] and abs(X[-1, 2]) < 1e-3
    assert abs(X[-1, 1]) > 0.05 and np.ptp(X[-300:, 1]) < 1e-3  # rolls on at a constant, nonzero speed


def test_pid_beta_constant_setpoint_and_weights():
    """theta settles at the setpoint whatever b and c; b changes the first move (Kp b r), c does not
    (a constant setpoint has no derivative; the filter starts at its steady value, so no kick)."""
    runs = {}
    for b, cw in ((1.0, 0.0), (0.0, 0.0), (1.0, 1.0)):
        res = run_closed_loop(PIDBeta(setpoint=0.05, setpoint_weight=b, derivative_weight=cw), theta0=0.0,
                              t_end=8.0)
        assert res["states"][-1, 2] == pytest.approx(0.05, abs=1e-4)
        runs[(b, cw)] = res["inputs"][0, 1]
    c = PIDBeta(setpoint=0.05)
    assert runs[(1.0, 0.0)] - runs[(0.0, 0.0)] == pytest.approx(c.gains_.kp * 0.05, rel=1e-9)
    assert runs[(1.0, 1.0)] == pytest.approx(runs[(1.0, 0.0)], abs=1e-12)


def test_pid_anti_windup_back_calculation():
    """With beta saturated, back-calculation keeps the unsaturated output near the limit."""
    def windup(tt):
        c = PIDBeta(tracking_time=tt)
        c.reset()
        y = np.array([0.0, 0.0, -0.3, 0.0])  # a large pitch error held: beta wants > beta_max
        gaps = []
        for k in range(300):
            c.step(y, k * c.dt)
            u = c.form_.output(c._z, np.r_[y, 0.0])
            gaps.append(u[1] - c.limits_.beta_max)
        return np.array(gaps)

    with_aw, without = windup(None), windup(1e9)
    assert without[-1] > 5 * with_aw[-1] > 0
    # without anti-windup the integrator keeps winding up linearly; with it, it has stopped
    assert abs(with_aw[-1] - with_aw[-101]) < 1e-3 * (without[-1] - without[-101])


@pytest.mark.parametrize("kwargs,match", [
    ({"crossover": 2.0}, "crossover = 2.0.*does not stabilize"),
    ({"crossover": 300.0}, "crossover = 300.0"),
    ({"phase_margin": 95.0}, "phase_margin = 95.0"),
    ({"kp": 5.0}, "kp, kd: give both"),
    ({"thrust": 350.0}, "thrust = 350.0 N needs a lean"),
    ({"thrust": 500.0}, "thrust = 500.0"),
    ({"derivative_weight": 2.0}, "derivative_weight = 2.0"),
    ({"setpoint_weight": -1.0}, "setpoint_weight = -1.0"),
    ({"feedforward": 1}, "feedforward = 1"),
    ({"derivative_filter": 0.0}, "derivative_filter = 0.0"),
])
def test_pid_beta_bad_settings(kwargs, match):
    with pytest.raises(ControllerError, match=match):
        PIDBeta(**kwargs)


@pytest.mark.parametrize("kwargs,match", [
    ({"inner_kp": -3000.0}, "inner_kp, inner_kd: give both"),
    ({"outer_ki": 0.01}, "outer_kp, outer_ki: give both"),
    ({"outer_crossover": 5.0}, r"outer_crossover = 5.0: must be in \(0, 3.33"),
    ({"inner_crossover": 3.0, "outer_crossover": 0.5}, "does not stabilize"),
    ({"inner_setpoint_weight": 0.0}, "inner_setpoint_weight = 0.0"),
])
def test_cascade_bad_settings(kwargs, match):
    with pytest.raises(ControllerError, match=match):
        CascadePID(**kwargs)


def test_manual_pid_gains_are_used():
    c = PIDBeta(kp=6.0, ki=10.0, kd=0.5, derivative_filter=0.01)
    assert (c.gains_.kp, c.gains_.ki, c.gains_.kd, c.gains_.tf) == (6.0, 10.0, 0.5, 0.01)
    assert c.tuning_["method"] == "manual gains" and c.stable_


def test_pid_block_is_the_documented_law():
    """C(z) = Kp + Ki dt/(z-1) + (Kd/Tf)(z-1)/(z-a) from the error (b = c = 1)."""
    g = PIDGains(2.0, 3.0, 0.4, 0.02, 1.0, 1.0, 1.0, "error")
    dt = 0.01
    blk = pid_block(g, dt)
    z = np.exp(1j * 7.0 * dt)
    a = math.exp(-dt / g.tf)
    # response from r (= error when y = 0)
    Cr = blk["C"] @ np.linalg.solve(z * np.eye(2) - blk["A"], blk["Br"]) + blk["dr"]
    expected = g.kp + g.ki * dt / (z - 1) + g.kd / g.tf * (z - 1) / (z - a)
    assert Cr == pytest.approx(expected, rel=1e-12)
    Cy = blk["C"] @ np.linalg.solve(z * np.eye(2) - blk["A"], blk["By"]) + blk["dy"]
    assert Cy == pytest.approx(-expected, rel=1e-12)


def test_pid_block_rate_derivative_law():
    """derivative = "rate": u_D = -Kd (1 - a) z / (z - a) * y_dot; P and I act on the error."""
    g = PIDGains(2.0, 3.0, 0.4, 0.02, 1.0, 0.0, 1.0, "rate")
    dt = 0.01
    blk = pid_block(g, dt)
    z = np.exp(1j * 7.0 * dt)
    a = math.exp(-dt / g.tf)
    Cyd = blk["C"] @ np.linalg.solve(z * np.eye(2) - blk["A"], blk["Byd"]) + blk["dyd"]
    assert Cyd == pytest.approx(-g.kd * (1 - a) * z / (z - a), rel=1e-12)
    Cy = blk["C"] @ np.linalg.solve(z * np.eye(2) - blk["A"], blk["By"]) + blk["dy"]
    assert Cy == pytest.approx(-(g.kp + g.ki * dt / (z - 1)), rel=1e-12)


def test_rate_derivative_has_no_start_up_kick():
    """Started tilted, the error-derivative cascade saturates F_T on the first sample; the rate one does not."""
    kick = run_closed_loop(CascadePID(inner_derivative="error"), theta0=0.1, t_end=0.05)["inputs"][0, 0]
    smooth = run_closed_loop(CascadePID(), theta0=0.1, t_end=0.05)["inputs"][0, 0]
    assert abs(kick) == pytest.approx(400.0) and abs(smooth) < 350.0
