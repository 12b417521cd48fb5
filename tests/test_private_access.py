"""No module of segctrl reads another object's private attributes.

A private attribute (``_name``, not a dunder) is read only through ``self`` or ``cls`` (or
``super()``): code that needs another object's state uses that object's public API (for the
MPCs: :meth:`~segctrl.controllers.mpc_common.MPCBase.solver_problem`, ``solve``,
``forget_warm_start``, ``run_copy``, ``warm_start``). The check reads every module's syntax tree:
an attribute ``X._name`` where X is not ``self``, ``cls`` or ``super()``, and a
``getattr``/``hasattr``/``setattr``/``delattr`` of a literal ``"_name"`` on such an X.

The package and the benchmarks are scanned. Allowed, each for its reason:

* :data:`MODULE_PRIVATES`: private names of the standard library's modules that are their
  documented API (``os._exit``: leave a forked worker without running the parent's handlers);
* :data:`ALLOWED`: the remaining reach-ins, by module and expression, each with its reason (a
  third-party object's internals used on purpose, or one that another change removes).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
ROOT = REPO / "segctrl"
#: The trees scanned: the package and the benchmarks (which time it through its public API).
SCANNED = ("segctrl", "benchmarks")

#: Standard-library modules whose private-looking names are documented API.
MODULE_PRIVATES = {"os": {"_exit"}}

#: (path under the repository, "expression._attr"): why it stays.
ALLOWED = {
    ("segctrl/controllers/mpc_linear.py", "self._solver._solver"):
        "OSQP's compiled solver behind osqp.OSQP: its public solve() copies every info field on each call",
    ("segctrl/studio/server.py", "self.server._http"): "the studio's HTTP server shutdown (standard library internals)",
    ("segctrl/studio/server.py", "http._sockets"): "the studio's HTTP server shutdown (standard library internals)",
    ("benchmarks/studio.py", "page._show_views"):
        "the studio benchmark times the page's redraw after a recompute (the page's own update handlers)",
    ("benchmarks/studio.py", "page._show_output_feedback"):
        "the studio benchmark times the page's redraw after a recompute (the page's own update handlers)",
    ("benchmarks/studio.py", "page._show_responses"):
        "the studio benchmark times the page's redraw after a recompute (the page's own update handlers)",
}

#: The MPC export and the batched policies: no reach-in at all, not even an allowed one.
STRICT = ("export/c_mpc.py", "export/c_nmpc.py", "export/template.py", "controllers/mpc_batch.py",
          "controllers/mpc_nonlinear_batch.py")

_REFLECTION = ("getattr", "hasattr", "setattr", "delattr")


def _is_private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def _own(node: ast.expr) -> bool:
    """``self``, ``cls`` or ``super()``: the object's own attributes."""
    if isinstance(node, ast.Name):
        return node.id in ("self", "cls")
    return (isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "super")


def private_reads(source: str) -> list[tuple[int, str]]:
    """``(line, "expression._attr")`` of every read of another object's private attribute in ``source``."""
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Attribute) and _is_private(node.attr):
            base = node.value
            if _own(base):
                continue
            if isinstance(base, ast.Name) and node.attr in MODULE_PRIVATES.get(base.id, ()):
                continue
            found.append((node.lineno, f"{ast.unparse(base)}.{node.attr}"))
        elif (isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id in _REFLECTION
              and len(node.args) >= 2 and isinstance(node.args[1], ast.Constant)
              and isinstance(node.args[1].value, str) and _is_private(node.args[1].value)
              and not _own(node.args[0])):
            found.append((node.lineno, f"{ast.unparse(node.args[0])}.{node.args[1].value}"))
    return found


def _modules() -> list[Path]:
    return sorted(p for tree in SCANNED for p in (REPO / tree).rglob("*.py"))


def test_the_checker_finds_reach_ins() -> None:
    src = """
import os
class A:
    def f(self, ctrl, cls):
        self._x; cls._y; super()._z; os._exit; self.__dict__; ctrl.__class__
        ctrl._H
        getattr(ctrl, "_ext", None)
        hasattr(self, "_ok")
        self.other._private
"""
    assert [e for _, e in private_reads(src)] == ["ctrl._H", "ctrl._ext", "self.other._private"]


def test_no_module_reads_another_objects_private_attributes() -> None:
    bad = []
    for path in _modules():
        rel = path.relative_to(REPO).as_posix()
        for line, expr in private_reads(path.read_text(encoding="utf-8")):
            if (rel, expr) not in ALLOWED:
                bad.append(f"{rel}:{line}: {expr}")
    assert not bad, ("private attributes of another object read (use its public API, or add an entry "
                     "with its reason to ALLOWED):\n" + "\n".join(bad))


@pytest.mark.parametrize("rel", STRICT)
def test_mpc_export_and_batch_policies_use_only_public_api(rel: str) -> None:
    path = ROOT / rel
    assert not private_reads(path.read_text(encoding="utf-8")), rel


@pytest.mark.parametrize("rel", STRICT)
def test_mpc_export_and_batch_policies_import_no_private_names(rel: str) -> None:
    tree = ast.parse((ROOT / rel).read_text(encoding="utf-8"))
    private = [f"{node.module}.{a.name}" for node in ast.walk(tree) if isinstance(node, ast.ImportFrom)
               for a in node.names if _is_private(a.name)]
    assert not private, f"{rel} imports private names: {private}"


def test_allowed_entries_name_real_modules() -> None:
    for rel, _ in ALLOWED:
        assert (REPO / rel).is_file(), rel


def test_every_allowed_entry_still_occurs() -> None:
    """A fixed reach-in is struck out of :data:`ALLOWED` (the list only shrinks)."""
    found = {(p.relative_to(REPO).as_posix(), expr) for p in _modules()
             for _, expr in private_reads(p.read_text(encoding="utf-8"))}
    stale = sorted(set(ALLOWED) - found)
    assert not stale, f"no longer read: strike these out of ALLOWED: {stale}"
