"""The recommendation ranks within one actuator set: thrust alone (the transporter as built) first,
what a lean actuator adds as its own finding; a tilt the rider stays upright through but that the
recovery search does not recover is explained where it is stated. Synthetic rows: no report build."""

from __future__ import annotations

from segctrl.report.sections.recommendation import _verdict, actuator_set


def _row(label, inputs, *, ok=1.0, ok_ci=(0.98, 1.0), ride_failed=(), tilt=0.4, kind="lqr"):
    return {"key": label, "label": f"{label} [{'+'.join(inputs) or 'none'}]", "type": kind, "inputs": list(inputs),
            "ride_time_upright": 16.0, "ride_distance": 50.0, "tilt_time_upright": 16.0,
            "ride_tipped": False, "tilt_tipped": False, "ride_ok": not ride_failed, "ride_failed": list(ride_failed),
            "tilt_ok": True, "tilt_failed": [], "ride_max_speed": 5.6, "ride_speed_tracking_rms": 0.1,
            "upright_fraction": 1.0, "upright_fraction_ci": [0.98, 1.0], "ok_fraction": ok,
            "ok_fraction_ci": list(ok_ci), "mc_samples": 1000, "max_theta0": tilt or 0.0, "max_push": 200.0,
            "tilt_recovered": tilt, "push_recovered": 200.0, "tracks_speed": True,
            "capability": "follows a speed command"}


ROWS = [_row("LQR", ["F_T"], ok=0.90, ok_ci=(0.88, 0.92)),
        _row("linear MPC on F_T", ["F_T"], ok=0.95, ok_ci=(0.93, 0.96)),
        _row("linear MPC", ["F_T", "beta"], ok=0.999, ok_ci=(0.994, 1.0)),
        _row("PID on beta", ["beta"], ok=0.01, ok_ci=(0.0, 0.02), ride_failed=["runaway"], tilt=None,
             kind="pid_beta")]


def test_the_ranking_is_within_the_actuator_set():
    assert [actuator_set(r) for r in ROWS] == ["thrust", "thrust", "lean", "lean"]
    text = _verdict(ROWS)
    thrust = next(t for t in text if "on thrust alone (F_T: the transporter as built)" in t)
    assert thrust.split("): ")[1].startswith("linear MPC on F_T [F_T], 95.0 % ok")
    lean = next(t for t in text if t.startswith("Most robust") and "with a lean actuator" in t)
    assert lean.split("): ")[1].startswith("linear MPC [F_T+beta], 99.9 % ok")
    gain = next(t for t in text if t.startswith("What a lean actuator would add"))
    assert "linear MPC [F_T+beta]" in gain and "linear MPC on F_T [F_T]" in gain and "+4.9 percentage points" in gain
    assert "do not overlap" in gain
    # the thrust ranking comes before the lean one: the vehicle as built first
    assert text.index(thrust) < text.index(lean) < text.index(gain)


def test_upright_through_the_tilt_but_no_tilt_recovered_is_explained_where_it_is_said():
    text = " ".join(_verdict(ROWS))
    sentence = next(t for t in _verdict(ROWS) if "keep the rider upright" in t)
    assert "4 of 4 feedback controllers keep the rider upright" in sentence
    assert "a runaway counts as a failure" in sentence
    assert "PID on beta [beta] recovers no tilt probed" in sentence and "although upright through this 0.2 rad" \
        in sentence
    assert "LQR [F_T] recovers" not in sentence  # recovers 0.4 rad: nothing to explain
    assert "What a lean actuator" in text


def test_rows_that_do_not_state_their_inputs_rank_together_as_before():
    rows = [{**r, "inputs": None} for r in ROWS]
    text = _verdict(rows)
    assert sum(t.startswith("Most robust") for t in text) == 1
    assert not any("What a lean actuator" in t for t in text)


def test_a_negative_phase_margin_of_a_stable_loop_is_explained():
    from segctrl.report.sections.controllers import negative_phase_margin_text

    m = {"phase_margin_deg": -10.58, "gain_crossover_rad_s": 21.3, "closed_loop_stable": True,
         "crossovers": {"gain": [{"omega": 2.0}, {"omega": 9.0}, {"omega": 21.3}]}}
    text = negative_phase_margin_text("LQG [F_T]", "F_T", m)
    assert "negative (-10.58 deg) and yet the loop is stable (3 gain crossovers)" in text
    assert "lead direction" in text and "not an unstable loop" in text


def test_the_spectral_radius_of_an_unstable_loop():
    """The row of an unstable loop shows its spectral radius (the margins' own), not margins."""
    import numpy as np

    from segctrl.analysis.margins import loop_margins

    # L(z) = k / (z - a): closed loop pole at a - k
    res = loop_margins((np.array([[0.5]]), np.array([[1.0]]), np.array([[1.64]]), np.array([[0.0]])),
                       discrete_dt=0.01)
    assert not res.closed_loop_stable and abs(res.spectral_radius - 1.14) < 1e-12
    assert res.judged_dict()["phase_margin_deg"] is None
