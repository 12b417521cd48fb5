"""The suite's own set-up: scripts/test.sh's workers and the order tests/conftest.py gives the files."""

from __future__ import annotations

from pathlib import Path

from conftest import LONGEST_FIRST, pytest_collection_modifyitems

TESTS = Path(__file__).resolve().parent


def test_every_longest_first_file_exists_once():
    assert len(set(LONGEST_FIRST)) == len(LONGEST_FIRST)
    missing = [name for name in LONGEST_FIRST if not (TESTS / name).is_file()]
    assert not missing, f"tests/conftest.py LONGEST_FIRST names files that are gone: {missing}"


def test_the_longest_files_come_first_and_the_rest_keep_their_order():
    class Item:
        def __init__(self, name: str, k: int) -> None:
            self.path, self.k = TESTS / name, k

    names = ["test_a.py", *reversed(LONGEST_FIRST), "test_b.py"]
    items = [Item(name, k) for name in names for k in range(2)]
    pytest_collection_modifyitems(None, items)
    order = [(item.path.name, item.k) for item in items]
    assert order == [(name, k) for name in (*LONGEST_FIRST, "test_a.py", "test_b.py") for k in range(2)]


def test_script_runs_whole_files_on_workers_in_collection_order():
    script = (TESTS.parent / "scripts" / "test.sh").read_text(encoding="utf-8")
    line = next(s for s in script.splitlines() if s.startswith("python -m pytest"))
    assert "--dist loadfile" in line and "--no-loadscope-reorder" in line and '-n "${SEGCTRL_TEST_WORKERS:-2}"' in line
    assert line.endswith('"$@"')
