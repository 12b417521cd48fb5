r"""Robust stability of a discrete uncertain loop by partitioning the box: a guarantee in numpy.

The loop is :math:`x^+ = A(\delta)x` with :math:`A(\delta) = A_0 + L\,\Delta(I - K\Delta)^{-1}R + E(\delta)`:
the LFT of an uncertain system (:class:`~segctrl.robust.system.UncertainSystem`, the parameters'
normalized variables :math:`\delta_i \in [-p, p]` repeated on their channels in
:math:`\Delta`) and, for a sampled loop, the series' remainder :math:`\|E(\delta)\| \le \varepsilon`
(:attr:`~segctrl.robust.system.UncertainSystem.remainder`, valid up to its ``certified_scale``).

**One sub-box** (centre c, half-widths w). At the centre the LFT's matrix :math:`A_c` is
diagonalized, :math:`A_c = T\Lambda T^{-1}`. In those coordinates every point of the sub-box
differs from the centre by

.. math::

    T^{-1}\big(A(\delta) - A_c\big)T
      = U\,(I - \mathcal{E} W)^{-1}\mathcal{E}\,V + T^{-1}E(\delta)T,

with :math:`\mathcal{E} = \Delta - \Delta_c`, :math:`H = (I - \Delta_c K)^{-1}`, :math:`G = (I - K\Delta_c)^{-1}`,
:math:`U = T^{-1}LH`, :math:`V = GRT`, :math:`W = KH` -- exactly, from
:math:`\Delta(I - K\Delta)^{-1} - \Delta_c(I - K\Delta_c)^{-1} = (I - \Delta K)^{-1}\mathcal{E}(I - K\Delta_c)^{-1}`
and :math:`(I - \Delta K)^{-1} = H(I - \mathcal{E}W)^{-1}`. With
:math:`(I - \mathcal{E}W)^{-1} = I + \mathcal{E}W(I - \mathcal{E}W)^{-1}` and
:math:`\|\mathcal{E}\| \le \bar w = \max_i w_i`,

.. math::

    \|T^{-1}(A(\delta) - A_c)T\| \le \sum_i w_i\,\|U P_i V\|
        + \|U\|\,\frac{\bar w^2\,\|W\|}{1 - \bar w\|W\|}\,\|V\| + \varepsilon\,\kappa(T) =: \beta

(:math:`P_i` selects parameter i's channels). By Bauer-Fike for the diagonal
:math:`\tilde A_c = T^{-1}A_cT` (computed; its off-diagonal part N and a rounding allowance
bounded), every eigenvalue of :math:`A(\delta)` lies within :math:`\beta + \|N\|` of an eigenvalue of
:math:`\tilde A_c`; so if :math:`\beta + \|N\| < \min_i (1 - |\lambda_i|)`, :math:`A(\delta)` is Schur stable
for **every** point of the sub-box. No frequency grid, no continuity argument: each sub-box is
proved on its own.

**Far from normal** (a loop through an estimator: eigenvector condition 1e5-1e6, a norm bound
multiplied by it proves nothing). The same sub-box is then tried by a scaled block Gershgorin
test on *entrywise* bounds of every term in the coordinates T (:func:`_block_gershgorin`: the
variation expanded exactly to a few orders with its tail bounded, :func:`entry_variation`; the
series' remainder as a rank-one bound; the measured realization error entry by entry,
:attr:`~segctrl.robust.system.UncertainSystem.remainder_split`; the rounding of the similarity):
with :math:`N_{kl}` the blocks' norms and :math:`d_k` each block's distance to the circle, a positive
s with :math:`Ns < d \circ s` leaves no eigenvalue on or outside the circle (Feingold-Varga). The
structure it keeps (a large coupling that is triangular, a rounding that sits in one large row)
is what a norm loses. Measured on the shipped LQG and complementary loops over rider mass: the
margin certified within 1 % of the destabilizing point in about 50 parts.

**The box** (:func:`partition_margin`). Sub-boxes are taken best first, by their distance from
the nominal in the box's scaling (:math:`\|\delta\|_\infty`); one that is not proved is split in half
along the parameter that moves it most (its term :math:`w_i\|UP_iV\|`), until its half-widths are
below a hundredth of ``rel_tol`` times its distance (an unstable centre bounds the margin by its
own distance). The guaranteed margin ``lower`` is
the distance of the nearest sub-box left unproved (every nearer point lies in a proved one), or
the whole search box when all are proved; a budget that runs out leaves ``lower`` at the
nearest unexamined sub-box, still a guarantee.
"""

from __future__ import annotations

