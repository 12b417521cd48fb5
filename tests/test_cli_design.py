"""``segctrl design`` text output: every margin the JSON has is printed."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("design", ["lqr", "pid_cascade"])
def test_design_text_shows_the_lower_and_the_upper_gain_margin(capsys, design):
    from segctrl.cli import main

    path = str(ROOT / "designs" / f"{design}.toml")
    assert main(["design", path, "--json"]) == 0
    m = json.loads(capsys.readouterr().out)["margins"]["per_input"]["F_T"]
    assert main(["design", path]) == 0
    line = next(ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("margins at plant input F_T"))
    down = re.search(r"down ([-+][0-9.]+) dB", line)
    up = re.search(r"up ([-+][0-9.]+) dB", line)
    assert down and up, line
    assert float(down.group(1)) == pytest.approx(m["gain_margin_lower_db"], rel=1e-3)
    assert float(up.group(1)) == pytest.approx(m["gain_margin_upper_db"], rel=1e-3)
    assert m["gain_margin_upper_db"] > 20.0  # a real limit of the sampled loop, not infinity
