"""No module asks an object of its own code base whether it has an attribute: it calls what is declared.

:mod:`tests.test_architecture_protocol` covers the declared hooks of the protocols (Controller, Estimator,
Policy, DiscreteLinearForm). This test is stricter: every ``getattr``/``hasattr`` with a literal attribute
name on an object that is not ``self`` or ``cls`` is refused, unless it is listed in :data:`ALLOWED` with
its reason -- objects that are not segctrl's (a python-control system, an argparse namespace shared by
several commands, a numpy scalar, a third-party module or app). A learned attribute of another object
(``x.K_``) is read directly where the object declares it, or through a declared method.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "segctrl"

#: (module, attribute) -> why the probe stays: the object is not segctrl's own.
ALLOWED: dict[tuple[str, str], str] = {
    ("segctrl/analysis/_common.py", "dt"): "a python-control system or a PolesResult (either is accepted)",
    ("segctrl/analysis/_common.py", "A"): "a python-control system or a PolesResult (either is accepted)",
    ("segctrl/analysis/_common.py", "num"): "a python-control system or a PolesResult (either is accepted)",
    ("segctrl/analysis/_common.py", "poles"): "a python-control system or a PolesResult (either is accepted)",
    ("segctrl/analysis/assertions.py", "poles"): "a python-control system, a PolesResult or an array",
    ("segctrl/analysis/assertions.py", "dt"): "a python-control system, a PolesResult or an array",
    ("segctrl/analysis/assertions.py", "eigenvalues"): "a python-control system, a PolesResult or an array",
    ("segctrl/analysis/assertions.py", "modes"): "a python-control system, a PolesResult or an array",
    ("segctrl/analysis/loops.py", "Ac"): "a controller form or a gain matrix (the analysis layer sits below the "
                                         "controllers' DiscreteLinearForm)",
    ("segctrl/analysis/loops.py", "Dc"): "a controller form or a gain matrix",
    ("segctrl/cli/common.py", "design"): "an argparse namespace: shared by commands that do not all have --design",
    ("segctrl/cli/common.py", "set_"): "an argparse namespace: shared by commands that do not all have --set",
    ("segctrl/cli/design.py", "delay"): "an argparse namespace shared by design and its callers",
    ("segctrl/cli/montecarlo.py", "plant"): "an argparse namespace shared by montecarlo and report",
    ("segctrl/cli/montecarlo.py", "item"): "a numpy scalar or a Python number",
    ("segctrl/cli/simulate.py", "speed_max"): "an argparse namespace shared by simulate, rider and sil",
    ("segctrl/cli/simulate.py", "excite"): "an argparse namespace shared by simulate, rider and sil",
    ("segctrl/cli/simulate.py", "method"): "an argparse namespace shared by simulate, rider and sil",
    ("segctrl/cli/simulate.py", "rider_settings"): "an argparse namespace shared by simulate, rider and sil",
    ("segctrl/controllers/base.py", "get_params"): "get_params(deep=True) on any parameter's value",
    ("segctrl/robustness/store.py", "get_params"): "jsonable() of any value",
    ("segctrl/controllers/mpc_linear.py", "_solver"): "OSQP's compiled solver behind osqp.OSQP (third party)",
    ("segctrl/export/c_mpc.py", "__version__"): "the osqp module",
    ("segctrl/export/c_nmpc.py", "__version__"): "the casadi module",
    ("segctrl/report/progress.py", "isatty"): "any text stream",
    ("segctrl/report/background.py", "__qualname__"): "any callable (a functools.partial has no __qualname__)",
    ("segctrl/validation.py", "item"): "a numpy scalar or a Python number",
    ("segctrl/studio/jupyter.py", "pages"): "the Panel/Bokeh app object",
    ("segctrl/studio/jupyter.py", "close_all"): "the Panel/Bokeh app object",
    ("segctrl/studio/server.py", "close_all"): "the Panel/Bokeh app object",
}


def _own(node: ast.expr) -> bool:
    return isinstance(node, ast.Name) and node.id in ("self", "cls")


def probes(tree: ast.AST) -> list[tuple[int, str, str]]:
    found = []
    for node in ast.walk(tree):
        if (isinstance(node, ast.Call) and isinstance(node.func, ast.Name)
                and node.func.id in ("getattr", "hasattr") and len(node.args) >= 2
                and isinstance(node.args[1], ast.Constant) and isinstance(node.args[1].value, str)
                and not _own(node.args[0])):
            found.append((node.lineno, node.func.id, node.args[1].value))
    return found


def bad_probes(root: Path = PACKAGE) -> list[str]:
    bad = []
    for path in sorted(root.rglob("*.py")):
        rel = path.relative_to(root.parent).as_posix()
        for line, func, attr in probes(ast.parse(path.read_text(encoding="utf-8"), filename=rel)):
            if (rel, attr) not in ALLOWED:
                bad.append(f"{rel}:{line}: {func}(..., {attr!r}): call what the object declares")
    return bad


def test_no_module_probes_another_object():
    bad = bad_probes()
    assert not bad, "\n".join(bad)


def test_every_allowed_probe_still_exists():
    for (rel, attr), _why in ALLOWED.items():
        found = {a for _, _, a in probes(ast.parse((PACKAGE.parent / rel).read_text(encoding="utf-8")))}
        assert attr in found, (rel, attr)


@pytest.mark.parametrize("source", [
    'def f(c):\n    return getattr(c, "solve_times_", [])\n',
    'def f(c):\n    return hasattr(c, "Q_")\n',
])
def test_a_probe_put_back_is_found(tmp_path, source):
    pkg = tmp_path / "segctrl"
    pkg.mkdir()
    (pkg / "probe.py").write_text(source, encoding="utf-8")
    assert len(bad_probes(pkg)) == 1
