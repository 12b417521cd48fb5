r"""Pushback: the platform tilts back before the motor runs out (``[controller.pushback]``).

Every real self-balancing vehicle has it (the firmware projects call it "tiltback" or
"pushback"): when the motor nears the end of its torque-speed envelope, the controller tilts the
platform's nose up by a stated angle at a stated rate, the rider feels it under his feet and slows
down, and the tilt goes away again below a lower threshold (hysteresis, so that it does not chatter
at the threshold). Any balancing controller carries it: :class:`segctrl.controllers.pushback_wrapper.Pushback`
wraps the controller and declares it on the protocol (:meth:`segctrl.controllers.base.Controller.pushback`,
:meth:`~segctrl.controllers.base.Controller.tilt_back`,
:meth:`~segctrl.controllers.base.Controller.without_pushback`); the closed-loop
engine runs the law of :class:`PushbackLaw` around the controller's own law, whichever path runs it
(the linear form, a batched policy, or the wrapper's ``step`` one run at a time).

What is measured (as the firmware can)
--------------------------------------
**Duty cycle**: the fraction of the battery voltage the motor uses. On the slip plant's motor (a
DC motor: torque :math:`\tau_s (d - \omega/\omega_0')` at duty :math:`d`, stall torque
:math:`\tau_s`, no-load speed :math:`\omega_0'` at the loaded battery, the motor envelope of
:func:`segctrl.plant.slip.motor_torque` at :math:`d = 1`), the duty that gives torque
:math:`\tau` at wheel speed :math:`\omega` is

.. math:: d = \frac{|\omega|}{\omega_0'} + \frac{|\tau|}{\tau_s}

(back-EMF against the battery voltage, plus the resistive drop of the current). The controller
measures :math:`\omega` from its wheel-speed measurement (the encoder: ``y[1] / R``) and
:math:`\tau = F_T R` from the thrust applied at the last sample. :math:`d = 1` is the motor's
voltage limit: the headroom of :mod:`segctrl.envelope` is gone there (the nosedive speed is
where steady riding needs :math:`d = 1`). An infinite :math:`\tau_s` or :math:`\omega_0'` drops
its term. Optionally also the **speed** (km/h, from the same measurement) against a threshold.

The law
-------
Engaged when :math:`d \ge` ``duty`` or the speed :math:`\ge` ``speed_kmh``; released when
:math:`d <` ``duty_release`` and the speed :math:`<` ``speed_release_kmh``. While engaged, the
tilt-back :math:`\theta_{pb}` moves toward ``angle`` at ``rate``, released back toward 0 at the
same rate. The controller then balances about the pitch :math:`-\theta_{pb}` (nose up, theta is
positive forward): its measured pitch is offset by :math:`+\theta_{pb}`, the same as a pitch
reference offset of :math:`-\theta_{pb}` for every controller that feeds back the pitch error.
On designs/ride.toml (theta_ref = -k v) a rider holding his lean :math:`\beta` rides at
:math:`v = (\beta - \theta_{pb})/k`: the tilt alone takes :math:`\theta_{pb}/k` off his speed,
and the rider reacts to it (:meth:`segctrl.rider.batch.RiderBatch.feel_tilt`). The tilt alone does
not hold a rider who insists on his speed: he leans on (the ride of designs/ride_pushback.toml
nosedives when the rider ignores the tilt, tests/test_pushback.py); it is a warning he answers.

Where it does not run: the exported C code and ``--method solve_ivp`` carry the inner law only (the
latter refuses a controller with pushback), and the compiled kernel (``engine="numba"``) refuses it.
On a loop on sensors (an estimator) the law runs between the estimator and the balance law, as firmware
runs it: the duty from the estimated wheel speed, the tilt on the estimated pitch
(:meth:`segctrl.simulate.kernel.Policy.on_states`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from segctrl.constants import MAX_SPEED
from segctrl.design import DesignContext
from segctrl.errors import ControllerError, ParameterError, suggest
from segctrl.validation import Interval

__all__ = ["PUSHBACK_CONSTRAINTS", "DutyMeter", "PushbackLaw", "PushbackSettings", "parse_pushback_table"]

_TOP_KMH = MAX_SPEED * 3.6
#: The ``[controller.pushback]`` settings, each with its range (and unit).
PUSHBACK_CONSTRAINTS: dict[str, Interval] = {
    "duty": Interval(0.0, 1.0, closed="right"),
    "duty_release": Interval(0.0, 1.0, closed="left"),
    "speed_kmh": Interval(0.0, _TOP_KMH, closed="right", unit="km/h"),
    "speed_release_kmh": Interval(0.0, _TOP_KMH, closed="left", unit="km/h"),
    "angle": Interval(0.0, 0.35, closed="right", unit="rad"),
    "rate": Interval(0.0, 2.0, closed="right", unit="rad/s"),
}


@dataclass(frozen=True)
class PushbackSettings:
    """The pushback's thresholds, angle and rate (module docstring).

    Parameters
    ----------
    duty : float
        Engage at this duty cycle (fraction of the battery voltage), in (0, 1]. Default 0.8: a
        fifth of the voltage kept for the thrust that catches a rider falling forward.
    duty_release : float
        Release below this duty, in [0, duty). Default 0.7.
    speed_kmh : float or None
        Also engage at this speed (km/h); None: the duty alone.
    speed_release_kmh : float or None
        Release below this speed (km/h), below ``speed_kmh``; default 90 % of it.
    angle : float
        The tilt-back (rad, nose up), in (0, 0.35]. Default 0.06 rad (3.4 deg).
    rate : float
        The tilt's rate (rad/s), in (0, 2], engaging and releasing. Default 0.1 rad/s.
    """

    duty: float = 0.8
    duty_release: float = 0.7
    speed_kmh: float | None = None
    speed_release_kmh: float | None = None
    angle: float = 0.06
    rate: float = 0.1

    def __post_init__(self) -> None:
        for key, rng in PUSHBACK_CONSTRAINTS.items():
            value = getattr(self, key)
            if value is not None:
                object.__setattr__(self, key, float(rng.check(f"pushback {key}", value)))
        if self.speed_release_kmh is not None and self.speed_kmh is None:
            raise ParameterError(f"pushback speed_release_kmh = {self.speed_release_kmh!r} km/h: needs "
                                 "speed_kmh (the speed that engages it) beside it")
        if self.speed_kmh is not None and self.speed_release_kmh is None:
            object.__setattr__(self, "speed_release_kmh", 0.9 * self.speed_kmh)
        if not self.duty_release < self.duty:
            raise ParameterError(f"pushback duty_release = {self.duty_release!r}: must be below duty = "
                                 f"{self.duty!r} (it releases with hysteresis, below where it engages)")
        if self.speed_kmh is not None and not (self.speed_release_kmh or 0.0) < self.speed_kmh:
            raise ParameterError(f"pushback speed_release_kmh = {self.speed_release_kmh!r} km/h: must be below "
                                 f"speed_kmh = {self.speed_kmh!r} km/h (it releases with hysteresis)")

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (units in the field docs)."""
        return asdict(self)


