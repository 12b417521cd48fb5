"""The linear MPC's default C: segctrl's dual active-set method on the condensed QP (segctrl.export.c_qp).

Compiled once per module (the shipped design, horizon 50); the C is held to the Python step of the same
algorithm (the batch policy on one run) to 1e-9 relative with the same fallback decisions, and to OSQP
solved to 1e-10 with polishing within 1e-6 relative.
"""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from segctrl.cli import main
from segctrl.design import load_design

HAVE_CC = any(shutil.which(c) for c in ("cc", "gcc", "clang"))
needs_cc = pytest.mark.skipif(not HAVE_CC, reason="no C compiler on this machine (cc, gcc, clang)")


@pytest.fixture(scope="module")
def shipped():
    from segctrl.controllers.registry import controller_from_design
    from segctrl.export.build import CompiledController
    from segctrl.export.c_export import c_files

    if not HAVE_CC:
        pytest.skip("no C compiler on this machine (cc, gcc, clang)")
    ctrl = controller_from_design(load_design("mpc_linear"))
    files = c_files(ctrl, "mpcq")
    compiled = CompiledController(files, "mpcq", "double")
    yield ctrl, files, compiled
    compiled.cleanup()


@needs_cc
def test_default_is_the_active_set_c_with_the_standard_library_only(shipped):
    _, files, compiled = shipped
    assert set(files) == {"mpcq.c", "mpcq.h", "README.md"}
    src = files["mpcq.c"]
    assert not re.search(r"\b(malloc|calloc|realloc|free)\s*\(", src)
    assert re.findall(r"^#include (.*)$", src, flags=re.M) == ["<math.h>", '"mpcq.h"']
    assert "osqp" not in src.lower() and "static int qp(void)" in src
    assert compiled.object_text_bytes is None or compiled.object_text_bytes <= 64 * 1024
    assert compiled.input_fields[-1] == "rider_lean"


@needs_cc
def test_random_states_agree_with_the_same_algorithm_and_a_tight_reference(shipped):
    from segctrl.export.sil import random_state_battery

    ctrl, _, compiled = shipped
    tight = ctrl.clone(eps_abs=1e-10, eps_rel=1e-10, max_iter=100000)
    bat = random_state_battery(ctrl, compiled, 24, seed=5, active_set=True, tight=tight)
    assert bat["python_step"] == "active_set" and bat["n"] == 24
    assert bat["fallbacks_c"] == bat["fallbacks_python"] and bat["differing_decisions"] == 0, bat
    assert bat["max_input_diff_relative"] <= 1e-9, bat
    assert bat["tight_fallbacks"] < bat["pairs_from_reset"] and bat["tight_max_input_diff_relative"] <= 1e-6, bat
    assert bat["passed"], bat


@needs_cc
def test_constrained_steps_match_qp_batch_solve_one(shipped):
    """Single steps from reset where the LQR plan breaks a constraint: the C's move is the batch kernel's."""
    from segctrl.export.sil_qp import python_counterpart, relative_input_diff

    ctrl, _, compiled = shipped
    py = python_counterpart(ctrl)
    assert py.settings.solver == "active_set"
    W = np.array([[0.0, 0.0, 0.25, 0.0, 0.0, 0.0], [0.3, -2.0, -0.2, 1.5, 2.0, 0.05],
                  [-0.8, 2.5, 0.28, -1.8, -3.0, -0.1]])
    for row in W:
        py.reset()
        py.set_rider_lean(row[5])
        u_py = py.step(row[:4], 0.0, row[4])
        u_c, _ = compiled.replay(row[None, :])
        assert compiled.counter("qp_solves") == 1
        assert relative_input_diff(u_c[0], u_py) <= 1e-9, (row, u_c, u_py)


@needs_cc
def test_sil_scenario_meets_the_qp_target():
    from segctrl.export.sil import run_sil

    rep = run_sil(load_design("mpc_linear"), substep=5e-3, repeats=1, python_repeats=1, t_end=3.0,
                  scenario_names=("ride",), compare_tight=False, random_states=0)
    assert rep["mpc_solver"] == "active_set" and rep["harness_replay_diff"] == 0.0
    assert rep["targets"] == {"max_theta_diff": 1e-9, "max_input_diff": 1e-9, "input_diff_relative": True}
    assert rep["max_input_diff_relative"] <= 1e-9 and rep["max_theta_diff"] <= 1e-9 and rep["passed"], rep
    fb = rep["per_scenario"]["ride"]["fallbacks"]
    assert fb["python"] == fb["c"]


@pytest.mark.parametrize("argv", [["export", "mpc_linear", "--target", "c", "--mpc-solver", "qpoases"],
                                  ["sil", "mpc_linear", "--mpc-solver", "qpoases"]])
def test_bad_mpc_solver_one_line_exit_2(argv, tmp_path, capsys):
    if argv[0] == "export":
        argv = [*argv, "--out", str(tmp_path / "o")]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "mpc_solver = 'qpoases'" in err[0] and "active_set, osqp" in err[0], err
    assert not (tmp_path / "o").exists()


@needs_cc
def test_cli_export_default_and_osqp_option(tmp_path, capsys):
    assert main(["export", "mpc_linear", "--target", "c", "--out", str(tmp_path / "a"), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert sorted(Path(f).name for f in info["files"]) == ["README.md", "mpc_linear.c", "mpc_linear.h"]
    assert "--mpc-solver osqp" in (tmp_path / "a" / "README.md").read_text()
    assert main(["export", "mpc_linear", "--target", "c", "--mpc-solver", "osqp", "--out", str(tmp_path / "b")]) == 0
    assert (tmp_path / "b" / "osqp").is_dir()


def test_single_precision_is_refused_with_the_reason(tmp_path, capsys):
    assert main(["export", "mpc_linear", "--target", "c", "--precision", "single", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "double precision only" in err[0], err
