"""Frequency-domain figures: Bode with the margins marked, Nyquist, root loci.

These draw arrays: compute the response with :func:`segctrl.analysis.frequency_response`
and the margins with :func:`segctrl.analysis.loop_margins` (the same evaluation), then
pass ``w``, ``L`` and ``margins.to_dict()`` here.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from segctrl.plotting.style import (
    COLORS,
    LINESTYLES,
    finish_axes,
    finish_panels,
    outside_legend,
    panel_axes,
    plot_function,
    single_axes,
)

__all__ = ["plot_bode", "plot_nyquist", "plot_root_locus"]


def _margin_text(m: Mapping[str, Any]) -> str:
    def f(v: Any, unit: str, digits: str = ".3g") -> str:
        if v is None:
            return "none"
        v = float(v)
        if not np.isfinite(v):
            return "inf" if v > 0 else "-inf"
        return f"{v:{digits}}{unit}"

    disk = m.get("disk_margin") or {}
    if m.get("gain_margin_lower_db") is not None or m.get("gain_margin_upper_db") is not None:
        gm = (f"GM down {f(m.get('gain_margin_lower_db'), ' dB', '+.3g')} / "
              f"up {f(m.get('gain_margin_upper_db'), ' dB', '+.3g')}")
    else:
        gm = f"GM {f(m.get('gain_margin_db'), ' dB')}"
    return (f"{gm}, PM {f(m.get('phase_margin_deg'), ' deg')}, "
            f"delay {f(m.get('delay_margin_s'), ' s')},\ndisk +-{f(disk.get('gain_margin_db'), ' dB')} / "
            f"+-{f(disk.get('phase_margin_deg'), ' deg')}, Ms {f(m.get('Ms'), '')}")


def _phase_deg(L: np.ndarray) -> np.ndarray:
    """Unwrapped phase (deg); NaN where L is not finite (the unwrapping skips those points)."""
    ph = np.full(L.shape, np.nan)
    ok = np.isfinite(L)
    ph[ok] = np.degrees(np.unwrap(np.angle(L[ok])))
    return ph


def _gain_margin_marks(m: Mapping[str, Any]) -> list[tuple[float, float, str, str]]:
    """(phase crossover rad/s, gain margin dB, label, colour) of the lower and upper gain margins.

    The crossovers' "gain" is the critical gain factor k at which 1 + k L = 0 there; the
    lower margin (gain may drop by) and the upper one (gain may rise by, e.g. the limit the
    sampling sets) are each matched to the crossover whose 20 log10 k is nearest. Without a
    crossover list the nearest margin is drawn at ``phase_crossover_rad_s``.
    """
    out: list[tuple[float, float, str, str]] = []
    cross = [c for c in ((m.get("crossovers") or {}).get("phase") or [])
             if c.get("gain") is not None and float(c["gain"]) > 0 and np.isfinite(float(c["gain"]))]
    pairs = (("gain_margin_lower_db", "GM down", COLORS[3]), ("gain_margin_upper_db", "GM up", COLORS[4]))
    for key, label, color in pairs:
        gm = m.get(key)
        if gm is None or not np.isfinite(float(gm)) or not cross:
            continue
        c = min(cross, key=lambda c: abs(20 * np.log10(float(c["gain"])) - float(gm)))
        out.append((float(c["omega"]), float(gm), label, color))
    if not out:
        wp, gm = m.get("phase_crossover_rad_s"), m.get("gain_margin_db")
        if wp and gm is not None and np.isfinite(float(gm)):
            out.append((float(wp), float(gm), "GM", COLORS[3]))
    return out


@plot_function
def plot_bode(w: ArrayLike, L: ArrayLike, margins: Mapping[str, Any] | None = None, *, dt: float | None = None,
              ax: Any = None, path: str | None = None, title: str | None = None) -> Any:
    """Bode plot of a loop L with gain/phase crossovers and margins marked.

    Parameters
    ----------
    w : array_like of shape (k,)
        Frequencies (rad/s).
    L : array_like of shape (k,), complex
        Loop response (:func:`segctrl.analysis.frequency_response`); non-finite points
        (singular ones are NaN) are left as gaps.
    margins : mapping, optional
        ``MarginsResult.to_dict()``: gain_margin_db, gain_margin_lower_db,
        gain_margin_upper_db, crossovers, phase_margin_deg, gain_crossover_rad_s,
        phase_crossover_rad_s, delay_margin_s, disk_margin, Ms. Both the lower and the
        upper gain margin are marked at their phase crossovers.
    dt : float, optional
        Sample time (s); the Nyquist frequency pi/dt is drawn.
    ax : Axes or sequence of 2 Axes, optional
        Panels [magnitude (dB), phase (deg)]; one Axes draws the magnitude only.
    path : str, optional
        Save to this file (PNG/SVG from the suffix), atomically.
    title : str, optional
        Drawn above the margins' summary line.

    Returns
    -------
    Figure, or the Axes when one Axes is given
    """
    w = np.asarray(w, dtype=float)
    L = np.asarray(L, dtype=complex)
    with np.errstate(invalid="ignore"):
        mag = 20 * np.log10(np.maximum(np.abs(L), 1e-300))
    ph = _phase_deg(L)
    # Shift the unwrapped phase so that it is read against -180 deg near the crossover.
    if margins and margins.get("gain_crossover_rad_s"):
        k = int(np.argmin(np.abs(w - float(margins["gain_crossover_rad_s"]))))
        if np.isfinite(ph[k]):
            ph = ph - 360.0 * np.round((ph[k] + 180.0 - float(margins.get("phase_margin_deg") or 0.0)) / 360.0)
    fig, (a1, a2), mode = panel_axes(ax, 2, headline=0, figsize=(6.4, 5.0), sharex=True)
    drawn = [a for a in (a1, a2) if a is not None]
    if a1 is not None:
        a1.semilogx(w, mag, color=COLORS[0], label="|L|")
        a1.axhline(0.0, color="0.4", lw=0.8, ls=":")
        a1.set_ylabel("magnitude (dB)")
    if a2 is not None:
        a2.semilogx(w, ph, color=COLORS[1], ls=LINESTYLES[1], label="arg L")
        a2.axhline(-180.0, color="0.4", lw=0.8, ls=":", label="-180 deg")
        a2.set_ylabel("phase (deg)")
        a2.set_xlabel("frequency (rad/s)")
    if mode == "one":
        a1.set_xlabel("frequency (rad/s)")
    if margins:
        wc = margins.get("gain_crossover_rad_s")
        pm = margins.get("phase_margin_deg")
        if wc and pm is not None and np.isfinite(pm):
            for a in drawn:
                a.axvline(float(wc), color=COLORS[2], ls="--", lw=0.9)
            if a2 is not None:
                a2.annotate("", xy=(float(wc), -180.0 + float(pm)), xytext=(float(wc), -180.0),
                            arrowprops={"arrowstyle": "<->", "color": COLORS[2]})
                a2.text(float(wc) * 1.1, -180.0 + float(pm) / 2, f"PM {float(pm):.1f} deg", color=COLORS[2],
                        fontsize=8)
        for wp, gm, label, color in _gain_margin_marks(margins):
            for a in drawn:
                a.axvline(wp, color=color, ls="-.", lw=0.9)
            if a1 is not None:
                a1.annotate("", xy=(wp, 0.0), xytext=(wp, -gm),
                            arrowprops={"arrowstyle": "<->", "color": color})
                a1.text(wp / 1.1 if wp * 1.2 > w[-1] else wp * 1.1, -gm / 2, f"{label} {gm:+.1f} dB", color=color,
                        fontsize=8, ha="right" if wp * 1.2 > w[-1] else "left")
    if dt:
        for a in drawn:
            a.axvline(np.pi / dt, color="0.5", lw=0.8, ls=(0, (1, 2)))
        if a1 is not None:
            a1.text(np.pi / dt, a1.get_ylim()[1], " Nyquist", fontsize=7, color="0.4", va="top", ha="right")
    for a in drawn:
        outside_legend(a)
    head = (title + "\n" if title else "") + (_margin_text(margins) if margins else "")
    return finish_panels(fig, [a1, a2], mode, path, head, fontsize=9)


@plot_function
def plot_nyquist(L: ArrayLike, margins: Mapping[str, Any] | None = None, *, radius: float = 4.0, ax: Any = None,
                 path: str | None = None, title: str | None = None) -> Any:
    """Nyquist plot of L (positive frequencies solid, mirror dashed), -1 and min |1 + L| marked.

    Parameters
    ----------
    L : array_like of shape (k,), complex
        Loop response on an increasing frequency grid.
    margins : mapping, optional
        With "stability_margin" (min |1 + L|) drawn as a circle around -1.
    radius : float
        Half-width of the view around the origin (the curve is clipped there).
    ax : Axes, optional
        Draw into this Axes instead of a new Figure.
    path : str, optional
        Save to this file (PNG/SVG from the suffix), atomically.
    title : str, optional

    Returns
    -------
    Axes
    """
    L = np.asarray(L, dtype=complex)
    fig, ax, owned = single_axes(ax, figsize=(5.2, 4.6))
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
    outside_legend(ax, fontsize=7)
    return finish_axes(fig, ax, owned, path, title)


@plot_function
def plot_root_locus(gains: ArrayLike, poles: ArrayLike, *, nominal: ArrayLike | None = None,
                    open_loop: ArrayLike | None = None, gain_label: str = "gain factor k",
                    xlim: Sequence[float] | None = None, view_radius: float | None = None, ax: Any = None,
                    path: str | None = None, title: str | None = None) -> Any:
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
    gain_label : str
        Name of the swept factor, for the colour bar.
    xlim : (float, float), optional
        Real-axis limits (rad/s), overriding the view.
    view_radius : float, optional
        Show |s| <= this (rad/s); 3x the largest design/open-loop pole by default.
    ax : Axes, optional
        Draw into this Axes (its figure gets the colour bar) instead of a new Figure.
    path : str, optional
        Save to this file (PNG/SVG from the suffix), atomically.
    title : str, optional

    Returns
    -------
    Axes
    """
    g = np.asarray(gains, dtype=float)
    P = np.asarray(poles, dtype=complex)
    ref = [np.abs(np.asarray(z, dtype=complex)) for z in (nominal, open_loop) if z is not None]
    ref_max = max((float(np.max(r[np.isfinite(r)])) for r in ref if np.isfinite(r).any()), default=1.0)
    R = float(view_radius) if view_radius is not None else 3.0 * max(ref_max, 1.0)
    fig, ax, owned = single_axes(ax, figsize=(5.8, 4.4))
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
    outside_legend(ax)
    return finish_axes(fig, ax, owned, path, title)
