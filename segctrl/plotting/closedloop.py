"""Closed-loop time responses, with the actuator limits drawn."""

from __future__ import annotations

from typing import Any

import numpy as np

from segctrl.errors import SegctrlError
from segctrl.plotting.style import (
    COLORS,
    LINESTYLES,
    finish_axes,
    finish_panels,
    panel_axes,
    plot_function,
    single_axes,
)

__all__ = ["plot_batch_theta", "plot_closed_loop"]


@plot_function
def plot_closed_loop(result: Any, *, ax: Any = None, path: str | None = None, title: str | None = None) -> Any:
    """theta, speed (with the command), F_T and beta (with their limits) against time.

    Parameters
    ----------
    result : ClosedLoopResult
    ax : Axes or sequence of 4 Axes, optional
        Panels [theta (rad), speed (m/s), F_T (N), beta (rad)] against t (s); one Axes
        draws theta(t) only.
    path : str, optional
        Where to save (PNG/SVG from the suffix), atomically.
    title : str, optional
        Title; the controller by default, with the outcome below it.

    Returns
    -------
    Figure, or the Axes when one Axes is given
    """
    fig, (a_th, a_v, a_F, a_b), mode = panel_axes(ax, 4, headline=0, figsize=(6.4, 7.2), sharex=True)
    t, s, u = result.t, result.states, result.inputs
    if a_th is not None:
        a_th.plot(t, s[:, 2], color=COLORS[0], label="theta")
        if "theta_meas" in result.measurement_names and np.any(result.measurements[:, 2] != s[:, 2]):
            a_th.plot(t, result.measurements[:, 2], color=COLORS[6], lw=0.7, ls=LINESTYLES[3],
                      label="theta measured")
        # the verdict's settling band (segctrl.simulate.verdict), about the pitch the run settled at
        band = None if result.scenario is None else float(result.scenario.settle_theta_band)
        final = s[np.isfinite(s[:, 2]), 2]
        if band and final.size and final.size == s.shape[0]:
            for sign in (1, -1):
                a_th.axhline(final[-1] + sign * band, color="0.6", lw=0.7, ls=":",
                             label="settling band" if sign > 0 else None)
        a_th.set_ylabel("theta (rad)")
        a_th.legend(loc="best")
    if a_v is not None:
        a_v.plot(t, s[:, 1], color=COLORS[1], label="x_dot")
        a_v.plot(t, result.reference, color=COLORS[2], ls="--", drawstyle="steps-post", label="speed command")
        a_v.set_ylabel("speed (m/s)")
        a_v.legend(loc="best")
    f_max, b_max = result.limits[0], result.limits[1]
    if a_F is not None:
        a_F.plot(t, u[:, 0], color=COLORS[3], drawstyle="steps-post", label="F_T")
        for sign in (1, -1):
            a_F.axhline(sign * f_max, color=COLORS[2], lw=0.9, ls="-.", label="limit" if sign > 0 else None)
        a_F.set_ylabel("F_T (N)")
        a_F.legend(loc="best")
    if a_b is not None:
        a_b.plot(t, u[:, 1], color=COLORS[4], drawstyle="steps-post", label="beta (actuator)")
        if np.any(result.lean != 0):
            a_b.plot(t, result.lean, color=COLORS[5], ls="--", label="rider lean")
        for sign in (1, -1):
            a_b.axhline(sign * b_max, color=COLORS[2], lw=0.9, ls="-.", label="limit" if sign > 0 else None)
        a_b.set_ylabel("beta (rad)")
        a_b.legend(loc="best")
    for a in (a_th, a_v, a_F, a_b) if mode != "own" else (a_b,):
        if a is not None:
            a.set_xlabel("t (s)")
    m = result.metrics
    if title is None:
        title = result.controller
    if m["tipped"]:
        sub = f"tipped at t = {m['time_upright']:.2f} s"
    else:
        settle = f"{m['settling_time']:.2f} s" if np.isfinite(m["settling_time"]) else "not settled"
        sub = (f"upright; max |theta| = {m['max_abs_theta']:.3f} rad, settling {settle}, "
               f"peak F_T = {m['peak_thrust']:.0f} N")
    return finish_panels(fig, [a_th, a_v, a_F, a_b], mode, path, f"{title}\n{sub}")


@plot_function
def plot_batch_theta(result: Any, *, max_runs: int = 50, ax: Any = None, path: str | None = None,
                     title: str | None = None) -> Any:
    """theta(t) (rad) of up to ``max_runs`` runs of a BatchResult kept with trajectories.

    Parameters
    ----------
    result : BatchResult
        Run with ``keep_trajectories=True``; tipped runs are drawn in the warning colour.
    max_runs : int
        At most this many runs are drawn.
    ax : Axes, optional
        Draw into this Axes instead of a new Figure.
    path : str, optional
        Where to save (PNG/SVG from the suffix), atomically.
    title : str, optional
        The controller and its upright fraction by default.

    Returns
    -------
    Axes
    """
    if result.states is None:
        raise SegctrlError("plot_batch_theta: the batch was run without keep_trajectories=True")
    fig, ax, owned = single_axes(ax, figsize=(6.4, 3.6))
    for i in range(min(result.n, max_runs)):
        ax.plot(result.t, result.states[i, :, 2], color=COLORS[2] if result.metrics["tipped"][i] else COLORS[1],
                lw=0.7, alpha=0.7)
    ax.axhline(np.pi / 2, color="0.5", lw=0.8, ls=":")
    ax.axhline(-np.pi / 2, color="0.5", lw=0.8, ls=":")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("theta (rad)")
    default = f"{result.controller}: {result.n} runs, {100 * result.upright_fraction:.1f}% upright"
    return finish_axes(fig, ax, owned, path, title or default)
