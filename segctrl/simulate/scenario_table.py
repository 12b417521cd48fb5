"""The ``[scenario]`` table of a design file -> :class:`~segctrl.simulate.scenario.Scenario`.

::

    [scenario]
    t_end = 30.0                     # s
    theta0 = 0.1                     # rad
    x_dot0 = 0.0                     # m/s
    speed_command = [[0, 0], [5, 3.0], [15, 5.5]]   # (time s, m/s) steps, or one number
    pushes = [{force = 150, duration = 0.2, time = 10}]   # N, s, s (or [[150, 0.2, 10]])
    slope = 0.0                      # rad, uphill positive
    rider_lean = {times = [0, 5, 6], beta = [0, 0, 0.05]}  # rad, added to beta
    noise_std = [0.0, 0.01, 0.002, 0.01]   # m, m/s, rad, rad/s
    noise_seed = 1
    delay_steps = 0                  # controller samples
    thrust_max = 400.0               # N      (actuator-limit overrides, optional; the rules of InputLimits)
    beta_max = 0.35                  # rad
    thrust_rate_max = 4000.0         # N/s
    beta_rate_max = 1.0              # rad/s
    settle_band = 0.01               # rad
    speed_max = 5.556                # m/s   (the verdict: top speed, default 20 km/h)
    speed_overshoot = 0.15           # -     (allowed overshoot of speed_max during the run)
    tracking_settle_time = 3.0       # s     (after the last command change)
    tracking_tolerance = 0.5         # m/s   (RMS speed-tracking error)
    settle_time = 5.0                # s     (after the last disturbance: pitch and thrust settled)
    settle_hold = 1.0                # s     (least run after that deadline for settling to be judged)
    settle_theta_band = 0.035        # rad   (pitch band about its steady value)
    settle_thrust_band = 100.0       # N     (thrust band about the steady thrust)
    runaway_hold = 1.0               # s     (end window of the runaway's speed growth)
    runaway_accel = 0.2              # m/s^2 (largest speed growth over it)
    thrust_dither = 20.0             # N     (pseudo-random binary thrust dither, 0 to 50 N; default 0)
    dither_hold = 0.1                # s     (hold of each dither level)
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from segctrl.design import DesignContext, check_keys, get_number
from segctrl.errors import ParameterError
from segctrl.simulate.scenario import LIMIT_NAMES, SCENARIO_CONSTRAINTS, Push, Scenario

__all__ = ["SCENARIO_KEYS", "parse_scenario_table"]

SCENARIO_KEYS: tuple[str, ...] = (
    "t_end", "theta0", "x_dot0", "speed_command", "pushes", "slope", "rider_lean", "noise_std",
    "noise_seed", "delay_steps", *LIMIT_NAMES, "settle_band",
    "speed_max", "speed_overshoot", "tracking_settle_time", "tracking_tolerance",
    "settle_time", "settle_hold", "settle_theta_band", "settle_thrust_band", "runaway_hold", "runaway_accel",
    "thrust_dither", "dither_hold",
)


def _pushes(value: Any, ctx: DesignContext) -> tuple[Push, ...]:
    if not isinstance(value, list):
        raise ctx.error("pushes", "expected a list of {force, duration, time} tables or [force, duration, time]")
    out = []
    for i, item in enumerate(value):
        if isinstance(item, dict):
            check_keys(item, ("force", "duration", "time"), DesignContext(ctx.source, f"{ctx.table}.pushes[{i}]"))
            missing = {"force", "duration", "time"} - set(item)
            if missing:
                raise ctx.error("pushes", f"push {i} lacks {', '.join(sorted(missing))}")
            args = (item["force"], item["duration"], item["time"])
        elif isinstance(item, list) and len(item) == 3:
            args = tuple(item)
        else:
            raise ctx.error("pushes", f"push {i} = {item!r}: expected {{force, duration, time}} or a 3-list")
        try:
            out.append(Push(*args))
        except ParameterError as exc:
            raise ctx.error("pushes", f"push {i}: {exc}") from None
    return tuple(out)


def parse_scenario_table(table: Mapping[str, Any], ctx: DesignContext) -> Scenario:
    """Parse a ``[scenario]`` table (see the module docstring); errors name file and key."""
    check_keys(table, SCENARIO_KEYS, ctx)
    kw: dict[str, Any] = {}
    # values are checked once, by Scenario (its SCENARIO_CONSTRAINTS, the limits' own declarations);
    # a bad one is reported after the file and table with the Python message
    for key in ("speed_max", "tracking_tolerance"):
        v = get_number(table, key, ctx, minimum=0.0, strict=True)
        if v is not None:
            kw[key] = v
    for key in ("speed_overshoot", "tracking_settle_time", "settle_time", "settle_hold", "settle_theta_band",
                "settle_thrust_band", "runaway_hold", "runaway_accel"):
        v = get_number(table, key, ctx, minimum=0.0)
        if v is not None:
            kw[key] = v
    kw.update({key: table[key] for key in SCENARIO_CONSTRAINTS if key in table})
    if "speed_command" in table:
        sc = table["speed_command"]
        kw["speed_command"] = sc if isinstance(sc, (int, float)) and not isinstance(sc, bool) else \
            [tuple(p) if isinstance(p, list) else p for p in sc] if isinstance(sc, list) else sc
    if "pushes" in table:
        kw["pushes"] = _pushes(table["pushes"], ctx)
    if "noise_std" in table:
        kw["noise_std"] = table["noise_std"]
    if "rider_lean" in table:
        lean = table["rider_lean"]
        if not isinstance(lean, dict) or set(lean) != {"times", "beta"}:
            raise ctx.error("rider_lean", "expected a table {times = [s...], beta = [rad...]}")
        kw["rider_lean"] = (lean["times"], lean["beta"])
    limits = {key: table[key] for key in LIMIT_NAMES if key in table}
    if limits:
        kw["limits"] = limits
    try:
        return Scenario(**kw)
    except ParameterError as exc:
        raise ctx.error(None, str(exc)) from None
