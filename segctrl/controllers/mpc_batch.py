r"""The linear MPC stepped for all runs of a chunk at once: a kernel policy.

:class:`BatchLinearMPC` is the :class:`~segctrl.simulate.kernel.Policy` the engine's loop
(:func:`~segctrl.simulate.kernel.run_numpy`) uses for a
:class:`~segctrl.controllers.mpc_linear.LinearMPC` on a chunk of n runs. Each sample it
does, for every run at once, what ``LinearMPC.step`` does for one -- in compiled code
(:mod:`segctrl.controllers.mpc_batch_kernel`, one call per sample and stage below):

1. the steady-state target of the speed command and the measured rider lean, the moving
   position reference kept within ``position_error_max`` of the measured position
   (:meth:`~segctrl.controllers.mpc_common.MPCBase.references`);
2. the LQR plan over the horizon from each run's deviation (with the DARE terminal cost it
   is the QP's unconstrained optimum, see ``LinearMPC._unconstrained_plan``) and the check,
   for all runs, that it meets the input, input-rate and soft pitch bounds -- where it
   does, its first move *is* the QP's solution and no solver runs;
3. only for the runs where a constraint binds, the QP. By default (setting ``batch_qp =
   "active_set"``) the *condensed* QP (:class:`CondensedQP`: the states eliminated through
   the dynamics, variables the scaled input moves and the pitch slacks, the same cost and
   inequality rows as the OSQP problem) for all those runs in one compiled call of the dual
   active-set method (:class:`~segctrl.controllers.qp_batch.DenseQP`), each run started from
   its previous sample's active set moved one stage ahead; it is exact to rounding where OSQP
   is exact to its tolerance. With ``batch_qp = "osqp"`` (the reference): each such run has its
   own copy of the controller (sharing the QP matrices) with its own OSQP solver, warm started
   from that run's last solution exactly as the per-run path (``LinearMPC._solve``);
4. the same fallbacks as ``MPCBase.step`` (a failed solve or non-finite solution: the
   saturated LQR law, that run's warm start forgotten; a non-finite measurement: the
   target input), counted per reason in :attr:`BatchLinearMPC.fallback_reasons_`;
5. the MPC's own rate and magnitude saturation of the command.

Each run's arithmetic involves only its own row (loops over runs, no matrix product over
runs), so a run's command does not depend on the other runs of its chunk. A controller with
a per-solve wall-time limit (``time_limit``) is not batched (its verdict depends on the
wall time of each run's own solve): ``batch_policy`` returns None and the engine steps it
run by run.
"""

from __future__ import annotations

import math
import time
import weakref
from collections import Counter
from typing import Any

import numpy as np
from numpy.typing import NDArray

from segctrl.controllers import mpc_batch_kernel as kb
from segctrl.controllers.qp_batch import DenseQP, matmul
from segctrl.simulate.kernel import Policy

__all__ = ["BatchLinearMPC", "CondensedQP", "LinearKernel", "condensed_qp"]


