"""The compiled batch kernel: the loop of :mod:`segctrl.simulate.kernel`, compiled, in lanes.

For the ideal plant and a linear controller (:class:`DiscreteLinearForm`): numba compiles
the whole closed loop (controller, actuator limits, delay ring, noise, RK4 substeps, tip
check, metric accumulation) for blocks of :data:`LANES` runs, the blocks of a chunk split
between ``numba.get_num_threads()`` threads (the kernel releases the GIL; each thread gets
a contiguous range of blocks) and the runs of a block vectorized (the RK4 stages loop over
lanes innermost, with a branch-free sine/cosine, so LLVM emits SIMD code). Plain threads
instead of numba's ``parallel=True``: the same speed, a third of the first compilation
(about 5 s instead of 18 s), and no threading layer that must not be entered from two
threads at once. It follows
:func:`~segctrl.simulate.kernel.run_numpy` step for step, so the two agree to rounding (the
tests hold them to 1e-9), and a run's result does not depend on the chunk, lane or thread
it ran in (tested bitwise).

This module imports numba at import time: it is imported only by
:func:`~segctrl.simulate.closedloop.simulate_batch` when numba is installed. The compiled
code is cached on disk (``cache=True``), so only the first use on a machine pays for the
compilation.
"""

from __future__ import annotations

import itertools
import math
from typing import Any

import numba
import numpy as np
from numpy.typing import NDArray

from segctrl.constants import TIP_ANGLE
from segctrl.plant.equations import ideal_accel
from segctrl.sensors.law import encoder_reading, gyro_reading, specific_force
from segctrl.sensors.model import SENSOR_COLUMNS
from segctrl.simulate import metrics as M
from segctrl.simulate.kernel import IdealBatchRHS, KernelSetup
from segctrl.simulate.noise import GOLDEN, M1, M2, TWO_M53

__all__ = ["run_numba"]


_TIP = TIP_ANGLE
#: LLVM fast-math flags: contraction to FMA, reciprocal, no signed zeros, approximate functions -- but
#: NOT 'nnan'/'ninf': NaN marks a blown-up run as tipped and inf is a valid rate limit -- and NOT
#: 'reassoc': with it, the code compiled fresh in a process and the same code loaded from the on-disk
#: cache gave different sums (control_energy, final_x, ... at 1e-12), so a Monte Carlo worker that
#: compiled for itself disagreed bit-wise with one that loaded the cache.
_FASTMATH = {"contract", "arcp", "nsz", "afn"}
# the noise generator's constants are segctrl.simulate.noise's (one definition)
_GOLDEN, _M1, _M2, _TWO_M53 = GOLDEN, M1, M2, TWO_M53
_TWO_PI = 2.0 * math.pi
#: The ideal plant's accelerations (segctrl.plant.equations), inlined into the lane loop under the
#: kernel's fast-math flags: the same Python function as the numpy and casadi paths. numba's on-disk
#: cache is keyed on THIS file's timestamp only: after editing segctrl/plant/equations.py, touch this
#: file (and interval_numba.py) or clear __pycache__, or a stale compiled kernel is loaded.
_accel = numba.njit(inline="always", fastmath=_FASTMATH)(ideal_accel)
#: The sensor laws (segctrl.sensors.law), compiled from the numpy path's functions (same caching caveat).
_force = numba.njit(inline="always")(specific_force)
_gyro = numba.njit(inline="always")(gyro_reading)
_encoder = numba.njit(inline="always")(encoder_reading)
(_GSTD, _GBIAS, _GRW, _GSCALE, _GMAX, _ASTD, _ABIAS, _AMAX, _MH, _STILT, _CTILT, _ESTEP, _BSTEP, _BSTEP_T, _DROP_T,
 _DROP_END, _GRAV, _SSLOPE, _CSLOPE) = range(len(SENSOR_COLUMNS))
#: First noise channel of the sensors (segctrl.sensors.reading.SENSOR_NOISE_CHANNEL).
_SENSE_CH = 4

