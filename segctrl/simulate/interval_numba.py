"""One controller interval of one run on the ideal plant, compiled: the single-run fast path.

A controller without a linear form (the MPCs) is stepped from Python, one run at a time,
so :func:`~segctrl.simulate.kernel.run_numpy` runs with n = 1. There, numpy's per-call
overhead on arrays of one row made the plant's RK4 substeps (four right-hand sides per
millisecond) cost more than the controller itself. :func:`ideal_interval` does the
``n_sub`` substeps of one sample interval in one compiled call, with the same arithmetic
in the same order as :meth:`~segctrl.simulate.kernel.IdealBatchRHS.rhs`, the kernel's
push average and its tip check (so the result agrees with the numpy loop to rounding;
tested to 1e-12).

This module imports numba at import time; :mod:`segctrl.simulate.kernel` imports it
only when numba is installed.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from segctrl.constants import TIP_ANGLE
from segctrl.plant.equations import ideal_accel

__all__ = ["ideal_interval"]

_TIP = TIP_ANGLE
#: The ideal plant's accelerations (segctrl.plant.equations), the numpy path's own function, inlined.
#: (The on-disk cache is keyed on this file's timestamp: touch it after editing equations.py.)
_accel = numba.njit(inline="always")(ideal_accel)


@numba.njit(cache=True)
def _rhs(x_d: float, th: float, th_d: float, F: float, beta: float, push: float,
         k: np.ndarray) -> tuple[float, float, float, float]:  # pragma: no cover - compiled
    phi = th + beta
    xdd, thdd = _accel(math.sin(phi), math.cos(phi), th_d, F, push, k[0], k[1], k[2], k[3], k[4], k[5], k[6], k[7])
    return x_d, xdd, th_d, thdd


@numba.njit(cache=True)
def ideal_interval(s: np.ndarray, F: float, beta: float, k: np.ndarray, pf: np.ndarray, pd: np.ndarray,
                   pt: np.ndarray, t: float, h: float, n_sub: int, push_on: bool,
                   abs_old: float) -> tuple[np.ndarray, float, float, float, float, float]:  # pragma: no cover
    """Integrate one run over one controller interval (``n_sub`` RK4 substeps of ``h`` s).

    Parameters
    ----------
    s : ndarray of shape (4,)
        Plant state [x, x_dot, theta, theta_dot] (m, m/s, rad, rad/s) at time ``t``.
    F, beta : float
        Held inputs: thrust (N) and lean (rad, the rider's lean included).
    k : ndarray of shape (8,)
        The run's constants (:meth:`~segctrl.simulate.kernel.IdealBatchRHS.constants`).
    pf, pd, pt : ndarray of shape (P,)
        The run's pushes: force (N), duration (s), start time (s).
    t, h : float
        Interval start and substep (s).
    n_sub : int
    push_on : bool
        Whether any push overlaps this interval (else the push is 0).
    abs_old : float
        |theta| at ``t`` (rad), for the interpolated tip time.

    Returns
    -------
    tuple
        (state at the end, or frozen at the tip; |theta| there; max |theta| over the
        substeps; tipped 1.0/0.0; tip time (s); tip direction +1/-1).
    """
    x, v, th, w = s[0], s[1], s[2], s[3]
    hh, sixth = 0.5 * h, h / 6.0
    max_abs = 0.0
    for j in range(n_sub):
        ts = t + j * h
        push = 0.0
        if push_on:
            acc = 0.0
            for q in range(pf.shape[0]):
                ov = min(ts + h, pt[q] + pd[q]) - max(ts, pt[q])
                acc += pf[q] * max(ov, 0.0)
            push = acc / h
        d1 = _rhs(v, th, w, F, beta, push, k)
        d2 = _rhs(v + hh * d1[1], th + hh * d1[2], w + hh * d1[3], F, beta, push, k)
        d3 = _rhs(v + hh * d2[1], th + hh * d2[2], w + hh * d2[3], F, beta, push, k)
        d4 = _rhs(v + h * d3[1], th + h * d3[2], w + h * d3[3], F, beta, push, k)
        xn = x + sixth * (d1[0] + 2.0 * (d2[0] + d3[0]) + d4[0])
        vn = v + sixth * (d1[1] + 2.0 * (d2[1] + d3[1]) + d4[1])
        thn = th + sixth * (d1[2] + 2.0 * (d2[2] + d3[2]) + d4[2])
        wn = w + sixth * (d1[3] + 2.0 * (d2[3] + d3[3]) + d4[3])
        abs_new = abs(thn)
        if not abs_new < _TIP:  # NaN counts as tipped
            denom = abs_new - abs_old
            frac = (_TIP - abs_old) / denom if (math.isfinite(denom) and denom > 0) else 1.0
            frac = min(max(frac, 0.0), 1.0)
            out = np.empty(4)
            out[0] = x + frac * (xn - x)
            out[1] = v + frac * (vn - v)
            out[2] = th + frac * (thn - th)
            out[3] = w + frac * (wn - w)
            return out, _TIP, max(max_abs, _TIP), 1.0, ts + frac * h, 1.0 if thn > 0 else -1.0
        max_abs = max(max_abs, abs_new)
        x, v, th, w = xn, vn, thn, wn
        abs_old = abs_new
    out = np.empty(4)
    out[0], out[1], out[2], out[3] = x, v, th, w
    return out, abs_old, max_abs, 0.0, 0.0, 0.0


@numba.njit(cache=True)
def ideal_intervals(s: np.ndarray, F: np.ndarray, beta: np.ndarray, k: np.ndarray, pf: np.ndarray, pd: np.ndarray,
                    pt: np.ndarray, t: float, h: float, n_sub: int, push_on: bool, abs_old: np.ndarray,
                    alive: np.ndarray) -> tuple[np.ndarray, ...]:  # pragma: no cover - compiled
    """:func:`ideal_interval` for every run of a chunk that is still upright, in one call.

    Parameters
    ----------
    s : ndarray of shape (n, 4)
    F, beta : ndarray of shape (n,)
    k : ndarray of shape (n, 8)
    pf, pd, pt : ndarray of shape (n, P)
    t, h, n_sub, push_on
        As for :func:`ideal_interval`.
    abs_old : ndarray of shape (n,)
    alive : ndarray of bool of shape (n,)
        Runs to integrate (the others are returned as they are).

    Returns
    -------
    tuple of ndarray
        Per run, as :func:`ideal_interval`'s tuple: states (n, 4), |theta| (n,), max |theta| (n,),
        tipped, tip time, tip direction (n,). Each run's numbers are those of its own
        :func:`ideal_interval` call (no run depends on another).
    """
    n = s.shape[0]
    s_out = s.copy()
    a_out = abs_old.copy()
    mx = np.zeros(n)
    tip = np.zeros(n)
    t_tip = np.zeros(n)
    d_tip = np.zeros(n)
    for i in range(n):
        if not alive[i]:
            continue
        si, ai, mi, ti, tti, di = ideal_interval(s[i], F[i], beta[i], k[i], pf[i], pd[i], pt[i], t, h, n_sub,
                                                 push_on, abs_old[i])
        for j in range(4):  # element by element: a slice assignment compiles numba's shape-error message
            s_out[i, j] = si[j]
        a_out[i], mx[i], tip[i], t_tip[i], d_tip[i] = ai, mi, ti, tti, di
    return s_out, a_out, mx, tip, t_tip, d_tip
