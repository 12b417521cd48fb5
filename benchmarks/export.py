"""Benchmark: the generated C controller's step against the same controller's Python step, and its size.

    python benchmarks/export.py [--quick] [--json]

For every shipped design: the closed loop from the report's tilt (0.2 rad, 16 s) runs on the
nonlinear plant with the Python controller (a design with a linear ``[estimator]``: the controller
on its estimator, measuring through the design's sensors -- lqg, complementary); its measurements
(the states, or the sensor readings) are then replayed through

* the generated C library (``segctrl export --target c``, double and single precision,
  compiled with -O2 by the system compiler), one C loop over all samples (no Python in the
  loop): ``c_step_ns`` is the median over repeats of the mean cost per step;
* the controller's Python ``step`` (the baseline, same samples, same run): ``python_step_ns``.

``text_bytes`` is the .text section of the controller's object file (``size``): the flash a
microcontroller needs for the step (an x86-64 build here; a Cortex-M build is of that order).
The linear MPC (OSQP's embedded solver, double precision only) is timed the same way (mean per
step over the run: most steps take the LQR shortcut, a few solve the QP); its ``text_bytes`` is the
wrapper's object, ``library_text_bytes`` the whole library with OSQP. The nonlinear MPC (casadi's
generated SQP inside the same step) likewise, its ``library_text_bytes`` with casadi's solver; its
2.3 MB of generated C take one to two minutes to compile, most of this benchmark's time.
--quick: 5 repeats instead of 51 and 4 s instead of 16 s. On a shared machine the numbers are
upper bounds of what an idle one gives; the 1-minute load average is printed with them.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def _measurements(ctrl: Any, params: Any, t_end: float) -> np.ndarray:
    """w = [y, r] (n, 5) of the Python closed loop from the report's tilt."""
    from segctrl.export.sil import sil_scenarios
    from segctrl.simulate.closedloop import simulate

    res = simulate(ctrl, params, sil_scenarios()["tilt"].replace(t_end=t_end))
    return np.column_stack((res.measurements, res.reference, res.lean))


def _python_ns(ctrl: Any, W: np.ndarray, repeats: int) -> float:
    per = []
    for _ in range(repeats):
        ctrl.reset()
        t0 = time.perf_counter_ns()
        for k, row in enumerate(W):
            ctrl.set_rider_lean(row[5])
            ctrl.step(row[:4], k * ctrl.dt, row[4])
        per.append((time.perf_counter_ns() - t0) / len(W))
    return float(statistics.median(per))


def bench_design(name: str, quick: bool) -> dict[str, Any]:
    from segctrl.design import load_design
    from segctrl.export.build import CompiledController
    from segctrl.export.c_export import c_files
    from segctrl.export.c_linear import input_fields
    from segctrl.export.common import ExportError, c_identifier, encoder_step, exportable_controller, is_sensor_loop

    design = load_design(name)
    row: dict[str, Any] = {"design": name}
    try:
        ctrl = exportable_controller(design, "c")  # with its [estimator]: the loop on the sensors
        row.update(controller=ctrl.name, measurement="sensors" if is_sensor_loop(ctrl) else "states")
        c_files(ctrl, "probe")
    except ExportError as exc:
        return {**row, "exported": False, "reason": str(exc)}
    form = ctrl.linear_form()
    fields = None if form is None else input_fields(form)[0]
    W = _measurements(ctrl, design.params, 4.0 if quick else 16.0)
    repeats = 5 if quick else 51
    row.update(exported=True, samples=len(W), python_step_ns=_python_ns(ctrl, W, max(1, repeats // 10)))
    for precision in ("double", "single"):
        cname = c_identifier(name)
        try:
            files = c_files(ctrl, cname, precision)
        except ExportError:  # the linear MPC: double precision only
            row[f"c_step_ns_{precision}"] = row[f"text_bytes_{precision}"] = None
            continue
        comp = CompiledController(files, cname, precision, fields, encoder_step=encoder_step(ctrl))
        try:
            costs = [comp.replay(W)[1] * 1e9 / len(W) for _ in range(repeats)]
        finally:
            comp.cleanup()
        row[f"c_step_ns_{precision}"] = float(statistics.median(costs))
        row[f"text_bytes_{precision}"] = comp.object_text_bytes
        row[f"library_text_bytes_{precision}"] = comp.library_text_bytes
    row["speedup_double"] = row["python_step_ns"] / row["c_step_ns_double"]
    return row


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="5 repeats, 4 s runs")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args()
    from segctrl.design import shipped_designs
    from segctrl.export.build import find_compiler

    compiler = find_compiler()
    names = [n for n in shipped_designs() if n != "default"]
    rows = [bench_design(n, args.quick) for n in names]
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else None
    out = {"compiler": compiler, "quick": args.quick, "load_1min": load, "designs": rows}
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    print(f"C step vs Python step ({compiler}, -O2; load {load:.2f}){' --quick' if args.quick else ''}")
    print(f"{'design':<16} {'C double ns':>11} {'C single ns':>11} {'Python ns':>10} {'speed-up':>8} "
          f"{'.text B dbl':>11} {'.text B sgl':>11}")
    for r in rows:
        if not r["exported"]:
            print(f"{r['design']:<16} not exported: {r['reason'].split(': ', 1)[-1][:70]}...")
            continue
        single = "-" if r["c_step_ns_single"] is None else f"{r['c_step_ns_single']:.1f}"
        print(f"{r['design']:<16} {r['c_step_ns_double']:11.1f} {single:>11} "
              f"{r['python_step_ns']:10.0f} {r['speedup_double']:7.0f}x {r['text_bytes_double']!s:>11} "
              f"{r['text_bytes_single']!s:>11}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
