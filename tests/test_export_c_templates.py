"""The generated C of the linear controllers comes from the template files, filled strictly; the C modules
import one way."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import numpy as np
import pytest

from segctrl.controllers.base import DiscreteLinearForm, InputLimits
from segctrl.design import load_design
from segctrl.export import template
from segctrl.export.c_linear import generate_c
from segctrl.export.common import encoder_step, exportable_controller

EXPORT = Path(__file__).resolve().parents[1] / "segctrl" / "export"
TEMPLATES = EXPORT / "templates"
#: The templates of the linear export (the MPCs' are ``mpc_*``, filled by c_mpc.py and c_nmpc.py).
LINEAR_TEMPLATES = sorted(p.name for p in TEMPLATES.iterdir() if p.is_file() and not p.name.startswith("mpc_"))
#: The modules that write the linear C: none holds the C text itself.
LINEAR_MODULES = ("c_linear.py", "c_float.py", "c_parts.py")
#: C (and README) text that lives in the templates only.
TEMPLATE_TEXT = ("#ifndef", "#include <stdio.h>", "typedef struct", "_reset(void)", "_init(void)", "int main(void)",
                 "static void acc", "*s = sum;", "extern \"C\"", "## I/O contract", "Single precision: every",
                 "/* 1. u = Dc w", "/* 3. z+ = Ac z", "/* 4. output */", "return v < lo ?", "n_now_i - n_prev")
#: The modules whose segctrl imports all stand at module level.
MODULE_LEVEL_ONLY = ("c_linear.py", "c_float.py", "c_parts.py", "c_export.py", "c_realize.py", "build.py", "common.py")


def _forms():
    """(form, limits, encoder step) of loops on the states and on the sensors, and a form with every
    optional part: rate limits, anti-windup, a constant term and a gain below the float range."""
    for name in ("lqr", "pid_beta", "lqg", "complementary"):
        ctrl = exportable_controller(load_design(name), "c")
        yield ctrl.linear_form(), ctrl.limits, encoder_step(ctrl)
    rng = np.random.default_rng(0)
    nz = 4
    Bc = rng.normal(size=(nz, 5))
    Bc[0, 1] = 1e-50  # a float 0: only its residual is left (acc_small)
    form = DiscreteLinearForm(rng.normal(size=(nz, nz)) * 0.1, Bc, rng.normal(size=(2, nz)), rng.normal(size=(2, 5)),
                              [1.0, -0.01], 0.005, rng.normal(size=(nz, 2)), bz=rng.normal(size=nz))
    yield form, InputLimits(300.0, 0.3, 2000.0, 1.5), None


def test_every_linear_template_is_used(monkeypatch):
    """Generating the shipped loops in every precision and float mode reads each linear template."""
    read: set[str] = set()
    original = template.template_text

    def spy(name: str) -> str:
        read.add(name)
        return original(name)

    monkeypatch.setattr(template, "template_text", spy)
    for form, limits, step in _forms():
        for precision, mode in (("double", "dot2"), ("single", "dot2"), ("single", "plain")):
            generate_c(form, limits, "t", precision=precision, encoder_step=step, float_mode=mode)
    assert sorted(set(LINEAR_TEMPLATES) - read) == []


def _string_constants(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    return {node.value for node in ast.walk(tree) if isinstance(node, ast.Constant) and isinstance(node.value, str)}


def test_every_template_named_in_the_code_exists():
    named = {s for path in EXPORT.glob("*.py") for s in _string_constants(path)
             if re.fullmatch(r"\w+(\.\w+)*\.tmpl", s)}  # whole names (not an f-string's tail)
    assert named, "no template named in segctrl/export"
    assert sorted(named - {p.name for p in TEMPLATES.iterdir()}) == []


@pytest.mark.parametrize("module", LINEAR_MODULES)
def test_the_c_text_is_in_the_templates_not_in_python(module):
    text = (EXPORT / module).read_text(encoding="utf-8")
    assert [s for s in TEMPLATE_TEXT if s in text] == []


def test_rendering_refuses_a_missing_or_an_extra_field():
    fields = {"rows": "    z_next[0] = z[0];\n", "nz": "1"}
    assert template.render("linear_update.c.tmpl", **fields).endswith("z[i] = z_next[i];\n")
    with pytest.raises(KeyError, match="nz"):
        template.render("linear_update.c.tmpl", rows=fields["rows"])
    with pytest.raises(ValueError, match="no placeholder for extra"):
        template.render("linear_update.c.tmpl", **fields, extra="")


def _segctrl_imports(path: Path, *, module_level: bool) -> set[str]:
    """The segctrl modules ``path`` imports (at module level only, or anywhere)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    nodes = tree.body if module_level else list(ast.walk(tree))
    found = set()
    for node in nodes:
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found |= {node.module, *(f"{node.module}.{a.name}" for a in node.names)}  # a module or a submodule
        elif isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
    return {name for name in found if name.startswith("segctrl.")}


@pytest.mark.parametrize("module", MODULE_LEVEL_ONLY)
def test_the_c_modules_import_segctrl_at_module_level(module):
    path = EXPORT / module
    assert _segctrl_imports(path, module_level=False) == _segctrl_imports(path, module_level=True)


def test_the_export_modules_import_one_way():
    """No cycle among segctrl/export's modules, counting every import wherever it stands."""
    graph = {f"segctrl.export.{p.stem}": {m for m in _segctrl_imports(p, module_level=False)
                                          if m.startswith("segctrl.export.")}
             for p in EXPORT.glob("*.py") if p.stem != "__init__"}
    state: dict[str, str] = {}

    def visit(node: str, path: list[str]) -> None:
        state[node] = "open"
        for dep in sorted(graph.get(node, ())):
            assert state.get(dep) != "open", f"import cycle: {' -> '.join([*path, node, dep])}"
            if dep not in state:
                visit(dep, [*path, node])
        state[node] = "done"

    for node in sorted(graph):
        if node not in state:
            visit(node, [])