import heapq
import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["LoopLFT", "PartitionResult", "block_basis", "box_certificate", "entry_variation", "lft_sup_norm",
           "partition_margin", "prove_box", "variation"]

#: Largest eigenvector condition number a sub-box certificate accepts (beyond, the rounding of the
#: similarity is no longer negligible): such a centre is split further.
MAX_CONDITION = 1e8


@dataclass(frozen=True)
class PartitionResult:
    """What :func:`partition_margin` proved.

    Attributes
    ----------
    lower : float
        Stable for every point of the box scaled by ``lower`` (normalized: :math:`\\|\\delta\\|_\\infty \\le`
        lower); 0 if nothing was proved.
    boxes : int
        Sub-boxes examined.
    proved : int
        Sub-boxes proved stable.
    complete : bool
        False when the budget ran out (``lower`` is then the nearest unexamined sub-box's distance).
    seconds : float
    """

    lower: float
    boxes: int
    proved: int
    complete: bool
    seconds: float


@dataclass(frozen=True)
class LoopLFT:
    r"""A state matrix as an LFT, :math:`A(\Delta) = A_0 + L_x\Delta(I - K\Delta)^{-1}R_x` (module docstring),
    ``channel_param`` naming each channel's parameter (an index)."""

    a0: NDArray[np.float64]
    lx: NDArray[np.float64]
    rx: NDArray[np.float64]
    k: NDArray[np.float64]
    channel_param: NDArray[np.int64]  # the parameter index of each channel


def _loop_lft(sys: Any) -> LoopLFT:
    n, lft = sys.n, sys.lft
    idx = np.array([sys.names.index(nm) for nm in lft.names], dtype=np.int64)
    return LoopLFT(lft.d[:n, :n], lft.c[:n, :], lft.b[:, :n], lft.a, idx)


def _centre_matrix(loop: LoopLFT, c: NDArray[Any]) -> NDArray[Any]:
    """The LFT's value at the centre (the remainder, if any, is bounded beside it)."""
    dl = c[loop.channel_param]
    q = dl.size
    if q == 0:
        return loop.a0
    return loop.a0 + (loop.lx * dl) @ np.linalg.solve(np.eye(q) - loop.k * dl, loop.rx)


def variation(loop: LoopLFT, c: NDArray[np.float64], w: NDArray[np.float64], *,
              left: NDArray[Any] | None = None) -> tuple[NDArray[np.float64], float]:
    r"""Bound of :math:`\|T^{-1}(F(\Delta) - F(\Delta_c))T\|` over the sub-box: per-parameter terms, second order.

    ``F(Delta) = A0 + L Delta (I - K Delta)^-1 R`` (module docstring); ``left`` is T (None: the identity).
    The bound is the sum of the terms plus the second; the second is inf where the sub-box
    reaches a pole of the LFT.
    """
    k = len(w)
    q = loop.k.shape[0]
    contrib = np.zeros(k)
    if q == 0:
        return contrib, 0.0
    dl = c[loop.channel_param]
    h = np.linalg.inv(np.eye(q) - dl[:, None] * loop.k)       # (I - Dc K)^-1
    g = np.linalg.inv(np.eye(q) - loop.k * dl[None, :])       # (I - K Dc)^-1
    u = loop.lx @ h if left is None else np.linalg.solve(left, loop.lx @ h)
    v = g @ loop.rx if left is None else g @ loop.rx @ left
    wk = loop.k @ h
    for i in range(k):
        sel = loop.channel_param == i
        if np.any(sel) and w[i] > 0:
            contrib[i] = w[i] * float(np.linalg.norm(u[:, sel] @ v[sel], 2))
    # the second-order term U E W (I - E W)^-1 E V, |E| <= Dw = diag(w on each channel): with a
    # diagonal S (it commutes with E) balancing Dw W, it is at most ||U S|| x / (1 - x) ||Dw S^-1 V||,
    # x = ||Dw S^-1 W S|| >= ||E S^-1 W S||
    dw = w[loop.channel_param]
    best = math.inf
    # S: none, or balancing Dw W (its spread capped: a channel nearly decoupled would be scaled
    # without limit, and ||U S|| ||S^-1 V|| with it); the smaller bound is kept (both are bounds)
    for sd in (np.ones(q), _balancing(dw[:, None] * wk)):
        x = float(np.linalg.norm(dw[:, None] * wk * (1.0 / sd)[:, None] * sd[None, :], 2))
        if x < 1.0:
            nu = float(np.linalg.norm(u * sd[None, :], 2))
            nv = float(np.linalg.norm(dw[:, None] * v * (1.0 / sd)[:, None], 2))
            best = min(best, nu * x / (1.0 - x) * nv)
    return contrib, best


