r"""Closed loops of a stepped controller (an MPC), and its largest recoverable tilt.

:func:`closed_loop` is one run of the closed-loop engine (:func:`segctrl.simulate.simulate`;
sampled data, zero-order hold, RK4 substeps) as arrays. :func:`is_recovered` and
:func:`max_recoverable_theta0` are thin wrappers of :mod:`segctrl.recovery`, the one
definition of "recovered" (upright for the whole run, bounded speed, and back within a
band of upright by a stated time) and of the boundary (a grid, refined by bisection only
while every probe is monotone). Used to compare LQR, linear MPC and nonlinear MPC at the
same thrust limit F_max.
"""

from __future__ import annotations

import math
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


def _criterion(criterion: Any) -> Any:
    """The given :class:`~segctrl.recovery.RecoveryCriterion`, or the default one."""
    from segctrl.recovery import RecoveryCriterion

    return criterion if criterion is not None else RecoveryCriterion()


def is_recovered(controller: Controller, params: TransporterParams, theta0: float, *,
                 criterion: Any = None) -> bool:
    """True if the controller recovers from the tilt theta0 (rad) at rest, by the one definition.

    Parameters
    ----------
    controller : Controller
        Any controller of the protocol; run by the engine (1 ms RK4 steps).
    params : TransporterParams
        The plant.
    theta0 : float
        Initial pitch (rad), from rest.
    criterion : RecoveryCriterion, optional
        What counts as recovered (:class:`segctrl.recovery.RecoveryCriterion`; the default one
        if omitted): its ``time`` (s), ``theta_band`` (rad) and ``rate_band`` (rad/s).
    """
    from segctrl.recovery import evaluate

    return evaluate(controller, params, "tilt", [float(theta0)], _criterion(criterion))[0].recovered


@dataclass(frozen=True)
class RecoveryResult:
    """Outcome of :func:`max_recoverable_theta0`.

    Attributes
    ----------
    controller : str
    theta0_max : float
        Largest tilt (rad) with every probe up to it recovered (0 if none did).
    tolerance : float
        first failure - theta0_max (rad); 0 when no probe failed.
    thrust_max : float
        F_max the controller ran with (N).
    evaluations : int
        Closed loops run.
    first_failure : float or None
        Smallest probed tilt that did not recover (rad).
    monotone : bool
        No probe above the first failure recovered.
    """

    controller: str
    theta0_max: float
    tolerance: float
    thrust_max: float
    evaluations: int
    first_failure: float | None = None
    monotone: bool = True

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        return {"controller": self.controller, "theta0_max": self.theta0_max, "tolerance": self.tolerance,
                "thrust_max": self.thrust_max, "evaluations": self.evaluations,
                "first_failure": self.first_failure, "monotone": self.monotone}


def max_recoverable_theta0(controller: Controller, params: TransporterParams | None = None, *,
                           lo: float = 0.0, hi: float = 1.5, tolerance: float = 2e-3, criterion: Any = None,
                           steps: int = 8) -> RecoveryResult:
    """Largest initial tilt (rad) from which ``controller`` recovers, on a grid refined by bisection.

    A thin wrapper of :func:`segctrl.recovery.find_boundary`: ``steps`` + 1 tilts from
    ``lo`` to ``hi``, then bisection between the last recovered and the first failed
    tilt while every probe is monotone, until the bracket is narrower than
    ``tolerance``.

    Parameters
    ----------
    controller : Controller
        Any controller of the protocol; its ``limits`` (F_max, beta_max) are applied.
    params : TransporterParams, optional
        The plant (the report's transporter by default).
    lo, hi : float
        Grid range (rad), 0 <= lo < hi < pi/2.
    tolerance : float
        Refine until the bracket is narrower (rad).
    criterion : RecoveryCriterion, optional
        What counts as recovered (the default one if omitted; its ``time`` is the run's length).
    steps : int
        Grid steps.

    Raises
    ------
    ControllerError
        If the range or the tolerance is invalid.
    """
    from segctrl.recovery import controller_tilt_bound, evaluate, find_boundary

    p = params if params is not None else TransporterParams()
    if not (0.0 <= lo < hi < TIP_ANGLE):
        raise ControllerError(f"bracket lo = {lo!r}, hi = {hi!r} rad: need 0 <= lo < hi < pi/2")
    if not tolerance > 0:
        raise ControllerError(f"tolerance = {tolerance!r} rad: must be > 0")
    crit = _criterion(criterion)
    rounds = max(0, math.ceil(math.log2((hi - lo) / steps / tolerance)))
    res = find_boundary(lambda v: evaluate(controller, p, "tilt", v, crit), np.linspace(lo, hi, steps + 1),
                        refine_points=1, refine_rounds=rounds, kind="tilt", criterion=crit,
                        bound=controller_tilt_bound(controller, p))
    best = res.max_recovered if res.max_recovered is not None else 0.0
    return RecoveryResult(controller=controller.name, theta0_max=best, tolerance=res.resolution or 0.0,
                          thrust_max=float(controller.limits_.thrust_max), evaluations=res.runs,
                          first_failure=res.first_failure, monotone=res.monotone)
