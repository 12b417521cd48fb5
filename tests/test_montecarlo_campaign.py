"""Campaigns on the closed-loop engine: determinism, comparison, kill-and-resume, CLI."""

from __future__ import annotations

import io
import json
import os
import signal
import subprocess
import sys
import time
from contextlib import redirect_stdout
from pathlib import Path

import pytest
from mc_support import DESIGN

from segctrl.design import parse_design
from segctrl.robustness.campaign import METRIC_COLUMNS, run_campaign
from segctrl.robustness.executors import ProcessExecutor, SerialExecutor
from segctrl.robustness.store import ResultStore, StoreError

TESTS = Path(__file__).parent
ROOT = TESTS.parent


@pytest.fixture(scope="module")
def design(tmp_path_factory):
    path = tmp_path_factory.mktemp("mc") / "mc_test.toml"
    path.write_text(DESIGN)
    return parse_design(DESIGN, source=str(path))


def rows_of(path, controller="lqr"):
    with ResultStore.open(path) as db:
        return db.rows(controller)


@pytest.fixture(scope="module")
def reference(design, tmp_path_factory):
    """An uninterrupted serial run in one chunk: the results every other run must equal."""
    path = tmp_path_factory.mktemp("ref") / "ref.sqlite"
    res = run_campaign(design, store=path, chunk_size=24)
    return path, res


def test_metric_columns_are_the_engines():
    from segctrl.simulate.metrics import METRIC_NAMES

    assert METRIC_COLUMNS == (*METRIC_NAMES, "loop_spectral_radius", "overspeed", "runaway", "not_settled",
                              "settle_unjudged", "unstable_loop", "ok")


def test_reference_campaign_is_plausible(reference):
    path, res = reference
    s = res.controllers["lqr"]
    assert res.samples == 24 and s["samples"] == 24 and res.ran == 24
    lo, hi = s["ci95"]
    assert lo <= s["upright_fraction"] <= hi
    # the design is harsh (theta0 up to 0.3 rad, 150 N limits, shoves of 150 N): some riders fall, not all
    assert 0 < s["tipped"] < 24
    rows = rows_of(path)
    assert [r["idx"] for r in rows] == list(range(24))
    assert all(set(METRIC_COLUMNS) <= set(r) for r in rows)
    worst = s["worst"][0]
    assert worst["tipped"] == 1 and worst["simulate"].startswith("segctrl simulate ")
    assert "--push" in worst["simulate"] and "--plant-set rider_mass=" in worst["simulate"]
    assert worst["rerun"].startswith("segctrl montecarlo ") and f"--rerun {worst['idx']}" in worst["rerun"]
    assert set(s["failure_by_parameter"]) >= {"rider_mass", "theta0", "com_height", "push0_force"}


@pytest.mark.parametrize("chunk_size", [5])
def test_bit_identical_across_chunk_sizes(design, reference, tmp_path, chunk_size):
    path = tmp_path / "c.sqlite"
    run_campaign(design, store=path, chunk_size=chunk_size)
    assert rows_of(path) == rows_of(reference[0])


def test_bit_identical_on_local_processes(design, reference, tmp_path):
    path = tmp_path / "p.sqlite"
    with ProcessExecutor(2) as ex:
        run_campaign(design, store=path, chunk_size=8, executor=ex)
    assert rows_of(path) == rows_of(reference[0])


def test_bit_identical_on_a_dask_cluster_given_its_address(design, reference, tmp_path, capsys):
    distributed = pytest.importorskip("distributed", reason="dask.distributed not installed")
    from segctrl.cli import main

    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False, protocol="tcp",
                                  host="127.0.0.1", dashboard_address=None) as cluster:
        path = tmp_path / "d.sqlite"
        code = main(["montecarlo", design.source, "--executor", "dask", "--scheduler", cluster.scheduler_address,
                     "--store", str(path), "--chunk-size", "6", "--json"])
        assert code == 0
        d = json.loads(capsys.readouterr().out)
        assert d["executor"] == {"executor": "dask", "workers": 2, "scheduler": cluster.scheduler_address}
    assert rows_of(path) == rows_of(reference[0])


def test_same_samples_for_every_controller(design, tmp_path):
    path = tmp_path / "two.sqlite"
    res = run_campaign(design, store=path, samples=12, chunk_size=6, controllers=["design", "open_loop"])
    assert list(res.controllers) == ["lqr", "open_loop"]
    with ResultStore.open(path) as db:
        assert db.count("lqr") == db.count("open_loop") == 12
        assert db.conn.execute("SELECT COUNT(*) FROM samples").fetchone()[0] == 12
    # the report's open loop keeps no rider upright; feedback keeps most
    assert res.controllers["open_loop"]["upright_fraction"] == 0.0
    assert res.controllers["lqr"]["upright_fraction"] > 0.5


