"""LQI speed tracking, the cascade's speed loop, and pole placement."""

from __future__ import annotations

import numpy as np
import pytest
from controller_cases import assert_within_limits, replay_form, run_closed_loop

from segctrl.controllers.cascade import CascadePID
from segctrl.controllers.lqi import LQI
from segctrl.controllers.placement import PolePlacement
from segctrl.errors import ControllerError
from segctrl.linearization import upright_closed_form


def speed_profile(t: float) -> float:
    """The rider's command: 0, then 3 m/s at 2 s, then 5.5 m/s (S Max top speed ~20 km/h) at 20 s."""
    return 0.0 if t < 2.0 else (3.0 if t < 20.0 else 5.5)


@pytest.mark.parametrize("make", [LQI, CascadePID], ids=["lqi", "pid_cascade"])
def test_tracks_speed_steps_with_zero_steady_state_error(make):
    ctrl = make()
    res = run_closed_loop(ctrl, theta0=0.0, t_end=40.0, speed=speed_profile)
    assert not res["tipped"]
    t, X, own = res["t"], res["states"], res["outputs"]
    for t_end_segment, target in ((20.0, 3.0), (40.0, 5.5)):
        k = np.searchsorted(t, t_end_segment - 0.01) - 1
        assert X[k, 1] == pytest.approx(target, abs=0.02 if make is CascadePID else 1e-3)
    # no saturation at the defaults: what the controller asked for, before any clipping
    demand = replay_form(ctrl, res)
    assert np.max(np.abs(demand[:, 0])) < ctrl.limits_.thrust_max
    np.testing.assert_allclose(own, demand, rtol=1e-12, atol=1e-9)  # step returned the unclipped demand


def test_lqi_steady_state_error_vanishes_on_the_nonlinear_plant():
    res = run_closed_loop(LQI(), theta0=0.0, t_end=25.0, speed=lambda t: 3.0 if t >= 1.0 else 0.0)
    assert abs(res["states"][-1, 1] - 3.0) < 1e-6 and abs(res["states"][-1, 2]) < 1e-6


def test_full_setpoint_weight_saturates_and_anti_windup_limits_the_damage():
    """speed_weight = 1 on a 3 m/s step asks for more than 400 N: the input sits exactly at the limit."""
    ctrl = LQI(speed_weight=1.0)
    res = run_closed_loop(ctrl, theta0=0.0, t_end=3.0, speed=lambda t: 3.0 if t >= 1.0 else 0.0)
    own = res["outputs"]  # what LQI.step returned, not the engine's clipped record
    assert ctrl.limits_.thrust_max == 400.0
    assert_within_limits(own, ctrl.limits_)
    assert np.max(np.abs(own[:, 0])) == pytest.approx(400.0)
    demand = replay_form(ctrl, res)  # its linear law before the limit: it does ask for more than 400 N
    assert np.max(np.abs(demand[:, 0])) > 400.0
    np.testing.assert_allclose(own, np.clip(demand, -ctrl.limits_.upper, ctrl.limits_.upper), rtol=1e-12, atol=1e-9)


def test_lqi_reduces_to_the_lqr_gain_with_matching_weights():
    """Same Bryson weights on (x_dot, theta, theta_dot, integral of speed error) as on (x_dot, theta,
    theta_dot, x): the integral of speed error is the position error, so the gains coincide -- up to
    O(dt), since the LQI integrates forward-Euler (xi+ = xi + dt x_dot) where the ZOH position does not."""
    from segctrl.controllers.lq import LQR

    K_lqr = LQR().K_[0]
    K_lqi = LQI().K_[0]
    np.testing.assert_allclose(K_lqi, [K_lqr[1], K_lqr[2], K_lqr[3], K_lqr[0]], rtol=5e-3)


def test_lqi_refuses_beta():
    with pytest.raises(ControllerError, match=r"inputs = 'beta'.*F_T"):
        LQI(inputs="beta")


def test_pole_placement_places_the_sampled_loop_poles():
    import control as ct

    poles = [-1.5, -2.0, -4.0 + 1.0j, -4.0 - 1.0j]
    c = PolePlacement(poles=poles)
    want = np.exp(np.array(poles) * c.dt)
    np.testing.assert_allclose(np.sort_complex(c.poles_), np.sort_complex(want), atol=1e-10)
    d = upright_closed_form().discretize(c.dt).select_inputs("F_T")
    np.testing.assert_allclose(c.K_[0], np.ravel(ct.acker(d.A, d.B, want)), rtol=1e-6)  # independent: Ackermann


def test_pole_placement_z_domain_and_two_inputs():
    z = [0.99, 0.985, 0.96 + 0.01j, 0.96 - 0.01j]
    c = PolePlacement(poles=z, domain="z", inputs="F_T+beta")
    np.testing.assert_allclose(np.sort_complex(c.poles_), np.sort_complex(z), atol=1e-8)


@pytest.mark.parametrize("kwargs,match", [
    ({"poles": [-1, -2, -3]}, "poles has 3 entries"),
    ({"poles": [-1, -2, -3 + 1j, -3 + 2j]}, "conjugate pairs"),
    ({"poles": [-1, -2, -3, 0.5]}, r"not stable \(Re >= 0\)"),
    ({"poles": [0.9, 0.9, 0.8, 1.2], "domain": "z"}, r"not stable \(\|z\| >= 1\)"),
    ({"poles": [-1, -1, -3, -4]}, "distinct poles"),
    ({"inputs": "beta"}, "inputs = 'beta'"),
    ({"domain": "w"}, "domain = 'w'"),
])
def test_pole_placement_bad_settings(kwargs, match):
    with pytest.raises(ControllerError, match=match):
        PolePlacement(**kwargs)


def test_lqi_bryson_errors_name_its_own_states():
    with pytest.raises(ControllerError, match=r"max_state has 3 entries: expected 4 \(x_dot, theta, theta_dot, "
                                              r"speed-error integral\)"):
        LQI(max_state=[1.0, 0.1, 0.5])
    with pytest.raises(ControllerError, match=r"max_input has 2 entries: expected 1 \(F_T\)"):
        LQI(max_input=[100.0, 0.1])
    with pytest.raises(ControllerError, match="Q and R: give both"):
        LQI(Q=[1, 1, 1, 1])


@pytest.mark.parametrize("make", [LQI, CascadePID, PolePlacement])
def test_loop_poles_are_the_sampled_and_regulated_loops(make):
    from segctrl.controllers.common import loop_poles, regulated_loop, sampled_closed_loop_matrix

    ctrl = make()
    disc = upright_closed_form().discretize(ctrl.dt)
    poles, reg_poles, dropped = loop_poles(disc, ctrl.linear_form())
    np.testing.assert_allclose(np.sort_complex(poles),
                               np.sort_complex(np.linalg.eigvals(sampled_closed_loop_matrix(disc, ctrl.form_))))
    reg, expected_dropped = regulated_loop(disc, ctrl.form_)
    np.testing.assert_allclose(np.sort_complex(reg_poles), np.sort_complex(np.linalg.eigvals(reg)))
    assert dropped == expected_dropped
    assert len(poles) == len(reg_poles) + len(dropped)
