"""The Python step the active-set C of the linear MPC is compared with in ``segctrl sil``.

The C of :mod:`segctrl.export.c_qp` runs the algorithm of the batched Monte Carlo path
(:class:`~segctrl.controllers.mpc_batch.BatchLinearMPC`: the LQR shortcut, the condensed QP by
the compiled dual active-set method, warm started from the last active set). Its Python
counterpart (:data:`ACTIVE_SET_REFERENCE`):

* ``"batch"`` (now): that policy on a single run, stepped one sample at a time
  (:class:`BatchStep`) -- the same algorithm, compiled by numba;
* ``"controller"``: the controller's own ``step`` with ``solver = "active_set"`` (a clone of the
  design's controller with that setting), once the controller has it.

Both are held to the C's answers to 1e-9 relative and the same fallback decisions; the design's
own Python step (OSQP) stays the reference of the speed-ups and of the tight solve.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from segctrl.controllers.mpc_batch import BatchLinearMPC

__all__ = ["ACTIVE_SET_REFERENCE", "BatchStep", "active_set_step", "relative_input_diff"]

#: Which Python step of the active-set algorithm the C is compared with: "batch" (the batch policy on one
#: run) or "controller" (the controller's step with ``solver = "active_set"``).
ACTIVE_SET_REFERENCE = "batch"


class BatchStep:
    """:class:`~segctrl.controllers.mpc_batch.BatchLinearMPC` on one run, with a controller's ``step``.

    Parameters
    ----------
    mpc : LinearMPC
        The designed controller (not modified).

    Attributes
    ----------
    fallbacks_ : int
        LQR fallbacks since the last :meth:`reset`.
    """

    def __init__(self, mpc: Any) -> None:
        self.policy = BatchLinearMPC(mpc)
        self.dt = float(mpc.dt)
        self.settings = mpc.settings
        self.name = str(mpc.name)
        self.policy.reset(1)

    @property
    def fallbacks_(self) -> int:
        return int(self.policy.fallbacks_)

    def reset(self) -> None:
        """A new run: no last input, no active set, the position reference at 0."""
        self.policy.reset(1)

    def set_rider_lean(self, lean: float) -> None:
        """Measured rider lean (rad) from this step on."""
        self.policy.set_rider_lean(lean)

    def step(self, y: ArrayLike, t: float, r: float = 0.0) -> NDArray[np.float64]:
        """[F_T (N), beta (rad)] for the measured state y (4,) and the speed command r (m/s) at time t (s)."""
        w = np.empty((1, 5))
        w[0, :4] = np.asarray(y, dtype=float).reshape(4)
        w[0, 4] = float(r)
        return np.asarray(self.policy.command(w, float(t))[0], dtype=float)


def active_set_step(mpc: Any) -> Any:
    """The Python step of the C's algorithm for the linear MPC ``mpc`` (:data:`ACTIVE_SET_REFERENCE`)."""
    if ACTIVE_SET_REFERENCE == "controller":
        return mpc.clone(solver="active_set")
    return BatchStep(mpc)


def relative_input_diff(a: ArrayLike, b: ArrayLike) -> float:
    """max |a - b| / max(1, |b|) over the entries (inputs in N and rad: relative above 1, absolute below)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if a.size == 0:
        return 0.0
    return float(np.max(np.abs(a - b) / np.maximum(1.0, np.abs(b))))
