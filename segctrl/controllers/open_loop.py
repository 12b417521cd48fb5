"""The report's open loop in the controller protocol: constant thrust F_T and lean beta.

The report (section 4) drives the transporter with a constant thrust and lean offset,
hand-tuned to F_T = 86.07374 N at beta = 0.1 rad, and shows that the rider tips:
the upright equilibrium is a saddle (eigenvalues +-3.4988 rad/s), so no constant input
holds it. :class:`OpenLoop` runs that setting through the same path as the feedback
controllers, so every comparison treats it alike. Its linear form has no state and
no feedback (Dc = 0), so its "closed-loop" poles are the open-loop plant's.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

import numpy as np

from segctrl.controllers.base import DiscreteLinearForm, InputLimits, LinearController
from segctrl.controllers.common import as_limits, check_declared, check_dt, check_number
from segctrl.validation import Interval

__all__ = ["REPORT_BETA", "REPORT_THRUST", "OpenLoop"]

#: The report's hand-tuned constant thrust (N) ...
REPORT_THRUST = 86.07374
#: ... at its constant lean offset (rad).
REPORT_BETA = 0.1


class OpenLoop(LinearController):
    """Constant input u = [thrust, beta], whatever the measurement.

    Parameters
    ----------
    plant : any, optional
        Ignored (accepted so that every controller is built the same way).
    thrust : float
        Constant F_T (N); default the report's 86.07374 N.
    beta : float
        Constant lean offset (rad); default the report's 0.1 rad.
    dt : float
        Sample time (s), default 0.01.
    limits : InputLimits or dict, optional
        Actuator limits; the constant input must lie within them.
    """

    name = "open_loop"
    speed_note = "a constant input, no feedback: it follows nothing"
    SETTINGS: ClassVar[dict[str, tuple[str, str]]] = {
        "thrust": ("number", "constant thrust F_T (N)"),
        "beta": ("number", "constant lean offset beta (rad)"),
    }
    #: Range or choices of each scalar setting, declared once (segctrl.validation): the Python
    #: check, the design file's and the studio's form derive from it.
    CONSTRAINTS: ClassVar[dict[str, Any]] = {
        "thrust": Interval(unit="N"),
        "beta": Interval(-math.pi / 2, math.pi / 2, closed="neither", unit="rad", low_text="-pi/2", high_text="pi/2"),
    }

    def __init__(self, plant: Any = None, *, thrust: float = REPORT_THRUST, beta: float = REPORT_BETA,
                 dt: float = 0.01, limits: InputLimits | dict[str, float] | None = None) -> None:
        self.plant = plant
        self.dt = check_dt(dt)
        self.limits = limits
        self.limits_ = as_limits(limits)
        self.thrust = check_number("thrust", check_declared(self, "thrust", thrust),
                                   minimum=-self.limits_.thrust_max, maximum=self.limits_.thrust_max)
        self.beta = check_number("beta", check_declared(self, "beta", beta),
                                 minimum=-self.limits_.beta_max, maximum=self.limits_.beta_max)
        self.form_ = DiscreteLinearForm(np.zeros((0, 0)), np.zeros((0, 5)), np.zeros((2, 0)), np.zeros((2, 5)),
                                        np.array([self.thrust, self.beta]), self.dt,
                                        meta={"controller": self.name})
        self.reset()

    def summary(self) -> dict[str, Any]:
        return {"controller": self.name, "dt": self.dt, "gains": {},
                "thrust": self.thrust, "beta": self.beta}
