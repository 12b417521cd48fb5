"""Slip-plant figures: ground speed against wheel surface speed (the report's Figures 22 and 24)."""

from __future__ import annotations

from typing import Any

import numpy as np

from segctrl.plotting.style import COLORS, LINESTYLES, finish, pyplot

__all__ = ["plot_slip_open_loop"]


def plot_slip_open_loop(result: Any, plant: Any, path: str | None = None, title: str | None = None) -> Any:
    """x(t) (m), theta(t) (rad) and speeds x_dot vs R*wheel_rate (m/s) of a slip-plant run.

    Parameters
    ----------
    result : OpenLoopResult
        With six states [x, x_dot, theta, theta_dot, wheel_angle, wheel_rate].
    plant : SlipPlant
        For the wheel radius.
    path : str, optional
        Where to save (PNG/SVG from the suffix).
    """
    plt = pyplot()
    fig, (ax1, ax2, ax3) = plt.subplots(3, 1, figsize=(6.4, 6.4), sharex=True)
    t, s = result.t, result.states
    ax1.plot(t, s[:, 0], color=COLORS[0], label="x (ground)")
    if s.shape[1] > 4:
        R = float(np.mean(plant.params.wheel_radius))
        ax1.plot(t, R * s[:, 4], color=COLORS[2], ls=LINESTYLES[1], label="R * wheel angle (encoder)")
        ax3.plot(t, s[:, 1], color=COLORS[0], label="x_dot (ground speed)")
        ax3.plot(t, R * s[:, 5], color=COLORS[2], ls=LINESTYLES[1], label="R * wheel rate (wheel surface)")
        ax3.legend(loc="best")
    ax1.set_ylabel("x (m)")
    ax1.legend(loc="best")
    ax2.plot(t, s[:, 2], color=COLORS[1], ls=LINESTYLES[2], label="theta")
    ax2.axhline(np.pi / 2, color="0.5", lw=0.8, ls=":")
    ax2.axhline(-np.pi / 2, color="0.5", lw=0.8, ls=":")
    ax2.set_ylabel("theta (rad)")
    ax3.set_ylabel("speed (m/s)")
    ax3.set_xlabel("t (s)")
    F, beta = result.inputs[0]
    sub = f"F_T = {F:g} N, beta = {beta:g} rad ({result.model} plant)"
    if result.tip is not None:
        sub += f": tips {result.tip.direction} at t = {result.tip.time:.2f} s, x = {result.tip.x:.3f} m"
    return finish(fig, path, title or sub)
