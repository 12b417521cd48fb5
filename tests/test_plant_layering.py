"""The plant layer's imports and its extension point: no cycle, nothing upward, no plant special-cased by name."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "segctrl"
PLANT = sorted((PACKAGE / "plant").glob("*.py"))
#: what the plant layer may import (anywhere in a module): the base layer and itself
PLANT_MAY_IMPORT = {"errors", "validation", "constants", "params", "design", "plant"}
#: modules that choose a plant: they go through the registry, never through a plant's name
CHOOSERS = ["robustness/campaign.py", "cli/plant_option.py", "sweep.py", "linearization.py", "params.py",
            "design.py"]


def _segctrl_imports(path: Path) -> list[tuple[str, bool]]:
    """(imported segctrl module, at module level) for every import statement of ``path``."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    top = set(map(id, tree.body))
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module]
        elif isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        else:
            continue
        out += [(n, id(node) in top) for n in names if n.startswith("segctrl.")]
    return out


def test_params_imports_no_plant_module():
    """params is the lower layer: no import of segctrl.plant there, at any level (no params <-> plant cycle)."""
    found = [m for m, _ in _segctrl_imports(PACKAGE / "params.py") if m.split(".")[1] != "errors"
             and m.split(".")[1] != "validation"]
    assert found == []


@pytest.mark.parametrize("path", PLANT, ids=lambda p: p.name)
def test_the_plant_layer_imports_nothing_above_it_and_all_at_module_level(path):
    for module, top_level in _segctrl_imports(path):
        assert module.split(".")[1] in PLANT_MAY_IMPORT, f"{path.name} imports {module}"
        assert top_level, f"{path.name} imports {module} inside a function"


@pytest.mark.parametrize("name", CHOOSERS)
def test_no_plant_is_chosen_by_its_name(name):
    tree = ast.parse((PACKAGE / name).read_text(encoding="utf-8"))
    named = [n.lineno for n in ast.walk(tree) if isinstance(n, ast.Constant) and n.value in ("slip", "ideal")]
    assert named == [], f"{name}: a plant named in code at lines {named} (use segctrl.plant.registry)"
