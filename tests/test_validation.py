"""segctrl.validation: Interval and Choice accept exactly the allowed values and name the rest."""

import math

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from segctrl.errors import ControllerError, DesignError, ParameterError
from segctrl.validation import Choice, Interval, check_known, format_number

CLOSED = ("both", "left", "right", "neither")
bounds = st.floats(-1e6, 1e6, allow_nan=False)
names = st.from_regex(r"[a-z][a-z_]{0,12}", fullmatch=True)


@st.composite
def intervals(draw):
    lo = draw(st.one_of(bounds, st.just(-math.inf)))
    hi = draw(st.one_of(bounds, st.just(math.inf)))
    assume(lo <= hi)
    return Interval(lo, hi, closed=draw(st.sampled_from(CLOSED)), integer=draw(st.booleans()),
                    finite=draw(st.booleans()), unit=draw(st.sampled_from(["", "kg", "rad/s"])))


def expected_ok(iv: Interval, v: float) -> bool:
    """The definition, written independently of the implementation."""
    if math.isnan(v):
        return False
    if math.isinf(v):
        return not iv.finite and ((v > 0 and iv.high == math.inf) or (v < 0 and iv.low == -math.inf))
    if iv.integer and v != int(v):
        return False
    lo_ok = v > iv.low if iv.closed in ("right", "neither") else v >= iv.low
    hi_ok = v < iv.high if iv.closed in ("left", "neither") else v <= iv.high
    return lo_ok and hi_ok


values = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-10**7, 10**7),
                   st.floats(-1e6, 1e6).map(round))


@given(intervals(), st.data(), names)
def test_interval_accepts_exactly_the_values_in_range(iv, data, name):
    # values anywhere, and at and just beside the bounds, where open and closed differ
    edges = [b for b in (iv.low, iv.high) if math.isfinite(b)]
    near = [x for b in edges for x in (b, math.nextafter(b, -math.inf), math.nextafter(b, math.inf))]
    value = data.draw(st.one_of(values, st.sampled_from(near)) if near else values)
    ok = expected_ok(iv, float(value))
    assert iv.contains(value) is ok
    if ok:
        out = iv.check(name, value)
        assert out == float(value)
        assert isinstance(out, int if iv.integer and math.isfinite(value) else float)
    else:
        with pytest.raises(ParameterError) as info:
            iv.check(name, value)
        msg = str(info.value)
        # the message names the parameter and the value (as written), and the unit if any
        assert msg.startswith(f"{name} = {value!r}")
        if iv.unit:
            assert iv.unit in msg


@given(intervals(), st.one_of(st.text(max_size=5), st.none(), st.booleans(), st.lists(st.integers(), max_size=2)),
       names)
def test_interval_rejects_non_numbers_naming_them(iv, value, name):
    with pytest.raises(ParameterError, match=r"expected (a number|an integer)") as info:
        iv.check(name, value)
    assert str(info.value).startswith(f"{name} = {value!r}")


@given(intervals(), values)
def test_parse_agrees_with_check(iv, value):
    assume(not iv.integer or isinstance(value, int))
    text = str(value) if iv.integer else repr(float(value))
    try:
        parsed = iv.parse("x", text)
    except ParameterError:
        assert not iv.contains(value)
    else:
        assert iv.contains(value) and parsed == iv.check("x", value)


def test_message_names_parameter_value_unit_and_range():
    iv = Interval(0, 500, closed="right", unit="kg")
    with pytest.raises(ParameterError, match=r"^rider_mass = -3 kg: must be in \(0, 500\] kg$"):
        iv.check("rider_mass", -3)
    with pytest.raises(ParameterError, match=r"^x = 2 m: must be >= 3 m$"):
        Interval(3, unit="m").check("x", 2)
    with pytest.raises(ParameterError, match=r"must be finite"):
        Interval(0, closed="neither").check("x", math.inf)
    with pytest.raises(ParameterError, match=r"^n = 2.5: must be an integer >= 1$"):
        Interval(1, integer=True).check("n", 2.5)
    with pytest.raises(ParameterError, match=r"^slope = 1.0 rad: must be in \(-pi/4, pi/4\) rad$"):
        Interval(-math.pi / 4, math.pi / 4, closed="neither", unit="rad", low_text="-pi/4",
                 high_text="pi/4").check("slope", 1.0)
    # numpy scalars are shown as the number they are
    with pytest.raises(ParameterError, match=r"^m = -1.0 kg:"):
        Interval(0, closed="neither", unit="kg").check("m", np.float64(-1.0))


