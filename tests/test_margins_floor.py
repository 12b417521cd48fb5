"""The loop that will be built, judged: the analysed delay in the loop on the sensors too, an
unstable loop reported without margins, the margin floor (MIL-F-9490D: 6 dB each way, 45 deg,
a delay margin of two samples beyond the analysed delay) with its warnings, and loop-transfer
recovery along the accelerometer's input path (a Kalman gain with correlated noise, checked
against independent computations)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
LQG = ROOT / "designs" / "lqg.toml"


def _old_lqg_text() -> str:
    """designs/lqg.toml as shipped before: the Kalman filter without recovery, force noise 20 N, lean 0.01 rad."""
    drop = ("recovery", "lean_noise", "force_noise", "#")
    lines = [ln for ln in LQG.read_text().splitlines() if not ln.startswith(drop)]
    return "\n".join(lines).replace('name = "lqg"', 'name = "lqg_old"') + "\nforce_noise = 20.0\nlean_noise = 0.01\n"


@pytest.fixture(scope="module")
def old_lqg(tmp_path_factory):
    from segctrl.design import load_design

    path = tmp_path_factory.mktemp("old") / "lqg_old.toml"
    path.write_text(_old_lqg_text())
    return path, load_design(str(path))


@pytest.fixture(scope="module")
def old_loop(old_lqg):
    from segctrl.estimation.settings import loop_from_design
    from segctrl.linearization import design_linear_model

    _, d = old_lqg
    return loop_from_design(d), design_linear_model(d), d.params


@pytest.fixture(scope="module")
def new_analysis():
    from segctrl.design import load_design
    from segctrl.design_analysis import analyze_design

    d = load_design(str(LQG))
    return analyze_design(d), analyze_design(d, delay=0.05)


def test_the_delay_enters_the_loop_on_the_sensors_and_its_delay_margin_shrinks_by_it(old_loop):
    """The old LQG: stable on its sensors with 21 ms of delay margin; 2 samples leave 1.4 ms, from 3
    samples on it is unstable (spectral radius 1.086; 1.160 at 5), and then it has no margins."""
    from segctrl.estimation.analysis import output_feedback

    loop, model, params = old_loop
    base = output_feedback(loop, model, params)
    two = output_feedback(loop, model, params, 0.02)
    m0, m2 = base["margins"]["F_T"], two["margins"]["F_T"]
    assert base["delay_s"] == 0.0 and two["delay_s"] == 0.02 and m2["delay_s"] == 0.02
    assert two["stable"] and m2["closed_loop_stable"] and not m2["unstable"]
    assert m0["delay_margin_s"] - m2["delay_margin_s"] == pytest.approx(0.02, abs=1e-9)
    assert len(two["closed_loop_poles"]) == len(base["closed_loop_poles"]) + 4  # u_{k-2}, u_{k-3} (2 inputs)
    for delay, radius in ((0.03, 1.0864), (0.05, 1.1600)):
        of = output_feedback(loop, model, params, delay)
        m = of["margins"]["F_T"]
        assert of["stable"] is False and of["spectral_radius"] == pytest.approx(radius, abs=5e-5)
        assert m["unstable"] is True and m["spectral_radius"] == pytest.approx(radius, abs=5e-5)
        assert m["gain_margin_db"] is None and m["phase_margin_deg"] is None and m["delay_margin_s"] is None
        assert m["disk_margin"]["alpha"] is None and m["crossovers"] == {"gain": [], "phase": []}


def test_design_reports_the_analysed_delay_in_every_loop(new_analysis):
    """margins.delay_s is the analysed delay (it read 0.0 under --delay 0.05); both loops lose
    exactly the delay from their delay margins."""
    plain, delayed = (a.to_json() for a in new_analysis)
    assert plain["margins"]["delay_s"] == 0.0
    assert delayed["margins"]["delay_s"] == 0.05 and delayed["margins"]["per_input"]["F_T"]["delay_s"] == 0.05
    assert delayed["output_feedback"]["delay_s"] == 0.05
    assert delayed["output_feedback"] != plain["output_feedback"]
    for get in (lambda r: r["margins"], lambda r: r["output_feedback"]["margins"]["F_T"]):
        assert get(plain)["delay_margin_s"] - get(delayed)["delay_margin_s"] == pytest.approx(0.05, abs=1e-9)


def test_an_unstable_state_feedback_loop_prints_no_margins(capsys):
    """--delay 0.12 on the dLQR (delay margin 0.115 s): unstable, so no margins, its spectral radius."""
    from segctrl.cli import main

    assert main(["design", str(ROOT / "designs" / "lqr.toml"), "--delay", "0.12", "--json"]) == 0
    captured = capsys.readouterr()
    m = json.loads(captured.out)["margins"]
    assert m["unstable"] is True and m["closed_loop_stable"] is False and m["spectral_radius"] > 1.0
    assert m["delay_margin_s"] is None and m["gain_margin_upper_db"] is None
    assert "warning: state feedback, plant input F_T: the loop is unstable (spectral radius" in captured.err
    assert main(["design", str(ROOT / "designs" / "lqr.toml"), "--delay", "0.12"]) == 0
    text = capsys.readouterr().out
    assert "margins at plant input F_T: none, the loop is UNSTABLE (spectral radius 1.0" in text
    assert "delay 0." not in text


def test_a_design_below_the_floor_warns_naming_the_margin_and_the_shortfall(old_lqg, capsys):
    from segctrl.cli import main

    path, _ = old_lqg
    assert main(["design", str(path)]) == 0
    err = capsys.readouterr().err.splitlines()
    assert err and all(line.startswith("warning: output feedback on the sensors, plant input F_T: ") for line in err)
    # every crossover counts: three gain crossovers (32.0, -10.6, 33.4 deg), two phase crossovers
    assert sum("phase margin" in line for line in err) == 3
    assert any("phase margin -10.58 deg at 3.545 rad/s, 55.58 deg short of 45 deg" in line for line in err)
    assert any("gain margin -1.81 dB" in line and "4.19 dB short of +-6 dB" in line for line in err)
    assert any("gain margin +2.69 dB" in line and "3.31 dB short of +-6 dB" in line for line in err)
    assert main(["design", str(path), "--json"]) == 0
    out = capsys.readouterr()
    rep = json.loads(out.out)
    assert [f"warning: {w}" for w in rep["warnings"]] == out.err.splitlines() == err
    assert rep["margin_floor"]["judged_loop"] == "output feedback on the sensors"
    assert "MIL-F-9490D" in rep["margin_floor"]["source"]


def test_the_shipped_lqg_meets_the_floor_on_its_sensors(new_analysis):
    """All three sensors kept; recovery along the whole input path gives it the LQR's margins back."""
    a, _ = new_analysis
    rep = a.to_json()
    assert rep["warnings"] == [] and a.judged_loop == "output feedback on the sensors"
    m = rep["output_feedback"]["margins"]["F_T"]
    assert rep["output_feedback"]["stable"] and not m["unstable"]
    assert all(c["gain"] <= 10 ** (-6 / 20) or c["gain"] >= 10 ** (6 / 20) for c in m["crossovers"]["phase"])
    assert all(c["phase_margin_deg"] >= 45.0 for c in m["crossovers"]["gain"])
    assert m["delay_margin_s"] >= 0.02
    assert m["gain_margin_lower_db"] == pytest.approx(-7.67, abs=0.01)
    assert m["phase_margin_deg"] == pytest.approx(58.84, abs=0.01)


