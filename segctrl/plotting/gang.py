"""The gang of four of a loop: |S|, |T|, |PS| and |CS| against frequency, one panel per unit, peaks marked.

Draws arrays: compute them with :func:`segctrl.analysis.loop_gang_of_four` (or
:func:`segctrl.analysis.gang_of_four`) and pass ``result.omega``, ``result.responses`` and
``result.peaks`` here.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from segctrl.plotting.style import COLORS, LINESTYLES, finish_panels, panel_axes, plot_function

__all__ = ["PANELS", "plot_gang_of_four"]

#: Legend text per transfer.
_LABELS = {"S": "|S| d->u+d", "T": "|T|", "PS": "|PS| d->y", "CS": "|CS| n->u"}


#: The panels: transfers sharing a unit share an Axes (S and T are pure numbers; PS and CS carry the
#: units of the loop's input and output), so no axis mixes rad/N, N/rad and pure numbers.
PANELS: tuple[tuple[str, ...], ...] = (("S", "T"), ("PS",), ("CS",))


@plot_function
def plot_gang_of_four(omega: ArrayLike, responses: Mapping[str, ArrayLike],
                      peaks: Mapping[str, Mapping[str, float]] | None = None, *, units: Mapping[str, str] | None = None,
                      dt: float | None = None, ax: Any = None, path: str | None = None,
                      title: str | None = None) -> Any:
    """Magnitudes of S and T (pure numbers), PS and CS (with their units), one panel per unit, peaks marked.

    Parameters
    ----------
    omega : array_like of shape (k,)
        Frequencies (rad/s).
    responses : mapping
        ``{"S", "T", "PS", "CS"}`` -> complex array_like of shape (k,) (missing keys are skipped).
    peaks : mapping, optional
        Per transfer ``{"peak", "omega"}`` (GangOfFourResult.peaks), marked with a dot.
    units : mapping, optional
        Unit text per transfer for the axis labels, e.g. ``{"PS": "rad/N", "CS": "N/rad"}``.
    dt : float, optional
        Sample time (s); the Nyquist frequency pi/dt is drawn.
    ax : Axes, sequence of 3 Axes, optional
        Draw into these Axes instead of a new Figure: one Axes gets the headline panel (|S|, |T|),
        three Axes one panel each (|S| and |T|; |PS|; |CS|).
    path : str, optional
        Save to this file (PNG/SVG from the suffix), atomically.
    title : str, optional

    Returns
    -------
    Figure, or the Axes when one Axes is given
    """
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

    w = np.asarray(omega, dtype=float)
    fig, axes, mode = panel_axes(ax, len(PANELS), headline=0, ncols=3, figsize=(11.5, 3.9))
    units = units or {}
    order = ("S", "T", "PS", "CS")
    for keys, a in zip(PANELS, axes, strict=True):
        if a is None:
            continue
        for key in keys:
            if key not in responses:
                continue
            i = order.index(key)
            mag = np.abs(np.asarray(responses[key], dtype=complex))
            pk = (peaks or {}).get(key)
            label = _LABELS[key] + (f", max {float(pk['peak']):.3g}" if pk else "")
            a.loglog(w, np.where(mag > 0, mag, np.nan), color=COLORS[i], ls=LINESTYLES[i % len(LINESTYLES)],
                     label=label)
            if pk and np.isfinite(float(pk["peak"])) and float(pk["omega"]) > 0:
                a.plot([float(pk["omega"])], [float(pk["peak"])], marker="o", ms=4, color=COLORS[i], ls="none")
        if keys == ("S", "T"):
            a.axhline(1.0, color="0.5", lw=0.8, ls=":")
            a.set_ylabel("|S|, |T| (dimensionless)")
        else:
            unit = units.get(keys[0])
            a.set_ylabel(f"{_LABELS[keys[0]]} ({unit})" if unit else f"{_LABELS[keys[0]]} (plant units)")
        if dt:
            a.axvline(np.pi / dt, color="0.5", lw=0.8, ls=(0, (1, 2)))
        lo, hi = a.get_ylim()
        narrow = lo > 0 and hi / lo < 100.0  # under two decades: 1-2-5 ticks, else a lone decade tick
        for axis in (a.xaxis, a.yaxis):  # decades in plain text: mathtext tick labels cost most of the drawing
            subs = (1.0, 2.0, 5.0) if axis is a.yaxis and narrow else (1.0,)
            axis.set_major_locator(LogLocator(base=10.0, subs=subs, numticks=8))
            axis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
            axis.set_minor_formatter(NullFormatter())
        a.set_xlabel("frequency (rad/s)")
        a.legend(loc="lower left", fontsize=7)  # a fixed place: "best" costs a second on long curves
    return finish_panels(fig, axes, mode, path, title)
