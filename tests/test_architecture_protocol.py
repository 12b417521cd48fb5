"""The controller, estimator and engine-policy protocols are called, never probed.

Every hook of :class:`~segctrl.controllers.base.Controller`,
:class:`~segctrl.estimation.base.Estimator`, the engine's :class:`~segctrl.simulate.kernel.Policy`
and the fields of :class:`~segctrl.controllers.base.DiscreteLinearForm` is declared on the class with
its default, so no
module of segctrl asks ``getattr(obj, "hook", default)`` or ``hasattr(obj, "hook")`` for one:
the test reads every module with :mod:`ast` and fails on such a call. The hook names are read
from the two classes themselves, so a hook declared tomorrow is covered too.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from segctrl.controllers.base import Controller, DiscreteLinearForm
from segctrl.estimation.base import Estimator
from segctrl.simulate.kernel import Policy

PACKAGE = Path(__file__).resolve().parents[1] / "segctrl"

#: (module, attribute) pairs whose probed object is not a controller or an estimator, with the reason.
NOT_A_CONTROLLER: dict[tuple[str, str], str] = {
    ("segctrl/analysis/assertions.py", "dt"): "a PolesResult or a python-control system",
    ("segctrl/analysis/_common.py", "dt"): "a python-control system or a PolesResult",
    ("segctrl/controllers/base.py", "get_params"): "get_params(deep=True) on any parameter's value",
    ("segctrl/robustness/store.py", "get_params"): "jsonable() of any value",
}


def declared_hooks() -> dict[str, str]:
    """Every public name the two protocol classes declare (in their bodies or their segctrl bases) -> the class."""
    out: dict[str, str] = {}
    for cls in (Controller, Estimator, Policy, DiscreteLinearForm):
        for base in cls.__mro__:
            if base.__module__.startswith("segctrl."):
                for name in vars(base):
                    if not name.startswith("_"):
                        out.setdefault(name, cls.__name__)
    return out


def probes(tree: ast.AST) -> list[tuple[int, str, str]]:
    """(line, function, attribute) of every ``getattr``/``hasattr`` call with a literal attribute name."""
    found = []
    for node in ast.walk(tree):
        if (isinstance(node, ast.Call) and isinstance(node.func, ast.Name)
                and node.func.id in ("getattr", "hasattr") and len(node.args) >= 2
                and isinstance(node.args[1], ast.Constant) and isinstance(node.args[1].value, str)):
            found.append((node.lineno, node.func.id, node.args[1].value))
    return found


def hook_probes(root: Path = PACKAGE) -> list[str]:
    hooks = declared_hooks()
    bad = []
    for path in sorted(root.rglob("*.py")):
        rel = path.relative_to(root.parent).as_posix()
        for line, func, attr in probes(ast.parse(path.read_text(encoding="utf-8"), filename=rel)):
            if attr in hooks and (rel, attr) not in NOT_A_CONTROLLER:
                bad.append(f"{rel}:{line}: {func}(..., {attr!r}) probes {hooks[attr]}.{attr}, which is declared: "
                           "call it")
    return bad


def test_the_hooks_are_read_from_the_classes():
    hooks = declared_hooks()
    for name in ("linear_form", "batch_policy", "settings_from_table", "SETTINGS", "sensors", "set_rider_lean",
                 "design_extras", "limits_", "estimate", "advance", "estimated_states", "get_params", "clone",
                 "compiled_interval", "measures_lean", "on_states", "tilt_back", "fold_constant"):
        assert name in hooks, name


def test_no_module_probes_a_declared_hook():
    bad = hook_probes()
    assert not bad, "\n".join(bad)


def test_the_allowed_probes_still_exist():
    """An entry of NOT_A_CONTROLLER whose probe is gone is removed from the list."""
    for (rel, attr), _reason in NOT_A_CONTROLLER.items():
        found = {a for _, _, a in probes(ast.parse((PACKAGE.parent / rel).read_text(encoding="utf-8")))}
        assert attr in found, (rel, attr)


@pytest.mark.parametrize("source", [
    'def f(c):\n    return getattr(c, "batch_policy", None)\n',
    'def f(c):\n    return c.linear_form() if hasattr(c, "linear_form") else None\n',
    'def f(e):\n    return getattr(e, "estimated_states", None)\n',
    'def f(p):\n    return getattr(p, "compiled_interval", False)\n',
])
def test_a_probe_put_back_is_found(tmp_path, source):
    pkg = tmp_path / "segctrl"
    pkg.mkdir()
    (pkg / "probe.py").write_text(source, encoding="utf-8")
    assert len(hook_probes(pkg)) == 1


def test_protocol_defaults():
    """The defaults callers rely on instead of probing."""
    from segctrl.controllers.lq import LQR

    ctrl = LQR()
    assert ctrl.batch_policy() is None
    assert Controller.SETTINGS == {} and LQR.SETTINGS
    assert LQR.settings_from_table({"inputs": "F_T"}, _context()) == {"inputs": "F_T"}


def _context():
    from segctrl.design import DesignContext

    return DesignContext("test.toml", "controller")
