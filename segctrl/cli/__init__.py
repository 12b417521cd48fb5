"""The ``segctrl`` command line.

Each subcommand is a module of this package with ``register(subparsers)`` and
``run(args) -> int``; :data:`COMMANDS` lists them.

Exit codes: 0 success; 2 a user error -- a :class:`~segctrl.errors.SegctrlError` (bad
option, value, design file, or a file the user named that cannot be read or written),
printed as one line on stderr; 1 anything else, which is a bug in segctrl, shown with its
traceback; 130 interrupted. ``segctrl --debug COMMAND ...`` shows the traceback of a user
error too.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import os
import re
import sys
import traceback
from collections.abc import Sequence
from pathlib import Path

from segctrl.errors import SegctrlError

__all__ = ["COMMANDS", "UsageError", "main"]

#: Subcommand modules, in the order --help lists them.
COMMANDS: tuple[str, ...] = ("analyze", "design", "rider", "designs", "simulate", "reproduce", "report", "montecarlo",
                             "robust", "tune_thrust", "sweep", "recovery", "envelope", "identify", "export", "sil",
                             "studio")


class UsageError(SegctrlError):
    """Bad command-line usage (unknown option, missing argument, non-number)."""


class Parser(argparse.ArgumentParser):
    """ArgumentParser whose errors are one line and a UsageError (exit 2)."""

    def error(self, message: str) -> None:  # type: ignore[override]
        raise UsageError(f"{self.prog}: {message}")


def build_parser() -> Parser:
    """The top-level parser with every subcommand registered."""
    from segctrl import __version__

    parser = Parser(prog="segctrl", description="Control design for two-wheeled self-balancing transporters.")
    parser.add_argument("--version", action="version", version=f"segctrl {__version__}")
    parser.add_argument("--debug", action="store_true",
                        help="show the traceback of every error, user errors included")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=Parser)
    for name in COMMANDS:
        importlib.import_module(f"segctrl.cli.{name}").register(sub)
    return parser


def _names_user_path(exc: OSError, argv: Sequence[str]) -> bool:
    """True if ``exc`` is about a path named on the command line: that path, a folder above it
    (being created) or a file inside it."""
    names = [n for n in (exc.filename, exc.filename2) if n is not None]
    if not names:
        return False
    given = set()
    for arg in argv:
        given.add(arg)
        if "=" in arg:
            given.add(arg.partition("=")[2])
    given.discard("")
    for name in names:
        path = Path(os.path.abspath(os.fspath(name)))
        for arg in given:
            target = Path(os.path.abspath(arg))
            if path == target or path in target.parents or target in path.parents:
                return True
    return False


_NEGATIVE_VALUE = re.compile(r"^-(\d|\.\d)")


def attach_negative_values(argv: Sequence[str]) -> list[str]:
    """``--opt -0.05:0.2:26`` -> ``--opt=-0.05:0.2:26``: a value that starts with a minus sign.

    argparse takes a token that starts with '-' for an option unless it is a plain negative
    number, so a negative range (``--beta -0.05:0.2:26``, the sweep's documented default) or list
    (``--beta -0.1,0.1``) was refused as "expected one argument". A token that starts with a
    minus and a digit and follows a long option without ``=`` is that option's value (segctrl's
    positional arguments are design names, never negative numbers).
    """
    out: list[str] = []
    for tok in argv:
        prev = out[-1] if out else ""
        if prev.startswith("--") and "=" not in prev and prev != "--" and _NEGATIVE_VALUE.match(tok):
            out[-1] = f"{prev}={tok}"
        else:
            out.append(tok)
    return out


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``segctrl`` console script; returns the exit code.

    See the module docstring for the exit codes and ``--debug``.
    """
    argv = attach_negative_values(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    debug = "--debug" in argv[: next((i for i, a in enumerate(argv) if a in COMMANDS), len(argv))]
    try:
        args = parser.parse_args(argv)
        debug = debug or bool(args.debug)
        if args.command is None:
            parser.print_help()
            return 2
        from segctrl.cli.common import preflight_outputs

        preflight_outputs(args)  # an output path that cannot be written: refused before any work
        return int(args.run(args) or 0)
    except KeyboardInterrupt:
        print("segctrl: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # the reader of stdout went away (segctrl ... | head): stop quietly, as other tools do
        with contextlib.suppress(OSError, ValueError):
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141
    except Exception as exc:
        user = isinstance(exc, SegctrlError) or (isinstance(exc, OSError) and _names_user_path(exc, argv))
        if not user:
            traceback.print_exc()
            print(f"segctrl: internal error (a bug in segctrl, not in your input): {type(exc).__name__}: {exc}",
                  file=sys.stderr)
            return 1
        if debug:
            traceback.print_exc()
        print(f"segctrl: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