TIPPED, TIP_TIME, TIP_DIR, MAX_THETA, LAST_OUT = M.TIPPED, M.TIP_TIME, M.TIP_DIR, M.MAX_THETA, M.LAST_OUT
PEAK_F, PEAK_B, N_SAT, N_APPLIED, SPEED_SQ, ENERGY = M.PEAK_F, M.PEAK_B, M.N_SAT, M.N_APPLIED, M.SPEED_SQ, M.ENERGY
FINAL_X, FINAL_V = M.FINAL_X, M.FINAL_V
MAX_SPEED, TRACK_SQ, TRACK_N = M.MAX_SPEED, M.TRACK_SQ, M.TRACK_N
SET_TH_MIN, SET_TH_MAX, SET_F_MIN, SET_F_MAX, SET_N = M.SET_TH_MIN, M.SET_TH_MAX, M.SET_F_MIN, M.SET_F_MAX, M.SET_N
HOLD_V, HOLD_T = M.HOLD_V, M.HOLD_T


@numba.njit(cache=True, inline="always")
def _splitmix(x: np.uint64) -> np.uint64:  # pragma: no cover - compiled
    z = x + _GOLDEN
    z = (z ^ (z >> np.uint64(30))) * _M1
    z = (z ^ (z >> np.uint64(27))) * _M2
    return z ^ (z >> np.uint64(31))


@numba.njit(cache=True)
def _gauss(key: np.uint64, c: int) -> float:  # pragma: no cover - compiled
    h1 = _splitmix(key + np.uint64(2 * c) * _GOLDEN)
    h2 = _splitmix(key + np.uint64(2 * c + 1) * _GOLDEN)
    u1 = (float(h1 >> np.uint64(11)) + 1.0) * _TWO_M53
    u2 = (float(h2 >> np.uint64(11)) + 1.0) * _TWO_M53
    return math.sqrt(-2.0 * math.log(u1)) * math.cos(_TWO_PI * u2)


# fdlibm's __kernel_sin / __kernel_cos minimax coefficients on [-pi/4, pi/4] (error < 1 ulp there).
_S1, _S2, _S3 = -1.66666666666666324348e-01, 8.33333333332248946124e-03, -1.98412698298579493134e-04
_S4, _S5, _S6 = 2.75573137070700676789e-06, -2.50507602534068634195e-08, 1.58969099521155010221e-10
_C1, _C2, _C3 = 4.16666666666666019037e-02, -1.38888888888741095749e-03, 2.48015872894767294178e-05
_C4, _C5, _C6 = -2.75573143513906633035e-07, 2.08757232129817482790e-09, -1.13596475577881948265e-11
_PIO2_1 = 1.57079632673412561417e00  # first 33 bits of pi/2: n * _PIO2_1 is exact for |n| < 2^20
_PIO2_1T = 6.07710050650619224932e-11  # pi/2 - _PIO2_1
_INV_PIO2 = 6.36619772367581382433e-01


#: Runs per thread block. The kernel keeps the state of LANES runs in short arrays and loops over
#: them innermost, so LLVM vectorizes the RK4 stages across runs (AVX2/AVX-512) and overlaps their
#: dependency chains; each run's arithmetic is the same whatever lane it occupies (tested bitwise).
LANES = 16


@numba.njit(cache=True)
def _sincos_lane(x: float) -> tuple[float, float]:  # pragma: no cover - compiled
    """(sin x, cos x) with one shared range reduction, branch-free so that the lane loops vectorize:
    quadrant n = round(2x/pi), two-term Cody-Waite reduction (absolute error ~|n| 1e-21), fdlibm's
    kernels on [-pi/4, pi/4]. Measured within 2.3e-16 of libm for |x| < 1e4; the arguments here are
    pitch + lean angles (|x| < 2 while a run is upright)."""
    n = math.floor(x * _INV_PIO2 + 0.5)
    y = (x - n * _PIO2_1) - n * _PIO2_1T
    z = y * y
    sn = y + y * z * (_S1 + z * (_S2 + z * (_S3 + z * (_S4 + z * (_S5 + z * _S6)))))
    cs = 1.0 - 0.5 * z + z * z * (_C1 + z * (_C2 + z * (_C3 + z * (_C4 + z * (_C5 + z * _C6)))))
    q = int(n)
    odd = (q & 1) != 0
    s_sel = cs if odd else sn
    c_sel = sn if odd else cs
    s_sign = -1.0 if (q & 2) != 0 else 1.0
    c_sign = -1.0 if ((q + 1) & 2) != 0 else 1.0
    return s_sign * s_sel, c_sign * c_sel


