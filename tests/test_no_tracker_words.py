"""The package and its tests speak of what things are, never of the tracker item that made them."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
WORDS = re.compile(r"\b(issue|ticket)s?\b", re.IGNORECASE)


def test_no_tracker_words_in_the_package_benchmarks_and_designs():
    hits = []
    for folder in ("segctrl", "benchmarks", "designs", "examples", "scripts"):
        for path in sorted((ROOT / folder).rglob("*")):
            if path.suffix not in (".py", ".toml", ".sh") or "__pycache__" in path.parts:
                continue
            for n, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
                if WORDS.search(line):
                    hits.append(f"{path.relative_to(ROOT)}:{n}: {line.strip()}")
    assert hits == []
