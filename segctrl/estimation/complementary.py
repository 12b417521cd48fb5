r"""Complementary filters: the gyro integrated, corrected by the accelerometer's tilt.

:class:`ComplementaryFilter` is what a hobby or commercial board runs, written as a linear
estimator (:class:`~segctrl.estimation.base.EstimatorForm`). Per sample (dt):

* speed by *differencing* the encoder: :math:`v_{raw} = (e_k - e_{k-1})/dt`, low-passed at
  ``speed_bandwidth`` (first order, :math:`\lambda = dt/(\tau + dt)`); the base acceleration
  :math:`\hat a` = difference of the filtered speed, low-passed at the same bandwidth;
* accelerometer tilt, small-angle: :math:`\theta_{acc} = -(a_t - c\,\hat a)/g`, with
  ``compensate`` (c = 1) subtracting the encoder's base acceleration (real boards do; without
  it the tilt is off by about :math:`-\ddot x/g` whenever the vehicle accelerates);
* gyro integrated, corrected toward :math:`\theta_{acc}`, with a slow integral (bias) loop:

.. math::

    \theta^- = \hat\theta_{k-1} + dt\,(g_k - \hat b_{k-1}),\quad
    \hat\theta_k = \theta^- + k_p\,dt\,(\theta_{acc} - \theta^-),\quad
    \hat b_k = \hat b_{k-1} - k_i\,dt\,(\theta_{acc} - \theta^-).

Tuning rule: :math:`k_p = \omega_c` (the crossover: below it the accelerometer, above it the
gyro) and :math:`k_i = \omega_b\,\omega_c`, so the error poles are near :math:`s = -\omega_c` and
:math:`s = -\omega_b` while :math:`\omega_b \ll \omega_c`; the default :math:`\omega_b = \omega_c/4`
(1 and 0.25 rad/s) is the fastest bias loop whose poles stay real (a double pole at :math:`-\omega_c/2`). A constant
gyro bias b leaves a tilt error :math:`b/\omega_c` without the bias loop, none with it.

:class:`FirstOrderFilter` is the plain textbook filter beside it:
:math:`\hat\theta_k = \alpha(\hat\theta_{k-1} + dt\,g_k) + (1-\alpha)\theta_{acc}` with
:math:`\alpha = \tau/(\tau + dt)` (0.98 at 100 Hz for the default 2 rad/s), no acceleration
compensation, no bias loop.

The estimate handed to the controller is [encoder, filtered speed, tilt, gyro - bias].
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any, ClassVar

import numpy as np

from segctrl.controllers.common import check_declared, check_number
from segctrl.estimation.base import EstimatorForm, LinearEstimator
from segctrl.estimation.common import BANDWIDTH_RANGE, check_fitted, design_inputs
from segctrl.validation import Flag, Interval

__all__ = ["ComplementaryFilter", "FirstOrderFilter", "complementary_form"]


def complementary_form(dt: float, gravity: float, crossover: float, bias_bandwidth: float, speed_bandwidth: float,
                       compensate: bool, kp: float | None = None) -> EstimatorForm:
    """The filter's :class:`EstimatorForm`; state [theta, bias, last encoder, speed, acceleration].

    Parameters
    ----------
    dt : float
        Sample time (s).
    gravity : float
        g (m/s^2).
    crossover, bias_bandwidth, speed_bandwidth : float
        omega_c, omega_b and the speed filter's bandwidth (rad/s).
    compensate : bool
        Subtract the encoder's base acceleration from the accelerometer.
    kp : float, optional
        Correction gain per second instead of the crossover (the first-order filter's (1-alpha)/dt).
    """
    n = 9  # columns: z (5) then y (4)
    Z = np.eye(n)
    th, b, e1, v, a = Z[0], Z[1], Z[2], Z[3], Z[4]
    enc, gyro, acc_t = Z[5], Z[6], Z[7]
    lam = dt / (1.0 / speed_bandwidth + dt)
    v_new = v + lam * ((enc - e1) / dt - v)
    a_new = a + lam * ((v_new - v) / dt - a)
    th_acc = -(acc_t - (a_new if compensate else 0.0)) / gravity
    pred = th + dt * (gyro - b)
    k_p = crossover if kp is None else kp
    err = th_acc - pred
    th_new = pred + k_p * dt * err
    b_new = b - bias_bandwidth * crossover * dt * err
    nxt = np.vstack((th_new, b_new, enc, v_new, a_new))
    est = np.vstack((enc, v_new, th_new, gyro - b_new))
    return EstimatorForm(Ae=nxt[:, :5], Be=nxt[:, 5:], Gu=np.zeros((5, 2)), be=np.zeros(5), Ce=est[:, :5],
                         De=est[:, 5:], de=np.zeros(4), z0=np.zeros(5), dt=dt)


class ComplementaryFilter(LinearEstimator):
    """Complementary tilt filter with acceleration compensation and a slow gyro-bias loop.

    Needs the gyro, the accelerometer and the encoder (``[sensors] fitted``).

    Parameters
    ----------
    plant : TransporterParams, LinearModel or None
        The transporter (gravity, wheel radius).
    sensors : SensorSet, optional
        Default sensor set if omitted.
    dt : float
        Sample time (s), default 0.01.
    crossover : float
        omega_c (rad/s), default 1.
    bias_bandwidth : float
        omega_b (rad/s), default 0.25 (omega_c / 4: the error poles a double pole at -omega_c / 2, the
        fastest bias loop without overshoot); 0 disables the bias loop.
    speed_bandwidth : float
        Encoder speed (and base acceleration) filter bandwidth (rad/s), default 40: its lag is what
        is left of the acceleration error after compensation.
    compensate : bool
        Subtract the encoder's base acceleration (default true).
    beta : float
        Nominal rider lean (rad).
    """

    name = "complementary"
    SETTINGS: ClassVar[dict[str, tuple[str, str]]] = {
        "crossover": ("number", "tilt crossover omega_c (rad/s), at most 1/dt"),
        "bias_bandwidth": ("number", "gyro-bias loop bandwidth omega_b (rad/s), at most the crossover; 0: none"),
        "speed_bandwidth": ("number", "encoder speed filter bandwidth (rad/s), at most 1/dt"),
        "compensate": ("bool", "subtract the encoder's base acceleration from the accelerometer")}
    #: The fixed part of each range; the constructor adds the bounds that depend on the others
    #: (crossover and speed_bandwidth at most 1/dt, bias_bandwidth at most the crossover).
    CONSTRAINTS: ClassVar[dict[str, Any]] = {
        "crossover": BANDWIDTH_RANGE,
        "bias_bandwidth": Interval(0.0, BANDWIDTH_RANGE.high, unit="rad/s"),
        "speed_bandwidth": BANDWIDTH_RANGE,
        "compensate": Flag()}

    def __init__(self, plant: Any = None, *, sensors: Any = None, dt: float = 0.01, crossover: float = 1.0,
                 bias_bandwidth: float = 0.25, speed_bandwidth: float = 40.0, compensate: bool = True,
                 beta: float = 0.0) -> None:
        self.plant, self.sensors = plant, sensors
        _model, self.params_, self.sensors_, self.dt, self.beta = design_inputs(plant, sensors, dt, beta)
        check_fitted(self.name, self.sensors_, ("gyro", "accelerometer", "encoder"))
        declared = type(self)
        self.crossover = check_number("crossover", check_declared(declared, "crossover", crossover), minimum=0.0,
                                      strict=True, maximum=1.0 / self.dt)
        self.bias_bandwidth = check_number("bias_bandwidth", check_declared(declared, "bias_bandwidth",
                                                                            bias_bandwidth),
                                           minimum=0.0, maximum=self.crossover)
        self.speed_bandwidth = check_number("speed_bandwidth", check_declared(declared, "speed_bandwidth",
                                                                              speed_bandwidth),
                                            minimum=0.0, strict=True, maximum=1.0 / self.dt)
        self.compensate = check_declared(declared, "compensate", compensate)
        self.form_ = complementary_form(self.dt, self.params_.gravity, self.crossover, self.bias_bandwidth,
                                        self.speed_bandwidth, compensate)
        self.reset()

    def summary(self) -> dict[str, Any]:
        return {"estimator": self.name, "dt": self.dt, "crossover": self.crossover,
                "bias_bandwidth": self.bias_bandwidth, "speed_bandwidth": self.speed_bandwidth,
                "compensate": self.compensate, "tuning": "kp = crossover, ki = bias_bandwidth * crossover"}


class FirstOrderFilter(LinearEstimator):
    """The plain first-order complementary filter (no compensation, no bias loop).

    Needs the gyro and the accelerometer; without the encoder (``[sensors] fitted``) it hands on
    zeros for the position and speed, and a controller that feeds them back is refused.

    Parameters
    ----------
    plant, sensors, dt, beta
        As for :class:`ComplementaryFilter`.
    crossover : float
        1/tau (rad/s), default 2 (alpha = 0.98 at 100 Hz).
    speed_bandwidth : float
        Encoder speed filter bandwidth (rad/s), default 20.
    """

    name = "first_order"
    SETTINGS: ClassVar[dict[str, tuple[str, str]]] = {
        "crossover": ("number", "1/tau (rad/s), at most 1/dt: alpha = tau / (tau + dt)"),
        "speed_bandwidth": ("number", "encoder speed filter bandwidth (rad/s), at most 1/dt")}
    #: The fixed part of each range; the constructor adds the bound 1/dt.
    CONSTRAINTS: ClassVar[dict[str, Any]] = {
        "crossover": BANDWIDTH_RANGE,
        "speed_bandwidth": BANDWIDTH_RANGE}

    def __init__(self, plant: Any = None, *, sensors: Any = None, dt: float = 0.01, crossover: float = 2.0,
                 speed_bandwidth: float = 20.0, beta: float = 0.0) -> None:
        self.plant, self.sensors = plant, sensors
        _model, self.params_, self.sensors_, self.dt, self.beta = design_inputs(plant, sensors, dt, beta)
        check_fitted(self.name, self.sensors_, ("gyro", "accelerometer"))
        declared = type(self)
        self.crossover = check_number("crossover", check_declared(declared, "crossover", crossover), minimum=0.0,
                                      strict=True, maximum=1.0 / self.dt)
        self.speed_bandwidth = check_number("speed_bandwidth", check_declared(declared, "speed_bandwidth",
                                                                              speed_bandwidth),
                                            minimum=0.0, strict=True, maximum=1.0 / self.dt)
        tau = 1.0 / self.crossover
        self.alpha_ = tau / (tau + self.dt)
        # theta = alpha (theta + dt g) + (1 - alpha) theta_acc  <=>  kp dt = 1 - alpha
        form = complementary_form(self.dt, self.params_.gravity, self.crossover, 0.0, self.speed_bandwidth,
                                  False, kp=(1.0 - self.alpha_) / self.dt)
        if not self.sensors_.has("encoder"):  # no position or speed: the estimate hands on zeros for them
            Ce, De = form.Ce.copy(), form.De.copy()
            Ce[:2], De[:2] = 0.0, 0.0
            form = replace(form, Ce=Ce, De=De)
        self.form_ = form
        self.reset()

    def estimated_states(self) -> tuple[bool, bool, bool, bool]:
        has = self.sensors_.has("encoder")
        return (has, has, True, True)

    def unestimated_reason(self) -> str:
        return "without the encoder ([sensors] fitted leaves it out)"

    def summary(self) -> dict[str, Any]:
        return {"estimator": self.name, "dt": self.dt, "alpha": self.alpha_, "crossover": self.crossover}
