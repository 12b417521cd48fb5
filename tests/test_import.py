import subprocess
import sys

import pytest


def test_import_is_light():
    code = ("import sys, segctrl; heavy = [m for m in ('matplotlib', 'casadi', 'osqp', 'dask', 'control', 'pandas') "
            "if m in sys.modules]; print(heavy)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


@pytest.mark.parametrize("package, name, module", [
    ("segctrl", "lqr", "segctrl.controllers.lq"),
    ("segctrl.controllers", "LinearMPC", "segctrl.controllers.mpc_linear"),
    ("segctrl.robustness", "ResultStore", "segctrl.robustness.store"),
])
def test_lazy_names_resolve_to_their_module_and_others_raise(package, name, module):
    import importlib

    pkg = importlib.import_module(package)
    assert getattr(pkg, name) is getattr(importlib.import_module(module), name)
    with pytest.raises(AttributeError, match=rf"module '{package}' has no attribute 'no_such_name'"):
        pkg.no_such_name  # noqa: B018
