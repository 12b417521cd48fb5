"""Pole maps in the s-plane (rad/s)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from segctrl.plotting.style import COLORS, finish_axes, outside_legend, plot_function, single_axes

__all__ = ["MARKERS", "plot_pole_map"]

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
        marker = MARKERS[k % len(MARKERS)]
        color = COLORS[k % len(COLORS)]
        style = ({"color": color, "s": 60} if marker == "x" else
                 {"facecolors": "none", "edgecolors": color, "s": 42})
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
    outside_legend(ax)
    return finish_axes(fig, ax, owned, path, title)
