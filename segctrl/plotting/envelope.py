"""The operating envelope: where a rider of each mass can ride, over speed and slope.

:func:`plot_envelope` draws arrays; :mod:`segctrl.envelope` computes them.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from segctrl.plotting.style import finish_panels, panel_axes, plot_function

__all__ = ["plot_envelope", "plot_pushback_rides"]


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


@plot_function
def plot_pushback_rides(t: Sequence[ArrayLike], speed: Sequence[ArrayLike], pitch: Sequence[ArrayLike],
                        labels: Sequence[str], *, wish: ArrayLike | None = None, t_wish: ArrayLike | None = None,
                        speed_limit_kmh: float | None = None, nosedive_speed_kmh: float | None = None,
                        ax: Any = None, path: str | None = None, title: str | None = None) -> Any:
    """Rides of one rider with and without pushback: the speed against the envelope's lines, the pitch.

    Parameters
    ----------
    t, speed, pitch : sequences of array_like
        Per ride: time (s), speed (m/s, drawn in km/h) and the platform's pitch (rad, drawn in degrees;
        the tilt-back shows as the platform nose up). A ride that tipped ends there.
    labels : sequence of str
        One per ride.
    wish, t_wish : array_like, optional
        The rider's wish (m/s) at times t_wish (s), dotted.
    speed_limit_kmh, nosedive_speed_kmh : float, optional
        The envelope's speed limit and nosedive speed there (km/h), as horizontal lines.
    ax : Axes or sequence of 2 Axes, optional
        Panels [speed, pitch]; one Axes draws the speed only.
    path, title : str, optional

    Returns
    -------
    Figure, or the Axes when one Axes is given
    """
    fig, axes, mode = panel_axes(ax, 2, headline=0, figsize=(8.0, 5.2), nrows=2, sharex=True)
    sp, pa = axes
    colors = ("#009E73", "#D55E00", "#0072B2", "#CC79A7")
    for i, (ti, vi, pi, lab) in enumerate(zip(t, speed, pitch, labels, strict=True)):
        tv, keep = np.asarray(ti, dtype=float), np.isfinite(np.asarray(vi, dtype=float))
        c = colors[i % len(colors)]
        if sp is not None:
            sp.plot(tv[keep], 3.6 * np.asarray(vi, dtype=float)[keep], color=c, lw=1.6, label=lab)
        if pa is not None:
            pa.plot(tv[keep], np.degrees(np.asarray(pi, dtype=float)[keep]), color=c, lw=1.4, label=lab)
    if sp is not None:
        if wish is not None and t_wish is not None:
            sp.plot(np.asarray(t_wish, dtype=float), 3.6 * np.asarray(wish, dtype=float), color="0.4", ls=":",
                    lw=1.2, label="the rider's wish")
        if nosedive_speed_kmh is not None:
            sp.axhline(nosedive_speed_kmh, color="#D55E00", ls="--", lw=1.0,
                       label=f"nosedive speed {nosedive_speed_kmh:.1f} km/h")
        if speed_limit_kmh is not None:
            sp.axhline(speed_limit_kmh, color="#0072B2", ls="--", lw=1.0,
                       label=f"speed limit {speed_limit_kmh:.1f} km/h")
        sp.set_ylabel("speed (km/h)")
        sp.legend(loc="upper left", fontsize=7)
    if pa is not None:
        pa.axhline(0.0, color="0.6", lw=0.8)
        pa.set_ylabel("platform pitch (deg, forward +)")
        pa.set_xlabel("time (s)")
    return finish_panels(fig, axes, mode, path, title)