def _balancing(w: NDArray[Any]) -> NDArray[np.float64]:
    """Diagonal scaling (powers of 2) making S^-1 W S's rows and columns similar in size; ones if none."""
    from scipy.linalg import matrix_balance

    q = w.shape[0]
    if q <= 1 or not np.any(w):
        return np.ones(q)
    try:
        _, (sc, _) = matrix_balance(np.abs(w) + 1e-300, permute=False, separate=True)
    except (ValueError, np.linalg.LinAlgError):
        return np.ones(q)
    sc = np.asarray(sc, dtype=float)
    if not (sc.shape == (q,) and np.all(np.isfinite(sc)) and np.all(sc > 0)):
        return np.ones(q)
    mid = float(np.median(np.log2(sc)))
    return np.asarray(np.exp2(np.clip(np.log2(sc), mid - 8, mid + 8)), dtype=float)


def split_axis(contrib: NDArray[np.float64], second: float, w: NDArray[np.float64]) -> int:
    """The parameter to halve: the one that moves the sub-box most, or the widest where the
    second-order term dominates (it shrinks with the largest width only)."""
    if not math.isfinite(second) or second > float(np.sum(contrib)) or not np.any(contrib > 0):
        return int(np.argmax(w))
    return int(np.argmax(contrib))


def lft_sup_norm(lft: Any, names: tuple[str, ...], scale: float, *, rel_tol: float = 0.05,
                 max_boxes: int = 4000) -> float:
    r"""A guaranteed upper bound of :math:`\sup \|F(\Delta)\|_2` over the box scaled by ``scale``.

    ``lft`` (:class:`~segctrl.robust.uncertain.LFT`, :math:`F = D + C\Delta(I - A\Delta)^{-1}B`) over
    the parameters ``names`` (normalized, :math:`|\delta_i| \le` scale). Sub-boxes best first by
    their bound :math:`\|F(c)\| + \beta` (:func:`variation`), split until the largest bound is within
    ``rel_tol`` of the largest value found; inf where the box reaches a pole of the LFT (or the
    budget runs out before a finite bound).
    """
    idx = np.array([names.index(nm) for nm in lft.names], dtype=np.int64)
    loop = LoopLFT(lft.d, lft.c, lft.b, lft.a, idx)
    k = len(names)
    if k == 0 or idx.size == 0:
        return float(np.linalg.norm(lft.d, 2))

    def value(c: NDArray[np.float64]) -> float:
        dl = c[idx]
        q = dl.size
        f = lft.d if q == 0 else lft.d + (lft.c * dl) @ np.linalg.solve(np.eye(q) - lft.a * dl, lft.b)
        return float(np.linalg.norm(f, 2))

    def bound(c: NDArray[np.float64], w: NDArray[np.float64]) -> tuple[float, float, int]:
        f = value(c)
        contrib, second = variation(loop, c, w)
        return f, 1.0001 * (f + float(np.sum(contrib)) + second), split_axis(contrib, second, w)

    c0, w0 = np.zeros(k), np.full(k, float(scale))
    f0, b0, ct0 = bound(c0, w0)
    best = f0
    heap: list[tuple[float, int, NDArray[np.float64], NDArray[np.float64], int]] = [(-b0, 0, c0, w0, ct0)]
    counter, boxes = 1, 0
    while heap:
        top = -heap[0][0]
        if top <= (1 + rel_tol) * best or boxes >= max_boxes:
            return top
        _, _, c, w, i = heapq.heappop(heap)
        boxes += 1
        half = w.copy()
        half[i] *= 0.5
        for sgn in (-1.0, 1.0):
            cc = c.copy()
            cc[i] += sgn * half[i]
            f, b, ct = bound(cc, half)
            best = max(best, f)
            heap_item: tuple[float, int, NDArray[np.float64], NDArray[np.float64], int] = (-b, counter, cc, half, ct)
            heapq.heappush(heap, heap_item)
            counter += 1
    return best


