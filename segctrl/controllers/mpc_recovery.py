r"""Largest recoverable initial tilt of a controller on the nonlinear plant.

:func:`max_recoverable_theta0` bisects on the initial pitch theta0 (rad, from rest) for
the largest value from which a controller brings the rider back upright within
``t_end`` seconds, on the nonlinear plant with the actuator limits applied: each trial is
one run of the closed-loop engine (:func:`segctrl.simulate.simulate`; sampled data,
zero-order hold, RK4 substeps). "Recovered" means: never tipped (|theta| < pi/2) and, at
``t_end``, |theta| < ``theta_tol`` and |theta_dot| < ``rate_tol``. Bisection assumes that
recoverability is monotone in theta0; :func:`is_recovered` on a grid checks that where it
matters.

Used to compare LQR, linear MPC and nonlinear MPC at the same thrust limit F_max;
the report layer calls it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from segctrl.constants import TIP_ANGLE
from segctrl.controllers.base import Controller, InputLimits
from segctrl.errors import ControllerError
from segctrl.params import TransporterParams

__all__ = ["RecoveryResult", "closed_loop", "is_recovered", "max_recoverable_theta0"]


Trajectory = tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], bool]


def _run(controller: Controller, params: TransporterParams, theta0: float, t_end: float, *,
         substep: float, limits: InputLimits | None, push: tuple[float, float, float] | None,
         speed_command: float) -> Any:
    """The closed loop as one run of the engine (:func:`segctrl.simulate.simulate`)."""
    from segctrl.simulate.closedloop import simulate
    from segctrl.simulate.scenario import Push, Scenario

    dt = float(controller.dt)
    nsub = max(1, round(dt / substep))
    pushes = () if push is None else (Push(float(push[0]), float(push[1]), float(push[2])),)
    scenario = Scenario(t_end=t_end, theta0=float(theta0), speed_command=float(speed_command), pushes=pushes,
                        limits=limits)
    return simulate(controller, params, scenario, substep=dt / nsub)


def closed_loop(controller: Controller, params: TransporterParams, theta0: float, t_end: float, *,
                substep: float = 1e-3, limits: InputLimits | None = None,
                push: tuple[float, float, float] | None = None, speed_command: float = 0.0) -> Trajectory:
    """One sampled-data closed loop on the nonlinear plant, run by the engine.

    The engine's loop (:func:`segctrl.simulate.simulate`): the controller stepped every
    ``controller.dt`` seconds, its output held through the limited actuator, RK4 substeps,
    a tip located inside the substep where |theta| crosses pi/2.

    Parameters
    ----------
    controller : Controller
        Stepped every ``controller.dt`` seconds; reset first.
    params : TransporterParams
    theta0 : float
        Initial pitch (rad), from rest.
    t_end : float
        Duration (s).
    substep : float
        RK4 step (s); the sample time is split into round(dt / substep) steps.
    limits : InputLimits, optional
        Actuator limits applied to the controller's output (its own ``limits`` by default).
    push : (force N, duration s, time s), optional
        A horizontal push on the rider's COM.
    speed_command : float
        Constant speed command (m/s).

    Returns
    -------
    t : ndarray (m + 1,)
        Sample times (s); after a tip the last entry is the tip time.
    states : ndarray (m + 1, 4)
        States at those times (the interpolated tip state last, after a tip).
    inputs : ndarray (m, 2)
        The inputs applied over each interval.
    tipped : bool
    """
    res = _run(controller, params, theta0, t_end, substep=substep, limits=limits, push=push,
               speed_command=speed_command)
    return res.t, res.states, res.inputs[:-1], bool(res.metrics["tipped"])


def is_recovered(controller: Controller, params: TransporterParams, theta0: float, *, t_end: float = 5.0,
                 theta_tol: float = 0.02, rate_tol: float = 0.1, substep: float = 1e-3) -> bool:
    """True if the controller brings the rider upright from theta0 (rad) within t_end (s)."""
    _, states, _, tipped = closed_loop(controller, params, theta0, t_end, substep=substep)
    return (not tipped) and abs(states[-1, 2]) < theta_tol and abs(states[-1, 3]) < rate_tol


@dataclass(frozen=True)
class RecoveryResult:
    """Outcome of :func:`max_recoverable_theta0`.

    Attributes
    ----------
    controller : str
    theta0_max : float
        Largest recoverable initial tilt found (rad), within ``tolerance``.
    tolerance : float
        Bisection bracket width (rad).
    thrust_max : float
        F_max the controller ran with (N).
    evaluations : int
        Closed loops run.
    """

    controller: str
    theta0_max: float
    tolerance: float
    thrust_max: float
    evaluations: int

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        return {"controller": self.controller, "theta0_max": self.theta0_max, "tolerance": self.tolerance,
                "thrust_max": self.thrust_max, "evaluations": self.evaluations}


def max_recoverable_theta0(controller: Controller, params: TransporterParams | None = None, *,
                           lo: float = 0.0, hi: float = 1.5, tolerance: float = 2e-3, t_end: float = 5.0,
                           substep: float = 1e-3) -> RecoveryResult:
    """Largest initial tilt (rad) from which ``controller`` recovers, by bisection.

    Parameters
    ----------
    controller : Controller
        Any controller of the protocol; its ``limits`` (F_max, beta_max) are applied.
    params : TransporterParams, optional
        The plant (the report's transporter by default).
    lo, hi : float
        Initial bracket (rad); ``lo`` must be recoverable (0 always is for a stabilizing
        controller), ``hi`` < pi/2.
    tolerance : float
        Stop when the bracket is narrower (rad).
    t_end : float
        Time allowed to recover (s).

    Raises
    ------
    ControllerError
        If the bracket is invalid or ``lo`` is not recoverable.
    """
    p = params if params is not None else TransporterParams()
    if not (0.0 <= lo < hi < TIP_ANGLE):
        raise ControllerError(f"bracket lo = {lo!r}, hi = {hi!r} rad: need 0 <= lo < hi < pi/2")
    if not tolerance > 0:
        raise ControllerError(f"tolerance = {tolerance!r} rad: must be > 0")
    evals = 0

    def ok(theta0: float) -> bool:
        nonlocal evals
        evals += 1
        return is_recovered(controller, p, theta0, t_end=t_end, substep=substep)

    if not ok(lo):
        raise ControllerError(f"{controller.name} does not recover from theta0 = lo = {lo} rad")
    if ok(hi):
        a = hi
        b = hi
    else:
        a, b = lo, hi
        while b - a > tolerance:
            mid = 0.5 * (a + b)
            if ok(mid):
                a = mid
            else:
                b = mid
    return RecoveryResult(controller=controller.name, theta0_max=a, tolerance=b - a if b > a else 0.0,
                          thrust_max=float(controller.limits.thrust_max), evaluations=evals)
