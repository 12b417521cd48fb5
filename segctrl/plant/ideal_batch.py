"""The ideal plant's batch form with its constants precomputed: what the engine integrates.

:class:`IdealBatchRHS` is :meth:`IdealPlant.kernel_form <segctrl.plant.ideal.IdealPlant.kernel_form>`:
the equations of :func:`segctrl.plant.equations.ideal_accel` with the per-run constants
computed once per batch; the numba kernels take the same constants
(:meth:`IdealBatchRHS.constants`). It lives beside the plant (the simulators import it from
here, the plant never imports the simulators).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from segctrl.params import BatchParams
from segctrl.plant.equations import ideal_accel
from segctrl.plant.protocol import NullMonitor, RunMonitor, rk4_step, take_params

__all__ = ["IdealBatchRHS"]


class IdealBatchRHS:
    """The ideal plant's right-hand side with its constants precomputed per run.

    The equations are :func:`segctrl.plant.equations.ideal_accel`, with one sine and one
    cosine per evaluation (the slope enters through its precomputed sine and cosine); the
    constants are the parameters' own derived values.

    Parameters
    ----------
    params : TransporterParams or BatchParams
        Scalars, or arrays of shape (n,).
    slope : ndarray of shape (n,) or float
        Ground slope (rad).
    """

    n_states = 4
    measures_truth = True

    def __init__(self, params: Any, slope: Any) -> None:
        p = params
        self.params = params
        self.b = np.asarray(p.coupling, dtype=float)
        self.a1 = np.asarray(p.a1, dtype=float)
        self.c = np.asarray(p.axle_pitch_inertia, dtype=float)
        self.bg = np.asarray(p.gravity_torque, dtype=float)
        self.lg = np.asarray(p.com_height, dtype=float)
        slope = np.asarray(slope, dtype=float)
        self.sa, self.ca = np.sin(slope), np.cos(slope)
        self.mg_sa = np.asarray(p.total_weight, dtype=float) * self.sa
        self.scalars_: tuple[float, ...] | None = None

    def constants(self, n: int) -> NDArray[np.float64]:
        """Per-run constants (n, 8): b, a1, c, bg, lg, sin(slope), cos(slope), (M+Mu) g sin(slope)."""
        cols = (self.b, self.a1, self.c, self.bg, self.lg, self.sa, self.ca, self.mg_sa)
        return np.column_stack([np.broadcast_to(c, (n,)) for c in cols]).astype(float)

    def rhs(self, s: NDArray[np.float64], u: NDArray[np.float64], push: Any) -> NDArray[np.float64]:
        """State derivative (n, 4) for states (n, 4), inputs (n, 2), push (n,) or scalar (N).

        A single run (n = 1) evaluates :func:`ideal_accel` on Python floats: the same IEEE
        operations in the same order (bit-identical to the array form) without numpy's
        per-operation overhead on one-element arrays, about ten times faster per call.
        """
        thd = s[:, 3]
        phi = s[:, 2] + u[:, 1]
        if s.shape[0] == 1:
            return self._rhs_one(s, thd, phi, u, push)
        out = np.empty_like(s)
        out[:, 0] = s[:, 1]
        out[:, 1], out[:, 3] = ideal_accel(np.sin(phi), np.cos(phi), thd, u[:, 0], push, self.b, self.a1, self.c,
                                           self.bg, self.lg, self.sa, self.ca, self.mg_sa)
        out[:, 2] = thd
        return out

    def _rhs_one(self, s: NDArray[np.float64], thd: NDArray[np.float64], phi: NDArray[np.float64],
                 u: NDArray[np.float64], push: Any) -> NDArray[np.float64]:
        """:meth:`rhs` of one run, the arithmetic on Python floats (sine and cosine still numpy's)."""
        if self.scalars_ is None:
            self.scalars_ = tuple(float(np.reshape(v, -1)[0]) for v in (self.b, self.a1, self.c, self.bg, self.lg,
                                                                         self.sa, self.ca, self.mg_sa))
        xdd, thdd = ideal_accel(float(np.sin(phi)[0]), float(np.cos(phi)[0]), float(thd[0]), float(u[0, 0]),
                                float(np.reshape(push, -1)[0]), *self.scalars_)
        return np.array([[s[0, 1], xdd, thd[0], thdd]])

    def step(self, s: NDArray[np.float64], u: NDArray[np.float64], push: Any, h: float) -> NDArray[np.float64]:
        """One RK4 substep of h (s)."""
        return rk4_step(self.rhs, s, u, push, h)

    @staticmethod
    def measure(s: NDArray[np.float64]) -> NDArray[np.float64]:
        return s

    @staticmethod
    def monitor(n: int) -> RunMonitor:
        """No extra metrics."""
        return NullMonitor()

    def take(self, idx: NDArray[np.int64]) -> IdealBatchRHS:
        """The constants of runs ``idx`` (per-run arrays sliced)."""
        out = IdealBatchRHS.__new__(IdealBatchRHS)
        out.params = take_params(self.params, idx) if isinstance(self.params, BatchParams) else self.params
        for name in ("b", "a1", "c", "bg", "lg", "sa", "ca", "mg_sa"):
            value = getattr(self, name)
            setattr(out, name, value[idx] if value.ndim else value)
        out.scalars_ = None
        return out
