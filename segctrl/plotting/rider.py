"""The rider in the loop, drawn: the coupled loop's speed step, the rideability region, a ride.

The report's "with a rider" section hands these functions the numbers of
:mod:`segctrl.rideability` and of a ride simulated with the rider in the loop.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from segctrl.errors import ParameterError
from segctrl.plotting.style import COLORS, LINESTYLES, finish_panels, panel_axes, plot_function

__all__ = ["REGION_CLASSES", "plot_ride", "plot_rideability_region", "plot_rider_steps"]

#: The classes of a rideability region's cells, in the order of their codes 0, 1, 2.
REGION_CLASSES: tuple[str, ...] = ("unstable (lost at this or a smaller delay)", "stable but rings",
                                   "stable and damped")
#: Fill colours of the classes (light to dark, readable in grey).
_REGION_COLORS = ("#f4f4f4", "#E69F00", "#0072B2")


@plot_function
def plot_rider_steps(steps: Mapping[str, Mapping[float, Mapping[str, Any]]], *, ax: Any = None,
                     path: str | None = None, title: str | None = None) -> Any:
    """The coupled loop's answer to a wished speed step, per rider delay: speed and lean against time.

    Parameters
    ----------
    steps : mapping of str to mapping of float to mapping
        Per design (the key labels its panels), per rider delay (s): ``{"t" (k,) s, "speed" (k,), "lean"
        (k,)}``, the speed (m/s) and the rider's lean (rad) for a wished step of 1 m/s
        (:func:`segctrl.rideability.speed_step`).
    ax : Axes or sequence of 2 * len(steps) Axes, optional
        Panels [speed, lean] per design, in the order of ``steps``; one Axes draws the first design's
        speed only.
    path : str, optional
        Where to save (PNG/SVG from the suffix), atomically.
    title : str, optional

    Returns
    -------
    Figure, or the Axes when one Axes is given
    """
    if not steps:
        raise ParameterError("steps: give at least one design's {delay: {t, speed, lean}}")
    n = 2 * len(steps)
    fig, panels, mode = panel_axes(ax, n, headline=0, figsize=(10.5, 2.8 * len(steps) + 0.6), ncols=2)
    for k, (label, by_delay) in enumerate(steps.items()):
        a_v, a_l = panels[2 * k], panels[2 * k + 1]
        for j, (delay, s) in enumerate(by_delay.items()):
            t = np.asarray(s["t"], dtype=float)
            style = {"color": COLORS[j % len(COLORS)], "ls": LINESTYLES[j % len(LINESTYLES)],
                     "label": f"rider delay {delay:g} s"}
            if a_v is not None:
                a_v.plot(t, np.asarray(s["speed"], dtype=float), **style)
            if a_l is not None:
                a_l.plot(t, np.degrees(np.asarray(s["lean"], dtype=float)), **style)
        if a_v is not None:
            a_v.axhline(1.0, color="0.5", lw=0.8, ls=":", label="wish")
            a_v.set_ylabel("speed (m/s per m/s wished)")
            a_v.set_title(f"{label}: speed", fontsize=9)
            a_v.set_xlabel("t (s)")
            a_v.legend(loc="best")
        if a_l is not None:
            a_l.set_ylabel("rider's lean (deg per m/s wished)")
            a_l.set_title(f"{label}: the rider's lean", fontsize=9)
            a_l.set_xlabel("t (s)")
    return finish_panels(fig, panels, mode, path, title)


@plot_function
def plot_rideability_region(delays: ArrayLike, gains: ArrayLike, regions: Mapping[str, ArrayLike], *,
                            rider: tuple[float, float] | None = None,
                            delay_range: tuple[float, float] | None = None, ax: Any = None,
                            path: str | None = None, title: str | None = None) -> Any:
    """Where the coupled rider-vehicle loop rides, over rider delay x rider gain: one map per design.

    Parameters
    ----------
    delays : array_like of shape (nx,)
        Rider delays (s), increasing.
    gains : array_like of shape (ny,)
        Rider gains (rad of lean per m/s of speed error), increasing (drawn on a log scale).
    regions : mapping of str to array_like of shape (ny, nx)
        Per design (the key titles its map): each cell's class, 0, 1 or 2 (:data:`REGION_CLASSES`).
    rider : (float, float), optional
        The rider's own (delay, gain), marked.
    delay_range : (float, float), optional
        The riders' delays (s) a design must ride with, drawn as dashed lines.
    ax : Axes or sequence of len(regions) Axes, optional
        One map per design; one Axes draws the first design only.
    path : str, optional
        Where to save (PNG/SVG from the suffix), atomically.
    title : str, optional

    Returns
    -------
    Figure, or the Axes when one Axes is given
    """
    from matplotlib.colors import BoundaryNorm, ListedColormap
    from matplotlib.patches import Patch

    xv, yv = np.asarray(delays, dtype=float), np.asarray(gains, dtype=float)
    if not regions:
        raise ParameterError("regions: give at least one design's map of classes")
    if xv.size < 2 or yv.size < 2:
        raise ParameterError(f"delays, gains: {xv.size} x {yv.size} points; give at least 2 x 2")
    names = list(regions)
    fig, axes, mode = panel_axes(ax, len(names), headline=0, figsize=(5.4 * len(names) + 1.8, 3.9),
                                 ncols=len(names))
    cmap = ListedColormap(list(_REGION_COLORS))
    norm = BoundaryNorm([-0.5, 0.5, 1.5, 2.5], cmap.N)
    xe = np.concatenate(([xv[0] - 0.5 * (xv[1] - xv[0])], 0.5 * (xv[1:] + xv[:-1]),
                         [xv[-1] + 0.5 * (xv[-1] - xv[-2])]))
    ly = np.log(yv)
    ye = np.exp(np.concatenate(([ly[0] - 0.5 * (ly[1] - ly[0])], 0.5 * (ly[1:] + ly[:-1]),
                                [ly[-1] + 0.5 * (ly[-1] - ly[-2])])))
    for a, name in zip(axes, names, strict=True):
        if a is None:
            continue
        cells = np.asarray(regions[name], dtype=float)
        if cells.shape != (yv.size, xv.size):
            raise ParameterError(f"regions[{name!r}]: shape {cells.shape}, expected {(yv.size, xv.size)} "
                                 "(gains x delays)")
        a.pcolormesh(xe, ye, cells, cmap=cmap, norm=norm, shading="flat")
        a.set_yscale("log")
        ticks = [g for g in (0.05, 0.1, 0.2, 0.4, 0.8, 1.6, 3.2, 6.4) if ye[0] <= g <= ye[-1]]
        a.set_yticks(ticks, [f"{g:g}" for g in ticks])
        a.minorticks_off()
        if delay_range is not None:
            for d in delay_range:
                a.axvline(d, color=COLORS[0], lw=0.9, ls="--")
        if rider is not None:
            a.plot([rider[0]], [rider[1]], marker="o", ms=7, mfc="white", mec=COLORS[0], ls="none",
                   label="the rider")
        a.set_xlabel("rider delay (s)")
        a.set_ylabel("rider gain (rad per m/s)")
        a.set_title(str(name), fontsize=9)
        a.grid(False)
    handles = [Patch(facecolor=c, edgecolor="0.4", label=lab) for c, lab in zip(_REGION_COLORS, REGION_CLASSES,
                                                                                strict=True)]
    first = next(a for a in axes if a is not None)
    extra, labels = first.get_legend_handles_labels()
    if delay_range is not None:
        from matplotlib.lines import Line2D

        extra = [*extra, Line2D([], [], color=COLORS[0], lw=0.9, ls="--")]
        labels = [*labels, f"riders' delays {delay_range[0]:g}-{delay_range[1]:g} s"]
    first.legend([*handles, *extra], [*REGION_CLASSES, *labels], loc="upper left", bbox_to_anchor=(1.02, 1.0),
                 borderaxespad=0.0, fontsize=7)
    return finish_panels(fig, axes, mode, path, title)


@plot_function
def plot_ride(t: ArrayLike, wish: ArrayLike, speed: ArrayLike, lean: ArrayLike, thrust: ArrayLike, *,
              lean_max: float | None = None, thrust_max: float | None = None,
              speed_cap: float | None = None, ax: Any = None, path: str | None = None,
              title: str | None = None) -> Any:
    """A ride with the rider in the loop: his wish and the speed, his lean, the vehicle's thrust.

    Parameters
    ----------
    t : array_like of shape (k,)
        Time (s).
    wish, speed : array_like of shape (k,)
        The rider's wished speed and the speed achieved (m/s), drawn in km/h.
    lean : array_like of shape (k,)
        The rider's lean (rad), drawn in degrees.
    thrust : array_like of shape (k,)
        The vehicle's thrust F_T (N).
    lean_max, thrust_max : float, optional
        The rider's lean limit (rad) and the thrust limit (N), drawn as dotted lines.
    speed_cap : float, optional
        The vehicle's top speed (m/s), drawn when the wish exceeds it.
    ax : Axes or sequence of 3 Axes, optional
        Panels [speed, lean, thrust] against t; one Axes draws the speed only.
    path : str, optional
        Where to save (PNG/SVG from the suffix), atomically.
    title : str, optional

    Returns
    -------
    Figure, or the Axes when one Axes is given
    """
    tv = np.asarray(t, dtype=float)
    series = [np.asarray(s, dtype=float) for s in (wish, speed, lean, thrust)]
    if any(s.shape != tv.shape for s in series):
        raise ParameterError(f"wish, speed, lean, thrust: shapes {[s.shape for s in series]}; each must be t's "
                             f"{tv.shape}")
    w, v, lean_v, f = series
    fig, (a_v, a_l, a_f), mode = panel_axes(ax, 3, headline=0, figsize=(7.2, 6.4), sharex=True)
    if a_v is not None:
        a_v.plot(tv, 3.6 * w, color=COLORS[0], ls=LINESTYLES[1], label="the rider's wish")
        a_v.plot(tv, 3.6 * v, color=COLORS[1], ls=LINESTYLES[0], label="speed")
        if speed_cap is not None and np.max(np.abs(w)) > speed_cap:
            a_v.axhline(3.6 * speed_cap, color="0.5", lw=0.8, ls=":", label="top speed")
        a_v.set_ylabel("speed (km/h)")
        a_v.legend(loc="best")
    if a_l is not None:
        a_l.plot(tv, np.degrees(lean_v), color=COLORS[2], label="the rider's lean")
        if lean_max is not None:
            a_l.axhline(np.degrees(lean_max), color="0.5", lw=0.8, ls=":", label="his lean limit")
        a_l.set_ylabel("lean (deg)")
        a_l.legend(loc="best")
    if a_f is not None:
        a_f.plot(tv, f, color=COLORS[3], label="thrust F_T")
        if thrust_max is not None and np.max(np.abs(f)) > 0.5 * thrust_max:
            a_f.axhline(thrust_max, color="0.5", lw=0.8, ls=":", label="thrust limit")
        a_f.set_ylabel("F_T (N)")
        a_f.legend(loc="best")
    drawn = [a for a in (a_v, a_l, a_f) if a is not None]
    drawn[-1].set_xlabel("t (s)")
    return finish_panels(fig, [a_v, a_l, a_f], mode, path, title)

