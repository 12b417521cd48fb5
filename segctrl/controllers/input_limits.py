"""The actuator limits: their declared ranges, :class:`InputLimits`, and :func:`as_limits`.

The lowest module of the controllers: the controller protocol (:mod:`segctrl.controllers.base`),
the shared checks (:mod:`segctrl.controllers.common`) and the design-file settings
(:mod:`segctrl.controllers.settings`) all read the limits from here.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from segctrl.validation import Interval, SettingError, check_known

__all__ = ["LIMIT_CONSTRAINTS", "InputLimits", "as_limits"]


#: The range of each actuator limit, declared once: :class:`InputLimits` checks itself against it, and
#: so every path that gives a limit (a controller's ``limits=`` in Python, a design's
#: ``[controller.limits]``, a scenario's override, the studio's form) accepts and refuses the same
#: values with the same message. The magnitude bounds must be finite (a real actuator has one, and
#: an MPC's constraints and its Bryson weights need it; give a large number for "practically
#: none"); a rate limit may be ``inf``, meaning none.
LIMIT_CONSTRAINTS: dict[str, Interval] = {
    "thrust_max": Interval(0.0, math.inf, closed="neither", unit="N"),
    "beta_max": Interval(0.0, math.pi / 2, closed="neither", unit="rad", high_text="pi/2"),
    "thrust_rate_max": Interval(0.0, math.inf, closed="neither", finite=False, unit="N/s"),
    "beta_rate_max": Interval(0.0, math.inf, closed="neither", finite=False, unit="rad/s"),
}


@dataclass(frozen=True)
class InputLimits:
    """Actuator limits applied after the controller (and seen by its anti-windup).

    Every field is checked on construction against :data:`LIMIT_CONSTRAINTS` (one rule for
    every controller and scenario): ``thrust_max`` finite and > 0, ``beta_max`` in (0, pi/2),
    the rate limits > 0 or ``inf`` (none). A bad value raises
    :class:`~segctrl.validation.SettingError` (a ControllerError and a ParameterError)
    ``limits.<field> = <value> <unit>: <what is allowed>``.

    Attributes
    ----------
    thrust_max : float
        |F_T| <= thrust_max (N); default 400 N.
    beta_max : float
        |beta| <= beta_max (rad). Default 0.35 rad (about 20 degrees): a rider leaning or a
        handlebar tilting further than that is no longer standing on the platform.
    thrust_rate_max : float
        |dF_T/dt| <= thrust_rate_max (N/s); inf for none.
    beta_rate_max : float
        |dbeta/dt| <= beta_rate_max (rad/s); inf for none.
    """

    thrust_max: float = 400.0
    beta_max: float = 0.35
    thrust_rate_max: float = float("inf")
    beta_rate_max: float = float("inf")

    def __post_init__(self) -> None:
        for name, constraint in LIMIT_CONSTRAINTS.items():
            value = constraint.check(f"limits.{name}", getattr(self, name), error=SettingError)
            object.__setattr__(self, name, value)

    @classmethod
    def from_mapping(cls, table: Any) -> InputLimits:
        """InputLimits from a mapping of some of its fields (the others at their defaults).

        Raises
        ------
        SettingError
            On an unknown key (with the closest valid one) or a value out of its range.
        """
        check_known(table, list(LIMIT_CONSTRAINTS), what="limit", error=SettingError)
        return cls(**dict(table))

    @property
    def upper(self) -> NDArray[np.float64]:
        """Upper bounds [F_T, beta]."""
        return np.array([self.thrust_max, self.beta_max])

    @property
    def rate(self) -> NDArray[np.float64]:
        """Rate bounds [dF_T/dt, dbeta/dt] (N/s, rad/s)."""
        return np.array([self.thrust_rate_max, self.beta_rate_max])


def as_limits(limits: Any) -> InputLimits:
    """InputLimits from an InputLimits, a mapping of its fields, or None (defaults).

    The values are checked by :class:`InputLimits` itself (its ``LIMIT_CONSTRAINTS``): the
    same rule and message for every controller, design file and scenario.
    """
    if limits is None:
        return InputLimits()
    if isinstance(limits, InputLimits):
        return limits
    if isinstance(limits, Mapping):
        return InputLimits.from_mapping(limits)
    raise SettingError(f"limits = {limits!r}: expected InputLimits or a table of "
                       "thrust_max, beta_max, thrust_rate_max, beta_rate_max")
