"""``segctrl robust``: the worst case of a design's controller over its uncertain riders, with guarantees.

The box is the design's ``[uncertainty]`` (:func:`segctrl.robust.box.uncertain_box`); the loop is the
design's controller on its sampled plant (:func:`segctrl.robust.design_loop.design_loop`); the
bounds come from :func:`~segctrl.robust.robstab` and :func:`~segctrl.robust.wcdiskmargin`, and a Monte
Carlo of the same box (:func:`segctrl.robust.box.sampled_disk_margins`) cross-checks the worst case.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from typing import Any

from segctrl.cli.common import add_command, add_json_arg, count_arg, design_from_args, emit_json
from segctrl.errors import ParameterError, SegctrlError
from segctrl.params import PARAMETER_DOCS
from segctrl.robust.design_loop import DEFAULT_MAX_SCALE
from segctrl.studio.blas import on_one_blas_thread
from segctrl.validation import Interval

__all__ = ["DEFAULT_MAX_SOLVES", "DEFAULT_SAMPLES", "MAX_SCALE_RANGE", "MIN_SAMPLES", "REL_TOL", "consistency_warnings",
           "format_text", "parse_box", "register", "robust_summary", "run"]

#: Monte Carlo draws of the box by default, and the fewest allowed (the cross-check means little below).
DEFAULT_SAMPLES = 1000
MIN_SAMPLES = 100
#: How far a Monte Carlo sample may fall below the worst case found before it is reported as a bug
#: (relative: both are evaluated by the same margins law on the exact loop).
REL_TOL = 1e-6
#: LMI solves each guaranteed bound may use by default: a continuous loop needs a few to a few
#: dozen (the frequency-interval certificates); a sampled loop's larger LFT is not certified
#: within it today, and says so instead of running for hours.
DEFAULT_MAX_SOLVES = 60
#: The loop reported under "disk_margin" when the controller drives several inputs.
MAIN_INPUT = "F_T"

#: --max-scale's range: the box scalings the sampled loop's remainder can be bounded for
#: (:func:`segctrl.robust.design_loop.design_loop`'s ``max_scale``).
MAX_SCALE_RANGE = Interval(1.0, 100.0, unit="")


def _max_scale_arg(text: str) -> float:
    """argparse type of --max-scale: the largest box scaling searched and certified."""
    try:
        return float(MAX_SCALE_RANGE.parse("max_scale", text))
    except SegctrlError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def parse_params(text: str | None) -> list[str] | None:
    """``--params`` as names (None: every parameter of the box).

    Raises
    ------
    ParameterError
        For an empty name (the names themselves are checked against the box).
    """
    if text is None:
        return None
    names = [t.strip() for t in text.split(",")]
    if not text.strip() or any(not n for n in names):
        raise ParameterError(f"--params = {text!r}: allowed: NAME[,NAME...] of the box's parameters")
    return names


def register(sub: Any) -> None:
    p = add_command(
        sub, "robust", design="required",
        help="worst case over the riders: guaranteed robust stability and disk margins over [uncertainty]",
        description="Build the design's uncertain box from its [uncertainty] (or designs/robust.toml's), close "
                    "the loop with the design's controller (sampled at its dt, with its delay, on its sensors and "
                    "estimator when it has them) and report the robust stability margin (a guaranteed lower "
                    "bound, a destabilizing upper bound and the rider there), the worst-case disk margin at the "
                    "plant input (guaranteed bound, worst value, worst rider, frequency) and the smallest disk "
                    "margin of a Monte Carlo of the same box. Needs Clarabel: pip install 'segctrl[robust]'. "
                    "Controllers without a linear law (the MPCs) are refused: use segctrl montecarlo.")
    p.add_argument("--samples", type=count_arg("--samples", MIN_SAMPLES), default=DEFAULT_SAMPLES, metavar="N",
                   help=f"Monte Carlo draws of the box for the cross-check (default {DEFAULT_SAMPLES}, "
                        f">= {MIN_SAMPLES})")
    p.add_argument("--seed", type=count_arg("--seed", 0), default=0, metavar="S",
                   help="seed of the worst-case searches and of the Monte Carlo draws (default 0)")
    p.add_argument("--max-scale", type=_max_scale_arg, default=None, metavar="K",
                   help="the largest scaling of the box searched for a destabilizing rider and certified "
                        "(1-100; default 2: the sampled loop's series is bounded up to it)")
    p.add_argument("--box", action="append", default=[], metavar="NAME=LOW:HIGH",
                   help="an explicit range for a [transporter] parameter (its unit), e.g. --box rider_mass=45:110, "
                        "replacing what [uncertainty] gives it; taken as given: the nominal must lie inside")
    p.add_argument("--max-solves", type=count_arg("--max-solves", 1), default=DEFAULT_MAX_SOLVES, metavar="N",
                   help=f"budget of LMI solves of each guaranteed bound (default {DEFAULT_MAX_SOLVES}); spent: the "
                        "bound is reported as not certified (0), the worst case found and the Monte Carlo stand")
    p.add_argument("--params", default=None, metavar="NAME[,NAME...]",
                   help="only these parameters of the box uncertain (the others at the design's nominal): the "
                        "guaranteed bound of a sampled loop is within reach for one parameter")
    p.add_argument("--tune", action="store_true",
                   help="tune the controller's own design weights for the worst-case disk margin over the box "
                        "(nominal settling and peak thrust kept within bounds), write the tuned design (--out) "
                        "and report both designs' bounds")
    p.add_argument("--out", default=None, metavar="TUNED.toml",
                   help="with --tune: the tuned design file (default: DESIGN_tuned.toml in the current folder)")
    p.add_argument("--settle-max", type=float, default=None, metavar="S",
                   help="with --tune: the nominal settling-time bound (s; default 1.5x the design's own)")
    p.add_argument("--peak-thrust-max", type=float, default=None, metavar="N",
                   help="with --tune: the nominal peak-thrust bound (N; default min(1.2x the design's own, "
                        "thrust_max))")
    add_json_arg(p, run)


def parse_box(items: list[str]) -> dict[str, tuple[float, float]]:
    """``["rider_mass=45:110", ...]`` -> ``{"rider_mass": (45.0, 110.0)}`` (the values checked by the box).

    Raises
    ------
    ParameterError
        For an item that is not NAME=LOW:HIGH with numbers, or a name given twice.
    """
    out: dict[str, tuple[float, float]] = {}
    for item in items:
        name, eq, rng = item.partition("=")
        low, colon, high = rng.partition(":")
        name = name.strip()
        if not eq or not colon or not name:
            raise ParameterError(f"--box {item!r}: allowed: NAME=LOW:HIGH, e.g. rider_mass=45:110")
        if name in out:
            raise ParameterError(f"--box {name}: given twice; allowed: one range per parameter")
        number = Interval(unit="")
        out[name] = (float(number.parse(f"--box {name} low", low.strip())),
                     float(number.parse(f"--box {name} high", high.strip())))
    return out


def _announce(line: str) -> None:
    print(f"segctrl: {line}", file=sys.stderr, flush=True)


def robust_summary(design: Any, *, samples: int = DEFAULT_SAMPLES, seed: int = 0, max_scale: float | None = None,
                   max_solves: int = DEFAULT_MAX_SOLVES, params: list[str] | None = None,
                   box: dict[str, tuple[float, float]] | None = None, announce: Any = None) -> dict[str, Any]:
    """Everything ``segctrl robust --json`` prints, as a dict (module docstring).

    Cheap checks first (the box, a linear controller, the solver), then the loop and the bounds.

    Raises
    ------
    ParameterError
        A bad box, too few samples, a controller without a linear law (naming it; use the Monte Carlo).
    SegctrlError
        Clarabel missing (the package to install), a design without a controller.
    """
    from segctrl.controllers.registry import controller_from_design
    from segctrl.robust import robstab, wcdiskmargin
    from segctrl.robust.box import sampled_disk_margins, uncertain_box
    from segctrl.robust.mu import need_clarabel

    say = announce if announce is not None else (lambda line: None)
    samples = int(Interval(MIN_SAMPLES, math.inf, integer=True).check("samples", samples))
    t0 = time.perf_counter()
    ubox = uncertain_box(design, box)
    if params:
        ubox = ubox.restricted(params)
    need_clarabel()
    controller = controller_from_design(design)
    if not controller.is_linear:
        raise ParameterError(f"{design.source}: controller {controller.name!r} has no linear law (it solves an "
                             f"optimization at every sample): the robust analysis needs one; allowed: a linear "
                             f"controller; for this one, run the Monte Carlo: segctrl montecarlo {design.source}")
    from segctrl.robust.design_loop import design_loop

    scale = {} if max_scale is None else {"max_scale": max_scale}
    loop = design_loop(design, ubox.box, **scale)  # (its own checks first: one line, nothing announced)
    say(f"the sampled loop over {len(ubox.names)} uncertain parameter(s) ({', '.join(ubox.names)}): "
        f"{loop.closed.n} states")
    say("robust stability: a worst-case search and D-G scaling LMIs over frequency intervals (seconds to minutes "
        "per parameter)")
    limit = max_scale if max_scale is not None else DEFAULT_MAX_SCALE
    stab = robstab(loop.closed, seed=seed, max_scale=min(loop.closed.certified_scale, limit),
                   max_solves=max_solves)
    disks = {}
    for name, lp in loop.input_loops.items():
        say(f"worst-case disk margin at {name}")
        disks[name] = wcdiskmargin(lp, seed=seed, max_solves=max_solves)
    say(f"Monte Carlo cross-check: {samples} draws of the box")
    mc = sampled_disk_margins(loop.input_loops, ubox, samples, seed)
    main = MAIN_INPUT if MAIN_INPUT in disks else next(iter(disks), None)
    warnings = consistency_warnings(stab, disks, mc)
    out: dict[str, Any] = {
        "design": design.name,
        "dt": loop.dt,
        "delay_s": loop.delay_s,
        "estimator": loop.estimator,
        "parameters": ubox.parameters,
        "stability_margin": stab.as_dict(),
        # None: the controller feeds nothing back (no loop to break at a plant input)
        "disk_margin": None if main is None else {"input": main, **disks[main].as_dict()},
    }
    if len(disks) > 1:
        out["disk_margins"] = {name: {"input": name, **d.as_dict()} for name, d in disks.items()}
    key = main if main is not None else ""
    out["monte_carlo"] = {"samples": mc.samples, "min_disk_margin": mc.minimum.get(key),
                          "worst_params": mc.worst_params.get(key), "unstable": mc.unstable.get(key, 0),
                          "seed": seed, "seconds": mc.seconds}
    if len(disks) > 1:
        out["monte_carlo"]["min_disk_margins"] = dict(mc.minimum)
    out["notes"] = [*ubox.notes, *loop.notes]
    out["warnings"] = warnings
    out["seconds"] = time.perf_counter() - t0
    return out


def consistency_warnings(stab: Any, disks: dict[str, Any], mc: Any) -> list[str]:
    """The worst case is never better than a sample, nor a guarantee above a sample: else a bug, said plainly."""
    out = []
    for name, d in disks.items():
        low = mc.minimum[name]
        if low < d.worst * (1 - REL_TOL):
            out.append(f"a Monte Carlo sample at {name} has disk margin {low:.6g}, below the worst case found "
                       f"({d.worst:.6g}): the worst-case search missed it; a bug in segctrl.robust, please report it "
                       f"(sample {_params(mc.worst_params[name])})")
        if d.worst_lower_bound is not None and low < d.worst_lower_bound * (1 - REL_TOL):
            out.append(f"a Monte Carlo sample at {name} has disk margin {low:.6g}, below the guaranteed bound "
                       f"{d.worst_lower_bound:.6g}: the certificate is wrong; a bug in segctrl.robust, please report "
                       f"it (sample {_params(mc.worst_params[name])})")
        if mc.unstable[name] and stab.lower >= 1:
            out.append(f"{mc.unstable[name]} Monte Carlo sample(s) are unstable although stability is guaranteed up "
                       f"to {stab.lower:.4g}x the box: a bug in segctrl.robust, please report it "
                       f"(sample {_params(mc.worst_params[name])})")
    return out


def _unit(name: str) -> str:
    return PARAMETER_DOCS[name][1] if name in PARAMETER_DOCS else ""


def _params(values: dict[str, float] | None) -> str:
    if not values:
        return "-"
    return ", ".join(f"{k} {v:.4g} {_unit(k)}".rstrip() for k, v in values.items())


def _num(v: float | None, spec: str = ".3g") -> str:
    if v is None:
        return "-"
    return "inf" if math.isinf(v) else f"{v:{spec}}"


def _stability_text(s: dict[str, Any]) -> str:
    lower, upper = s["lower"], s["upper"]
    gap = "" if s.get("gap") is None or math.isinf(s["gap"]) else f", gap {100 * s['gap']:.1f} %"
    at = (f"destabilizing at {_num(upper)}x the box: {_params(s['destabilizing'])}"
          f" (at {_num(s['critical_frequency_rad_s'])} rad/s)" if upper is not None
          else f"no destabilizing point found up to {_num(s['max_scale'])}x the box")
    if upper is not None and upper == 0:
        return f"UNSTABLE at the nominal rider ({_params(s['destabilizing'])})"
    if lower >= 1:
        return f"stable for every rider in the box (guaranteed up to {_num(lower)}x the box; {at}{gap})"
    if upper is not None and upper <= 1:
        return (f"NOT stable over the whole box: guaranteed up to {_num(lower)}x only; unstable inside it, "
                f"{at}{gap}")
    if lower == 0:
        return (f"no guarantee certified (within {s['lmi_solves']} LMI solves: raise --max-solves); the search "
                f"found {at}")
    return f"not guaranteed over the whole box: guaranteed up to {_num(lower)}x; {at}{gap}"


def _disk_text(d: dict[str, Any], several: bool) -> str:
    bound = d["worst_lower_bound"]
    guaranteed = "not certified" if bound is None else (f"guaranteed >= {_num(bound)}" if bound > 0
                                                        else "no bound certified")
    gap = d.get("gap")
    gap_text = "" if gap is None or math.isinf(gap) else f", gap {100 * gap:.1f} %"
    where = f" at {d['input']}" if several else ""
    return (f"worst disk margin{where} {_num(d['worst'])} at {_params(d['worst_params'])} "
            f"({guaranteed}{gap_text}; nominal {_num(d['nominal'])}; peak at {_num(d['frequency_rad_s'])} rad/s; "
            f"loop broken at {d['input']})")


def format_text(s: dict[str, Any]) -> str:
    """Human-readable form of :func:`robust_summary`: the result in words."""
    on = f", estimator {s['estimator']}" if s["estimator"] else ", on the states"
    rate = "continuous" if s["dt"] is None else f"dt {s['dt']:g} s"
    lines = [f"segctrl robust: {s['design']} ({rate}, delay {s['delay_s']:g} s{on})", "",
             "uncertain parameters (the box):"]
    width = max(len(p["name"]) for p in s["parameters"])
    for p in s["parameters"]:
        unit = _unit(p["name"])
        lines.append(f"  {p['name']:<{width}}  {p['low']:.4g} .. {p['high']:.4g} {unit} (nominal {p['nominal']:.4g})")
    lines += ["", _stability_text(s["stability_margin"])]
    mc = s["monte_carlo"]
    if s["disk_margin"] is None:
        lines.append("no disk margin: the controller feeds nothing back (no loop at a plant input)")
    else:
        disks = s.get("disk_margins") or {s["disk_margin"]["input"]: s["disk_margin"]}
        lines += [_disk_text(d, len(disks) > 1) for d in disks.values()]
        mins = mc.get("min_disk_margins") or {s["disk_margin"]["input"]: mc["min_disk_margin"]}
        lines.append(f"Monte Carlo of the same box: {mc['samples']} samples, smallest disk margin "
                     + ", ".join(f"{_num(v)} at {k}" for k, v in mins.items())
                     + (f" ({mc['unstable']} unstable)" if mc["unstable"] else ""))
    if s["notes"]:
        lines += ["", "notes:"] + [f"  - {n}" for n in s["notes"]]
    lines.append(f"\n{s['seconds']:.1f} s")
    return "\n".join(lines)


def _run_tune(args: argparse.Namespace, design: Any, box: dict[str, tuple[float, float]]) -> int:
    """``--tune``: the tuned design written, both designs' bounds before and after."""
    from pathlib import Path

    from segctrl.design import load_design
    from segctrl.robust.box import uncertain_box
    from segctrl.robust.tune import check_tune, tune_design

    ubox = uncertain_box(design, box)
    if args.params:
        ubox = ubox.restricted(args.params)
    check_tune(design, ubox.box, settle_max=args.settle_max, peak_thrust_max=args.peak_thrust_max)
    out = Path(args.out) if args.out else Path(f"{design.name}_tuned.toml")
    if out.suffix != ".toml" or out.is_dir():
        raise ParameterError(f"--out = {str(out)!r}: allowed: a design file path ending in .toml")
    source = Path(str(design.source))
    if source.exists() and out.resolve() == source.resolve():
        raise ParameterError(f"--out = {str(out)!r}: the design being tuned; allowed: another file (the original "
                             "is kept)")
    say = None if args.json else _announce
    if say is not None:
        say(f"tuning {design.name}'s weights over {', '.join(ubox.names)} (a worst-case search per candidate)")
    result = tune_design(design, ubox.box, settle_max=args.settle_max, peak_thrust_max=args.peak_thrust_max,
                         seed=args.seed, name=out.stem)
    written = result.write(out)
    before = robust_summary(design, samples=args.samples, seed=args.seed, max_scale=args.max_scale,
                            max_solves=args.max_solves, params=args.params, box=box,
                            announce=say)
    after = robust_summary(load_design(str(written)), samples=args.samples, seed=args.seed,
                           max_scale=args.max_scale, max_solves=args.max_solves, params=args.params, box=box,
                           announce=say)
    for w in before["warnings"] + after["warnings"]:
        print(f"warning: {w}", file=sys.stderr)
    if args.json:
        emit_json({"tuning": result.as_dict(), "written": str(written), "before": before, "after": after})
    else:
        print(result.to_text())
        print(f"written: {written}\n\n--- before ---\n{format_text(before)}\n\n--- after ---\n{format_text(after)}")
    return 0


@on_one_blas_thread  # many small matrices (6-30 states): a second BLAS thread only competes for the cores
def run(args: argparse.Namespace) -> int:
    box = parse_box(args.box)
    args.params = parse_params(args.params)
    design = design_from_args(args)
    if args.tune:
        return _run_tune(args, design, box)
    if args.out is not None or args.settle_max is not None or args.peak_thrust_max is not None:
        raise ParameterError("--out, --settle-max, --peak-thrust-max: allowed with --tune only")
    summary = robust_summary(design, samples=args.samples, seed=args.seed, max_scale=args.max_scale,
                             max_solves=args.max_solves, params=args.params, box=box,
                             announce=None if args.json else _announce)
    for w in summary["warnings"]:
        print(f"warning: {w}", file=sys.stderr)
    if args.json:
        emit_json(summary)
    else:
        print(format_text(summary))
    return 0
