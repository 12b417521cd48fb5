r"""Linear-quadratic regulators: the generic :func:`lqr` / :func:`dlqr`, and the :class:`LQR` controller.

:func:`lqr` minimises

.. math::

    J = \int_0^\infty x^T Q x + u^T R u + 2 x^T N u \; dt

for :math:`\dot x = A x + B u` and returns K of :math:`u = -K x`,
:math:`K = R^{-1}(B^T P + N^T)` with P the stabilizing solution of the continuous
algebraic Riccati equation (scipy's ``solve_continuous_are``); :func:`dlqr` is the
discrete counterpart (DARE, :math:`K = (R + B^T P B)^{-1}(B^T P A + N^T)`). Both work
on any model, so textbook cases can be checked with them; both equal python-control's
``lqr``/``dlqr``.

:class:`LQR` designs that gain for the transporter on the continuous model or, by
default, on its zero-order-hold discretization at the controller's sample time (dLQR),
for the input set ``"F_T"``, ``"beta"`` or ``"F_T+beta"``. An input set whose
uncontrollable modes are not asymptotically stable is refused, naming them: beta
alone leaves the double integrator of x and x_dot (eigenvalue 0, multiplicity 2)
uncontrollable -- the lean offset moves the rider's pitch, it cannot regulate speed
or position -- so a beta-only LQR does not exist; use ``"F_T"`` or ``"F_T+beta"``.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from segctrl.controllers.base import DiscreteLinearForm, InputLimits, LinearController
from segctrl.controllers.common import (
    INPUT_NAMES,
    INPUT_SETS,
    STATE_NAMES,
    as_limits,
    as_matrix,
    check_declared,
    check_dt,
    check_number,
    check_pd,
    check_psd,
    describe_mode,
    plant_model,
    uncontrollable_modes,
)
from segctrl.errors import ControllerError
from segctrl.linearization import LinearModel
from segctrl.validation import Choice, Flag, Interval

__all__ = [
    "DEFAULT_MAX_INPUT",
    "DEFAULT_MAX_STATE",
    "LQR",
    "bryson_weights",
    "check_input_set",
    "checked_weights",
    "design_weights",
    "dlqr",
    "driven_model",
    "lqr",
    "state_feedback_form",
]

#: Bryson's-rule default maximum deviations of [x, x_dot, theta, theta_dot] (m, m/s, rad, rad/s).
DEFAULT_MAX_STATE: tuple[float, ...] = (1.0, 1.0, 0.1, 0.5)
#: Bryson's-rule default maximum deviations of [F_T, beta] (N, rad).
DEFAULT_MAX_INPUT: tuple[float, ...] = (100.0, 0.1)


def _unpack(A: Any, B: Any, Q: Any, R: Any, N: Any) -> tuple[Any, ...]:
    if isinstance(A, LinearModel):
        model = A
        if B is not None:  # lqr(model, Q, R[, N]) positionally
            if N is not None:
                raise ControllerError("lqr(model, Q, R, N): too many arguments for a LinearModel")
            B, Q, R, N = None, B, Q, R
        return model.A, model.B, Q, R, N, model.dt
    return A, B, Q, R, N, None


def checked_weights(A: ArrayLike, B: ArrayLike, Q: ArrayLike, R: ArrayLike, N: ArrayLike | None) -> tuple[NDArray, ...]:
    """``(A, B, Q, R, N)`` as float arrays with their shapes checked (ControllerError naming the bad one)."""
    A = np.atleast_2d(np.asarray(A, dtype=float))
    n = A.shape[0]
    if A.shape != (n, n):
        raise ControllerError(f"A has shape {A.shape}: must be square")
    B = np.asarray(B, dtype=float)
    if B.ndim == 1:
        B = B.reshape(n, -1)
    if B.ndim != 2 or B.shape[0] != n:
        raise ControllerError(f"B has shape {B.shape}: expected ({n}, m)")
    m = B.shape[1]
    if Q is None or R is None:
        raise ControllerError("Q and R are required (state and input weights)")
    Qm = check_psd("Q", as_matrix("Q", Q, (n, n)))
    Rm = check_pd("R", as_matrix("R", np.atleast_1d(R) if np.ndim(R) == 0 else R, (m, m)))
    Nm = np.zeros((n, m)) if N is None else as_matrix("N", N, (n, m), diag_ok=False)
    if N is not None:
        check_psd("[[Q, N], [N^T, R]]", np.block([[Qm, Nm], [Nm.T, Rm]]))
    return A, B, Qm, Rm, Nm


def _riccati(solve: Any, A: NDArray[np.float64], B: NDArray[np.float64], Q: NDArray[np.float64],
             R: NDArray[np.float64], N: NDArray[np.float64], *, who: str, boundary: str) -> NDArray[np.float64]:
    """P from scipy's ``solve_continuous_are`` or ``solve_discrete_are``; its failure as a ControllerError."""
    try:
        return solve(A, B, Q, R, s=N)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise ControllerError(f"{who}: no stabilizing Riccati solution ({exc}); check that (A, B) is "
                              f"stabilizable and that Q observes every mode on {boundary}") from None


