r"""The nonlinear MPC's NLP solved where only input bounds bind: a compiled SQP with a Riccati QP.

For one run the nonlinear MPC (:mod:`segctrl.controllers.mpc_nonlinear`) solves, in its
scaled variables,

.. math::

    \min_{X, U}\ \sum_{k=0}^{N-1} \|X_k - X^{ref}_k\|^2_Q + \|U_k - u^{ref}\|^2_R
    + \|X_N - X^{ref}_N\|^2_P \quad \text{s.t.}\quad X_0 = x_0,\ X_{k+1} = F(X_k, U_k, d)

plus the input bounds, the input-rate bounds and the soft pitch bound. The input bounds
:math:`|U_k| \le 1`, with the first move's rate bound relative to the last applied input,
are bounds on single inputs (boxes). A point that solves the problem with these boxes and
meets the other inequalities (the rate bounds between stages, the pitch bound with a zero
slack) *strictly* is a KKT point of the full NLP: the other multipliers are zero, the
slack's bound multiplier is ``-slack_l1``. :func:`solve_newton` finds that point for many
runs in one compiled call, each run in its own loop iteration (a run's numbers depend on
nothing but its own row):

1. the initial guess of ``NonlinearMPC._initial_guess`` (the last solution shifted by one
   sample with the LQR law for the new last stage, or the LQR rollout on the model);
2. SQP iterations with the Gauss-Newton Hessian (the cost is quadratic: exact but for the
   dynamics' curvature, which changes the path, not the solution): the RK4 intervals F and
   their Jacobians, all stages of the horizon at once (forward tangents through the RK4
   stages in three columns, theta, theta_dot and thrust; the lean's column follows from
   theta's, as the equations see theta and beta only through their sum; the right-hand
   side's derivatives from :func:`segctrl.plant.equations.ideal_accel`, the one source of
   the equations, exact to rounding: in the rider's angle by a complex step through its
   sine and cosine, in theta_dot and the thrust from the same function at unit theta_dot^2
   and unit thrust, as the accelerations are affine in both); the QP with the input boxes by a
   primal-dual active set, each active set's equality QP by a Riccati recursion (O(N));
   a full step (the first QP from a warm start reuses the last solution's Jacobians for the
   stages it shifts);
3. stop when the step is below ``step_tol`` (scaled units) with the active set unchanged,
   or when it is so much smaller than the last one that the remaining distance to the
   solution, estimated from the contraction (the method converges linearly, with a ratio
   below :data:`RATIO_MAX`), is below ``step_tol``; else give up after ``max_iter``
   iterations (or ``max_active`` active-set changes in one QP);
4. the check of the other inequalities; only then the run is "solved" and its multipliers
   (dynamics costates, the bound multipliers of the fixed initial state, the held inputs
   and the slacks) are written in casadi's sign convention, so that the casadi solver can
   warm start from them.

A run that does not converge, or whose solution touches another bound, is left to the
full SQP (casadi ``sqpmethod``), the reference: this module is an exact shortcut for the
steps where only the input bounds bind, never an approximation of the others.

This module imports numba at import time (``NonlinearMPC.batch_policy`` imports it only
when numba is installed). Its kernels copy arrays element by element, never by a slice
assignment (``a[:] = b``), and pass integers typed int64 to the other kernels, never a
literal: numba compiles a slice assignment's shape-mismatch message (string formatting: 0.3
to 1 s of a first run's compilation per array rank, 2.2 s here for ranks 1 to 3) and a
separate version of a kernel for each literal argument.
"""

from __future__ import annotations

import math
from typing import Any

import numba
import numpy as np
from numpy.typing import NDArray

from segctrl.plant.equations import ideal_accel
from segctrl.plant.ideal import accel_constants

__all__ = ["MAX_ACTIVE", "MAX_ITER", "STEP_TOL", "NewtonRuns", "newton_problem", "solve_newton"]

#: The compiled SQP stops when no step component exceeds this (scaled units; casadi's SQP's
#: tolerance is 1e-8 on the constraint violation and the Lagrangian's gradient).
STEP_TOL = 1e-9
#: Its iteration limit; a run that needs more goes to casadi's SQP.
MAX_ITER = 30
#: Active-set changes per QP; a QP that needs more goes to casadi's SQP.
MAX_ACTIVE = 20

#: The ideal plant's accelerations, the one source of the equations, inlined (real and complex).
#: (The on-disk cache is keyed on this file's timestamp: touch it after editing equations.py.)
_accel = numba.njit(inline="always")(ideal_accel)
#: Largest step ratio (this step / the last) at which the remaining error is estimated from it.
RATIO_MAX = 0.2
#: Complex-step size: derivative = Im f(a + i h) / h, exact to rounding for h this small.
_H = 1e-30
#: Most inputs per stage (F_T, beta). The QP's loops over the inputs run over this constant
#: count and stop at nu: the compiler unrolls them (one compiled version for nu = 1 and 2).
_NU_MAX = 2


