r"""The nonlinear MPC stepped for all runs of a chunk at once: a kernel policy.

:class:`BatchNonlinearMPC` is the :class:`~segctrl.simulate.kernel.Policy` the engine's loop
uses for a :class:`~segctrl.controllers.mpc_nonlinear.NonlinearMPC` on a chunk of n runs.
Each sample it does, for every run, what ``NonlinearMPC.step`` does for one:

1. the steady-state target of the speed command and the measured rider lean, the moving
   position reference kept within ``position_error_max`` of the measured position
   (vectorized :meth:`~segctrl.controllers.mpc_common.MPCBase.references`);
2. one compiled call for all runs
   (:func:`~segctrl.controllers.mpc_nonlinear_newton.solve_newton`): from each run's warm
   start, an SQP on the NLP with its input bounds only, accepted for a run only if it
   converged and meets the other inequalities strictly -- then it *is* a KKT point of the
   full NLP and no casadi solver runs;
3. only for the other runs (a rate or pitch bound binds, or no convergence), the full SQP: each such run
   has its own copy of the controller (sharing the casadi solver), warm started from that
   run's last solution and multipliers, exactly ``NonlinearMPC.solve`` (with its cold
   retry);
4. the same fallbacks as ``MPCBase.step`` (a failed solve: the saturated LQR law, that
   run's warm start forgotten; a non-finite measurement: the target input), counted per
   reason in :attr:`BatchNonlinearMPC.fallback_reasons_`;
5. the MPC's own rate and magnitude saturation of the command.

Each run's numbers depend on its own row only, so a run's closed loop does not depend on
the chunk it is in (serial, processes and Dask give the same bits). A controller with a
per-solve wall-time limit is not batched (``batch_policy`` returns None).
"""

from __future__ import annotations

import math
import time
from collections import Counter
from typing import Any

import numpy as np
from numpy.typing import NDArray

from segctrl.controllers.mpc_nonlinear_newton import solve_newton
from segctrl.plant.ideal import accel_constants
from segctrl.simulate.kernel import Policy

__all__ = ["BatchNonlinearMPC", "newton_problem"]

#: The compiled SQP stops when no step component exceeds this (scaled units; casadi's SQP's
#: tolerance is 1e-8 on the constraint violation and the Lagrangian's gradient).
STEP_TOL = 1e-9
#: Its iteration limit; a run that needs more goes to casadi's SQP.
MAX_ITER = 30
#: Active-set changes per QP; a QP that needs more goes to casadi's SQP.
MAX_ACTIVE = 20


