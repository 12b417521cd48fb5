"""Worst-case disk margins: guaranteed bound, achieved worst, its parameters and frequency."""

from __future__ import annotations

import numpy as np
import pytest

from segctrl.analysis.margins import loop_margins
from segctrl.errors import ParameterError
from segctrl.robust import ureal, uss, wcdiskmargin

pytest.importorskip("clarabel")


@pytest.fixture(scope="module")
def second_order() -> tuple:
    # L = k / (s (s + 1)), k in [0.5, 2]: S = s(s+1) / (s^2 + s + k); alpha(k = 2) = 2/3
    k = ureal("k", 1, 0.5, 2)
    loop = uss([[0, 1], [0, -1]], [[0], [1]], [[k, 0]])
    return loop, wcdiskmargin(loop)


def test_nominal_matches_python_control(second_order: tuple) -> None:
    control = pytest.importorskip("control")
    loop, res = second_order
    if not hasattr(control, "disk_margins"):
        pytest.skip("python-control without disk_margins")
    dm = control.disk_margins(loop.nominal(), np.logspace(-3, 3, 3000))[0]
    assert res.nominal == pytest.approx(float(dm), rel=1e-4)
    assert res.nominal == pytest.approx(2 / 5 ** 0.5, rel=1e-9)  # k = 1: 1 / max|S - 1/2| = 2/sqrt(5)


def test_worst_case_is_at_the_high_gain_with_a_tight_bound(second_order: tuple) -> None:
    loop, res = second_order
    assert res.worst == pytest.approx(2 / 3, rel=1e-6)
    assert res.worst_params["k"] == pytest.approx(2, rel=1e-6)
    assert res.frequency_rad_s == pytest.approx(2 ** 0.5, rel=1e-4)
    assert res.worst_lower_bound <= res.worst
    assert res.worst_lower_bound >= 0.97 * res.worst
    grid = [loop_margins(loop.sample({"k": k})).disk_alpha for k in np.linspace(0.5, 2, 31)]
    assert res.worst <= min(grid) * (1 + 1e-9)  # never better than a sample


def test_integrator_loop_has_disk_margin_two_for_every_gain() -> None:
    # L = k / s: S - 1/2 = (s - k) / (2 (s + k)) is all-pass, alpha = 2 whatever k
    res = wcdiskmargin(uss([[0]], [[1]], [[ureal("k", 1, 0.5, 2)]]))
    assert res.nominal == pytest.approx(2) and res.worst == pytest.approx(2)
    assert 0.97 * 2 <= res.worst_lower_bound <= 2


def test_discrete_loop() -> None:
    # L = k / (z - 1), dt = 0.1: the worst is the largest gain, at the Nyquist frequency
    loop = uss([[1]], [[1]], [[ureal("k", 0.5, 0.3, 0.7)]], dt=0.1)
    res = wcdiskmargin(loop)
    exact = loop_margins(loop.sample({"k": 0.7})).disk_alpha
    assert res.worst == pytest.approx(exact, rel=1e-9)
    assert res.frequency_rad_s == pytest.approx(np.pi / 0.1, rel=1e-6)
    assert 0.97 * exact <= res.worst_lower_bound <= exact


def test_bad_input() -> None:
    with pytest.raises(ParameterError, match=r"wcdiskmargin loop = 3"):
        wcdiskmargin(3)
    two = uss([[-1]], [[1, 1]], [[1]])
    with pytest.raises(ParameterError, match="2 inputs, 1 outputs: allowed: 1 and 1"):
        wcdiskmargin(two)