class CondensedQP:
    r"""The linear MPC's QP with the states eliminated: variables ``zr = [du (N m), eps (N)]`` (scaled).

    Built from the OSQP problem of :class:`~segctrl.controllers.mpc_linear.LinearMPC` itself
    (its :meth:`~segctrl.controllers.mpc_linear.LinearMPC.solver_problem`: H, q, A and the bound
    rows), so both solve the same QP: the equality rows
    (initial state and dynamics) give the states as ``x = X0 dx0 + Xu du``, i.e. the full
    variable ``z = T zr + T0 dx0``; then the Hessian is ``T' H T``, the centre (unconstrained
    optimum) ``zr0 = Z dx0 + zc``, and the inequality rows ``A_in z`` become ``C zr + D dx0``
    with ``C = A_in T``, ``D = A_in T0``.

    Parameters
    ----------
    mpc : LinearMPC
        A designed controller (not modified).

    Attributes
    ----------
    qp : DenseQP
        The condensed problem, ``n = N m + N`` variables, ``m`` = the OSQP inequality rows.
    Z : ndarray of shape (n, 4)
    zc : ndarray of shape (n,)
        The centre is ``dx0 @ Z.T + zc`` for scaled initial deviations dx0 (B, 4).
    D : ndarray of shape (m, 4)
        The inequality rows' dependence on dx0 (the pitch rows).
    shift : ndarray of int of shape (m,)
        The rows moved one stage ahead (row i of the next sample is row ``shift[i]`` of this one).
    eps_rows : slice
        The rows ``eps_k >= 0``.
    T, T0 : ndarray of shape (nz, n), (nz, 4)
        The full (OSQP) variable ``z = T zr + T0 dx0`` of a condensed solution zr (:meth:`full_solution`).
    """

    def __init__(self, mpc: Any) -> None:
        import scipy.sparse.linalg as spla

        pb = mpc.solver_problem()
        H, A = pb.H, pb.A.tocsr()
        N = int(pb.horizon)
        nxv, nuv, nz = pb.n_state_vars, pb.n_input_vars, pb.n_vars
        neq = nxv  # initial state and dynamics rows come first
        nr = nz - nxv
        Ax = A[:neq, :nxv].tocsc()
        Bu = A[:neq, nxv:nxv + nuv].toarray()
        # Ax x + Bu du = [-dx0; 0]:  x = X0 dx0 + Xu du
        lu = spla.splu(Ax)
        e0 = np.zeros((neq, 4))
        e0[:4] = -np.eye(4)
        T = np.zeros((nz, nr))
        T[:nxv, :nuv] = -lu.solve(Bu)
        T[nxv:, :] = np.eye(nr)
        T0 = np.zeros((nz, 4))
        T0[:nxv] = lu.solve(e0)
        Ain = A[neq:]
        # dense products in compiled loops (qp_batch.matmul): BLAS's bits depend on its thread count
        Tt = np.ascontiguousarray(T.T)
        self.qp = DenseQP(matmul(Tt, np.asarray(H @ T)), np.asarray(Ain @ T))
        self.Z = -matmul(self.qp.G_inv, matmul(Tt, np.asarray(H @ T0)))
        self.zc = -matmul(self.qp.G_inv, matmul(Tt, np.asarray(pb.q, dtype=float).reshape(-1, 1)))[:, 0]
        self.D = np.ascontiguousarray(Ain @ T0)
        self.lo0 = np.array(pb.l[neq:], dtype=float)
        self.hi0 = np.array(pb.u[neq:], dtype=float)
        m = self.qp.m
        self.eps_rows = slice(m - N, m)
        rate = pb.rows_rate.start - neq if pb.rows_rate is not None else -1
        self.rows = np.array([pb.rows_input.start - neq, rate, pb.rows_theta_lo.start - neq,
                              pb.rows_theta_hi.start - neq, m - N], dtype=np.int64)
        self.shift = np.asarray(pb.shift_dual[neq:], dtype=np.int64) - neq
        self.T, self.T0 = T, T0

    def full_solution(self, zr: NDArray[np.float64], dx0: NDArray[np.float64]) -> NDArray[np.float64]:
        """The OSQP problem's variable z (nz,) (scaled states, moves, slacks) of the condensed
        solution zr (n,) from the scaled initial deviation dx0 (4,)."""
        return self.T @ zr + self.T0 @ dx0


#: The condensed QP of each problem (design data: built once per design, shared by its run copies).
_CONDENSED: weakref.WeakKeyDictionary[Any, CondensedQP] = weakref.WeakKeyDictionary()


def condensed_qp(mpc: Any) -> CondensedQP:
    """The design's :class:`CondensedQP`, built once per design (its :meth:`solver_problem`)."""
    pb = mpc.solver_problem()
    cq = _CONDENSED.get(pb)
    if cq is None:
        cq = _CONDENSED[pb] = CondensedQP(mpc)
    return cq


