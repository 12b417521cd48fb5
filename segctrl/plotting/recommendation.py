"""The side-by-side recommendation figure: every controller on the same scenarios."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from segctrl.plotting.robustness import HATCHES
from segctrl.plotting.style import COLORS, finish, pyplot

__all__ = ["plot_recommendation"]


def plot_recommendation(names: Sequence[str], metrics: Sequence[Mapping[str, Any]],
                        panels: Sequence[tuple[str, str]], *, title: str = "", path: str | None = None) -> Any:
    """One horizontal bar panel per metric, one bar per controller.

    Parameters
    ----------
    names : sequence of str
        Controllers, in table order.
    metrics : sequence of mapping
        Per controller: metric key -> value (float, None for not available), and
        optionally ``key + "_ci"`` -> (lo, hi) drawn as an error bar.
    panels : sequence of (key, axis label with unit)
    """
    plt = pyplot()
    ncol = 3
    nrow = int(np.ceil(len(panels) / ncol))
    fig, axes = plt.subplots(nrow, ncol, figsize=(11.0, 1.2 + nrow * (0.32 * len(names) + 1.0)), squeeze=False)
    y = np.arange(len(names))[::-1]
    for i, (key, label) in enumerate(panels):
        ax = axes[i // ncol][i % ncol]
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
            ax.text(float(v) + 0.02 * top, y[k], f"{float(v):.4g}", va="center", fontsize=7)
        ax.set_yticks(y, names if i % ncol == 0 else [""] * len(names))
        ax.set_xlim(0, 1.25 * top)
        ax.set_xlabel(label)
        ax.grid(axis="y", visible=False)
    for j in range(len(panels), nrow * ncol):
        axes[j // ncol][j % ncol].set_visible(False)
    return finish(fig, path, title)
