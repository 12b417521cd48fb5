"""The open-loop sensitivity law against the simulator, and the thrust tuner."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from segctrl.analysis.sensitivity import derive_law, sensitivity_check, sensitivity_law
from segctrl.analysis.tuning import tune_thrust
from segctrl.errors import ParameterError
from segctrl.simulate.openloop import simulate_open_loop

DFS = [s * 10.0**-k for k in range(1, 10) for s in (1, -1)]


def test_law_constants_hand_derived(params):
    law = derive_law(params, 0.1)
    assert law.equilibrium_thrust == pytest.approx(params.a1 * params.gravity * 0.1)
    assert law.lam == pytest.approx(3.49875, abs=1e-5)
    assert law.c["backward"] == pytest.approx(math.pi * params.a1 * params.gravity)
    assert law.swing["backward"] == pytest.approx(0.5 * math.pi * params.coupling / params.a1)
    t, _x = sensitivity_law(params, 0.1, 1e-3)
    assert t == pytest.approx(math.log(law.c["backward"] / 1e-3) / law.lam, rel=1e-6)  # arccosh ~ ln(2 .)
    assert "ln(c/|dF|)" in str(law)
    pred = sensitivity_law(params, 0.1, np.array([1e-3, -1e-3]))
    assert "tips backward" in str(pred) and "tips forward" in str(pred)
    assert pred.to_dict()["direction"] == ["backward", "forward"]


def test_law_vs_simulator_all_decades_both_signs(params):
    """|dF| = 1e-1 ... 1e-9 N, both signs, on the simulator's default tolerances."""
    rows = sensitivity_check(params, 0.1, DFS)
    for r in rows:
        assert r["direction_sim"] == r["direction_law"] == ("backward" if r["dF"] > 0 else "forward")
        # the time difference corresponds to a thrust error below 3e-10 N: the integrator's own
        # resolution at atol = 1e-12 rad (see the next test for the law itself)
        assert r["dF_equiv"] < 3e-10, r
        assert abs(r["dx"]) < 1e-2 and abs(r["dt"]) < 1e-3, r
    assert rows[0]["x_sim"] == pytest.approx(rows[0]["x_law"], abs=1e-8)


def test_law_is_exact_for_the_linear_model_with_tight_tolerances(params):
    rows = sensitivity_check(params, 0.1, [1e-1, -1e-1, 1e-3, -1e-3, 1e-5, -1e-5], atol=1e-20)
    for r in rows:
        assert r["dF_equiv"] < 1e-13 + 1e-10 * abs(r["dF"]), r  # float spacing of F_T (1.4e-14 N), rtol
        assert abs(r["dx"]) < 1e-8, r


def test_nonlinear_law_predicts_other_dF(params):
    rows = sensitivity_check(params, 0.1, [1e-2, -1e-2, 1e-3, -1e-3, 1e-7, -1e-7], model="nonlinear")
    for r in rows:
        assert r["direction_sim"] == r["direction_law"]
        # the simulator's effective thrust resolution (its integration error as a thrust error) is
        # far below the report's fifth decimal: at dF = 1e-7 N the tip time itself depends on the
        # 11th digit of F_T, so bound the error as a thrust, not as a time
        assert r["dF_equiv"] < 1e-9 + 1e-5 * abs(r["dF"]), r  # + the law's own second-order error
        if abs(r["dF"]) >= 1e-3:
            assert abs(r["dt"]) < 1e-4 and abs(r["dx"]) < 2e-3, r


@settings(max_examples=10, deadline=None)
@given(st.floats(0.02, 0.3), st.floats(-6, -1), st.sampled_from([1.0, -1.0]))
def test_law_holds_for_any_lean_and_error(beta, log_df, sign):
    dF = sign * 10.0**log_df
    pred = sensitivity_law(None, beta, dF)
    r = simulate_open_loop(thrust=pred.law.equilibrium_thrust + dF, beta=beta, model="linear", atol=1e-20,
                           t_end=float(pred.t_tip) + 5)
    assert r.tip.time == pytest.approx(float(pred.t_tip), abs=1e-7)
    assert r.tip.x == pytest.approx(float(pred.x_tip), abs=1e-6)


def test_tuner_report_task_linear(params):
    res = tune_thrust(params, 10.0, 0.1, "linear")
    assert res.tip_x == pytest.approx(10.0, abs=1e-8) and res.direction == "backward"
    # inverse of the exact closed form: the same thrust to the integrator's precision
    assert res.thrust == pytest.approx(res.law_thrust, abs=1e-11)
    # Table 2: 86.07374 N -> 9.98 m, 86.07373 N -> 10.00 m: the root lies between them
    assert 86.07372 < res.thrust < 86.07374
    pr = res.precision
    assert pr["dx_dF_m_per_N"] == pytest.approx(-1535, rel=0.01)
    assert pr["thrust_N"] < 1e-12 and pr["tip_x_m"] < 1e-8
    d = res.to_dict()
    assert {"thrust", "tip_x", "tip_time", "equilibrium_thrust", "precision"} <= set(d)
    # re-simulating with the simulator's default tolerances lands within its 1e-10 N resolution
    r = simulate_open_loop(params, thrust=res.thrust, beta=0.1, model="linear")
    assert r.tip.x == pytest.approx(10.0, abs=abs(pr["dx_dF_m_per_N"]) * 3e-10)


def test_tuner_nonlinear_forward_and_errors(params):
    res = tune_thrust(params, 10.0, 0.1, "nonlinear", side="forward")
    assert res.direction == "forward" and res.tip_x == pytest.approx(10.0, abs=1e-8)
    assert res.thrust < res.equilibrium_thrust == pytest.approx(params.a1 * params.gravity * math.tan(0.1))
    # the asymptotic nonlinear law (constants from |dF| = 1e-5 N runs) inverts to the same thrust
    assert res.dF == pytest.approx(res.law_thrust - res.equilibrium_thrust, rel=1e-4)  # O(dF) terms
    with pytest.raises(ParameterError, match="target_distance"):
        tune_thrust(params, -1.0, 0.1)
    with pytest.raises(ParameterError, match="beta"):
        tune_thrust(params, 10.0, 0.0)
    with pytest.raises(ParameterError, match="side"):
        tune_thrust(params, 10.0, 0.1, side="up")
    with pytest.raises(ParameterError, match="model"):
        sensitivity_law(params, 0.1, 1e-3, model="quadratic")
    with pytest.raises(ParameterError, match="non-zero"):
        sensitivity_law(params, 0.1, np.array([0.0]))
