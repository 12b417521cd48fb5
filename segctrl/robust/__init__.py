"""Worst case over the parameter box, with guarantees: uncertain parameters and robust margins.

``segctrl.robust`` answers "stable, and with what margin, for *every* parameter point in the
box?" with two bounds: a guaranteed one (a structured-singular-value upper bound from D-G
scalings, certified over the whole frequency axis, :mod:`segctrl.robust.mu`) and an achieved
one (a worst-case search whose points are checked by sampling, :mod:`segctrl.robust.search`).
(:mod:`segctrl.robustness` is the sampled Monte Carlo.)

- :func:`ureal` -- an uncertain real parameter; ``+ - * /`` and integer ``**`` give exact LFTs;
- :func:`uss` -- an uncertain state-space system; ``.sample(values)``, ``.nominal()``;
- :func:`robstab` -- robust stability margin of a closed loop (``lower``, ``upper``,
  ``critical_frequency``, ``destabilizing``, ``gap``);
- :func:`wcdiskmargin` -- worst-case disk margin of a loop broken at the plant input.

The LMIs need the Clarabel solver: ``pip install 'segctrl[robust]'``.
"""

from __future__ import annotations

from segctrl.robust.stability import RobustStability, robstab
from segctrl.robust.system import UncertainSystem, uss
from segctrl.robust.uncertain import UncertainExpression, UncertainParameter, ureal
from segctrl.robust.wcdisk import WorstCaseDiskMargin, wcdiskmargin

__all__ = [
    "RobustStability",
    "UncertainExpression",
    "UncertainParameter",
    "UncertainSystem",
    "WorstCaseDiskMargin",
    "robstab",
    "ureal",
    "uss",
    "wcdiskmargin",
]
