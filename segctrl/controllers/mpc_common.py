r"""What the linear and the nonlinear MPC share: model, targets, LQR fallback, bookkeeping.

*Model.* The plant linearized at the upright (casadi AD) and discretized with a
zero-order hold at the MPC's dt: :math:`x_{k+1} = A x_k + B u_k + B_d d_k`, where
``u`` are the driven inputs (``F_T`` or ``F_T, beta``) and ``d`` is the rider's lean
(rad), a *measured disturbance* that the engine adds to the actuator's beta (so
:math:`B_d` is the beta column of the full input matrix).

*Targets.* For a speed command r (m/s) and lean d the steady state has
:math:`\dot x = r`, :math:`\dot\theta = 0`, and the rider's angle
:math:`\phi = \theta + \beta + d = 0` with :math:`F_T = 0` (exact for the nonlinear plant
too: eq. 2 needs :math:`\sin\phi = 0`, eq. 1 then :math:`F_T = 0` on level ground). With
beta driven, the split of :math:`-d` between theta and beta minimises
:math:`Q_{\theta\theta}\theta^2 + R_{\beta\beta}\beta^2`. The target is linear in (r, d)
and is precomputed as a (4 + m, 2) matrix. The position reference moves at r and is
kept within ``position_error_max`` of the measured position.

*Terminal cost and fallback.* P solves the DARE of (A, B, Q, R) and
:math:`K = (R + B^\top P B)^{-1} B^\top P A`. The fallback input, used whenever a solve
fails, times out or returns non-finite numbers, is the LQR law
:math:`u = u^{ref} - K (x - x^{ref})`, saturated; with inactive constraints the MPC's first
move equals it exactly (the DARE makes the horizon-N cost the infinite-horizon one).
"""

from __future__ import annotations

import inspect
import math
import re
import textwrap
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, fields
from typing import Any, ClassVar, Self

import numpy as np
from numpy.typing import NDArray

from segctrl.controllers.base import Controller, DiscreteLinearForm, InputLimits, LinearController
from segctrl.controllers.common import plant_model
from segctrl.controllers.mpc_settings import MPCSettings, check_holds_rider, parse_mpc_table, settings_from_overrides
from segctrl.errors import ControllerError
from segctrl.linearization import linearize
from segctrl.params import TransporterParams
from segctrl.plant.protocol import Plant

__all__ = ["STATE_SCALE", "ClosedLoopRun", "FallbackLQR", "MPCBase", "MPCModel", "MPCProblem", "dare_gain", "readonly",
           "solve_time_budget"]

#: State scaling [x, x_dot, theta, theta_dot] (m, m/s, rad, rad/s) of both MPCs' optimization
#: variables (inputs are scaled by their bounds).
STATE_SCALE: NDArray[np.float64] = np.array([1.0, 1.0, 0.1, 0.5])

#: The engine's one closed-loop run as :meth:`MPCBase.design_extras` takes it:
#: ``(controller, params, theta0 rad, t_end s) -> (t s, states, inputs, tipped)``
#: (:func:`segctrl.recovery.closed_loop`).
ClosedLoopRun = Callable[[Controller, TransporterParams, float, float],
                         tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], bool]]



def readonly(values: Any, dtype: Any = float) -> NDArray[Any]:
    """A read-only copy of ``values`` as an array of ``dtype`` (the arrays of a frozen problem)."""
    out = np.array(values, dtype=dtype, copy=True)
    out.setflags(write=False)
    return out


