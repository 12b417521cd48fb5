r"""The report's nonlinear transporter (section 3.2, eqs. 1-2), batch-first.

State ``s = [x, x_dot, theta, theta_dot]`` (m, m/s, rad, rad/s), input
``u = [F_T, beta]`` (N, rad). The rider's angle from the vertical is
:math:`\phi = \theta + \beta`, and its centre of mass G sits at
:math:`x + L_G \sin\phi` ahead of the axle, :math:`L_G\cos\phi` above it. As in the
report, beta enters as a lean offset: the kinetics use :math:`\dot\theta` as the
rider's angular rate (the report's :math:`a_G`).

With the extensions used by the closed-loop engine -- a horizontal push
:math:`F_p` at G and a ground slope :math:`\alpha` (x measured along the slope,
uphill positive; theta from the true vertical) -- the equations are the
Euler-Lagrange equations of

.. math::

    T = \tfrac12 a_1 \dot x^2 + b\cos(\phi+\alpha)\dot x\dot\theta + \tfrac12 c\,\dot\theta^2,
    \qquad V = (M + M_u) g x \sin\alpha + b g \cos\phi,

with :math:`a_1 = M + I_{O,w}/R^2 + M_u`, :math:`b = M_u L_G`,
:math:`c = M_u L_G^2 + I_{G,u}`:

.. math::

    \begin{bmatrix} a_1 & b\cos(\phi+\alpha) \\ b\cos(\phi+\alpha) & c \end{bmatrix}
    \begin{bmatrix}\ddot x\\ \ddot\theta\end{bmatrix} =
    \begin{bmatrix} F_T + F_p\cos\alpha + b\sin(\phi+\alpha)\dot\theta^2 - (M+M_u)g\sin\alpha \\
                    b g\sin\phi + F_p L_G\cos\phi \end{bmatrix}

For :math:`\alpha = F_p = 0` these are exactly the report's eqs. (1) and (2).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from segctrl.constants import MAX_SLOPE
from segctrl.errors import ParameterError
from segctrl.params import BatchParams, TransporterParams
from segctrl.plant.equations import ideal_accel
from segctrl.plant.ideal_batch import IdealBatchRHS
from segctrl.plant.protocol import PlantBase

__all__ = [
    "INPUT_NAMES",
    "INPUT_UNITS",
    "STATE_NAMES",
    "STATE_UNITS",
    "IdealPlant",
    "accel_constants",
    "accelerations",
    "energy",
    "equilibrium_thrust",
    "ideal_rhs",
]

STATE_NAMES: tuple[str, ...] = ("x", "x_dot", "theta", "theta_dot")
STATE_UNITS: tuple[str, ...] = ("m", "m/s", "rad", "rad/s")
INPUT_NAMES: tuple[str, ...] = ("F_T", "beta")
INPUT_UNITS: tuple[str, ...] = ("N", "rad")

Params = TransporterParams | BatchParams


def accelerations(
    x_dot: Any,
    theta: Any,
    theta_dot: Any,
    thrust: Any,
    beta: Any,
    p: Params,
    *,
    push: Any = 0.0,
    slope: Any = 0.0,
    sin: Any = np.sin,
    cos: Any = np.cos,
) -> tuple[Any, Any]:
    """Solve the 2x2 mass matrix of eqs. (1)-(2) for (x_ddot, theta_ddot).

    A wrapper of :func:`segctrl.plant.equations.ideal_accel` (the one source of the
    equations) for numpy arrays (any common broadcast shape) and casadi symbols alike
    (pass ``sin=ca.sin, cos=ca.cos``).

    Parameters
    ----------
    x_dot, theta, theta_dot : array_like or casadi symbol
        Speed (m/s; the accelerations do not depend on it), pitch (rad) and pitch rate (rad/s).
    thrust, beta : array_like or casadi symbol
        Thrust F_T (N) and lean offset beta (rad).
    p : TransporterParams or BatchParams
        Physical parameters (scalars or arrays broadcastable with the state).
    push : array_like, optional
        Horizontal force on the rider's COM (N).
    slope : array_like, optional
        Ground slope (rad), uphill positive.

    Returns
    -------
    x_ddot, theta_ddot
        Accelerations (m/s^2, rad/s^2).
    """
    phi = theta + beta
    sa, ca = np.sin(slope), np.cos(slope)
    return ideal_accel(sin(phi), cos(phi), theta_dot, thrust, push, *_constants(p, sa, ca))


def _constants(p: Params, sa: Any, ca: Any) -> tuple[Any, ...]:
    """The constants of :func:`ideal_accel` after (sp, cp, theta_dot, thrust, push), from params."""
    return (p.coupling, p.a1, p.axle_pitch_inertia, p.gravity_torque, p.com_height, sa, ca,
            p.total_weight * sa)


def accel_constants(p: Params, sa: Any = 0.0, ca: Any = 1.0) -> tuple[Any, ...]:
    """The constants of :func:`~segctrl.plant.equations.ideal_accel` after its first five arguments, for the
    transporter ``p`` on a slope of sine ``sa``, cosine ``ca`` (level ground by default)."""
    return _constants(p, sa, ca)


def ideal_rhs(
    s: NDArray[np.float64],
    u: NDArray[np.float64],
    p: Params,
    push: ArrayLike = 0.0,
    slope: ArrayLike = 0.0,
) -> NDArray[np.float64]:
    """Fast, unchecked state derivative for arrays of shape (..., 4) and (..., 2)."""
    xdd, thdd = accelerations(s[..., 1], s[..., 2], s[..., 3], u[..., 0], u[..., 1], p,
                              push=push, slope=slope)
    return np.stack((s[..., 1], xdd, s[..., 3], thdd), axis=-1)


def energy(s: ArrayLike, u: ArrayLike, p: Params, slope: ArrayLike = 0.0) -> NDArray[np.float64]:
    """Total mechanical energy T + V (J) for state(s) s and input(s) u.

    Potential energy is zero with the axle at x = 0 and G at the axle height.

    Parameters
    ----------
    s : array_like of shape (4,) or (n, 4)
    u : array_like of shape (2,) or (n, 2)
        Only beta (rad) matters here.
    p : TransporterParams or BatchParams
    slope : array_like, optional
        Ground slope (rad).
    """
    s = np.asarray(s, dtype=float)
    u = np.asarray(u, dtype=float)
    x, xd, th, thd = (s[..., i] for i in range(4))
    phi = th + u[..., 1]
    b = p.coupling
    kinetic = 0.5 * p.a1 * xd**2 + b * np.cos(phi + slope) * xd * thd + 0.5 * p.pitch_inertia * thd**2
    potential = p.total_weight * x * np.sin(slope) + b * p.gravity * np.cos(phi)
    return kinetic + potential


def equilibrium_thrust(phi: ArrayLike, p: Params, *, linear: bool = False) -> NDArray[np.float64]:
    r"""Thrust (N) that holds the rider at lean phi (rad) in steady acceleration.

    With :math:`\dot\theta = \ddot\theta = 0`, eq. (2) gives
    :math:`\ddot x = g\tan\phi` and eq. (1) :math:`F^* = a_1 g \tan\phi`; the
    linearized eqs. (3)-(4) give :math:`F^* = a_1 g \phi`.
    """
    phi = np.asarray(phi, dtype=float)
    return p.a1 * p.gravity * (phi if linear else np.tan(phi))


class IdealPlant(PlantBase):
    """The report's rigid, no-slip plant with the checked/fast entry pair.

    Parameters
    ----------
    params : TransporterParams, optional
        Physical parameters; the report's defaults if omitted.
    slope : float, optional
        Ground slope (rad), uphill positive; None for level ground.

    A subclass that writes its own equations (overrides :meth:`rhs`) runs on them
    everywhere: :meth:`kernel_form`, :meth:`casadi_rhs` and :meth:`design_params` give the
    ideal plant's fast form, casadi form and closed-form design model only to a plant whose
    equations are the ideal plant's (:meth:`has_ideal_equations`), so the engine integrates
    the subclass's ``rhs`` and the design linearizes it.
    """

    name = "ideal"
    state_names = STATE_NAMES
    state_units = STATE_UNITS
    input_names = INPUT_NAMES
    input_units = INPUT_UNITS
    n_states = 4

    def __init__(self, params: TransporterParams | None = None, *, slope: float | None = 0.0) -> None:
        self.params = params if params is not None else TransporterParams()
        slope = 0.0 if slope is None else slope
        if not np.isfinite(slope) or abs(slope) >= MAX_SLOPE:
            raise ParameterError(f"slope = {slope!r} rad: must be finite with |slope| < pi/4")
        self.slope = float(slope)

    def __repr__(self) -> str:
        return f"IdealPlant({self.params!r}, slope={self.slope})"

    def dynamics(self, t: float, s: ArrayLike, u: ArrayLike, push: ArrayLike = 0.0) -> NDArray[np.float64]:
        """State derivative for one state (4,) or a batch (n, 4); checked shapes.

        Parameters
        ----------
        t : float
            Time (s); the plant is time-invariant, kept for solver signatures.
        s : array_like of shape (4,) or (n, 4)
            State(s) [x, x_dot, theta, theta_dot] (m, m/s, rad, rad/s).
        u : array_like of shape (2,) or (n, 2)
            Input(s) [F_T, beta] (N, rad).
        push : array_like, optional
            Horizontal force on the rider's COM (N), scalar or shape (n,).

        Returns
        -------
        ndarray of the shape of s
        """
        s, u = self._checked(s, u)
        return self.rhs(s, u, push)  # a subclass's own equations

    def rhs(self, s: NDArray[np.float64], u: NDArray[np.float64], push: ArrayLike = 0.0) -> NDArray[np.float64]:
        """Fast, unchecked state derivative of states (..., 4), inputs (..., 2) (see :func:`ideal_rhs`)."""
        return ideal_rhs(s, u, self.params, push, self.slope)

    def has_ideal_equations(self) -> bool:
        """True if this plant's equations are the ideal plant's own (no subclass overrides them).

        The members the engine's fast form replaces -- :meth:`rhs`, :meth:`step`,
        :meth:`measure`, :meth:`canonical`, :meth:`monitor` -- must all be
        :class:`IdealPlant`'s; a subclass overriding any of them gets the generic paths.
        """
        cls = type(self)
        return (cls.rhs is IdealPlant.rhs and cls.step is IdealPlant.step and cls.measure is IdealPlant.measure
                and cls.canonical is IdealPlant.canonical and cls.monitor is IdealPlant.monitor)

    def kernel_form(self, slope: Any = None) -> Any:
        """The engine's fast batch form (:class:`~segctrl.plant.ideal_batch.IdealBatchRHS`) at ``slope``.

        ``slope`` (rad, scalar or per run) defaults to the plant's own. None for a subclass
        with its own equations (:meth:`has_ideal_equations`): the engine then integrates its
        :meth:`rhs` with the generic RK4.
        """
        if not self.has_ideal_equations():
            return None
        return IdealBatchRHS(self.params, self.slope if slope is None else slope)

    def design_params(self) -> Any:
        """The parameters whose closed-form upright model a controller is designed on.

        None for a subclass with its own equations: its :meth:`rhs` is linearized instead.
        """
        return self.params if self.has_ideal_equations() else None

    def energy(self, s: ArrayLike, u: ArrayLike) -> NDArray[np.float64]:
        """Total mechanical energy (J); see :func:`energy`."""
        return energy(s, u, self.params, self.slope)

    def measure(self, s: NDArray[np.float64]) -> NDArray[np.float64]:
        """The four canonical states [x, x_dot, theta, theta_dot] of a plant state."""
        return s

    def initial_state(self, theta0: float = 0.0, x_dot0: float = 0.0) -> NDArray[np.float64]:
        """Plant state at rest except for tilt theta0 (rad) and speed x_dot0 (m/s)."""
        return np.array([0.0, x_dot0, theta0, 0.0])

    def casadi_rhs(self) -> Any:
        """casadi Function ``f(s[4], u[2]) -> s_dot[4]`` of the same equations.

        None for a subclass with its own :meth:`rhs` (this form would not be its equations).
        """
        if type(self).rhs is not IdealPlant.rhs:
            return None
        import casadi as ca

        s = ca.SX.sym("s", 4)
        u = ca.SX.sym("u", 2)
        sa, cs = np.sin(self.slope), np.cos(self.slope)
        phi = s[2] + u[1]
        xdd, thdd = ideal_accel(ca.sin(phi), ca.cos(phi), s[3], u[0], 0.0,
                                *(float(v) for v in _constants(self.params, sa, cs)))
        return ca.Function("ideal_rhs", [s, u], [ca.vertcat(s[1], xdd, s[3], thdd)],
                           ["s", "u"], ["s_dot"])
