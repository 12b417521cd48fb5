r"""The QP of one SQP iteration of the nonlinear MPC, every constraint included, by a Riccati recursion.

The subproblem of :func:`~segctrl.controllers.mpc_nonlinear_newton.solve_newton` (scaled
units, the cost halved: the same minimizer) is, in the steps dX, dU from the iterate X, U,

.. math::

    \min\ \sum_k \tfrac12 \|X_k + dX_k - X^{ref}_k\|^2_Q + \tfrac12\|U_k + dU_k - u^{ref}\|^2_R
    + \tfrac12 \|X_N + dX_N - X^{ref}_N\|^2_P + \sum_{k=1}^N \phi(\theta_k + d\theta_k)

subject to :math:`dX_0 = 0`, :math:`dX_{k+1} = A_k dX_k + B_k dU_k + c_k`, the input boxes
:math:`lo_k \le U_k + dU_k \le hi_k` (the first relative to the last applied input), the
input-rate bounds :math:`|U_k + dU_k - U_{k-1} - dU_{k-1}| \le r` (k >= 1) and the soft pitch
bound with its slack eliminated: :math:`\phi(\theta) = \tfrac12 \rho_1 e + \tfrac12 \rho_2 e^2`,
:math:`e = \max(0, |\theta| - \theta_{max})` (the slack that minimizes the NLP's cost at that
pitch: the same solution, the slack's multiplier recovered from it).

*Stage-wise form.* The state is augmented with the last input's step,
:math:`z_k = (dX_k, dU_{k-1})` (:data:`NZ` = 6 entries, those of a missing input or rate bound zero), so that a
rate bound is a constraint of stage k alone. An *active set* fixes, per input, a box bound
(``fixed = +-1``: :math:`dU_{k,a}` = bound - U) or a rate bound (``+-2``:
:math:`dU_{k,a} = z_{k,4+a}` + U_{k-1,a} +- r - U_{k,a}), and per stage the pitch term
(``pitch = +-1``: beyond the bound, the penalty's quadratic branch; ``+-2``: held at
:math:`\pm\theta_{max}` (the kink), a pure state equality; 0: inside). For one active set
the QP is an equality-constrained LQ problem:

1. :func:`riccati` -- the backward recursion of the matrices: the policy
   :math:`dU_k = K_k z_k + k_k` (fixed inputs as given, the free ones minimizing the stage's
   Q-function), the value function's Hessians, the Q-function's Hessians;
2. :func:`linear_pass` -- the backward recursion of the linear terms (gradient, defects,
   fixed offsets); :func:`rollout` -- the forward pass;
3. the held pitches by their Schur complement: the solution is affine in their multipliers
   :math:`\nu` (a linear cost :math:`\nu_j \theta_{k_j}`), so one linear pass and rollout per
   held stage gives the sensitivity :math:`S` of the held pitches to :math:`\nu`, and
   :math:`S \nu = \pm\theta_{max} - \theta^0` (Cholesky of :math:`-S`) the multipliers; a last
   linear pass with them gives the solution and every Q-function gradient (the fixed inputs'
   multipliers).

This module is compiled with numba and has no Python-level state; the generated C of the
nonlinear MPC (:mod:`segctrl.export.c_nmpc_own`) is a transcription of it, loop for loop.
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = ["NZ", "held_schur", "linear_pass", "riccati", "rollout"]

#: Most inputs per stage (F_T, beta); the loops over the inputs run over this constant count and
#: stop at nu (the compiler unrolls them).
_NU_MAX = 2
#: The augmented state's size, 4 + 2, whatever the inputs and rate bounds (an input without a rate
#: bound, or a second input that does not exist, leaves its rows zero): loops of constant length,
#: which the compiler unrolls (1.5-2.5x faster than loops over a run-time size).
NZ = 6


@numba.njit(cache=True)
def riccati(A: np.ndarray, B: np.ndarray, Qb: np.ndarray, Rb: np.ndarray, Pb: np.ndarray,
            pitch: np.ndarray, l2: float, fixed: np.ndarray, K: np.ndarray, Hinv: np.ndarray, Huu: np.ndarray,
            Hux: np.ndarray, Ps: np.ndarray, PA: np.ndarray, PB: np.ndarray) -> bool:  # pragma: no cover
    """Backward recursion of the matrices for the active set (``fixed``, ``pitch``; see the module).

    Writes K (N, nu, NZ) (the policy's gain; a fixed input's row: zero for a box, the unit
    vector of its last step for a rate bound), Hinv (N, nu, nu) (the inverse of the free
    inputs' block of Huu, zero elsewhere), Huu (N, nu, nu), Hux (N, nu, NZ) (the Q-function's
    Hessians) and Ps (N + 1, NZ, NZ) (the value function's Hessians); PA (NZ, NZ) and PB
    (NZ, nu) are scratch. False if a free block is not positive definite.
    """
    N = fixed.shape[0]
    nu = fixed.shape[1]
    for a in range(NZ):
        for b in range(NZ):
            Ps[N, a, b] = Pb[a, b] if a < 4 and b < 4 else 0.0
    if pitch[N] == 1 or pitch[N] == -1:
        Ps[N, 2, 2] += l2
    for kk in range(N - 1, -1, -1):
        P = Ps[kk + 1]
        Ak = A[kk]
        Bk = B[kk]
        for a in range(NZ):
            # A's first two columns are e_0 and (a01, 1, 0, 0) (the intervals' Jacobians: x and
            # x_dot enter only x): these products skip their exact zeros and ones
            PA[a, 0] = P[a, 0]
            PA[a, 1] = P[a, 0] * Ak[0, 1] + P[a, 1]
            for b in range(2, 4):
                v = 0.0
                for m in range(4):
                    v += P[a, m] * Ak[m, b]
                PA[a, b] = v
            for b in range(4, NZ):
                PA[a, b] = 0.0
            for b in range(_NU_MAX):
                if b >= nu:
                    break
                v = P[a, 4 + b]
                for m in range(4):
                    v += P[a, m] * Bk[m, b]
                PB[a, b] = v
        H = Huu[kk]
        G = Hux[kk]
        for a in range(_NU_MAX):
            if a >= nu:
                break
            for b in range(_NU_MAX):
                if b >= nu:
                    break
                v = Rb[a, b] + PB[4 + a, b]
                for m in range(4):
                    v += Bk[m, a] * PB[m, b]
                H[a, b] = v
            for b in range(NZ):
                v = PA[4 + a, b]
                for m in range(4):
                    v += Bk[m, a] * PA[m, b]
                G[a, b] = v
        # the policy's gain: fixed rows as given, the free inputs minimize given them
        Kk = K[kk]
        Hi = Hinv[kk]
        n_free = 0
        for a in range(_NU_MAX):
            if a >= nu:
                break
            for b in range(_NU_MAX):
                if b >= nu:
                    break
                Hi[a, b] = 0.0
            for b in range(NZ):
                Kk[a, b] = 0.0
            f = fixed[kk, a]
            if f == 2 or f == -2:
                Kk[a, 4 + a] = 1.0
            elif f == 0:
                n_free += 1
        if n_free == 2:
            det = H[0, 0] * H[1, 1] - H[0, 1] * H[1, 0]
            if not det > 0.0 or not H[0, 0] > 0.0:
                return False
            Hi[0, 0], Hi[0, 1] = H[1, 1] / det, -H[0, 1] / det
            Hi[1, 0], Hi[1, 1] = -H[1, 0] / det, H[0, 0] / det
        elif n_free == 1:
            for a in range(_NU_MAX):
                if a >= nu:
                    break
                if fixed[kk, a] == 0:
                    if not H[a, a] > 0.0:
                        return False
                    Hi[a, a] = 1.0 / H[a, a]
        if n_free > 0:
            for b in range(NZ):
                for a in range(nu):  # PB[:, a] as scratch: G_F + H_F,fix K_fix
                    v = 0.0
                    if fixed[kk, a] == 0:
                        v = G[a, b]
                        for m in range(_NU_MAX):
                            if m >= nu:
                                break
                            if fixed[kk, m] != 0:
                                v += H[a, m] * Kk[m, b]
                    PB[b, a] = v
                for a in range(_NU_MAX):
                    if a >= nu:
                        break
                    if fixed[kk, a] == 0:
                        v = 0.0
                        for m in range(_NU_MAX):
                            if m >= nu:
                                break
                            v -= Hi[a, m] * PB[b, m]
                        Kk[a, b] = v
        # the value function: Q + A'PA + K'G + G'K + K'HK (any policy), symmetric
        Pn = Ps[kk]
        for a in range(NZ):
            for b in range(a, NZ):
                v = 0.0
                if a < 4 and b < 4:
                    v = Qb[a, b]
                    if a == 0:
                        v += PA[0, b]
                    elif a == 1:
                        v += Ak[0, 1] * PA[0, b] + PA[1, b]
                    else:
                        for m in range(4):
                            v += Ak[m, a] * PA[m, b]
                for m in range(_NU_MAX):
                    if m >= nu:
                        break
                    v += Kk[m, a] * G[m, b] + G[m, a] * Kk[m, b]
                    for j in range(_NU_MAX):
                        if j >= nu:
                            break
                        v += Kk[m, a] * H[m, j] * Kk[j, b]
                Pn[a, b] = v
                Pn[b, a] = v
        if kk >= 1 and (pitch[kk] == 1 or pitch[kk] == -1):
            Pn[2, 2] += l2
    return True


@numba.njit(cache=True)
def linear_pass(A: np.ndarray, B: np.ndarray, c: np.ndarray, q: np.ndarray, r: np.ndarray,
                kfix: np.ndarray, fixed: np.ndarray, K: np.ndarray, Hinv: np.ndarray, Huu: np.ndarray,
                Hux: np.ndarray, Ps: np.ndarray, kv: np.ndarray, pv: np.ndarray, hu: np.ndarray,
                pc: np.ndarray, hx: np.ndarray) -> None:  # pragma: no cover - compiled
    """Backward recursion of the linear terms for the matrices of :func:`riccati`.

    q (N + 1, 4) and r (N, nu) are the cost's gradients in dX and dU at zero step, c (N, 4)
    the defects, kfix (N, nu) the fixed inputs' offsets. Writes the policy's offsets kv
    (N, nu), the value function's gradients pv (N + 1, NZ) and the Q-function's gradients
    in dU at zero stage state and step, hu (N, nu); pc, hx (NZ,) are scratch.
    """
    N = kv.shape[0]
    nu = kv.shape[1]
    for a in range(NZ):
        pv[N, a] = q[N, a] if a < 4 else 0.0
    for kk in range(N - 1, -1, -1):
        P = Ps[kk + 1]
        Ak = A[kk]
        Bk = B[kk]
        for a in range(NZ):
            v = pv[kk + 1, a]
            for m in range(4):
                v += P[a, m] * c[kk, m]
            pc[a] = v
        for a in range(_NU_MAX):
            if a >= nu:
                break
            v = r[kk, a] + pc[4 + a]
            for m in range(4):
                v += Bk[m, a] * pc[m]
            hu[kk, a] = v
        for a in range(NZ):
            v = 0.0
            if a < 4:
                v = q[kk, a]
                for m in range(4):
                    v += Ak[m, a] * pc[m]
            hx[a] = v
        for a in range(_NU_MAX):
            if a >= nu:
                break
            if fixed[kk, a] != 0:
                kv[kk, a] = kfix[kk, a]
        for a in range(_NU_MAX):
            if a >= nu:
                break
            if fixed[kk, a] == 0:
                v = 0.0
                for m in range(_NU_MAX):
                    if m >= nu:
                        break
                    w = hu[kk, m]
                    if fixed[kk, m] == 0:
                        for j in range(_NU_MAX):
                            if j >= nu:
                                break
                            if fixed[kk, j] != 0:
                                w += Huu[kk, m, j] * kv[kk, j]
                        v -= Hinv[kk, a, m] * w
                kv[kk, a] = v
        for a in range(NZ):
            v = hx[a]
            for m in range(_NU_MAX):
                if m >= nu:
                    break
                v += K[kk, m, a] * hu[kk, m] + Hux[kk, m, a] * kv[kk, m]
                for j in range(_NU_MAX):
                    if j >= nu:
                        break
                    v += K[kk, m, a] * Huu[kk, m, j] * kv[kk, j]
            pv[kk, a] = v


@numba.njit(cache=True)
def rollout(A: np.ndarray, B: np.ndarray, c: np.ndarray, K: np.ndarray, kv: np.ndarray,
            dX: np.ndarray, dU: np.ndarray, z: np.ndarray) -> None:  # pragma: no cover - compiled
    """The step from the policy: z_0 = 0, dU_k = K_k z_k + kv_k, dX_{k+1} = A dX + B dU + c;
    z (NZ,) is scratch."""
    N = dU.shape[0]
    nu = dU.shape[1]
    for a in range(NZ):
        z[a] = 0.0
    for j in range(4):
        dX[0, j] = 0.0
    for kk in range(N):
        for a in range(_NU_MAX):
            if a >= nu:
                break
            v = kv[kk, a]
            for m in range(NZ):
                v += K[kk, a, m] * z[m]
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
        for a in range(4):
            z[a] = dX[kk + 1, a]
        for a in range(4, NZ):  # (a missing second input's entry zero: dU has nu columns)
            z[a] = dU[kk, a - 4] if a - 4 < nu else 0.0


@numba.njit(cache=True)
def held_schur(S: np.ndarray, rhs: np.ndarray, nh: int, L: np.ndarray, nu_out: np.ndarray) -> int:  # pragma: no cover
    """Solve S nu = rhs for the nh held pitches (S symmetric negative definite: Cholesky of -S).

    Returns -1, or the first held pitch that depends on the ones before it (a pivot of -S below
    1e-10 of its diagonal: the inputs left free cannot hold it), nu_out then undefined."""
    for j in range(nh):
        d = -S[j, j]
        for m in range(j):
            d -= L[j, m] * L[j, m]
        if not d > 1e-10 * max(-S[j, j], 1e-300):
            return j
        L[j, j] = math.sqrt(d)
        for i in range(j + 1, nh):
            v = -S[i, j]
            for m in range(j):
                v -= L[i, m] * L[j, m]
            L[i, j] = v / L[j, j]
    for i in range(nh):  # -S nu = -rhs
        v = -rhs[i]
        for m in range(i):
            v -= L[i, m] * nu_out[m]
        nu_out[i] = v / L[i, i]
    for i in range(nh - 1, -1, -1):
        v = nu_out[i]
        for m in range(i + 1, nh):
            v -= L[m, i] * nu_out[m]
        nu_out[i] = v / L[i, i]
    return -1