@numba.njit(cache=True)  # no fastmath: contraction and reassociation would make the bits CPU-dependent
def _rhs_jac(sp: float, cp: float, td: float, F: float, k: np.ndarray,
             out: np.ndarray) -> None:  # pragma: no cover - compiled
    """Accelerations and their derivatives at sin, cos of the rider's angle phi, theta_dot (rad/s)
    and thrust F (N), all from :func:`segctrl.plant.equations.ideal_accel`.

    out[0] = x_ddot, out[1..3] = d x_ddot / d(phi, theta_dot, F);
    out[4] = theta_ddot, out[5..7] = d theta_ddot / d(phi, theta_dot, F).
    """
    xdd, thdd = _accel(sp, cp, td, F, 0.0, k[0], k[1], k[2], k[3], k[4], k[5], k[6], k[7])
    out[0], out[4] = xdd, thdd
    # d/dphi by a complex step through the sine and cosine only: sin(phi + ih) = sp + i h cp,
    # cos(phi + ih) = cp - i h sp (exact for this h)
    a, b = _accel(complex(sp, _H * cp), complex(cp, -_H * sp), td, F, 0.0,
                  k[0], k[1], k[2], k[3], k[4], k[5], k[6], k[7])
    out[1], out[5] = a.imag / _H, b.imag / _H
    # d/dtheta_dot: the accelerations are affine in theta_dot^2 (it enters f1 only, times
    # b sin(phi + alpha)), its coefficient is the same function with every other force zero
    a, b = _accel(sp, cp, 1.0, 0.0, 0.0, k[0], k[1], k[2], 0.0, k[4], k[5], k[6], 0.0)
    out[2], out[6] = 2.0 * td * a, 2.0 * td * b
    # d/dF: affine in the thrust too (the mass matrix does not depend on it): the same
    # function at unit thrust with every other force term zero
    out[3], out[7] = _accel(sp, cp, 0.0, 1.0, 0.0, k[0], k[1], k[2], 0.0, k[4], k[5], k[6], 0.0)


@numba.njit(cache=True)
def _workspace(N: int) -> tuple[np.ndarray, ...]:  # pragma: no cover - compiled
    """Scratch arrays of :func:`_intervals` for up to N intervals (allocated once per solver call)."""
    return (np.empty((N, 4)), np.empty((N, 4, 3)), np.empty((N, 8)), np.empty((N, 4, 4)), np.empty((N, 4, 4, 3)),
            np.empty((N, 4)), np.empty((N, 4, 3)), np.empty((N, 2)))


@numba.njit(cache=True)
def _intervals(X: np.ndarray, U: np.ndarray, idx: np.ndarray, d: float, sx: np.ndarray, su: np.ndarray,
               nu: int, h: float, n_rk4: int, k: np.ndarray, Xout: np.ndarray, A: np.ndarray,
               B: np.ndarray, ws: tuple[np.ndarray, ...]) -> None:  # pragma: no cover - compiled
    """Shooting intervals Xout[kk] = F(X[kk], U[kk], d) for kk in ``idx``, in scaled units
    (RK4, ``n_rk4`` steps of h s), and their Jacobians A[kk] = dF/dX (4, 4) and
    B[kk] = dF/dU (4, nu); ``ws`` from :func:`_workspace`. (Always with the Jacobians: the
    few intervals the solver needs without them cost less than a second compiled version.)

    The intervals are independent: they are computed stage by stage across all of them, so
    that their chains of dependent operations overlap in the processor (each interval's
    arithmetic is the same as alone; ``Xout`` may be ``X``).
    The forward tangents propagate three columns: d/d(theta, theta_dot, F) (scaled). The
    accelerations depend on neither x nor x_dot, so the first two columns of A are exact
    without propagation; and they depend on theta and beta only through phi = theta + beta,
    so the trajectory of (phi, theta_dot, x, x_dot) depends on beta only through phi_0:
    d/dbeta is d/dtheta_0 less the unit change of theta itself (RK4 keeps this exactly).
    """
    x, T, acc, ks, kt, xs, Ts, fb = ws
    nq = idx.shape[0]
    for q in range(nq):
        kk = idx[q]
        fb[kk, 0] = U[kk, 0] * su[0]
        fb[kk, 1] = d + (U[kk, 1] * su[1] if nu == 2 else 0.0)
        for i in range(4):  # T = d x / d (theta_b, theta_dot_b, F_b), x physical
            x[kk, i] = X[kk, i] * sx[i]
        for i in range(4):
            for j in range(3):
                T[kk, i, j] = 0.0
        T[kk, 2, 0] = sx[2]
        T[kk, 3, 1] = sx[3]
    for _ in range(n_rk4):
        for st in range(4):
            c = 0.0 if st == 0 else (0.5 * h if st < 3 else h)
            for q in range(nq):
                kk = idx[q]
                for i in range(4):
                    xs[kk, i] = x[kk, i] if st == 0 else x[kk, i] + c * ks[kk, st - 1, i]
                phi = xs[kk, 2] + fb[kk, 1]
                sp, cp = math.sin(phi), math.cos(phi)
                ks[kk, st, 0] = xs[kk, 1]
                ks[kk, st, 2] = xs[kk, 3]
                for i in range(1, 4):  # the stage's tangent (its x row is never needed)
                    for j in range(3):
                        Ts[kk, i, j] = T[kk, i, j] if st == 0 else T[kk, i, j] + c * kt[kk, st - 1, i, j]
                a = acc[kk]
                _rhs_jac(sp, cp, xs[kk, 3], fb[kk, 0], k, a)
                ks[kk, st, 1] = a[0]
                ks[kk, st, 3] = a[4]
                for j in range(3):
                    dF = su[0] if j == 2 else 0.0
                    kt[kk, st, 0, j] = Ts[kk, 1, j]
                    kt[kk, st, 1, j] = a[1] * Ts[kk, 2, j] + a[2] * Ts[kk, 3, j] + a[3] * dF
                    kt[kk, st, 2, j] = Ts[kk, 3, j]
                    kt[kk, st, 3, j] = a[5] * Ts[kk, 2, j] + a[6] * Ts[kk, 3, j] + a[7] * dF
        for q in range(nq):
            kk = idx[q]
            for i in range(4):
                x[kk, i] = x[kk, i] + h / 6.0 * (ks[kk, 0, i] + 2.0 * ks[kk, 1, i] + 2.0 * ks[kk, 2, i] + ks[kk, 3, i])
                for j in range(3):
                    T[kk, i, j] = T[kk, i, j] + h / 6.0 * (kt[kk, 0, i, j] + 2.0 * kt[kk, 1, i, j]
                                                           + 2.0 * kt[kk, 2, i, j] + kt[kk, 3, i, j])
    for q in range(nq):
        kk = idx[q]
        for i in range(4):
            Xout[kk, i] = x[kk, i] / sx[i]
        for i in range(4):
            for j in range(4):
                A[kk, i, j] = 0.0
            A[kk, i, 2] = T[kk, i, 0] / sx[i]
            A[kk, i, 3] = T[kk, i, 1] / sx[i]
            B[kk, i, 0] = T[kk, i, 2] / sx[i]
            if nu == 2:  # d/dbeta = d/dtheta_0 (per unit phi) - d theta / d theta
                B[kk, i, 1] = (T[kk, i, 0] * (su[1] / sx[2]) - (su[1] if i == 2 else 0.0)) / sx[i]
        A[kk, 0, 0] = 1.0
        A[kk, 1, 1] = 1.0
        A[kk, 0, 1] = n_rk4 * h * sx[1] / sx[0]  # x -> x; x_dot -> x (by its time) and x_dot


