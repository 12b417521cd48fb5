"""The Monte Carlo over riders: declared uncertain keys, their own random streams, a campaign that rides."""

from __future__ import annotations

import json
import tomllib

import numpy as np
import pytest
from cli_support import run_main

from segctrl.design import DesignContext, parse_design
from segctrl.errors import DesignError
from segctrl.rider.settings import RIDER_CONSTRAINTS, RiderSettings
from segctrl.rider.wish import ride_time
from segctrl.robustness.campaign import base_scenario, batch_inputs, design_with_rider, run_campaign
from segctrl.robustness.executors import ProcessExecutor
from segctrl.robustness.sampling import draw_samples
from segctrl.robustness.store import ResultStore
from segctrl.robustness.uncertainty import KEYS, RIDER_KEYS, parse_uncertainty, rider_sampling

DESIGN = """
name = "ride_mc"
[controller]
type = "lqr"
inputs = "F_T"
discrete = true
dt = 0.01
max_state = [1000.0, 1000.0, 0.1, 0.5]
max_input = [100.0]

[rider]
gain = 0.08
lead = 0.5
lag = 0.0
speed_profile = { times = [0.0, 1.0], speed_kmh = [0.0, 7.2] }

[uncertainty]
rider_mass = { dist = "uniform", low = 50.0, high = 100.0 }
theta0 = { dist = "uniform", low = -0.05, high = 0.05 }

[scenario]
settle_time = 0.5           # s: short judgements, a short ride (its length: wish + these)
settle_hold = 0.2
tracking_settle_time = 0.3

[montecarlo]
samples = 4
seed = 3
t_end = 1.5                 # shorter than the ride (2 s): lengthened to it
"""
RIDE = 1.0 + 0.5 + 0.2 + 0.3  # the wish's last change, then tracking and settling judged (s)


def spec_of(table: dict) -> object:
    return parse_uncertainty(table, DesignContext("<test>", "uncertainty"))


def test_the_rider_keys_are_declared_with_the_rider_tables_ranges():
    for key, field in RIDER_KEYS.items():
        assert KEYS[key].range == RIDER_CONSTRAINTS[field]
    slots = [info.slot for info in KEYS.values()]
    assert len(set(slots)) == len(slots)
    with pytest.raises(DesignError, match="rider_delay"):
        spec_of({"rider_delay": {"dist": "uniform", "low": -0.1, "high": 0.2}})
    with pytest.raises(DesignError, match="rider_gain"):
        spec_of({"rider_gain": {"dist": "uniform", "low": 0.0, "high": 0.2}})  # a rider of no gain does not ride


def test_riders_draw_from_their_own_streams_seeded_and_deterministic():
    from segctrl.params import TransporterParams

    base = {"rider_mass": {"dist": "uniform", "low": 50.0, "high": 100.0},
            "gyro_bias": {"dist": "uniform", "low": -0.01, "high": 0.01}}
    riders = {**base, **rider_sampling(RiderSettings(gain=0.08, lag=0.0))}
    idx = np.arange(40)
    a = draw_samples(spec_of(base), TransporterParams(), 11, idx).columns
    b = draw_samples(spec_of(riders), TransporterParams(), 11, idx).columns
    c = draw_samples(spec_of(riders), TransporterParams(), 11, idx[::-1]).columns
    for key in a:  # sampling riders leaves every other key's values (and the noise seeds) as they were
        np.testing.assert_array_equal(a[key], b[key])
    for key in b:
        np.testing.assert_array_equal(b[key], c[key][::-1])  # a sample depends on (seed, index) only
    assert 0.10 <= b["rider_delay"].min() and b["rider_delay"].max() <= 0.25
    assert 0.04 <= b["rider_gain"].min() and b["rider_gain"].max() <= 0.16
    assert 0.0 <= b["rider_lag"].min() and b["rider_lag"].max() <= 0.5
    assert len(np.unique(b["rider_delay"])) == 40


def test_design_with_rider_writes_the_ride_into_the_text():
    design = design_with_rider(parse_design(DESIGN.replace("t_end = 1.5\n", ""), source="ride_mc.toml"))
    doc = tomllib.loads(design.text)
    assert doc["montecarlo"]["rider"] is True
    rider = design.section("rider")
    sc = base_scenario(design, doc["montecarlo"]["t_end"])
    assert doc["montecarlo"]["t_end"] == pytest.approx(ride_time(rider, sc.settle_time, sc.settle_hold,
                                                                 sc.tracking_settle_time))
    assert doc["uncertainty"]["rider_gain"] == {"dist": "uniform", "low": 0.04, "high": 0.16}
    assert set(RIDER_KEYS) <= set(doc["uncertainty"])
    assert sc.rider == rider
    fixed = design_with_rider(parse_design(DESIGN, source="ride_mc.toml"), delay=0.2, top_speed_kmh=12.0)
    doc = tomllib.loads(fixed.text)
    assert "rider_delay" not in doc["uncertainty"] and doc["rider"]["delay"] == 0.2
    assert doc["montecarlo"]["t_end"] == pytest.approx(RIDE)  # not the table's 1.5 s: the ride would be cut
    longer = design_with_rider(parse_design(DESIGN.replace("t_end = 1.5", "t_end = 60.0"), source="x"))
    assert tomllib.loads(longer.text)["montecarlo"]["t_end"] == 60.0  # a longer run of the table's stays
    declared = parse_design(DESIGN.replace("[scenario]", 'rider_lag = 0.2\n\n[scenario]'), source="x")
    assert tomllib.loads(design_with_rider(declared).text)["uncertainty"]["rider_lag"] == 0.2  # the design's


