r"""Scale-invariant removal of the modes a SISO loop cannot see.

A loop transfer :math:`L(s) = C(sI - A)^{-1}B + D` is unchanged by removing the modes that
the input does not reach (uncontrollable) or the output does not see (unobservable). The
removal matters where such a mode sits on the stability boundary (an unreferenced position
at z = 1): there the unreduced frequency response is singular although L is finite. It is
dangerous where the test is fooled by scaling: a loop with poles from 1e-4 to 100 rad/s in
companion form has a Kalman matrix whose singular values span 30 decades, and an
``eps``-relative rank on it declares modes "hidden" that no zero cancels.

The decision here is made on a form that does not depend on the units of the states:

1. **Balancing**: the system matrix :math:`\begin{bmatrix}A & B\\ C & 0\end{bmatrix}` is
   balanced by a diagonal similarity of powers of two on the states (``scipy.linalg.
   matrix_balance``, as MATLAB's ``ssbal``/SLICOT TB01ID), exactly, without rounding. Any
   rescaling of the states, the input or the output gives the same balanced form (up to
   powers of two).
2. **Staircase**: an orthogonal controllability staircase of the balanced (A, B) (SVD of
   each new block; Van Dooren 1981), then the observability staircase of the controllable
   part. A block direction counts when its singular value exceeds
   :data:`STAIRCASE_RTOL` times :math:`\|[A_b\ B_b]\|_1` (resp. :math:`\|[A_b^T\ C_b^T]\|_1`):
   ``tol = n * eps * norm`` with n the state dimension, the rule of MATLAB's ``ctrbf``.

The number of modes removed is the staircase's. The reduced realization is the orthogonal
projection on the leading left singular vectors of the scaled Kalman matrix
(:func:`segctrl.analysis.ctrb_obsv.kalman_matrix`) of that rank, then the same on the dual;
:func:`segctrl.analysis.margins.loop_margins` always cross-checks it against the unreduced
frequency response and drops it if the two disagree.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from segctrl.analysis.ctrb_obsv import kalman_matrix

__all__ = ["Reduction", "balance", "reduce_loop", "staircase_dimension"]

#: The staircase's rank tolerance is ``n * STAIRCASE_RTOL * ||block||_1`` (``n * eps * norm``, ctrbf's rule).
STAIRCASE_RTOL = float(np.finfo(float).eps)


def balance(A: NDArray[np.float64], B: NDArray[np.float64], C: NDArray[np.float64]
            ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Balanced (A, B, C) by a diagonal state similarity of powers of two; returns (A, B, C, t).

    ``A_b = T^-1 A T``, ``B_b = T^-1 B``, ``C_b = C T`` with ``T = diag(t)``: the transfer
    is unchanged exactly (powers of two scale without rounding).
    """
    from scipy.linalg import matrix_balance

    n = A.shape[0]
    if n == 0:
        return A, B, C, np.ones(0)
    S = np.zeros((n + 1, n + 1))
    S[:n, :n], S[:n, n:], S[n:, :n] = A, B, C
    _, (scale, _) = matrix_balance(S, permute=False, separate=True)
    t = scale[:n] / scale[n]
    return A * (1.0 / t)[:, None] * t[None, :], B * (1.0 / t)[:, None], C * t[None, :], t


def staircase_dimension(A: NDArray[np.float64], B: NDArray[np.float64]
                        ) -> tuple[int, NDArray[np.float64], float]:
    """Controllable dimension of (A, B) by the orthogonal staircase; returns (r, Q, tol).

    ``Q`` is orthogonal with its first r columns spanning the controllable subspace, so
    ``Q[:, r:].T @ A @ Q[:, r:]`` holds the uncontrollable eigenvalues. ``tol`` is the
    rank tolerance used (module docstring).
    """
    n = A.shape[0]
    Q = np.eye(n)
    if n == 0:
        return 0, Q, 0.0
    tol = n * STAIRCASE_RTOL * max(float(np.linalg.norm(np.hstack((A, B)), 1)), np.finfo(float).tiny)
    r = 0
    Ar, Br = A.copy(), B.copy()
    while r < n:
        U, sv, _ = np.linalg.svd(Br)
        k = int(np.sum(sv > tol))
        if k == 0:
            break
        # rotate the remaining coordinates so that the new block spans the first k of them
        Q[:, r:] = Q[:, r:] @ U
        At = U.T @ Ar @ U
        r += k
        Br, Ar = At[k:, :k], At[k:, k:]
    return r, Q, tol


@dataclass(frozen=True)
class Reduction:
    """A SISO realization with its hidden modes removed (see the module docstring).

    Attributes
    ----------
    A, B, C : ndarray
        The reduced realization (D is unchanged).
    hidden : list of (complex, str)
        Removed eigenvalues with ``"uncontrollable"`` or ``"unobservable"``.
    tol_controllable, tol_observable : float
        The staircase tolerances used.
    """

    A: NDArray[np.float64]
    B: NDArray[np.float64]
    C: NDArray[np.float64]
    hidden: list[tuple[complex, str]] = field(default_factory=list)
    tol_controllable: float = 0.0
    tol_observable: float = 0.0

    @property
    def removed(self) -> int:
        """Number of modes removed."""
        return len(self.hidden)


def _kalman_basis(a: NDArray[np.float64], b: NDArray[np.float64], r: int) -> NDArray[np.float64]:
    if r == 0 or a.shape[0] == 0 or not np.any(b):
        return np.zeros((a.shape[0], 0))
    U, _, _ = np.linalg.svd(kalman_matrix(a, b))
    return U[:, :r]


def reduce_loop(A: NDArray[np.float64], B: NDArray[np.float64], C: NDArray[np.float64]) -> Reduction:
    """Remove the uncontrollable, then the unobservable, modes (module docstring)."""
    n = A.shape[0]
    if n == 0:
        return Reduction(A, B, C)
    Ab, Bb, Cb, _ = balance(A, B, C)
    rc, Qc, tol_c = staircase_dimension(Ab, Bb)
    hidden: list[tuple[complex, str]] = []
    if rc < n:
        Q2 = Qc[:, rc:]
        hidden += [(complex(v), "uncontrollable") for v in np.linalg.eigvals(Q2.T @ Ab @ Q2)]
    Q1 = Qc[:, :rc]
    A1, C1 = Q1.T @ Ab @ Q1, Cb @ Q1
    ro, Qo, tol_o = staircase_dimension(A1.T, C1.T)
    if ro < rc:
        V2 = Qo[:, ro:]
        hidden += [(complex(v), "unobservable") for v in np.linalg.eigvals(V2.T @ A1 @ V2)]
    # the realization: projection on the scaled Kalman matrix's leading subspaces of these ranks
    # (an orthogonal change of coordinates when nothing is removed)
    T = _kalman_basis(A, B, rc)
    Ar, Br, Cr = T.T @ A @ T, T.T @ B, C @ T
    V = _kalman_basis(Ar.T, Cr.T, ro)
    return Reduction(V.T @ Ar @ V, V.T @ Br, Cr @ V, hidden, tol_c, tol_o)
