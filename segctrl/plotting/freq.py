"""Frequency-domain figures: Bode with the margins marked, Nyquist, root loci."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from segctrl.plotting.style import COLORS, LINESTYLES, finish, pyplot

__all__ = ["frequency_response", "plot_bode", "plot_nyquist", "plot_root_locus"]


def frequency_response(A: ArrayLike, B: ArrayLike, C: ArrayLike, D: ArrayLike, w: ArrayLike,
                       dt: float | None = None) -> np.ndarray:
    """SISO response L(jw) (continuous) or L(e^{jw dt}) (discrete) on the grid w (rad/s).

    Parameters
    ----------
    A, B, C, D : array_like of shapes (n, n), (n, 1), (1, n), (1, 1)
    w : array_like of shape (k,)
        Frequencies (rad/s).
    dt : float, optional
        Sample time (s) of a discrete loop.

    Returns
    -------
    ndarray of shape (k,), complex
    """
    A = np.atleast_2d(np.asarray(A, dtype=float))
    B = np.asarray(B, dtype=float).reshape(-1, 1)
    C = np.asarray(C, dtype=float).reshape(1, -1)
    d = float(np.asarray(D, dtype=float).reshape(-1)[0])
    w = np.asarray(w, dtype=float)
    s = np.exp(1j * w * dt) if dt else 1j * w
    n = A.shape[0]
    if n == 0:
        return np.full(w.shape, d, dtype=complex)
    M = s[:, None, None] * np.eye(n)[None] - A[None]
    x = np.linalg.solve(M, np.broadcast_to(B, (len(w), n, 1)))
    return (C[None] @ x).reshape(-1) + d


def _margin_text(m: Mapping[str, Any]) -> str:
    def f(v: Any, unit: str, digits: str = ".3g") -> str:
        if v is None:
            return "none"
        v = float(v)
        if not np.isfinite(v):
            return "inf" if v > 0 else "-inf"
        return f"{v:{digits}}{unit}"

    disk = m.get("disk_margin") or {}
    return (f"GM {f(m.get('gain_margin_db'), ' dB')}, PM {f(m.get('phase_margin_deg'), ' deg')}, "
            f"delay {f(m.get('delay_margin_s'), ' s')}, disk +-{f(disk.get('gain_margin_db'), ' dB')} / "
            f"+-{f(disk.get('phase_margin_deg'), ' deg')}, Ms {f(m.get('Ms'), '')}")


def plot_bode(w: ArrayLike, L: ArrayLike, margins: Mapping[str, Any] | None = None, *, dt: float | None = None,
              title: str = "", path: str | None = None) -> Any:
    """Bode plot of a loop L with gain/phase crossovers and margins marked.

    Parameters
    ----------
    w : array_like of shape (k,)
        Frequencies (rad/s).
    L : array_like of shape (k,), complex
        Loop response.
    margins : mapping, optional
        ``MarginsResult.to_dict()``: gain_margin_db, phase_margin_deg,
        gain_crossover_rad_s, phase_crossover_rad_s, delay_margin_s, disk_margin, Ms.
    dt : float, optional
        Sample time (s); the Nyquist frequency pi/dt is drawn.
    """
    plt = pyplot()
    w = np.asarray(w, dtype=float)
    L = np.asarray(L, dtype=complex)
    mag = 20 * np.log10(np.maximum(np.abs(L), 1e-300))
    ph = np.degrees(np.unwrap(np.angle(L)))
    # Shift the unwrapped phase so that it is read against -180 deg near the crossover.
    if margins and margins.get("gain_crossover_rad_s"):
        k = int(np.argmin(np.abs(w - float(margins["gain_crossover_rad_s"]))))
        ph = ph - 360.0 * np.round((ph[k] + 180.0 - float(margins.get("phase_margin_deg") or 0.0)) / 360.0)
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(6.4, 5.0), sharex=True)
    a1.semilogx(w, mag, color=COLORS[0], label="|L|")
    a1.axhline(0.0, color="0.4", lw=0.8, ls=":")
    a1.set_ylabel("magnitude (dB)")
    a2.semilogx(w, ph, color=COLORS[1], ls=LINESTYLES[1], label="arg L")
    a2.axhline(-180.0, color="0.4", lw=0.8, ls=":", label="-180 deg")
    a2.set_ylabel("phase (deg)")
    a2.set_xlabel("frequency (rad/s)")
    if margins:
        wc = margins.get("gain_crossover_rad_s")
        pm = margins.get("phase_margin_deg")
        if wc and pm is not None and np.isfinite(pm):
            for ax in (a1, a2):
                ax.axvline(float(wc), color=COLORS[2], ls="--", lw=0.9)
            a2.annotate("", xy=(float(wc), -180.0 + float(pm)), xytext=(float(wc), -180.0),
                        arrowprops={"arrowstyle": "<->", "color": COLORS[2]})
            a2.text(float(wc) * 1.1, -180.0 + float(pm) / 2, f"PM {float(pm):.1f} deg", color=COLORS[2], fontsize=8)
        wp = margins.get("phase_crossover_rad_s")
        gm = margins.get("gain_margin_db")
        if wp and gm is not None and np.isfinite(gm):
            for ax in (a1, a2):
                ax.axvline(float(wp), color=COLORS[3], ls="-.", lw=0.9)
            a1.annotate("", xy=(float(wp), 0.0), xytext=(float(wp), -float(gm)),
                        arrowprops={"arrowstyle": "<->", "color": COLORS[3]})
            a1.text(float(wp) * 1.1, -float(gm) / 2, f"GM {float(gm):.1f} dB", color=COLORS[3], fontsize=8)
    if dt:
        for ax in (a1, a2):
            ax.axvline(np.pi / dt, color="0.5", lw=0.8, ls=(0, (1, 2)))
        a1.text(np.pi / dt, a1.get_ylim()[1], " Nyquist", fontsize=7, color="0.4", va="top", ha="right")
    a1.legend(loc="best")
    a2.legend(loc="best")
    return finish(fig, path, (title + "\n" if title else "") + (_margin_text(margins) if margins else ""), fontsize=9)


def plot_nyquist(L: ArrayLike, margins: Mapping[str, Any] | None = None, *, title: str = "",
                 radius: float = 4.0, path: str | None = None) -> Any:
    """Nyquist plot of L (positive frequencies solid, mirror dashed), -1 and min |1 + L| marked.

    Parameters
    ----------
    L : array_like of shape (k,), complex
        Loop response on an increasing frequency grid.
    margins : mapping, optional
        With "stability_margin" (min |1 + L|) drawn as a circle around -1.
    radius : float
        Half-width of the view around the origin (the curve is clipped there).
    """
    plt = pyplot()
    L = np.asarray(L, dtype=complex)
    fig, ax = plt.subplots(figsize=(5.2, 4.6))
    Lc = np.where(np.abs(L) > 50 * radius, np.nan, L)
    ax.plot(Lc.real, Lc.imag, color=COLORS[0], label="L(jw), w > 0")
    ax.plot(Lc.real, -Lc.imag, color=COLORS[1], ls=LINESTYLES[1], label="w < 0 (mirror)")
    k = len(L) // 2
    if np.isfinite(Lc[k]):
        ax.annotate("", xy=(Lc[k + 1].real, Lc[k + 1].imag), xytext=(Lc[k].real, Lc[k].imag),
                    arrowprops={"arrowstyle": "->", "color": COLORS[0]})
    ax.plot([-1.0], [0.0], marker="+", color=COLORS[2], ms=12, mew=2, ls="none", label="-1")
    if margins and margins.get("stability_margin") is not None and np.isfinite(margins["stability_margin"]):
        r = float(margins["stability_margin"])
        th = np.linspace(0, 2 * np.pi, 200)
        ax.plot(-1 + r * np.cos(th), r * np.sin(th), color=COLORS[2], ls=":", lw=1.0,
                label=f"min |1+L| = {r:.3f}")
    ax.set_xlim(-radius, radius)
    ax.set_ylim(-radius, radius)
    ax.set_aspect("equal")
    ax.set_xlabel("Re L")
    ax.set_ylabel("Im L")
    ax.legend(loc="best", fontsize=7)
    return finish(fig, path, title, ax=ax)


def plot_root_locus(gains: ArrayLike, poles: ArrayLike, *, nominal: ArrayLike | None = None,
                    open_loop: ArrayLike | None = None, gain_label: str = "gain factor k",
                    title: str = "", path: str | None = None, xlim: Sequence[float] | None = None,
                    view_radius: float | None = None) -> Any:
    """Closed-loop poles (rad/s) as a gain (or weight) varies.

    Parameters
    ----------
    gains : array_like of shape (k,)
        The swept factor (log-spaced).
    poles : array_like of shape (k, n), complex
        Poles (s-plane, rad/s) at each gain.
    nominal : array_like of complex, optional
        The design's poles (factor 1), drawn as large open circles.
    open_loop : array_like of complex, optional
        Open-loop poles (crosses).
    view_radius : float, optional
        Show |s| <= this (rad/s); 3x the largest design/open-loop pole by default.
    """
    plt = pyplot()
    g = np.asarray(gains, dtype=float)
    P = np.asarray(poles, dtype=complex)
    ref = [np.abs(np.asarray(z, dtype=complex)) for z in (nominal, open_loop) if z is not None]
    ref_max = max((float(np.max(r[np.isfinite(r)])) for r in ref if np.isfinite(r).any()), default=1.0)
    R = float(view_radius) if view_radius is not None else 3.0 * max(ref_max, 1.0)
    fig, ax = plt.subplots(figsize=(5.8, 4.4))
    gg = np.repeat(np.log10(g), P.shape[1])
    pr, pi = P.real.ravel(), P.imag.ravel()
    inside = np.isfinite(pr) & (np.abs(pr + 1j * pi) <= R)
    sc = ax.scatter(pr[inside], pi[inside], c=gg[inside], cmap="viridis", s=7, vmin=gg.min(), vmax=gg.max())
    cb = fig.colorbar(sc, ax=ax)
    cb.set_label(f"log10({gain_label})")
    if open_loop is not None:
        z = np.asarray(open_loop, dtype=complex)
        ax.scatter(z.real, z.imag, marker="x", s=60, color=COLORS[2], label="open loop", zorder=3)
    if nominal is not None:
        z = np.asarray(nominal, dtype=complex)
        z = z[np.isfinite(z) & (np.abs(z) <= R)]
        ax.scatter(z.real, z.imag, marker="o", s=55, facecolors="none", edgecolors=COLORS[0], linewidths=1.5,
                   label="design (factor 1)", zorder=4)
    ax.axvline(0.0, color="0.3", lw=0.9)
    ax.axhline(0.0, color="0.3", lw=0.9)
    ax.set_xlim(-R, 0.6 * R)
    ax.set_ylim(-0.8 * R, 0.8 * R)
    n_out = int((~inside).sum())
    if n_out:
        ax.text(0.01, 0.01, f"view |s| <= {R:.3g} rad/s ({100 * n_out / inside.size:.0f} % of the points outside)",
                transform=ax.transAxes, fontsize=7, color="0.35")
    if xlim is not None:
        ax.set_xlim(*xlim)
    ax.set_xlabel("Re(s) (rad/s)")
    ax.set_ylabel("Im(s) (rad/s)")
    ax.legend(loc="best")
    return finish(fig, path, title, ax=ax)
