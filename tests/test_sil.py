"""Software in the loop: the compiled C controller on the nonlinear plant matches the Python one to the targets."""

from __future__ import annotations

import ctypes
import json
import re
import shutil

import numpy as np
import pytest

from segctrl.cli import main
from segctrl.design import load_design
from segctrl.export.sil import run_sil

HAVE_CC = any(shutil.which(c) for c in ("cc", "gcc", "clang"))
needs_cc = pytest.mark.skipif(not HAVE_CC, reason="no C compiler on this machine (cc, gcc, clang)")
LINEAR = ["lqr", "lqi_speed", "pid_beta", "pid_cascade", "pole_placement", "robust", "open_loop"]
KEYS = {"compiled", "max_input_diff", "max_theta_diff", "step_ns_median", "python_step_ns_median"}


@needs_cc
@pytest.mark.parametrize("design", LINEAR)
def test_double_precision_meets_1e_9(design):
    rep = run_sil(load_design(design), substep=5e-3, repeats=3, python_repeats=1)
    assert KEYS <= set(rep) and rep["compiled"] is True
    assert set(rep["per_scenario"]) == {"tilt", "push", "ride"}
    assert rep["max_theta_diff"] <= 1e-9 and rep["max_input_diff"] <= 1e-9, rep
    assert rep["harness_replay_diff"] == 0.0  # the C loop replaying the run gives the same inputs
    assert rep["replay_max_input_diff"] <= 1e-9  # and on the Python loop's readings, open loop, the same as Python
    assert rep["passed"] and rep["step_ns_median"] > 0 and rep["python_step_ns_median"] > 0


@needs_cc
@pytest.mark.parametrize("design", ["lqi_speed", "pid_beta", "pid_cascade"])
def test_single_precision_bounded(design):
    """Float I/O and float arithmetic: measured 4e-9 rad (the compensated realization; a direct float
    transcription gave 5e-7 rad), inputs within the float output's rounding on the Python loop's readings."""
    rep = run_sil(load_design(design), precision="single", substep=5e-3, repeats=3, python_repeats=1)
    assert rep["max_theta_diff"] <= 1e-4 and rep["passed"], rep
    assert rep["max_theta_diff"] <= 1e-7, rep  # the stated bound
    assert rep["max_input_diff"] > 0  # float arithmetic really ran (a double build would give ~1e-13 N)
    assert rep["replay_max_input_diff"] <= 1e-4, rep  # |F_T| <= 400 N: a float's half ulp is 1.5e-5 N


@needs_cc
def test_rate_limits_saturation_and_anti_windup_match(tmp_path):
    """LQI with a tight thrust limit and a thrust rate limit: both limits and the anti-windup are active."""
    from segctrl.controllers.registry import controller_from_design
    from segctrl.export.sil import sil_scenarios
    from segctrl.simulate.closedloop import simulate

    path = tmp_path / "limited.toml"
    path.write_text('name = "limited"\n[controller]\ntype = "lqi"\ninputs = "F_T+beta"\n'
                    "[controller.limits]\nthrust_max = 150.0\nthrust_rate_max = 3000.0\nbeta_max = 0.2\n"
                    "beta_rate_max = 2.0\n")
    design = load_design(path)
    ref = simulate(controller_from_design(design), design.params, sil_scenarios()["ride"], substep=5e-3)
    dF = np.abs(np.diff(ref.inputs[:, 0]))
    assert np.isclose(dF.max(), 30.0) and np.max(np.abs(ref.inputs[:, 0])) == 150.0  # rate and magnitude active
    assert np.isclose(np.max(np.abs(np.diff(ref.inputs[:, 1]))), 0.02)
    rep = run_sil(design, substep=5e-3, repeats=3, python_repeats=1)
    assert rep["max_theta_diff"] <= 1e-9 and rep["max_input_diff"] <= 1e-9, rep


