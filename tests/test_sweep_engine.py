"""Sweeps: every grid point equals its own run; plant differences show where they should."""

from __future__ import annotations

import numpy as np
import pytest

from segctrl.errors import ParameterError
from segctrl.params import TransporterParams
from segctrl.plant.registry import make_plant
from segctrl.plant.slip_params import SlipParams
from segctrl.simulate.openloop import simulate_open_loop
from segctrl.simulate.plant_openloop import open_loop_batch
from segctrl.sweep import parse_axis, run_sweep


def test_thrust_beta_grid_points_match_single_dop853_runs(params):
    thrust, beta = np.array([60.0, 86.07374, 120.0]), np.array([0.0, 0.1])
    res = run_sweep("thrust-beta", params, axes={"thrust": thrust, "beta": beta}, plants=("ideal",),
                    t_end=6.0)
    m = res.plants["ideal"]
    assert m["distance"].shape == (2, 3)
    for iy, b in enumerate(beta):
        for ix, f in enumerate(thrust):
            ref = simulate_open_loop(params, thrust=f, beta=b, t_end=6.0)
            assert m["tipped"][iy, ix] == ref.tipped
            if ref.tipped:
                assert m["tip_time"][iy, ix] == pytest.approx(ref.tip.time, abs=1e-4)
                assert m["distance"][iy, ix] == pytest.approx(ref.tip.x, abs=1e-4)
                assert m["direction"][iy, ix] == (1 if ref.tip.direction == "forward" else -1)
    assert m["tipped"][1].all()  # the beta = 0.1 row tips: its distances were compared run by run above
    # Table 2's row (F_T = 86.07374 N, beta = 0.1) on the nonlinear plant: the grid point is the
    # independent DOP853 run's tip distance and direction, computed here, not a number written here
    row = simulate_open_loop(params, thrust=86.07374, beta=0.1, t_end=6.0)
    assert m["distance"][1, 1] == pytest.approx(row.tip.x, abs=1e-4)
    assert m["direction"][1, 1] == (1 if row.tip.direction == "forward" else -1)


def test_thrust_mass_grid_matches_runs_with_that_mass(params):
    mass = np.array([25.0, 45.0])
    res = run_sweep("thrust-mass", params, axes={"thrust": np.array([70.0, 90.0]), "base_mass": mass},
                    plants=("ideal", "slip"), t_end=4.0)
    for name in ("ideal", "slip"):
        for iy, mb in enumerate(mass):
            p = params.replace(base_mass=float(mb))
            one, _ = open_loop_batch(make_plant(name, p), 90.0, 0.1, t_end=4.0)
            assert res.plants[name]["distance"][iy, 1] == pytest.approx(one.distance[0], abs=1e-9)
            assert res.plants[name]["slip_time"][iy, 1] == pytest.approx(one.slip_time[0], abs=1e-9)


def test_friction_thrust_only_matters_on_the_slip_plant(params):
    mu = np.array([0.02, 0.05, 0.1, 0.8])
    thrust = np.array([20.0, 80.0])
    res = run_sweep("friction-thrust", params, SlipParams(), axes={"friction": mu, "thrust": thrust},
                    fixed={"beta": -0.08}, theta0=0.05, t_end=4.0)
    ideal, slip = res.plants["ideal"], res.plants["slip"]
    assert np.all(ideal["distance"] == ideal["distance"][:, :1])  # friction-independent
    assert np.all(ideal["slip_time"] == 0)
    # 80 N: slips on 0.02 and 0.05 (mu_s N = 21 N, 53 N < 80 N) from the start, not on 0.8
    assert slip["slip_time"][1, 0] > 0.9 * slip["tip_time"][1, 0]
    assert slip["slip_time"][1, 1] > 0.9 * slip["tip_time"][1, 1]
    assert slip["slip_time"][1, 3] == 0
    # the skid costs ground: the slip plant on ice travels less than on dry ground
    assert slip["distance"][1, 1] < slip["distance"][1, 3] - 0.1
    # the sweep's friction axis keeps the design's mu_s/mu_k = 1.25
    one, _ = open_loop_batch(make_plant("slip", params, SlipParams(friction_kinetic=0.05, friction_static=0.0625)),
                             80.0, -0.08, 0.05, t_end=4.0)
    assert slip["distance"][1, 1] == pytest.approx(one.distance[0], abs=1e-9)


def test_result_exports(tmp_path, params):
    res = run_sweep("thrust-beta", params, axes={"thrust": np.array([80.0, 90.0]), "beta": np.array([0.1])},
                    t_end=2.0)
    d = res.to_dict()
    assert d["x"]["name"] == "thrust" and d["y"]["unit"] == "rad"
    assert set(d["plants"]) == {"ideal", "slip"} and "summary" in d
    res.to_csv(str(tmp_path / "s.csv"))
    lines = (tmp_path / "s.csv").read_text().splitlines()
    assert lines[0].startswith("plant,thrust,beta,distance") and len(lines) == 1 + 2 * 2
    res.plot(str(tmp_path / "s.png"))
    assert (tmp_path / "s.png").stat().st_size > 1000


@pytest.mark.parametrize("kwargs, match", [
    ({"grid": "thrust-speed"}, "grid"),
    ({"grid": "thrust-beta", "axes": {"friction": np.array([0.1])}}, "not on the thrust-beta grid"),
    ({"grid": "thrust-mass", "axes": {"base_mass": np.array([-1.0])}}, "base_mass"),
    ({"grid": "friction-thrust", "axes": {"friction": np.array([3.0])}}, "friction"),
    ({"grid": "thrust-beta", "plants": ("bouncy",)}, "plant"),
])
def test_bad_sweeps(kwargs, match):
    with pytest.raises(ParameterError, match=match):
        run_sweep(**{"t_end": 0.1, **kwargs})


@pytest.mark.parametrize("text, n", [("0:1:5", 5), ("0.1,0.2", 2), ("3", 1)])
def test_parse_axis(text, n):
    assert parse_axis("thrust", text).size == n


@pytest.mark.parametrize("text", ["a:b:c", "0:1:0", "0:1:9999", "nan", ""])
def test_parse_axis_errors(text):
    with pytest.raises(ParameterError, match="thrust = "):
        parse_axis("thrust", text)


def test_parse_axis_says_the_count_is_out_of_range():
    with pytest.raises(ParameterError, match=r"N = 0 must be in 1\.\.500"):
        parse_axis("thrust", "80:90:0")


def test_sweeps_leave_the_given_and_the_default_params_unchanged(params):
    """A mass sweep runs other masses without changing the parameters it was given, or the defaults."""
    given, default = params.to_dict(), TransporterParams().to_dict()
    mass = np.array([20.0, 60.0])
    res = run_sweep("thrust-mass", params, axes={"thrust": np.array([90.0]), "base_mass": mass}, plants=("ideal",),
                    t_end=1.0)
    assert res.plants["ideal"]["distance"].shape == (2, 1)
    assert params.to_dict() == given and res.params.to_dict() == given
    assert TransporterParams().to_dict() == default
    run_sweep("thrust-mass", None, axes={"thrust": np.array([90.0]), "base_mass": mass}, plants=("ideal",), t_end=1.0)
    assert TransporterParams().to_dict() == default
