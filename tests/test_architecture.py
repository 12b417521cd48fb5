"""The import graph of segctrl, every import statement wherever it stands.

Each ``import``/``from ... import`` of a segctrl module is read with :func:`ast.walk`, at module
level and inside functions alike, and held to the rules of the house (CONTRIBUTING.md, "The
layers and what each may import"):

- the layer order: a module imports only its own layer and the layers below it
  (:data:`LAYERS`), whether at module level or inside a function;
- nothing outside ``segctrl/cli`` imports ``segctrl.cli``; ``segctrl/studio`` and
  ``segctrl/export`` do not import ``segctrl.report``;
- no module imports another module's ``_private`` name;
- the graph of all imports (module level and function level) has no cycle.

:data:`PLUGS` are the intended exceptions (named, each with its reason). :data:`PENDING` are the
known violations still being removed: each entry is named, and the list only shrinks (a test
fails when an entry no longer occurs, so that it is struck out).
"""

from __future__ import annotations

import ast
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "segctrl"

#: The layers, bottom first: a module may import its own layer and those listed before it.
#: A layer is named by the first part of a module's path under segctrl/ (the package or the
#: top-level module); ``segctrl`` itself (``segctrl/__init__.py``) re-exports the base and
#: the plant.
LAYERS: tuple[tuple[str, frozenset[str]], ...] = (
    ("errors", frozenset({"errors"})),
    ("foundation", frozenset({"validation", "_lazy", "constants", "io", "limits", "balance", "toml_text"})),
    ("plotting", frozenset({"plotting"})),  # draws what it is handed: nothing above errors and io
    ("base", frozenset({"params", "design"})),
    ("plant", frozenset({"plant", "sensors", "segctrl"})),
    ("model", frozenset({"linearization"})),
    ("analysis", frozenset({"analysis"})),
    ("controllers", frozenset({"controllers"})),
    ("estimation", frozenset({"estimation"})),
    # worst case over the parameter box: uncertain LFTs, mu bounds, a design's uncertain loop
    ("robust", frozenset({"robust"})),
    # the human who rides: the rider model's settings and dynamics (a controller beside the vehicle's)
    ("rider", frozenset({"rider"})),
    ("engine", frozenset({"simulate"})),
    ("studies", frozenset({"recovery", "robustness", "sweep", "reproduce", "design_analysis", "rideability",
                             "envelope", "identification"})),
    ("output", frozenset({"report", "export"})),
    ("applications", frozenset({"cli", "studio"})),
    ("entry", frozenset({"__main__"})),
)
RANK: dict[str, int] = {part: i for i, (_, parts) in enumerate(LAYERS) for part in parts}

#: Intended imports across the layer order: (importing module, imported module) -> reason.
PLUGS: dict[tuple[str, str], str] = {
    ("segctrl.controllers.mpc_batch", "segctrl.simulate.kernel"): "the batched linear MPC is an engine Policy",
    ("segctrl.controllers.mpc_nonlinear_batch", "segctrl.simulate.kernel"):
        "the batched nonlinear MPC is an engine Policy",
    ("segctrl.estimation.batch", "segctrl.simulate.kernel"): "the estimator before a batched policy is a Policy",
    ("segctrl.controllers.refloat_batch", "segctrl.simulate.kernel"): "the Refloat firmware law is an engine Policy",
    ("segctrl.sensors.reading", "segctrl.simulate.noise"): "the sensor reader draws the engine's noise streams",
    ("segctrl.analysis.sensitivity", "segctrl.simulate.openloop"):
        "the sensitivity law is fitted on open-loop runs of the plant (simulate/openloop.py: plant only)",
    ("segctrl.analysis.tuning", "segctrl.simulate.openloop"):
        "the thrust is tuned on open-loop runs of the plant (simulate/openloop.py: plant only)",
}


@dataclass(frozen=True)
class Pending:
    """A known violation still being removed: ``what`` it is, ``edges`` (importer, imported)."""

    what: str
    edges: frozenset[tuple[str, str]] = frozenset()
    private: frozenset[tuple[str, str]] = frozenset()  # (importing module, "module:_name")