@numba.njit(cache=True, fastmath=_FASTMATH)
def _stage(L, v, th, w, dv, dth, dw, hh, F, beta, push, b, a1, c, bg, lg, sa, ca, mgsa, ov, ow, oa, ob):
    """One RK4 stage on L lanes: state + hh * (dv, dth, dw) -> (ov, ow) = stage state's v, w and
    (oa, ob) = its accelerations (x_ddot, theta_ddot)."""
    for q in range(L):
        vs = v[q] + hh * dv[q]
        ts = th[q] + hh * dth[q]
        ws = w[q] + hh * dw[q]
        sp, cp = _sincos_lane(ts + beta[q])
        xdd, thdd = _accel(sp, cp, ws, F[q], push[q], b[q], a1[q], c[q], bg[q], lg[q], sa[q], ca[q], mgsa[q])
        ov[q] = vs
        ow[q] = ws
        oa[q] = xdd
        ob[q] = thdd


@numba.njit(cache=True, inline="always")
def _clip(v: float, limit: float) -> float:  # pragma: no cover - compiled
    return min(max(v, -limit), limit)


@numba.njit(cache=True, inline="always")
def _floor(v: float) -> float:  # pragma: no cover - compiled
    return math.floor(v)


@numba.njit(cache=True)
def _sense(sens, i, seed, k, t, xw, th, thd, xdd, thdd, walk, enc_last, y):  # pragma: no cover - compiled
    """The sensor vector of run i at sample k into y (4,), as segctrl.sensors.reading.SensorReader.read;
    returns the run's next (bias walk, last encoder reading)."""
    key = _splitmix(_splitmix(np.uint64(seed)) ^ np.uint64(k))
    bias = sens[i, _GBIAS] + walk + (sens[i, _BSTEP] if t >= sens[i, _BSTEP_T] else 0.0)
    # int(): typed int64; the literal channel would compile a second version of _gauss
    y[1] = _gyro(thd, bias, sens[i, _GSCALE], sens[i, _GSTD] * _gauss(key, int(_SENSE_CH)), sens[i, _GMAX],
                 _clip)
    f_t, f_n = _force(xdd, thdd, thd, math.sin(th), math.cos(th), sens[i, _SSLOPE], sens[i, _CSLOPE], sens[i, _MH],
                      sens[i, _GRAV], sens[i, _STILT], sens[i, _CTILT])
    y[2] = _clip(f_t + sens[i, _ABIAS] + sens[i, _ASTD] * _gauss(key, _SENSE_CH + 1), sens[i, _AMAX])
    y[3] = _clip(f_n + sens[i, _ABIAS] + sens[i, _ASTD] * _gauss(key, _SENSE_CH + 2), sens[i, _AMAX])
    enc = _encoder(xw, sens[i, _ESTEP], _floor)
    if t >= sens[i, _DROP_T] and t < sens[i, _DROP_END]:
        enc = enc_last
    y[0] = enc
    return walk + sens[i, _GRW] * _gauss(key, _SENSE_CH + 3), enc


