r"""A guaranteed bound of a discrete uncertain loop's peak gain over the box and the whole circle.

The worst-case disk margin of a sampled loop (:func:`segctrl.robust.wcdiskmargin`) needs an upper
bound of :math:`\sup |T(e^{j\theta}, \delta)|` over the parameter box and **every** frequency,
:math:`T = D_z + C_z(zI - A(\delta))^{-1}B_w` (the disk loop, :func:`~segctrl.robust.wcdisk.disk_loop`).
A grid of frequencies is no bound; here the frequency is one more uncertainty.

**One cell** (a part of the box, centre c and half-widths w, and an arc of the circle about
:math:`z_a`, :math:`|z - z_a| \le |\theta - \theta_a| \le h`). With the LFT centred at c
(:math:`M(\Delta) = M_c + U(I - \mathcal{E}W)^{-1}\mathcal{E}V`, as in
:mod:`segctrl.robust.partition`), :math:`z = z_a + s` and :math:`R_a = (z_aI - A_c)^{-1}`, eliminating
the state from :math:`z x = A_c x + B_c w + U_x p` gives T as an LFT of
:math:`\mathrm{diag}(\mathcal{E}, sI_n)`:

.. math::

    K' = \begin{bmatrix} W + V_xR_aU_x & -V_xR_aT \\ T^{-1}R_aU_x & -T^{-1}R_aT \end{bmatrix},\quad
    B' = \begin{bmatrix} V_w + V_xR_aB_c \\ T^{-1}R_aB_c \end{bmatrix},\quad
    C' = \begin{bmatrix} U_y + C_cR_aU_x & -C_cR_aT \end{bmatrix},\quad
    D' = T(z_a, c),

exactly (:math:`x = R_a(B_cw + U_xp - s x)`), in the coordinates T of :math:`A_c`'s eigenvectors on
the frequency channels (:math:`sI` commutes with any T: a loop through an estimator has a
resolvent of norm 1e5 on the circle, :math:`T^{-1}R_aT` about the inverse distance to its poles).
Its variation over the cell is bounded as any LFT's (:func:`segctrl.robust.partition.variation`:
first-order terms per parameter and for s, the second order through the scaled norm of
:math:`K'`), so :math:`|T| \le |D'| + \beta` on the whole cell, or the cell reaches a pole (then
split). The model's remainder (a sampled loop: :math:`\|E_A\| \le e_A`, :math:`\|E_B\| \le e_B`,
C and D exact) moves T by :math:`C_zG_E(E_AGB_w + E_B)`, :math:`G_E = (I - GE_A)^{-1}G`, so by at most
:math:`\|C_zG\|(e_A\|GB_w\| + e_B)/(1 - e_A\|G\|)`, G the resolvent of :math:`A(\delta)`: the three norms
are the same LFT's other ports (:math:`x = Gv` for an input v of the state equation), bounded on the
cell the same way.

**The box and the circle** (:func:`peak_bound`). Cells are taken largest bound first and halved
(the part along the parameter that moves it most, or the arc) until the largest bound is within
``rel_tol`` of the largest value found at a cell's centre, or the budget is spent (the largest
bound left is still a bound). The loop must be stable over the whole box (checked first by
:func:`segctrl.robust.partition.prove_box`): then by the small-gain theorem the disk-closed loop is
stable for every :math:`|\delta_c| < 1/\sup|T|`.
"""

from __future__ import annotations

import heapq
import itertools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from segctrl.robust.partition import LoopLFT, block_basis, variation

__all__ = ["PeakBound", "peak_bound"]

#: First arcs of [0, pi] (uniform; the slow poles' angles are added as ends).
FIRST_ARCS = 32
#: First parts of the box (about: the same number along each parameter).
FIRST_PARTS = 16


@dataclass(frozen=True)
class PeakBound:
    """What :func:`peak_bound` proved.

    Attributes
    ----------
    bound : float
        :math:`\\sup |T|` over the box and the circle is at most this (inf: none).
    found : float
        The largest :math:`|T|` evaluated (a cell's centre).
    cells : int
        Cells examined.
    complete : bool
        False when the budget ran out.
    """

    bound: float
    found: float
    cells: int
    complete: bool


@dataclass(frozen=True)
class _Part:
    """A part's centred LFT: A_c and the pieces of the LFT about it, and its eigenvector basis."""

    a_c: NDArray[Any]
    b_c: NDArray[Any]
    c_c: NDArray[Any]
    d_c: NDArray[Any]
    ux: NDArray[Any]
    uy: NDArray[Any]
    vx: NDArray[Any]
    vw: NDArray[Any]
    wk: NDArray[Any]
    t: NDArray[Any]
    ti: NDArray[Any]


