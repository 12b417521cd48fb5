"""The batched linear MPC's sample, compiled: one call per sample for every run of a chunk.

:class:`~segctrl.controllers.mpc_batch.BatchLinearMPC` calls :func:`mpc_pre` (the references,
the LQR plan and its constraint check: the command of every run whose plan is feasible),
then solves the QP of the remaining runs -- with the compiled dual active-set method
(:func:`mpc_qp`, the condensed QP of :class:`~segctrl.controllers.mpc_batch.CondensedQP`) or,
as the reference, each run's own OSQP solver from Python -- and then :func:`mpc_post` (the
MPC's own rate and magnitude saturation and the moving position reference). Each run's
arithmetic uses only its own row, so its command does not depend on the other runs of its
chunk.

Row codes written by :func:`mpc_pre` and :func:`mpc_qp` (:data:`CODE_NAMES`): a tipped run
(not commanded), the LQR plan, a QP to solve, the QP solved, a non-finite measurement (the
target input), and the fallbacks of a failed QP (the saturated LQR law).

This module imports numba at import time (``cache=True``: compiled once per machine).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from segctrl.controllers.qp_batch import MAX_ITER, SOLVED, solve_one

__all__ = [
    "CODE_NAMES",
    "NEED_QP",
    "NONFINITE_Y",
    "PLAN",
    "QP_INFEASIBLE",
    "QP_MAX_ITER",
    "QP_NONFINITE",
    "QP_SOLVED",
    "TIPPED",
    "mpc_post",
    "mpc_pre",
    "mpc_qp",
]

TIPPED, PLAN, NEED_QP, QP_SOLVED, NONFINITE_Y, QP_MAX_ITER, QP_INFEASIBLE, QP_NONFINITE = range(8)
#: Row code -> what happened (the fallback reasons are the per-run path's texts).
CODE_NAMES = {TIPPED: "tipped", PLAN: "LQR plan", NEED_QP: "QP", QP_SOLVED: "QP solved",
              NONFINITE_Y: "non-finite measurement", QP_MAX_ITER: "maximum iterations reached",
              QP_INFEASIBLE: "primal infeasible", QP_NONFINITE: "non-finite solution"}
_CODE_MAX_ITER, _CODE_INFEASIBLE = QP_MAX_ITER, QP_INFEASIBLE
_ST_SOLVED, _ST_MAX_ITER = SOLVED, MAX_ITER
_INF = 1e30


@numba.njit(cache=True)
def mpc_pre(w: np.ndarray, lean: float, live: np.ndarray, x_ref: np.ndarray, u_prev: np.ndarray, first: bool,
            tm: np.ndarray, u_bound: np.ndarray, sx: np.ndarray, su: np.ndarray, emax: float, shortcut: bool,
            plan_u: np.ndarray, plan_theta: np.ndarray, has_rate: bool, rate_scaled: np.ndarray, tmax: float,
            u: np.ndarray, xs: np.ndarray, us: np.ndarray, dx0: np.ndarray,
            code: np.ndarray) -> None:  # pragma: no cover - compiled
    """Targets, references and the LQR plan of every run (``LinearMPC._solve``'s shortcut, run by run).

    Writes u (n, m) for the runs it decides (the plan, a non-finite measurement: the target
    input, a tipped run: its last input), xs (n, 4), us (n, m), dx0 (n, 4) and code (n,);
    clips x_ref (n,) to the measured position.
    """
    n = w.shape[0]
    nu = u.shape[1]
    N = plan_u.shape[0]
    for i in range(n):
        r = w[i, 4] if math.isfinite(w[i, 4]) else 0.0
        for c in range(4):
            xs[i, c] = tm[c, 0] * r + tm[c, 1] * lean
        for j in range(nu):
            v = tm[4 + j, 0] * r + tm[4 + j, 1] * lean
            us[i, j] = min(max(v, -u_bound[j]), u_bound[j])
        if not live[i]:
            code[i] = TIPPED
            for j in range(nu):
                u[i, j] = u_prev[i, j]
            continue
        finite = True
        for c in range(4):
            if not math.isfinite(w[i, c]):
                finite = False
        if not finite:
            code[i] = NONFINITE_Y
            for j in range(nu):
                u[i, j] = us[i, j]
            continue
        x_ref[i] = min(max(x_ref[i], w[i, 0] - emax), w[i, 0] + emax)
        xs[i, 0] = x_ref[i]
        for c in range(4):
            dx0[i, c] = (w[i, c] - xs[i, c]) / sx[c]
        code[i] = NEED_QP
        if not shortcut:
            continue
        ok = True
        for k in range(N):
            for j in range(nu):
                du = plan_u[k, j, 0] * dx0[i, 0] + plan_u[k, j, 1] * dx0[i, 1] + plan_u[k, j, 2] * dx0[i, 2] \
                    + plan_u[k, j, 3] * dx0[i, 3]
                if abs(us[i, j] / su[j] + du) > 1.0:
                    ok = False
                if has_rate:
                    if k > 0:
                        dl = plan_u[k - 1, j, 0] * dx0[i, 0] + plan_u[k - 1, j, 1] * dx0[i, 1] \
                            + plan_u[k - 1, j, 2] * dx0[i, 2] + plan_u[k - 1, j, 3] * dx0[i, 3]
                        if abs(du - dl) > rate_scaled[j]:
                            ok = False
                    elif not first and abs(du - (u_prev[i, j] - us[i, j]) / su[j]) > rate_scaled[j]:
                        ok = False
            th = plan_theta[k, 0] * dx0[i, 0] + plan_theta[k, 1] * dx0[i, 1] + plan_theta[k, 2] * dx0[i, 2] \
                + plan_theta[k, 3] * dx0[i, 3] + xs[i, 2] / sx[2]
            if abs(th) > tmax:
                ok = False
            if not ok:
                break
        if ok:
            code[i] = PLAN
            for j in range(nu):
                du0 = plan_u[0, j, 0] * dx0[i, 0] + plan_u[0, j, 1] * dx0[i, 1] + plan_u[0, j, 2] * dx0[i, 2] \
                    + plan_u[0, j, 3] * dx0[i, 3]
                u[i, j] = us[i, j] + du0 * su[j]


@numba.njit(cache=True)
def mpc_qp(w: np.ndarray, u_prev: np.ndarray, first: bool, xs: np.ndarray, us: np.ndarray, dx0: np.ndarray,
           code: np.ndarray, su: np.ndarray, sx: np.ndarray, K: np.ndarray, rate_scaled: np.ndarray, tmax: float,
           C: np.ndarray, M: np.ndarray, S: np.ndarray, Z: np.ndarray, zc: np.ndarray, D: np.ndarray,
           lo0: np.ndarray, hi0: np.ndarray, rows: np.ndarray, shift: np.ndarray, tol: float, max_iter: int,
           active: np.ndarray, u: np.ndarray, iters: np.ndarray,
           z_out: np.ndarray) -> None:  # pragma: no cover - compiled
    """The condensed QP of every run coded NEED_QP (then QP_SOLVED or a fallback code), and active (n, m).

    z_out (n, N m + N) receives the condensed solution (scaled input moves, slacks) of each solved run.

    ``rows`` = [ubound start, rate start (-1: none), theta_lo start, theta_hi start, eps start] of
    the condensed inequality rows; a run whose QP failed gets the LQR law ``us - K (y - xs)``
    (the MPC's saturation follows in :func:`mpc_post`) and an empty start set.
    """
    n = w.shape[0]
    nu = u.shape[1]
    m, nr = C.shape
    N = nr // (nu + 1)  # the variables: N moves of nu inputs, N slacks
    lo = np.empty(m)
    hi = np.empty(m)
    z0 = np.empty(nr)
    z = np.empty(nr)
    y = np.empty(m)
    start = np.empty(m, dtype=np.int8)
    act_out = np.empty(m, dtype=np.int8)
    r_ub, r_rate, r_tlo, r_thi, r_eps = rows[0], rows[1], rows[2], rows[3], rows[4]
    for i in range(n):
        if code[i] != NEED_QP:
            if code[i] == PLAN or code[i] == NONFINITE_Y:
                for k in range(m):
                    active[i, k] = 0
            continue
        for k in range(nr):
            z0[k] = Z[k, 0] * dx0[i, 0] + Z[k, 1] * dx0[i, 1] + Z[k, 2] * dx0[i, 2] + Z[k, 3] * dx0[i, 3] + zc[k]
        for k in range(m):
            sh = D[k, 0] * dx0[i, 0] + D[k, 1] * dx0[i, 1] + D[k, 2] * dx0[i, 2] + D[k, 3] * dx0[i, 3]
            lo[k] = lo0[k]
            hi[k] = hi0[k]
            if k >= r_ub and k < r_ub + N * nu:
                j = (k - r_ub) % nu
                lo[k] = -1.0 - us[i, j] / su[j]
                hi[k] = 1.0 - us[i, j] / su[j]
            elif r_rate >= 0 and k >= r_rate and k < r_rate + nu:
                j = k - r_rate
                if first:
                    lo[k] = -_INF
                    hi[k] = _INF
                else:
                    dprev = (u_prev[i, j] - us[i, j]) / su[j]
                    lo[k] = dprev - rate_scaled[j]
                    hi[k] = dprev + rate_scaled[j]
            elif k >= r_tlo and k < r_tlo + N:
                lo[k] = -tmax - xs[i, 2] / sx[2]
            elif k >= r_thi and k < r_thi + N:
                hi[k] = tmax - xs[i, 2] / sx[2]
            lo[k] -= sh
            hi[k] -= sh
            start[k] = -1 if k >= r_eps else active[i, shift[k]]
        st, it = solve_one(C, M, S, z0, lo, hi, start, tol, max_iter, z, y, act_out)
        iters[i] = it
        finite = True
        for j in range(nu):
            if not math.isfinite(z[j]):
                finite = False
        if st == _ST_SOLVED and finite:
            code[i] = QP_SOLVED
            for j in range(nu):
                u[i, j] = us[i, j] + z[j] * su[j]
            for k in range(m):
                active[i, k] = act_out[k]
            for k in range(nr):
                z_out[i, k] = z[k]
            continue
        code[i] = QP_NONFINITE if st == _ST_SOLVED else (_CODE_MAX_ITER if st == _ST_MAX_ITER else _CODE_INFEASIBLE)
        for k in range(m):
            active[i, k] = 0
        for j in range(nu):
            s = us[i, j]
            for c in range(4):
                s -= K[j, c] * (w[i, c] - xs[i, c])
            u[i, j] = s


@numba.njit(cache=True)
def mpc_post(w: np.ndarray, u: np.ndarray, u_prev: np.ndarray, first: bool, u_bound: np.ndarray,
             rate_bound: np.ndarray, x_ref: np.ndarray, dt: float, index: np.ndarray,
             out: np.ndarray) -> None:  # pragma: no cover - compiled
    """The MPC's saturation (rate from the last command, then magnitude) into out (n, 2) at ``index``;
    u_prev (n, m) becomes the saturated command and the position reference moves at the speed command."""
    n, nu = u.shape
    for i in range(n):
        for j in range(nu):
            v = u[i, j]
            if not first:
                v = min(max(v, u_prev[i, j] - rate_bound[j]), u_prev[i, j] + rate_bound[j])
            v = min(max(v, -u_bound[j]), u_bound[j])
            out[i, index[j]] = v
            u_prev[i, j] = v
        r = w[i, 4] if math.isfinite(w[i, 4]) else 0.0
        x_ref[i] += r * dt