def box_certificate(sys: Any, loop: LoopLFT, c: NDArray[np.float64], w: NDArray[np.float64],
                    eps: float) -> tuple[bool, float, int]:
    """Prove the sub-box (centre ``c``, half-widths ``w``) stable (module docstring).

    Proved when either test closes: Bauer-Fike on the norm bound :math:`\\beta`
    (:func:`_bauer_fike`) or the scaled block Gershgorin test on entrywise bounds
    (:func:`_block_gershgorin`); both are bounds of the same quantities, the second keeps their
    structure (a loop through an estimator: ill-conditioned eigenvectors).

    Returns
    -------
    (proved, centre_instability, axis)
        ``proved``; the centre's spectral radius minus 1 (>= 0: unstable there); the parameter
        to halve if not proved (:func:`split_axis`).
    """
    k = len(w)
    a_c = _centre_matrix(loop, c)
    n = a_c.shape[0]
    widest = int(np.argmax(w)) if k else 0
    if not np.all(np.isfinite(a_c)):
        return False, math.inf, widest
    lam = np.linalg.eigvals(a_c)
    rho = float(np.max(np.abs(lam))) if n else 0.0
    if rho >= 1.0:
        return False, rho - 1.0, widest
    t, blocks = block_basis(a_c)
    cond = float(np.linalg.cond(t)) if n else 1.0
    if not math.isfinite(cond) or cond > MAX_CONDITION:
        return False, rho - 1.0, widest
    at = np.linalg.solve(t, a_c @ t)
    ok, axis = _bauer_fike(loop, c, w, eps, a_c, t, at, blocks, cond)
    if not ok:
        split = sys.remainder_split
        series, entries = (eps, None) if split is None else (float(split[0]), np.asarray(split[1], dtype=float))
        ok = _block_gershgorin(loop, c, w, series, entries, a_c, t, blocks)
    return ok, rho - 1.0, axis


def _diagonal_blocks(at: NDArray[Any], blocks: list[slice]) -> tuple[NDArray[Any], NDArray[np.float64]]:
    """``(off, d)``: ``at`` without its diagonal blocks, and each block's distance to the circle."""
    off = at.copy()
    d = np.empty(len(blocks))
    for i, b in enumerate(blocks):
        blk = at[b, b].copy()
        off[b, b] = 0.0
        if blk.shape[0] == 1:
            d[i] = 1.0 - abs(complex(blk[0, 0]))
        else:  # sigma_min(zI - B) >= |z| - ||B|| >= 1 - ||B|| on |z| >= 1: enough for a block near zero
            near = 1.0 - float(np.linalg.norm(blk, 2))
            d[i] = near if near >= 0.5 else max(near, _circle_distance(blk))
    return off, d


def _bauer_fike(loop: LoopLFT, c: NDArray[np.float64], w: NDArray[np.float64], eps: float,
                a_c: NDArray[np.float64], t: NDArray[Any], at: NDArray[Any], blocks: list[slice],
                cond: float) -> tuple[bool, int]:
    """Bauer-Fike on the norm bound (module docstring): ``(proved, axis to halve)``."""
    k, n = len(w), a_c.shape[0]
    off, d = _diagonal_blocks(at, blocks)
    radius = float(np.min(d)) if d.size else math.inf
    rounding = 1e3 * n * np.finfo(float).eps * cond * (float(np.linalg.norm(a_c, 2)) + 1.0)
    slack = radius - float(np.linalg.norm(off, 2)) - rounding - eps * cond
    contrib, second = variation(loop, c, w, left=t)
    axis = split_axis(contrib, second, w) if k else 0
    beta = 1.0001 * (float(np.sum(contrib)) + second)  # the products' own rounding
    return bool(math.isfinite(second) and beta < slack), axis


#: Orders of the variation's expansion kept exactly (entry by entry, signs within each product
#: kept) by the block Gershgorin test, by the number of parameters (the terms grow as k^order).
EXACT_ORDERS = {1: 4, 2: 4, 3: 3, 4: 2}