@numba.njit(cache=True, nogil=True, error_model="numpy", fastmath=_FASTMATH)
def _kernel_lanes(blk_lo, blk_hi, consts, s0, Ac, Bc, Cc, Dc, u0, Aw, bz, z0, r_grid, lean, pf, pd, pt, noise_std,
                  seeds, delay, limits, band, dt, n_sub, K, record, track_start, raw, s_fin, tr_s, tr_u,
                  tr_y, sensed, sens, settle_start, hold_start):  # pragma: no cover
    n = s0.shape[0]
    nz = Ac.shape[0]
    n_push = pf.shape[1]
    h = dt / n_sub
    L = LANES
    for blk in range(blk_lo, blk_hi):
        i0 = blk * L
        idx = np.empty(L, np.int64)
        for q in range(L):
            idx[q] = min(i0 + q, n - 1)  # padding lanes repeat the last run; their results are dropped
        b, a1, c, bg = np.empty(L), np.empty(L), np.empty(L), np.empty(L)
        lg, sa, ca, mgsa = np.empty(L), np.empty(L), np.empty(L), np.empty(L)
        x, v, th, w = np.empty(L), np.empty(L), np.empty(L), np.empty(L)
        for q in range(L):
            i = idx[q]
            b[q], a1[q], c[q], bg[q] = consts[i, 0], consts[i, 1], consts[i, 2], consts[i, 3]
            lg[q], sa[q], ca[q], mgsa[q] = consts[i, 4], consts[i, 5], consts[i, 6], consts[i, 7]
            x[q], v[q], th[q], w[q] = s0[i, 0], s0[i, 1], s0[i, 2], s0[i, 3]
        z = np.empty((L, nz))
        for q in range(L):
            for a in range(nz):
                z[q, a] = z0[a]
        zn = np.empty(nz)
        d_max = 0
        any_noise = False
        any_push = False
        for q in range(L):
            i = idx[q]
            d_max = max(d_max, delay[i])
            for m in range(4):
                if noise_std[i, m] > 0.0:
                    any_noise = True
            for p in range(n_push):
                if pf[i, p] != 0.0:
                    any_push = True
        ring = np.zeros((L, d_max + 1, 4))
        y = np.empty(4)
        wv = np.empty(5)
        u = np.empty(2)
        us = np.empty(2)
        up = np.zeros((L, 2))
        F, beta, push = np.zeros(L), np.empty(L), np.zeros(L)
        walk, enc_last = np.zeros(L), np.zeros(L)
        for q in range(L):
            beta[q] = lean[0]  # the input held before the first command: no thrust, the rider's lean
        alive = np.ones(L, np.bool_)
        abs_old = np.empty(L)
        r_max = np.empty(L)
        last_out = np.full(L, -1.0)
        tipped, tip_time, tip_dir = np.zeros(L), np.full(L, math.inf), np.zeros(L)
        peak_f, peak_b, n_sat, n_app = np.zeros(L), np.zeros(L), np.zeros(L), np.zeros(L)
        sp_sq, energy = np.zeros(L), np.zeros(L)
        v_max, tr_sq, tr_n = np.zeros(L), np.zeros(L), np.zeros(L)
        st_lo, st_hi = np.full(L, math.inf), np.full(L, -math.inf)
        sf_lo, sf_hi, st_n = np.full(L, math.inf), np.full(L, -math.inf), np.zeros(L)
        hold_v, hold_t = np.zeros(L), np.full(L, math.nan)
        for q in range(L):
            abs_old[q] = abs(th[q])
            r_max[q] = abs_old[q]
        k1v, k1w, k1a, k1b = np.empty(L), np.empty(L), np.empty(L), np.empty(L)
        k2v, k2w, k2a, k2b = np.empty(L), np.empty(L), np.empty(L), np.empty(L)
        k3v, k3w, k3a, k3b = np.empty(L), np.empty(L), np.empty(L), np.empty(L)
        k4v, k4w, k4a, k4b = np.empty(L), np.empty(L), np.empty(L), np.empty(L)
        zero = np.zeros(L)
        n_alive = L
        for k in range(K + 1):
            t = k * dt
            for q in range(L):
                if not alive[q]:
                    continue
                i = idx[q]
                if abs(th[q]) > band:
                    last_out[q] = float(k)
                if sensed:  # the sensors read the state and its accelerations under the held input
                    sp, cp = math.sin(th[q] + beta[q]), math.cos(th[q] + beta[q])
                    xdd, thdd = _accel(sp, cp, w[q], F[q], push[q], b[q], a1[q], c[q], bg[q], lg[q], sa[q], ca[q],
                                       mgsa[q])
                    walk[q], enc_last[q] = _sense(sens, i, seeds[i], k, t, x[q], th[q], w[q], xdd, thdd, walk[q],
                                                  enc_last[q], y)
                else:
                    y[0], y[1], y[2], y[3] = x[q], v[q], th[q], w[q]
                if any_noise and not sensed:
                    key = _splitmix(_splitmix(np.uint64(seeds[i])) ^ np.uint64(k))
                    for m in range(4):
                        y[m] += noise_std[i, m] * _gauss(key, m)
                D = delay[i]
                if D > 0:
                    slot = k % (D + 1)
                    for m in range(4):
                        ring[q, slot, m] = y[m]
                    src = (k - D if k - D > 0 else 0) % (D + 1)
                    for m in range(4):
                        y[m] = ring[q, src, m]
                r = r_grid[i, k]
                for m in range(4):
                    wv[m] = y[m]
                wv[4] = r
                for m in range(2):
                    acc = u0[m]
                    for j in range(5):
                        acc += Dc[m, j] * wv[j]
                    for j in range(nz):
                        acc += Cc[m, j] * z[q, j]
                    u[m] = acc
                lo0, hi0, lo1, hi1 = u[0], u[0], u[1], u[1]
                if k > 0:
                    lo0, hi0 = up[q, 0] - limits[i, 2] * dt, up[q, 0] + limits[i, 2] * dt
                    lo1, hi1 = up[q, 1] - limits[i, 3] * dt, up[q, 1] + limits[i, 3] * dt
                us[0] = min(max(min(max(u[0], lo0), hi0), -limits[i, 0]), limits[i, 0])
                us[1] = min(max(min(max(u[1], lo1), hi1), -limits[i, 1]), limits[i, 1])
                for a in range(nz):
                    acc = 0.0
                    for j in range(nz):
                        acc += Ac[a, j] * z[q, j]
                    for j in range(5):
                        acc += Bc[a, j] * wv[j]
                    acc += Aw[a, 0] * (us[0] - u[0]) + Aw[a, 1] * (us[1] - u[1])
                    zn[a] = acc + bz[a]
                for a in range(nz):
                    z[q, a] = zn[a]
                if record and i0 + q < n:
                    tr_s[i, k, 0], tr_s[i, k, 1], tr_s[i, k, 2], tr_s[i, k, 3] = x[q], v[q], th[q], w[q]
                    tr_u[i, k, 0], tr_u[i, k, 1] = us[0], us[1]
                    for m in range(4):
                        tr_y[i, k, m] = y[m]
                if k == K:
                    continue
                if us[0] != u[0] or us[1] != u[1]:
                    n_sat[q] += 1.0
                n_app[q] += 1.0
                peak_f[q] = max(peak_f[q], abs(us[0]))
                peak_b[q] = max(peak_b[q], abs(us[1]))
                sp_sq[q] += (v[q] - r) ** 2
                energy[q] += us[0] * us[0] * dt
                v_max[q] = max(v_max[q], abs(v[q]))
                if k >= track_start[i]:
                    tr_sq[q] += (v[q] - r) ** 2
                    tr_n[q] += 1.0
                if k >= settle_start[i]:  # the settling window (segctrl.simulate.metrics.accumulate_late)
                    st_lo[q] = min(st_lo[q], th[q])
                    st_hi[q] = max(st_hi[q], th[q])
                    sf_lo[q] = min(sf_lo[q], us[0])
                    sf_hi[q] = max(sf_hi[q], us[0])
                    st_n[q] += 1.0
                if k == hold_start:
                    hold_v[q] = abs(v[q])
                    hold_t[q] = k * dt
                up[q, 0], up[q, 1] = us[0], us[1]
                F[q] = us[0]
                beta[q] = us[1] + lean[k]
            if k == K:
                break
            push_on = False
            if any_push:
                for q in range(L):
                    i = idx[q]
                    for p in range(n_push):
                        if pf[i, p] != 0.0 and pt[i, p] < t + dt and pt[i, p] + pd[i, p] > t:
                            push_on = True
            if not push_on:
                for q in range(L):
                    push[q] = 0.0
            for jj in range(n_sub):
                ts = t + jj * h
                if push_on:
                    for q in range(L):
                        i = idx[q]
                        acc = 0.0
                        for p in range(n_push):
                            ov = min(ts + h, pt[i, p] + pd[i, p]) - max(ts, pt[i, p])
                            if ov > 0.0:
                                acc += pf[i, p] * ov
                        push[q] = acc / h
                _stage(L, v, th, w, zero, zero, zero, 0.0, F, beta, push, b, a1, c, bg, lg, sa, ca, mgsa,
                       k1v, k1w, k1a, k1b)
                _stage(L, v, th, w, k1a, k1w, k1b, 0.5 * h, F, beta, push, b, a1, c, bg, lg, sa, ca, mgsa,
                       k2v, k2w, k2a, k2b)
                _stage(L, v, th, w, k2a, k2w, k2b, 0.5 * h, F, beta, push, b, a1, c, bg, lg, sa, ca, mgsa,
                       k3v, k3w, k3a, k3b)
                _stage(L, v, th, w, k3a, k3w, k3b, h, F, beta, push, b, a1, c, bg, lg, sa, ca, mgsa,
                       k4v, k4w, k4a, k4b)
                sixth = h / 6.0
                for q in range(L):
                    if not alive[q]:
                        continue
                    xn = x[q] + sixth * (k1v[q] + 2.0 * (k2v[q] + k3v[q]) + k4v[q])
                    vn = v[q] + sixth * (k1a[q] + 2.0 * (k2a[q] + k3a[q]) + k4a[q])
                    tn = th[q] + sixth * (k1w[q] + 2.0 * (k2w[q] + k3w[q]) + k4w[q])
                    wn = w[q] + sixth * (k1b[q] + 2.0 * (k2b[q] + k3b[q]) + k4b[q])
                    abs_new = abs(tn)
                    if not abs_new < _TIP:
                        denom = abs_new - abs_old[q]
                        frac = (_TIP - abs_old[q]) / denom if (denom > 0.0 and math.isfinite(denom)) else 1.0
                        frac = min(max(frac, 0.0), 1.0)
                        xn = x[q] + frac * (xn - x[q])
                        vn = v[q] + frac * (vn - v[q])
                        wn = w[q] + frac * (wn - w[q])
                        tip_dir[q] = 1.0 if tn > 0 else -1.0
                        tn = th[q] + frac * (tn - th[q])
                        tipped[q], tip_time[q] = 1.0, ts + frac * h
                        abs_new = _TIP
                        alive[q] = False
                        n_alive -= 1
                    r_max[q] = max(r_max[q], abs_new)
                    x[q], v[q], th[q], w[q] = xn, vn, tn, wn
                    abs_old[q] = abs_new
            if n_alive == 0:
                break
        for q in range(L):
            i = i0 + q
            if i >= n:
                continue
            raw[i, TIPPED], raw[i, TIP_TIME], raw[i, TIP_DIR] = tipped[q], tip_time[q], tip_dir[q]
            raw[i, MAX_THETA], raw[i, LAST_OUT] = r_max[q], last_out[q]
            raw[i, PEAK_F], raw[i, PEAK_B], raw[i, N_SAT], raw[i, N_APPLIED] = peak_f[q], peak_b[q], n_sat[q], n_app[q]
            raw[i, SPEED_SQ], raw[i, ENERGY], raw[i, FINAL_X], raw[i, FINAL_V] = sp_sq[q], energy[q], x[q], v[q]
            raw[i, MAX_SPEED], raw[i, TRACK_SQ], raw[i, TRACK_N] = v_max[q], tr_sq[q], tr_n[q]
            raw[i, SET_TH_MIN], raw[i, SET_TH_MAX], raw[i, SET_N] = st_lo[q], st_hi[q], st_n[q]
            raw[i, SET_F_MIN], raw[i, SET_F_MAX] = sf_lo[q], sf_hi[q]
            raw[i, HOLD_V], raw[i, HOLD_T] = hold_v[q], hold_t[q]
            s_fin[i, 0], s_fin[i, 1], s_fin[i, 2], s_fin[i, 3] = x[q], v[q], th[q], w[q]


