r"""The verdict of a closed-loop run: what counts as success, defined once.

A run is **ok** when all of these hold:

``upright``
    The rider did not tip (|theta| stayed below pi/2 for the whole run).
``runaway`` (must be False)
    The speed stayed within the transporter's top speed: the largest |x_dot| over the run
    (at the controller samples and at the end) is at most
    ``speed_max * (1 + speed_overshoot)``, and |x_dot| at the end is at most ``speed_max``.
``speed_tracking`` (only when a speed command is given, i.e. nonzero anywhere)
    The controller follows the command: the RMS of ``x_dot - r`` over the applied samples
    from the last change of the command plus ``tracking_settle_time`` to the end is at most
    ``tracking_tolerance``, and the controller declares that it tracks a speed command
    (:attr:`segctrl.controllers.base.Controller.tracks_speed`).

Saturation (``time_saturated``) is reported beside the verdict, not in it.

Defaults and their sources
--------------------------
``speed_max`` = 20 km/h = 5.556 m/s
    The top speed of this class of transporter: the Ninebot S Max and the Segway i2/x2
    (Segway-Ninebot product specifications) are limited to 20 km/h (12.5 mph).
``speed_overshoot`` = 0.15
    The report's own ride commands 5.5 m/s, 99 % of ``speed_max``; a good tracking
    controller overshoots a speed step by a few percent, so 15 % separates an overshoot
    from a runaway with margin.
``tracking_settle_time`` = 3 s
    A few closed-loop speed time constants of the tracking controllers (about 0.5-1 s);
    the transient after a command step is not held against the controller.
``tracking_tolerance`` = 0.5 m/s
    Below walking pace (1.4 m/s) and below the speed-sensing resolution a rider notices
    (about 10 % of a 5 m/s ride); a controller that ignores a 3 m/s command is 3 m/s off.

Failure names in ``failed``: ``"tipped"``, ``"runaway"``, ``"speed_tracking"``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from segctrl.constants import SPEED_MAX
from segctrl.validation import Interval

__all__ = ["FAILURES", "SPEED_MAX", "VERDICT_KEYS", "VerdictCriteria", "tracking_warning", "verdict",
           "verdict_arrays"]

#: Names of the criteria as listed in ``failed``.
FAILURES = ("tipped", "runaway", "speed_tracking")
#: Keys :func:`verdict` adds to a run's summary.
VERDICT_KEYS = ("upright", "runaway", "speed_tracking_rms", "ok", "failed", "warnings")


@dataclass(frozen=True)
class VerdictCriteria:
    """The verdict's thresholds (see the module docstring for the defaults' sources).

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
    """

    speed_max: float = SPEED_MAX
    speed_overshoot: float = 0.15
    tracking_settle_time: float = 3.0
    tracking_tolerance: float = 0.5

    def __post_init__(self) -> None:
        object.__setattr__(self, "speed_max", Interval(0.0, math.inf, closed="neither", unit="m/s").check(
            "speed_max", self.speed_max))
        object.__setattr__(self, "speed_overshoot", Interval(0.0, math.inf, unit="-").check(
            "speed_overshoot", self.speed_overshoot))
        object.__setattr__(self, "tracking_settle_time", Interval(0.0, math.inf, unit="s").check(
            "tracking_settle_time", self.tracking_settle_time))
        object.__setattr__(self, "tracking_tolerance", Interval(0.0, math.inf, closed="neither", unit="m/s").check(
            "tracking_tolerance", self.tracking_tolerance))

    @classmethod
    def of(cls, scenario: Any) -> VerdictCriteria:
        """The criteria of a Scenario or BatchScenario (its four fields of the same names)."""
        return cls(speed_max=scenario.speed_max, speed_overshoot=scenario.speed_overshoot,
                   tracking_settle_time=scenario.tracking_settle_time,
                   tracking_tolerance=scenario.tracking_tolerance)

    def to_dict(self) -> dict[str, float]:
        """JSON-ready thresholds."""
        return {"speed_max": self.speed_max, "speed_overshoot": self.speed_overshoot,
                "tracking_settle_time": self.tracking_settle_time, "tracking_tolerance": self.tracking_tolerance}


def tracking_warning(controller: str, note: str = "") -> str:
    """The one-line warning for a speed command given to a controller that cannot track one."""
    why = f" ({note})" if note else ""
    return (f"warning: controller {controller!r} does not follow a speed command{why}; the command is "
            "applied as asked, and the run fails speed_tracking")


def verdict_arrays(metrics: Mapping[str, Any], criteria: VerdictCriteria, commanded: Any,
                   tracks_speed: bool = True) -> dict[str, NDArray[np.bool_]]:
    """Per-run verdict arrays of a batch.

    Parameters
    ----------
    metrics : mapping
        ``tipped``, ``max_speed`` (m/s), ``final_speed`` (m/s) and ``speed_tracking_rms``
        (m/s, NaN when not evaluated), scalars or arrays of shape (n,).
    criteria : VerdictCriteria
    commanded : bool or ndarray of bool
        Whether each run has a speed command (nonzero anywhere).
    tracks_speed : bool
        Whether the controller follows a speed command.

    Returns
    -------
    dict of ndarray of bool
        ``upright``, ``runaway``, ``tracking_failed`` and ``ok``.
    """
    tipped = np.asarray(metrics["tipped"], dtype=float) > 0.5
    vmax = np.asarray(metrics["max_speed"], dtype=float)
    vend = np.abs(np.asarray(metrics["final_speed"], dtype=float))
    rms = np.asarray(metrics["speed_tracking_rms"], dtype=float)
    cmd = np.broadcast_to(np.asarray(commanded, dtype=bool), tipped.shape)
    runaway = ~(vmax <= criteria.speed_max * (1.0 + criteria.speed_overshoot)) | ~(vend <= criteria.speed_max)
    track_bad = cmd & ((not tracks_speed) | (rms > criteria.tracking_tolerance))
    upright = ~tipped
    return {"upright": upright, "runaway": runaway, "tracking_failed": track_bad,
            "ok": upright & ~runaway & ~track_bad}


def verdict(metrics: Mapping[str, Any], criteria: VerdictCriteria | None = None, *, commanded: bool,
            tracks_speed: bool = True, controller: str = "controller", note: str = "") -> dict[str, Any]:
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

    Returns
    -------
    dict
        ``upright`` (bool), ``runaway`` (bool), ``speed_tracking_rms`` (m/s or None without a
        command), ``ok`` (bool), ``failed`` (list of the failed criteria's names) and
        ``warnings`` (list of str).
    """
    criteria = criteria or VerdictCriteria()
    v = verdict_arrays(metrics, criteria, commanded, tracks_speed)
    rms = float(metrics["speed_tracking_rms"])
    failed = [name for name, bad in zip(FAILURES, (not v["upright"], v["runaway"], v["tracking_failed"]),
                                        strict=True) if bool(bad)]
    warnings: list[str] = []
    if commanded and not tracks_speed:
        warnings.append(tracking_warning(controller, note))
    if commanded and math.isnan(rms) and not bool(metrics["tipped"]):
        warnings.append(f"warning: the run ends before the speed command has settled (tracking_settle_time = "
                        f"{criteria.tracking_settle_time:g} s after its last change); speed tracking not evaluated")
    return {"upright": bool(v["upright"]), "runaway": bool(v["runaway"]),
            "speed_tracking_rms": (None if (not commanded or math.isnan(rms)) else rms),
            "ok": bool(v["ok"]), "failed": failed, "warnings": warnings}