def test_error_class_is_chosen_per_constraint_or_call():
    with pytest.raises(ControllerError):
        Interval(0, 1, error=ControllerError).check("dt", 2)
    with pytest.raises(DesignError):
        Interval(0, 1).check("dt", 2, error=DesignError)


def test_parse_text():
    assert Interval(1, integer=True).parse("samples", "20") == 20
    assert Interval(finite=False).parse("x", "inf") == math.inf
    with pytest.raises(ParameterError, match=r"^samples = 'abc': is not an integer \(expected an integer >= 1\)$"):
        Interval(1, integer=True).parse("samples", "abc")
    with pytest.raises(ParameterError, match=r"^samples = 0: must be >= 1$"):
        Interval(1, integer=True).parse("samples", "0")


def test_bad_interval_is_a_programming_error():
    with pytest.raises(ValueError, match="closed"):
        Interval(0, 1, closed="open")
    with pytest.raises(ValueError, match="low <= high"):
        Interval(2, 1)


def test_choice_and_did_you_mean():
    c = Choice(("rate", "error"))
    assert c.check("derivative", "rate") == "rate"
    with pytest.raises(ParameterError,
                       match=r"^derivative = 'rat' \(did you mean 'rate'\?\): must be one of rate, error$"):
        c.check("derivative", "rat")
    with pytest.raises(ParameterError, match="derivative = 3: must be one of"):
        c.check("derivative", 3)
    with pytest.raises(ParameterError, match=r"unknown parameter 'rider_mas' \(did you mean 'rider_mass'\?\)"):
        check_known(["rider_mas"], ["rider_mass", "base_mass"], what="parameter")


def test_format_number():
    assert [format_number(v) for v in (3.0, 0.5, math.inf, -math.inf, 1e20)] == ["3", "0.5", "inf", "-inf", "1e+20"]


def test_declared_constraints_drive_the_parameter_errors():
    from segctrl.params import PARAMETER_CONSTRAINTS, TransporterParams
    from segctrl.plant.slip_params import SLIP_CONSTRAINTS, SlipParams

    assert set(PARAMETER_CONSTRAINTS) == set(TransporterParams.names())
    assert set(SLIP_CONSTRAINTS) == set(SlipParams.names())
    with pytest.raises(ParameterError, match=r"^rider_mass = -3 kg: must be in \[0.1, 500\] kg$"):
        TransporterParams(rider_mass=-3)
    with pytest.raises(ParameterError, match=r"^rider_mass = 1e\+308 kg: must be in \[0.1, 500\] kg$"):
        TransporterParams(rider_mass=1e308)  # overflowed the dynamics before it had a bound
    with pytest.raises(ParameterError, match=r"^rolling_resistance = 0.5: must be in \[0, 0.5\)$"):
        SlipParams(rolling_resistance=0.5)
    assert SlipParams(motor_stall_torque=math.inf).motor_limited is False


def test_controller_checks_use_the_validator():
    from segctrl.controllers.common import check_choice, check_dt, check_number

    assert check_dt(0.01) == 0.01
    with pytest.raises(ControllerError, match=r"^dt = 0.0 s: must be in \(0, 1\] s$"):
        check_dt(0.0)
    with pytest.raises(ControllerError, match=r"^beta = 0.7: must be in \[-0.5, 0.5\]$"):
        check_number("beta", 0.7, minimum=-0.5, maximum=0.5)
    assert check_number("limit", math.inf, minimum=0.0, strict=True, allow_inf=True) == math.inf
    with pytest.raises(ControllerError, match="did you mean 'F_T'"):
        check_choice("inputs", "F_t", ("F_T", "beta", "F_T+beta"))