@dataclass(frozen=True, eq=False)
class MPCProblem:
    """What a solver of either MPC needs besides its own problem: sizes, scalings, fallback, limits.

    The common part of :class:`~segctrl.controllers.mpc_linear.LinearMPCProblem` and
    :class:`~segctrl.controllers.mpc_nonlinear.NonlinearMPCProblem`, the frozen descriptions
    an MPC gives by ``solver_problem()`` to the code that solves its problem elsewhere (the C
    export, the batched policies). Arrays are read-only copies; equality is identity (a
    problem is design data of one controller).

    Attributes
    ----------
    horizon : int
        Prediction horizon N (samples).
    n_inputs : int
        Driven inputs m (1: F_T; 2: F_T, beta).
    input_index : tuple of int
        The plant inputs driven ([0] or [0, 1]).
    dt : float
        Sample time (s).
    position_error_max : float
        Largest distance (m) of the moving position reference from the measured position.
    state_scale : ndarray of shape (4,)
        Scale of [x, x_dot, theta, theta_dot] (m, m/s, rad, rad/s): scaled = physical / scale.
    input_scale : ndarray of shape (m,)
        Scale of the driven inputs (N, rad): their bounds.
    gain : ndarray of shape (m, 4)
        The LQR fallback gain (physical units), u = u_ref - K (x - x_ref).
    gain_scaled : ndarray of shape (m, 4)
        The same gain on the scaled state and input.
    target_map : ndarray of shape (4 + m, 2)
        [x_s; u_s] = target_map @ [r, d] for speed command r (m/s) and rider lean d (rad).
    u_bound : ndarray of shape (m,)
        Input magnitude bounds (N, rad).
    rate_bound : ndarray of shape (m,)
        Per-sample input change bounds (N, rad); inf for none.
    has_rate : bool
        Some input-rate bound is finite (the problem then has input-rate rows).
    rate_scaled : ndarray of shape (m,)
        The per-sample rate bounds on the scaled inputs (the "no bound" value is the solver's:
        see the concrete problem).
    theta_max_scaled : float
        The soft pitch bound on the scaled pitch.
    Q_scaled, R_scaled, P_scaled : ndarray
        Stage, input and terminal weights on the scaled variables (4, 4), (m, m), (4, 4).
    slack_l1, slack_l2 : float
        Linear and quadratic weights of the pitch slack (scaled units).
    """

    horizon: int
    n_inputs: int
    input_index: tuple[int, ...]
    dt: float
    position_error_max: float
    state_scale: NDArray[np.float64]
    input_scale: NDArray[np.float64]
    gain: NDArray[np.float64]
    gain_scaled: NDArray[np.float64]
    target_map: NDArray[np.float64]
    u_bound: NDArray[np.float64]
    rate_bound: NDArray[np.float64]
    has_rate: bool
    rate_scaled: NDArray[np.float64]
    theta_max_scaled: float
    Q_scaled: NDArray[np.float64]
    R_scaled: NDArray[np.float64]
    P_scaled: NDArray[np.float64]
    slack_l1: float
    slack_l2: float


#: The numpydoc entries of the settings both MPCs take (``dt`` to ``max_input``), written once:
#: a concrete MPC's docstring has a line ``{shared_parameters}`` where they go, and one
#: ``{settings_parameter}`` for its ``settings`` keyword (filled by ``MPCBase.__init_subclass__``).
SHARED_PARAMETERS_DOC = """\
dt : float
    Sample time (s), > 0; default 0.02 s.
inputs : {"F_T", "F_T+beta"}
    Inputs driven: thrust alone (beta is then only the measured rider lean), or thrust
    and lean offset (default).
Q : array_like of shape (4,) or (4, 4), optional
    State weight on [x, x_dot, theta, theta_dot] (1/m^2, s^2/m^2, 1/rad^2, s^2/rad^2),
    symmetric PSD; default (1, 1, 100, 1), or Bryson's rule from ``max_state``.
R : array_like of shape (m,) or (m, m), optional
    Input weight on the driven inputs (1/N^2, 1/rad^2), symmetric PD; default Bryson's
    rule on the input bounds (or on ``max_input``).
terminal : {"dare", "Q"}
    Terminal weight: the DARE solution (default) or the stage weight Q.
theta_max : float
    Soft pitch bound |theta| <= theta_max (rad), default 0.3.
slack_l1 : float
    Exact-penalty weight of the pitch slack (scaled units), >= 0; default 1000.
slack_l2 : float
    Quadratic slack weight (scaled units), > 0; default 10.
limits : InputLimits or dict, optional
    Actuator limits (N, rad, N/s, rad/s); finite magnitude bounds.
slip_mu : float, optional
    Wheel-slip limit |F_T| <= slip_mu (M + Mu) g (N); None for none.
position_error_max : float
    Largest distance (m) of the moving position reference from the measured position; default 1.
max_state : array_like of shape (4,), optional
    Bryson's rule instead of Q: maximum deviations of [x, x_dot, theta, theta_dot] (m, m/s, rad, rad/s).
max_input : array_like of shape (m,), optional
    Bryson's rule instead of R: maximum deviations of the driven inputs (N, rad).
"""
SETTINGS_PARAMETER_DOC = """\
settings : {name}, optional
    Compatibility: a settings object; keywords that differ from their defaults override
    its fields (see :class:`~segctrl.controllers.mpc_settings.{name}`).
"""


def _fill_parameters_doc(doc: str, settings_class: type) -> str:
    """``doc`` with the placeholder lines replaced by the shared entries, at their indentation."""
    texts = {"shared_parameters": SHARED_PARAMETERS_DOC,
             "settings_parameter": SETTINGS_PARAMETER_DOC.format(name=settings_class.__name__)}
    return re.sub(r"^([ \t]*)\{(shared_parameters|settings_parameter)\}\n",
                  lambda m: textwrap.indent(texts[m.group(2)], m.group(1)), doc, flags=re.M)


