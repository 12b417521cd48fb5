"""Time-response figures."""

from __future__ import annotations

from typing import Any

import numpy as np

from segctrl.plotting.style import COLORS, finish_panels, panel_axes, plot_function

__all__ = ["plot_open_loop"]


@plot_function
def plot_open_loop(result: Any, *, ax: Any = None, path: str | None = None, title: str | None = None) -> Any:
    """x(t) (m) and theta(t) (rad) of an open-loop run, as the report's Figure 16.

    Parameters
    ----------
    result : OpenLoopResult
    ax : Axes or sequence of 2 Axes, optional
        Panels [x (m), theta (rad)] against t (s); one Axes draws theta(t) only.
    path : str, optional
        Where to save (PNG/SVG from the suffix), atomically.
    title : str, optional
        The inputs and the tip by default.

    Returns
    -------
    Figure, or the Axes when one Axes is given
    """
    fig, (ax1, ax2), mode = panel_axes(ax, 2, headline=1, figsize=(6.4, 4.8), sharex=True)
    if ax1 is not None:
        ax1.plot(result.t, result.states[:, 0], color=COLORS[0], label="x")
        ax1.set_ylabel("x (m)")
        if mode == "many":
            ax1.set_xlabel("t (s)")
    if ax2 is not None:
        ax2.plot(result.t, result.states[:, 2], color=COLORS[1], ls="--", label="theta")
        ax2.axhline(np.pi / 2, color="0.5", lw=0.8, ls=":")
        ax2.axhline(-np.pi / 2, color="0.5", lw=0.8, ls=":", label="tip (|theta| = pi/2)")
        ax2.set_ylabel("theta (rad)")
        ax2.set_xlabel("t (s)")
        ax2.legend(loc="best")
    F, beta = result.inputs[0]
    tip = result.tip
    sub = f"F_T = {F:.5f} N, beta = {beta:g} rad ({result.model} model)"
    if tip is not None:
        sub += f": tips {tip.direction} at t = {tip.time:.2f} s, x = {tip.x:.4f} m"
    return finish_panels(fig, [ax1, ax2], mode, path, title or sub)
