"""The build's worker processes: same results as in-process, lost workers, killed parents, probes."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from segctrl.report import ReportOptions, build_report
from segctrl.report.builder import SECTIONS

KEEP = ("controller_sections", "montecarlo_section", "recommendation_section")


def _build(tmp_path: Path, workers: int) -> dict:
    sections = [s for s in SECTIONS if s[1].split(":")[1] in KEEP]
    opts = ReportOptions(samples=4, nonlinear_samples=2, fast=True, svg=False, animation=False, strict=True,
                         workers=workers, controllers=("open_loop", "lqr", "mpc_linear"))
    return build_report(out_dir=tmp_path / f"w{workers}", options=opts, quiet=True, sections=sections).summary


@pytest.fixture(scope="module")
def both(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("bg")
    return _build(tmp, 2), _build(tmp, 0)


def test_worker_results_equal_in_process_results(both):
    bg, inproc = (s["sections"] for s in both)
    # the MPC's scenario runs, recovery searches and Monte Carlo samples ran on the workers
    assert bg["controller-mpc_linear"]["scenarios"] == inproc["controller-mpc_linear"]["scenarios"]
    assert bg["recommendation"]["controllers"] == inproc["recommendation"]["controllers"]
    assert bg["montecarlo"]["controllers"] == inproc["montecarlo"]["controllers"]
    rec = bg["recommendation"]["controllers"]["mpc_linear"]
    assert rec["mc_samples"] == 2 and rec["max_theta0"] > 0.3 and rec["max_push"] > 0
    assert bg["controller-mpc_linear"]["solve_time_ms"]["steps"] > 0


def test_lost_worker_is_recomputed_here_once(monkeypatch):
    from segctrl.report.background import Background, Gathered

    computed: list[int] = []  # the computations in this process, counted
    monkeypatch.setattr(sys.modules[__name__], "_COMPUTED_HERE", computed)
    bg = Background(1)
    try:
        job = bg.submit(_dies_in_a_worker, 21)
        assert job.resolve() == 42
        assert computed == [21]  # the worker died: recomputed here
        assert job.resolve() == 42
        # a job shared by two results (as the report's runs and their summary share their parts)
        both = [Gathered({"a": job}, lambda d: d["a"] + 1), Gathered({"a": job}, lambda d: d["a"] - 1)]
        assert [g.resolve() for g in both] == [43, 41]
        assert computed == [21]  # computed exactly once
    finally:
        bg.close()


#: Arguments of the computations of :func:`_dies_in_a_worker` in the test process (replaced per test).
_COMPUTED_HERE: list[int] = []


def _dies_in_a_worker(x: int) -> int:
    import multiprocessing

    if multiprocessing.parent_process() is not None:
        os._exit(3)  # the worker dies as if killed
    _COMPUTED_HERE.append(x)
    return 2 * x


def test_workers_exit_when_the_build_is_killed(tmp_path):
    (tmp_path / "slowsec.py").write_text(textwrap.dedent("""
        import json, time
        from pathlib import Path
        def slow(ctx):
            pids = list(ctx.background.pool._processes)
            Path(ctx.out_dir.parent, "pids.json").write_text(json.dumps(pids))
            time.sleep(60)
    """))
    code = textwrap.dedent(f"""
        from segctrl.report import ReportOptions, build_report
        if __name__ == "__main__":
            build_report(out_dir={str(tmp_path / "r")!r}, quiet=True,
                         options=ReportOptions(samples=0, fast=True, controllers=("open_loop", "mpc_linear")),
                         sections=[("slow", "slowsec:slow"),
                                   ("c", "segctrl.report.sections.controllers:controller_sections")])
    """)
    (tmp_path / "run.py").write_text(code)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(tmp_path), str(Path(__file__).parents[1]),
                                                       os.environ.get("PYTHONPATH", "")]))
    proc = subprocess.Popen([sys.executable, str(tmp_path / "run.py")], env=env)
    pids_file = tmp_path / "pids.json"
    try:
        deadline = time.monotonic() + 90
        while not pids_file.exists():
            assert proc.poll() is None and time.monotonic() < deadline, "build did not reach the slow section"
            time.sleep(0.05)
        pids = json.loads(pids_file.read_text())
        assert pids, "no worker processes were started"
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
        deadline = time.monotonic() + 30
        alive = pids
        while alive and time.monotonic() < deadline:
            time.sleep(0.2)
            alive = [p for p in pids if _alive(p)]
        assert not alive, f"worker processes {alive} outlived the killed build"
    finally:
        if proc.poll() is None:
            proc.kill()


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie (exited, not yet reaped by init) counts as gone
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(")")[-1].split()[0] != "Z"
    except OSError:
        return False


def test_tilt_probe_is_the_static_bound(params):
    from segctrl.controllers.lq import LQR
    from segctrl.controllers.registry import controller_from_design
    from segctrl.design import load_design
    from segctrl.report.sections.recovery import THETA_MAX, tilt_probe

    root = Path(__file__).resolve().parents[1]
    a1 = params.base_mass + params.wheel_inertia / params.wheel_radius**2 + params.rider_mass
    lqr = LQR(params)  # F_T only
    assert tilt_probe(lqr, params) == pytest.approx(np.arctan(lqr.limits_.thrust_max / (a1 * params.gravity)))
    d = load_design(root / "designs" / "mpc_linear.toml")
    mpc = controller_from_design(d, params)  # F_T + beta
    lim = mpc.limits_
    expect = np.arctan(lim.thrust_max / (a1 * params.gravity)) + lim.beta_max
    assert tilt_probe(mpc, params) == pytest.approx(min(expect, THETA_MAX))


def test_slip_plant_campaign_runs_the_mpc_on_the_workers(tmp_path):
    # --plant slip: the design text carries the plant to the workers; the MPC runs its first samples there
    sections = [s for s in SECTIONS if s[1].endswith(":montecarlo_section")]
    opts = ReportOptions(samples=2, nonlinear_samples=1, fast=True, svg=False, strict=True, plant="slip",
                         controllers=("open_loop", "lqr", "mpc_linear"))
    mc = build_report(out_dir=tmp_path / "r", options=opts, quiet=True, sections=sections).summary[
        "sections"]["montecarlo"]
    assert {k: v["samples"] for k, v in mc["controllers"].items()} == {"open_loop": 2, "lqr": 2, "lqr+kalman": 2,
                                                                       "mpc_linear": 1, "mpc_linear+kalman": 1}
    assert mc["controllers"]["open_loop"]["upright"] == 0 and mc["controllers"]["lqr"]["upright"] == 2


def test_submit_per_key_sends_args_key_extras_and_plant(monkeypatch):
    from types import SimpleNamespace

    import segctrl.report.sections.responses as responses
    from segctrl.report.sections.responses import submit_per_key

    sent = []
    bg = SimpleNamespace(submit=lambda fn, *a: sent.append((fn, a)) or len(sent))
    ctx = SimpleNamespace(background=bg, options=SimpleNamespace(plant="ideal"), default_plant=True)
    monkeypatch.setattr(responses, "rebuild_args", lambda e: ("text", "src", "name", e.params))
    e = SimpleNamespace(params="P")
    parts = submit_per_key(ctx, e, max, ("tilt", "push"), lambda k: (len(k),))
    assert parts == {"tilt": 1, "push": 2}
    assert sent == [(max, (("text", "src", "name", "P"), "tilt", 4, None)),
                    (max, (("text", "src", "name", "P"), "push", 4, None))]
    assert submit_per_key(ctx, e, max, ("a",)) == {"a": 3} and sent[-1][1][1:] == ("a", None)
    alone = SimpleNamespace(background=None, options=ctx.options, default_plant=True)
    assert submit_per_key(alone, e, max, ("a",)) is None
    monkeypatch.setattr(responses, "rebuild_args", lambda e: None)
    assert submit_per_key(ctx, e, max, ("a",)) is None
