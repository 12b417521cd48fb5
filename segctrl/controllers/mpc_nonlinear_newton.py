r"""The nonlinear MPC's NLP, every constraint included: a compiled SQP with a Riccati QP.

For one run the nonlinear MPC (:mod:`segctrl.controllers.mpc_nonlinear`) solves, in its
scaled variables,

.. math::

    \min_{X, U}\ \sum_{k=0}^{N-1} \|X_k - X^{ref}_k\|^2_Q + \|U_k - u^{ref}\|^2_R
    + \|X_N - X^{ref}_N\|^2_P \quad \text{s.t.}\quad X_0 = x_0,\ X_{k+1} = F(X_k, U_k, d)

plus the input bounds (the first move's also within the rate bound of the last applied
input), the input-rate bounds between stages and the soft pitch bound with its slack.
:func:`solve_newton` solves it for many runs in one compiled call, each run in its own loop
iteration (a run's numbers depend on nothing but its own row):

1. the initial guess of ``NonlinearMPC._initial_guess`` (the last solution shifted by one
   sample with the LQR law for the new last stage, or the LQR rollout on the model), its
   inputs brought within every bound (the rollout's within the rate bounds as it goes);
2. SQP iterations with the Gauss-Newton Hessian (the cost is quadratic: exact but for the
   dynamics' curvature, which changes the path, not the solution): the RK4 intervals F and
   their Jacobians, all stages of the horizon at once (forward tangents through the RK4
   stages in three columns, theta, theta_dot and thrust; the lean's column follows from
   theta's, as the equations see theta and beta only through their sum; the right-hand
   side's derivatives from :func:`segctrl.plant.equations.ideal_accel`, the one source of
   the equations, exact to rounding: in the rider's angle by a complex step through its
   sine and cosine, in theta_dot and the thrust from the same function at unit theta_dot^2
   and unit thrust, as the accelerations are affine in both); each QP with every
   constraint (:mod:`segctrl.controllers.mpc_nonlinear_riccati`: the state augmented with
   the last input's step so that a rate bound is a stage constraint, the slack eliminated,
   a pitch held at its bound by its Schur complement), each active set's equality QP by a
   Riccati recursion (O(N)); the active set first by a primal-dual active set (all changes
   at once; at most :data:`PDAS_MAX` iterations), then, if that has not settled, by a
   primal active set from the current point (one bound at a time, a ratio test on the
   move); a full step (the first QP from a warm start reuses the last solution's
   Jacobians for the stages it shifts);
3. stop when the step is below ``step_tol`` (scaled units) with the active set unchanged,
   or when it is so much smaller than the last one that the remaining distance to the
   solution, estimated from the contraction (the method converges linearly, with a ratio
   below :data:`RATIO_MAX`), is below ``step_tol``; else give up after ``max_iter``
   iterations (or ``max_active`` active-set iterations in one QP, or a rate bound that
   binds where its later input sits at a box bound, or held pitches the free inputs cannot
   hold in the primal phase);
4. the run is "solved" and its multipliers (dynamics costates, the bound multipliers of
   the fixed initial state, the held inputs, the rate rows, the pitch rows and the slacks'
   bounds) are written in casadi's sign convention, so that the casadi solver can warm
   start from them.

A run that does not converge is left to the full SQP (casadi ``sqpmethod``), the reference
and fallback; the solutions agree with a tightly converged ``sqpmethod`` to the step
tolerance (tests/test_mpc_nonlinear_full_sqp.py).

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

from segctrl.controllers.mpc_nonlinear_riccati import NZ, held_schur, linear_pass, riccati, rollout
from segctrl.plant.equations import ideal_accel
from segctrl.plant.ideal import accel_constants

__all__ = ["COMPLEX_STEP", "MAX_ACTIVE", "MAX_ITER", "STEP_TOL", "SWITCH_TOL", "NewtonRuns", "newton_problem",
           "solve_newton"]

#: The compiled SQP stops when no step component exceeds this (scaled units; casadi's SQP's
#: tolerance is 1e-8 on the constraint violation and the Lagrangian's gradient).
STEP_TOL = 1e-9
#: Its iteration limit; a run that needs more goes to casadi's SQP. (Gauss-Newton converges
#: linearly; at 30 iterations 110 of 501,000 run-steps of 1,000 samples of designs/robust.toml
#: stopped short of the step tolerance, none at 60.)
MAX_ITER = 60
#: Active-set changes per QP; a QP that needs more goes to casadi's SQP.
MAX_ACTIVE = 100
#: Primal-dual active-set iterations per QP before the primal active set takes over.
PDAS_MAX = 12

#: The ideal plant's accelerations, the one source of the equations, inlined (real and complex).
#: (The on-disk cache is keyed on this file's timestamp: touch it after editing equations.py.)
_accel = numba.njit(inline="always")(ideal_accel)
#: Largest step ratio (this step / the last) at which the remaining error is estimated from it.
RATIO_MAX = 0.2
#: Complex-step size: derivative = Im f(a + i h) / h, exact to rounding for h this small.
_H = 1e-30
#: A held input switches from its box to its rate bound (or back) when the other is broken by more
#: than this (scaled units): at a corner both hold to rounding.
_SWITCH_TOL = 1e-12
#: The complex-step size and the switch tolerance, by their public names (the generated C's copies).
COMPLEX_STEP = _H
SWITCH_TOL = _SWITCH_TOL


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


@numba.njit(cache=True)
def _propagate(A: np.ndarray, B: np.ndarray, c: np.ndarray, dU: np.ndarray, dX: np.ndarray) -> None:  # pragma: no cover
    """The linearized dynamics' states of the input steps dU: dX_0 = 0, dX_{k+1} = A dX + B dU + c."""
    N, nu = dU.shape
    for j in range(4):
        dX[0, j] = 0.0
    for kk in range(N):
        for a in range(4):
            v = c[kk, a]
            for m in range(4):
                v += A[kk, a, m] * dX[kk, m]
            for m in range(nu):
                v += B[kk, a, m] * dU[kk, m]
            dX[kk + 1, a] = v


