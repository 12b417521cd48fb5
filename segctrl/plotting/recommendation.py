"""The side-by-side recommendation figure: every controller on the same scenarios."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from segctrl.plotting.robustness import HATCHES
from segctrl.plotting.style import COLORS, finish_panels, panel_axes, plot_function

__all__ = ["plot_recommendation"]


@plot_function
def plot_recommendation(names: Sequence[str], metrics: Sequence[Mapping[str, Any]],
                        panels: Sequence[tuple[str, str]], *, ax: Any = None, path: str | None = None,
                        title: str | None = None) -> Any:
    """One horizontal bar panel per metric, one bar per controller.

    Parameters
    ----------
    names : sequence of str
        Controllers, in table order.
    metrics : sequence of mapping
        Per controller: metric key -> value (float, None for not available), and
        optionally ``key + "_ci"`` -> (lo, hi) drawn as an error bar.
    panels : sequence of (key, axis label with unit)
    ax : Axes or sequence of len(panels) Axes, optional
        One Axes per panel (a single Axes draws the first panel); a new Figure with
        three panels a row by default.
    path : str, optional
        Where to save (PNG/SVG from the suffix), atomically.
    title : str, optional

    Returns
    -------
    Figure, or the Axes when one Axes is given
    """
    ncol = 3
    nrow = int(np.ceil(len(panels) / ncol))
    fig, axes, mode = panel_axes(ax, len(panels), headline=0, ncols=ncol,
                                 figsize=(11.0, 1.2 + nrow * (0.32 * len(names) + 1.0)))
    y = np.arange(len(names))[::-1]
    for i, (key, label) in enumerate(panels):
        ax = axes[i]
        if ax is None:
            continue
        vals = [m.get(key) for m in metrics]
        finite = [float(v) for v in vals if v is not None and np.isfinite(float(v))]
        top = max(finite, default=1.0) or 1.0
        for k, v in enumerate(vals):
            if v is None or not np.isfinite(float(v)):
                ax.text(0.02 * top, y[k], "n/a", va="center", fontsize=7, color="0.4")
                continue
            ax.barh(y[k], float(v), color="white", edgecolor=COLORS[0], hatch=HATCHES[k % len(HATCHES)])
            ci = metrics[k].get(key + "_ci")
            if ci is not None:
                ax.errorbar([float(v)], [y[k]], xerr=[[float(v) - ci[0]], [ci[1] - float(v)]], fmt="none",
                            color=COLORS[2], capsize=3)
            # thrusts (N) to the report's fifth decimal (86.07374 N must not read as 86.07), no trailing zeros
            shown = (f"{float(v):.5f}".rstrip("0").rstrip(".") if "thrust" in key else f"{float(v):.4g}")
            ax.text(float(v) + 0.02 * top, y[k], shown, va="center", fontsize=7)
        ax.set_yticks(y, names if i % ncol == 0 or mode != "own" else [""] * len(names))
        ax.set_xlim(0, 1.25 * top)
        ax.set_xlabel(label)
        ax.grid(axis="y", visible=False)
    return finish_panels(fig, axes, mode, path, title)
