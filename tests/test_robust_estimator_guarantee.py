"""The partition proof on far-from-normal loops: the scaled block Gershgorin test and its terms.

A loop through an estimator has eigenvectors with condition 1e5-1e6: a norm bound of the
parameter's effect in those coordinates (Bauer-Fike) is multiplied by that and proves nothing;
entrywise bounds keep the structure. Each textbook case has an exact margin the guarantee must
never pass; the estimator loops (LQG, complementary) must be certified within 30 % of the worst
point found, and that point must be unstable when sampled.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from segctrl.robust import robstab, ureal, uss
from segctrl.robust.partition import LoopLFT, box_certificate, entry_variation, partition_margin
from segctrl.robust.system import UncertainSystem


def _far_from_normal() -> UncertainSystem:
    # eigenvalues 0.3 + 0.2 d and -0.5, eigenvectors nearly parallel (the 1000 coupling):
    # |z| = 1 at d = 3.5 exactly
    d = ureal("d", 0.0, -1.0, 1.0)
    return uss([[0.3 + 0.2 * d, 1000.0], [0.0, -0.5]], dt=0.01)


def test_far_from_normal_loop_is_proved_to_its_exact_margin() -> None:
    res = partition_margin(_far_from_normal(), 5.0, rel_tol=0.01, max_boxes=200)
    assert 0.97 * 3.5 <= res.lower <= 3.5
    assert res.boxes < 100  # Bauer-Fike alone halves the box thousands of times (condition 2e3)


def test_the_entrywise_remainder_is_carried() -> None:
    # a = 0.5 + 0.1 d with any extra |e| <= 0.1 measured on the entry: |a| reaches 1 at d = 4, not 5
    exact = uss([[ureal("a", 0.5, 0.4, 0.6)]], dt=0.1)
    loose = UncertainSystem.from_lft(exact.lft, 1, 0, 0, 0.1, exact.parameters, remainder=(0.1, 0.0))
    loose.remainder_split = (0.0, np.array([[0.1]]))
    res = partition_margin(loose, 10.0, rel_tol=0.01)
    assert 3.8 <= res.lower <= 4.0
    # the same with the remainder in the series' part: the same margin
    loose.remainder_split = (0.1, np.zeros((1, 1)))
    assert 3.8 <= partition_margin(loose, 10.0, rel_tol=0.01).lower <= 4.0


def test_the_expansion_tail_is_bounded() -> None:
    # a = 0.5 + 0.02 d / (1 - 0.9 d): |a| = 1 at d = 0.5 / 0.47 = 1.0638, the LFT's pole at 1.111;
    # over the whole box scaled by 1.1 the exact orders sum to 0.09 only, the tail to 2.1
    d = ureal("d", 0.0, -1.0, 1.0)
    sys = uss([[0.5 + 0.02 * d / (1 - 0.9 * d)]], dt=0.1)
    want = 0.5 / 0.47
    res = partition_margin(sys, 1.1, rel_tol=0.01)
    assert 0.95 * want <= res.lower <= want


def test_entry_variation_bounds_every_point_of_the_part() -> None:
    rng = np.random.default_rng(3)
    p, q = ureal("p", 0.0, -1.0, 1.0), ureal("q", 0.0, -1.0, 1.0)
    m = 0.3 * rng.normal(size=(3, 3))
    sys = uss([[m[0, 0] + 0.1 * p, m[0, 1] * q / (2 - p), 0.0], [m[1, 0] * p * q, m[1, 1], 0.2 * q],
               [0.0, 0.1 * p * p, m[2, 2]]], dt=0.1)
    n, lft = sys.n, sys.lft
    loop = LoopLFT(lft.d[:n, :n], lft.c[:n, :], lft.b[:, :n], lft.a,
                    np.array([sys.names.index(nm) for nm in lft.names]))
    c, w = np.array([0.2, -0.1]), np.array([0.3, 0.4])
    t = np.linalg.qr(rng.normal(size=(3, 3)))[0] @ np.diag([1.0, 3.0, 0.2])
    ti = np.linalg.inv(t)
    bound = entry_variation(loop, c, w, t, ti)
    assert bound is not None
    a_c = sys.matrices_at_deltas(c)[0]
    for _ in range(200):
        x = c + w * rng.uniform(-1, 1, size=2)
        diff = np.abs(ti @ (sys.matrices_at_deltas(x)[0] - a_c) @ t)
        assert np.all(diff <= bound + 1e-12)


def test_an_unstable_part_is_never_proved() -> None:
    sys = _far_from_normal()
    n, lft = sys.n, sys.lft
    loop = LoopLFT(lft.d[:n, :n], lft.c[:n, :], lft.b[:, :n], lft.a, np.zeros(lft.a.shape[0], dtype=np.int64))
    ok, inst, _ = box_certificate(sys, loop, np.array([3.4]), np.array([0.2]), 0.0)  # holds d = 3.5
    assert not ok and inst < 0


@pytest.fixture(scope="module", params=["lqg", "complementary"])
def estimator_loop(request: pytest.FixtureRequest) -> tuple[str, object]:
    from segctrl.design import load_design
    from segctrl.robust.design_loop import design_loop

    return request.param, design_loop(load_design(request.param), {"rider_mass": (41.5, 111.5)})


@pytest.mark.slow
def test_estimator_loops_are_certified_within_30_percent(estimator_loop: tuple[str, object]) -> None:
    name, dl = estimator_loop
    closed = dl.closed  # type: ignore[attr-defined]
    res = robstab(closed, max_scale=closed.certified_scale)
    assert res.upper is not None and res.destabilizing is not None
    assert 0.77 * res.upper <= res.lower <= res.upper, name
    a = closed.matrices(res.destabilizing)[0]
    assert np.max(np.abs(np.linalg.eigvals(a))) >= 1 - 1e-9
    assert math.isfinite(closed.remainder[0]) and closed.remainder_split is not None


def _resonant_loop() -> object:
    # a lightly damped pair (radius 0.995) at 3 pi / 32 rad per sample, an end of the first
    # frequency arcs (their centres 0.05 rad away, 10 widths of the resonance): |S - 1/2| peaks
    # between them, at an interior k
    k = ureal("k", 0.3, 0.2, 0.4)
    r, th = 0.995, 3 * math.pi / 32
    a = [[r * math.cos(th), -r * math.sin(th)], [r * math.sin(th), r * math.cos(th)]]
    return uss(a, [[1.0], [0.0]], [[k, 0.2 - k * k]], dt=0.1)


def test_sampled_disk_bound_is_rigorous_between_frequencies() -> None:
    from segctrl.robust.wcdisk import sampled_disk_bound

    loop = _resonant_loop()
    bound = sampled_disk_bound(loop, rel_tol=0.01)  # type: ignore[arg-type]
    # the exact worst: |S - 1/2| on a fine grid of k and of the circle (0.2 mrad about the peak)
    theta = np.concatenate([np.linspace(0, math.pi, 4001), 3 * math.pi / 32 + np.linspace(-0.02, 0.02, 2001)])
    z = np.exp(1j * theta)
    worst = math.inf
    for v in np.linspace(0.2, 0.4, 201):
        a, b, c, _ = loop.matrices({"k": float(v)})  # type: ignore[attr-defined]
        s = (c @ np.linalg.solve(z[:, None, None] * np.eye(2) - (a - b @ c), b))[:, 0, 0]
        worst = min(worst, 1 / float(np.max(np.abs(0.5 - s))))
    assert bound is not None and 0.95 * worst <= bound <= worst
