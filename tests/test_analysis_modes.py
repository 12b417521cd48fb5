"""Modes, damping and closed-loop poles against hand derivations and python-control."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from segctrl.analysis import closed_loop_poles, damping, modes
from segctrl.linearization import LinearModel, linearize


def test_transporter_modes_saddle_and_double_integrator(params):
    lin = linearize(params)
    res = modes(lin)
    # hand derivation: theta'' = (a1 b g / det) theta -> lambda = +-sqrt(A[3,2])
    lam = math.sqrt(params.a1 * params.coupling * params.gravity / params.mass_matrix_det)
    assert lam == pytest.approx(3.4988, abs=1e-4)
    kinds = {m.kind: m for m in res.modes}
    assert kinds["unstable"].eigenvalue == pytest.approx(lam, rel=1e-10)
    assert kinds["stable"].eigenvalue == pytest.approx(-lam, rel=1e-10)
    assert kinds["unstable"].doubling_time_s == pytest.approx(math.log(2) / lam, rel=1e-10)
    zero = kinds["marginal"]
    assert zero.eigenvalue == 0 and zero.multiplicity == 2 and zero.geometric_multiplicity == 1
    assert zero.defective and zero in res.unstable
    assert zero.to_dict()["direction"] == pytest.approx({"x": 1.0, "x_dot": 0.0, "theta": 0.0, "theta_dot": 0.0})
    for m in res.modes:  # eigen-directions: A v = lambda v
        v = m.directions[0]
        assert np.allclose(lin.A @ v, m.eigenvalue * v, atol=1e-9)
    assert not res.stable
    text = str(res)
    assert "+3.4988" in text and "Jordan block" in text and "doubling time 0.1981 s" in text
    d = res.to_dict()
    assert [m["kind"] for m in d["modes"]] == ["stable", "marginal", "unstable"]


def test_mass_spring_damper_matches_control_damp():
    import control

    m, k, c = 2.0, 8.0, 0.8  # wn = 2 rad/s, zeta = c / (2 sqrt(k m)) = 0.1
    model = LinearModel([[0, 1], [-k / m, -c / m]], [[0], [1 / m]], state_names=("q", "q_dot"))
    res = modes(model)
    assert [md.kind for md in res.modes] == ["stable", "stable"]
    assert all(md.natural_frequency_rad_s == pytest.approx(2.0) for md in res.modes)
    assert all(md.damping == pytest.approx(0.1) for md in res.modes)
    wn, zeta, _ = control.damp(model.to_statespace(), doprint=False)
    assert np.allclose(sorted(wn), [2, 2]) and np.allclose(zeta, 0.1)
    assert res.modes[0].time_constant_s == pytest.approx(1 / 0.2)


def test_discrete_modes_map_back_to_continuous(params):
    lin = linearize(params)
    dres = modes(lin.discretize(0.01))
    s = sorted(md.s.real for md in dres.modes)
    assert s[0] == pytest.approx(-3.49875, abs=1e-4) and s[-1] == pytest.approx(3.49875, abs=1e-4)
    assert [md.kind for md in dres.modes] == ["stable", "marginal", "unstable"]
    assert dres.modes[-1].eigenvalue == pytest.approx(math.exp(3.49875129 * 0.01), rel=1e-8)


def test_damping_continuous_and_discrete_agree():
    p = np.array([-1 + 2j, -1 - 2j, -3.0, 0.0, 2.0])
    wn, z = damping(p)
    assert np.allclose(wn, [math.sqrt(5)] * 2 + [3, 0, 2])
    assert np.allclose(z, [1 / math.sqrt(5)] * 2 + [1, 1, -1])
    dt = 0.05
    wn2, z2 = damping(np.exp(p * dt), dt)
    assert np.allclose(wn2, wn) and np.allclose(z2, z)


def test_closed_loop_poles_state_feedback_and_discrete(params):
    lin = linearize(params).select_inputs("F_T")
    K = np.array([[-10.0, -40.0, -2000.0, -500.0]])
    cl = closed_loop_poles(lin, K)
    assert np.allclose(np.sort_complex(cl.poles), np.sort_complex(np.linalg.eigvals(lin.A - lin.B @ K)))
    d = lin.discretize(0.01)
    cld = closed_loop_poles(d, K)
    assert cld.discrete and cld.to_dict()["poles"][0]["abs"] == pytest.approx(abs(cld.poles[0]))
    assert "wn" in str(cld)


@settings(max_examples=25, deadline=None)
@given(st.lists(st.floats(-5, 5), min_size=9, max_size=9))
def test_modes_directions_are_eigenvectors(vals):
    A = np.array(vals).reshape(3, 3)
    ev = np.linalg.eigvals(A)
    gaps = [abs(a - b) for i, a in enumerate(ev) for b in ev[i + 1:]]
    if min(gaps) < 1e-3:
        return  # repeated eigenvalues: covered by the Jordan-block tests
    res = modes((A, np.zeros((3, 1))))
    assert sum(m.multiplicity for m in res.modes) == 3
    for m in res.modes:
        v = m.directions[0]
        assert np.linalg.norm(A @ v - m.eigenvalue * v) < 1e-7 * max(1, np.linalg.norm(A))
