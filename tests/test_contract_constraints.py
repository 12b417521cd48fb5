"""Contract: every declared setting's constraint is what each front end enforces.

The invalid values are generated from the declarations themselves (below the range, above
it, infinite where it must be finite, of the wrong type, NaN, not integral, not an option),
for every setting of every registered controller type (its ``CONSTRAINTS`` and the common
``dt``), every estimator type's settings, every sensor field, and every actuator limit; each
must be refused with a ParameterError naming the field, and the design file must refuse it
with the same message after its location.
"""

from __future__ import annotations

import math
from typing import Any

import pytest

from segctrl.controllers.common import COMMON_CONSTRAINTS
from segctrl.controllers.input_limits import LIMIT_CONSTRAINTS, InputLimits
from segctrl.controllers.registry import CONTROLLER_TYPES, controller_class
from segctrl.controllers.settings import COMMON_SETTINGS, parse_controller_table
from segctrl.design import DesignContext
from segctrl.errors import ControllerError, DesignError, ParameterError
from segctrl.estimation.registry import ESTIMATOR_TYPES, estimator_class, with_estimator
from segctrl.estimation.settings import parse_sensors_table
from segctrl.sensors.model import SENSOR_TABLES
from segctrl.simulate.scenario import SCENARIO_CONSTRAINTS, Scenario
from segctrl.simulate.scenario_table import parse_scenario_table
from segctrl.validation import Choice, Flag, Interval, SettingError, invalid_examples

#: What a type needs besides the setting under test to reach that setting's check.
BASE: dict[str, dict[str, Any]] = {
    "statespace": {"Dc": [[0.0, 0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0, 0.0]]},
}
#: Settings that are read only together with others (manual gains).
COMPANIONS: dict[tuple[str, str], dict[str, Any]] = {
    ("pid_beta", "kp"): {"kd": 0.1},
    ("pid_beta", "kd"): {"kp": 10.0},
    ("pid_beta", "ki"): {"kp": 10.0, "kd": 0.1},
    ("pid_cascade", "inner_kp"): {"inner_kd": 10.0},
    ("pid_cascade", "inner_kd"): {"inner_kp": 500.0},
    ("pid_cascade", "outer_kp"): {"outer_ki": 0.01},
    ("pid_cascade", "outer_ki"): {"outer_kp": 0.05},
}
#: String settings that are paths or Python objects, not choices.
FREE_TEXT = {("statespace", "file"), ("statespace", "system"), ("refloat", "config")}


def _declared(kind: str) -> dict[str, Any]:
    return {**COMMON_CONSTRAINTS, **controller_class(kind).CONSTRAINTS}


def _setting_cases() -> list[Any]:
    cases = []
    for kind in CONTROLLER_TYPES:
        for name, constraint in _declared(kind).items():
            for what, bad in invalid_examples(constraint):
                cases.append(pytest.param(kind, name, constraint, bad, id=f"{kind}-{name}-{what}"))
    return cases


def _limit_cases() -> list[Any]:
    return [pytest.param(name, bad, id=f"{name}-{what}")
            for name, constraint in LIMIT_CONSTRAINTS.items() for what, bad in invalid_examples(constraint)]


def _ctx() -> DesignContext:
    return DesignContext("t.toml", "controller")


@pytest.mark.parametrize("kind", list(CONTROLLER_TYPES))
def test_every_scalar_setting_is_declared(kind):
    """A number, a bool or a choice in the design schema has its constraint declared."""
    cls = controller_class(kind)
    declared = _declared(kind)
    schema = {**COMMON_SETTINGS, **getattr(cls, "SETTINGS", {})}
    for name, (setting_kind, _) in schema.items():
        if setting_kind in ("number", "bool") or (setting_kind == "str" and (kind, name) not in FREE_TEXT):
            assert name in declared, f"{kind}: setting {name!r} ({setting_kind}) has no declared constraint"
            expected = {"number": Interval, "bool": Flag, "str": Choice}[setting_kind]
            assert isinstance(declared[name], expected), (kind, name, declared[name])


@pytest.mark.parametrize(("kind", "name", "constraint", "bad"), _setting_cases())
def test_invalid_setting_is_refused_in_python_and_in_the_design_file(kind, name, constraint, bad):
    cls = controller_class(kind)
    expected = constraint.message(name, bad)
    kw = {**BASE.get(kind, {}), **COMPANIONS.get((kind, name), {}), name: bad}
    with pytest.raises(ParameterError) as python:
        cls(None, **kw)
    assert isinstance(python.value, ControllerError)
    assert str(python.value) == expected
    if name in {**COMMON_SETTINGS, **getattr(cls, "SETTINGS", {})} or kind.startswith("mpc"):
        with pytest.raises(DesignError) as design:
            parse_controller_table({"type": kind, name: bad}, _ctx())
        assert str(design.value) == f"t.toml: [controller]: {expected}"


def test_the_generated_values_cover_each_side():
    kinds = {what for c in LIMIT_CONSTRAINTS.values() for what, _ in invalid_examples(c)}
    assert {"below", "wrong type", "NaN", "infinite"} <= kinds
    assert [w for w, _ in invalid_examples(Interval(0, 1))] == ["below", "above", "infinite", "wrong type", "NaN"]
    assert "not integral" in dict(invalid_examples(Interval(1, math.inf, integer=True)))