def entry_variation(loop: LoopLFT, c: NDArray[np.float64], w: NDArray[np.float64], t: NDArray[Any],
                    ti: NDArray[Any], order: int | None = None) -> NDArray[np.float64] | None:
    r"""Entrywise bound of :math:`|T^{-1}(F(\Delta) - F(\Delta_c))T|` over the sub-box (None: it reaches a pole).

    With :math:`\tilde U = T^{-1}LH`, :math:`\tilde V = GRT`, :math:`W = KH`, :math:`\mathcal{E} = \sum_i e_i P_i`
    (:math:`|e_i| \le w_i`; module docstring) the difference is
    :math:`\tilde U(I - \mathcal{E}W)^{-1}\mathcal{E}\tilde V = \sum_{m<N}\tilde U(\mathcal{E}W)^m\mathcal{E}\tilde V
    + \tilde U(\mathcal{E}W)^N(I - \mathcal{E}W)^{-1}\mathcal{E}\tilde V`. Each term of the sum is
    expanded over the parameters, :math:`\sum e_{i_0}\cdots e_{i_m}\,\tilde U P_{i_0}WP_{i_1}\cdots WP_{i_m}\tilde V`,
    and bounded entry by entry by :math:`w_{i_0}\cdots w_{i_m}|\tilde U P_{i_0}W\cdots P_{i_m}\tilde V|`
    (each product computed, its signs kept); the tail, with a diagonal S (commuting with
    :math:`\mathcal{E}`) and :math:`x = \|D_w S^{-1}WS\| < 1`, entry (i, j) by
    :math:`\|e_i^T\tilde US\|\,x^N/(1 - x)\,\|D_wS^{-1}\tilde Ve_j\|`.
    """
    k, q, n = len(w), loop.k.shape[0], t.shape[0]
    if q == 0:
        return np.zeros((n, n))
    order = order or EXACT_ORDERS.get(k, 2)
    dl = c[loop.channel_param]
    h = np.linalg.inv(np.eye(q) - dl[:, None] * loop.k)
    g = np.linalg.inv(np.eye(q) - loop.k * dl[None, :])
    u = ti @ (loop.lx @ h)
    v = (g @ loop.rx) @ t
    wk = loop.k @ h
    sels = [np.flatnonzero(loop.channel_param == i) for i in range(k)]
    active = [i for i in range(k) if sels[i].size and w[i] > 0]
    bound = np.zeros((n, n))
    level: list[tuple[int, NDArray[Any], float]] = [(i, u[:, sels[i]], float(w[i])) for i in active]
    for m in range(order):
        nxt: list[tuple[int, NDArray[Any], float]] = []
        for last, x, weight in level:
            bound += weight * np.abs(x @ v[sels[last]])
            if m + 1 < order:
                xw = x @ wk[sels[last]]
                nxt += [(j, xw[:, sels[j]], weight * float(w[j])) for j in active]
        level = nxt
    dw = w[loop.channel_param]
    tail = None
    for sd in (np.ones(q), _balancing(dw[:, None] * wk)):
        xs = float(np.linalg.norm(dw[:, None] * wk * (1.0 / sd)[:, None] * sd[None, :], 2))
        if xs < 1.0:
            cand = np.outer(np.linalg.norm(u * sd[None, :], axis=1),
                            np.linalg.norm(dw[:, None] * v * (1.0 / sd)[:, None], axis=0)) * (xs ** order / (1.0 - xs))
            if tail is None or np.linalg.norm(cand, 2) < np.linalg.norm(tail, 2):
                tail = cand
    return None if tail is None else bound + tail


def _centre_rounding(loop: LoopLFT, c: NDArray[np.float64]) -> NDArray[np.float64]:
    r"""Entrywise allowance for the centre matrix's own floating-point evaluation (a solve with
    :math:`I - K\Delta_c`): :math:`10\,(n + q)\,u\,\kappa(I - K\Delta_c)\,(|A_0| + |L\Delta_c|\,|Z|)`,
    Z the computed solution."""
    q = loop.k.shape[0]
    unit = np.finfo(float).eps
    if q == 0:
        return 10 * unit * np.abs(loop.a0)
    dl = c[loop.channel_param]
    m = np.eye(q) - loop.k * dl
    z = np.linalg.solve(m, loop.rx)
    kappa = float(np.linalg.cond(m))
    return 10 * (loop.a0.shape[0] + q) * unit * kappa * (np.abs(loop.a0) + np.abs(loop.lx * dl) @ np.abs(z))


