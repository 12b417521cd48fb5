"""A pure delay in the analysed loop: exact e^(-s tau) (continuous), z^-k (discrete), the
fractional sample of a sampled plant, against the delay margin and python-control's Pade."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from segctrl.analysis import frequency_response, input_loop, loop_margins, state_feedback_loop
from segctrl.analysis.margins import nyquist_unstable_count
from segctrl.design import shipped_designs
from segctrl.errors import ParameterError
from segctrl.linearization import linearize


@pytest.fixture
def lqr_loop(params):
    import control

    lin = linearize(params).select_inputs("F_T")
    K, _, _ = control.lqr(lin.A, lin.B, np.diag([1.0, 1.0, 100.0, 1.0]), np.eye(1))
    return state_feedback_loop(lin, K)


def _pade_loop(L, tau, order):
    import control

    num, den = control.pade(tau, order)
    return control.ss(L) * control.ss(control.tf(num, den))


def test_response_is_exact_not_pade(lqr_loop):
    L = lqr_loop
    w = np.logspace(-2, 3, 200)
    tau = 0.05
    plain = frequency_response(L.A, L.B, L.C, L.D, w)
    delayed = frequency_response(L.A, L.B, L.C, L.D, w, delay=tau)
    np.testing.assert_array_equal(delayed, plain * np.exp(-1j * w * tau))
    # a Pade approximant of order 4 drifts at high frequency, the exact factor does not
    import control

    num, den = control.pade(tau, 4)
    pade = np.polyval(num, 1j * w) / np.polyval(den, 1j * w)
    assert np.max(np.abs(np.angle(pade / np.exp(-1j * w * tau)))) > 1.0
    dt = 0.01
    Ld = control.c2d(L, dt)
    wd = np.linspace(0.1, math.pi / dt * 0.99, 50)
    z = frequency_response(Ld.A, Ld.B, Ld.C, Ld.D, wd, dt, delay=3 * dt)
    np.testing.assert_allclose(z, frequency_response(Ld.A, Ld.B, Ld.C, Ld.D, wd, dt) * np.exp(-1j * wd * dt) ** 3,
                               rtol=1e-12)


def test_exactly_the_delay_margin_is_marginally_stable(lqr_loop):
    """With tau = its delay margin the loop has PM 0 at the same crossover: a closed-loop
    pole pair on the imaginary axis at +-j omega_c (Pade order 14 locates it); slightly less
    delay is stable, slightly more unstable (Nyquist count on the exact delay)."""
    import control

    L = lqr_loop
    m = loop_margins(L)
    tau = m.delay_margin_s
    at = loop_margins(L, delay=tau)
    assert at.phase_margin_deg == pytest.approx(0.0, abs=1e-6)
    assert at.gain_crossover_rad_s == pytest.approx(m.gain_crossover_rad_s, rel=1e-9)
    assert at.delay_margin_s == pytest.approx(0.0, abs=1e-9) and at.delay_s == tau
    assert not at.closed_loop_stable  # on the boundary: not asymptotically stable
    assert loop_margins(L, delay=0.98 * tau).closed_loop_stable
    assert not loop_margins(L, delay=1.02 * tau).closed_loop_stable
    p = control.poles(control.feedback(_pade_loop(L, tau, 14), 1))
    k = int(np.argmin(np.abs(p - 1j * m.gain_crossover_rad_s)))
    assert abs(p[k].real) < 1e-5 * m.gain_crossover_rad_s
    assert p[k].imag == pytest.approx(m.gain_crossover_rad_s, rel=1e-6)
    # the delay margin left over shrinks by exactly the delay added
    half = loop_margins(L, delay=0.5 * tau)
    assert half.delay_margin_s == pytest.approx(0.5 * tau, rel=1e-9)


@pytest.mark.parametrize("fraction", [0.3, 0.7, 1.3])
def test_agrees_with_high_order_pade(lqr_loop, fraction):
    """Margins, Ms and the closed-loop verdict with the exact delay vs python-control's Pade
    (order 12) on the same loop."""
    import control

    L = lqr_loop
    tau = fraction * loop_margins(L).delay_margin_s
    ours = loop_margins(L, delay=tau)
    ref = loop_margins(_pade_loop(L, tau, 12))
    assert ours.phase_margin_deg == pytest.approx(ref.phase_margin_deg, abs=1e-6)
    assert ours.gain_margin_db == pytest.approx(ref.gain_margin_db, abs=1e-4)
    assert ours.Ms == pytest.approx(ref.Ms, rel=1e-4)
    cl = control.poles(control.feedback(_pade_loop(L, tau, 12), 1))
    assert ours.closed_loop_stable == bool(np.all(cl.real < 0)) == (fraction < 1)
    assert ours.reduction["stability_from"] == "nyquist"


def test_discrete_delay_is_z_to_the_minus_k(lqr_loop):
    import control

    dt = 0.01
    Ld = control.c2d(lqr_loop, dt)
    ours = loop_margins(Ld, delay=4 * dt)
    ref = loop_margins(Ld * control.tf([1.0], [1.0, 0.0, 0.0, 0.0, 0.0], dt))
    for key in ("phase_margin_deg", "gain_margin_db", "Ms", "delay_margin_s"):
        assert getattr(ours, key) == pytest.approx(getattr(ref, key), rel=1e-9, abs=1e-9)
    assert ours.closed_loop_stable == ref.closed_loop_stable
    with pytest.raises(ParameterError, match=r"delay = 0\.015 s on a discrete loop .* not a whole number"):
        loop_margins(Ld, delay=0.015)
    for bad in (-0.1, math.nan, math.inf, "0.1"):
        with pytest.raises(ParameterError, match="delay"):
            loop_margins(lqr_loop, delay=bad)


def _lqr_form(params):
    from segctrl.controllers.registry import controller_from_design
    from segctrl.design import load_design
    from segctrl.linearization import upright_closed_form

    des = load_design("lqr")
    return controller_from_design(des).linear_form(), upright_closed_form(des.params)


@pytest.mark.parametrize("tau", [0.0137, 0.025])
def test_fractional_delay_of_the_sampled_loop_against_pade(params, tau):
    """input_loop(..., delay=tau): the plant discretized exactly with a fractional delay vs
    python-control's Pade (order 10) in series with the continuous plant, then ZOH."""
    import control

    form, plant = _lqr_form(params)
    ours = loop_margins(input_loop(plant, form, "F_T", delay=tau))
    K = -form.Dc[0:1, :4]
    num, den = control.pade(tau, 10)
    Pd = control.c2d(control.ss(control.tf(num, den)) * control.ss(plant.A, plant.B[:, :1], np.eye(4), 0), form.dt)
    ref = loop_margins(control.ss(Pd.A, Pd.B, K @ Pd.C, 0, form.dt))
    assert ours.phase_margin_deg == pytest.approx(ref.phase_margin_deg, abs=0.01)
    assert ours.gain_margin_db == pytest.approx(ref.gain_margin_db, abs=1e-3)
    assert ours.Ms == pytest.approx(ref.Ms, rel=1e-3)
    assert ours.phase_margin_deg < loop_margins(input_loop(plant, form, "F_T")).phase_margin_deg - 3


