r"""Classical and disk margins of a SISO loop transfer L (negative unity feedback).

The loop is closed as ``u = -L u`` (so the closed loop is stable iff ``1 + L`` has no
zeros in the unstable region); break a MIMO loop at one channel with the others closed
(:func:`segctrl.analysis.loops.state_feedback_loop`, :func:`segctrl.analysis.loops.input_loop`)
before calling :func:`loop_margins`.

Everything is computed from the frequency response of L with the modes it cannot see
removed (uncontrollable or unobservable by the scale-invariant staircase of
:mod:`segctrl.analysis.reduction`; listed as ``hidden_modes``), on a dense logarithmic grid
(at least 4000 points and 300 per decade, spanning two decades beyond every pole and zero,
with extra points across lightly damped ones, plus omega = 0, the Nyquist frequency pi/dt
of a discrete loop, and omega -> infinity), refined with Brent's method (crossings) and a
bounded scalar search (peaks); the points are evaluated by
:class:`segctrl.analysis.pointwise.TransferEvaluator`, prepared once per loop. The
reduction is always cross-checked against the unreduced loop on the same grid and at
every crossing and peak: if the sensitivities 1/(1 + L) differ by more than
:data:`REDUCTION_TOL` (1e-6), the unreduced loop is used, nothing is reported hidden
and ``reduction_rejected`` is True (``reduction`` holds the numbers). A pure delay
(``delay=``) is exact: :math:`e^{-j\omega\tau}` in the response, the Nyquist
criterion for closed-loop stability (continuous), :math:`z^{-k}` states (discrete):

* gain margins: at every frequency where L is real and negative (``Im L = 0``,
  ``Re L < 0``, including omega = 0, pi/dt, inf) the gain ``k = -1/Re L`` puts a
  closed-loop pole on the stability boundary. The upper margin is the smallest such
  k > 1, the lower the largest k < 1 (an open-loop unstable plant, such as the
  transporter, has one: LQR's is 1/2). ``gain_margin_db`` is the one nearer to 0 dB
  (negative: a gain reduction);
* phase margin at each gain crossover ``|L| = 1``: ``180 + angle L`` (deg) wrapped into
  (-180, 180]; the reported one has the smallest magnitude; the delay margin is
  ``min(PM_i mod 360) / omega_i`` (s) over all crossovers;
* disk margin (skew sigma, default 0): :math:`\alpha = 1/\max_\omega|S + (\sigma-1)/2|`
  (Seiler, Packard & Gahinet 2020), with its gain range and phase margin from
  :math:`\cos\phi = (8 - a^2 - b^2)/(8 + 2ab)`, :math:`a = \alpha(1-\sigma)`,
  :math:`b = \alpha(1+\sigma)` (for sigma = 0, :math:`2\arctan(\alpha/2)`);
* ``Ms = max|S|``, ``Mt = max|T|`` and ``stability_margin = min|1 + L| = 1/Ms``, with
  omega -> infinity included: python-control 0.10.2's ``stability_margins`` returns
  inf for an LQR loop, whose true value is exactly 1 (Kalman's return-difference
  inequality :math:`|1 + L(j\omega)| \ge 1`, approached as omega -> infinity).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from segctrl.analysis._common import as_model, continuous_equivalent, fmt_complex
from segctrl.analysis.eigen import classify
from segctrl.analysis.pointwise import BALANCE_COND, SINGULAR_COND, TransferEvaluator  # noqa: F401 (re-exported)
from segctrl.analysis.reduction import reduce_loop
from segctrl.analysis.transfer import invariant_zeros
from segctrl.errors import ParameterError

__all__ = ["BODE_GRID_POINTS", "MarginsResult", "bode_grid", "disk_margin", "frequency_response", "loop_margins",
           "margin_grid", "minimal_realization", "refine_peak", "s_features"]

_GRID_POINTS = 4000

#: Points of the Bode and Nyquist figures' grid (:func:`bode_grid`), the report's and the studio's.
BODE_GRID_POINTS = 500


def bode_grid(dt: float, n: int = BODE_GRID_POINTS) -> NDArray[np.float64]:
    """The Bode and Nyquist figures' frequency grid (rad/s): ``n`` points, log-spaced from
    0.01 rad/s to just below the Nyquist frequency pi/dt (``dt`` in s)."""
    return np.logspace(-2, np.log10(0.999 * np.pi / dt), n)


def _siso(L: Any, discrete_dt: float | None) -> tuple[NDArray[np.float64], ...]:
    m = as_model(L)
    if m.n_inputs != 1 or m.n_outputs != 1:
        raise ParameterError(
            f"loop_margins needs a SISO loop, got {m.n_outputs} outputs x {m.n_inputs} inputs: break the "
            "loop at one channel with the others closed (state_feedback_loop(model, K, input_index=i) "
            "or input_loop(plant, form, input_index=i))"
        )
    dt = m.dt if discrete_dt is None else float(discrete_dt)
    if dt is not None and not (np.isfinite(dt) and dt > 0):
        raise ParameterError(f"discrete_dt = {dt!r}: must be > 0 s")
    return m.A, m.B, m.C, m.D, dt  # type: ignore[return-value]


def _siso_arrays(A: Any, B: Any, C: Any, D: Any) -> tuple[NDArray[np.float64], ...]:
    """A (n, n), B (n, 1), C (1, n) and d of a SISO realization, with the shapes checked."""
    A = np.atleast_2d(np.asarray(A, dtype=float)) if np.size(A) else np.zeros((0, 0))
    n = A.shape[0]
    if A.ndim != 2 or A.shape[1] != n:
        raise ParameterError(f"A: shape {A.shape}: must be square (n, n)")
    B = np.asarray(B, dtype=float)
    C = np.asarray(C, dtype=float)
    D = np.asarray(D, dtype=float)
    if B.size != n or (B.ndim == 2 and B.shape[1] != 1):
        raise ParameterError(f"B: shape {B.shape}: must be ({n}, 1) for A of shape {A.shape} (one input)")
    if C.size != n or (C.ndim == 2 and C.shape[0] != 1):
        raise ParameterError(f"C: shape {C.shape}: must be (1, {n}) for A of shape {A.shape} (one output)")
    if D.size != 1:
        raise ParameterError(f"D: shape {D.shape}: must be (1, 1) (one input, one output)")
    return A, B.reshape(n, 1), C.reshape(1, n), D.reshape(1, 1)


def delay_factor(omega: Any, delay: float) -> NDArray[np.complex128]:
    """:math:`e^{-j\\omega\\tau}` (exact) for a delay tau (s); 1 for tau = 0, NaN at omega = inf."""
    omega = np.asarray(omega, dtype=float)
    if delay == 0:
        return np.ones(omega.shape, dtype=complex)
    with np.errstate(invalid="ignore"):
        out = np.exp(-1j * np.where(np.isfinite(omega), omega, 0.0) * delay)
    return np.where(np.isfinite(omega), out, complex(np.nan, np.nan))


def check_delay(delay: Any, dt: float | None, what: str = "delay") -> float:
    """A pure delay (s): finite and >= 0; for a discrete loop a whole number of samples."""
    if isinstance(delay, bool) or not isinstance(delay, (int, float, np.integer, np.floating)) \
            or not math.isfinite(float(delay)) or float(delay) < 0:
        raise ParameterError(f"{what} = {delay!r}: must be a finite number of seconds >= 0")
    tau = float(delay)
    if dt is not None and tau > 0:
        k = tau / dt
        if abs(k - round(k)) > 1e-9 * max(1.0, k):
            raise ParameterError(
                f"{what} = {tau!r} s on a discrete loop (dt = {dt:g} s) is not a whole number of samples "
                f"({k:.6g}): a fractional sample needs the plant, not its sampled loop; build the loop "
                "with input_loop(plant, form, delay=...) (exact ZOH with the fractional part)")
    return tau


def frequency_response(A: Any, B: Any, C: Any, D: Any, omega: Any, dt: float | None = None, *,
                       delay: float = 0.0) -> NDArray[np.complex128]:
    r"""SISO frequency response :math:`L(j\omega)`, or :math:`L(e^{j\omega\,dt})` when discrete.

    :math:`L(s) = C (sI - A)^{-1} B + D`, evaluated by solving :math:`(sI - A)x = B` at each
    point (no inverse; a triangular solve on the realization's Schur form, refined on A
    itself: :class:`segctrl.analysis.pointwise.TransferEvaluator`), times the exact delay
    factor :math:`e^{-j\omega\tau}` if a delay is given (continuous: no Pade approximation;
    discrete: :math:`z^{-k}`, tau = k dt).

    Parameters
    ----------
    A, B, C, D : array_like of shapes (n, n), (n, 1), (1, n), (1, 1)
        A SISO state-space realization (B and C may be flat, D a scalar).
    omega : array_like of shape (k,), or float
        Frequencies (rad/s); ``inf`` is allowed.
    dt : float, optional
        Sample time (s) of a discrete system; None for a continuous one.
    delay : float
        Pure delay tau (s) in series with L; on a discrete system a whole number of samples.

    Returns
    -------
    ndarray of omega's shape, complex
        The response. At omega = inf a continuous system gives D (the limit of L as
        omega -> inf; with a delay, 0 if D = 0 and NaN otherwise), a discrete one NaN
        (:math:`e^{j\omega dt}` has no limit). Where :math:`sI - A` is singular or
        ill-conditioned (condition number >= 1e14 on the given and on the balanced
        realization: a pole on the axis, or a mode that cancels with a zero there), the
        value is NaN.

    Raises
    ------
    ParameterError
        Mismatched shapes, dt not a finite number > 0, or a bad delay.
    """
    return response_function(A, B, C, D, dt, delay=delay)(omega)


def response_function(A: Any, B: Any, C: Any, D: Any, dt: float | None = None, *,
                      delay: float = 0.0) -> Callable[[Any], NDArray[np.complex128]]:
    """:func:`frequency_response` of one realization as a function of omega, prepared once.

    The checks run and the realization is reduced (:class:`segctrl.analysis.pointwise.TransferEvaluator`)
    once; ``response_function(A, B, C, D, dt, delay=tau)(omega)`` equals
    ``frequency_response(A, B, C, D, omega, dt, delay=tau)``. For many evaluations of one
    loop (root finding, peak searches).
    """
    A, B, C, D = _siso_arrays(A, B, C, D)
    if dt is not None and not (np.isfinite(dt) and dt > 0):
        raise ParameterError(f"dt = {dt!r}: must be a sample time > 0 s, or None for a continuous system")
    tau = check_delay(delay, dt)
    d = float(D[0, 0])
    ev = TransferEvaluator(A, B, C, d) if A.shape[0] else None

    def Lw(omega: Any) -> NDArray[np.complex128]:
        omega = np.asarray(omega, dtype=float)
        shape = omega.shape
        omega = omega.reshape(-1)
        out = np.full(omega.shape, complex(np.nan, np.nan))
        if dt is None:
            out[np.isposinf(omega) | np.isneginf(omega)] = d if (tau == 0 or d == 0) else complex(np.nan, np.nan)
        fin = np.isfinite(omega)
        s = np.exp(1j * omega[fin] * dt) if dt is not None else 1j * omega[fin]
        vals = ev(s) if ev is not None else np.full(s.shape, complex(d))
        out[fin] = vals * delay_factor(omega[fin], tau)
        return out.reshape(shape)

    return Lw


def minimal_realization(A: NDArray[np.float64], B: NDArray[np.float64], C: NDArray[np.float64]
                        ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Drop the uncontrollable, then the unobservable, modes (same transfer).

    The number of modes removed is decided on the balanced realization by an orthogonal
    staircase (scale-invariant; :mod:`segctrl.analysis.reduction`, tolerance
    ``n eps ||[A B]||_1``); the realization kept is the orthogonal projection on the
    controllable (then observable) subspace. Hidden modes on the stability boundary (e.g.
    an unreferenced position at z = 1) would otherwise make the frequency response
    singular where the true L is finite (omega = 0).
    """
    r = reduce_loop(np.asarray(A, dtype=float), np.asarray(B, dtype=float), np.asarray(C, dtype=float))
    return r.A, r.B, r.C


