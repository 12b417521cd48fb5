"""An identification's fit: measured against predicted for each channel, the validation segment shaded."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from segctrl.plotting.style import COLORS, finish_panels, outside_legend, panel_axes, plot_function

__all__ = ["plot_identification"]


@plot_function
def plot_identification(t: ArrayLike, measured: ArrayLike, predicted: ArrayLike, channels: Sequence[str], *,
                        validation_start: float = math.inf, ax: Any = None, path: str | None = None,
                        title: str | None = None) -> Any:
    """One panel per measured channel: the log's samples and the identified model's prediction.

    Parameters
    ----------
    t : array_like of shape (k,)
        Time (s).
    measured, predicted : array_like of shape (k, len(channels))
        The log's channels and the fitted model's (the channels' own units).
    channels : sequence of str
        Their names, for the axes.
    validation_start : float
        Where the held-out validation segment starts (s), shaded to the end; inf: none.
    ax : Axes or sequence of len(channels) Axes, optional
        One panel per channel; one Axes draws the first channel only.
    path : str, optional
        Where to save (PNG/SVG from the suffix), atomically.
    title : str, optional

    Returns
    -------
    Figure, or the Axes when one Axes is given
    """
    tt = np.asarray(t, dtype=float)
    ym, yp = np.atleast_2d(np.asarray(measured, dtype=float)), np.atleast_2d(np.asarray(predicted, dtype=float))
    n = len(channels)
    fig, axes, mode = panel_axes(ax, n, headline=0, figsize=(9.0, 2.0 * n + 0.6), sharex=True)
    for i, (a, name) in enumerate(zip(axes, channels, strict=True)):
        if a is None:
            continue
        a.plot(tt, ym[:, i], ".", ms=1.5, color="0.5", label="measured")
        a.plot(tt, yp[:, i], "-", lw=0.8, color=COLORS[1], label="predicted")
        if math.isfinite(validation_start) and tt.size:
            a.axvspan(validation_start, float(tt[-1]), color=COLORS[2], alpha=0.12, label="validation")
        a.set_ylabel(name)
        a.set_xlabel("t (s)")
    drawn = [a for a in axes if a is not None]
    if drawn:
        outside_legend(drawn[0])
    return finish_panels(fig, axes, mode, path, title)
