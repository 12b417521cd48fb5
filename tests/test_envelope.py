"""The operating envelope: its physics (the thrust balance) and its numbers on the nonlinear plant."""

from __future__ import annotations

import math

import numpy as np
import pytest

from segctrl.controllers.registry import controller_from_design
from segctrl.design import load_design
from segctrl.envelope import (
    REFERENCE_PUSH,
    EnvelopeGrid,
    available_thrust,
    envelope,
    needed_thrust,
    nosedive_speed,
)
from segctrl.errors import ParameterError, SegctrlError
from segctrl.params import TransporterParams
from segctrl.plant.registry import PlantSpec, plant_factory
from segctrl.plant.slip_params import SlipParams
from segctrl.recovery import RecoveryCriterion
from segctrl.simulate.closedloop import simulate_batch

MASSES = (51.5, 81.5, 111.5)
SLOPES = (-10.0, 0.0, 5.0, 10.0)


@pytest.fixture(scope="module")
def lqi():
    d = load_design("designs/lqi_speed.toml")
    return d, controller_from_design(d)


@pytest.fixture(scope="module")
def balance(lqi):
    d, c = lqi
    return envelope(c, d.params, EnvelopeGrid((0.0, 10.0, 20.0, 30.0), SLOPES, MASSES), push=False)


def test_thrust_balance_closed_form():
    p, q = TransporterParams(), SlipParams()
    v = nosedive_speed(p, q, 0.0, 400.0)
    # at the nosedive speed the motor gives exactly what steady riding needs
    assert float(available_thrust(p, q, v, 400.0)) == pytest.approx(float(needed_thrust(p, q, v, 0.0)), rel=1e-9)
    # report's transporter on the flat: the motor runs out near 20 km/h
    assert 19.0 < 3.6 * v < 21.0
    assert nosedive_speed(p, q, math.atan(0.9), 400.0) == 0.0  # a 90 % climb: out of thrust standing still
    assert nosedive_speed(p, q.replace(motor_stall_torque=math.inf), 0.0, 400.0) == math.inf
    # battery sag lowers the no-load speed, and the nosedive speed with it
    assert nosedive_speed(p, q, 0.0, 400.0, sag=0.2) < v


def test_nosedive_physics(balance):
    nose = balance.nosedive_speed_kmh  # [slope][mass]
    flat, up5, up10 = nose[1], nose[2], nose[3]
    for row in (flat, up5, up10):  # flat and uphill: a heavier rider nosedives sooner
        assert np.all(np.diff(row) < 0)
    # downhill: gravity helps the motor hold the base back: a heavier rider nosedives later
    assert np.all(np.diff(nose[0]) > 0)
    assert np.all(np.diff(balance.headroom_N[0, :, 1]) > 0)
    # both fall as the road climbs
    assert np.all(np.diff(nose, axis=0) < 0)
    assert np.all(np.diff(balance.headroom_N[:, 1, 2]) < 0)
    d = balance.to_dict()
    assert d["nosedive_speed_kmh"][0][2] == pytest.approx(nose[0, 2])
    assert set(d["grid"]) == {"speed_kmh", "slope_percent", "rider_mass_kg"}


def test_downhill_heavier_rider_nosedives_later():
    p, q = TransporterParams(), SlipParams()
    a = math.atan(-0.05)
    light, heavy = (nosedive_speed(p.replace(rider_mass=m), q, a, 400.0) for m in (51.5, 111.5))
    assert heavy > light > 0


def test_refuses_position_holding_design():
    d = load_design("designs/lqr.toml")
    with pytest.raises(ParameterError, match="cannot ride at speed"):
        envelope(controller_from_design(d), d.params, push=False)


@pytest.mark.parametrize("grid", [dict(speed_kmh=()), dict(speed_kmh=(-1.0, 2.0)), dict(slope_percent=(120.0,)),
                                  dict(speed_kmh=(4.0, 2.0)), dict(rider_mass_kg=(0.0,))])
def test_bad_grid(grid):
    with pytest.raises(ParameterError):
        EnvelopeGrid(**grid)


def test_bad_sag(lqi):
    d, c = lqi
    with pytest.raises(ParameterError, match="battery_sag"):
        envelope(c, d.params, EnvelopeGrid((0.0,), (0.0,), (81.5,)), sag=1.0, push=False)


@pytest.fixture(scope="module")
def small(lqi):
    d, c = lqi
    return envelope(c, d.params, EnvelopeGrid((0.0, 12.0, 24.0), (0.0, 10.0), (81.5,)), push_steps=3, rounds=0)


