r"""Classical and disk margins of a SISO loop transfer L (negative unity feedback).

The loop is closed as ``u = -L u`` (so the closed loop is stable iff ``1 + L`` has no
zeros in the unstable region); break a MIMO loop at one channel with the others closed
(:func:`segctrl.analysis.loops.state_feedback_loop`, :func:`segctrl.analysis.loops.input_loop`)
before calling :func:`loop_margins`.

Everything is computed from the frequency response of a minimal realization of L
(:func:`minimal_realization`; the removed modes are reported as ``hidden_modes``) on a
dense logarithmic grid
(4000 points spanning two decades beyond every pole and zero, plus omega = 0, the
Nyquist frequency pi/dt of a discrete loop, and omega -> infinity), refined with Brent's
method (crossings) and a bounded scalar search (peaks):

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
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from segctrl.analysis._common import as_model, fmt_complex
from segctrl.errors import ParameterError

__all__ = ["MarginsResult", "disk_margin", "frequency_response", "loop_margins", "minimal_realization"]

_GRID_POINTS = 4000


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


#: A point where cond(s I - A) reaches this is treated as singular (a pole on the axis, within rounding).
SINGULAR_COND = 1e14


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


def frequency_response(A: Any, B: Any, C: Any, D: Any, omega: Any, dt: float | None = None
                       ) -> NDArray[np.complex128]:
    r"""SISO frequency response :math:`L(j\omega)`, or :math:`L(e^{j\omega\,dt})` when discrete.

    :math:`L(s) = C (sI - A)^{-1} B + D`, evaluated by solving :math:`(sI - A)x = B` at each
    point (no inverse).

    Parameters
    ----------
    A, B, C, D : array_like of shapes (n, n), (n, 1), (1, n), (1, 1)
        A SISO state-space realization (B and C may be flat, D a scalar).
    omega : array_like of shape (k,), or float
        Frequencies (rad/s); ``inf`` is allowed.
    dt : float, optional
        Sample time (s) of a discrete system; None for a continuous one.

    Returns
    -------
    ndarray of omega's shape, complex
        The response. At omega = inf a continuous system gives D (the limit of L as
        omega -> inf), a discrete one NaN (:math:`e^{j\omega dt}` has no limit). Where
        :math:`sI - A` is singular or ill-conditioned (condition number >= 1e14: a pole
        on the axis, or a mode that cancels with a zero there), the value is NaN.

    Raises
    ------
    ParameterError
        Mismatched shapes, or dt not a finite number > 0.
    """
    A, B, C, D = _siso_arrays(A, B, C, D)
    if dt is not None and not (np.isfinite(dt) and dt > 0):
        raise ParameterError(f"dt = {dt!r}: must be a sample time > 0 s, or None for a continuous system")
    omega = np.asarray(omega, dtype=float)
    shape = omega.shape
    omega = omega.reshape(-1)
    out = np.full(omega.shape, complex(np.nan, np.nan))
    n = A.shape[0]
    d = D[0, 0]
    if dt is None:
        out[np.isposinf(omega) | np.isneginf(omega)] = d
    fin = np.isfinite(omega)
    if n == 0:
        out[fin] = d
        return out.reshape(shape)
    s = np.exp(1j * omega[fin] * dt) if dt is not None else 1j * omega[fin]
    M = s[:, None, None] * np.eye(n) - A
    vals = np.full(s.shape, complex(np.nan, np.nan))
    with np.errstate(all="ignore"):
        cond = np.linalg.cond(M) if len(s) else np.zeros(0)
    ok = np.isfinite(cond) & (cond < SINGULAR_COND)
    if np.any(ok):
        x = np.linalg.solve(M[ok], np.broadcast_to(B.astype(complex), (int(ok.sum()), n, 1)))
        vals[ok] = (C @ x)[:, 0, 0] + d
    out[fin] = vals
    return out.reshape(shape)


def minimal_realization(A: NDArray[np.float64], B: NDArray[np.float64], C: NDArray[np.float64]
                        ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Drop uncontrollable, then unobservable, modes by orthogonal projection (same transfer).

    The controllable subspace (range of the scaled Kalman matrix, rank by SVD as in
    :mod:`segctrl.analysis.ctrb_obsv`) is A-invariant, so restricting to it is exact;
    the unobservable subspace of the remainder is A-invariant and in the null space of C, so
    projecting on its orthogonal complement keeps ``C (sI - A)^-1 B``. Hidden modes on the
    stability boundary (e.g. an unreferenced position at z = 1) would otherwise make the
    frequency response singular where the true L is finite (omega = 0).
    """
    from segctrl.analysis.ctrb_obsv import kalman_matrix

    def basis(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
        if a.shape[0] == 0 or not np.any(b):
            return np.zeros((a.shape[0], 0))
        U, sv, _ = np.linalg.svd(kalman_matrix(a, b))
        r = int(np.sum(sv > max(kalman_matrix(a, b).shape) * np.finfo(float).eps * sv[0]))
        return U[:, :r]

    T = basis(A, B)
    A1, B1, C1 = T.T @ A @ T, T.T @ B, C @ T
    V = basis(A1.T, C1.T)
    return V.T @ A1 @ V, V.T @ B1, C1 @ V


def _grid(A: NDArray[np.float64], dt: float | None) -> NDArray[np.float64]:
    ev = np.linalg.eigvals(A) if A.size else np.array([])
    if dt is not None:
        with np.errstate(divide="ignore"):
            ev = np.log(ev.astype(complex)) / dt
    feats = np.abs(ev[np.isfinite(ev)])
    feats = feats[feats > 1e-9]
    lo = min(1e-3, feats.min() / 100) if feats.size else 1e-3
    hi = max(1e3, feats.max() * 100) if feats.size else 1e3
    if dt is not None:
        hi = math.pi / dt
        lo = min(lo, hi / 1e4)
    return np.concatenate(([0.0], np.logspace(math.log10(lo), math.log10(hi), _GRID_POINTS)))


def _brent(f: Any, a: float, b: float) -> float:
    from scipy.optimize import brentq

    return float(brentq(f, a, b, xtol=1e-14, rtol=1e-13, maxiter=200))


def _peak(g: Any, w: NDArray[np.float64], vals: NDArray[np.float64]) -> tuple[float, float]:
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
        ``{"re", "im", "kind"}`` of the open-loop poles that cancel in L.
    all_poles_stable : bool
        Strict stability of every closed-loop pole, hidden ones included.
    dt : float or None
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
        }

    def to_text(self) -> str:
        """Readable summary."""
        def f(v: float | None, unit: str = "") -> str:
            if v is None:
                return "-"
            return ("inf" if v > 0 else "-inf") if math.isinf(v) else f"{v:.4g}{unit}"

        hidden = ", ".join(f"{fmt_complex(complex(h['re'], h['im']))} ({h['kind']})" for h in self.hidden_modes)
        lines = [
            f"Loop margins ({f'discrete, dt = {self.dt:g} s' if self.dt else 'continuous'}; "
            f"closed loop {'stable' if self.closed_loop_stable else 'UNSTABLE: margins meaningless'})"
            + (f"; modes the loop cannot see: {hidden}" if hidden else ""),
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


def _closed_loop_stability(A: NDArray[np.float64], B: NDArray[np.float64], C: NDArray[np.float64],
                           D: NDArray[np.float64], dt: float | None) -> tuple[bool, bool, list[dict[str, Any]]]:
    """(loop's own poles stable, all poles stable, hidden modes) of negative unity feedback."""
    from segctrl.analysis.eigen import classify
    from segctrl.analysis.transfer import _cancel

    d = float(D[0, 0])
    if abs(1 + d) < 1e-14:
        return False, False, []
    if A.size == 0:
        return True, True, []

    def ok(p: NDArray[np.complex128]) -> bool:
        return bool(np.all(np.abs(p) < 1) if dt is not None else np.all(p.real < 0))

    ol = np.linalg.eigvals(A)
    cl = np.linalg.eigvals(A - B @ C / (1 + d))
    # a pole the loop cannot see is both an open- and a closed-loop pole: it cancels in 1 + L
    _, visible, hidden = _cancel(ol, cl, max(1.0, float(np.linalg.norm(A, 2))))
    tol = 1e-9
    hid = [{"re": h.real, "im": h.imag, "kind": classify(h, dt=dt, tol=tol)} for h in hidden]
    return ok(np.asarray(visible, dtype=complex)), ok(cl), hid


def loop_margins(L: Any, *, discrete_dt: float | None = None, skew: float = 0.0) -> MarginsResult:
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

    Returns
    -------
    MarginsResult
    """
    A_full, B_full, C_full, D, dt = _siso(L, discrete_dt)
    A, B, C = minimal_realization(A_full, B_full, C_full)

    def Lw(w: Any) -> NDArray[np.complex128]:
        return frequency_response(A, B, C, D, np.atleast_1d(np.asarray(w, dtype=float)), dt)

    w = _grid(A, dt)
    if dt is None:
        w = np.append(w, np.inf)
    Lv = Lw(w)
    finite = np.isfinite(Lv)
    mag = np.abs(Lv)

    # gain crossovers |L| = 1
    gc: list[dict[str, float]] = []
    lm = np.where(finite, np.log(np.maximum(mag, 1e-300)), np.nan)
    for i in range(len(w) - 1):
        if not (np.isfinite(w[i + 1]) and finite[i] and finite[i + 1]):
            continue
        if lm[i] == 0 or lm[i] * lm[i + 1] < 0:
            wc = float(w[i]) if lm[i] == 0 else _brent(lambda x: math.log(abs(Lw(x)[0])), w[i], w[i + 1])
            val = Lw(wc)[0]
            pm = (math.degrees(np.angle(val)) + 180.0 + 180.0) % 360.0 - 180.0
            pm = 180.0 if pm == -180.0 else pm
            gc.append({"omega": wc, "phase_margin_deg": pm,
                       "delay_margin_s": math.radians(pm % 360.0) / wc if wc > 0 else math.inf})
    # phase crossovers: L real and negative
    pc: list[dict[str, float]] = []
    im = Lv.imag
    for i in range(len(w)):
        if not finite[i]:
            continue
        at_end = w[i] == 0 or not np.isfinite(w[i]) or (dt is not None and i == len(w) - 1)
        if at_end and Lv[i].real < 0 and abs(im[i]) <= 1e-12 * max(1.0, mag[i]):
            pc.append({"omega": float(w[i]), "gain": float(-1.0 / Lv[i].real)})
        if i + 1 < len(w) and finite[i + 1] and np.isfinite(w[i + 1]) and w[i] > 0 and im[i] * im[i + 1] < 0:
            wp = _brent(lambda x: float(Lw(x)[0].imag), w[i], w[i + 1])
            val = Lw(wp)[0]
            if np.isfinite(val) and val.real < 0 and abs(val.imag) <= 1e-6 * abs(val):
                pc.append({"omega": wp, "gain": float(-1.0 / val.real)})
    ups = [c for c in pc if c["gain"] > 1]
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
    Ms, w_ms = _peak(S_mag, w, np.where(np.isfinite(Sm), Sm, np.inf))
    Mt, _ = _peak(T_mag, w, np.where(np.isfinite(Tm), Tm, np.inf))
    st_peak, _ = _peak(ST_mag, w, np.where(np.isfinite(STm), STm, np.inf))
    alpha = 1.0 / st_peak if st_peak > 0 else math.inf
    _, _, dgm, dpm = disk_margin(alpha, skew)
    loop_ok, all_ok, hidden = _closed_loop_stability(A_full, B_full, C_full, D, dt)
    return MarginsResult(
        gain_margin_db=gm_db, gain_margin_upper_db=up_db, gain_margin_lower_db=down_db,
        phase_margin_deg=pm, gain_crossover_rad_s=w_gc, phase_crossover_rad_s=w_pc,
        delay_margin_s=dm, disk_alpha=alpha, disk_gain_margin_db=dgm, disk_phase_margin_deg=dpm,
        disk_skew=float(skew), Ms=Ms, Mt=Mt, stability_margin=1.0 / Ms if Ms > 0 else math.inf,
        stability_margin_rad_s=w_ms, closed_loop_stable=loop_ok, dt=dt,
        hidden_modes=hidden, all_poles_stable=all_ok,
        crossovers={"gain": gc, "phase": pc},
    )
