"""Benchmark: the guaranteed worst case over the riders (robstab, wcdiskmargin) against a Monte Carlo of the same box.

    python benchmarks/robust.py [--quick] [--json]

The continuous LQR on F_T with designs/lqr.toml's Bryson limits (max_state [1, 1, 0.1, 0.5],
max_input [100]) on the uncertain upright plant of :mod:`segctrl.robust.transporter`, for each
box -- rider_mass 41.5-111.5 kg alone, com_height 0.85-1.15 m alone, and both (--quick: the
one-parameter boxes only):

1. :func:`segctrl.robust.robstab` of the closed loop and :func:`segctrl.robust.wcdiskmargin` of
   the loop broken at F_T: wall and CPU seconds, LMI solves, both bounds;
2. the baseline, in the same run: a Monte Carlo of the same box (1,000 uniformly sampled
   parameter sets, --quick 200: the closed-loop eigenvalues and the balanced disk margin by
   :func:`segctrl.analysis.margins.loop_margins`), its seconds and its minimum disk margin --
   the worst case found must be no better than any sample, the guaranteed bound no better than
   the worst found.

When :mod:`segctrl.robust.design_loop` is present, the sampled loop of designs/lqr.toml on the
two-parameter box is timed too (robstab of ``.closed``, wcdiskmargin of ``.input_loops['F_T']``, each
within ``--sampled-solves`` LMIs: a bound of 0 with the budget spent means not certified within it).
The machine may be shared: CPU seconds are printed beside wall seconds, with the load average.
--json prints one object: "cases" (one per box and analysis), "monte_carlo", "machine".
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

MASS = (41.5, 111.5)  # designs/robust.toml's rider_mass (kg)
COM = (0.85, 1.15)    # m
BOXES = {"rider_mass": {"rider_mass": MASS}, "com_height": {"com_height": COM},
         "rider_mass x com_height": {"rider_mass": MASS, "com_height": COM}}


def _gain(params: Any) -> np.ndarray:
    """The continuous LQR on F_T with designs/lqr.toml's Bryson limits."""
    import control

    from segctrl.linearization import upright_closed_form

    lin = upright_closed_form(params)
    q = np.diag(1 / np.array([1.0, 1.0, 0.1, 0.5]) ** 2)
    k, _, _ = control.lqr(lin.A, lin.B[:, [0]], q, np.diag([1 / 100.0**2]))
    return np.asarray(k)


def _timed(fn: Any) -> tuple[Any, float, float]:
    w0, c0 = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - w0, time.process_time() - c0


def _monte_carlo(plant: Any, gain: np.ndarray, box: dict[str, tuple[float, float]], n: int) -> dict[str, Any]:
    """n uniform samples of the box: stable?, and the disk margin at F_T (the baseline)."""
    from segctrl.analysis.margins import loop_margins
    from segctrl.robust.transporter import input_loop

    rng = np.random.default_rng(0)
    loop = input_loop(plant, gain)

    def run() -> tuple[float, int]:
        worst, unstable = np.inf, 0
        for _ in range(n):
            values = {k: float(rng.uniform(lo, hi)) for k, (lo, hi) in box.items()}
            s = plant.sample(values)
            if np.max(np.linalg.eigvals(s.A - s.B[:, [0]] @ gain).real) >= 0:
                unstable += 1
                worst = 0.0
                continue
            worst = min(worst, float(loop_margins(loop.sample(values)).disk_alpha))
        return worst, unstable

    (worst, unstable), wall, cpu = _timed(run)
    return {"samples": n, "min_disk_margin": worst, "unstable": unstable, "wall_s": wall, "cpu_s": cpu}


def _case(name: str, box: dict[str, tuple[float, float]], params: Any, gain: np.ndarray, n_mc: int,
          log: Any) -> list[dict[str, Any]]:
    from segctrl.robust import robstab, wcdiskmargin
    from segctrl.robust.transporter import input_loop, state_feedback_loop, upright_plant

    plant = upright_plant(box, params)
    log(f"{name}: robstab ...")
    rs, w1, c1 = _timed(lambda: robstab(state_feedback_loop(plant, gain), max_scale=20))
    log(f"{name}: wcdiskmargin ...")
    wc, w2, c2 = _timed(lambda: wcdiskmargin(input_loop(plant, gain)))
    log(f"{name}: Monte Carlo ({n_mc} samples) ...")
    mc = _monte_carlo(plant, gain, box, n_mc)
    return [
        {"box": name, "analysis": "robstab", "wall_s": w1, "cpu_s": c1, "lmi_solves": rs.solves,
         "frequency_intervals": rs.intervals, "lower": rs.lower, "upper": rs.upper, "gap": rs.gap,
         "destabilizing": rs.destabilizing, "monte_carlo": mc,
         "consistent": bool(rs.lower <= (rs.upper or np.inf) and (rs.lower < 1 or mc["unstable"] == 0))},
        {"box": name, "analysis": "wcdiskmargin", "wall_s": w2, "cpu_s": c2, "lmi_solves": wc.solves,
         "worst_lower_bound": wc.worst_lower_bound, "worst": wc.worst, "nominal": wc.nominal,
         "worst_params": wc.worst_params, "gap": wc.gap, "monte_carlo": mc,
         "worst_vs_monte_carlo_min": wc.worst / mc["min_disk_margin"] - 1 if mc["min_disk_margin"] > 0 else None,
         "consistent": bool(wc.worst_lower_bound <= wc.worst <= mc["min_disk_margin"] * (1 + 1e-9))},
    ]