def test_push_search_at_speed(small):
    push = small.max_push_N[:, 0, :]  # [slope][speed]
    assert push[0, 0] > push[0, 1]  # less push recovered at speed than standing
    assert small.runs > 0 and small.seconds > 0
    lim = small.speed_limit_kmh[:, 0]
    assert np.all(np.isfinite(lim)) and lim[1] < lim[0]  # uphill the speed limit is lower


def _ride(d, c, speeds, slopes, pushes, mass):
    f = plant_factory("slip", PlantSpec("slip"))
    crit = RecoveryCriterion(push_time=2.0)
    scen = [crit.scenario("push", fp, speed=v, slope=a) for v, a, fp in zip(speeds, slopes, pushes, strict=True)]
    return simulate_batch(c, d.params.replace(rider_mass=mass), scen, keep_trajectories=True, plant_factory=f)


def test_nonlinear_nosedive_and_speed_limit(lqi, small):
    """10 % above the nosedive speed a ride holding it tips forward; 10 % below the speed limit
    the reference push is recovered (one batch on the slip plant)."""
    d, c = lqi
    slopes = [math.atan(s / 100) for s in small.grid.slope_percent]
    nose = small.nosedive_speed_kmh[:, 0] / 3.6
    lim = small.speed_limit_kmh[:, 0] / 3.6
    b = _ride(d, c, [*(1.1 * nose), *(0.9 * lim)], [*slopes, *slopes], [0.0, 0.0, REFERENCE_PUSH, REFERENCE_PUSH],
              81.5)
    tipped = np.asarray(b.metrics["tipped"], dtype=bool)
    assert tipped[:2].all()
    assert b.states is not None
    for i in range(2):  # forward: the last pitch before the tip is positive
        th = b.states[i, :, 2]
        assert th[np.isfinite(th)][-1] > 0
    crit = RecoveryCriterion(push_time=2.0, speed_max=float(lim.max()) + RecoveryCriterion().speed_max)
    ok, _ = crit.judge("push", b.t, b.states[2:], tipped[2:])
    assert ok.all()


# ----------------------------------------------------------------------------- the drive in motor terms
def test_motor_terms_conversions():
    from segctrl.plant.motor import motor_envelope, thrust_limit

    assert thrust_limit(30.0, 0.0825) == pytest.approx(363.6, abs=0.05)  # 2 x 15 N m hub motors
    m = motor_envelope({"wheel_torque_max": 30.0, "torque_constant": 1.2, "phase_current_max": 20.0,
                        "battery_voltage": 36.0, "battery_sag": 0.1})
    # min(30, 1.2 x 20) N m; two motors of k_e = 0.6 V s/rad each: 36 V x 0.9 / 0.6 = 54 rad/s
    assert m == pytest.approx({"motor_stall_torque": 24.0, "motor_no_load_speed": 54.0})
    one = motor_envelope({"torque_constant": 1.2, "battery_voltage": 36.0, "motor_count": 1})
    assert one == pytest.approx({"motor_no_load_speed": 30.0})  # one motor of k_e = 1.2 V s/rad
    assert motor_envelope({"no_load_speed": 40.0, "battery_sag": 0.25}) == {"motor_no_load_speed": 30.0}
    with pytest.raises(ParameterError, match="needs torque_constant"):
        motor_envelope({"phase_current_max": 20.0})
    with pytest.raises(ParameterError, match="battery_sag"):
        motor_envelope({"battery_sag": 1.0})


def test_motor_terms_in_plant_table():
    from segctrl.design import parse_design

    text = ('name = "hb"\n[controller]\ntype = "lqi"\ninputs = "F_T"\n[plant]\ntype = "slip"\n'
            'wheel_torque_max = 30.0\ntorque_constant = 1.2\nbattery_voltage = 36.0\n')
    d = parse_design(text)
    from segctrl.plant.registry import plant_spec

    spec = plant_spec(d)
    q = spec.params
    assert (q.motor_stall_torque, q.motor_no_load_speed) == pytest.approx((30.0, 60.0))
    assert spec.to_dict()["drive"] == {"wheel_torque_max": 30.0, "torque_constant": 1.2, "battery_voltage": 36.0}
    with pytest.raises(SegctrlError, match="motor_stall_torque"):
        parse_design(text + "motor_stall_torque = 40.0\n")
    with pytest.raises(SegctrlError, match="wheel_torque_max"):
        parse_design(text.replace("30.0", "-1.0", 1))
