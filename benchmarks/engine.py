"""Benchmark: the batch closed-loop engine against python-control's input_output_response.

    python benchmarks/engine.py [--quick] [--json] [--runs N] [--pc-runs M]

10,000 closed-loop runs of 10 s (LQR of designs/lqr.toml at 100 Hz, RK4 at 1 ms) on the
nonlinear plant, from random initial tilts (uniform +-0.2 rad) and rider masses (uniform
40-110 kg), through :func:`segctrl.simulate.simulate_batch` (numba kernel where numba is
installed, chunks of 4096). In the same run, python-control 0.10's
``input_output_response`` on the same closed loop -- the nonlinear plant as an ``nlsys``
with the same state-feedback gain (continuous, saturated at F_max), 10 s, output at 1 kHz
(10,001 points), its default solver -- over a smaller count, and the numpy kernel on a
subset; and the LQG loop of designs/lqg.toml (the same dLQR on a Kalman filter fed by the simulated
IMU and encoders) on the same samples. Targets on a 2-core machine: >= 3,000 runs/s, >= 300x
python-control per run, and LQG >= 0.5 x the state-feedback rate ("lqg_ratio_vs_state_feedback").

The machine's load (1-minute load average) is printed with the numbers: on a shared machine
wall-clock rates are lower bounds of what an idle one gives; the CPU-time figures
("runs_per_cpu_s", "cpu_ratio_vs_python_control") are less sensitive to the load.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

TARGET_RUNS_PER_S = 3000.0
TARGET_RATIO = 300.0
#: The LQG loop (IMU + encoders + Kalman filter) against the state-feedback LQR, same run.
TARGET_LQG_RATIO = 0.5


def _batch(n: int, seed: int = 0):
    from segctrl.params import BatchParams, TransporterParams
    from segctrl.simulate import BatchScenario

    rng = np.random.default_rng(seed)
    masses = rng.uniform(40.0, 110.0, n)
    base = TransporterParams()
    params = BatchParams(**{f: np.full(n, v) for f, v in base.to_dict().items()} | {"rider_mass": masses})
    return params, BatchScenario(n=n, t_end=10.0, theta0=rng.uniform(-0.2, 0.2, n))


def _python_control(controller, params, theta0: float, t_end: float = 10.0):
    """One python-control run of the same closed loop; returns (wall s, CPU s, t, theta(t) at 1 kHz)."""
    import control as ct

    from segctrl.plant.ideal import ideal_rhs

    form = controller.linear_form()
    gain = form.Dc[0, :4]  # u_F = gain @ x  (static state feedback, no controller state)
    f_max = controller.limits_.thrust_max

    def updfcn(t, x, u, p):
        F = np.clip(gain @ x, -f_max, f_max)
        return ideal_rhs(x, np.array([F, 0.0]), params)

    sys_cl = ct.nlsys(updfcn, None, states=4, inputs=0, outputs=4, name="closed_loop")
    T = np.linspace(0.0, t_end, round(t_end * 1000) + 1)
    t0, c0 = time.perf_counter(), time.process_time()
    resp = ct.input_output_response(sys_cl, T, 0, X0=[0.0, 0.0, theta0, 0.0])
    return time.perf_counter() - t0, time.process_time() - c0, T, resp.states[2]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument("--quick", action="store_true", help="1,000 runs and 3 python-control runs")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--runs", type=int, default=None, help="engine runs (default 10,000; 1,000 with --quick)")
    ap.add_argument("--pc-runs", type=int, default=None, help="python-control runs (default 10; 3 with --quick)")
    ap.add_argument("--engine", choices=("auto", "numpy", "numba"), default="auto")
    ap.add_argument("--chunk-size", type=int, default=4096)
    args = ap.parse_args(argv)
    n = args.runs or (1000 if args.quick else 10000)
    n_pc = args.pc_runs or (3 if args.quick else 10)
    n_np = min(n, 500 if args.quick else 2000)

    import control

    from segctrl.controllers import controller_from_design
    from segctrl.design import load_design
    from segctrl.simulate import Scenario, simulate, simulate_batch

    design = load_design(ROOT / "designs" / "lqr.toml")
    ctrl = controller_from_design(design)
    load_before = os.getloadavg()[0]

    # first call: compilation (or loading the on-disk cache)
    params, bs = _batch(8, seed=1)
    t0 = time.perf_counter()
    simulate_batch(ctrl, params, bs, engine=args.engine)
    first_call_s = time.perf_counter() - t0

    params, bs = _batch(n)
    c0 = time.process_time()
    res = simulate_batch(ctrl, params, bs, engine=args.engine, chunk_size=args.chunk_size)
    engine_cpu_s = time.process_time() - c0
    runs_per_s = n / res.elapsed_s

    # the LQG loop (same dLQR on a Kalman filter fed by IMU + encoders: designs/lqg.toml), in the same run
    from segctrl.estimation.settings import loop_from_design

    lqg = loop_from_design(load_design(ROOT / "designs" / "lqg.toml"))
    simulate_batch(lqg, *_batch(8, seed=1), engine=args.engine)  # compile / load the sensed kernel
    res_lqg = simulate_batch(lqg, params, bs, engine=args.engine, chunk_size=args.chunk_size)
    lqg_runs_per_s = n / res_lqg.elapsed_s

    p_np, b_np = _batch(n_np, seed=2)
    res_np = simulate_batch(ctrl, p_np, b_np, engine="numpy", chunk_size=args.chunk_size)
    numpy_runs_per_s = n_np / res_np.elapsed_s

    # python-control on the same closed loop (nominal and sampled rider masses and tilts)
    pc_times, pc_cpu, diffs = [], [], []
    for i in range(n_pc):
        p_i = params[i]
        th0 = float(bs.theta0[i])
        dt_pc, cpu_pc, T, th_pc = _python_control(ctrl, p_i, th0)
        pc_times.append(dt_pc)
        pc_cpu.append(cpu_pc)
        ours = simulate(ctrl, p_i, Scenario(t_end=10.0, theta0=th0))
        diffs.append(float(np.max(np.abs(np.interp(ours.t, T, th_pc) - ours.states[:, 2]))))
    pc_s_per_run = float(np.median(pc_times))
    load_after = os.getloadavg()[0]
    out = {
        "benchmark": "engine",
        "runs": n,
        "engine": res.engine,
        "chunk_size": args.chunk_size,
        "elapsed_s": res.elapsed_s,
        "runs_per_s": runs_per_s,
        "s_per_run": res.elapsed_s / n,
        "first_call_s": first_call_s,
        "cpu_s_per_run": engine_cpu_s / n,
        "runs_per_cpu_s": n / engine_cpu_s,
        "upright_fraction": res.upright_fraction,
        "lqg_runs_per_s": lqg_runs_per_s,
        "lqg_ratio_vs_state_feedback": lqg_runs_per_s / runs_per_s,
        "lqg_upright_fraction": res_lqg.upright_fraction,
        "numpy_runs": n_np,
        "numpy_runs_per_s": numpy_runs_per_s,
        "python_control_version": control.__version__,
        "python_control_runs": n_pc,
        "python_control_s_per_run": pc_s_per_run,
        "python_control_s_per_run_all": pc_times,
        "ratio_vs_python_control": pc_s_per_run * runs_per_s,
        "python_control_cpu_s_per_run": float(np.median(pc_cpu)),
        "cpu_ratio_vs_python_control": float(np.median(pc_cpu)) / (engine_cpu_s / n),
        "numpy_ratio_vs_python_control": pc_s_per_run * numpy_runs_per_s,
        "max_theta_diff_vs_python_control_rad": max(diffs),
        "targets": {"runs_per_s": TARGET_RUNS_PER_S, "ratio_vs_python_control": TARGET_RATIO,
                    "lqg_ratio_vs_state_feedback": TARGET_LQG_RATIO},
        "meets_targets": bool(runs_per_s >= TARGET_RUNS_PER_S and pc_s_per_run * runs_per_s >= TARGET_RATIO),
        "cpus": os.cpu_count(),
        "load_avg_1min": [load_before, load_after],
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
    }
    if args.json:
        json.dump(out, sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        print(f"engine ({res.engine}): {n} runs of 10 s in {res.elapsed_s:.2f} s = {runs_per_s:,.0f} runs/s "
              f"(target {TARGET_RUNS_PER_S:,.0f}); first call {first_call_s:.2f} s")
        print(f"engine CPU time: {1e3 * engine_cpu_s / n:.3f} ms per run ({n / engine_cpu_s:,.0f} runs per CPU-second)")
        print(f"LQG (Kalman filter on IMU + encoders, designs/lqg.toml): {lqg_runs_per_s:,.0f} runs/s = "
              f"{out['lqg_ratio_vs_state_feedback']:.2f} x the state-feedback LQR (target {TARGET_LQG_RATIO})")
        print(f"numpy kernel: {numpy_runs_per_s:,.0f} runs/s over {n_np} runs")
        print(f"python-control {control.__version__} input_output_response: {1e3 * pc_s_per_run:.1f} ms/run "
              f"(median of {n_pc}); ratio {out['ratio_vs_python_control']:,.0f}x (target {TARGET_RATIO:.0f}x)")
        print(f"max |theta| difference, sampled 100 Hz engine vs continuous python-control loop: "
              f"{out['max_theta_diff_vs_python_control_rad']:.2e} rad")
        print(f"peak RSS {out['peak_rss_mb']:.0f} MB; load average {load_before:.1f} -> {load_after:.1f} "
              f"on {os.cpu_count()} CPUs")
    return 0


if __name__ == "__main__":
    sys.exit(main())