def _block_gershgorin(loop: LoopLFT, c: NDArray[np.float64], w: NDArray[np.float64], series: float,
                      entries: NDArray[np.float64] | None, a_c: NDArray[np.float64], t: NDArray[Any],
                      blocks: list[slice]) -> bool:
    r"""The sub-box proved stable by a scaled block Gershgorin test on entrywise bounds.

    In the coordinates T (:func:`block_basis`) every point of the sub-box is
    :math:`\tilde A_c + F` with :math:`\tilde A_c = T^{-1}A_cT` and :math:`|F| \le B` entrywise, B the
    sum of: the variation's bound (:func:`entry_variation`); the series' remainder,
    :math:`\|E\| \le \varepsilon` giving :math:`|T^{-1}ET|_{ij} \le \|e_i^TT^{-1}\|\,\varepsilon\,\|Te_j\|`;
    the measured realization error :math:`|E_m| \le M` entrywise giving :math:`|T^{-1}| M |T|`;
    :math:`\tilde A_c`'s off-block part; and the rounding of computing :math:`\tilde A_c` (products:
    :math:`10nu|T^{-1}||A_c||T|`; the computed inverse: :math:`2|T^{-1}T - I||\tilde A_c|`; the centre
    itself: :func:`_centre_rounding`). With block norms :math:`N_{kl} = \|B_{kl}\|` and each diagonal
    block's distance :math:`d_k = \min_{|z| \ge 1}\sigma_{\min}(zI - \Lambda_k)` (:math:`1 - |\lambda_k|` for one
    eigenvalue), block Gershgorin (Feingold & Varga 1962) on :math:`S^{-1}(\tilde A_c + F)S`,
    :math:`S = \mathrm{diag}(s_k I)`, puts every eigenvalue z in some set
    :math:`\sigma_{\min}(zI - \Lambda_k - F_{kk}) \le \sum_{l \ne k} N_{kl}s_l/s_k`; for :math:`|z| \ge 1` the left
    side is at least :math:`d_k - N_{kk}`. So :math:`N s < d \circ s` (checked with s the Perron vector
    of :math:`\mathrm{diag}(1/d)N`) leaves no eigenvalue on or outside the circle, at **every** point
    of the sub-box. Structure is what it keeps: an eigenvector matrix with condition 4e5 (a loop
    through an estimator) multiplies a norm bound by that, its entries by far less.
    """
    n = a_c.shape[0]
    unit = np.finfo(float).eps
    ti = np.linalg.inv(t)
    at = ti @ a_c @ t
    bvar = entry_variation(loop, c, w, t, ti)
    if bvar is None:
        return False
    off, d = _diagonal_blocks(at, blocks)
    if np.any(d <= 0):
        return False
    at_abs, ti_abs, t_abs = np.abs(at), np.abs(ti), np.abs(t)
    b = (bvar + series * np.outer(np.linalg.norm(ti, axis=1), np.linalg.norm(t, axis=0)) + np.abs(off)
         + 10 * n * unit * (ti_abs @ np.abs(a_c) @ t_abs) + 2 * np.abs(ti @ t - np.eye(n)) @ at_abs
         + ti_abs @ _centre_rounding(loop, c) @ t_abs)
    if entries is not None:
        b = b + ti_abs @ entries @ t_abs
    b = 1.0001 * b  # the bounds' own products
    nb = len(blocks)
    norms = np.array([[float(np.linalg.norm(b[bi, bj], 2)) for bj in blocks] for bi in blocks])
    g = norms / d[:, None]
    s = np.ones(nb)
    for _ in range(100):  # the Perron vector of diag(1/d) N: the best scaling
        s_new = g @ s + 1e-14 * float(np.sum(s))
        s_new /= float(np.max(s_new))
        if np.allclose(s_new, s, rtol=1e-9, atol=0.0):
            s = s_new
            break
        s = s_new
    return bool(np.all(np.isfinite(norms)) and np.all(norms @ s < d * s))


#: Eigenvalues closer than this share a block (their eigenvectors nearly parallel: a block keeps
#: the similarity well conditioned, its distance to the circle bounded by :func:`_circle_distance`).
#: 0, each nonzero eigenvalue alone: a block of the shipped loops' slow poles is so far from normal
#: that its own distance is tiny (measured: 6e-6 for the LQG's six slow poles, against 0.007 alone).
CLUSTER_DISTANCE = 0.0


def block_basis(a: NDArray[np.float64]) -> tuple[NDArray[Any], list[slice]]:
    """T with :math:`T^{-1}AT` block diagonal (up to a computed remainder), and the blocks.

    Eigenvalues closer than :data:`CLUSTER_DISTANCE` are grouped (single linkage); each group
    gets an orthonormal basis of its eigenvectors' span, the eigenvalues at (near) zero -- held
    inputs, a loop's one-sample copies, often a Jordan chain -- the null space of :math:`A^m`.
    Whatever T is, the off-block part of :math:`T^{-1}AT` is computed and bounded by the caller.
    """
    n = a.shape[0]
    lam, vecs = np.linalg.eig(a)
    zero = np.abs(lam) <= 1e-9 * max(1.0, float(np.max(np.abs(lam))) if n else 1.0)
    rest = np.flatnonzero(~zero)
    groups: list[list[int]] = []
    for i in rest:
        near = [g for g in groups if any(abs(lam[i] - lam[j]) < CLUSTER_DISTANCE for j in g)]
        merged = [int(i)] + [j for g in near for j in g]
        groups = [g for g in groups if g not in near] + [merged]
    cols, blocks, k = [], [], 0
    for g in groups:
        q, _ = np.linalg.qr(vecs[:, g])
        cols.append(q)
        blocks.append(slice(k, k + len(g)))
        k += len(g)
    m = int(np.sum(zero))
    if m:
        _, _, vt = np.linalg.svd(np.linalg.matrix_power(a, m))
        cols.append(vt[n - m:].conj().T.astype(complex))
        blocks.append(slice(k, k + m))
    return np.hstack(cols) if cols else np.zeros((0, 0), dtype=complex), blocks


