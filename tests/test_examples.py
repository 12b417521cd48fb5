"""Every script in examples/ runs (in-process, with --quick) and prints what it promises."""

from __future__ import annotations

import runpy
import sys
from pathlib import Path

import pytest

EXAMPLES = sorted((Path(__file__).resolve().parents[1] / "examples").glob("*.py"))
EXPECT = {
    "design_lqr": ["K = ", "phase margin", "tipped: False"],
    "tune_pid_beta": ["beta cannot regulate speed", "False"],
    "bring_your_own_controller": ["segctrl closed loop: 8 poles", "(stable: True)", "lqg           False"],
    "user_plant_friction": ["plant: ViscousPlant, friction = 8 N s/m", "d x_ddot / d x_dot = -0.1580",
                            "viscous plant: tipped False", "Monte Carlo on the viscous plant: 4 runs"],
    "identify_rider": ["rider_mass", "inside: True", "K for the identified rider"],
    "compare_controllers": ["open_loop          True", "lqr               False", "pid_cascade       False"],
}


@pytest.mark.parametrize("path", EXAMPLES, ids=[p.stem for p in EXAMPLES])
def test_example_runs(path, capsys, monkeypatch):
    monkeypatch.setattr(sys, "argv", [str(path), "--quick"])
    runpy.run_path(str(path), run_name="__main__")
    out = capsys.readouterr().out
    for text in EXPECT.get(path.stem, []):
        assert text in out, (text, out)


def test_every_example_is_checked():
    assert {p.stem for p in EXAMPLES} == set(EXPECT)
