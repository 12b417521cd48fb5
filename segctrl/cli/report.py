"""``segctrl report``: the design report (HTML page, figures as PNG and SVG, summary.json)."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from typing import Any

from segctrl.cli.common import add_command, add_json_arg, count_arg, emit_json
from segctrl.cli.plant_option import add_plant_arg

__all__ = ["check_report_args", "register", "run"]


_samples = count_arg("--samples")


def register(sub: Any) -> None:
    p = add_command(
        sub, "report", design=None,
        help="the design report: one self-contained HTML page, figures, JSON summary",
        description="Build the design report of one or more designs: model, errata, open-loop analysis, "
                    "Table 2, the sensitivity law, every controller's loop analysis and responses, Monte "
                    "Carlo robustness and the quantified recommendation. Writes index.html (figures "
                    "embedded, opens offline), figures/*.png and *.svg and summary.json.")
    p.add_argument("designs", nargs="*", metavar="DESIGN",
                   help="design files (TOML) or shipped design names (segctrl designs); none: the report's "
                        "transporter with every controller")
    p.add_argument("--out", metavar="DIR", help="report directory (default reports/<name>/)")
    p.add_argument("--samples", type=_samples, default=None, metavar="N",
                   help="Monte Carlo samples per controller (default 1000, whatever a design's [montecarlo] "
                        "samples; 0 skips the Monte Carlo)")
    p.add_argument("--nonlinear-samples", type=count_arg("--nonlinear-samples"), default=None, metavar="N",
                   help="Monte Carlo samples for controllers without a linear form (the MPCs): the first N of "
                        "the same samples (default: --samples for both MPCs; a controller stepped run by run, "
                        "such as an IPOPT nonlinear MPC, as many as the report's time budget allows, and the "
                        "report says how many)")
    p.add_argument("--seed", type=count_arg("--seed"), default=None, metavar="S",
                   help="campaign seed, an integer >= 0 (default: the [montecarlo] seed of the design whose "
                        "[uncertainty] the Monte Carlo runs, else 7)")
    p.add_argument("--controllers", metavar="NAME,NAME", help="controllers of the default report, by their "
                   "shipped design's name (lqr, pid_beta, lqi_speed or its short name lqi, mpc_linear, ...; a bare "
                   "type:KIND has no design to report on) (default: every one)")
    from segctrl.estimation.registry import ESTIMATOR_TYPES

    p.add_argument("--estimator", choices=ESTIMATOR_TYPES, default=None,
                   help="run every designed controller on this state estimator and the sensors, overriding "
                        "the designs' [estimator] (none: the states plus noise)")
    add_plant_arg(p)  # the plant the closed loops run on (default: the first design's [plant])
    p.add_argument("--no-svg", action="store_true", help="write figures as PNG only")
    p.add_argument("--no-animation", action="store_true", help="skip the GIF animation")
    p.add_argument("--fast", action="store_true", help="coarser sweeps (a quick look; tests)")
    p.add_argument("--workers", type=count_arg("--workers"), default=2, metavar="N",
                   help="worker processes running the controllers without a linear form (the MPCs) while "
                        "the figures render (default 2; 0: all in this process; results do not depend on it)")
    add_json_arg(p, run, help="print summary.json on stdout (no progress display)")


def _inside(exc: OSError, folder: Any) -> bool:
    """True if ``exc`` is about ``folder``, its parent (where the report is assembled) or a file in them."""
    from pathlib import Path

    base = Path(folder).resolve()
    for name in (exc.filename, exc.filename2):
        if name is not None:
            path = Path(name).resolve()
            if path == base or base.parent in (path, *path.parents):
                return True
    return False


def _prepare(args: argparse.Namespace) -> tuple[list[Any], Any, list[str]]:
    """The designs, the checked options and the warnings of a parsed command line; no work done.

    Every check of the report's options and of their combination with the designs happens
    here (and in :func:`segctrl.report.builder.check_report`, which it calls), before the build.
    """
    from segctrl.cli import UsageError
    from segctrl.cli.montecarlo import MAX_WORKERS
    from segctrl.design import default_design, load_design
    from segctrl.report import ReportOptions
    from segctrl.report.builder import check_report

    if args.workers > MAX_WORKERS:
        raise UsageError(f"--workers {args.workers}: at most {MAX_WORKERS} worker processes on one machine")
    if args.out is not None and not args.out.strip():
        raise UsageError(f"--out {args.out!r}: an empty path is no report folder; name the folder to write "
                         "(default reports/<name>/)")
    if args.out is not None:
        from segctrl.io import check_writable
        from segctrl.report.builder import check_out_folder

        check_writable(args.out, "report folder (--out)", folder=True)
        check_out_folder(args.out, "report folder (--out)")
    for d in args.designs:
        if not d.strip():
            raise UsageError(f"DESIGN {d!r}: an empty name names no design; give a design file or a shipped "
                             "design's name (segctrl designs), or none for the default report")
    designs = [load_design(d) for d in args.designs]
    controllers = None
    if args.controllers is not None:
        controllers = tuple(c.strip() for c in args.controllers.split(",") if c.strip())
        if not controllers:
            raise UsageError(f"--controllers {args.controllers!r}: names no controller; give NAME,NAME (lqr, "
                             "pid_beta, lqi, mpc_linear, ...), or leave the option out for every one")
    options = ReportOptions(samples=args.samples, nonlinear_samples=args.nonlinear_samples, seed=args.seed,
                            controllers=controllers, plant=args.plant,
                            svg=not args.no_svg, animation=not args.no_animation, fast=args.fast,
                            workers=args.workers, estimator=args.estimator)
    _, warnings = check_report(designs or [default_design()], options)
    return designs, options, warnings  # the options as given: the build decides seed and samples alike


def check_report_args(argv: Sequence[str], designs: Sequence[str] = ()) -> list[str]:
    """Check ``segctrl report`` arguments without running anything: the report command's own up-front checks.

    Parameters
    ----------
    argv : sequence of str
        Report arguments as on the command line (``["--samples", "50", "--fast"]``); they may name
        designs too.
    designs : sequence of str
        Design files or shipped design names placed before ``argv`` (the design a caller adds,
        as the studio does).

    Returns
    -------
    list of str
        The "warning: ..." lines the report would print.

    Raises
    ------
    SegctrlError
        The error ``segctrl report`` would exit 2 with (an unknown option, a bad value, a bad
        combination), before any work.
    """
    from segctrl.cli import Parser, attach_negative_values

    parser = Parser(prog="segctrl")
    register(parser.add_subparsers(dest="command", parser_class=Parser))
    args = parser.parse_args(["report", *designs, *attach_negative_values(list(argv))])
    return _prepare(args)[2]


def run(args: argparse.Namespace) -> int:
    from segctrl.report import build_report

    designs, options, warnings = _prepare(args)  # every option checked before any work
    for line in warnings:
        print(line, file=sys.stderr)
    from segctrl.io import writable
    from segctrl.report.builder import default_out_dir

    out = args.out if args.out is not None else default_out_dir(designs)
    try:
        result = build_report(designs, out_dir=out, options=options, quiet=args.json)
    except OSError as exc:
        if not _inside(exc, out):
            raise
        with writable(out, "report folder"):
            raise
    if args.json:
        emit_json(result.summary)
    if result.failed:
        sections = result.summary.get("sections", {})
        for key in result.failed:  # why each one failed, one line each
            why = sections.get(key, {}).get("failed") if isinstance(sections.get(key), dict) else None
            print(f"segctrl: section {key} failed: {why or 'see the page'}", file=sys.stderr)
        print(f"segctrl: error: report sections failed: {', '.join(result.failed)} (see {result.index})",
              file=sys.stderr)
        return 1
    return 0