#: Points of the first grid on the unit circle where a block's distance to it is evaluated.
CIRCLE_POINTS = 256


def _circle_distance(b: NDArray[Any], rel_tol: float = 0.01) -> float:
    """A lower bound of :math:`\\min_{|z| \\ge 1} \\sigma_{\\min}(zI - B)` (inf for an empty block).

    The resolvent's norm is subharmonic and vanishes at infinity, so the minimum over
    :math:`|z| \\ge 1` is on the circle; there :math:`\\sigma(\\theta) = \\sigma_{\\min}(e^{j\\theta}I - B)` is
    1-Lipschitz in theta (:math:`|e^{j\\theta} - e^{j\\theta'}| \\le |\\theta - \\theta'|`), so on an arc
    :math:`[\\theta_a, \\theta_b]` it is at least :math:`(\\sigma_a + \\sigma_b)/2 - (\\theta_b - \\theta_a)/2`.
    Arcs are halved, lowest bound first, until that bound is within ``rel_tol`` of the smallest
    value found (or 1e-12 absolute).
    """
    m = b.shape[0]
    if m == 0:
        return math.inf
    eye = np.eye(m)

    def sig(theta: NDArray[np.float64]) -> NDArray[np.float64]:
        mats = np.exp(1j * theta)[:, None, None] * eye[None] - b[None]
        return np.asarray(np.linalg.svd(mats, compute_uv=False)[:, -1], dtype=float)

    th = np.linspace(0.0, 2 * math.pi, CIRCLE_POINTS + 1)
    sv = sig(th)
    best = float(np.min(sv))
    arcs = [(0.5 * (sv[i] + sv[i + 1]) - 0.5 * (th[i + 1] - th[i]), th[i], th[i + 1], sv[i], sv[i + 1])
            for i in range(CIRCLE_POINTS)]
    heapq.heapify(arcs)
    for _ in range(20000):
        lb, ta, tb, sa, sb = arcs[0]
        if lb >= (1 - rel_tol) * best - 1e-12 or (lb <= 0 and best <= 1e-12):
            return max(lb, 0.0) if lb < best else best
        heapq.heappop(arcs)
        tm = 0.5 * (ta + tb)
        sm = float(sig(np.array([tm]))[0])
        best = min(best, sm)
        for a0, a1, s0, s1 in ((ta, tm, sa, sm), (tm, tb, sm, sb)):
            heapq.heappush(arcs, (0.5 * (s0 + s1) - 0.5 * (a1 - a0), a0, a1, s0, s1))
    return max(arcs[0][0], 0.0)


def partition_margin(sys: Any, scale: float, *, rel_tol: float = 0.02, max_boxes: int = 1500,
                     floor: float = 1e-6) -> PartitionResult:
    """The guaranteed stability margin of the discrete loop ``sys`` up to ``scale`` (module docstring).

    Parameters
    ----------
    sys : UncertainSystem
        A discrete closed loop (its A matrix); its remainder bound must hold up to ``scale``.
    scale : float
        The largest box scaling to prove (the search's upper bound, or the certified scale).
    rel_tol : float
        A sub-box is split no further once its half-widths are below 1 % of ``rel_tol`` times its
        distance (or ``floor``), or its centre is unstable.
    max_boxes : int
        Budget of sub-boxes examined.
    floor : float
        Smallest half-width (normalized) near the nominal.

    Returns
    -------
    PartitionResult
    """
    t0 = time.perf_counter()
    k = len(sys.names)
    eps = float(sys.remainder[0])
    if not math.isfinite(eps) or scale <= 0:
        return PartitionResult(0.0, 0, 0, True, time.perf_counter() - t0)
    loop = _loop_lft(sys)
    lower = float(scale)
    heap: list[tuple[float, int, NDArray[np.float64], NDArray[np.float64]]] = []
    counter = 0

    def push(c: NDArray[np.float64], w: NDArray[np.float64]) -> None:
        nonlocal counter
        dist = float(np.max(np.maximum(np.abs(c) - w, 0.0))) if k else 0.0
        heapq.heappush(heap, (dist, counter, c, w))
        counter += 1

    push(np.zeros(k), np.full(k, float(scale)))
    boxes = proved = 0
    while heap:
        dist, _, c, w = heap[0]
        if dist >= lower:
            break
        if boxes >= max_boxes:
            lower = min(lower, dist)
            return PartitionResult(lower, boxes, proved, False, time.perf_counter() - t0)
        heapq.heappop(heap)
        boxes += 1
        ok, inst, i = box_certificate(sys, loop, c, w, eps)
        if ok:
            proved += 1
            continue
        if float(np.max(w)) <= max(0.01 * rel_tol * dist, floor):
            lower = min(lower, dist)
            continue
        if inst >= 0:  # an unstable point: the margin is at most its distance
            lower = min(lower, float(np.max(np.abs(c))) if k else 0.0)
        half = w.copy()
        half[i] *= 0.5
        for sgn in (-1.0, 1.0):
            cc = c.copy()
            cc[i] += sgn * half[i]
            push(cc, half)
    return PartitionResult(lower, boxes, proved, True, time.perf_counter() - t0)


