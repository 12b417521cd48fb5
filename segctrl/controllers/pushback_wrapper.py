"""The controller that carries pushback: any balancing controller wrapped (:mod:`segctrl.controllers.pushback`)."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from segctrl.controllers.base import Controller, DiscreteLinearForm
from segctrl.controllers.pushback import DutyMeter, PushbackLaw, PushbackSettings
from segctrl.errors import ControllerError

__all__ = ["Pushback"]


class Pushback(Controller):
    """A balancing ``controller`` that tilts back before the motor runs out (module docstring).

    Its own law is the inner controller's while the tilt is 0; the engine runs :class:`PushbackLaw`
    around that law (its linear form, its batched policy, or :meth:`step` one run at a time).

    Parameters
    ----------
    controller : Controller
        The balancing controller (reads the states: not a loop on sensors).
    settings : PushbackSettings
    wheel_radius : float
        R (m).
    stall_torque : float
        The motor's stall torque (N m, both wheels), from the motor envelope.
    no_load_speed : float or array_like of shape (n,)
        The no-load wheel speed at the loaded battery (rad/s), from the motor envelope (one per run
        for a batch of runs with batteries of their own).
    """

    def __init__(self, controller: Any, *, settings: PushbackSettings, wheel_radius: float, stall_torque: float,
                 no_load_speed: Any) -> None:
        if not isinstance(controller, Controller) or isinstance(controller, Pushback):
            raise ControllerError(f"controller: expected a segctrl Controller without pushback, got "
                                  f"{type(controller).__name__}")
        if controller.sensors() is not None:
            raise ControllerError(f"controller {controller.name!r} measures through sensors (an estimator): "
                                  "wrap its state-feedback law and put the wrapped law on the sensors "
                                  "(OutputFeedback(Pushback(law), estimator=...)): the pushback runs on the estimates")
        if not isinstance(settings, PushbackSettings):
            raise ControllerError(f"settings: expected PushbackSettings, got {type(settings).__name__}")
        self.controller, self.settings = controller, settings
        self.wheel_radius, self.stall_torque, self.no_load_speed = wheel_radius, stall_torque, no_load_speed
        self.meter_ = DutyMeter(float(wheel_radius), float(stall_torque), no_load_speed)
        self.name = controller.name
        self.dt = controller.dt
        self.limits, self.limits_ = controller.limits, controller.limits_
        self.tracks_speed = controller.tracks_speed
        self.speed_note = controller.speed_note
        self.reset()

    def pushback(self) -> tuple[PushbackSettings, DutyMeter]:
        """The law's settings and its duty meter (the engine builds a :class:`PushbackLaw` from them)."""
        return self.settings, self.meter_

    def without_pushback(self) -> Controller:
        """The balance law it wraps."""
        return self.controller

    def with_no_load_speed(self, no_load_speed: Any) -> Pushback:
        return self.clone(no_load_speed=no_load_speed)

    def tilt_back(self) -> float:
        """The tilt-back (rad, nose up) of the last :meth:`step`."""
        return 0.0 if self.law_ is None else float(self.law_.tilt[0])

    def reset(self) -> None:
        self.controller.reset()
        # one run stepped: one battery (per-run batteries run on the batched paths only)
        one = np.ndim(self.no_load_speed) == 0
        self.law_: PushbackLaw | None = PushbackLaw(self.settings, self.meter_, self.dt, 1) if one else None

    def step(self, y: NDArray[np.float64], t: float, r: float = 0.0) -> NDArray[np.float64]:
        if self.law_ is None:
            raise ControllerError("pushback with one no-load speed per run steps on the engine's batched "
                                  "paths only; give one no_load_speed to step it one run at a time")
        y2 = np.asarray(y, dtype=float).reshape(1, -1)
        self.law_.update(y2[:, 1])
        u = np.asarray(self.controller.step(self.law_.shifted(y2)[0], t, r), dtype=float)
        self.law_.applied(np.clip(u[:1], -self.limits_.thrust_max, self.limits_.thrust_max))  # unless told
        return u

    def applied(self, u: NDArray[np.float64]) -> None:
        if self.law_ is not None:
            self.law_.applied(np.asarray(u, dtype=float)[:1])
        self.controller.applied(u)

    def set_rider_lean(self, lean: float) -> None:
        self.controller.set_rider_lean(lean)

    def actuators(self) -> tuple[str, ...]:
        return self.controller.actuators()

    def linear_form(self) -> DiscreteLinearForm | None:
        """The inner controller's form: the whole law while the tilt is 0 (the engine adds the tilt)."""
        return self.controller.linear_form()

    def local_linear_form(self) -> DiscreteLinearForm | None:
        return self.controller.local_linear_form()

    def batch_policy(self) -> Any:
        return self.controller.batch_policy()

    def design_extras(self, *, closed_loop: Any = None) -> dict[str, Any]:
        return self.controller.design_extras(closed_loop=closed_loop)

    def summary(self) -> dict[str, Any]:
        return {**self.controller.summary(), "pushback": self.settings.to_dict()}
