"""Scenarios, the [scenario] design table, noise generator, the fast ideal right-hand side."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from segctrl.design import parse_design
from segctrl.errors import DesignError, ParameterError
from segctrl.params import TransporterParams
from segctrl.plant.ideal import ideal_rhs
from segctrl.simulate.kernel import IdealBatchRHS
from segctrl.simulate.noise import normal_noise
from segctrl.simulate.scenario import BatchScenario, Push, Scenario


def test_scenario_table_parses_every_key():
    d = parse_design("""
[scenario]
t_end = 30
theta0 = 0.1
x_dot0 = 0.5
speed_command = [[0, 0], [5, 3.0], [15, 5.5]]
pushes = [{force = 150, duration = 0.2, time = 10}, [-80, 0.1, 20]]
slope = 0.02
rider_lean = {times = [0, 5, 6], beta = [0, 0, 0.05]}
noise_std = [0.0, 0.01, 0.002, 0.01]
noise_seed = 3
delay_steps = 2
thrust_max = 300
thrust_rate_max = 4000
settle_band = 0.02
""", source="x.toml")
    sc = d.section("scenario")
    assert isinstance(sc, Scenario)
    assert sc.t_end == 30 and sc.theta0 == 0.1 and sc.x_dot0 == 0.5 and sc.slope == 0.02
    assert sc.pushes == (Push(150, 0.2, 10), Push(-80, 0.1, 20))
    assert sc.noise_std == (0.0, 0.01, 0.002, 0.01) and sc.noise_seed == 3 and sc.delay_steps == 2
    assert sc.limits == {"thrust_max": 300.0, "thrust_rate_max": 4000.0}
    assert sc.settle_band == 0.02
    bs = BatchScenario.from_scenario(sc)
    np.testing.assert_array_equal(bs.speed_on_grid(np.array([0.0, 4.99, 5.0, 14.0, 15.0, 29.0])),
                                  [[0.0, 0.0, 3.0, 3.0, 5.5, 5.5]])
    np.testing.assert_allclose(bs.lean_on_grid(np.array([0.0, 5.5, 6.0, 10.0])), [0.0, 0.025, 0.05, 0.05])


@pytest.mark.parametrize(("text", "match"), [
    ("t_end = -1", "t_end"),
    ("thetaa = 0.1", "did you mean 'theta0'"),
    ("theta0 = 2.0", "theta0"),
    ("pushes = [{force = 1, duration = -1, time = 0}]", "duration"),
    ("pushes = [{force = 1, time = 0}]", "lacks duration"),
    ("pushes = [{force = 1, duration = 1, time = 0, when = 2}]", "when"),
    ("noise_std = [1, 2]", "noise_std"),
    ("noise_std = [0, 0, -1, 0]", "noise_std"),
    ("delay_steps = 1.5", "delay_steps"),
    ("thrust_max = 0", "thrust_max"),
    ("speed_command = 'fast'", "speed_command"),
    ("rider_lean = {times = [0, 0], beta = [0, 1]}", "rider_lean"),
    ("slope = 1.0", "slope"),
])
def test_bad_scenario_table_names_the_key(text, match):
    with pytest.raises(DesignError, match=match) as exc:
        parse_design("[scenario]\n" + text, source="bad.toml")
    assert "bad.toml" in str(exc.value)


def test_scenario_validation_and_round_trips():
    with pytest.raises(ParameterError, match="t_end"):
        Scenario(t_end=0)
    with pytest.raises(ParameterError, match="unknown limit 'thrust_mx'"):
        Scenario(limits={"thrust_mx": 1})
    with pytest.raises(ParameterError, match="unknown scenario field"):
        Scenario().replace(theta=1)
    with pytest.raises(ParameterError, match="FORCE,DURATION,TIME"):
        Push.parse("1,2")
    assert Push.parse("100, 0.1, 2") == Push(100.0, 0.1, 2.0)
    sc = Scenario(theta0=0.1, pushes=[(10, 0.1, 1)], speed_command=[(2, 1.0)], noise_seed=4, delay_steps=1,
                  limits={"beta_max": 0.2})
    bs = BatchScenario.from_scenarios([sc, Scenario(theta0=-0.1)])
    back = bs.scenario(0)
    assert back.theta0 == 0.1 and back.pushes == sc.pushes and back.limits == {"beta_max": 0.2}
    assert bs.scenario(1).limits is None and bs.scenario(1).pushes == ()
    from segctrl.controllers.base import InputLimits

    lim = bs.limits_for(InputLimits())
    np.testing.assert_array_equal(lim[:, 1], [0.2, 0.35])
    assert sc.to_dict()["pushes"] == [{"force": 10.0, "duration": 0.1, "time": 1.0}]
    with pytest.raises(ParameterError, match="one duration"):
        BatchScenario.from_scenarios([Scenario(t_end=1), Scenario(t_end=2)])
    with pytest.raises(ParameterError, match="theta0"):
        BatchScenario(n=2, theta0=[0.1, 2.0])


def test_noise_depends_only_on_seed_sample_and_channel():
    one = normal_noise(np.array([42]), 17, np.ones((1, 4)))
    many = normal_noise(np.array([1, 42, 5]), 17, np.ones((3, 4)))
    np.testing.assert_array_equal(one[0], many[1])
    draws = np.concatenate([normal_noise(np.arange(500), k, np.ones((500, 4))) for k in range(40)])
    assert abs(draws.mean()) < 0.01 and abs(draws.std() - 1.0) < 0.01
    assert abs(np.corrcoef(draws[:, 0], draws[:, 1])[0, 1]) < 0.02
    # normality: fraction within one sigma
    assert abs(np.mean(np.abs(draws) < 1.0) - 0.6827) < 0.01


@settings(max_examples=60, deadline=None)
@given(th=st.floats(-1.5, 1.5), thd=st.floats(-5, 5), xd=st.floats(-10, 10), F=st.floats(-400, 400),
       beta=st.floats(-0.35, 0.35), push=st.floats(-300, 300), slope=st.floats(-0.5, 0.5),
       mu=st.floats(40, 120), lg=st.floats(0.6, 1.3))
def test_fast_ideal_rhs_equals_the_plant(th, thd, xd, F, beta, push, slope, mu, lg):
    p = TransporterParams(rider_mass=mu, com_height=lg)
    s = np.array([[0.3, xd, th, thd]])
    u = np.array([[F, beta]])
    fast = IdealBatchRHS(p, np.array([slope])).rhs(s, u, np.array([push]))
    ref = ideal_rhs(s, u, p, push, slope)
    np.testing.assert_allclose(fast, ref, rtol=1e-11, atol=1e-9)
