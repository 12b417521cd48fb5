"""segctrl.lqr / dlqr against python-control and textbook cases; the LQR controller's checks."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import segctrl
from segctrl.controllers.lq import LQR, bryson_weights, dlqr, lqr
from segctrl.errors import ControllerError
from segctrl.linearization import linearize, upright_closed_form


def test_double_integrator_textbook():
    """x'' = u, Q = I, R = 1: K = [1, sqrt(3)] (P = [[sqrt3, 1], [1, sqrt3]])."""
    K = segctrl.lqr([[0, 1], [0, 0]], [[0], [1]], np.eye(2), 1.0)
    np.testing.assert_allclose(K, [[1.0, np.sqrt(3.0)]], rtol=1e-12)


def test_scalar_textbook():
    """x' = a x + b u: P solves 2aP - b^2 P^2/r + q = 0, K = b P / r."""
    a, b, q, r = 2.0, 3.0, 5.0, 0.5
    P = (a + np.sqrt(a * a + b * b * q / r)) * r / (b * b)
    np.testing.assert_allclose(lqr([[a]], [[b]], [[q]], [[r]]), [[b * P / r]], rtol=1e-12)


@pytest.mark.parametrize("inputs", ["F_T", "F_T+beta"])
def test_equals_python_control_continuous_and_discrete(inputs):
    import control as ct

    m = linearize().select_inputs(inputs)
    Q = np.diag([1.0, 2.0, 100.0, 4.0])
    R = np.diag([1e-4, 50.0][: m.n_inputs])
    N = np.full((4, m.n_inputs), 1e-3)
    np.testing.assert_allclose(lqr(m.A, m.B, Q, R), ct.lqr(m.A, m.B, Q, R)[0], rtol=1e-8)
    np.testing.assert_allclose(lqr(m, Q, R, N), ct.lqr(m.A, m.B, Q, R, N)[0], rtol=1e-8)
    d = m.discretize(0.01)
    np.testing.assert_allclose(dlqr(d.A, d.B, Q, R), ct.dlqr(d.A, d.B, Q, R)[0], rtol=1e-8)
    # a discrete LinearModel is solved in discrete time
    np.testing.assert_allclose(lqr(d, Q=Q, R=R), ct.dlqr(d.A, d.B, Q, R)[0], rtol=1e-8)


@settings(max_examples=25, deadline=None)
@given(q=st.lists(st.floats(0.01, 100.0), min_size=4, max_size=4), r=st.floats(1e-6, 1e-1))
def test_lqr_stabilizes_for_any_positive_weights(q, r):
    """Law: for any Q > 0, R > 0 the F_T LQR closed loop is stable and the gain is optimal (Riccati)."""
    m = upright_closed_form().select_inputs("F_T")
    K = lqr(m.A, m.B, np.diag(q), [[r]])
    assert np.max(np.linalg.eigvals(m.A - m.B @ K).real) < 0
    # return-difference bound of continuous LQR: |1 + L(jw)| >= 1 at the plant input
    w = np.logspace(-2, 3, 300)
    L = np.array([(K @ np.linalg.solve(1j * wi * np.eye(4) - m.A, m.B))[0, 0] for wi in w])
    assert np.min(np.abs(1 + L)) >= 1 - 1e-6


def test_controller_gain_is_dlqr_of_zoh_model():
    import control as ct

    c = LQR()
    d = upright_closed_form().discretize(0.01).select_inputs("F_T")
    Q, R = bryson_weights([1, 1, 0.1, 0.5], [100])
    np.testing.assert_allclose(c.K_, ct.dlqr(d.A, d.B, Q, R)[0], rtol=1e-8)
    # well inside the unit circle: slowest decay >= 0.5 1/s, fastest |z| reasonable
    assert np.max(np.abs(c.poles_)) < np.exp(-0.5 * 0.01)


def test_sign_conventions_of_the_gain():
    """Thrust pitches the rider back (B[3,0] < 0): leaning forward must command forward thrust."""
    m = upright_closed_form()
    assert m.A[1, 2] < 0 and m.B[1, 0] > 0 and m.B[3, 0] < 0
    K = LQR().K_
    assert -K[0, 2] > 0  # u = -K x: F_T grows with theta


