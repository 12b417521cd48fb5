r"""Settings of the model predictive controllers, validated in one place.

Both MPCs minimise, over a horizon of N samples of dt seconds,

.. math::

    \sum_{k=0}^{N-1} \left(\delta x_k^\top Q\, \delta x_k + \delta u_k^\top R\, \delta u_k\right)
    + \delta x_N^\top P\, \delta x_N + \sum_{k=1}^{N} \left(\rho_1 \epsilon_k + \rho_2 \epsilon_k^2\right)

with :math:`\delta x = x - x^{ref}`, :math:`\delta u = u - u^{ref}` (the steady-state target
for the speed command and the measured rider lean), P the discrete Riccati (DARE)
solution, and :math:`\epsilon_k \ge 0` the slack of the soft pitch bound
:math:`|\theta_k| \le \theta_{max} + \epsilon_k`. The l1 weight :math:`\rho_1` makes the
penalty exact (the bound holds whenever it can); the small :math:`\rho_2` keeps the QP
strictly convex in the slack.

The range or choices of every scalar field is declared once, in the class's ``CONSTRAINTS``
(:mod:`segctrl.validation`); :meth:`MPCSettings.validate` checks them (and the weights) and
raises :class:`~segctrl.validation.SettingError` (a ControllerError and a ParameterError)
naming the field, its value and what is allowed. The design file's check and the studio's
form derive from the same declarations; the actuator limits check themselves
(:class:`~segctrl.controllers.base.InputLimits`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from segctrl.balance import BALANCED_THETA_BAND, tilt_bound
from segctrl.controllers.base import InputLimits
from segctrl.controllers.common import DT_CONSTRAINT, as_limits, as_matrix
from segctrl.controllers.settings import ControllerSettingsError, parse_settings, setting_kind
from segctrl.errors import ControllerError, suggest
from segctrl.validation import Choice, Flag, Interval, SettingError, check_known, check_setting

__all__ = [
    "BATCH_QP_SOLVERS",
    "INPUT_SETS",
    "LINEAR_SOLVERS",
    "MAX_HORIZON",
    "MAX_RK4_STEPS",
    "MAX_SOLVER_ITERATIONS",
    "NONLINEAR_FALLBACKS",
    "NONLINEAR_SOLVERS",
    "LinearMPCSettings",
    "MPCSettings",
    "NonlinearMPCSettings",
    "parse_mpc_table",
    "settings_from_overrides",
]

#: Input sets an MPC may drive: thrust alone, or thrust and lean offset.
INPUT_SETS: tuple[str, ...] = ("F_T", "F_T+beta")
#: Solvers of the nonlinear MPC's step: the compiled SQP with casadi's SQP where it does not settle
#: the step (default), casadi's SQP alone, IPOPT (the reference), one SQP step per sample.
NONLINEAR_SOLVERS: tuple[str, ...] = ("newton", "sqpmethod", "ipopt", "rti")
#: Where the compiled SQP does not converge: casadi's SQP (default), or the LQR input (the generated C's choice).
NONLINEAR_FALLBACKS: tuple[str, ...] = ("sqpmethod", "lqr")
TERMINAL_COSTS: tuple[str, ...] = ("dare", "Q")
#: QP solvers of the batched linear MPC: the compiled dual active-set method, or OSQP per run (the reference).
BATCH_QP_SOLVERS: tuple[str, ...] = ("active_set", "osqp")
#: QP solvers of the linear MPC's single-run step (the same two: compiled active set, or OSQP).
LINEAR_SOLVERS: tuple[str, ...] = BATCH_QP_SOLVERS


def _vector(value: Any, n: int, name: str) -> NDArray[np.float64]:
    """A weight given as a scalar, a diagonal of length n, or an (n, n) matrix -> (n, n)."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ControllerError(f"{name} = {value!r}: expected numbers") from None
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.ndim == 1:
        if arr.shape != (n,):
            raise ControllerError(f"{name} has {arr.size} entries: expected {n} (a diagonal) or an ({n}, {n}) matrix")
        arr = np.diag(arr)
    if arr.shape != (n, n):
        raise ControllerError(f"{name} has shape {arr.shape}: expected ({n},) or ({n}, {n})")
    arr = as_matrix(name, arr, (n, n))  # finite and within the weights' bound, the entry named
    if not np.allclose(arr, arr.T, atol=1e-12 * max(1.0, float(np.abs(arr).max()))):
        raise ControllerError(f"{name} is not symmetric")
    return 0.5 * (arr + arr.T)


