"""Gang of four (S, T, PS, CS), their peaks and the noise-to-input gain, against
python-control's closed loops, the loop margins, impulse responses and the report."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from segctrl.analysis import frequency_response, gang_of_four, input_loop, loop_gang_of_four, loop_margins
from segctrl.controllers.base import DiscreteLinearForm
from segctrl.errors import ParameterError
from segctrl.linearization import linearize


def _fr(sys, w):
    import control

    return control.frequency_response(sys, w).complex.ravel()


@pytest.mark.parametrize("dt", [None, 0.05])
def test_siso_gang_matches_python_control_feedback(dt):
    import control

    s = control.tf("s")
    P = 1 / (s * (s + 1))
    C = 2.0 * (s + 0.5) / (s + 5)
    if dt is not None:
        P, C = control.c2d(P, dt), control.c2d(C, dt, "tustin")
    w = np.logspace(-2, math.log10(math.pi / 0.05) - 0.01, 300)
    g = gang_of_four(P, C, w)
    ref = {"S": control.feedback(1, P * C), "T": control.feedback(P * C, 1), "PS": control.feedback(P, C),
           "CS": control.feedback(C, P)}
    for k, sys in ref.items():
        np.testing.assert_allclose(g.responses[k], _fr(sys, w), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(g.responses["S"] + g.responses["T"], 1.0, atol=1e-12)
    m = loop_margins(P * C)
    assert g.Ms == pytest.approx(m.Ms, rel=1e-9) and g.Mt == pytest.approx(m.Mt, rel=1e-9)
    dense = np.logspace(-3, math.log10(math.pi / 0.05) if dt else 3, 100_001)
    for k, sys in ref.items():
        assert g.peaks[k]["peak"] >= np.abs(_fr(sys, dense)).max() * (1 - 1e-9)


def test_continuous_noise_rms_is_the_h2_norm():
    """CS of a strictly proper controller: its H2 norm against (1/pi) int |CS(jw)|^2 dw;
    a controller with feedthrough has an infinite continuous-time noise RMS."""
    import control

    s = control.tf("s")
    P = 1 / (s * (s + 1))
    C = 8.0 / (s + 4)
    g = gang_of_four(P, C)
    w = np.logspace(-5, 5, 400_001)
    cs2 = np.abs(_fr(control.feedback(C, P), w)) ** 2
    h2 = math.sqrt(np.trapezoid(cs2, w) / math.pi)
    assert g.noise_to_input["rms"] == pytest.approx(h2, rel=1e-4)
    assert math.isinf(gang_of_four(P, 2.0 * (s + 0.5) / (s + 5)).noise_to_input["rms"])


def _designs():
    from segctrl.controllers.registry import controller_from_design
    from segctrl.design import load_design
    from segctrl.linearization import upright_closed_form

    out = {}
    for name in ("lqr", "lqi_speed", "pole_placement", "pid_beta", "pid_cascade"):
        des = load_design(name)
        out[name] = (controller_from_design(des).linear_form(), upright_closed_form(des.params))
    return out


@pytest.mark.parametrize("name", ["lqr", "lqi_speed", "pole_placement", "pid_beta", "pid_cascade"])
def test_sampled_loop_gang_against_the_input_loop_and_an_impulse_response(name):
    """S = 1/(1 + L) of the input loop, Ms equal to its margins' Ms, and the noise RMS
    equal to sqrt(sum h_k^2) of the simulated noise -> input impulse response."""
    form, plant = _designs()[name]
    g = loop_gang_of_four(plant, form)
    L = input_loop(plant, form, g.channels["input"])
    Lw = frequency_response(L.A, L.B, L.C, L.D, g.omega, form.dt)
    np.testing.assert_allclose(g.responses["S"], 1 / (1 + Lw), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(g.responses["T"], Lw / (1 + Lw), rtol=1e-9, atol=1e-12)
    assert g.Ms == pytest.approx(loop_margins(L).Ms, rel=1e-8)
    # impulse of theta noise: run the sampled closed loop (plant ZOH + form) step by step
    d = plant.discretize(form.dt)
    i = plant.input_names.index(g.channels["input"])
    x, z = np.zeros(4), np.zeros(form.n_states)
    energy = 0.0
    for k in range(40_000):
        w = np.r_[x, 0.0]
        if k == 0:
            w[2] += 1.0  # unit noise on theta at sample 0
        u = form.Cc @ z + form.Dc @ w
        energy += float(u[i]) ** 2
        x, z = d.A @ x + d.B @ u, form.Ac @ z + form.Bc @ w
    assert g.noise_to_input["rms"] == pytest.approx(math.sqrt(energy), rel=1e-6)
    assert g.noise_to_input["peak"] >= g.noise_to_input["rms"] * 0.5


def test_siso_lean_controller_equals_the_generic_gang(params):
    """A theta-only lean controller (beta from theta): the transporter's loop gang equals the
    generic gang of P = beta -> theta (ZOH) and C = -(controller), built independently."""
    import control

    lin = linearize(params)
    dt, a = 0.01, 0.5
    form = DiscreteLinearForm([[a]], [[0, 0, 1 - a, 0, 0]], [[0.0], [0.3]], [[0, 0, 0, 0, 0], [0, 0, 2.0, 0, 0]],
                              [0.0, 0.0], dt)
    g = loop_gang_of_four(lin, form, "beta", "theta")
    d = lin.discretize(dt)
    P = control.ss(d.A, d.B[:, 1:], [[0, 0, 1.0, 0]], 0, dt)
    C = control.ss([[a]], [[1 - a]], [[-0.3]], [[-2.0]], dt)  # u = -C y
    ref = gang_of_four(P, C, g.omega)
    for k in ("S", "T", "PS", "CS"):
        np.testing.assert_allclose(g.responses[k], ref.responses[k], rtol=1e-8, atol=1e-12)
    with pytest.raises(ParameterError, match="measurement"):
        loop_gang_of_four(lin, form, "beta", "speed")


def test_gang_with_a_delay_has_a_larger_sensitivity_peak(params):
    form, plant = _designs()["lqr"]
    g0 = loop_gang_of_four(plant, form)
    g1 = loop_gang_of_four(plant, form, delay=0.0137)
    L = input_loop(plant, form, "F_T", delay=0.0137)
    assert g1.Ms == pytest.approx(loop_margins(L).Ms, rel=1e-8) and g1.Ms > g0.Ms


def test_plot_draws_into_a_given_axes_without_pyplot(tmp_path):
    import matplotlib.pyplot as plt

    from segctrl.plotting import plot_gang_of_four
    from segctrl.plotting.style import new_figure

    form, plant = _designs()["pid_beta"]
    g = loop_gang_of_four(plant, form)
    before = plt.get_fignums()
    _fig, ax = new_figure(figsize=(4, 3))
    out = plot_gang_of_four(g.omega, g.responses, g.peaks, dt=form.dt, ax=ax)
    assert out is ax and len(ax.get_lines()) >= 4  # the headline panel: |S|, |T| and their peak marks (+ guides)
    _fig3, axes = new_figure(1, 3, figsize=(9, 3))
    plot_gang_of_four(g.omega, g.responses, g.peaks, dt=form.dt, units={"PS": "rad/rad", "CS": "rad/rad"}, ax=axes)
    # one unit per axis: S and T (pure numbers) together, PS and CS each on its own, labelled with its unit
    assert [len([ln for ln in a.get_lines() if not ln.get_label().startswith("_")]) for a in axes] == [2, 1, 1]
    assert [a.get_ylabel() for a in axes] == ["|S|, |T| (dimensionless)", "|PS| d->y (rad/rad)", "|CS| n->u (rad/rad)"]
    path = tmp_path / "g.png"
    plot_gang_of_four(g.omega, g.responses, g.peaks, path=str(path), title="gang")
    assert path.read_bytes()[:4] == b"\x89PNG" and plt.get_fignums() == before


def test_report_shows_the_gang_of_four_for_each_linear_controller(tmp_path):
    from segctrl.report import ReportOptions, build_report
    from segctrl.report.builder import SECTIONS

    out = tmp_path / "r"
    opts = ReportOptions(samples=0, controllers=("pid_beta", "open_loop"), fast=True, svg=False, strict=True,
                         animation=False)
    build_report(out_dir=out, options=opts, quiet=True,
                 sections=[s for s in SECTIONS if s[1].endswith("controller_sections")])
    secs = json.loads((out / "summary.json").read_text())["sections"]
    gang = secs["controller-pid_beta"]["gang_of_four"]
    assert gang["peaks"]["S"]["peak"] == pytest.approx(secs["controller-pid_beta"]["margins"]["beta"]["Ms"], rel=1e-8)
    assert gang["noise_to_input"]["rms"] > 0 and (out / "figures" / "gang_pid_beta.png").exists()
    assert "gang_of_four" not in secs["controller-open_loop"]
