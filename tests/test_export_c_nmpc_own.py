"""The nonlinear MPC's default C: segctrl's own SQP with its Riccati QP (segctrl.export.c_nmpc_own).

Compiled once per module (the shipped design, horizon 30, about 2 s); the C is held to the Python step of the
same algorithm (the compiled SQP, the LQR input where it does not converge: ``fallback = "lqr"``) to 1e-9
relative with the same fallback decisions. On the SIL scenarios and most random states the two agree to the
last bit (measured 0.0); the random states with a rider lean differ by 4e-13 N (the targets' rounding).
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
    ctrl = controller_from_design(load_design("mpc_nonlinear"))
    files = c_files(ctrl, "nmo")
    compiled = CompiledController(files, "nmo", "double")
    yield ctrl, files, compiled
    compiled.cleanup()


@needs_cc
def test_default_is_the_own_sqp_c_with_the_standard_library_only(shipped):
    _, files, compiled = shipped
    assert set(files) == {"nmo.c", "nmo.h", "README.md"}
    src = files["nmo.c"]
    assert not re.search(r"\b(malloc|calloc|realloc|free)\s*\(", src)
    assert re.findall(r"^#include (.*)$", src, flags=re.M) == ["<math.h>", '"nmo.h"']
    assert "casadi" not in src and "static int sqp(" in src and "static void accel_dphi(" in src
    assert compiled.object_text_bytes is None or compiled.object_text_bytes <= 128 * 1024
    assert compiled.input_fields[-1] == "rider_lean"
    assert "--mpc-solver casadi" in files["README.md"]


def _from_reset(py, compiled, rows, dt):
    """Each row's two steps from a reset (the second from the first's warm start), Python and C."""
    out_py, out_c, fb = [], [], []
    for row in rows:
        pair = np.array([row, row])
        py.reset()
        u = []
        for k, w in enumerate(pair):
            py.set_rider_lean(w[5])
            u.append(py.step(w[:4], k * dt, w[4]))
        u_c, _ = compiled.replay(pair)
        out_py.append(u)
        out_c.append(u_c)
        fb.append((int(py.fallbacks_), int(compiled.counter("fallbacks"))))
    return np.array(out_py), np.array(out_c), fb


@needs_cc
def test_binding_bounds_agree_with_the_python_step(shipped):
    """States where the thrust and lean bounds bind on the first move, the lean's rate bound inside the plan and
    the soft pitch bound in the prediction: the C's moves are the Python step's to 1e-9 relative, with the same
    fallbacks (the last state: the compiled SQP stops short, both take the LQR input). A bound flipped in the C
    (e.g. the first move's rate interval, or a box bound's side) fails here."""
    from segctrl.export.sil_qp import python_counterpart, relative_input_diff

    ctrl, _, compiled = shipped
    py = python_counterpart(ctrl)
    assert (py.settings.solver, py.settings.fallback) == ("newton", "lqr")
    rows = [[0.0, 0.0, th, thd, r, lean] for th, thd, r, lean in
            [(0.05, -1.0, 0.0, 0.0), (0.1, 0.0, 1.0, 0.05), (0.15, -1.0, 0.0, 0.0), (0.2, -1.0, -1.0, 0.0),
             (0.28, -1.0, 0.0, -0.05), (0.28, 1.0, 0.0, 0.0)]]
    u_py, u_c, fb = _from_reset(py, compiled, np.array(rows), ctrl.dt)
    assert all(a == b for a, b in fb), fb
    assert fb[-1][0] > 0 and sum(a for a, _ in fb[:-1]) == 0, fb
    ub = ctrl.model_.u_bound
    assert np.any(np.isclose(np.abs(u_py[:, 0, 0]), ub[0])) and np.any(np.isclose(np.abs(u_py[:, 0, 1]), ub[1]))
    assert relative_input_diff(u_c, u_py) <= 1e-9, (u_c, u_py)


@needs_cc
def test_random_states_agree_with_the_same_algorithm(shipped):
    from segctrl.export.sil import random_state_battery

    ctrl, _, compiled = shipped
    bat = random_state_battery(ctrl, compiled, 16, seed=5, active_set=True)
    assert bat["python_step"] == "active_set" and bat["n"] == 16
    assert bat["fallbacks_c"] == bat["fallbacks_python"] and bat["differing_decisions"] == 0, bat
    assert bat["max_input_diff_relative"] <= 1e-9 and bat["passed"], bat


@needs_cc
def test_sil_scenario_meets_the_target():
    from segctrl.export.sil import run_sil

    rep = run_sil(load_design("mpc_nonlinear"), substep=5e-3, repeats=1, python_repeats=1, t_end=3.0,
                  scenario_names=("ride",), random_states=0)
    assert rep["mpc_solver"] == "active_set" and rep["harness_replay_diff"] == 0.0
    assert rep["targets"] == {"max_theta_diff": 1e-9, "max_input_diff": 1e-9, "input_diff_relative": True}
    assert rep["max_input_diff_relative"] <= 1e-9 and rep["max_theta_diff"] <= 1e-9 and rep["passed"], rep
    ride = rep["per_scenario"]["ride"]
    assert ride["fallbacks"]["python"] == ride["fallbacks"]["c"] and "cold_retries" not in ride


def test_accelerations_are_traced_from_the_one_source():
    """The C's accelerations are ideal_accel's operations, in its order; the derivative by the complex step."""
    from segctrl.export.c_nmpc_own import accel_c

    code = accel_c()
    assert code.count("static void accel(") == 1 and code.count("static void accel_dphi(") == 1
    assert "1e-30" in code and "fabs(" in code  # the complex step and the quotient's branch

    def other(sp, cp, td, F, push, b, a1, c, bg, lg, sa, ca, mgsa):  # a changed equation changes the C
        return (F + b) * sp, cp

    assert accel_c(other) != code


@pytest.mark.parametrize("design,solver", [("mpc_nonlinear", "osqp"), ("mpc_linear", "casadi")])
def test_a_solver_of_the_other_mpc_is_refused(design, solver, tmp_path, capsys):
    assert main(["export", design, "--target", "c", "--mpc-solver", solver, "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"mpc_solver = '{solver}' does not apply" in err[0], err


def test_unknown_mpc_solver_lists_both_mpcs(tmp_path, capsys):
    assert main(["export", "mpc_nonlinear", "--target", "c", "--mpc-solver", "acados",
                 "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "active_set, osqp, casadi" in err[0] and "the nonlinear MPC: active_set, casadi" in err[0]
    assert not (tmp_path / "o").exists()


def test_fallback_setting_is_declared():
    from segctrl.controllers.mpc_settings import NonlinearMPCSettings
    from segctrl.errors import ParameterError

    assert NonlinearMPCSettings().fallback == "sqpmethod"
    with pytest.raises(ParameterError, match="fallback"):
        NonlinearMPCSettings(fallback="ipopt")


def test_cli_export_casadi_option_keeps_the_reference(tmp_path, capsys, monkeypatch):
    """--mpc-solver casadi still writes casadi's generated SQP (the files only: compiling it takes a minute)."""
    assert main(["export", "mpc_nonlinear", "--target", "c", "--mpc-solver", "casadi", "--out", str(tmp_path),
                 "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert "mpc_nonlinear_casadi.c" in {Path(f).name for f in info["files"]}


@needs_cc
def test_thrust_only_design_agrees_on_random_states():
    """The design driving the thrust alone (one input: the C's loops over M = 1, the augmented state's second
    step entry zero): the same decisions and moves as its Python step."""
    from segctrl.controllers.registry import controller_from_design
    from segctrl.export.build import CompiledController
    from segctrl.export.c_export import c_files
    from segctrl.export.sil import random_state_battery

    ctrl = controller_from_design(load_design("mpc_nonlinear_thrust"))
    assert ctrl.settings.n_inputs == 1
    compiled = CompiledController(c_files(ctrl, "nmt"), "nmt", "double")
    try:
        bat = random_state_battery(ctrl, compiled, 10, seed=2, active_set=True)
    finally:
        compiled.cleanup()
    assert bat["fallbacks_c"] == bat["fallbacks_python"] and bat["differing_decisions"] == 0, bat
    assert bat["max_input_diff_relative"] <= 1e-9 and bat["passed"], bat
