"""The public API stays put: every name of every ``__all__`` is the same object before and
after every submodule of segctrl has been imported, and the README's Python example runs
twice in one process."""

from __future__ import annotations

import importlib
import pkgutil
import subprocess
import sys
import textwrap

import segctrl


def _submodules() -> list[str]:
    return [m.name for m in pkgutil.walk_packages(segctrl.__path__, "segctrl.") if not m.name.endswith("__main__")]


#: segctrl and every subpackage (a package's public names are its ``__all__``).
PACKAGES = ("segctrl", *(m.name for m in pkgutil.walk_packages(segctrl.__path__, "segctrl.") if m.ispkg))


def test_no_public_name_is_also_a_submodule() -> None:
    """A name in a package's __all__ that is also a submodule's name is shadowed by the
    module as soon as the submodule is imported (``segctrl.linearize`` once was both)."""
    mods = set(_submodules())
    clashes = [f"{pkg}.{name}" for pkg in PACKAGES for name in getattr(importlib.import_module(pkg), "__all__", ())
               if f"{pkg}.{name}" in mods]
    assert clashes == []


def test_every_public_name_is_the_same_object_before_and_after_all_imports() -> None:
    # a fresh interpreter, so that nothing was imported before the first look
    code = textwrap.dedent(f"""
        import importlib, pkgutil, sys
        import segctrl
        pkgs = {PACKAGES!r}
        first = {{}}
        for pkg in pkgs:
            mod = importlib.import_module(pkg)
            for name in getattr(mod, '__all__', ()):
                first[pkg, name] = getattr(mod, name)
        for m in pkgutil.walk_packages(segctrl.__path__, "segctrl."):
            if not m.name.endswith("__main__"):
                importlib.import_module(m.name)
        bad = []
        for (pkg, name), obj in first.items():
            for _ in range(2):
                if getattr(sys.modules[pkg], name) is not obj:
                    bad.append(pkg + "." + name)
        print(sorted(set(bad)))
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stdout + out.stderr


def test_readme_python_example_runs_twice_in_one_process() -> None:
    from segctrl.simulate import simulate_open_loop

    for _ in range(2):
        p = segctrl.TransporterParams(rider_mass=80.0)
        lin = segctrl.linearize(p)
        poles = sorted(lin.poles().real)
        assert poles[0] < 0 < poles[-1]
        run = simulate_open_loop(p, thrust=100.0, beta=0.1)
        assert run.tip is not None and run.tip.direction == "forward"  # too little thrust: tips forward
        K = segctrl.lqr(lin.A, lin.B[:, :1], [1, 1, 10, 1], [0.01])
        assert K.shape == (1, 4)