#: Fewest grid points per decade of the margin search (at least _GRID_POINTS in all).
_POINTS_PER_DECADE = 300


#: A discrete pole or zero within this distance of z = 1 is taken as one at s = 0 when the
#: frequency grid is placed (:func:`margin_grid`): about 100 sqrt(eps), above the split of a
#: defective double pole at z = 1 by the eigenvalue solver.
_Z_ONE_TOL = 1e-6


def s_features(values: NDArray[np.complex128], dt: float | None) -> NDArray[np.complex128]:
    """s-plane equivalents (rad/s) of poles or zeros (discrete: ln z / dt), finite ones."""
    v = np.asarray(values, dtype=complex)
    if dt is not None:
        v = continuous_equivalent(v, dt)
    return v[np.isfinite(v)]


def margin_grid(poles: NDArray[np.complex128], zeros: NDArray[np.complex128], dt: float | None) -> NDArray[np.float64]:
    """omega = 0 and a log grid two decades beyond the slowest and fastest pole or zero (rad/s).

    ``poles`` and ``zeros`` are s-plane values (:func:`s_features`). At least
    :data:`_GRID_POINTS` points and :data:`_POINTS_PER_DECADE` per decade; a discrete grid
    ends at the Nyquist frequency pi/dt (and spans at least 4 decades). Lightly damped poles
    and zeros (damping < 0.05) get extra points across their peak (omega_n (1 + k zeta),
    k = -4..4), where |L| rises and falls within a few zeta.
    """
    # at s = 0 (an integrator): |s| below 1e-9 rad/s, or for a discrete loop |z - 1| below
    # _Z_ONE_TOL (|s| dt): a defective pole at z = 1 (a double integrator) comes out of the
    # eigenvalue solver split by up to about sqrt(eps) ||A||, and by how much depends on the
    # LAPACK kernels (2e-15 with OpenBLAS's SkylakeX kernels, 1e-9 with its Haswell ones); such
    # a split pair is no feature to widen the grid for.
    at_zero = 1e-9 if dt is None else max(1e-9, _Z_ONE_TOL / dt)

    def span(values: NDArray[np.complex128]) -> tuple[float, float]:
        mags = np.abs(values)
        mags = mags[mags > at_zero]
        return (float(mags.min()), float(mags.max())) if mags.size else (math.inf, 0.0)

    (p_lo, p_hi), (z_lo, z_hi) = span(poles), span(zeros)
    lo = min(1e-3, p_lo / 100) if p_hi > 0 else 1e-3
    hi = max(1e3, p_hi * 100) if p_hi > 0 else 1e3
    if z_hi > 0:  # zeros widen the span only where they lie beyond the poles' (same grid otherwise)
        lo, hi = min(lo, z_lo / 100), max(hi, z_hi * 100)
    if dt is not None:
        hi = math.pi / dt
        lo = min(lo, hi / 1e4)
    decades = math.log10(hi / lo)
    w = np.logspace(math.log10(lo), math.log10(hi), max(_GRID_POINTS, math.ceil(_POINTS_PER_DECADE * decades)))
    extra = []
    for f in np.concatenate((poles, zeros)):
        wn = abs(f)
        if wn > at_zero and abs(f.imag) > 0 and abs(f.real) < 0.05 * wn:
            extra += [wn * (1 + k * abs(f.real) / wn) for k in range(-4, 5)]
    extra_a = np.asarray([x for x in extra if lo < x < hi], dtype=float)
    if extra_a.size:
        w = np.unique(np.concatenate((w, extra_a)))
    return np.concatenate(([0.0], w))


