import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from segctrl.errors import ParameterError
from segctrl.linearization import (
    REPORT_ERRATA,
    LinearModel,
    errata_table,
    linearize,
    report_printed_matrices,
    upright_closed_form,
)
from segctrl.params import TransporterParams
from segctrl.plant import IdealPlant


def test_ad_equals_closed_form_defaults(params):
    lin, cf = linearize(params), upright_closed_form(params)
    np.testing.assert_allclose(lin.A, cf.A, rtol=0, atol=1e-12)
    np.testing.assert_allclose(lin.B, cf.B, rtol=0, atol=1e-12)
    assert lin.state_names == ("x", "x_dot", "theta", "theta_dot")
    assert lin.input_names == ("F_T", "beta")
    np.testing.assert_allclose(np.sort(lin.poles().real), [-3.49875, 0, 0, 3.49875], atol=1e-5)


@settings(max_examples=40, deadline=None)
@given(
    st.floats(5, 200), st.floats(20, 150), st.floats(1e-3, 1.0), st.floats(0.5, 60),
    st.floats(0.05, 0.5), st.floats(1.0, 25.0), st.floats(0.2, 2.0),
)
def test_ad_equals_closed_form_random(M, Mu, Iw, Ig, R, g, L):
    p = TransporterParams(M, Mu, Iw, Ig, R, g, L)
    lin, cf = linearize(p), upright_closed_form(p)
    scale = max(1.0, np.abs(cf.A).max(), np.abs(cf.B).max())
    np.testing.assert_allclose(lin.A, cf.A, rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(lin.B, cf.B, rtol=0, atol=1e-12 * scale)


def test_jacobian_matches_finite_differences_off_equilibrium(params):
    s0 = np.array([0.2, 1.0, 0.3, -0.4])
    u0 = np.array([50.0, 0.05])
    lin = linearize(params, s0, u0)
    plant = IdealPlant(params)
    h = 1e-6
    for j in range(4):
        e = np.zeros(4)
        e[j] = h
        fd = (plant.dynamics(0, s0 + e, u0) - plant.dynamics(0, s0 - e, u0)) / (2 * h)
        np.testing.assert_allclose(lin.A[:, j], fd, rtol=1e-6, atol=1e-7)
    for j, hj in enumerate((1e-3, 1e-6)):
        e = np.zeros(2)
        e[j] = hj
        fd = (plant.dynamics(0, s0, u0 + e) - plant.dynamics(0, s0, u0 - e)) / (2 * hj)
        np.testing.assert_allclose(lin.B[:, j], fd, rtol=1e-6, atol=1e-9)


def test_report_printed_matrix_errata_are_exactly_three_sign_flips(params):
    rows = errata_table(params)
    assert {(r["matrix"], r["row"], r["col"]) for r in rows} == {("A", 1, 2), ("B", 1, 1), ("B", 3, 1)}
    for r in rows:
        assert r["printed"] == pytest.approx(-r["correct"])
    assert len(REPORT_ERRATA) == 3
    Ap, Bp = report_printed_matrices(params)
    lin = linearize(params)
    # the printed entries that are right
    assert Ap[3, 2] == pytest.approx(lin.A[3, 2])
    assert Bp[1, 0] == pytest.approx(lin.B[1, 0]) and Bp[3, 0] == pytest.approx(lin.B[3, 0])


def test_beta_column_equals_theta_column(params):
    lin = linearize(params)
    np.testing.assert_allclose(lin.B[:, 1], lin.A[:, 2])


def test_statespace_and_discretization(params):
    import control

    lin = linearize(params)
    sys = lin.to_statespace()
    np.testing.assert_allclose(sys.A, lin.A)
    d = lin.discretize(0.01)
    ref = control.c2d(sys, 0.01, "zoh")
    np.testing.assert_allclose(d.A, ref.A, atol=1e-12)
    np.testing.assert_allclose(d.B, ref.B, atol=1e-12)
    assert d.dt == 0.01 and d.is_discrete
    with pytest.raises(ParameterError):
        d.discretize(0.01)


def test_selection_and_validation(params):
    lin = linearize(params)
    assert lin.select_inputs("F_T").B.shape == (4, 1)
    imu = lin.with_outputs("theta+theta_dot")
    assert imu.C.shape == (2, 4) and imu.output_names == ("theta", "theta_dot")
    with pytest.raises(ParameterError, match="did you mean 'theta'"):
        lin.with_outputs("thetta")
    with pytest.raises(ParameterError, match="square"):
        LinearModel(np.zeros((2, 3)), np.zeros((2, 1)))
    generic = LinearModel([[0, 1], [0, 0]], [[0], [1]])
    assert generic.state_names == ("x0", "x1") and generic.C.shape == (2, 2)
