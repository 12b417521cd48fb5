r"""Extended Kalman filter on the nonlinear plant, gyro bias augmented (runs stepped).

State :math:`\xi = [x, \dot x, \theta, \dot\theta, b]`; the prediction integrates the ideal
plant (:meth:`~segctrl.plant.ideal.IdealPlant.casadi_rhs`) over dt with ``n_sub`` RK4 steps
under the applied input held; the measurement model is the sensor law itself
(:func:`~segctrl.sensors.law.specific_force` on the accelerations under the previously held
input, the gyro plus the bias, the encoder as position). Jacobians by casadi's algorithmic
differentiation of those same functions. Noise model as :class:`~segctrl.estimation.kalman.KalmanFilter`
(same settings and defaults), the covariance recursion in Joseph form. The estimate handed to
the controller is the current (filtered) one, :math:`\hat x_{k|k}`.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from segctrl.controllers.common import check_declared
from segctrl.estimation.base import Estimator
from segctrl.estimation.common import (
    BIAS_WALK_RANGE,
    FORCE_NOISE_RANGE,
    LEAN_NOISE_RANGE,
    design_inputs,
    fitted_channels,
)
from segctrl.estimation.kalman import KalmanFilter
from segctrl.plant.ideal import IdealPlant
from segctrl.sensors.law import specific_force
from segctrl.validation import Interval

__all__ = ["ExtendedKalmanFilter"]


class ExtendedKalmanFilter(Estimator):
    """EKF with casadi AD Jacobians (see the module docstring).

    Parameters
    ----------
    plant : TransporterParams or None
    sensors : SensorSet, optional
    dt : float
        Sample time (s).
    force_noise, lean_noise : float
        Process noise at the plant input (N, rad per sample), defaults 20 N and 0.01 rad.
    bias_walk : float, optional
        Gyro-bias walk assumed (rad/s/sqrt(s)); default 20 times the sensors' own.
    n_sub : int
        RK4 steps per sample in the prediction, default 1 (one 10 ms step: the plant's poles are near +-4 rad/s).
    channels : tuple of str, optional
        Sensor channels used, of "encoder", "gyro", "accel_t"; default those of the fitted sensors
        (checked as :class:`~segctrl.estimation.kalman.KalmanFilter` checks them: fitted, and the
        linearized model detectable from them).
    beta : float
        Nominal rider lean (rad).
    """

    name = "ekf"
    SETTINGS: ClassVar[dict[str, tuple[str, str]]] = {
        "force_noise": ("number", "process-noise force at the plant input (N)"),
                "lean_noise": ("number", "process-noise lean (rad)"),
                "bias_walk": ("number", "gyro bias random walk the filter assumes (rad/s/sqrt(s))"),
                "n_sub": ("number", "RK4 steps per sample in the prediction"),
                "channels": ("strs", "sensor channels used, a list of at least one of encoder, gyro, accel_t "
                                      "(default: the fitted sensors')")}
    CONSTRAINTS: ClassVar[dict[str, Any]] = {
        "force_noise": FORCE_NOISE_RANGE,
        "lean_noise": LEAN_NOISE_RANGE,
        "bias_walk": BIAS_WALK_RANGE,
        "n_sub": Interval(1, 100, integer=True, unit="steps")}
    CHANNELS = ("encoder", "gyro", "accel_t")

    def __init__(self, plant: Any = None, *, sensors: Any = None, dt: float = 0.01, force_noise: float = 20.0,
                 lean_noise: float = 0.01, bias_walk: float | None = None, n_sub: int = 1,
                 channels: tuple[str, ...] | None = None, beta: float = 0.0) -> None:
        import casadi as ca

        self.plant, self.sensors = plant, sensors
        model, self.params_, self.sensors_, self.dt, self.beta = design_inputs(plant, sensors, dt, beta)
        self.force_noise = check_declared(type(self), "force_noise", force_noise)
        self.lean_noise = check_declared(type(self), "lean_noise", lean_noise)
        self.bias_walk = bias_walk
        walk = 20.0 * self.sensors_.gyro.bias_random_walk if bias_walk is None else \
            check_declared(type(self), "bias_walk", bias_walk)
        self.n_sub = n_sub
        self.n_sub_ = int(check_declared(type(self), "n_sub", n_sub))
        self.channels = channels
        self.channels_ = fitted_channels(self.name, self.sensors_, channels, self.CHANNELS)
        sel = [self.CHANNELS.index(ch) for ch in self.channels_]
        self._sel = np.array(sel, dtype=np.int64)
        # the linear filter of the same channels: its detectability check, and the covariance to start from
        self.P0_ = KalmanFilter(plant, sensors=sensors, dt=self.dt, force_noise=self.force_noise,
                                lean_noise=self.lean_noise, bias_walk=bias_walk, channels=self.channels_,
                                beta=self.beta).P_
        f = IdealPlant(self.params_).casadi_rhs()
        xi, u, p = ca.SX.sym("xi", 5), ca.SX.sym("u", 2), ca.SX.sym("p", 2)
        h = self.dt / self.n_sub_
        s = xi[:4]
        for _ in range(self.n_sub_):
            k1 = f(s, u)
            k2 = f(s + 0.5 * h * k1, u)
            k3 = f(s + 0.5 * h * k2, u)
            k4 = f(s + h * k3, u)
            s = s + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)
        nxt = ca.vertcat(s, xi[4])
        d = f(xi[:4], p)
        th = xi[2]
        g = self.params_.gravity
        acc = self.sensors_.accelerometer
        f_t, _ = specific_force(d[1], d[3], xi[3], ca.sin(th), ca.cos(th), 0.0, 1.0, acc.height, g, 0.0, 1.0)
        meas = ca.vertcat(*[ca.vertcat(xi[0], xi[3] + xi[4], f_t)[i] for i in sel])
        # one dense output per call (value, then the Jacobian column-major): one conversion to numpy
        self._f = ca.Function("ekf_f", [xi, u], [ca.vertcat(nxt, ca.vec(ca.densify(ca.jacobian(nxt, xi))))])
        self._h = ca.Function("ekf_h", [xi, p], [ca.vertcat(meas, ca.vec(ca.densify(ca.jacobian(meas, xi))))])
        disc = model.discretize(self.dt)
        G = np.zeros((5, 3))
        G[:4, :2] = disc.B
        G[4, 2] = 1.0
        self.Q_ = G @ np.diag([self.force_noise ** 2, self.lean_noise ** 2, walk ** 2 * self.dt]) @ G.T
        self.R_ = np.diag(self.sensors_.measurement_variance(self.params_.wheel_radius)[:3][sel])
        self.u_star_ = np.array([0.0, self.beta])
        self.reset()

    def reset(self) -> None:
        self._xi = np.array([0.0, 0.0, -self.beta, 0.0, 0.0])
        self._P = self.P0_.copy()  # the linear filter's steady-state covariance
        self._p = self.u_star_.copy()

    def estimate(self, y: NDArray[np.float64]) -> NDArray[np.float64]:
        yv = np.asarray(y, dtype=float).reshape(4)[self._sel]
        out = np.array(self._h(self._xi, self._p).nonzeros())
        p = len(self._sel)
        hx, H = out[:p], out[p:].reshape(5, p).T
        S = H @ self._P @ H.T + self.R_
        K = np.linalg.solve(S, H @ self._P).T
        self._xi = self._xi + K @ (yv - hx)
        I_KH = np.eye(5) - K @ H
        self._P = I_KH @ self._P @ I_KH.T + K @ self.R_ @ K.T
        return self._xi[:4].copy()

    def advance(self, u: NDArray[np.float64]) -> None:
        u = np.asarray(u, dtype=float).reshape(2)
        out = np.array(self._f(self._xi, u).nonzeros())
        F = out[5:].reshape(5, 5).T
        self._xi = out[:5]
        self._P = F @ self._P @ F.T + self.Q_
        self._p = u

    def summary(self) -> dict[str, Any]:
        return {"estimator": self.name, "dt": self.dt, "n_sub": self.n_sub_, "jacobians": "casadi AD",
                "channels": list(self.channels_)}