def prove_box(loop: LoopLFT, width: NDArray[np.float64], series: float, entries: NDArray[np.float64] | None = None,
              *, discs: int = 0, max_boxes: int = 600, floor: float = 1e-3) -> tuple[bool, int]:
    r"""Prove :math:`A(\Delta)` Schur stable on the whole box :math:`|\delta_i| \le` ``width[i]`` by partition.

    The last ``discs`` parameters are complex: :math:`|\delta_i| \le` ``width[i]`` is a disc, covered
    by squares in :math:`(\mathrm{Re}, \mathrm{Im})` (a square of half-widths :math:`(a, b)` lies in
    the disc of radius :math:`\sqrt{a^2 + b^2}` about its centre, which is what a part's test bounds;
    squares wholly outside the disc are left out). Each part is proved by :func:`box_certificate`
    (Bauer-Fike, else block Gershgorin on entrywise bounds; both bound :math:`|\delta_i - c_i|`
    only, so they hold for complex parameters as for real ones) or halved.

    Parameters
    ----------
    loop : LoopLFT
    width : ndarray
        Half-widths of the box about 0 (normalized), one per parameter index (a disc's radius).
    series, entries : float, ndarray or None
        The model's remainder: a 2-norm bound and an entrywise bound (n, n), or None.
    discs : int
        How many of the last parameters are complex discs.
    max_boxes : int
        Budget of parts examined; spent: not proved.
    floor : float
        A part narrower than this (largest half-width) that is not proved: not proved.

    Returns
    -------
    (proved, parts examined)
        ``proved`` False also when a part's centre is unstable.
    """
    width = np.asarray(width, dtype=float)
    k = len(width)
    nr = k - discs
    holder = _Remainder((series, entries if entries is not None else np.zeros_like(loop.a0)))
    # a part: centres and half-widths of the real axes, then (Re, Im) of each disc
    axes_w = np.concatenate([width[:nr], np.repeat(width[nr:], 2)])
    stack = [(np.zeros(nr + 2 * discs), axes_w.copy())]
    boxes = 0
    while stack:
        c, w = stack.pop()
        cr, ci = c[nr::2], c[nr + 1::2]
        wr, wi = w[nr::2], w[nr + 1::2]
        # left out: a square wholly outside its disc (its nearest point farther than the radius)
        near = np.hypot(np.maximum(np.abs(cr) - wr, 0.0), np.maximum(np.abs(ci) - wi, 0.0))
        if np.any(near > width[nr:]):
            continue
        boxes += 1
        if boxes > max_boxes:
            return False, boxes
        centre = np.concatenate([c[:nr], cr + 1j * ci]) if discs else c
        half = np.concatenate([w[:nr], np.hypot(wr, wi)])
        ok, inst, axis = box_certificate(holder, loop, centre, half, series)
        if ok:
            continue
        if inst >= 0 or float(np.max(w)) <= floor:
            return False, boxes
        if axis >= nr:  # a disc: its wider side
            j = nr + 2 * (axis - nr)
            axis = j if w[j] >= w[j + 1] else j + 1
        if w[axis] <= 0.25 * float(np.max(w)):  # keep the parts square-ish
            axis = int(np.argmax(w))
        part = w.copy()
        part[axis] *= 0.5
        for sgn in (-1.0, 1.0):
            cc = c.copy()
            cc[axis] += sgn * part[axis]
            stack.append((cc, part))
    return True, boxes


@dataclass(frozen=True)
class _Remainder:
    """What :func:`box_certificate` reads of a system: its remainder in two parts."""

    remainder_split: tuple[float, NDArray[np.float64]]
