"""Monte Carlo on the slip plant: slip metrics stored and summarized; batch-independence of runs."""

from __future__ import annotations

import json
import sqlite3

import numpy as np

from segctrl.cli import main
from segctrl.design import load_design
from segctrl.plant.registry import design_with_plant, plant_spec
from segctrl.plant.slip import SLIP_SPEED_THRESHOLD, SlipPlant
from segctrl.plant.slip_params import SlipParams

DESIGN = """
name = "mc_slip"
[controller]
type = "lqr"
inputs = "F_T"
discrete = true
dt = 0.01
max_state = [1.0, 1.0, 0.1, 0.5]
max_input = [100.0]
[uncertainty]
rider_mass = { dist = "uniform", low = 41.5, high = 111.5 }
wheel_radius = { dist = "uniform", low = 0.122, high = 0.130 }
theta0 = { dist = "uniform", low = -0.15, high = 0.15 }
x_dot0 = { dist = "uniform", low = -0.5, high = 0.5 }
[montecarlo]
samples = 12
seed = 3
t_end = 2.0
chunk_size = 6
controllers = ["design"]
"""


def test_montecarlo_plant_slip_stores_and_summarizes_slip(tmp_path, capsys):
    f = tmp_path / "mc_slip.toml"
    f.write_text(DESIGN + '[plant]\nfriction_kinetic = 0.05\nfriction_static = 0.0625\n')
    store = tmp_path / "s.sqlite"
    assert main(["montecarlo", str(f), "--plant", "slip", "--store", str(store), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    s = out["controllers"]["lqr"]
    assert s["slip"]["runs_with_slip"] >= 6          # on ice the ideal-model LQR skids
    assert 0 < s["slip"]["slip_fraction"] <= 1 and s["slip"]["max_slip_speed_p95"] > 1.0
    cols = [r[1] for r in sqlite3.connect(store).execute("pragma table_info(results)")]
    assert {"max_slip_speed", "slip_time", "slip_events", "ground_x"} <= set(cols)


def test_design_with_plant_rewrites_the_table(tmp_path):
    f = tmp_path / "d.toml"
    f.write_text(DESIGN + '[plant]\ntype = "ideal"\nfriction_kinetic = 0.05\nfriction_static = 0.0625\n'
                 'motor_stall_torque = "inf"\n')
    d = design_with_plant(load_design(str(f)), "slip")
    spec = plant_spec(d)
    assert spec.type == "slip" and spec.params.friction_kinetic == 0.05 and np.isinf(spec.params.motor_stall_torque)
    assert d.text.count("[plant]") == 1 and d.section("montecarlo").samples == 12


def test_runs_do_not_depend_on_their_batch(params):
    """A run's result is the same alone or in a batch with other wheel radii and speeds (regression:
    a step that jumped across the friction knee produced slip bursts that depended on the batch)."""
    from segctrl.params import BatchParams

    rng = np.random.default_rng(0)
    n = 12
    radius = rng.uniform(0.122, 0.130, n)
    bp = BatchParams(**{k: (radius if k == "wheel_radius" else np.full(n, v)) for k, v in params.to_dict().items()})
    plant = SlipPlant(bp, SlipParams())
    s0 = np.array([plant.initial_state(0.05, v) for v in rng.uniform(-0.5, 0.5, n)])  # mean-R wheel rates
    u = np.tile([20.0, 0.0], (n, 1))
    alone = SlipPlant(params.replace(wheel_radius=float(radius[3])), SlipParams())
    s, s1 = s0.copy(), s0[3].copy()
    for _ in range(300):
        s = plant.step(s, u, 0.0, 1e-3)
        s1 = alone.step(s1, u[3], 0.0, 1e-3)
    assert np.max(np.abs(plant.slip_speed(s))) < SLIP_SPEED_THRESHOLD
    assert np.allclose(s[3], s1, rtol=1e-12, atol=1e-12)


def test_initial_slip_relaxes_without_a_burst(params):
    plant = SlipPlant(params, SlipParams())
    for v0 in (0.005, 0.01, 0.05, 0.5):
        s = plant.initial_state(0.0, 0.3)
        s[5] += v0 / params.wheel_radius
        peak = 0.0
        for _ in range(50):
            s = plant.step(s, np.array([20.0, 0.0]), 0.0, 1e-3)
            peak = max(peak, abs(float(plant.slip_speed(s))))
        assert peak <= v0 + 1e-9 and abs(float(plant.slip_speed(s))) < 1e-3


def test_run_campaign_plant_keyword(tmp_path):
    from segctrl.design import parse_design
    from segctrl.robustness.campaign import run_campaign

    d = parse_design(DESIGN + '[plant]\nfriction_kinetic = 0.05\nfriction_static = 0.0625\n', source="mc.toml")
    ideal = run_campaign(d, samples=4, store=tmp_path / "i.sqlite")
    slip = run_campaign(d, samples=4, store=tmp_path / "s.sqlite", plant="slip")
    assert "slip" not in ideal.controllers["lqr"] and "slip" in slip.controllers["lqr"]