def test_the_floor_is_set_per_design_with_its_constraints(tmp_path, capsys):
    from segctrl.cli import main

    text = (ROOT / "designs" / "lqr.toml").read_text()
    f = tmp_path / "strict.toml"
    f.write_text(text + "\n[analysis]\nphase_margin_deg = 65.0\ndelay_margin_samples = 12\n")
    assert main(["design", str(f), "--json"]) == 0
    out = capsys.readouterr()
    rep = json.loads(out.out)
    assert rep["margin_floor"]["phase_margin_deg"] == 65.0 and rep["margin_floor"]["gain_margin_db"] == 6.0
    assert str(f) in rep["margin_floor"]["source"]
    assert [w.split(": ", 1)[1].split(",")[0] for w in rep["warnings"]] == ["phase margin 60.88 deg at 9.22 rad/s",
                                                                             "delay margin 115.2 ms"]
    assert "4.12 deg short of 65 deg" in rep["warnings"][0] and "4.8 ms short of 12 samples" in rep["warnings"][1]
    assert rep["margin_floor"]["judged_loop"] == "state feedback"
    bad = tmp_path / "bad.toml"
    bad.write_text(text + "\n[analysis]\nphase_margin_deg = 120.0\n")
    assert main(["design", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "phase_margin_deg" in err and "120" in err and "90" in err


# ----------------------------------------------------------------- the Kalman gain with correlated noise
def _random_system(seed: int = 3):
    rng = np.random.default_rng(seed)
    n, q, p = 5, 4, 3
    A = 0.5 * rng.normal(size=(n, n))
    G, C, H = rng.normal(size=(n, q)), rng.normal(size=(p, n)), rng.normal(size=(p, q))
    QN, RN = np.diag(rng.uniform(0.5, 2.0, q)), np.diag(rng.uniform(0.5, 2.0, p))
    return A, G, C, H, QN, RN, 0.2 * rng.normal(size=(q, p))


def _control_dlqe(A, Q, C, RN):
    import control

    return control.dlqe(A, np.eye(A.shape[0]), C, 0.5 * (Q + Q.T), RN)


def test_dlqe_with_cross_covariance_against_python_control_on_decorrelated_noise():
    """python-control 0.10.2's dlqe refuses NN; decorrelated (w' = w - NN RN^-1 v, the state
    equation then reads y), its plain dlqe gives the same predictor gain and covariance."""
    from segctrl.estimation.kalman import dlqe

    A, G, C, _, QN, RN, NN = _random_system()
    L, P, E = dlqe(A, G, C, QN, RN, NN)
    J = G @ NN @ np.linalg.inv(RN)
    Lc, Pc, _ = _control_dlqe(A - J @ C, G @ (QN - NN @ np.linalg.inv(RN) @ NN.T) @ G.T, C, RN)
    np.testing.assert_allclose(P, Pc, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(L, Lc + J, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(np.sort_complex(E), np.sort_complex(np.linalg.eigvals(A - L @ C)), atol=1e-12)


def test_input_path_filter_against_the_augmented_state():
    """Noise reaching the next reading (y_k = C x_k + H w_{k-1} + v_k) as a state: [x; w_{k-1}]."""
    from segctrl.estimation.kalman import input_path_filter

    A, G, C, H, QN, RN, _ = _random_system()
    n, q = G.shape
    Aa = np.zeros((n + q, n + q))
    Aa[:n, :n] = A
    Ga, Ca = np.vstack((G, np.eye(q))), np.hstack((C, H))
    _, Pa, _ = _control_dlqe(Aa, Ga @ QN @ Ga.T, Ca, RN)
    Ma = Pa @ Ca.T @ np.linalg.inv(Ca @ Pa @ Ca.T + RN)
    M, P, _ = input_path_filter(A, G, C, H, QN, RN)
    np.testing.assert_allclose(M, Ma[:n], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(P, Pa[:n, :n], rtol=1e-9, atol=1e-12)


def test_the_kalman_filters_recovery_reaches_the_accelerometer(new_analysis):
    """The shipped LQG's filter: its gain is the augmented-state Kalman gain of its own model, in which
    the recovery noise enters the state through B and the accelerometer through D."""
    from segctrl.design import load_design
    from segctrl.estimation.settings import loop_from_design

    est = loop_from_design(load_design(str(LQG))).estimator
    assert est.recovery == 30.0 and np.any(est.H_)
    assert est.channels_ == ("encoder", "gyro", "accel_t")
    np.testing.assert_array_equal(est.H_[:, 3], est.D_[:, 0])        # the accelerometer's F_T term
    np.testing.assert_array_equal(est.G_[:, 3], est.Gamma_[:, 0])     # the state's
    n, q = est.G_.shape
    Aa = np.zeros((n + q, n + q))
    Aa[:n, :n] = est.Phi_
    Ga, Ca = np.vstack((est.G_, np.eye(q))), np.hstack((est.C_, est.H_))
    _, Pa, _ = _control_dlqe(Aa, Ga @ est.QN_ @ Ga.T, Ca, est.RN_)
    Ma = Pa @ Ca.T @ np.linalg.inv(Ca @ Pa @ Ca.T + est.RN_)
    np.testing.assert_allclose(est.M_, Ma[:n], rtol=1e-7, atol=1e-12)