def _bz(form: Any) -> NDArray[np.float64]:
    """The form's constant state-update term (zeros where the form has none)."""
    return np.zeros(form.Ac.shape[0]) if form.bz is None else np.asarray(form.bz, dtype=float).reshape(form.Ac.shape[0])


def _run_blocks(n: int, args: tuple[Any, ...]) -> None:
    """Run the kernel's blocks of LANES runs, split into contiguous ranges over the threads."""
    n_blocks = (n + LANES - 1) // LANES
    threads = max(1, min(int(numba.get_num_threads()), n_blocks))
    if threads == 1:
        _kernel_lanes(0, n_blocks, *args)
        return
    from concurrent.futures import ThreadPoolExecutor

    edges = np.linspace(0, n_blocks, threads + 1).round().astype(np.int64)
    with ThreadPoolExecutor(max_workers=threads, thread_name_prefix="segctrl-kernel") as pool:
        jobs = [pool.submit(_kernel_lanes, int(lo), int(hi), *args) for lo, hi in itertools.pairwise(edges)]
        for job in jobs:
            job.result()


def run_numba(setup: KernelSetup, plant: IdealBatchRHS, form: Any, *, record: bool = False) -> dict[str, Any]:
    """The compiled kernel; same inputs and outputs as :func:`~segctrl.simulate.kernel.run_numpy`.

    Parameters
    ----------
    setup : KernelSetup
    plant : IdealBatchRHS
        The ideal plant's per-run constants.
    form : DiscreteLinearForm
    record : bool
        Keep trajectories (NaN after a tip).
    """
    n, K = setup.n, setup.n_steps
    form = form.fold_constant()  # a constant state-update term bz (PID setpoint) -> one state at 1
    raw = M.new_raw(n)
    s_fin = np.empty((n, 4))
    shape = (n, K + 1) if record else (1, 1)
    tr_s, tr_u, tr_y = np.full((*shape, 4), np.nan), np.full((*shape, 2), np.nan), np.full((*shape, 4), np.nan)
    f64 = np.float64
    args = (np.ascontiguousarray(plant.constants(n)), np.ascontiguousarray(setup.s0, dtype=f64),
            np.ascontiguousarray(form.Ac, dtype=f64), np.ascontiguousarray(form.Bc, dtype=f64),
            np.ascontiguousarray(form.Cc, dtype=f64), np.ascontiguousarray(form.Dc, dtype=f64),
            np.ascontiguousarray(form.u0, dtype=f64), np.ascontiguousarray(form.Aw, dtype=f64),
            np.ascontiguousarray(_bz(form), dtype=f64),
            np.ascontiguousarray(form.z0, dtype=f64), np.ascontiguousarray(setup.r_grid, dtype=f64),
            np.ascontiguousarray(setup.lean_grid, dtype=f64), np.ascontiguousarray(setup.push_force, dtype=f64),
            np.ascontiguousarray(setup.push_duration, dtype=f64), np.ascontiguousarray(setup.push_time, dtype=f64),
            np.ascontiguousarray(setup.noise_std, dtype=f64), np.ascontiguousarray(setup.noise_seed, dtype=np.int64),
            np.ascontiguousarray(setup.delay, dtype=np.int64), np.ascontiguousarray(setup.limits, dtype=f64),
            float(setup.band), float(setup.dt), int(setup.n_sub), int(K), bool(record),
            np.ascontiguousarray(setup.track_start_or_never(), dtype=np.int64), raw, s_fin, tr_s, tr_u, tr_y,
            setup.sensors is not None,
            np.ascontiguousarray(np.zeros((1, len(SENSOR_COLUMNS))) if setup.sensors is None else setup.sensors,
                                 dtype=f64),
            np.ascontiguousarray(setup.settle_start_or_never(), dtype=np.int64), int(setup.hold_start))
    _run_blocks(n, args)
    out: dict[str, Any] = {"raw": raw, "s_final": s_fin, "y_final": s_fin}
    if record:
        out.update(states=tr_s, inputs=tr_u, measurements=tr_y)
    return out