def _extend_to_asymptotic_crossings(w: NDArray[np.float64], Lw: Any, dt: float | None) -> NDArray[np.float64]:
    """Widen the grid (omega = 0 first, finite points after) to any |L| = 1 beyond its ends.

    Beyond the slowest and the fastest pole or zero L follows its asymptote
    :math:`|L| \\propto \\omega^{m}` (m: minus the type at the low end, minus the relative
    degree at the high end). The slope m is measured at each end; if the asymptote reaches
    |L| = 1 outside the grid (a large gain on an integrator or a slow roll-off), the grid
    is extended a decade past that point at the same density (to at most 1e-12 and 1e12 rad/s;
    a discrete grid keeps its end at pi/dt).
    """
    lo, hi = float(w[1]), float(w[-1])
    new_lo, new_hi = lo, hi
    for end, step, is_low in ((lo, 1.001, True), (hi, 1 / 1.001, False)):
        if not is_low and dt is not None:
            continue
        v = Lw(np.array([end, end * step]))
        if not np.all(np.isfinite(v)) or np.any(v == 0):
            continue
        slope = math.log(abs(v[1]) / abs(v[0])) / math.log(step)
        if abs(slope) < 0.5:
            continue
        cross = end * abs(v[0]) ** (-1.0 / slope)
        if is_low and cross < lo:
            new_lo = max(cross / 10, 1e-12)
        elif not is_low and cross > hi:
            new_hi = min(cross * 10, 1e12)
    if new_lo == lo and new_hi == hi:
        return w
    parts = [w[1:]]
    if new_lo < lo:
        parts.insert(0, np.logspace(math.log10(new_lo), math.log10(lo), math.ceil(_POINTS_PER_DECADE
                                                                                  * math.log10(lo / new_lo)))[:-1])
    if new_hi > hi:
        parts.append(np.logspace(math.log10(hi), math.log10(new_hi), math.ceil(_POINTS_PER_DECADE
                                                                               * math.log10(new_hi / hi)))[1:])
    return np.concatenate(([0.0], *parts))


#: Tolerances of the crossing frequencies (rad/s): |x - root| <= _XTOL + _RTOL |x|.
_XTOL, _RTOL = 1e-14, 1e-13


