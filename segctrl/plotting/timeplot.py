"""Time-response figures."""

from __future__ import annotations

from typing import Any

import numpy as np

from segctrl.plotting.style import COLORS, finish, pyplot

__all__ = ["plot_open_loop"]


def plot_open_loop(result: Any, path: str | None = None, title: str | None = None) -> Any:
    """x(t) (m) and theta(t) (rad) of an open-loop run, as the report's Figure 16.

    Parameters
    ----------
    result : OpenLoopResult
    path : str, optional
        Where to save (PNG/SVG from the suffix).
    """
    plt = pyplot()
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(6.4, 4.8), sharex=True)
    ax1.plot(result.t, result.states[:, 0], color=COLORS[0], label="x")
    ax1.set_ylabel("x (m)")
    ax2.plot(result.t, result.states[:, 2], color=COLORS[1], ls="--", label="theta")
    ax2.axhline(np.pi / 2, color="0.5", lw=0.8, ls=":")
    ax2.axhline(-np.pi / 2, color="0.5", lw=0.8, ls=":", label="tip (|theta| = pi/2)")
    ax2.set_ylabel("theta (rad)")
    ax2.set_xlabel("t (s)")
    ax2.legend(loc="best")
    F, beta = result.inputs[0]
    tip = result.tip
    sub = f"F_T = {F:g} N, beta = {beta:g} rad ({result.model})"
    if tip is not None:
        sub += f": tips {tip.direction} at t = {tip.time:.2f} s, x = {tip.x:.4f} m"
    return finish(fig, path, title or sub)