def _params_of(plant: Any) -> TransporterParams:
    """The transporter of a plant argument: TransporterParams, an IdealPlant, or None (default)."""
    if plant is None:
        return TransporterParams()
    if isinstance(plant, TransporterParams):
        return plant

    if isinstance(plant, Plant) and isinstance(plant.params, TransporterParams):
        return plant.params
    raise ControllerError(f"plant = {type(plant).__name__}: an MPC is designed from the transporter "
                          "(TransporterParams or IdealPlant), whose nonlinear model it predicts with")


def _is_default(value: Any, default: Any) -> bool:
    """True if a keyword was left at its signature default (for merging with a settings object)."""
    if value is default:
        return True
    try:
        return bool(type(value) is type(default) and value == default)
    except (TypeError, ValueError):  # arrays: compared elementwise, so not "the default"
        return False


def solve_time_budget(times_s: Any, dt: float) -> dict[str, Any]:
    """Per-step solve times against the sample period: the MPC's real-time verdict.

    Parameters
    ----------
    times_s : array_like
        Per-step solve times (s), e.g. ``MPCBase.solve_times_``.
    dt : float
        Sample period (s): the time budget of one step.

    Returns
    -------
    dict
        "solve_time_median_ms", "solve_time_p95_ms", "solve_time_max_ms" (ms, None without
        steps), "solve_time_budget_ms" (dt in ms), "steps_over_budget" (fraction 0-1 of the
        steps whose solve time exceeded dt, None without steps) and "solve_steps".
    """
    t = np.asarray(times_s, dtype=float).reshape(-1) * 1e3
    budget = float(dt) * 1e3
    if t.size == 0:
        return {"solve_time_median_ms": None, "solve_time_p95_ms": None, "solve_time_max_ms": None,
                "solve_time_budget_ms": budget, "steps_over_budget": None, "solve_steps": 0}
    return {"solve_time_median_ms": float(np.median(t)), "solve_time_p95_ms": float(np.percentile(t, 95)),
            "solve_time_max_ms": float(np.max(t)), "solve_time_budget_ms": budget,
            "steps_over_budget": float(np.mean(t > budget)), "solve_steps": int(t.size)}