def bracketed_roots(f: Any, a: NDArray[np.float64], b: NDArray[np.float64], *,
                    max_iter: int = 200) -> NDArray[np.float64]:
    """The roots of f in each interval [a_i, b_i], each bracketed by a sign change on the grid.

    All intervals are refined together (one vectorized call of ``f`` per step, not one scalar
    call per interval and step): the Illinois variant of regula falsi, which keeps every root
    bracketed and converges superlinearly, with a bisection step wherever the secant step would
    leave the bracket. An interval is done when it is shorter than ``1e-14 + 1e-13 |x|`` rad/s
    or ``f`` is zero at the step. A single point's value may differ from the grid's in the last
    bits; if f(a_i) and f(b_i) then share a sign (a root within rounding of an end), that end
    is the root.

    Parameters
    ----------
    f : callable
        Real function of an array of frequencies (rad/s), elementwise.
    a, b : ndarray
        Ends of the intervals, a_i < b_i (rad/s).

    Returns
    -------
    ndarray
        One root per interval (rad/s).

    Raises
    ------
    ValueError
        A non-finite value of ``f`` at an end.
    """
    a = np.array(a, dtype=float, copy=True).reshape(-1)
    b = np.array(b, dtype=float, copy=True).reshape(-1)
    if a.size == 0:
        return a
    fa, fb = np.asarray(f(a), dtype=float), np.asarray(f(b), dtype=float)
    if not (np.all(np.isfinite(fa)) and np.all(np.isfinite(fb))):
        raise ValueError("f is not finite at the ends of a bracket")
    x = np.where(np.abs(fa) <= np.abs(fb), a, b)  # same sign at both ends: the end nearer the root
    active = (fa != 0) & (fb != 0) & ((fa < 0) != (fb < 0))
    x[fa == 0], x[(fb == 0) & (fa != 0)] = a[fa == 0], b[(fb == 0) & (fa != 0)]
    side = np.zeros(a.size, dtype=np.int8)  # which end the last step replaced (Illinois rule)
    for _ in range(max_iter):
        i = np.flatnonzero(active)
        if i.size == 0:
            break
        ai, bi, fai, fbi = a[i], b[i], fa[i], fb[i]
        with np.errstate(all="ignore"):
            xi = (ai * fbi - bi * fai) / (fbi - fai)
        outside = ~np.isfinite(xi) | (xi <= ai) | (xi >= bi)
        xi = np.where(outside, 0.5 * (ai + bi), xi)
        fx = np.asarray(f(xi), dtype=float)
        x[i] = xi
        zero = (fx == 0) | ~np.isfinite(fx)
        with_b = ~zero & ((fx < 0) == (fbi < 0))  # the root lies in [a, x]
        with_a = ~zero & ~with_b                 # the root lies in [x, b]
        jb, ja = i[with_b], i[with_a]
        b[jb], fb[jb] = xi[with_b], fx[with_b]
        fa[jb] = np.where(side[jb] == -1, 0.5 * fa[jb], fa[jb])
        side[jb] = -1
        a[ja], fa[ja] = xi[with_a], fx[with_a]
        fb[ja] = np.where(side[ja] == 1, 0.5 * fb[ja], fb[ja])
        side[ja] = 1
        done = zero | ((b[i] - a[i]) <= _XTOL + _RTOL * np.abs(xi))
        active[i[done]] = False
    return x


def refine_peak(g: Any, w: NDArray[np.float64], vals: NDArray[np.float64]) -> tuple[float, float]:
    """Refine the maximum of g(omega) near its grid maximum; returns (value, omega)."""
    from scipy.optimize import minimize_scalar

    k = int(np.nanargmax(vals))
    best, wbest = float(vals[k]), float(w[k])
    if 0 < k < len(w) - 1 and np.isfinite(w[k + 1]) and w[k - 1] > 0:
        lo, hi = math.log(w[k - 1]), math.log(w[k + 1])
        r = minimize_scalar(lambda lw: -g(math.exp(lw)), bounds=(lo, hi), method="bounded",
                            options={"xatol": 1e-12})
        if -r.fun > best:
            best, wbest = float(-r.fun), float(math.exp(r.x))
    return best, wbest


def disk_margin(alpha: float, skew: float = 0.0) -> tuple[float, float, float, float]:
    """Gain range and phase margin of a disk margin alpha with skew sigma.

    Returns
    -------
    gamma_min, gamma_max : float
        Real-axis ends of the tolerated gain disk (gamma_max = inf if unbounded; gamma_min
        <= 0 means any gain reduction is tolerated).
    gain_margin_db : float
        ``min(-20 log10 gamma_min, 20 log10 gamma_max)`` (dB).
    phase_margin_deg : float
        Largest tolerated phase change (deg).
    """
    a, b = alpha * (1 - skew), alpha * (1 + skew)
    gmin = (2 - a) / (2 + b)
    gmax = (2 + a) / (2 - b) if b < 2 else math.inf
    up = 20 * math.log10(gmax) if math.isfinite(gmax) else math.inf
    down = -20 * math.log10(gmin) if gmin > 0 else math.inf
    c = (8 - a * a - b * b) / (8 + 2 * a * b)
    pm = math.degrees(math.acos(c)) if -1 <= c <= 1 else (180.0 if c < -1 else 0.0)
    return gmin, gmax, min(up, down), pm


