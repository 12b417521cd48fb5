r"""Robust stability margin of an uncertain closed loop, with a guaranteed and an achieved bound.

The margin is the largest scaling k of the parameter box about the nominal (normalized
:math:`|\delta_i| \le k`, :mod:`segctrl.robust.uncertain`) for which :math:`A(\Delta)` stays
stable (Hurwitz, or Schur for a discrete system):

* ``lower`` -- guaranteed: stable for every parameter point in the box scaled by ``lower``.
  For a continuous loop from the D-G scaling mu upper bound, certified over the whole frequency
  axis (:mod:`segctrl.robust.mu`, whose docstring states the argument), after checking nominal
  stability; for a discrete loop (the sampled loop that will be built) from the box partitioned
  into parts each proved stable on its own (:mod:`segctrl.robust.partition`: Bauer-Fike about
  each part's centre with an exact bound of the LFT's variation and of the series' remainder,
  else a scaled block Gershgorin test on entrywise bounds for a far-from-normal loop, e.g. one
  through an estimator), which needs no frequency argument and no LMI;
* ``upper`` -- achieved: ``destabilizing`` (a point with :math:`\|\delta\|_\infty =` ``upper``)
  is unstable when sampled. From the worst-case search (:mod:`segctrl.robust.search`), up to
  ``max_scale``; None (and ``destabilizing`` None) when nothing was found within it.

The uncertain system is written :math:`A(\Delta) = A_0 + L_x\Delta(I - K\Delta)^{-1}R_x`, i.e.
the loop :math:`x' = A_0 x + L_x w`, :math:`z = R_x x + K w`, :math:`w = \Delta z`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from segctrl.errors import ParameterError
from segctrl.robust.mu import Block, CoverResult, FrequencyLoop, SlackLMI, cover, need_clarabel
from segctrl.robust.partition import partition_margin
from segctrl.robust.search import RaySearch, minimize_over_directions
from segctrl.robust.system import UncertainSystem
from segctrl.validation import Interval, shown

__all__ = ["RobustStability", "robstab"]

_SCALE = Interval(0, 1e6, closed="right", unit="")
_TOL = Interval(1e-4, 0.5, unit="")


@dataclass(frozen=True)
class RobustStability:
    """The robust stability margin of an uncertain closed loop (module docstring).

    Attributes
    ----------
    lower : float
        Guaranteed: stable for every point of the box scaled by ``lower`` (0: none certified).
    upper : float or None
        A destabilizing point exists at this scaling (None: none found up to ``max_scale``).
    critical_frequency : float or None
        rad/s where the destabilizing point's poles reach the stability boundary.
    destabilizing : dict of str -> float, or None
        The parameter values (own units) of the destabilizing point.
    max_scale : float
        The search's limit.
    solves : int
        LMI solves used by the certificate.
    intervals : int
        Frequency intervals the certificate was built from.
    seconds : float
        Wall-clock time (s).
    nominal_stable : bool
    boxes : int
        Sub-boxes of the parameter box examined (a discrete loop's proof,
        :mod:`segctrl.robust.partition`); 0 for the frequency-domain certificate.
    """

    lower: float
    upper: float | None
    critical_frequency: float | None
    destabilizing: dict[str, float] | None
    max_scale: float
    solves: int
    intervals: int
    seconds: float
    nominal_stable: bool = True
    boxes: int = 0

    @property
    def gap(self) -> float | None:
        """``upper / lower - 1`` (relative gap; None without an upper bound, inf if lower is 0)."""
        if self.upper is None:
            return None
        return math.inf if self.lower <= 0 else self.upper / self.lower - 1

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready: ``lower, upper, critical_frequency_rad_s, destabilizing, gap``, and costs."""
        return {"lower": self.lower, "upper": self.upper, "critical_frequency_rad_s": self.critical_frequency,
                "destabilizing": self.destabilizing, "gap": self.gap, "max_scale": self.max_scale,
                "lmi_solves": self.solves, "frequency_intervals": self.intervals, "boxes": self.boxes,
                "seconds": self.seconds}


def instability(a: NDArray[np.float64], dt: float | None) -> float:
    """Spectral abscissa (continuous) or spectral radius minus 1 (discrete): >= 0 is unstable."""
    ev = np.linalg.eigvals(a)
    if not np.all(np.isfinite(ev)):
        return math.inf
    return float(np.max(ev.real)) if dt is None else float(np.max(np.abs(ev)) - 1.0)


def boundary_frequency(a: NDArray[np.float64], dt: float | None) -> float:
    """rad/s of the least stable pole of A (|Im| continuous, |angle|/dt discrete)."""
    ev = np.linalg.eigvals(a)
    if dt is None:
        return float(abs(ev[np.argmax(ev.real)].imag))
    return float(abs(np.angle(ev[np.argmax(np.abs(ev))])) / dt)


