"""Analysis of linear models: modes, controllability/observability, loops and margins.

Every result has a readable text form (``str(result)`` / ``.to_text()``) and a JSON form
(``.to_dict()``), and every function takes any linear model: a
:class:`~segctrl.linearization.LinearModel`, a python-control system, or a tuple
``(A, B[, C[, D]])``, so textbook cases can be checked with it.
"""

from __future__ import annotations

from segctrl.analysis._common import continuous_equivalent
from segctrl.analysis.assertions import StabilityAssertionError, assert_stable
from segctrl.analysis.ctrb_obsv import (
    ControllabilityResult,
    ObservabilityResult,
    controllability,
    observability,
)
from segctrl.analysis.eigen import ModesResult, damping, modes
from segctrl.analysis.gang import GangOfFourResult, gang_of_four, loop_gang_of_four
from segctrl.analysis.loops import PolesResult, closed_loop_poles, input_loop, output_loop, state_feedback_loop
from segctrl.analysis.margins import BODE_GRID_POINTS, MarginsResult, bode_grid, frequency_response, loop_margins
from segctrl.analysis.sensitivity import SensitivityLaw, derive_law, sensitivity_check, sensitivity_law
from segctrl.analysis.transfer import TransferResult, transfer_function, transporter_transfers
from segctrl.analysis.tuning import ThrustTuning, tune_thrust

__all__ = [
    "BODE_GRID_POINTS",
    "ControllabilityResult",
    "GangOfFourResult",
    "MarginsResult",
    "ModesResult",
    "ObservabilityResult",
    "PolesResult",
    "SensitivityLaw",
    "StabilityAssertionError",
    "ThrustTuning",
    "TransferResult",
    "assert_stable",
    "bode_grid",
    "closed_loop_poles",
    "continuous_equivalent",
    "controllability",
    "damping",
    "derive_law",
    "frequency_response",
    "gang_of_four",
    "input_loop",
    "loop_gang_of_four",
    "loop_margins",
    "modes",
    "observability",
    "output_loop",
    "sensitivity_check",
    "sensitivity_law",
    "state_feedback_loop",
    "transfer_function",
    "transporter_transfers",
    "tune_thrust",
]
