"""Closed-loop time responses: linear steps and nonlinear runs with actuator limits drawn."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from segctrl.plotting.style import COLORS, LINESTYLES, finish, pyplot

__all__ = ["plot_responses", "plot_solve_times"]


def plot_responses(
    runs: Sequence[Mapping[str, Any]],
    *,
    limits: Mapping[str, float] | None = None,
    speed_command: tuple[np.ndarray, np.ndarray] | None = None,
    title: str = "",
    tip_lines: bool = False,
    path: str | None = None,
) -> Any:
    """Speed, pitch, thrust and lean of one or more runs.

    Parameters
    ----------
    runs : sequence of mapping
        Each ``{"label", "t" (k,), "states" (k, 4), "inputs" (k, 2)}`` with states
        [x, x_dot, theta, theta_dot] (m, m/s, rad, rad/s) and inputs [F_T, beta] (N, rad).
    limits : mapping, optional
        ``{"thrust_max": N, "beta_max": rad}``: drawn as hatched bands on the input panels.
    speed_command : (t, r), optional
        The speed command (s, m/s), drawn on the speed panel.
    tip_lines : bool
        Draw the tip angle |theta| = pi/2 on the pitch panel.
    """
    plt = pyplot()
    fig, axes = plt.subplots(2, 2, figsize=(9.0, 5.6), sharex=True)
    (a_v, a_th), (a_F, a_b) = axes
    for k, run in enumerate(runs):
        t, s, u = np.asarray(run["t"]), np.asarray(run["states"]), np.asarray(run["inputs"])
        kw = {"color": COLORS[k % len(COLORS)], "ls": LINESTYLES[k % len(LINESTYLES)], "label": run["label"]}
        a_v.plot(t, s[:, 1], **kw)
        a_th.plot(t, s[:, 2], **kw)
        if len(u) == len(t):
            a_F.plot(t, u[:, 0], drawstyle="steps-post", **kw)
            a_b.plot(t, u[:, 1], drawstyle="steps-post", **kw)
        else:
            a_F.plot(t[: len(u)], u[:, 0], drawstyle="steps-post", **kw)
            a_b.plot(t[: len(u)], u[:, 1], drawstyle="steps-post", **kw)
    if speed_command is not None:
        a_v.plot(speed_command[0], speed_command[1], color="0.5", ls=":", lw=1.2, label="speed command")
    if tip_lines:
        for sgn in (1, -1):
            a_th.axhline(sgn * np.pi / 2, color="0.5", ls=":", lw=0.8)
    if limits:
        for ax, key, col, unit in ((a_F, "thrust_max", 0, "N"), (a_b, "beta_max", 1, "rad")):
            v = limits.get(key)
            if v is None or not np.isfinite(v) or v <= 0:
                continue
            peak = max((float(np.nanmax(np.abs(np.asarray(r["inputs"])[:, col]))) for r in runs), default=0.0)
            if peak >= 0.5 * v:
                for sgn in (1, -1):
                    ax.axhline(sgn * v, color="0.2", lw=1.0, ls="--")
                lo, hi = ax.get_ylim()
                ax.set_ylim(min(lo, -1.08 * v), max(hi, 1.08 * v))
                note = f"dashed: limit +-{v:g} {unit}"
            else:
                note = f"limit +-{v:g} {unit} off scale (peak {100 * peak / v:.0f} % of it)"
            ax.text(0.99, 0.02, note, transform=ax.transAxes, ha="right", va="bottom", fontsize=7, color="0.3")
    a_v.set_ylabel("speed x_dot (m/s)")
    a_th.set_ylabel("pitch theta (rad)")
    a_F.set_ylabel("thrust F_T (N)")
    a_b.set_ylabel("lean beta (rad)")
    a_F.set_xlabel("t (s)")
    a_b.set_xlabel("t (s)")
    a_v.legend(loc="best", fontsize=7)
    return finish(fig, path, title)


def plot_solve_times(times_ms: Mapping[str, np.ndarray], *, title: str = "", path: str | None = None) -> Any:
    """Histogram of per-step solve times (ms) with median and p95 marked.

    Parameters
    ----------
    times_ms : mapping label -> array of shape (k,)
        Solve times in milliseconds.
    """
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.0, 3.6))
    hatches = ("", "//", "..", "xx")
    for k, (label, t) in enumerate(times_ms.items()):
        t = np.asarray(t, dtype=float)
        t = t[np.isfinite(t)]
        if not t.size:
            continue
        med, p95 = np.median(t), np.percentile(t, 95)
        ax.hist(t, bins=40, histtype="stepfilled", alpha=0.35, color=COLORS[(k + 1) % len(COLORS)],
                hatch=hatches[k % len(hatches)], edgecolor=COLORS[(k + 1) % len(COLORS)],
                label=f"{label}: median {med:.3f} ms, p95 {p95:.3f} ms")
        ax.axvline(med, color=COLORS[(k + 1) % len(COLORS)], ls="--", lw=1)
        ax.axvline(p95, color=COLORS[(k + 1) % len(COLORS)], ls=":", lw=1)
    ax.set_xlabel("solve time per control step (ms)")
    ax.set_ylabel("steps")
    ax.legend(loc="best", fontsize=7)
    return finish(fig, path, title, ax=ax)
