"""The Python step a generated MPC is compared with in ``segctrl sil``: the same algorithm.

The C of :mod:`segctrl.export.c_qp` runs the algorithm of the linear MPC's default step
(``solver = "active_set"``: the LQR shortcut, the condensed QP by the compiled dual active-set
method, warm started from the last active set); the OSQP-based C (``--mpc-solver osqp``) runs
OSQP's; the nonlinear MPC's C is casadi's generated SQP (``sqpmethod``, or its RTI). Each is held
to the Python step of its own algorithm (:func:`python_counterpart`): a clone of the design's
controller with that solver, so a design whose step uses another solver by default
(the nonlinear MPC's compiled ``newton``) is still compared like with like.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike

__all__ = ["python_counterpart", "relative_input_diff"]


def python_counterpart(ctrl: Any, mpc_solver: str = "active_set") -> Any:
    """The Python step of the algorithm the generated C of ``ctrl`` runs.

    Parameters
    ----------
    ctrl : Controller
        The design's controller (not modified).
    mpc_solver : {"active_set", "osqp", "casadi"}
        The MPC's generated solver (``segctrl export --mpc-solver``).

    Returns
    -------
    Controller
        The linear MPC with ``solver = mpc_solver`` ("active_set" or "osqp"); the nonlinear MPC with
        ``"active_set"`` (its own SQP C) on the compiled SQP with the LQR fallback where it does not
        converge (``solver = "newton"``, ``fallback = "lqr"``: the C's decision), with any other
        value (casadi's generated SQP) on casadi's SQP where its step would take the compiled
        ``newton``; any other controller itself.
    """
    if ctrl.name == "mpc_linear":
        return ctrl if ctrl.settings.solver == mpc_solver else ctrl.clone(solver=mpc_solver)
    if ctrl.name == "mpc_nonlinear" and mpc_solver == "active_set":
        s = ctrl.settings
        return ctrl if (s.solver, s.fallback) == ("newton", "lqr") else ctrl.clone(solver="newton", fallback="lqr")
    if ctrl.name == "mpc_nonlinear" and ctrl.settings.solver == "newton":
        return ctrl.clone(solver="sqpmethod")
    return ctrl


def relative_input_diff(a: ArrayLike, b: ArrayLike) -> float:
    """max |a - b| / max(1, |b|) over the entries (inputs in N and rad: relative above 1, absolute below)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if a.size == 0:
        return 0.0
    return float(np.max(np.abs(a - b) / np.maximum(1.0, np.abs(b))))
