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

``text_bytes`` is the text column of ``size`` (code and read-only data) of the controller's object
file: the flash a microcontroller needs for the step (an x86-64 build). ``ram_bytes`` is
``.data`` + ``.bss`` of all the export's objects (its static state and workspace).
The linear MPC's default C (segctrl's dual active-set method on the condensed QP, double
precision: :mod:`segctrl.export.c_qp`) is timed the same way (mean per step over the run: most
steps take the LQR shortcut, a few solve the QP); its object is the whole library. The nonlinear
MPC's default C (segctrl's SQP with its Riccati QP, double precision: :mod:`segctrl.export.c_nmpc_own`)
likewise, its object the whole library; its ``python_step_ns_same_algorithm`` is the C's algorithm in
Python (the compiled SQP with the LQR fallback, ``fallback = "lqr"``). Targets for the nonlinear MPC: C
step <= 60 us median, >= 20x the reference Python step (casadi's SQP), text <= 128 kB.

``python_step_ns`` is the controller's default Python ``step``; ``python_step_ns_reference`` the
design on its reference solver (the linear MPC on OSQP, the nonlinear MPC on casadi's SQP; a linear
controller has one step: the same), ``speedup_vs_reference_double`` its ratio to the C step; the
linear MPC's ``python_step_ns_active_set`` is the C's algorithm in Python (the batch policy on one
run, :mod:`segctrl.export.sil_qp`). Targets
for the linear MPC: C step <= 10 us median, >= 10x the reference Python step, text <= 64 kB.

This benchmark's linear-MPC Python step is not ``benchmarks/mpc.py``'s: here it is the shipped
design (rate limits) over the report's tilt, mean per step, and most steps take the LQR shortcut
(the plan meets every constraint: no QP); ``benchmarks/mpc.py`` turns the shortcut off and times
the median OSQP solve of every step (no rate limits).

*Cortex-M4F* (where ``arm-none-eabi-gcc`` is installed, Debian's gcc-arm-none-eabi): each generated
library's C files compiled with ``-mcpu=cortex-m4 -mthumb -mfloat-abi=hard -mfpu=fpv4-sp-d16 -Os``
(:mod:`segctrl.export.mcu`), in single precision where the design allows it (the linear
controllers; the MPCs are double only), ``m4f`` with its text and RAM (``.data`` + ``.bss``).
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
#: Why this benchmark's linear-MPC Python step is not benchmarks/mpc.py's.
LINEAR_NOTE = ("the linear MPC's Python step here is the shipped design (rate limits) over the report's tilt, the mean "
               "per step, most steps taking the LQR shortcut (no QP); benchmarks/mpc.py turns the shortcut off and "
               "times the median OSQP solve of every step")
#: The MPCs' targets: C step median (ns), speed-up over the reference Python step, library .text (bytes).
TARGETS = {"mpc_linear": (10_000.0, 10.0, 64 * 1024), "mpc_nonlinear": (60_000.0, 20.0, 128 * 1024)}
sys.path.insert(0, str(ROOT))


def _measurements(ctrl: Any, params: Any, t_end: float) -> np.ndarray:
    """w = [y, r] (n, 5) of the Python closed loop from the report's tilt."""
    from segctrl.export.sil import sil_scenarios
    from segctrl.simulate.closedloop import simulate

    res = simulate(ctrl, params, sil_scenarios()["tilt"].replace(t_end=t_end))
    return np.column_stack((res.measurements, res.reference, res.lean))


def _python_ns(ctrl: Any, W: np.ndarray, repeats: int) -> float:
    """Median over repeats of the mean cost (ns) of the Python step over the rows of W, after one untimed pass
    (the first steps of a process pay one-time costs: imports, a solver's first setup)."""
    per = []
    for rep in range(repeats + 1):
        ctrl.reset()
        t0 = time.perf_counter_ns()
        for k, row in enumerate(W):
            ctrl.set_rider_lean(row[5])
            ctrl.step(row[:4], k * ctrl.dt, row[4])
        if rep:
            per.append((time.perf_counter_ns() - t0) / len(W))
    return float(statistics.median(per))


def _reference(ctrl: Any) -> Any:
    """The controller on its reference solver: the linear MPC on OSQP, the nonlinear MPC on casadi's SQP."""
    from segctrl.export.sil_qp import python_counterpart

    return python_counterpart(ctrl, "casadi" if ctrl.name == "mpc_nonlinear" else "osqp")


def bench_design(name: str, quick: bool) -> dict[str, Any]:
    from segctrl.design import load_design
    from segctrl.export.build import CompiledController
    from segctrl.export.c_export import c_files
    from segctrl.export.c_linear import input_fields
    from segctrl.export.common import ExportError, c_identifier, encoder_step, exportable_controller, is_sensor_loop
    from segctrl.export.mcu import arm_compiler, cortex_m4f_sizes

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
    ref = _reference(ctrl)
    row["python_step_ns_reference"] = (row["python_step_ns"] if ref is ctrl
                                       else _python_ns(ref, W, max(1, repeats // 10)))
    if ctrl.name == "mpc_linear":  # the C's algorithm in Python (segctrl.export.sil_qp), for comparison
        from segctrl.export.sil_qp import python_counterpart

        row["python_step_ns_active_set"] = _python_ns(python_counterpart(ctrl), W, max(1, repeats // 10))
    if ctrl.name == "mpc_nonlinear":  # the C's algorithm in Python: the compiled SQP, the LQR where it stops short
        from segctrl.export.sil_qp import python_counterpart

        row["python_step_ns_same_algorithm"] = _python_ns(python_counterpart(ctrl), W, max(1, repeats // 10))
    m4f_files: tuple[str, dict[str, str]] | None = None
    for precision in ("double", "single"):
        cname = c_identifier(name)
        try:
            files = c_files(ctrl, cname, precision)
        except ExportError:  # the MPCs: double precision only
            row[f"c_step_ns_{precision}"] = row[f"text_bytes_{precision}"] = row[f"ram_bytes_{precision}"] = None
            continue
        m4f_files = (precision, files)  # single precision where the design allows it
        comp = CompiledController(files, cname, precision, fields, encoder_step=encoder_step(ctrl))
        try:
            costs = [comp.replay(W)[1] * 1e9 / len(W) for _ in range(repeats)]
        finally:
            comp.cleanup()
        row[f"c_step_ns_{precision}"] = float(statistics.median(costs))
        row[f"text_bytes_{precision}"] = comp.object_text_bytes
        row[f"library_text_bytes_{precision}"] = comp.library_text_bytes
        row[f"ram_bytes_{precision}"] = None if comp.export_sizes is None else comp.export_sizes["ram"]
    row["speedup_double"] = row["python_step_ns"] / row["c_step_ns_double"]
    row["speedup_vs_reference_double"] = row["python_step_ns_reference"] / row["c_step_ns_double"]
    target = TARGETS.get(ctrl.name)
    if target is not None:  # the MPCs' targets: C step (ns), speed-up over the reference, library .text (bytes)
        row["targets"] = dict(zip(("c_step_ns", "speedup_vs_reference", "text_bytes"), target, strict=True))
        row["meets_targets"] = bool(row["c_step_ns_double"] <= target[0]
                                    and row["speedup_vs_reference_double"] >= target[1]
                                    and (row["text_bytes_double"] or 0) <= target[2])
    if arm_compiler() is not None and m4f_files is not None:
        row["m4f"] = {"precision": m4f_files[0], **cortex_m4f_sizes(m4f_files[1])}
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
    from segctrl.export.mcu import arm_compiler

    out = {"compiler": compiler, "arm_compiler": arm_compiler(), "quick": args.quick, "load_1min": load,
           "designs": rows, "linear_mpc_python_step_note": LINEAR_NOTE}
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    print(f"C step vs Python step ({compiler}, -O2; load {load:.2f}){' --quick' if args.quick else ''}")
    print(f"{'design':<20} {'C double ns':>11} {'C single ns':>11} {'Python ns':>10} {'speed-up':>8} "
          f"{'ref. Py ns':>10} {'vs ref.':>7} {'.text B dbl':>11} {'.text B sgl':>11} {'RAM B dbl':>9} "
          f"{'M4F .text':>9} {'M4F RAM':>7}")
    for r in rows:
        if not r["exported"]:
            print(f"{r['design']:<20} not exported: {r['reason'].split(': ', 1)[-1][:70]}...")
            continue
        single = "-" if r["c_step_ns_single"] is None else f"{r['c_step_ns_single']:.1f}"
        m4 = r.get("m4f") or {}
        m4_text = f"{m4['text_bytes']}" if m4.get("compiled") else "-"
        m4_ram = f"{m4['ram_bytes']}" if m4.get("compiled") else "-"
        if m4:
            m4_text += "s" if m4["precision"] == "single" else "d"
        print(f"{r['design']:<20} {r['c_step_ns_double']:11.1f} {single:>11} "
              f"{r['python_step_ns']:10.0f} {r['speedup_double']:7.0f}x {r['python_step_ns_reference']:10.0f} "
              f"{r['speedup_vs_reference_double']:6.0f}x {r['text_bytes_double']!s:>11} "
              f"{r['text_bytes_single']!s:>11} {r['ram_bytes_double']!s:>9} {m4_text:>9} {m4_ram:>7}")
    print("M4F: -mcpu=cortex-m4 -mthumb -mfloat-abi=hard -mfpu=fpv4-sp-d16 -Os, s/d: single/double precision"
          if out["arm_compiler"] else "M4F: arm-none-eabi-gcc not installed (Debian: gcc-arm-none-eabi)")
    print(f"note: {LINEAR_NOTE}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