def parse_pushback_table(table: Any, ctx: Any) -> PushbackSettings:
    """The ``[controller.pushback]`` table; a ControllerError naming the file, the table, the key and its range."""
    here = DesignContext(ctx.source, f"{ctx.table}.pushback")
    if not isinstance(table, Mapping):
        raise ControllerError(str(ctx.error("pushback", "expected a table [controller.pushback]")))
    for key, value in table.items():
        if key not in PUSHBACK_CONSTRAINTS:
            raise ControllerError(str(here.error(key, f"unknown key{suggest(key, PUSHBACK_CONSTRAINTS)}; valid: "
                                                      f"{', '.join(PUSHBACK_CONSTRAINTS)}")))
        if PUSHBACK_CONSTRAINTS[key].problem(value) is not None:
            raise ControllerError(str(here.error(None, PUSHBACK_CONSTRAINTS[key].message(key, value))))
    try:
        return PushbackSettings(**dict(table))
    except ParameterError as exc:
        raise ControllerError(str(here.error(None, str(exc).removeprefix("pushback ")))) from None


@dataclass(frozen=True)
class DutyMeter:
    """The motor's duty cycle from the measured wheel speed and the applied thrust (module docstring).

    Parameters
    ----------
    wheel_radius : float
        R (m).
    stall_torque : float
        :math:`\\tau_s` (N m, both wheels; inf: no current term).
    no_load_speed : float or ndarray of shape (n,)
        :math:`\\omega_0'` (rad/s) at the loaded battery (the sag applied); one per run in a batch
        whose runs have batteries of their own (inf: no back-EMF term).
    """

    wheel_radius: float
    stall_torque: float
    no_load_speed: Any

    def duty(self, speed: ArrayLike, thrust: ArrayLike) -> NDArray[np.float64]:
        """Duty (-) at the measured wheel speed ``speed`` (m/s, R omega) and thrust ``thrust`` (N)."""
        R = float(self.wheel_radius)
        w0 = np.asarray(self.no_load_speed, dtype=float)
        emf = np.where(np.isfinite(w0), np.abs(np.asarray(speed, dtype=float)) / (R * w0), 0.0)
        ts = float(self.stall_torque)
        cur = np.abs(np.asarray(thrust, dtype=float)) * R / ts if math.isfinite(ts) else 0.0
        return np.asarray(emf + cur, dtype=float)

    def take(self, idx: Any) -> DutyMeter:
        """The meter of runs ``idx`` (a per-run no-load speed sliced)."""
        w0 = self.no_load_speed
        return DutyMeter(self.wheel_radius, self.stall_torque, w0 if np.ndim(w0) == 0 else np.asarray(w0)[idx])


