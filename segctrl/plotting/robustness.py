"""Monte Carlo figures: upright fraction with intervals, failure rate vs a parameter."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from segctrl.plotting.style import COLORS, LINESTYLES, finish_axes, outside_legend, plot_function, single_axes

__all__ = ["BAND_MAX_WIDTH", "HATCHES", "plot_failure_vs_parameter", "plot_upright_fraction"]

#: Widest 95 % interval (fraction, 0-1) drawn as a band in :func:`plot_failure_vs_parameter`: a
#: wider one (a bin with few samples) says little and would hide the other curves.
BAND_MAX_WIDTH = 0.35

#: Bar hatches, so that bars stay distinct printed in grey.
HATCHES = ("", "//", "\\\\", "..", "xx", "--", "++", "oo")


@plot_function
def plot_upright_fraction(names: Sequence[str], fraction: Sequence[float], ci95: Sequence[Sequence[float]],
                          *, samples: Sequence[int] | None = None, ax: Any = None, path: str | None = None,
                          title: str | None = None) -> Any:
    """Upright fraction per controller with its 95 % interval (Wilson).

    Parameters
    ----------
    names : sequence of str
    fraction : sequence of float
        Upright fraction in [0, 1].
    ci95 : sequence of (lo, hi)
        Interval bounds in [0, 1].
    samples : sequence of int, optional
        Samples per controller (shown in the labels).
    ax : Axes, optional
        Draw into this Axes instead of a new Figure.
    path : str, optional
        Where to save (PNG/SVG from the suffix), atomically.
    title : str, optional

    Returns
    -------
    Axes
    """
    f = np.asarray(fraction, dtype=float)
    ci = np.asarray(ci95, dtype=float).reshape(-1, 2)
    fig, ax, owned = single_axes(ax, figsize=(7.0, 0.5 + 0.45 * len(names) + 1.0))
    y = np.arange(len(names))[::-1]
    for k in range(len(names)):
        ax.barh(y[k], 100 * f[k], color="white", edgecolor=COLORS[0], hatch=HATCHES[k % len(HATCHES)])
    err = 100 * np.abs(np.vstack((f - ci[:, 0], ci[:, 1] - f)))
    ax.errorbar(100 * f, y, xerr=err, fmt="o", color=COLORS[2], ms=4, capsize=4, label="95 % Wilson interval")
    labels = [f"{n} (n={samples[k]})" if samples is not None else n for k, n in enumerate(names)]
    ax.set_yticks(y, labels)
    for k in range(len(names)):
        ax.text(min(100 * ci[k, 1] + 1.5, 101), y[k], f"{100 * f[k]:.1f} %", va="center", fontsize=8)
    ax.set_xlim(0, 112)
    ax.set_xlabel("upright fraction of Monte Carlo samples (%)")
    ax.legend(loc="lower right", fontsize=7)
    return finish_axes(fig, ax, owned, path, title)


@plot_function
def plot_failure_vs_parameter(curves: Mapping[str, Mapping[str, Any]], *, xlabel: str, ax: Any = None,
                              path: str | None = None, title: str | None = None) -> Any:
    """Failure rate per bin of one uncertain parameter, one curve per controller.

    Parameters
    ----------
    curves : mapping name -> {"centers": (b,), "rate": (b,), "lo": (b,), "hi": (b,)}
        Bin centres (parameter units), failure rate in [0, 1] and its 95 % interval; an
        optional "n" (b,) (samples per bin) is shown in the legend. The interval is drawn as
        a band only in the bins where it is informative (narrower than
        :data:`BAND_MAX_WIDTH`); the legend says when a curve's band is left out.
    xlabel : str
        Parameter name with unit, e.g. "rider mass (kg)".
    ax : Axes, optional
        Draw into this Axes instead of a new Figure.
    path : str, optional
        Where to save (PNG/SVG from the suffix), atomically.
    title : str, optional

    Returns
    -------
    Axes
    """
    fig, ax, owned = single_axes(ax, figsize=(8.8, 4.0))
    markers = "osD^vP*X"
    for k, (name, c) in enumerate(curves.items()):
        x = np.asarray(c["centers"], dtype=float)
        r = 100 * np.asarray(c["rate"], dtype=float)
        color = COLORS[k % len(COLORS)]
        label = name
        if "n" in c:
            n = np.asarray(c["n"], dtype=int)
            label += f" (n per bin {n.min()}-{n.max()})" if n.size and n.min() != n.max() else \
                f" (n per bin {n[0] if n.size else 0})"
        if "lo" in c and "hi" in c:
            lo, hi = np.asarray(c["lo"], float), np.asarray(c["hi"], float)
            informative = (hi - lo) <= BAND_MAX_WIDTH
            if informative.any():
                ax.fill_between(x, 100 * lo, 100 * hi, where=informative, interpolate=False, color=color,
                                alpha=0.12, lw=0)
            if not informative.all():
                label += ("; no band: 95 % interval too wide" if not informative.any()
                          else f"; band only where the interval is < {100 * BAND_MAX_WIDTH:.0f} points")
        ax.plot(x, r, color=color, ls=LINESTYLES[k % len(LINESTYLES)], marker=markers[k % len(markers)],
                ms=4, mfc="white", label=label)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("failure rate (%), band: 95 % interval")
    ax.set_ylim(-2, 102)
    outside_legend(ax, width=34)
    return finish_axes(fig, ax, owned, path, title)
