"""The worst rider beside the nominal: a tilt's recovery and the loop's Bode, overlaid."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from segctrl.plotting.style import COLORS, LINESTYLES, finish_panels, outside_legend, panel_axes, plot_function

__all__ = ["plot_worst_case"]


@plot_function
def plot_worst_case(t: ArrayLike, thetas: Sequence[ArrayLike], w: ArrayLike, loops: Sequence[ArrayLike],
                    labels: Sequence[str], *, input_name: str = "F_T", ax: Any = None, path: str | None = None,
                    title: str | None = None) -> Any:
    """Three panels: pitch after an initial tilt, |L| and the phase of L, one curve per case.

    Parameters
    ----------
    t : array_like
        Times (s) of the tilt responses.
    thetas : sequence of array_like
        Pitch (rad) per case, on ``t``.
    w : array_like
        Frequencies (rad/s) of the loop responses.
    loops : sequence of array_like, complex
        The loop broken at ``input_name`` per case, on ``w``.
    labels : sequence of str
        One per case (the nominal first).
    input_name : str
        Where the loop is broken (for the axis labels).
    ax : Axes or sequence of 3 Axes, optional
        Panels [tilt, gain, phase]; one Axes draws the tilt recovery only.
    path : str, optional
        Where to save (PNG/SVG from the suffix), atomically.
    title : str, optional

    Returns
    -------
    Figure, or the Axes when one Axes is given
    """
    fig, axes, mode = panel_axes(ax, 3, headline=0, ncols=3, figsize=(11.5, 3.6))
    tt, ww = np.asarray(t, dtype=float), np.asarray(w, dtype=float)
    pos = ww > 0
    for i, (th, lw, lab) in enumerate(zip(thetas, loops, labels, strict=True)):
        style = {"color": COLORS[i % len(COLORS)], "linestyle": LINESTYLES[i % len(LINESTYLES)], "label": lab}
        lv = np.asarray(lw, dtype=complex)
        if axes[0] is not None:
            axes[0].plot(tt, np.asarray(th, dtype=float), **style)
        if axes[1] is not None:
            axes[1].semilogx(ww[pos], 20 * np.log10(np.maximum(np.abs(lv[pos]), 1e-300)), **style)
        if axes[2] is not None:
            axes[2].semilogx(ww[pos], np.degrees(np.unwrap(np.angle(lv[pos]))), **style)
    names = [("t (s)", "theta (rad)", "recovery from a tilt"), ("omega (rad/s)", f"|L| at {input_name} (dB)", "gain"),
             ("omega (rad/s)", f"phase of L at {input_name} (deg)", "phase")]
    for a, (xl, yl, tl) in zip(axes, names, strict=True):
        if a is not None:
            a.set_xlabel(xl)
            a.set_ylabel(yl)
            a.set_title(tl)
            a.grid(True, which="both", alpha=0.3)
    drawn = [a for a in axes if a is not None]
    if drawn:
        outside_legend(drawn[-1])
    return finish_panels(fig, axes, mode, path, title)