def _finite_or_str(value: float) -> float | str:
    """JSON-safe number: inf as "inf"."""
    return value if math.isfinite(value) else ("inf" if value > 0 else "-inf")


#: Longest prediction horizon (samples): 1000, the delay's bound (segctrl.constants.MAX_DELAY_STEPS),
#: 10 s at 100 Hz. The upright's unstable pole (+3.5 rad/s for the report's transporter) grows a
#: prediction error by e^35 = 1.6e15 over 10 s, the end of double precision's digits, so a longer
#: horizon predicts nothing; the QP's size (and memory) grows with it.
MAX_HORIZON: int = 1000
#: Most solver iterations per solve (and OSQP's adaptive-rho interval): 1,000,000, 250 times OSQP's
#: default 4000; a solver that needs more has failed (the LQR fallback takes over).
MAX_SOLVER_ITERATIONS: int = 1_000_000
#: Most RK4 steps per shooting interval: 1000 resolve the interval far below every other error of
#: the model; each step is a node of the NLP's expression graph (its memory grows with them).
MAX_RK4_STEPS: int = 1000


@dataclass(frozen=True)
class MPCSettings:
    """Settings shared by the linear and the nonlinear MPC.

    Attributes
    ----------
    horizon : int
        Prediction horizon N (samples), >= 1.
    dt : float
        Sample time (s), > 0; the MPC runs at this rate.
    inputs : str
        Inputs the MPC drives: ``"F_T"`` (thrust; beta is then only the measured rider
        lean) or ``"F_T+beta"`` (thrust and lean offset).
    Q : array_like
        State weight on [x, x_dot, theta, theta_dot] (1/m^2, s^2/m^2, 1/rad^2, s^2/rad^2):
        diagonal (4,) or matrix (4, 4), symmetric positive semidefinite.
    R : array_like or None
        Input weight on [F_T] or [F_T, beta] (1/N^2, 1/rad^2): diagonal or matrix,
        symmetric positive definite. None (default): Bryson's rule on the input bounds,
        diag(1/thrust_max^2, 1/beta_max^2).
    terminal : str
        ``"dare"`` (the discrete Riccati solution, default) or ``"Q"`` (the stage weight;
        kept to show that it does not stabilize every weighting).
    theta_max : float
        Soft pitch bound |theta| <= theta_max (rad), > 0.
    slack_l1 : float
        Exact-penalty weight rho_1 on the pitch slack (per rad, in the cost's scaled units), >= 0.
    slack_l2 : float
        Quadratic slack weight rho_2 (per rad^2, scaled), > 0.
    limits : InputLimits
        |F_T| <= thrust_max (N), |beta| <= beta_max (rad) and the rate limits (N/s, rad/s).
    slip_mu : float or None
        Wheel-slip limit |F_T| <= slip_mu * N with N the static normal force (M + Mu) g (N);
        None for none.
    position_error_max : float
        The position reference (which moves at the speed command) is kept within this
        distance (m) of the measured position, so a saturated acceleration does not wind
        up a position error; > 0.
    """

    horizon: int = 50
    dt: float = 0.02
    inputs: str = "F_T+beta"
    Q: Any = (1.0, 1.0, 100.0, 1.0)
    R: Any = None
    terminal: str = "dare"
    theta_max: float = 0.3
    slack_l1: float = 1000.0
    slack_l2: float = 10.0
    limits: InputLimits = field(default_factory=InputLimits)
    slip_mu: float | None = None
    position_error_max: float = 1.0

    #: The range or choices of each scalar setting (``None`` passes for the optional ones).
    CONSTRAINTS: ClassVar[dict[str, Any]] = {
        "horizon": Interval(1, MAX_HORIZON, integer=True, unit="samples"),
        "dt": DT_CONSTRAINT,
        "inputs": Choice(INPUT_SETS),
        "terminal": Choice(TERMINAL_COSTS),
        "theta_max": Interval(0.0, math.pi / 2, closed="neither", unit="rad", high_text="pi/2"),
        "slack_l1": Interval(0.0, math.inf),
        "slack_l2": Interval(0.0, math.inf, closed="neither"),
        "slip_mu": Interval(0.0, math.inf, closed="neither"),
        "position_error_max": Interval(0.0, math.inf, closed="neither", unit="m"),
    }

    def __post_init__(self) -> None:
        self.validate()

    # ------------------------------------------------------------------ checks
    def validate(self) -> None:
        """Check every field; raise SettingError (a ControllerError) naming the first bad one."""
        for name in self.CONSTRAINTS:
            check_setting(self.CONSTRAINTS, name, getattr(self, name))
        if not isinstance(self.limits, InputLimits):
            raise SettingError(f"limits = {self.limits!r}: expected InputLimits")
        Q = _vector(self.Q, 4, "Q")
        if np.linalg.eigvalsh(Q).min() < -1e-12 * max(1.0, float(np.abs(Q).max())):
            raise ControllerError(f"Q = {np.asarray(self.Q).tolist()}: must be positive semidefinite "
                                  "(no negative weights)")
        R = self.R_matrix
        if np.linalg.eigvalsh(R).min() <= 0:
            raise ControllerError(f"R = {np.asarray(self.R).tolist()}: must be positive definite "
                                  f"(every weight > 0) for inputs {self.inputs}")

    # --------------------------------------------------------------- derived
    @property
    def n_inputs(self) -> int:
        """Number of driven inputs m (1 or 2)."""
        return 1 if self.inputs == "F_T" else 2

    @property
    def input_index(self) -> list[int]:
        """Indices of the driven inputs in the plant input [F_T, beta]."""
        return [0] if self.inputs == "F_T" else [0, 1]

    @property
    def Q_matrix(self) -> NDArray[np.float64]:
        """Q as a (4, 4) matrix."""
        return _vector(self.Q, 4, "Q")

    @property
    def R_matrix(self) -> NDArray[np.float64]:
        """R as an (m, m) matrix."""
        if self.R is None:
            lim = self.limits
            return np.diag([1.0 / lim.thrust_max**2, 1.0 / lim.beta_max**2][: self.n_inputs])
        return _vector(self.R, self.n_inputs, "R")

    @property
    def time_limit_s(self) -> float:
        """The per-solve wall-time limit actually used (s), from a ``time_limit`` field; 0 means none."""
        limit = getattr(self, "time_limit", None)
        return 0.0 if limit is None else float(limit)

    def thrust_bound(self, normal_force: float) -> float:
        """The thrust bound (N): thrust_max, tightened by slip_mu * normal_force if set."""
        bound = float(self.limits.thrust_max)
        if self.slip_mu is not None:
            bound = min(bound, float(self.slip_mu) * normal_force)
        return bound

    def with_changes(self, **changes: Any) -> MPCSettings:
        """A validated copy with some fields replaced; unknown names are rejected."""
        check_known(changes, [f.name for f in fields(self)], what="MPC setting", error=ControllerError)
        return replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        out: dict[str, Any] = {}
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, InputLimits):
                value = {k.name: _finite_or_str(getattr(value, k.name)) for k in fields(value)}
            elif isinstance(value, (tuple, list, np.ndarray)):
                value = np.asarray(value, dtype=float).tolist()
            out[f.name] = value
        return out