@numba.njit(cache=True)
def _xref(xsb: np.ndarray, rb: float, k: int, out: np.ndarray) -> None:  # pragma: no cover - compiled
    """Scaled reference state of stage k: the target with the position moving at r."""
    for j in range(4):
        out[j] = xsb[j]
    out[0] = xsb[0] + rb * k


@numba.njit(cache=True, inline="always")
def _qapa(Qb: np.ndarray, Ak: np.ndarray, PA: np.ndarray, a: int, b: int) -> float:  # pragma: no cover
    """(Q + A' P A)[a, b] with A's first two columns (e_0) and (a01, 1, 0, 0) (see _intervals):
    the sum of Q[a, b] and the products in the order of the full sum, without its exact zeros."""
    v = Qb[a, b]
    if a == 0:
        return v + PA[0, b]
    if a == 1:
        v += Ak[0, 1] * PA[0, b]
        return v + PA[1, b]
    for m in range(4):
        v += Ak[m, a] * PA[m, b]
    return v


@numba.njit(cache=True)
def _backward(X: np.ndarray, U: np.ndarray, A: np.ndarray, B: np.ndarray, c: np.ndarray, fixed: np.ndarray,
              bnd: np.ndarray, xsb: np.ndarray, usb: np.ndarray, rb: float, Qb: np.ndarray, Rb: np.ndarray,
              Pb: np.ndarray, Kf: np.ndarray, kf: np.ndarray, Ps: np.ndarray, ps: np.ndarray, Huu: np.ndarray,
              Hux: np.ndarray, hu: np.ndarray, xr: np.ndarray, PA: np.ndarray, PB: np.ndarray,
              pc: np.ndarray) -> bool:  # pragma: no cover - compiled
    """Riccati recursion of the LQ subproblem (cost halved: the same minimizer) with the inputs
    ``fixed[k, j] != 0`` held at ``bnd[k, j]`` (dU = bnd - U). Stores the policy dU = Kf dX + kf,
    the value function (Ps, ps) and each stage's Q-function terms (Huu, Hux, hu); False if singular."""
    N, nu = U.shape
    _xref(xsb, rb, N, xr)
    for a in range(4):
        v = 0.0
        for b in range(4):
            Ps[N, a, b] = Pb[a, b]
            v += Pb[a, b] * (X[N, b] - xr[b])
        ps[N, a] = v
    for kk in range(N - 1, -1, -1):
        P = Ps[kk + 1]
        Ak = A[kk]
        Bk = B[kk]
        for a in range(4):
            v = ps[kk + 1, a]
            for b in range(4):
                v += P[a, b] * c[kk, b]
            pc[a] = v
            # A's first two columns are (e_0) and (a01, 1, 0, 0) (see _intervals): these products
            # skip their exact zeros and ones (the same sums, the same bits)
            PA[a, 0] = P[a, 0]
            PA[a, 1] = P[a, 0] * Ak[0, 1] + P[a, 1]
            for b in range(2, 4):
                v = 0.0
                for m in range(4):
                    v += P[a, m] * Ak[m, b]
                PA[a, b] = v
            for b in range(_NU_MAX):
                if b >= nu:
                    break
                v = 0.0
                for m in range(4):
                    v += P[a, m] * Bk[m, b]
                PB[a, b] = v
        H = Huu[kk]
        G = Hux[kk]
        g = hu[kk]
        for a in range(_NU_MAX):
            if a >= nu:
                break
            v = 0.0
            for m in range(_NU_MAX):
                if m >= nu:
                    break
                v += Rb[a, m] * (U[kk, m] - usb[m])
            for m in range(4):
                v += Bk[m, a] * pc[m]
            g[a] = v
            for b in range(_NU_MAX):
                if b >= nu:
                    break
                v = Rb[a, b]
                for m in range(4):
                    v += Bk[m, a] * PB[m, b]
                H[a, b] = v
            for b in range(4):
                v = 0.0
                for m in range(4):
                    v += Bk[m, a] * PA[m, b]
                G[a, b] = v
        # the policy: a held input moves to its bound; the free ones minimize given it
        n_free = 0
        for a in range(_NU_MAX):
            if a >= nu:
                break
            if fixed[kk, a] != 0:
                for b in range(4):
                    Kf[kk, a, b] = 0.0
                kf[kk, a] = bnd[kk, a] - U[kk, a]
            else:
                n_free += 1
        if n_free == nu and nu == 2:
            det = H[0, 0] * H[1, 1] - H[0, 1] * H[1, 0]
            if not det > 0.0:
                return False
            i00, i01 = H[1, 1] / det, -H[0, 1] / det
            i10, i11 = -H[1, 0] / det, H[0, 0] / det
            for b in range(4):
                Kf[kk, 0, b] = -(i00 * G[0, b] + i01 * G[1, b])
                Kf[kk, 1, b] = -(i10 * G[0, b] + i11 * G[1, b])
            kf[kk, 0] = -(i00 * g[0] + i01 * g[1])
            kf[kk, 1] = -(i10 * g[0] + i11 * g[1])
        elif n_free >= 1:
            for a in range(_NU_MAX):
                if a >= nu:
                    break
                if fixed[kk, a] == 0:
                    if not H[a, a] > 0.0:
                        return False
                    v = g[a]
                    for m in range(_NU_MAX):
                        if m >= nu:
                            break
                        if m != a:
                            v += H[a, m] * kf[kk, m]  # the held input's move
                    for b in range(4):
                        Kf[kk, a, b] = -G[a, b] / H[a, a]
                    kf[kk, a] = -v / H[a, a]
        # value function of this policy: Q + A'PA + K'Huu K + Hux'K + K'Hux, and its linear term
        # (with every input free K'Huu = -Hux and Huu kf = -hu: the usual Q + A'PA + Hux'K)
        _xref(xsb, rb, kk, xr)
        if n_free == nu:
            for a in range(4):
                v = 0.0
                for m in range(4):
                    v += Qb[a, m] * (X[kk, m] - xr[m]) + Ak[m, a] * pc[m]
                for m in range(_NU_MAX):
                    if m >= nu:
                        break
                    v += G[m, a] * kf[kk, m]
                ps[kk, a] = v
                for b in range(a, 4):
                    v = _qapa(Qb, Ak, PA, a, b)
                    for m in range(_NU_MAX):
                        if m >= nu:
                            break
                        v += G[m, a] * Kf[kk, m, b]
                    Ps[kk, a, b] = v
                    Ps[kk, b, a] = v
            continue
        for a in range(4):
            v = 0.0
            for m in range(4):
                v += Qb[a, m] * (X[kk, m] - xr[m]) + Ak[m, a] * pc[m]
            for m in range(_NU_MAX):
                if m >= nu:
                    break
                v += G[m, a] * kf[kk, m] + Kf[kk, m, a] * g[m]
                for j in range(_NU_MAX):
                    if j >= nu:
                        break
                    v += Kf[kk, m, a] * H[m, j] * kf[kk, j]
            ps[kk, a] = v
            for b in range(a, 4):
                v = _qapa(Qb, Ak, PA, a, b)
                for m in range(_NU_MAX):
                    if m >= nu:
                        break
                    v += G[m, a] * Kf[kk, m, b] + Kf[kk, m, a] * G[m, b]
                    for j in range(_NU_MAX):
                        if j >= nu:
                            break
                        v += Kf[kk, m, a] * H[m, j] * Kf[kk, j, b]
                Ps[kk, a, b] = v
                Ps[kk, b, a] = v
    return True