def test_each_sample_rides_with_its_own_rider():
    design = design_with_rider(parse_design(DESIGN, source="ride_mc.toml"))
    spec = design.section("uncertainty")
    samples = draw_samples(spec, design.params, 3, np.arange(3))
    _, bs = batch_inputs(samples, spec, base_scenario(design, RIDE))
    assert [r.delay for r in bs.riders] == samples.columns["rider_delay"].tolist()
    assert [r.gain for r in bs.riders] == samples.columns["rider_gain"].tolist()
    assert all(r.lead == 0.5 for r in bs.riders)  # the design's rider otherwise


@pytest.fixture(scope="module")
def campaign(tmp_path_factory):
    design = design_with_rider(parse_design(DESIGN, source="ride_mc.toml"))
    path = tmp_path_factory.mktemp("ride") / "serial.sqlite"
    res = run_campaign(design, store=path, chunk_size=2)
    with ResultStore.open(path) as db:
        rows = db.rows("lqr")
    return design, res, rows


def test_a_campaign_samples_riders(campaign):
    _, res, rows = campaign
    assert set(RIDER_KEYS) <= set(res.settings["uncertain"])
    assert len({r["rider_delay"] for r in rows}) == 4
    assert len({r["final_speed"] for r in rows}) == 4  # the riders ride differently
    assert all(r["final_speed"] > 0.3 for r in rows)  # and they ride: the wish is 2 m/s from 1 s on
    assert {r["speed_tracking"] for r in rows} <= {0, 1}  # the verdict's tracking of the wish, stored
    assert res.controllers["lqr"]["failed"]["speed_tracking"] == sum(r["speed_tracking"] for r in rows)


def test_a_campaign_over_riders_is_bit_identical_on_processes(campaign, tmp_path):
    design, _, rows = campaign
    path = tmp_path / "p.sqlite"
    with ProcessExecutor(2) as ex:
        run_campaign(design, store=path, chunk_size=2, executor=ex)
    with ResultStore.open(path) as db:
        assert db.rows("lqr") == rows


def test_montecarlo_rider_cli_and_the_rerun_of_a_sample(capsys, tmp_path):
    import shlex

    path = tmp_path / "ride_mc.toml"
    path.write_text(DESIGN.replace("samples = 4", "samples = 2"))
    store = str(tmp_path / "s.sqlite")
    out = run_main(capsys, "montecarlo", str(path), "--rider", "--rider-speed", "30", "--json", "--store", store)
    assert out.returncode == 0, out.stderr
    d = json.loads(out.stdout)
    assert set(RIDER_KEYS) <= set(d["settings"]["uncertain"])
    assert any("beyond the vehicle's top speed" in w for w in d["warnings"])
    worst = d["controllers"]["lqr"]["worst"][0]
    assert worst["simulate"] is None  # a sampled gain and lag: no simulate option sets them
    rerun = shlex.split(worst["rerun"])
    assert rerun[:2] == ["segctrl", "montecarlo"] and "--rider" in rerun and "--rider-delay" not in rerun
    again = run_main(capsys, *rerun[1:], "--store", store, "--json")  # the same campaign text: its store
    assert again.returncode == 0, again.stderr
    r = json.loads(again.stdout)
    assert r["parameters"]["rider_gain"] == worst["rider_gain"]
    assert r["metrics"]["final_speed"] == pytest.approx(r["stored_metrics"]["final_speed"], rel=1e-9)
    assert r["metrics"]["speed_tracking"] == r["stored_metrics"]["speed_tracking"]


@pytest.mark.parametrize(("args", "words"), [
    (("--rider-delay", "0.2"), "--rider-delay 0.2: sets the rider of --rider"),
    (("--rider", "--rider-delay", "2"), "rider delay = 2.0 s: must be in [0, 1] s"),
    (("--rider", "--rider-speed", "-95"), "rider top_speed_kmh = -95.0 km/h"),
])
def test_montecarlo_rider_bad_input_before_the_design_is_read(capsys, monkeypatch, args, words):
    import segctrl.design as design_module

    def never(*a, **k):
        raise AssertionError("read the design for bad input")

    monkeypatch.setattr(design_module, "load_design", never)
    out = run_main(capsys, "montecarlo", "robust", *args)
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and words in lines[0], out.stderr