@dataclass(frozen=True)
class LinearMPCSettings(MPCSettings):
    """Settings of the linear MPC (adds the QP solvers' settings).

    Attributes
    ----------
    solver : str
        The QP solver of the single-run ``step``: ``"active_set"`` (default: the condensed QP of
        :class:`~segctrl.controllers.mpc_batch.CondensedQP` by the compiled dual active-set method
        of :mod:`segctrl.controllers.qp_batch`, warm started from the last active set moved one
        stage ahead, exactly as the batched path with ``batch_qp = "active_set"``: the same
        inputs to rounding) or ``"osqp"`` (OSQP with the settings below: the reference). The
        OSQP settings below apply to ``"osqp"`` (and to ``batch_qp = "osqp"``, the C export).
    eps_abs, eps_rel : float
        OSQP absolute and relative tolerances (on the QP scaled to order one), > 0.
    max_iter : int
        OSQP iteration limit; reaching it is a solver failure (LQR fallback).
    time_limit : float or None
        Wall-time limit per solve (s), OSQP's own and checked after the solve; a late
        solution is replaced by the LQR input (counted as a fallback). 0 or None (default):
        none, so that simulations do not depend on the machine's load; set it (e.g. to the
        sample time) to emulate a real-time deadline.
    polish : bool
        Let OSQP polish the solution (an extra KKT solve on the active set: exact
        first moves at a small cost).
    rho : float
        OSQP's initial ADMM step.
    adaptive_rho_interval : int
        OSQP: iterations between step-size updates (a refactorization each); 0 automatic.
    warm_start : str
        ``"shift"`` (the last solution moved one sample ahead, default), ``"last"``
        (OSQP's own: the last solution as is) or ``"none"``.
    accept_inaccurate : bool
        Use a solution OSQP reports "solved inaccurate" (it stopped at max_iter or the time
        limit with the tolerances met only loosely; counted in ``inaccurate_solves``)
        instead of falling back. Measured here: with the soft pitch bound active, ADMM
        needs thousands of iterations, and the LQR fallback then overshoots the bound by
        70 %; the inaccurate plan keeps it.
    unconstrained_shortcut : bool
        Before calling OSQP, roll the LQR law out over the horizon; if that plan meets every
        constraint (input and rate bounds, pitch bound with zero slack) it *is* the QP's
        optimum (with the DARE terminal cost the unconstrained minimizer is the LQR plan, and
        a feasible unconstrained minimizer of a convex QP is its constrained one), exact
        where OSQP is exact to its tolerance, and OSQP is skipped (default True; counted in
        ``unconstrained_steps``). Used only with ``terminal = "dare"``: with another terminal
        weight the unconstrained optimum is not the LQR plan. False: OSQP on every step (the
        solver benchmark).
    batch_qp : str
        The QP solver of the batched path (all runs of a Monte Carlo chunk stepped together,
        :mod:`segctrl.controllers.mpc_batch`): ``"active_set"`` (default: the condensed QP by
        the compiled dual active-set method of :mod:`segctrl.controllers.qp_batch`, exact to
        rounding) or ``"osqp"`` (each run's own OSQP solver, as the per-run path on OSQP: the
        reference). The per-run path (``step``) uses ``solver``.
    """

    solver: str = "active_set"

    eps_abs: float = 1e-5
    eps_rel: float = 1e-5
    max_iter: int = 4000
    time_limit: float | None = None
    polish: bool = True
    rho: float = 0.1
    adaptive_rho_interval: int = 25
    warm_start: str = "shift"
    accept_inaccurate: bool = True
    unconstrained_shortcut: bool = True
    batch_qp: str = "active_set"

    CONSTRAINTS: ClassVar[dict[str, Any]] = {
        **MPCSettings.CONSTRAINTS,
        "solver": Choice(LINEAR_SOLVERS),
        "eps_abs": Interval(0.0, math.inf, closed="neither"),
        "eps_rel": Interval(0.0, math.inf),
        "max_iter": Interval(1, MAX_SOLVER_ITERATIONS, integer=True),
        "time_limit": Interval(0.0, math.inf, unit="s"),
        "polish": Flag(),
        "rho": Interval(0.0, math.inf, closed="neither"),
        "adaptive_rho_interval": Interval(0, MAX_SOLVER_ITERATIONS, integer=True),
        "warm_start": Choice(("shift", "last", "none")),
        "accept_inaccurate": Flag(),
        "unconstrained_shortcut": Flag(),
        "batch_qp": Choice(BATCH_QP_SOLVERS),
    }


