"""Figures readable at a glance: legends outside the data area, bands only where informative,
an animation large enough to read."""

from __future__ import annotations

import io

import numpy as np
import pytest


def _drawn(fig):
    fig.canvas.draw()
    return fig.canvas.get_renderer()


def _legend_outside_every_axes(fig):
    r = _drawn(fig)
    legends = [a.get_legend() for a in fig.axes if a.get_legend() is not None]
    assert legends, "no legend"
    fb = fig.bbox
    for leg in legends:
        lb = leg.get_window_extent(r)
        assert fb.x0 - 1 <= lb.x0 and lb.x1 <= fb.x1 + 1 and fb.y0 - 1 <= lb.y0 and lb.y1 <= fb.y1 + 1, \
            "legend cut off by the figure edge"
        for ax in fig.axes:
            if ax.get_visible():
                assert not lb.overlaps(ax.bbox), f"legend over the data area of {ax.get_ylabel()!r}"


def _runs():
    t = np.linspace(0, 6, 301)
    out = []
    for k, label in enumerate(("from theta0 = 0.2 rad, at rest",
                               "ride 0 -> 3 m/s (1 s) -> 5.5 m/s (7 s), push 120 N x 0.3 s at 12 s")):
        s = np.column_stack((t, np.sin(t + k), 0.2 * np.exp(-t) * np.cos(3 * t), np.zeros_like(t)))
        u = np.column_stack((300 * np.exp(-t), 0.1 * np.sin(t)))
        out.append({"label": label, "t": t, "states": s, "inputs": u})
    return out


def test_nonlinear_response_legend_is_outside_the_panels():
    from segctrl.plotting.responses import plot_responses

    runs = _runs()
    fig = plot_responses(runs, limits={"thrust_max": 400.0, "beta_max": 0.35},
                         speed_command=(runs[0]["t"], np.ones_like(runs[0]["t"])), tip_lines=True, title="x")
    _legend_outside_every_axes(fig)
    labels = [t.get_text() for t in fig.axes[1].get_legend().get_texts()]
    assert "speed command" in labels and len(labels) == 3


def test_solve_time_legend_is_outside_and_the_sample_period_is_stated():
    from segctrl.plotting.responses import plot_solve_times

    rng = np.random.default_rng(0)
    ax = plot_solve_times({"tilt": rng.gamma(2, 0.02, 300), "ride": rng.gamma(2, 0.03, 300)}, budget_ms=20.0)
    _legend_outside_every_axes(ax.figure)
    assert "dt = 20 ms" in ax.get_xlabel() and "over dt" in ax.get_xlabel()


def _wilson(k, n, z=1.96):
    p = k / n
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return max(0.0, c - h), min(1.0, c + h)


def test_failure_rate_figure_draws_no_band_for_few_samples_and_keeps_the_legend_off_the_data():
    from matplotlib.collections import PolyCollection

    from segctrl.plotting.robustness import BAND_MAX_WIDTH, plot_failure_vs_parameter

    x = np.linspace(45, 115, 8)
    curves = {}
    for name, n, rate in (("PID on beta", 60, np.linspace(0, 0.1, 8)), ("LQR", 60, np.zeros(8)),
                          ("linear MPC", 3, np.zeros(8))):
        k = np.round(rate * n)
        ci = [_wilson(a, n) for a in k]
        curves[name] = {"centers": x, "rate": k / n, "lo": [c[0] for c in ci], "hi": [c[1] for c in ci]}
    ax = plot_failure_vs_parameter(curves, xlabel="rider mass (kg)")
    _legend_outside_every_axes(ax.figure)
    bands = [c for c in ax.collections if isinstance(c, PolyCollection)]
    assert len(bands) == 2  # the two 60-sample curves; the 3-sample one's interval is wide everywhere
    for band in bands:
        heights = [np.ptp(p.vertices[:, 1]) for p in band.get_paths()]
        assert max(heights) <= 100 * BAND_MAX_WIDTH + 1e-9
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert any(lab.startswith("linear MPC") and "no band" in lab for lab in labels)


def test_animation_is_at_least_900_px_wide_with_10_pt_text():
    from PIL import Image

    from segctrl.plotting import animation as A

    t = np.linspace(0, 1, 11)
    run = {"label": "r", "t": t, "states": np.zeros((11, 4)), "inputs": np.zeros((11, 2))}
    gif = A.animate_runs([run, {**run, "label": "s"}], wheel_radius=0.2, com_height=1.0, fps=5, title="two runs")
    im = Image.open(io.BytesIO(gif))
    assert im.size[0] >= 900 and im.size[1] >= 350
    fig, _ = A._figure(["open loop (report)", "LQR"], 0.2, 100, "a title")
    sizes = [t.get_fontsize() for t in fig.findobj(lambda o: hasattr(o, "get_fontsize") and hasattr(o, "get_text"))
             if t.get_text()]
    assert sizes and min(sizes) >= A.FONT_PT >= 10
    assert fig.get_figwidth() * fig.dpi >= 900


@pytest.mark.parametrize("n_runs", [1, 3])
def test_animation_width_grows_with_the_runs(n_runs):
    from segctrl.plotting import animation as A

    fig, _ = A._figure([f"r{k}" for k in range(n_runs)], 0.2, 100, "")
    assert fig.get_figwidth() == pytest.approx(A.PANEL_SIZE_IN[0] * n_runs)


def test_recommendation_bars_print_thrusts_with_five_decimals():
    from segctrl.plotting.recommendation import plot_recommendation

    fig = plot_recommendation(["open loop", "LQR"], [{"peak_thrust": 86.07374, "ride_distance": 3.1405},
                                                     {"peak_thrust": 400.0, "ride_distance": 0.2117}],
                              [("peak_thrust", "peak |F_T| (N)"), ("ride_distance", "distance (m)")])
    texts = {t.get_text() for a in fig.axes for t in a.texts}
    assert {"86.07374", "400", "3.14", "0.2117"} <= texts


def test_pole_map_and_bode_legends_are_outside_the_data():
    """The pole map's and the Bode plot's legends stand beside the axes, not over the poles and curves."""
    from segctrl.plotting.freq import plot_bode
    from segctrl.plotting.poles import plot_pole_map

    ax = plot_pole_map([("open loop", [2.0, -2.0, 0.0]), ("closed loop", [-1 + 1j, -1 - 1j, -3.0, -0.5])])
    _legend_outside_every_axes(ax.figure)
    w = np.logspace(-1, 2, 200)
    L = 20.0 / ((1j * w) * (1j * w + 5.0))
    out = plot_bode(w, L, {"gain_margin_db": 12.0, "phase_margin_deg": 40.0, "crossover_rad_s": 3.0})
    fig = out.figure if hasattr(out, "figure") else out[0].figure if isinstance(out, (list, tuple)) else out
    _legend_outside_every_axes(fig)
