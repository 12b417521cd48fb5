"""Closed-loop time responses, with the actuator limits drawn."""

from __future__ import annotations

from typing import Any

import numpy as np

from segctrl.plotting.style import COLORS, LINESTYLES, finish, pyplot

__all__ = ["plot_batch_theta", "plot_closed_loop"]


def plot_closed_loop(result: Any, path: str | None = None, *, title: str | None = None) -> Any:
    """theta, speed (with the command), F_T and beta (with their limits) against time.

    Parameters
    ----------
    result : ClosedLoopResult
    path : str, optional
        Where to save (PNG/SVG from the suffix).
    title : str, optional
        Figure title; the controller and its outcome by default.

    Returns
    -------
    matplotlib.figure.Figure
    """
    plt = pyplot()
    fig, axes = plt.subplots(4, 1, figsize=(6.4, 7.2), sharex=True)
    t, s, u = result.t, result.states, result.inputs
    ax = axes[0]
    ax.plot(t, s[:, 2], color=COLORS[0], label="theta")
    if np.any(result.measurements[:, 2] != s[:, 2]):
        ax.plot(t, result.measurements[:, 2], color=COLORS[6], lw=0.7, ls=LINESTYLES[3], label="theta measured")
    band = getattr(result.scenario, "settle_band", None)
    if band:
        for sign in (1, -1):
            ax.axhline(sign * band, color="0.6", lw=0.7, ls=":", label="settling band" if sign > 0 else None)
    ax.set_ylabel("theta (rad)")
    ax.legend(loc="best")
    ax = axes[1]
    ax.plot(t, s[:, 1], color=COLORS[1], label="x_dot")
    ax.plot(t, result.reference, color=COLORS[2], ls="--", drawstyle="steps-post", label="speed command")
    ax.set_ylabel("speed (m/s)")
    ax.legend(loc="best")
    f_max, b_max = result.limits[0], result.limits[1]
    ax = axes[2]
    ax.plot(t, u[:, 0], color=COLORS[3], drawstyle="steps-post", label="F_T")
    for sign in (1, -1):
        ax.axhline(sign * f_max, color=COLORS[2], lw=0.9, ls="-.", label="limit" if sign > 0 else None)
    ax.set_ylabel("F_T (N)")
    ax.legend(loc="best")
    ax = axes[3]
    ax.plot(t, u[:, 1], color=COLORS[4], drawstyle="steps-post", label="beta (actuator)")
    if np.any(result.lean != 0):
        ax.plot(t, result.lean, color=COLORS[5], ls="--", label="rider lean")
    for sign in (1, -1):
        ax.axhline(sign * b_max, color=COLORS[2], lw=0.9, ls="-.", label="limit" if sign > 0 else None)
    ax.set_ylabel("beta (rad)")
    ax.set_xlabel("t (s)")
    ax.legend(loc="best")
    m = result.metrics
    if title is None:
        title = result.controller
    if m["tipped"]:
        sub = f"tipped at t = {m['time_upright']:.2f} s"
    else:
        settle = f"{m['settling_time']:.2f} s" if np.isfinite(m["settling_time"]) else "not settled"
        sub = (f"upright; max |theta| = {m['max_abs_theta']:.3f} rad, settling {settle}, "
               f"peak F_T = {m['peak_thrust']:.0f} N")
    return finish(fig, path, f"{title}\n{sub}")


def plot_batch_theta(result: Any, path: str | None = None, *, max_runs: int = 50, title: str | None = None) -> Any:
    """theta(t) of up to ``max_runs`` runs of a BatchResult kept with trajectories."""
    if result.states is None:
        from segctrl.errors import SegctrlError

        raise SegctrlError("plot_batch_theta: the batch was run without keep_trajectories=True")
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    for i in range(min(result.n, max_runs)):
        ax.plot(result.t, result.states[i, :, 2], color=COLORS[2] if result.metrics["tipped"][i] else COLORS[1],
                lw=0.7, alpha=0.7)
    ax.axhline(np.pi / 2, color="0.5", lw=0.8, ls=":")
    ax.axhline(-np.pi / 2, color="0.5", lw=0.8, ls=":")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("theta (rad)")
    default = f"{result.controller}: {result.n} runs, {100 * result.upright_fraction:.1f}% upright"
    return finish(fig, path, title or default, ax=ax)
