r"""Worst-case disk margin of an uncertain loop broken at the plant input.

The loop L (input: the plant input u, output: what is fed back) is closed as ``u = -L u``
(the convention of :mod:`segctrl.analysis.margins`). Its balanced disk margin (skew 0) at a
parameter point is :math:`\alpha = 1/\max_\omega |S - 1/2|`, :math:`S = (1 + L)^{-1}`: the loop
stays stable for every input multiplier :math:`f = (1 + \delta/2)/(1 - \delta/2)`,
:math:`|\delta| < \alpha` (Seiler, Packard & Gahinet 2020). Over the box (scaling 1):

* ``worst`` -- achieved: the smallest disk margin found by a search over the box (vertices,
  axis points, random points, then Nelder-Mead), evaluated at ``worst_params`` exactly by
  :func:`segctrl.analysis.margins.loop_margins`; 0 if a point of the box is unstable;
* ``worst_lower_bound`` -- guaranteed: every point of the box has a disk margin of at least
  this. The disk multiplier is one more (complex) block beside the real parameters: with
  :math:`u = w_c - y` and :math:`z_c = u - w_c/2` the map from :math:`w_c` to :math:`z_c` is
  :math:`S - 1/2`, so robust stability for all real parameters in the box and all
  :math:`|\delta_c| \le \alpha` is certified by the same frequency-interval argument
  (:mod:`segctrl.robust.mu`) with M's complex row scaled by :math:`\alpha`. For a discrete loop
  without feedthrough (a sampled design loop) no LMI: the closed loop proved stable over the box
  by partition and :math:`\sup|S - 1/2|` bounded over the box and the whole circle with the
  frequency as one more uncertainty (:func:`sampled_disk_bound`, :mod:`segctrl.robust.freqbound`);
  seconds instead of minutes.

Only a SISO loop (one plant input broken at a time, the others closed inside L).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from segctrl.analysis.margins import loop_margins, refine_peak
from segctrl.errors import ParameterError
from segctrl.robust.freqbound import peak_bound
from segctrl.robust.mu import Block, FrequencyLoop, SlackLMI, cover, need_clarabel
from segctrl.robust.partition import LoopLFT, prove_box
from segctrl.robust.sampled import lft_norm_bound
from segctrl.robust.search import candidate_directions
from segctrl.robust.system import UncertainSystem, uss
from segctrl.robust.uncertain import hstack, vstack
from segctrl.validation import Interval, shown

__all__ = ["WorstCaseDiskMargin", "disk_loop", "sampled_disk_bound", "wcdiskmargin"]


_TOL = Interval(1e-4, 0.5, unit="")
#: Points of the search (the best by the grid's estimate, and the local searches' ends) whose
#: exact disk margin is compared at the end.
EXACT_FINALISTS = 6


@dataclass(frozen=True)
class WorstCaseDiskMargin:
    """The worst-case balanced disk margin over the parameter box (module docstring).

    Attributes
    ----------
    nominal : float
        Disk margin alpha of the nominal loop.
    worst_lower_bound : float or None
        Guaranteed: no point of the box has a smaller disk margin (0: none certified; None:
        not computed, ``certify=False``).
    worst : float
        The smallest disk margin found (at ``worst_params``).
    worst_params : dict of str -> float
        The parameter values (own units) of the worst point.
    frequency_rad_s : float
        Where |S - 1/2| peaks at the worst point (rad/s).
    solves : int
        LMI solves of the certificate.
    seconds : float
        Wall-clock time (s).
    """

    nominal: float
    worst_lower_bound: float | None
    worst: float
    worst_params: dict[str, float]
    frequency_rad_s: float
    solves: int
    seconds: float

    @property
    def gap(self) -> float | None:
        """``worst / worst_lower_bound - 1`` (inf if the bound is 0, None if not computed)."""
        if self.worst_lower_bound is None:
            return None
        return math.inf if self.worst_lower_bound <= 0 else self.worst / self.worst_lower_bound - 1

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready: ``nominal, worst_lower_bound, worst, worst_params, frequency_rad_s``, gap and costs."""
        return {"nominal": self.nominal, "worst_lower_bound": self.worst_lower_bound, "worst": self.worst,
                "worst_params": self.worst_params, "frequency_rad_s": self.frequency_rad_s, "gap": self.gap,
                "lmi_solves": self.solves, "seconds": self.seconds}


