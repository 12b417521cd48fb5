"""One consistent, grey-scale-readable style for every segctrl figure."""

from __future__ import annotations

from typing import Any

__all__ = ["COLORS", "LINESTYLES", "finish", "pyplot", "save"]

#: Line styles cycled with colours so that curves stay distinct printed in grey.
LINESTYLES = ("-", "--", "-.", ":", (0, (5, 1)), (0, (3, 1, 1, 1, 1, 1)))
#: Colour-blind-safe palette (Okabe-Ito) with distinct lightness.
COLORS = ("#000000", "#0072B2", "#D55E00", "#009E73", "#CC79A7", "#E69F00", "#56B4E9")


def pyplot() -> Any:
    """matplotlib.pyplot on the Agg backend with segctrl's rc settings."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plt.rcParams.update({
        "figure.dpi": 100, "savefig.dpi": 120, "axes.grid": True, "grid.alpha": 0.35,
        "axes.spines.top": False, "axes.spines.right": False, "font.size": 9,
        "legend.fontsize": 8, "lines.linewidth": 1.5, "svg.hashsalt": "segctrl",
    })
    return plt


def save(fig: Any, path: str | None) -> Any:
    """Save a figure atomically (format from the suffix) if ``path`` is given; return it."""
    if path is not None:
        from pathlib import Path

        from segctrl.io import atomic_path

        fmt = Path(path).suffix.lstrip(".") or "png"
        with atomic_path(path) as tmp:
            fig.savefig(tmp, format=fmt, bbox_inches="tight", metadata={"Date": None} if fmt == "svg" else None)
    return fig


def finish(fig: Any, path: str | None, title: str | None = None, *, ax: Any = None, **title_kw: Any) -> Any:
    """The end of every plot function: the title (on ``ax``, else the figure's), tight layout, save.

    Parameters
    ----------
    fig : matplotlib Figure
    path : str or None
        Where to save it (see :func:`save`); None keeps it in memory.
    title : str, optional
        Nothing is set when empty.
    ax : matplotlib Axes, optional
        Title this axes instead of the figure (``suptitle``).
    **title_kw
        Passed to ``set_title`` / ``suptitle`` (e.g. fontsize).
    """
    if title:
        (ax.set_title if ax is not None else fig.suptitle)(title, **title_kw)
    fig.tight_layout()
    return save(fig, path)
