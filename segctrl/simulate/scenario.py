r"""Closed-loop scenarios: what happens to the transporter during one run, or a batch of runs.

A :class:`Scenario` describes one run: duration, initial tilt and speed, the rider's speed
command, pushes, ground slope, a rider lean profile, sensor noise and delay, and optional
actuator-limit overrides. A :class:`BatchScenario` holds the same as per-run arrays of
shape ``(n, ...)`` so the batch engine runs ``n`` of them in one call.

Conventions (shared by every engine path):

* **Speed command** ``r(t)``: a constant (m/s) or a list of ``(time_s, m_s)`` steps,
  piecewise constant, 0 before the first step; sampled at the controller's instants.
* **Push**: a horizontal force (N) on the rider's COM, active on ``[time, time + duration)``.
  The RK4 path holds it constant over each integration substep at its *substep average*,
  so the impulse ``force * duration`` is exact for any timing (and the trajectory exact
  when the edges fall on the substep grid); the solve_ivp path integrates it with the edges
  as breakpoints.
* **Rider lean** ``beta_r(t)`` (rad) is *added* to the actuator's beta. It is sampled at the
  controller instants and held (zero-order hold), like the actuator itself: a rider's lean
  changes far slower than the 100 Hz sample rate.
* **Noise**: zero-mean Gaussian on the four measured states, standard deviations
  ``noise_std`` (m, m/s, rad, rad/s), from a counter-based generator keyed by
  ``(noise_seed, sample index, channel)`` -- so a run's noise does not depend on the batch,
  chunk or engine it runs in.
* **Delay**: the controller at sample ``k`` sees the measurement of sample ``k - delay_steps``
  (the first measurement before that).
* **Thrust dither** (an excitation for identification, :mod:`segctrl.identification`): a
  pseudo-random binary sequence of amplitude ``thrust_dither`` (N), ``+-thrust_dither``, its sign
  drawn afresh every ``dither_hold`` (s, rounded to whole controller samples, at least one; default
  0.1 s) from a counter-based hash keyed by ``(noise_seed, hold interval)`` -- the same run gives the
  same dither in any batch, chunk or engine. It is *added to the controller's thrust command* before
  the actuator's rate and magnitude limits, and known to the loop: the anti-windup sees the command
  including it, an estimator predicts with the applied input including it, and the logged F_T is
  the applied input with it. It is not a disturbance the verdict waits out: the settling bands are
  judged with the dither on. ``thrust_dither = 0`` (the default) runs exactly as without it.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from segctrl.constants import (
    MAX_DELAY_STEPS,
    MAX_PUSH_DURATION,
    MAX_PUSH_FORCE,
    MAX_SLOPE,
    MAX_SPEED,
    MAX_T_END,
    TIP_ANGLE,
)
from segctrl.controllers.input_limits import LIMIT_CONSTRAINTS, InputLimits
from segctrl.errors import ParameterError, suggest
from segctrl.limits import MAX_SAMPLES, check_count
from segctrl.rider.settings import RiderSettings
from segctrl.rider.wish import initial_speed, moves, ride_time, wish_end
from segctrl.simulate.noise import splitmix64
from segctrl.simulate.verdict import VERDICT_FIELDS, VerdictSettings
from segctrl.validation import Interval, SettingError, check_known

__all__ = ["BatchScenario", "Push", "Scenario", "dither_signs", "rider_scenario", "speed_schedule"]



@dataclass(frozen=True)
class Push:
    """A horizontal push on the rider's centre of mass.

    Attributes
    ----------
    force : float
        Force (N), positive forward (+x).
    duration : float
        Duration (s), >= 0.
    time : float
        Start time (s), >= 0.
    """

    force: float
    duration: float
    time: float

    def __post_init__(self) -> None:
        for name in ("force", "duration", "time"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)) or not math.isfinite(v):
                raise ParameterError(f"push {name} = {v!r}: must be a finite number")
            object.__setattr__(self, name, float(v))

        if abs(self.force) > MAX_PUSH_FORCE:  # bounds and their reasons: segctrl.constants
            raise ParameterError(f"push force = {self.force!r} N: must be in [-{MAX_PUSH_FORCE:g}, "
                                 f"{MAX_PUSH_FORCE:g}] N (the weight of the heaviest transporter and rider)")
        if not 0 <= self.duration <= MAX_PUSH_DURATION:
            raise ParameterError(f"push duration = {self.duration!r} s: must be in [0, {MAX_PUSH_DURATION:g}] s")
        if not 0 <= self.time <= MAX_PUSH_DURATION:
            raise ParameterError(f"push time = {self.time!r} s: must be in [0, {MAX_PUSH_DURATION:g}] s "
                                 "(the longest run)")

    @classmethod
    def parse(cls, text: str) -> Push:
        """Parse ``"FORCE,DURATION,TIME"`` (N, s, s), the CLI's ``--push``."""
        parts = [p.strip() for p in str(text).split(",")]
        if len(parts) != 3:
            raise ParameterError(f"push '{text}': expected FORCE,DURATION,TIME (N, s, s), e.g. 100,0.1,2")
        try:
            force, duration, time = (float(p) for p in parts)
        except ValueError:
            raise ParameterError(f"push '{text}': FORCE,DURATION,TIME must be numbers") from None
        return cls(force, duration, time)


