"""A controller on sensors: an estimator feeding a state-feedback controller.

:class:`OutputFeedback` is a :class:`~segctrl.controllers.base.Controller` whose measurement is
the sensor vector [encoder, gyro, accel_t, accel_n] (its :meth:`sensors` hook tells the engine to
measure through them). Stepped, it advances the estimator over the last interval with the input
applied there (:meth:`applied`: what the engine's limits left of the command), estimates, and asks
the inner controller. When both are linear, :meth:`linear_form` is the
estimator joined with the controller (:meth:`EstimatorForm.combine`), so the loop runs in the
batch kernels like any linear controller; otherwise (the EKF, the MPCs) it runs stepped.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from segctrl.controllers.base import Controller, DiscreteLinearForm
from segctrl.errors import ControllerError
from segctrl.estimation.base import Estimator
from segctrl.estimation.batch import EstimatedPolicy
from segctrl.sensors.model import SensorSet

__all__ = ["OutputFeedback"]


class OutputFeedback(Controller):
    """State-feedback ``controller`` on the estimate of ``estimator`` from ``sensor_set``.

    Parameters
    ----------
    controller : Controller
        Designed for the full state [x, x_dot, theta, theta_dot].
    estimator : Estimator
        Same dt as the controller.
    sensor_set : SensorSet, optional
        The sensors the loop measures through; the estimator's own if omitted.
    """

    def __init__(self, controller: Any, *, estimator: Any, sensor_set: Any = None) -> None:
        if not isinstance(controller, Controller) or isinstance(controller, OutputFeedback):
            raise ControllerError(f"controller: expected a state-feedback segctrl Controller, got "
                                  f"{type(controller).__name__}")
        if not isinstance(estimator, Estimator):
            raise ControllerError(f"estimator: expected a segctrl Estimator, got {type(estimator).__name__}")
        if abs(float(controller.dt) - float(estimator.dt)) > 1e-12:
            raise ControllerError(f"estimator dt = {estimator.dt} s differs from the controller's dt = "
                                  f"{controller.dt} s")
        self.controller, self.estimator = controller, estimator
        self.sensor_set = sensor_set
        self.sensors_ = estimator.sensors_ if sensor_set is None else sensor_set
        if not isinstance(self.sensors_, SensorSet):
            raise ControllerError(f"sensor_set: expected a SensorSet, got {type(self.sensors_).__name__}")
        self.name = controller.name
        self.dt = controller.dt
        self.limits, self.limits_ = controller.limits, controller.limits_
        self.tracks_speed = controller.tracks_speed
        self.speed_note = controller.speed_note
        inner = controller.linear_form()
        _check_states_estimated(controller, inner, estimator)
        self.form_: DiscreteLinearForm | None = self._joined(inner)
        self.reset()

    def _joined(self, inner: DiscreteLinearForm | None) -> DiscreteLinearForm | None:
        """The estimator joined with the controller's form ``inner``, with the pitch its sensors are
        linearized about (``meta["sensor_theta_star"]``, for the loop's poles); None without either form."""
        est = self.estimator.linear_form()
        if inner is None or est is None:
            return None
        form = est.combine(inner)
        return replace(form, meta={**form.meta, "sensor_theta_star": -float(self.estimator.beta)})

    def sensors(self) -> SensorSet:
        return self.sensors_

    def encoder_step(self) -> float | None:
        """Wheel travel per count (m) of its encoder, on the wheel its estimator was designed for."""
        params = self.estimator.params_
        return None if params is None else float(self.sensors_.encoder.step(params.wheel_radius))

    def reset(self) -> None:
        self.controller.reset()
        self.estimator.reset()
        self.x_hat_ = np.zeros(4)
        self.u_applied_: NDArray[np.float64] | None = None

    def step(self, y: NDArray[np.float64], t: float, r: float = 0.0) -> NDArray[np.float64]:
        if self.u_applied_ is not None:  # the prediction over the last interval, on the input applied there
            self.estimator.advance(self.u_applied_)
        self.x_hat_ = self.estimator.estimate(np.asarray(y, dtype=float))
        u = np.asarray(self.controller.step(self.x_hat_.copy(), t, r), dtype=float)
        self.u_applied_ = np.clip(u, -self.limits_.upper, self.limits_.upper)  # unless told otherwise
        return u

    def applied(self, u: NDArray[np.float64]) -> None:
        """The input the actuators applied after the last step: the estimator predicts with it."""
        self.u_applied_ = np.asarray(u, dtype=float).copy()
        self.controller.applied(u)

    def set_rider_lean(self, lean: float) -> None:
        self.controller.set_rider_lean(lean)

    def actuators(self) -> tuple[str, ...]:
        return self.controller.actuators()

    def linear_form(self) -> DiscreteLinearForm | None:
        return self.form_

    def local_linear_form(self) -> DiscreteLinearForm | None:
        """The estimator joined with the inner controller's local law (an MPC's near upright)."""
        return self.form_ if self.form_ is not None else self._joined(self.controller.local_linear_form())

    def batch_policy(self) -> Any:
        """Without a linear form: the inner controller's batch policy (the MPCs') on a linear
        estimator's estimates (:class:`~segctrl.estimation.batch.EstimatedPolicy`); None when either
        has none (the EKF), and the engine steps the runs one by one.

        With a pushback carried by the inner controller, also for a linear one (its linear form's
        policy): the engine's pushback runs between the estimator and the state feedback
        (:func:`segctrl.simulate.pushback.with_pushback`), which one joined linear form cannot hold."""
        if self.form_ is not None and self.controller.pushback() is None:
            return None
        est = self.estimator.linear_form()
        inner_form = self.controller.linear_form()
        if est is None:
            return None
        if inner_form is not None:
            return EstimatedPolicy.on_linear_form(inner_form, est)
        inner = self.controller.batch_policy()
        return None if inner is None else EstimatedPolicy(inner, est)

    def pushback(self) -> Any:
        """The pushback of the state-feedback controller: it runs on the estimates."""
        return self.controller.pushback()

    def tilt_back(self) -> float:
        return self.controller.tilt_back()

    def with_no_load_speed(self, no_load_speed: Any) -> Controller:
        """The same loop, its pushback's duty on these batteries (its own copy of the estimator)."""
        if self.controller.pushback() is None:
            return self
        return OutputFeedback(self.controller.with_no_load_speed(no_load_speed), estimator=self.estimator.clone(),
                              sensor_set=self.sensor_set)

    def without_pushback(self) -> Controller:
        """The same loop on the balance law alone (its own copy of the estimator)."""
        if self.controller.pushback() is None:
            return self
        return OutputFeedback(self.controller.without_pushback(), estimator=self.estimator.clone(),
                              sensor_set=self.sensor_set)

    def design_extras(self, *, closed_loop: Any = None) -> dict[str, Any]:
        return self.controller.design_extras(closed_loop=closed_loop)

    def summary(self) -> dict[str, Any]:
        return {**self.controller.summary(), "estimator": self.estimator.summary()}


_STATES = ("x", "x_dot", "theta", "theta_dot")


def _check_states_estimated(controller: Any, form: DiscreteLinearForm | None, estimator: Any) -> None:
    """ControllerError if the controller feeds back a state the estimator does not estimate.

    A linear controller uses the states whose columns of its form's Dc or Bc are nonzero; any
    other controller (an MPC) is taken to use all four.
    """
    have = tuple(bool(v) for v in estimator.estimated_states())
    if all(have):
        return
    if form is None:
        used = [True] * 4
    else:
        used = list(np.any(form.Dc[:, :4] != 0.0, axis=0) | np.any(form.Bc[:, :4] != 0.0, axis=0))
    lacking = [name for name, u, h in zip(_STATES, used, have, strict=True) if u and not h]
    if lacking:
        raise ControllerError(f"controller {controller.name} feeds back {', '.join(lacking)}, which the estimator "
                              f"{estimator.name} cannot estimate {estimator.unestimated_reason()}; fit the sensor, "
                              "or choose an estimator that estimates them")
