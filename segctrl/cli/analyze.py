"""``segctrl analyze``: the linear model of a design and its open-loop analysis."""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np

from segctrl.cli.common import add_command, add_json_arg, design_from_args, emit_json
from segctrl.design import Design
from segctrl.io import complex_list_json

__all__ = ["INPUT_SETS", "SENSOR_SETS", "analysis_summary", "format_text", "register", "run"]

#: Input sets analysed for controllability (JSON keys of "controllability").
INPUT_SETS: tuple[str, ...] = ("F_T", "beta", "F_T+beta")
#: Sensor sets analysed for observability (JSON keys of "observability").
SENSOR_SETS: tuple[str, ...] = ("theta", "theta+theta_dot", "x", "x+theta", "x+theta+theta_dot")
#: Lean (rad) at which the sensitivity law is shown (the report's Table 2).
SENSITIVITY_BETA = 0.1


def register(sub: Any) -> None:
    p = add_command(
        sub, "analyze",
        help="linear model, modes, controllability, observability, transfer functions",
        description="Linearize the transporter at the upright point (casadi AD) "
                    "and analyse the linear model: modes, controllability per input set, "
                    "observability per sensor set, transfer functions, the open-loop "
                    "thrust-sensitivity law and what follows for design.")
    add_json_arg(p, run)


def analysis_summary(design: Design) -> dict[str, Any]:
    """Everything ``analyze --json`` prints, as a dict."""
    from segctrl.linearization import REPORT_ERRATA, errata_table, linearize

    lin = linearize(design.params)
    poles = lin.poles()
    errata = errata_table(design.params)
    notes = {e["entry"].split(" ")[0]: e for e in REPORT_ERRATA}
    for row in errata:
        key = f"{row['matrix']}[{row['row']},{row['col']}]"
        row["entry"] = key
        row["why"] = notes.get(key, {}).get("why", "")
    from segctrl.analysis import controllability, modes, observability
    from segctrl.analysis.implications import design_implications
    from segctrl.analysis.sensitivity import derive_law
    from segctrl.analysis.transfer import transporter_transfers

    ctrl = {name: controllability(lin, name).to_dict() for name in INPUT_SETS}
    obs = {name: observability(lin, name).to_dict() for name in SENSOR_SETS}
    tfs = {k: t.to_dict() for k, t in transporter_transfers(lin).items()}
    return {
        "design": design.name,
        "parameters": design.params.to_dict(),
        "states": list(lin.state_names),
        "state_units": list(lin.state_units),
        "inputs": list(lin.input_names),
        "input_units": list(lin.input_units),
        "A": lin.A.tolist(),
        "B": lin.B.tolist(),
        "open_loop_poles": complex_list_json(poles),
        "report_errata": errata,
        "modes": modes(lin).to_dict(),
        "controllability": ctrl,
        "observability": obs,
        "transfer_functions": tfs,
        "sensitivity_law": derive_law(design.params, SENSITIVITY_BETA, "linear").to_dict(),
        "design_implications": design_implications(ctrl, obs, tfs),
    }


def _matrix(name: str, m: list[list[float]], rows: list[str], cols: list[str]) -> list[str]:
    width = 12
    out = [f"{name} =", " " * 12 + "".join(f"{c:>{width}}" for c in cols)]
    for r, row in zip(rows, m, strict=True):
        out.append(f"{r:>12}" + "".join(f"{v:>{width}.5g}" for v in row))
    return out


def format_text(s: dict[str, Any]) -> str:
    """Human-readable form of :func:`analysis_summary`."""
    lines = [f"segctrl analyze: {s['design']}", ""]
    lines.append("Linear model at the upright point (casadi AD of eqs. 1-2), x' = A x + B u")
    lines.append(f"  states: {', '.join(f'{n} ({u})' for n, u in zip(s['states'], s['state_units'], strict=True))}")
    lines.append(f"  inputs: {', '.join(f'{n} ({u})' for n, u in zip(s['inputs'], s['input_units'], strict=True))}")
    lines += ["  " + ln for ln in _matrix("A", s["A"], s["states"], s["states"])]
    lines += ["  " + ln for ln in _matrix("B", s["B"], s["states"], s["inputs"])]
    lines.append("")
    poles = ", ".join(f"{p['re']:+.4f}" + (f"{p['im']:+.4f}j" if p["im"] else "") for p in s["open_loop_poles"])
    lines.append(f"Open-loop poles (rad/s): {poles}")
    lines.append("")
    lines.append("Errata of the report's printed state-space matrix (section 3.3):")
    for e in s["report_errata"]:
        lines.append(f"  {e['entry']}: printed {e['printed']:+.6g}, correct {e['correct']:+.6g}")
        lines.append(f"      {e['why']}")
    if "modes" in s:
        lines += ["", *_analysis_text(s)]
    return "\n".join(lines)


