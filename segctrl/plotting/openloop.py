"""Open-loop figures of the report: Table 2 reproduced, the thrust-sensitivity law."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from segctrl.plotting.style import COLORS, LINESTYLES, finish, pyplot

__all__ = ["plot_sensitivity_law", "plot_table2"]


def plot_table2(rows: Sequence[Any], equilibrium_thrust: float, *, path: str | None = None) -> Any:
    """Tip distance and tip time vs thrust error, report vs segctrl.

    Parameters
    ----------
    rows : sequence of Table2Row
        From :func:`segctrl.reproduce.reproduce_table2`.
    equilibrium_thrust : float
        F* (N) of the model, so the abscissa is F_T - F* on a symmetric log scale.
    """
    plt = pyplot()
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(9.0, 3.8))
    dF = np.array([r.thrust - equilibrium_thrust for r in rows])
    for ax, rep, ours, unit, lab in (
        (ax1, [r.report_x for r in rows], [r.x for r in rows], "m", "x at tip"),
        (ax2, [r.report_time for r in rows], [r.time for r in rows], "s", "time to tip"),
    ):
        ax.scatter(dF, rep, marker="o", s=46, facecolors="none", edgecolors=COLORS[0], label="report (Table 2)")
        ax.scatter(dF, ours, marker="x", s=36, color=COLORS[2], label="segctrl")
        ax.set_xscale("symlog", linthresh=1e-5)
        ticks = [-100.0, -1.0, -1e-2, -1e-4, 0.0, 1e-4, 1e-2, 1.0, 100.0]
        ax.set_xticks(ticks, [f"{t:g}" for t in ticks], rotation=45)
        ax.xaxis.set_minor_locator(plt.NullLocator())
        ax.axvline(0.0, color="0.5", ls=":", lw=0.8)
        ax.set_xlabel("F_T \u2212 F* (N), symmetric log")
        ax.set_ylabel(f"{lab} ({unit})")
        ax.legend(loc="best")
    return finish(fig, path, "Table 2 reproduced: beta = 0.1 rad, from rest, linearized model "
                             f"(F* = {equilibrium_thrust:.5f} N)")


def plot_sensitivity_law(
    dF: ArrayLike,
    t_tip: ArrayLike,
    x_tip: ArrayLike,
    *,
    law_dF: ArrayLike | None = None,
    law_t: ArrayLike | None = None,
    law_x: ArrayLike | None = None,
    path: str | None = None,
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
    """
    plt = pyplot()
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(9.0, 3.8))
    dF = np.asarray(dF, dtype=float)
    for ax, y, law, lab in ((ax1, np.asarray(t_tip, float), law_t, "time before tipping (s)"),
                            (ax2, np.asarray(x_tip, float), law_x, "x at tip (m)")):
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
    return finish(fig, path, "Open-loop thrust sensitivity: the saddle amplifies the thrust error at the unstable pole")
