"""The Refloat balance law on n runs at once: the engine's :class:`~segctrl.simulate.kernel.Policy`.

The one implementation of the law of :mod:`segctrl.controllers.refloat` (its module docstring
states it): :meth:`Refloat.step <segctrl.controllers.refloat.Refloat.step>` runs this policy on
one run, the engine's batch loop (Monte Carlo, the envelope's searches) on a chunk of runs.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from segctrl.simulate.kernel import Policy

__all__ = ["BOOSTER_KEEP", "OUTPUT_KEEP", "RefloatPolicy"]

_DEG = 180.0 / math.pi
#: The firmware's output filter: I <- 0.8 I + 0.2 I_new each loop; the booster's: 0.99 / 0.01.
OUTPUT_KEEP, BOOSTER_KEEP = 0.8, 0.99


class RefloatPolicy(Policy):
    """The firmware's state for n runs: integral, filtered current, booster (A), setpoint (deg).

    Parameters
    ----------
    ctrl : Refloat
        The designed controller: its tune, loop period, conversions and current limit.
    """

    def __init__(self, ctrl: Any) -> None:
        self.ctrl = ctrl
        self.reset(1)

    def reset(self, n: int) -> None:
        self.i = np.zeros(n)          # integral (A)
        self.current = np.zeros(n)    # filtered balance current (A)
        self.booster = np.zeros(n)    # booster current (A)
        self.setpoint = np.zeros(n)   # deg, nose up positive

    def take(self, idx: NDArray[np.int64]) -> RefloatPolicy:
        out = RefloatPolicy(self.ctrl)
        out.i, out.current = self.i[idx].copy(), self.current[idx].copy()
        out.booster, out.setpoint = self.booster[idx].copy(), self.setpoint[idx].copy()
        return out

    def duty(self, speed: NDArray[np.float64], current: NDArray[np.float64]) -> NDArray[np.float64]:
        """The duty cycle of the torque-speed line, |omega| / omega_0 + |tau| / tau_s (speed m/s, current A)."""
        c = self.ctrl
        d = np.zeros_like(speed)
        if math.isfinite(c.omega_0_):
            d = d + np.abs(speed) / (c.wheel_radius_ * c.omega_0_)
        if math.isfinite(c.tau_s_):
            d = d + np.abs(c.k_t_ * current) / c.tau_s_
        return d

    def command(self, w: NDArray[np.float64], t: float) -> NDArray[np.float64]:
        """Thrust [F_T, 0] (n, 2) from w = [x, x_dot, theta, theta_dot, r] (n, 5); advances the firmware."""
        c = self.ctrl
        tune = c.tune_
        w = np.asarray(w, dtype=float).reshape(-1, 5)
        speed = w[:, 1]
        pitch, pitch_rate = -_DEG * w[:, 2], -_DEG * w[:, 3]   # the firmware's frame: nose up positive
        # pushback: duty or speed beyond its threshold tilts the nose up in the direction of travel
        push = self.duty(speed, self.current) > tune.tiltback_duty
        if tune.tiltback_speed > 0:
            push |= np.abs(speed) * 3.6 > tune.tiltback_speed
        direction = np.where(speed >= 0, 1.0, -1.0)
        target = np.where(push, direction * tune.tiltback_duty_angle, 0.0)
        move = np.where(push, tune.tiltback_duty_speed, tune.tiltback_return_speed) * c.dt
        self.setpoint = self.setpoint + np.clip(target - self.setpoint, -move, move)
        err = self.setpoint - pitch
        self.i = self.i + tune.ki * err
        if tune.ki_limit > 0:
            self.i = np.clip(self.i, -tune.ki_limit, tune.ki_limit)
        # booster: the braking set while the current opposes the motion
        braking = self.current * speed < 0
        cur = np.where(braking, tune.brkbooster_current, tune.booster_current)
        angle = np.where(braking, tune.brkbooster_angle, tune.booster_angle)
        ramp = np.where(braking, tune.brkbooster_ramp, tune.booster_ramp)
        over = np.abs(err) - angle
        boost = np.where(over > 0, np.sign(err) * cur * np.minimum(1.0, over / ramp), 0.0)
        self.booster = BOOSTER_KEEP * self.booster + (1.0 - BOOSTER_KEEP) * boost
        new = tune.kp * err + self.i - tune.kp2 * pitch_rate + self.booster
        new = np.clip(new, -c.current_max_, c.current_max_)
        self.current = OUTPUT_KEEP * self.current + (1.0 - OUTPUT_KEEP) * new
        u = np.zeros((w.shape[0], 2))
        u[:, 0] = c.thrust_per_amp_ * self.current
        return u