@dataclass(frozen=True)
class MarginsResult:
    """Margins of a SISO loop (see the module docstring). All frequencies in rad/s.

    Attributes
    ----------
    gain_margin_db, gain_margin_upper_db, gain_margin_lower_db : float
        Nearest, upward (>= 0, inf if none) and downward (<= 0, -inf if none) margins (dB).
    phase_margin_deg : float
    gain_crossover_rad_s, phase_crossover_rad_s : float or None
        Frequencies of the reported phase and gain margins (None if there is none).
    delay_margin_s : float
    disk_alpha, disk_gain_margin_db, disk_phase_margin_deg, disk_skew : float
    Ms, Mt, stability_margin : float
        max |S|, max |T|, min |1 + L| (= 1/Ms).
    closed_loop_stable : bool
        Nominal stability of the loop's own closed-loop poles (the margins only mean
        something if True). Modes the loop cannot see (uncontrollable from, or unobservable
        at, the break point; e.g. the base position x of a speed or lean loop) are not
        moved by the feedback and are excluded: they are listed in ``hidden_modes``.
    hidden_modes : list of dict
        ``{"re", "im", "kind", "reason"}`` of the open-loop poles removed from L ("reason":
        "uncontrollable" or "unobservable").
    all_poles_stable : bool
        Strict stability of every closed-loop pole, hidden ones included.
    dt : float or None
    delay_s : float
        The pure delay (s) analysed in series with L (0: none), or already in L's realization
        (``delay_in_loop`` of :func:`loop_margins`, e.g. ``input_loop(..., delay=)``).
    spectral_radius : float or None
        Of a discrete loop: the largest |z| of its closed-loop poles (the loop's own, as
        ``closed_loop_stable``; > 1: unstable, and by how much); None for a continuous one.
    reduction : dict
        ``{"removed", "candidates", "staircase_tol", "cross_check_deviation",
        "cross_check_tol", "evaluated_on", "stability_from"}``: modes removed and proposed by
        the staircase, the largest |S_reduced - S_unreduced| found, and where the numbers
        come from ("reduced" or "unreduced"; "eigenvalues" or "nyquist").
    reduction_rejected : bool
        True if the reduced loop disagreed with the unreduced one and the unreduced won.
    """

    gain_margin_db: float
    gain_margin_upper_db: float
    gain_margin_lower_db: float
    phase_margin_deg: float
    gain_crossover_rad_s: float | None
    phase_crossover_rad_s: float | None
    delay_margin_s: float
    disk_alpha: float
    disk_gain_margin_db: float
    disk_phase_margin_deg: float
    disk_skew: float
    Ms: float
    Mt: float
    stability_margin: float
    stability_margin_rad_s: float
    closed_loop_stable: bool
    dt: float | None
    hidden_modes: list[dict[str, Any]] = field(default_factory=list)
    all_poles_stable: bool = True
    crossovers: dict[str, list[dict[str, float]]] = field(default_factory=dict)
    delay_s: float = 0.0
    reduction: dict[str, Any] = field(default_factory=dict)
    reduction_rejected: bool = False
    spectral_radius: float | None = None

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (the keys of the module docstring)."""
        return {
            "gain_margin_db": self.gain_margin_db,
            "gain_margin_upper_db": self.gain_margin_upper_db,
            "gain_margin_lower_db": self.gain_margin_lower_db,
            "phase_margin_deg": self.phase_margin_deg,
            "gain_crossover_rad_s": self.gain_crossover_rad_s,
            "phase_crossover_rad_s": self.phase_crossover_rad_s,
            "delay_margin_s": self.delay_margin_s,
            "disk_margin": {"alpha": self.disk_alpha, "gain_margin_db": self.disk_gain_margin_db,
                            "phase_margin_deg": self.disk_phase_margin_deg, "skew": self.disk_skew},
            "Ms": self.Ms,
            "Mt": self.Mt,
            "stability_margin": self.stability_margin,
            "stability_margin_rad_s": self.stability_margin_rad_s,
            "closed_loop_stable": self.closed_loop_stable,
            "hidden_modes": [dict(h) for h in self.hidden_modes],
            "all_poles_stable": self.all_poles_stable,
            "dt": self.dt,
            "crossovers": {k: [dict(c) for c in v] for k, v in self.crossovers.items()},
            "delay_s": self.delay_s,
            "reduction": dict(self.reduction),
            "reduction_rejected": self.reduction_rejected,
            "spectral_radius": self.spectral_radius,
        }

    #: The keys of :meth:`to_dict` that are margins (None in :meth:`judged_dict` of an unstable loop).
    MARGIN_KEYS: ClassVar[tuple[str, ...]] = (
        "gain_margin_db", "gain_margin_upper_db", "gain_margin_lower_db", "phase_margin_deg",
        "gain_crossover_rad_s", "phase_crossover_rad_s", "delay_margin_s", "Ms", "Mt", "stability_margin",
        "stability_margin_rad_s")

    def judged_dict(self) -> dict[str, Any]:
        """:meth:`to_dict` as a design's report shows it: an unstable closed loop has no margins.

        For a loop whose closed loop is unstable the margin values (:data:`MARGIN_KEYS`, the disk
        margin and the crossovers) are None and ``"unstable"`` is True; ``spectral_radius`` says how
        far. A stable loop's is :meth:`to_dict` with ``"unstable": False``.
        """
        d = self.to_dict()
        if self.closed_loop_stable:
            return {**d, "unstable": False}
        d.update({k: None for k in self.MARGIN_KEYS})
        d["disk_margin"] = {k: (None if k != "skew" else v) for k, v in d["disk_margin"].items()}
        d["crossovers"] = {k: [] for k in d["crossovers"]}
        return {**d, "unstable": True}

    def to_text(self) -> str:
        """Readable summary."""
        def f(v: float | None, unit: str = "") -> str:
            if v is None:
                return "-"
            return ("inf" if v > 0 else "-inf") if math.isinf(v) else f"{v:.4g}{unit}"

        hidden = ", ".join(f"{fmt_complex(complex(h['re'], h['im']))} ({h['kind']})" for h in self.hidden_modes)
        if not self.closed_loop_stable:
            return (f"Loop margins ({f'discrete, dt = {self.dt:g} s' if self.dt else 'continuous'}): none, the closed "
                    "loop is UNSTABLE" + (f" (spectral radius {self.spectral_radius:.5g})"
                                          if self.spectral_radius is not None else "")
                    + (f" with a pure delay of {self.delay_s:g} s" if self.delay_s else ""))
        lines = [
            f"Loop margins ({f'discrete, dt = {self.dt:g} s' if self.dt else 'continuous'}; "
            f"closed loop {'stable' if self.closed_loop_stable else 'UNSTABLE: margins meaningless'})"
            + (f"; modes the loop cannot see: {hidden}" if hidden else "")
            + (f"; with a pure delay of {self.delay_s:g} s" if self.delay_s else "")
            + ("; reduction rejected (it changed L): the unreduced loop is analysed"
               if self.reduction_rejected else ""),
            f"  gain margin   {f(self.gain_margin_db, ' dB')} at {f(self.phase_crossover_rad_s, ' rad/s')} "
            f"(upward {f(self.gain_margin_upper_db, ' dB')}, downward {f(self.gain_margin_lower_db, ' dB')})",
            f"  phase margin  {f(self.phase_margin_deg, ' deg')} at {f(self.gain_crossover_rad_s, ' rad/s')}",
            f"  delay margin  {f(self.delay_margin_s, ' s')}",
            f"  disk margin   alpha {f(self.disk_alpha)} (skew {self.disk_skew:g}): "
            f"+-{f(self.disk_gain_margin_db, ' dB')}, +-{f(self.disk_phase_margin_deg, ' deg')}",
            f"  Ms {f(self.Ms)}, Mt {f(self.Mt)}, min|1+L| {f(self.stability_margin)} "
            f"at {f(self.stability_margin_rad_s, ' rad/s')}",
        ]
        return "\n".join(lines)

    __str__ = to_text


def _stable(p: NDArray[np.complex128], dt: float | None) -> bool:
    p = np.asarray(p, dtype=complex)
    return bool(np.all(np.abs(p) < 1) if dt is not None else np.all(p.real < 0))


def _hidden_modes(ol: NDArray[np.complex128], hidden: list[tuple[complex, str]], dt: float | None
                  ) -> list[dict[str, Any]]:
    """The open-loop eigenvalues (of the unreduced A) nearest to the removed ones, classified."""
    left = list(np.asarray(ol, dtype=complex))
    out = []
    for lam, why in hidden:
        k = int(np.argmin([abs(v - lam) for v in left]))
        v = complex(left.pop(k))
        out.append({"re": v.real, "im": v.imag, "kind": classify(v, dt=dt, tol=1e-9), "reason": why})
    return out


#: Cross-check of a reduction: it is kept only if the sensitivities S = 1/(1 + L) of the reduced
#: and the unreduced loop differ by at most this anywhere on the grid and at the crossings and
#: peaks. S carries every margin (|L| = 1 and L real negative are points of S; Ms and the disk
#: margin are peaks of S), and is insensitive to the rounding of a huge |L| (S -> 0) far from -1.
REDUCTION_TOL = 1e-6


def _deviation(L_red: NDArray[np.complex128], L_full: NDArray[np.complex128]) -> float:
    """max |S_red - S_full| where the unreduced L is finite (a non-finite reduced L counts as S = 0)."""
    ok = np.isfinite(L_full)
    if not np.any(ok):
        return 0.0
    with np.errstate(all="ignore"):
        s_full = 1.0 / (1.0 + L_full[ok])
        s_red = np.where(np.isfinite(L_red[ok]), 1.0 / (1.0 + L_red[ok]), 0.0)
        dev = np.abs(s_red - s_full)
    return float(np.max(np.where(np.isfinite(dev), dev, np.inf)))


def nyquist_unstable_count(A: NDArray[np.float64], B: NDArray[np.float64], C: NDArray[np.float64],
                           D: NDArray[np.float64], *, delay: float = 0.0, w_hi: float = 1e3) -> int | None:
    r"""Closed-loop poles of ``1 + L e^{-s tau} = 0`` with Re s > -eps, by the Nyquist criterion.

    The argument principle on the line :math:`s = -\epsilon + j\omega`
    (:math:`\epsilon = 10^{-6}\max(1, \|A\|_2)`: poles on the imaginary axis lie to its
    right and count as unstable, like marginal closed-loop poles): ``Z = P - N`` with P the
    open-loop poles right of the line and N the counter-clockwise turns of
    :math:`1 + L(s)e^{-s\tau}` as omega runs over the real line (twice the turns over
    omega >= 0, by conjugate symmetry). The grid is refined until the angle of
    :math:`1 + L` moves less than 30 deg between neighbours. Exact for a pure delay (no
    Pade). Returns None if the count cannot be made (|D| >= 1 with a delay: a neutral
    loop with infinitely many poles near the axis; or the refinement did not converge).
    """
    d = float(D[0, 0])
    if delay > 0 and abs(d) >= 1:
        return None
    n = A.shape[0]
    eps = 1e-6 * max(1.0, float(np.linalg.norm(A, 2)) if n else 1.0)
    P = int(np.sum(np.linalg.eigvals(A).real > -eps)) if n else 0
    hi = w_hi
    if delay == 0 and n:
        hi = max(hi, 1e3 * float(np.max(np.abs(np.linalg.eigvals(A)))))

    a_, b_, c_, _ = _siso_arrays(A, B, C, D)
    ev = TransferEvaluator(a_, b_, c_, d) if n else None

    def f(w: NDArray[np.float64]) -> NDArray[np.complex128]:
        s = -eps + 1j * w
        return np.asarray(1.0 + (ev(s) if ev is not None else d) * np.exp(-s * delay), dtype=complex)

    w = np.concatenate(([0.0], np.logspace(math.log10(eps) - 3, math.log10(hi), 4000)))
    v = f(w)
    for _ in range(40):
        if not np.all(np.isfinite(v)):
            return None
        jump = np.abs(np.angle(v[1:] / v[:-1]))
        bad = np.flatnonzero(jump > math.pi / 6)
        if bad.size == 0:
            break
        if w.size > 400_000:
            return None
        mid = np.where(w[bad] > 0, np.sqrt(np.maximum(w[bad], 1e-300) * w[bad + 1]), 0.5 * w[bad + 1])
        w = np.insert(w, bad + 1, mid)
        v = np.insert(v, bad + 1, f(mid))
    else:
        return None
    # the tail beyond hi: |L| must have fallen below 1 for no further turns
    if abs(v[-1] - 1.0) >= 1.0:
        return None
    turns = 2.0 * float(np.sum(np.angle(v[1:] / v[:-1]))) / (2 * math.pi)
    return P - round(turns)


def _delay_realization(A: NDArray[np.float64], B: NDArray[np.float64], C: NDArray[np.float64],
                       D: NDArray[np.float64], k: int) -> tuple[NDArray[np.float64], ...]:
    """L z^-k: k delay states at the input of a discrete loop (exact)."""
    n = A.shape[0]
    Ad = np.zeros((n + k, n + k))
    Ad[:n, :n] = A
    Ad[:n, n + k - 1:n + k] = B
    for i in range(1, k):
        Ad[n + i, n + i - 1] = 1.0
    Bd = np.zeros((n + k, 1))
    Bd[n, 0] = 1.0
    Cd = np.hstack((C, np.zeros((1, k))))
    if k:
        # the oldest input u[j-k] reaches L through B (and D through C's new column)
        Cd[0, n + k - 1] = float(D[0, 0])
    return Ad, Bd, Cd, np.zeros((1, 1))


def _margins_on(Lw: Any, w: NDArray[np.float64], dt: float | None, skew: float,
                Lv: NDArray[np.complex128] | None = None) -> dict[str, Any]:
    """Crossings, margins and peaks of the loop evaluated by Lw on the grid w (module docstring).

    ``Lv``: Lw(w) if already evaluated.
    """
    Lv = Lw(w) if Lv is None else Lv
    finite = np.isfinite(Lv)
    mag = np.abs(Lv)

    # gain crossovers |L| = 1 (the grid intervals with a sign change of log|L|, in order)
    gc: list[dict[str, float]] = []
    with np.errstate(divide="ignore", invalid="ignore"):
        lm = np.where(finite, np.log(np.maximum(mag, 1e-300)), np.nan)
    both = np.isfinite(w[1:]) & finite[:-1] & finite[1:]
    with np.errstate(invalid="ignore"):
        cross = both & ((lm[:-1] == 0) | (lm[:-1] * lm[1:] < 0))
    ic = np.flatnonzero(cross)
    wcs = w[ic].astype(float)
    refine = lm[ic] != 0
    with np.errstate(divide="ignore"):
        wcs[refine] = bracketed_roots(lambda x: np.log(np.abs(Lw(x))), w[ic[refine]], w[ic[refine] + 1])
    for wc, val in zip(wcs.tolist(), Lw(wcs).tolist(), strict=True):
        pm = (math.degrees(np.angle(val)) + 180.0 + 180.0) % 360.0 - 180.0
        pm = 180.0 if pm == -180.0 else pm
        gc.append({"omega": wc, "phase_margin_deg": pm,
                   "delay_margin_s": math.radians(pm % 360.0) / wc if wc > 0 else math.inf})
    # phase crossovers: L real and negative
    pc: list[dict[str, float]] = []
    im = Lv.imag
    # candidates in order: the ends (omega = 0, inf, pi/dt) and the sign changes of Im L
    at_end = (w == 0) | ~np.isfinite(w)
    if dt is not None:
        at_end[-1] = True
    change = np.zeros(len(w), dtype=bool)
    with np.errstate(invalid="ignore"):
        change[:-1] = both & (w[:-1] > 0) & (im[:-1] * im[1:] < 0)
    ip = np.flatnonzero(finite & change)
    wps = bracketed_roots(lambda x: Lw(x).imag, w[ip], w[ip + 1])
    at_change = dict(zip(ip.tolist(), zip(wps.tolist(), Lw(wps).tolist(), strict=True), strict=True))
    for i in np.flatnonzero(finite & (at_end | change)):
        if at_end[i] and Lv[i].real < 0 and abs(im[i]) <= 1e-12 * max(1.0, mag[i]):
            pc.append({"omega": float(w[i]), "gain": float(-1.0 / Lv[i].real)})
        if change[i]:
            wp, val = at_change[int(i)]
            if np.isfinite(val) and val.real < 0 and abs(val.imag) <= 1e-6 * abs(val):
                pc.append({"omega": wp, "gain": float(-1.0 / val.real)})
    ups = [c for c in pc if c["gain"] >= 1]  # a gain of exactly 1: the loop is on the boundary (0 dB)
    downs = [c for c in pc if c["gain"] < 1]
    up = min(ups, key=lambda c: c["gain"]) if ups else None
    down = max(downs, key=lambda c: c["gain"]) if downs else None
    up_db = 20 * math.log10(up["gain"]) if up else math.inf
    down_db = 20 * math.log10(down["gain"]) if down else -math.inf
    if up_db <= -down_db:
        gm_db, w_pc = up_db, (up["omega"] if up else None)
    else:
        gm_db, w_pc = down_db, (down["omega"] if down else None)
    if gc:
        worst = min(gc, key=lambda c: abs(c["phase_margin_deg"]))
        pm, w_gc = worst["phase_margin_deg"], worst["omega"]
        dm = min(c["delay_margin_s"] for c in gc)
    else:
        pm, w_gc, dm = math.inf, None, math.inf

    # sensitivity peaks and disk margin
    def S_mag(x: float) -> float:
        v = Lw(x)[0]
        return 0.0 if not np.isfinite(v) else float(abs(1.0 / (1.0 + v)))

    def T_mag(x: float) -> float:
        v = Lw(x)[0]
        return 1.0 if not np.isfinite(v) else float(abs(v / (1.0 + v)))

    def ST_mag(x: float) -> float:
        v = Lw(x)[0]
        s = 0.0 if not np.isfinite(v) else 1.0 / (1.0 + v)
        return float(abs(s + 0.5 * (skew - 1.0)))

    with np.errstate(divide="ignore", invalid="ignore"):
        S = np.where(finite, 1.0 / (1.0 + Lv), 0.0)
        T = np.where(finite, Lv / (1.0 + Lv), 1.0)
    Sm, Tm, STm = np.abs(S), np.abs(T), np.abs(S + 0.5 * (skew - 1.0))
    Ms, w_ms = refine_peak(S_mag, w, np.where(np.isfinite(Sm), Sm, np.inf))
    Mt, w_mt = refine_peak(T_mag, w, np.where(np.isfinite(Tm), Tm, np.inf))
    st_peak, w_st = refine_peak(ST_mag, w, np.where(np.isfinite(STm), STm, np.inf))
    alpha = 1.0 / st_peak if st_peak > 0 else math.inf
    _, _, dgm, dpm = disk_margin(alpha, skew)
    probes = [c["omega"] for c in gc + pc] + [w_ms, w_mt, w_st]
    return {"gm_db": gm_db, "up_db": up_db, "down_db": down_db, "pm": pm, "w_gc": w_gc, "w_pc": w_pc, "dm": dm,
            "alpha": alpha, "dgm": dgm, "dpm": dpm, "Ms": Ms, "Mt": Mt, "w_ms": w_ms, "gc": gc, "pc": pc,
            "Lv": Lv, "probes": np.asarray([x for x in probes if x is not None], dtype=float)}


def loop_margins(L: Any, *, discrete_dt: float | None = None, skew: float = 0.0, delay: float = 0.0,
                 delay_in_loop: float = 0.0) -> MarginsResult:
    """Gain, phase, delay and disk margins, Ms, Mt and min |1 + L| of a SISO loop.

    Parameters
    ----------
    L : python-control LTI, LinearModel or tuple (A, B, C, D)
        The loop transfer, SISO, continuous or discrete (negative unity feedback).
        For a MIMO system, break one channel first (module docstring).
    discrete_dt : float, optional
        Sample time (s) to treat L as discrete with (overrides L's own dt).
    skew : float
        Disk-margin skew sigma (0: balanced; 1: S-based; -1: T-based).
    delay : float
        A pure delay tau (s) in series with L, in the analysis only: continuous
        :math:`e^{-s\\tau}` exactly (closed-loop stability by the Nyquist criterion,
        :func:`nyquist_unstable_count`); discrete a whole number of samples,
        :math:`z^{-k}` (k delay states). For a fractional sample of a sampled plant build
        the loop with ``input_loop(plant, form, delay=...)``.
    delay_in_loop : float
        A delay (s) already in L's realization (``input_loop(..., delay=)``,
        ``output_feedback_loop(..., delay=)``): not added again, only reported in ``delay_s``.

    Returns
    -------
    MarginsResult
    """
    A_full, B_full, C_full, D, dt = _siso(L, discrete_dt)
    tau = check_delay(delay, dt)
    in_loop = check_delay(delay_in_loop, None, "delay_in_loop")
    if dt is not None and tau > 0:
        A_full, B_full, C_full, D = _delay_realization(A_full, B_full, C_full, D, round(tau / dt))
    cont_tau = tau if dt is None else 0.0

    red = reduce_loop(A_full, B_full, C_full)
    A, B, C = red.A, red.B, red.C

    def make(a: NDArray[np.float64], b: NDArray[np.float64], c: NDArray[np.float64]) -> Any:
        f = response_function(a, b, c, D, dt, delay=cont_tau)

        def Lw(w: Any) -> NDArray[np.complex128]:
            return f(np.atleast_1d(np.asarray(w, dtype=float)))
        return Lw

    n = A_full.shape[0]
    ol = np.linalg.eigvals(A_full) if n else np.zeros(0, dtype=complex)
    poles = np.linalg.eigvals(A) if A.size else np.zeros(0, dtype=complex)
    zeros = invariant_zeros(A, B[:, 0], C[0], float(D[0, 0])) if A.size else np.zeros(0, dtype=complex)
    w = margin_grid(s_features(poles, dt), s_features(zeros, dt), dt)
    w = _extend_to_asymptotic_crossings(w, make(A, B, C), dt)
    if cont_tau > 0:
        # resolve the delay's phase: at most pi/8 per step up to the grid's end
        lin = np.arange(1, 1 + min(100_000, math.ceil(w[-1] / (math.pi / (8 * cont_tau))))) * math.pi / (8 * cont_tau)
        w = np.unique(np.concatenate((w, lin[lin < w[-1]])))
    if dt is None:
        w = np.append(w, np.inf)
    Lw = make(A, B, C)
    res = _margins_on(Lw, w, dt, skew)
    # cross-check the reduced loop against the unreduced one, on the grid and at the crossings
    full = make(A_full, B_full, C_full)
    full_v = full(np.concatenate((w, res["probes"])))
    deviation = _deviation(np.concatenate((res["Lv"], Lw(res["probes"]))), full_v)
    rejected = deviation > REDUCTION_TOL
    if rejected:
        res = _margins_on(full, w, dt, skew, Lv=full_v[:len(w)])
        red_hidden: list[tuple[complex, str]] = []
    else:
        red_hidden = red.hidden
    d = float(D[0, 0])
    hidden = _hidden_modes(ol, red_hidden, dt)
    radius: float | None = None
    if abs(1 + d) < 1e-14:
        loop_ok, all_ok, how = False, False, "ill-posed (1 + D = 0)"
    elif cont_tau > 0:
        a, b, c = (A_full, B_full, C_full) if rejected else (A, B, C)
        z = nyquist_unstable_count(a, b, c, D, delay=cont_tau, w_hi=float(w[-2]))
        loop_ok = z == 0
        all_ok = loop_ok and all(h["kind"] == "stable" for h in hidden)
        how = "nyquist" if z is not None else "nyquist (undecided: taken as unstable)"
    else:
        a, b, c = (A_full, B_full, C_full) if rejected else (A, B, C)
        cl = np.linalg.eigvals(a - b @ c / (1 + d)) if a.size else np.zeros(0, dtype=complex)
        loop_ok = _stable(cl, dt)
        all_ok = _stable(np.linalg.eigvals(A_full - B_full @ C_full / (1 + d)), dt) if n else True
        how = "eigenvalues"
        if dt is not None:
            radius = float(np.max(np.abs(cl), initial=0.0))
    Ms = res["Ms"]
    return MarginsResult(
        gain_margin_db=res["gm_db"], gain_margin_upper_db=res["up_db"], gain_margin_lower_db=res["down_db"],
        phase_margin_deg=res["pm"], gain_crossover_rad_s=res["w_gc"], phase_crossover_rad_s=res["w_pc"],
        delay_margin_s=res["dm"], disk_alpha=res["alpha"], disk_gain_margin_db=res["dgm"],
        disk_phase_margin_deg=res["dpm"], disk_skew=float(skew), Ms=Ms, Mt=res["Mt"],
        stability_margin=1.0 / Ms if Ms > 0 else math.inf,
        stability_margin_rad_s=res["w_ms"], closed_loop_stable=loop_ok, dt=dt,
        hidden_modes=hidden, all_poles_stable=all_ok,
        crossovers={"gain": res["gc"], "phase": res["pc"]},
        delay_s=tau + in_loop,
        spectral_radius=radius,
        reduction={"removed": 0 if rejected else red.removed, "candidates": red.removed,
                   "staircase_tol": [red.tol_controllable, red.tol_observable],
                   "cross_check_deviation": deviation, "cross_check_tol": REDUCTION_TOL,
                   "evaluated_on": "unreduced" if rejected else "reduced", "stability_from": how},
        # nothing proposed for removal: the (rotated) realization simply lost to the given one
        reduction_rejected=bool(rejected and red.removed > 0),
    )