def disk_loop(loop: UncertainSystem) -> tuple[Any, ...]:
    r"""``(A, Bw, Cz, Dzw, closed)`` of the loop with the disk channel (module docstring).

    ``w = [w_r; w_c]``, ``z = [z_r; z_c]``: the parameter channels first, then the disk's. The
    closed loop from :math:`w_c` to :math:`z_c` is :math:`A - BNC`, :math:`BN`, :math:`-NC`,
    :math:`N - 1/2` with :math:`N = (1 + D)^{-1}`, built in the LFT algebra and reduced, so the
    parameter channels are those of the closed loop (``closed``: that uncertain system, whose
    ``blocks`` are the real blocks' sizes).
    """
    if loop.entries:  # built from expressions: the closed loop's entries, realized as one LFT
        ea, eb = loop.entries_a(), loop.entries_b()
        ec = [r[:loop.n] for r in loop.entries[loop.n:]]
        en = (1 + loop.entries[loop.n][loop.n]) ** -1
        acl = [[ea[i][j] - eb[i][0] * en * ec[0][j] for j in range(loop.n)] for i in range(loop.n)]
        cl = uss(acl, [[eb[i][0] * en] for i in range(loop.n)], [[-en * ec[0][j] for j in range(loop.n)]],
                 [[en - 0.5]], dt=loop.dt)
    else:  # built from an LFT (a sampled loop): the same closed loop in the LFT algebra
        n, lft = loop.n, loop.lft
        a, b, c, d = lft[:n, :n], lft[:n, n:], lft[n:, :n], lft[n:, n:]
        nn = (np.eye(1) + d).inverse()
        bn = b @ nn
        cl_lft = vstack([hstack([a - bn @ c, bn]), hstack([-(nn @ c), nn - 0.5 * np.eye(1)])])
        cl = UncertainSystem.from_lft(cl_lft, n, 1, 1, loop.dt, loop.parameters)
    n, lft = cl.n, cl.lft
    bw = np.hstack([lft.c[:n], lft.d[:n, n:]])
    cz = np.vstack([lft.b[:, :n], lft.d[n:, :n]])
    dzw = np.block([[lft.a, lft.b[:, n:]], [lft.c[n:], lft.d[n:, n:]]])
    return lft.d[:n, :n], bw, cz, dzw, cl


def disk_remainder(loop: UncertainSystem, scale: float = 1.0) -> tuple[float, float]:
    """Bounds of the disk loop's state and input matrices' remainder, from the loop's (A, B) remainder.

    With D = 0 (N = 1): :math:`\\|E_{A - BC}\\| \\le e_A + e_B \\|C\\|`, :math:`\\|E_B\\| \\le e_B`
    (C's norm bounded over the box, :func:`segctrl.robust.sampled.lft_norm_bound`).
    """
    ea, eb = loop.remainder
    if ea == 0 and eb == 0:
        return 0.0, 0.0
    n = loop.n
    if np.any(loop.lft.d[n:, n:] != 0) or len(loop.lft[n:, n:].reduced().names):
        raise ParameterError("wcdiskmargin: a loop with a model remainder and a feedthrough D: allowed: D = 0 "
                             "(a sampled loop)")
    nc = lft_norm_bound(loop.lft[n:, :n].reduced(), scale)
    return ea + eb * nc, eb