@dataclass(frozen=True)
class NonlinearMPCSettings(MPCSettings):
    """Settings of the casadi nonlinear MPC (multiple shooting, RK4 per interval).

    Attributes
    ----------
    horizon : int
        Default 30 samples.
    solver : str
        ``"newton"`` (default: segctrl's compiled SQP of
        :mod:`segctrl.controllers.mpc_nonlinear_newton`, the batched path's, where it converges
        with only the input bounds binding -- then its point is a KKT point of the full NLP --
        and casadi's ``sqpmethod`` on the other steps, exactly the batched path's decision),
        ``"sqpmethod"`` (casadi SQP with the qrqp active-set QP solver on every step),
        ``"ipopt"`` (interior point, the reference) or ``"rti"`` (real-time iteration:
        one SQP step per sample from the shifted last solution). The batched campaign path
        steps ``"newton"`` and ``"sqpmethod"`` alike (the compiled SQP, casadi's elsewhere).
    rk4_steps : int
        RK4 steps inside each shooting interval, >= 1.
    tol : float
        Optimality/feasibility tolerance of the NLP solver, > 0.
    max_iter : int
        Iteration limit (SQP iterations or IPOPT iterations), >= 1; ignored by "rti".
    time_limit : float or None
        Wall-time per solve (s) beyond which the result is rejected (LQR fallback);
        0 or None (default): none (see LinearMPCSettings.time_limit).
    fallback : str
        Where ``solver = "newton"``'s compiled SQP does not converge: ``"sqpmethod"`` (default:
        casadi's SQP takes the step) or ``"lqr"`` (the saturated LQR input, the warm start
        forgotten: the decision of the generated C of ``segctrl export --target c``).
    """

    horizon: int = 30
    solver: str = "newton"
    rk4_steps: int = 1
    tol: float = 1e-8
    max_iter: int = 20
    time_limit: float | None = None
    fallback: str = "sqpmethod"

    CONSTRAINTS: ClassVar[dict[str, Any]] = {
        **MPCSettings.CONSTRAINTS,
        "solver": Choice(NONLINEAR_SOLVERS),
        "fallback": Choice(NONLINEAR_FALLBACKS),
        "rk4_steps": Interval(1, MAX_RK4_STEPS, integer=True),
        "tol": Interval(0.0, math.inf, closed="neither"),
        "max_iter": Interval(1, MAX_SOLVER_ITERATIONS, integer=True),
        "time_limit": Interval(0.0, math.inf, unit="s"),
    }