class PushbackLaw:
    """The pushback of n runs at once: the one implementation (module docstring).

    Parameters
    ----------
    settings : PushbackSettings
    meter : DutyMeter
    dt : float
        The controller's sample time (s).
    n : int
        Runs.

    Attributes
    ----------
    active : ndarray of bool of shape (n,)
        Engaged (between an engage and a release).
    tilt : ndarray of shape (n,)
        The tilt-back (rad, >= 0: nose up by this much).
    """

    def __init__(self, settings: PushbackSettings, meter: DutyMeter, dt: float, n: int) -> None:
        self.settings, self.meter, self.dt = settings, meter, float(dt)
        if np.ndim(meter.no_load_speed) and np.size(meter.no_load_speed) != n:
            raise ParameterError(f"pushback: {np.size(meter.no_load_speed)} per-run no-load speeds for {n} runs")
        self.active = np.zeros(n, dtype=bool)
        self.tilt = np.zeros(n)
        self.thrust = np.zeros(n)

    def take(self, idx: Any) -> PushbackLaw:
        """The law of runs ``idx``, with their state."""
        out = PushbackLaw(self.settings, self.meter.take(idx), self.dt, int(np.size(self.active[idx])))
        out.active, out.tilt, out.thrust = self.active[idx].copy(), self.tilt[idx].copy(), self.thrust[idx].copy()
        return out

    def update(self, speed: NDArray[np.float64]) -> NDArray[np.float64]:
        """One sample: the measured wheel speed (n,) (m/s) with the thrust applied last; the tilt (n,) (rad)."""
        s = self.settings
        duty = self.meter.duty(speed, self.thrust)
        kmh = np.abs(speed) * 3.6
        engage = duty >= s.duty
        release = duty < s.duty_release
        if s.speed_kmh is not None:
            engage |= kmh >= s.speed_kmh
            release &= kmh < float(s.speed_release_kmh or 0.0)
        self.active = engage | (self.active & ~release)
        target = np.where(self.active, s.angle, 0.0)
        step = s.rate * self.dt
        self.tilt = self.tilt + np.clip(target - self.tilt, -step, step)
        return self.tilt

    def applied(self, thrust: NDArray[np.float64]) -> None:
        """The thrust (n,) (N) the actuator applied at this sample (the next duty's current term)."""
        self.thrust = np.asarray(thrust, dtype=float).copy()

    def shifted(self, y: NDArray[np.float64]) -> NDArray[np.float64]:
        """Measurements (n, >= 4) with the pitch (column 2) offset by the tilt: the controller then
        balances about the pitch -tilt (nose up)."""
        out = np.array(y, dtype=float)
        out[:, 2] += self.tilt
        return out
