"""What every export target shares: the exported name, the controller's linear form, or why there is none."""

from __future__ import annotations

import re
from typing import Any

from segctrl.errors import SegctrlError
from segctrl.estimation.settings import loop_from_design

__all__ = ["NONLINEAR_ESTIMATORS", "ExportError", "c_identifier", "encoder_step", "exportable_controller",
           "is_sensor_loop", "linear_form_for_export"]


class ExportError(SegctrlError, ValueError):
    """A design's controller cannot be exported to the target (the message says which and why)."""


def c_identifier(name: str) -> str:
    """``name`` as a C (and MATLAB) identifier: lower case, ``[a-z0-9_]``, not starting with a digit."""
    ident = re.sub(r"[^0-9a-zA-Z_]", "_", str(name)).lower().strip("_") or "controller"
    return ident if not ident[0].isdigit() else f"c_{ident}"


def linear_form_for_export(controller: Any, target: str) -> Any:
    """The controller's :class:`~segctrl.controllers.base.DiscreteLinearForm`, or an ExportError saying why not.

    Parameters
    ----------
    controller : Controller
    target : str
        What it is exported to ("c", "matlab"), for the message.
    """
    form = controller.linear_form()
    if form is None:
        raise ExportError(f"controller {controller.name!r} cannot be exported to {target}: it has no discrete linear "
                          "state-space (it solves an optimization problem at every sample); export a linear "
                          "controller, or its LQR fallback as a statespace design")
    return form


#: Why a loop on an estimator without a linear form has no export, by estimator type.
NONLINEAR_ESTIMATORS: dict[str, str] = {
    "ekf": "the extended Kalman filter is not linear: it integrates the nonlinear plant over each sample, "
           "relinearizes it and the accelerometer's trigonometric model about every new estimate and "
           "updates its covariance, so the loop has no fixed discrete state-space to write",
}


def is_sensor_loop(controller: Any) -> bool:
    """Whether the controller measures through sensors (a loop on an estimator)."""
    sensors = getattr(controller, "sensors", None)
    return callable(sensors) and sensors() is not None


def encoder_step(controller: Any) -> float | None:
    """Wheel travel per encoder count (m) of a loop on the sensors (its sensors on its estimator's wheel); None
    for a controller on the states."""
    if not is_sensor_loop(controller):
        return None
    params = getattr(getattr(controller, "estimator", None), "params_", None)
    if params is None or not hasattr(params, "wheel_radius"):
        raise ExportError(f"controller {controller.name!r} measures through the sensors but its estimator names no "
                          "wheel radius: the encoder's travel per count is unknown")
    return float(controller.sensors().encoder.step(params.wheel_radius))


def exportable_controller(design: Any, target: str) -> Any:
    """The design's controller for export: with its ``[estimator]``, the loop on the sensors.

    A linear controller on a linear estimator (Kalman, complementary) is one
    :class:`~segctrl.controllers.base.DiscreteLinearForm` on w = [encoder, gyro, accel_t, accel_n,
    speed_command] and is exported as such; a loop that is not linear is refused with the reason
    (an ExportError naming the design, the estimator and why).
    """
    ctrl = loop_from_design(design)
    if not is_sensor_loop(ctrl) or ctrl.linear_form() is not None:
        return ctrl
    spec = design.section("estimator")
    kind = spec.type if spec is not None else "?"
    why = NONLINEAR_ESTIMATORS.get(kind)
    if why is None:  # a linear estimator: the controller is what is not linear
        why = (f"controller {ctrl.name!r} has no discrete linear state-space, so the loop is not one linear "
               "system; its C export takes the states, not the sensors")
    raise ExportError(f"design '{design.name}': [estimator] type = {kind!r}: the loop on the sensors cannot be "
                      f"exported to {target}: {why}")
