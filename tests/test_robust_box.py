"""A design's uncertain box (segctrl.robust.box): supports, quantile cuts, derived intervals, widening, draws."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.special import ndtri

from segctrl.design import load_design, parse_design
from segctrl.errors import ParameterError
from segctrl.robust.box import QUANTILE, WIDEN_MARGIN, sampled_disk_margins, uncertain_box
from segctrl.robust.transporter import UNCERTAIN_FIELDS
from segctrl.robustness.anthropometry import Anthropometry

HEAD = """
name = "t"
[transporter]
rider_mass = 51.5
com_height = 1.0
rider_inertia = 20.0
"""


def box_of(uncertainty: str, head: str = HEAD, **kw):
    return uncertain_box(parse_design(head + "[uncertainty]\n" + uncertainty, source="t.toml"), **kw)


@pytest.fixture(scope="module")
def robust_box():
    return uncertain_box(load_design("robust"))


def test_supports_and_names(robust_box) -> None:
    b = robust_box
    assert b.names == [k for k in UNCERTAIN_FIELDS if k in b.box]
    assert set(b.names) == {"base_mass", "rider_mass", "wheel_inertia", "rider_inertia", "wheel_radius", "com_height"}
    assert b.box["rider_mass"] == (41.5, 111.5)
    assert b.box["wheel_radius"] == (0.122, 0.130)
    for p in b.parameters:
        assert set(p) == {"name", "nominal", "low", "high"}
        assert p["low"] < p["nominal"] < p["high"]
        assert (p["low"], p["high"]) == b.box[p["name"]]
    left = next(n for n in b.notes if "left to the Monte Carlo" in n)
    for key in ("theta0", "noise_theta", "delay_steps", "thrust_max", "push"):
        assert key in left
    assert "rider_mass" not in left and "rider_height" not in left


def test_unbounded_distributions_are_cut_at_the_stated_quantile(robust_box) -> None:
    z = float(ndtri(1 - QUANTILE))  # 3.09
    lo, hi = robust_box.box["base_mass"]  # normal(35, 1), no bounds
    assert lo == pytest.approx(35 - z, rel=1e-9) and hi == pytest.approx(35 + z, rel=1e-9)
    lo, hi = robust_box.box["wheel_inertia"]  # lognormal(median 0.02, sigma 0.2)
    assert lo == pytest.approx(0.02 * math.exp(-0.2 * z), rel=1e-9)
    assert hi == pytest.approx(0.02 * math.exp(0.2 * z), rel=1e-9)
    cut = [n for n in robust_box.notes if "quantile" in n]
    assert any(n.startswith("base_mass") and "0.1 %" in n and "99.9 %" in n for n in cut)
    assert any(n.startswith("wheel_inertia") for n in cut)
    assert not any(n.startswith(("rider_height", "rider_mass", "wheel_radius")) for n in cut)


def test_an_explicit_truncation_is_kept_and_only_the_open_side_cut() -> None:
    b = box_of('base_mass = { dist = "normal", mean = 35.0, std = 2.0, low = 33.0 }\n')
    lo, hi = b.box["base_mass"]
    assert lo == pytest.approx(33.0)  # the user's bound (1 std: far inside the quantile)
    # the high side: the 99.9 % quantile of the normal truncated at 33 (as drawn)
    assert 35 + 2 * 3.0 < hi < 35 + 2 * 3.2
    note = next(n for n in b.notes if n.startswith("base_mass"))
    assert "99.9 %" in note and "0.1 %" not in note


def test_derived_intervals_hold_every_rider_of_the_rectangle(robust_box) -> None:
    rule = Anthropometry()
    # a grid other than the box's, plus random riders
    m = np.concatenate([np.linspace(41.5, 111.5, 37), np.random.default_rng(1).uniform(41.5, 111.5, 300)])
    h = np.concatenate([np.linspace(1.5, 1.95, 53), np.random.default_rng(2).uniform(1.5, 1.95, 300)])
    mm, hh = np.meshgrid(m, h)
    lg, ig = rule.derive(mm.ravel(), hh.ravel())
    for key, vals in (("com_height", lg), ("rider_inertia", ig)):
        lo, hi = robust_box.box[key]
        assert lo <= vals.min() and vals.max() <= hi, key
        # tight: the ends are the rule's values at the rectangle's corners (monotone rule)
        corners = rule.derive([41.5, 41.5, 111.5, 111.5], [1.5, 1.95, 1.5, 1.95])[key == "rider_inertia"]
        assert lo == pytest.approx(corners.min(), rel=1e-12) and hi == pytest.approx(corners.max(), rel=1e-12)
    note = next(n for n in robust_box.notes if n.startswith("com_height and rider_inertia"))
    assert "monotone" in note and "Winter" in note and "[1.5, 1.95]" in note


def test_a_nominal_outside_is_widened_with_a_note() -> None:
    head = HEAD.replace("com_height = 1.0", "com_height = 1.3")
    b = box_of('rider_mass = { dist = "uniform", low = 51.5, high = 111.5 }\n'
               'rider_height = { dist = "uniform", low = 1.5, high = 1.95 }\n', head=head)
    lo, hi = b.box["com_height"]
    derived_hi = float(Anthropometry().derive([111.5], [1.95])[0][0])
    assert lo < 1.0 and derived_hi < 1.3 < hi
    assert hi == pytest.approx(1.3 + WIDEN_MARGIN * (1.3 - lo))
    # the uniform's low end is the nominal itself: moved out so that it is strictly inside
    mlo, mhi = b.box["rider_mass"]
    assert mlo < 51.5 and mhi == 111.5
    widened = [n for n in b.notes if "widened" in n]
    assert any(n.startswith("com_height") and "1.3" in n for n in widened)
    assert any(n.startswith("rider_mass") for n in widened)
    assert not any(n.startswith("rider_inertia") for n in widened)


def test_a_design_without_uncertainty_takes_the_campaign_box(robust_box) -> None:
    b = uncertain_box(load_design("lqr"))
    assert b.box == robust_box.box
    assert b.source.endswith("robust.toml")
    assert "has no [uncertainty]" in b.notes[0] and "robust.toml" in b.notes[0]
    assert not any("has no [uncertainty]" in n for n in robust_box.notes)


def test_fixed_values() -> None:
    b = box_of("rider_mass = 51.5\nbase_mass = 40.0\n")  # base_mass nominal 35 (the default)
    assert "rider_mass" not in b.box and any("fixed at the design's nominal" in n for n in b.notes)
    lo, hi = b.box["base_mass"]
    assert lo < 35.0 < hi and hi == 40.0


def test_overrides_are_taken_as_given() -> None:
    b = box_of('rider_mass = { dist = "uniform", low = 41.5, high = 111.5 }\n',
               overrides={"rider_mass": (45.0, 100.0), "gravity": (9.7, 9.9)})
    assert b.box["rider_mass"] == (45.0, 100.0) and b.box["gravity"] == (9.7, 9.9)
    draws = b.sample(200, 3)
    assert all(45.0 <= d["rider_mass"] <= 100.0 and 9.7 <= d["gravity"] <= 9.9 for d in draws)
    assert np.std([d["gravity"] for d in draws]) > 0.03  # drawn (uniformly) in its explicit range


@pytest.mark.parametrize(("overrides", "match"), [
    ({"rider_mas": (40, 120)}, r"'rider_mas'.*no such parameter.*did you mean 'rider_mass'.*allowed: base_mass"),
    ({"rider_height": (1.5, 1.9)}, r"'rider_height'.*not a plant parameter.*com_height and rider_inertia"),
    ({"rider_mass": (120, 40)}, r"box rider_mass: low = 120.*> high = 40"),
    ({"rider_mass": (60, 120)}, r"box rider_mass = \[60.*nominal 51.5 kg is not strictly inside"),
    ({"rider_mass": (51.5, 120)}, r"nominal 51.5 kg is not strictly inside"),
    ({"rider_mass": 80}, r"box rider_mass = 80.*a pair \(low, high\)"),
    ({"rider_mass": (40, math.inf)}, r"box rider_mass high"),
    ({"rider_mass": (40, 900)}, r"outside the valid range"),
])
def test_bad_overrides(overrides, match) -> None:
    with pytest.raises(ParameterError, match=match):
        box_of('rider_mass = { dist = "uniform", low = 41.5, high = 111.5 }\n', overrides=overrides)


@pytest.mark.parametrize(("entry", "match"), [
    ({"rider_mas": (40, 120)}, r"'rider_mas'.*no such parameter.*did you mean 'rider_mass'"),
    ({"rider_height": (1.5, 1.9)}, r"'rider_height'.*com_height and rider_inertia"),
    ({"rider_mass": (60, 60)}, r"rider_mass: low = 60.* = high = 60.*allowed: low < high"),
    ({"rider_mass": (40, math.nan)}, r"rider_mass high"),
    ({"rider_mass": 80}, r"rider_mass = 80.*a pair \(low, high\)"),
])
def test_every_box_goes_through_the_one_entry_check(entry, match) -> None:
    """The uncertain plant, the design's box and the tuner refuse a bad entry alike (one check:
    segctrl.robust.transporter.box_entry); the tuner accepted a box of zero width before."""
    from segctrl.robust.transporter import upright_plant
    from segctrl.robust.tune import check_tune

    lqr = load_design("designs/lqr.toml")
    for check in (upright_plant, lambda b: uncertain_box(lqr, b), lambda b: check_tune(lqr, b)):
        with pytest.raises(ParameterError, match=match):
            check(entry)


def test_no_plant_parameter_and_a_distribution_without_range() -> None:
    with pytest.raises(ParameterError, match=r"no uncertain transporter parameter.*rider_height"):
        box_of('theta0 = { dist = "uniform", low = -0.1, high = 0.1 }\n')
    design = parse_design(HEAD + '[uncertainty]\nrider_mass = { dist = "uniform", low = 41.5, high = 111.5 }\n')
    spec = design.section("uncertainty")
    odd = dataclasses.replace(spec.dists["rider_mass"], kind="integers")
    bad = dataclasses.replace(design, sections={**design.sections,
                                                "uncertainty": dataclasses.replace(spec, dists={"rider_mass": odd})})
    with pytest.raises(ParameterError, match=r"rider_mass: distribution 'integers' cannot give a range"):
        uncertain_box(bad)
    inf = dataclasses.replace(spec.dists["rider_mass"], args={"low": 41.5, "high": math.inf})
    bad = dataclasses.replace(design, sections={**design.sections,
                                                "uncertainty": dataclasses.replace(spec, dists={"rider_mass": inf})})
    with pytest.raises(ParameterError, match=r"rider_mass: uniform gives no finite range"):
        uncertain_box(bad)


def test_draws_follow_the_distributions_and_stay_in_the_box(robust_box) -> None:
    draws = robust_box.sample(4000, 7)
    assert draws == robust_box.sample(4000, 7) and draws != robust_box.sample(4000, 8)
    cols = {k: np.array([d[k] for d in draws]) for k in robust_box.names}
    for k, (lo, hi) in robust_box.box.items():
        assert lo <= cols[k].min() and cols[k].max() <= hi, k
    assert cols["rider_mass"].mean() == pytest.approx(76.5, abs=1.5)  # uniform(41.5, 111.5)
    assert cols["base_mass"].std() == pytest.approx(1.0, rel=0.06)  # normal(35, 1)
    assert np.median(cols["wheel_inertia"]) == pytest.approx(0.02, rel=0.03)  # lognormal median
    # the cut tails are clipped onto the box's ends (0.2 % of the base_mass draws, about 8)
    assert 0 < np.sum((cols["base_mass"] == robust_box.box["base_mass"][0])
                      | (cols["base_mass"] == robust_box.box["base_mass"][1])) < 40
    # com_height and rider_inertia are the rule's values of one (mass, height) per draw
    rule = Anthropometry()
    hs = np.linspace(1.5, 1.95, 2001)
    heights = []
    for d in draws[:300]:
        lg, _ = rule.derive(np.full(hs.size, d["rider_mass"]), hs)
        h = np.interp(d["com_height"], lg, hs)
        assert float(rule.derive([d["rider_mass"]], [h])[1][0]) == pytest.approx(d["rider_inertia"], rel=1e-5)
        heights.append(h)
    # ... whose heights follow rider_height's normal(1.72, 0.09) truncated to [1.50, 1.95]
    assert np.mean(heights) == pytest.approx(1.72, abs=0.015) and 0.07 < np.std(heights) < 0.095


def test_bad_sample_arguments(robust_box) -> None:
    with pytest.raises(ParameterError, match="sample n"):
        robust_box.sample(0, 1)
    with pytest.raises(ParameterError, match="sample seed"):
        robust_box.sample(10, -1)


def test_sampled_disk_margins_of_the_exact_loops() -> None:
    control = pytest.importorskip("control")
    from segctrl.analysis.margins import loop_margins
    from segctrl.linearization import upright_closed_form
    from segctrl.robust.transporter import input_loop, upright_plant

    design = parse_design(HEAD + '[uncertainty]\nrider_mass = { dist = "uniform", low = 41.5, high = 300.0 }\n')
    b = uncertain_box(design)
    lin = upright_closed_form(design.params)
    k, _, _ = control.lqr(lin.A, lin.B[:, [0]], np.diag([1.0, 1.0, 100.0, 4.0]), np.diag([1e-4]))
    loop = input_loop(upright_plant(b.box, design.params), k)  # unstable beyond about 238 kg
    res = sampled_disk_margins({"F_T": loop}, b, 8, 5)
    draws = b.sample(8, 5)
    alphas = []
    for d in draws:
        m = loop_margins(loop.sample(d))
        alphas.append(m.disk_alpha if m.all_poles_stable else 0.0)
    assert res.samples == 8
    assert res.minimum["F_T"] == min(alphas) == 0.0
    assert res.unstable["F_T"] == sum(a == 0.0 for a in alphas) == sum(d["rider_mass"] > 238.1 for d in draws) > 0
    assert res.worst_params["F_T"] in draws
