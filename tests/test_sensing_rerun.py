"""``segctrl montecarlo --rerun IDX`` of a controller on an estimator (a label such as ``lqr+kalman``
of a campaign run with ``--estimator``) reproduces the stored row of that label bit for bit."""

from __future__ import annotations

import json
import shlex

import numpy as np
import pytest

from segctrl.cli import main

DESIGN = """
name = "sensing_rerun"
[controller]
type = "lqr"
[uncertainty]
rider_mass = { dist = "uniform", low = 45.0, high = 100.0 }
theta0 = { dist = "uniform", low = -0.05, high = 0.05 }
gyro_bias = { dist = "normal", mean = 0.0, std = 0.02 }
encoder_counts = { dist = "integers", low = 30, high = 120 }
imu_tilt = { dist = "uniform", low = -0.02, high = 0.02 }
encoder_dropout_time = 1.0
encoder_dropout_length = { dist = "uniform", low = 0.1, high = 0.6 }
[montecarlo]
samples = 6
seed = 11
t_end = 3.0
"""


@pytest.fixture(scope="module")
def campaign(tmp_path_factory):
    root = tmp_path_factory.mktemp("rerun")
    path = root / "sensing_rerun.toml"
    path.write_text(DESIGN)
    store = root / "mc.sqlite"
    code = main(["montecarlo", str(path), "--estimator", "none,kalman,complementary", "--store", str(store),
                 "--json"])
    assert code == 0
    return path, store


def _stored_rows(store, label):
    from segctrl.robustness.store import ResultStore

    with ResultStore.open(store) as db:
        return {r["idx"]: {m: r[m] for m in db.metrics} for r in db.rows(label, order=(("idx", False),))}


def _num(v):
    """A JSON value back as the store's number (the CLI writes infinities as "inf")."""
    return float(v) if v in ("inf", "-inf", "nan") else v


@pytest.mark.parametrize("label", ["lqr+kalman", "lqr+complementary"])
def test_rerun_of_a_loop_on_an_estimator_equals_the_stored_row(campaign, capsys, label):
    path, store = campaign
    capsys.readouterr()
    rows = _stored_rows(store, label)
    assert sorted(rows) == list(range(6))
    for idx, stored in rows.items():
        assert main(["montecarlo", str(path), "--rerun", str(idx), "--controllers", label, "--store", str(store),
                     "--json"]) == 0
        d = json.loads(capsys.readouterr().out)
        assert d["controller"] == label
        assert {k: _num(v) for k, v in d["stored_metrics"].items()} == stored
        for key, value in stored.items():  # bit for bit, every stored metric
            got = _num(d["metrics"][key])
            assert got == value or (isinstance(value, float) and np.isnan(value) and np.isnan(got)), (idx, key)


def test_the_printed_rerun_line_of_a_loop_on_an_estimator_works(campaign, capsys):
    """The worst-sample command a campaign prints for ``lqr+kalman`` runs and matches its row."""
    path, store = campaign
    capsys.readouterr()
    assert main(["montecarlo", str(path), "--estimator", "none,kalman,complementary", "--store", str(store),
                 "--json"]) == 0  # the stored, complete campaign: its summary without recomputing
    worst = json.loads(capsys.readouterr().out)["controllers"]["lqr+kalman"]["worst"][0]
    argv = shlex.split(worst["rerun"])[1:]
    assert "--controllers" in argv and argv[argv.index("--controllers") + 1] == "lqr+kalman"
    assert main([*argv, "--store", str(store), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["metrics"]["max_abs_theta"] == worst["max_abs_theta"]
    assert d["parameters"]["gyro_bias"] == worst["gyro_bias"]


def test_the_samples_differ_in_their_sensors(campaign):
    """The rows depend on the sampled sensors: a re-run on the nominal sensors would not match them."""
    from segctrl.design import load_design
    from segctrl.robustness.campaign import base_scenario, batch_inputs, campaign_controllers, rerun_sample
    from segctrl.robustness.sampling import draw_samples
    from segctrl.simulate.closedloop import simulate_batch

    path, store = campaign
    design = load_design(path)
    res, sample, choice = rerun_sample(design, 2, "lqr+kalman")
    assert choice.label == "lqr+kalman" and sample["encoder_counts"] != 90
    loop = campaign_controllers(design, ["design"], ["kalman"])[0][1]
    spec = design.section("uncertainty")
    samples = draw_samples(spec, design.params, 11, np.array([2]))
    params, bs = batch_inputs(samples, spec, base_scenario(design, 3.0))
    nominal = simulate_batch(loop, params, bs, chunk_size=1)  # the design's sensors for every run
    assert nominal.metrics["max_abs_theta"][0] != res.metrics["max_abs_theta"]
    assert res.metrics["max_abs_theta"] == _stored_rows(store, "lqr+kalman")[2]["max_abs_theta"]


def test_rerun_of_an_unknown_estimator_label_is_refused(campaign, capsys):
    path, _ = campaign
    capsys.readouterr()
    assert main(["montecarlo", str(path), "--rerun", "0", "--controllers", "lqr+kalmann"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "lqr+kalmann" in err
