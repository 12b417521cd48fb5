"""An animation of transporter and rider (GIF), several runs side by side."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from segctrl.plotting.style import COLORS, new_figure, plot_function

__all__ = ["FONT_PT", "PANEL_SIZE_IN", "animate_runs"]

#: Smallest font (pt) of the animation: its frames are shown at their pixel size, at the
#: default dpi 100 a 10 pt glyph is about 14 px tall.
FONT_PT = 10.0
#: Size (inches) of one run's panel: 4.8 in x 100 dpi = 480 px, two runs are 960 px wide.
PANEL_SIZE_IN = (4.8, 3.9)


def _resample(t: np.ndarray, y: np.ndarray, tq: np.ndarray) -> np.ndarray:
    """Values at tq, holding the last value after the run ended (a tip)."""
    out = np.empty((len(tq), y.shape[1]))
    for j in range(y.shape[1]):
        out[:, j] = np.interp(tq, t, y[:, j], right=y[-1, j])
    return out


@plot_function
def animate_runs(runs: Sequence[Mapping[str, Any]], *, wheel_radius: float, com_height: float,
                 fps: int = 10, t_end: float | None = None, dpi: int = 100, title: str = "") -> bytes:
    """Render runs side by side as an animated GIF.

    Parameters
    ----------
    runs : sequence of mapping
        Each ``{"label", "t" (k,), "states" (k, 4), "inputs" (k, 2)}``; states
        [x, x_dot, theta, theta_dot] (m, m/s, rad, rad/s), inputs [F_T, beta] (N, rad).
        A run that stops early (a tip) is held at its last state, marked "tipped".
    wheel_radius, com_height : float
        R and Lg (m), for the drawing.
    fps : int
        Frames per second of simulated time (the GIF plays in real time).
    t_end : float, optional
        Length (s); the longest run otherwise.
    dpi : int
        Pixels per inch of the frames: each run's panel is :data:`PANEL_SIZE_IN` inches,
        every text at least :data:`FONT_PT` pt.
    title : str
        Drawn above the panels.

    Returns
    -------
    bytes
        The GIF file (drawn on a figure of its own, which is not kept).
    """
    t_end = float(t_end if t_end is not None else max(float(np.asarray(r["t"])[-1]) for r in runs))
    tq = np.arange(0.0, t_end + 1e-9, 1.0 / fps)
    data = []
    for r in runs:
        t = np.asarray(r["t"], dtype=float)
        s = _resample(t, np.asarray(r["states"], dtype=float), tq)
        u = np.asarray(r["inputs"], dtype=float)
        b = _resample(t[: len(u)], u, tq)[:, 1]
        data.append((r["label"], s, b, float(t[-1]), bool(r.get("tipped", False))))
    R, Lg = float(wheel_radius), float(com_height)
    fig, artists = _figure([d[0] for d in data], R, dpi, title)

    def frame(i: int) -> list[Any]:
        out: list[Any] = []
        for (_label, s, b, te, tipped), (ground, ticks, wheel, spoke, body, com, text) in zip(
                data, artists, strict=True):
            x, theta = s[i, 0], s[i, 2]
            phi = theta + b[i]
            # The view follows the vehicle: draw in coordinates relative to the axle.
            ground.set_data([-1.6, 1.6], [0, 0])
            marks = np.arange(np.floor(x - 1.6), np.ceil(x + 1.6) + 1) - x
            ticks.set_data(marks, np.zeros_like(marks))
            wheel.center = (0.0, R)
            ang = x / R
            spoke.set_data([0.0, R * np.sin(ang)], [R, R + R * np.cos(ang)])
            head = 1.75 * Lg
            body.set_data([0.0, head * np.sin(phi)], [R, R + head * np.cos(phi)])
            com.set_data([Lg * np.sin(phi)], [R + Lg * np.cos(phi)])
            state = "TIPPED" if tipped and tq[i] >= te - 1e-9 else "upright"
            text.set_text(f"t = {min(tq[i], te):4.1f} s   x = {x:6.2f} m\ntheta = {theta:+.2f} rad  {state}")
            out += [ground, ticks, wheel, spoke, body, com, text]
        return out

    # Blitting by hand: the static axes are rendered once, each frame redraws only the
    # moving artists onto that background and hands the canvas pixels to PillowWriter
    # (a full savefig per frame costs ~50x more, all of it in tick labels).
    moving = [a for group in artists for a in group]
    for a in moving:
        a.set_animated(True)
    fig.canvas.draw()
    background = fig.canvas.copy_from_bbox(fig.bbox)
    writer = _pillow_writer(fps)
    fd, tmp = tempfile.mkstemp(suffix=".gif")
    os.close(fd)
    try:
        with writer.saving(fig, tmp, dpi):
            for i in range(len(tq)):
                fig.canvas.restore_region(background)
                for a in frame(i):
                    a.axes.draw_artist(a)
                writer.grab_frame()
        with open(tmp, "rb") as fh:
            gif = fh.read()
    finally:
        os.unlink(tmp)
    return gif


def _figure(labels: Sequence[str], R: float, dpi: int, title: str) -> tuple[Any, list[tuple[Any, ...]]]:
    """The animation's figure, one panel per run, laid out; and each panel's moving artists."""
    import textwrap

    from matplotlib.patches import Circle

    w, h = PANEL_SIZE_IN
    fig, axes = new_figure(1, len(labels), figsize=(w * len(labels), h), squeeze=False, dpi=dpi)
    artists = []
    for ax, label in zip(axes[0], labels, strict=True):
        ax.set_aspect("equal")
        ax.set_ylim(-0.25, 2.35)
        ax.set_xlim(-1.6, 1.6)
        ax.set_xticks([-1.0, 0.0, 1.0])
        ax.tick_params(labelsize=FONT_PT)
        ax.set_xlabel("x \u2212 x_axle (m)", fontsize=FONT_PT)
        ax.set_ylabel("height (m)", fontsize=FONT_PT)
        ax.set_title(label, fontsize=FONT_PT + 1)
        ax.grid(False)
        ground, = ax.plot([], [], color="0.2", lw=1.5)
        ticks, = ax.plot([], [], color="0.4", lw=0, marker="|", ms=8)
        wheel = Circle((0, R), R, fill=False, lw=2.0, color=COLORS[0])
        ax.add_patch(wheel)
        spoke, = ax.plot([], [], color=COLORS[0], lw=1.0)
        body, = ax.plot([], [], color=COLORS[1], lw=4.0, solid_capstyle="round")
        com, = ax.plot([], [], "o", color=COLORS[2], ms=7)
        text = ax.text(0.02, 0.97, "", transform=ax.transAxes, va="top", fontsize=FONT_PT, family="monospace")
        artists.append((ground, ticks, wheel, spoke, body, com, text))
    if title:
        fig.suptitle("\n".join(textwrap.wrap(title, int(11 * w * len(labels)))), fontsize=FONT_PT + 1)
    fig.tight_layout()
    return fig, artists


def _writer_class() -> Any:
    from matplotlib.animation import PillowWriter

    class CanvasPillowWriter(PillowWriter):
        """PillowWriter taking each frame from the (blitted) Agg canvas, not from savefig."""

        def grab_frame(self, **savefig_kwargs: Any) -> None:
            from PIL import Image

            canvas = self.fig.canvas
            w, h = canvas.get_width_height(physical=True)
            self._frames.append(Image.frombuffer("RGBA", (w, h), bytes(canvas.buffer_rgba()), "raw", "RGBA", 0, 1))

    return CanvasPillowWriter


def _pillow_writer(fps: int) -> Any:
    """A CanvasPillowWriter (matplotlib imported lazily)."""
    return _writer_class()(fps=fps)
