"""Benchmark: ``segctrl sweep`` (one batch per plant) against one solve_ivp run per grid point.

    python benchmarks/sweep.py [--quick] [--json]

The thrust-beta grid (31 x 26 = 806 open-loop runs, t_end 10 s, fixed step 1 ms: RK4 on the
ideal plant, ROS2 on the slip plant) through :func:`segctrl.sweep.run_sweep`. In the same run,
the baseline a user would write -- a Python loop of single runs with scipy's solve_ivp
(DOP853 rtol 1e-8 on the ideal plant, with the tip event; Radau rtol 1e-6 on the stiff slip
plant) -- over a sample of the grid points, timed per run. No speed target is set; the
numbers are recorded. The 1-minute load average is printed: on a shared machine wall-clock
rates are lower bounds.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def _baseline(plant_name: str, points: list[tuple[float, float]], t_end: float) -> float:
    from scipy.integrate import solve_ivp

    from segctrl.plant.registry import make_plant

    plant = make_plant(plant_name)

    def tip(t, s):
        return abs(s[2]) - np.pi / 2

    tip.terminal = True  # type: ignore[attr-defined]
    method, rtol = ("DOP853", 1e-8) if plant_name == "ideal" else ("Radau", 1e-6)
    t0 = time.perf_counter()
    for f, b in points:
        u = np.array([f, b])
        solve_ivp(lambda t, s, u=u: plant.rhs(s, u), (0.0, t_end), plant.initial_state(), method=method,
                  rtol=rtol, atol=1e-9, events=tip)
    return (time.perf_counter() - t0) / len(points)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="11 x 11 grid, 4 baseline points")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    from segctrl.sweep import run_sweep

    nx, ny, nb = (11, 11, 4) if args.quick else (31, 26, 12)
    thrust, beta = np.linspace(0.0, 150.0, nx), np.linspace(-0.05, 0.2, ny)
    t_end = 10.0
    res = run_sweep("thrust-beta", axes={"thrust": thrust, "beta": beta}, t_end=t_end)
    rng = np.random.default_rng(0)
    pts = [(float(rng.choice(thrust)), float(rng.choice(beta))) for _ in range(nb)]
    out = {"grid": f"{nx}x{ny}", "runs": nx * ny, "t_end": t_end, "step": 1e-3,
           "load_average_1min": os.getloadavg()[0]}
    for name in ("ideal", "slip"):
        el = res.elapsed_s[name]
        base = _baseline(name, pts, t_end)
        out[name] = {"sweep_s": el, "runs_per_s": nx * ny / el, "solve_ivp_s_per_run": base,
                     "ratio_vs_solve_ivp_loop": base * nx * ny / el,
                     "upright_fraction": float(np.mean(~res.plants[name]["tipped"]))}
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        for name in ("ideal", "slip"):
            o = out[name]
            print(f"{name}: {out['runs']} runs in {o['sweep_s']:.2f} s ({o['runs_per_s']:.0f} runs/s); "
                  f"solve_ivp loop {1e3 * o['solve_ivp_s_per_run']:.1f} ms/run -> x{o['ratio_vs_solve_ivp_loop']:.1f}")
        print(f"load average {out['load_average_1min']:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
