"""Pole maps in the s-plane (rad/s)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from segctrl.plotting.style import COLORS, finish_axes, outside_legend, plot_function, single_axes

__all__ = ["MARKERS", "ZOOM_SHARE", "dominant_span", "plot_pole_map"]

#: Marker per set, so that sets stay distinct printed in grey.
MARKERS = ("x", "o", "s", "^", "D", "v", "P")


@plot_function
def plot_pole_map(
    sets: Sequence[tuple[str, ArrayLike]],
    *,
    damping_lines: Sequence[float] = (0.3, 0.7),
    ax: Any = None,
    path: str | None = None,
    title: str | None = None,
) -> Any:
    """Poles of several systems on one s-plane.

    Parameters
    ----------
    sets : sequence of (label, poles)
        Each a label and an array of complex poles (rad/s); the first set is drawn
        with crosses (open loop, by convention), the others with open markers.
    damping_lines : sequence of float
        Constant damping-ratio rays to draw (grey, dotted).
    ax : Axes, optional
        Draw into this Axes instead of a new Figure.
    path : str, optional
        Save to this file (PNG/SVG from the suffix), atomically.
    title : str, optional

    When one fast pole sets the scale and the dominant (slow) poles crowd the origin
    (:func:`dominant_span`), an inset shows them zoomed.

    Returns
    -------
    Axes
    """
    fig, ax, owned = single_axes(ax, figsize=(5.6, 4.2))
    allp = np.concatenate([np.atleast_1d(np.asarray(p, dtype=complex)) for _, p in sets] or [np.zeros(1)])
    span = float(np.max(np.abs(allp))) if allp.size else 1.0
    span = span if span > 0 else 1.0
    for k, (label, poles) in enumerate(sets):
        z = np.atleast_1d(np.asarray(poles, dtype=complex))
        marker, style = _marker_style(k, 60, 42)
        ax.scatter(z.real, z.imag, marker=marker, linewidths=1.4, label=f"{label} ({len(z)})", zorder=3, **style)
    ax.axvline(0.0, color="0.3", lw=0.9)
    ax.axhline(0.0, color="0.3", lw=0.9)
    r = 1.15 * span
    for zeta in damping_lines:
        ang = np.arccos(zeta)
        for sgn in (1, -1):
            ax.plot([0, -r * np.cos(ang)], [0, sgn * r * np.sin(ang)], color="0.6", ls=":", lw=0.8)
        ax.annotate(f"zeta={zeta:g}", (-r * np.cos(ang), r * np.sin(ang)), fontsize=7, color="0.4")
    ax.set_xlabel("Re(s) (rad/s)")
    ax.set_ylabel("Im(s) (rad/s)")
    ax.set_xlim(-r, max(0.35 * r, 1.1 * float(np.max(allp.real)) if allp.size else 0.0))
    ax.set_ylim(-r, r)
    zoom = dominant_span(allp)
    if zoom is not None:
        _zoom_inset(ax, sets, zoom)
    outside_legend(ax)
    return finish_axes(fig, ax, owned, path, title)


#: A pole map whose slow poles all lie within this share of its largest |s| gets a zoomed inset on them.
ZOOM_SHARE = 0.2


def dominant_span(poles: ArrayLike) -> float | None:
    """Half-width (rad/s) of a zoom on the dominant (slow) poles, or None when no fast pole hides them.

    The poles with |s| below :data:`ZOOM_SHARE` of the largest |s| are the dominant ones; when
    there are some and a faster pole sets the map's scale, the zoom spans 1.3 times the largest
    of them.
    """
    z = np.atleast_1d(np.asarray(poles, dtype=complex))
    z = z[np.isfinite(z)]
    if z.size < 2:
        return None
    mag = np.abs(z)
    span = float(mag.max())
    slow = mag[mag < ZOOM_SHARE * span]
    if not slow.size or span <= 0:
        return None
    return 1.3 * max(float(slow.max()), 1e-3 * span)


def _marker_style(k: int, size_cross: float, size_circle: float) -> tuple[str, dict[str, Any]]:
    """The marker of the k-th pole set and its scatter style (a cross filled, a circle hollow; sizes in pt^2)."""
    marker = MARKERS[k % len(MARKERS)]
    color = COLORS[k % len(COLORS)]
    style = ({"color": color, "s": size_cross} if marker == "x" else
             {"facecolors": "none", "edgecolors": color, "s": size_circle})
    return marker, style


def _zoom_inset(ax: Any, sets: Sequence[tuple[str, ArrayLike]], half: float) -> None:
    """An inset on the lower left: the same sets within |Re|, |Im| <= ``half`` (rad/s)."""
    ins = ax.inset_axes((0.08, 0.07, 0.36, 0.34))
    right = 0.5 * half
    for k, (_, poles) in enumerate(sets):
        z = np.atleast_1d(np.asarray(poles, dtype=complex))
        marker, style = _marker_style(k, 40, 28)
        ins.scatter(z.real, z.imag, marker=marker, linewidths=1.2, zorder=3, **style)
        near = z[np.isfinite(z) & (np.abs(z) <= half)]
        if near.size:
            right = max(right, 1.2 * float(np.max(near.real)))
    ins.axvline(0.0, color="0.3", lw=0.8)
    ins.axhline(0.0, color="0.3", lw=0.8)
    ins.set_xlim(-half, right)
    ins.set_ylim(-half, half)
    ins.tick_params(labelsize=7)
    ins.set_title(f"dominant poles, |s| < {half:.3g} rad/s", fontsize=7)
    ins.set_facecolor("white")
    ax.indicate_inset_zoom(ins, edgecolor="0.5")