def test_beta_alone_is_refused_naming_the_modes():
    with pytest.raises(ControllerError, match=r"inputs = 'beta'.*eigenvalue 0 \(multiplicity 2\).*x_dot.*F_T"):
        LQR(inputs="beta")


def test_lean_offset_equilibrium():
    """With beta held at 0.1 rad the F_T LQR holds theta* = -0.1 rad at rest (phi = 0)."""
    c = LQR(beta=0.1)
    u = c.step(np.array([0.0, 0.0, -0.1, 0.0]), 0.0)
    np.testing.assert_allclose(u, [0.0, 0.1], atol=1e-12)


@pytest.mark.parametrize("kwargs,match", [
    ({"Q": [[1, 2, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]], "R": [1e-4]}, "Q is not symmetric"),
    ({"Q": [1, -1, 1, 1], "R": [1e-4]}, "Q is not positive semidefinite"),
    ({"Q": [1, 1, 1, 1], "R": [0.0]}, "R is not positive definite"),
    ({"Q": [1, 1, 1, 1], "R": [-1.0]}, "R is not positive definite"),
    ({"Q": [1, 1, 1], "R": [1.0]}, r"Q has shape \(3,\): expected \(4, 4\)"),
    ({"Q": [1, 1, 1, 1], "R": [1.0, 1.0]}, r"R has shape"),
    ({"Q": [1, 1, 1, 1], "R": [1.0], "N": [1, 1]}, r"N has shape"),
    ({"Q": [1, 1, 1, 1]}, "Q and R: give both"),
    ({"Q": [1, 1, 1, 1], "R": [1.0], "max_state": [1, 1, 1, 1]}, "not both"),
    ({"max_state": [1, 1, 0]}, "max_state has 3 entries"),
    ({"max_state": [1, 1, 0, 1]}, r"max_state\[2\]"),
    ({"max_input": [-5]}, r"max_input\[0\]"),
    ({"inputs": "thrust"}, "inputs = 'thrust'.*one of F_T, beta, F_T\\+beta"),
    ({"dt": 0.0}, "dt = 0.0"),
    ({"dt": "fast"}, "dt = 'fast'"),
    ({"discrete": "yes"}, "discrete = 'yes'"),
    ({"limits": {"thrust_max": -1}}, "limits.thrust_max"),
    ({"limits": {"thrust_maxx": 1}}, "did you mean 'thrust_max'"),
])
def test_bad_settings_name_the_field(kwargs, match):
    with pytest.raises(ControllerError, match=match):
        LQR(**kwargs)


def test_lqr_function_errors():
    with pytest.raises(ControllerError, match="no stabilizing"):
        lqr([[1.0, 0], [0, 1]], [[1.0], [0.0]], np.eye(2), 1.0)  # second mode unstable, uncontrollable
    with pytest.raises(ControllerError, match="A has shape"):
        lqr([[1.0, 0, 0]], [[1.0]], [[1.0]], 1.0)
    with pytest.raises(ControllerError, match="Q and R are required"):
        lqr([[0.0]], [[1.0]])


def test_continuous_design_checked_when_sampled():
    c = LQR(discrete=False)
    assert np.max(np.abs(c.poles_)) < 1
    with pytest.raises(ControllerError, match="unstable when sampled"):
        LQR(discrete=False, dt=0.5, max_state=[0.01, 0.01, 0.001, 0.001])


def test_the_input_weight_scaled_is_the_same_design_with_r_scaled():
    """with_input_weight(s): the design with R -> s R and Q as designed (the root locus over R)."""
    import numpy as np

    from segctrl.controllers.lq import LQR
    from segctrl.controllers.lqi import LQI
    from segctrl.controllers.pid import PIDBeta

    for c in (LQR(), LQI()):
        twin = c.with_input_weight(4.0)
        assert np.allclose(twin.R_, 4.0 * c.R_) and np.allclose(twin.Q_, c.Q_)
        assert np.max(np.abs(twin.K_)) < np.max(np.abs(c.K_))  # a dearer input: smaller gains
        assert np.all(np.abs(twin.design_poles()) < 1)
    assert PIDBeta().with_input_weight(2.0) is None and PIDBeta().design_poles() is None
