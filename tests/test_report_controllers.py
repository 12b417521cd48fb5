"""Controller, recommendation and animation sections of the report, checked against
independent computations (eigenvalues, single engine runs, the GIF decoded by Pillow)."""

from __future__ import annotations

import io
import json

import numpy as np
import pytest

from segctrl.report import ReportOptions, build_report
from segctrl.report.builder import SECTIONS

KEEP = ("controller_sections", "recovery_section", "recommendation_section", "animation_section", "conclusion_section")


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("ctrl") / "r"
    opts = ReportOptions(samples=0, controllers=("open_loop", "lqr"), fast=True, svg=False, strict=True)
    res = build_report(out_dir=out, options=opts, quiet=True, sections=[s for s in SECTIONS if s[1].endswith(KEEP)])
    return res, json.loads((out / "summary.json").read_text())


def test_lqr_closed_loop_poles_are_the_sampled_loop_eigenvalues(report):
    from segctrl.controllers.lq import LQR
    from segctrl.linearization import linearize

    _, s = report
    c = LQR()
    d = linearize().discretize(c.dt)
    K = np.zeros((2, 4))
    K[0] = c.K_[0]
    expected = np.sort_complex(np.linalg.eigvals(d.A - d.B @ K))
    poles = s["sections"]["controller-lqr"]["closed_loop_poles"]
    got = np.sort_complex(np.array([complex(p["re"], p["im"]) for p in poles]))
    np.testing.assert_allclose(got, expected, atol=1e-9)
    assert s["sections"]["controller-lqr"]["stable"] is True


def test_root_locus_gain_range_agrees_with_the_gain_margins(report):
    """Eigenvalues swept over a gain grid vs the frequency-domain gain margins: two methods."""
    _, s = report
    sec = s["sections"]["controller-lqr"]
    lo, hi = sec["root_locus_stable_gain_range"]
    m = sec["margins"]["F_T"]
    step_db = 20 * np.log10(10 ** (3.0 / 59))  # the fast grid: 60 points over 3 decades
    assert 20 * np.log10(lo) == pytest.approx(m["gain_margin_lower_db"], abs=step_db)
    assert 20 * np.log10(hi) == pytest.approx(m["gain_margin_upper_db"], abs=step_db)


def test_open_loop_has_no_loop_and_says_why(report):
    _, s = report
    na = s["sections"]["controller-open_loop"]["not_available"]
    assert "no feedback" in na["Loop at the plant input (Bode, Nyquist, margins)"]
    assert "Root locus" not in na


def test_recommendation_numbers_come_from_the_runs(report):
    from segctrl.report.sections.responses import T_END

    _, s = report
    rows = s["sections"]["recommendation"]["controllers"]
    ol, lqr = rows["open_loop"], rows["lqr"]
    assert ol["ride_tipped"] and ol["tilt_tipped"] and ol["ride_time_upright"] < 5.0
    assert ol["max_theta0"] == 0.0 and ol["max_push"] == 0.0
    assert ol["tilt_recovered"] is None and ol["push_recovered"] is None  # not even the smallest probe
    assert lqr["tilt_recovered"] == lqr["max_theta0"] > 0.3
    assert not lqr["ride_tipped"] and lqr["ride_time_upright"] == pytest.approx(T_END)
    scen = s["sections"]["controller-lqr"]["scenarios"]
    assert lqr["tilt_time_upright"] == scen["tilt"]["time_upright"]
    assert any("feedback controllers keep the rider upright" in v for v in s["sections"]["recommendation"]["verdict"])


