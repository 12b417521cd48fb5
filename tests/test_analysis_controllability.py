"""Controllability / observability: textbook cases, the transporter, python-control ranks."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from segctrl.analysis import controllability, observability
from segctrl.analysis.ctrb_obsv import finite_gramian
from segctrl.errors import ParameterError
from segctrl.linearization import LinearModel, linearize


def test_double_integrator_textbook():
    A = [[0, 1], [0, 0]]
    assert controllability((A, [[0], [1]])).controllable  # force input
    r = controllability(LinearModel(A, [[1], [0]], state_names=("q", "v")))  # "velocity" input
    assert r.rank == 1 and not r.controllable and not r.stabilizable
    (mode,) = r.uncontrollable_modes
    assert mode["re"] == 0 and mode["im"] == 0 and mode["kind"] == "marginal"
    assert mode["direction"] == pytest.approx({"q": 0.0, "v": 1.0})  # w' B = 0: v is never moved
    assert observability((A, [[0], [1]], [[1, 0]])).observable
    o = observability((A, [[0], [1]], [[0, 1]]))
    assert o.rank == 1 and not o.detectable and o.unobservable_modes[0]["direction"]["x0"] == pytest.approx(1.0)


@pytest.mark.parametrize(("a_hidden", "stabilizable"), [(2.0, False), (-1.0, True)])
def test_uncontrollable_mode_stabilizability(a_hidden, stabilizable):
    A = np.diag([0.5, a_hidden])
    r = controllability((A, [[1.0], [0.0]]))
    assert r.rank == 1 and r.stabilizable is stabilizable
    assert r.uncontrollable_modes[0]["re"] == pytest.approx(a_hidden)
    pbh = {p["re"]: p["full_rank"] for p in r.pbh}
    assert pbh == {0.5: True, a_hidden: False}
    o = observability((A, [[1.0], [0.0]], [[1.0, 0.0]]))
    assert o.detectable is stabilizable


def test_transporter_input_sets(params):
    import control

    lin = linearize(params)
    res = {s: controllability(lin, s) for s in ("F_T", "beta", "F_T+beta")}
    for s, r in res.items():
        assert r.rank == np.linalg.matrix_rank(control.ctrb(lin.A, lin.select_inputs(s).B))
    assert res["F_T"].controllable and res["F_T+beta"].controllable
    b = res["beta"]
    assert b.rank == 2 and not b.controllable and not b.stabilizable
    # hand derivation: B[:, beta] = A[:, theta], so with beta alone
    #   x'' = a (theta+beta), theta'' = c (theta+beta)  ->  c x_dot - a theta_dot is conserved
    a, c = lin.A[1, 2], lin.A[3, 2]
    assert np.allclose(lin.B[:, 1], lin.A[:, 2])
    w = np.array([0, c, 0, -a]) / math.hypot(a, c)
    assert [(m["re"], m["im"]) for m in b.uncontrollable_modes] == [(0.0, 0.0), (0.0, 0.0)]
    for m in b.uncontrollable_modes:
        assert [m["direction"][n] for n in lin.state_names] == pytest.approx(w, abs=1e-9)
        assert m["kind"] == "marginal" and m["jordan_block"]
    assert [(round(p["re"], 4), p["full_rank"]) for p in b.pbh] == [(-3.4988, True), (0.0, False), (3.4988, True)]
    d = b.to_dict()
    assert d["rank"] == 2 and d["controllable"] is False and d["stabilizable"] is False
    assert "uncontrollable mode +0" in str(b)
    # the Gramian sees the same: singular with beta alone, finite with F_T
    assert math.isinf(d["gramian"]["condition_number"])
    assert math.isfinite(res["F_T"].gramian["condition_number"])


@pytest.mark.parametrize(("sensors", "rank"), [("theta", 2), ("theta+theta_dot", 2), ("x", 4), ("x+theta", 4),
                                               ("x+theta+theta_dot", 4)])
def test_transporter_sensor_sets(params, sensors, rank):
    import control

    lin = linearize(params)
    o = observability(lin, sensors)
    assert o.rank == rank == np.linalg.matrix_rank(control.obsv(lin.A, lin.with_outputs(sensors).C))
    assert o.observable is (rank == 4) and o.detectable is (rank == 4)
    if rank == 2:  # an IMU cannot see where the base is or how fast it rolls: x, x_dot unobservable
        for m in o.unobservable_modes:
            assert m["re"] == 0 and m["direction"] == pytest.approx({"x": 1, "x_dot": 0, "theta": 0, "theta_dot": 0})
        basis = np.array([[v[n] for n in lin.state_names] for v in o.to_dict()["unobservable_subspace"]])
        assert np.allclose(basis[:, 2:], 0, atol=1e-12)  # span{x, x_dot}


def test_user_c_matrix_and_discrete(params):
    lin = linearize(params)
    o = observability(lin, np.array([[1.0, 0, 1.0, 0]]))  # x + theta on one channel
    assert o.observable
    dl = lin.discretize(0.01)
    assert controllability(dl, "F_T").controllable and controllability(dl, "beta").rank == 2
    assert not controllability(dl, "beta").stabilizable


def test_finite_gramian_against_quadrature_and_lyapunov(params):
    from scipy.integrate import quad_vec
    from scipy.linalg import expm, solve_continuous_lyapunov

    lin = linearize(params).select_inputs("F_T")
    W = finite_gramian(lin.A, lin.B, 1.0)
    ref = quad_vec(lambda t: expm(lin.A * t) @ lin.B @ lin.B.T @ expm(lin.A.T * t), 0, 1.0, epsabs=1e-14)[0]
    assert np.allclose(W, ref, rtol=1e-8, atol=1e-14)
    A = np.array([[-1.0, 2.0], [0.0, -3.0]])
    B = np.array([[1.0], [1.0]])
    assert np.allclose(finite_gramian(A, B, 40.0), solve_continuous_lyapunov(A, -B @ B.T), atol=1e-12)
    Ad = expm(A * 0.1)
    Wd = finite_gramian(Ad, B, 0.3, dt=0.1)
    assert np.allclose(Wd, B @ B.T + Ad @ B @ B.T @ Ad.T + Ad @ Ad @ B @ B.T @ Ad.T @ Ad.T)


def test_bad_inputs_are_named(params):
    lin = linearize(params)
    with pytest.raises(ParameterError, match="beat"):
        controllability(lin, "beat")
    with pytest.raises(ParameterError, match="horizon"):
        controllability(lin, "F_T", horizon=-1)
    with pytest.raises(ParameterError, match="horizon = nan"):
        observability(lin, "theta", horizon=float("nan"))
    with pytest.raises(ParameterError, match="columns"):
        observability(lin, np.ones((1, 3)))


@settings(max_examples=30, deadline=None)
@given(st.integers(1, 3), st.integers(0, 2**31 - 1))
def test_kalman_decomposition_recovers_hidden_part(nc, seed):
    """Build T^-1 [[Ac, A12], [0, Au]] T with (Ac, Bc) controllable: rank nc, hidden eig(Au)."""
    rng = np.random.default_rng(seed)
    nu = 4 - nc
    Ac = rng.normal(size=(nc, nc))
    Bc = rng.normal(size=(nc, 1))
    Au = np.diag(rng.uniform(-3, 3, nu)) + np.triu(rng.normal(size=(nu, nu)), 1)
    top = np.hstack((Ac, rng.normal(size=(nc, nu))))
    Abar = np.vstack((top, np.hstack((np.zeros((nu, nc)), Au))))
    Bbar = np.vstack((Bc, np.zeros((nu, 1))))
    T, _ = np.linalg.qr(rng.normal(size=(4, 4)))
    A, B = T @ Abar @ T.T, T @ Bbar
    import control

    if np.linalg.svd(control.ctrb(Ac, Bc), compute_uv=False)[-1] < 1e-3:
        return  # nearly uncontrollable draw: the rank is then a matter of tolerance
    r = controllability((A, B))
    assert r.rank == nc
    hidden = np.sort([m["re"] for m in r.uncontrollable_modes])
    assert np.allclose(hidden, np.sort(np.diag(Au)), atol=1e-6)
    assert r.stabilizable is bool(np.all(np.diag(Au) < 0))
    for m in r.uncontrollable_modes:  # w' B = 0 and w' A = lambda w'
        w = np.array(list(m["direction"].values()))
        assert abs(w @ B).max() < 1e-9


def test_an_exactly_rank_one_kalman_matrix_is_rank_one():
    """A random 4-state system with one controllable mode (hypothesis found it): with OpenBLAS's
    Haswell kernels the computed Kalman matrix keeps a rounding singular value of 9.5e-16, just
    above numpy's matrix_rank rule (9.2e-16; below it with the SkylakeX kernels); the rank
    tolerance allows for the n - 1 products that form the matrix."""
    rng = np.random.default_rng(52)
    Ac, Bc = rng.normal(size=(1, 1)), rng.normal(size=(1, 1))
    Au = np.diag(rng.uniform(-3, 3, 3)) + np.triu(rng.normal(size=(3, 3)), 1)
    Abar = np.vstack((np.hstack((Ac, rng.normal(size=(1, 3)))), np.hstack((np.zeros((3, 1)), Au))))
    T, _ = np.linalg.qr(rng.normal(size=(4, 4)))
    r = controllability((T @ Abar @ T.T, T @ np.vstack((Bc, np.zeros((3, 1))))))
    assert r.rank == 1
    assert np.allclose(np.sort([m["re"] for m in r.uncontrollable_modes]), np.sort(np.diag(Au)), atol=1e-9)
