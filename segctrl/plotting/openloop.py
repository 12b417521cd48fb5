"""Open-loop figures of the report: Table 2 reproduced, the thrust-sensitivity law."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from segctrl.plotting.style import COLORS, LINESTYLES, finish_panels, panel_axes, plot_function

__all__ = ["plot_sensitivity_law", "plot_table2"]


@plot_function
def plot_table2(rows: Sequence[Any], equilibrium_thrust: float, *, ax: Any = None, path: str | None = None,
                title: str | None = None) -> Any:
    """Tip distance and tip time vs thrust error, report vs segctrl.

    Parameters
    ----------
    rows : sequence of Table2Row
        From :func:`segctrl.reproduce.reproduce_table2`.
    equilibrium_thrust : float
        F* (N) of the model, so the abscissa is F_T - F* on a symmetric log scale.
    ax : Axes or sequence of 2 Axes, optional
        Panels [x at tip (m), time to tip (s)]; one Axes draws x at tip only.
    path : str, optional
        Where to save (PNG/SVG from the suffix), atomically.
    title : str, optional
        "Table 2 reproduced" with F* by default.

    Returns
    -------
    Figure, or the Axes when one Axes is given
    """
    from matplotlib.ticker import NullLocator

    fig, (ax1, ax2), mode = panel_axes(ax, 2, headline=0, figsize=(9.0, 3.8), ncols=2)
    dF = np.array([r.thrust - equilibrium_thrust for r in rows])
    for ax, rep, ours, unit, lab in (
        (ax1, [r.report_x for r in rows], [r.x for r in rows], "m", "x at tip"),
        (ax2, [r.report_time for r in rows], [r.time for r in rows], "s", "time to tip"),
    ):
        if ax is None:
            continue
        ax.scatter(dF, rep, marker="o", s=46, facecolors="none", edgecolors=COLORS[0], label="report (Table 2)")
        ax.scatter(dF, ours, marker="x", s=36, color=COLORS[2], label="segctrl")
        ax.set_xscale("symlog", linthresh=1e-5)
        ticks = [-100.0, -1.0, -1e-2, -1e-4, 0.0, 1e-4, 1e-2, 1.0, 100.0]
        ax.set_xticks(ticks, [f"{t:g}" for t in ticks], rotation=45)
        ax.xaxis.set_minor_locator(NullLocator())
        ax.axvline(0.0, color="0.5", ls=":", lw=0.8)
        ax.set_xlabel("F_T \u2212 F* (N), symmetric log")
        ax.set_ylabel(f"{lab} ({unit})")
        ax.legend(loc="best")
    default = f"Table 2 reproduced: beta = 0.1 rad, from rest, linearized model (F* = {equilibrium_thrust:.5f} N)"
    return finish_panels(fig, [ax1, ax2], mode, path, title or default)


@plot_function
def plot_sensitivity_law(
    dF: ArrayLike,
    t_tip: ArrayLike,
    x_tip: ArrayLike,
    *,
    law_dF: ArrayLike | None = None,
    law_t: ArrayLike | None = None,
    law_x: ArrayLike | None = None,
    ax: Any = None,
    path: str | None = None,
    title: str | None = None,
) -> Any:
    """Time and distance before tipping vs |thrust error|: simulator points over the law.

    Parameters
    ----------
    dF : array_like of shape (k,)
        Thrust errors F_T - F* (N), both signs.
    t_tip, x_tip : array_like of shape (k,)
        Simulated tip time (s) and tip position (m).
    law_dF, law_t, law_x : array_like, optional
        The analytic law on a dense grid of |dF| (N) for each sign: arrays of shape
        (2, j) (row 0 for dF > 0, row 1 for dF < 0) or (j,); omitted if None.
    ax : Axes or sequence of 2 Axes, optional
        Panels [time before tipping (s), x at tip (m)]; one Axes draws the time only.
    path : str, optional
        Where to save (PNG/SVG from the suffix), atomically.
    title : str, optional

    Returns
    -------
    Figure, or the Axes when one Axes is given
    """
    fig, (ax1, ax2), mode = panel_axes(ax, 2, headline=0, figsize=(9.0, 3.8), ncols=2)
    dF = np.asarray(dF, dtype=float)
    for ax, y, law, lab in ((ax1, np.asarray(t_tip, float), law_t, "time before tipping (s)"),
                            (ax2, np.asarray(x_tip, float), law_x, "x at tip (m)")):
        if ax is None:
            continue
        for k, (mask, sign) in enumerate(((dF > 0, "F_T > F*"), (dF < 0, "F_T < F*"))):
            style = {"facecolors": "none", "edgecolors": COLORS[0]} if k == 0 else {"color": COLORS[2]}
            ax.scatter(np.abs(dF[mask]), y[mask], marker="ox"[k], s=40, label=f"simulator, {sign}", zorder=3,
                       **style)
        if law_dF is not None and law is not None:
            ldF = np.atleast_2d(np.asarray(law_dF, float))
            ly = np.atleast_2d(np.asarray(law, float))
            names = ("law, F_T > F*", "law, F_T < F*")
            for k in range(ly.shape[0]):
                ax.plot(ldF[min(k, ldF.shape[0] - 1)], ly[k], color=COLORS[1 + 2 * k], ls=LINESTYLES[1 + k],
                        label=names[k] if ly.shape[0] > 1 else "law")
        ax.set_xscale("log")
        ax.set_xlabel("|F_T \u2212 F*| (N)")
        ax.set_ylabel(lab)
        ax.legend(loc="best")
    default = "Open-loop thrust sensitivity: the saddle amplifies the thrust error at the unstable pole"
    return finish_panels(fig, [ax1, ax2], mode, path, title or default)
