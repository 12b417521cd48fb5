r"""Linear MPC: one QP built at design, per step only bounds change; the compiled active-set method or OSQP.

The QP is written in *deviation* variables from the steady-state target
(:mod:`segctrl.controllers.mpc_common`), :math:`\delta x_k = x_k - x^{ref}_k`,
:math:`\delta u_k = u_k - u^{ref}`, which satisfy :math:`\delta x_{k+1} = A\,\delta x_k + B\,\delta u_k`
exactly because the reference trajectory is itself a solution of the model. So the
matrices P and A of the QP never change; the speed command, the measured rider lean, the
measured state and the last applied input enter only through the bound vectors l, u.

*Scaling.* Every variable is scaled to order one before OSQP sees it: inputs by their
bounds (F_T by F_max in N, beta by beta_max in rad), states by :data:`STATE_SCALE`
(1 m, 1 m/s, 0.1 rad, 0.5 rad/s). With F_T in newtons OSQP needs thousands of iterations
on this plant or wrongly reports "primal infeasible"; scaled, it converges in tens.

*Variables* (scaled): :math:`z = [\delta\bar x_0..\delta\bar x_N,\ \delta\bar u_0..\delta\bar u_{N-1},\
\epsilon_1..\epsilon_N]`; *constraints*: initial state and dynamics (equalities), input
bounds, input-rate bounds (only when a rate limit is finite; the first row is relative to the
last applied input), and the soft pitch bound
:math:`-\theta_{max} \le \theta_k + \epsilon_k,\ \theta_k - \epsilon_k \le \theta_{max},\ \epsilon_k \ge 0`.

*Solvers* (setting ``solver``). ``"active_set"`` (default): the QP condensed on the input moves
and slacks (:class:`~segctrl.controllers.mpc_batch.CondensedQP`, built from this sparse QP) and
solved by the compiled dual active-set method (:func:`segctrl.controllers.qp_batch.solve_one`),
started from the last step's active set moved one stage ahead -- the very calls the batched Monte
Carlo path makes for each run (:class:`~segctrl.controllers.mpc_batch.LinearKernel`), so a run
stepped here gives the batched run's inputs to rounding; exact to rounding where OSQP is exact to
its tolerance; a QP it cannot solve (iteration limit, infeasible, non-finite) falls back to the
LQR law as OSQP's failures do. ``"osqp"``: OSQP on the sparse QP below (the reference).
Both skip the solver where the LQR plan meets every constraint (``unconstrained_shortcut``).

*Warm start* (OSQP). By default the last primal and dual solution shifted one sample ahead (the
new last stage from the LQR law), which halves the iterations against OSQP's own warm start.

*Tolerances.* eps_abs = eps_rel = 1e-6 on the scaled QP, with solution polishing: the first
move is then exact to about 1e-9 scaled, i.e. well under 0.01 N (``benchmarks/mpc.py``
checks it against a tightly solved reference). Where polishing fails (the active set guessed from
an iterate stopped at eps, warm started, with a step size adapted on an earlier QP), the solve
continues to ``REPOLISH_FACTOR`` times eps from where it stopped and is polished again, and where
that polish fails too, continues to ``REFINE_EPS``; the step size is then set back to the one the
first solve ended with (the generated C continues every solved QP the same way).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from segctrl.controllers import mpc_batch_kernel as kb
from segctrl.controllers.base import InputLimits
from segctrl.controllers.mpc_batch import BatchLinearMPC, LinearKernel, condensed_qp
from segctrl.controllers.mpc_common import STATE_SCALE, MPCBase, MPCProblem, readonly
from segctrl.controllers.mpc_settings import LinearMPCSettings

__all__ = ["NO_BOUND", "REFINE_EPS", "REPOLISH_FACTOR", "STATE_SCALE", "LinearMPC", "LinearMPCProblem"]

#: OSQP's "no bound" in the QP's bound vectors (and in ``rate_scaled`` for an unlimited rate).
NO_BOUND = 1e30
_INF = NO_BOUND
_SOLVED, _SOLVED_INACCURATE = 1, 2  # OSQP status values
#: A solve whose polishing failed continues to this fraction of eps_abs, eps_rel and is polished again.
REPOLISH_FACTOR = 1e-2
#: Where that second polish fails too, the solve continues to this tolerance (scaled QP).
REFINE_EPS = 1e-9
#: OSQP's status values that come with an iterate (solved, solved inaccurate, iteration limit).
_HAS_ITERATE = (1, 2, 7)


def _readonly_csc(M: Any) -> Any:
    """A copy of the sparse matrix ``M`` in CSC form whose data and index arrays are read-only."""
    out = M.tocsc(copy=True)
    for a in (out.data, out.indices, out.indptr):
        a.setflags(write=False)
    return out


@dataclass(frozen=True, eq=False)
class LinearMPCProblem(MPCProblem):
    r"""The linear MPC's QP as a solver needs it: :math:`\min \tfrac12 z^\top H z + q^\top z`
    s.t. :math:`l \le A z \le u` on the scaled deviation variables (see :mod:`segctrl.controllers.mpc_linear`).

    Given by :meth:`LinearMPC.solver_problem`; besides the fields of :class:`MPCProblem`:

    Attributes
    ----------
    A_scaled, B_scaled : ndarray of shape (4, 4), (4, m)
        The discrete model on the scaled state and input.
    H : scipy.sparse.csc_matrix of shape (nz, nz)
        The cost Hessian (both triangles; OSQP takes its upper one).
    q : ndarray of shape (nz,)
        The linear cost (the slacks' l1 weight).
    A : scipy.sparse.csc_matrix of shape (nc, nz)
        The constraint rows: initial state and dynamics, input bounds, input rates (if
        ``has_rate``), the soft pitch bound (lower, upper, slack >= 0).
    l, u : ndarray of shape (nc,)
        The bound vectors as built (:data:`NO_BOUND` for none); per step the rows of the initial
        state, the input bounds, the first input rate and the pitch bounds change.
    n_state_vars, n_input_vars, n_vars, n_constraints : int
        Sizes: 4 (N + 1) state, N m input variables; nz variables (with the N slacks); nc rows.
    rows_init, rows_input, rows_theta_lo, rows_theta_hi : slice
        Row blocks of A: initial state, input bounds, pitch lower and upper bounds.
    rows_rate : slice or None
        The input-rate rows (None without a finite rate bound); the first m are relative to the
        last applied input.
    shortcut : bool
        The LQR plan is the QP's optimum when it meets every constraint (the DARE terminal cost
        and the setting ``unconstrained_shortcut``).
    plan_x, plan_u, plan_y : ndarray of shape (4 (N + 1), 4), (N m, 4), (4 (N + 1), 4)
        The LQR plan from the scaled initial deviation dx0: states ``plan_x @ dx0``, inputs
        ``plan_u @ dx0`` and the multipliers of the dynamics rows ``plan_y @ dx0``.
    shift_primal : ndarray of int of shape (nz,)
        The warm start's primal shift: entry i of the next sample's guess is entry
        ``shift_primal[i]`` of this solution (stage k + 1 -> k, the last stage repeated).
    shift_dual : ndarray of int of shape (nc,)
        The same for the multipliers, block by block.
    osqp_settings : Mapping
        The OSQP settings of the design (read-only mapping).
    """

    A_scaled: NDArray[np.float64]
    B_scaled: NDArray[np.float64]
    H: Any
    q: NDArray[np.float64]
    A: Any
    l: NDArray[np.float64]
    u: NDArray[np.float64]
    n_state_vars: int
    n_input_vars: int
    n_vars: int
    n_constraints: int
    rows_init: slice
    rows_input: slice
    rows_rate: slice | None
    rows_theta_lo: slice
    rows_theta_hi: slice
    shortcut: bool
    plan_x: NDArray[np.float64]
    plan_u: NDArray[np.float64]
    plan_y: NDArray[np.float64]
    shift_primal: NDArray[np.intp]
    shift_dual: NDArray[np.intp]
    osqp_settings: Mapping[str, Any]


class LinearMPC(MPCBase):
    """Constrained linear MPC solved by the compiled active-set method or OSQP, with an LQR fallback.

    Parameters
    ----------
    plant : TransporterParams, Plant or None
        The transporter the model is linearized from (the report's by default), or a plant
        object: one with equations of its own (no ``design_params()``, e.g. a user's plant) is
        predicted with their linearization at the upright rest state.
    horizon : int
        Prediction horizon N (samples), >= 1; default 50.
    {shared_parameters}
    solver : {"active_set", "osqp"}
        QP solver of :meth:`step`: the condensed QP by the compiled dual active-set method, as the
        batched path (default), or OSQP on the sparse QP (the reference).
    eps_abs, eps_rel : float
        OSQP absolute and relative tolerances on the scaled QP; default 1e-5.
    max_iter : int
        OSQP iteration limit (reaching it is a solver failure: LQR fallback); default 4000.
    time_limit : float, optional
        Wall-time limit per solve (s); None or 0 (default): none.
    polish : bool
        Let OSQP polish the solution (default True).
    rho : float
        OSQP's initial ADMM step, default 0.1.
    adaptive_rho_interval : int
        OSQP iterations between step-size updates (0: automatic); default 25.
    warm_start : {"shift", "last", "none"}
        Warm start from the last solution shifted one sample (default), as is, or none.
    accept_inaccurate : bool
        Use a "solved inaccurate" OSQP solution instead of falling back (default True).
    unconstrained_shortcut : bool
        Skip OSQP when the LQR plan meets every constraint (it is then the QP's optimum);
        default True.
    batch_qp : {"active_set", "osqp"}
        QP solver of the batched Monte Carlo path (:mod:`segctrl.controllers.mpc_batch`): the
        compiled dual active-set method (default) or OSQP per run (the reference).
    {settings_parameter}

    Attributes
    ----------
    settings : LinearMPCSettings
        The resolved settings.
    model_ : MPCModel
        Discrete model, DARE terminal weight, fallback gain ``K_``.
    qp_size_ : dict
        Number of QP variables and constraints.
    iterations_ : list of int
        QP iterations of each step (OSQP's, or the active-set method's additions and drops; 0 for
        the LQR plan).

    Examples
    --------
    >>> from segctrl.controllers.mpc_linear import LinearMPC
    >>> mpc = LinearMPC(horizon=50, dt=0.02)
    >>> u = mpc.step([0.0, 0.0, 0.05, 0.0], 0.0)     # [F_T (N), beta (rad)]
    """

    _problem: LinearMPCProblem

    name = "mpc_linear"

    settings_class = LinearMPCSettings

    def __init__(self, plant: Any = None, *, horizon: int = 50, dt: float = 0.02, inputs: str = "F_T+beta",
                 Q: ArrayLike | None = None, R: ArrayLike | None = None, terminal: str = "dare",
                 theta_max: float = 0.3, slack_l1: float = 1000.0, slack_l2: float = 10.0,
                 limits: InputLimits | dict[str, float] | None = None, slip_mu: float | None = None,
                 position_error_max: float = 1.0, solver: str = "active_set", eps_abs: float = 1e-5,
                 eps_rel: float = 1e-5, max_iter: int = 4000, time_limit: float | None = None, polish: bool = True,
                 rho: float = 0.1,
                 adaptive_rho_interval: int = 25, warm_start: str = "shift", accept_inaccurate: bool = True,
                 unconstrained_shortcut: bool = True, batch_qp: str = "active_set",
                 max_state: ArrayLike | None = None, max_input: ArrayLike | None = None,
                 settings: LinearMPCSettings | None = None) -> None:
        self._design(locals())

    # ----------------------------------------------------------------- build
    def _build(self) -> None:
        import osqp
        import scipy.sparse as sp

        s: LinearMPCSettings = self.settings  # type: ignore[assignment]
        mdl = self.model_
        N, nx, nu = s.horizon, 4, s.n_inputs
        sx, su = self._scale()
        Ab = (mdl.A * sx[None, :]) / sx[:, None]
        Bb = (mdl.B * su[None, :]) / sx[:, None]
        Qb = mdl.Q * np.outer(sx, sx)
        Pb = mdl.P * np.outer(sx, sx)
        Rb = mdl.R * np.outer(su, su)
        self._Ab, self._Bb = Ab, Bb
        nxv, nuv, nev = nx * (N + 1), nu * N, N
        nz = nxv + nuv + nev
        self._nxv, self._nuv, self._nz = nxv, nuv, nz

        # cost: 1/2 z' H z + q' z
        H = sp.block_diag([sp.kron(sp.eye(N), Qb), Pb, sp.kron(sp.eye(N), Rb),
                           s.slack_l2 * sp.eye(nev)], format="csc") * 2.0
        q = np.zeros(nz)
        q[nxv + nuv:] = s.slack_l1

        rows: list[Any] = []
        lo: list[NDArray[np.float64]] = []
        hi: list[NDArray[np.float64]] = []
        # initial state + dynamics: x_{k+1} - A x_k - B u_k = 0
        Ax = sp.kron(sp.eye(N + 1), -sp.eye(nx)) + sp.kron(sp.eye(N + 1, k=-1), Ab)
        Bu = sp.kron(sp.vstack([sp.csc_matrix((1, N)), sp.eye(N)]), Bb)
        Aeq = sp.hstack([Ax, Bu, sp.csc_matrix((nx * (N + 1), nev))])
        rows.append(Aeq)
        lo.append(np.zeros(nx * (N + 1)))
        hi.append(np.zeros(nx * (N + 1)))
        self._r_init = slice(0, nx)
        r0 = nx * (N + 1)
        # input bounds
        rows.append(sp.hstack([sp.csc_matrix((nuv, nxv)), sp.eye(nuv), sp.csc_matrix((nuv, nev))]))
        lo.append(-np.ones(nuv))
        hi.append(np.ones(nuv))
        self._r_ubound = slice(r0, r0 + nuv)
        r0 += nuv
        # input rate (only if some rate limit is finite)
        rate = mdl.rate_bound / su
        self._has_rate = bool(np.any(np.isfinite(rate)))
        rate = np.where(np.isfinite(rate), rate, _INF)
        self._rate_scaled = rate
        if self._has_rate:
            D = sp.eye(N) - sp.eye(N, k=-1)
            rows.append(sp.hstack([sp.csc_matrix((nuv, nxv)), sp.kron(D, sp.eye(nu)), sp.csc_matrix((nuv, nev))]))
            lo.append(np.tile(-rate, N))
            hi.append(np.tile(rate, N))
            self._r_rate = slice(r0, r0 + nuv)
            r0 += nuv
        # soft pitch bound on stages 1..N: theta + eps >= -tmax, theta - eps <= tmax, eps >= 0
        sel = sp.lil_matrix((N, nxv))
        for k in range(1, N + 1):
            sel[k - 1, nx * k + 2] = 1.0
        sel = sel.tocsc()
        E = sp.eye(nev)
        zu = sp.csc_matrix((N, nuv))
        rows.append(sp.hstack([sel, zu, E]))
        rows.append(sp.hstack([sel, zu, -E]))
        rows.append(sp.hstack([sp.csc_matrix((N, nxv)), zu, E]))
        tmax = s.theta_max / sx[2]
        lo += [np.full(N, -tmax), np.full(N, -_INF), np.zeros(N)]
        hi += [np.full(N, _INF), np.full(N, tmax), np.full(N, _INF)]
        self._r_theta_lo = slice(r0, r0 + N)
        self._r_theta_hi = slice(r0 + N, r0 + 2 * N)
        r0 += 3 * N
        Acon = sp.vstack(rows, format="csc")
        self._l = np.concatenate(lo)
        self._u = np.concatenate(hi)
        self._tmax_scaled = tmax
        self._H, self._q, self._Acon = H, q, Acon
        self.qp_size_ = {"variables": nz, "constraints": int(Acon.shape[0]), "nnz_P": int(sp.triu(H).nnz),
                         "nnz_A": int(Acon.nnz)}
        self._osqp_settings = {
            "eps_abs": s.eps_abs, "eps_rel": s.eps_rel, "max_iter": int(s.max_iter),
            "polishing": bool(s.polish), "warm_starting": s.warm_start != "none", "verbose": False,
            "rho": s.rho, "adaptive_rho_interval": int(s.adaptive_rho_interval),
            "check_termination": 5, "time_limit": s.time_limit_s if s.time_limit_s > 0 else 1e10,
            "polish_refine_iter": 3,
        }
        self._osqp = osqp
        self._setup_solver()
        self._build_shortcut(Qb, Pb)
        # shift permutations for warm start: stage k+1 -> k, last stage repeated
        self._shift_z = self._shift_index()
        self.iterations_: list[int] = []
        nc = int(Acon.shape[0])
        self._problem = LinearMPCProblem(
            **self._problem_fields(sx, su, self._has_rate, self._rate_scaled),
            A_scaled=readonly(Ab), B_scaled=readonly(Bb), H=_readonly_csc(H), q=readonly(q),
            A=_readonly_csc(Acon), l=readonly(self._l), u=readonly(self._u), n_state_vars=nxv,
            n_input_vars=nuv, n_vars=nz, n_constraints=nc, rows_init=self._r_init,
            rows_input=self._r_ubound, rows_rate=self._r_rate if self._has_rate else None,
            rows_theta_lo=self._r_theta_lo, rows_theta_hi=self._r_theta_hi, shortcut=self._shortcut,
            plan_x=readonly(self._plan_x), plan_u=readonly(self._plan_u), plan_y=readonly(self._plan_y),
            shift_primal=readonly(self._shift_z, np.intp),
            shift_dual=readonly(self._shift_dual(np.arange(nc, dtype=float)), np.intp),
            osqp_settings=MappingProxyType(dict(self._osqp_settings)))
        # the batched path's compiled sample (LQR-plan check, condensed QP), for one run (else built on first use)
        self._kernel: LinearKernel | None = LinearKernel(self) if s.solver == "active_set" else None

    def _build_shortcut(self, Qb: NDArray[np.float64], Pb: NDArray[np.float64]) -> None:
        """Linear maps from the initial deviation dx0 (scaled) to the LQR plan over the horizon:
        states (N+1, 4), inputs (N, m) and the dynamics rows' multipliers (N+1, 4)."""
        N = self.settings.horizon
        Acl = self._Ab - self._Bb @ self._Kb
        phi = [np.eye(4)]
        for _ in range(N):
            phi.append(Acl @ phi[-1])
        self._plan_x = np.vstack(phi)                                         # ((N+1) 4, 4)
        self._plan_u = np.vstack([-self._Kb @ phi[k] for k in range(N)])      # (N m, 4)
        # OSQP's multipliers of the equality rows (-x_k + A x_{k-1} + B u_{k-1} = 0; -x_0 = -dx0),
        # from stationarity in x: y_N = 2 P x_N, y_k = 2 Q x_k + A' y_{k+1}
        ys = [2.0 * Pb @ phi[N]]
        for k in range(N - 1, -1, -1):
            ys.append(2.0 * Qb @ phi[k] + self._Ab.T @ ys[-1])
        self._plan_y = np.vstack(ys[::-1])                                    # ((N+1) 4, 4)
        self.unconstrained_steps_ = 0
        # only with the DARE terminal cost is the unconstrained optimum the LQR plan (with P = Q it is not)
        self._shortcut = bool(self.settings.unconstrained_shortcut) and self.settings.terminal == "dare"

    def _unconstrained_plan(self, x0: NDArray[np.float64], xs: NDArray[np.float64], us: NDArray[np.float64],
                            u_prev: NDArray[np.float64] | None) -> tuple[NDArray[np.float64], ...] | None:
        """The LQR plan (z, y) if it meets every constraint of the QP (then it is the optimum), else None."""
        s = self.settings
        N, nu = s.horizon, s.n_inputs
        dx0 = (x0 - xs) / self._sx
        du = (self._plan_u @ dx0).reshape(N, nu)
        usb = us / self._su
        if np.any(np.abs(usb + du) > 1.0):
            return None
        if self._has_rate:
            if np.any(np.abs(np.diff(du, axis=0)) > self._rate_scaled):
                return None
            if u_prev is not None and np.any(np.abs(du[0] - (u_prev - us) / self._su) > self._rate_scaled):
                return None
        dx = self._plan_x @ dx0
        theta = dx[6::4] + xs[2] / self._sx[2]  # stages 1..N
        if np.any(np.abs(theta) > self._tmax_scaled):
            return None
        return self.plan_solution(dx0)

    def plan_solution(self, dx0: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The QP's primal z and dual y of the LQR plan from the scaled initial deviation dx0 (4,)
        (the optimum when the plan meets every constraint)."""
        N = self.settings.horizon
        z = np.concatenate([self._plan_x @ dx0, self._plan_u @ dx0, np.zeros(N)])
        y = np.zeros(self._Acon.shape[0])
        y[: 4 * (N + 1)] = self._plan_y @ dx0
        return z, y

    def adopt_plan(self, z: NDArray[np.float64], y: NDArray[np.float64]) -> None:
        """Keep a solution (z, y) as the next step's warm start (shifted as the settings say)."""
        self._z_prev = z
        if self.settings.warm_start == "shift":
            self._y_prev = self._shift_dual(y)

    def _setup_solver(self) -> None:
        """(Re)build the OSQP solver: a fresh one has no adapted step size or iterate."""
        import scipy.sparse as sp

        self._solver = self._osqp.OSQP()
        self._solver.setup(sp.triu(self._H, format="csc"), self._q, self._Acon, self._l.copy(), self._u.copy(),
                           **self._osqp_settings)
        # the compiled solver behind osqp.OSQP: OSQP.solve() copies every info field into a
        # new namespace on each call (about 0.1 ms here), so steps call the extension directly
        ext = getattr(self._solver, "_solver", None)
        self._ext = ext if all(hasattr(ext, a) for a in ("solve", "update_data_vec", "info", "solution")) else None

    def solver_problem(self) -> LinearMPCProblem:
        """The frozen description of this design's QP (:class:`LinearMPCProblem`)."""
        return self._problem

    def solver_rho(self) -> float | None:
        """The ADMM step size OSQP uses now (adapted over the solves since the last reset), or None
        where the compiled solver is not reachable (OSQP's public API does not report it)."""
        ext = self._ext
        return None if ext is None else float(ext.info.rho_estimate)

    def _shift_index(self) -> NDArray[np.intp]:
        s = self.settings
        N, nx, nu = s.horizon, 4, s.n_inputs
        idx = np.arange(self._nz)
        xs = idx[: self._nxv].reshape(N + 1, nx)
        us = idx[self._nxv: self._nxv + self._nuv].reshape(N, nu)
        es = idx[self._nxv + self._nuv:]
        xs = np.vstack([xs[1:], xs[-1:]])
        us = np.vstack([us[1:], us[-1:]])
        es = np.concatenate([es[1:], es[-1:]])
        return np.concatenate([xs.ravel(), us.ravel(), es])

    def _reset_solver(self) -> None:
        self._z_prev: NDArray[np.float64] | None = None
        self._y_prev: NDArray[np.float64] | None = None
        # the active-set step's run state: its last active set (the next start set, moved one stage)
        # and the last plan (condensed solution or None for the LQR plan, scaled initial deviation)
        self._as_state: dict[str, Any] | None = None
        self._as_last: tuple[NDArray[np.float64] | None, NDArray[np.float64]] | None = None
        if hasattr(self, "_ext"):
            # forget OSQP's iterate (cold start from zero, as after setup)
            self._solver.warm_start(x=np.zeros(self._nz), y=np.zeros(self._Acon.shape[0]))

    def reset(self) -> None:
        if hasattr(self, "_solver"):
            self._setup_solver()  # adapted rho would otherwise carry over between runs
        super().reset()
        self.iterations_ = []
        self.polish_failures_ = 0
        self.repolished_ = 0
        self.inaccurate_solves_ = 0
        self.unconstrained_steps_ = 0

    # ----------------------------------------------------------------- solve
    def bounds(self, x0: NDArray[np.float64], xs: NDArray[np.float64], us: NDArray[np.float64],
               u_prev: NDArray[np.float64] | None) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The QP's l, u for measured state x0 (4,), targets xs (4,), us (m,), last input (m,)."""
        s = self.settings
        N = s.horizon
        l, u = self._l, self._u
        dx0 = (x0 - xs) / self._sx
        l[self._r_init] = -dx0
        u[self._r_init] = -dx0
        usb = us / self._su
        l[self._r_ubound] = np.tile(-1.0 - usb, N)
        u[self._r_ubound] = np.tile(1.0 - usb, N)
        if self._has_rate:
            first = self._r_rate.start
            nu = s.n_inputs
            if u_prev is None:
                l[first:first + nu] = -_INF
                u[first:first + nu] = _INF
            else:
                dprev = (u_prev - us) / self._su
                l[first:first + nu] = dprev - self._rate_scaled
                u[first:first + nu] = dprev + self._rate_scaled
        ths = xs[2] / self._sx[2]
        l[self._r_theta_lo] = -self._tmax_scaled - ths
        u[self._r_theta_hi] = self._tmax_scaled - ths
        return l, u

    def solve(self, x0: NDArray[np.float64], xs: NDArray[np.float64], us: NDArray[np.float64],
              u_prev: NDArray[np.float64] | None, *, r: float = 0.0,
              solver: str | None = None) -> tuple[NDArray[np.float64] | None, str]:
        """One solve as :meth:`step` makes it (see :meth:`MPCBase.solve`), by ``solver``
        ("active_set" or "osqp"; None: the setting ``solver``)."""
        self._r_now = float(r)
        return self._solve(x0, xs, us, u_prev, solver)

    def _solve(self, x0: NDArray[np.float64], xs: NDArray[np.float64], us: NDArray[np.float64],
               u_prev: NDArray[np.float64] | None, solver: str | None = None) -> tuple[NDArray[np.float64] | None, str]:
        which = self.settings.solver if solver is None else solver
        if which == "active_set":
            return self._solve_active_set(x0, xs, us, u_prev)
        LinearMPCSettings.CONSTRAINTS["solver"].check("solver", which)  # a bad name: SettingError
        self._as_last = None
        if self._shortcut:
            plan = self._unconstrained_plan(x0, xs, us, u_prev)
            if plan is not None:  # the exact optimum, no QP iterations needed
                self.adopt_plan(*plan)
                self.iterations_.append(0)
                self.unconstrained_steps_ += 1
                return us + self._z_prev[self._nxv: self._nxv + self.settings.n_inputs] * self._su, "solved"
        l, u = self.bounds(x0, xs, us, u_prev)
        ext = self._ext
        if ext is None:  # public API (slower: it copies the info on every solve)
            self._solver.update(l=l, u=u)
        else:
            ext.update_data_vec(q=None, l=l, u=u)
        if self.settings.warm_start == "shift" and self._z_prev is not None:
            self._solver.warm_start(x=self._shift_primal(self._z_prev, -l[self._r_init]), y=self._y_prev)
        info, zsol, ysol = self._run_solver(ext)
        self.iterations_.append(int(info.iter))
        if info.status_val == _SOLVED_INACCURATE and self.settings.accept_inaccurate:
            self.inaccurate_solves_ += 1
        elif info.status_val != _SOLVED:
            return None, str(info.status)
        if self.settings.polish and info.status_val == _SOLVED and info.status_polish != 1:
            info, zsol, ysol = self._repolish(ext)
        self._z_prev = np.array(zsol, dtype=float)
        if self.settings.warm_start == "shift":
            self._y_prev = self._shift_dual(np.asarray(ysol, dtype=float))
        zsol = self._z_prev
        du = zsol[self._nxv: self._nxv + self.settings.n_inputs]
        return us + du * self._su, "solved"

    def _solve_active_set(self, x0: NDArray[np.float64], xs: NDArray[np.float64], us: NDArray[np.float64],
                          u_prev: NDArray[np.float64] | None) -> tuple[NDArray[np.float64] | None, str]:
        """The step by the compiled active-set method: the batched path's two calls for one run.

        :meth:`LinearKernel.pre_targets` (the LQR plan where it meets every constraint; then the
        next QP starts from an empty set) and :meth:`LinearKernel.qp` from the last active set; a
        failed QP (iteration limit, infeasible, non-finite) returns None with the batched path's
        reason.
        """
        kern = self._kernel
        if kern is None:
            kern = self._kernel = LinearKernel(self)
        st = self._as_state
        if st is None:
            nu = self.settings.n_inputs
            st = self._as_state = {
                "w": np.zeros((1, 5)), "u_prev": np.zeros((1, nu)), "u": np.zeros((1, nu)), "xs": np.zeros((1, 4)),
                "us": np.zeros((1, nu)), "dx0": np.zeros((1, 4)), "code": np.zeros(1, dtype=np.int64),
                "active": np.zeros((1, kern.m), dtype=np.int8), "iters": np.zeros(1, dtype=np.int64),
                "z": np.zeros((1, kern.n_vars))}
        w, code, dx0 = st["w"], st["code"], st["dx0"]
        w[0, :4] = x0
        first = u_prev is None
        if not first:
            st["u_prev"][0] = u_prev
        kern.pre_targets(w, xs, us, st["u_prev"], first, st["u"], st["xs"], st["us"], dx0, code)
        if code[0] == kb.PLAN:  # the LQR plan is the optimum: no QP (and an empty start set next)
            st["active"][0] = 0
            self._as_last = (None, dx0[0].copy())
            self.iterations_.append(0)
            self.unconstrained_steps_ += 1
            return st["u"][0].copy(), "solved"
        kern.qp(w, st["u_prev"], first, st["xs"], st["us"], dx0, code, st["active"], st["u"], st["iters"], st["z"])
        self.iterations_.append(int(st["iters"][0]))
        if code[0] != kb.QP_SOLVED:
            self._as_last = None
            return None, kb.CODE_NAMES[int(code[0])]
        self._as_last = (st["z"][0].copy(), dx0[0].copy())
        return st["u"][0].copy(), "solved"

    def _run_solver(self, ext: Any) -> tuple[Any, Any, Any]:
        """One OSQP solve from its current data and settings: (info, primal, dual)."""
        if ext is None:
            res = self._solver.solve(raise_error=False)
            return res.info, res.x, res.y
        ext.solve()
        return ext.info, ext.solution.x, ext.solution.y

    def _repolish(self, ext: Any) -> tuple[Any, NDArray[np.float64], NDArray[np.float64]]:
        """A solve whose polishing failed, continued to :data:`REPOLISH_FACTOR` times the tolerance
        from where it stopped, and polished again; where that polish fails too, continued to
        :meth:`refine_tolerances`' final tolerance; the settings restored.

        Polishing guesses the active set from the ADMM iterate; stopped at eps with the step size
        rho adapted on an earlier QP (warm start), the guess can be wrong and OSQP then returns the
        unpolished iterate, up to ~0.2 N from the optimum. Continued a few tens of iterations, the
        active set settles and polishing returns the optimum. Counted in ``polish_failures_`` only
        when the second polish fails too; the iterate continued to the final tolerance is applied
        then (the one at REPOLISH_FACTOR times eps is still up to ~0.02 N from the optimum).

        The step size the continuations adapt to is set back afterwards: the next solve starts from
        the one the first solve ended with, whether or not a polish failed. The generated C, which
        cannot polish, continues every solved QP through the same two tolerances and restores the
        step size the same way, so both start each solve alike and decide alike (the same LQR
        fallbacks); where the polish fails twice they apply the same iterate.
        """
        s = self.settings
        self.repolished_ += 1
        (eps_a, iter_a), (eps_b, iter_b) = self.refine_tolerances()
        rho = None if ext is None else float(ext.get_settings().rho)
        try:
            self._solver.update_settings(eps_abs=eps_a, eps_rel=eps_a, max_iter=iter_a)
            info, zsol, ysol = self._run_solver(ext)
            self.iterations_[-1] += int(info.iter)
            if info.status_val != _SOLVED or info.status_polish != 1:
                self.polish_failures_ += 1
                zsol, ysol = np.array(zsol, dtype=float), np.array(ysol, dtype=float)
                self._solver.update_settings(eps_abs=eps_b, eps_rel=eps_b, max_iter=iter_b)
                info_b, zb, yb = self._run_solver(ext)
                self.iterations_[-1] += int(info_b.iter)
                if info_b.status_val in _HAS_ITERATE and np.all(np.isfinite(zb)) and np.all(np.isfinite(yb)):
                    info, zsol, ysol = info_b, zb, yb
        finally:
            self._solver.update_settings(eps_abs=s.eps_abs, eps_rel=s.eps_rel, max_iter=int(s.max_iter))
            if rho is not None and float(ext.get_settings().rho) != rho:
                ext.update_rho(rho)  # the next solve starts from the step size the first solve ended with
        return info, zsol, ysol

    def refine_tolerances(self) -> tuple[tuple[float, int], tuple[float, int]]:
        """The two continuations of a solved QP whose polish failed: ((eps, max_iter), (eps, max_iter)).

        First :data:`REPOLISH_FACTOR` times the design's eps_abs (then polished again), then
        :data:`REFINE_EPS` (or that first tolerance, if tighter); each at most the design's max_iter.
        """
        s = self.settings
        eps_a = s.eps_abs * REPOLISH_FACTOR
        return (eps_a, int(s.max_iter)), (min(REFINE_EPS, eps_a), int(s.max_iter))

    def _shift_primal(self, z: NDArray[np.float64], dx0: NDArray[np.float64]) -> NDArray[np.float64]:
        """The last plan moved one sample ahead; its new last stage from the LQR law."""
        s = self.settings
        nx, nu = 4, s.n_inputs
        nxv, nuv = self._nxv, self._nuv
        out = z[self._shift_z]
        xN = z[nxv - nx: nxv]
        uN = -self._Kb @ xN
        out[nxv - nx: nxv] = self._Ab @ xN + self._Bb @ uN
        out[nxv + nuv - nu: nxv + nuv] = uN
        out[:nx] = dx0
        return out

    def _shift_dual(self, y: NDArray[np.float64]) -> NDArray[np.float64]:
        """Move the constraint multipliers one stage ahead (block by block)."""
        if not hasattr(self, "_shift_y"):
            s = self.settings
            N, nx, nu = s.horizon, 4, s.n_inputs
            idx = np.arange(y.size)
            parts = []
            eq = idx[: nx * (N + 1)].reshape(N + 1, nx)
            parts.append(np.vstack([eq[1:], eq[-1:]]).ravel())
            pos = nx * (N + 1)
            blocks = [nu] * (2 if self._has_rate else 1) + [1, 1, 1]
            for width in blocks:
                count = N * width
                b = idx[pos: pos + count].reshape(N, width)
                parts.append(np.vstack([b[1:], b[-1:]]).ravel())
                pos += count
            self._shift_y = np.concatenate(parts)
        return y[self._shift_y]

    def batch_policy(self) -> Any:
        """:class:`~segctrl.controllers.mpc_batch.BatchLinearMPC` on this design (None with a
        per-solve time limit, whose verdict depends on each run's own solve time)."""
        if self.settings.time_limit_s > 0:
            return None

        return BatchLinearMPC(self)

    def predicted(self) -> dict[str, NDArray[np.float64]] | None:
        """The last plan in physical units: deviation states (N+1, 4) and inputs (N, m)."""
        z = self._z_prev
        if self._as_last is not None:  # the active-set step's: the LQR plan, or the condensed solution
            zr, dx0 = self._as_last
            z = self.plan_solution(dx0)[0] if zr is None else condensed_qp(self).full_solution(zr, dx0)
        if z is None:
            return None
        s = self.settings
        dx = z[: self._nxv].reshape(s.horizon + 1, 4) * self._sx
        du = z[self._nxv: self._nxv + self._nuv].reshape(s.horizon, s.n_inputs) * self._su
        eps = z[self._nxv + self._nuv:] * self._sx[2]
        return {"dx": dx, "du": du, "slack": eps}

    def summary(self) -> dict[str, Any]:
        out = super().summary()
        out["qp_size"] = self.qp_size_
        it = np.asarray(self.iterations_)
        osqp = self.settings.solver == "osqp"
        out["solver"] = self.settings.solver
        out["osqp_iterations_median"] = float(np.median(it)) if it.size and osqp else None
        out["qp_iterations_median"] = float(np.median(it)) if it.size else None
        out["polish_failures"] = int(self.polish_failures_)
        out["repolished"] = int(self.repolished_)
        out["inaccurate_solves"] = int(self.inaccurate_solves_)
        out["unconstrained_steps"] = int(self.unconstrained_steps_)
        out["tolerances"] = {"eps_abs": self.settings.eps_abs, "eps_rel": self.settings.eps_rel,
                             "polish": self.settings.polish}
        return out

