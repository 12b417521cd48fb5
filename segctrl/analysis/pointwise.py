r"""The transfer :math:`C (sI - A)^{-1} B + d` of a SISO realization at many complex points.

This is the one evaluation behind :func:`segctrl.analysis.margins.frequency_response`,
the margins and the Nyquist count. Its definition (the reference, :func:`transfer_lu`):

* at each point, solve with the LU of :math:`sI - A` and take the 1-norm condition number
  :math:`\kappa_1(sI - A) = \|sI - A\|_1 \|(sI - A)^{-1}\|_1` from the inverse;
* where :math:`\kappa_1 \ge` :data:`BALANCE_COND` (1e8: rounding error bound above 1e-8), the
  point is evaluated again on the balanced realization (:func:`segctrl.analysis.reduction.balance`,
  a diagonal similarity by powers of two: the same transfer, exactly);
* the value is NaN where that one's :math:`\kappa_1` too reaches :data:`SINGULAR_COND`
  (1e14: a pole on the axis, within rounding).

:class:`TransferEvaluator` gives the same values (to rounding) and the same NaN points in
O(n^2) per point instead of O(n^3): the balanced realization is reduced once to complex Schur
form :math:`A_b = Z T Z^H` (T upper triangular, Z unitary), so each point is one
triangular solve :math:`(sI - T) x = Z^H B_b`, vectorized over the points (one
matrix-vector product per row). Whether a point can be near singular is screened with a
rigorous upper bound of :math:`\kappa_1(sI - A_b)`,
:math:`\|sI - A_b\|_1 \, n \, \|\mathcal{M}(sI - T)^{-1}\|_1` (:math:`\mathcal{M}`: the
comparison matrix, :math:`|U^{-1}| \le \mathcal{M}(U)^{-1}` for triangular U; Higham,
*Accuracy and Stability of Numerical Algorithms*, 2nd ed., Thm. 8.12; :math:`\|Z\|_1 \le \sqrt n`),
one more triangular solve. A point whose bound stays below half of SINGULAR_COND is finite in
the definition too (its balanced :math:`\kappa_1` is below SINGULAR_COND); the few others
(near a pole on the axis) are evaluated by the definition itself, :func:`transfer_lu`.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from segctrl.analysis.reduction import balance

__all__ = ["BALANCE_COND", "SINGULAR_COND", "TransferEvaluator", "transfer_lu"]

#: A point where the 1-norm condition number of (s I - A) reaches this is treated as singular
#: (a pole on the axis, within rounding).
SINGULAR_COND = 1e14
#: Where cond(s I - A) reaches this (error bound cond * eps > 1e-8), the balanced realization is used.
BALANCE_COND = 1e8
#: Points screened by the bound are finite if it is below SINGULAR_COND times this (a margin
#: far above the bound's own rounding, a few n eps relative).
_SCREEN_MARGIN = 0.5
#: Points per vectorized batch: small enough that the products stay on one BLAS thread (a
#: multithreaded BLAS spends far longer starting its threads than computing products this small).
_CHUNK = 256
#: Most bytes of one block of (s I - A) matrices in the definition's solve (:func:`transfer_lu`);
#: a few such arrays are held at once.
_BLOCK_BYTES = 64 * 1024**2
#: Up to this many points are solved one by one (LAPACK), more as a vectorized batch.
_ONE_BY_ONE = 4


def _invert_rows(M: NDArray[np.complex128], out: NDArray[np.complex128], fine: NDArray[np.bool_],
                 lo: int, hi: int) -> None:
    """``out[lo:hi] = inv(M[lo:hi])``; a row whose LU breaks down (exactly singular) is marked
    False in ``fine``, found by halving the block (a few inversions per singular point)."""
    try:
        out[lo:hi] = np.linalg.inv(M[lo:hi])
    except np.linalg.LinAlgError:
        if hi - lo == 1:
            fine[lo] = False
            return
        mid = (lo + hi) // 2
        _invert_rows(M, out, fine, lo, mid)
        _invert_rows(M, out, fine, mid, hi)


def _solve_points(A: NDArray[np.float64], B: NDArray[np.float64], C: NDArray[np.float64], d: complex,
                  s: NDArray[np.complex128]) -> tuple[NDArray[np.complex128], NDArray[np.float64]]:
    """``C (s I - A)^-1 B + d`` at complex points s, and cond(s I - A) there (NaN where >= SINGULAR_COND)."""
    n = A.shape[0]
    M = s[:, None, None] * np.eye(n) - A
    vals = np.full(s.shape, complex(np.nan, np.nan))
    cond = np.full(s.shape, np.inf)
    if not len(s):
        return vals, cond
    # the 1-norm condition number from the inverse (an LU per point, several times cheaper
    # than the SVD of the 2-norm one, and the inverse gives the solution too); a point
    # where the LU breaks down is singular
    Minv = np.empty_like(M)
    fine = np.ones(s.shape, dtype=bool)
    with np.errstate(all="ignore"):
        _invert_rows(M, Minv, fine, 0, len(s))
        c1 = np.abs(M).sum(axis=1).max(axis=1) * np.abs(Minv).sum(axis=1).max(axis=1)
    cond[fine] = c1[fine]
    cond[~np.isfinite(cond)] = np.inf
    ok = cond < SINGULAR_COND
    if np.any(ok):
        vals[ok] = (C @ (Minv[ok] @ B.astype(complex)))[:, 0, 0] + d
    return vals, cond


def transfer_lu(A: NDArray[np.float64], B: NDArray[np.float64], C: NDArray[np.float64], d: complex,
                s: NDArray[np.complex128], balanced: tuple[NDArray[np.float64], ...] | None = None
                ) -> NDArray[np.complex128]:
    """The definition (module docstring): an LU and the inverse per point, O(n^3) each.

    ``A`` (n, n), ``B`` (n, 1), ``C`` (1, n), n >= 1; ``s`` flat; ``balanced``: the
    balanced ``(A, B, C)`` if already at hand.
    """
    vals, cond = _in_blocks(A, B, C, d, s)
    poor = cond >= BALANCE_COND
    if np.any(poor):
        Ab, Bb, Cb = balanced if balanced is not None else balance(A, B, C)[:3]
        vals[poor] = _in_blocks(Ab, Bb, Cb, d, s[poor])[0]
    return vals


def _in_blocks(A: NDArray[np.float64], B: NDArray[np.float64], C: NDArray[np.float64], d: complex,
               s: NDArray[np.complex128]) -> tuple[NDArray[np.complex128], NDArray[np.float64]]:
    """:func:`_solve_points` over blocks of points holding at most :data:`_BLOCK_BYTES` of matrices
    each (a point's values do not depend on its block): a large loop (a long analysed delay)
    needs n^2 complex numbers per point, a few GB over a frequency grid at once."""
    n = A.shape[0]
    per = max(1, int(_BLOCK_BYTES // (16 * n * n)))
    if s.size <= per:
        return _solve_points(A, B, C, d, s)
    vals = np.empty(s.shape, dtype=complex)
    cond = np.empty(s.shape)
    for lo in range(0, s.size, per):
        vals[lo:lo + per], cond[lo:lo + per] = _solve_points(A, B, C, d, s[lo:lo + per])
    return vals, cond


class TransferEvaluator:
    """``C (s I - A)^-1 B + d`` of one SISO realization, prepared once for many points.

    Parameters
    ----------
    A, B, C : ndarray of shapes (n, n), (n, 1), (1, n), n >= 1
        The realization (checked by the caller).
    d : float
        The feedthrough.

    Notes
    -----
    Calling the evaluator with complex points s (any shape) returns the transfer there, NaN
    where singular; the module docstring gives the method and why it equals
    :func:`transfer_lu` (to rounding, with the same NaN points).
    """

    def __init__(self, A: NDArray[np.float64], B: NDArray[np.float64], C: NDArray[np.float64], d: float) -> None:
        from scipy.linalg import schur

        self.A, self.B, self.C, self.d = A, B, C, d
        Ab, Bb, Cb, _ = balance(A, B, C)
        self._balanced = (Ab, Bb, Cb)
        T, Z = schur(Ab, output="complex")
        self._T = T
        self._diag = np.diag(T).copy()
        self._absT = np.abs(T)
        self._Z, self._ZH = Z, Z.conj().T.copy()
        self._Ab = Ab.astype(complex)
        self._Bb = Bb[:, 0].astype(complex)
        self._Cb = Cb[0].astype(complex)
        self._b = self._ZH.dot(self._Bb)
        self._eye = np.eye(self.n)
        self._ones = np.ones(self.n)
        # ||s I - A_b||_1 = max_j |s - a_jj| + (the column's other entries)
        self._adiag = np.diag(Ab).astype(complex)
        self._off = np.abs(Ab).sum(axis=0) - np.abs(np.diag(Ab))

    @property
    def n(self) -> int:
        """Number of states."""
        return int(self.A.shape[0])

    def _back(self, rhs: NDArray[np.complex128], piv: NDArray[np.complex128]) -> NDArray[np.complex128]:
        """(s I - T)^-1 rhs, rhs (n, k): back substitution, (s - t_kk) x_k = rhs_k + sum_j>k t_kj x_j."""
        T = self._T
        x = np.empty(rhs.shape, dtype=complex)
        for k in range(self.n - 1, -1, -1):
            x[k] = (rhs[k] + T[k, k + 1:].dot(x[k + 1:])) / piv[k]
        return x

    def _bound(self, s: NDArray[np.complex128], piv: NDArray[np.complex128]) -> NDArray[np.float64]:
        """The screening bound of cond_1(s I - A_b) (module docstring), inf where it overflows."""
        absT, apiv = self._absT, np.abs(piv)
        y = np.empty(piv.shape)
        for k in range(self.n):  # M(s I - T)^T y = 1 (forward): y_k = (1 + sum_i<k |t_ik| y_i) / |s - t_kk|
            y[k] = (1.0 + absT[:k, k].dot(y[:k])) / apiv[k]
        norm_a = (np.abs(s[:, None] - self._adiag[None, :]) + self._off[None, :]).max(axis=1)
        bound = norm_a * self.n * y.max(axis=0)
        return np.where(np.isfinite(bound), bound, np.inf)

    def _solve(self, s: NDArray[np.complex128]) -> tuple[NDArray[np.complex128], NDArray[np.float64]]:
        """x = (s I - A_b)^-1 B_b (n, k), refined once, and the screening bound (k,), in chunks."""
        x = np.empty((self.n, s.size), dtype=complex)
        bound = np.empty(s.size)
        for lo in range(0, s.size, _CHUNK):
            x[:, lo:lo + _CHUNK], bound[lo:lo + _CHUNK] = self._solve_chunk(s[lo:lo + _CHUNK])
        return x, bound

    def _solve_chunk(self, s: NDArray[np.complex128]) -> tuple[NDArray[np.complex128], NDArray[np.float64]]:
        with np.errstate(all="ignore"):
            piv = s[None, :] - self._diag[:, None]
            x = self._Z.dot(self._back(np.broadcast_to(self._b[:, None], piv.shape), piv))
            # one step of iterative refinement, the residual on A_b itself: the Schur form is
            # backward stable in norm only; the step restores what a solve on A_b gives
            r = self._Bb[:, None] - s[None, :] * x + self._Ab.dot(x)
            x += self._Z.dot(self._back(self._ZH.dot(r), piv))
            return x, self._bound(s, piv)

    def _solve_one(self, s: complex) -> tuple[NDArray[np.complex128], float]:
        """:meth:`_solve` at one point, by LAPACK's triangular solve (the same steps, fewer calls)."""
        from scipy.linalg.lapack import dtrtrs, ztrtrs

        U = s * self._eye - self._T
        y, info = ztrtrs(U, self._b)
        if info != 0:  # an exactly zero pivot: the definition decides
            return np.full(self.n, np.nan, dtype=complex), math.inf
        with np.errstate(all="ignore"):
            x = self._Z.dot(y)
            r = self._Bb - s * x + self._Ab.dot(x)
            x = x + self._Z.dot(ztrtrs(U, self._ZH.dot(r))[0])
            cmp = -self._absT
            np.fill_diagonal(cmp, np.abs(np.diag(U)))
            yb = dtrtrs(cmp, self._ones, trans=1)[0]
            bound = float(np.max(np.abs(s - self._adiag) + self._off) * self.n * np.max(yb))
        return x, bound if math.isfinite(bound) else math.inf

    def __call__(self, s: Any) -> NDArray[np.complex128]:
        s = np.asarray(s, dtype=complex)
        shape = s.shape
        s = s.reshape(-1)
        if s.size <= _ONE_BY_ONE:
            x = np.empty((self.n, s.size), dtype=complex)
            bound = np.empty(s.size)
            for i, si in enumerate(s):
                x[:, i], bound[i] = self._solve_one(complex(si))
        else:
            x, bound = self._solve(s)
        with np.errstate(all="ignore"):
            vals = self._Cb.dot(x) + self.d
        near = ~(bound < _SCREEN_MARGIN * SINGULAR_COND) | ~np.isfinite(vals)
        if np.any(near):
            vals[near] = transfer_lu(self.A, self.B, self.C, self.d, s[near], self._balanced)
        return vals.reshape(shape)