def state_loop(sys: UncertainSystem) -> tuple[NDArray[np.float64], ...]:
    """``(A0, Lx, Rx, K)`` of :math:`A(\\Delta)` (module docstring)."""
    n, lft = sys.n, sys.lft
    return lft.d[:n, :n], lft.c[:n, :], lft.b[:, :n], lft.a


def state_matrix_function(sys: UncertainSystem) -> Callable[[NDArray[np.float64]], NDArray[np.float64]]:
    """A fast ``delta -> A(delta)`` (normalized variables in block order; the exact matrices of a
    system whose LFT carries a remainder)."""
    if sys.exact is not None:
        return lambda delta: sys.matrices_at_deltas(delta)[0]
    a0, lx, rx, k = state_loop(sys)
    idx = np.array([sys.names.index(n) for n in sys.lft.names], dtype=int)
    eye = np.eye(len(idx))

    def a_of(delta: NDArray[np.float64]) -> NDArray[np.float64]:
        dl = np.asarray(delta, dtype=float)[idx]
        return a0 + (lx * dl) @ np.linalg.solve(eye - k * dl, rx)

    return a_of


def robstab(sys: UncertainSystem, *, max_scale: float = 10.0, rel_tol: float = 0.01, seed: int = 0,
            max_solves: int = 4000) -> RobustStability:
    """Robust stability margin of the closed loop ``sys`` (its A matrix; module docstring).

    Parameters
    ----------
    sys : UncertainSystem
        The closed loop (:func:`segctrl.robust.uss`), continuous or discrete.
    max_scale : float
        Limit of the worst-case search (box scalings up to it are searched).
    rel_tol : float
        Relative tolerance of the certificate (the lower bound is lowered by it where tight).
    seed : int
        Seed of the search's random directions.
    max_solves : int
        Budget of LMI solves; exhausted: ``lower`` is 0.

    Returns
    -------
    RobustStability

    Raises
    ------
    ParameterError
        For a ``sys`` that is not an uncertain system or out-of-range settings.
    SegctrlError
        When Clarabel is missing (names the package to install).
    """
    if not isinstance(sys, UncertainSystem):
        raise ParameterError(f"robstab sys = {shown(sys)}: allowed: an uncertain system (segctrl.robust.uss)")
    max_scale = min(_SCALE.check("robstab max_scale", max_scale), sys.certified_scale)
    rel_tol = _TOL.check("robstab rel_tol", rel_tol)
    need_clarabel()
    t0 = time.perf_counter()
    a0, lx, rx, k = state_loop(sys)
    dt = sys.dt
    names = sys.names
    if instability(a0, dt) >= 0:
        return RobustStability(0.0, 0.0, boundary_frequency(a0, dt), sys.values_at_deltas(np.zeros(len(names))),
                               max_scale, 0, 0, time.perf_counter() - t0, nominal_stable=False)
    if not names:
        return RobustStability(math.inf, None, None, None, max_scale, 0, 0, time.perf_counter() - t0)

    a_of = state_matrix_function(sys)

    def bad(delta: NDArray[np.float64]) -> float:
        try:
            a = a_of(delta)
        except np.linalg.LinAlgError:
            return math.inf
        return instability(a, dt)

    search = RaySearch(bad, max_scale)
    t_up, d_up = minimize_over_directions(search, len(names), seed=seed)
    upper = t_up if math.isfinite(t_up) else None
    p0 = min(upper * (1 - rel_tol) if upper is not None else max_scale, sys.certified_scale)
    q = k.shape[0]
    boxes = 0
    if math.isfinite(sys.remainder[0]) and sys.blocks and dt is not None:
        # a discrete loop: the box partitioned, each part proved by Bauer-Fike (segctrl.robust.partition)
        part = partition_margin(sys, p0, rel_tol=rel_tol)
        cov, boxes = CoverResult(p=part.lower, complete=part.complete), part.boxes
    elif math.isfinite(sys.remainder[0]) and sys.blocks:
        loop = FrequencyLoop.continuous(a0, lx, rx, k)
        loop.perturbation = (sys.remainder[0], 0.0)  # a sampled loop's series remainder (segctrl.robust.sampled)
        lmi = SlackLMI([Block("real", r) for _, r in sys.blocks])
        cov = cover(loop, lmi, lambda p: np.full(q, p), p0, rel_tol=rel_tol, max_solves=max_solves)
    elif not sys.blocks and sys.remainder[0] == 0:  # no parameter reaches the loop: stable everywhere
        cov = CoverResult(p=math.inf)
    else:  # no LFT of the parameters to certify (segctrl.robust.design_loop: too large): no guarantee
        cov = CoverResult(p=0.0)
    destab = crit = None
    if upper is not None:
        point = upper * d_up
        destab = sys.values_at_deltas(point)
        # the frequency where the poles reach the boundary: just inside the destabilizing point
        crit = boundary_frequency(sys.matrices_at_deltas(point * (1 - 1e-9))[0], dt)
    return RobustStability(cov.p, upper, crit, destab, max_scale, cov.solves, len(cov.intervals),
                           time.perf_counter() - t0, boxes=boxes)
