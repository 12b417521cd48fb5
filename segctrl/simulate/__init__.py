"""Simulation: the report's open-loop tipping runs and the closed-loop engine.

The names below resolve lazily (``from segctrl.simulate import simulate`` works): importing one
module of the package, say the plant-only open-loop simulator, does not import the closed-loop
engine and the controllers it runs.
"""

from __future__ import annotations

from segctrl._lazy import lazy_getattr as _lazy_getattr

__all__ = [
    "TIP_ANGLE",
    "BatchResult",
    "BatchScenario",
    "ClosedLoopResult",
    "OpenLoopResult",
    "Push",
    "Scenario",
    "TipEvent",
    "simulate",
    "simulate_batch",
    "simulate_open_loop",
]

_LAZY = {
    **dict.fromkeys(("BatchResult", "BatchScenario", "ClosedLoopResult", "Push", "Scenario", "simulate",
                     "simulate_batch"), "segctrl.simulate.closedloop"),
    **dict.fromkeys(("TIP_ANGLE", "OpenLoopResult", "TipEvent", "simulate_open_loop"), "segctrl.simulate.openloop"),
}

__getattr__ = _lazy_getattr(__name__, _LAZY)
