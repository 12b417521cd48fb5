"""Benchmark: the default report (every controller, a 1,000-sample Monte Carlo per controller).

    python benchmarks/report.py [--quick] [--cold] [--samples N] [--nonlinear-samples N] [--workers N] [--json]

Builds the full default report -- what ``segctrl report`` with no arguments builds --
into a temporary directory and reports the wall time, from before segctrl is imported to
the published page. Target on a 2-core machine: <= 60 s, first run on a fresh clone
included: ``--cold`` points numba's on-disk cache at an empty temporary folder
(``NUMBA_CACHE_DIR``) for this process and its workers, so every kernel is compiled as on a
fresh clone. --json prints at least "elapsed_s", "cpu_s" (this process and its workers: on a
busy machine the wall time grows, the CPU time much less; the load averages at the start and
the end are beside them), and "mc_samples_run", the Monte Carlo samples each controller ran:
1,000 for every linear controller (batch engine) and for both MPCs (batched over the runs of
a chunk), the report's budgets (``BATCHED_SAMPLE_BUDGET`` and ``SAMPLE_BUDGETS`` in
``segctrl/report/sections/montecarlo.py``). The defaults follow the
report's: ``--nonlinear-samples`` defaults to that behaviour, a number sets both MPCs' count.
Baseline in the same run: ``--workers 0`` (everything in one process) with ``--baseline``.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from _machine import machine  # benchmarks/ is this script's folder (sys.path[0])

TARGET_S = 60.0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument("--samples", type=int, default=1000, help="Monte Carlo samples per controller (default 1000)")
    ap.add_argument("--nonlinear-samples", type=int, default=None,
                    help="Monte Carlo samples of the MPCs (default: the report's: --samples, within the "
                         "report's budgets)")
    ap.add_argument("--workers", type=int, default=2, help="report worker processes (default 2)")
    ap.add_argument("--quick", action="store_true", help="100 samples, 4 for the MPCs, no SVG (a smoke run)")
    ap.add_argument("--cold", action="store_true",
                    help="an empty numba cache (a temporary NUMBA_CACHE_DIR): the first run on a fresh clone")
    ap.add_argument("--baseline", action="store_true",
                    help="also build with --workers 0 (all in one process) and report the speedup")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--out", metavar="DIR", help="keep the report in DIR (default: a temporary folder)")
    args = ap.parse_args(argv)

    if args.quick:
        args.samples = min(args.samples, 100)
        args.nonlinear_samples = min(args.nonlinear_samples if args.nonlinear_samples is not None else 4, 4)
    load_start = os.getloadavg()[0]
    cold = tempfile.TemporaryDirectory(prefix="segctrl-numba-cold-") if args.cold else None
    if cold is not None:  # before numba is imported here or in a worker (spawned: they inherit it)
        os.environ["NUMBA_CACHE_DIR"] = cold.name
    t0 = time.perf_counter()
    from segctrl.report import ReportOptions, build_report

    opts = ReportOptions(samples=args.samples, nonlinear_samples=args.nonlinear_samples, workers=args.workers,
                         svg=not args.quick)
    with tempfile.TemporaryDirectory() as tmp:
        out_dir = Path(args.out) if args.out else Path(tmp) / "default"
        res = build_report(out_dir=out_dir, options=opts, quiet=args.json)
        elapsed = time.perf_counter() - t0
        size = (res.out_dir / "index.html").stat().st_size
        n_fig = len(list((res.out_dir / "figures").iterdir()))
    secs = res.summary["sections"]
    ru_self, ru_kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = ru_self.ru_utime + ru_self.ru_stime + ru_kids.ru_utime + ru_kids.ru_stime
    mc = secs.get("montecarlo", {}).get("controllers", {})
    out = {
        "benchmark": "report",
        "samples_per_controller": args.samples,
        "nonlinear_samples": args.nonlinear_samples,
        "mc_samples_run": {k: v.get("samples") for k, v in mc.items()},
        "mc_budget_limited": secs.get("montecarlo", {}).get("budget_limited", []),
        "workers": args.workers,
        "elapsed_s": elapsed,
        "build_s": res.summary["elapsed_s"],
        "target_s": TARGET_S,
        "meets_target": elapsed <= TARGET_S,
        # "partial" sections are complete: their not-applicable parts (no loop to analyse for the open
        # loop and the MPCs) say so; a failed or unavailable section is not
        "complete": all(v["status"] in ("ok", "partial") for v in secs.values()),
        "cpus": os.cpu_count(),
        "cpu_s": cpu,
        # the split: this process (the sections, the figures, the linear controllers' Monte Carlo) and
        # its workers (the MPCs' runs, recovery searches and Monte Carlo): balanced, the wall time is
        # about cpu_s / 2 on 2 cores
        "cpu_main_s": ru_self.ru_utime + ru_self.ru_stime,
        "cpu_workers_s": ru_kids.ru_utime + ru_kids.ru_stime,
        "cold_numba_cache": bool(args.cold),
        "load_average_1min_at_start": load_start,
        "load_average_1min_at_end": os.getloadavg()[0],
        "machine": machine(),
        "index_html_bytes": size,
        "figure_files": n_fig,
        "sections": {k: v["status"] for k, v in secs.items()},
        "section_timings_s": res.summary["section_timings_s"],
        # this process's CPU per section (its Monte Carlo thread included), beside the wall times
        "section_cpu_s": res.summary.get("section_cpu_s"),
        # the time the main process waited for its workers (0: the workers were never the slower side)
        "background_wait_s": res.summary.get("background_wait_s"),
        # the workers' CPU per kind of job (scenario runs, recovery searches, ...); the rest of
        # cpu_workers_s is the Monte Carlo's chunks
        "background_jobs_cpu_s": res.summary.get("background_jobs_cpu_s"),
        "figure_render_cpu_s": res.summary.get("figure_render_cpu_s"),
        "failed_sections": res.failed,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
    }
    if args.baseline:
        cmd = [sys.executable, str(Path(__file__).resolve()), "--json", "--workers", "0",
               "--samples", str(args.samples)]
        if args.nonlinear_samples is not None:
            cmd += ["--nonlinear-samples", str(args.nonlinear_samples)]
        if args.quick:
            cmd.append("--quick")
        if args.cold:
            cmd.append("--cold")
        base = json.loads(subprocess.run(cmd, capture_output=True, text=True, check=True).stdout)
        out["baseline_workers_0"] = {k: base[k] for k in ("elapsed_s", "cpu_s", "meets_target")}
        out["speedup_vs_workers_0"] = base["elapsed_s"] / elapsed
    if cold is not None:
        cold.cleanup()
    if args.json:
        json.dump(out, sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        print(f"default report, {args.samples} Monte Carlo samples per controller: {elapsed:.1f} s "
              f"(target <= {TARGET_S:.0f} s: {'met' if out['meets_target'] else 'MISSED'}), "
              f"{n_fig} figure files, index.html {size / 1e6:.2f} MB"
              + ("" if out["complete"] else " -- INCOMPLETE: some sections not available on this build"))
        print(f"  Monte Carlo samples run: {out['mc_samples_run']} (limited by the report's time budget: "
              f"{', '.join(out['mc_budget_limited']) or 'none'})")
        if args.baseline:
            b = out["baseline_workers_0"]
            print(f"  baseline --workers 0 (one process): {b['elapsed_s']:.1f} s wall, {b['cpu_s']:.1f} s CPU; "
                  f"speedup {out['speedup_vs_workers_0']:.2f}x")
        load = out["load_average_1min_at_end"]
        print(f"  CPU time {cpu:.1f} s (this process and its workers); load average {load_start:.1f} at the "
              f"start, {load:.1f} at the end on {os.cpu_count()} CPUs (other jobs slow the wall time)"
              + ("; numba cache empty at the start (--cold)" if args.cold else ""))
        for name, t in out["section_timings_s"].items():
            print(f"  {t:7.2f} s  {name}  [{secs_status(secs, name)}]")
    return 0


def secs_status(secs: dict, title: str) -> str:
    for v in secs.values():
        if v.get("title") == title:
            return v["status"]
    return "-"


if __name__ == "__main__":
    sys.exit(main())
