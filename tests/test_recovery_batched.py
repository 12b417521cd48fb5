"""Recovery of a controller the engine batches (the MPCs): one batch call per round of probes,
the verdicts of the run-by-run path."""

from __future__ import annotations

import copy

import pytest

import segctrl.recovery as recovery
import segctrl.simulate.closedloop as closedloop
from segctrl.recovery import evaluate, recovery_boundary


@pytest.fixture(scope="module")
def mpc_linear():
    from segctrl.controllers.registry import controller_from_design
    from segctrl.design import load_design

    d = load_design("mpc_linear")
    return controller_from_design(d), d.params


@pytest.fixture
def calls(monkeypatch):
    """Count the engine calls: batch (all probes of a round) and single runs."""
    n = {"batch": 0, "single": 0}
    batch, single = closedloop.simulate_batch, closedloop.simulate

    def counted_batch(*a, **k):
        n["batch"] += 1
        return batch(*a, **k)

    def counted_single(*a, **k):
        n["single"] += 1
        return single(*a, **k)

    monkeypatch.setattr(recovery, "simulate_batch", counted_batch)  # the names the recovery study calls
    monkeypatch.setattr(recovery, "simulate", counted_single)
    return n


def test_batched_probes_judge_like_the_run_by_run_path(mpc_linear, calls):
    ctrl, p = mpc_linear
    assert closedloop.is_batched(ctrl)
    stepped = copy.deepcopy(ctrl)
    stepped.batch_policy = lambda: None  # the engine then steps it run by run
    assert not closedloop.is_batched(stepped)
    # well inside, at, and just past the boundary (0.7523 recovered, 0.7687 too fast), and a tip
    values = [0.3, 0.7523196197452063, 0.7686743940874934, 0.9158673631680774]
    batch = evaluate(ctrl, p, "tilt", values)
    assert calls == {"batch": 1, "single": 0}
    one_by_one = evaluate(stepped, p, "tilt", values)
    assert calls == {"batch": 1, "single": len(values)}
    assert [q.recovered for q in batch] == [q.recovered for q in one_by_one] == [True, True, False, False]
    assert [q.failed for q in batch] == [q.failed for q in one_by_one]
    assert [q.tipped for q in batch] == [False, False, False, True]


def test_batched_search_one_call_per_round(mpc_linear, calls):
    """The report's search (6 steps, 3 bisections): 4 engine calls, no single run; the boundary
    the run-by-run search found (0.7523 / 0.7687 rad)."""
    ctrl, p = mpc_linear
    r = recovery_boundary(ctrl, p, "tilt", steps=6, refine_points=1, refine_rounds=3)
    assert calls == {"batch": 4, "single": 0}
    assert r.runs == 11 and r.monotone
    assert r.max_recovered == pytest.approx(0.7523196197452063, abs=1e-12)
    assert r.first_failure == pytest.approx(0.7686743940874934, abs=1e-12)


def test_another_plant_goes_run_by_run(mpc_linear, calls):
    """On a plant the engine does not batch (``plant`` given), each probe is one run."""
    from segctrl.plant.registry import make_plant

    ctrl, p = mpc_linear
    evaluate(ctrl, p, "tilt", [0.1], plant=make_plant("slip", p))
    assert calls == {"batch": 0, "single": 1}