def _hidden(entry: dict[str, Any], key: str) -> str:
    from segctrl.analysis.implications import modes_text, subspace_text

    if not entry[key]:
        return "-"
    return modes_text(entry[key]) + subspace_text(entry.get(key.replace("_modes", "_subspace"), []))


def _analysis_text(s: dict[str, Any]) -> list[str]:
    import math

    lines = ["Open-loop modes:"]
    for m in s["modes"]["modes"]:
        mult = f" x{m['multiplicity']}" if m["multiplicity"] > 1 else ""
        extra = " (Jordan block)" if m["defective"] else ""
        if m["doubling_time_s"]:
            extra += f", doubling time {m['doubling_time_s']:.4g} s"
        direction = " ".join(f"{v:+.3g} {n}" for n, v in m["direction"].items()
                             if isinstance(v, float) and abs(v) > 1e-6)
        lines.append(f"  {m['re']:+.4f}{mult} rad/s  {m['kind']}{extra}; direction {direction}")
    lines += ["", "Controllability (Kalman rank by SVD; PBH per eigenvalue):"]
    lines.append(f"  {'inputs':<10}{'rank':>6}  {'controllable':<14}{'stabilizable':<14}uncontrollable modes")
    for name, c in s["controllability"].items():
        lines.append(f"  {name:<10}{c['rank']:>4}/{c['n_states']}  {c['controllable']!s:<14}"
                     f"{c['stabilizable']!s:<14}{_hidden(c, 'uncontrollable_modes')}")
    conds = {n: c["gramian"]["condition_number"] for n, c in s["controllability"].items()}
    lines.append("  finite-horizon Gramian (1 s) condition number: " + ", ".join(
        f"{n} {'inf' if math.isinf(v) else format(v, '.3g')}" for n, v in conds.items()))
    lines += ["", "Observability:"]
    lines.append(f"  {'sensors':<20}{'rank':>6}  {'observable':<12}{'detectable':<12}unobservable modes")
    for name, o in s["observability"].items():
        lines.append(f"  {name:<20}{o['rank']:>4}/{o['n_states']}  {o['observable']!s:<12}"
                     f"{o['detectable']!s:<12}{_hidden(o, 'unobservable_modes')}")
    lines += ["", "Transfer functions:"]
    for t in s["transfer_functions"].values():
        z = ", ".join(f"{v['re']:+.4g}" + (f"{v['im']:+.4g}j" if v["im"] else "") for v in t["zeros"]) or "none"
        dc = t["dc_gain"]
        lines.append(f"  {t['input']} -> {t['output']}: {t['tf']}")
        lines.append(f"      zeros {z}{'  NON-MINIMUM PHASE' if t['non_minimum_phase'] else ''}; DC gain "
                     f"{'inf' if math.isinf(dc) else format(dc, '.6g')}")
    law = s["sensitivity_law"]
    lines += ["", f"Open-loop thrust sensitivity (linear model, beta = {law['beta']:g} rad):",
              f"  F* = {law['equilibrium_thrust']:.8f} N; t_tip ~ ln({law['c']['backward']:.5g} N / |dF|) / "
              f"{law['lambda']:.5g} 1/s ({law['seconds_per_decade']:.3f} s per decade of |dF|)",
              f"  x_tip ~ {law['accel']:.5g} t_tip^2 / 2 +- {law['swing']['backward']:.4g} m"]
    lines += ["", "Design implications:"]
    lines += [f"  - {t}" for t in s["design_implications"]]
    return lines


def run(args: argparse.Namespace) -> int:
    design = design_from_args(args)
    summary = analysis_summary(design)
    if args.json:
        emit_json(summary)
    else:
        print(format_text(summary))
    np.seterr(all="ignore")
    return 0