#: The known violations, each to be struck out when fixed (the list only shrinks).
PENDING: tuple[Pending, ...] = ()
PENDING_EDGES = frozenset(e for p in PENDING for e in p.edges)
PENDING_PRIVATE = frozenset(e for p in PENDING for e in p.private)


@dataclass(frozen=True)
class Import:
    """One imported segctrl module (or name) of one import statement."""

    importer: str  # dotted module name
    module: str  # the imported module (a submodule when ``from package import submodule``)
    name: str | None  # the imported name of a ``from`` import, None for ``import``
    where: str  # path:line
    function_level: bool


def modules_under(root: Path) -> dict[str, Path]:
    """Dotted name -> path of every module of the segctrl tree under ``root``."""
    out = {}
    for path in sorted((root / "segctrl").rglob("*.py")):
        parts = list(path.relative_to(root).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        out[".".join(parts)] = path
    return out


MODULES: dict[str, Path] = modules_under(ROOT)


def _module_level_nodes(body: list[ast.stmt]) -> Iterator[ast.stmt]:
    """The statements that run on import (module level, inside top-level if/try blocks)."""
    for node in body:
        yield node
        if isinstance(node, (ast.If, ast.Try)):
            blocks = [node.body, node.orelse] + ([node.finalbody] if isinstance(node, ast.Try) else [])
            blocks += [h.body for h in getattr(node, "handlers", [])]
            for block in blocks:
                yield from _module_level_nodes(block)


def _resolve(importer: str, path: Path, node: ast.ImportFrom) -> str | None:
    """The absolute module of a ``from`` import (relative ones resolved), None for another package."""
    if node.level == 0:
        return node.module
    base = importer.split(".") if path.name == "__init__.py" else importer.split(".")[:-1]
    base = base[:len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def imports_of(importer: str, path: Path, modules: dict[str, Path], root: Path = ROOT) -> list[Import]:
    """Every segctrl import of one file: module level and inside functions (:func:`ast.walk`)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    top = {id(n) for n in _module_level_nodes(tree.body)}
    rel = path.relative_to(root)
    out = []
    for node in ast.walk(tree):
        fn = id(node) not in top
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.split(".")[0] == "segctrl":
                    out.append(Import(importer, alias.name, None, f"{rel}:{node.lineno}", fn))
        elif isinstance(node, ast.ImportFrom):
            mod = _resolve(importer, path, node)
            if mod is None or mod.split(".")[0] != "segctrl":
                continue
            for alias in node.names:
                sub = f"{mod}.{alias.name}"
                target = sub if sub in modules else mod
                out.append(Import(importer, target, None if target == sub else alias.name,
                                  f"{rel}:{node.lineno}", fn))
    return out


def all_imports(modules: dict[str, Path], root: Path = ROOT) -> list[Import]:
    return [imp for name, path in modules.items() for imp in imports_of(name, path, modules, root)]


IMPORTS = all_imports(MODULES)


def layer_part(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else parts[0]


def upward(imports: list[Import]) -> list[str]:
    """Imports that run up the layer order, not a plug nor pending."""
    bad = []
    for imp in imports:
        a, b = RANK.get(layer_part(imp.importer)), RANK.get(layer_part(imp.module))
        if a is None or b is None:
            bad.append(f"{imp.where}: {imp.importer} or {imp.module} is in no layer of LAYERS")
        elif b > a and (imp.importer, imp.module) not in PLUGS and (imp.importer, imp.module) not in PENDING_EDGES:
            bad.append(f"{imp.where}: {imp.importer} ({LAYERS[a][0]}) imports {imp.module} ({LAYERS[b][0]})")
    return bad


def private_imports(imports: list[Import]) -> list[str]:
    """Imports of another module's ``_private`` name (dunders such as ``__version__`` are public)."""
    bad = []
    for imp in imports:
        if imp.name is None or not imp.name.startswith("_") or imp.name.startswith("__"):
            continue
        if imp.module == imp.importer or (imp.importer, f"{imp.module}:{imp.name}") in PENDING_PRIVATE:
            continue
        bad.append(f"{imp.where}: {imp.importer} imports {imp.module}.{imp.name}")
    return bad


def cycles(imports: list[Import]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), pending edges left out."""
    graph: dict[str, set[str]] = {}
    for imp in imports:
        if imp.module != imp.importer and (imp.importer, imp.module) not in PENDING_EDGES:
            graph.setdefault(imp.importer, set()).add(imp.module)
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def banned_applications(imports: list[Import]) -> list[str]:
    """segctrl.cli imported outside segctrl/cli; segctrl.report imported by the studio or the export."""
    bad = []
    for imp in imports:
        src, dst = layer_part(imp.importer), layer_part(imp.module)
        if dst == "cli" and src not in ("cli", "__main__"):
            bad.append(f"{imp.where}: {imp.importer} imports {imp.module} (the command line)")
        if dst == "report" and src in ("studio", "export"):
            bad.append(f"{imp.where}: {imp.importer} imports {imp.module} (the report)")
    return bad


# ----------------------------------------------------------------------------- the rules
def test_every_import_statement_is_read():
    # the function-level ones too (the command line's, which import what each command runs)
    assert sum(imp.function_level for imp in IMPORTS) > 30
    assert sum(not imp.function_level for imp in IMPORTS) > 100
    assert set(map(layer_part, MODULES)) <= set(RANK), sorted(set(map(layer_part, MODULES)) - set(RANK))


def test_no_import_runs_up_the_layers():
    bad = upward(IMPORTS)
    assert not bad, "\n".join(bad)


def test_nothing_outside_the_command_line_imports_it_and_the_studio_and_export_not_the_report():
    bad = banned_applications(IMPORTS)
    assert not bad, "\n".join(bad)


def test_no_module_imports_another_modules_private_name():
    bad = private_imports(IMPORTS)
    assert not bad, "\n".join(bad)


def test_the_import_graph_has_no_cycle():
    found = cycles(IMPORTS)
    assert not found, found


def test_every_pending_entry_still_occurs():
    """A fixed violation is struck out of :data:`PENDING` (the list only shrinks)."""
    edges = {(imp.importer, imp.module) for imp in IMPORTS}
    private = {(imp.importer, f"{imp.module}:{imp.name}") for imp in IMPORTS if imp.name}
    gone = [p.what for p in PENDING if not (p.edges & edges or p.private & private)]
    assert not gone, f"fixed: strike these out of PENDING: {gone}"
    stale = sorted(e for p in PENDING for e in p.edges if e not in edges)
    stale += sorted(e for p in PENDING for e in p.private if e not in private)
    assert not stale, f"no longer imported: strike these out of PENDING: {stale}"
    assert {(a, b) for a, b in PLUGS} <= edges, sorted(set(PLUGS) - edges)


# ----------------------------------------------------------------------------- the rules catch a violation
def _with(tmp_path: Path, files: dict[str, str]) -> list[Import]:
    """The imports of a small segctrl tree written under ``tmp_path``."""
    for rel, text in files.items():
        p = tmp_path / "segctrl" / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text, encoding="utf-8")
    return all_imports(modules_under(tmp_path), tmp_path)


@pytest.mark.parametrize("files, rule", [
    # a function-level import up the layers (controllers -> the engine)
    ({"controllers/lq.py": "def f():\n    from segctrl.simulate.closedloop import simulate\n",
      "simulate/closedloop.py": ""}, upward),
    # the studio reaching into the command line, inside a function
    ({"studio/model.py": "def f():\n    from segctrl.cli.design import design_report\n",
      "cli/design.py": ""}, banned_applications),
    # the export importing the report
    ({"export/sil.py": "from segctrl.report.sections.responses import scenarios\n",
      "report/sections/responses.py": ""}, banned_applications),
    # another module's private name
    ({"controllers/lqi.py": "from segctrl.controllers.lq import _weights\n", "controllers/lq.py": ""},
     private_imports),
])
def test_each_rule_fails_on_a_violation(tmp_path, files, rule):
    assert rule(_with(tmp_path, files))


def test_a_cycle_hidden_in_functions_is_found(tmp_path):
    imports = _with(tmp_path, {
        "studio/model.py": "def f():\n    from segctrl.studio.sensing import views\n",
        "studio/sensing.py": "def g():\n    from segctrl.studio.model import frequency_grid\n",
    })
    assert cycles(imports) == [["segctrl.studio.model", "segctrl.studio.sensing"]]