#: Integer-valued settings (a TOML float like 50.0 is accepted only if integral).
_INTEGER_FIELDS = ("horizon", "max_iter", "adaptive_rho_interval", "rk4_steps")
#: Design-file keys besides the settings fields: Bryson's rule maximum deviations.
_BRYSON_KEYS = ("max_state", "max_input")


def settings_from_overrides(cls: type[MPCSettings], overrides: dict[str, Any]) -> MPCSettings:
    """Validated settings of class ``cls`` from keyword overrides (as a design table gives them).

    Accepts every field of ``cls``; ``limits`` as an InputLimits or a mapping of its fields;
    and, instead of Q / R, Bryson's rule ``max_state`` (4 maximum deviations: m, m/s, rad,
    rad/s) / ``max_input`` (one per driven input: N, rad), Q = diag(1 / max_state^2).

    Raises
    ------
    ControllerError
        Unknown names (with the closest valid one), wrong types or values.
    """
    valid = [f.name for f in fields(cls)]
    allowed = valid + list(_BRYSON_KEYS)
    kw = dict(overrides)
    for key in kw:
        if key not in allowed:
            raise ControllerError(f"unknown setting '{key}' of {cls.__name__}{suggest(key, allowed)}; "
                                  f"valid: {', '.join(allowed)}")
    if "limits" in kw and isinstance(kw["limits"], dict):
        kw["limits"] = as_limits(kw["limits"])
    for key in _INTEGER_FIELDS:
        value = kw.get(key)
        if isinstance(value, float) and value.is_integer():
            kw[key] = int(value)
    for key, weight in (("max_state", "Q"), ("max_input", "R")):
        if key in kw:
            if weight in kw:
                raise ControllerError(f"give either {weight} or {key} (Bryson's rule), not both")
            dev = np.atleast_1d(np.asarray(kw.pop(key), dtype=float))
            if dev.ndim != 1 or not np.all(np.isfinite(dev)) or np.any(dev <= 0):
                raise ControllerError(f"{key} = {dev.tolist()}: expected positive finite maximum deviations")
            kw[weight] = tuple(1.0 / dev**2)
    for key in ("Q", "R"):
        if isinstance(kw.get(key), list):
            kw[key] = np.asarray(kw[key], dtype=float)
    return cls(**kw)