# ------------------------------------------------------------------------------- actuator limits
@pytest.mark.parametrize(("name", "bad"), _limit_cases())
def test_a_bad_limit_is_refused_everywhere_with_one_message(name, bad):
    """InputLimits, every controller's ``limits=``, the design's ``[controller.limits]``, a
    scenario's override and the ``[scenario]`` table: one rule, one message."""
    expected = LIMIT_CONSTRAINTS[name].message(f"limits.{name}", bad)
    with pytest.raises(SettingError) as direct:
        InputLimits(**{name: bad})
    assert str(direct.value) == expected
    for kind in CONTROLLER_TYPES:
        with pytest.raises(ParameterError) as ctrl:
            controller_class(kind)(None, **BASE.get(kind, {}), limits={name: bad})
        assert str(ctrl.value) == expected, kind
        with pytest.raises(DesignError) as design:
            parse_controller_table({"type": kind, "limits": {name: bad}}, _ctx())
        assert str(design.value) == f"t.toml: [controller]: {expected}", kind
    with pytest.raises(ParameterError) as scenario:
        Scenario(limits={name: bad})
    assert str(scenario.value) == expected
    with pytest.raises(DesignError) as table:
        parse_scenario_table({name: bad}, DesignContext("t.toml", "scenario"))
    assert str(table.value) == f"t.toml: [scenario]: {expected}"


def test_inf_thrust_is_refused_by_every_controller_alike():
    """The one rule on inf: a magnitude bound must be finite, a rate limit may be inf (none)."""
    messages = set()
    for kind in CONTROLLER_TYPES:
        with pytest.raises(ParameterError) as exc:
            controller_class(kind)(None, **BASE.get(kind, {}), limits={"thrust_max": math.inf})
        messages.add(str(exc.value))
    assert messages == {"limits.thrust_max = inf N: must be finite and > 0 N"}
    lim = InputLimits(thrust_rate_max=math.inf, beta_rate_max=math.inf)
    assert math.isinf(lim.thrust_rate_max)
    assert Scenario(limits={"thrust_rate_max": math.inf}).limits == {"thrust_rate_max": math.inf}


def test_unknown_limit_is_named_with_a_suggestion():
    with pytest.raises(SettingError, match=r"unknown limit 'thrust_mx' \(did you mean 'thrust_max'\?\)"):
        InputLimits.from_mapping({"thrust_mx": 300.0})
    with pytest.raises(ParameterError, match="unknown limit 'thrust_mx'"):
        Scenario(limits={"thrust_mx": 300.0})


# ------------------------------------------------------------------------------- scenario fields
@pytest.mark.parametrize(("name", "bad"), [
    pytest.param(name, bad, id=f"{name}-{what}")
    for name, c in SCENARIO_CONSTRAINTS.items() for what, bad in invalid_examples(c)])
def test_a_bad_scenario_field_is_refused_with_one_message(name, bad):
    expected = SCENARIO_CONSTRAINTS[name].message(name, bad)
    with pytest.raises(ParameterError) as python:
        Scenario(**{name: bad})
    assert str(python.value) == expected
    with pytest.raises(DesignError) as table:
        parse_scenario_table({name: bad}, DesignContext("t.toml", "scenario"))
    assert str(table.value) == f"t.toml: [scenario]: {expected}"


def test_an_integer_setting_keeps_every_bit():
    """A 64-bit noise seed is an integer setting: checked, it is the same integer (not a float's)."""
    seed = 2**62 + 3
    assert Scenario(noise_seed=seed).noise_seed == seed
    assert Interval(0, math.inf, integer=True).check("noise_seed", seed) == seed


# ------------------------------------------------------------------------------- estimators and sensors
def _estimator_cases() -> list[Any]:
    return [pytest.param(kind, name, bad, id=f"{kind}-{name}-{what}")
            for kind in ESTIMATOR_TYPES if kind != "none"
            for name, c in estimator_class(kind).CONSTRAINTS.items() for what, bad in invalid_examples(c)]


@pytest.mark.parametrize("kind", [k for k in ESTIMATOR_TYPES if k != "none"])
def test_every_scalar_estimator_setting_is_declared(kind):
    cls = estimator_class(kind)
    for name, (setting_kind, _) in cls.SETTINGS.items():
        if setting_kind in ("number", "bool", "str"):
            expected = {"number": Interval, "bool": Flag, "str": Choice}[setting_kind]
            assert isinstance(cls.CONSTRAINTS.get(name), expected), (kind, name)


@pytest.mark.parametrize(("kind", "name", "bad"), _estimator_cases())
def test_a_bad_estimator_setting_is_refused_with_its_declared_message(kind, name, bad):
    cls = estimator_class(kind)
    expected = cls.CONSTRAINTS[name].message(name, bad)
    with pytest.raises(ParameterError) as python:
        cls(None, **{name: bad})
    assert isinstance(python.value, ControllerError) and str(python.value) == expected
    with pytest.raises(ControllerError) as design:
        with_estimator(controller_class("lqr")(None), kind, settings={name: bad})
    assert str(design.value).endswith(expected)


@pytest.mark.parametrize(("table", "name", "bad"), [
    pytest.param(table, name, bad, id=f"{table}-{name}-{what}")
    for table, cls in SENSOR_TABLES.items() for name, c in cls.CONSTRAINTS.items()
    for what, bad in invalid_examples(c)])
def test_a_bad_sensor_field_is_refused_with_its_declared_message(table, name, bad):
    cls = SENSOR_TABLES[table]
    expected = cls.CONSTRAINTS[name].message(f"{cls.__name__.lower()}.{name}", bad)
    with pytest.raises(ParameterError) as python:
        cls(**{name: bad})
    assert str(python.value) == expected
    with pytest.raises(DesignError) as design:
        parse_sensors_table({table: {name: bad}}, DesignContext("t.toml", "sensors"))
    assert str(design.value).startswith("t.toml: [sensors]") and str(design.value).endswith(expected)