class LinearKernel:
    """The linear MPC's sample in compiled code for the runs of a chunk
    (:mod:`~segctrl.controllers.mpc_batch_kernel`): what :class:`BatchLinearMPC` does for many runs
    and ``LinearMPC.step`` (setting ``solver = "active_set"``) for one, so both take the same
    targets, LQR-plan decisions, bounds, warm start (each run's last active set moved one stage
    ahead), fallback decisions and arithmetic.

    Parameters
    ----------
    mpc : LinearMPC
        A designed controller (not modified).
    condensed : bool
        Build the condensed QP now (else at the first :meth:`qp`).

    Attributes
    ----------
    m, n_vars : int
        Inequality rows and variables of the condensed QP (0 until it is built).
    """

    def __init__(self, mpc: Any, *, condensed: bool = True) -> None:
        pb = mpc.solver_problem()
        self._mpc = mpc
        N, nu = int(pb.horizon), int(pb.n_inputs)
        self._pre = (np.array(pb.target_map, dtype=float), np.array(pb.u_bound, dtype=float),
                     np.array(pb.state_scale, dtype=float), np.array(pb.input_scale, dtype=float),
                     float(pb.position_error_max), bool(pb.shortcut),
                     np.array(pb.plan_u).reshape(N, nu, 4),  # du[k, j] = plan_u[k, j] . dx0
                     np.array(pb.plan_x[6::4]),              # theta_k, k = 1..N, from dx0
                     bool(pb.has_rate), np.array(pb.rate_scaled, dtype=float), float(pb.theta_max_scaled))
        self._qp: tuple[Any, ...] | None = None
        self.m = self.n_vars = 0
        if condensed:
            self._condense()

    def _condense(self) -> tuple[Any, ...]:
        if self._qp is None:
            pb = self._mpc.solver_problem()
            cq = condensed_qp(self._mpc)
            self.m, self.n_vars = cq.qp.m, cq.qp.n
            self._qp = (np.array(pb.input_scale, dtype=float), np.array(pb.state_scale, dtype=float),
                        np.array(pb.gain, dtype=float), np.array(pb.rate_scaled, dtype=float),
                        float(pb.theta_max_scaled), cq.qp.C, cq.qp.M, cq.qp.S, cq.Z, cq.zc, cq.D, cq.lo0, cq.hi0,
                        cq.rows, cq.shift, cq.qp.tol, cq.qp.max_iter)
        return self._qp

    def pre(self, w: NDArray[np.float64], lean: float, live: NDArray[np.bool_], x_ref: NDArray[np.float64],
            u_prev: NDArray[np.float64], first: bool, u: NDArray[np.float64], xs: NDArray[np.float64],
            us: NDArray[np.float64], dx0: NDArray[np.float64], code: NDArray[np.int64]) -> None:
        """Targets, references and the LQR plan's check of every run
        (:func:`~segctrl.controllers.mpc_batch_kernel.mpc_pre`).

        Parameters
        ----------
        w : ndarray of shape (n, 5)
            Measured states (m, m/s, rad, rad/s) and speed commands (m/s).
        lean : float
            Measured rider lean (rad).
        live : ndarray of bool of shape (n,)
            Runs still upright.
        x_ref : ndarray of shape (n,)
            Position references (m), clipped to the measured positions in place.
        u_prev : ndarray of shape (n, m)
            Last applied inputs; ignored where ``first``.
        first : bool
        u, xs, us, dx0, code : ndarray of shape (n, m), (n, 4), (n, m), (n, 4), (n,)
            Outputs: the first moves of the runs decided here (the LQR plan, a non-finite
            measurement, a tipped run), targets, scaled initial deviations, row codes.
        """
        (tm, ub, sx, su, emax, shortcut, plan_u, plan_theta, has_rate, rate, tmax) = self._pre
        kb.mpc_pre(w, lean, live, x_ref, u_prev, first, tm, ub, sx, su, emax, shortcut, plan_u, plan_theta, has_rate,
                   rate, tmax, u, xs, us, dx0, code)

    def pre_targets(self, w: NDArray[np.float64], xs: NDArray[np.float64], us: NDArray[np.float64],
                    u_prev: NDArray[np.float64], first: bool, u: NDArray[np.float64], xs_out: NDArray[np.float64],
                    us_out: NDArray[np.float64], dx0: NDArray[np.float64], code: NDArray[np.int64]) -> None:
        """:meth:`pre` for one run whose targets are given: ``xs`` (4,) (its position the reference)
        and ``us`` (m,), as ``LinearMPC.solve`` takes them (``MPCBase.references``), instead of
        the speed command, the rider lean and the position reference.

        The same compiled call: its target map is the given targets (times a unit command, no
        lean), the reference's clip is open, so ``xs_out``, ``us_out`` are ``xs``, ``us`` exactly
        (``us`` within the input bounds) and the LQR plan is checked by the batched path's own
        arithmetic. ``w`` (1, 5) is overwritten in its command column.
        """
        (tm, ub, sx, su, _, shortcut, plan_u, plan_theta, has_rate, rate, tmax) = self._pre
        given = np.zeros_like(tm)
        given[:4, 0] = xs
        given[4:, 0] = us
        w[0, 4] = 1.0
        x_ref = np.array([xs[0]])
        kb.mpc_pre(w, 0.0, np.ones(1, dtype=np.bool_), x_ref, u_prev, first, given, ub, sx, su, math.inf, shortcut,
                   plan_u, plan_theta, has_rate, rate, tmax, u, xs_out, us_out, dx0, code)

    def qp(self, w: NDArray[np.float64], u_prev: NDArray[np.float64], first: bool, xs: NDArray[np.float64],
           us: NDArray[np.float64], dx0: NDArray[np.float64], code: NDArray[np.int64],
           active: NDArray[np.int8], u: NDArray[np.float64], iters: NDArray[np.int64],
           z_out: NDArray[np.float64]) -> None:
        """The condensed QP of every run coded ``NEED_QP`` by the compiled dual active-set method
        (:func:`~segctrl.controllers.mpc_batch_kernel.mpc_qp`); the other runs' start sets emptied
        where their step was the LQR plan.

        Parameters
        ----------
        w, u_prev, first, xs, us, dx0 :
            As for and from :meth:`pre`.
        code : ndarray of int64 of shape (n,)
            ``NEED_QP`` rows become ``QP_SOLVED`` or a fallback code.
        active : ndarray of int8 of shape (n, m_rows)
            Each run's last active set (its start set), updated.
        u, iters, z_out : ndarray of shape (n, m), (n,), (n, n_vars)
            Outputs: the first moves (the unsaturated LQR law where a QP failed), the iterations,
            the condensed solutions (written for the solved rows).
        """
        (su, sx, K, rate, tmax, C, M, S, Z, zc, D, lo0, hi0, rows, shift, tol, max_iter) = self._condense()
        kb.mpc_qp(w, u_prev, first, xs, us, dx0, code, su, sx, K, rate, tmax, C, M, S, Z, zc, D, lo0, hi0, rows,
                  shift, tol, max_iter, active, u, iters, z_out)


