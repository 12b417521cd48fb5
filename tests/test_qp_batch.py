"""The compiled dual active-set QP solver: KKT conditions and OSQP on random feasible problems."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from segctrl.controllers.qp_batch import INFEASIBLE, MAX_ITER, SOLVED, DenseQP, matmul
from segctrl.errors import ControllerError

pytest.importorskip("numba")


def _problem(seed: int, n: int, m: int, batch: int = 3):
    """A random strictly convex QP with a known feasible point; some bounds infinite, some equalities."""
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(n, n))
    G = A @ A.T + 0.05 * np.eye(n)
    C = rng.normal(size=(m, n))
    z_feas = rng.normal(size=(batch, n))
    c = z_feas @ C.T
    lo = c - rng.uniform(0.0, 1.0, size=(batch, m))
    hi = c + rng.uniform(0.0, 1.0, size=(batch, m))
    lo[rng.random((batch, m)) < 0.2] = -np.inf
    hi[rng.random((batch, m)) < 0.2] = np.inf
    eq = rng.random((batch, m)) < 0.1
    lo[eq] = hi[eq] = c[eq]
    z0 = 3.0 * rng.normal(size=(batch, n))
    return G, C, z0, lo, hi


def _osqp(G, C, z0, lo, hi):
    osqp = pytest.importorskip("osqp")
    import scipy.sparse as sp

    s = osqp.OSQP()
    s.setup(sp.csc_matrix(np.triu(G)), -G @ z0, sp.csc_matrix(C), np.where(np.isfinite(lo), lo, -1e30),
            np.where(np.isfinite(hi), hi, 1e30), eps_abs=1e-11, eps_rel=1e-11, polishing=True, verbose=False,
            max_iter=200000)
    res = s.solve(raise_error=False)
    return res.x


@settings(max_examples=60, deadline=None, derandomize=True)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(1, 10), m=st.integers(1, 24))
def test_kkt_conditions_hold_and_osqp_agrees(seed, n, m):
    G, C, z0, lo, hi = _problem(seed, n, m)
    res = DenseQP(G, C).solve(z0, lo, hi)
    assert (res.status == SOLVED).all()
    for b in range(z0.shape[0]):
        z, y = res.z[b], res.multipliers[b]
        v = C @ z
        scale = 1.0 + np.abs(v).max()
        # primal feasibility, stationarity G (z - z0) + C' y = 0
        assert np.all(v <= hi[b] + 1e-8 * scale) and np.all(v >= lo[b] - 1e-8 * scale)
        np.testing.assert_allclose(G @ (z - z0[b]) + C.T @ y, 0.0, atol=1e-8 * (1.0 + np.abs(G @ z0[b]).max()))
        # complementarity and dual sign: y > 0 only at the upper bound, y < 0 only at the lower one
        up, down = y > 0, y < 0
        np.testing.assert_allclose(v[up], hi[b][up], atol=1e-8 * scale)
        np.testing.assert_allclose(v[down], lo[b][down], atol=1e-8 * scale)
        assert np.array_equal(res.active[b] != 0, (up | down) | ((res.active[b] != 0) & (y == 0)))
        # the unique minimizer: OSQP solved tightly finds the same point
        np.testing.assert_allclose(z, _osqp(G, C, z0[b], lo[b], hi[b]), atol=1e-6 * (1.0 + np.abs(z).max()))


@settings(max_examples=25, deadline=None, derandomize=True)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(1, 8), m=st.integers(1, 16))
def test_start_set_changes_the_path_not_the_optimum(seed, n, m):
    G, C, z0, lo, hi = _problem(seed, n, m)
    qp = DenseQP(G, C)
    cold = qp.solve(z0, lo, hi)
    rng = np.random.default_rng(seed + 1)
    start = rng.choice(np.array([-1, 0, 1], dtype=np.int8), size=lo.shape)  # any start set, even a bad one
    warm = qp.solve(z0, lo, hi, start)
    assert (warm.status == SOLVED).all()
    np.testing.assert_allclose(warm.z, cold.z, atol=1e-8 * (1.0 + np.abs(cold.z).max()))
    # the optimum's own active set as the start: nothing left to add or drop
    again = qp.solve(z0, lo, hi, cold.active)
    assert (again.iterations == 0).all()
    np.testing.assert_allclose(again.z, cold.z, atol=1e-9 * (1.0 + np.abs(cold.z).max()))


def test_a_run_does_not_depend_on_its_batch():
    G, C, z0, lo, hi = _problem(5, 9, 20, batch=6)
    qp = DenseQP(G, C)
    full = qp.solve(z0, lo, hi)
    for b in range(6):
        one = qp.solve(z0[b:b + 1], lo[b:b + 1], hi[b:b + 1])
        assert np.array_equal(one.z[0], full.z[b]) and np.array_equal(one.active[0], full.active[b])


def test_infeasible_bounds_and_iteration_limit():
    # x <= 0 from the first row, x >= 1 from the second: no point
    qp = DenseQP(np.eye(1), np.array([[1.0], [1.0]]))
    res = qp.solve(np.array([[0.5]]), np.array([[-np.inf, 1.0]]), np.array([[0.0, np.inf]]))
    assert res.status.tolist() == [INFEASIBLE]
    # a box whose six upper bounds are all active at the optimum: six additions at least
    G = _problem(3, 6, 1)[0]
    z0, lo, hi = np.full((1, 6), 5.0), np.full((1, 6), -1.0), np.zeros((1, 6))
    assert DenseQP(G, np.eye(6), max_iter=1).solve(z0, lo, hi).status.tolist() == [MAX_ITER]
    full = DenseQP(G, np.eye(6)).solve(z0, lo, hi)
    assert full.status.tolist() == [SOLVED] and full.iterations[0] >= 6


def test_bad_input_is_refused_naming_it():
    with pytest.raises(ControllerError, match="positive definite"):
        DenseQP(-np.eye(2), np.eye(2))
    with pytest.raises(ControllerError, match="C has shape"):
        DenseQP(np.eye(2), np.eye(3))
    with pytest.raises(ControllerError, match="lo > hi"):
        DenseQP(np.eye(2), np.eye(2)).solve(np.zeros((1, 2)), np.ones((1, 2)), np.zeros((1, 2)))
    with pytest.raises(ControllerError, match="z0 has shape"):
        DenseQP(np.eye(2), np.eye(2)).solve(np.zeros((1, 3)), np.zeros((1, 2)), np.ones((1, 2)))


def test_center_and_compiled_products():
    rng = np.random.default_rng(0)
    A, B = rng.normal(size=(7, 5)), rng.normal(size=(5, 3))
    np.testing.assert_allclose(matmul(A, B), A @ B, atol=1e-13)
    G = A.T @ A + np.eye(5)
    qp = DenseQP(G, np.eye(5))
    np.testing.assert_allclose(qp.G_inv, np.linalg.inv(G), atol=1e-12)
    g = rng.normal(size=(2, 5))
    np.testing.assert_allclose(qp.center(g), -np.linalg.solve(G, g.T).T, atol=1e-12)


def test_more_active_constraints_than_variables():
    # a box on 3 variables plus rows that repeat and combine its bounds: at the corner optimum more
    # constraints are active than there are variables; the method keeps an independent set of them
    C = np.vstack([np.eye(3), np.eye(3), np.ones((1, 3)), np.array([[1.0, -1.0, 0.0]])])
    lo = np.array([[-1.0] * 6 + [-3.0, -2.0]])
    hi = np.array([[1.0] * 6 + [3.0, 0.0]])
    res = DenseQP(np.diag([1.0, 2.0, 3.0]), C).solve(np.array([[5.0, 5.0, 5.0]]), lo, hi)
    assert res.status.tolist() == [SOLVED]
    np.testing.assert_allclose(res.z[0], [1.0, 1.0, 1.0], atol=1e-12)
    assert int(np.count_nonzero(res.active[0])) <= 3
