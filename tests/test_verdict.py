"""The run's verdict (segctrl.simulate.verdict): criteria, engine accumulators, CLI, Monte Carlo, slip outputs."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from engine_support import StateFeedback, dlqr_gain
from hypothesis import given, settings
from hypothesis import strategies as st

from segctrl.cli import main
from segctrl.errors import ParameterError
from segctrl.simulate.closedloop import simulate, simulate_batch
from segctrl.simulate.scenario import BatchScenario, Scenario
from segctrl.simulate.verdict import FAILURES, SPEED_MAX, VerdictCriteria, verdict, verdict_arrays


def _pi():
    """The shipped LQI: a controller that follows a speed command."""
    from segctrl.controllers import controller_from_design
    from segctrl.design import load_design

    return controller_from_design(load_design("designs/lqi_speed.toml"))


def _metrics(tipped=False, max_speed=1.0, final_speed=1.0, rms=float("nan")):
    return {"tipped": tipped, "max_speed": max_speed, "final_speed": final_speed, "speed_tracking_rms": rms}


# ----------------------------------------------------------------------------- the criteria
def test_defaults_are_the_stated_ones():
    c = VerdictCriteria()
    assert c.speed_max == pytest.approx(20.0 / 3.6) and SPEED_MAX == pytest.approx(5.5556, abs=1e-4)
    assert (c.speed_overshoot, c.tracking_settle_time, c.tracking_tolerance) == (0.15, 3.0, 0.5)
    assert Scenario().speed_max == c.speed_max and BatchScenario(n=1).tracking_tolerance == 0.5


def test_the_verdict_settings_are_declared_once():
    """VerdictCriteria, Scenario and BatchScenario inherit the one declaration (VerdictSettings): none of
    them declares a verdict setting of its own, and each checks them with the same ranges."""
    from segctrl.simulate.verdict import VERDICT_CONSTRAINTS, VERDICT_FIELDS, VerdictSettings

    assert VERDICT_FIELDS == tuple(VerdictSettings.__dataclass_fields__) == tuple(VERDICT_CONSTRAINTS)
    for cls in (VerdictCriteria, Scenario, BatchScenario):
        assert issubclass(cls, VerdictSettings)
        own = set(vars(cls).get("__annotations__", {}))
        assert not own & set(VERDICT_FIELDS), (cls.__name__, sorted(own & set(VERDICT_FIELDS)))
    for make in (VerdictCriteria, Scenario, lambda **kw: BatchScenario(n=2, **kw)):
        with pytest.raises(ParameterError, match="settle_thrust_band"):
            make(settle_thrust_band=-1.0)
        assert make(runaway_hold=2).verdict_settings() == {**VerdictCriteria().verdict_settings(), "runaway_hold": 2.0}


@pytest.mark.parametrize("name, value", [("speed_max", 0.0), ("speed_max", -1.0), ("speed_overshoot", -0.1),
                                         ("tracking_settle_time", -1.0), ("tracking_tolerance", 0.0),
                                         ("speed_max", math.nan)])
def test_bad_settings_name_the_parameter(name, value):
    with pytest.raises(ParameterError, match=name):
        VerdictCriteria(**{name: value})
    with pytest.raises(ParameterError, match=name):
        Scenario(**{name: value})


def test_overspeed_and_runaway_thresholds():
    c = VerdictCriteria()
    top = c.speed_max * 1.15
    v = verdict(_metrics(max_speed=top, final_speed=c.speed_max), c, commanded=False)
    assert not v["runaway"] and not v["overspeed"]
    v = verdict(_metrics(max_speed=top * 1.0001, final_speed=1.0), c, commanded=False)
    assert v["overspeed"] and not v["runaway"] and v["failed"] == ["overspeed"] and not v["ok"]
    v = verdict(_metrics(max_speed=c.speed_max * 1.01, final_speed=-c.speed_max * 1.01), c, commanded=False)
    assert v["runaway"] and v["failed"] == ["runaway"], "ending above the top speed (either direction) is a runaway"
    v = verdict(_metrics(max_speed=15.0, final_speed=15.0), c, commanded=False)
    assert v["failed"] == ["runaway"] and not v["overspeed"], "a runaway is not also listed as an overspeed"
    assert verdict(_metrics(max_speed=math.nan, final_speed=0.0), c, commanded=False)["failed"] == ["overspeed"]


def test_a_speed_still_growing_at_the_end_runs_away():
    """Below the top speed at the end, but still growing at its largest: a runaway; a swinging speed is not."""
    c = VerdictCriteria()
    growing = {**_metrics(max_speed=3.0, final_speed=-3.0), "speed_growth": 0.5}
    assert verdict(growing, c, commanded=False)["failed"] == ["runaway"]
    assert verdict({**growing, "speed_growth": 0.1}, c, commanded=False)["ok"]
    swinging = {**_metrics(max_speed=3.2, final_speed=3.0), "speed_growth": 0.5}  # not at its largest at the end
    assert verdict(swinging, c, commanded=False)["ok"]


def _settle(amp_th, amp_f, window=5.0, rho=math.nan, tipped=False):
    return {**_metrics(tipped=tipped), "settle_theta_amplitude": amp_th, "settle_thrust_amplitude": amp_f,
            "settle_window": window, "loop_spectral_radius": rho}


def test_settling_and_loop_criteria_on_constructed_metrics():
    c = VerdictCriteria()
    assert verdict(_settle(0.03, 90.0), c, commanded=False)["settled"] is True
    for amp_th, amp_f in ((0.036, 0.0), (0.0, 101.0), (0.07, 400.0)):
        v = verdict(_settle(amp_th, amp_f), c, commanded=False)
        assert v["failed"] == ["not_settled"] and v["settled"] is False and not v["ok"]
    short = verdict(_settle(0.07, 400.0, window=0.5), c, commanded=False)
    assert short["ok"] and short["settled"] is None and "settling not judged" in short["warnings"][0]
    assert verdict(_settle(math.nan, math.nan, window=0.0), c, commanded=False)["warnings"]
    tipped = verdict(_settle(math.nan, math.nan, window=0.0, tipped=True), c, commanded=False)
    assert tipped["failed"] == ["tipped"] and tipped["settled"] is None and tipped["warnings"] == []
    v = verdict(_settle(0.0, 0.0, rho=1.14), c, commanded=False)
    assert v["failed"] == ["unstable_loop"] and not v["ok"]
    assert verdict(_settle(0.0, 0.0, rho=1.0), c, commanded=False)["ok"], "a pole on the unit circle is not unstable"
    d = c.to_dict(sources=True)
    assert (d["settle_time"], d["settle_theta_band"], d["settle_thrust_band"], d["settle_hold"]) == (5.0, 0.035,
                                                                                                     100.0, 1.0)
    assert set(d["sources"]) >= {"settle_time", "settle_theta_band", "settle_thrust_band", "settle_hold"}
    assert "0.035 rad" in d["settling"] and "100 N" in d["settling"]


def test_tracking_only_with_a_command():
    c = VerdictCriteria()
    v = verdict(_metrics(rms=2.0), c, commanded=False)
    assert v["ok"] and v["speed_tracking_rms"] is None and v["failed"] == []
    v = verdict(_metrics(rms=0.6), c, commanded=True)
    assert not v["ok"] and v["failed"] == ["speed_tracking"] and v["speed_tracking_rms"] == 0.6
    assert verdict(_metrics(rms=0.4), c, commanded=True)["ok"]
    v = verdict(_metrics(rms=0.1), c, commanded=True, tracks_speed=False, controller="lqr", note="why")
    assert v["failed"] == ["speed_tracking"] and v["warnings"][0].startswith("warning:") and "lqr" in v["warnings"][0]
    v = verdict(_metrics(tipped=True, rms=0.1), c, commanded=True)
    assert v["failed"] == ["tipped"] and not v["upright"]


@settings(max_examples=200, deadline=None)
@given(st.booleans(), st.floats(0, 20), st.floats(-20, 20), st.one_of(st.just(math.nan), st.floats(0, 5)),
       st.booleans(), st.booleans(), st.floats(1, 10), st.floats(0, 1), st.floats(0.05, 2),
       st.floats(-1, 1), st.floats(0, 0.2), st.floats(0, 500), st.floats(0, 3), st.floats(0.5, 1.5))
def test_ok_is_the_conjunction_of_the_criteria(tipped, vmax, vend, rms, commanded, tracks, top, over, tol, growth,
                                               amp_th, amp_f, window, rho):
    c = VerdictCriteria(speed_max=top, speed_overshoot=over, tracking_tolerance=tol)
    m = {**_metrics(tipped, vmax, vend, rms), "speed_growth": growth, "settle_theta_amplitude": amp_th,
         "settle_thrust_amplitude": amp_f, "settle_window": window, "loop_spectral_radius": rho}
    v = verdict(m, c, commanded=commanded, tracks_speed=tracks)
    runaway = abs(vend) > top or (growth > c.runaway_accel and abs(vend) >= vmax)
    overspeed = vmax > top * (1 + over) and not runaway
    track_bad = commanded and (not tracks or rms > tol)
    judged = not tipped and window >= c.settle_hold
    not_settled = judged and (amp_th > c.settle_theta_band or amp_f > c.settle_thrust_band)
    unstable = rho > 1 + 1e-9
    assert v["runaway"] == runaway and v["overspeed"] == overspeed and v["upright"] == (not tipped)
    assert v["ok"] == (not tipped and not runaway and not overspeed and not track_bad and not not_settled
                       and not unstable)
    assert v["ok"] == (v["failed"] == [])
    assert ("not_settled" in v["failed"]) == not_settled and ("unstable_loop" in v["failed"]) == unstable
    assert v["settled"] == (None if not judged else not not_settled)
    assert any("settling not judged" in w for w in v["warnings"]) == (not tipped and not judged)
    assert set(v["failed"]) <= set(FAILURES)
    arr = verdict_arrays({k: np.array([x]) for k, x in m.items()}, c, np.array([commanded]), tracks)
    assert bool(arr["ok"][0]) == v["ok"]


# ----------------------------------------------------------------------------- settings and the settle sample
def test_scenario_table_keys(tmp_path):
    from segctrl.design import DesignContext
    from segctrl.simulate.scenario_table import parse_scenario_table

    s = parse_scenario_table({"speed_max": 4.0, "speed_overshoot": 0.0, "tracking_settle_time": 0.0,
                              "tracking_tolerance": 0.2}, DesignContext("f.toml", "scenario"))
    assert (s.speed_max, s.speed_overshoot, s.tracking_settle_time, s.tracking_tolerance) == (4.0, 0.0, 0.0, 0.2)
    assert s.to_dict()["speed_max"] == 4.0
    with pytest.raises(Exception, match="tracking_tolerance"):
        parse_scenario_table({"tracking_tolerance": -1.0}, DesignContext("f.toml", "scenario"))
    bs = BatchScenario.from_scenario(s, 2)
    assert bs.speed_max == 4.0 and bs.scenario(1).tracking_tolerance == 0.2
    with pytest.raises(ParameterError, match="speed_max"):
        BatchScenario.from_scenarios([s, s.replace(speed_max=5.0)])


def test_track_start_from_the_last_command_change():
    sc = [Scenario(t_end=16, speed_command=[(1.0, 3.0), (7.0, 5.5)]), Scenario(t_end=16, speed_command=2.0),
          Scenario(t_end=16), Scenario(t_end=16, speed_command=[(0.0, 1.0), (4.0, 1.0)])]
    bs = BatchScenario.from_scenarios(sc)
    start = bs.track_start(0.01, 1600)
    assert start.tolist() == [1000, 300, 1601, 300]
    assert bs.commanded.tolist() == [True, True, False, True]


# ----------------------------------------------------------------------------- engine accumulators
def _expected_from_trajectory(res, track_k):
    x_dot, r = res.states[:, 1], res.reference
    k_applied = np.arange(len(res.t) - 1) if not res.tipped else np.arange(len(res.t) - 2)
    vmax = max(np.max(np.abs(x_dot[k_applied])), abs(res.metrics["final_speed"]))
    sel = k_applied[k_applied >= track_k]
    rms = math.sqrt(np.mean((x_dot[sel] - r[sel]) ** 2)) if sel.size else math.nan
    return vmax, rms


def test_accumulators_match_the_trajectory():
    sc = Scenario(t_end=8.0, speed_command=[(0.5, 2.0), (2.0, 3.0)], tracking_settle_time=1.5, theta0=0.05)
    res = simulate(_pi(), scenario=sc)
    vmax, rms = _expected_from_trajectory(res, 350)
    assert res.metrics["max_speed"] == pytest.approx(vmax, rel=1e-12)
    assert res.metrics["speed_tracking_rms"] == pytest.approx(rms, rel=1e-12)
    assert res.summary()["ok"] and res.summary()["speed_tracking_rms"] == pytest.approx(rms)


@pytest.mark.parametrize("engine", ["numpy", "numba"])
def test_batch_engines_agree_with_single_runs(engine):
    pytest.importorskip("numba") if engine == "numba" else None
    scs = [Scenario(t_end=6.0, speed_command=[(0.5, v)], theta0=th) for v, th in
           ((0.0, 0.05), (2.0, 0.1), (3.0, 0.0), (1.0, 1.2))]
    b = simulate_batch(_pi(), scenarios=scs, engine=engine)
    for i, s in enumerate(scs):
        one = simulate(_pi(), scenario=s)
        for key in ("max_speed", "speed_tracking_rms"):
            a, e = float(b.metrics[key][i]), float(one.metrics[key])
            assert (math.isnan(a) and math.isnan(e)) or a == pytest.approx(e, rel=1e-9, abs=1e-12), (key, i)
    assert math.isnan(b.metrics["speed_tracking_rms"][0])  # no command: no tracking error
    assert b.metrics["tipped"][3]
    v = b.verdict()
    assert v["ok"].tolist() == [True, True, True, False] and b.ok_fraction == 0.75


def test_existing_metrics_do_not_depend_on_the_verdict_settings():
    base = Scenario(t_end=5.0, speed_command=[(0.5, 2.0)], theta0=0.05)
    a = simulate(_pi(), scenario=base)
    b = simulate(_pi(), scenario=base.replace(tracking_settle_time=0.0, speed_max=1.0))
    for key in ("speed_error", "final_x", "final_speed", "max_speed", "control_energy", "settling_time"):
        assert a.metrics[key] == b.metrics[key]
    assert a.metrics["speed_tracking_rms"] != b.metrics["speed_tracking_rms"]
    assert a.ok and not b.ok and b.verdict()["failed"][0] == "runaway"


def test_solve_ivp_reports_the_same_verdict_metrics():
    sc = Scenario(t_end=5.0, speed_command=[(0.5, 2.0)], theta0=0.05, tracking_settle_time=2.0)
    a, b = simulate(_pi(), scenario=sc), simulate(_pi(), scenario=sc, method="solve_ivp")
    assert b.metrics["max_speed"] == pytest.approx(a.metrics["max_speed"], rel=1e-4)
    assert b.metrics["speed_tracking_rms"] == pytest.approx(a.metrics["speed_tracking_rms"], rel=1e-3)


def test_a_position_regulator_fails_tracking_with_a_warning():
    res = simulate(StateFeedback(dlqr_gain()), scenario=Scenario(t_end=6.0, speed_command=1.0))
    v = res.verdict()
    assert "speed_tracking" in v["failed"] and v["warnings"] and v["warnings"][0].startswith("warning:")


# ----------------------------------------------------------------------------- CLI
def _cli_json(capsys, *argv):
    assert main(["simulate", *argv, "--json"]) == 0
    out = capsys.readouterr()
    return json.loads(out.out), out.err


def test_cli_pid_beta_runs_away(capsys):
    d, err = _cli_json(capsys, "designs/pid_beta.toml", "--speed-command", "3", "--t-end", "15")
    assert d["upright"] and d["runaway"] and not d["ok"] and "runaway" in d["failed"]
    assert d["max_speed"] > SPEED_MAX * 1.15 and "speed_tracking" in d["failed"]
    assert err.startswith("warning:") and d["warnings"] == [err.strip()]


def test_cli_lqr_ignores_the_command(capsys):
    d, err = _cli_json(capsys, "designs/lqr.toml", "--speed-command", "3", "--t-end", "15")
    assert d["upright"] and not d["runaway"] and d["failed"] == ["speed_tracking"] and not d["ok"]
    assert d["speed_tracking_rms"] == pytest.approx(3.0, abs=0.05)
    assert err.startswith("warning:") and "lqr" in err and len(err.strip().splitlines()) == 1


def test_cli_lqi_tracks(capsys):
    d, err = _cli_json(capsys, "designs/lqi_speed.toml", "--speed-command", "3", "--t-end", "15")
    assert d["ok"] and d["failed"] == [] and d["warnings"] == [] and err == ""
    assert d["speed_tracking_rms"] < 0.5


def test_cli_text_shows_the_verdict_and_no_command_is_null(capsys):
    assert main(["simulate", "designs/lqr.toml", "--t-end", "7"]) == 0
    out = capsys.readouterr().out
    assert "verdict: ok" in out
    d, err = _cli_json(capsys, "designs/lqr.toml", "--t-end", "7", "--scenario-set", "speed_max=0.5")
    assert d["speed_tracking_rms"] is None and d["ok"] and err == "" and d["settled"] is True
    d, err = _cli_json(capsys, "designs/lqr.toml", "--t-end", "2")  # too short to judge settling: says so
    assert d["ok"] and d["settled"] is None and "settling not judged" in err


# ----------------------------------------------------------------------------- slip plant outputs
@pytest.fixture(scope="module")
def lqr_design():
    from segctrl.controllers import controller_from_design
    from segctrl.design import load_design

    d = load_design("designs/lqr.toml")
    return d, controller_from_design(d)


def test_slip_final_x_is_the_ground_and_both_methods_agree(lqr_design):
    from segctrl.plant.registry import make_plant
    from segctrl.plant.slip_params import SlipParams

    d, c = lqr_design
    ice = SlipParams(friction_kinetic=0.05, friction_static=0.0625)
    sc = Scenario(theta0=0.1, t_end=1.5)
    runs = [simulate(c, d.params, sc, plant=make_plant("slip", d.params, ice), method=m) for m in ("rk4", "solve_ivp")]
    for res in runs:
        m = res.metrics
        assert m["tipped"] and m["slip_time"] > 0
        assert m["slip_time"] <= m["time_upright"] + 1e-12
        assert m["final_x"] == m["ground_x"] and m["final_speed"] == m["ground_speed"]
        assert abs(m["final_x_meas"] - m["final_x"]) > 0.1  # the skidding wheel's encoder lies
        assert np.allclose(res.states[:-1, 0], res.plant_states[:-1, 0])  # CSV x: the true base
        assert np.allclose(res.measurements[:-1, 0], d.params.wheel_radius * res.plant_states[:-1, 4])
    rk, ivp = (r.metrics for r in runs)
    for key in ("max_slip_speed", "slip_time", "ground_x", "time_upright"):
        assert ivp[key] == pytest.approx(rk[key], rel=0.05, abs=0.02), key


def test_slip_csv_has_true_and_measured_columns(lqr_design, tmp_path):
    path = tmp_path / "run.csv"
    assert main(["simulate", "designs/lqr.toml", "--plant", "slip", "--theta0", "0.1", "--t-end", "1",
                 "--save-trajectory", str(path)]) == 0
    head = path.read_text().splitlines()[0].split(",")
    assert {"x", "x_dot", "x_meas", "x_dot_meas"} <= set(head)


# ----------------------------------------------------------------------------- Monte Carlo
def test_summary_ok_fraction_uses_wilson(tmp_path):
    from segctrl.robustness.metrics import summarize, wilson_interval
    from segctrl.robustness.store import ResultStore
    from segctrl.robustness.uncertainty import UncertaintySpec

    metrics = ("tipped", "max_abs_theta", "settling_time", "peak_thrust", "peak_beta", "time_saturated",
               "speed_error", "control_energy", "time_upright", "ok")
    store = ResultStore.create(tmp_path / "s.sqlite", meta={}, columns=["noise_seed"], metrics=metrics)
    n = 10
    cols = {m: np.zeros(n) for m in metrics}
    cols["ok"] = np.array([1] * 7 + [0] * 3)
    store.write_chunk("c", np.arange(n), {"noise_seed": np.arange(n)}, cols)
    s = summarize(store, "c", n, UncertaintySpec(), worst=0)
    assert s["ok"] == 7 and s["ok_fraction"] == 0.7 and s["ok_ci95"] == list(wilson_interval(7, 10))
    assert s["upright_fraction"] == 1.0
    old = ResultStore.create(tmp_path / "old.sqlite", meta={}, columns=["noise_seed"], metrics=metrics[:-1])
    assert summarize(old, "c", 0, UncertaintySpec(), worst=0)["ok_fraction"] is None


# ----------------------------------------------------------------------------- the report's ranking
def _row(label, *, ride_failed=(), tilt_failed=(), ok=1.0, ok_ci=(0.98, 1.0), up=1.0, n=200, theta=0.3,
         tracks=True, kind="lqr"):
    return {"key": label, "label": label, "type": kind, "ride_time_upright": 16.0, "ride_distance": 50.0,
            "tilt_time_upright": 16.0, "ride_tipped": "tipped" in ride_failed, "tilt_tipped": "tipped" in tilt_failed,
            "ride_ok": not ride_failed, "ride_failed": list(ride_failed), "tilt_ok": not tilt_failed,
            "tilt_failed": list(tilt_failed), "ride_max_speed": 5.6, "ride_speed_tracking_rms": 0.1,
            "upright_fraction": up, "upright_fraction_ci": [0.98, 1.0], "ok_fraction": ok,
            "ok_fraction_ci": list(ok_ci),
            "mc_samples": n, "max_theta0": theta, "max_push": 200.0, "tracks_speed": tracks,
            "capability": "follows a speed command" if tracks else "does not follow a speed command"}


def test_recommendation_ranks_by_the_verdict():
    from segctrl.report.sections.recommendation import _verdict

    rows = [_row("pid", ride_failed=["runaway", "speed_tracking"], ok=0.03, ok_ci=(0.01, 0.06), up=0.995,
                 tracks=False),
            _row("lqr", ride_failed=["speed_tracking"], theta=0.4, tracks=False),
            _row("mpc", ok_ci=(0.44, 1.0), n=3)]
    text = " ".join(_verdict(rows))
    assert "3 of 3 feedback controllers keep the rider upright" in text
    assert "1 of 3 pass the whole verdict on both" in text and "mpc." in text
    assert "pid balances but fails ride: runaway (the speed does not come back), speed_tracking" in text
    assert "does not follow" in text
    assert "Most robust on the Monte Carlo samples by the full verdict" in text
    most = text.split("Most robust")[1]
    assert most.split(",")[0].endswith("lqr") and "it fails the ride (speed_tracking" in most
    assert "also pass the ride and the tilt, the most robust is mpc" in most
    assert "The 95 % intervals of" not in text  # no open loop among the rows: nothing to compare
    # by the upright fraction the PID would win; by the ok fraction the LQR does
    rows[0]["upright_fraction_ci"], rows[1]["upright_fraction_ci"] = [0.99, 1.0], [0.5, 1.0]
    rows[1]["ok_fraction_ci"] = [0.3, 1.0]
    assert "by the full verdict (the lower end of the 95 % interval of the ok fraction): lqr" in " ".join(
        _verdict(rows[:2]))


def test_recovery_words_say_none_when_nothing_recovered():
    from segctrl.report.sections.recommendation import _bracket, recovers

    row = {**_row("pid"), "tilt_recovered": None, "push_recovered": None, "max_theta0": 0.0, "max_push": 0.0}
    assert recovers(row) == "recovers no tilt probed and no push probed"
    assert recovers(_row("lqr", theta=0.3921)) == "recovers tilts up to 0.392 rad and pushes up to 200 N for 0.2 s"
    assert _bracket(None, [0.0, 0.0], 4) == "none [0.0000]" and _bracket(0.39, [0.39, 0.4], 2) == "0.39 [0.40]"


def test_overspeed_on_the_ride_says_whether_the_push_caused_it():
    from segctrl.report.sections.recommendation import _verdict

    r = {**_row("lqi", ride_failed=["overspeed"]), "ride_max_speed": 6.54, "ride_max_speed_before_push": 5.58,
         "ride_push_time": 12.0}
    assert "max |x_dot| on the ride 6.54 m/s after the push at 12 s, 5.58 m/s before it" in " ".join(_verdict([r]))
    r["ride_max_speed_before_push"] = 6.54  # ran away before the push: nothing to add
    assert "before it" not in " ".join(_verdict([r]))


def test_overlap_sentence_names_the_compared_controller():
    from segctrl.report.sections.recommendation import _verdict

    ol = {**_row("open", tilt_failed=["tipped"], ride_failed=["tipped"], ok=0.0, ok_ci=(0.0, 0.04), up=0.0,
                 kind="open_loop"), "upright_fraction_ci": [0.0, 0.04]}
    text = " ".join(_verdict([ol, _row("lqr", ok_ci=(0.98, 1.0))]))
    assert "The 95 % intervals of lqr's ok fraction and the open loop's do not overlap" in text
    text = " ".join(_verdict([ol, _row("lqr", ok=0.02, ok_ci=(0.006, 0.07))]))
    assert "lqr's ok fraction and the open loop's overlap: more samples are needed" in text


def test_cli_speed_max_option(capsys):
    d, _ = _cli_json(capsys, "designs/lqi_speed.toml", "--speed-command", "3", "--t-end", "15", "--speed-max", "2.5")
    assert d["scenario"]["speed_max"] == 2.5 and d["runaway"] and not d["ok"]
    assert main(["simulate", "designs/lqr.toml", "--speed-max", "-1"]) != 0
    assert "speed_max" in capsys.readouterr().err
