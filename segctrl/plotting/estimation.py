"""Tilt estimates against the truth: one panel per estimator (the report's sensing figure)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from segctrl.errors import ParameterError
from segctrl.plotting.style import COLORS, LINESTYLES, finish_panels, panel_axes, plot_function

__all__ = ["plot_tilt_estimates"]


@plot_function
def plot_tilt_estimates(traces: Mapping[str, Mapping[str, Any]], *, ax: Any = None, path: str | None = None,
                        title: str | None = None) -> Any:
    """The true pitch and each estimator's estimate of it (deg) against time (s), one panel each.

    Parameters
    ----------
    traces : mapping of str to mapping
        Per estimator (the key labels its panel): ``{"t" (k,) s, "theta" (k,) rad, "theta_hat" (k,)
        rad}``, the true pitch of its run and the estimate the loop used.
    ax : Axes or sequence of len(traces) Axes, optional
        One panel per estimator, in the order of ``traces`` (two columns in a figure of its own);
        one Axes draws the first estimator only.
    path : str, optional
        Where to save (PNG/SVG from the suffix), atomically.
    title : str, optional

    Returns
    -------
    Figure, or the Axes when one Axes is given

    Notes
    -----
    In each panel the truth is the first line and the estimate the second, both in degrees; the
    panel's title states the tilt error RMS (deg).
    """
    if not traces:
        raise ParameterError("traces: give at least one estimator's {t, theta, theta_hat}")
    n = len(traces)
    fig, panels, mode = panel_axes(ax, n, headline=0, figsize=(11.5, 2.1 * -(-n // 2) + 0.6), ncols=2,
                                   sharex=True)
    for k, (label, tr) in enumerate(traces.items()):
        a = panels[k]
        if a is None:
            continue
        t = np.asarray(tr["t"], dtype=float)
        theta, est = np.rad2deg(np.asarray(tr["theta"], dtype=float)), np.rad2deg(np.asarray(tr["theta_hat"],
                                                                                            dtype=float))
        rms = float(np.sqrt(np.mean((theta - est) ** 2)))
        a.plot(t, theta, color=COLORS[0], ls=LINESTYLES[0], lw=1.2, label="truth")
        a.plot(t, est, color=COLORS[1 + k % (len(COLORS) - 1)], ls=LINESTYLES[1], lw=1.0, label="estimate")
        a.set_title(f"{label}: error RMS {rms:.3g} deg", fontsize=9)
        a.set_ylabel("pitch (deg)")
        a.legend(loc="best")
    drawn = [a for a in panels if a is not None]
    for a in drawn[-2:] if mode != "one" else drawn:
        a.set_xlabel("t (s)")
        a.tick_params(labelbottom=True)  # (shared x: also above a hidden spare panel)
    return finish_panels(fig, panels, mode, path, title)
