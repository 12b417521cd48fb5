"""One consistent, grey-scale-readable style for every segctrl figure, without global state.

Every plot function draws (and saves) inside ``matplotlib.rc_context(STYLE)``
(:func:`plot_function`), on a :class:`matplotlib.figure.Figure` with an Agg canvas of its
own (:func:`new_figure`) or on the Axes it is given: it never selects a backend, never
changes ``matplotlib.rcParams`` and never registers a figure with pyplot, so calling it
in a notebook leaves the notebook as it was.

The ``ax`` convention (:func:`single_axes`, :func:`panel_axes`):

* ``ax=None``: the function makes its own Figure; a multi-panel function returns the
  Figure, a single-panel one its Axes;
* one Axes: the headline panel (a time response: pitch against time) is drawn into it
  and that Axes is returned;
* a sequence of Axes (as many as the function has panels, in its documented order): one
  panel each, and the Figure of the first is returned.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from typing import Any, TypeVar

from segctrl.errors import ParameterError
from segctrl.io import atomic_path

__all__ = ["COLORS", "LINESTYLES", "STYLE", "finish", "finish_axes", "finish_panels", "new_figure",
           "outside_legend", "panel_axes", "plot_function", "render", "save", "single_axes", "styled"]

#: Line styles cycled with colours so that curves stay distinct printed in grey.
LINESTYLES = ("-", "--", "-.", ":", (0, (5, 1)), (0, (3, 1, 1, 1, 1, 1)))
#: Colour-blind-safe palette (Okabe-Ito) with distinct lightness.
COLORS = ("#000000", "#0072B2", "#D55E00", "#009E73", "#CC79A7", "#E69F00", "#56B4E9")
#: rc settings applied (with ``matplotlib.rc_context``) while a segctrl figure is drawn and saved.
#: The figure's dpi is the PNG's: the tight layout and the PNG are then drawn by one Agg renderer,
#: which measures each text (and parses each tick label's mathtext) once for both.
STYLE: dict[str, Any] = {
    "figure.dpi": 120, "savefig.dpi": 120, "axes.grid": True, "grid.alpha": 0.35,
    "axes.spines.top": False, "axes.spines.right": False, "font.size": 9,
    "legend.fontsize": 8, "lines.linewidth": 1.5, "svg.hashsalt": "segctrl",
}

F = TypeVar("F", bound=Callable[..., Any])


@contextmanager
def styled() -> Iterator[None]:
    """``matplotlib.rc_context(STYLE)``: segctrl's style for the duration, rcParams restored after."""
    import matplotlib

    with matplotlib.rc_context(STYLE):
        yield


def plot_function(fn: F) -> F:
    """Decorator: run a plot function inside :func:`styled` (drawing and saving)."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        with styled():
            return fn(*args, **kwargs)

    return wrapper  # type: ignore[return-value]


def new_figure(nrows: int = 1, ncols: int = 1, *, figsize: tuple[float, float], dpi: float | None = None,
               **subplots_kw: Any) -> tuple[Any, Any]:
    """A Figure with its own Agg canvas (no pyplot, no backend switch) and its subplots.

    Parameters
    ----------
    nrows, ncols : int
        Grid of subplots, as :meth:`matplotlib.figure.Figure.subplots`.
    figsize : (float, float)
        Width and height (inches).
    dpi : float, optional
        Figure resolution (dots per inch); the style's by default.
    **subplots_kw
        Passed to ``Figure.subplots`` (sharex, squeeze, ...).

    Returns
    -------
    (Figure, Axes or array of Axes)
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, dpi=dpi)
    FigureCanvasAgg(fig)
    return fig, fig.subplots(nrows, ncols, **subplots_kw)


def _is_axes(ax: Any) -> bool:
    from matplotlib.axes import Axes

    return isinstance(ax, Axes)


def _is_seq(ax: Any) -> bool:
    import numpy as np

    return (isinstance(ax, Sequence) and not isinstance(ax, str)) or isinstance(ax, np.ndarray)


def _flat(ax: Any) -> list[Any]:
    """A list, tuple or array of Axes (e.g. from ``plt.subplots(2, 2)``) as a flat list, row by row."""
    import numpy as np

    return list(np.ravel(np.asarray(ax, dtype=object))) if isinstance(ax, np.ndarray) else list(ax)


