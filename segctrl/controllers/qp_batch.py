r"""A dense QP solved for many right-hand sides at once: the dual active-set method, compiled.

The problem, for each run b of a batch (G and C are the same for every run)

.. math::

    \min_z\ \tfrac12 (z - z^0_b)^\top G\, (z - z^0_b) \quad\text{s.t.}\quad
    l_b \le C z \le u_b,

with G (n, n) symmetric positive definite, C (m, n), bounds of +-inf (or beyond +-1e20)
meaning none, and ``l == u`` an equality. A linear cost :math:`g^\top z` is the centre
:math:`z^0 = -G^{-1} g` (:meth:`DenseQP.center`).

*Method.* Goldfarb and Idnani's dual active-set method (Math. Programming 27, 1983) in its
range-space form: everything is written with the precomputed :math:`S = C G^{-1} C^\top`
(m, m) and :math:`M = G^{-1} C^\top` (n, m), so an iteration costs O(m q + q^2) for q
active constraints (a Cholesky factor of the active block of S, grown by one row when a
constraint is added, updated by a rank-one update when one is dropped). It starts from a
dual feasible point -- the centre with the constraints of a given starting set that bear a
multiplier of the right sign -- and adds the most violated constraint until none is violated
by more than ``tol``; every iterate is the exact minimizer on its active set, so the result
is exact to rounding, not to a solver tolerance. A start set (``active``, e.g. the previous
sample's) only saves iterations: the optimum does not depend on it.

*Statuses*: :data:`SOLVED`, :data:`MAX_ITER` (iteration limit), :data:`INFEASIBLE` (a violated
constraint that no step can satisfy: the bounds admit no point). :data:`STATUS_TEXT` names them.

The solver is compiled with numba (``cache=True``: the first use on a machine compiles it,
a few seconds, later processes load it from disk). One call solves every run of a batch in
a loop; each run's arithmetic uses only its own row, so its result does not depend on the
others (tested bitwise).

Examples
--------
>>> import numpy as np
>>> from segctrl.controllers.qp_batch import DenseQP
>>> qp = DenseQP(np.eye(2), np.eye(2))
>>> res = qp.solve(np.array([[2.0, -0.5]]), np.full((1, 2), -1.0), np.full((1, 2), 1.0))
>>> res.z.round(12).tolist(), res.status.tolist()
([[1.0, -0.5]], [0])
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from segctrl.errors import ControllerError

__all__ = ["INFEASIBLE", "MAX_ITER", "SOLVED", "STATUS_TEXT", "DenseQP", "QPResult", "matmul"]

SOLVED, MAX_ITER, INFEASIBLE = 0, 1, 2
#: Status code -> text (the fallback reason a caller counts).
STATUS_TEXT = {SOLVED: "solved", MAX_ITER: "maximum iterations reached", INFEASIBLE: "primal infeasible"}
#: A bound at or beyond this magnitude is no bound.
_NO_BOUND = 1e20


@dataclass
class QPResult:
    """Solutions of a batch of B problems.

    Attributes
    ----------
    z : ndarray of shape (B, n)
        Minimizers (undefined where status is not SOLVED).
    multipliers : ndarray of shape (B, m)
        Constraint multipliers y with :math:`G (z - z^0) + C^\top y = 0`: y_i > 0 at the upper
        bound, y_i < 0 at the lower bound, 0 for an inactive constraint.
    active : ndarray of int8 of shape (B, m)
        Active set: +1 upper bound, -1 lower bound, 0 inactive (a start set for the next solve).
    status : ndarray of int of shape (B,)
        :data:`SOLVED`, :data:`MAX_ITER` or :data:`INFEASIBLE`.
    iterations : ndarray of int of shape (B,)
        Constraints added and dropped.
    """

    z: NDArray[np.float64]
    multipliers: NDArray[np.float64]
    active: NDArray[np.int8]
    status: NDArray[np.int64]
    iterations: NDArray[np.int64]


class DenseQP:
    """The QP ``min 1/2 (z - z0)' G (z - z0)`` s.t. ``lo <= C z <= hi`` for a fixed G and C.

    Parameters
    ----------
    G : array_like of shape (n, n)
        Symmetric positive definite Hessian.
    C : array_like of shape (m, n)
        Constraint matrix.
    tol : float
        Largest constraint violation accepted at the solution (in C z's units); default 1e-9.
    max_iter : int
        Iteration limit per run (additions plus drops); default 1000.

    Attributes
    ----------
    S : ndarray of shape (m, m)
        ``C G^-1 C'``.
    M : ndarray of shape (n, m)
        ``G^-1 C'``.
    G_inv : ndarray of shape (n, n)
    """

    def __init__(self, G: ArrayLike, C: ArrayLike, *, tol: float = 1e-9, max_iter: int = 1000) -> None:
        G = np.array(G, dtype=float)
        C = np.array(C, dtype=float)
        if G.ndim != 2 or G.shape[0] != G.shape[1]:
            raise ControllerError(f"G has shape {G.shape}: expected a square (n, n) matrix")
        if C.ndim != 2 or C.shape[1] != G.shape[0]:
            raise ControllerError(f"C has shape {C.shape}: expected (m, {G.shape[0]})")
        if not (np.all(np.isfinite(G)) and np.all(np.isfinite(C))):
            raise ControllerError("G and C must be finite")
        if not (math.isfinite(tol) and tol > 0):
            raise ControllerError(f"tol = {tol!r}: must be a finite number > 0")
        if int(max_iter) < 1:
            raise ControllerError(f"max_iter = {max_iter!r}: must be >= 1")
        G = np.ascontiguousarray(0.5 * (G + G.T))
        # the factorization and products in compiled loops, not LAPACK/BLAS: their results depend on
        # the number of BLAS threads (a Dask worker runs single-threaded), so a run's numbers would too
        G_inv = np.empty_like(G)
        if not _spd_inverse(G, G_inv):
            raise ControllerError("G is not positive definite")
        self.G = G
        self.C = np.ascontiguousarray(C)
        self.G_inv = G_inv
        self.M = matmul(G_inv, np.ascontiguousarray(C.T))
        S = matmul(self.C, self.M)
        self.S = np.ascontiguousarray(0.5 * (S + S.T))
        self.tol = float(tol)
        self.max_iter = int(max_iter)

    @property
    def n(self) -> int:
        """Number of variables."""
        return int(self.G.shape[0])

    @property
    def m(self) -> int:
        """Number of constraints."""
        return int(self.C.shape[0])

    def center(self, g: ArrayLike) -> NDArray[np.float64]:
        """The unconstrained minimizer ``-G^-1 g`` of ``1/2 z' G z + g' z`` for g (B, n) -> (B, n)."""
        return -np.asarray(g, dtype=float) @ self.G_inv

    def solve(self, z0: ArrayLike, lo: ArrayLike, hi: ArrayLike, active: ArrayLike | None = None) -> QPResult:
        """Solve B problems: centres z0 (B, n), bounds lo, hi (B, m), start sets ``active`` (B, m) or None.

        ``active`` (int8, +1/-1/0 as :attr:`QPResult.active`) only seeds the working set: the
        optimum does not depend on it. A start constraint that is not bounded on its side or whose
        multiplier comes out of the wrong sign is left out.
        """
        z0 = np.ascontiguousarray(np.atleast_2d(np.asarray(z0, dtype=float)))
        B = z0.shape[0]
        lo = np.ascontiguousarray(np.broadcast_to(np.asarray(lo, dtype=float), (B, self.m)))
        hi = np.ascontiguousarray(np.broadcast_to(np.asarray(hi, dtype=float), (B, self.m)))
        if z0.shape[1] != self.n:
            raise ControllerError(f"z0 has shape {z0.shape}: expected (B, {self.n})")
        if np.any(lo > hi):
            raise ControllerError("lo > hi for some constraint: the bounds admit no point")
        act = (np.zeros((B, self.m), dtype=np.int8) if active is None else
               np.ascontiguousarray(np.broadcast_to(np.asarray(active, dtype=np.int8), (B, self.m))))
        z = np.empty((B, self.n))
        y = np.zeros((B, self.m))
        act_out = np.zeros((B, self.m), dtype=np.int8)
        status = np.zeros(B, dtype=np.int64)
        iters = np.zeros(B, dtype=np.int64)
        _solve_batch(self.C, self.M, self.S, z0, lo, hi, act, self.tol, self.max_iter, z, y, act_out, status, iters)
        return QPResult(z, y, act_out, status, iters)


def matmul(A: NDArray[np.float64], B: NDArray[np.float64]) -> NDArray[np.float64]:
    """A @ B (dense, 2-d) in a compiled loop: the same bits whatever the number of BLAS threads."""
    out = np.empty((A.shape[0], B.shape[1]))
    _matmul(np.ascontiguousarray(A, dtype=float), np.ascontiguousarray(B, dtype=float), out)
    return out


# ------------------------------------------------------------------ compiled core
@numba.njit(cache=True)
def _matmul(A: np.ndarray, B: np.ndarray, out: np.ndarray) -> None:  # pragma: no cover - compiled
    for i in range(A.shape[0]):
        for j in range(B.shape[1]):
            out[i, j] = 0.0
        for k in range(A.shape[1]):
            a = A[i, k]
            if a != 0.0:
                for j in range(B.shape[1]):
                    out[i, j] += a * B[k, j]


@numba.njit(cache=True)
def _spd_inverse(G: np.ndarray, out: np.ndarray) -> bool:  # pragma: no cover - compiled
    """out = G^-1 by a Cholesky factorization G = L L'; False if G is not positive definite."""
    n = G.shape[0]
    L = np.zeros((n, n))
    for j in range(n):
        d = G[j, j]
        for k in range(j):
            d -= L[j, k] * L[j, k]
        if not d > 0.0:
            return False
        L[j, j] = math.sqrt(d)
        for i in range(j + 1, n):
            s = G[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            L[i, j] = s / L[j, j]
    Li = np.zeros((n, n))  # L^-1, lower triangular
    for j in range(n):
        Li[j, j] = 1.0 / L[j, j]
        for i in range(j + 1, n):
            s = 0.0
            for k in range(j, i):
                s -= L[i, k] * Li[k, j]
            Li[i, j] = s / L[i, i]
    for i in range(n):  # G^-1 = Li' Li
        for j in range(i, n):
            s = 0.0
            for k in range(j, n):
                s += Li[k, i] * Li[k, j]
            out[i, j] = s
            out[j, i] = s
    return True


@numba.njit(cache=True)
def _chol_append(L: np.ndarray, q: int, b: np.ndarray, spp: float,
                 piv_tol: float) -> tuple[bool, float]:  # pragma: no cover - compiled
    """Grow the factor L (q, q) of S_WW by the column b (q,) and diagonal spp; False if dependent.

    Leaves L^-1 b in L[q, :q] (written even when False) and returns kappa = spp - |L^-1 b|^2.
    """
    for i in range(q):
        s = b[i]
        for k in range(i):
            s -= L[i, k] * L[q, k]
        L[q, i] = s / L[i, i]
    kappa = spp
    for k in range(q):
        kappa -= L[q, k] * L[q, k]
    if kappa <= piv_tol * max(spp, 1e-300):
        return False, kappa
    L[q, q] = math.sqrt(kappa)
    return True, kappa


@numba.njit(cache=True)
def _solve_l(L: np.ndarray, q: int, b: np.ndarray, out: np.ndarray) -> None:  # pragma: no cover
    """out = (L L')^-1 b for the leading (q, q) factor."""
    for i in range(q):
        s = b[i]
        for k in range(i):
            s -= L[i, k] * out[k]
        out[i] = s / L[i, i]
    for i in range(q - 1, -1, -1):
        s = out[i]
        for k in range(i + 1, q):
            s -= L[k, i] * out[k]
        out[i] = s / L[i, i]


@numba.njit(cache=True)
def _chol_delete(L: np.ndarray, q: int, j: int, x: np.ndarray) -> None:  # pragma: no cover
    """Remove row and column j from the factor L (q, q) of S_WW (a rank-one update of the trailing block)."""
    n2 = q - j - 1
    for i in range(n2):
        x[i] = L[j + 1 + i, j]
    for k in range(n2):
        a = L[j + 1 + k, j + 1 + k]
        r = math.hypot(a, x[k])
        c = r / a
        s = x[k] / a
        L[j + 1 + k, j + 1 + k] = r
        for i in range(k + 1, n2):
            L[j + 1 + i, j + 1 + k] = (L[j + 1 + i, j + 1 + k] + s * x[i]) / c
            x[i] = c * x[i] - s * L[j + 1 + i, j + 1 + k]
    # move rows below j up and columns right of j left
    for i in range(j, q - 1):
        for k in range(j):
            L[i, k] = L[i + 1, k]
        for k in range(j, i + 1):
            L[i, k] = L[i + 1, k + 1]
    for k in range(q):
        L[q - 1, k] = 0.0


@numba.njit(cache=True)
def solve_one(C: np.ndarray, M: np.ndarray, S: np.ndarray, z0: np.ndarray, lo: np.ndarray, hi: np.ndarray,
               act: np.ndarray, tol: float, max_iter: int, z: np.ndarray, y: np.ndarray,
               act_out: np.ndarray) -> tuple[int, int]:  # pragma: no cover - compiled
    m, n = C.shape
    qmax = min(m, n) + 1
    v0 = np.empty(m)
    for i in range(m):
        s = 0.0
        for k in range(n):
            s += C[i, k] * z0[k]
        v0[i] = s
    W = np.empty(qmax, dtype=np.int64)
    sg = np.empty(qmax)
    mu = np.zeros(qmax)
    L = np.zeros((qmax, qmax))
    b = np.empty(qmax)
    r = np.empty(qmax)
    work = np.empty(qmax)
    in_w = np.zeros(m, dtype=np.bool_)
    v = np.empty(m)
    piv_tol = 1e-12
    # ---- start set: its constraints that are independent, then the multipliers, dropping wrong signs
    # (the counters and indices passed to the helpers start as int(...), which numba types int64: from a
    # literal int it would first compile each helper for the literal, then again for int64)
    q = int(0)  # noqa: UP018, RUF046 (numba: int64)
    for i in range(m):
        sgi = float(act[i])
        if sgi == 0.0 or q >= qmax - 1:
            continue
        bound = hi[i] if sgi > 0 else lo[i]
        if not abs(bound) < _NO_BOUND:
            continue
        for k in range(q):
            b[k] = sg[k] * sgi * S[W[k], i]
        ok, _ = _chol_append(L, q, b, S[i, i], piv_tol)
        if ok:
            W[q] = i
            sg[q] = sgi
            in_w[i] = True
            q += 1
        else:
            for k in range(q + 1):
                L[q, k] = 0.0
    while q > 0:
        for k in range(q):
            i = W[k]
            b[k] = sg[k] * v0[i] - (hi[i] if sg[k] > 0 else -lo[i])
        _solve_l(L, q, b, mu)
        worst, jw = 0.0, int(-1)  # noqa: UP018, RUF046 (numba: int64)
        for k in range(q):
            if mu[k] < worst:
                worst, jw = mu[k], k
        if jw < 0:
            break
        in_w[W[jw]] = False
        _chol_delete(L, q, jw, work)
        for k in range(jw, q - 1):
            W[k] = W[k + 1]
            sg[k] = sg[k + 1]
        q -= 1
    for k in range(q, qmax):
        mu[k] = 0.0
    it = 0
    status = 0
    while True:
        # constraint values at the current iterate, the most violated inactive constraint
        for i in range(m):
            s = v0[i]
            for k in range(q):
                s -= S[i, W[k]] * sg[k] * mu[k]
            v[i] = s
        p, sp, viol = -1, 0.0, tol
        for i in range(m):
            if in_w[i]:
                continue
            if hi[i] < _NO_BOUND and v[i] - hi[i] > viol:
                p, sp, viol = i, 1.0, v[i] - hi[i]
            if lo[i] > -_NO_BOUND and lo[i] - v[i] > viol:
                p, sp, viol = i, -1.0, lo[i] - v[i]
        if p < 0:
            break
        if it >= max_iter:
            status = 1
            break
        mu_p = 0.0
        while True:
            it += 1
            for k in range(q):
                b[k] = sg[k] * sp * S[W[k], p]
            # with n constraints active any further one is dependent (and the factor has no room for it)
            dependent = not _chol_append(L, q, b, S[p, p], piv_tol)[0] or q >= n
            kappa = S[p, p]
            for k in range(q):
                kappa -= L[q, k] * L[q, k]
            # r = S_WW^-1 b from the forward solve already in L[q, :q]
            for k in range(q):
                work[k] = L[q, k]
            for i in range(q - 1, -1, -1):
                s = work[i]
                for k in range(i + 1, q):
                    s -= L[k, i] * r[k]
                r[i] = s / L[i, i]
            t2 = viol / kappa if not dependent else math.inf
            t1, jd = math.inf, int(-1)  # noqa: UP018, RUF046 (numba: int64)
            for k in range(q):
                if r[k] > 0.0:
                    ratio = mu[k] / r[k]
                    if ratio < t1:
                        t1, jd = ratio, k
            if t2 == math.inf and t1 == math.inf:
                status = 2
                break
            t = min(t1, t2)
            for k in range(q):
                mu[k] -= t * r[k]
            mu_p += t
            if t2 <= t1:  # full step: p joins the working set (its factor row is already in L[q])
                W[q] = p
                sg[q] = sp
                mu[q] = mu_p
                in_w[p] = True
                q += 1
                break
            # partial step: constraint jd's multiplier reached zero, drop it and try p again
            for k in range(q + 1):
                L[q, k] = 0.0
            viol -= t * kappa
            in_w[W[jd]] = False
            _chol_delete(L, q, jd, work)
            for k in range(jd, q - 1):
                W[k] = W[k + 1]
                sg[k] = sg[k + 1]
                mu[k] = mu[k + 1]
            q -= 1
            mu[q] = 0.0
            if it >= max_iter:
                status = 1
                break
        if status != 0:
            break
    for k in range(n):
        s = z0[k]
        for j in range(q):
            s -= M[k, W[j]] * sg[j] * mu[j]
        z[k] = s
    for i in range(m):
        y[i] = 0.0
        act_out[i] = 0
    for j in range(q):
        y[W[j]] = sg[j] * mu[j]
        act_out[W[j]] = 1 if sg[j] > 0 else -1
    return status, it


@numba.njit(cache=True)
def _solve_batch(C: np.ndarray, M: np.ndarray, S: np.ndarray, Z0: np.ndarray, LO: np.ndarray, HI: np.ndarray,
                 ACT: np.ndarray, tol: float, max_iter: int, Z: np.ndarray, Y: np.ndarray, ACT_OUT: np.ndarray,
                 ST: np.ndarray, IT: np.ndarray) -> None:  # pragma: no cover - compiled
    for b in range(Z0.shape[0]):
        st, it = solve_one(C, M, S, Z0[b], LO[b], HI[b], ACT[b], tol, max_iter, Z[b], Y[b], ACT_OUT[b])
        ST[b] = st
        IT[b] = it