def test_recommendation_peak_thrust_is_what_the_lqr_itself_asked_for(report):
    """The report's runs record inputs after the actuator limits, so their peak |F_T| is at most
    F_max whatever the controller does. Run the report's scenarios again, stepping the LQR
    through a recorder of its own outputs: those stay within its limits, and their peak is the
    report's number (nothing above F_max was clipped away)."""
    from controller_cases import assert_within_limits
    from engine_support import StepOnly

    from segctrl.controllers.lq import LQR
    from segctrl.simulate.closedloop import simulate
    from segctrl.simulate.named_scenarios import named_scenarios as scenarios

    _, s = report
    lqr = LQR()
    peaks = {}
    for name, scenario in scenarios().items():
        rec = StepOnly(lqr, name="lqr")
        res = simulate(rec, None, scenario)
        own = rec.outputs()
        assert_within_limits(own, lqr.limits_)
        applied = own[: len(res.inputs) - 1]  # the last is the command at t_end (or the tip), not applied
        peaks[name] = float(np.abs(applied[:, 0]).max())
        assert s["sections"]["controller-lqr"]["scenarios"][name]["peak_thrust"] == pytest.approx(peaks[name],
                                                                                                   rel=1e-7)
    assert s["sections"]["recommendation"]["controllers"]["lqr"]["peak_thrust"] == pytest.approx(
        max(peaks.values()), rel=1e-7)


def test_largest_recoverable_tilt_is_bracketed(report):
    """Re-run the bracket ends alone, by the one definition: the lower recovers, the upper does not."""
    from segctrl.controllers.lq import LQR
    from segctrl.recovery import evaluate

    _, s = report
    lo, hi = s["sections"]["recommendation"]["controllers"]["lqr"]["max_theta0_bracket"]
    assert 0.05 < lo < hi < 1.5
    ok, bad = evaluate(LQR(), None, "tilt", [lo, hi])
    assert ok.recovered and not bad.recovered
    rec = s["sections"]["recovery"]["controllers"]["lqr"]["tilt"]
    assert (rec["max_recovered"], rec["first_failure"]) == (lo, hi) and rec["monotone"]


def test_animation_is_a_real_gif(report):
    from PIL import Image

    res, s = report
    gif = (res.out_dir / "figures" / "animation.gif").read_bytes()
    im = Image.open(io.BytesIO(gif))
    assert im.format == "GIF" and im.n_frames > 10
    assert s["sections"]["animation"]["controllers"] == ["open_loop", "lqr"]
    assert "data:image/gif;base64," in res.index.read_text()


def test_gains_rows_flatten_nested_summaries():
    from segctrl.report.sections.controllers import gains_rows

    rows = gains_rows({"controller": "x", "dt": 0.01, "gains": {"K": [[1.0, 2.0]], "states": ["a", "b"],
                                                                 "inputs": ["u"]}, "pid": {"kp": 2.0}})
    assert rows[0] == ["dt", "0.01"]
    assert rows[1][0] == "gains.K (u from a, b)" and "1" in rows[1][1]
    assert rows[2] == ["pid.kp", "2"]


@pytest.mark.parametrize("design", ["pid_beta", "pid_cascade", "lqi_speed"])
def test_root_locus_of_loops_with_unregulated_position_is_stable_where_the_margins_say(design):
    """The integrators at z = 1 of the unregulated position are not counted: the locus's
    stable gain range contains k = 1 and its lower end is the frequency-domain lower margin."""
    from segctrl.analysis import input_loop, loop_margins
    from segctrl.controllers.registry import controller_from_design
    from segctrl.design import load_design, shipped_designs
    from segctrl.linearization import linearize
    from segctrl.report.sections.controllers import root_locus_poles

    d = load_design(shipped_designs()[design])
    form = controller_from_design(d).linear_form()
    name = "beta" if design == "pid_beta" else "F_T"
    L = input_loop(linearize(d.params), form, name)
    m = loop_margins(L, discrete_dt=form.dt).to_dict()
    assert m["closed_loop_stable"]
    gains = np.logspace(-1.5, 1.5, 241)
    P, nominal, dropped = root_locus_poles(L, form, gains)
    assert dropped and np.max(np.abs(nominal)) < 1.0
    stable = np.all(np.abs(P) < 1, axis=1)
    assert stable[np.argmin(np.abs(gains - 1.0))]
    step_db = 20 * np.log10(10 ** (3.0 / 240))
    assert 20 * np.log10(gains[stable].min()) == pytest.approx(m["gain_margin_lower_db"], abs=step_db)
    # every dropped state is a pole at z = 1 of the full loop, and nothing else is removed
    full = np.linalg.eigvals(np.asarray(L.A) - np.asarray(L.B) @ np.asarray(L.C))
    assert np.sum(np.abs(full - 1.0) < 1e-9) >= len(dropped)
    assert full.size == nominal.size + len(dropped)