SpeedCommand = float | Sequence[tuple[float, float]]
RiderLean = Callable[[NDArray[np.float64]], Any] | tuple[ArrayLike, ArrayLike] | None


def _check_speed(name: str, value: Any) -> None:
    """Refuse a speed beyond :data:`segctrl.constants.MAX_SPEED` (50 m/s, and why: there)."""

    v = np.abs(np.asarray(value, dtype=float))
    if np.any(v > MAX_SPEED):
        raise ParameterError(f"{name} = {float(v.max()):g} m/s in magnitude: must be within +-{MAX_SPEED:g} m/s "
                             "(180 km/h, beyond any wheeled personal vehicle)")


def speed_schedule(command: Any) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Normalize a speed command to step ``(times, values)`` arrays (s, m/s), times sorted.

    A constant ``v`` becomes ``([0], [v])``; a list of ``(time, value)`` pairs is sorted by
    time (the command is 0 before its first step).

    Raises
    ------
    ParameterError
        A non-finite value, a negative time, or a malformed list.
    """
    if isinstance(command, (int, float, np.floating, np.integer)) and not isinstance(command, bool):
        if not math.isfinite(command):
            raise ParameterError(f"speed_command = {command!r} m/s: must be finite")
        _check_speed("speed_command", float(command))
        return np.array([0.0]), np.array([float(command)])
    try:
        arr = np.asarray(command, dtype=float)
    except (TypeError, ValueError):
        raise ParameterError(f"speed_command = {command!r}: expected a number (m/s) or a list of "
                             "(time_s, m_s) steps") from None
    if arr.ndim != 2 or arr.shape[1] != 2 or arr.shape[0] == 0:
        raise ParameterError(f"speed_command = {command!r}: expected a number (m/s) or a non-empty list of "
                             "(time_s, m_s) pairs")
    if not np.all(np.isfinite(arr)) or np.any(arr[:, 0] < 0):
        raise ParameterError(f"speed_command = {command!r}: times must be finite and >= 0, speeds finite")
    _check_speed("speed_command", arr[:, 1])
    order = np.argsort(arr[:, 0], kind="stable")
    return arr[order, 0].copy(), arr[order, 1].copy()


def _sample_steps(times: NDArray[np.float64], values: NDArray[np.float64],
                  t: NDArray[np.float64]) -> NDArray[np.float64]:
    """Piecewise-constant step schedule evaluated at t (0 before the first step)."""
    idx = np.searchsorted(times, t + 1e-12, side="right") - 1
    vals = np.concatenate(([0.0], values))
    return vals[idx + 1]


def _lean_on_grid(lean: Any, t: NDArray[np.float64]) -> NDArray[np.float64] | None:
    if lean is None:
        return None
    if callable(lean):
        out = np.asarray([lean(float(tk)) for tk in t], dtype=float).reshape(-1)
        if out.shape != t.shape:
            raise ParameterError("rider_lean(t) must return one number (rad) per time")
    else:
        try:
            tt, bb = (np.asarray(a, dtype=float).reshape(-1) for a in lean)
        except (TypeError, ValueError):
            raise ParameterError("rider_lean: expected a callable beta(t) or a (times_s, beta_rad) table") from None
        if tt.shape != bb.shape or tt.size == 0 or np.any(np.diff(tt) <= 0):
            raise ParameterError("rider_lean table: times and betas must have equal non-zero length, "
                                 "times strictly increasing")
        out = np.interp(t, tt, bb)
    if not np.all(np.isfinite(out)):
        raise ParameterError("rider_lean: produced a non-finite lean angle")
    return out


LIMIT_NAMES = tuple(LIMIT_CONSTRAINTS)


def _limit_overrides(d: dict[str, Any]) -> dict[str, float]:
    """Checked overrides: the same declarations, rule and message as :class:`InputLimits` itself."""
    check_known(d, LIMIT_NAMES, what="limit", error=SettingError)
    return {key: LIMIT_CONSTRAINTS[key].check(f"limits.{key}", value, error=SettingError)
            for key, value in d.items()}


def _limit_value(limits: Any, name: str) -> float:
    """A limit from an InputLimits, a dict of overrides (NaN: the controller's) or None."""
    if limits is None:
        return float("nan")
    if isinstance(limits, dict):
        return float(limits.get(name, float("nan")))
    return float(getattr(limits, name))


#: The range of each scalar field of a :class:`Scenario`, declared once: the Python check, the
#: ``[scenario]`` table's (which passes its values on) and the message come from it.
SCENARIO_CONSTRAINTS: dict[str, Interval] = {
    "t_end": Interval(0.0, MAX_T_END, closed="right", unit="s"),
    "theta0": Interval(-TIP_ANGLE, TIP_ANGLE, closed="neither", unit="rad", low_text="-pi/2", high_text="pi/2"),
    "x_dot0": Interval(-MAX_SPEED, MAX_SPEED, unit="m/s"),
    "slope": Interval(-MAX_SLOPE, MAX_SLOPE, closed="neither", unit="rad", low_text="-pi/4", high_text="pi/4"),
    "noise_seed": Interval(0, math.inf, integer=True),
    "delay_steps": Interval(0, MAX_DELAY_STEPS, integer=True, unit="samples"),
    "settle_band": Interval(0.0, math.inf, closed="neither", unit="rad"),
    "thrust_dither": Interval(0.0, 50.0, unit="N"),  # at most half the verdict's default thrust band (100 N)
    "dither_hold": Interval(0.0, 10.0, closed="right", unit="s"),
}

#: The key mixed into the noise seed for the thrust dither's signs (apart from the noise's draws).
DITHER_KEY = np.uint64(0xD1B54A32D192ED03)


def dither_signs(seeds: NDArray[np.int64], n_intervals: int) -> NDArray[np.float64]:
    """The dither's signs (n, n_intervals), +-1.0: bit 63 of the SplitMix64 hash of (seed, interval).

    Parameters
    ----------
    seeds : ndarray of int of shape (n,)
        The runs' noise seeds.
    n_intervals : int
        Hold intervals to draw.
    """
    base = splitmix64(np.asarray(seeds, dtype=np.uint64) ^ DITHER_KEY)
    with np.errstate(over="ignore"):
        h = splitmix64(base[:, None] ^ np.arange(n_intervals, dtype=np.uint64)[None, :])
    return np.where((h >> np.uint64(63)) == np.uint64(1), 1.0, -1.0)


@dataclass(frozen=True)
class Scenario(VerdictSettings):
    """One closed-loop run (see the module docstring for the conventions).

    Attributes
    ----------
    t_end : float
        Duration (s), > 0; default 10 s.
    theta0 : float
        Initial pitch (rad), |theta0| < pi/2.
    x_dot0 : float
        Initial speed (m/s).
    speed_command : float or list of (time_s, m_s)
        Rider's speed command.
    pushes : tuple of Push
        Pushes on the rider's COM.
    slope : float
        Ground slope (rad), uphill positive, |slope| < pi/4.
    rider_lean : callable, (times, betas) table, or None
        Additive rider lean beta_r(t) (rad); a table is interpolated linearly and held
        at its end values.
    noise_std : tuple of 4 floats
        Measurement noise standard deviations [x, x_dot, theta, theta_dot] (m, m/s, rad, rad/s).
    noise_seed : int
        Seed of the measurement noise.
    delay_steps : int
        Measurement delay in controller samples (>= 0).
    limits : InputLimits, dict or None
        Actuator limits overriding the controller's own: a full InputLimits, or a dict of
        some of thrust_max (N), beta_max (rad), thrust_rate_max (N/s), beta_rate_max (rad/s).
    settle_band : float
        |theta| band (rad) for the settling time; default 0.01 rad.
    speed_max : float
        Top speed (m/s) of the verdict's runaway criterion; default 20 km/h = 5.556 m/s.
    speed_overshoot : float
        Allowed overshoot of ``speed_max`` during the run (fraction); default 0.15.
    tracking_settle_time : float
        Time (s) after the last change of the speed command before the tracking error
        counts; default 3 s.
    tracking_tolerance : float
        Largest RMS speed-tracking error (m/s) of an ok run; default 0.5 m/s.
    settle_time, settle_hold : float
        Time (s) after the last disturbance by which pitch and thrust must be settled, and the
        least time (s) the run must go on after it for settling to be judged; default 5 s, 1 s.
    settle_theta_band, settle_thrust_band : float
        Half-widths of the settling bands of theta (rad) and F_T (N); default 0.035 rad, 100 N.
    runaway_hold, runaway_accel : float
        A speed still growing faster than ``runaway_accel`` (m/s^2) over the last ``runaway_hold``
        (s) of the run is a runaway; default 1 s, 0.2 m/s^2.
        (The verdict settings and their sources: :mod:`segctrl.simulate.verdict`.)
    rider : RiderSettings or None
        A rider in the loop (:mod:`segctrl.rider`): he leans, added to beta like ``rider_lean``, to
        ride his wish; the verdict's speed tracking is then of his wish. None: no rider.
    thrust_dither : float
        Amplitude (N) of the pseudo-random binary thrust dither added to the controller's command
        (the module docstring), in [0, 50] N; default 0 (none).
    dither_hold : float
        Hold time (s) of each dither level, rounded to whole controller samples (at least one);
        default 0.1 s.
    """

    t_end: float = 10.0
    theta0: float = 0.0
    x_dot0: float = 0.0
    speed_command: Any = 0.0
    pushes: tuple[Push, ...] = ()
    slope: float = 0.0
    rider_lean: Any = None
    noise_std: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    noise_seed: int = 0
    delay_steps: int = 0
    limits: InputLimits | dict[str, float] | None = None
    settle_band: float = 0.01
    rider: RiderSettings | None = None
    thrust_dither: float = 0.0
    dither_hold: float = 0.1

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.rider is not None and not isinstance(self.rider, RiderSettings):
            raise ParameterError(f"rider = {self.rider!r}: must be a RiderSettings (segctrl.rider) or None")
        for name, constraint in SCENARIO_CONSTRAINTS.items():
            object.__setattr__(self, name, constraint.check(name, getattr(self, name)))
        t_end = self.t_end
        speed_schedule(self.speed_command)  # validates
        pushes = tuple(p if isinstance(p, Push) else Push(*p) for p in (self.pushes or ()))
        object.__setattr__(self, "pushes", pushes)
        try:
            std = np.asarray(self.noise_std, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            raise ParameterError(f"noise_std = {self.noise_std!r}: expected 4 finite values >= 0 (m, m/s, rad, "
                                 "rad/s)") from None
        if std.shape != (4,) or not np.all(np.isfinite(std)) or np.any(std < 0):
            raise ParameterError(f"noise_std = {self.noise_std!r}: expected 4 finite values >= 0 "
                                 "(m, m/s, rad, rad/s)")
        object.__setattr__(self, "noise_std", tuple(float(v) for v in std))
        if self.limits is not None:
            if isinstance(self.limits, dict):
                object.__setattr__(self, "limits", _limit_overrides(self.limits))
            elif not isinstance(self.limits, InputLimits):
                raise ParameterError(f"limits = {self.limits!r}: must be an InputLimits, a dict of overrides "
                                     f"({', '.join(LIMIT_NAMES)}) or None")
        if self.rider_lean is not None:
            _lean_on_grid(self.rider_lean, np.array([0.0, t_end]))

    def replace(self, **changes: Any) -> Scenario:
        """A validated copy with some fields changed."""
        from dataclasses import replace

        valid = [f.name for f in fields(self)]
        for key in changes:
            if key not in valid:
                raise ParameterError(f"unknown scenario field '{key}'{suggest(key, valid)}; valid: {', '.join(valid)}")
        return replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description (a callable rider lean is shown as its repr)."""
        lean = self.rider_lean
        if lean is not None and not callable(lean):
            lean = [np.asarray(a, dtype=float).tolist() for a in lean]
        elif lean is not None:
            lean = repr(lean)
        times, values = speed_schedule(self.speed_command)
        return {
            "t_end": self.t_end, "theta0": self.theta0, "x_dot0": self.x_dot0,
            "speed_command": [[float(a), float(b)] for a, b in zip(times, values, strict=True)],
            "pushes": [{"force": p.force, "duration": p.duration, "time": p.time} for p in self.pushes],
            "slope": self.slope, "rider_lean": lean, "noise_std": list(self.noise_std),
            "noise_seed": self.noise_seed, "delay_steps": self.delay_steps,
            "limits": None if self.limits is None else {
                name: _limit_value(self.limits, name) for name in LIMIT_NAMES
                if not math.isnan(_limit_value(self.limits, name))},
            "settle_band": self.settle_band,
            **{name: getattr(self, name) for name in VERDICT_FIELDS},
            **({} if self.rider is None else {"rider": self.rider.to_dict()}),
            **({} if not self.thrust_dither else {"thrust_dither": self.thrust_dither,
                                                  "dither_hold": self.dither_hold}),
        }


#: Store a field of a frozen dataclass while it validates itself (its ``__post_init__``).
_set = object.__setattr__


def _per_run(name: str, value: Any, n: int, shape: tuple[int, ...] = (), dtype: Any = float) -> NDArray[Any]:
    arr = np.asarray(value, dtype=dtype)
    try:
        return np.array(np.broadcast_to(arr, (n, *shape)), dtype=dtype)
    except ValueError:
        raise ParameterError(f"BatchScenario {name}: shape {arr.shape} does not broadcast to "
                             f"{(n, *shape)}") from None


@dataclass(frozen=True)
class BatchScenario(VerdictSettings):
    """``n`` runs of one duration, with per-run arrays (scalars broadcast).

    Attributes
    ----------
    n : int
        Number of runs.
    t_end : float
        Common duration (s).
    theta0, x_dot0, slope : ndarray of shape (n,)
        Initial pitch (rad), initial speed (m/s), ground slope (rad).
    push_force, push_duration, push_time : ndarray of shape (n, n_push)
        Pushes (N, s, s); zero force where a run has fewer pushes.
    noise_std : ndarray of shape (n, 4)
        Measurement noise standard deviations (m, m/s, rad, rad/s).
    noise_seed, delay_steps : ndarray of int of shape (n,)
    speed_times : ndarray of shape (m,)
        Common step times of the speed command (s).
    speed_values : ndarray of shape (n, m)
        Per-run speed steps (m/s).
    rider_lean : callable, (times, betas) table, or None
        Common additive lean profile (rad).
    thrust_max, beta_max, thrust_rate_max, beta_rate_max : ndarray of shape (n,) or None
        Per-run actuator limits (N, rad, N/s, rad/s); None (or NaN in a run): the controller's.
    settle_band : float
        Settling band on |theta| (rad).
    speed_max, speed_overshoot, tracking_settle_time, tracking_tolerance : float
    settle_time, settle_hold, settle_theta_band, settle_thrust_band, runaway_hold, runaway_accel : float
        The verdict's settings, one per batch (see :class:`Scenario`).
    riders : tuple of RiderSettings of length n, or None
        A rider in every run (each his own), or none.
    thrust_dither : ndarray of shape (n,)
        Per-run amplitude (N) of the thrust dither (see :class:`Scenario`); 0: none.
    dither_hold : float
        Hold time (s) of each dither level, one per batch.
    """

    n: int
    t_end: float = 10.0
    theta0: Any = 0.0
    x_dot0: Any = 0.0
    slope: Any = 0.0
    push_force: Any = None
    push_duration: Any = None
    push_time: Any = None
    noise_std: Any = 0.0
    noise_seed: Any = 0
    delay_steps: Any = 0
    speed_times: Any = None
    speed_values: Any = 0.0
    rider_lean: Any = None
    thrust_max: Any = None
    beta_max: Any = None
    thrust_rate_max: Any = None
    beta_rate_max: Any = None
    settle_band: float = 0.01
    riders: tuple[RiderSettings, ...] | None = None
    thrust_dither: Any = 0.0
    dither_hold: float = 0.1
    _extra: dict[str, Any] = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        super().__post_init__()
        n = self.n
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise ParameterError(f"BatchScenario n = {n!r}: must be an integer >= 1")

        check_count("BatchScenario n", int(n), MAX_SAMPLES, "runs")  # before any per-run array
        n = int(n)
        _set(self, "n", n)
        Scenario(t_end=self.t_end, settle_band=self.settle_band, dither_hold=self.dither_hold)  # the scalars
        _set(self, "t_end", float(self.t_end))
        _set(self, "settle_band", float(self.settle_band))
        _set(self, "dither_hold", float(self.dither_hold))
        _set(self, "thrust_dither", _per_run("thrust_dither", self.thrust_dither, n))
        for extreme in (float(np.min(self.thrust_dither)), float(np.max(self.thrust_dither))):
            SCENARIO_CONSTRAINTS["thrust_dither"].check("thrust_dither", extreme)
        _set(self, "theta0", _per_run("theta0", self.theta0, n))
        _set(self, "x_dot0", _per_run("x_dot0", self.x_dot0, n))
        _set(self, "slope", _per_run("slope", self.slope, n))
        for name, arr, lim, unit in (("theta0", self.theta0, TIP_ANGLE, "rad"),
                                     ("slope", self.slope, MAX_SLOPE, "rad")):
            bad = ~(np.isfinite(arr) & (np.abs(arr) < lim))
            if bad.any():
                raise ParameterError(f"BatchScenario {name}[{int(np.argmax(bad))}] = {arr[bad][0]!r} {unit}: "
                                     f"must be finite with |{name}| < {lim:.6g}")
        if not np.all(np.isfinite(self.x_dot0)):
            raise ParameterError("BatchScenario x_dot0: must be finite")
        if self.push_force is None:
            _set(self, "push_force", np.zeros((n, 0)))
            _set(self, "push_duration", np.zeros((n, 0)))
            _set(self, "push_time", np.zeros((n, 0)))
        else:
            k = np.atleast_1d(np.asarray(self.push_force)).shape[-1]
            _set(self, "push_force", _per_run("push_force", np.atleast_1d(self.push_force), n, (k,)))
            _set(self, "push_duration", _per_run("push_duration", np.atleast_1d(self.push_duration), n, (k,)))
            _set(self, "push_time", _per_run("push_time", np.atleast_1d(self.push_time), n, (k,)))
            for name in ("push_force", "push_duration", "push_time"):
                arr = getattr(self, name)
                if not np.all(np.isfinite(arr)) or (name != "push_force" and np.any(arr < 0)):
                    raise ParameterError(f"BatchScenario {name}: must be finite" +
                                         ("" if name == "push_force" else " and >= 0"))
        _set(self, "noise_std", _per_run("noise_std", self.noise_std, n, (4,)))
        if not np.all(np.isfinite(self.noise_std)) or np.any(self.noise_std < 0):
            raise ParameterError("BatchScenario noise_std: must be finite and >= 0")
        for name in ("noise_seed", "delay_steps"):
            raw = np.asarray(getattr(self, name))
            if raw.dtype.kind not in "iu" or np.any(raw < 0):
                raise ParameterError(f"BatchScenario {name}: must be integers >= 0")
            if name == "delay_steps" and np.any(raw > MAX_DELAY_STEPS):
                raise ParameterError(f"BatchScenario delay_steps = {int(np.max(raw))}: must be integers in "
                                     f"[0, {MAX_DELAY_STEPS}] (segctrl.constants.MAX_DELAY_STEPS)")
            _set(self, name, _per_run(name, raw, n, dtype=np.int64))
        if self.speed_times is None:
            _set(self, "speed_times", np.array([0.0]))
        _set(self, "speed_times", np.asarray(self.speed_times, dtype=float).reshape(-1))
        m = self.speed_times.size
        if m == 0 or not np.all(np.isfinite(self.speed_times)) or np.any(self.speed_times < 0) \
                or np.any(np.diff(self.speed_times) < 0):
            raise ParameterError("BatchScenario speed_times: must be non-empty, finite, >= 0 and sorted")
        _set(self, "speed_values", _per_run("speed_values", self.speed_values, n, (m,)))
        if not np.all(np.isfinite(self.speed_values)):
            raise ParameterError("BatchScenario speed_values: must be finite")
        for name, constraint in LIMIT_CONSTRAINTS.items():
            v = getattr(self, name)
            if v is not None:
                arr = _per_run(name, v, n)
                given = arr[~np.isnan(arr)]  # NaN: the controller's own limit in that run
                if given.size:  # the range is an interval: its extremes decide
                    for extreme in (float(given.min()), float(given.max())):
                        constraint.check(f"limits.{name}", extreme, error=SettingError)
                _set(self, name, arr)
        if self.rider_lean is not None:
            _lean_on_grid(self.rider_lean, np.array([0.0, self.t_end]))
        if self.riders is not None:
            _set(self, "riders", tuple(self.riders))
            if len(self.riders) != n or not all(isinstance(r, RiderSettings) for r in self.riders):
                raise ParameterError(f"BatchScenario riders: expected {n} RiderSettings (one per run) or None")

    def __len__(self) -> int:
        return self.n

    # ----------------------------------------------------------------- building
    @classmethod
    def from_scenario(cls, scenario: Scenario, n: int = 1) -> BatchScenario:
        """``n`` copies of one scenario (same noise seed in every copy)."""
        return cls.from_scenarios([scenario] * int(n))

    @classmethod
    def from_scenarios(cls, scenarios: Sequence[Scenario]) -> BatchScenario:
        """Stack scenarios of equal ``t_end``, rider lean and speed-step times."""
        scenarios = list(scenarios)
        if not scenarios:
            raise ParameterError("from_scenarios: need at least one Scenario")
        first = scenarios[0]
        n = len(scenarios)
        sched = [speed_schedule(s.speed_command) for s in scenarios]
        times = np.unique(np.concatenate([t for t, _ in sched]))
        values = np.array([_sample_steps(t, v, times) for t, v in sched])
        n_push = max(len(s.pushes) for s in scenarios)
        pf, pd, pt = (np.zeros((n, n_push)) for _ in range(3))
        for i, s in enumerate(scenarios):
            if s.t_end != first.t_end:
                raise ParameterError(f"scenario {i}: t_end = {s.t_end} s differs from {first.t_end} s; "
                                     "a batch has one duration")
            if s.rider_lean is not first.rider_lean:
                raise ParameterError(f"scenario {i}: a batch has one rider_lean profile")
            if s.settle_band != first.settle_band:
                raise ParameterError(f"scenario {i}: a batch has one settle_band")
            if s.dither_hold != first.dither_hold:
                raise ParameterError(f"scenario {i}: a batch has one dither_hold")
            if (s.rider is None) != (first.rider is None):
                raise ParameterError(f"scenario {i}: a batch has a rider in every run or in none")
            for name in VERDICT_FIELDS:
                if getattr(s, name) != getattr(first, name):
                    raise ParameterError(f"scenario {i}: a batch has one {name}")
            for j, p in enumerate(s.pushes):
                pf[i, j], pd[i, j], pt[i, j] = p.force, p.duration, p.time
        lim_kw: dict[str, Any] = {}
        if any(s.limits is not None for s in scenarios):
            for name in LIMIT_NAMES:
                lim_kw[name] = np.array([_limit_value(s.limits, name) for s in scenarios])
        return cls(
            n=n, t_end=first.t_end,
            theta0=np.array([s.theta0 for s in scenarios]),
            x_dot0=np.array([s.x_dot0 for s in scenarios]),
            slope=np.array([s.slope for s in scenarios]),
            push_force=pf, push_duration=pd, push_time=pt,
            noise_std=np.array([s.noise_std for s in scenarios]),
            noise_seed=np.array([s.noise_seed for s in scenarios], dtype=np.int64),
            delay_steps=np.array([s.delay_steps for s in scenarios], dtype=np.int64),
            speed_times=times, speed_values=values, rider_lean=first.rider_lean,
            settle_band=first.settle_band, **lim_kw, **first.verdict_settings(),
            riders=None if first.rider is None else tuple(s.rider for s in scenarios if s.rider is not None),
            thrust_dither=np.array([s.thrust_dither for s in scenarios]), dither_hold=first.dither_hold,
        )

    def take(self, idx: slice | NDArray[np.int64]) -> BatchScenario:
        """The runs at ``idx`` (a slice or index array), as a new batch."""
        def sel(a: Any) -> Any:
            return None if a is None else a[idx]

        theta0 = self.theta0[idx]
        return BatchScenario(
            n=int(np.size(theta0)), t_end=self.t_end, theta0=theta0, x_dot0=sel(self.x_dot0),
            slope=sel(self.slope), push_force=self.push_force[idx], push_duration=self.push_duration[idx],
            push_time=self.push_time[idx], noise_std=self.noise_std[idx], noise_seed=self.noise_seed[idx],
            delay_steps=self.delay_steps[idx], speed_times=self.speed_times,
            speed_values=self.speed_values[idx], rider_lean=self.rider_lean,
            thrust_max=sel(self.thrust_max), beta_max=sel(self.beta_max),
            thrust_rate_max=sel(self.thrust_rate_max), beta_rate_max=sel(self.beta_rate_max),
            settle_band=self.settle_band, **self.verdict_settings(),
            riders=None if self.riders is None else tuple(np.asarray(self.riders, dtype=object)[idx]),
            thrust_dither=self.thrust_dither[idx], dither_hold=self.dither_hold,
        )

    def scenario(self, i: int) -> Scenario:
        """Run ``i`` as a single :class:`Scenario` (to re-run it alone)."""
        pushes = tuple(Push(float(f), float(d), float(t)) for f, d, t in
                       zip(self.push_force[i], self.push_duration[i], self.push_time[i], strict=True) if f != 0.0)
        steps = [(float(t), float(v)) for t, v in zip(self.speed_times, self.speed_values[i], strict=True)]
        over = {name: float(getattr(self, name)[i]) for name in LIMIT_NAMES
                if getattr(self, name) is not None and not np.isnan(getattr(self, name)[i])}
        limits = over or None
        return Scenario(t_end=self.t_end, theta0=float(self.theta0[i]), x_dot0=float(self.x_dot0[i]),
                        speed_command=steps, pushes=pushes, slope=float(self.slope[i]),
                        rider_lean=self.rider_lean, noise_std=tuple(self.noise_std[i]),
                        noise_seed=int(self.noise_seed[i]), delay_steps=int(self.delay_steps[i]),
                        limits=limits, settle_band=self.settle_band, **self.verdict_settings(),
                        rider=None if self.riders is None else self.riders[i],
                        thrust_dither=float(self.thrust_dither[i]), dither_hold=self.dither_hold)

    @property
    def commanded(self) -> NDArray[np.bool_]:
        """Per run (n,): whether the speed command is nonzero anywhere; with riders, whether the rider
        wishes (or starts from) a speed (:func:`segctrl.rider.wish.moves`): his wish is then followed."""
        if self.riders is not None:
            return np.array([moves(r) for r in self.riders], dtype=bool)
        return np.any(self.speed_values != 0.0, axis=1)

    def track_start(self, dt: float, n_steps: int) -> NDArray[np.int64]:
        """Per run (n,): the first sample counted in the speed-tracking error.

        The last change of the run's speed command (from 0 before the first step) plus
        ``tracking_settle_time``, in samples of ``dt`` (s); ``n_steps + 1`` (never) for a run
        without a speed command.
        """
        vals = np.concatenate((np.zeros((self.n, 1)), self.speed_values), axis=1)
        changed = np.diff(vals, axis=1) != 0.0
        last = np.where(changed.any(axis=1), self.speed_times[np.where(
            changed, np.arange(changed.shape[1]), -1).max(axis=1).clip(0)], 0.0)
        start = np.ceil((last + self.tracking_settle_time) / dt - 1e-9).astype(np.int64)
        return np.where(self.commanded, start, n_steps + 1)

    def last_disturbance(self, t: NDArray[np.float64]) -> NDArray[np.float64]:
        """Per run (n,): when its last disturbance is over (s).

        The initial state acts at 0; a rider's wish when it has done changing
        (:func:`segctrl.rider.wish.wish_end`); a push ends at ``time + duration``; a speed command
        changes at its step times (from 0 before the first); a push or step from ``t_end`` on
        never acts, and a push still on at ``t_end`` ends there; the rider's lean at the last
        sample of ``t`` (the controller's instants, s) where it differs from the sample before.
        A lean that keeps changing through the run puts the last disturbance at its end.
        """
        last = np.zeros(self.n)
        if self.push_force.size:  # a push from the end of the run on never acts
            acts = (self.push_force != 0.0) & (self.push_time < self.t_end)
            ends = np.where(acts, np.minimum(self.push_time + self.push_duration, self.t_end), 0.0)
            last = np.maximum(last, ends.max(axis=1))
        vals = np.concatenate((np.zeros((self.n, 1)), self.speed_values), axis=1)
        changed = (np.diff(vals, axis=1) != 0.0) & (self.speed_times < self.t_end)[None, :]
        if changed.any():
            last = np.maximum(last, np.where(changed, self.speed_times[None, :], 0.0).max(axis=1))
        if self.rider_lean is not None and t.size > 1:
            moved = np.flatnonzero(np.diff(self.lean_on_grid(t)) != 0.0)
            if moved.size:
                last = np.maximum(last, float(t[moved[-1] + 1]))
        if self.riders is not None:  # the rider's wish, until it has done changing
            last = np.maximum(last, np.minimum([wish_end(r) for r in self.riders], self.t_end))
        return last

    def settle_start(self, dt: float, n_steps: int, extra: NDArray[np.float64] | None = None) -> NDArray[np.int64]:
        """Per run (n,): the first sample of the settling window, the run's settling deadline.

        The last disturbance (:meth:`last_disturbance`, or ``extra`` (n,) s when later: a sensor
        fault) plus ``settle_time``, in samples of ``dt`` (s); beyond ``n_steps`` when the run ends
        before it.
        """
        t = np.arange(n_steps + 1) * dt
        last = self.last_disturbance(t)
        if extra is not None:
            last = np.maximum(last, extra)
        return np.ceil((last + self.settle_time) / dt - 1e-9).astype(np.int64)

    # ---------------------------------------------------------------- sampling
    def speed_on_grid(self, t: NDArray[np.float64]) -> NDArray[np.float64]:
        """Speed command at times t, shape (n, len(t)) (m/s)."""
        idx = np.searchsorted(self.speed_times, t + 1e-12, side="right") - 1
        vals = np.concatenate((np.zeros((self.n, 1)), self.speed_values), axis=1)
        return vals[:, idx + 1]

    def lean_on_grid(self, t: NDArray[np.float64]) -> NDArray[np.float64]:
        """Rider lean at times t, shape (len(t),) (rad); zeros without a profile."""
        out = _lean_on_grid(self.rider_lean, t)
        return np.zeros_like(t) if out is None else out

    def dither_on_grid(self, dt: float, n_steps: int) -> NDArray[np.float64] | None:
        """The thrust dither at the controller's samples, shape (n, n_steps + 1) (N); None when no run has one.

        Each run's ``+-thrust_dither``, its sign held for ``dither_hold`` (s) rounded to whole samples of
        ``dt`` (s), at least one (:func:`dither_signs`, keyed by the run's noise seed).
        """
        if not np.any(self.thrust_dither != 0.0):
            return None
        hold = max(1, round(self.dither_hold / dt))
        k = np.arange(n_steps + 1)
        signs = dither_signs(self.noise_seed, int(k[-1] // hold) + 1)
        return self.thrust_dither[:, None] * signs[:, k // hold]

    def limits_for(self, base: InputLimits) -> NDArray[np.float64]:
        """Per-run limits (n, 4): [thrust_max, beta_max, thrust_rate_max, beta_rate_max]."""
        out = np.empty((self.n, 4))
        for j, name in enumerate(LIMIT_NAMES):
            v = getattr(self, name)
            out[:, j] = getattr(base, name) if v is None else np.where(np.isnan(v), getattr(base, name), v)
        return out


def rider_scenario(scenario: Scenario, rider: RiderSettings, *, t_end: float | None = None) -> Scenario:
    """``scenario`` with ``rider`` in the loop.

    The run lasts ``t_end`` (s), by default the ride's (:func:`segctrl.rider.wish.ride_time`: the wish,
    then its tracking and the settling judged after it); a stop from speed starts at the rider's top
    speed (the scenario's ``x_dot0`` when it gives one). The speed command stays the scenario's (a
    vehicle's own command, 0 unless given: nobody sends one to a ridden transporter).
    """
    length = ride_time(rider, scenario.settle_time, scenario.settle_hold, scenario.tracking_settle_time) \
        if t_end is None else t_end
    x_dot0 = scenario.x_dot0 if scenario.x_dot0 != 0.0 else initial_speed(rider)
    return scenario.replace(rider=rider, t_end=length, x_dot0=x_dot0)
