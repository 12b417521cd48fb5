"""Coverage and speed of ``segctrl identify`` on simulated ride logs with a known truth.

Each seed rides ``designs/lqg.toml`` (its sensors: gyro with bias and bias walk, accelerometer,
90-count encoders) with a rider in the loop, the plant carrying an 80 kg rider with his COM at
0.9 m (the controller designed for the report's 51.5 kg, 1.0 m), the sensor noise drawn from the
seed. rider_mass and com_height are identified from each log; the 95 % intervals' coverage of the
truth is counted, and the time of a 60 s log at 100 Hz measured once.

    python benchmarks/identify.py [--quick] [--json]

--quick: 5 seeds of 12 s and no 60 s timing (the full run: 50 seeds of 12 s). --params NAME,...: the
parameters fitted and counted (default rider_mass,com_height; rider_inertia, the report's 20 kg m^2 in
the plant, may be added).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import sys
import tempfile
import time
from pathlib import Path

TRUTH = {"rider_mass": 80.0, "com_height": 0.9}
#: The true values of the other parameters one may fit (the plant's: the report's).
PLANT = {"rider_inertia": 20.0}


def simulated_log(path: Path, seed: int, t_end: float, *, rider: bool = True) -> Path:
    """A ride on lqg with the true rider of :data:`TRUTH`, written as ``simulate --save-trajectory`` writes it."""
    from segctrl.cli import main

    argv = ["simulate", "lqg", "--t-end", str(t_end), "--scenario-set", f"noise_seed={seed}",
            "--save-trajectory", str(path), "--json"]
    argv += [a for k, v in TRUTH.items() for a in ("--plant-set", f"{k}={v}")]
    if rider:
        argv.append("--rider")
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        code = main(argv)
    if code != 0:
        raise RuntimeError(f"simulate failed ({code}): {' '.join(argv)}")
    return path


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--params", default=",".join(TRUTH), help="the parameters fitted (comma-separated)")
    args = ap.parse_args(argv)
    truth = {k: {**TRUTH, **PLANT}[k] for k in args.params.split(",")}
    from segctrl.identification import identify

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from _machine import machine

    seeds = range(5 if args.quick else 50)
    runs = []
    with tempfile.TemporaryDirectory() as tmp:
        for seed in seeds:
            log = simulated_log(Path(tmp) / f"ride{seed}.csv", seed, 12.0)
            res = identify(log, "lqg", list(truth))
            runs.append({"seed": seed, "estimates": res.estimates, "ci95": res.ci95, "elapsed_s": res.elapsed_s,
                         "covered": {k: bool(res.ci95[k] is not None and res.ci95[k][0] <= v <= res.ci95[k][1])
                                     for k, v in truth.items()}})
            if not args.json:
                print(f"seed {seed:2d}: " + ", ".join(
                    f"{k} {res.estimates[k]:.4g} [{res.ci95[k][0]:.4g}, {res.ci95[k][1]:.4g}]"
                    if res.ci95[k] is not None else f"{k} not identifiable" for k in truth)
                    + f"  ({res.elapsed_s:.1f} s)", flush=True)
        timing = None
        if not args.quick:
            log = simulated_log(Path(tmp) / "ride60.csv", 1000, 60.0)
            t0 = time.perf_counter()
            res = identify(log, "lqg", list(truth))
            timing = {"log_s": 60.0, "rate_hz": 100.0, "params": list(truth), "wall_s": time.perf_counter() - t0,
                      "estimates": res.estimates, "ci95": res.ci95}
    coverage = {k: sum(r["covered"][k] for r in runs) / len(runs) for k in truth}
    out = {"seeds": len(runs), "log_s": 12.0, "truth": truth, "coverage": coverage,
           "mean_fit_s": sum(r["elapsed_s"] for r in runs) / len(runs), "timing_60s": timing, "runs": runs,
           "machine": machine()}
    if args.json:
        json.dump(out, sys.stdout, indent=1)
        print()
    else:
        print(f"coverage of the 95 % intervals over {len(runs)} seeds: "
              + ", ".join(f"{k} {100 * v:.0f} %" for k, v in coverage.items()))
        if timing:
            print(f"60 s log at 100 Hz, {len(truth)} parameters: {timing['wall_s']:.1f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