def test_whole_samples_at_the_plant_input_equal_z_to_the_minus_k(params):
    form, plant = _lqr_form(params)
    a = loop_margins(input_loop(plant, form, "F_T", delay=0.02))
    b = loop_margins(input_loop(plant, form, "F_T"), delay=0.02)
    assert a.phase_margin_deg == pytest.approx(b.phase_margin_deg, abs=1e-8)
    assert a.gain_margin_db == pytest.approx(b.gain_margin_db, abs=1e-8)
    with pytest.raises(ParameterError, match="continuous plant"):
        input_loop(plant.discretize(form.dt), form, "F_T", delay=0.02)


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_nyquist_count_equals_the_closed_loop_eigenvalues(seed):
    """Without delay the argument-principle count is the number of eigenvalues of
    A - B C (Re > -eps): the count the delayed loops rely on."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 6))
    A = rng.normal(size=(n, n)) * rng.choice([0.1, 1.0, 10.0])
    B, C = rng.normal(size=(n, 1)), rng.normal(size=(1, n)) * rng.choice([0.1, 1.0, 10.0])
    D = np.zeros((1, 1))
    eps = 1e-6 * max(1.0, np.linalg.norm(A, 2))
    ev = np.linalg.eigvals(A - B @ C)
    if np.any(np.abs(ev.real + eps) < 1e-6) or np.any(np.abs(np.linalg.eigvals(A).real + eps) < 1e-6):
        return
    assert nyquist_unstable_count(A, B, C, D) == int(np.sum(ev.real > -eps))


def _run(argv, capsys):
    from segctrl.cli import main

    rc = main(argv)
    out = capsys.readouterr()
    return rc, out.out, out.err


def test_cli_delay_and_the_analysis_table(capsys, tmp_path):
    rc, out, _ = _run(["design", "lqr", "--json"], capsys)
    base = json.loads(out)
    assert rc == 0 and base["delays"]["analysis_delay_s"] == 0.0 and base["delays"]["simulation_delay_steps"] == 0
    rc, out, _ = _run(["design", "lqr", "--delay", "0.0137", "--json"], capsys)
    rep = json.loads(out)
    assert rep["delays"] == {"analysis_delay_s": 0.0137, "analysis_delay_samples": pytest.approx(1.37),
                             "source": "--delay", "simulation_delay_steps": 0, "simulation_delay_s": 0.0}
    assert rep["margins"]["phase_margin_deg"] < base["margins"]["phase_margin_deg"] - 3
    assert rep["closed_loop_poles"] == base["closed_loop_poles"]  # the analysis only
    text = shipped_designs()["lqr"].read_text() + "\n[analysis]\ndelay = 0.0137\n[scenario]\ndelay_steps = 2\n"
    f = tmp_path / "lqr_delayed.toml"
    f.write_text(text)
    rc, out, _ = _run(["design", str(f), "--json"], capsys)
    rep2 = json.loads(out)
    assert rep2["delays"]["source"] == "[analysis] delay" and rep2["delays"]["simulation_delay_steps"] == 2
    assert rep2["margins"]["phase_margin_deg"] == rep["margins"]["phase_margin_deg"]
    rc, out, _ = _run(["design", str(f)], capsys)
    assert "pure delay of 0.0137 s at the plant input" in out and "delay_steps = 2" in out
    rc, _, err = _run(["design", "lqr", "--delay", "-1"], capsys)
    assert rc == 2
    assert "--delay" in err and "in [0, 10] s" in err and len(err.strip().splitlines()) == 1
