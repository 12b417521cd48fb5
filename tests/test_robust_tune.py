"""Robust tuning (segctrl.robust.tune): the worst case over the box raised, the nominal bounds kept."""

from __future__ import annotations

import math

import numpy as np
import pytest

from segctrl.controllers.registry import controller_from_design
from segctrl.design import load_design
from segctrl.errors import ParameterError
from segctrl.robust.design_loop import design_loop
from segctrl.robust.tune import SETTLE_FRACTION, TILT, check_tune, nominal_performance, tune_design
from segctrl.robust.wcdisk import wcdiskmargin

BOX = {"rider_mass": (41.5, 111.5)}


@pytest.fixture(scope="module")
def lqr():
    return load_design("designs/lqr.toml")


@pytest.fixture(scope="module")
def tuned(lqr):
    return tune_design(lqr, BOX, max_evals=12, rounds=1)


@pytest.fixture(scope="module")
def written(tuned, tmp_path_factory):
    path = tuned.write(tmp_path_factory.mktemp("tune") / f"{tuned.name}.toml")
    return path, load_design(path)


def test_the_tuned_worst_case_is_raised_and_is_the_written_design_s(tuned, written):
    """The worst case over the box, searched again on the written file, is the one reported, above the original's."""
    assert tuned.improved
    assert tuned.after["worst_disk_margin"] > tuned.before["worst_disk_margin"] * 1.01
    _, design = written
    again = wcdiskmargin(design_loop(design, BOX).input_loops["F_T"], certify=False)
    assert again.worst == pytest.approx(tuned.after["worst_disk_margin"], rel=1e-9)
    assert set(tuned.after["worst_params"]) == {"rider_mass"}
    assert 41.5 <= tuned.after["worst_params"]["rider_mass"] <= 111.5


def test_the_tuned_design_keeps_the_nominal_bounds(lqr, tuned, written):
    own = nominal_performance(lqr)
    assert tuned.before["settling_s"] == pytest.approx(own["settling_s"])
    assert tuned.before["peak_thrust_N"] == pytest.approx(own["peak_thrust_N"])
    c = tuned.constraints
    assert c["settle_max_s"] == pytest.approx(1.5 * own["settling_s"])
    assert c["peak_thrust_max_N"] == pytest.approx(min(1.2 * own["peak_thrust_N"], 400.0))
    new = nominal_performance(written[1])
    assert new["spectral_radius"] < 1
    assert new["settling_s"] <= c["settle_max_s"]
    assert new["peak_thrust_N"] <= c["peak_thrust_max_N"]
    assert new["settling_s"] == pytest.approx(tuned.after["settling_s"])
    assert tuned.after["weights"] != tuned.before["weights"]


def test_the_nominal_measures_are_those_of_the_design_s_own_sampled_loop(lqr):
    """Settling and peak F_T re-measured by hand on design_loop's exact nominal loop."""
    a, b, c, d = design_loop(lqr, BOX).input_loops["F_T"].matrices({})
    # [x, x_dot, theta, theta_dot]: the LQR reads x; the held inputs (modes at 0) are left out
    assert a.shape == (4, 4) and not d.any()
    acl = a - b @ c
    x = np.zeros(a.shape[0])
    x[2] = TILT
    last, peak = -1, 0.0
    for k in range(3000):
        peak = max(peak, abs(float((c @ x)[0])))
        if abs(x[2]) > SETTLE_FRACTION * TILT:
            last = k
        x = acl @ x
    got = nominal_performance(lqr)
    assert got["settling_s"] == pytest.approx((last + 1) * 0.01)
    assert got["peak_thrust_N"] == pytest.approx(peak)
    assert 0 < got["settling_s"] < 30 and peak > 0


def test_the_written_file_loads_builds_and_segctrl_design_takes_it(tuned, written, capsys):
    from segctrl.cli import main

    path, design = written
    assert design.name == "lqr_tuned"
    assert design.raw["controller"]["max_state"] == pytest.approx(tuned.after["weights"]["max_state"])
    assert design.raw["controller"]["max_input"] == pytest.approx(tuned.after["weights"]["max_input"])
    assert design.raw["controller"]["dt"] == 0.01 and design.raw["controller"]["limits"]["thrust_max"] == 400.0
    assert design.params.rider_mass == 51.5
    assert controller_from_design(design).linear_form() is not None
    assert tuned.design().raw["controller"] == design.raw["controller"]
    assert not list(path.parent.glob(".*.tmp"))
    capsys.readouterr()
    assert main(["design", str(path)]) == 0
    assert "lqr_tuned" in capsys.readouterr().out
    d = tuned.as_dict()
    assert d["improved"] is True and "rose from" in d["message"]


def test_it_says_so_when_the_bounds_leave_no_room(lqr):
    r = tune_design(lqr, BOX, settle_max=0.05, max_evals=4, rounds=1)
    assert not r.improved
    assert "cannot be improved without losing the nominal bounds" in r.message
    assert r.after["weights"] == r.before["weights"] == {"max_state": [1.0, 1.0, 0.1, 0.5], "max_input": [100.0]}
    assert r.after["worst_disk_margin"] == r.before["worst_disk_margin"]
    assert "max_state = [1.0, 1.0, 0.1, 0.5]" in r.design_text


@pytest.mark.parametrize(("design", "box", "options", "field"), [
    ("designs/mpc_linear.toml", BOX, {}, "mpc_linear"),
    ("designs/lqr.toml", {"rider_colour": (1.0, 2.0)}, {}, "rider_colour"),
    ("designs/lqr.toml", {"rider_mass": (111.5, 41.5)}, {}, "rider_mass"),
    ("designs/lqr.toml", BOX, {"settle_max": 0.0}, "settle_max"),
    ("designs/lqr.toml", BOX, {"settle_max": -1.0}, "settle_max"),
    ("designs/lqr.toml", BOX, {"peak_thrust_max": 0.0}, "peak_thrust_max"),
    ("designs/lqr.toml", BOX, {"max_evals": 0}, "max_evals"),
])
def test_bad_input_is_refused_before_any_search(design, box, options, field):
    d = load_design(design)
    for check in (check_tune, tune_design):
        with pytest.raises(ParameterError, match=field):
            check(d, box, **options)


def test_every_tunable_weight_is_positive_in_the_written_file(tuned):
    w = tuned.after["weights"]
    assert all(v > 0 and math.isfinite(v) for v in [*w["max_state"], *w["max_input"]])
