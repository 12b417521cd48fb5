"""Benchmark: the design studio's time from a settings change to the recomputed views (server side).

    python benchmarks/studio.py [--quick] [--json] [--repeats N]

For each shipped controller type, a change of the rider mass (51.5 <-> 80 kg: the controller
is redesigned) is applied to a :class:`segctrl.studio.model.StudioSession` and everything
the page shows is recomputed and handed to the page's Bokeh models:

- ``check``: the change through the design parser and the controller's checks (redesign);
- ``views``: gains, poles, margins (``segctrl design``'s report), Bode and Nyquist data of the
  loop on the states (the page shows them as soon as they are ready);
- ``output_feedback``: for a design on an estimator, the loop on the sensors as ``segctrl
  design`` reports it (poles of controller and estimator, margins at the plant input with the
  estimator in the loop, Bode and Nyquist), computed after the views;
- ``views+responses``: the views, the loop on sensors and the three nonlinear runs (tilt, push,
  ride) with their verdicts, side by side on two threads as the page computes them
  (:func:`segctrl.studio.model.recompute`);
- ``page``: writing those results into the page's data sources (a Bokeh document, no browser).

``total`` is their sum per change (median and max over the repeats), ``total_cpu`` the
process's CPU time for it (both threads; less sensitive to the machine's load). The quick Monte Carlo
(300 samples of the campaign ``robust``'s uncertainty) is timed on its own. Targets on 2
cores: total <= 200 ms for a linear controller, Monte Carlo <= 2 s; the MPCs are reported
without a target (the page shows their progress). The estimator case ``lqg`` (the dLQR on a
steady-state Kalman filter, the shipped design ``lqg``) is measured against the same 200 ms.
Side by side, in the same run, the baseline the studio replaces: editing the TOML and
rerunning ``segctrl design FILE --json`` and ``segctrl simulate FILE --theta0 0.2 --json``
(two fresh processes).

The studio computes on one BLAS thread (:mod:`segctrl.studio.blas`), as the page does.
The 1-minute load average is printed with the numbers: on a shared machine the times are
upper bounds of what an idle one gives.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

TARGET_LINEAR_S = 0.200
TARGET_MC_S = 2.0
LINEAR = ("lqr", "lqi_speed", "pole_placement", "pid_beta", "pid_cascade")
#: Linear controllers on an estimator (the shipped design lqg: the dLQR on a Kalman filter).
ESTIMATOR = ("lqg",)
NONLINEAR = ("mpc_linear",)


def _page(session):
    """A studio page on a bare Bokeh document (no server, no browser), or None without Bokeh."""
    try:
        from bokeh.document import Document
    except ImportError:
        return None
    from segctrl.studio.app import StudioPage

    class _Quiet(StudioPage):
        def _recompute(self) -> None:  # the benchmark drives the computations itself
            pass

    return _Quiet(Document(), lambda: session)


def time_changes(design: str, repeats: int) -> dict:
    """Per-phase times (s) of ``repeats`` rider-mass changes of one shipped design."""
    from segctrl.studio.model import StudioSession, linear_views, recompute, responses

    s = StudioSession(design)
    page = _page(s)
    # warm-up: the engine's compiled kernel loads, caches fill
    linear_views(s.design, s.controller, s.loop)
    responses(s.design, s.loop)
    phases: dict[str, list[float]] = {"check": [], "views": [], "output_feedback": [], "views+responses": [],
                                      "page": [], "total": [], "total_cpu": []}
    for i in range(repeats):
        c0 = time.process_time()
        t0 = time.perf_counter()
        err = s.set("transporter.rider_mass", "80.0" if i % 2 == 0 else "51.5")
        assert err is None, err
        t1 = time.perf_counter()
        marks: list[float] = []
        views, resp = recompute(s.design, s.controller, s.loop,
                                on_views=lambda _v, m=marks: m.append(time.perf_counter()),
                                on_output_feedback=lambda _of, m=marks: m.append(time.perf_counter()))
        t2, t2b = marks
        t3 = time.perf_counter()
        if page is not None:
            page._show_views(views)
            page._show_output_feedback(views["output_feedback"])
            page._show_responses(resp)
        t4 = time.perf_counter()
        c4 = time.process_time()
        for k, v in zip(phases, (t1 - t0, t2 - t1, t2b - t2, t3 - t1, t4 - t3, t4 - t0, c4 - c0), strict=True):
            phases[k].append(v)
    if page is not None:
        page.close()
    return {k: {"median_s": statistics.median(v), "max_s": max(v)} for k, v in phases.items()}


def time_montecarlo(repeats: int) -> dict:
    from segctrl.studio.model import MC_SAMPLES, StudioSession, quick_montecarlo

    s = StudioSession("lqr")
    quick_montecarlo(s.design, s.controller, samples=20)  # warm-up
    times, res = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        res = quick_montecarlo(s.design, s.controller)
        times.append(time.perf_counter() - t0)
    return {"samples": MC_SAMPLES, "median_s": statistics.median(times), "max_s": max(times),
            "ok_fraction": res["ok_fraction"] if res else None}


def time_cli_baseline(repeats: int) -> dict:
    """Edit the file and rerun the two commands, as without the studio (fresh processes)."""
    from segctrl.design import shipped_designs

    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    text = shipped_designs()["lqr"].read_text()
    times = []
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "edited.toml"
        for i in range(repeats):
            t0 = time.perf_counter()
            path.write_text(text.replace("rider_mass = 51.5", f"rider_mass = {80.0 if i % 2 == 0 else 51.5}"))
            for cmd in (["design", str(path), "--json"], ["simulate", str(path), "--theta0", "0.2", "--json"]):
                subprocess.run([sys.executable, "-m", "segctrl", *cmd], check=True, capture_output=True, env=env)
            times.append(time.perf_counter() - t0)
    return {"commands": "segctrl design FILE --json; segctrl simulate FILE --theta0 0.2 --json",
            "median_s": statistics.median(times), "max_s": max(times)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer repeats, LQR, PID and LQG only (a smoke test)")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--repeats", type=int, default=None, help="changes per controller (default 20, quick 3)")
    args = ap.parse_args(argv)
    repeats = args.repeats or (3 if args.quick else 20)
    linear = ("lqr", "pid_beta") if args.quick else LINEAR
    out: dict = {"load_avg_1min": os.getloadavg()[0], "cpus": os.cpu_count(), "repeats": repeats,
                 "target_linear_s": TARGET_LINEAR_S, "target_montecarlo_s": TARGET_MC_S, "controllers": {}}
    for name in linear:
        out["controllers"][name] = {"linear": True, **time_changes(name, repeats)}
    for name in ESTIMATOR:
        out["controllers"][name] = {"linear": True, "estimator": "kalman", **time_changes(name, repeats)}
    for name in () if args.quick else NONLINEAR:
        out["controllers"][name] = {"linear": False, **time_changes(name, max(2, repeats // 5))}
    out["montecarlo"] = time_montecarlo(2 if args.quick else 5)
    out["baseline_cli"] = time_cli_baseline(1 if args.quick else 3)
    worst = max(out["controllers"][n]["total"]["median_s"] for n in linear)
    out["linear_worst_median_s"] = worst
    out["meets_targets"] = bool(worst <= TARGET_LINEAR_S and out["montecarlo"]["median_s"] <= TARGET_MC_S)
    est = max(out["controllers"][n]["total"]["median_s"] for n in ESTIMATOR)
    out["estimator_worst_median_s"] = est
    out["estimator_meets_linear_target"] = bool(est <= TARGET_LINEAR_S)
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    print(f"studio: settings change -> recomputed views (server side), {repeats} changes each; "
          f"load {out['load_avg_1min']:.2f} on {out['cpus']} CPUs")
    for name, r in out["controllers"].items():
        parts = ", ".join(f"{k} {1e3 * r[k]['median_s']:.0f}" for k in ("check", "views", "output_feedback",
                                                                         "views+responses", "page"))
        target = f" (target {1e3 * TARGET_LINEAR_S:.0f} ms)" if r["linear"] else " (no target: progress shown)"
        if r.get("estimator"):
            name = f"{name}+{r['estimator']}"
        print(f"  {name:15s} total median {1e3 * r['total']['median_s']:6.0f} ms, max {1e3 * r['total']['max_s']:6.0f}"
              f" ms{target}; {parts} ms; CPU {1e3 * r['total_cpu']['median_s']:.0f} ms (both threads)")
    mc = out["montecarlo"]
    print(f"  quick Monte Carlo ({mc['samples']} samples): median {mc['median_s']:.2f} s, max {mc['max_s']:.2f} s "
          f"(target {TARGET_MC_S:g} s)")
    b = out["baseline_cli"]
    print(f"  baseline, edit the file and rerun {b['commands']}: median {b['median_s']:.2f} s")
    print("meets targets" if out["meets_targets"] else "MISSES a target")
    print(f"on an estimator ({', '.join(ESTIMATOR)}): worst median {1e3 * est:.0f} ms, "
          + ("meets the 200 ms target" if out["estimator_meets_linear_target"] else "MISSES the 200 ms target"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
