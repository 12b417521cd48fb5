"""``segctrl studio``: tune a design in the browser (a local web app, :mod:`segctrl.studio`)."""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path
from typing import Any

from segctrl.cli.common import add_command, count_arg

__all__ = ["register", "report_arguments", "run"]


def register(sub: Any) -> None:
    p = add_command(
        sub, "studio",
        help="interactive design studio in the browser: poles, margins, responses, Monte Carlo as you edit",
        description="Start a local web app (Bokeh; pip install 'segctrl[studio]') on 127.0.0.1 and open it "
                    "in the default browser. The page shows the design's settings as controls (with units "
                    "and ranges; the estimator on the sensors and its settings too) and recomputes the "
                    "closed-loop poles, margins (with the estimator in the loop), Bode and Nyquist, the "
                    "nonlinear responses (0.2 rad tilt, push, 0 -> 3 -> 5.5 m/s ride) with their verdicts and "
                    "a quick Monte Carlo at each change; Save writes the design as TOML (inside the current "
                    "folder unless confirmed), Report builds its report. Without a design it starts from the "
                    "shipped LQR. Ctrl-C stops the server.")
    p.add_argument("--port", type=count_arg("--port", 0), default=5006,
                   help="TCP port (default 5006; 0 picks a free one; a port in use is refused)")
    p.add_argument("--host", default=None,
                   help="interface to listen on (default 127.0.0.1, this machine only; another host makes "
                        "the studio reachable from the network: a warning is printed)")
    p.add_argument("--no-browser", action="store_true", help="do not open the page in a browser")
    p.add_argument("--baseline", default=None, metavar="DESIGN",
                   help="design to compare with (default: the design the studio starts from)")
    p.add_argument("--report-args", default="", metavar="ARGS",
                   help="extra options of the Report button's segctrl report, e.g. \"--samples 200 --fast\" "
                        "(checked when the studio starts)")
    p.set_defaults(run=run)


#: Where the report the Report button builds goes and what it reports on: the studio sets them.
_REPORT_DESIGN, _REPORT_OUT = "<the studio's design>", "<the studio's report folder>"


def report_arguments(text: str, design: str) -> tuple[list[str], list[str]]:
    """The words of ``--report-args``, checked as ``segctrl report`` will check them, before any work.

    They are checked by the report command's own checks (:func:`segctrl.cli.report.check_report_args`,
    its parser included) on the design the studio starts from, so a value or a combination the
    report would refuse (``--samples -5``) is refused when the studio starts, not when the Report
    button is pressed.

    Parameters
    ----------
    text : str
        The option's value, quoted as in a shell.
    design : str
        The design file or shipped design's name the studio starts from.

    Returns
    -------
    words : list of str
        The options, as the Report button passes them.
    warnings : list of str
        The report's ``"warning: ..."`` lines for them.

    Raises
    ------
    UsageError
        Unbalanced quotes, an option, value or combination the report refuses (a design name among
        them: the studio reports on the design being edited), ``--out`` (its reports go under
        ``reports/``), ``--json`` or ``--help``.
    """
    from segctrl.cli import UsageError, attach_negative_values, build_parser
    from segctrl.cli.report import check_report_args
    from segctrl.errors import SegctrlError

    try:
        words = shlex.split(text)
    except ValueError as exc:
        raise UsageError(f"segctrl studio: --report-args {text!r}: {exc} (quote as in a shell, e.g. "
                         "--report-args \"--samples 200 --fast\")") from None
    shown = next((w for w in words if w in ("-h", "--help", "--json")), None)
    if shown is not None:
        raise UsageError(f"segctrl studio: --report-args {text!r}: {shown} is not an option of the Report button "
                         "(it builds the page; see segctrl report --help for its options)")
    try:
        # as the Report button runs it: the design, its --out, then the options (a design name among them
        # is an argument the parser does not take)
        ns = build_parser().parse_args(["report", _REPORT_DESIGN, "--out", _REPORT_OUT,
                                        *attach_negative_values(words)])
        if ns.out != _REPORT_OUT:
            raise UsageError(f"--out {ns.out!r}: the Report button writes its reports under reports/ in the "
                             "folder the studio started in")
        warnings = check_report_args(words, designs=[design])
    except SegctrlError as exc:
        raise UsageError(f"segctrl studio: --report-args {text!r}: {exc}") from None
    return words, [f"warning: --report-args: {w.removeprefix('warning: ')}" for w in warnings]


def run(args: argparse.Namespace) -> int:
    from segctrl.cli import UsageError
    from segctrl.errors import ParameterError
    from segctrl.params import parse_assignments

    if args.port > 65535:
        raise UsageError(f"segctrl studio: argument --port: port = {args.port}: must be in [0, 65535]")
    try:
        import bokeh  # noqa: F401
    except ImportError:
        raise UsageError("segctrl studio needs Bokeh: pip install 'segctrl[studio]'") from None
    from segctrl.studio.app import studio_app
    from segctrl.studio.model import DEFAULT_DESIGN, StudioSession
    from segctrl.studio.server import LOOPBACK, check_address, is_loopback, serve

    host = LOOPBACK if args.host is None else args.host
    start = Path.cwd()
    design = args.design if args.design is not None else DEFAULT_DESIGN
    session = StudioSession(design, start_dir=start)
    try:
        changes = parse_assignments(args.set_ or [])
    except ParameterError as exc:
        raise ParameterError(f"--set: {exc}") from None
    if changes:
        error = session.set_many({f"transporter.{k}": repr(float(v)) for k, v in changes.items()})
        if error is not None:
            raise ParameterError(f"--set: {error}")
    report_args, warnings = report_arguments(args.report_args, design)  # the report's own checks, before any work
    check_address(host, args.port)  # resolves, is this machine's, the port is free: else one line, before the app
    if not is_loopback(host):
        port = f"port {args.port}" if args.port else "its port"
        print(f"segctrl studio: warning: listening on {host}, not only this machine: anyone who reaches {port} "
              f"can change designs and write design files and reports in {start}", file=sys.stderr)
    for line in warnings:
        print(line, file=sys.stderr)
    app = studio_app(session.design, start_dir=start, baseline=args.baseline, report_args=report_args)
    return serve(app, port=args.port, host=host, open_browser=not args.no_browser, reports_dir=start / "reports")