def sampled_disk_bound(loop: UncertainSystem, *, rel_tol: float = 0.01, max_cells: int = 8000) -> float | None:
    r"""A guaranteed lower bound of the worst-case disk margin of a discrete loop, without LMIs.

    The balanced disk margin at a parameter point is :math:`1/\sup_\theta|S - 1/2|` when the closed
    loop is stable there (Seiler, Packard & Gahinet 2020). So: (1) the closed loop :math:`A - BNC` is
    proved Schur stable on the whole box (scaling 1) by partition
    (:func:`segctrl.robust.partition.prove_box`, its model remainder :func:`disk_remainder`); (2)
    :math:`\sup|S - 1/2|` over the box and the whole circle is bounded by
    :func:`segctrl.robust.freqbound.peak_bound` (the frequency one more uncertainty: no grid). Then
    every point's disk margin is at least the inverse of that bound (0 if (1) fails).

    Returns
    -------
    float or None
        None for a loop with a feedthrough D (the LMI route instead).
    """
    n, lft = loop.n, loop.lft
    if np.any(lft.d[n:, n:] != 0) or len(lft[n:, n:].reduced().names):
        return None
    k = len(loop.names)
    _, _, _, _, cl = disk_loop(loop)
    ea, eb = disk_remainder(loop)
    m = cl.lft
    idx = np.array([loop.names.index(nm) for nm in m.names], dtype=np.int64)
    split = loop.remainder_split
    series, entries = (ea, None) if split is None else (ea - loop.remainder[0] + float(split[0]),
                                                        np.asarray(split[1], dtype=float))
    state = LoopLFT(m.d[:n, :n], m.c[:n], m.b[:, :n], m.a, idx)
    if not prove_box(state, np.ones(k), series, entries, max_boxes=2000, floor=1e-4)[0]:
        return 0.0
    peak = peak_bound(LoopLFT(m.d, m.c, m.b, m.a, idx), n, k, (ea, eb), rel_tol=rel_tol, max_cells=max_cells)
    return 1.0 / peak.bound if math.isfinite(peak.bound) and peak.bound > 0 else 0.0


def _grid(a: NDArray[np.float64], dt: float | None) -> NDArray[np.float64]:
    if dt is not None:
        return np.linspace(0, math.pi / dt, 400)
    mods = np.abs(np.linalg.eigvals(a))
    mods = mods[mods > 1e-9]
    lo, hi = (mods.min() / 100, mods.max() * 100) if mods.size else (1e-3, 1e3)
    return np.concatenate([[0.0], np.geomspace(lo, hi, 300)])