@numba.njit(cache=True, inline="always")
def _held_multiplier(hu: np.ndarray, Huu: np.ndarray, Hux: np.ndarray, dU: np.ndarray, dX: np.ndarray, kk: int,
                     a: int, nu: int, nz: int) -> float:  # pragma: no cover - compiled
    """The multiplier of input ``a``'s held constraint at stage ``kk``: the Q-function's gradient in that
    input at the step (dX, dU), the previous input's step in the augmented state's rows 4..nz."""
    v = hu[kk, a]
    for m in range(nu):
        v += Huu[kk, a, m] * dU[kk, m]
    for m in range(4):
        v += Hux[kk, a, m] * dX[kk, m]
    if kk >= 1:
        for m in range(4, nz):
            v += Hux[kk, a, m] * dU[kk - 1, m - 4]
    return v


@numba.njit(cache=True)
def solve_newton(w_prev: np.ndarray, has_prev: np.ndarray, rows: np.ndarray, x0b: np.ndarray, xsb: np.ndarray,
                 usb: np.ndarray, rb: np.ndarray, d: float, uprevb: np.ndarray, first: bool, ix: np.ndarray,
                 iu: np.ndarray, ie: np.ndarray, Qb: np.ndarray, Rb: np.ndarray, Pb: np.ndarray, Kb: np.ndarray,
                 sx: np.ndarray, su: np.ndarray, h: float, n_rk4: int, k: np.ndarray, tmax: float,
                 rate: np.ndarray, rate0: int, slack_l1: float, slack_l2: float, step_tol: float, max_iter: int,
                 max_active: int, jac_prev: np.ndarray, A_prev: np.ndarray, B_prev: np.ndarray,
                 w_out: np.ndarray, lam_g: np.ndarray, lam_x: np.ndarray, ok: np.ndarray,
                 iters: np.ndarray) -> None:  # pragma: no cover - compiled
    """The full SQP for the runs ``rows`` (see the module docstring).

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
    slack_l1, slack_l2 : float
        The pitch slack's linear and quadratic weights.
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
        Solved (converged); SQP iterations used.
    """
    N = iu.shape[0]
    nu = iu.shape[1]
    nz = NZ  # the augmented state (x, the last input's step), at its full size
    hl1 = 0.5 * slack_l1  # the halved cost's slack weights
    X = np.empty((N + 1, 4))
    U = np.empty((N, nu))
    A = np.empty((N, 4, 4))
    B = np.empty((N, 4, nu))
    c = np.empty((N, 4))
    K = np.empty((N, nu, nz))
    Hinv = np.empty((N, nu, nu))
    Huu = np.empty((N, nu, nu))
    Hux = np.empty((N, nu, nz))
    Ps = np.empty((N + 1, nz, nz))
    PA = np.empty((nz, nz))
    PB = np.empty((nz, nu))
    kv = np.empty((N, nu))
    pv = np.empty((N + 1, nz))
    hu = np.empty((N, nu))
    pc = np.empty(nz)
    hx = np.empty(nz)
    zz = np.empty(nz)
    q = np.empty((N + 1, 4))
    qa = np.empty((N + 1, 4))
    r = np.empty((N, nu))
    kfix = np.zeros((N, nu))
    dUc = np.empty((N, nu))
    dXc = np.empty((N + 1, 4))
    dX = np.empty((N + 1, 4))
    dU = np.empty((N, nu))
    # the held pitches' responses to their multipliers
    c0 = np.zeros((N, 4))
    q0 = np.zeros((N + 1, 4))
    r0 = np.zeros((N, nu))
    k0 = np.zeros((N, nu))
    kvr = np.empty((N, nu))
    pvr = np.empty((N + 1, nz))
    hur = np.empty((N, nu))
    dXr = np.empty((N + 1, 4))
    dUr = np.empty((N, nu))
    Sm = np.empty((N, N))
    Lh = np.zeros((N, N))
    rhs = np.empty(N)
    nuv = np.empty(N)
    held = np.empty(N, dtype=np.int64)
    nu_st = np.zeros(N + 1)
    xr = np.empty(4)
    FX = np.empty((N, 4))
    idx = np.empty(N, dtype=np.int64)
    pi = np.empty((N, 4))
    lo = np.empty((N, nu))
    hi = np.empty((N, nu))
    fixed = np.zeros((N, nu), dtype=np.int64)
    pitch = np.zeros(N + 1, dtype=np.int64)
    bnd = np.zeros((N, nu))
    mult = np.zeros((N, nu))
    ws = _workspace(N)
    for q_ in range(rows.shape[0]):
        i = rows[q_]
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
                    v = min(max(v, lo[kk, j]), hi[kk, j])
                    if kk >= 1:  # and within the rate bound of the last (both: the rate interval meets the box)
                        v = min(max(v, U[kk - 1, j] - rate[j]), U[kk - 1, j] + rate[j])
                    U[kk, j] = v
                idx[0] = kk
                _intervals(X, U, idx[:1], d, sx, su, nu, h, n_rk4, k, FX, A, B, ws)
                for j in range(4):
                    X[kk + 1, j] = FX[kk, j]
        # the guess's inputs within every bound (the primal active-set method starts there), the
        # first working set: the inputs of the guess at a bound (box, else rate); no pitch held
        for kk in range(N):
            for a in range(nu):
                v = min(max(U[kk, a], lo[kk, a]), hi[kk, a])
                if kk >= 1:
                    v = min(max(v, U[kk - 1, a] - rate[a]), U[kk - 1, a] + rate[a])
                U[kk, a] = v
                f = 1 if v >= hi[kk, a] else (-1 if v <= lo[kk, a] else 0)
                if f == 0 and kk >= 1:
                    dv = v - U[kk - 1, a]
                    f = 2 if dv >= rate[a] - _SWITCH_TOL else (-2 if dv <= -rate[a] + _SWITCH_TOL else 0)
                fixed[kk, a] = f
        for kk in range(N + 1):
            pitch[kk] = 0
        # ---- SQP: Gauss-Newton QPs with every constraint, each by a primal-dual active set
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
            for q_i in range(nq):
                kk = idx[q_i]
                for j in range(4):
                    c[kk, j] = FX[kk, j] - X[kk + 1, j]
            # the cost's gradients at the iterate (the halved cost)
            for kk in range(N + 1):
                _xref(xsb[i], rb[i], kk, xr)
                for a in range(4):
                    v = 0.0
                    for m in range(4):
                        v += (Pb[a, m] if kk == N else Qb[a, m]) * (X[kk, m] - xr[m])
                    q[kk, a] = v
            for kk in range(N):
                for a in range(nu):
                    v = 0.0
                    for m in range(nu):
                        v += Rb[a, m] * (U[kk, m] - usb[i, m])
                    r[kk, a] = v
            changed_any = False
            solved = False
            # the current point of the primal active-set method: dU = 0 (the iterate's inputs meet
            # every bound), its states through the linearized dynamics (the defects)
            for kk in range(N):
                for a in range(nu):
                    dUc[kk, a] = 0.0
            # first a primal-dual active set (every violated bound joins, every wrong multiplier
            # leaves, all at once: few iterations where it settles); if it has not settled after
            # PDAS_MAX, a primal active set from the current point (one bound at a time, never cycles)
            primal = False
            n_pdas = 0
            for _ in range(max_active):
                # ---- the equality QP of the working set
                for kk in range(N + 1):
                    for a in range(4):
                        qa[kk, a] = q[kk, a]
                    p = pitch[kk]
                    if p == 1 or p == -1:  # beyond the bound: the penalty's gradient at the iterate
                        qa[kk, 2] += p * (hl1 + slack_l2 * (p * X[kk, 2] - tmax))
                for kk in range(N):
                    for a in range(nu):
                        f = fixed[kk, a]
                        if f == 1 or f == -1:
                            bnd[kk, a] = hi[kk, a] if f > 0 else lo[kk, a]
                            kfix[kk, a] = bnd[kk, a] - U[kk, a]
                        elif f != 0:
                            kfix[kk, a] = U[kk - 1, a] + (rate[a] if f > 0 else -rate[a]) - U[kk, a]
                if not riccati(A, B, Qb, Rb, Pb, pitch, slack_l2, fixed, K, Hinv, Huu, Hux, Ps, PA, PB):
                    break
                linear_pass(A, B, c, qa, r, kfix, fixed, K, Hinv, Huu, Hux, Ps, kv, pv, hu, pc, hx)
                rollout(A, B, c, K, kv, dX, dU, zz)
                nh = int(0)  # noqa: UP018, RUF046 (numba: int64, not a literal: no second held_schur)
                for kk in range(1, N + 1):
                    if pitch[kk] == 2 or pitch[kk] == -2:
                        held[nh] = kk
                        nh += 1
                if nh > 0:
                    # the held pitches: the solution is affine in their multipliers nu (a linear
                    # cost nu_j theta_kj); their responses give S, S nu = +-tmax - theta^0
                    for j in range(nh):
                        q0[held[j], 2] = 1.0
                        linear_pass(A, B, c0, q0, r0, k0, fixed, K, Hinv, Huu, Hux, Ps, kvr, pvr, hur, pc, hx)
                        rollout(A, B, c0, K, kvr, dXr, dUr, zz)
                        q0[held[j], 2] = 0.0
                        for m in range(nh):
                            Sm[m, j] = dXr[held[m], 2]
                    for m in range(nh):
                        kk = held[m]
                        rhs[m] = (tmax if pitch[kk] > 0 else -tmax) - (X[kk, 2] + dX[kk, 2])
                    dep = held_schur(Sm, rhs, nh, Lh, nuv)
                    if dep >= 0:  # a held pitch the free inputs cannot hold
                        if primal:
                            break
                        pitch[held[dep]] //= 2  # its penalty's branch beyond the bound
                        changed_any = True
                        continue
                    for m in range(nh):
                        qa[held[m], 2] += nuv[m]
                        nu_st[held[m]] = nuv[m]
                    linear_pass(A, B, c, qa, r, kfix, fixed, K, Hinv, Huu, Hux, Ps, kv, pv, hu, pc, hx)
                    rollout(A, B, c, K, kv, dX, dU, zz)
                if not primal:
                    n_pdas += 1
                    changed = False
                    for kk in range(N):
                        for a in range(nu):
                            v = U[kk, a] + dU[kk, a]
                            dv = v - (U[kk - 1, a] + dU[kk - 1, a]) if kk >= 1 else 0.0
                            f = fixed[kk, a]
                            if f == 0:
                                if v > hi[kk, a]:
                                    fixed[kk, a] = 1
                                    changed = True
                                elif v < lo[kk, a]:
                                    fixed[kk, a] = -1
                                    changed = True
                                elif kk >= 1 and dv > rate[a]:
                                    fixed[kk, a] = 2
                                    changed = True
                                elif kk >= 1 and dv < -rate[a]:
                                    fixed[kk, a] = -2
                                    changed = True
                                continue
                            # the Q-function's gradient in this input: the held constraint's multiplier
                            v2 = _held_multiplier(hu, Huu, Hux, dU, dX, kk, a, nu, nz)
                            mult[kk, a] = v2
                            if v2 * f > 0.0:  # pulls back inside: release it
                                fixed[kk, a] = 0
                                changed = True
                            elif (f == 1 or f == -1) and kk >= 1 and abs(dv) > rate[a] + _SWITCH_TOL:
                                fixed[kk, a] = 2 if dv > 0 else -2  # at the bound, but the rate bound is broken
                                changed = True
                            elif (f == 2 or f == -2) and (v > hi[kk, a] + _SWITCH_TOL or v < lo[kk, a] - _SWITCH_TOL):
                                fixed[kk, a] = 1 if v > 0 else -1  # at the rate bound, but beyond the box
                                changed = True
                    for kk in range(1, N + 1):
                        th = X[kk, 2] + dX[kk, 2]
                        p = pitch[kk]
                        if p == 0:
                            if th > tmax:
                                pitch[kk] = 2
                                changed = True
                            elif th < -tmax:
                                pitch[kk] = -2
                                changed = True
                        elif p == 2 or p == -2:
                            s = nu_st[kk] * (1.0 if p > 0 else -1.0)
                            if s < 0.0:  # pulls inside: free
                                pitch[kk] = 0
                                changed = True
                            elif s > hl1:  # more than the penalty's slope: beyond the bound
                                pitch[kk] = p // 2
                                changed = True
                        elif p * th < tmax:  # back from beyond the bound: held there
                            pitch[kk] = 2 * p
                            changed = True
                    if not changed:
                        solved = True
                        break
                    changed_any = True
                    if n_pdas >= PDAS_MAX:  # the primal method from dU = 0, the working set where it is
                        primal = True
                        _propagate(A, B, c, dUc, dXc)
                        for kk in range(N):
                            for a in range(nu):
                                v = U[kk, a]
                                f = 1 if v >= hi[kk, a] else (-1 if v <= lo[kk, a] else 0)
                                if f == 0 and kk >= 1:
                                    dv = v - U[kk - 1, a]
                                    f = (2 if dv >= rate[a] - _SWITCH_TOL else
                                         (-2 if dv <= -rate[a] + _SWITCH_TOL else 0))
                                fixed[kk, a] = f
                        for kk in range(1, N + 1):
                            th = X[kk, 2] + dXc[kk, 2]
                            pitch[kk] = 1 if th > tmax else (-1 if th < -tmax else 0)
                    continue
                # ---- the ratio test: the longest move towards it that meets the bounds not held
                # (a rate bound is held by its later input; a pitch not held by its branch)
                alpha = 1.0
                kind = 0
                bk = -1
                ba = -1
                bs = 0
                for kk in range(N):
                    for a in range(nu):
                        f = fixed[kk, a]
                        if f == 0:
                            v = U[kk, a] + dUc[kk, a]
                            dv = dU[kk, a] - dUc[kk, a]
                            if dv > 0.0 and (hi[kk, a] - v) < alpha * dv:
                                alpha, kind, bk, ba, bs = max((hi[kk, a] - v) / dv, 0.0), 1, kk, a, 1
                            elif dv < 0.0 and (lo[kk, a] - v) > alpha * dv:
                                alpha, kind, bk, ba, bs = max((lo[kk, a] - v) / dv, 0.0), 1, kk, a, -1
                        if kk >= 1 and f != 2 and f != -2:
                            v = U[kk, a] + dUc[kk, a] - U[kk - 1, a] - dUc[kk - 1, a]
                            dv = dU[kk, a] - dUc[kk, a] - dU[kk - 1, a] + dUc[kk - 1, a]
                            if dv > 0.0 and (rate[a] - v) < alpha * dv:
                                alpha, kind, bk, ba, bs = max((rate[a] - v) / dv, 0.0), 2, kk, a, 1
                            elif dv < 0.0 and (-rate[a] - v) > alpha * dv:
                                alpha, kind, bk, ba, bs = max((-rate[a] - v) / dv, 0.0), 2, kk, a, -1
                for kk in range(1, N + 1):
                    p = pitch[kk]
                    if p == 2 or p == -2:
                        continue
                    th = X[kk, 2] + dXc[kk, 2]
                    dth = dX[kk, 2] - dXc[kk, 2]
                    for sgn in (1, -1):  # free: leaving through +-tmax; beyond: coming back to it
                        if (p == 0 or p == sgn) and (dth * sgn > 0.0 if p == 0 else dth * sgn < 0.0):
                            t = (sgn * tmax - th) / dth
                            if t < alpha:
                                alpha, kind, bk, ba, bs = max(t, 0.0), 3, kk, 0, sgn
                for kk in range(N):
                    for a in range(nu):
                        dUc[kk, a] += alpha * (dU[kk, a] - dUc[kk, a])
                for kk in range(N + 1):
                    for a in range(4):
                        dXc[kk, a] += alpha * (dX[kk, a] - dXc[kk, a])
                if kind != 0:  # blocked: the bound joins the working set
                    if kind == 1:
                        fixed[bk, ba] = bs
                    elif kind == 2:
                        if fixed[bk, ba] != 0:
                            break  # a rate bound binding with its later input at a box bound: the corner
                        fixed[bk, ba] = 2 * bs
                    else:
                        pitch[bk] = 2 * bs
                    changed_any = True
                    continue
                # ---- at the equality QP's minimizer: the working set's multipliers (the Q-function's
                # gradient in a held input; nu of a held pitch, within [0, rho_1 / 2] on its side)
                worst = 0.0
                wk = -1
                wa = -1
                for kk in range(N):
                    for a in range(nu):
                        f = fixed[kk, a]
                        if f == 0:
                            continue
                        v2 = _held_multiplier(hu, Huu, Hux, dU, dX, kk, a, nu, nz)
                        mult[kk, a] = v2
                        if v2 * f > worst:  # pulls back inside
                            worst, wk, wa = v2 * f, kk, a
                for kk in range(1, N + 1):
                    p = pitch[kk]
                    if p == 2 or p == -2:
                        s = nu_st[kk] * (1.0 if p > 0 else -1.0)
                        if -s > worst:
                            worst, wk, wa = -s, kk, -1  # pulls inside: free
                        elif s - hl1 > worst:
                            worst, wk, wa = s - hl1, kk, -2  # more than the penalty's slope: beyond
                if wk < 0:
                    solved = True
                    break
                if wa >= 0:
                    fixed[wk, wa] = 0
                elif wa == -1:
                    pitch[wk] = 0
                else:
                    pitch[wk] //= 2
                changed_any = True
            if not solved:
                break
            big = 0.0
            for kk in range(N):
                for a in range(nu):
                    f = fixed[kk, a]
                    if f == 1 or f == -1:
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
                        v = pv[kk + 1, a]
                        for m in range(4):
                            v += Ps[kk + 1, a, m] * dX[kk + 1, m]
                        for m in range(4, 4 + nu):  # (dU has nu columns)
                            v += Ps[kk + 1, a, m] * dU[kk, m - 4]
                        pi[kk, a] = v
        iters[i] = it
        if not converged:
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
            p = pitch[kk + 1]
            wo[ie[kk]] = max(p * X[kk + 1, 2] - tmax, 0.0) if p == 1 or p == -1 else 0.0
        # multipliers, casadi's convention (L = f + lam_g' g + lam_x' w, g_k = X_{k+1} - F_k; the
        # cost is not halved): lam_g_k = -2 pi_k; a held input's -2 x its Q-gradient on its bound
        # or rate row; the pitch rows (theta + e >= -tmax, theta - e <= tmax) and the slacks'
        # bounds from the held multipliers or the penalty's slope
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
            p = pitch[kk + 1]
            row = 4 * N + 2 * kk + (1 if p > 0 else 0)
            if p == 0:
                lx[ie[kk]] = -slack_l1
            elif p == 2 or p == -2:
                lg[row] = 2.0 * nu_st[kk + 1]
                lx[ie[kk]] = (2.0 * nu_st[kk + 1] if p > 0 else -2.0 * nu_st[kk + 1]) - slack_l1
            else:
                lg[row] = p * (slack_l1 + 2.0 * slack_l2 * wo[ie[kk]])
            for a in range(nu):
                f = fixed[kk, a]
                if f == 1 or f == -1:
                    if kk == 0 and rate0 >= 0 and not first and bnd[0, a] != (1.0 if f > 0 else -1.0):
                        lg[rate0 + a] = -2.0 * mult[0, a]  # the rate row holds it, not the bound
                    else:
                        lx[iu[kk, a]] = -2.0 * mult[kk, a]
                elif f != 0:
                    lg[rate0 + nu * kk + a] = -2.0 * mult[kk, a]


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
            "slack_l2": float(pb.slack_l2),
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
                     pr["n_rk4"], pr["k"], pr["tmax"], pr["rate"], pr["rate0"], pr["slack_l1"], pr["slack_l2"],
                     pr["step_tol"], pr["max_iter"], pr["max_active"], self.jac_prev, self.A_prev, self.B_prev,
                     self._w_new, self._lg_new, self._lx_new, ok, self.iterations)
        solved = rows[ok[rows]]
        self.w[solved] = self._w_new[solved]
        self.lam_g[solved] = self._lg_new[solved]
        self.lam_x[solved] = self._lx_new[solved]
        self.has_prev[solved] = True
        self.jac_prev[rows] = ok[rows]
        return solved, self._w_new[solved][:, self._u0] * su
