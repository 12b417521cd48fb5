"""``segctrl design``: build a design file's controller and show its gains, poles and margins."""

from __future__ import annotations

import argparse
import sys
from typing import Any

import numpy as np

from segctrl.cli.common import add_command, add_json_arg, design_from_args, emit_json

__all__ = ["design_report", "register", "run"]


def register(sub: Any) -> None:
    p = add_command(
        sub, "design", design="required",
        help="design a file's [controller]: gains, closed-loop poles, margins",
        description="Build the controller of the design file's [controller] table on the "
                    "transporter's linear model and report its gains, the closed-loop poles "
                    "of the sampled loop (plant ZOH at the controller's dt) and the loop "
                    "margins at the plant input (gain dB, phase deg, disk, delay s). With an estimator "
                    "([estimator] or --estimator): also the output-feedback loop on the sensors. The loop that "
                    "will be built (on the sensors when there are sensors) is judged against the design's "
                    "margin floor ([analysis]; default MIL-F-9490D: 6 dB each way, 45 deg, and a delay margin "
                    "of two samples beyond the analysed delay): a 'warning:' line on stderr per shortfall.")
    p.add_argument("--delay", type=_delay_arg, default=None, metavar="S",
                   help="add S seconds of pure delay at the plant input to every analysed loop (margins only, "
                        "exact, fractional samples included; overrides the design's [analysis] delay; "
                        "simulations keep [scenario] delay_steps)")
    from segctrl.estimation.registry import ESTIMATOR_TYPES

    p.add_argument("--estimator", choices=ESTIMATOR_TYPES, default=None,
                   help="state estimator on the sensors, overriding the design's [estimator]")
    add_json_arg(p, run)


def _delay_arg(text: str) -> float:
    """argparse type of --delay: seconds >= 0 (the [analysis] delay's range)."""
    from segctrl.analysis.settings import DELAY_RANGE
    from segctrl.errors import SegctrlError

    try:
        return float(DELAY_RANGE.parse("delay", text))
    except SegctrlError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def design_report(design: Any, delay: float | None = None, controller: Any = None,
                  estimator: str | None = None) -> dict[str, Any]:
    """The JSON-ready report of ``segctrl design``: :func:`segctrl.design_analysis.analyze_design`'s ``to_json()``.

    A long analysis (a long analysed delay) is announced on stderr before it runs.
    """
    from segctrl.design_analysis import analyze_design

    def announce(line: str) -> None:
        print(f"segctrl: {line}", file=sys.stderr, flush=True)

    return analyze_design(design, delay, controller=controller, estimator=estimator, announce=announce).to_json()


def _ignored_delay(rep: dict[str, Any], delay: float | None) -> str | None:
    """Why ``--delay`` has no effect on this design's analysis (no loop analysed with it), or None."""
    if delay is None or rep.get("margins") is not None or rep.get("output_feedback") is not None:
        return None
    why = ("it solves an optimization problem at every sample: there is no linear loop to analyse"
           if not rep.get("linear") else "it feeds nothing back: there is no loop to analyse")
    return (f"--delay {delay:g} s: controller {rep['controller']!r} is not analysed with a delay ({why}); the "
            "delay is ignored (simulations take [scenario] delay_steps)")


def _fmt(v: Any, unit: str = "", spec: str = ".4g") -> str:
    if v is None:
        return "-"
    if isinstance(v, float) and not np.isfinite(v):
        return "inf" if v > 0 else "-inf"
    return f"{v:{spec}}{unit}"


