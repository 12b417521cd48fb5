"""Atomic writes give files the mode a plain open() would; a store that is not SQLite is bad input."""

from __future__ import annotations

import os
import stat

import pytest

from segctrl.errors import SegctrlError
from segctrl.io import atomic_write_text, current_umask


@pytest.fixture
def umask_022():
    old = os.umask(0o022)
    yield
    os.umask(old)


def _mode(path) -> int:
    return stat.S_IMODE(os.stat(path).st_mode)


def test_new_file_respects_the_umask(tmp_path, umask_022):
    assert current_umask() == 0o022
    atomic_write_text(tmp_path / "a.csv", "x\n")
    assert _mode(tmp_path / "a.csv") == 0o644


def test_rewritten_file_keeps_its_mode(tmp_path, umask_022):
    f = tmp_path / "b.json"
    f.write_text("{}")
    os.chmod(f, 0o640)
    atomic_write_text(f, "[]")
    assert f.read_text() == "[]" and _mode(f) == 0o640


def test_cli_trajectory_file_is_world_readable_under_umask_022(tmp_path, umask_022, capsys):
    from segctrl.cli import main

    out = tmp_path / "run.csv"
    assert main(["simulate", "lqr", "--t-end", "0.2", "--save-trajectory", str(out)]) == 0
    assert _mode(out) == 0o644


def test_a_file_that_is_not_sqlite_is_refused_and_left_alone(tmp_path, capsys):
    from segctrl.cli import main
    from segctrl.robustness.store import ResultStore

    bad = tmp_path / "notes.sqlite"
    bad.write_text("my notes, not a database\n")
    with pytest.raises(SegctrlError, match="is not a readable SQLite store"):
        ResultStore.open(bad)
    assert main(["montecarlo", "robust", "--store", str(bad), "--resume", "--samples", "4"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(bad) in err[0]
    assert bad.read_text() == "my notes, not a database\n"
