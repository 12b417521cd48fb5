"""CONTRIBUTING.md's layer table holds in the code: what each layer imports at module level.

The table says which segctrl layers each layer may import at module level (heavier or upward
imports happen inside the functions that need them), that plotting never imports a
computation module, that nothing below the output layers (report, export) imports them, and
that nothing but ``__main__`` imports the applications (the command line, the studio).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "segctrl"

BASE = {"errors", "validation", "constants", "params", "design", "io", "_lazy", "balance"}
BELOW_STUDIES = BASE | {"plant", "sensors", "linearization", "analysis", "controllers", "estimation", "simulate"}
#: layer -> the layers it may import at module level (CONTRIBUTING.md, "The layers")
ALLOWED: dict[str, set[str]] = {
    **{name: BASE for name in BASE},
    "__init__": BASE | {"plant"},  # the top-level package re-exports the base names and the plant
    "plant": BASE,
    "sensors": BASE,
    "linearization": BASE | {"plant"},
    "analysis": BASE | {"linearization"},
    "controllers": BASE,
    "estimation": BASE | {"controllers", "sensors"},
    "simulate": BASE | {"plant", "sensors", "controllers"},
    "recovery": BELOW_STUDIES,
    "design_analysis": BELOW_STUDIES,
    "robustness": BELOW_STUDIES | {"recovery"},
    "sweep": BELOW_STUDIES,
    "reproduce": BELOW_STUDIES,
    "plotting": {"errors", "io"},
}
#: the output layers (they may import anything below the applications) and the applications
TOP = {"report", "export", "cli", "studio", "__main__"}
#: the exceptions CONTRIBUTING.md names: a module that plugs into the engine's own classes
EXCEPTIONS: dict[str, set[str]] = {
    "controllers/mpc_batch.py": {"simulate"},  # the batched MPC is an engine Policy
    "controllers/mpc_nonlinear_batch.py": {"simulate"},  # so is the batched nonlinear MPC
    "controllers/mpc_nonlinear_newton.py": {"plant"},  # its numba SQP inlines the plant's equations
    "sensors/reading.py": {"simulate"},        # reads the sensors inside the engine's loop
}
APPS = {"cli", "studio", "__main__"}


def _layer(path: Path) -> str:
    rel = path.relative_to(PACKAGE)
    return rel.parts[0] if len(rel.parts) > 1 else rel.stem


def _imports(path: Path, *, module_level: bool) -> set[str]:
    """The segctrl layers imported by ``path`` (only its module-level statements if asked)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    nodes = tree.body if module_level else list(ast.walk(tree))
    found = set()
    for node in nodes:
        names = []
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module]
        elif isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        for name in names:
            parts = name.split(".")
            if parts[0] == "segctrl" and len(parts) > 1:
                found.add(parts[1])
    return found


MODULES = sorted(PACKAGE.rglob("*.py"))


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(PACKAGE)))
def test_module_level_imports_follow_the_layer_table(path):
    layer = _layer(path)
    if layer in TOP:
        return
    # a layer not in the table yet is held to the studies' rule until it is added
    allowed = ALLOWED.get(layer, BELOW_STUDIES) | EXCEPTIONS.get(str(path.relative_to(PACKAGE)), set())
    upward = _imports(path, module_level=True) - allowed - {layer}
    assert not upward, f"{path.relative_to(ROOT)} imports {sorted(upward)} at module level"


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(PACKAGE)))
def test_nothing_below_imports_the_report_or_the_command_line(path):
    layer = _layer(path)
    used = _imports(path, module_level=False)
    if layer not in TOP:
        assert not used & TOP, f"{path.relative_to(ROOT)} imports {sorted(used & TOP)}"
    elif layer not in APPS:
        assert not used & APPS, f"{path.relative_to(ROOT)} imports {sorted(used & APPS)}"
    if layer == "plotting":
        assert used <= {"errors", "io", "plotting"}, f"{path.relative_to(ROOT)} imports {sorted(used)}"


def test_the_table_in_contributing_names_every_layer():
    text = (ROOT / "CONTRIBUTING.md").read_text(encoding="utf-8")
    for layer in set(ALLOWED) - {"__init__"} | (TOP - {"__main__"}):
        assert f"`{layer}" in text, layer
