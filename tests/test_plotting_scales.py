"""Figures a person can read: a fast solver's solve times on log bins, a pole map dominated by one
fast pole zoomed on the dominant ones."""

from __future__ import annotations

import numpy as np

from segctrl.plotting.poles import dominant_span, plot_pole_map
from segctrl.plotting.responses import _solve_time_bins, plot_solve_times


def test_solve_times_spread_over_decades_are_binned_on_a_log_scale():
    rng = np.random.default_rng(0)
    times = {"tilt": np.r_[rng.gamma(2.0, 0.04, 780), rng.uniform(1.0, 35.0, 20)]}  # ms: the linear MPC's shape
    ax = plot_solve_times(times, budget_ms=20.0)
    assert ax.get_xscale() == "log"
    edges, log = _solve_time_bins(times)
    counts, _ = np.histogram(np.maximum(times["tilt"], edges[0]), edges)
    assert log and counts.max() < 0.2 * counts.sum() and (counts > 0).sum() > 20  # no single bin holds the mass
    linear, _ = np.histogram(times["tilt"], 40)
    assert linear[0] > 0.9 * linear.sum()  # as it was: 40 linear bins put nearly all of it in the first
    narrow = plot_solve_times({"a": rng.uniform(1.0, 2.0, 100)})
    assert narrow.get_xscale() == "linear"


def test_a_pole_map_dominated_by_one_fast_pole_zooms_on_the_dominant_poles():
    closed = np.array([-106.0, -6.5, -3.5 + 5.5j, -3.5 - 5.5j, -1.2, -0.3])  # PID on beta's shape
    assert dominant_span(closed) == 1.3 * abs(-3.5 + 5.5j)
    ax = plot_pole_map([("open loop", np.array([3.1, -3.2, 0.0, 0.0])), ("closed loop", closed)])
    insets = [c for c in ax.child_axes]
    assert len(insets) == 1 and insets[0].get_xlim()[0] == -dominant_span(closed)
    assert dominant_span(np.array([-3.0, -2.0 + 1j, -2.0 - 1j])) is None  # no fast pole: no inset
    assert not plot_pole_map([("closed loop", np.array([-3.0, -2.0 + 1j, -2.0 - 1j]))]).child_axes
