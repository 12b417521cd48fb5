"""The one frequency response (segctrl.analysis.frequency_response) against python-control's
``evalfr`` on textbook systems, at omega = inf (the D term) and at singular and
ill-conditioned points (NaN), and the report's Bode curve against its margin marks."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from segctrl.analysis import frequency_response, loop_margins
from segctrl.analysis.margins import SINGULAR_COND, minimal_realization
from segctrl.errors import ParameterError

#: Textbook SISO systems (A, B, C, D): a damped second order with feedthrough, a lead
#: network, an unstable first order (the transporter's saddle in miniature), a third order.
SYSTEMS = {
    "second_order_zeta0.3": (np.array([[0.0, 1.0], [-4.0, -1.2]]), np.array([[0.0], [4.0]]),
                             np.array([[1.0, 0.0]]), np.array([[0.5]])),
    "lead": (np.array([[-10.0]]), np.array([[1.0]]), np.array([[-9.0]]), np.array([[1.0]])),
    "unstable_first_order": (np.array([[3.0]]), np.array([[1.0]]), np.array([[2.0]]), np.array([[0.0]])),
    "third_order": (np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-6.0, -11.0, -6.0]]),
                    np.array([[0.0], [0.0], [1.0]]), np.array([[6.0, 2.0, 0.0]]), np.array([[0.0]])),
}


def _evalfr(sys, s):
    import control

    return np.array([complex(control.evalfr(sys, complex(v))) for v in np.atleast_1d(s)])


@pytest.mark.parametrize("name", SYSTEMS)
@pytest.mark.parametrize("dt", [None, 0.05])
def test_matches_python_control(name, dt):
    import control

    A, B, C, D = SYSTEMS[name]
    w = np.logspace(-2, np.log10(0.99 * np.pi / 0.05), 60)
    if dt is None:
        sys, s = control.ss(A, B, C, D), 1j * w
    else:
        sys = control.c2d(control.ss(A, B, C, D), dt)
        A, B, C, D = sys.A, sys.B, sys.C, sys.D
        s = np.exp(1j * w * dt)
    ours = frequency_response(A, B, C, D, w, dt)
    np.testing.assert_allclose(ours, _evalfr(sys, s), rtol=1e-10, atol=1e-13)
    np.testing.assert_allclose(ours, control.frequency_response(sys, w).complex.ravel(), rtol=1e-10, atol=1e-13)


@pytest.mark.parametrize("name", SYSTEMS)
def test_omega_inf_is_the_feedthrough(name):
    """L(j omega) -> D as omega -> inf; python-control gives NaN at inf itself."""
    import control

    A, B, C, D = SYSTEMS[name]
    L = frequency_response(A, B, C, D, np.array([1e8, np.inf]))
    assert L[1] == D[0, 0]
    assert L[0] == pytest.approx(D[0, 0], abs=1e-6)
    assert L[1] == pytest.approx(complex(control.evalfr(control.ss(A, B, C, D), 1e9j)), abs=1e-7)
    tf = control.ss2tf(control.ss(A, B, C, D))
    num, den = np.atleast_1d(np.squeeze(tf.num[0][0])), np.atleast_1d(np.squeeze(tf.den[0][0]))
    limit = num[0] / den[0] if len(num) == len(den) else 0.0
    assert L[1] == pytest.approx(limit, abs=1e-12)


def test_omega_inf_discrete_is_nan():
    A, B, C, D = SYSTEMS["lead"]
    L = frequency_response(A, B, C, D, [1.0, np.inf], dt=0.1)
    assert np.isfinite(L[0]) and np.isnan(L[1])


def test_pole_on_the_axis_is_nan():
    """An integrator at omega = 0 (python-control: inf + nan j), a resonance at omega = 2."""
    import control

    integ = (np.array([[0.0]]), np.array([[1.0]]), np.array([[1.0]]), np.array([[0.0]]))
    L = frequency_response(*integ, [0.0, 1.0])
    assert np.isnan(L[0]) and L[1] == pytest.approx(-1j)
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert not np.isfinite(control.evalfr(control.ss(*integ), 0j))
    osc = (np.array([[0.0, 1.0], [-4.0, 0.0]]), np.array([[0.0], [1.0]]), np.array([[1.0, 0.0]]), np.array([[0.0]]))
    L = frequency_response(*osc, [1.0, 2.0, 3.0])
    assert np.isnan(L[1])
    np.testing.assert_allclose(L[[0, 2]], _evalfr(control.ss(*osc), [1j, 3j]), rtol=1e-12)


def test_ill_conditioned_points_are_nan_and_the_rest_match():
    """A double integrator near omega = 0: cond(sI - A) ~ 1/omega^2; NaN exactly where it
    reaches SINGULAR_COND, python-control's value elsewhere."""
    import control

    A, B, C, D = np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([[0.0], [1.0]]), np.array([[1.0, 0.0]]), np.zeros((1, 1))
    w = np.logspace(-10, 0, 41)
    L = frequency_response(A, B, C, D, w)
    cond = np.linalg.cond(1j * w[:, None, None] * np.eye(2) - A)
    assert np.array_equal(np.isnan(L), cond >= SINGULAR_COND)
    assert np.isnan(L).any() and np.isfinite(L).any()
    ok = np.isfinite(L)
    np.testing.assert_allclose(L[ok], _evalfr(control.ss(A, B, C, D), 1j * w[ok]), rtol=1e-9)
    np.testing.assert_allclose(L[ok], -1 / w[ok] ** 2, rtol=1e-9)