def parse_mpc_table(cls: type[MPCSettings], table: dict[str, Any], ctx: Any) -> dict[str, Any]:
    """Check a ``[controller]`` table (without ``type``) for an MPC; returns keyword settings.

    Types are checked here (with the file, table and key in the message); values when the
    controller is built.
    """
    schema: dict[str, tuple[str, str]] = {}
    for f in fields(cls):
        if f.name in ("dt", "limits"):
            continue
        schema[f.name] = (setting_kind(cls.CONSTRAINTS.get(f.name)), f.name)
    schema["max_state"] = ("array", "Bryson's rule maximum deviations of x, x_dot, theta, theta_dot")
    schema["max_input"] = ("array", "Bryson's rule maximum deviations of the driven inputs")
    out = parse_settings(schema, table, ctx, cls.CONSTRAINTS)
    for key in _INTEGER_FIELDS:
        value = out.get(key)
        if isinstance(value, float):
            if not value.is_integer():
                raise ControllerSettingsError(str(ctx.error(key, f"{value!r}: expected an integer")))
            out[key] = int(value)
    return out


def check_holds_rider(settings: MPCSettings, params: Any) -> None:
    """Refuse limits under which no input holds the rider balanced (static balance).

    From the pitch equation at rest (:mod:`segctrl.recovery`, "The dynamic tilt bound"),
    theta_ddot = b cos(phi) (a1 g tan(phi) - F_T) / D with phi = theta + beta: at a tilt theta
    the rider is held or brought back only if some admissible input gives
    F_T >= a1 g tan(theta - beta), i.e. theta <= atan(F_max / (a1 g)) (+ beta_max when the
    MPC drives beta) -- :func:`segctrl.balance.tilt_bound`. A balanced rider is one within
    the recovery criterion's band |theta| <= theta_band (0.05 rad,
    :data:`segctrl.balance.BALANCED_THETA_BAND`), or within the MPC's own soft bound
    ``theta_max`` if that is tighter: the limits must hold every such tilt. F_max is
    ``thrust_max``, tightened by ``slip_mu`` (M + Mu) g when set.

    Parameters
    ----------
    settings : MPCSettings
    params : TransporterParams
        The transporter the MPC is designed for.

    Raises
    ------
    ControllerError
        Naming ``limits.thrust_max``, its value and the required minimum (N).
    """
    band = BALANCED_THETA_BAND
    hold = min(float(settings.theta_max), band)
    drives_beta = "beta" in settings.inputs
    beta_part = float(settings.limits.beta_max) if drives_beta else 0.0
    f_max = settings.thrust_bound(float(params.total_mass) * float(params.gravity))
    if tilt_bound(f_max, params, beta_part) >= hold:
        return
    need = float(params.a1) * float(params.gravity) * math.tan(hold - beta_part)
    slip = f" (slip_mu = {settings.slip_mu:g} caps it at {f_max:.1f} N)" if f_max < settings.limits.thrust_max else ""
    lean = f", beta_max = {beta_part:g} rad" if drives_beta else ", inputs = 'F_T': beta does not help"
    where = "the soft bound theta_max" if hold < band else "the balanced band of segctrl.recovery"
    raise ControllerError(
        f"limits.thrust_max = {settings.limits.thrust_max:g} N{slip}: cannot hold the rider balanced at "
        f"|theta| = {hold:g} rad ({where}); holding a tilt theta needs F_max >= a1 g tan(theta - beta_max), so "
        f"thrust_max must be >= {need:.1f} N (a1 = {float(params.a1):.2f} kg{lean})")