class BatchLinearMPC(Policy):
    """A :class:`~segctrl.controllers.mpc_linear.LinearMPC` on n runs at once (see the module docstring).

    Parameters
    ----------
    mpc : LinearMPC
        The designed controller (not modified; with ``batch_qp = "osqp"`` each run that needs a
        QP gets its own copy).

    Attributes
    ----------
    steps_ : int
        Run-steps commanded (upright runs x samples).
    unconstrained_steps_ : int
        Run-steps whose LQR plan met every constraint (no QP).
    qp_steps_ : int
        Run-steps solved by the QP solver (``batch_qp``: the compiled active-set method or OSQP).
    fallbacks_ : int
        Run-steps whose input came from the fallback.
    fallback_reasons_ : Counter
        Why (solver status, "non-finite solution", "non-finite measurement").
    iterations_ : list of int
        Solver iterations of each QP step (OSQP's, or the active-set method's additions and drops).
    batch_times_ : list of float
        Wall time (s) of each sample's command for all n runs.
    """

    #: the engine integrates the chunk's plant intervals in one compiled call (numba installed)
    compiled_interval = True
    #: its prediction reads one rider lean for all the chunk's runs (set_rider_lean)
    measures_lean = True

    def __init__(self, mpc: Any) -> None:
        pb = mpc.solver_problem()
        self.mpc = mpc
        self.nu = int(pb.n_inputs)
        self.index = np.asarray(pb.input_index, dtype=np.int64)
        self.N = int(pb.horizon)
        self.dt = float(pb.dt)
        self.K = np.array(pb.gain, dtype=float)
        self.u_bound = np.array(pb.u_bound, dtype=float)
        self.rate_bound = np.array(pb.rate_bound, dtype=float)
        self.solver = str(mpc.settings.batch_qp)
        self.kernel = LinearKernel(mpc, condensed=self.solver == "active_set")
        self.condensed = condensed_qp(mpc) if self.solver == "active_set" else None
        self.lean = 0.0
        self.reset(0)

    # ------------------------------------------------------------------ protocol
    def reset(self, n: int) -> None:
        self.n = int(n)
        self.x_ref = np.zeros(n)
        self.u_prev = np.zeros((n, self.nu))
        self.first = True
        self.slots: dict[int, Any] = {}
        # the scaled deviation whose LQR plan is a run's warm start (NaN: the slot's own state)
        self.plan_dx0 = np.full((n, 4), np.nan)
        self.upright = np.ones(n, dtype=bool)
        self.steps_ = 0
        self.unconstrained_steps_ = 0
        self.qp_steps_ = 0
        self.fallbacks_ = 0
        self.fallback_reasons_: Counter[str] = Counter()
        self.iterations_: list[int] = []
        self.batch_times_: list[float] = []
        # each run's last active set of the condensed QP (its next start set, moved one stage)
        self.active = np.zeros((n, self.kernel.m), dtype=np.int8)
        self._z = np.zeros((n, self.kernel.n_vars))
        self._xs = np.zeros((n, 4))
        self._us = np.zeros((n, self.nu))
        self._dx0 = np.zeros((n, 4))
        self._code = np.zeros(n, dtype=np.int64)
        self._iters = np.zeros(n, dtype=np.int64)

    def set_rider_lean(self, lean: float) -> None:
        """Measured rider lean (rad), the same for every run (as ``MPCBase.set_rider_lean``)."""
        value = float(lean)
        self.lean = value if math.isfinite(value) else 0.0

    def set_upright(self, alive: NDArray[np.bool_]) -> None:
        """Runs still upright: a tipped run's command is not applied, so it is not solved (it holds
        its last input) nor counted."""
        self.upright = np.asarray(alive, dtype=bool).copy()

    def take(self, idx: NDArray[np.int64]) -> Policy:
        raise NotImplementedError("BatchLinearMPC does not support the kernel's compaction")

    def _slot(self, i: int) -> Any:
        """Run i's own controller copy (its OSQP solver and warm start), made at its first QP."""
        slot = self.slots.get(i)
        if slot is None:
            # shares the design's matrices (a clone would redesign); reset: its own fresh OSQP solver,
            # as the per-run path's reset gives each run
            slot = self.mpc.run_copy()
            self.slots[i] = slot
        if np.isfinite(self.plan_dx0[i, 0]):  # its last step was the LQR plan: that is its warm start
            slot.adopt_plan(*slot.plan_solution(self.plan_dx0[i]))
            self.plan_dx0[i] = np.nan
        return slot

    def _fallback(self, rows: NDArray[np.intp], reason: str) -> None:
        self.fallbacks_ += int(rows.size)
        self.fallback_reasons_[reason] += int(rows.size)

    def command(self, w: NDArray[np.float64], t: float) -> NDArray[np.float64]:
        t0 = time.perf_counter()
        n = w.shape[0]
        w = np.ascontiguousarray(w, dtype=float)
        live = self.upright if self.upright.shape == (n,) else np.ones(n, dtype=bool)
        u = np.zeros((n, self.nu))
        xs, us, dx0, code = self._xs, self._us, self._dx0, self._code
        self.kernel.pre(w, self.lean, live, self.x_ref, self.u_prev, self.first, u, xs, us, dx0, code)
        counts = np.bincount(code, minlength=len(kb.CODE_NAMES))
        self.steps_ += n - int(counts[kb.TIPPED])
        self.unconstrained_steps_ += int(counts[kb.PLAN])
        if counts[kb.NONFINITE_Y]:
            self._fallback(np.flatnonzero(code == kb.NONFINITE_Y), "non-finite measurement")
        n_qp = int(counts[kb.NEED_QP])
        self.qp_steps_ += n_qp
        if self.condensed is not None:
            if n_qp:
                need = np.flatnonzero(code == kb.NEED_QP)
                self.kernel.qp(w, self.u_prev, self.first, xs, us, dx0, code, self.active, u, self._iters, self._z)
                self.iterations_.extend(self._iters[need].tolist())
                for c in (kb.QP_MAX_ITER, kb.QP_INFEASIBLE, kb.QP_NONFINITE):
                    bad = np.flatnonzero(code == c)
                    if bad.size:
                        self._fallback(bad, kb.CODE_NAMES[c])
        else:
            plan = np.flatnonzero(code == kb.PLAN)
            self.plan_dx0[plan] = dx0[plan]
            for i in np.flatnonzero(code == kb.NEED_QP):
                self._qp(int(i), w[i, :4], xs[i], us[i], u)
        out = np.zeros((n, 2))
        kb.mpc_post(w, u, self.u_prev, self.first, self.u_bound, self.rate_bound, self.x_ref, self.dt, self.index,
                    out)
        self.first = False
        self.batch_times_.append(time.perf_counter() - t0)
        return out

    def _qp(self, i: int, y: NDArray[np.float64], xs: NDArray[np.float64], us: NDArray[np.float64],
            u: NDArray[np.float64]) -> None:
        """Run i's QP step (``LinearMPC.solve`` on its own copy); writes its command into u[i]."""
        slot = self._slot(i)
        n_it = len(slot.iterations_)
        u_opt, status = slot.solve(y.copy(), xs.copy(), us.copy(), None if self.first else self.u_prev[i].copy(),
                                   solver="osqp")
        self.iterations_.extend(slot.iterations_[n_it:])
        if u_opt is not None and not np.all(np.isfinite(u_opt)):
            u_opt, status = None, "non-finite solution"
        if u_opt is None:
            self._fallback(np.array([i]), status)
            slot.forget_warm_start()
            u[i] = us - self.K @ (y - xs)
        else:
            u[i] = u_opt

    def summary(self) -> dict[str, Any]:
        """Counts of the batch: steps, unconstrained (no QP) and QP steps, fallbacks by reason."""
        it = np.asarray(self.iterations_)
        out = {"steps": int(self.steps_), "unconstrained_steps": int(self.unconstrained_steps_),
               "qp_steps": int(self.qp_steps_), "fallbacks": int(self.fallbacks_),
               "fallback_reasons": dict(self.fallback_reasons_), "qp_solver": self.solver}
        key = "osqp_iterations_median" if self.solver == "osqp" else "qp_iterations_median"
        out[key] = float(np.median(it)) if it.size else None
        return out