def _part(m: LoopLFT, n: int, c: NDArray[np.float64]) -> _Part | None:
    q = m.k.shape[0]
    dl = c[m.channel_param]
    h = np.linalg.inv(np.eye(q) - dl[:, None] * m.k)
    g = np.linalg.inv(np.eye(q) - m.k * dl[None, :])
    mc = m.a0 + (m.lx * dl) @ np.linalg.solve(np.eye(q) - m.k * dl, m.rx) if q else m.a0
    u = m.lx @ h
    v = g @ m.rx
    a_c = mc[:n, :n]
    if not np.all(np.isfinite(mc)) or np.max(np.abs(np.linalg.eigvals(a_c))) >= 1.0:
        return None
    t, _ = block_basis(a_c)
    if not np.isfinite(np.linalg.cond(t)) or np.linalg.cond(t) > 1e8:
        t = np.eye(n, dtype=complex)
    return _Part(a_c, mc[:n, n:], mc[n:, :n], mc[n:, n:], u[:n], u[n:], v[:, :n], v[:, n:], m.k @ h, t,
                 np.linalg.inv(t))


def _cell(p: _Part, theta: float, w: NDArray[np.float64], h: float, channel_param: NDArray[np.int64],
          k: int, remainder: tuple[float, float],
          inherited: float = math.inf) -> tuple[float, float, float, float, float]:
    """``(value at the centre, bound over the cell, parameters' share, frequency's share, remainder's term)``.

    ``inherited``: the remainder's term bounded on a cell holding this one (valid here too: a
    bound over a larger set); recomputed only where it is not negligible (above 1e-4 of the bound).
    """
    n = p.a_c.shape[0]
    z = complex(math.cos(theta), math.sin(theta))
    ra = np.linalg.inv(z * np.eye(n) - p.a_c)
    rt = p.ti @ ra @ p.t
    vr = p.vx @ ra
    k_pp, k_ps, k_sp = p.wk + vr @ p.ux, -(vr @ p.t), p.ti @ ra @ p.ux
    # the frequency channels scaled as one block (sI commutes with any scaling): the cross terms
    # balanced, sigma^2 = ||w K_sp|| / (h ||K_ps||)
    n_ps, n_sp = float(np.linalg.norm(k_ps, 2)) * h, float(np.linalg.norm(k_sp, 2)) * float(np.max(w, initial=0.0))
    sigma = math.sqrt(n_sp / n_ps) if n_ps > 0 and n_sp > 0 else 1.0
    kk = np.vstack([np.hstack([k_pp, k_ps * sigma]), np.hstack([k_sp / sigma, -rt])])
    cr = p.c_c @ ra
    rb = ra @ p.b_c
    idx = np.concatenate([channel_param, np.full(n, k, dtype=np.int64)])
    widths = np.concatenate([w, [h]])
    # the state's response to an input v of the state equation, x = G v: the same LFT's other ports
    b_g = np.vstack([vr, p.ti @ ra / sigma])
    c_g = np.hstack([ra @ p.ux, -(ra @ p.t) * sigma])

    def sup(d: NDArray[Any], c: NDArray[Any], b: NDArray[Any]) -> tuple[float, float, float, float]:
        contrib, second = variation(LoopLFT(d.astype(complex), c, b, kk, idx), np.zeros(k + 1), widths)
        value = float(np.linalg.norm(d, 2))
        return value, value + float(np.sum(contrib)) + second, float(np.sum(contrib[:k])), float(contrib[k])

    b_t = np.vstack([p.vw + vr @ p.b_c, p.ti @ rb / sigma])
    c_t = np.hstack([p.uy + cr @ p.ux, -(cr @ p.t) * sigma])
    value, total, spar, sfreq = sup(p.d_c + cr @ p.b_c, c_t, b_t)
    ea, eb = remainder
    rem = 0.0
    if (ea > 0 or eb > 0) and math.isfinite(total) and inherited <= 1e-4 * total:
        rem = inherited
    elif (ea > 0 or eb > 0) and math.isfinite(total):
        # T_E - T = C G_E (E_A G B_w + E_B) with ||E_A|| <= ea, ||E_B|| <= eb, G_E = (I - G E_A)^-1 G:
        # |T_E - T| <= ||C G|| (ea ||G B_w|| + eb) / (1 - ea ||G||), each norm bounded over the cell
        g = sup(ra, c_g, b_g)[1]
        cg = sup(cr, c_t, b_g)[1]
        gb = sup(rb, c_g, b_t)[1]
        rem = min(inherited, cg * (ea * gb + eb) / (1 - ea * g) if ea * g < 1 else math.inf)
    total = total + rem
    if not math.isfinite(total):  # which side reaches the pole: the larger diagonal block of K' (scaled)
        share_s = h * float(np.linalg.norm(rt, 2))
        share_p = float(np.linalg.norm(w[channel_param][:, None] * k_pp, 2)) if k else 0.0
        sfreq, spar = (math.inf, 0.0) if share_s >= share_p else (0.0, math.inf)
    return value, 1.0001 * total, spar, sfreq, rem


