"""The margins of the lqg design's loop on its sensors (13 states, the dLQR on a Kalman
filter) against python-control (stability_margins on a dense frequency response, disk_margins),
and the studio showing exactly ``segctrl design designs/lqg.toml --json``'s "output_feedback"."""

from __future__ import annotations

import json

import numpy as np
import pytest

from segctrl.analysis import loop_margins


@pytest.fixture(scope="module")
def lqg():
    from segctrl.estimation.analysis import output_feedback_loop
    from segctrl.linearization import upright_closed_form
    from segctrl.studio.model import StudioSession

    s = StudioSession("lqg")
    plant = upright_closed_form(s.design.params)
    C, D, _ = s.loop.sensors().linear_output(plant, s.design.params.gravity, theta_star=-s.loop.estimator.beta)
    form = s.loop.linear_form()
    return s, output_feedback_loop(plant, C, D, form, 0), form.dt


def test_margins_agree_with_python_control(lqg):
    """python-control 0.10.2's stability_margins on the state-space loop is unreliable here
    (its polynomial route gives a gain margin at omega = 0, where the double pole at z = 1 makes
    |L| infinite); on the loop's own frequency response (an FRD, 40k points up to just below
    pi/dt) it finds every crossover ours does below the Nyquist frequency."""
    import control

    _, L, dt = lqg
    m = loop_margins(L, discrete_dt=dt)
    w = np.logspace(-3, np.log10(0.99999 * np.pi / dt), 40_000)
    gm, pm, sm, wpc, wgc, wms = control.stability_margins(control.frd(L, w), returnall=True)
    below = [c for c in m.crossovers["phase"] if c["omega"] < w[-1]]
    np.testing.assert_allclose(sorted(c["gain"] for c in below), sorted(gm), rtol=1e-9)
    np.testing.assert_allclose(sorted(c["omega"] for c in below), sorted(wpc), rtol=1e-9)
    np.testing.assert_allclose([c["phase_margin_deg"] for c in m.crossovers["gain"]], pm, rtol=1e-9)
    np.testing.assert_allclose([c["omega"] for c in m.crossovers["gain"]], wgc, rtol=1e-9)
    # python-control lists the interior local minima of |1 + L|; ours is the global one, which for
    # this (recovered) loop is at pi/dt, the grid's end
    assert all(m.stability_margin <= v * (1 + 1e-12) for v in sm)
    if m.stability_margin_rad_s < w[-1]:
        assert m.stability_margin == pytest.approx(float(min(sm)), rel=1e-9)
        assert m.stability_margin_rad_s == pytest.approx(float(wms[int(np.argmin(sm))]), rel=1e-6)
    else:
        Lw = np.asarray(control.frequency_response(L, w).complex).reshape(-1)
        assert int(np.argmin(np.abs(1 + Lw))) == len(w) - 1
        assert m.stability_margin_rad_s == pytest.approx(np.pi / dt)
        assert m.stability_margin == pytest.approx(float(np.abs(1 + Lw[-1])), rel=1e-6)
    # the crossing at pi/dt: L(-1) real and negative, -1/L its gain
    nyq = [c for c in m.crossovers["phase"] if c["omega"] >= w[-1]]
    assert len(nyq) == 1 and nyq[0]["omega"] == pytest.approx(np.pi / dt)
    val = complex(control.evalfr(L, -1.0))
    assert abs(val.imag) < 1e-9 and nyq[0]["gain"] == pytest.approx(-1.0 / val.real, rel=1e-9)
    assert m.gain_margin_lower_db == pytest.approx(20 * np.log10(max(g for g in gm if g < 1)), rel=1e-9)
    assert m.phase_margin_deg == pytest.approx(min(pm, key=abs), rel=1e-9)


def test_disk_margin_agrees_with_python_control(lqg):
    """python-control's disk margin is the grid's maximum of |S|; ours is refined, so it may only
    be smaller (a higher peak), and by no more than the grid's resolution around the peak."""
    import control

    _, L, dt = lqg
    m = loop_margins(L, discrete_dt=dt)
    coarse = np.logspace(-2, np.log10(0.9999 * np.pi / dt), 4000)
    S = 1 / (1 + np.asarray(control.frequency_response(L, coarse).complex).reshape(-1))
    peak = coarse[np.argmax(np.abs(S - 0.5))]  # python-control's own response locates the peak
    w = np.concatenate((coarse, peak * (1 + np.linspace(-3e-3, 3e-3, 4001))))
    dm, dgm, dpm = control.disk_margins(L, np.sort(w))
    assert m.disk_alpha <= float(dm) * (1 + 1e-12)
    assert m.disk_alpha == pytest.approx(float(dm), rel=1e-9)
    assert m.disk_gain_margin_db == pytest.approx(float(dgm), rel=1e-8)
    assert m.disk_phase_margin_deg == pytest.approx(float(dpm), rel=1e-8)


def test_the_studio_shows_segctrl_designs_output_feedback(lqg, capsys):
    from segctrl.cli import main
    from segctrl.design import shipped_designs
    from segctrl.studio.model import recompute

    s, _, _ = lqg
    views, _ = recompute(s.design, s.controller, s.loop)
    assert main(["design", str(shipped_designs()["lqg"]), "--json"]) == 0
    cli = json.loads(capsys.readouterr().out)
    shown = json.loads(json.dumps(views["report"]["output_feedback"], default=float))
    assert shown == cli["output_feedback"]
    assert views["report"]["warnings"] == cli["warnings"] == views["output_feedback"]["warnings"] == []
    assert shown["margins"]["F_T"] == json.loads(json.dumps(views["output_feedback"]["report"]["margins"]["F_T"]))
