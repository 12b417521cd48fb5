"""Heat maps of parameter sweeps (the report's Variant Wizard, over a whole grid).

:func:`plot_sweep` draws arrays; :meth:`segctrl.sweep.SweepResult.plot` hands it a sweep's
grid, metrics, axis labels and the equilibrium-thrust curve.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from segctrl.errors import ParameterError
from segctrl.plotting.style import finish_panels, panel_axes, plot_function

__all__ = ["METRIC_LABELS", "plot_sweep"]

#: Sweep metric -> colour-bar label (with unit).
METRIC_LABELS = {
    "distance": "distance before tipping (m)",
    "tip_time": "tip time (s)",
    "max_slip_speed": "max slip speed |R w - x_dot| (m/s)",
    "slip_time": "slip time (s)",
}


def _edges(v: np.ndarray) -> np.ndarray:
    if v.size == 1:
        return np.array([v[0] - 0.5, v[0] + 0.5])
    mid = 0.5 * (v[1:] + v[:-1])
    return np.concatenate(([2 * v[0] - mid[0]], mid, [2 * v[-1] - mid[-1]]))


@plot_function
def plot_sweep(x: ArrayLike, y: ArrayLike, plants: Mapping[str, Mapping[str, ArrayLike]], *,
               metric: str = "distance", x_label: str = "x", y_label: str = "y",
               curves: Mapping[str, tuple[ArrayLike, ArrayLike, str]] | None = None, ax: Any = None,
               path: str | None = None, title: str | None = None) -> Any:
    """One heat map per plant of a sweep metric over an (x, y) grid.

    Cells where the rider never tipped (within t_end) are dotted; where the wheels slipped
    (slip_time > 0) the region is hatched (crosses on a one-row grid).

    Parameters
    ----------
    x, y : array_like of shapes (nx,), (ny,)
        Grid values (the axes' units).
    plants : mapping plant name -> mapping of arrays of shape (ny, nx)
        Each with the ``metric`` and optionally "tipped" (bool) and "slip_time" (s), as
        ``SweepResult.plants``.
    metric : {"distance", "tip_time", "max_slip_speed", "slip_time"}
    x_label, y_label : str
        Axis labels with units.
    curves : mapping plant name -> (cx, cy, label), optional
        A curve drawn on that plant's map where cx lies inside the grid (e.g. the
        equilibrium thrust F*(beta)).
    ax : Axes or sequence of len(plants) Axes, optional
        One Axes per plant (one Axes draws the first plant only); a new Figure by default.
    path : str, optional
        Where to save (PNG/SVG from the suffix), atomically.
    title : str, optional

    Returns
    -------
    Figure, or the Axes when one Axes is given
    """
    if metric not in METRIC_LABELS:
        raise ParameterError(f"metric = {metric!r}: must be one of {', '.join(METRIC_LABELS)}")
    xv, yv = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    names = list(plants)
    fig, axes, mode = panel_axes(ax, len(names), headline=0, figsize=(5.2 * len(names), 4.2),
                                 ncols=max(len(names), 1))
    data = [np.asarray(plants[n][metric], dtype=float) for n in names]
    finite = np.concatenate([d[np.isfinite(d)].ravel() for d in data]) if data else np.array([])
    vmin, vmax = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
    xe, ye = _edges(xv), _edges(yv)
    for ax, name, d in zip(axes, names, data, strict=True):
        if ax is None:
            continue
        mesh = ax.pcolormesh(xe, ye, np.ma.masked_invalid(d), cmap="viridis", vmin=vmin, vmax=vmax,
                             shading="flat")
        m = plants[name]
        up = ~np.asarray(m["tipped"], dtype=bool) if "tipped" in m else np.zeros(d.shape, dtype=bool)
        if up.any():
            X, Y = np.meshgrid(xv, yv)
            ax.plot(X[up], Y[up], ls="none", marker=".", color="white", ms=3, label="upright at t_end")
        slipped = (np.asarray(m["slip_time"], dtype=float) > 0 if "slip_time" in m
                   else np.zeros(d.shape, dtype=bool))
        if slipped.any() and min(slipped.shape) < 2:
            X, Y = np.meshgrid(xv, yv)
            ax.plot(X[slipped], Y[slipped], ls="none", marker="x", color="white", ms=5, label="wheels slipped")
        elif slipped.any() and not slipped.all():
            ax.contourf(xv, yv, slipped.astype(float), levels=[0.5, 1.5], colors="none", hatches=["///"])
            ax.contour(xv, yv, slipped.astype(float), levels=[0.5], colors="white", linewidths=0.8)
        elif slipped.all():
            ax.text(0.02, 0.02, "wheels slip everywhere", transform=ax.transAxes, color="white", fontsize=8)
        if curves and name in curves:
            cx, cy, label = curves[name]
            cx, cy = np.asarray(cx, dtype=float), np.asarray(cy, dtype=float)
            inside = (cx >= xe[0]) & (cx <= xe[-1])
            ax.plot(cx[inside], cy[inside], color="#D55E00", ls="--", lw=1.2, label=label)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(loc="upper left", fontsize=7)
        ax.set_xlabel(x_label)
        ax.set_ylabel(y_label)
        ax.set_title(f"{name} plant")
        ax.grid(False)
        fig.colorbar(mesh, ax=ax, label=METRIC_LABELS[metric])
    if mode != "own" and title:
        first = next(a for a in axes if a is not None)
        title = f"{title}\n{first.get_title()}"
    return finish_panels(fig, axes, mode, path, title)
