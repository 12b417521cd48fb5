"""``segctrl robust --tune``: its options refused before any work, one line on stderr, exit 2."""

from __future__ import annotations

import contextlib
import io
from pathlib import Path

import pytest

from segctrl.cli import main

pytest.importorskip("clarabel")

DESIGNS = Path(__file__).resolve().parents[1] / "designs"


def _run(argv: list[str]) -> tuple[int, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main(argv)
    return rc, err.getvalue()


@pytest.mark.parametrize(("argv", "needle"), [
    (["robust", "mpc_linear", "--tune", "--box", "rider_mass=45:110"], "mpc"),
    (["robust", "lqr", "--tune", "--box", "rider_mass=45:110", "--settle-max", "0"], "settle_max"),
    (["robust", "lqr", "--out", "x.toml"], "--tune only"),
    (["robust", "lqr", "--max-solves", "0"], "--max-solves"),
    (["robust", "lqr", "--params", "rider_mass,"], "--params"),
    (["robust", "lqr", "--params", "rider_mas"], "--params 'rider_mas'"),
    (["robust", "lqr", "--tune", "--box", "rider_mass=45:110", "--out", "x.txt"], "--out"),
    (["robust", str(DESIGNS / "lqr.toml"), "--tune", "--box", "rider_mass=45:110", "--out",
      str(DESIGNS / "lqr.toml")], "the design being tuned"),
])
def test_tune_options_are_checked_first(argv: list[str], needle: str, tmp_path: Path,
                                        monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    rc, err = _run(argv)
    assert rc == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and needle.lower() in lines[0].lower(), err
    assert not list(tmp_path.iterdir())  # nothing written
