"""Robust stability margins on textbook loops with known exact answers (both bounds)."""

from __future__ import annotations

import math
import sys as _sys

import numpy as np
import pytest

from segctrl.errors import ParameterError, SegctrlError
from segctrl.robust import robstab, ureal, uss
from segctrl.robust.mu import Block, FrequencyLoop, SlackLMI, cover

pytest.importorskip("clarabel")


def _unstable(s: object) -> bool:
    ev = np.linalg.eigvals(s.A)
    return bool(np.max(ev.real) >= 0) if s.dt == 0 else bool(np.max(np.abs(ev)) >= 1)


def _check(res: object, exact: float, sys: object) -> None:
    assert res.lower <= exact * (1 + 1e-9), "the guarantee claims more than the truth"
    assert res.lower >= 0.97 * exact, f"the guarantee is loose: {res.lower} vs {exact}"
    assert res.upper is not None and exact * (1 - 1e-9) <= res.upper <= exact * (1 + 1e-6)
    assert res.lower <= res.upper
    assert _unstable(sys.sample(res.destabilizing))
    assert res.gap == pytest.approx(res.upper / res.lower - 1)


def test_second_order_margin_where_a_reaches_zero() -> None:
    a, b = ureal("a", 2, 1, 3), ureal("b", 3, 2, 4)
    sys = uss([[0, 1], [-b, -a]])
    res = robstab(sys)
    _check(res, 2.0, sys)  # a = 2 - k reaches 0 at k = 2; b = 3 - k at k = 3
    assert abs(res.destabilizing["a"]) < 1e-6
    assert 1 - 1e-6 <= res.critical_frequency <= math.sqrt(5) + 1e-6  # omega^2 = b in [1, 5]


def test_second_order_margin_where_b_reaches_zero_at_omega_zero() -> None:
    a, b = ureal("a", 3, 2, 4), ureal("b", 2, 1, 3)
    sys = uss([[0, 1], [-b, -a]])
    res = robstab(sys)
    _check(res, 2.0, sys)
    assert abs(res.destabilizing["b"]) < 1e-6
    assert res.critical_frequency == pytest.approx(0, abs=1e-6)


def test_mu_nonzero_at_omega_zero_only() -> None:
    # s^2 + 2 s + b: only b -> 0 destabilizes, at omega = 0 exactly; elsewhere mu = 0, so a
    # frequency grid without omega = 0 would certify any scaling
    sys = uss([[0, 1], [-ureal("b", 3, 2, 4), -2]])
    res = robstab(sys, max_scale=20)
    _check(res, 3.0, sys)
    assert res.critical_frequency == pytest.approx(0, abs=1e-6)


@pytest.mark.parametrize(("a0", "freq"), [(0.5, 0.0), (-0.5, math.pi / 0.1)])
def test_discrete_first_order_margin_where_a_reaches_one(a0: float, freq: float) -> None:
    sys = uss([[ureal("a", a0, a0 - 0.25, a0 + 0.25)]], dt=0.1)
    res = robstab(sys)
    _check(res, 2.0, sys)  # |a| = 1 at k = 2 (z = 1 or the Nyquist frequency z = -1)
    assert res.destabilizing["a"] == pytest.approx(math.copysign(1, a0), abs=1e-6)
    assert res.critical_frequency == pytest.approx(freq, abs=1e-6)


def test_interior_destabilizing_point_that_vertices_miss() -> None:
    p1, p2 = ureal("p1", 0, -1, 1), ureal("p2", 0, -1, 1)
    sys = uss([[0, 1], [-1, -(1 - p1 + p2 * p2)]])  # damping 1 - p1 + p2^2: zero at p1 = 1, p2 = 0
    res = robstab(sys)
    _check(res, 1.0, sys)
    assert abs(res.destabilizing["p2"]) < 1e-3 and res.destabilizing["p1"] == pytest.approx(1, abs=1e-6)
    assert res.critical_frequency == pytest.approx(1, abs=1e-3)
    for k in (1.0, 2.0, 5.0):  # every vertex of boxes well beyond the margin is stable
        for v1 in (-k, k):
            for v2 in (-k, k):
                assert not _unstable(sys.sample({"p1": v1, "p2": v2}))


def test_stability_lost_through_infinity() -> None:
    # x' = -x / (1 - p): the pole runs off to -inf and comes back from +inf at p = 1 (k = 2):
    # the LFT is ill-posed there, which the certificate sees at omega = infinity
    p = ureal("p", 0, -0.5, 0.5)
    sys = uss([[-1 / (1 - p)]])
    res = robstab(sys)
    assert res.lower <= 2 * (1 + 1e-9) and res.lower >= 0.97 * 2
    assert res.upper == pytest.approx(2, rel=1e-6)


def test_nominally_unstable_loop_has_zero_margin() -> None:
    res = robstab(uss([[ureal("a", 0.5, 0, 1)]]))
    assert res.lower == 0 and res.upper == 0 and not res.nominal_stable


def test_no_destabilizing_point_within_the_limit() -> None:
    res = robstab(uss([[-2 - ureal("a", 0, -1, 1) ** 2]]), max_scale=5)
    assert res.upper is None and res.destabilizing is None and res.gap is None
    assert res.lower == pytest.approx(5)


def test_cover_leaves_no_frequency_out() -> None:
    a, b = ureal("a", 2, 1, 3), ureal("b", 3, 2, 4)
    sys = uss([[0, 1], [-b, -a]])
    n, lft = sys.n, sys.lft
    loop = FrequencyLoop.continuous(lft.d[:n, :n], lft.c[:n], lft.b[:, :n], lft.a)
    res = cover(loop, SlackLMI([Block("real", 1), Block("real", 1)]), lambda p: np.full(2, p), 1.5)
    assert res.p == 1.5 and res.complete
    iv = sorted(res.intervals)
    assert iv[0][0] == 0 and iv[-1][1] == pytest.approx(math.pi)
    reach = 0.0
    for lo, hi, _ in iv:  # no gap: each interval starts where the ones before it reach
        assert lo <= reach + 1e-15
        reach = max(reach, hi)
    # the bilinear map: theta = pi is omega = infinity
    assert loop.omega(math.pi) == math.inf and loop.theta(loop.omega(1.0)) == pytest.approx(1.0)


def test_bad_input() -> None:
    with pytest.raises(ParameterError, match=r"robstab sys = 'loop'.*allowed: an uncertain system"):
        robstab("loop")
    sys = uss([[-1 - ureal("a", 0, -1, 1)]])
    with pytest.raises(ParameterError, match=r"max_scale = -1: must be in \(0, 1000000\]"):
        robstab(sys, max_scale=-1)
    with pytest.raises(ParameterError, match=r"rel_tol = 0.9"):
        robstab(sys, rel_tol=0.9)


def test_missing_solver_names_the_extra(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(_sys.modules, "clarabel", None)
    with pytest.raises(SegctrlError, match=r"pip install 'segctrl\[robust\]'"):
        robstab(uss([[-1 - ureal("a", 0, -1, 1)]]))
