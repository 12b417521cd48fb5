"""assert_stable: passes, fails with the offending poles and shortfalls."""

import numpy as np
import pytest

import segctrl
from segctrl.analysis import StabilityAssertionError, assert_stable, closed_loop_poles, modes
from segctrl.errors import ParameterError
from segctrl.linearization import linearize


def test_continuous_pass_and_fail(params):
    assert_stable(np.array([-1.0, -2 + 3j, -2 - 3j]))
    with pytest.raises(AssertionError) as exc:
        assert_stable(linearize(params))  # the open-loop transporter
    msg = str(exc.value)
    assert "3 of 4 continuous poles fail" in msg and "+3.49875" in msg and "fails by 3.499" in msg
    assert isinstance(exc.value, StabilityAssertionError) and len(exc.value.violations) == 3
    with pytest.raises(StabilityAssertionError, match="0 1/s"):
        assert_stable([0.0, -1.0])  # on the axis is not in the open LHP


def test_min_decay_and_damping():
    p = np.array([-0.3 + 2j, -0.3 - 2j, -5.0])
    assert_stable(p, min_decay=0.2)
    with pytest.raises(StabilityAssertionError, match=r"Re\(p\) < -0.5 1/s: value -0.3, fails by 0.2"):
        assert_stable(p, min_decay=0.5)
    with pytest.raises(StabilityAssertionError, match=r"damping >= 0\.5") as exc:
        assert_stable(p, min_damping=0.5)
    assert len(exc.value.violations) == 2  # the complex pair, not -5


def test_discrete(params):
    d = linearize(params).discretize(0.01)
    with pytest.raises(StabilityAssertionError, match="discrete"):
        assert_stable(d)
    assert_stable(np.array([0.5, 0.9j]), discrete=True)
    with pytest.raises(StabilityAssertionError, match=r"\|z\| < 1"):
        assert_stable(np.array([1.0 + 0j]), discrete=True)
    z = np.exp(np.array([-1.0, -3.0]) * 0.1)
    assert_stable(z, dt=0.1, min_decay=0.9)
    with pytest.raises(StabilityAssertionError, match="fails by"):
        assert_stable(z, dt=0.1, min_decay=1.1)
    with pytest.raises(ParameterError, match="needs dt"):
        assert_stable(z, discrete=True, min_decay=1.0)
    K = np.array([[-10.0, -40.0, -2000.0, -500.0]])
    assert_stable(closed_loop_poles(d.select_inputs("F_T"), K))


def test_accepts_results_and_is_public(params):
    assert segctrl.assert_stable is assert_stable
    with pytest.raises(StabilityAssertionError):
        assert_stable(modes(linearize(params)))
    import control

    assert_stable(control.ss([[-1.0]], [[1.0]], [[1.0]], 0))
