"""Closed-loop time responses: linear steps and nonlinear runs with actuator limits drawn."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from segctrl.plotting.style import (
    COLORS,
    LINESTYLES,
    finish_axes,
    finish_panels,
    outside_legend,
    panel_axes,
    plot_function,
    single_axes,
)

__all__ = ["plot_responses", "plot_solve_times"]


@plot_function
def plot_responses(
    runs: Sequence[Mapping[str, Any]],
    *,
    limits: Mapping[str, float] | None = None,
    speed_command: tuple[np.ndarray, np.ndarray] | None = None,
    tip_lines: bool = False,
    ax: Any = None,
    path: str | None = None,
    title: str | None = None,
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
    ax : Axes or sequence of 4 Axes, optional
        Panels [speed (m/s), pitch (rad), thrust (N), lean (rad)] against t (s); one Axes
        draws the pitch only.
    path : str, optional
        Where to save (PNG/SVG from the suffix), atomically.
    title : str, optional

    Returns
    -------
    Figure, or the Axes when one Axes is given
    """
    fig, (a_v, a_th, a_F, a_b), mode = panel_axes(ax, 4, headline=1, figsize=(11.5, 5.6), ncols=2, sharex=True)
    for k, run in enumerate(runs):
        t, s, u = np.asarray(run["t"]), np.asarray(run["states"]), np.asarray(run["inputs"])
        kw = {"color": COLORS[k % len(COLORS)], "ls": LINESTYLES[k % len(LINESTYLES)], "label": run["label"]}
        n = len(t) if len(u) == len(t) else len(u)
        for a, y in ((a_v, s[:, 1]), (a_th, s[:, 2])):
            if a is not None:
                a.plot(t, y, **kw)
        for a, y in ((a_F, u[:, 0]), (a_b, u[:, 1])):
            if a is not None:
                a.plot(t if n == len(t) else t[:n], y, drawstyle="steps-post", **kw)
    if speed_command is not None and a_v is not None:
        a_v.plot(speed_command[0], speed_command[1], color="0.5", ls=":", lw=1.2, label="speed command")
    if tip_lines and a_th is not None:
        for sgn in (1, -1):
            a_th.axhline(sgn * np.pi / 2, color="0.5", ls=":", lw=0.8)
    if limits:
        for ax, key, col, unit in ((a_F, "thrust_max", 0, "N"), (a_b, "beta_max", 1, "rad")):
            v = limits.get(key)
            if ax is None or v is None or not np.isfinite(v) or v <= 0:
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
    for a, label in ((a_v, "speed x_dot (m/s)"), (a_th, "pitch theta (rad)"), (a_F, "thrust F_T (N)"),
                     (a_b, "lean beta (rad)")):
        if a is not None:
            a.set_ylabel(label)
    for a in (a_F, a_b) if mode == "own" else (a_v, a_th, a_F, a_b):
        if a is not None:
            a.set_xlabel("t (s)")
    # The legend goes outside the data: right of the top-right panel (with the speed panel's entries).
    src = a_v if a_v is not None else a_th
    handles, labels = src.get_legend_handles_labels()
    dest = a_th if a_th is not None and mode != "one" else src
    outside_legend(dest, handles, labels, width=34)
    return finish_panels(fig, [a_v, a_th, a_F, a_b], mode, path, title)


#: Solve times spread over more than this ratio (largest / smallest) are binned logarithmically: on
#: linear bins the bulk of a fast solver's steps falls in the first bin beside a few slow ones.
LOG_BINS_RATIO = 20.0


