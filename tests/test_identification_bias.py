"""segctrl.identification without the two biases of a fit at the readings over free intervals.

A quantized encoder is fitted at its count edges (where its reading changes, the wheel crossed a
count boundary), not at its readings (a sawtooth of the travel, not a noise); consecutive shooting
intervals are chained into one trajectory (free initial states per interval biased rider_inertia
low). The coverage over seeds: tests/test_identification_coverage.py and benchmarks/identify.py.
"""

from __future__ import annotations

import numpy as np
import pytest

from segctrl.identification.fit import _count_edges
from segctrl.sensors.law import encoder_reading

STEP = 0.01396  # m per count: 90 counts on a 0.2 m wheel


def test_count_edges_are_the_boundaries_crossed():
    t = np.arange(400) * 0.01
    travel = 0.004 + 0.03 * np.sin(1.3 * t) + 0.2 * t * (t > 2.5)  # back and forth, then away
    reading = encoder_reading(travel, STEP, np.floor)
    value, weight = _count_edges(reading, [(0, t.size)], STEP)
    edge = weight > 0
    assert edge.sum() == np.count_nonzero(np.diff(reading))
    # a one-count edge is the boundary half-way between the two readings, crossed between the samples
    k = np.flatnonzero(edge & (np.abs(np.append(np.diff(reading), 0.0)) < 1.5 * STEP))
    boundary = (np.round(value[k] / STEP - 0.5) + 0.5) * STEP
    assert value[k] == pytest.approx(boundary, abs=1e-12)
    lo, hi = np.minimum(travel[k], travel[k + 1]), np.maximum(travel[k], travel[k + 1])
    assert np.all((lo <= value[k] + 1e-12) & (value[k] <= hi + 1e-12))
    # the fitted value is exact to half the travel over the period; its weight takes at least one count
    mid = 0.5 * (travel[k] + travel[k + 1])
    assert np.all(np.abs(mid - value[k]) <= 0.5 * (hi - lo) + 1e-12)
    assert weight[edge] == pytest.approx(np.sqrt(12.0) / np.maximum(np.abs(np.diff(reading))[edge[:-1]], STEP))
    assert not value[~edge].any()


def test_no_edge_across_a_gap_or_at_a_missing_reading():
    reading = np.array([0.0, STEP, STEP, 2 * STEP, np.nan, 3 * STEP, 4 * STEP])
    value, weight = _count_edges(reading, [(0, 3), (3, 7)], STEP)
    # edges 0->1 and 5->6; 2->3 crosses the gap between pieces, 3->4 and 4->5 a missing reading
    assert np.flatnonzero(weight).tolist() == [0, 5]
    assert value[0] == pytest.approx(0.5 * STEP) and value[5] == pytest.approx(3.5 * STEP)


def test_the_example_log_gives_the_rider_inertia_within_its_interval():
    # fitted at the readings over free intervals this log gave rider_inertia 19.72 [19.47, 19.96]
    from pathlib import Path

    from segctrl.identification import identify

    log = Path(__file__).resolve().parents[1] / "examples" / "ride_log" / "lqg_ride.csv"
    res = identify(log, "lqg", ["rider_mass", "com_height", "rider_inertia"])
    for name, truth in {"rider_mass": 80.0, "com_height": 0.9, "rider_inertia": 20.0}.items():
        lo, hi = res.ci95[name]
        assert lo <= truth <= hi, (name, res.estimates[name], res.ci95[name])
        assert hi - lo < 0.05 * truth
