"""CONTRIBUTING.md's layer table is the one tests/test_architecture.py checks the code against."""

from __future__ import annotations

import re
from pathlib import Path

from test_architecture import LAYERS

ROOT = Path(__file__).resolve().parents[1]


def test_the_table_in_contributing_lists_the_layers_in_their_order():
    text = (ROOT / "CONTRIBUTING.md").read_text(encoding="utf-8")
    text = text[text.index("## The layers"):text.index("Three modules plug")]
    rows = re.findall(r"^\| ([a-z]+) \| (.*?) \|", text, re.M)
    table = [(name, cells) for name, cells in rows if name != "layer"]
    assert [name for name, _ in table] == [name for name, _ in LAYERS if name != "entry"]
    for (name, cells), (_, parts) in zip(table, LAYERS, strict=False):
        for part in parts - {"segctrl"}:
            assert f"`{part}" in cells, (name, part)
