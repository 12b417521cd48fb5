"""Uncertain parameters and systems: exact LFTs of rational expressions, sampling, bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from segctrl.errors import ParameterError
from segctrl.robust import ureal, uss

NAMES = ("a", "b", "c")
RANGES = {"a": (2.0, 1.0, 4.0), "b": (-0.5, -1.0, 0.5), "c": (3.0, 2.5, 3.25)}


def _leaf(draw: st.DrawFn) -> tuple[str, object]:
    if draw(st.booleans()):
        return ("p", draw(st.sampled_from(NAMES)))
    return ("k", draw(st.floats(-3, 3, allow_nan=False).filter(lambda x: abs(x) > 0.1)))


@st.composite
def trees(draw: st.DrawFn, depth: int = 3) -> tuple:
    if depth == 0 or draw(st.integers(0, 3)) == 0:
        return _leaf(draw)
    op = draw(st.sampled_from(["+", "-", "*", "/", "pow", "neg"]))
    if op == "neg":
        return ("neg", draw(trees(depth - 1)))
    if op == "pow":
        return ("pow", draw(trees(depth - 1)), draw(st.integers(-2, 3)))
    return (op, draw(trees(depth - 1)), draw(trees(depth - 1)))


def _eval(tree: tuple, env: dict) -> object:
    kind = tree[0]
    if kind == "p":
        return env[tree[1]]
    if kind == "k":
        return tree[1]
    if kind == "neg":
        return -_eval(tree[1], env)
    if kind == "pow":
        return _eval(tree[1], env) ** tree[2]
    x, y = _eval(tree[1], env), _eval(tree[2], env)
    return {"+": x + y, "-": x - y, "*": x * y, "/": x / y}[kind]


def _params() -> dict:
    return {n: ureal(n, *RANGES[n]) for n in NAMES}


@settings(max_examples=60, deadline=None)
@given(tree=trees(), u=st.lists(st.floats(-1, 1), min_size=3, max_size=3))
def test_sampled_lft_equals_the_expression(tree: tuple, u: list[float]) -> None:
    values = {n: RANGES[n][1] + (RANGES[n][2] - RANGES[n][1]) * (x + 1) / 2 for n, x in zip(NAMES, u, strict=True)}
    try:
        direct = _eval(tree, values)
        nominal_direct = _eval(tree, {n: RANGES[n][0] for n in NAMES})
    except ZeroDivisionError:
        return
    if not isinstance(direct, float) or not math.isfinite(direct) or abs(direct) > 1e8:
        return
    try:
        expr = _eval(tree, _params())
    except ParameterError:  # a divisor whose nominal is 0
        return
    if isinstance(expr, float):
        return
    assert math.isclose(expr.nominal, nominal_direct, rel_tol=1e-9, abs_tol=1e-9)
    mine = {n: v for n, v in values.items() if n in expr.parameters}
    assert math.isclose(expr.sample(mine), direct, rel_tol=1e-7, abs_tol=1e-7)
    # the exact reduction changes nothing but the number of channels
    small = expr.lft.reduced()
    assert len(small.names) <= len(expr.lft.names)
    deltas = {n: expr.parameters[n].delta(v) for n, v in mine.items()}
    assert math.isclose(float(small.evaluate(deltas)[0, 0]), direct, rel_tol=1e-6, abs_tol=1e-6)


def test_repeated_parameter_is_a_repeated_block() -> None:
    a, b = ureal("a", 2, 1, 4), ureal("b", 0, -1, 1)
    sys = uss([[0, 1], [-(a * a), -b * a]])
    assert dict(sys.blocks)["b"] == 1 and 2 <= dict(sys.blocks)["a"] <= 3  # a^2 needs a twice
    assert sys.lft.names[0] == "a" and sys.lft.names[-1] == "b"  # each parameter's channels adjacent
    np.testing.assert_allclose(sys.sample({"a": 3.5, "b": 0.3}).A, [[0, 1], [-12.25, -1.05]])


def test_shared_denominator_shares_channels() -> None:
    a, b = ureal("a", 2, 1, 3), ureal("b", 3, 2, 4)
    d = 1 + a * b
    sys = uss([[a / d, b / d], [a * a / d, -1 / d]])
    assert sum(r for _, r in sys.blocks) < sum(len(e.lft.names) for e in (a / d, b / d, a * a / d, -1 / d))
    va, vb = 1.3, 3.7
    dd = 1 + va * vb
    np.testing.assert_allclose(sys.sample({"a": va, "b": vb}).A, [[va / dd, vb / dd], [va * va / dd, -1 / dd]])
    assert "a" in uss([[a - a + b]]).parameters  # cancelled channels: still a parameter


def test_endpoints_and_nominal_of_an_asymmetric_range() -> None:
    p = ureal("m", 80, 50, 150).parameters["m"]
    assert p.value(-1) == pytest.approx(50) and p.value(0) == 80 and p.value(1) == pytest.approx(150)
    assert p.delta(p.value(0.37)) == pytest.approx(0.37)
    lo, hi = p.interval(0.5)
    assert lo < 80 < hi


def test_uss_sample_and_nominal_are_statespace() -> None:
    import control

    a, b = ureal("a", 2, 1, 3), ureal("b", 3, 2, 4)
    sys = uss([[0, 1], [-b, -a]], [[0], [1]], [[1, 0]], dt=None)
    nom = sys.nominal()
    assert isinstance(nom, control.StateSpace)
    np.testing.assert_allclose(nom.A, [[0, 1], [-3, -2]])
    s = sys.sample({"a": 1.5, "b": 2.5})
    np.testing.assert_allclose(s.A, [[0, 1], [-2.5, -1.5]])
    d = uss([[ureal("q", 0.5, 0.25, 0.75)]], dt=0.1).sample({"q": 0.3})
    assert d.dt == 0.1 and d.A[0, 0] == pytest.approx(0.3)


@pytest.mark.parametrize(("args", "words"), [
    (("a", 2, 3, 1), ["low", "3", "high", "1"]),
    (("a", 5, 1, 3), ["nominal", "5", "(1, 3)"]),
    (("a", 1, 1, 3), ["nominal", "1", "(1, 3)"]),
    (("a", float("nan"), 1, 3), ["nominal", "nan", "finite"]),
    (("", 1, 0, 3), ["name", "''", "non-empty"]),
])
def test_bad_ureal_names_field_value_allowed(args: tuple, words: list[str]) -> None:
    with pytest.raises(ParameterError) as err:
        ureal(*args)
    for w in words:
        assert w in str(err.value)


def test_unknown_name_in_sample() -> None:
    sys = uss([[ureal("rider_mass", 80, 50, 120)]])
    with pytest.raises(ParameterError, match=r"'rider_masss' = 90.*unknown; allowed: rider_mass"):
        sys.sample({"rider_masss": 90})
    with pytest.raises(ParameterError, match="allowed: rider_mass"):
        (ureal("rider_mass", 80, 50, 120) * 2).sample({"x": 1})


def test_bad_uss_input() -> None:
    a = ureal("a", 2, 1, 3)
    with pytest.raises(ParameterError, match=r"uss A.*square"):
        uss([[a, 1]])
    with pytest.raises(ParameterError, match="uss B: 1 rows: allowed: 2"):
        uss([[a, 1], [0, 1]], [[1]])
    with pytest.raises(ParameterError, match="uss dt = -1"):
        uss([[a]], dt=-1)
    with pytest.raises(ParameterError, match="entry = 'x'"):
        uss([["x"]])
    with pytest.raises(ParameterError, match="defined twice"):
        uss([[a + ureal("a", 2, 0, 4)]])
    with pytest.raises(ParameterError, match=r"exponent = 0.5"):
        a ** 0.5
