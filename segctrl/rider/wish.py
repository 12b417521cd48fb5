r"""What the rider wants: the wished speed v_wish(t) (m/s) and its rate (m/s^2).

Three wishes (``[rider] wish``, :data:`segctrl.rider.settings.WISH_KINDS`):

``profile`` (default)
    Without an explicit ``speed_profile``: stand still for :data:`START_HOLD` (2 s: stepping on
    and finding one's balance), speed up at :data:`RIDE_ACCEL` (0.5 m/s^2) to ``top_speed_kmh``,
    cruise for :data:`CRUISE_TIME` (10 s: longer than the verdict's 3 s tracking settle time, so
    the cruise is judged), slow down at the same 0.5 m/s^2 to a stop. 0.5 m/s^2 is half the
    ~1 m/s^2 usually quoted as the comfort limit of a standing passenger in public transport:
    a rider standing on a platform, holding a handlebar, sets off and stops gently (15 km/h in
    8.3 s). With ``speed_profile``: its (time_s, speed_kmh) points joined by straight lines and
    held at the end values.
``distance``
    Ride to ``distance`` metres and stop there. The rider sets off after :data:`START_HOLD` at
    0.5 m/s^2 up to the top speed and brakes on the curve of a constant 0.5 m/s^2 deceleration
    that stops at the target, v_wish = sqrt(2 a d) with d the distance still to go (what a person
    judges: "at this speed I must start braking now"); within :data:`STOP_RADIUS` (0.25 m, half
    a step) of the target the wish is 0 for good (the rider has arrived and stays).
    The distance is the rider's own perception (the true position, like the speed).
``stop``
    A stop from speed: the ride starts at ``top_speed_kmh`` (the scenario's initial speed) and
    the wish is 0 from the start.

The rate is the derivative of the wish (0 on the plateaus, the ramps' slopes, the braking
curve's -a v / sqrt(2 a d)); the wish's steps (the arrival) have no rate. The rider perceives
the rate as part of e' = rate - acceleration (:mod:`segctrl.rider.model`).
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from segctrl.rider.settings import RiderSettings

__all__ = ["CRUISE_TIME", "RIDE_ACCEL", "START_HOLD", "STOP_RADIUS", "WishBatch", "initial_speed", "ride_time",
           "wish_end", "wish_knots"]

#: The default ride's acceleration and deceleration (m/s^2): half the ~1 m/s^2 comfort limit of a
#: standing passenger in public transport.
RIDE_ACCEL: float = 0.5
#: Standing still before setting off (s).
START_HOLD: float = 2.0
#: Cruise at the top speed (s) of the default profile.
CRUISE_TIME: float = 10.0
#: Arrived (m): within this of the target distance the rider stops for good.
STOP_RADIUS: float = 0.25

_KIND = {"profile": 0, "distance": 1, "stop": 2}


def _top(rider: RiderSettings) -> float:
    return rider.top_speed_kmh / 3.6


def wish_knots(rider: RiderSettings) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The piecewise-linear wish of a ``profile`` or ``stop`` rider: knot times (s) and speeds (m/s).

    Held at the end values outside the knots. For ``distance`` (a wish that depends on where the
    rider is): the knots of its set-off ramp only.
    """
    top = _top(rider)
    if rider.wish == "stop":
        return np.array([0.0]), np.array([0.0])
    if rider.wish == "profile" and rider.speed_profile is not None:
        pts = np.asarray(rider.speed_profile, dtype=float)
        return pts[:, 0].copy(), pts[:, 1] / 3.6
    ramp = abs(top) / RIDE_ACCEL
    if rider.wish == "distance":
        return np.array([0.0, START_HOLD, START_HOLD + ramp]), np.array([0.0, 0.0, top])
    t1 = START_HOLD + ramp
    t2 = t1 + CRUISE_TIME
    return np.array([0.0, START_HOLD, t1, t2, t2 + ramp]), np.array([0.0, 0.0, top, top, 0.0])


def initial_speed(rider: RiderSettings) -> float:
    """The speed (m/s) the ride starts at: the top speed for a stop from speed, else the wish at t = 0."""
    if rider.wish == "stop":
        return _top(rider)
    if rider.wish == "profile":
        return float(wish_knots(rider)[1][0])
    return 0.0


def wish_end(rider: RiderSettings) -> float:
    """When the wish has done changing (s): the profile's last knot; the nominal arrival of a
    ``distance`` ride (set-off ramp, cruise, braking at :data:`RIDE_ACCEL`); for a stop from speed the
    time to stop at that deceleration (a rider takes at least that long)."""
    top = abs(_top(rider))
    if rider.wish == "stop":
        return top / RIDE_ACCEL
    if rider.wish == "distance":
        d = rider.distance
        if top == 0.0:
            return START_HOLD
        if d >= top * top / RIDE_ACCEL:  # reaches the top speed: ramp, cruise, brake
            return START_HOLD + d / top + top / RIDE_ACCEL
        return START_HOLD + 2.0 * math.sqrt(d / RIDE_ACCEL)
    return float(wish_knots(rider)[0][-1])


