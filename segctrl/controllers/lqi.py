r"""LQI: LQR with integral action on the forward speed, for tracking a rider's speed command.

The design model drops the position x (nothing depends on it, and a speed-tracking
vehicle must not be pulled back to x = 0) and adds the integral of the speed error,
on the ZOH-discretized plant at dt:

.. math::

    \xi_{k+1} = \xi_k + dt\,(\dot x_k - r_k),\qquad
    u_k = -K_v\,(\dot x_k - b\,r_k) - K_\theta\theta_k - K_\omega\dot\theta_k - K_\xi\xi_k,

with :math:`[K_v, K_\theta, K_\omega, K_\xi]` the dLQR gain of the augmented model
(states [x_dot, theta, theta_dot, xi]). Any constant speed r is an equilibrium
(theta = -beta, F_T = 0, x_dot = r) and the integrator removes every steady-state speed
error; b (``speed_weight``, setpoint weighting) shapes the response to a step in the
command: b = 1 commands the full speed error at once (a large backwards thrust first,
since a transporter must roll back to lean forward), b = 0 lets only the integrator
see the command (slow, smooth). Back-calculation anti-windup winds xi back while F_T
saturates. The position is not regulated: its pole stays at z = 1.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from segctrl.controllers.base import DiscreteLinearForm, InputLimits, LinearController
from segctrl.controllers.common import (
    INPUT_SETS,
    as_limits,
    check_declared,
    check_dt,
    check_number,
    loop_poles,
    plant_model,
)
from segctrl.controllers.lq import checked_weights, design_weights, dlqr, driven_model
from segctrl.validation import Choice, Interval

__all__ = ["DEFAULT_LQI_MAX_STATE", "LQI"]

#: Bryson's-rule defaults for [x_dot (m/s), theta (rad), theta_dot (rad/s), speed-error integral (m)].
DEFAULT_LQI_MAX_STATE: tuple[float, ...] = (1.0, 0.1, 0.5, 1.0)


class LQI(LinearController):
    """LQR with integral action on the forward speed (tracks the speed command r, m/s).

    Parameters
    ----------
    plant : TransporterParams, LinearModel or None
        Plant to design for.
    inputs : {"F_T", "F_T+beta"}
        Inputs driven ("beta" cannot move the speed and is refused).
    Q : array_like of shape (4, 4) or (4,), optional
        Weight of [x_dot, theta, theta_dot, xi]; with R. Otherwise Bryson's rule.
    R : array_like of shape (m, m) or (m,), optional
    max_state : array_like of shape (4,), optional
        Bryson's maximum deviations of [x_dot, theta, theta_dot, xi] (m/s, rad, rad/s, m);
        default :data:`DEFAULT_LQI_MAX_STATE`.
    max_input : array_like of shape (m,), optional
        Bryson's maximum deviations of the driven inputs (N, rad).
    speed_weight : float
        Setpoint weight b in [0, 1] of the command in the proportional speed term, default 0.5.
    tracking_time : float
        Anti-windup tracking time (s) of the integrator, default 0.5 s.
    beta : float
        Rider lean offset held (rad) when beta is not driven.
    dt : float
        Sample time (s), default 0.01.
    limits : InputLimits or dict, optional
    """

    name = "lqi"
    tracks_speed = True
    speed_note = "integral action on x_dot - r"
    SETTINGS: ClassVar[dict[str, tuple[str, str]]] = {
        "inputs": ("str", "input set: F_T or F_T+beta"),
        "Q": ("array", "weight of x_dot, theta, theta_dot, speed-error integral"),
        "R": ("array", "input weight"),
        "max_state": ("array", "Bryson's maximum deviations of x_dot, theta, theta_dot, integral"),
        "max_input": ("array", "Bryson's maximum deviations of the driven inputs"),
        "speed_weight": ("number", "setpoint weight of the speed command in [0, 1]"),
        "tracking_time": ("number", "anti-windup tracking time (s)"),
        "beta": ("number", "rider lean offset held (rad)"),
    }
    #: Range or choices of each scalar setting, declared once (segctrl.validation): the Python
    #: check, the design file's and the studio's form derive from it.
    #: An anti-windup tracking time up to 1e9 s (32 years), the "none" users write; beyond, only
    #: the gains' products near overflow.
    CONSTRAINTS: ClassVar[dict[str, Any]] = {
        "inputs": Choice(INPUT_SETS),
        "speed_weight": Interval(0.0, 1.0),
        "tracking_time": Interval(0.0, 1e9, closed="right", unit="s"),
        "beta": Interval(-math.pi / 2, math.pi / 2, closed="neither", unit="rad", low_text="-pi/2", high_text="pi/2"),
    }

    def __init__(self, plant: Any = None, *, inputs: str = "F_T", Q: ArrayLike | None = None,
                 R: ArrayLike | None = None, max_state: ArrayLike | None = None, max_input: ArrayLike | None = None,
                 speed_weight: float = 0.5, tracking_time: float = 0.5, beta: float = 0.0, dt: float = 0.01,
                 limits: InputLimits | dict[str, float] | None = None) -> None:
        self.plant, self.Q, self.R, self.max_state, self.max_input = plant, Q, R, max_state, max_input
        self.inputs = check_declared(self, "inputs", inputs)
        self.dt = check_dt(dt)
        self.limits = limits
        self.limits_ = as_limits(limits)
        self.speed_weight = check_declared(self, "speed_weight", speed_weight)
        self.tracking_time = check_declared(self, "tracking_time", tracking_time)
        self.beta = check_number("beta", check_declared(self, "beta", beta),
                                 minimum=-self.limits_.beta_max, maximum=self.limits_.beta_max)
        model, _ = plant_model(plant)
        self.idx_, _ = driven_model(model, self.inputs, what="LQI (speed tracking)")
        m = len(self.idx_)
        disc = model.discretize(self.dt)
        self.plant_d_ = disc
        sel = disc.select_inputs(self.inputs)
        A = np.zeros((4, 4))
        A[:3, :3] = sel.A[1:, 1:]
        A[3, 0] = self.dt
        A[3, 3] = 1.0
        B = np.zeros((4, m))
        B[:3] = sel.B[1:]
        Q, R, _ = design_weights(Q, R, max_state, max_input, default_max_state=DEFAULT_LQI_MAX_STATE, idx=self.idx_,
                                 inputs=self.inputs, states="x_dot, theta, theta_dot, speed-error integral")
        _, _, self.Q_, self.R_, _ = checked_weights(A, B, Q, R, None)
        self.K_ = dlqr(A, B, self.Q_, self.R_)
        self.form_ = self._form()
        self.poles_, self.regulated_poles_, self.unregulated_ = loop_poles(disc, self.form_)
        self.reset()

    def _form(self) -> DiscreteLinearForm:
        Kv, Kth, Kw, Kxi = (self.K_[:, j] for j in range(4))
        y_star_theta = -self.beta  # equilibrium pitch with lean offset beta
        Ac = np.ones((1, 1))
        Bc = np.zeros((1, 5))
        Bc[0, 1], Bc[0, 4] = self.dt, -self.dt
        Cc = np.zeros((2, 1))
        Dc = np.zeros((2, 5))
        u0 = np.array([0.0, self.beta])
        for row, i in enumerate(self.idx_):
            Cc[i, 0] = -Kxi[row]
            Dc[i, 1] = -Kv[row]
            Dc[i, 2] = -Kth[row]
            Dc[i, 3] = -Kw[row]
            Dc[i, 4] = Kv[row] * self.speed_weight
            u0[i] += Kth[row] * y_star_theta
        # back-calculation on the first driven input: d u / d xi = -K_xi
        Aw = np.zeros((1, 2))
        Aw[0, self.idx_[0]] = -(self.dt / self.tracking_time) / Kxi[0]
        return DiscreteLinearForm(Ac, Bc, Cc, Dc, u0, self.dt, Aw, meta={"controller": self.name,
                                                                        "inputs": self.inputs})

    def with_input_weight(self, scale: float) -> LQI:
        return self.clone(Q=self.Q_, R=float(scale) * self.R_, max_state=None, max_input=None)

    def design_poles(self) -> NDArray[np.complex128]:
        return np.asarray(self.regulated_poles_, dtype=complex)

    def summary(self) -> dict[str, Any]:
        return {"controller": self.name, "dt": self.dt, "inputs": self.inputs, "method": "dlqr (ZOH) with integral",
                "gains": {"K": self.K_.tolist(), "states": ["x_dot", "theta", "theta_dot", "speed_error_integral"],
                          "inputs": self.inputs.split("+")},
                "speed_weight": self.speed_weight, "tracking_time": self.tracking_time, "beta": self.beta,
                "Q": self.Q_.tolist(), "R": self.R_.tolist(), "unregulated_states": self.unregulated_}
