"""CONTRIBUTING.md's recipes for a plant, a sensor and an estimator, followed literally once.

Each recipe's files are written where it says (its ``python`` and ``toml`` blocks, under the file
name it gives), then its ``bash`` block is run: ``segctrl ...`` lines in-process through
``segctrl.cli.main``, ``python FILE`` lines with :func:`runpy.run_path`.
"""

from __future__ import annotations

import json
import re
import runpy
import shlex
import sys
import textwrap
from pathlib import Path

import pytest

from segctrl.cli import main

CONTRIBUTING = Path(__file__).resolve().parents[1] / "CONTRIBUTING.md"
FENCE = re.compile(r"^( *)```(\w+)\n(.*?)^\1```", re.S | re.M)
FILE = re.compile(r"`([\w./-]+\.(?:py|toml))`")


def _recipe(title: str) -> str:
    text = CONTRIBUTING.read_text(encoding="utf-8")
    start = text.index(f"### {title}\n")
    end = min(i for i in (text.find("\n### ", start + 4), text.find("\n## ", start + 4)) if i > 0)
    return text[start:end]


def _follow(title: str, folder: Path, capsys) -> list[str]:
    """Write the recipe's files into ``folder`` and run its commands there; their outputs."""
    recipe = _recipe(title)
    outputs, last = [], 0
    for block in FENCE.finditer(recipe):
        lang, body = block.group(2), textwrap.dedent(block.group(3))
        if lang in ("python", "toml"):
            names = FILE.findall(recipe[last:block.start()])
            assert names, f"{title}: a {lang} block without a file name before it"
            (folder / names[-1]).write_text(body, encoding="utf-8")
        elif lang == "bash":
            for line in body.splitlines():
                words = shlex.split(line, comments=True)
                if not words:
                    continue
                if words[0] == "segctrl":
                    assert main(words[1:]) == 0, line
                elif words[0] == "python":
                    runpy.run_path(str(folder / words[1]), run_name="__main__")
                else:  # pragma: no cover - a recipe command the test does not know
                    raise AssertionError(f"{title}: cannot run {line!r}")
                outputs.append(capsys.readouterr().out)
        last = block.end()
    return outputs


def _design_json(capsys, path: str) -> str:
    assert main(["design", str(CONTRIBUTING.parent / path), "--json"]) == 0
    return capsys.readouterr().out


@pytest.fixture
def folder(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.syspath_prepend(str(tmp_path))  # `python run_x.py` finds the recipe's modules beside it
    yield tmp_path
    for name in ("my_plant", "my_gyro", "my_estimator"):
        sys.modules.pop(name, None)


def test_add_a_plant(folder, capsys):
    design, run, mc = _follow("Add a plant", folder, capsys)
    K = json.loads(design)["gains"]["K"]
    assert json.loads(run)["ok"] is True
    assert json.loads(mc)["samples"] == 4
    from segctrl.design import load_design
    from segctrl.linearization import design_model, upright_closed_form

    model = design_model(load_design("my_plant.toml"))  # its rhs linearized: B scaled by the thrust gain
    closed = upright_closed_form()
    assert model.B[:, 0] == pytest.approx(0.8 * closed.B[:, 0], rel=1e-6, abs=1e-9)
    assert model.A == pytest.approx(closed.A, rel=1e-6, abs=1e-9)
    ideal = json.loads(_design_json(capsys, "designs/lqr.toml"))["gains"]["K"]
    assert K != ideal


def test_add_a_sensor(folder, capsys):
    (out,) = _follow("Add a sensor", folder, capsys)
    assert "tipped: False" in out


def test_add_an_estimator(folder, capsys):
    (out,) = _follow("Add an estimator", folder, capsys)
    assert "tipped: False" in out