def _sampled(log: Any, budget: int) -> list[dict[str, Any]]:
    """designs/lqr.toml's sampled loop on the two-parameter box, when design_loop exists (``budget`` LMIs each)."""
    if importlib.util.find_spec("segctrl.robust.design_loop") is None:
        return []
    from segctrl.design import load_design
    from segctrl.robust import robstab, wcdiskmargin
    from segctrl.robust.design_loop import design_loop

    log("sampled loop of designs/lqr.toml: robstab, wcdiskmargin ...")
    dl, w0, c0 = _timed(lambda: design_loop(load_design("lqr"), {"rider_mass": MASS, "com_height": COM}))
    rs, w1, c1 = _timed(lambda: robstab(dl.closed, max_solves=budget))
    wc, w2, c2 = _timed(lambda: wcdiskmargin(dl.input_loops["F_T"], max_solves=budget))
    name = "sampled lqr, rider_mass x com_height"
    return [{"box": name, "analysis": "design_loop", "wall_s": w0, "cpu_s": c0},
            {"box": name, "analysis": "robstab", "wall_s": w1, "cpu_s": c1, "lmi_solves": rs.solves,
             "lower": rs.lower, "upper": rs.upper, "gap": rs.gap, "channels": int(dl.closed.lft.a.shape[0]),
             "lmi_budget": budget},
            {"box": name, "analysis": "wcdiskmargin", "wall_s": w2, "cpu_s": c2, "lmi_solves": wc.solves,
             "worst_lower_bound": wc.worst_lower_bound, "worst": wc.worst, "gap": wc.gap, "lmi_budget": budget}]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="the one-parameter boxes only, 200 Monte Carlo samples")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--sampled-solves", type=int, default=40, metavar="N",
                    help="LMI budget of each sampled-loop analysis (default 40; 0: skip them)")
    args = ap.parse_args(argv)
    from _machine import machine

    from segctrl.params import TransporterParams

    log = (lambda *a: None) if args.json else (lambda *a: print(*a, file=sys.stderr, flush=True))
    params = TransporterParams()
    gain = _gain(params)
    n_mc = 200 if args.quick else 1000
    load0 = os.getloadavg()
    cases: list[dict[str, Any]] = []
    for name, box in BOXES.items():
        if args.quick and len(box) > 1:
            continue
        cases += _case(name, box, params, gain, n_mc, log)
    if not args.quick and args.sampled_solves > 0:
        cases += _sampled(log, args.sampled_solves)
    out = {"benchmark": "robust", "controller": "continuous LQR on F_T, designs/lqr.toml's Bryson limits",
           "cases": cases, "load_average_before": load0[0], "load_average_after": os.getloadavg()[0],
           "machine": machine()}
    if args.json:
        print(json.dumps(out, indent=2, default=float))
        return 0
    for c in cases:
        mc = c.get("monte_carlo")
        if c["analysis"] == "robstab":
            up = "none found" if c["upper"] is None else f"{c['upper']:.4f}"
            bounds = f"lower {c['lower']:.4f} upper {up}"
        elif c["analysis"] == "wcdiskmargin":
            wlb = "none" if c["worst_lower_bound"] is None else f"{c['worst_lower_bound']:.4f}"
            bounds = f"bound {wlb} worst {c['worst']:.4f}"
        else:
            bounds = ""
        base = (f" | Monte Carlo {mc['samples']}: {mc['wall_s']:.1f} s wall {mc['cpu_s']:.1f} s CPU, "
                f"min disk margin {mc['min_disk_margin']:.4f}, unstable {mc['unstable']}") if mc else ""
        print(f"{c['box']:<40s} {c['analysis']:<13s} {c['wall_s']:6.1f} s wall {c['cpu_s']:6.1f} s CPU "
              f"{c.get('lmi_solves', 0):4d} LMIs  {bounds}{base}")
    print(f"load average {out['load_average_before']:.1f} -> {out['load_average_after']:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
