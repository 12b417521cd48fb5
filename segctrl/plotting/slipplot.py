"""Slip-plant figures: ground speed against wheel surface speed (the report's Figures 22 and 24)."""

from __future__ import annotations

from typing import Any

import numpy as np

from segctrl.errors import ParameterError
from segctrl.plotting.style import COLORS, LINESTYLES, finish_panels, panel_axes, plot_function

__all__ = ["plot_slip_open_loop"]


@plot_function
def plot_slip_open_loop(result: Any, *, wheel_radius: float | None = None, ax: Any = None, path: str | None = None,
                        title: str | None = None) -> Any:
    """x(t) (m), theta(t) (rad) and speeds x_dot vs R*wheel_rate (m/s) of a slip-plant run.

    Parameters
    ----------
    result : OpenLoopResult
        With six states [x, x_dot, theta, theta_dot, wheel_angle, wheel_rate] (four on the
        ideal plant: no wheel curves, an empty speed panel).
    wheel_radius : float, optional
        R (m), scaling the wheel angle and rate to ground units; needed with six states.
    ax : Axes or sequence of 3 Axes, optional
        Panels [x (m), theta (rad), speeds (m/s)] against t (s); one Axes draws theta(t) only.
    path : str, optional
        Where to save (PNG/SVG from the suffix), atomically.
    title : str, optional
        The inputs and the tip by default.

    Returns
    -------
    Figure, or the Axes when one Axes is given
    """
    fig, (ax1, ax2, ax3), mode = panel_axes(ax, 3, headline=1, figsize=(6.4, 6.4), sharex=True)
    t, s = result.t, result.states
    if s.shape[1] > 4 and wheel_radius is None:
        raise ParameterError("wheel_radius = None: a slip-plant run (six states) needs the wheel radius R (m) "
                             "to draw R * wheel angle and R * wheel rate")
    R = float(wheel_radius) if wheel_radius is not None else float("nan")
    if ax1 is not None:
        ax1.plot(t, s[:, 0], color=COLORS[0], label="x (ground)")
        if s.shape[1] > 4:
            ax1.plot(t, R * s[:, 4], color=COLORS[2], ls=LINESTYLES[1], label="R * wheel angle (encoder)")
    if ax3 is not None and s.shape[1] > 4:
        ax3.plot(t, s[:, 1], color=COLORS[0], label="x_dot (ground speed)")
        ax3.plot(t, R * s[:, 5], color=COLORS[2], ls=LINESTYLES[1], label="R * wheel rate (wheel surface)")
        ax3.legend(loc="best")
    if ax1 is not None:
        ax1.set_ylabel("x (m)")
        ax1.legend(loc="best")
    if ax2 is not None:
        ax2.plot(t, s[:, 2], color=COLORS[1], ls=LINESTYLES[2], label="theta")
        ax2.axhline(np.pi / 2, color="0.5", lw=0.8, ls=":")
        ax2.axhline(-np.pi / 2, color="0.5", lw=0.8, ls=":")
        ax2.set_ylabel("theta (rad)")
    if ax3 is not None:
        ax3.set_ylabel("speed (m/s)")
    for a in (ax1, ax2, ax3) if mode != "own" else (ax3,):
        if a is not None:
            a.set_xlabel("t (s)")
    F, beta = result.inputs[0]
    sub = f"F_T = {F:.5f} N, beta = {beta:g} rad ({result.model} plant)"
    if result.tip is not None:
        sub += f": tips {result.tip.direction} at t = {result.tip.time:.2f} s, x = {result.tip.x:.3f} m"
    return finish_panels(fig, [ax1, ax2, ax3], mode, path, title or sub)
