"""Shared design inputs of the estimators: plant, sensor set, sample time, equilibrium."""

from __future__ import annotations

import math
from typing import Any

from segctrl.constants import MAX_LEAN
from segctrl.controllers.common import check_choice, check_dt, check_number, plant_model
from segctrl.errors import ControllerError
from segctrl.params import TransporterParams
from segctrl.sensors.model import CHANNEL_SENSOR, SensorSet
from segctrl.validation import Interval

__all__ = ["BANDWIDTH_RANGE", "BIAS_WALK_RANGE", "FORCE_NOISE_RANGE", "LEAN_NOISE_RANGE", "SENSOR_NEEDS",
           "check_fitted", "design_inputs", "fitted_channels"]

#: Physical bounds of the estimators' settings (their CONSTRAINTS), with their reasons:
#:
#: - a process-noise force (``force_noise``, the loop-transfer recovery's ``recovery``) of at most
#:   1e6 N, a hundred times the largest push (:data:`segctrl.constants.MAX_PUSH_FORCE`, 10 kN):
#:   the filter weighs it against the sensors' noise, and beyond that it trusts the sensors alone
#:   (its gain no longer changes); its square (1e12 N^2) stays far from overflow;
#: - a process-noise lean (``lean_noise``) of at most pi/2 rad: a lean of pi/2 puts the rider's
#:   COM level with the axle (:data:`segctrl.constants.MAX_LEAN`);
#: - a gyro bias random walk (``bias_walk``) of at most 1 rad/s/sqrt(s): a bias walking that fast
#:   leaves the gyro's bias range (+-1 rad/s, :class:`~segctrl.sensors.model.Gyro`) within a second;
#: - a filter bandwidth (``crossover``, ``speed_bandwidth``, ``bias_bandwidth``) of at most
#:   1e5 rad/s, above the Nyquist rate of the fastest sensor sampling (``sample_rate`` <= 1e5 Hz);
#:   the constructors also hold it to 1/dt.
FORCE_NOISE_RANGE = Interval(0.0, 1e6, unit="N")
LEAN_NOISE_RANGE = Interval(0.0, MAX_LEAN, unit="rad", high_text="pi/2")
BIAS_WALK_RANGE = Interval(0.0, 1.0, closed="right", unit="rad/s/sqrt(s)")
#: See above; ``closed="right"`` where zero is no filter at all.
BANDWIDTH_RANGE = Interval(0.0, 1e5, closed="right", unit="rad/s")

#: What each estimator needs of the fitted sensors ([sensors] fitted), as the refusal states it.
SENSOR_NEEDS = ("complementary needs gyro, accelerometer and encoder; first_order needs gyro and accelerometer "
                "(and the encoder for the position and speed it hands on); kalman and ekf run on any fitted "
                "sensors from which [x, x_dot, theta, theta_dot, gyro_bias] is detectable")


def design_inputs(plant: Any, sensors: Any, dt: Any, beta: Any) -> tuple[Any, TransporterParams, SensorSet, float,
                                                                         float]:
    """(continuous LinearModel, params, sensors, dt, beta) checked for an estimator's design.

    Parameters
    ----------
    plant : TransporterParams, LinearModel or None
        As for the controllers (:func:`segctrl.controllers.common.plant_model`); the wheel radius
        and gravity come from the parameters (the report's when a LinearModel is given).
    sensors : SensorSet or None
        The sensors (default set when None).
    dt : float
        Sample time (s).
    beta : float
        Nominal rider lean (rad): the equilibrium pitch is -beta.
    """
    model, params = plant_model(plant)
    params = params if params is not None else TransporterParams()
    sensors = SensorSet() if sensors is None else sensors
    if not isinstance(sensors, SensorSet):
        raise ControllerError(f"sensors: expected a SensorSet, got {type(sensors).__name__}")
    dt = check_dt(dt)
    beta = check_number("beta", beta, minimum=-0.5, maximum=0.5)
    try:
        sensors.check_rate(dt)
    except Exception as exc:
        raise ControllerError(str(exc)) from None
    if not math.isfinite(params.gravity):  # pragma: no cover - params are validated
        raise ControllerError("gravity must be finite")
    return model, params, sensors, dt, beta


def check_fitted(estimator: str, sensors: SensorSet, required: tuple[str, ...]) -> None:
    """ControllerError unless every sensor of ``required`` is fitted, naming the missing ones and what is allowed.

    Parameters
    ----------
    estimator : str
        The estimator's name ("complementary", ...).
    sensors : SensorSet
    required : tuple of str
        Sensor names (:data:`~segctrl.sensors.model.SENSOR_NAMES`).
    """
    missing = sensors.missing(required)
    if missing:
        raise ControllerError(f"{estimator} needs the {' and the '.join(missing)}, which the transporter does not "
                              f"have ([sensors] fitted = {list(sensors.fitted)}); {SENSOR_NEEDS}")


def fitted_channels(estimator: str, sensors: SensorSet, channels: Any, allowed: tuple[str, ...]) -> tuple[str, ...]:
    """The channels an observer uses, in the order of ``allowed``: ``channels`` checked, or the fitted sensors'.

    Parameters
    ----------
    estimator : str
        The estimator's name, for the messages.
    sensors : SensorSet
    channels : sequence of str or None
        The ``channels`` setting; None: every channel of ``allowed`` whose sensor is fitted.
    allowed : tuple of str
        The channels the estimator can use (of :data:`~segctrl.sensors.model.CHANNEL_SENSOR`).

    Raises
    ------
    ControllerError
        An unknown or repeated channel, none at all, or a channel of a sensor that is not fitted.
    """
    if channels is None:
        chosen = [ch for ch in allowed if sensors.has(CHANNEL_SENSOR[ch])]
    else:
        if isinstance(channels, str) or not isinstance(channels, (list, tuple)):
            raise ControllerError(f"channels = {channels!r}: must be a list of channels, some of {', '.join(allowed)}")
        chosen = [check_choice("channels", ch, allowed) for ch in channels]
        if len(set(chosen)) != len(chosen):
            raise ControllerError(f"channels = {list(channels)!r}: names a channel twice")
        for ch in chosen:
            check_fitted(estimator, sensors, (CHANNEL_SENSOR[ch],))
    if not chosen:
        raise ControllerError(f"channels: give at least one of {', '.join(allowed)} (of a fitted sensor)")
    return tuple(ch for ch in allowed if ch in chosen)
