r"""The verdict of a closed-loop run: what counts as success, defined once.

A run is **ok** when all of these hold:

``upright`` (``"tipped"`` when it fails)
    The rider did not tip (|theta| stayed below pi/2 for the whole run).
``overspeed`` (must be False)
    The speed stayed within the top-speed envelope: the largest |x_dot| over the run (at the
    controller samples and at the end) is at most ``speed_max * (1 + speed_overshoot)``. A run
    that exceeds it and comes back (not a runaway) fails ``"overspeed"``.
``runaway`` (must be False)
    The speed came back: |x_dot| at the end is at most ``speed_max``, and it is not still growing
    (growing: |x_dot| grew faster than ``runaway_accel`` over the last ``runaway_hold`` s and is at
    its largest of the run at the end; a speed that swings, as in a limit cycle, is not growing).
    A runaway is not also listed as an overspeed: ``"runaway"`` says the speed did not come back.
``speed_tracking`` (only when a speed command is given, i.e. nonzero anywhere)
    The controller follows the command: the RMS of ``x_dot - r`` over the applied samples
    from the last change of the command plus ``tracking_settle_time`` to the end is at most
    ``tracking_tolerance``, and the controller declares that it tracks a speed command
    (:attr:`segctrl.controllers.base.Controller.tracks_speed`).
``settled`` (``"not_settled"`` when it fails)
    After the last disturbance (the initial state at t = 0, the end of the last push, the last
    step of the speed command, the last change of the rider's lean, a sensor fault) the pitch and
    the thrust settle: from that time plus ``settle_time`` to the end, theta stays within
    ``+-settle_theta_band`` and F_T within ``+-settle_thrust_band`` of a steady value (half their
    peak-to-peak over that window, ``settle_theta_amplitude`` and ``settle_thrust_amplitude``, are at
    most the bands). The steady value is the run's own: the thrust that holds it on a slope, at
    speed or under a leaning rider, not zero. A sustained oscillation (a limit cycle) fails even
    when it never tips. A run that ends less than ``settle_hold`` after its settling deadline is
    **not judged**: it passes with a warning (and is counted apart, ``settle_unjudged``), never
    silently. A tipped run is not judged either (it already failed).
``stable loop`` (``"unstable_loop"`` when it fails)
    Where the controller offers a linear form (:meth:`segctrl.controllers.base.Controller.linear_form`),
    the linearized closed loop on the simulated plant, with the run's measurement delay, has all its
    poles inside the unit circle (``loop_spectral_radius`` <= 1 + 1e-9): a loop known to be
    unstable is never ok because nothing happened to excite it.

Saturation (``time_saturated``) is reported beside the verdict, not in it.

Defaults and their sources
--------------------------
``speed_max`` = 20 km/h = 5.556 m/s
    The top speed of this class of transporter: the Ninebot S Max and the Segway i2/x2
    (Segway-Ninebot product specifications) are limited to 20 km/h (12.5 mph).
``speed_overshoot`` = 0.15
    The report's own ride commands 5.5 m/s, 99 % of ``speed_max``; a good tracking
    controller overshoots a speed step by a few percent, so 15 % separates a small overshoot
    from an overspeed with margin.
``runaway_hold`` = 1 s, ``runaway_accel`` = 0.2 m/s^2
    The recovery criterion's (:mod:`segctrl.recovery`, ``hold`` and ``accel_max``): a speed that
    still grows by more than 0.2 m/s per second at the end has not come back.
``tracking_settle_time`` = 3 s
    A few closed-loop speed time constants of the tracking controllers (about 0.5-1 s);
    the transient after a command step is not held against the controller.
``tracking_tolerance`` = 0.5 m/s
    Below walking pace (1.4 m/s) and below the speed-sensing resolution a rider notices
    (about 10 % of a 5 m/s ride); a controller that ignores a 3 m/s command is 3 m/s off.
``settle_time`` = 5 s
    The slowest shipped design's recovery from the report's 0.2 rad tilt, with a second of
    margin: the complementary-filter design (designs/complementary.toml) on its sensors swings to
    -0.18 rad and back and is within both bands from 3.9 s on (measured; the LQR within 1 s).
``settle_hold`` = 1 s
    At least one period of the limit cycles the criterion is there to catch: the shipped LQR
    with 12 and 13 samples of measurement delay oscillates with periods of 0.73 s and 0.87 s.
``settle_theta_band`` = 0.035 rad (2 degrees)
    Half the pitch amplitude of the mildest of those limit cycles (+-0.070 rad at 12 samples,
    +-0.099 rad at 13), and above what the shipped designs leave: +-0.005 rad of sensor-driven
    motion at rest on the complementary filter, +-0.028 rad of its slow tail after the tilt.
``settle_thrust_band`` = 100 N
    A quarter of the shipped 400 N thrust limit: above the thrust jitter the shipped designs'
    sensors cause at rest (+-51 N on the complementary filter, +-7 N on the Kalman filter) and
    far below the +-400 N of the 12-sample limit cycle.

Failure names in ``failed``: ``"tipped"``, ``"overspeed"``, ``"runaway"``, ``"speed_tracking"``,
``"not_settled"``, ``"unstable_loop"``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from segctrl.constants import MAX_SPEED, SPEED_MAX
from segctrl.validation import Interval

__all__ = ["FAILURES", "FAILURE_WORDS", "RUNAWAY_ACCEL", "RUNAWAY_HOLD", "SETTLE_HOLD", "SETTLE_THETA_BAND",
           "SETTLE_THRUST_BAND", "SETTLE_TIME", "SPEED_MAX", "UNSTABLE_RADIUS", "VERDICT_CONSTRAINTS", "VERDICT_FIELDS",
           "VERDICT_KEYS", "VerdictCriteria", "VerdictSettings",
           "failure_words", "settle_warning", "tracking_warning", "verdict", "verdict_arrays"]

#: Names of the criteria as listed in ``failed``.
FAILURES = ("tipped", "overspeed", "runaway", "speed_tracking", "not_settled", "unstable_loop")
#: Each failure in words, for the report's sentences (:func:`failure_words`).
FAILURE_WORDS: dict[str, str] = {
    "tipped": "tipped",
    "overspeed": "overspeed (past the top speed + 15 %, then back)",
    "runaway": "runaway (the speed does not come back)",
    "speed_tracking": "speed_tracking (does not follow the command)",
    "not_settled": "not_settled (still oscillating 5 s after the last disturbance)",
    "unstable_loop": "unstable_loop (a closed-loop pole outside the unit circle)",
}
#: Keys :func:`verdict` adds to a run's summary.
VERDICT_KEYS = ("upright", "overspeed", "runaway", "speed_tracking_rms", "settled", "ok", "failed", "warnings")

#: Defaults of the settling and runaway criteria (their sources: the module docstring).
SETTLE_TIME, SETTLE_HOLD, SETTLE_THETA_BAND, SETTLE_THRUST_BAND = 5.0, 1.0, 0.035, 100.0
RUNAWAY_HOLD, RUNAWAY_ACCEL = 1.0, 0.2
#: A linearized loop with a pole beyond this |z| is unstable (1 plus rounding: a pole on the unit
#: circle, such as an unregulated position, is not).
UNSTABLE_RADIUS = 1.0 + 1e-9

#: Each default's source, in a line (the JSON's ``criteria.sources``).
SOURCES: dict[str, str] = {
    "speed_max": "20 km/h, the top speed of the Ninebot S Max and Segway i2/x2 (product specifications)",
    "speed_overshoot": "15 % above speed_max: a tracking controller's few-percent overshoot with margin",
    "runaway_hold": "the recovery criterion's hold (segctrl.recovery)",
    "runaway_accel": "the recovery criterion's accel_max (segctrl.recovery)",
    "tracking_settle_time": "a few closed-loop speed time constants (0.5-1 s) of the tracking controllers",
    "tracking_tolerance": "below walking pace and about 10 % of a 5 m/s ride",
    "settle_time": "the slowest shipped design's recovery from the report's 0.2 rad tilt (complementary filter: "
                   "within the bands from 3.9 s) plus 1 s",
    "settle_hold": "one period of the limit cycles to catch (shipped LQR, 12-13 samples of delay: 0.73-0.87 s)",
    "settle_theta_band": "half the +-0.070 rad limit cycle of the shipped LQR at 12 samples of delay; above the "
                         "shipped designs' residual (complementary filter: +-0.028 rad)",
    "settle_thrust_band": "a quarter of the 400 N thrust limit: above the shipped sensors' thrust jitter at rest "
                          "(+-51 N) and below the +-400 N limit cycle",
}


@dataclass(frozen=True, kw_only=True)
class VerdictSettings:
    """The verdict's settings, declared once (the defaults' sources: the module docstring).

    :class:`VerdictCriteria`, :class:`segctrl.simulate.scenario.Scenario` and
    :class:`segctrl.simulate.scenario.BatchScenario` carry them by inheritance: keyword-only
    fields, validated here for all three.

    Attributes
    ----------
    speed_max : float
        Top speed (m/s), > 0; default 20 km/h = 5.556 m/s.
    speed_overshoot : float
        Allowed overshoot of ``speed_max`` during the run (fraction), >= 0; default 0.15.
    tracking_settle_time : float
        Time after the last change of the speed command before tracking counts (s), >= 0;
        default 3 s.
    tracking_tolerance : float
        Largest RMS tracking error (m/s), > 0; default 0.5 m/s.
    settle_time : float
        Time after the last disturbance by which pitch and thrust must be in their bands (s), >= 0;
        default 5 s.
    settle_hold : float
        Least time the run must go on after that deadline for settling to be judged (s), > 0;
        default 1 s.
    settle_theta_band : float
        Half-width of the pitch band about its steady value (rad), > 0; default 0.035 rad.
    settle_thrust_band : float
        Half-width of the thrust band about the steady thrust (N), > 0; default 100 N.
    runaway_hold : float
        The end window over which a growing speed is a runaway (s), > 0; default 1 s.
    runaway_accel : float
        The largest growth of |x_dot| over that window (m/s^2), >= 0; default 0.2 m/s^2.
    """

    speed_max: float = SPEED_MAX
    speed_overshoot: float = 0.15
    tracking_settle_time: float = 3.0
    tracking_tolerance: float = 0.5
    settle_time: float = SETTLE_TIME
    settle_hold: float = SETTLE_HOLD
    settle_theta_band: float = SETTLE_THETA_BAND
    settle_thrust_band: float = SETTLE_THRUST_BAND
    runaway_hold: float = RUNAWAY_HOLD
    runaway_accel: float = RUNAWAY_ACCEL

    def __post_init__(self) -> None:
        for name, interval in VERDICT_CONSTRAINTS.items():
            object.__setattr__(self, name, interval.check(name, getattr(self, name)))

    def verdict_settings(self) -> dict[str, float]:
        """The verdict settings, by name (the fields of :class:`VerdictSettings`)."""
        return {name: getattr(self, name) for name in VERDICT_FIELDS}


@dataclass(frozen=True, kw_only=True)
class VerdictCriteria(VerdictSettings):
    """The verdict's thresholds: the settings of :class:`VerdictSettings`, on their own.

    A run's criteria are those of its Scenario (:meth:`of`); see :class:`VerdictSettings` for the
    attributes and the module docstring for the defaults' sources.
    """

    @classmethod
    def of(cls, scenario: Any) -> VerdictCriteria:
        """The criteria of a Scenario or BatchScenario (its verdict settings)."""
        return cls(**scenario.verdict_settings())

    def to_dict(self, sources: bool = False) -> dict[str, Any]:
        """JSON-ready thresholds; with ``sources``, also ``"sources"`` (each default's, in a line),
        ``"settling"`` and ``"unstable_loop"`` (the criteria in words)."""
        out: dict[str, Any] = self.verdict_settings()
        if sources:
            out["sources"] = dict(SOURCES)
            out["settling"] = self.settling_words()
            out["unstable_loop"] = (f"the linearized closed loop (with the run's delay) has a pole with |z| > "
                                    f"{UNSTABLE_RADIUS:.9f}; evaluated where the controller has a linear form")
        return out

    def settling_words(self) -> str:
        """The settling criterion in one sentence."""
        return (f"from {self.settle_time:g} s after the last disturbance (initial state, push, speed-command step, "
                f"rider lean, sensor fault) to the end, theta within +-{self.settle_theta_band:g} rad and F_T within "
                f"+-{self.settle_thrust_band:g} N of their steady values; judged when the run goes on at least "
                f"{self.settle_hold:g} s past that deadline")




#: The range of each verdict setting, declared once (checked by :class:`VerdictSettings`). A top speed
#: beyond any speed an input may ask for (MAX_SPEED, 180 km/h) judges nothing.
VERDICT_CONSTRAINTS: dict[str, Interval] = {
    "speed_max": Interval(0.0, MAX_SPEED, closed="right", unit="m/s"),
    "speed_overshoot": Interval(0.0, math.inf, unit="-"),
    "tracking_settle_time": Interval(0.0, math.inf, unit="s"),
    "tracking_tolerance": Interval(0.0, math.inf, closed="neither", unit="m/s"),
    "settle_time": Interval(0.0, math.inf, unit="s"),
    "settle_hold": Interval(0.0, math.inf, closed="neither", unit="s"),
    "settle_theta_band": Interval(0.0, math.inf, closed="neither", unit="rad"),
    "settle_thrust_band": Interval(0.0, math.inf, closed="neither", unit="N"),
    "runaway_hold": Interval(0.0, math.inf, closed="neither", unit="s"),
    "runaway_accel": Interval(0.0, math.inf, unit="m/s^2"),
}
#: The names of the verdict settings, in their order.
VERDICT_FIELDS: tuple[str, ...] = tuple(VERDICT_CONSTRAINTS)


def tracking_warning(controller: str, note: str = "") -> str:
    """The one-line warning for a speed command given to a controller that cannot track one."""
    why = f" ({note})" if note else ""
    return (f"warning: controller {controller!r} does not follow a speed command{why}; the command is "
            "applied as asked, and the run fails speed_tracking")


def failure_words(failed: list[str] | tuple[str, ...]) -> str:
    """The failed criteria in words (:data:`FAILURE_WORDS`), comma-separated: says whether a speed beyond the
    envelope came back (overspeed) or not (runaway)."""
    return ", ".join(FAILURE_WORDS.get(name, name) for name in failed)


def settle_warning(criteria: VerdictCriteria) -> str:
    """The one-line warning for a run too short to judge settling."""
    return (f"warning: the run ends less than {criteria.settle_hold:g} s after its settling deadline (settle_time = "
            f"{criteria.settle_time:g} s after its last disturbance); settling not judged (runs that settle and runs "
            "that oscillate for ever look alike here: lengthen the run)")


def _metric(metrics: Mapping[str, Any], name: str, shape: tuple[int, ...]) -> NDArray[np.float64]:
    """A metric as a float array of ``shape``; NaN (not evaluated) where the metrics lack it."""
    if name not in metrics:
        return np.full(shape, np.nan)
    return np.broadcast_to(np.asarray(metrics[name], dtype=float), shape)


def verdict_arrays(metrics: Mapping[str, Any], criteria: VerdictCriteria, commanded: Any,
                   tracks_speed: bool = True) -> dict[str, NDArray[np.bool_]]:
    """Per-run verdict arrays of a batch.

    Parameters
    ----------
    metrics : mapping
        ``tipped``, ``max_speed`` (m/s), ``final_speed`` (m/s) and ``speed_tracking_rms``
        (m/s, NaN when not evaluated), and where evaluated ``speed_growth`` (m/s^2),
        ``settle_theta_amplitude`` (rad), ``settle_thrust_amplitude`` (N), ``settle_window`` (s)
        and ``loop_spectral_radius`` (-) (missing or NaN: not evaluated); scalars or arrays of
        shape (n,).
    criteria : VerdictCriteria
    commanded : bool or ndarray of bool
        Whether each run has a speed command (nonzero anywhere).
    tracks_speed : bool
        Whether the controller follows a speed command.

    Returns
    -------
    dict of ndarray of bool
        ``upright``, ``overspeed``, ``runaway``, ``tracking_failed``, ``not_settled``,
        ``settle_unjudged`` (upright runs too short to judge settling: ok, with a warning),
        ``unstable_loop`` and ``ok``.
    """
    tipped = np.asarray(metrics["tipped"], dtype=float) > 0.5
    shape = tipped.shape
    vmax = np.asarray(metrics["max_speed"], dtype=float)
    vend = np.abs(np.asarray(metrics["final_speed"], dtype=float))
    rms = np.asarray(metrics["speed_tracking_rms"], dtype=float)
    growth = _metric(metrics, "speed_growth", shape)
    cmd = np.broadcast_to(np.asarray(commanded, dtype=bool), shape)
    # still growing: faster than runaway_accel over the last runaway_hold, and at its largest of the run at the
    # end (a speed that oscillates, as in a limit cycle, is not running away)
    runaway = ~(vend <= criteria.speed_max) | ((growth > criteria.runaway_accel) & (vend >= vmax))
    overspeed = ~(vmax <= criteria.speed_max * (1.0 + criteria.speed_overshoot)) & ~runaway
    track_bad = cmd & ((not tracks_speed) | (rms > criteria.tracking_tolerance))
    upright = ~tipped
    amp_th = _metric(metrics, "settle_theta_amplitude", shape)
    amp_f = _metric(metrics, "settle_thrust_amplitude", shape)
    window = _metric(metrics, "settle_window", shape)
    judged = upright & (window >= criteria.settle_hold - 1e-9) & np.isfinite(amp_th) & np.isfinite(amp_f)
    not_settled = judged & ((amp_th > criteria.settle_theta_band) | (amp_f > criteria.settle_thrust_band))
    unstable = _metric(metrics, "loop_spectral_radius", shape) > UNSTABLE_RADIUS
    return {"upright": upright, "overspeed": overspeed, "runaway": runaway, "tracking_failed": track_bad,
            "not_settled": not_settled, "settle_unjudged": upright & ~judged, "unstable_loop": unstable,
            "ok": upright & ~overspeed & ~runaway & ~track_bad & ~not_settled & ~unstable}


def verdict(metrics: Mapping[str, Any], criteria: VerdictCriteria | None = None, *, commanded: bool,
            tracks_speed: bool = True, controller: str = "controller", note: str = "",
            wished: bool = False) -> dict[str, Any]:
    """The verdict of one run, JSON-ready.

    Parameters
    ----------
    metrics : mapping
        One run's metrics (see :func:`verdict_arrays`).
    criteria : VerdictCriteria, optional
        Default thresholds if omitted.
    commanded : bool
        Whether the run has a speed command.
    tracks_speed : bool
        Whether the controller follows a speed command.
    controller : str
        Name for the warning.
    note : str
        The controller's one-line reason (``speed_note``), for the warning.
    wished : bool
        The speed to follow is a rider's wish (:mod:`segctrl.rider`), not a command: the warnings say so.

    Returns
    -------
    dict
        ``upright`` (bool), ``overspeed`` (bool: beyond the top-speed envelope, and back),
        ``runaway`` (bool: the speed did not come back), ``speed_tracking_rms`` (m/s or None
        without a command), ``settled`` (bool, None when not judged), ``ok`` (bool), ``failed``
        (list of the failed criteria's names, :data:`FAILURES`) and ``warnings`` (list of str).
    """
    criteria = criteria or VerdictCriteria()
    v = verdict_arrays(metrics, criteria, commanded, tracks_speed)
    rms = float(metrics["speed_tracking_rms"])
    failed = [name for name, bad in zip(FAILURES, (not v["upright"], v["overspeed"], v["runaway"],
                                                   v["tracking_failed"], v["not_settled"], v["unstable_loop"]),
                                        strict=True) if bool(bad)]
    warnings: list[str] = []
    if commanded and not tracks_speed:
        warnings.append(tracking_warning(controller, note))
    if commanded and math.isnan(rms) and not bool(metrics["tipped"]):
        what = "the rider's wish has been steady" if wished else "the speed command has settled"
        warnings.append(f"warning: the run ends before {what} (tracking_settle_time = "
                        f"{criteria.tracking_settle_time:g} s after its last change); speed tracking not evaluated")
    if bool(v["settle_unjudged"]):
        warnings.append(settle_warning(criteria))
    settled = None if (bool(v["settle_unjudged"]) or not bool(v["upright"])) else not bool(v["not_settled"])
    return {"upright": bool(v["upright"]), "overspeed": bool(v["overspeed"]), "runaway": bool(v["runaway"]),
            "speed_tracking_rms": (None if (not commanded or math.isnan(rms)) else rms), "settled": settled,
            "ok": bool(v["ok"]), "failed": failed, "warnings": warnings}
