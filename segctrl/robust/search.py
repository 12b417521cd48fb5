"""The worst-case search: the smallest box scaling at which a sampled system is found unstable.

The achieved side of the margins (:func:`segctrl.robust.robstab`): every value it returns
is a parameter point whose sampled system really is unstable (or whose disk margin really
is that small), evaluated exactly, never bounded.

Along a direction d of the normalized parameters (:math:`\\|d\\|_\\infty = 1`) the first
scaling t at which the sampled system is not asymptotically stable is found by a scan
(60 points, geometric then linear) and bisection; t is minimized over the box's vertices,
the axis points (one parameter at an end, the others at nominal: an interior point, which a
vertex search misses), random directions, and then by a Nelder-Mead search over d from the
best few. It is a search: its limit is ``max_scale`` and it may miss a narrow instability
region, which the guaranteed bound (:mod:`segctrl.robust.mu`) would then show as a gap.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ["RaySearch", "candidate_directions", "minimize_over_directions"]


def candidate_directions(n: int, *, n_random: int = 16, max_vertices: int = 256,
                         seed: int = 0) -> NDArray[np.float64]:
    """Vertices (all, or ``max_vertices`` random ones), +/- axis points and random directions.

    Returns
    -------
    array of shape (k, n)
        Each row with infinity norm 1.
    """
    rng = np.random.default_rng(seed)
    if 2 ** n <= max_vertices:
        vert = np.array(list(itertools.product((-1.0, 1.0), repeat=n)))
    else:
        vert = rng.choice((-1.0, 1.0), size=(max_vertices, n))
    axes = np.vstack([np.eye(n), -np.eye(n)])
    rnd = rng.uniform(-1, 1, size=(n_random, n))
    rnd /= np.max(np.abs(rnd), axis=1, keepdims=True)
    return np.vstack([axes, vert, rnd])


@dataclass
class RaySearch:
    """First loss of a property along rays ``t d`` of the normalized box.

    Parameters
    ----------
    bad : callable
        delta (array of shape (n,)) -> a number, >= 0 where the property is lost (e.g. the
        spectral abscissa), < 0 where it holds; ``inf`` for an ill-posed point.
    max_scale : float
        The search's limit on t.
    """

    bad: Callable[[NDArray[np.float64]], float]
    max_scale: float
    evaluations: int = 0

    def f(self, delta: NDArray[np.float64]) -> float:
        """``bad`` at delta, counted."""
        self.evaluations += 1
        return self.bad(delta)

    def first(self, d: NDArray[np.float64], limit: float | None = None) -> float:
        """Smallest t in (0, limit] with ``bad(t d) >= 0`` (to 1e-9 relative; the unstable side); inf if none."""
        top = self.max_scale if limit is None else min(limit, self.max_scale)
        k = 30 if limit is None else 12
        ts = np.unique(np.concatenate([np.geomspace(top * 1e-3, top, k), np.linspace(top / k, top, k)]))
        lo = 0.0
        for t in ts:
            if self.f(t * d) >= 0:
                hi = float(t)
                break
            lo = float(t)
        else:
            return math.inf
        while hi - lo > 1e-9 * hi:
            mid = 0.5 * (lo + hi)
            if self.f(mid * d) >= 0:
                hi = mid
            else:
                lo = mid
        return hi


def minimize_over_directions(search: RaySearch, n: int, *, seed: int = 0, refine: int = 2,
                             maxfev: int = 80) -> tuple[float, NDArray[np.float64]]:
    """The smallest first-loss scaling found and its direction (inf, zeros if none).

    Parameters
    ----------
    search : RaySearch
    n : int
        Number of parameters.
    seed : int
        Seed of the random directions.
    refine : int
        Number of best candidates refined by Nelder-Mead.
    maxfev : int
        Function evaluations (rays) per refinement.
    """
    from scipy.optimize import minimize

    dirs = candidate_directions(n, seed=seed)
    ts = np.array([search.first(d) for d in dirs])
    order = np.argsort(ts)
    best_t, best_d = float(ts[order[0]]), dirs[order[0]].copy()
    if not math.isfinite(best_t):
        return math.inf, np.zeros(n)

    def objective(x: NDArray[np.float64]) -> float:
        m = float(np.max(np.abs(x)))
        if m < 1e-12:
            return 10 * search.max_scale
        d = np.clip(x / m, -1, 1)
        t = search.first(d, limit=best_t * 1.05)
        return t if math.isfinite(t) else 10 * search.max_scale

    for k in order[:refine if n > 1 else 0]:
        if not math.isfinite(ts[k]):
            break
        r = minimize(objective, dirs[k], method="Nelder-Mead",
                     options={"maxfev": maxfev, "xatol": 1e-6, "fatol": 1e-9, "initial_simplex": None})
        if r.fun < best_t:
            m = float(np.max(np.abs(r.x)))
            best_t, best_d = float(r.fun), np.clip(r.x / m, -1, 1)
    return best_t, best_d