def wcdiskmargin(loop: UncertainSystem, *, rel_tol: float = 0.01, seed: int = 0,
                 max_solves: int = 4000, certify: bool = True) -> WorstCaseDiskMargin:
    """Worst-case balanced disk margin of a SISO uncertain loop over its parameter box.

    Parameters
    ----------
    loop : UncertainSystem
        The open loop L broken at the plant input, one input and one output, closed as
        ``u = -L u``; continuous or discrete.
    rel_tol : float
        Relative tolerance of the guaranteed bound.
    seed : int
        Seed of the search's random points.
    max_solves : int
        Budget of LMI solves (exhausted: the bound is 0).
    certify : bool
        False: the search only (``worst_lower_bound`` is None), a quick look while designing.

    Returns
    -------
    WorstCaseDiskMargin

    Raises
    ------
    ParameterError
        For a loop that is not a SISO uncertain system, or out-of-range settings.
    SegctrlError
        When Clarabel is missing (names the package to install).
    """
    if not isinstance(loop, UncertainSystem):
        raise ParameterError(f"wcdiskmargin loop = {shown(loop)}: allowed: an uncertain system (segctrl.robust.uss)")
    if loop.nu != 1 or loop.ny != 1:
        raise ParameterError(f"wcdiskmargin loop: {loop.nu} inputs, {loop.ny} outputs: allowed: 1 and 1 "
                             "(break the loop at one plant input)")
    rel_tol = _TOL.check("wcdiskmargin rel_tol", rel_tol)
    if certify:
        need_clarabel()
    t0 = time.perf_counter()
    dt, nq = loop.dt, len(loop.names)
    a_nom = loop.matrices({})[0]
    w = _grid(a_nom, dt)
    z = np.exp(1j * w * dt) if dt is not None else 1j * w

    def closed(delta: NDArray[np.float64]) -> tuple[NDArray[np.float64], ...] | None:
        """``S - 1/2`` at delta as (A, B, C, D) of its closed loop; None if unstable or ill-posed."""
        try:
            a, b, c, d = loop.matrices_at_deltas(delta)
            nn = np.linalg.inv(np.eye(1) + d)
        except np.linalg.LinAlgError:
            return None
        acl = a - b @ nn @ c
        ev = np.linalg.eigvals(acl)
        if not np.all(np.isfinite(ev)) or ((np.max(ev.real) >= 0) if dt is None else (np.max(np.abs(ev)) >= 1)):
            return None
        return acl, b @ nn, -nn @ c, nn - 0.5

    def peak_fn(sd: tuple[NDArray[np.float64], ...]) -> Any:
        acl, bc, cc, dc = sd
        n = acl.shape[0]

        def g(x: float) -> float:
            zz = np.exp(1j * x * dt) if dt is not None else 1j * x
            if not np.isfinite(x):
                return float(abs(dc[0, 0]))
            return float(abs((cc @ np.linalg.solve(zz * np.eye(n) - acl, bc))[0, 0] + dc[0, 0]))

        return g

    def alpha(delta: NDArray[np.float64]) -> float:
        """Disk margin on the grid (>= the exact one), 0 if the closed loop is unstable."""
        sd = closed(delta)
        if sd is None:
            return 0.0
        acl, bc, cc, dc = sd
        n = acl.shape[0]
        try:
            sv = np.einsum("ij,kjl->kil", cc, np.linalg.solve(z[:, None, None] * np.eye(n) - acl, bc))[:, 0, 0]
        except np.linalg.LinAlgError:  # a pole on the grid: the loop is at the stability boundary
            return 0.0
        peak = max(float(np.max(np.abs(sv + dc[0, 0]))), float(abs(dc[0, 0])) if dt is None else 0.0)
        return 1 / peak if peak > 0 else math.inf

    def exact(delta: NDArray[np.float64]) -> tuple[float, float]:
        sd = closed(delta)
        if sd is None:
            return 0.0, 0.0
        m = loop_margins(loop.sample(loop.values_at_deltas(delta)))
        g = peak_fn(sd)
        vals = np.array([g(x) for x in w])
        _, wpk = refine_peak(g, w, vals)
        return float(m.disk_alpha), float(wpk)

    nominal, _ = exact(np.zeros(nq))
    # the search
    from scipy.optimize import minimize

    pts = np.vstack([np.zeros((1, nq)), candidate_directions(nq, seed=seed)]) if nq else np.zeros((1, 0))
    vals = np.array([alpha(p) for p in pts])
    order = np.argsort(vals)
    best, best_p = float(vals[order[0]]), pts[order[0]].copy()
    finalists: list[NDArray[np.float64]] = []
    for k in order:  # the best distinct points (the candidates repeat the vertices)
        if len(finalists) < EXACT_FINALISTS and not any(np.allclose(pts[k], f) for f in finalists):
            finalists.append(pts[k].copy())
    if nq and best > 0:
        for k in order[:2]:
            r = minimize(lambda x: alpha(np.clip(x, -1, 1)), pts[k], method="Nelder-Mead",
                         options={"maxfev": 150, "xatol": 1e-6, "fatol": 1e-9})
            finalists.append(np.clip(r.x, -1, 1))
            if r.fun < best:
                best, best_p = float(r.fun), np.clip(r.x, -1, 1)
    # the grid's alpha is only an upper estimate (a sharp peak between its frequencies): the
    # finalists are compared by the exact disk margin
    worst, freq = exact(best_p)
    for cand in finalists:
        m, f = exact(cand)
        if m < worst:
            worst, freq, best_p = m, f, cand
    # the guarantee
    bound: float | None = 0.0 if certify else None
    solves = 0
    part: float | None = None
    # the model's remainder holds on the box (and there is an LFT to certify)
    if worst > 0 and certify and loop.certified_scale >= 1.0 and math.isfinite(loop.remainder[0]) and dt is not None:
        # a discrete loop: stability by partition, the peak over the box and the circle bounded
        part = sampled_disk_bound(loop, rel_tol=rel_tol)
    if part is not None:
        bound = part
    elif worst > 0 and certify and loop.certified_scale >= 1.0 and math.isfinite(loop.remainder[0]):
        a, bw, cz, dzw, cl = disk_loop(loop)
        floop = FrequencyLoop.continuous(a, bw, cz, dzw) if dt is None else FrequencyLoop.discrete(a, bw, cz, dzw, dt)
        floop.perturbation = disk_remainder(loop)
        blocks = [Block("real", r) for _, r in cl.blocks] + [Block("complex", 1)]
        q = dzw.shape[0]

        def scale(p: float) -> NDArray[np.float64]:
            s = np.ones(q)
            s[-1] = p
            return s

        cov = cover(floop, SlackLMI(blocks), scale, worst * (1 - rel_tol), rel_tol=rel_tol, max_solves=max_solves)
        bound, solves = cov.p, cov.solves
    return WorstCaseDiskMargin(nominal, bound, worst, loop.values_at_deltas(best_p), freq, solves,
                               time.perf_counter() - t0)