@needs_cc
def test_cli_json(capsys):
    assert main(["sil", "lqr", "--substep", "0.01", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert KEYS <= set(out) and out["passed"] is True and out["precision"] == "double"


def test_no_compiler_one_line_exit_2(monkeypatch, tmp_path, capsys):
    monkeypatch.setenv("PATH", str(tmp_path))
    monkeypatch.delenv("CC", raising=False)
    assert main(["sil", "lqr"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no C compiler found" in err[0]


def _short_nmpc(tmp_path, name, **changes):
    """The shipped nonlinear MPC at horizon 8 (its generated solver compiles in seconds, the shipped one in ~90 s),
    on casadi's SQP on every step (``solver = "sqpmethod"``: the algorithm of the generated C; the shipped design's
    Python step runs the compiled SQP first)."""
    from pathlib import Path

    text = Path(load_design("mpc_nonlinear").source).read_text()
    for key, value in {"name": f'"{name}"', "horizon": 8, "solver": '"sqpmethod"', **changes}.items():
        text, count = re.subn(rf"^{key} = .*$", f"{key} = {value}", text, count=1, flags=re.M)
        assert count == 1, key
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    return load_design(path)


@needs_cc
@pytest.mark.parametrize("changes,paths", [({}, "converged"), ({"max_iter": 2}, "retries and fallbacks"),
                                           ({"solver": '"rti"'}, "one SQP step")])
def test_nonlinear_mpc_compiled_matches_python(changes, paths, tmp_path):
    """casadi's generated SQP in the C step against the Python NMPC: the same iterates to rounding.

    max_iter = 2 makes most constrained solves stop at the iteration limit: they are retried from the cold
    guess and fall back to the LQR input, in C exactly as often as in Python.
    """
    rti = paths == "one SQP step"
    # the RTI's one SQP step from the guess shifted off an unrelated random state decides apart from Python's on
    # most second steps of the random-state battery (stated in the README): the battery runs for the SQP here
    rep = run_sil(_short_nmpc(tmp_path, "nmpc_short", **changes), substep=5e-3, repeats=1, python_repeats=1,
                  t_end=4.0, random_states=0 if rti else 20, mpc_solver="casadi")
    assert rep["controller"] == "mpc_nonlinear" and rep["harness_replay_diff"] == 0.0
    if not rti:  # random states inside the constraint set: the same decisions, the same inputs
        bat = rep["random_states"]
        assert bat["n"] == 20 and bat["fallbacks_c"] == bat["fallbacks_python"], bat
        assert bat["max_input_diff"] <= 1e-6 and bat["passed"], bat
    assert rep["passed"] and rep["max_theta_diff"] <= 1e-9 and rep["max_input_diff"] <= 1e-9, rep
    for p in rep["per_scenario"].values():
        assert p["fallbacks"]["python"] == p["fallbacks"]["c"] and p["cold_retries"]["python"] == p["cold_retries"]["c"]
    fallbacks = sum(p["fallbacks"]["c"] for p in rep["per_scenario"].values())
    retries = sum(p["cold_retries"]["c"] for p in rep["per_scenario"].values())
    if paths == "retries and fallbacks":
        assert fallbacks > 0 and retries > 0, rep["per_scenario"]
    else:
        assert fallbacks == 0, rep["per_scenario"]


@needs_cc
@pytest.mark.slow
def test_nonlinear_mpc_compiled_first_moves_over_the_whole_ride(tmp_path):
    """The whole 16-s ride (801 samples at 50 Hz: the speed steps, the push, the constrained moves), every first move
    of casadi's generated SQP in C against the Python NMPC's: measured 2.4e-12 N and 1.9e-15 rad, pitch 5e-17 rad;
    bound 1e-9 (the shipped horizon 30, measured through the CLI: 1.5e-13 rad and 1.6e-8 N; its 2.3 MB of C take
    ~90 s to compile, so the suite runs horizon 8)."""
    rep = run_sil(_short_nmpc(tmp_path, "nmpc_ride"), substep=5e-3, repeats=1, python_repeats=1,
                  scenario_names=("ride",), random_states=0,  # the ride only (the battery parts on 1 of 250 pairs)
                  mpc_solver="casadi")
    ride = rep["per_scenario"]["ride"]
    assert ride["samples"] == 801 and not ride["tipped"], ride  # the whole scenario, every sample compared
    assert ride["max_input_diff_thrust"] <= 1e-9 and ride["max_input_diff_beta"] <= 1e-9, ride
    assert ride["max_theta_diff"] <= 1e-9 and rep["passed"], ride
    assert ride["replay_max_input_diff"] <= 1e-9 and rep["harness_replay_diff"] == 0.0, rep
    assert ride["fallbacks"]["python"] == ride["fallbacks"]["c"], ride


def test_nonlinear_mpc_on_ipopt_is_refused_with_reason(tmp_path, capsys):
    design = _short_nmpc(tmp_path, "nmpc_ipopt", solver='"ipopt"')
    assert main(["sil", str(design.source), "--mpc-solver", "casadi"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "cannot be generated" in err[0] and "IPOPT is a library" in err[0], err


@needs_cc
def test_linear_mpc_meets_1e_6_against_the_shipped_python_mpc():
    """OSQP's embedded solver (the design's settings, no polishing) in the loop against the design's own Python MPC.

    The Python MPC polishes; where the first polish fails (four constrained steps of the ride, t = 1.4-7.7 s,
    with the shifted warm start and the adapted step size) it continues to a hundredth of its tolerance and
    polishes again, so it applies the QP's optimum there too: equal to the MPC solved to 1e-10 (within 1e-9 rad),
    and the compiled MPC (the design's settings, each solved QP continued to 1e-7 and 1e-9 instead of polished)
    within 1e-6 rad of it (measured 2.5e-8 rad; inputs 2.0e-4 N and 1e-7 rad).
    """
    # the random-state battery: test_linear_mpc_decides_like_python_on_random_states
    rep = run_sil(load_design("mpc_linear"), substep=5e-3, repeats=1, python_repeats=1, t_end=8.0,
                  random_states=0, mpc_solver="osqp")
    assert rep["harness_replay_diff"] == 0.0 and "random_states" not in rep
    assert rep["max_theta_diff"] <= 1e-6 and rep["passed"], rep
    assert rep["targets"] == {"max_theta_diff": 1e-6, "max_input_diff": None, "input_diff_relative": False}
    assert rep["max_input_diff_thrust"] <= 1e-3 and rep["max_input_diff_beta"] <= 1e-6, rep  # the stated difference
    for name, tight in rep["tight_python"].items():
        assert tight["python_max_theta_diff"] <= 1e-9, (name, tight)  # the shipped MPC applies the optimum
        assert tight["max_theta_diff"] <= 1e-6, (name, tight)


def test_python_mpc_repolishes_where_the_first_polish_fails():
    """The ride's constrained steps: every failed polish is followed by one that succeeds."""
    from segctrl.controllers.mpc_linear import LinearMPC
    from segctrl.controllers.registry import controller_from_design
    from segctrl.export.sil import sil_scenarios
    from segctrl.simulate.closedloop import simulate

    # on OSQP (the design's Python step defaults to the compiled active set, which does not polish)
    mpc = LinearMPC(**{**controller_from_design(load_design("mpc_linear")).get_params(), "solver": "osqp"})
    simulate(mpc, load_design("mpc_linear").params, sil_scenarios()["ride"].replace(t_end=8.0), substep=5e-3)
    summary = mpc.summary()
    assert summary["repolished"] >= 1 and summary["polish_failures"] == 0, summary


@needs_cc
@pytest.mark.parametrize("design", ["lqg", "complementary"])
def test_loop_on_a_linear_estimator_meets_the_linear_targets(design):
    """The Kalman / complementary filter joined with its controller, the design's sensors in the loop."""
    rep = run_sil(load_design(design), substep=5e-3, repeats=3, python_repeats=1)
    assert rep["measurement"] == "sensors" and rep["passed"], rep
    assert rep["max_theta_diff"] <= 1e-9, rep
    assert rep["max_input_diff_relative"] <= 1e-9 and rep["targets"]["input_diff_relative"] is True
    # absolute, stated: lqg 8e-13 N; complementary 6e-9 N (gains of 5.6e3 N/m on 50 m of encoder travel)
    assert rep["max_input_diff"] <= 1e-7, rep
    assert rep["harness_replay_diff"] == 0.0
    assert all(p["encoder_diff_samples"] == 0 for p in rep["per_scenario"].values())


@needs_cc
@pytest.mark.parametrize("design,bound", [("lqg", 1e-7), ("complementary", 1e-5)])
def test_loop_on_sensors_in_single_precision_meets_1e_4(design, bound):
    """Float only, the encoder as its integer count: no encoder edge is read a sample apart, the pitch within 1e-4.

    Measured 3.2e-9 rad (lqg) and 1.3e-6 rad (complementary: its position is blind between counts, and the float
    output's rounding alone -- the Python loop with float32 I/O -- moves it 1e-5 to 3e-5 m on the tilt, where the
    wheel rests 3.3e-5 m from an edge). A direct float transcription read edges apart: 1.2e-4 and 1.7e-3 rad.
    """
    rep = run_sil(load_design(design), precision="single", substep=5e-3, repeats=1, python_repeats=1)
    assert rep["passed"] and rep["max_theta_diff"] <= bound, rep
    assert rep["targets"]["max_theta_diff"] == 1e-4
    assert all(p["encoder_diff_samples"] == 0 for p in rep["per_scenario"].values()), rep["per_scenario"]
    if design == "complementary":  # a stable controller: open loop on the Python loop's readings, the float output
        assert rep["replay_max_input_diff"] <= 1e-4, rep
    else:  # the LQG's controller is unstable by itself (|eig| 1.31): an open-loop replay diverges, in double too
        assert rep["controller_spectral_radius"] > 1.0


@needs_cc
def test_a_direct_float_transcription_reads_encoder_edges_apart(monkeypatch):
    """The guard of the realization: the same loop, written as a direct float transcription, misses 1e-4 rad."""
    import functools

    import segctrl.export.c_linear as c_linear

    monkeypatch.setattr(c_linear, "generate_c", functools.partial(c_linear.generate_c, float_mode="plain"))
    rep = run_sil(load_design("lqg"), precision="single", substep=5e-3, repeats=1, python_repeats=1,
                  scenario_names=("tilt",))
    assert rep["per_scenario"]["tilt"]["encoder_diff_samples"] > 0 and rep["max_theta_diff"] > 1e-5, rep


@needs_cc
def test_sensor_fields_bind_to_the_readings_they_name():
    """Each C input field set by its name gives the Python loop's step on the sensor vector in its model order."""
    from segctrl.estimation.settings import loop_from_design
    from segctrl.export.build import CompiledController
    from segctrl.export.c_export import c_files
    from segctrl.export.c_linear import input_fields
    from segctrl.export.common import encoder_step

    loop = loop_from_design(load_design("complementary"))
    q = encoder_step(loop)
    compiled = CompiledController(c_files(loop, "bind"), "bind", "double", input_fields(loop.linear_form())[0],
                                  encoder_step=q)
    try:
        compiled.reset()
        loop.reset()
        rng = np.random.default_rng(5)
        for k in range(50):
            count = k + int(rng.integers(-2, 3))
            enc, gyro = count * q, rng.normal() * 0.1
            acc_t, acc_n = rng.normal(), 9.8 + rng.normal()
            i, o = compiled.Input(), compiled.Output()
            i.encoder_counts, i.gyro, i.accel_t, i.accel_n, i.speed_command = count, gyro, acc_t, acc_n, 0.5
            compiled._step(ctypes.byref(i), ctypes.byref(o))
            u = loop.step(np.array([enc, gyro, acc_t, acc_n]), 0.01 * k, 0.5)  # [encoder, gyro, accel_t, accel_n]
            assert abs(o.F_T - np.clip(u[0], -400.0, 400.0)) <= 1e-9 * max(1.0, abs(u[0])), k
    finally:
        compiled.cleanup()


@pytest.fixture(scope="module")
def shipped_mpc():
    """The shipped linear MPC (horizon 50) on OSQP (the algorithm of its generated C; the design's Python step
    defaults to the compiled active set), its generated files and their compiled library, built once."""
    from segctrl.controllers.mpc_linear import LinearMPC
    from segctrl.controllers.registry import controller_from_design
    from segctrl.export.build import CompiledController
    from segctrl.export.c_export import c_files

    if not HAVE_CC:
        pytest.skip("no C compiler on this machine (cc, gcc, clang)")
    ctrl = LinearMPC(**{**controller_from_design(load_design("mpc_linear")).get_params(), "solver": "osqp"})
    files = c_files(ctrl, "mpcb", mpc_solver="osqp")
    compiled = CompiledController(files, "mpcb", "double")
    yield ctrl, files, compiled
    compiled.cleanup()


@needs_cc
def test_linear_mpc_decides_like_python_on_random_states(shipped_mpc):
    """Random states and commands inside the constraint set (pitch to 0.3 rad), in pairs from a reset: the compiled
    MPC falls back to its LQR exactly where the Python MPC does, and applies its inputs within 0.05 N.

    Measured on the 500-state battery of ``segctrl sil``: 36 fallbacks each, 1.0e-4 N. Before (the embedded solver
    at eps 1e-9, 50,000 iterations and a fixed step size) the C fell back far more often (16 against 4 on 300 single
    steps from reset) and applied up to 215 N apart.
    """
    from segctrl.export.sil import random_state_battery

    ctrl, _, compiled = shipped_mpc
    bat = random_state_battery(ctrl, compiled, 60, seed=3)
    assert bat["n"] == 60 and bat["fallbacks_python"] > 0, bat  # the battery reaches the fallback
    assert bat["fallbacks_c"] == bat["fallbacks_python"] and bat["differing_decisions"] == 0, bat
    assert bat["max_input_diff"] <= 0.05 and bat["max_input_diff_beta"] <= 1e-4 and bat["passed"], bat


def test_battery_states_lie_inside_the_constraint_set():
    from segctrl.controllers.registry import controller_from_design
    from segctrl.export.sil import BATTERY_STATES, battery_states

    s = controller_from_design(load_design("mpc_linear")).settings
    W = battery_states(s, BATTERY_STATES)
    assert W.shape == (500, 6) and BATTERY_STATES >= 500
    assert np.all(np.abs(W[:, 2]) <= s.theta_max) and np.max(np.abs(W[:, 2])) > 0.95 * s.theta_max
    assert np.all(np.abs(W[:, 0]) <= s.position_error_max)
    assert np.array_equal(W, battery_states(s, BATTERY_STATES))  # seeded: the same battery every run


@needs_cc
def test_linear_mpc_readme_states_the_generated_solver_tolerances(shipped_mpc, tmp_path):
    """The README's tolerances and iteration limits are the ones compiled into OSQP's generated settings and the
    step's continuations (it printed the design's 1e-05 while the solver ran at 1e-9)."""
    from segctrl.export.build import find_compiler

    _, files, _ = shipped_mpc
    for rel, text in files.items():
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_text(text)
    src = files["mpcb.c"]
    defs = dict(re.findall(r"^#define (REFINE_\w+) (\S+)$", src, flags=re.M))
    fields = ("eps_abs", "eps_rel", "max_iter", "rho", "polishing")
    args = ", ".join(f"(double)mpcb_qp_solver.settings->{f}" for f in fields)
    (tmp_path / "show.c").write_text('#include <stdio.h>\n#include "osqp.h"\n#include "mpcb_qp_workspace.h"\n'
                                     f'int main(void) {{ printf("%.17g %.17g %.17g %.17g %.17g\\n", {args}); '
                                     "return 0; }\n")
    osqp = tmp_path / "osqp"
    inc = [f"-I{d}" for d in (osqp, osqp / "inc" / "public", osqp / "inc" / "private")]
    import subprocess

    exe = tmp_path / "show"
    res = subprocess.run([find_compiler(), "-std=c99", "-O0", *inc, "-o", str(exe), str(tmp_path / "show.c"),
                          str(osqp / "mpcb_qp_workspace.c"), *map(str, sorted((osqp / "src").glob("*.c"))), "-lm"],
                         capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    eps_abs, eps_rel, max_iter, rho, polishing = map(float, subprocess.run([str(exe)], capture_output=True,
                                                                           text=True).stdout.split())
    readme = " ".join(files["README.md"].split())
    assert f"eps_abs = {eps_abs:g}, eps_rel = {eps_rel:g} (scaled QP), at most {int(max_iter)} " \
           f"iterations, rho = {rho:g}" in readme, readme
    assert polishing == 0 and eps_abs == 1e-5  # the design's own settings decide
    assert f"eps_abs = eps_rel = {float(defs['REFINE_EPS_A']):g} (at most {defs['REFINE_ITER_A']} more" in readme
    assert f"then to {float(defs['REFINE_EPS_B']):g} (at most {defs['REFINE_ITER_B']} more)" in readme


def test_cli_text_states_the_battery_and_fails_on_it(monkeypatch, capsys):
    """The text output has the battery's line, and a battery that decides apart fails the verdict (exit 1)."""
    import segctrl.export.sil as sil

    bat = {"n": 500, "fallbacks_c": 37, "fallbacks_python": 36, "max_input_diff": 1e-4, "max_input_diff_beta": 1e-7,
           "targets": {"max_input_diff": 0.05, "max_input_diff_beta": 1e-4, "fallbacks": "equal"}, "passed": False}
    rep = {"design": "mpc_linear", "controller": "mpc_linear", "precision": "double", "compiler": "cc",
           "text_bytes": 1, "per_scenario": {}, "targets": {"max_theta_diff": 1e-6, "max_input_diff": None},
           "max_theta_diff": 0.0, "max_input_diff": 0.0, "replay_max_input_diff": 0.0, "step_ns_median": 1.0,
           "python_step_ns_median": 1.0, "passed": False, "random_states": bat}
    monkeypatch.setattr(sil, "run_sil", lambda *a, **k: rep)
    assert main(["sil", "mpc_linear"]) == 1
    out = capsys.readouterr().out
    line = next(ln for ln in out.splitlines() if ln.startswith("random states: 500"))
    assert "LQR fallbacks C 37 / Python 36" in line and line.endswith("FAIL"), line
