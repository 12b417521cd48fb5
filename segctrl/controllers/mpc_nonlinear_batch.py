r"""The nonlinear MPC stepped for all runs of a chunk at once: a kernel policy.

:class:`BatchNonlinearMPC` is the :class:`~segctrl.simulate.kernel.Policy` the engine's loop
uses for a :class:`~segctrl.controllers.mpc_nonlinear.NonlinearMPC` on a chunk of n runs.
Each sample it does, for every run, what ``NonlinearMPC.step`` does for one:

1. the steady-state target of the speed command and the measured rider lean, the moving
   position reference kept within ``position_error_max`` of the measured position
   (vectorized :meth:`~segctrl.controllers.mpc_common.MPCBase.references`);
2. one compiled call for all runs
   (:func:`~segctrl.controllers.mpc_nonlinear_newton.solve_newton`): from each run's warm
   start, the SQP on the full NLP (every constraint), accepted for a run where it
   converged -- then no casadi solver runs;
3. only for the other runs (no convergence), casadi's SQP: each such run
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

from segctrl.controllers.mpc_nonlinear_newton import MAX_ACTIVE, MAX_ITER, STEP_TOL, NewtonRuns, newton_problem
from segctrl.simulate.kernel import Policy

__all__ = ["MAX_ACTIVE", "MAX_ITER", "STEP_TOL", "BatchNonlinearMPC", "newton_problem"]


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
        Run-steps solved by the compiled SQP.
    sqp_steps_ : int
        Run-steps solved by casadi's SQP (the compiled SQP did not converge).
    fallbacks_ : int
        Run-steps whose input came from the fallback.
    fallback_reasons_ : Counter
        Why (solver status, "non-finite solution", "non-finite measurement").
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
        self.lean = 0.0
        self.reset(0)

    # ------------------------------------------------------------------ protocol
    def reset(self, n: int) -> None:
        self.n = int(n)
        self.x_ref = np.zeros(n)
        self.u_prev = np.zeros((n, self.nu))
        self.first = True
        self.slots: dict[int, Any] = {}
        # each run's warm start (last solution and multipliers, casadi's layout) and the compiled SQP
        self.newton = NewtonRuns(self.mpc, n, problem=self.problem)
        self.upright = np.ones(n, dtype=bool)
        self.steps_ = 0
        self.newton_steps_ = 0
        self.sqp_steps_ = 0
        self.fallbacks_ = 0
        self.fallback_reasons_: Counter[str] = Counter()
        self.newton_iterations_: list[int] = []
        self.batch_times_: list[float] = []

    @property
    def w(self) -> NDArray[np.float64]:
        """Each run's last solution (n, n_vars), casadi's layout (its warm start where ``has_prev``)."""
        return self.newton.w

    @property
    def lam_g(self) -> NDArray[np.float64]:
        """Each run's last constraint multipliers (n, n_constraints)."""
        return self.newton.lam_g

    @property
    def lam_x(self) -> NDArray[np.float64]:
        """Each run's last bound multipliers (n, n_vars)."""
        return self.newton.lam_x

    @property
    def has_prev(self) -> NDArray[np.bool_]:
        """Runs with a warm start (n,)."""
        return self.newton.has_prev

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
        nr = self.newton
        if nr.has_prev[i]:
            slot.set_warm_start(nr.w[i].copy(), nr.lam_g[i].copy(), nr.lam_x[i].copy())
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
            nr = self.newton
            rows, u_rows = nr.solve(good.astype(np.int64), y, xs, us, r, self.lean, self.u_prev, self.first)
            self.newton_iterations_.extend(nr.iterations[good].tolist())
            u[rows] = u_rows
            self.newton_steps_ += int(rows.size)
            ok = nr.ok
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
                                   r=r, compiled=False)
        self.sqp_steps_ += 1
        if u_opt is not None and not np.all(np.isfinite(u_opt)):
            u_opt, status = None, "non-finite solution"
        if u_opt is None:
            self._fallback(np.array([i]), status)
            self.newton.forget(i)
            u[i] = us - self.K @ (y - xs)
        else:
            self.newton.keep(i, *slot.warm_start())
            u[i] = u_opt

    def summary(self) -> dict[str, Any]:
        """Counts of the batch: steps, compiled and casadi SQP steps, fallbacks by reason, cold retries."""
        it = np.asarray(self.newton_iterations_)
        return {"steps": int(self.steps_), "newton_steps": int(self.newton_steps_),
                "sqp_steps": int(self.sqp_steps_), "fallbacks": int(self.fallbacks_),
                "fallback_reasons": dict(self.fallback_reasons_),
                "cold_retries": int(sum(s.retries_ for s in self.slots.values())),
                "newton_iterations_median": float(np.median(it)) if it.size else None}