def dare_gain(A: NDArray[np.float64], B: NDArray[np.float64], Q: NDArray[np.float64],
              R: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """DARE solution P (n, n) and gain K (m, n) of u = -K x for x+ = A x + B u.

    Raises
    ------
    ControllerError
        If the Riccati equation has no stabilizing solution (e.g. (A, B) not stabilizable,
        or an unstable mode unobserved by Q).
    """
    from scipy.linalg import solve_discrete_are

    try:
        P = solve_discrete_are(A, B, Q, R)
    except (ValueError, np.linalg.LinAlgError) as exc:
        raise ControllerError(f"the discrete Riccati equation has no stabilizing solution: {exc}") from None
    P = 0.5 * (P + P.T)
    K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
    if np.abs(np.linalg.eigvals(A - B @ K)).max() >= 1.0:
        raise ControllerError("the DARE gain does not stabilize the model (check Q: every unstable mode "
                              "must be weighted)")
    return P, K


class MPCModel:
    """The sampled linear model, targets and LQR data shared by both MPCs.

    Parameters
    ----------
    params : TransporterParams
    settings : MPCSettings
    plant : Plant, optional
        The MPC's plant argument: a plant with its own equations (no ``design_params()``) is
        predicted with their linearization at the upright rest state; else the closed form at ``params``.

    Attributes
    ----------
    A : ndarray (4, 4); B : ndarray (4, m); Bd : ndarray (4,)
        Discrete model at settings.dt (driven inputs; rider-lean column).
    P : ndarray (4, 4)
        Terminal weight (DARE solution, or Q if settings.terminal == "Q").
    K : ndarray (m, 4)
        DARE (dLQR) gain, u = u_ref - K (x - x_ref).
    target_map : ndarray (4 + m, 2)
        [x_s; u_s] = target_map @ [r, d] (x_s[0] is the position offset, zero).
    u_bound : ndarray (m,)
        Input bounds (N, rad), the thrust bound including the slip limit.
    rate_bound : ndarray (m,)
        Per-sample input change bounds (N, rad); inf for none.
    """

    def __init__(self, params: TransporterParams, settings: MPCSettings, plant: Any = None) -> None:
        self.params = params
        self.settings = settings
        idx = settings.input_index
        # a plant object with its own equations: their linearization (its design model)
        own = plant is not None and not isinstance(plant, TransporterParams) and plant.design_params() is None
        cont = plant_model(plant)[0] if own else linearize(params)
        disc = cont.discretize(settings.dt)
        self.A_cont = cont.A
        self.B_cont_full = cont.B
        self.A = disc.A
        self.B = disc.B[:, idx]
        self.Bd = disc.B[:, 1].copy()
        self.Q = settings.Q_matrix
        self.R = settings.R_matrix
        P, K = dare_gain(self.A, self.B, self.Q, self.R)
        self.P_dare = P
        self.P = P if settings.terminal == "dare" else self.Q.copy()
        self.K = K
        self.target_map = self._target_map()
        normal_force = (params.base_mass + params.rider_mass) * params.gravity
        lim = settings.limits
        bounds = [settings.thrust_bound(normal_force), lim.beta_max]
        self.u_bound = np.array(bounds[: settings.n_inputs])
        rates = [lim.thrust_rate_max * settings.dt, lim.beta_rate_max * settings.dt]
        self.rate_bound = np.array(rates[: settings.n_inputs])

    def _target_map(self) -> NDArray[np.float64]:
        """Weighted least-norm steady state for (r, d) (see the module docstring)."""
        m = self.settings.n_inputs
        out = np.zeros((4 + m, 2))
        out[1, 0] = 1.0  # x_dot = r
        idx = self.settings.input_index
        if np.any(self.A_cont[1:, 1]):  # a plant with speed-dependent forces (friction): the input that holds r
            out[4:, 0] = -np.linalg.lstsq(self.B_cont_full[1:, idx], self.A_cont[1:, 1], rcond=None)[0]
        if m == 1:
            out[2, 1] = -1.0  # theta = -d, F_T = 0
        else:
            q, rb = self.Q[2, 2], self.R[1, 1]
            if q + rb <= 0:
                out[2, 1] = -1.0
            else:  # theta + beta = -d minimizing q theta^2 + rb beta^2
                out[2, 1] = -rb / (q + rb)
                out[4 + 1, 1] = -q / (q + rb)
        # check: a steady state of the continuous model
        idx = self.settings.input_index
        for col in range(2):
            xs, us = out[:4, col], out[4:, col]
            d = np.array([0.0, 1.0])[col]
            xdot = self.A_cont @ xs + self.B_cont_full[:, idx] @ us + self.B_cont_full[:, 1] * d
            if np.abs(xdot[1:] - np.array([0.0, 0.0, 0.0])).max() > 1e-9:
                raise ControllerError("internal: the steady-state target is not an equilibrium")
        return out

    def target(self, r: float, d: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Steady state x_s (4,) (position 0) and input u_s (m,) for speed r (m/s), lean d (rad)."""
        v = self.target_map @ np.array([r, d])
        return v[:4], v[4:]


class FallbackLQR(LinearController):
    r"""The MPC's fallback law as a stand-alone linear controller (for comparisons).

    :math:`u = -K (x - x^{ref})` with the position reference integrating the speed command,
    :math:`z_{k+1} = z_k + r\,dt`, :math:`x^{ref} = [z, r, 0, 0]` (no rider-lean feedforward).

    Parameters
    ----------
    K : ndarray of shape (m, 4)
    input_index : list of int
        Plant inputs the rows of K drive ([0] or [0, 1]).
    dt : float
        Sample time (s).
    limits : InputLimits or dict, optional
        Actuator limits (kept as given; :attr:`limits_` is the typed form).
    """

    name = "dlqr"

    def __init__(self, K: NDArray[np.float64], input_index: list[int], dt: float,
                 limits: InputLimits | dict[str, float] | None = None) -> None:
        self.K, self.input_index, self.dt, self.limits = K, input_index, dt, limits
        K = np.atleast_2d(np.asarray(K, dtype=float))
        Kfull = np.zeros((2, 4))
        Kfull[input_index] = K
        Dc = np.zeros((2, 5))
        Dc[:, :4] = -Kfull
        Dc[:, 4] = Kfull[:, 1]
        Bc = np.zeros((1, 5))
        Bc[0, 4] = dt
        self.K_ = Kfull
        self.form_ = DiscreteLinearForm(np.eye(1), Bc, Kfull[:, :1], Dc, np.zeros(2), float(dt))
        self.reset()


class MPCBase(Controller):
    """Bookkeeping shared by the MPCs: references, rider lean, fallback, timing, summary.

    Subclasses implement ``_build()`` (once, at design) and ``_solve(x0, xs, us, u_prev)``
    returning ``(u, status)`` with u the driven inputs (m,) or None on failure.

    Attributes
    ----------
    solve_times_ : list of float
        Wall time of each step's solver call, including the per-step updates (s).
    solve_cpu_times_ : list of float
        The same in CPU time of the calling thread (s): on a loaded machine the wall time
        includes waiting for a core, the CPU time does not.
    fallbacks_ : int
        Steps whose input came from the LQR fallback.
    fallback_reasons_ : Counter
        Why (solver status, "time limit", "non-finite").
    """


    name = "mpc"
    tracks_speed = True
    speed_note = "its cost weighs x_dot - r over the horizon"
    measures_rider_lean = True
    #: The settings dataclass of the concrete MPC.
    settings_class: ClassVar[type[MPCSettings]] = MPCSettings

    def __init_subclass__(cls, **kwargs: Any) -> None:
        """Fill the shared entries into a concrete MPC's "Parameters" section (one text for both)."""
        super().__init_subclass__(**kwargs)
        cls.CONSTRAINTS = cls.settings_class.CONSTRAINTS
        if cls.__doc__:  # None under python -OO
            cls.__doc__ = _fill_parameters_doc(cls.__doc__, cls.settings_class)

    @classmethod
    def resolve_settings(cls, settings: MPCSettings | None, overrides: dict[str, Any]) -> MPCSettings:
        """Settings from a settings object and/or keyword overrides, checked for the right class."""
        if settings is None:
            return settings_from_overrides(cls.settings_class, overrides)
        if not isinstance(settings, cls.settings_class):
            raise ControllerError(f"settings = {settings!r}: expected {cls.settings_class.__name__}")
        base = {f.name: getattr(settings, f.name) for f in fields(settings)}
        for key, weight in (("max_state", "Q"), ("max_input", "R")):
            if key in overrides and weight not in overrides:
                base.pop(weight)
        return settings_from_overrides(cls.settings_class, {**base, **overrides})

    @classmethod
    def settings_from_table(cls, table: dict[str, Any], ctx: Any) -> dict[str, Any]:
        """Keyword settings from a design file's ``[controller]`` table (type checks)."""
        return parse_mpc_table(cls.settings_class, table, ctx)

    def _design(self, arguments: dict[str, Any]) -> None:
        """Store the parameters, resolve the settings, build the model and the solver.

        ``arguments`` are the concrete ``__init__``'s ``locals()``: ``plant``, ``settings``
        and every keyword setting.

        Without ``settings`` every keyword is stored as given (None: the settings class's
        default; ``max_state`` / ``max_input``: Bryson's rule for Q / R). With a settings
        object (compatibility), the keywords that differ from their defaults override its
        fields, and the resolved fields are stored as the parameters (``max_state`` and
        ``max_input`` then None, folded into Q and R), so :meth:`get_params` reports them
        and ``settings = None``.
        """
        sig = inspect.signature(type(self).__init__).parameters
        plant, settings = arguments["plant"], arguments["settings"]
        given = {k: arguments[k] for k in self.param_names() if k not in ("plant", "settings")}
        if settings is None:
            resolved = self.resolve_settings(None, {k: v for k, v in given.items() if v is not None})
            stored = dict(given)
        else:
            overrides = {k: v for k, v in given.items() if not _is_default(v, sig[k].default)}
            resolved = self.resolve_settings(settings, overrides)
            stored = {k: (getattr(resolved, k) if hasattr(resolved, k) else None) for k in given}
        for key, value in stored.items():
            setattr(self, key, value)
        self.plant = plant
        self.params_ = _params_of(plant)

        check_holds_rider(resolved, self.params_)  # limits that cannot hold the rider: refused now
        self.settings = resolved
        self.dt = float(resolved.dt)
        self.limits_ = resolved.limits
        self.model_ = MPCModel(self.params_, resolved, plant)
        self.K_ = self.model_.K
        self._rider_lean = 0.0
        self._r_now = 0.0
        self._build()
        self.reset()

    def _param_value(self, name: str) -> Any:
        # ``settings`` is consumed: its fields are stored as the individual parameters
        return None if name == "settings" else super()._param_value(name)

    # ------------------------------------------------------------ subclass API
    def _build(self) -> None:  # pragma: no cover - abstract in spirit
        raise NotImplementedError

    def _solve(self, x0: NDArray[np.float64], xs: NDArray[np.float64], us: NDArray[np.float64],
               u_prev: NDArray[np.float64] | None) -> tuple[NDArray[np.float64] | None, str]:
        raise NotImplementedError  # pragma: no cover

    def _reset_solver(self) -> None:
        """Forget warm-start data."""

    def solver_problem(self) -> MPCProblem:
        """The frozen description of this design's optimization problem (built once, at design).

        What the code that solves this MPC's problem outside :meth:`step` reads (the C export, the
        batched policies): matrices, scalings, bounds, the warm-start layout. The concrete MPCs
        return their subclass of :class:`MPCProblem`.
        """
        raise NotImplementedError

    def _problem_fields(self, sx: NDArray[np.float64], su: NDArray[np.float64],
                        has_rate: bool, rate_scaled: Any) -> dict[str, Any]:
        """The fields of :class:`MPCProblem` of this design (for a concrete ``_build``)."""
        s, mdl = self.settings, self.model_
        return {"horizon": int(s.horizon), "n_inputs": int(s.n_inputs),
                "input_index": tuple(int(i) for i in s.input_index), "dt": float(self.dt),
                "position_error_max": float(s.position_error_max), "state_scale": readonly(sx),
                "input_scale": readonly(su), "gain": readonly(mdl.K), "gain_scaled": readonly(self._Kb),
                "target_map": readonly(mdl.target_map), "u_bound": readonly(mdl.u_bound),
                "rate_bound": readonly(mdl.rate_bound), "has_rate": bool(has_rate),
                "rate_scaled": readonly(rate_scaled), "theta_max_scaled": float(s.theta_max / sx[2]),
                "Q_scaled": readonly(mdl.Q * np.outer(sx, sx)), "R_scaled": readonly(mdl.R * np.outer(su, su)),
                "P_scaled": readonly(mdl.P * np.outer(sx, sx)), "slack_l1": float(s.slack_l1),
                "slack_l2": float(s.slack_l2)}

    def solve(self, x0: NDArray[np.float64], xs: NDArray[np.float64], us: NDArray[np.float64],
              u_prev: NDArray[np.float64] | None, *, r: float = 0.0) -> tuple[NDArray[np.float64] | None, str]:
        """One solve of the MPC's problem, as :meth:`step` makes it (no timing, fallback or saturation).

        Parameters
        ----------
        x0 : ndarray of shape (4,)
            Measured state (m, m/s, rad, rad/s), finite.
        xs, us : ndarray of shape (4,), (m,)
            Target state (with the moving position reference) and input (:meth:`references`).
        u_prev : ndarray of shape (m,) or None
            The last applied input (N, rad); None at the first sample.
        r : float
            Speed command (m/s), finite.

        Returns
        -------
        u : ndarray of shape (m,) or None
            The first move (driven inputs), or None when the solve failed.
        status : str
            "solved" or the solver's reason.
        """
        self._r_now = float(r)
        return self._solve(x0, xs, us, u_prev)

    def forget_warm_start(self) -> None:
        """Drop the warm start (the next solve starts cold), as after a failed solve."""
        self._reset_solver()

    def run_copy(self) -> Self:
        """A copy for another run of this design, reset: it shares the design (model, problem,
        solver data) and has its own run state (references, warm start, counters); no redesign,
        unlike :meth:`clone`."""
        twin = object.__new__(type(self))
        twin.__dict__.update(self.__dict__)
        twin.reset()
        return twin

    def _scale(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """State and input scales (:data:`STATE_SCALE`, the input bounds), kept as ``_sx``, ``_su``,
        and the fallback gain in scaled units ``_Kb``; for ``_build``."""
        sx = STATE_SCALE
        su = self.model_.u_bound.copy()
        self._sx, self._su = sx, su
        self._Kb = (self.model_.K * sx[None, :]) / su[:, None]
        return sx, su

    # -------------------------------------------------------------- protocol
    def reset(self) -> None:
        self._x_ref = 0.0
        self._u_prev = np.zeros(self.settings.n_inputs)
        self._first = True
        self.solve_times_: list[float] = []
        self.solve_cpu_times_: list[float] = []
        self.fallbacks_ = 0
        self.fallback_reasons_: Counter[str] = Counter()
        self.steps_ = 0
        self._reset_solver()

    def set_rider_lean(self, beta_r: float) -> None:
        """Measured rider lean (rad) the engine adds to beta; used from the next step on."""
        value = float(beta_r)
        self._rider_lean = value if math.isfinite(value) else 0.0

    def actuators(self) -> tuple[str, ...]:
        """The inputs the MPC drives (its ``inputs`` setting): ("F_T",) or ("F_T", "beta")."""
        return tuple(("F_T", "beta")[int(i)] for i in self.settings.input_index)

    def fallback_controller(self) -> FallbackLQR:
        """The LQR law this MPC falls back to, as a linear controller (same K, dt, limits)."""
        return FallbackLQR(self.K_, self.settings.input_index, self.dt, self.limits_)

    def lqr_input(self, y: NDArray[np.float64], xs: NDArray[np.float64],
                  us: NDArray[np.float64]) -> NDArray[np.float64]:
        """The saturated LQR fallback for the driven inputs (m,)."""
        u = us - self.K_ @ (y - xs)
        return self._saturate(u)

    def _saturate(self, u: NDArray[np.float64]) -> NDArray[np.float64]:
        m = self.model_
        if not self._first:
            u = np.clip(u, self._u_prev - m.rate_bound, self._u_prev + m.rate_bound)
        return np.clip(u, -m.u_bound, m.u_bound)

    def references(self, y: NDArray[np.float64], r: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Target state (4,) (with the moving position reference) and input (m,)."""
        xs, us = self.model_.target(r, self._rider_lean)
        emax = self.settings.position_error_max
        self._x_ref = float(np.clip(self._x_ref, y[0] - emax, y[0] + emax))
        xs = xs.copy()
        xs[0] = self._x_ref
        us = np.clip(us, -self.model_.u_bound, self.model_.u_bound)
        return xs, us

    def step(self, y: NDArray[np.float64], t: float, r: float = 0.0, *,
             lean: float | None = None) -> NDArray[np.float64]:
        """Plant input [F_T, beta] (N, rad): the first move of the MPC plan.

        Parameters
        ----------
        y : ndarray of shape (4,)
            Measured [x, x_dot, theta, theta_dot] (m, m/s, rad, rad/s).
        t : float
            Time (s).
        r : float
            Speed command (m/s).
        lean : float, optional
            Measured rider lean (rad) for this step (else the last :meth:`set_rider_lean`).

        Returns
        -------
        ndarray of shape (2,)
            [F_T, beta]; beta is the actuator's lean offset (0 when only F_T is driven);
            always finite and within the limits.
        """
        if lean is not None:
            self.set_rider_lean(lean)
        y = np.asarray(y, dtype=float).reshape(4)
        r = float(r) if math.isfinite(float(r)) else 0.0
        self._r_now = r
        self.steps_ += 1
        if not np.all(np.isfinite(y)):
            # nothing sensible to optimise: hold the target input (never NaN)
            _, us = self.model_.target(r, self._rider_lean)
            u = self._saturate(np.clip(us, -self.model_.u_bound, self.model_.u_bound))
            self._count_fallback("non-finite measurement")
            self.solve_times_.append(0.0)
            self.solve_cpu_times_.append(0.0)
        else:
            xs, us = self.references(y, r)
            self.last_problem_ = (y.copy(), xs, us, None if self._first else self._u_prev.copy())
            c0 = time.thread_time()
            t0 = time.perf_counter()
            u_opt, status = self._solve(y, xs, us, None if self._first else self._u_prev)
            elapsed = time.perf_counter() - t0
            self.solve_cpu_times_.append(time.thread_time() - c0)
            self.solve_times_.append(elapsed)
            limit = self.settings.time_limit_s
            failed = u_opt is None
            if u_opt is not None and not np.all(np.isfinite(u_opt)):
                u_opt, status, failed = None, "non-finite solution", True
            if u_opt is not None and limit > 0 and elapsed > limit:
                u_opt, status = None, "time limit"  # late, not wrong: keep it as the warm start
            if u_opt is None:
                self._count_fallback(status)
                if failed:
                    self._reset_solver()
                u = self.lqr_input(y, xs, us)
            else:
                u = self._saturate(u_opt)
        self._x_ref += r * self.dt
        self._u_prev = u
        self._first = False
        out = np.zeros(2)
        out[self.settings.input_index] = u
        return out

    def batch_policy(self) -> Any:
        """A kernel policy stepping n runs of this MPC at once, or None (the engine then steps
        the runs one by one through :meth:`step`)."""
        return None

    def _count_fallback(self, reason: str) -> None:
        self.fallbacks_ += 1
        self.fallback_reasons_[reason] += 1

    def local_linear_form(self) -> DiscreteLinearForm:
        """The local law near upright with inactive constraints: the fallback dLQR's regulator.

        There the first move is the DARE gain's (see :meth:`local_closed_loop_poles`): the
        :class:`FallbackLQR`'s feedback u = -K x (with its speed-command feedforward), without its
        position reference, a state that integrates the command alone (a pole at z = 1 no state
        of the loop reaches, which would make every loop look marginal).
        """
        f = self.fallback_controller().linear_form()
        return DiscreteLinearForm(np.zeros((0, 0)), np.zeros((0, 5)), np.zeros((2, 0)), f.Dc, f.u0, f.dt,
                                  meta={**f.meta, "local": "the fallback dLQR's regulator"})

    # ------------------------------------------------------------ reporting
    def local_closed_loop_poles(self) -> NDArray[np.complex128]:
        """Poles (z) of the sampled loop near upright with inactive constraints.

        There the MPC's first move is the DARE gain's (tested for the linear MPC to 1e-6;
        the nonlinear MPC agrees to the RK4-vs-ZOH model difference), so these are the
        eigenvalues of A - B K on the ZOH model at dt.
        """
        m = self.model_
        return np.linalg.eigvals(m.A - m.B @ m.K)

    def design_extras(self, *, closed_loop: ClosedLoopRun | None = None, theta0: float = 0.1,
                      t_end: float = 2.0) -> dict[str, Any]:
        """What ``segctrl design`` reports for an MPC: local poles, and solve times of a short run.

        Runs one closed loop on the nonlinear plant (theta0 rad from rest, t_end s) to
        measure the per-step solve time against the sample period (median, p95, max, the
        fraction of steps over dt: :func:`solve_time_budget`) and count fallbacks, then resets;
        ``summary`` is the summary after that run (before the reset).

        Parameters
        ----------
        closed_loop : callable
            The engine's one run, ``closed_loop(controller, params, theta0, t_end) -> (t, states,
            inputs, tipped)`` (:func:`segctrl.recovery.closed_loop`), handed down by the caller:
            the controllers' layer does not import the engine.
        theta0 : float
            Initial pitch of the run (rad), from rest.
        t_end : float
            Length of the run (s).

        Raises
        ------
        ControllerError
            If ``closed_loop`` is not given.
        """
        if closed_loop is None:
            raise ControllerError(f"{self.name}: design_extras needs closed_loop = the engine's one run "
                                  "(segctrl.recovery.closed_loop)")
        poles = self.local_closed_loop_poles()
        poles = poles[np.lexsort((poles.imag, -np.abs(poles)))]
        _, states, _, tipped = closed_loop(self, self.params_, theta0, t_end)
        s = self.summary()
        budget = solve_time_budget(self.solve_times_, self.dt)
        out = {
            "closed_loop_poles": [{"re": float(p.real), "im": float(p.imag)} for p in poles],
            "closed_loop_poles_abs_max": float(np.max(np.abs(poles))),
            "closed_loop_poles_kind": "local: near upright with inactive constraints (the DARE/LQR loop)",
            "domain": "z",
            "stable": bool(np.max(np.abs(poles)) < 1.0),
            "solve_time_median_ms": s["solve_time_median_ms"],
            "solve_time_p95_ms": s["solve_time_p95_ms"],
            "solve_time_max_ms": budget["solve_time_max_ms"],
            "steps_over_budget": budget["steps_over_budget"],
            "solve_time_budget_ms": budget["solve_time_budget_ms"],
            "solve_steps": budget["solve_steps"],
            "fallbacks": s["fallbacks"],
            "characterization_run": {"theta0": theta0, "t_end": t_end, "tipped": bool(tipped),
                                     "final_theta": float(states[-1, 2])},
            "summary": s,  # the summary after this run, beside the times measured in it
        }
        self.reset()
        return out

    @property
    def solve_time_median_ms(self) -> float:
        """Median per-step solve time (ms) since the last reset; nan before any step."""
        return float(np.median(self.solve_times_) * 1e3) if self.solve_times_ else float("nan")

    def solve_times(self) -> list[float]:
        return list(self.solve_times_)

    def summary(self) -> dict[str, Any]:
        """JSON-ready description, including ``solve_time_median_ms`` and ``fallbacks``."""
        times = np.asarray(self.solve_times_) * 1e3
        return {
            "controller": self.name,
            "dt": self.dt,
            "horizon": self.settings.horizon,
            "inputs": self.settings.inputs,
            "gains": {"K_fallback": self.K_.tolist()},
            "terminal_cost": self.settings.terminal,
            "solve_time_median_ms": float(np.median(times)) if times.size else None,
            "solve_time_p95_ms": float(np.percentile(times, 95)) if times.size else None,
            "solve_cpu_time_median_ms": float(np.median(self.solve_cpu_times_) * 1e3) if times.size else None,
            "steps": self.steps_,
            "fallbacks": int(self.fallbacks_),
            "fallback_reasons": dict(self.fallback_reasons_),
            "settings": self.settings.to_dict(),
        }
