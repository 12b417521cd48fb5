"""The partition proof of a discrete loop's stability over the box: known margins, the remainder, bounds.

Every case has an exact answer: the guaranteed bound must never pass it (the proof's soundness)
and must come within the stated tolerance (not vacuous).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from segctrl.robust import robstab, ureal, uss
from segctrl.robust.partition import lft_sup_norm, partition_margin
from segctrl.robust.system import UncertainSystem


def test_first_order_margin_where_a_reaches_one() -> None:
    sys = uss([[ureal("a", 0.5, 0.4, 0.6)]], dt=0.1)  # |a| = 1 at 5x the box
    res = partition_margin(sys, 10.0, rel_tol=0.01)
    assert res.complete and 4.9 <= res.lower <= 5.0


def test_complex_pair_crossing_with_a_rational_parameter() -> None:
    # a rotation of radius sqrt(0.25 + q^2), q = 0.1 d / (1 - 0.2 d): |z| = 1 at q^2 = 0.75,
    # i.e. d = 4.641 (q = 0.866); the LFT has a pole at d = 5 (its second-order term matters)
    d = ureal("d", 0.0, -1.0, 1.0)
    q = 0.1 * d / (1 - 0.2 * d)
    sys = uss([[0.5, q], [-q, 0.5]], dt=0.1)
    want = 0.866025403784 / (0.1 + 0.2 * 0.866025403784)
    res = partition_margin(sys, 4.9, rel_tol=0.01)
    assert 0.97 * want <= res.lower <= want
    assert robstab(sys, max_scale=4.9).lower <= want


def test_two_parameters_the_nearer_crossing_bounds_it() -> None:
    p1, p2 = ureal("p1", 0.0, -1.0, 1.0), ureal("p2", 0.0, -1.0, 1.0)
    sys = uss([[0.5 + 0.1 * p1, 0.0], [0.0, 0.3 + 0.2 * p2]], dt=0.1)  # 1 at p1 = 5 or p2 = 3.5
    res = partition_margin(sys, 8.0, rel_tol=0.01)
    assert 3.4 <= res.lower <= 3.5


def test_the_remainder_is_carried() -> None:
    # with any extra |e| <= 0.1 on a: a + e reaches 1 at 4x the box, not 5x
    exact = uss([[ureal("a", 0.5, 0.4, 0.6)]], dt=0.1)
    loose = UncertainSystem.from_lft(exact.lft, 1, 0, 0, 0.1, exact.parameters, remainder=(0.1, 0.0))
    res = partition_margin(loose, 10.0, rel_tol=0.01)
    assert 3.8 <= res.lower <= 4.0


def test_an_unstable_nominal_proves_nothing_and_a_budget_still_bounds() -> None:
    sys = uss([[ureal("a", 1.2, 1.1, 1.3)]], dt=0.1)
    assert partition_margin(sys, 2.0).lower == 0.0
    stable = uss([[ureal("a", 0.5, 0.4, 0.6)]], dt=0.1)
    cut = partition_margin(stable, 10.0, max_boxes=3)
    assert not cut.complete and 0.0 <= cut.lower <= 5.0


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_norm_bound_is_an_upper_bound_and_tight(seed: int) -> None:
    rng = np.random.default_rng(seed)
    p = ureal("p", 0.0, -1.0, 1.0)
    m = rng.normal(size=(2, 2))
    sys = uss([[m[0, 0] + p, m[0, 1] * p / (2 - p)], [m[1, 0] * p * p, m[1, 1]]], dt=0.1)
    lft = sys.lft[:2, :2]
    bound = lft_sup_norm(lft, ("p",), 1.0)
    sampled = max(np.linalg.norm(lft.evaluate({"p": d}), 2) for d in np.linspace(-1, 1, 401))
    assert sampled <= bound <= 1.06 * sampled


def test_transporter_state_feedback_is_certified_near_the_worst() -> None:
    from segctrl.design import load_design
    from segctrl.robust.design_loop import design_loop

    dl = design_loop(load_design("lqr"), {"rider_mass": (41.5, 111.5)})
    res = robstab(dl.closed, max_scale=dl.closed.certified_scale)
    assert res.upper is not None and res.boxes > 0
    assert 0.9 * res.upper <= res.lower <= res.upper
    a = dl.closed.matrices(res.destabilizing)[0]
    assert np.max(np.abs(np.linalg.eigvals(a))) >= 1 - 1e-9
    assert math.isfinite(dl.closed.remainder[0])
