r"""Nonlinear MPC with casadi: multiple shooting on the nonlinear plant, RK4 per interval.

The NLP, built once at design as one casadi solver Function, is

.. math::

    \min_{X, U, \epsilon}\ \sum_{k=0}^{N-1} \|X_k - X^{ref}_k\|^2_Q + \|U_k - u^{ref}\|^2_R
    + \|X_N - X^{ref}_N\|^2_P + \sum_{k=1}^N \rho_1\epsilon_k + \rho_2\epsilon_k^2

subject to :math:`X_0 = x_{meas}`, :math:`X_{k+1} = F_{RK4}(X_k, U_k, d)` (the nonlinear
plant of :mod:`segctrl.plant.ideal`, ``rk4_steps`` RK4 steps per interval, the rider lean
d added to beta), :math:`|U_k| \le u_{max}` (simple bounds), input-rate bounds
(the first relative to the last applied input), and the soft pitch bound
:math:`|\theta_k| \le \theta_{max} + \epsilon_k`, :math:`\epsilon_k \ge 0`. The reference
:math:`X^{ref}_k` moves at the speed command; P is the DARE solution of the upright
linearization (a local control-Lyapunov function), the same as the linear MPC's, so near
the upright both MPCs solve nearly the same problem.

Variables are scaled as in the linear MPC (inputs by their bounds, states by
:data:`~segctrl.controllers.mpc_common.STATE_SCALE`). Each step starts from the last
solution shifted by one sample (primal and multipliers), the new last stage from the LQR law.

Solvers (``solver`` setting):

* ``"newton"`` (default) -- segctrl's compiled SQP
  (:class:`~segctrl.controllers.mpc_nonlinear_newton.NewtonRuns`, the very call the batched path
  makes for each run) on every constraint of this NLP (input, input-rate and soft pitch bounds),
  to the same KKT point as casadi's SQP, and casadi's ``sqpmethod`` on the steps where it does
  not converge (a few in ten thousand in a campaign): the batched path's decision, so
  a run stepped here gives the batched run's inputs to rounding. A plant whose casadi equations
  replace the ideal ones in the NLP is stepped by ``sqpmethod`` alone (the compiled SQP predicts
  with the ideal equations);
* ``"sqpmethod"`` -- casadi's SQP with the ``qrqp`` active-set QP solver and the exact
  Hessian of the Lagrangian, on every step;
* ``"ipopt"`` -- interior point, the reference;
* ``"rti"`` -- real-time iteration: one SQP step per sample from the shifted guess. In
  closed loop it follows the full SQP on the report's ride (max |theta| difference 2e-4 rad)
  and recovering from 0.3 rad, but tips from 0.4 rad where the full SQP recovers: no
  substitute for it in robustness campaigns.

In campaigns (many runs of one design) the engine steps the runs of a chunk together
(:meth:`NonlinearMPC.batch_policy`, :mod:`segctrl.controllers.mpc_nonlinear_batch`): a
compiled SQP solves the steps, to the same KKT point, and this casadi SQP those where it
does not converge -- for ``"newton"`` and ``"sqpmethod"`` alike.

(casadi's ``osqp`` plugin is not offered: it refactorizes the KKT matrix on every solve, and
``sqpmethod`` + ``osqp`` fails on this problem with "KKT matrix not quasidefinite".)
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from segctrl.controllers.base import InputLimits
from segctrl.controllers.mpc_common import MPCBase, MPCProblem, readonly
from segctrl.controllers.mpc_nonlinear_newton import NewtonRuns, newton_problem
from segctrl.controllers.mpc_settings import NonlinearMPCSettings
from segctrl.plant.ideal import IdealPlant
from segctrl.plant.protocol import Plant

__all__ = ["FEASIBILITY_TOL", "NonlinearMPC", "NonlinearMPCProblem"]

#: sqpmethod statuses that mean "stopped at a stationary point" (accepted if feasible).
_STATIONARY = ("Search_Direction_Becomes_Too_Small",)
#: Largest constraint violation (scaled units) of an accepted early-stopped iterate.
FEASIBILITY_TOL = 1e-4
#: qrqp active-set iteration limit per QP: far from upright qrqp can otherwise spend
#: seconds on one QP (measured: up to 14 s at theta0 = 0.75 rad); the step then fails over
#: to the LQR input instead.
_QP_MAX_ITER = 200


@dataclass(frozen=True, eq=False)
class NonlinearMPCProblem(MPCProblem):
    """The nonlinear MPC's NLP as a solver needs it (see :mod:`segctrl.controllers.mpc_nonlinear`).

    Given by :meth:`NonlinearMPC.solver_problem`; besides the fields of :class:`MPCProblem`
    (whose ``rate_scaled`` is inf for an unlimited rate):

    Attributes
    ----------
    solver : casadi.Function
        The design's NLP solver ("nmpc"): inputs x0, p, lbx, ubx, lbg, ubg, lam_x0, lam_g0.
        The parameter p is [x0 (4), xs (4), us (m), r, d] in physical units.
    interval : casadi.Function
        One shooting interval, x+ = F(x, u, d), on the scaled state and input (RK4).
    solver_name : str
        The setting ``solver``: "newton", "sqpmethod", "ipopt" or "rti" (``solver`` is casadi's
        sqpmethod for "newton").
    rk4_steps : int
        RK4 steps per shooting interval.
    n_vars, n_constraints : int
        Sizes of the decision vector w and of the constraint vector g.
    ix, iu : ndarray of int of shape (N + 1, 4), (N, m)
        Where stage k's state and input sit in w.
    ie : ndarray of int of shape (N,)
        Where the pitch slacks of stages 1..N sit in w.
    lbw, ubw, lbg, ubg : ndarray
        The bounds as built (inf for none); per step the initial state (equal bounds on
        ``ix[0]``) and the first input-rate rows change.
    g_rate0 : int or None
        The first input-rate row of g, relative to the last applied input (None without a
        finite rate bound).
    shift : ndarray of int of shape (n_vars,)
        The warm start's shift: entry i of the next guess is entry ``shift[i]`` of this solution.
    feasibility_tol : float
        Largest constraint violation (scaled) of an accepted early-stopped iterate.
    ideal_equations : bool
        The NLP predicts with the ideal plant's equations (those the compiled SQP and its generated
        C predict with); False where the plant's own casadi equations replace them.
    """

    solver: Any
    interval: Any
    solver_name: str
    rk4_steps: int
    n_vars: int
    n_constraints: int
    ix: NDArray[np.intp]
    iu: NDArray[np.intp]
    ie: NDArray[np.intp]
    lbw: NDArray[np.float64]
    ubw: NDArray[np.float64]
    lbg: NDArray[np.float64]
    ubg: NDArray[np.float64]
    g_rate0: int | None
    shift: NDArray[np.intp]
    feasibility_tol: float
    ideal_equations: bool = True


class NonlinearMPC(MPCBase):
    """Nonlinear MPC (casadi, multiple shooting), with an LQR fallback.

    Parameters
    ----------
    plant : TransporterParams, Plant or None
        The transporter (the report's by default), or a plant object. The prediction model is
        the ideal plant's nonlinear equations at the transporter's parameters, unless the plant
        has equations of its own (no ``design_params()``, e.g. a user's plant from
        ``[plant] type = "module:Class"``) *and* gives their casadi form
        (:meth:`~segctrl.plant.protocol.PlantBase.casadi_rhs`): then those. A plant without a
        casadi form (``casadi_rhs()`` None, the default of
        :class:`~segctrl.plant.protocol.PlantBase`) is still predicted with the ideal
        equations, while the terminal weight and the LQR fallback come from the linearization
        of its own ``rhs``, and the closed loop runs on its own equations. The batched
        campaign path (:mod:`segctrl.controllers.mpc_nonlinear_batch`) predicts with the ideal
        equations.
    horizon : int
        Prediction horizon N (samples), >= 1; default 30.
    {shared_parameters}
    solver : {"newton", "sqpmethod", "ipopt", "rti"}
        segctrl's compiled SQP with casadi's SQP where it does not settle the step (default, the
        batched path's), casadi SQP with qrqp on every step, IPOPT (the reference), or one SQP
        step per sample (real-time iteration).
    rk4_steps : int
        RK4 steps per shooting interval, >= 1; default 1.
    tol : float
        Optimality/feasibility tolerance of the NLP solver, > 0; default 1e-8.
    max_iter : int
        SQP or IPOPT iteration limit, >= 1 (ignored by "rti"); default 20.
    time_limit : float, optional
        Wall-time per solve (s) beyond which the result is rejected (LQR fallback); None
        or 0 (default): none.
    fallback : {"sqpmethod", "lqr"}
        Where the compiled SQP (``solver = "newton"``) does not converge: casadi's SQP (default) or
        the saturated LQR input with the warm start forgotten (the generated C's decision).
    {settings_parameter}

    Attributes
    ----------
    settings : NonlinearMPCSettings
        The resolved settings.
    solver_ : casadi.Function
        The NLP solver, built once.
    iterations_ : list of int
        Solver iterations of each step (the compiled SQP's where it solved the step; casadi's
        where it ran).
    newton_steps_ : int
        Steps solved by the compiled SQP (setting ``solver = "newton"``).
    """

    _w_prev: NDArray[np.float64] | None
    _lam_g: NDArray[np.float64] | None
    _lam_x: NDArray[np.float64] | None
    _problem: NonlinearMPCProblem

    name = "mpc_nonlinear"

    settings_class = NonlinearMPCSettings

    def __init__(self, plant: Any = None, *, horizon: int = 30, dt: float = 0.02, inputs: str = "F_T+beta",
                 Q: ArrayLike | None = None, R: ArrayLike | None = None, terminal: str = "dare",
                 theta_max: float = 0.3, slack_l1: float = 1000.0, slack_l2: float = 10.0,
                 limits: InputLimits | dict[str, float] | None = None, slip_mu: float | None = None,
                 position_error_max: float = 1.0, solver: str = "newton", rk4_steps: int = 1,
                 tol: float = 1e-8, max_iter: int = 20, time_limit: float | None = None,
                 fallback: str = "sqpmethod", max_state: ArrayLike | None = None, max_input: ArrayLike | None = None,
                 settings: NonlinearMPCSettings | None = None) -> None:
        self._design(locals())

    # ----------------------------------------------------------------- build
    def _build(self) -> None:
        import casadi as ca

        s: NonlinearMPCSettings = self.settings  # type: ignore[assignment]
        mdl = self.model_
        N, nx, nu = s.horizon, 4, s.n_inputs
        sx, su = self._scale()
        # a plant with its own equations predicts with them where it gives their casadi form
        own = self.plant if isinstance(self.plant, Plant) and self.plant.design_params() is None else None
        f = own.casadi_rhs() if own is not None else None
        ideal = f is None  # the NLP predicts with the ideal equations (as the compiled SQP does)
        if f is None:
            f = IdealPlant(self.params_).casadi_rhs()

        # one shooting interval: RK4 on the scaled state
        xb = ca.SX.sym("x", nx)
        ub = ca.SX.sym("u", nu)
        d = ca.SX.sym("d")
        u_full = ca.vertcat(ub[0] * su[0], (ub[1] * su[1] if nu == 2 else 0) + d)
        h = s.dt / s.rk4_steps
        x = xb * sx
        for _ in range(s.rk4_steps):
            k1 = f(x, u_full)
            k2 = f(x + h / 2 * k1, u_full)
            k3 = f(x + h / 2 * k2, u_full)
            k4 = f(x + h * k3, u_full)
            x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        F = ca.Function("F", [xb, ub, d], [x / sx])
        self.interval_ = F

        # parameters: [x0 (4), xs (4), us (m), r, d] in physical units
        npar = nx + nx + nu + 2
        p = ca.SX.sym("p", npar)
        xs_p, us_p, r_p, d_p = p[nx:2 * nx], p[2 * nx:2 * nx + nu], p[2 * nx + nu], p[2 * nx + nu + 1]
        Qb = ca.DM(mdl.Q * np.outer(sx, sx))
        Pb = ca.DM(mdl.P * np.outer(sx, sx))
        Rb = ca.DM(mdl.R * np.outer(su, su))

        # decision vector, stage by stage: [x_0, u_0, x_1, e_1, u_1, ..., x_N, e_N]
        X, U, E = [], [], []
        w: list[Any] = []
        lbw: list[float] = []
        ubw: list[float] = []
        ix, iu, ie = [], [], []
        pos = 0
        for k in range(N + 1):
            xk = ca.SX.sym(f"x{k}", nx)
            X.append(xk)
            w.append(xk)
            lbw += [-np.inf] * nx
            ubw += [np.inf] * nx
            ix.append(np.arange(pos, pos + nx))
            pos += nx
            if k >= 1:
                ek = ca.SX.sym(f"e{k}")
                E.append(ek)
                w.append(ek)
                lbw.append(0.0)
                ubw.append(np.inf)
                ie.append(pos)
                pos += 1
            if k < N:
                uk = ca.SX.sym(f"u{k}", nu)
                U.append(uk)
                w.append(uk)
                lbw += [-1.0] * nu
                ubw += [1.0] * nu
                iu.append(np.arange(pos, pos + nu))
                pos += nu
        self._ix, self._iu, self._ie = np.array(ix), np.array(iu), np.array(ie)
        self._nw = pos
        tmax = s.theta_max / sx[2]
        rate = mdl.rate_bound / su
        self._has_rate = bool(np.any(np.isfinite(rate)))
        g: list[Any] = []
        lbg: list[float] = []
        ubg: list[float] = []
        J = 0
        for k in range(N):
            xref = (xs_p + ca.vertcat(r_p * s.dt * k, 0, 0, 0)) / sx
            dx = X[k] - xref
            du = U[k] - us_p / su
            J += ca.bilin(Qb, dx, dx) + ca.bilin(Rb, du, du)
            g.append(X[k + 1] - F(X[k], U[k], d_p))
            lbg += [0.0] * nx
            ubg += [0.0] * nx
        xref = (xs_p + ca.vertcat(r_p * s.dt * N, 0, 0, 0)) / sx
        J += ca.bilin(Pb, X[N] - xref, X[N] - xref)
        for k in range(1, N + 1):
            ek = E[k - 1]
            J += s.slack_l1 * ek + s.slack_l2 * ek**2
            g.append(X[k][2] + ek)
            lbg.append(-tmax)
            ubg.append(np.inf)
            g.append(X[k][2] - ek)
            lbg.append(-np.inf)
            ubg.append(tmax)
        self._g_rate0 = None
        if self._has_rate:
            rb = np.where(np.isfinite(rate), rate, np.inf)
            # first row relative to the last applied input: u_0 - u_prev (bounds set per step)
            self._g_rate0 = len(lbg)
            g.append(U[0])
            lbg += [-np.inf] * nu
            ubg += [np.inf] * nu
            for k in range(1, N):
                g.append(U[k] - U[k - 1])
                lbg += list(-rb)
                ubg += list(rb)
            self._rate_scaled = rb
        # fixed initial state via equal simple bounds (set per step)
        self._lbw, self._ubw = np.array(lbw), np.array(ubw)
        self._lbg, self._ubg = np.array(lbg, dtype=float), np.array(ubg, dtype=float)
        nlp = {"x": ca.vertcat(*w), "p": p, "f": J, "g": ca.vertcat(*g)}
        self.solver_ = ca.nlpsol("nmpc", *self._solver_spec(s), nlp, self._solver_options(s))
        self._shift_w = self._shift_index()
        self.iterations_: list[int] = []
        self._problem = NonlinearMPCProblem(
            **self._problem_fields(sx, su, self._has_rate,
                                   self._rate_scaled if self._has_rate else np.full(nu, np.inf)),
            solver=self.solver_, interval=F, solver_name=str(s.solver), rk4_steps=int(s.rk4_steps),
            n_vars=int(self._nw), n_constraints=int(self._lbg.size), ix=readonly(self._ix, np.intp),
            iu=readonly(self._iu, np.intp), ie=readonly(self._ie, np.intp), lbw=readonly(self._lbw),
            ubw=readonly(self._ubw), lbg=readonly(self._lbg), ubg=readonly(self._ubg),
            g_rate0=None if self._g_rate0 is None else int(self._g_rate0), shift=readonly(self._shift_w, np.intp),
            feasibility_tol=FEASIBILITY_TOL, ideal_equations=bool(ideal))
        # the compiled SQP's fixed arguments (it predicts with the ideal equations, as the NLP then does)
        self._newton_problem = newton_problem(self) if s.solver == "newton" and ideal else None

    @staticmethod
    def _solver_spec(s: NonlinearMPCSettings) -> tuple[str]:
        return ("ipopt",) if s.solver == "ipopt" else ("sqpmethod",)

    @staticmethod
    def _solver_options(s: NonlinearMPCSettings) -> dict[str, Any]:
        quiet = {"print_time": False}
        if s.solver == "ipopt":
            return {**quiet, "ipopt": {"print_level": 0, "tol": s.tol, "max_iter": int(s.max_iter),
                                       "sb": "yes", "warm_start_init_point": "yes",
                                       "mu_strategy": "adaptive", "acceptable_iter": 0}}
        opts = {**quiet, "qpsol": "qrqp",
                "qpsol_options": {"print_iter": False, "print_header": False, "print_info": False,
                                  "error_on_fail": False, "max_iter": _QP_MAX_ITER},
                "print_header": False, "print_iteration": False, "print_status": False,
                "hessian_approximation": "exact", "error_on_fail": False,
                "tol_pr": s.tol, "tol_du": s.tol, "min_step_size": 1e-12}
        if s.solver == "rti":
            opts["max_iter"] = 1
        else:
            opts["max_iter"] = int(s.max_iter)
        return opts

    def solver_problem(self) -> NonlinearMPCProblem:
        """The frozen description of this design's NLP (:class:`NonlinearMPCProblem`)."""
        return self._problem

    def warm_start(self) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]] | None:
        """The next solve's start: the last accepted solution w and its multipliers (lam_g, lam_x),
        in the layout of :meth:`solver_problem`; None when the next solve starts cold."""
        if self._w_prev is None or self._lam_g is None or self._lam_x is None:
            return None
        return self._w_prev, self._lam_g, self._lam_x

    def set_warm_start(self, w: NDArray[np.float64], lam_g: NDArray[np.float64],
                       lam_x: NDArray[np.float64]) -> None:
        """Start the next solve from the solution ``w`` (n_vars,) and multipliers ``lam_g``
        (n_constraints,), ``lam_x`` (n_vars,) of the previous sample (shifted by the solve)."""
        self._w_prev, self._lam_g, self._lam_x = w, lam_g, lam_x

    def _shift_index(self) -> NDArray[np.intp]:
        """w index map: stage k+1 -> k (the last stage kept)."""
        idx = np.arange(self._nw)
        out = idx.copy()
        ix, iu, ie = self._ix, self._iu, self._ie
        out[ix[:-1].ravel()] = ix[1:].ravel()
        out[iu[:-1].ravel()] = iu[1:].ravel()
        out[ie[:-1]] = ie[1:]
        return out

    def _reset_solver(self) -> None:
        self._w_prev = None
        self._lam_g = None
        self._lam_x = None

    def reset(self) -> None:
        super().reset()
        self.iterations_ = []
        self.retries_ = 0
        self.newton_steps_ = 0
        # the compiled SQP's run state (its warm start mirrors this controller's, with the Jacobians)
        pr = self._newton_problem
        self._newton: NewtonRuns | None = None if pr is None else NewtonRuns(self, 1, problem=pr)
        self._newton_w: NDArray[np.float64] | None = None

    # ----------------------------------------------------------------- solve
    def _initial_guess(self, x0b: NDArray[np.float64], xs: NDArray[np.float64], us: NDArray[np.float64],
                       r: float, d: float) -> NDArray[np.float64]:
        """Shifted last solution, or the LQR rollout on the nonlinear model when there is none."""
        ix, iu = self._ix, self._iu
        if self._w_prev is not None:
            w = self._w_prev[self._shift_w]
            xN = self._w_prev[ix[-1]]
            xrefN = (xs + np.array([r * self.dt * self.settings.horizon, 0, 0, 0])) / self._sx
            uN = np.clip(us / self._su - self._Kb @ (xN - xrefN), -1.0, 1.0)
            w[iu[-1]] = uN
            w[ix[-1]] = np.asarray(self.interval_(xN, uN, d)).ravel()
            w[ix[0]] = x0b
            return w
        w = np.zeros(self._nw)
        x = x0b.copy()
        for k in range(self.settings.horizon):
            w[ix[k]] = x
            xref = (xs + np.array([r * self.dt * k, 0, 0, 0])) / self._sx
            uk = np.clip(us / self._su - self._Kb @ (x - xref), -1.0, 1.0)
            w[iu[k]] = uk
            x = np.asarray(self.interval_(x, uk, d)).ravel()
        w[ix[-1]] = x
        theta = w[ix[1:, 2]]
        w[self._ie] = np.maximum(np.abs(theta) - self.settings.theta_max / self._sx[2], 0.0)
        return w

    def solve(self, x0: NDArray[np.float64], xs: NDArray[np.float64], us: NDArray[np.float64],
              u_prev: NDArray[np.float64] | None, *, r: float = 0.0,
              compiled: bool | None = None) -> tuple[NDArray[np.float64] | None, str]:
        """One solve as :meth:`step` makes it (see :meth:`MPCBase.solve`); ``compiled`` False: the
        design's casadi solver alone (None: the compiled SQP first where the setting ``solver`` is
        "newton")."""
        self._r_now = float(r)
        return self._solve(x0, xs, us, u_prev, compiled)

    def _solve(self, x0: NDArray[np.float64], xs: NDArray[np.float64], us: NDArray[np.float64],
               u_prev: NDArray[np.float64] | None,
               compiled: bool | None = None) -> tuple[NDArray[np.float64] | None, str]:
        if self._newton is not None and compiled is not False:
            u_newton = self._solve_newton(x0, xs, us, u_prev)
            if u_newton is not None:
                return u_newton, "solved"
            if self.settings.fallback == "lqr":
                return None, "compiled SQP not converged"
        s = self.settings
        r = self._r_now
        d = self._rider_lean
        x0b = x0 / self._sx
        lbw, ubw = self._lbw.copy(), self._ubw.copy()
        lbw[self._ix[0]] = x0b
        ubw[self._ix[0]] = x0b
        lbg, ubg = self._lbg, self._ubg
        if self._g_rate0 is not None:
            lbg, ubg = lbg.copy(), ubg.copy()
            sl = slice(self._g_rate0, self._g_rate0 + s.n_inputs)
            if u_prev is not None:
                lbg[sl] = u_prev / self._su - self._rate_scaled
                ubg[sl] = u_prev / self._su + self._rate_scaled
        par = np.concatenate([x0, xs, us, [r, d]])
        u, status = self._solve_once(x0b, xs, us, r, d, par, lbw, ubw, lbg, ubg)
        if u is None and self._w_prev is not None and s.solver != "rti":
            # retry once from the cold-start guess (LQR rollout, no multipliers): a shifted
            # guess far from upright occasionally stalls the SQP
            self._reset_solver()
            self.retries_ += 1
            u, status = self._solve_once(x0b, xs, us, r, d, par, lbw, ubw, lbg, ubg)
        return u, status

    def _solve_newton(self, x0: NDArray[np.float64], xs: NDArray[np.float64], us: NDArray[np.float64],
                      u_prev: NDArray[np.float64] | None) -> NDArray[np.float64] | None:
        """The compiled SQP from this controller's warm start (the batched path's call for one run):
        the first move where it solved the step (then its solution is the warm start), else None."""
        nr = self._newton
        assert nr is not None
        if self._w_prev is None or self._lam_g is None or self._lam_x is None:
            nr.forget(0)
        elif self._w_prev is not self._newton_w:  # a solution from casadi (or set_warm_start): no Jacobians
            nr.keep(0, self._w_prev, self._lam_g, self._lam_x)
        first = u_prev is None
        last = np.zeros((1, us.size)) if u_prev is None else np.reshape(u_prev, (1, -1))
        solved, u = nr.solve(np.zeros(1, dtype=np.int64), x0.reshape(1, 4), xs.reshape(1, 4), us.reshape(1, -1),
                             np.array([self._r_now]), self._rider_lean, last, first)
        self.iterations_.append(int(nr.iterations[0]))
        if solved.size == 0:
            self.iterations_.pop()  # casadi's SQP takes the step: its iterations are the step's
            return None
        self._w_prev = self._newton_w = nr.w[0].copy()
        self._lam_g = nr.lam_g[0].copy()
        self._lam_x = nr.lam_x[0].copy()
        self.newton_steps_ += 1
        return np.asarray(u[0], dtype=float)

    def _solve_once(self, x0b: NDArray[np.float64], xs: NDArray[np.float64], us: NDArray[np.float64],
                    r: float, d: float, par: NDArray[np.float64], lbw: NDArray[np.float64],
                    ubw: NDArray[np.float64], lbg: NDArray[np.float64],
                    ubg: NDArray[np.float64]) -> tuple[NDArray[np.float64] | None, str]:
        s = self.settings
        w0 = self._initial_guess(x0b, xs, us, r, d)
        args = {"x0": w0, "p": par, "lbx": lbw, "ubx": ubw, "lbg": lbg, "ubg": ubg}
        if self._lam_g is not None:
            args["lam_g0"] = self._lam_g
            args["lam_x0"] = self._lam_x
        sol = self.solver_(**args)
        stats = self.solver_.stats()
        self.iterations_.append(int(stats.get("iter_count", -1)))
        status = str(stats.get("return_status", "unknown"))
        w = np.asarray(sol["x"]).ravel()
        if not np.all(np.isfinite(w)):
            return None, "non-finite solution"
        ok = bool(stats.get("success", False))
        if s.solver == "rti" and status == "Maximum_Iterations_Exceeded":
            ok = True  # one SQP step per sample is the method; the defect is left to the next
        elif not ok and status in _STATIONARY:
            # sqpmethod stops with "Search_Direction_Becomes_Too_Small" when the step
            # vanishes before its (tight) tolerance is met: accept the iterate only if it
            # satisfies the constraints.
            g = np.asarray(sol["g"]).ravel()
            viol = max(float(np.max(lbg - g, initial=0.0)), float(np.max(g - ubg, initial=0.0)),
                       float(np.max(lbw - w, initial=0.0)), float(np.max(w - ubw, initial=0.0)))
            ok = viol <= FEASIBILITY_TOL
            if not ok:
                status = f"{status} (infeasible iterate)"
                self.last_violation_ = viol
        if not ok:
            return None, status
        self._w_prev = w
        self._lam_g = np.asarray(sol["lam_g"]).ravel()
        self._lam_x = np.asarray(sol["lam_x"]).ravel()
        return w[self._iu[0]] * self._su, "solved"

    def batch_policy(self) -> Any:
        """:class:`~segctrl.controllers.mpc_nonlinear_batch.BatchNonlinearMPC` on this design: the
        compiled SQP, this SQP where it does not converge. None (the engine steps the
        runs one by one) with a per-solve time limit, for the "ipopt" and "rti" solvers (the
        shortcut's point is the converged SQP's), ``fallback = "lqr"`` (the batch hands its
        steps to casadi's SQP), or without numba."""
        if (self.settings.time_limit_s > 0 or self.settings.solver not in ("newton", "sqpmethod")
                or self.settings.fallback != "sqpmethod"):
            return None
        try:
            from segctrl.controllers.mpc_nonlinear_batch import BatchNonlinearMPC
        except ImportError:  # numba not installed
            return None
        return BatchNonlinearMPC(self)

    def summary(self) -> dict[str, Any]:
        out = super().summary()
        out["solver"] = self.settings.solver
        it = np.asarray(self.iterations_)
        out["iterations_median"] = float(np.median(it)) if it.size else None
        out["cold_retries"] = int(self.retries_)
        out["newton_steps"] = int(self.newton_steps_)
        return out