def _solve_time_bins(times_ms: Mapping[str, np.ndarray], n: int = 40) -> tuple[np.ndarray, bool]:
    """Bin edges (ms) shared by every set, and whether they are logarithmic."""
    allt = np.concatenate([np.asarray(t, dtype=float).ravel() for t in times_ms.values()] or [np.zeros(0)])
    allt = allt[np.isfinite(allt)]
    pos = allt[allt > 0]
    if pos.size and allt.size and float(pos.max()) > LOG_BINS_RATIO * float(np.percentile(pos, 1)):
        lo = float(np.percentile(pos, 1))
        return np.geomspace(lo, float(pos.max()) * 1.0001, n + 1), True
    if not allt.size:
        return np.linspace(0.0, 1.0, n + 1), False
    lo, hi = float(allt.min()), float(allt.max())
    return np.linspace(lo, hi if hi > lo else lo + 1.0, n + 1), False


@plot_function
def plot_solve_times(times_ms: Mapping[str, np.ndarray], *, budget_ms: float | None = None, ax: Any = None,
                     path: str | None = None, title: str | None = None) -> Any:
    """Histogram of per-step solve times (ms) with median and p95 marked.

    Parameters
    ----------
    times_ms : mapping label -> array of shape (k,)
        Solve times in milliseconds.
    budget_ms : float, optional
        The sample period (ms): stated in the figure with the largest time as a share of it,
        and drawn as a line when the times reach half of it.

    Times spread over more than :data:`LOG_BINS_RATIO` (the largest over the 1st percentile) are
    binned on a log scale, the fastest 1 % in the first bin, so that the bulk of a fast solver's
    steps is visible beside its few slow ones; bins are shared by every set.
    ax : Axes, optional
        Draw into this Axes instead of a new Figure.
    path : str, optional
        Where to save (PNG/SVG from the suffix), atomically.
    title : str, optional

    Returns
    -------
    Axes
    """
    fig, ax, owned = single_axes(ax, figsize=(9.0, 3.8))
    hatches = ("", "//", "..", "xx")
    edges, log = _solve_time_bins(times_ms)
    for k, (label, t) in enumerate(times_ms.items()):
        t = np.asarray(t, dtype=float)
        t = t[np.isfinite(t)]
        if not t.size:
            continue
        med, p95 = np.median(t), np.percentile(t, 95)
        ax.hist(np.maximum(t, edges[0]) if log else t, bins=edges, histtype="stepfilled", alpha=0.35,
                color=COLORS[(k + 1) % len(COLORS)],
                hatch=hatches[k % len(hatches)], edgecolor=COLORS[(k + 1) % len(COLORS)],
                label=f"{label}: median {med:.3f} ms, p95 {p95:.3f} ms")
        ax.axvline(med, color=COLORS[(k + 1) % len(COLORS)], ls="--", lw=1)
        ax.axvline(p95, color=COLORS[(k + 1) % len(COLORS)], ls=":", lw=1)
    xlabel = "solve time per control step (ms" + (", log scale: most steps are far shorter than the longest)"
                                                  if log else ")")
    if log:
        from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

        ax.set_xscale("log")
        ax.xaxis.set_major_locator(LogLocator(base=10.0, subs=(1.0, 2.0, 5.0), numticks=12))
        ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
        ax.xaxis.set_minor_formatter(NullFormatter())
    ax.set_ylabel("steps")
    finite = [np.asarray(t, float)[np.isfinite(np.asarray(t, float))] for t in times_ms.values()]
    finite = [t for t in finite if t.size]
    if budget_ms is not None and finite:
        allt = np.concatenate(finite)
        top, over = float(np.max(allt)), float(np.mean(allt > budget_ms))
        if top >= 0.5 * budget_ms:
            ax.axvline(budget_ms, color="0.2", lw=1.2, ls="-", label=f"sample period dt = {budget_ms:g} ms")
        xlabel += (f"\nsample period dt = {budget_ms:g} ms: max {top:.3f} ms ({100 * top / budget_ms:.1f} % of dt), "
                   f"{100 * over:.2f} % of steps over dt")
    ax.set_xlabel(xlabel)
    outside_legend(ax)
    return finish_axes(fig, ax, owned, path, title)