def ride_time(rider: RiderSettings, settle_time: float, settle_hold: float, tracking_settle_time: float) -> float:
    """The default length (s) of a ride: the wish (:func:`wish_end`), then long enough that both the
    tracking of its last plateau (``tracking_settle_time``) and the settling (``settle_time`` plus
    ``settle_hold``, the verdict's settings) are judged after it."""
    return wish_end(rider) + settle_time + settle_hold + tracking_settle_time


def moves(rider: RiderSettings) -> bool:
    """Whether the rider wishes any speed but 0 (or starts from one): a run with a speed to follow."""
    if rider.wish == "distance":
        return rider.top_speed_kmh != 0.0
    if rider.wish == "stop":
        return rider.top_speed_kmh != 0.0
    return bool(np.any(wish_knots(rider)[1] != 0.0))


def _segment(times: list[float], speeds: list[float], t: float) -> tuple[float, float]:
    """One piecewise-linear wish at t (s): its value (m/s) and slope (m/s^2), held at the end values."""
    j = bisect.bisect_right(times, t) - 1
    if j < 0:
        return speeds[0], 0.0
    if j >= len(times) - 1:
        return speeds[-1], 0.0
    t0, t1, v0, v1 = times[j], times[j + 1], speeds[j], speeds[j + 1]
    slope = (v1 - v0) / (t1 - t0)
    return v0 + slope * (t - t0), slope


@dataclass
class WishBatch:
    """The wishes of n riders, evaluated together (per-run knots, padded to a common length).

    Attributes
    ----------
    kind : ndarray of int of shape (n,)
        0 profile or stop (piecewise linear), 1 distance.
    times, speeds : ndarray of shape (n, m)
        The knots (s, m/s), the last one repeated as padding.
    top, distance : ndarray of shape (n,)
        Top speed (m/s) and target distance (m) of the distance rides.
    arrived : ndarray of bool of shape (n,)
        Distance rides that have arrived (their wish is 0 from then on).
    """

    kind: NDArray[np.int64]
    times: NDArray[np.float64]
    speeds: NDArray[np.float64]
    top: NDArray[np.float64]
    distance: NDArray[np.float64]
    arrived: NDArray[np.bool_]

    @classmethod
    def of(cls, riders: Sequence[RiderSettings]) -> WishBatch:
        knots = [wish_knots(r) for r in riders]
        m = max(t.size for t, _ in knots)
        n = len(riders)
        times, speeds = np.empty((n, m)), np.empty((n, m))
        for i, (t, v) in enumerate(knots):
            times[i, :t.size], times[i, t.size:] = t, t[-1]
            speeds[i, :v.size], speeds[i, v.size:] = v, v[-1]
        kind = np.array([1 if r.wish == "distance" else 0 for r in riders], dtype=np.int64)
        return cls(kind=kind, times=times, speeds=speeds, top=np.array([_top(r) for r in riders]),
                   distance=np.array([r.distance for r in riders]), arrived=np.zeros(n, dtype=bool))

    def __post_init__(self) -> None:
        # one set of knots for every run (a single run, or riders who differ only in their lags): scalars
        self.shared = bool(np.all(self.times == self.times[:1]) and np.all(self.speeds == self.speeds[:1]))
        self.knots = (self.times[0].tolist(), self.speeds[0].tolist()) if self.times.size else ([], [])

    def _linear(self, t: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The piecewise-linear wish at t (s) and its slope, held at the end values."""
        T, V = self.times, self.speeds
        n, m = T.shape
        if self.shared and n:
            v0, s0 = _segment(self.knots[0], self.knots[1], t)
            return np.full(n, v0), np.full(n, s0)
        if m == 1:
            return V[:, 0].copy(), np.zeros(n)
        j = np.clip(np.sum(T <= t, axis=1) - 1, 0, m - 2)
        rows = np.arange(n)
        t0, t1, v0, v1 = T[rows, j], T[rows, j + 1], V[rows, j], V[rows, j + 1]
        span = t1 - t0
        inside = (t >= t0) & (t < t1) & (span > 0)
        slope = np.where(inside, (v1 - v0) / np.where(span > 0, span, 1.0), 0.0)
        v = np.where(t < T[:, 0], V[:, 0], np.where(t >= T[:, -1], V[:, -1], v0 + slope * (t - t0)))
        return v, slope

    def evaluate(self, t: float, x: NDArray[np.float64],
                 v: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The wish (n,) (m/s) and its rate (n,) (m/s^2) at time t (s), position x (m) and speed v (m/s).

        A distance ride that comes within :data:`STOP_RADIUS` of its target is marked arrived.
        """
        wish, rate = self._linear(t)
        dist = self.kind == 1
        if dist.any():
            d = self.distance - x
            self.arrived |= dist & (np.abs(d) <= STOP_RADIUS)
            brake = np.sign(d) * np.sqrt(2.0 * RIDE_ACCEL * np.abs(d))
            brake_rate = -RIDE_ACCEL * v / np.sqrt(2.0 * RIDE_ACCEL * np.maximum(np.abs(d), STOP_RADIUS))
            # going to the target: the set-off ramp, capped by the braking curve
            use_brake = np.abs(brake) < np.abs(wish)
            w = np.where(use_brake, brake, wish)
            r = np.where(use_brake, brake_rate, rate)
            w = np.where(self.arrived, 0.0, w)
            r = np.where(self.arrived, 0.0, r)
            wish, rate = np.where(dist, w, wish), np.where(dist, r, rate)
        return wish, rate
