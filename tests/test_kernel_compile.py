"""First-run compilation of the compiled kernels: one version per kernel, no slice-assignment error path.

On a fresh clone (empty numba cache) every kernel is compiled, which is a large part of the first
report's CPU time. Two patterns cost compilation for nothing: a literal int passed to another
kernel (numba compiles a version for ``Literal[int]`` beside the int64 one, also while it infers
a counter's type that starts at a literal), and an array slice assignment ``a[...] = b`` (numba
compiles its shape-mismatch message, string formatting, 0.3 to 1 s per array rank). Each test
compiles in a fresh process on an empty cache and lists what numba compiled.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

import segctrl

pytest.importorskip("numba")

_LISTENER = """
import collections, json
from numba.core import event
compiled = collections.defaultdict(list)
class _Listen(event.Listener):
    def on_start(self, ev):
        pass
    def on_end(self, ev):
        f = ev.data["dispatcher"].py_func
        compiled[f.__module__ + "." + f.__qualname__].append(str(ev.data["args"]))
event.register("numba:compile", _Listen())
"""


def _compiled(tmp_path: Path, code: str) -> dict[str, list[str]]:
    """Run ``code`` in a fresh process with an empty numba cache: qualified name -> signatures compiled."""
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "numba"),
           "PYTHONPATH": os.pathsep.join([str(Path(segctrl.__file__).resolve().parents[1]),
                                          os.environ.get("PYTHONPATH", "")])}
    script = _LISTENER + code + "\nprint(json.dumps(compiled))\n"
    out = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, check=True,
                         cwd=tmp_path)
    return json.loads(out.stdout.strip().splitlines()[-1])


def _assert_lean(compiled: dict[str, list[str]], expected: set[str]) -> None:
    """Each segctrl kernel compiled once, with no literal argument; no slice-assignment error path."""
    ours = {name: sigs for name, sigs in compiled.items() if name.startswith("segctrl.")}
    assert expected <= set(ours), sorted(ours)
    for name, sigs in ours.items():
        assert len(sigs) == 1, (name, sigs)
        assert "Literal" not in sigs[0], (name, sigs)
    shape_errors = [name for name in compiled if "raise_with_shape_context" in name]
    assert not shape_errors, shape_errors


@pytest.mark.slow
def test_qp_solver_compiles_each_helper_once(tmp_path):
    compiled = _compiled(tmp_path, """
import numpy as np
from segctrl.controllers.qp_batch import DenseQP
qp = DenseQP(np.eye(3), np.vstack([np.eye(3), -np.eye(3)]))
qp.solve(np.array([[2.0, -0.5, 0.3]]), np.full((1, 6), -1.0), np.full((1, 6), 1.0))
""")
    q = "segctrl.controllers.qp_batch."
    _assert_lean(compiled, {q + "solve_one", q + "_chol_append", q + "_chol_delete", q + "_solve_l"})


@pytest.mark.slow
def test_nonlinear_mpc_batch_compiles_each_kernel_once(tmp_path):
    pytest.importorskip("casadi")
    compiled = _compiled(tmp_path, """
from segctrl.controllers.mpc_nonlinear import NonlinearMPC
from segctrl.simulate.closedloop import simulate_batch
from segctrl.simulate.scenario import Scenario
limits = {"thrust_max": 400.0, "beta_max": 0.35, "thrust_rate_max": 10000.0, "beta_rate_max": 3.0}
res = simulate_batch(NonlinearMPC(time_limit=0, limits=limits), None, Scenario(t_end=0.2, theta0=0.1))
assert res.engine == "batch"
""")
    n = "segctrl.controllers.mpc_nonlinear_newton."
    _assert_lean(compiled, {n + "solve_newton", n + "_xref", n + "_intervals",
                            "segctrl.controllers.mpc_nonlinear_riccati.riccati",
                            "segctrl.simulate.interval_numba.ideal_intervals"})
