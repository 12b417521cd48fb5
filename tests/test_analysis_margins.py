"""Loop margins against python-control, closed-loop gain/delay sweeps and LQR theory."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from segctrl.analysis import closed_loop_poles, input_loop, loop_margins, output_loop, state_feedback_loop
from segctrl.controllers.base import DiscreteLinearForm
from segctrl.errors import ParameterError
from segctrl.linearization import linearize


@pytest.fixture
def lqr_loop(params):
    import control

    lin = linearize(params).select_inputs("F_T")
    K, _, _ = control.lqr(lin.A, lin.B, np.diag([1.0, 1.0, 100.0, 1.0]), np.eye(1))
    return lin, K, state_feedback_loop(lin, K)


def _stable_with_gain(L, k):
    import control

    ss = control.ss(L)
    p = np.linalg.eigvals(ss.A - k * ss.B @ ss.C / (1 + k * ss.D[0, 0]))
    return bool(np.all(np.abs(p) < 1)) if ss.dt else bool(np.all(p.real < 0))


def test_lqr_loop_return_difference(lqr_loop):
    import control

    _lin, _K, L = lqr_loop
    m = loop_margins(L)
    d = m.to_dict()
    for key in ("gain_margin_db", "phase_margin_deg", "gain_crossover_rad_s", "phase_crossover_rad_s",
                "disk_margin", "delay_margin_s", "Ms", "Mt", "stability_margin"):
        assert key in d
    assert set(d["disk_margin"]) >= {"alpha", "gain_margin_db", "phase_margin_deg"}
    # Kalman's inequality |1 + L| >= 1, with equality as omega -> inf: min |1+L| is exactly 1
    assert m.stability_margin == pytest.approx(1.0, abs=1e-9)
    assert m.Ms == pytest.approx(1.0, abs=1e-9)
    w = np.logspace(-4, 4, 20001)
    resp = control.frequency_response(L, w)
    assert np.min(np.abs(1 + resp.complex.ravel())) >= 1 - 1e-9
    # python-control 0.10.2 gets the gain/phase margins right but returns sm = inf
    gm, pm, _sm, wpc, wgc, _ = control.stability_margins(L)
    assert m.gain_margin_db == pytest.approx(20 * math.log10(gm), abs=1e-3)
    assert m.phase_crossover_rad_s == pytest.approx(wpc, rel=1e-4)
    assert m.phase_margin_deg == pytest.approx(pm, abs=1e-3) and m.phase_margin_deg >= 60 - 1e-6
    assert m.gain_crossover_rad_s == pytest.approx(wgc, rel=1e-5)
    assert m.gain_margin_lower_db <= 20 * math.log10(0.5) + 1e-6 and math.isinf(m.gain_margin_upper_db)
    dm, dgm, dpm = control.disk_margins(L, w)
    assert m.disk_alpha == pytest.approx(dm, rel=1e-4)
    assert m.disk_gain_margin_db == pytest.approx(dgm, rel=1e-4)
    assert m.disk_phase_margin_deg == pytest.approx(dpm, rel=1e-4)
    # the lower gain margin is a real stability boundary of the closed loop k*L
    k = 10 ** (m.gain_margin_lower_db / 20)
    assert _stable_with_gain(L, k * 1.001) and not _stable_with_gain(L, k * 0.999)
    assert m.closed_loop_stable and "min|1+L| 1" in str(m)


def test_delay_margin_against_pade(lqr_loop):
    import control

    _, _, L = lqr_loop
    m = loop_margins(L)
    tau = m.delay_margin_s
    assert 0 < tau < 1
    for f, stable in ((0.97, True), (1.03, False)):
        num, den = control.pade(tau * f, 12)
        Ld = control.ss(L) * control.ss(control.tf(num, den))
        assert _stable_with_gain(Ld, 1.0) is stable


def test_textbook_third_order():
    """L = 1/(s (s+1) (s+2)): phase crossover at sqrt(2) rad/s, gain margin 6 (15.56 dB)."""
    import control

    L = control.tf([1], [1, 3, 2, 0])
    m = loop_margins(L)
    assert m.phase_crossover_rad_s == pytest.approx(math.sqrt(2), rel=1e-8)
    assert m.gain_margin_db == pytest.approx(20 * math.log10(6), rel=1e-8)
    _gm, pm, _wcg, wcp = control.margin(L)
    assert m.phase_margin_deg == pytest.approx(pm, abs=1e-4)
    assert m.gain_crossover_rad_s == pytest.approx(wcp, rel=1e-6)
    assert _stable_with_gain(L, 5.99) and not _stable_with_gain(L, 6.01)
    assert math.isinf(m.gain_margin_lower_db)
    w = np.logspace(-3, 3, 40001)
    S = np.abs(1 / (1 + control.frequency_response(L, w).complex.ravel()))
    assert m.Ms == pytest.approx(S.max(), rel=1e-6)
    T = np.abs(control.frequency_response(control.feedback(L, 1), w).complex.ravel())
    assert m.Mt == pytest.approx(T.max(), rel=1e-6)


def test_discrete_loop_against_sweeps_and_zoh_lag(lqr_loop):
    import control

    lin, K, L = lqr_loop
    Ld = state_feedback_loop(lin.discretize(0.01), K)
    m = loop_margins(Ld)
    mc = loop_margins(L)
    assert m.dt == 0.01 and m.closed_loop_stable
    # python-control 0.10.2's polynomial margins of this discrete loop are not a reference: they
    # report gm = 0.602 and pm = 1.0 deg at 0.409 rad/s from spurious crossings near the double
    # pole at z = 1 (|L| is 2.0 there, not 1), and where the true crossover is in their list its
    # frequency moves by 1e-4 relative with the BLAS kernels (OpenBLAS Haswell vs SkylakeX). The
    # reference is its pointwise frequency response: the crossover |L| = 1 found by Brent's method.
    from scipy.optimize import brentq

    def resp(w: float) -> complex:
        return complex(control.frequency_response(Ld, [w]).complex.ravel()[0])

    wc = m.gain_crossover_rad_s
    w_ref = brentq(lambda w: abs(resp(w)) - 1.0, 0.8 * wc, 1.25 * wc, xtol=1e-14, rtol=1e-14)
    assert wc == pytest.approx(w_ref, rel=1e-8)
    assert m.phase_margin_deg == pytest.approx(180.0 + math.degrees(np.angle(resp(w_ref))), abs=1e-6)
    # ZOH costs about omega_c dt / 2 of phase
    assert m.phase_margin_deg == pytest.approx(mc.phase_margin_deg - math.degrees(mc.gain_crossover_rad_s * 0.005),
                                               abs=0.05)
    # both gain margins are closed-loop stability boundaries
    k_low = 10 ** (m.gain_margin_lower_db / 20)
    k_up = 10 ** (m.gain_margin_upper_db / 20)  # sampling adds an upper gain margin
    assert k_low == pytest.approx(0.4997, abs=1e-3) and _stable_with_gain(Ld, 0.55)
    for kk in (k_low, k_up):
        assert _stable_with_gain(Ld, kk * (1.001 if kk < 1 else 0.999))
        assert not _stable_with_gain(Ld, kk * (0.999 if kk < 1 else 1.001))


def test_mimo_loop_is_refused_and_channel_breaking(params):
    import control

    lin = linearize(params)
    K, _, _ = control.lqr(lin.A, lin.B, np.eye(4), np.diag([1e-3, 1.0]))
    with pytest.raises(ParameterError, match="SISO"):
        loop_margins(control.ss(lin.A, lin.B, K, 0))
    for i in ("F_T", "beta"):
        L = state_feedback_loop(lin, K, input_index=i)
        cl = closed_loop_poles(L, loop=True)
        assert np.allclose(np.sort_complex(cl.poles), np.sort_complex(np.linalg.eigvals(lin.A - lin.B @ K)))
        assert loop_margins(L).stability_margin == pytest.approx(1.0, abs=1e-6)  # LQR per channel too


def test_input_loop_of_a_sampled_controller(params):
    import control

    lin = linearize(params)
    dt = 0.01
    d = lin.discretize(dt)
    K, _, _ = control.dlqr(d.A, d.B[:, :1], np.eye(4), np.eye(1))
    # static state feedback u = -K x as a form; plus a one-state form (filtered lean command)
    static = DiscreteLinearForm(np.zeros((0, 0)), np.zeros((0, 5)), np.zeros((2, 0)),
                                np.vstack((np.hstack((-K, [[0.0]])), np.zeros((1, 5)))), [0.0, 0.0], dt)
    L = input_loop(lin, static)
    Lref = state_feedback_loop(d.select_inputs("F_T"), K)
    w = np.logspace(-2, math.log10(math.pi / dt), 50)
    assert np.allclose(control.frequency_response(L, w).complex, control.frequency_response(Lref, w).complex)
    cl = closed_loop_poles(lin, static)
    assert np.allclose(np.sort_complex(cl.poles), np.sort_complex(np.linalg.eigvals(d.A - d.B[:, :1] @ K)))
    rng = np.random.default_rng(3)
    form = DiscreteLinearForm([[0.5]], rng.normal(size=(1, 5)) * 0.1, [[0.0], [0.01]],
                              np.vstack((np.hstack((-K, [[0.0]])), [[0, 0, 0.02, 0.001, 0]])), [0.0, 0.0], dt)
    for i in (0, 1):
        Li = input_loop(lin, form, input_index=i)
        assert np.allclose(np.sort_complex(closed_loop_poles(Li, loop=True).poles),
                           np.sort_complex(closed_loop_poles(lin, form).poles), atol=1e-9)


@settings(max_examples=15, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_margins_are_stability_boundaries_for_random_lqr_loops(seed):
    """For any LQR loop: min|1+L| = 1 (Kalman), gain margins bound closed-loop stability, Ms >= grid max."""
    import control

    rng = np.random.default_rng(seed)
    A = rng.normal(size=(3, 3))
    B = rng.normal(size=(3, 1))
    if np.linalg.svd(control.ctrb(A, B), compute_uv=False)[-1] < 1e-2:
        return
    K, _, _ = control.lqr(A, B, np.diag(rng.uniform(0.1, 10, 3)), np.eye(1))
    L = state_feedback_loop((A, B), K)
    m = loop_margins(L)
    assert m.closed_loop_stable
    assert m.stability_margin == pytest.approx(1.0, abs=1e-6)
    assert m.phase_margin_deg >= 60 - 1e-6 or math.isinf(m.phase_margin_deg)
    for db in (m.gain_margin_lower_db, m.gain_margin_upper_db):
        if math.isfinite(db):
            k = 10 ** (db / 20)
            inside, outside = (1.001, 0.999) if k < 1 else (0.999, 1.001)
            assert _stable_with_gain(L, k * inside) and not _stable_with_gain(L, k * outside)
    w = np.logspace(-3, 3, 3000)
    S = np.abs(1 / (1 + control.frequency_response(L, w).complex.ravel()))
    assert S.max() <= m.Ms * (1 + 1e-9)


def test_output_loop_of_a_theta_only_lean_controller(params):
    """A lean controller on theta only: breaking at beta or at theta gives the same SISO loop."""
    import control

    lin = linearize(params)
    dt = 0.01
    # beta = 2 theta + 0.3 z, z+ = 0.5 z + 0.5 theta (a filtered term): theta is the only measurement
    a = 0.5
    form = DiscreteLinearForm([[a]], [[0, 0, 1 - a, 0, 0]], [[0.0], [0.3]], [[0, 0, 0, 0, 0], [0, 0, 2.0, 0, 0]],
                              [0.0, 0.0], dt)
    Li = input_loop(lin, form)  # picks beta, the driven input
    Lo = output_loop(lin, form, "theta")
    w = np.logspace(-2, math.log10(math.pi / dt), 40)
    assert np.allclose(control.frequency_response(Li, w).complex, control.frequency_response(Lo, w).complex)
    full = np.sort_complex(closed_loop_poles(lin, form).poles)
    assert np.allclose(np.sort_complex(closed_loop_poles(Lo, loop=True).poles), full, atol=1e-9)
    # broken at theta_dot (unused: L = 0) with theta connected: still the same closed loop
    Lt = output_loop(lin, form, "theta_dot")
    assert np.allclose(np.sort_complex(closed_loop_poles(Lt, loop=True).poles), full, atol=1e-9)
    with pytest.raises(ParameterError, match="measurement"):
        output_loop(lin, form, "speed")


def test_modes_the_loop_cannot_see_do_not_void_the_margins(params):
    """A lean loop on theta only leaves x, x_dot at z = 1: the loop is stable, the margins valid."""
    import control

    lin = linearize(params)
    lam2 = lin.A[3, 2]
    k1, k2 = 1 + 4 / lam2, 4 / lam2  # theta'' = -4 theta - 4 theta_dot in continuous time
    form = DiscreteLinearForm(np.zeros((0, 0)), np.zeros((0, 5)), np.zeros((2, 0)),
                              [[0, 0, 0, 0, 0], [0, 0, -k1, -k2, 0]], [0.0, 0.0], 0.01)
    m = loop_margins(input_loop(lin, form))
    assert m.closed_loop_stable and not m.all_poles_stable
    assert [(h["re"], h["kind"]) for h in m.hidden_modes] == [(pytest.approx(1.0), "marginal")] * 2
    assert "cannot see" in str(m)
    # same margins as the (theta, theta_dot) subsystem alone, where nothing is hidden
    sub = lin.discretize(0.01)
    Ls = control.ss(sub.A[2:, 2:], sub.B[2:, 1:], [[k1, k2]], 0, 0.01)
    ms = loop_margins(Ls)
    assert ms.hidden_modes == [] and ms.all_poles_stable
    assert m.phase_margin_deg == pytest.approx(ms.phase_margin_deg, abs=1e-6)
    assert m.gain_margin_db == pytest.approx(ms.gain_margin_db, abs=1e-6)
