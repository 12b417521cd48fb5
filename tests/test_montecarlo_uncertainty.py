"""[uncertainty] specs, anthropometric rules and per-sample streams."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from segctrl.design import DesignContext, parse_design
from segctrl.errors import DesignError
from segctrl.params import TransporterParams
from segctrl.robustness.anthropometry import Anthropometry
from segctrl.robustness.sampling import draw_samples
from segctrl.robustness.uncertainty import parse_uncertainty

CTX = DesignContext("test.toml", "uncertainty")


def spec_of(**table):
    return parse_uncertainty(table, CTX)


# ----------------------------------------------------------------------------- bad specs
@pytest.mark.parametrize(("table", "key", "words"), [
    ({"rider_mass": {"dist": "normal", "mean": 70.0, "std": -5.0}}, "rider_mass", "std = -5.0 must be > 0"),
    ({"base_mass": {"dist": "uniform", "low": 40.0, "high": 30.0}}, "base_mass", "low = 40.0 must be < upper"),
    ({"theta0": {"dist": "cauchy", "loc": 0.0}}, "theta0", "unknown distribution 'cauchy'"),
    ({"rider_mass": {"dist": "uniform", "low": -10.0, "high": 80.0}}, "rider_mass", "outside its valid range"),
    ({"theta0": {"dist": "uniform", "low": -2.0, "high": 0.1}}, "theta0", "outside its valid range"),
    ({"theta0": {"dist": "lognormal", "median": 0.1, "sigma": 2.0}}, "theta0", "of its probability outside"),
    ({"rider_mass": {"dist": "normal", "mean": -500.0, "std": 1.0}}, "rider_mass", "almost no probability"),
    ({"delay_steps": {"dist": "uniform", "low": 0, "high": 2}}, "delay_steps", "integer"),
    ({"rider_mass": {"dist": "normal", "mean": 70.0}}, "rider_mass", "needs 'std'"),
    ({"rider_mass": {"dist": "normal", "mean": 70.0, "std": 5.0, "sd": 1}}, "rider_mass] sd", "unknown key"),
    ({"rider_mas": 80.0}, "rider_mas", "did you mean 'rider_mass'"),
    ({"wheel_radius": -0.1}, "wheel_radius", "outside the valid range"),
    ({"pushes": 2, "push_force": 100.0}, "pushes", "push_duration, push_time"),
    ({"rider_height": 1.8, "com_height": 1.0}, "com_height", "derived"),
])
def test_bad_spec_is_rejected_naming_the_key(table, key, words):
    with pytest.raises(DesignError) as exc:
        spec_of(**table)
    msg = str(exc.value)
    assert "[uncertainty" in msg and key in msg and words in msg, msg


def test_bad_spec_through_a_design_file_and_cli(tmp_path):
    from segctrl.cli import main

    path = tmp_path / "bad.toml"
    path.write_text('[uncertainty]\nbase_mass = { dist = "normal", mean = 35.0, std = -1.0 }\n')
    with pytest.raises(DesignError, match=r"bad.toml: \[uncertainty\] base_mass: std = -1.0"):
        parse_design(path.read_text(), source=str(path))
    assert main(["montecarlo", str(path), "--samples", "2", "--store", str(tmp_path / "s.sqlite")]) == 2


# ----------------------------------------------------------------------------- distributions
def test_distributions_match_scipy():
    from scipy import stats

    spec = spec_of(base_mass={"dist": "normal", "mean": 35.0, "std": 2.0, "low": 33.0},
                   wheel_inertia={"dist": "lognormal", "median": 0.02, "sigma": 0.3},
                   rider_mass={"dist": "uniform", "low": 41.5, "high": 111.5},
                   delay_steps={"dist": "integers", "low": 0, "high": 3})
    s = draw_samples(spec, TransporterParams(), 11, range(4000)).columns
    tn = stats.truncnorm((33.0 - 35.0) / 2.0, np.inf, loc=35.0, scale=2.0)
    assert stats.kstest(s["base_mass"], tn.cdf).pvalue > 1e-3
    assert s["base_mass"].min() >= 33.0
    assert stats.kstest(s["wheel_inertia"], stats.lognorm(0.3, scale=0.02).cdf).pvalue > 1e-3
    assert stats.kstest(s["rider_mass"], stats.uniform(41.5, 70.0).cdf).pvalue > 1e-3
    counts = np.bincount(s["delay_steps"], minlength=4)
    assert counts.size == 4 and stats.chisquare(counts).pvalue > 1e-3


def test_normal_cut_by_the_valid_range_must_be_truncated_explicitly():
    # most of this normal lies below the valid com_height: not what the user meant, unless said so
    with pytest.raises(DesignError, match=r"com_height: normal\(mean=0.05, std=0.5\) puts 50\.0% of its "
                                          r"probability outside the valid range"):
        spec_of(com_height={"dist": "normal", "mean": 0.05, "std": 0.5})
    spec = spec_of(com_height={"dist": "normal", "mean": 0.05, "std": 0.5, "low": 0.1})
    x = draw_samples(spec, TransporterParams(), 3, range(3000)).columns["com_height"]
    assert x.min() >= 0.1 and x.mean() > 0.1
    TransporterParams(com_height=float(x.min()))  # every sample is a valid transporter


def test_a_small_cut_by_the_valid_range_is_accepted_and_truncated():
    # a log-normal tilt: 0.3 % of it lies beyond the tip angle, which the valid range cuts off
    spec = spec_of(theta0={"dist": "lognormal", "median": 0.1, "sigma": 1.0})
    x = draw_samples(spec, TransporterParams(), 5, range(3000)).columns["theta0"]
    assert x.max() < np.pi / 2


@settings(max_examples=30, deadline=None)
@given(lo=st.floats(1.0, 100.0), width=st.floats(1e-3, 50.0), seed=st.integers(0, 2**32))
def test_uniform_samples_stay_in_bounds(lo, width, seed):
    spec = spec_of(rider_mass={"dist": "uniform", "low": lo, "high": lo + width})
    x = draw_samples(spec, TransporterParams(), seed, range(50)).columns["rider_mass"]
    assert np.all((x >= lo) & (x <= lo + width))


# ----------------------------------------------------------------------------- streams
def test_sample_depends_only_on_seed_and_index():
    spec = spec_of(rider_mass={"dist": "uniform", "low": 41.5, "high": 111.5}, theta0=0.05,
                   pushes=2, push_force={"dist": "normal", "mean": 0.0, "std": 100.0},
                   push_duration=0.1, push_time={"dist": "uniform", "low": 1.0, "high": 5.0})
    a = draw_samples(spec, TransporterParams(), 5, range(20))
    b = draw_samples(spec, TransporterParams(), 5, np.array([13, 2, 19]))
    for j, i in enumerate([13, 2, 19]):
        assert b.row(j) == a.row(i)
    c = draw_samples(spec, TransporterParams(), 6, range(20))
    assert not np.array_equal(a.columns["rider_mass"], c.columns["rider_mass"])
    # the two pushes of a run draw from different slots
    assert not np.array_equal(a.columns["push0_force"], a.columns["push1_force"])


def test_making_another_key_uncertain_leaves_the_others_unchanged():
    base = {"rider_mass": {"dist": "uniform", "low": 41.5, "high": 111.5}}
    a = draw_samples(spec_of(**base), TransporterParams(), 9, range(30)).columns
    more = {**base, "theta0": {"dist": "uniform", "low": -0.1, "high": 0.1}}
    b = draw_samples(spec_of(**more), TransporterParams(), 9, range(30)).columns
    assert np.array_equal(a["rider_mass"], b["rider_mass"])
    assert np.array_equal(a["noise_seed"], b["noise_seed"])


# ----------------------------------------------------------------------------- anthropometry
def test_anthropometry_reproduces_the_reports_com_height():
    # the report's rider: 50 kg, 1.65 m (its ref. [10]) plus the 1.5 kg handlebar -> Lg = 1.0 m
    lg, ig = Anthropometry().derive(np.array([51.5]), np.array([1.65]))
    assert lg[0] == pytest.approx(1.0, abs=0.01)
    assert 7.0 < ig[0] < 9.0  # not the report's 20 kg m^2 (see the module docstring)


def test_anthropometry_against_winters_individual_segments():
    """Independent check: thigh, shank and foot as separate segments (Winter Table 4.1) + HAT."""
    m, h = 70.0, 1.75
    # (mass fraction, COM height / H, radius of gyration about COM / H), per side for legs
    hip, knee, ankle = 0.530, 0.285, 0.039
    segs = [
        (2 * 0.100, hip - 0.433 * (hip - knee), 0.323 * (hip - knee)),
        (2 * 0.0465, knee - 0.433 * (knee - ankle), 0.302 * (knee - ankle)),
        (2 * 0.0145, ankle / 2, 0.475 * 0.152),  # foot: COM at mid ankle height, length 0.152 H
        (0.678, hip + 0.626 * (0.818 - hip), 0.496 * (0.818 - hip)),
    ]
    f = np.array([s[0] for s in segs])
    z = np.array([s[1] for s in segs]) * h
    k = np.array([s[2] for s in segs]) * h
    zb = np.sum(f * z) / f.sum()
    ib = m * np.sum(f * (k**2 + (z - zb) ** 2)) / f.sum()
    rule = Anthropometry(platform_height=0.0, handlebar_mass=1e-9, handlebar_inertia=0.0)
    lg, ig = rule.derive(np.array([m]), np.array([h]))
    assert lg[0] == pytest.approx(zb, rel=0.02)
    assert ig[0] == pytest.approx(ib, rel=0.05)
    assert 10.0 < ig[0] < 14.0  # measured whole-body sagittal inertias of such a rider: 11-13 kg m^2


def test_anthropometry_in_samples():
    spec = spec_of(rider_mass={"dist": "uniform", "low": 41.5, "high": 111.5},
                   rider_height={"dist": "uniform", "low": 1.5, "high": 1.95})
    s = draw_samples(spec, TransporterParams(), 1, range(200)).columns
    lg, ig = Anthropometry().derive(s["rider_mass"], s["rider_height"])
    assert np.array_equal(s["com_height"], lg) and np.array_equal(s["rider_inertia"], ig)
    heavier = s["rider_mass"] > 90
    assert ig[heavier].mean() > ig[~heavier].mean()