def test_hidden_mode_on_the_axis_is_nan_until_removed():
    """An uncontrollable integrator: sI - A is singular at 0 although L = 1/(s + 1) is finite
    there; the minimal realization (what loop_margins uses) gives the true value."""
    A, B, C, D = np.diag([0.0, -1.0]), np.array([[0.0], [1.0]]), np.array([[1.0, 1.0]]), np.zeros((1, 1))
    assert np.isnan(frequency_response(A, B, C, D, 0.0))
    Am, Bm, Cm = minimal_realization(A, B, C)
    assert frequency_response(Am, Bm, Cm, D, 0.0) == pytest.approx(1.0)


def test_shapes_and_scalars():
    A, B, C, D = SYSTEMS["second_order_zeta0.3"]
    grid = frequency_response(A, B.ravel(), C.ravel(), 0.5, np.array([[1.0, 2.0], [3.0, 4.0]]))
    assert grid.shape == (2, 2)
    assert frequency_response(A, B, C, D, 2.0).shape == ()
    assert frequency_response(A, B, C, D, 2.0) == grid[0, 1]
    static = frequency_response(np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), 3.0, [0.0, 1.0, np.inf])
    np.testing.assert_array_equal(static, [3.0, 3.0, 3.0])


@pytest.mark.parametrize("args, match", [
    ((np.zeros((2, 3)), np.zeros(2), np.zeros(2), 0.0), r"A: shape \(2, 3\): must be square"),
    ((np.zeros((2, 2)), np.zeros((2, 2)), np.zeros(2), 0.0), r"B: shape \(2, 2\): must be \(2, 1\)"),
    ((np.zeros((2, 2)), np.zeros(2), np.zeros(3), 0.0), r"C: shape \(3,\): must be \(1, 2\)"),
    ((np.zeros((2, 2)), np.zeros(2), np.zeros(2), np.zeros(2)), r"D: shape \(2,\): must be \(1, 1\)"),
])
def test_bad_shapes_name_the_matrix(args, match):
    with pytest.raises(ParameterError, match=match):
        frequency_response(*args, [1.0])


@pytest.mark.parametrize("dt", [0.0, -0.1, float("nan"), float("inf")])
def test_bad_dt_is_rejected(dt):
    with pytest.raises(ParameterError, match=r"dt = .*: must be a sample time > 0 s"):
        frequency_response(*SYSTEMS["lead"], [1.0], dt=dt)


@settings(max_examples=40, deadline=None)
@given(st.lists(st.integers(-4, 4), min_size=9, max_size=9), st.lists(st.integers(-3, 3), min_size=6, max_size=6),
       st.floats(0.01, 100.0))
def test_property_conjugate_symmetry_and_python_control(a, bc, w):
    """For every real 3-state system: L(-j w) = conj L(j w), and python-control's value
    wherever ours is finite."""
    import control

    A = np.array(a, dtype=float).reshape(3, 3)
    B, C = np.array(bc[:3], dtype=float).reshape(3, 1), np.array(bc[3:], dtype=float).reshape(1, 3)
    D = np.array([[0.25]])
    L = frequency_response(A, B, C, D, [w, -w])
    if np.isfinite(L[0]):
        assert L[1] == pytest.approx(np.conj(L[0]), rel=1e-9, abs=1e-12)
        assert L[0] == pytest.approx(complex(control.evalfr(control.ss(A, B, C, D), 1j * w)), rel=1e-7, abs=1e-9)
    else:
        assert np.linalg.cond(1j * w * np.eye(3) - A) >= SINGULAR_COND


def test_bode_curve_and_margin_marks_come_from_the_same_response(params):
    """A sampled LQR loop broken at F_T (as in the report): at every gain crossover of the
    margins the Bode curve is at 0 dB with phase -180 deg + PM; at every phase crossover L is
    real, negative, and -1/L is the crossover's gain."""
    from engine_support import StateFeedback, dlqr_gain

    from segctrl.analysis import input_loop
    from segctrl.linearization import linearize

    form = StateFeedback(dlqr_gain(params)).linear_form()
    L = input_loop(linearize(params), form, "F_T")
    m = loop_margins(L, discrete_dt=form.dt)
    assert m.crossovers["gain"] and m.crossovers["phase"]
    for c in m.crossovers["gain"]:
        v = frequency_response(L.A, L.B, L.C, L.D, c["omega"], form.dt)
        assert abs(v) == pytest.approx(1.0, abs=1e-9)
        assert (np.degrees(np.angle(v)) + 180.0 - c["phase_margin_deg"] + 180.0) % 360.0 == pytest.approx(180.0)
    for c in m.crossovers["phase"]:
        v = frequency_response(L.A, L.B, L.C, L.D, c["omega"], form.dt)
        assert v.real < 0 and abs(v.imag) <= 1e-6 * abs(v)
        assert -1.0 / v.real == pytest.approx(c["gain"], rel=1e-6)
