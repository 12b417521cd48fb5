"""The CLI in-process, as the tests call it."""

from __future__ import annotations

import subprocess

from segctrl.cli import main


def run_main(capsys, *args) -> subprocess.CompletedProcess:
    """``segctrl ARGS`` through main() in this process: exit code, stdout and stderr as a subprocess gives them
    (``--help`` and ``--version`` leave argparse by SystemExit, as the console script does)."""
    capsys.readouterr()
    try:
        rc = main(list(args))
    except SystemExit as exc:
        rc = exc.code if isinstance(exc.code, int) else 1
    cap = capsys.readouterr()
    return subprocess.CompletedProcess(list(args), rc, cap.out, cap.err)
