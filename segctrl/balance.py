"""What holds the rider balanced: the recovery band and the dynamic tilt bound.

The definitions a controller's design checks against (the MPCs refuse limits that cannot
hold a balanced rider) and the recovery study measures with (:mod:`segctrl.recovery`, whose
module docstring derives the bound, "The dynamic tilt bound").
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from segctrl.constants import TIP_ANGLE

__all__ = ["BALANCED_THETA_BAND", "controller_tilt_bound", "drives_beta", "tilt_bound"]

#: |theta| (rad) of a balanced rider (about 3 degrees: a rider standing that close to upright is
#: balanced, and well inside the region where the linear model holds); the default band of
#: :class:`segctrl.recovery.RecoveryCriterion`.
BALANCED_THETA_BAND = 0.05


def drives_beta(controller: Any) -> bool:
    """Whether the controller may move the lean beta (so the tilt bound adds beta_max).

    A linear controller drives beta when its beta output row (offset, state and input
    gains) is not zero; a stepped one when its summary's ``inputs`` name beta. Unknown:
    True (the looser bound is still an upper bound).
    """
    form = controller.linear_form()
    if form is not None:
        return bool(np.any(form.Cc[1] != 0) or np.any(form.Dc[1] != 0) or form.u0[1] != 0)
    try:
        inputs = controller.summary().get("inputs")
    except Exception:  # a controller without a summary: assume the looser bound
        return True
    return True if inputs is None else "beta" in str(inputs)


def tilt_bound(thrust_max: float, params: Any, beta_max: float = 0.0) -> float:
    """The dynamic tilt bound ``atan(F_max / (a1 g)) + beta_max`` (rad), at most pi/2.

    No tilt beyond it, from rest, can be recovered by any input with |F_T| <= F_max and
    |beta| <= beta_max (:mod:`segctrl.recovery` gives the argument).

    Parameters
    ----------
    thrust_max : float
        F_max (N); inf gives pi/2.
    params : TransporterParams
    beta_max : float
        |beta| bound (rad) of a controller that drives the lean; 0 for one that does not.
    """
    if not math.isfinite(thrust_max):
        return TIP_ANGLE
    return min(TIP_ANGLE, math.atan(float(thrust_max) / (float(params.a1) * float(params.gravity))) + float(beta_max))


def controller_tilt_bound(controller: Any, params: Any) -> float:
    """:func:`tilt_bound` at the controller's own limits (rad)."""
    lim = controller.limits_
    return tilt_bound(float(lim.thrust_max), params, float(lim.beta_max) if drives_beta(controller) else 0.0)
