"""SlipParams / BatchSlipParams validation, the [plant] design table and --set routing."""

from __future__ import annotations

import math

import numpy as np
import pytest

from segctrl.design import parse_design
from segctrl.errors import DesignError, ParameterError
from segctrl.plant.registry import PlantSpec, apply_assignments, make_plant, plant_factory, plant_spec
from segctrl.plant.slip import SlipPlant
from segctrl.plant.slip_params import BatchSlipParams, SlipParams


def test_defaults_and_names():
    q = SlipParams()
    assert q.rolling_resistance == 0.01  # the report's section 3.6 value
    assert q.names()[:6] == ("friction_static", "friction_kinetic", "rolling_resistance",
                             "motor_stall_torque", "motor_no_load_speed", "slope")
    # stall torque = the engine's 400 N thrust limit at R = 0.127 m
    assert q.motor_stall_torque == pytest.approx(400 * 0.127)
    # top speed near 20 km/h: where the torque-speed line meets rolling resistance
    n_force = (35 + 51.5) * 9.81
    omega_top = q.motor_no_load_speed * (1 - q.rolling_resistance * n_force * 0.127 / q.motor_stall_torque)
    assert 19.0 < omega_top * 0.127 * 3.6 < 21.0


@pytest.mark.parametrize("changes, field", [
    ({"friction_kinetic": 1.2}, "friction_kinetic"),          # above static
    ({"friction_static": 0.0, "friction_kinetic": 0.0}, "friction_static"),
    ({"friction_static": 2.0}, "friction_static"),
    ({"rolling_resistance": -0.1}, "rolling_resistance"),
    ({"motor_stall_torque": 0.0}, "motor_stall_torque"),
    ({"motor_no_load_speed": float("nan")}, "motor_no_load_speed"),
    ({"slope": 1.0}, "slope"),
    ({"regularization_speed": 0.0}, "regularization_speed"),
    ({"stribeck_speed": float("inf")}, "stribeck_speed"),
    ({"rolling_resistance": "0.01"}, "rolling_resistance"),
])
def test_bad_values_name_the_field(changes, field):
    with pytest.raises(ParameterError, match=field):
        SlipParams().replace(**changes)


def test_unknown_name_suggests():
    with pytest.raises(ParameterError, match="did you mean 'friction_kinetic'"):
        SlipParams().replace(friction_kinetc=0.1)


def test_infinite_motor_limits_allowed():
    q = SlipParams(motor_stall_torque=math.inf, motor_no_load_speed=math.inf)
    assert not q.motor_limited


def test_batch_params_stack_and_validate():
    b = BatchSlipParams.broadcast(SlipParams(), friction_kinetic=np.array([0.05, 0.1]),
                                  friction_static=np.array([0.06, 0.12]))
    assert len(b) == 2 and b[1].friction_static == 0.12
    with pytest.raises(ParameterError, match="friction_kinetic"):
        BatchSlipParams.broadcast(SlipParams(), friction_kinetic=np.array([0.05, 1.1]))
    s = BatchSlipParams.stack([SlipParams(), SlipParams(slope=0.1)])
    assert np.allclose(s.slope, [0.0, 0.1])


def test_plant_table_in_design_file():
    d = parse_design('[plant]\ntype = "slip"\nfriction_kinetic = 0.05\nfriction_static = 0.0625\n'
                     'motor_stall_torque = "inf"\n', source="t.toml")
    spec = plant_spec(d)
    assert spec.type == "slip" and spec.params.friction_kinetic == 0.05
    assert math.isinf(spec.params.motor_stall_torque)
    assert isinstance(make_plant(spec.type, d.params, spec.params), SlipPlant)


@pytest.mark.parametrize("text, match", [
    ('[plant]\ntype = "slippy"\n', "type"),
    ('[plant]\nfriction = 0.1\n', "did you mean"),
    ('[plant]\nfriction_kinetic = 2.0\n', "friction_kinetic"),
    ('[plant]\nrolling_resistance = "a lot"\n', "rolling_resistance"),
])
def test_plant_table_errors(text, match):
    with pytest.raises(DesignError, match=match):
        parse_design(text, source="t.toml")


def test_set_routes_slip_and_transporter_names():
    d = parse_design("", source="t.toml")
    d2 = apply_assignments(d, {"rider_mass": 80.0, "friction_kinetic": 0.05, "friction_static": 0.06})
    assert d2.params.rider_mass == 80.0
    assert plant_spec(d2).params_for("slip").friction_kinetic == 0.05 and plant_spec(d2).type == "ideal"
    with pytest.raises(ParameterError, match="did you mean 'rolling_resistance'"):
        apply_assignments(d, {"rolling_resistence": 0.0})


def test_make_plant_and_factory(params):
    with pytest.raises(ParameterError, match="plant"):
        make_plant("bouncy")
    assert make_plant("ideal", params, SlipParams(slope=0.05)).slope == 0.05
    assert make_plant("slip", params, SlipParams(), slope=0.02).slope == 0.02
    f = plant_factory("slip", SlipParams(slope=0.03))
    assert f(params, np.zeros(3)).slope == 0.03        # no scenario slope: the plant's own
    assert np.allclose(f(params, np.array([0.0, 0.1])).slope, [0.0, 0.1])
    assert PlantSpec("slip").to_dict()["type"] == "slip"


@pytest.mark.parametrize("batch, item", [("BatchParams", "TransporterParams"), ("BatchSlipParams", "SlipParams")])
def test_both_batch_classes_check_names_and_stack_the_same_way(batch, item):
    import segctrl.params as params_mod
    import segctrl.plant.slip_params as slip_mod

    mod = params_mod if batch == "BatchParams" else slip_mod
    B, P = getattr(mod, batch), getattr(mod, item)
    first = P.names()[0]
    values = P().to_dict()
    stacked = B.stack([P(), P(**{first: values[first] * 1.2})])
    assert len(stacked) == 2 and stacked[1] == P(**{first: values[first] * 1.2})
    with pytest.raises(ParameterError, match=rf"{batch}: missing fields \['{first}'\]"):
        B(**{k: v for k, v in values.items() if k != first})
    with pytest.raises(ParameterError, match=rf"unknown {P._kind} '{first}x' \(did you mean '{first}'\?\)"):
        B(**values, **{first + "x": 1.0})
    with pytest.raises(ParameterError, match=first):  # each row checked against the field's range
        B(**{**values, first: [values[first], -1.0]})
