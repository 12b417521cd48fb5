"""Heat maps of parameter sweeps (the report's Variant Wizard, over a whole grid)."""

from __future__ import annotations

from typing import Any

import numpy as np

from segctrl.plotting.style import finish, pyplot

__all__ = ["plot_sweep"]

_LABELS = {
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


def plot_sweep(result: Any, path: str | None = None, *, metric: str = "distance") -> Any:
    """One heat map per plant of a :class:`~segctrl.sweep.SweepResult` metric.

    Cells where the rider never tipped (within t_end) are dotted; on the slip plant the
    region where the wheels slipped (slip_time > 0) is hatched. On the thrust-beta grid
    the ideal plant's equilibrium thrust :math:`F^* = a_1 g \\tan(\\beta + \\theta_0)` is drawn.

    Parameters
    ----------
    result : SweepResult
    path : str, optional
        Where to save (PNG/SVG from the suffix).
    metric : {"distance", "tip_time", "max_slip_speed", "slip_time"}
    """
    if metric not in _LABELS:
        raise ValueError(f"metric = {metric!r}: must be one of {', '.join(_LABELS)}")
    plt = pyplot()
    names = list(result.plants)
    fig, axes = plt.subplots(1, len(names), figsize=(5.2 * len(names), 4.2), squeeze=False)
    data = [np.asarray(result.plants[n][metric], dtype=float) for n in names]
    finite = np.concatenate([d[np.isfinite(d)].ravel() for d in data]) if data else np.array([])
    vmin, vmax = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
    xe, ye = _edges(np.asarray(result.x)), _edges(np.asarray(result.y))
    from segctrl.sweep import AXES

    for ax, name, d in zip(axes[0], names, data, strict=True):
        mesh = ax.pcolormesh(xe, ye, np.ma.masked_invalid(d), cmap="viridis", vmin=vmin, vmax=vmax,
                             shading="flat")
        m = result.plants[name]
        up = ~np.asarray(m["tipped"], dtype=bool)
        if up.any():
            X, Y = np.meshgrid(result.x, result.y)
            ax.plot(X[up], Y[up], ls="none", marker=".", color="white", ms=3, label="upright at t_end")
        slipped = np.asarray(m["slip_time"], dtype=float) > 0
        if slipped.any() and min(slipped.shape) < 2:
            X, Y = np.meshgrid(result.x, result.y)
            ax.plot(X[slipped], Y[slipped], ls="none", marker="x", color="white", ms=5, label="wheels slipped")
        elif slipped.any() and not slipped.all():
            ax.contourf(result.x, result.y, slipped.astype(float), levels=[0.5, 1.5], colors="none",
                        hatches=["///"])
            ax.contour(result.x, result.y, slipped.astype(float), levels=[0.5], colors="white", linewidths=0.8)
        elif slipped.all():
            ax.text(0.02, 0.02, "wheels slip everywhere", transform=ax.transAxes, color="white", fontsize=8)
        if result.grid == "thrust-beta" and name == "ideal":
            from segctrl.params import TransporterParams
            from segctrl.plant.ideal import equilibrium_thrust

            beta = np.linspace(result.y[0], result.y[-1], 100)
            f_star = equilibrium_thrust(beta + result.fixed.get("theta0", 0.0),
                                        result.params or TransporterParams())
            inside = (f_star >= xe[0]) & (f_star <= xe[-1])
            ax.plot(f_star[inside], beta[inside], color="#D55E00", ls="--", lw=1.2,
                    label="F* = a1 g tan(beta + theta0)")
        if ax.get_legend_handles_labels()[0]:
            ax.legend(loc="upper left", fontsize=7)
        ax.set_xlabel(f"{result.x_name} ({AXES[result.x_name][0]})")
        ax.set_ylabel(f"{result.y_name} ({AXES[result.y_name][0]})")
        ax.set_title(f"{name} plant")
        ax.grid(False)
        fig.colorbar(mesh, ax=ax, label=_LABELS[metric])
    fixed = ", ".join(f"{k} = {v:g}" for k, v in result.fixed.items())
    return finish(fig, path, f"open loop, {result.grid} sweep ({fixed}; t_end = {result.t_end:g} s)")