def run(args: argparse.Namespace) -> int:
    from segctrl.analysis import continuous_equivalent

    design = design_from_args(args)
    rep = design_report(design, getattr(args, "delay", None), estimator=args.estimator)
    ignored = _ignored_delay(rep, args.delay)
    if ignored is not None:
        rep["warnings"].insert(0, ignored)
    for line in rep["warnings"]:  # below the design's margin floor (segctrl.analysis.floor)
        print(f"warning: {line}", file=sys.stderr)
    if args.json:
        emit_json(rep)
        return 0
    print(f"design {rep['design']}: controller {rep['controller']} at dt = {rep['dt']:g} s")
    if "thrust_max_from" in rep["limits"]:
        print(f"  {rep['limits']['thrust_max_from']}")
    for key, val in rep["gains"].items():
        if key in ("states", "inputs"):
            continue
        print(f"  {key} = {np.array2string(np.asarray(val), precision=5, suppress_small=True)}")
    if "solve_time_median_ms" in rep:  # optimizing controllers (MPC): local loop and solver statistics
        print(f"local closed-loop poles (inactive constraints): max |z| = {rep['closed_loop_poles_abs_max']:.5f} "
              f"({'stable' if rep['stable'] else 'UNSTABLE'}); solve time median "
              f"{rep['solve_time_median_ms']:.3f} ms per step, {rep['fallbacks']} fallbacks in a short run")
        if rep.get("solve_time_max_ms") is not None:
            print(f"solve time vs the sample period dt = {rep['solve_time_budget_ms']:g} ms: median "
                  f"{rep['solve_time_median_ms']:.3f} ms, p95 {rep['solve_time_p95_ms']:.3f} ms, max "
                  f"{rep['solve_time_max_ms']:.3f} ms; {100 * rep['steps_over_budget']:.1f} % of "
                  f"{rep['solve_steps']} steps over budget (this machine, a short run)")
    if "local_margins" in rep:  # a firmware tune (refloat): its linear local law at the loop rate
        lm, pm = rep["local_margins"], rep["local_margins"]["phase_margin_deg"]
        print(f"local law near upright ({'stable' if rep['local_stable'] else 'UNSTABLE'}): margins at F_T: phase "
              f"{_fmt(pm, ' deg')}, gain down {_fmt(lm['gain_margin_lower_db'], ' dB', '+.4g')}, crossover "
              f"{_fmt(lm['gain_crossover_rad_s'], ' rad/s')}, disk alpha {_fmt(lm['disk_margin']['alpha'])}")
    if rep.get("linear"):
        verdict = "stable" if rep["stable"] else (
            "marginal: unregulated states at z = 1" if rep["regulated_loop_stable"] else "UNSTABLE")
        print(f"closed-loop poles (z, sampled loop; {verdict}, max |z| = {rep['closed_loop_poles_abs_max']:.5f}):")
        for p in rep["closed_loop_poles"]:
            z = complex(p["re"], p["im"])
            s = complex(continuous_equivalent(z, rep["dt"]))
            print(f"  {z.real:+.5f} {z.imag:+.5f}j   |z| {abs(z):.5f}   s = {s.real:+.4f} {s.imag:+.4f}j rad/s")
        if rep["unregulated_states"]:
            verdict = "stable" if rep["regulated_loop_stable"] else "UNSTABLE"
            print(f"  note: {rep['note']}; the regulated loop is {verdict}")
        m = rep["margins"]
        dl = rep["delays"]
        if dl["analysis_delay_s"]:
            print(f"analysed with a pure delay of {dl['analysis_delay_s']:g} s at the plant input "
                  f"({dl['analysis_delay_samples']:.4g} samples, {dl['source']}); simulations use delay_steps = "
                  f"{dl['simulation_delay_steps']}")
        if m is None:
            print("margins: none (no feedback)" if not rep["feedback_inputs"] else "margins: analysis layer missing")
        else:
            for name, mm in m["per_input"].items():
                if mm["unstable"]:
                    print(f"margins at plant input {name}: none, the loop is UNSTABLE "
                          f"(spectral radius {_fmt(mm['spectral_radius'], '', '.5f')})")
                    continue
                disk = mm["disk_margin"]
                print(f"margins at plant input {name}: gain {_fmt(mm['gain_margin_db'], ' dB')} "
                      f"(down {_fmt(mm['gain_margin_lower_db'], ' dB', '+.4g')}, "
                      f"up {_fmt(mm['gain_margin_upper_db'], ' dB', '+.4g')}), "
                      f"phase {_fmt(mm['phase_margin_deg'], ' deg')}, delay {_fmt(mm['delay_margin_s'], ' s')}, "
                      f"disk alpha {_fmt(disk['alpha'])} (+-{_fmt(disk['gain_margin_db'], ' dB')}, "
                      f"+-{_fmt(disk['phase_margin_deg'], ' deg')})")
    of = rep.get("output_feedback")
    if of is not None:
        zmax = max(abs(complex(p["re"], p["im"])) for p in of["closed_loop_poles"])
        print(f"output feedback on the sensors, estimator {of['estimator']}: "
              f"{'stable' if of['stable'] else 'UNSTABLE'}, max |z| = {zmax:.5f}"
              + (f" (with the pure delay of {of['delay_s']:g} s)" if of["delay_s"] else ""))
        for name, mm in of["margins"].items():
            if mm["unstable"]:
                print(f"  margins at plant input {name} with the estimator: none, the loop is UNSTABLE "
                      f"(spectral radius {_fmt(mm['spectral_radius'], '', '.5f')})")
                continue
            print(f"  margins at plant input {name} with the estimator: gain down "
                  f"{_fmt(mm['gain_margin_lower_db'], ' dB', '+.4g')}, "
                  f"up {_fmt(mm['gain_margin_upper_db'], ' dB', '+.4g')}, "
                  f"phase {_fmt(mm['phase_margin_deg'], ' deg')}, delay {_fmt(mm['delay_margin_s'], ' s')}, "
                  f"disk alpha {_fmt(mm['disk_margin']['alpha'])}")
    return 0
