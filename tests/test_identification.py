"""segctrl.identification: grey-box estimation recovers a known truth, with honest intervals.

The logs are made by segctrl's own simulator (``simulate --save-trajectory``) on designs/lqg.toml's
sensors (gyro with bias and bias walk, accelerometer, 90-count encoders), the plant carrying an
80 kg rider with his COM at 0.9 m, the controller designed for the report's rider. The 50-seed
coverage run is ``python benchmarks/identify.py``; here a few seeds.
"""

from __future__ import annotations

import contextlib
import io
import math
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from identify import TRUTH, simulated_log

import segctrl
from segctrl.errors import ParameterError
from segctrl.identification import identify, read_log

PARAMS = ["rider_mass", "com_height"]


@pytest.fixture(scope="module")
def ride(tmp_path_factory):
    return simulated_log(tmp_path_factory.mktemp("ident") / "ride.csv", 0, 8.0)


@pytest.fixture(scope="module")
def fit(ride):
    return identify(ride, "lqg", PARAMS)


def test_truth_within_the_95_percent_intervals(fit):
    for name, truth in TRUTH.items():
        lo, hi = fit.ci95[name]
        assert fit.identifiable[name], fit.reasons[name]
        assert lo <= truth <= hi, (name, fit.ci95[name])
        assert hi - lo < 0.2 * truth  # and narrow enough to mean something
    assert abs(fit.nuisance["gyro_bias"] - 0.008727) < 2e-3  # the design's bias, found


def test_json_keys(fit):
    out = fit.to_json()
    for key in ("estimates", "std_errors", "ci95", "nrmse", "residual_whiteness", "identifiable", "elapsed_s"):
        assert key in out
    assert set(out["identifiable"]["reasons"]) == set(PARAMS)
    assert set(out["nrmse"]) == {"fit", "validation"}
    assert set(out["nrmse"]["fit"]) == {"encoder", "gyro", "accel_t", "accel_n"}
    assert 0.0 <= out["residual_whiteness"]["channels"]["gyro"]["p_value"] <= 1.0
    assert any("true-state columns" in n for n in out["notes"])
    assert out["elapsed_s"] > 0


def test_the_module_is_named_apart_from_the_function():
    import segctrl.identification as mod

    assert segctrl.identify is mod.identify
    assert callable(segctrl.identify) and mod.__name__ == "segctrl.identification"


@pytest.mark.parametrize("end", [0, 1])
def test_estimates_do_not_depend_on_the_start(ride, fit, end):
    start = {n: fit.bounds[n][end] for n in PARAMS}
    other = identify(ride, "lqg", PARAMS, start=start)
    for n in PARAMS:
        assert other.estimates[n] == pytest.approx(fit.estimates[n], rel=1e-4), (n, start)


def _states_log(path, *extra):
    """A ride of the report's LQR design (no sensors: the states measured), noise-free."""
    from segctrl.cli import main

    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        assert main(["simulate", "lqr", "--t-end", "6", "--scenario-set", "noise_std=[0, 0, 0, 0]",
                     "--save-trajectory", str(path), *extra]) == 0
    return path


def test_a_parameter_the_log_does_not_excite_is_not_identifiable(tmp_path):
    # standing still, nothing moves: no parameter is excited, none is given a value
    res = identify(_states_log(tmp_path / "still.csv"), "lqr", ["wheel_inertia", "rider_mass"])
    assert res.identifiable == {"wheel_inertia": False, "rider_mass": False}
    assert res.estimates == {"wheel_inertia": None, "rider_mass": None}
    assert all("does not excite" in r for r in res.reasons.values())


def test_a_design_without_sensors_fits_the_measured_states(tmp_path):
    res = identify(_states_log(tmp_path / "tilt.csv", "--theta0", "0.1", "--plant-set", "rider_mass=70"), "lqr",
                   ["rider_mass"])
    assert res.channels == ("x_meas", "x_dot_meas", "theta_meas", "theta_dot_meas")
    assert res.estimates["rider_mass"] == pytest.approx(70.0, rel=1e-6)
    assert res.nuisance == {}