# ----------------------------------------------------------------------------- resume
KILL_SCRIPT = """
import signal
import sys
# Ctrl-C raises KeyboardInterrupt even when this test runs where SIGINT is ignored (a background job)
signal.signal(signal.SIGINT, signal.default_int_handler)
from segctrl.design import parse_design
from segctrl.robustness.campaign import run_campaign
text = open(sys.argv[1]).read()
run_campaign(parse_design(text, source=sys.argv[1]), store=sys.argv[2], chunk_size=4,
             evaluator="mc_support:slow_evaluate", resume=True)
"""


def _env():
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), str(TESTS), env.get("PYTHONPATH", "")])
    env["MC_SLOW"] = "1.0"  # 4 chunks (4 s) still to run when the kill is sent: room for a loaded machine
    return env


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGINT], ids=["SIGKILL", "Ctrl-C"])
def test_killed_then_resume_equals_uninterrupted(design, reference, tmp_path, sig):
    store = tmp_path / "killed.sqlite"
    proc = subprocess.Popen([sys.executable, "-c", KILL_SCRIPT, design.source, str(store)], env=_env(),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 120
    done = 0
    try:
        while time.monotonic() < deadline and proc.poll() is None:
            if store.exists():
                try:
                    with ResultStore.open(store) as db:
                        done = db.count("lqr")
                except (StoreError, Exception):
                    done = 0
                if done >= 8:
                    break
            time.sleep(0.05)
        assert proc.poll() is None, f"campaign ended before the kill: {proc.communicate()}"
        os.kill(proc.pid, sig)
    finally:
        proc.wait(timeout=30)
    if sig == signal.SIGKILL:
        assert proc.returncode == -signal.SIGKILL
    else:  # KeyboardInterrupt unwinds through the open transaction (rolled back)
        assert proc.returncode != 0 and b"KeyboardInterrupt" in proc.stderr.read()
    with ResultStore.open(store) as db:
        n_killed = db.count("lqr")
    assert 8 <= n_killed < 24 and n_killed % 4 == 0  # whole chunks only
    res = run_campaign(design, store=store, chunk_size=4, evaluator="mc_support:slow_evaluate", resume=True)
    assert res.resumed and res.ran == 24 - n_killed
    assert rows_of(store) == rows_of(reference[0])


def test_resume_refuses_another_campaign_and_extends_samples(design, reference, tmp_path):
    import shutil

    store = tmp_path / "r.sqlite"
    shutil.copy(reference[0], store)
    with pytest.raises(StoreError, match="another campaign: seed"):
        run_campaign(design, store=store, seed=8, resume=True)
    with pytest.raises(StoreError, match="another campaign: seed"):
        run_campaign(design, store=store, seed=8)
    with pytest.raises(StoreError, match=r"samples \(stored 24, now 30\): pass --resume"):
        run_campaign(design, store=store, samples=30)
    same = run_campaign(design, store=store)  # the identical complete campaign: its stored result
    assert same.stored and same.ran == 0 and same.controllers["lqr"] == reference[1].controllers["lqr"]
    again = run_campaign(design, store=store, resume=True)
    assert again.ran == 0 and again.controllers["lqr"] == reference[1].controllers["lqr"]
    more = run_campaign(design, store=store, resume=True, samples=30, chunk_size=6)
    assert more.ran == 6 and more.controllers["lqr"]["samples"] == 30
    assert rows_of(store)[:24] == rows_of(reference[0])


# ----------------------------------------------------------------------------- CLI
def test_cli_json(design, reference, tmp_path):
    from segctrl.cli import main

    out = io.StringIO()
    store = tmp_path / "cli.sqlite"
    with redirect_stdout(out):
        code = main(["montecarlo", design.source, "--store", str(store), "--controllers", "design,open_loop",
                     "--samples", "8", "--json", "--export", str(tmp_path / "all.csv")])
    assert code == 0
    d = json.loads(out.getvalue())
    assert d["samples"] == 8 and d["elapsed_s"] > 0
    for name in ("lqr", "open_loop"):
        c = d["controllers"][name]
        assert 0.0 <= c["ci95"][0] <= c["upright_fraction"] <= c["ci95"][1] <= 1.0
    assert rows_of(store) == rows_of(reference[0])[:8]
    assert (tmp_path / "all.csv").read_text().count("\n") == 1 + 16


def test_cli_errors_are_one_line(design, tmp_path, capsys):
    from segctrl.cli import main

    assert main(["montecarlo", design.source, "--controllers", "lqq", "--store", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "did you mean 'lqr'" in err
    assert main(["montecarlo", design.source, "--executor", "serial", "--scheduler", "tcp://x:1"]) == 2
    assert "scheduler = 'tcp://x:1': needs the dask executor" in capsys.readouterr().err
    assert main(["montecarlo", design.source, "--samples", "0"]) == 2


def test_rerun_alone_reproduces_the_stored_sample(design, reference, capsys):
    """The worst sample, re-run alone by its printed command, gives the stored metrics."""
    import shlex

    from segctrl.cli import main

    path, res = reference
    worst = res.controllers["lqr"]["worst"][0]
    argv = [*shlex.split(worst["rerun"])[1:], "--store", str(path), "--json"]
    assert main(argv) == 0
    d = json.loads(capsys.readouterr().out)
    got, stored = d["metrics"], d["stored_metrics"]
    assert got["tipped"] == bool(stored["tipped"]) and got["tip_direction"] == stored["tip_direction"]
    for k in ("time_upright", "max_abs_theta", "peak_thrust", "control_energy", "final_x", "max_speed"):
        assert got[k] == pytest.approx(stored[k], rel=1e-9, abs=1e-12), k
    assert got["ok"] == stored["ok"] and got["runaway"] == stored["runaway"]
    assert d["parameters"]["rider_mass"] == worst["rider_mass"]


def test_simulate_line_reproduces_the_stored_sample(reference, capsys):
    """The printed ``segctrl simulate`` line (plant perturbed, controller designed on the nominal
    transporter, full scenario) gives the stored metrics."""
    import shlex

    from segctrl.cli import main

    worst = reference[1].controllers["lqr"]["worst"]
    for w in (worst[0], worst[-1]):  # a tipped and the least bad of the kept samples
        assert main(shlex.split(w["simulate"])[1:]) == 0
        got = json.loads(capsys.readouterr().out)
        assert got["tipped"] == bool(w["tipped"])
        for k in ("time_upright", "max_abs_theta", "peak_thrust"):
            assert got[k] == pytest.approx(w[k], rel=1e-9, abs=1e-12), k


def test_serial_executor_lets_the_engine_use_every_core():
    assert SerialExecutor().task_threads is None
    assert ProcessExecutor(2).task_threads == 1


def test_non_vectorizable_controller_runs_per_sample(design, reference, tmp_path, monkeypatch):
    """A controller without a linear form (as the MPCs) goes through the engine's per-run path in small
    chunks, and gives the vectorized kernel's results."""
    from segctrl.controllers import registry
    from segctrl.robustness import campaign

    monkeypatch.setitem(registry.CONTROLLER_TYPES, "lqr_step", "mc_support:StepLQR")
    chunks = []
    real = campaign.run_task
    monkeypatch.setattr(campaign, "run_task", lambda task: chunks.append(len(task["indices"])) or real(task))
    own = design.section("controller")
    step_design = parse_design(DESIGN.replace('type = "lqr"', 'type = "lqr_step"'), source=design.source)
    path = tmp_path / "step.sqlite"
    run_campaign(step_design, store=path, samples=6, controllers=["design"], chunk_size=8)
    assert own.type == "lqr" and chunks == [campaign.NONLINEAR_CHUNK, 6 - campaign.NONLINEAR_CHUNK]
    got, ref = rows_of(path, "lqr_step"), rows_of(reference[0])[:6]
    for a, b in zip(got, ref, strict=True):
        assert a["tipped"] == b["tipped"]
        for k in ("time_upright", "max_abs_theta", "peak_thrust", "control_energy"):
            assert a[k] == pytest.approx(b[k], rel=1e-9, abs=1e-12)


def test_spawned_workers_set_their_thread_variables_to_one():
    from segctrl.robustness.executors import spawn_pool

    assert "SEGCTRL_TEST_THREADS" not in os.environ
    pool = spawn_pool(1, ("SEGCTRL_TEST_THREADS",))
    try:
        assert pool.submit(os.getenv, "SEGCTRL_TEST_THREADS").result(timeout=60) == "1"
        assert pool.submit(os.getenv, "NUMBA_NUM_THREADS").result(timeout=60) == os.environ.get("NUMBA_NUM_THREADS")
    finally:
        pool.shutdown()


def test_ok_fraction_beside_upright_fraction(reference):
    from segctrl.robustness.metrics import wilson_interval

    path, res = reference
    s = res.controllers["lqr"]
    ok = sum(r["ok"] for r in rows_of(path))
    assert s["ok"] == ok and s["ok_fraction"] == ok / s["samples"]
    assert s["ok_ci95"] == list(wilson_interval(ok, s["samples"]))
    assert s["ok_fraction"] <= s["upright_fraction"]


def test_a_store_from_before_the_verdict_is_not_resumed(design, reference, tmp_path):
    import shutil

    path, _ = reference
    old = tmp_path / "old.sqlite"
    shutil.copy(path, old)
    with ResultStore.open(old) as db:  # as a store written before the verdict columns were stored
        db.set_meta("metrics", json.dumps([m for m in db.metrics if m not in ("ok", "runaway")]))
    with pytest.raises(StoreError, match=r"before the run verdict.*lacks runaway, ok"):
        run_campaign(design, store=old, chunk_size=24, resume=True)