def peak_bound(m: LoopLFT, n: int, k: int, remainder: tuple[float, float] = (0.0, 0.0), *, rel_tol: float = 0.01,
               max_cells: int = 20000) -> PeakBound:
    """A guaranteed bound of :math:`\\sup|T|` over the box :math:`|\\delta_i| \\le 1` and the circle (module docstring).

    Parameters
    ----------
    m : LoopLFT
        The loop's system matrix ``[[A, B_w], [C_z, D_z]]`` (one input, one output) as an LFT:
        ``a0`` (n + 1, n + 1), ``lx`` (n + 1, q), ``rx`` (q, n + 1), ``k`` (q, q).
    n : int
        States.
    k : int
        Parameters.
    remainder : (float, float)
        Bounds of the model error of the state matrix and of :math:`B_w` (2-norms) over the box.
    rel_tol : float
        Stop when the largest bound is within this of the largest value found.
    max_cells : int
        Budget of cells.
    """
    parts: dict[tuple[float, ...], _Part | None] = {}

    def part(c: NDArray[np.float64]) -> _Part | None:
        key = tuple(np.round(c, 12))
        if key not in parts:
            parts[key] = _part(m, n, c)
        return parts[key]

    heap: list[tuple[float, int, NDArray[np.float64], NDArray[np.float64], float, float, float, float, float]] = []
    counter = 0
    found = 0.0
    cells = 0

    def push(c: NDArray[np.float64], w: NDArray[np.float64], th: float, h: float, inherited: float = math.inf) -> bool:
        nonlocal counter, found, cells
        p = part(c)
        cells += 1
        if p is None:
            return False
        value, bound, spar, sfreq, rem = _cell(p, th, w, h, m.channel_param, k, remainder, inherited)
        found = max(found, value)
        bound = bound if math.isfinite(bound) else math.inf
        heapq.heappush(heap, (-bound, counter, c, w, th, h, spar, sfreq, rem))
        counter += 1
        return True

    edges = np.linspace(0.0, math.pi, FIRST_ARCS + 1)
    per_axis = max(1, round(FIRST_PARTS ** (1.0 / k))) if k else 1  # about FIRST_PARTS parts in all
    first = 2.0 / per_axis
    grid = np.array(np.meshgrid(*[np.linspace(-1 + first / 2, 1 - first / 2, per_axis)] * k)).reshape(k, -1).T \
        if k else np.zeros((1, 0))
    for c in grid:
        for a0, a1 in itertools.pairwise(edges):
            if not push(c, np.full(k, first / 2), 0.5 * (a0 + a1), 0.5 * (a1 - a0)):
                return PeakBound(math.inf, found, cells, True)
    while heap:
        top = -heap[0][0]
        if top <= (1 + rel_tol) * found:
            return PeakBound(top, found, cells, True)
        if cells >= max_cells:
            return PeakBound(top, found, cells, False)
        _, _, c, w, th, h, spar, sfreq, rem = heapq.heappop(heap)
        if k and spar >= sfreq and spar > 0:
            i = int(np.argmax(w))
            half = w.copy()
            half[i] *= 0.5
            for sgn in (-1.0, 1.0):
                cc = c.copy()
                cc[i] += sgn * half[i]
                if not push(cc, half, th, h, rem):
                    return PeakBound(math.inf, found, cells, True)
        else:
            for sgn in (-1.0, 1.0):
                if not push(c, w, th + sgn * 0.5 * h, 0.5 * h, rem):
                    return PeakBound(math.inf, found, cells, True)
    return PeakBound(found, found, cells, True)
