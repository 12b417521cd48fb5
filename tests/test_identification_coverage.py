"""The 95 % intervals of segctrl.identify cover the truth as often as they say, over 20 seeds.

Twenty 4-s rides on designs/lqg.toml (its sensors: gyro with bias and bias walk, accelerometer,
90-count encoders) with a rider in the loop and the 20 N thrust dither of ``simulate --excite``,
the plant carrying an 80 kg rider with his COM at 0.9 m (the controller designed for the report's
rider), simulated in one batch; rider_mass and com_height fitted from each. At a true 95 % the
count of 20 covered is at least 17 with probability 0.984; the fixed-b critical value is what makes
short logs honest (with the normal 1.96, 4-s logs covered 14 and 16 of 20). Standing still, 4 s of
dither alone move the wheel over a few counts: there the HAC error bar of rider_mass is about 0.57
of its spread over these seeds (0.45 against 0.79 kg) and 15 of 20 intervals cover it. The 50-seed
figure of 12-s rides with a rider: ``python benchmarks/identify.py``.
"""

from __future__ import annotations

import numpy as np
import pytest

import segctrl
from segctrl.estimation.settings import loop_from_design
from segctrl.identification import identify
from segctrl.rider.settings import rider_settings
from segctrl.simulate.closedloop import simulate_batch
from segctrl.simulate.scenario import Scenario

TRUTH = {"rider_mass": 80.0, "com_height": 0.9}
SEEDS = range(100, 120)


@pytest.fixture(scope="module")
def fits():
    design = segctrl.load_design("lqg")
    loop = loop_from_design(design, None)
    runs = simulate_batch(loop, design.params.replace(**TRUTH),
                          [Scenario(t_end=4.0, thrust_dither=20.0, noise_seed=s, rider=rider_settings(design))
                           for s in SEEDS],
                          keep_trajectories=True, engine="numpy")
    assert runs.measurement_names == ("encoder", "gyro", "accel_t", "accel_n")
    out = []
    for i in range(runs.n):
        log = {"t": runs.t, "F_T": runs.inputs[i, :, 0], "beta": runs.inputs[i, :, 1] + runs.rider_lean[i],
               **{name: runs.measurements[i, :, j] for j, name in enumerate(runs.measurement_names)}}
        out.append(identify(log, design, list(TRUTH)))
    return out


def test_coverage_of_the_95_percent_intervals(fits):
    covered = {name: 0 for name in TRUTH}
    for res in fits:
        for name, truth in TRUTH.items():
            assert res.identifiable[name], res.reasons[name]
            lo, hi = res.ci95[name]
            covered[name] += lo <= truth <= hi
    assert all(17 <= c <= 20 for c in covered.values()), covered  # 85-100 %


def test_intervals_mean_something(fits):
    # honest and still useful: the intervals are a few percent of the value, the estimates unbiased
    for name, truth in TRUTH.items():
        est = np.array([r.estimates[name] for r in fits])
        width = np.array([r.ci95[name][1] - r.ci95[name][0] for r in fits])
        assert np.median(width) < 0.1 * truth
        assert abs(est.mean() - truth) < 3 * est.std(ddof=1) / np.sqrt(est.size)
    assert all(r.critical_value > 2.5 for r in fits)  # b = 1.01 s over 3.2 s of fit data
