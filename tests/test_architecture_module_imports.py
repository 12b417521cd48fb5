"""segctrl's own modules are imported at module level, where the import graph shows them.

A function-level import of a segctrl module hides an edge of the graph (a cycle or an import up
the layers can sit behind it unseen). It stays only where it buys something a reader can name:
in segctrl/cli (each command imports what it runs, so ``segctrl --help`` starts fast), in a
package ``__init__`` (its lazy table of public names), and in the few places listed in
:data:`FUNCTION_LEVEL`, each with its reason.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "segctrl"

#: (module, imported module) -> why the import waits for the call.
FUNCTION_LEVEL: dict[tuple[str, str], str] = {
    ("segctrl.controllers.mpc_nonlinear", "segctrl.controllers.mpc_nonlinear_batch"):
        "the batched policy imports numba and its compiled SQP; only a batch of runs asks for it",
    ("segctrl.simulate.closedloop", "segctrl.simulate.kernel_numba"):
        "the compiled batch kernel imports numba; a single run and `import segctrl.simulate` start without it",
    ("segctrl.simulate.kernel", "segctrl.simulate.interval_numba"):
        "the compiled one-run interval imports numba; the engine's numpy path and every command that "
        "never integrates one ideal run start without it",
}


def _is_internal(node: ast.Import | ast.ImportFrom) -> bool:
    if isinstance(node, ast.ImportFrom):
        return node.level > 0 or (node.module or "").split(".")[0] == "segctrl"
    return any(a.name.split(".")[0] == "segctrl" for a in node.names)


def _target(module: str, node: ast.Import | ast.ImportFrom, is_package: bool) -> str:
    if isinstance(node, ast.Import):
        return node.names[0].name
    if node.level == 0:
        return node.module or ""
    base = module.split(".") if is_package else module.split(".")[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join([*base, node.module] if node.module else base)


def function_level_imports(path: Path, module: str | None = None) -> list[tuple[int, str]]:
    """(line, imported module) of each import of a segctrl module inside a function of ``path``
    (the module ``module``, by default the one ``path`` is in the tree)."""
    module = _module(path) if module is None else module
    is_package = path.name == "__init__.py"
    found: list[tuple[int, str]] = []

    def visit(node: ast.AST, in_function: bool) -> None:
        for child in ast.iter_child_nodes(node):
            inside = in_function or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))
            if isinstance(child, (ast.Import, ast.ImportFrom)) and in_function and _is_internal(child):
                found.append((child.lineno, _target(module, child, is_package)))
            visit(child, inside)

    visit(ast.parse(path.read_text(encoding="utf-8")), False)
    return found


def _module(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    return ".".join(rel.parts[:-1] if rel.name == "__init__" else rel.parts)


def test_segctrl_modules_are_imported_at_module_level():
    hidden = []
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(PACKAGE).as_posix()
        if rel.startswith("cli/") or path.name == "__init__.py":
            continue
        for line, target in function_level_imports(path):
            if (_module(path), target) not in FUNCTION_LEVEL:
                hidden.append(f"segctrl/{rel}:{line} imports {target} inside a function")
    assert not hidden, "import these at module level (or list them, with the reason):\n" + "\n".join(hidden)


def test_the_listed_exceptions_are_few_documented_and_still_there():
    assert len(FUNCTION_LEVEL) <= 12
    present = set()
    for path in PACKAGE.rglob("*.py"):
        present |= {(_module(path), target) for _, target in function_level_imports(path)}
    for key, reason in FUNCTION_LEVEL.items():
        assert key in present, f"{key} is listed but no longer imported inside a function: drop it"
        assert len(reason.split()) >= 5, f"{key}: say why the import waits for the call"


def test_the_scan_sees_a_function_level_import(tmp_path):
    """The scan itself: an import inside a function (also nested, also relative) is found."""
    probe = tmp_path / "probe.py"
    src = ("import segctrl.params\n\n\ndef f():\n    from segctrl.io import atomic_path\n\n"
           "    def g():\n        from . import params\n    return g\n")
    probe.write_text(src, encoding="utf-8")
    assert function_level_imports(probe, "segctrl.probe") == [(5, "segctrl.io"), (8, "segctrl")]