def test_result_repr_is_short_and_names_the_folder(report):
    """The report embeds its figures and GIF: printing the result must not dump them."""
    res, _ = report
    assert any(len(b.gif) > 10_000 for s in res.sections for b in s.blocks if hasattr(b, "gif"))
    text = repr(res)
    assert len(text) < 500, text[:200]
    assert str(res.out_dir) in text and f"sections={len(res.sections)}" in text and res.status in text
    assert all(len(repr(s)) < 500 for s in res.sections)
    assert len(repr(res.sections)) < 500 * len(res.sections)


def test_report_root_locus_of_pid_on_beta_agrees_with_its_margins_table(tmp_path):
    """The section under the margins table (which says: stable) finds the stable gain range."""
    out = tmp_path / "r"
    opts = ReportOptions(samples=0, controllers=("pid_beta",), fast=True, svg=False, strict=True, animation=False)
    res = build_report(out_dir=out, options=opts, quiet=True,
                       sections=[s for s in SECTIONS if s[1].endswith("controller_sections")])
    sec = json.loads((out / "summary.json").read_text())["sections"]["controller-pid_beta"]
    assert sec["margins"]["beta"]["closed_loop_stable"] is True
    lo, hi = sec["root_locus_stable_gain_range"]
    assert lo is not None and lo < 1.0 < hi
    assert sec["root_locus_unregulated_states"] == ["x", "x_dot"]
    step_db = 20 * np.log10(10 ** (3.0 / 59))
    assert 20 * np.log10(lo) == pytest.approx(sec["margins"]["beta"]["gain_margin_lower_db"], abs=step_db)
    assert "No gain factor" not in res.index.read_text()


def test_scenario_tables_carry_each_run_verdict(report):
    """The per-scenario verdict is the engine's own: the LQR ignores the speed command, the open loop tips."""
    from segctrl.controllers.lq import LQR
    from segctrl.simulate.closedloop import simulate
    from segctrl.simulate.named_scenarios import named_scenarios as scenarios
    from segctrl.simulate.verdict import VerdictCriteria, verdict

    res, s = report
    lqr = s["sections"]["controller-lqr"]["scenarios"]
    assert lqr["speed_step"]["failed"] == ["speed_tracking"] and not lqr["speed_step"]["ok"]
    assert lqr["push_step"]["ok"] and lqr["push_step"]["failed"] == []
    ol = s["sections"]["controller-open_loop"]["scenarios"]
    assert "tipped" in ol["tilt"]["failed"]
    sc = scenarios()["ride"]
    m = simulate(LQR(), None, sc).metrics
    v = verdict(m, VerdictCriteria.of(sc), commanded=True, tracks_speed=False)
    assert lqr["ride"]["ok"] == v["ok"] and lqr["ride"]["failed"] == v["failed"]
    run = simulate(LQR(), None, sc)
    before = np.max(np.abs(run.states[run.t < 12.0, 1]))
    row = s["sections"]["recommendation"]["controllers"]["lqr"]
    assert row["ride_push_time"] == 12.0 and row["ride_max_speed_before_push"] == pytest.approx(before, rel=1e-12)
    assert "verdict" in (res.out_dir / "index.html").read_text()