def _bad_ax(ax: Any, allowed: str) -> Exception:
    got = f"a {type(ax).__name__} of {len(_flat(ax))} items" if _is_seq(ax) else repr(ax)
    return ParameterError(f"ax = {got}: must be {allowed}")


def single_axes(ax: Any, *, figsize: tuple[float, float]) -> tuple[Any, Any, bool]:
    """The Axes a single-panel plot function draws into.

    Parameters
    ----------
    ax : Axes, sequence of one Axes, or None
        None: a new Figure (:func:`new_figure`) with one Axes.
    figsize : (float, float)
        Size (inches) of the new Figure.

    Returns
    -------
    (Figure, Axes, owned)
        ``owned`` is True when the Figure was made here.
    """
    if ax is None:
        fig, a = new_figure(figsize=figsize)
        return fig, a, True
    if _is_seq(ax) and len(_flat(ax)) == 1:
        ax = _flat(ax)[0]
    if not _is_axes(ax):
        raise _bad_ax(ax, "a matplotlib Axes (or a sequence of one Axes) or None")
    return ax.figure, ax, False


def panel_axes(ax: Any, n: int, *, headline: int, figsize: tuple[float, float], nrows: int | None = None,
               ncols: int = 1, **subplots_kw: Any) -> tuple[Any, list[Any], str]:
    """The Axes of the n panels a multi-panel plot function draws (None for a panel not drawn).

    Parameters
    ----------
    ax : Axes, sequence or array of n Axes, or None
        None: a new Figure with ``nrows x ncols`` subplots (the first n used, the rest hidden);
        one Axes: only the ``headline`` panel, drawn into it; n Axes (a 2-D array is read row
        by row): one panel each.
    n : int
        Number of panels.
    headline : int
        Index of the panel drawn into a single Axes.
    figsize : (float, float)
        Size (inches) of a new Figure.
    nrows, ncols : int
        Grid of a new Figure (``nrows`` defaults to ``ceil(n / ncols)``).
    **subplots_kw
        Passed to ``Figure.subplots`` (e.g. sharex).

    Returns
    -------
    (Figure, list of Axes or None, mode)
        ``mode`` is "own" (a new Figure), "one" (a single Axes given) or "many".
    """
    if ax is None:
        rows = nrows if nrows is not None else -(-n // ncols)
        fig, axes = new_figure(rows, ncols, figsize=figsize, squeeze=False, **subplots_kw)
        flat = list(axes.ravel())
        for extra in flat[n:]:
            extra.set_visible(False)
        return fig, flat[:n], "own"
    if _is_axes(ax):
        panels: list[Any] = [None] * n
        panels[headline] = ax
        return ax.figure, panels, "one"
    if _is_seq(ax) and len(_flat(ax)) == n and all(_is_axes(a) for a in _flat(ax)):
        return _flat(ax)[0].figure, _flat(ax), "many"
    raise _bad_ax(ax, f"None, one matplotlib Axes (the headline panel) or a sequence of {n} Axes (one per panel)")


def save(fig: Any, path: str | None) -> Any:
    """Save a figure atomically (format from the suffix) if ``path`` is given; return it.

    Parameters
    ----------
    fig : matplotlib Figure
    path : str or None
        Target file (PNG, SVG, PDF ... from the suffix; PNG without one). The figure is
        written to a temporary file beside it and renamed, so a reader never sees half a file.
    """
    if path is not None:
        from pathlib import Path

        fmt = Path(path).suffix.lstrip(".") or "png"
        with styled(), atomic_path(path) as tmp:
            fig.savefig(tmp, format=fmt, bbox_inches="tight", metadata={"Date": None} if fmt == "svg" else None)
    return fig


def render(fig: Any, fmt: str = "png") -> bytes:
    """The figure (or an Axes' figure) as image bytes, rendered in the segctrl style.

    Parameters
    ----------
    fig : matplotlib Figure or Axes
    fmt : str
        Image format ("png", "svg", ...); an SVG carries no date.

    Returns
    -------
    bytes

    Notes
    -----
    Each call draws the figure once: a figure laid out by :func:`finish` is not laid out again
    (see :func:`_laid_out`), and the bytes equal those of a plain ``savefig`` in the style.
    """
    import io

    if _is_axes(fig):
        fig = fig.figure
    buf = io.BytesIO()
    with styled(), _laid_out(fig):
        fig.savefig(buf, format=fmt, metadata={"Date": None} if fmt == "svg" else None)
    return buf.getvalue()


@contextmanager
def _laid_out(fig: Any) -> Iterator[None]:
    """Save ``fig`` without the layout pass of a layout engine that has nothing left to do.

    After :meth:`~matplotlib.figure.Figure.tight_layout` a figure keeps a placeholder layout
    engine, whose layout step does nothing; ``savefig`` still draws such a figure once
    (without rendering) to lay it out before drawing it for real, which costs as much as the
    real draw. Without the engine for the duration of the save, the figure is drawn once;
    the output is the same. Any other engine (tight, constrained) is left in place.
    """
    import matplotlib
    from matplotlib.layout_engine import PlaceHolderLayoutEngine

    engine = fig.get_layout_engine()
    if not isinstance(engine, PlaceHolderLayoutEngine):
        yield
        return
    # None means "no engine" only while the rc settings ask for no automatic layout
    with matplotlib.rc_context({"figure.autolayout": False, "figure.constrained_layout.use": False}):
        fig.set_layout_engine(None)
    try:
        yield
    finally:
        fig.set_layout_engine(engine)


def outside_legend(ax: Any, handles: Sequence[Any] | None = None, labels: Sequence[str] | None = None, *,
                   width: int = 38, fontsize: float = 8, **legend_kw: Any) -> Any:
    """A legend to the right of ``ax``, outside its data area, labels wrapped to ``width`` characters.

    The tight layout of :func:`finish` makes room for it (the Axes shrinks), so it never
    covers a curve.

    Parameters
    ----------
    ax : matplotlib Axes
    handles, labels : sequence, optional
        The entries; the Axes' own by default.
    width : int
        Wrap labels longer than this (characters).
    fontsize : float
        Legend font size (pt).
    **legend_kw
        Passed to ``Axes.legend``.

    Returns
    -------
    Legend or None (nothing to show)
    """
    import textwrap

    if handles is None or labels is None:
        handles, labels = ax.get_legend_handles_labels()
    if not handles:
        return None
    labels = ["\n".join(textwrap.wrap(str(lab), width)) or str(lab) for lab in labels]
    kw = {"loc": "upper left", "bbox_to_anchor": (1.02, 1.0), "borderaxespad": 0.0, "fontsize": fontsize}
    kw.update(legend_kw)
    return ax.legend(handles, labels, **kw)


def finish(fig: Any, path: str | None, title: str | None = None, *, ax: Any = None, **title_kw: Any) -> Any:
    """The end of a plot function that made its own figure: title, tight layout, save.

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

    Returns
    -------
    Figure
    """
    if title:
        (ax.set_title if ax is not None else fig.suptitle)(title, **title_kw)
    fig.tight_layout()
    return save(fig, path)


def finish_axes(fig: Any, ax: Any, owned: bool, path: str | None, title: str | None, **title_kw: Any) -> Any:
    """The end of a single-panel plot function: title on the Axes, layout if the figure is ours, save.

    Returns
    -------
    Axes
    """
    if owned:
        finish(fig, path, title, ax=ax, **title_kw)
    else:
        if title:
            ax.set_title(title, **title_kw)
        save(fig, path)
    return ax


def finish_panels(fig: Any, panels: Sequence[Any], mode: str, path: str | None, title: str | None,
                  **title_kw: Any) -> Any:
    """The end of a multi-panel plot function (see :func:`panel_axes` for ``mode``).

    A figure of our own gets the title as ``suptitle``, a tight layout and is returned; with
    the caller's Axes the title goes on the first drawn Axes and the layout is left alone.

    Returns
    -------
    Figure (modes "own" and "many") or the single Axes (mode "one")
    """
    if mode == "own":
        return finish(fig, path, title, **title_kw)
    drawn = [a for a in panels if a is not None]
    if title:
        drawn[0].set_title(title, **title_kw)
    save(fig, path)
    return drawn[0] if mode == "one" else fig