@numba.njit(cache=True)
def _forward(A: np.ndarray, B: np.ndarray, c: np.ndarray, Kf: np.ndarray, kf: np.ndarray, dX: np.ndarray,
             dU: np.ndarray) -> None:  # pragma: no cover - compiled
    """The step from the policy: dX_0 = 0, dU_k = Kf dX_k + kf, dX_{k+1} = A dX_k + B dU_k + c_k."""
    N, nu = dU.shape
    for j in range(4):
        dX[0, j] = 0.0
    for kk in range(N):
        for a in range(_NU_MAX):
            if a >= nu:
                break
            v = kf[kk, a]
            for m in range(4):
                v += Kf[kk, a, m] * dX[kk, m]
            dU[kk, a] = v
        for a in range(4):
            v = c[kk, a]
            for m in range(4):
                v += A[kk, a, m] * dX[kk, m]
            for m in range(_NU_MAX):
                if m >= nu:
                    break
                v += B[kk, a, m] * dU[kk, m]
            dX[kk + 1, a] = v


@numba.njit(cache=True)
def solve_newton(w_prev: np.ndarray, has_prev: np.ndarray, rows: np.ndarray, x0b: np.ndarray, xsb: np.ndarray,
                 usb: np.ndarray, rb: np.ndarray, d: float, uprevb: np.ndarray, first: bool, ix: np.ndarray,
                 iu: np.ndarray, ie: np.ndarray, Qb: np.ndarray, Rb: np.ndarray, Pb: np.ndarray, Kb: np.ndarray,
                 sx: np.ndarray, su: np.ndarray, h: float, n_rk4: int, k: np.ndarray, tmax: float,
                 rate: np.ndarray, rate0: int, slack_l1: float, step_tol: float, max_iter: int,
                 max_active: int, jac_prev: np.ndarray, A_prev: np.ndarray, B_prev: np.ndarray,
                 w_out: np.ndarray, lam_g: np.ndarray, lam_x: np.ndarray, ok: np.ndarray,
                 iters: np.ndarray) -> None:  # pragma: no cover - compiled
    """SQP with the input bounds only, for the runs ``rows`` (see the module docstring).

    Parameters
    ----------
    w_prev : ndarray (n, nw)
        Each run's last solution (casadi's decision-vector layout), used if ``has_prev``.
    has_prev : ndarray (n,) of bool
    rows : ndarray of int
        The runs to solve.
    x0b, xsb : ndarray (n, 4)
        Measured and target state, scaled (the target's position is this sample's reference).
    usb : ndarray (n, nu)
        Target input, scaled.
    rb : ndarray (n,)
        Reference position advance per stage, scaled (r dt / sx[0]).
    d : float
        Measured rider lean (rad).
    uprevb : ndarray (n, nu)
        Last applied input, scaled (the first rate bound's centre unless ``first``).
    first : bool
    ix, iu, ie : ndarray
        Index maps of states (N+1, 4), inputs (N, nu) and slacks (N,) in the decision vector.
    Qb, Rb, Pb, Kb : ndarray
        Scaled stage, input, terminal weights and LQR gain.
    sx, su : ndarray
        State and input scales.
    h, n_rk4 : float, int
        RK4 step (s) and steps per shooting interval.
    k : ndarray (8,)
        The prediction model's constants of ``ideal_accel``.
    tmax : float
        Scaled pitch bound.
    rate : ndarray (nu,)
        Scaled per-sample rate bounds (inf: none).
    rate0 : int
        Row of the first rate constraint (on U_0) in casadi's g, -1 if none.
    slack_l1 : float
        The pitch slack's linear weight (its bound multiplier at a zero slack).
    step_tol, max_iter, max_active : float, int, int
        Convergence: largest step component (scaled); SQP iteration limit; active-set
        iterations per QP.
    jac_prev : ndarray (n,) of bool
        True where ``w_prev`` came from this function (then ``A_prev``, ``B_prev`` hold its
        Jacobians and the first QP reuses them for the interior stages).
    A_prev, B_prev : ndarray (n, N, 4, 4), (n, N, 4, nu)
        The Jacobians of each run's last solution, written for the solved runs.
    w_out, lam_g, lam_x : ndarray (n, nw), (n, ng), (n, nw)
        Solution and multipliers, written for the solved runs.
    ok, iters : ndarray (n,)
        Solved (converged, every other inequality strictly met); SQP iterations used.
    """
    N = iu.shape[0]
    nu = iu.shape[1]
    X = np.empty((N + 1, 4))
    U = np.empty((N, nu))
    A = np.empty((N, 4, 4))
    B = np.empty((N, 4, nu))
    c = np.empty((N, 4))
    Kf = np.empty((N, nu, 4))
    kf = np.empty((N, nu))
    Ps = np.empty((N + 1, 4, 4))
    ps = np.empty((N + 1, 4))
    Huu = np.empty((N, nu, nu))
    Hux = np.empty((N, nu, 4))
    hu = np.empty((N, nu))
    xr = np.empty(4)
    FX = np.empty((N, 4))
    idx = np.empty(N, dtype=np.int64)
    dX = np.empty((N + 1, 4))
    dU = np.empty((N, nu))
    PA = np.empty((4, 4))
    PB = np.empty((4, nu))
    pc = np.empty(4)
    pi = np.empty((N, 4))
    lo = np.empty((N, nu))
    hi = np.empty((N, nu))
    fixed = np.zeros((N, nu), dtype=np.int64)
    bnd = np.zeros((N, nu))
    mult = np.zeros((N, nu))
    ws = _workspace(N)
    for q in range(rows.shape[0]):
        i = rows[q]
        ok[i] = False
        # ---- the input bounds: |U| <= 1, and the first move within the rate bound of the last input
        for kk in range(N):
            for a in range(nu):
                lo[kk, a] = -1.0
                hi[kk, a] = 1.0
        if not first:
            for a in range(nu):
                lo[0, a] = max(-1.0, uprevb[i, a] - rate[a])
                hi[0, a] = min(1.0, uprevb[i, a] + rate[a])
        # ---- initial guess (NonlinearMPC._initial_guess)
        if has_prev[i]:
            wp = w_prev[i]
            for kk in range(N):
                for j in range(4):
                    X[kk, j] = wp[ix[kk + 1, j]]
            for kk in range(N - 1):
                for j in range(nu):
                    U[kk, j] = wp[iu[kk + 1, j]]
            for j in range(4):
                X[N, j] = wp[ix[N, j]]
            _xref(xsb[i], rb[i], N, xr)
            for j in range(nu):
                v = usb[i, j]
                for m in range(4):
                    v -= Kb[j, m] * (X[N, m] - xr[m])
                U[N - 1, j] = min(max(v, -1.0), 1.0)
            idx[0] = N - 1  # X[N] = F(X[N], U[N - 1])
            for j in range(4):
                FX[N - 1, j] = X[N, j]
            _intervals(FX, U, idx[:1], d, sx, su, nu, h, n_rk4, k, FX, A, B, ws)
            for j in range(4):
                X[N, j] = FX[N - 1, j]
                X[0, j] = x0b[i, j]
        else:
            for j in range(4):
                X[0, j] = x0b[i, j]
            for kk in range(N):
                _xref(xsb[i], rb[i], kk, xr)
                for j in range(nu):
                    v = usb[i, j]
                    for m in range(4):
                        v -= Kb[j, m] * (X[kk, m] - xr[m])
                    U[kk, j] = min(max(v, -1.0), 1.0)
                idx[0] = kk
                _intervals(X, U, idx[:1], d, sx, su, nu, h, n_rk4, k, FX, A, B, ws)
                for j in range(4):
                    X[kk + 1, j] = FX[kk, j]
        # the first active set: the inputs of the guess at or beyond a bound
        for kk in range(N):
            for a in range(nu):
                fixed[kk, a] = 1 if U[kk, a] >= hi[kk, a] else (-1 if U[kk, a] <= lo[kk, a] else 0)
        # ---- SQP: Gauss-Newton QPs with the input bounds, each by a primal-dual active set
        converged = False
        it = 0
        last = np.inf
        while it < max_iter and not converged:
            it += 1
            shifted = it == 1 and has_prev[i] and jac_prev[i]
            nq = 0
            for kk in range(N):
                if shifted and 1 <= kk < N - 1:
                    # the first QP of a warm start: the interior stages are the last solution's,
                    # whose Jacobians are known and whose defects are zero to rounding (this
                    # QP only proposes a step; the later ones are exact)
                    for j in range(4):
                        for m in range(4):
                            A[kk, j, m] = A_prev[i, kk + 1, j, m]
                        for m in range(nu):
                            B[kk, j, m] = B_prev[i, kk + 1, j, m]
                        c[kk, j] = 0.0
                    continue
                idx[nq] = kk
                nq += 1
            _intervals(X, U, idx[:nq], d, sx, su, nu, h, n_rk4, k, FX, A, B, ws)
            for q in range(nq):
                kk = idx[q]
                for j in range(4):
                    c[kk, j] = FX[kk, j] - X[kk + 1, j]
            changed_any = False
            solved = False
            for _ in range(max_active):
                for kk in range(N):
                    for a in range(nu):
                        bnd[kk, a] = hi[kk, a] if fixed[kk, a] > 0 else lo[kk, a]
                if not _backward(X, U, A, B, c, fixed, bnd, xsb[i], usb[i], rb[i], Qb, Rb, Pb, Kf, kf, Ps, ps,
                                 Huu, Hux, hu, xr, PA, PB, pc):
                    break
                _forward(A, B, c, Kf, kf, dX, dU)
                changed = False
                for kk in range(N):
                    for a in range(nu):
                        if fixed[kk, a] == 0:
                            v = U[kk, a] + dU[kk, a]
                            if v > hi[kk, a]:
                                fixed[kk, a] = 1
                                changed = True
                            elif v < lo[kk, a]:
                                fixed[kk, a] = -1
                                changed = True
                        else:
                            # the Q-function's gradient in this input: the bound's multiplier
                            v = hu[kk, a]
                            for m in range(nu):
                                v += Huu[kk, a, m] * dU[kk, m]
                            for m in range(4):
                                v += Hux[kk, a, m] * dX[kk, m]
                            mult[kk, a] = v
                            if v * fixed[kk, a] > 0.0:  # pulls back inside: release it
                                fixed[kk, a] = 0
                                changed = True
                if not changed:
                    solved = True
                    break
                changed_any = True
            if not solved:
                break
            big = 0.0
            for kk in range(N):
                for a in range(nu):
                    if fixed[kk, a] != 0:
                        big = max(big, abs(bnd[kk, a] - U[kk, a]))
                        U[kk, a] = bnd[kk, a]
                    else:
                        big = max(big, abs(dU[kk, a]))
                        U[kk, a] += dU[kk, a]
            for kk in range(N + 1):
                for a in range(4):
                    big = max(big, abs(dX[kk, a]))
                    X[kk, a] += dX[kk, a]
            if not math.isfinite(big):
                break
            # the remaining error after this step: at most ratio / (1 - ratio) x this step (a
            # ratio needs a last step with the same active set)
            ratio = big / last if math.isfinite(last) else 1.0
            last = big if not changed_any else np.inf
            small = big <= step_tol or (ratio <= RATIO_MAX and big * ratio / (1.0 - ratio) <= step_tol)
            if small and not changed_any:
                converged = True
                # costates of the dynamics at the solution: pi_k = dV_{k+1}/dX_{k+1}
                for kk in range(N):
                    for a in range(4):
                        v = ps[kk + 1, a]
                        for m in range(4):
                            v += Ps[kk + 1, a, m] * dX[kk + 1, m]
                        pi[kk, a] = v
        iters[i] = it
        if not converged:
            continue
        # ---- every other inequality strictly met (a zero slack): a KKT point of the full NLP
        feasible = True
        for kk in range(N):
            for a in range(nu):
                if fixed[kk, a] == 0 and not (lo[kk, a] < U[kk, a] < hi[kk, a]):
                    feasible = False
                if kk >= 1 and not abs(U[kk, a] - U[kk - 1, a]) < rate[a]:
                    feasible = False
            if not abs(X[kk + 1, 2]) < tmax:
                feasible = False
        if not feasible:
            continue
        ok[i] = True
        for kk in range(N):
            for j in range(4):
                for m in range(4):
                    A_prev[i, kk, j, m] = A[kk, j, m]
                for m in range(nu):
                    B_prev[i, kk, j, m] = B[kk, j, m]
        wo = w_out[i]
        for kk in range(N + 1):
            for a in range(4):
                wo[ix[kk, a]] = X[kk, a]
        for kk in range(N):
            for a in range(nu):
                wo[iu[kk, a]] = U[kk, a]
            wo[ie[kk]] = 0.0
        # multipliers, casadi's convention (L = f + lam_g' g + lam_x' w, g_k = X_{k+1} - F_k):
        # lam_g_k = -2 pi_k (the cost is not halved); zero for the inequality rows but the
        # first rate row where it holds U_0; lam_x of a held input -2 x its Q-gradient
        lg = lam_g[i]
        lg[:] = 0.0
        for kk in range(N):
            for a in range(4):
                lg[4 * kk + a] = -2.0 * pi[kk, a]
        lx = lam_x[i]
        lx[:] = 0.0
        _xref(xsb[i], rb[i], int(0), xr)  # noqa: UP018, RUF046 (numba: int64, not a literal: no second version)
        for a in range(4):
            v = 0.0
            for m in range(4):
                v += 2.0 * Qb[a, m] * (X[0, m] - xr[m]) - A[0, m, a] * lg[m]
            lx[ix[0, a]] = -v
        for kk in range(N):
            lx[ie[kk]] = -slack_l1
            for a in range(nu):
                if fixed[kk, a] != 0:
                    if kk == 0 and rate0 >= 0 and not first and bnd[0, a] != (1.0 if fixed[0, a] > 0 else -1.0):
                        lg[rate0 + a] = -2.0 * mult[0, a]  # the rate row holds it, not the bound
                    else:
                        lx[iu[kk, a]] = -2.0 * mult[kk, a]