def test_confounded_parameters_rank_deficient_and_the_other_refitted(ride):
    # base mass and wheel inertia enter only through M + Io/R^2 + Mu: one direction of two
    design = segctrl.load_design("lqg").with_params(**TRUTH)  # the rider known
    res = identify(ride, design, ["base_mass", "wheel_inertia"])
    assert res.identifiable["wheel_inertia"] is False
    assert "rank-deficient" in res.reasons["wheel_inertia"]
    assert res.identifiable["base_mass"] and "held" in res.reasons["base_mass"]
    lo, hi = res.ci95["base_mass"]
    assert lo <= 35.0 <= hi, res.ci95


@pytest.mark.slow
def test_coverage_over_a_few_seeds(tmp_path):
    # the benchmark's 50 seeds give the coverage figure; here 2 further seeds of its 12 s logs must cover
    for seed in (51, 52):
        res = identify(simulated_log(tmp_path / f"r{seed}.csv", seed, 12.0), "lqg", PARAMS)
        for n, v in TRUTH.items():
            assert res.ci95[n][0] <= v <= res.ci95[n][1], (seed, n, res.ci95[n])


def test_identified_params_and_design(fit):
    p = fit.identified_params()
    assert p.rider_mass == pytest.approx(fit.estimates["rider_mass"])
    assert p.base_mass == 35.0


def test_log_from_a_mapping(ride):
    log = read_log(ride, segctrl.load_design("lqg").section("sensors"))
    assert log.dt == pytest.approx(0.01)
    assert set(log.channels) == {"encoder", "gyro", "accel_t", "accel_n"}
    data = {"t": log.t, "F_T": log.thrust, "beta": log.beta, **log.channels}
    again = read_log(data, segctrl.load_design("lqg").section("sensors"))
    assert np.array_equal(again.channels["gyro"], log.channels["gyro"])


def test_a_gap_is_split_over_with_a_warning(ride):
    sensors = segctrl.load_design("lqg").section("sensors")
    log = read_log(ride, sensors)
    keep = np.ones(len(log), bool)
    keep[400:403] = False
    data = {"t": log.t[keep], "F_T": log.thrust[keep], "beta": log.beta[keep],
            **{k: v[keep] for k, v in log.channels.items()}}
    cut = read_log(data, sensors)
    assert cut.pieces == [(0, 400), (400, len(log) - 3)]
    assert any("gap" in n for n in cut.notes)


@pytest.mark.parametrize("change, match", [
    (lambda d: d.pop("t"), "no time column 't'"),
    (lambda d: d.pop("F_T"), "no input column 'F_T'"),
    (lambda d: d["t"].__setitem__(5, d["t"][3]), "row 6, column 't'.*time must rise"),
    (lambda d: d["F_T"].__setitem__(9, math.nan), "row 10, column 'F_T'"),
    (lambda d: d["F_T"].__setitem__(9, math.inf), "row 10, column 'F_T'"),
    (lambda d: d.pop("gyro"), "no column for gyro"),
    (lambda d: d["t"].__setitem__(slice(50, None), d["t"][50:] + 0.0037), "not a whole number"),
])
def test_bad_logs(ride, change, match):
    sensors = segctrl.load_design("lqg").section("sensors")
    log = read_log(ride, sensors)
    data = {"t": log.t.copy(), "F_T": log.thrust.copy(), "beta": log.beta.copy(),
            **{k: v.copy() for k, v in log.channels.items()}}
    change(data)
    with pytest.raises(ParameterError, match=match):
        read_log(data, sensors)


def test_bad_requests(ride):
    with pytest.raises(ParameterError, match="rider_mas"):
        identify(ride, "lqg", ["rider_mas"])
    with pytest.raises(ParameterError, match="bounds com_height = 2:1"):
        identify(ride, "lqg", PARAMS, bounds={"com_height": (2.0, 1.0)})
    sensors = segctrl.load_design("lqg").section("sensors")
    log = read_log(ride, sensors)
    short = {"t": log.t[:150], "F_T": log.thrust[:150], **{k: v[:150] for k, v in log.channels.items()}}
    with pytest.raises(ParameterError, match="too short"):
        identify(short, "lqg", PARAMS)