def newton_problem(mpc: Any) -> dict[str, Any]:
    """The fixed arguments of :func:`~segctrl.controllers.mpc_nonlinear_newton.solve_newton`
    for a designed :class:`~segctrl.controllers.mpc_nonlinear.NonlinearMPC` (from its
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


class BatchNonlinearMPC(Policy):
    """A :class:`~segctrl.controllers.mpc_nonlinear.NonlinearMPC` on n runs at once (see the module docstring).

    Parameters
    ----------
    mpc : NonlinearMPC
        The designed controller (not modified: each run that needs the SQP gets its own copy).

    Attributes
    ----------
    steps_ : int
        Run-steps commanded (upright runs x samples).
    newton_steps_ : int
        Run-steps solved by the compiled SQP (no bound but the input bounds binds).
    sqp_steps_ : int
        Run-steps solved by casadi's SQP (a rate or pitch bound binds, or no convergence).
    fallbacks_ : int
        Run-steps whose input came from the fallback.
    fallback_reasons_ : Counter
        Why (solver status, "non-finite solution", "non-finite measurement").
    batch_times_ : list of float
        Wall time (s) of each sample's command for all n runs.
    """

    #: the engine integrates the chunk's plant intervals in one compiled call (numba installed)
    compiled_interval = True

    def __init__(self, mpc: Any) -> None:
        self._kernel = solve_newton
        pb = mpc.solver_problem()
        self.mpc = mpc
        self.nu = int(pb.n_inputs)
        self.index = list(pb.input_index)
        self.N = int(pb.horizon)
        self.dt = float(pb.dt)
        self.target_map = pb.target_map
        self.K = pb.gain
        self.u_bound = pb.u_bound
        self.rate_bound = pb.rate_bound
        self.sx, self.su = pb.state_scale, pb.input_scale
        self.emax = float(pb.position_error_max)
        self.problem = newton_problem(mpc)
        self.nw = int(pb.n_vars)
        self.ng = int(pb.n_constraints)
        self.lean = 0.0
        self.reset(0)

    # ------------------------------------------------------------------ protocol
    def reset(self, n: int) -> None:
        self.n = int(n)
        self.x_ref = np.zeros(n)
        self.u_prev = np.zeros((n, self.nu))
        self.first = True
        self.slots: dict[int, Any] = {}
        # each run's warm start: last solution and multipliers (casadi's layout)
        self.w = np.zeros((n, self.nw))
        self.lam_g = np.zeros((n, self.ng))
        self.lam_x = np.zeros((n, self.nw))
        self.has_prev = np.zeros(n, dtype=bool)
        self.jac_prev = np.zeros(n, dtype=bool)  # the last solution's Jacobians are known (compiled SQP)
        self.A_prev = np.zeros((n, self.N, 4, 4))
        self.B_prev = np.zeros((n, self.N, 4, self.nu))
        self._w_new = np.zeros((n, self.nw))
        self._lg_new = np.zeros((n, self.ng))
        self._lx_new = np.zeros((n, self.nw))
        self._ok = np.zeros(n, dtype=bool)
        self._it = np.zeros(n, dtype=np.int64)
        self.upright = np.ones(n, dtype=bool)
        self.steps_ = 0
        self.newton_steps_ = 0
        self.sqp_steps_ = 0
        self.fallbacks_ = 0
        self.fallback_reasons_: Counter[str] = Counter()
        self.newton_iterations_: list[int] = []
        self.batch_times_: list[float] = []

    def set_rider_lean(self, lean: float) -> None:
        """Measured rider lean (rad), the same for every run (as ``MPCBase.set_rider_lean``)."""
        value = float(lean)
        self.lean = value if math.isfinite(value) else 0.0

    def set_upright(self, alive: NDArray[np.bool_]) -> None:
        """Runs still upright: a tipped run's command is not applied, so it is not solved."""
        self.upright = np.asarray(alive, dtype=bool).copy()

    def take(self, idx: NDArray[np.int64]) -> Policy:
        raise NotImplementedError("BatchNonlinearMPC does not support the kernel's compaction")

    def _slot(self, i: int) -> Any:
        """Run i's own controller copy (sharing the casadi solver), with its warm start."""
        slot = self.slots.get(i)
        if slot is None:
            slot = self.mpc.run_copy()  # shares the design (a clone would rebuild the NLP)
            self.slots[i] = slot
        if self.has_prev[i]:
            slot.set_warm_start(self.w[i].copy(), self.lam_g[i].copy(), self.lam_x[i].copy())
        else:
            slot.forget_warm_start()
        return slot

    def _saturate(self, u: NDArray[np.float64]) -> NDArray[np.float64]:
        if not self.first:
            u = np.clip(u, self.u_prev - self.rate_bound, self.u_prev + self.rate_bound)
        return np.clip(u, -self.u_bound, self.u_bound)

    def _fallback(self, rows: NDArray[np.intp], reason: str) -> None:
        self.fallbacks_ += int(rows.size)
        self.fallback_reasons_[reason] += int(rows.size)

    def command(self, w: NDArray[np.float64], t: float) -> NDArray[np.float64]:
        t0 = time.perf_counter()
        n = w.shape[0]
        y = w[:, :4]
        r = np.where(np.isfinite(w[:, 4]), w[:, 4], 0.0)
        live = self.upright if self.upright.shape == (n,) else np.ones(n, dtype=bool)
        self.steps_ += int(live.sum())
        tm = self.target_map
        v = tm[None, :, 0] * r[:, None] + tm[None, :, 1] * self.lean      # [x_s, u_s] per run
        xs = v[:, :4].copy()
        us = np.clip(v[:, 4:], -self.u_bound, self.u_bound)
        finite = np.all(np.isfinite(y), axis=1)
        u = us.copy()  # a non-finite measurement holds the target input
        u[~live] = self.u_prev[~live]  # a tipped run holds its last input (not applied)
        bad = np.flatnonzero(~finite & live)
        finite &= live
        if bad.size:
            self._fallback(bad, "non-finite measurement")
        good = np.flatnonzero(finite)
        if good.size:
            self.x_ref[good] = np.clip(self.x_ref[good], y[good, 0] - self.emax, y[good, 0] + self.emax)
            xs[:, 0] = self.x_ref
            pr = self.problem
            ok, it = self._ok, self._it
            ok[:] = False
            self._kernel(self.w, self.has_prev, good.astype(np.int64), np.ascontiguousarray(y / self.sx),
                         np.ascontiguousarray(xs / self.sx), np.ascontiguousarray(us / self.su),
                         r * self.dt / self.sx[0], self.lean, np.ascontiguousarray(self.u_prev / self.su),
                         self.first, pr["ix"], pr["iu"], pr["ie"], pr["Qb"], pr["Rb"], pr["Pb"], pr["Kb"],
                         pr["sx"], pr["su"], pr["h"], pr["n_rk4"], pr["k"], pr["tmax"], pr["rate"], pr["rate0"],
                         pr["slack_l1"], pr["step_tol"], pr["max_iter"], pr["max_active"], self.jac_prev,
                         self.A_prev, self.B_prev, self._w_new, self._lg_new,
                         self._lx_new, ok, it)
            rows = good[ok[good]]
            self.newton_iterations_.extend(it[good].tolist())
            self.w[rows] = self._w_new[rows]
            self.lam_g[rows] = self._lg_new[rows]
            self.lam_x[rows] = self._lx_new[rows]
            self.has_prev[rows] = True
            self.jac_prev[good] = ok[good]
            u[rows] = self._w_new[rows][:, self.problem["iu"][0]] * self.su
            self.newton_steps_ += int(rows.size)
            for i in good[~ok[good]]:
                self._sqp(int(i), y[i], xs[i], us[i], float(r[i]), u)
        out = np.zeros((n, 2))
        out[:, self.index] = self._saturate(u)
        self.x_ref += r * self.dt
        self.u_prev = out[:, self.index].copy()
        self.first = False
        self.batch_times_.append(time.perf_counter() - t0)
        return out

    def _sqp(self, i: int, y: NDArray[np.float64], xs: NDArray[np.float64], us: NDArray[np.float64], r: float,
             u: NDArray[np.float64]) -> None:
        """Run i's SQP step (``NonlinearMPC.solve`` on its own copy); writes its command into u[i]."""
        slot = self._slot(i)
        slot.set_rider_lean(self.lean)
        u_opt, status = slot.solve(y.copy(), xs.copy(), us.copy(), None if self.first else self.u_prev[i].copy(),
                                   r=r)
        self.sqp_steps_ += 1
        if u_opt is not None and not np.all(np.isfinite(u_opt)):
            u_opt, status = None, "non-finite solution"
        if u_opt is None:
            self._fallback(np.array([i]), status)
            self.has_prev[i] = False
            u[i] = us - self.K @ (y - xs)
        else:
            self.w[i], self.lam_g[i], self.lam_x[i] = slot.warm_start()
            self.has_prev[i] = True
            u[i] = u_opt

    def summary(self) -> dict[str, Any]:
        """Counts of the batch: steps, compiled and casadi SQP steps, fallbacks by reason, cold retries."""
        it = np.asarray(self.newton_iterations_)
        return {"steps": int(self.steps_), "newton_steps": int(self.newton_steps_),
                "sqp_steps": int(self.sqp_steps_), "fallbacks": int(self.fallbacks_),
                "fallback_reasons": dict(self.fallback_reasons_),
                "cold_retries": int(sum(getattr(s, "retries_", 0) for s in self.slots.values())),
                "newton_iterations_median": float(np.median(it)) if it.size else None}