def newton_problem(mpc: Any) -> dict[str, Any]:
    """The fixed arguments of :func:`solve_newton` for a designed
    :class:`~segctrl.controllers.mpc_nonlinear.NonlinearMPC` (from its
    :meth:`~segctrl.controllers.mpc_nonlinear.NonlinearMPC.solver_problem`)."""
    pb = mpc.solver_problem()
    sx, su = pb.state_scale, pb.input_scale
    return {"ix": np.ascontiguousarray(pb.ix, dtype=np.int64),
            "iu": np.ascontiguousarray(pb.iu, dtype=np.int64),
            "ie": np.ascontiguousarray(pb.ie, dtype=np.int64),
            "Qb": np.array(pb.Q_scaled), "Rb": np.array(pb.R_scaled), "Pb": np.array(pb.P_scaled),
            "Kb": np.array(pb.gain_scaled, dtype=float), "sx": np.array(sx, dtype=float),
            "su": np.array(su, dtype=float), "h": float(pb.dt) / int(pb.rk4_steps), "n_rk4": int(pb.rk4_steps),
            "k": np.array([float(v) for v in accel_constants(mpc.params_, 0.0, 1.0)]),
            "tmax": float(pb.theta_max_scaled), "rate": np.array(pb.rate_scaled, dtype=float),
            "rate0": int(pb.g_rate0) if pb.g_rate0 is not None else -1, "slack_l1": float(pb.slack_l1),
            "step_tol": STEP_TOL, "max_iter": MAX_ITER, "max_active": MAX_ACTIVE}