def lqr(A: Any, B: Any = None, Q: Any = None, R: Any = None, N: Any = None) -> NDArray[np.float64]:
    """Continuous-time LQR gain K (u = -K x); a discrete LinearModel gets :func:`dlqr`.

    Parameters
    ----------
    A : array_like of shape (n, n), or LinearModel
        State matrix, or a model (then call ``lqr(model, Q, R)``; a model with dt set is
        solved in discrete time).
    B : array_like of shape (n, m)
        Input matrix (omit with a model).
    Q : array_like of shape (n, n) (or its diagonal, n numbers)
        State weight, symmetric positive semidefinite.
    R : array_like of shape (m, m) (or its diagonal; a scalar when m = 1)
        Input weight, symmetric positive definite.
    N : array_like of shape (n, m), optional
        Cross weight; [[Q, N], [N^T, R]] must be positive semidefinite.

    Returns
    -------
    K : ndarray of shape (m, n)

    Raises
    ------
    ControllerError
        Bad shapes or weights, or no stabilizing solution ((A, B) not stabilizable or
        (Q, A) with an unobservable mode on the imaginary axis).
    """
    from scipy.linalg import solve_continuous_are

    A, B, Q, R, N, dt = _unpack(A, B, Q, R, N)
    if dt is not None:
        return dlqr(A, B, Q, R, N)
    A, B, Q, R, N = checked_weights(A, B, Q, R, N)
    P = _riccati(solve_continuous_are, A, B, Q, R, N, who="lqr", boundary="the imaginary axis")
    K = np.linalg.solve(R, B.T @ P + N.T)
    if np.max(np.linalg.eigvals(A - B @ K).real) >= 0:
        raise ControllerError("lqr: the Riccati solution does not stabilize (A, B): some closed-loop pole has "
                              "Re >= 0 (an unstabilizable mode, or Q misses a mode on the imaginary axis)")
    return K


def dlqr(A: Any, B: Any = None, Q: Any = None, R: Any = None, N: Any = None) -> NDArray[np.float64]:
    """Discrete-time LQR gain K (u_k = -K x_k) of x_{k+1} = A x_k + B u_k; see :func:`lqr`."""
    from scipy.linalg import solve_discrete_are

    A, B, Q, R, N, _ = _unpack(A, B, Q, R, N)
    A, B, Q, R, N = checked_weights(A, B, Q, R, N)
    P = _riccati(solve_discrete_are, A, B, Q, R, N, who="dlqr", boundary="the unit circle")
    K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A + N.T)
    if np.max(np.abs(np.linalg.eigvals(A - B @ K))) >= 1:
        raise ControllerError("dlqr: the Riccati solution does not stabilize (A, B): some closed-loop pole "
                              "has |z| >= 1")
    return K


