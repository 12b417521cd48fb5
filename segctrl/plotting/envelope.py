"""The operating envelope: where a rider of each mass can ride, over speed and slope.

:func:`plot_envelope` draws arrays; :mod:`segctrl.envelope` computes them.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from segctrl.plotting.style import finish_panels, panel_axes, plot_function

__all__ = ["plot_envelope"]


@plot_function
def plot_envelope(speed_kmh: ArrayLike, slope_percent: ArrayLike, rider_mass_kg: Sequence[float],
                  headroom_N: ArrayLike, max_push_N: ArrayLike, nosedive_speed_kmh: ArrayLike,
                  speed_limit_kmh: ArrayLike, *, reference_push_N: float = 150.0, top_speed_kmh: float | None = None,
                  ax: Any = None, path: str | None = None, title: str | None = None) -> Any:
    """The safe region over speed x slope, one panel per rider mass (light, median, heavy).

    Shaded: the largest push recovered (N) where the headroom is positive; hatched-free
    white where balance has run out (no headroom, or not even a steady ride recovered).
    Lines: the nosedive speed (the headroom gone, red) and the speed limit (the reference
    push still recovered, blue), over slope; dotted grey: the class's top speed.

    Parameters
    ----------
    speed_kmh, slope_percent : array_like of shapes (nv,), (ns,)
    rider_mass_kg : sequence of nm floats
        One panel each for the first, middle and last mass (fewer when fewer are given).
    headroom_N, max_push_N : array_like of shape (ns, nm, nv)
        NaN in max_push_N: not even the steady ride recovered.
    nosedive_speed_kmh, speed_limit_kmh : array_like of shape (ns, nm)
        NaN: beyond the grid (drawn at its edge with an arrow-free marker).
    reference_push_N, top_speed_kmh : float
    ax : Axes or sequence of Axes, optional
    path, title : str, optional

    Returns
    -------
    Figure, or the Axes when one Axes is given
    """
    v = np.asarray(speed_kmh, dtype=float)
    s = np.asarray(slope_percent, dtype=float)
    head = np.asarray(headroom_N, dtype=float)
    push = np.asarray(max_push_N, dtype=float)
    nose = np.asarray(nosedive_speed_kmh, dtype=float)
    lim = np.asarray(speed_limit_kmh, dtype=float)
    nm = len(rider_mass_kg)
    picks = sorted({0, nm // 2, nm - 1})
    fig, axes, mode = panel_axes(ax, len(picks), headline=0, figsize=(4.6 * len(picks), 4.0), ncols=len(picks))
    safe = np.where(head > 0, np.nan_to_num(push, nan=0.0), 0.0)
    vmax = float(np.nanmax(safe)) if np.isfinite(safe).any() and np.nanmax(safe) > 0 else 1.0
    mesh = None
    for a, j in zip(axes, picks, strict=True):
        if a is None:
            continue
        if v.size > 1 and s.size > 1:
            mesh = a.contourf(v, s, safe[:, j, :], levels=np.linspace(0.0, vmax, 9), cmap="Greens")
        else:
            mesh = a.scatter(np.tile(v, s.size), np.repeat(s, v.size), c=safe[:, j, :].ravel(), cmap="Greens",
                             vmin=0.0, vmax=vmax, s=60)
        edge = v[-1]
        a.plot(np.where(np.isnan(nose[:, j]), edge, nose[:, j]), s, color="#D55E00", marker="o", lw=1.6,
               label="nosedive (headroom gone)")
        a.plot(np.where(np.isnan(lim[:, j]), edge, lim[:, j]), s, color="#0072B2", marker="s", lw=1.6,
               label=f"speed limit ({reference_push_N:g} N push recovered)")
        if top_speed_kmh is not None:
            a.axvline(top_speed_kmh, color="0.5", ls=":", lw=1.0, label=f"top speed {top_speed_kmh:g} km/h")
        a.set_xlim(v[0], v[-1] if v.size > 1 else v[0] + 1.0)
        a.set_xlabel("speed (km/h)")
        a.set_ylabel("slope (%, uphill positive)")
        a.set_title(f"rider mass {rider_mass_kg[j]:g} kg")
        a.legend(loc="lower left", fontsize=7)
        a.grid(False)
    if mesh is not None:
        fig.colorbar(mesh, ax=[a for a in axes if a is not None][-1], label="largest push recovered (N, 0.2 s)")
    return finish_panels(fig, axes, mode, path, title)