class NewtonRuns:
    """:func:`solve_newton` for n runs with their warm starts: the one call the batched policy
    (:class:`~segctrl.controllers.mpc_nonlinear_batch.BatchNonlinearMPC`, a chunk of runs) and
    ``NonlinearMPC.step`` (setting ``solver = "newton"``, one run) make, so both decide alike.

    Parameters
    ----------
    mpc : NonlinearMPC
        A designed controller (not modified).
    n : int
        Number of runs.
    problem : dict, optional
        :func:`newton_problem` of ``mpc`` (design data, shared by its runs); built if not given.

    Attributes
    ----------
    w, lam_g, lam_x : ndarray of shape (n, n_vars), (n, n_constraints), (n, n_vars)
        Each run's last solution and multipliers (casadi's layout): its warm start where ``has_prev``.
    has_prev : ndarray of bool of shape (n,)
    jac_prev : ndarray of bool of shape (n,)
        The last solution is the compiled SQP's (its Jacobians are kept for the next first QP).
    ok, iterations : ndarray of shape (n,)
        Of the last call: solved (converged, every other inequality strictly met); SQP iterations.
    """

    def __init__(self, mpc: Any, n: int, *, problem: dict[str, Any] | None = None) -> None:
        pb = mpc.solver_problem()
        self.problem = pr = newton_problem(mpc) if problem is None else problem
        self.dt = float(pb.dt)
        N, nu, nw, ng = int(pb.horizon), int(pb.n_inputs), int(pb.n_vars), int(pb.n_constraints)
        self._u0 = pr["iu"][0]
        self.w = np.zeros((n, nw))
        self.lam_g = np.zeros((n, ng))
        self.lam_x = np.zeros((n, nw))
        self.has_prev = np.zeros(n, dtype=bool)
        self.jac_prev = np.zeros(n, dtype=bool)
        self.A_prev = np.zeros((n, N, 4, 4))
        self.B_prev = np.zeros((n, N, 4, nu))
        self._w_new = np.zeros((n, nw))
        self._lg_new = np.zeros((n, ng))
        self._lx_new = np.zeros((n, nw))
        self.ok = np.zeros(n, dtype=bool)
        self.iterations = np.zeros(n, dtype=np.int64)

    def forget(self, i: int) -> None:
        """Run i starts cold next time (no warm start)."""
        self.has_prev[i] = False
        self.jac_prev[i] = False

    def keep(self, i: int, w: Any, lam_g: Any, lam_x: Any) -> None:
        """Run i's next warm start: a solution and its multipliers found elsewhere (casadi's SQP)."""
        self.w[i], self.lam_g[i], self.lam_x[i] = w, lam_g, lam_x
        self.has_prev[i] = True
        self.jac_prev[i] = False

    def solve(self, rows: NDArray[np.int64], y: NDArray[np.float64], xs: NDArray[np.float64],
              us: NDArray[np.float64], r: NDArray[np.float64], lean: float, u_prev: NDArray[np.float64],
              first: bool) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
        """The compiled SQP for the runs ``rows``; the solved ones keep their solution as warm start.

        Parameters
        ----------
        rows : ndarray of int64
            The runs to solve.
        y, xs : ndarray of shape (n, 4)
            Measured and target states (the target's position is this sample's reference), physical.
        us, u_prev : ndarray of shape (n, m)
            Target and last applied inputs (N, rad); u_prev is ignored where ``first``.
        r : ndarray of shape (n,)
            Speed commands (m/s).
        lean : float
            Measured rider lean (rad).
        first : bool

        Returns
        -------
        solved : ndarray of int64
            The rows solved (the others are for casadi's SQP: their warm start is left as it was).
        u : ndarray of shape (len(solved), m)
            Their first moves (N, rad).
        """
        pr = self.problem
        sx, su = pr["sx"], pr["su"]
        ok = self.ok
        ok[:] = False
        solve_newton(self.w, self.has_prev, rows, np.ascontiguousarray(y / sx), np.ascontiguousarray(xs / sx),
                     np.ascontiguousarray(us / su), r * self.dt / sx[0], lean, np.ascontiguousarray(u_prev / su),
                     first, pr["ix"], pr["iu"], pr["ie"], pr["Qb"], pr["Rb"], pr["Pb"], pr["Kb"], sx, su, pr["h"],
                     pr["n_rk4"], pr["k"], pr["tmax"], pr["rate"], pr["rate0"], pr["slack_l1"], pr["step_tol"],
                     pr["max_iter"], pr["max_active"], self.jac_prev, self.A_prev, self.B_prev, self._w_new,
                     self._lg_new, self._lx_new, ok, self.iterations)
        solved = rows[ok[rows]]
        self.w[solved] = self._w_new[solved]
        self.lam_g[solved] = self._lg_new[solved]
        self.lam_x[solved] = self._lx_new[solved]
        self.has_prev[solved] = True
        self.jac_prev[rows] = ok[rows]
        return solved, self._w_new[solved][:, self._u0] * su