def bryson_weights(max_state: ArrayLike, max_input: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    r"""Bryson's rule: :math:`Q = \mathrm{diag}(1/x_{i,\max}^2)`, :math:`R = \mathrm{diag}(1/u_{j,\max}^2)`.

    Parameters
    ----------
    max_state : array_like of shape (n,)
        Largest acceptable deviation of each state (its unit); inf for "do not weight".
    max_input : array_like of shape (m,)
        Largest acceptable deviation of each input (its unit), finite.
    """
    xs = np.asarray(max_state, dtype=float).reshape(-1)
    us = np.asarray(max_input, dtype=float).reshape(-1)
    for name, v, allow_inf in (("max_state", xs, True), ("max_input", us, False)):
        for i, val in enumerate(v):
            check_number(f"{name}[{i}]", val, minimum=0.0, strict=True, allow_inf=allow_inf)
    return np.diag(1.0 / xs**2), np.diag(1.0 / us**2)


def check_input_set(inputs: str, A: NDArray[np.float64], B: NDArray[np.float64], *, discrete: bool = False,
                    what: str = "LQR") -> None:
    """Refuse an input set whose uncontrollable modes are not asymptotically stable, naming them."""
    bad = [m for m in uncontrollable_modes(A, B, discrete=discrete) if not m["stable"]]
    if bad:
        modes = "; ".join(describe_mode(m) for m in bad)
        hint = (" beta alone moves only the rider's pitch: it balances but cannot regulate speed or "
                "position (the double integrator of x, x_dot); use inputs = 'F_T' (or 'F_T+beta')."
                if inputs == "beta" else "")
        raise ControllerError(f"inputs = {inputs!r}: {what} impossible, uncontrollable modes that are not "
                              f"stable: {modes}.{hint}")


def driven_model(model: Any, inputs: str, *, what: str) -> tuple[list[int], Any]:
    """The driven inputs' indices in [F_T, beta] and the continuous model restricted to them.

    Raises
    ------
    ControllerError
        From :func:`check_input_set`: the input set leaves a mode that is not stable
        uncontrollable (``what`` names the design in the message).
    """
    idx = [INPUT_NAMES.index(n) for n in inputs.split("+")]
    cont = model.select_inputs(inputs)
    check_input_set(inputs, cont.A, cont.B, what=what)
    return idx, cont


def design_weights(Q: ArrayLike | None, R: ArrayLike | None, max_state: ArrayLike | None,
                   max_input: ArrayLike | None, *, default_max_state: tuple[float, ...], idx: list[int],
                   inputs: str, states: str) -> tuple[Any, Any, str]:
    """The weights (Q, R) of an LQ design: as given, or Bryson's rule from maximum deviations.

    Parameters
    ----------
    Q, R : array_like or None
        Explicit weights: both or neither.
    max_state, max_input : array_like or None
        Bryson's rule maximum deviations (of the design's 4 states; of the driven inputs),
        instead of Q and R; None for ``default_max_state`` and :data:`DEFAULT_MAX_INPUT`.
    idx : list of int
        The driven inputs (indices in [F_T, beta]); ``inputs`` their name.
    states : str
        The design states, for messages ("x, x_dot, theta, theta_dot").

    Returns
    -------
    Q, R
        The weights (not yet checked: :func:`dlqr` does).
    source : {"explicit", "bryson"}
    """
    if (Q is None) != (R is None):
        raise ControllerError("Q and R: give both, or neither (then Bryson's rule from max_state/max_input)")
    if Q is not None and (max_state is not None or max_input is not None):
        raise ControllerError("max_state/max_input: give either Q and R or Bryson's maximum deviations, not both")
    if Q is not None:
        return Q, R, "explicit"
    xs = default_max_state if max_state is None else max_state
    us = [DEFAULT_MAX_INPUT[i] for i in idx] if max_input is None else max_input
    if np.size(xs) != 4:
        raise ControllerError(f"max_state has {np.size(xs)} entries: expected 4 ({states})")
    if np.size(us) != len(idx):
        raise ControllerError(f"max_input has {np.size(us)} entries: expected {len(idx)} ({inputs})")
    Q, R = bryson_weights(xs, us)
    return Q, R, "bryson"


def state_feedback_form(K: NDArray[np.float64], idx: list[int], dt: float, *, beta0: float = 0.0,
                        thrust0: float = 0.0, meta: dict[str, Any] | None = None) -> DiscreteLinearForm:
    """The static form u = u* - K (y - y*) about the upright equilibrium with lean beta0.

    The equilibrium at rest with lean offset beta0 (rad) is theta* = -beta0 (rider's COM
    above the axle), F_T* = 0; the input not in ``idx`` is held at its nominal value
    (thrust0 N, beta0 rad).
    """
    y_star = np.array([0.0, 0.0, -beta0, 0.0])
    u_star = np.array([thrust0, beta0])
    Dc = np.zeros((2, 5))
    u0 = u_star.copy()
    for row, i in enumerate(idx):
        Dc[i, :4] = -K[row]
        u0[i] = u_star[i] + K[row] @ y_star
    return DiscreteLinearForm(np.zeros((0, 0)), np.zeros((0, 5)), np.zeros((2, 0)), Dc, u0, dt,
                              meta=dict(meta or {}))


class LQR(LinearController):
    """State-feedback LQR for the transporter: u = u* - K (y - y*).

    Parameters
    ----------
    plant : TransporterParams, LinearModel or None
        The plant to design for (see :func:`segctrl.controllers.common.plant_model`).
    inputs : {"F_T", "beta", "F_T+beta"}
        Inputs driven; the other is held (F_T at 0 N, beta at ``beta``). "beta" is refused
        (its uncontrollable double integrator at 0 is not stable).
    Q : array_like of shape (4, 4) or (4,), optional
        State weight (symmetric PSD). With R; otherwise Bryson's rule is used.
    R : array_like of shape (m, m) or (m,), optional
        Input weight (symmetric PD), m = number of inputs driven.
    N : array_like of shape (4, m), optional
        Cross weight.
    max_state : array_like of shape (4,), optional
        Bryson's rule maximum deviations of [x, x_dot, theta, theta_dot] (m, m/s, rad, rad/s);
        default :data:`DEFAULT_MAX_STATE`.
    max_input : array_like of shape (m,), optional
        Bryson's rule maximum deviations of the driven inputs (N, rad); default from
        :data:`DEFAULT_MAX_INPUT`.
    discrete : bool
        True (default): dLQR on the ZOH-discretized model at dt. False: continuous LQR,
        then run at dt (check its sampled closed loop).
    dt : float
        Sample time (s), default 0.01.
    beta : float
        Nominal rider lean offset (rad), held when beta is not driven; the equilibrium is
        theta* = -beta.
    limits : InputLimits or dict, optional
        Actuator limits (defaults: 400 N, 0.35 rad).
    """

    name = "lqr"
    tracks_speed = False
    speed_note = "regulates position x to 0: a speed command is ignored"
    SETTINGS: ClassVar[dict[str, tuple[str, str]]] = {
        "inputs": ("str", "input set: F_T, beta or F_T+beta"),
        "Q": ("array", "state weight (4x4 or its diagonal)"),
        "R": ("array", "input weight (m x m or its diagonal)"),
        "N": ("array", "cross weight (4 x m)"),
        "max_state": ("array", "Bryson's rule maximum deviations of x, x_dot, theta, theta_dot"),
        "max_input": ("array", "Bryson's rule maximum deviations of the driven inputs"),
        "discrete": ("bool", "true: dLQR on the ZOH model; false: continuous LQR"),
        "beta": ("number", "nominal rider lean offset (rad)"),
    }
    #: Range or choices of each scalar setting, declared once (segctrl.validation): the Python
    #: check, the design file's and the studio's form derive from it.
    CONSTRAINTS: ClassVar[dict[str, Any]] = {
        "inputs": Choice(INPUT_SETS),
        "discrete": Flag(),
        "beta": Interval(-0.5, 0.5, unit="rad"),
    }

    def __init__(self, plant: Any = None, *, inputs: str = "F_T", Q: ArrayLike | None = None,
                 R: ArrayLike | None = None, N: ArrayLike | None = None, max_state: ArrayLike | None = None,
                 max_input: ArrayLike | None = None, discrete: bool = True, dt: float = 0.01, beta: float = 0.0,
                 limits: InputLimits | dict[str, float] | None = None) -> None:
        self.plant, self.Q, self.R, self.N = plant, Q, R, N
        self.max_state, self.max_input = max_state, max_input
        self.inputs = check_declared(self, "inputs", inputs)
        self.dt = check_dt(dt)
        self.discrete = check_declared(self, "discrete", discrete)
        self.beta = check_declared(self, "beta", beta)
        self.limits = limits
        self.limits_ = as_limits(limits)
        model, self.params_ = plant_model(plant)
        self.idx_, cont = driven_model(model, self.inputs, what="LQR")
        disc = cont.discretize(self.dt)
        Q, R, self.weights_from_ = design_weights(Q, R, max_state, max_input, default_max_state=DEFAULT_MAX_STATE,
                                                  idx=self.idx_, inputs=self.inputs,
                                                  states="x, x_dot, theta, theta_dot")
        _, _, self.Q_, self.R_, self.N_ = checked_weights(cont.A, cont.B, Q, R, N)
        self.K_ = dlqr(disc.A, disc.B, self.Q_, self.R_, self.N_) if discrete else \
            lqr(cont.A, cont.B, self.Q_, self.R_, self.N_)
        self.plant_ = model
        self.plant_d_ = disc
        self.poles_ = np.linalg.eigvals(disc.A - disc.B @ self.K_)
        if np.max(np.abs(self.poles_)) >= 1:
            raise ControllerError(f"discrete = false: the continuous LQR gain is unstable when sampled at dt = "
                                  f"{self.dt} s (max |z| = {np.max(np.abs(self.poles_)):.4f}); use discrete = true "
                                  "or a smaller dt")
        self.form_ = state_feedback_form(self.K_, self.idx_, self.dt, beta0=self.beta,
                                         meta={"controller": self.name, "inputs": self.inputs})
        self.reset()

    def with_input_weight(self, scale: float) -> LQR:
        return self.clone(Q=self.Q_, R=float(scale) * self.R_, max_state=None, max_input=None)

    def design_poles(self) -> NDArray[np.complex128]:
        return np.asarray(self.poles_, dtype=complex)

    def summary(self) -> dict[str, Any]:
        return {
            "controller": self.name,
            "dt": self.dt,
            "inputs": self.inputs,
            "method": "dlqr (ZOH)" if self.discrete else "lqr (continuous)",
            "weights": self.weights_from_,
            "gains": {"K": self.K_.tolist(), "states": list(STATE_NAMES), "inputs": self.inputs.split("+")},
            "Q": self.Q_.tolist(),
            "R": self.R_.tolist(),
            "N": self.N_.tolist(),
            "beta": self.beta,
        }
