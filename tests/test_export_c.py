"""Generated C: compiles with -std=c99 -Wall -Wextra -Werror -pedantic, libc only, no malloc; CLI contract."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from segctrl.cli import main
from segctrl.controllers.base import DiscreteLinearForm, InputLimits
from segctrl.export.c_linear import c_literal, generate_c

CC = shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")
needs_cc = pytest.mark.skipif(CC is None, reason="no C compiler on this machine (cc, gcc, clang)")
LINEAR = ["lqr", "lqi_speed", "pid_beta", "pid_cascade", "pole_placement", "robust", "open_loop"]


def test_literals_read_back_exactly():
    rng = np.random.default_rng(3)
    for v in np.concatenate((rng.normal(size=50) * 10.0 ** rng.integers(-12, 6, 50), [0.1, 1e-300, 86.07374])):
        assert float(c_literal(v)) == v
        assert np.float32(float(c_literal(v, "single")[:-1])) == np.float32(v)


@needs_cc
@pytest.mark.parametrize("precision", ["double", "single"])
@pytest.mark.parametrize("design", [*LINEAR, "lqg", "complementary"])
def test_export_compiles_strict_and_uses_only_libc(design, precision, tmp_path, capsys):
    assert main(["export", design, "--target", "c", "--out", str(tmp_path), "--precision", precision,
                 "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    name = info["name"]
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([f"{name}.h", f"{name}.c", "example_main.c",
                                                                  "README.md"])
    src = (tmp_path / f"{name}.c").read_text()
    assert not re.search(r"\b(malloc|calloc|realloc|free)\b", src)
    assert re.findall(r"#include\s+[<\"](.*?)[>\"]", src) == [f"{name}.h"]  # nothing but its own header
    assert f"void {name}_step(const {name}_input *in, {name}_output *out)" in src
    res = subprocess.run([CC, "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-o", str(tmp_path / "m"),
                          str(tmp_path / "example_main.c"), str(tmp_path / f"{name}.c")],
                         capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    run = subprocess.run([str(tmp_path / "m")], capture_output=True, text=True)
    assert run.returncode == 0 and run.stdout.startswith("k = 0: F_T = ")
    readme = (tmp_path / "README.md").read_text()
    for text in ("I/O contract", "sample time of 0.01 s", "(N)", "(rad)", "(m/s)", "Minimal main loop"):
        assert text in readme


@needs_cc
def test_large_state_rate_limits_and_constant_term_compile(tmp_path):
    rng = np.random.default_rng(0)
    nz = 9
    form = DiscreteLinearForm(rng.normal(size=(nz, nz)) * 0.1, rng.normal(size=(nz, 5)), rng.normal(size=(2, nz)),
                              rng.normal(size=(2, 5)), [1.0, -0.01], 0.005, rng.normal(size=(nz, 2)),
                              bz=rng.normal(size=nz))
    files = generate_c(form, InputLimits(300.0, 0.3, 2000.0, 1.5), "big", precision="single")
    for fname, text in files.items():
        (tmp_path / fname).write_text(text)
    src = files["big.c"]
    assert "u_prev[0] - 10.0f" in src and "u_prev[1] - 0.0075f" in src  # rate * dt, per channel
    res = subprocess.run([CC, "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-c", "-o",
                          str(tmp_path / "big.o"), str(tmp_path / "big.c")], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr


@pytest.mark.parametrize("args,fragment", [
    (["export", "mpc_linear", "--target", "c", "--precision", "single"], "double precision only"),
    (["export", "mpc_nonlinear", "--target", "c", "--precision", "single"], "double precision only"),
    (["export", "mpc_linear", "--target", "matlab"], "cannot be exported to matlab"),
    (["export", "lqr", "--target", "fortran"], "invalid choice"),
    (["export", "lqr", "--target", "c", "--precision", "half"], "invalid choice"),
])
def test_bad_export_one_line_exit_2(args, fragment, tmp_path, capsys):
    assert main([*args, "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and fragment in err[0], err


def test_unwritable_output_folder_exit_2(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    assert main(["export", "lqr", "--target", "c", "--out", str(blocker / "sub")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "cannot be written" in err[0]


@needs_cc
def test_linear_mpc_export_osqp_embedded(tmp_path, capsys):
    assert main(["export", "mpc_linear", "--target", "c", "--mpc-solver", "osqp", "--out", str(tmp_path),
                 "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["controller"] == "mpc_linear"
    src = (tmp_path / "mpc_linear.c").read_text()
    assert "osqp_solve(&mpc_linear_qp_solver)" in src and not re.search(r"\b(malloc|calloc|free)\b", src)
    inc = [f"-I{tmp_path / d}" for d in ("osqp", "osqp/inc/public", "osqp/inc/private")]
    res = subprocess.run([CC, "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", *inc, "-c", "-o",
                          str(tmp_path / "w.o"), str(tmp_path / "mpc_linear.c")], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr  # the wrapper: strict; OSQP's own sources: -std=c99
    objs = []
    for i, c in enumerate(sorted((tmp_path / "osqp").rglob("*.c"))):
        objs.append(str(tmp_path / f"o{i}.o"))
        r = subprocess.run([CC, "-std=c99", "-O2", *inc, "-c", "-o", objs[-1], str(c)], capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
    main_c = tmp_path / "m.c"
    main_c.write_text('#include <stdio.h>\n#include "mpc_linear.h"\nint main(void) {\n'
                      "    mpc_linear_input in = {0, 0, 0.15, 0, 0, 0}; mpc_linear_output out;\n"
                      '    mpc_linear_init(); mpc_linear_step(&in, &out); printf("%.3f\\n", out.F_T);\n'
                      "    return 0;\n}\n")
    r = subprocess.run([CC, "-std=c99", *inc, "-o", str(tmp_path / "m"), str(main_c), str(tmp_path / "w.o"), *objs,
                        "-lm"], capture_output=True, text=True)  # OSQP's embedded mode 2 adapts rho with sqrt
    assert "osqp/src/*.c -lm`" in (tmp_path / "README.md").read_text()  # the README's build line links libm too
    assert r.returncode == 0, r.stderr
    out = subprocess.run([str(tmp_path / "m")], capture_output=True, text=True).stdout
    from segctrl.controllers.registry import controller_from_design
    from segctrl.design import load_design

    ref = controller_from_design(load_design("mpc_linear")).step(np.array([0, 0, 0.15, 0.0]), 0.0, 0.0)
    assert abs(float(out) - ref[0]) < 1e-2  # the first constrained move (C continued to 1e-9, Python polished)


@needs_cc
def test_nonlinear_mpc_export_casadi_generated(tmp_path, capsys):
    """The shipped NMPC: casadi's solver and RK4 interval as C (libc and libm only, no malloc), its three SQP
    exits setting the status the step reads; the wrapper compiles with the strict flags."""
    assert main(["export", "mpc_nonlinear", "--target", "c", "--mpc-solver", "casadi", "--out", str(tmp_path),
                 "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["controller"] == "mpc_nonlinear" and info["input_fields"][-1] == "rider_lean"
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == sorted(["mpc_nonlinear.c", "mpc_nonlinear.h", "mpc_nonlinear_casadi.c", "mpc_nonlinear_casadi.h",
                            "README.md"])
    solver = (tmp_path / "mpc_nonlinear_casadi.c").read_text()
    assert not re.search(r"\b(malloc|calloc|realloc)\s*\(", solver)
    assert set(re.findall(r"#include\s+<(.*?)>", solver)) <= {"math.h", "stdarg.h", "stdio.h"}
    for status in (1, 2, 3):
        assert solver.count(f"{{ mpc_nonlinear_sqp_status = {status}; break; }}") == 1
    src = (tmp_path / "mpc_nonlinear.c").read_text()
    assert "nmpc(arg, res, iw, wk, mem)" in src and not re.search(r"\b(malloc|calloc|free)\b", src)
    res = subprocess.run([CC, "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", f"-I{tmp_path}", "-c", "-o",
                          str(tmp_path / "w.o"), str(tmp_path / "mpc_nonlinear.c")], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr


def _ekf_design(tmp_path):
    from pathlib import Path

    from segctrl.design import load_design

    text = (Path(load_design("lqg").source).read_text()
            .replace('type = "kalman"', 'type = "ekf"').replace('form = "current"', ""))
    # the EKF has no loop-transfer recovery setting
    text = "\n".join(ln for ln in text.splitlines() if not ln.startswith("recovery"))
    path = tmp_path / "lqg_ekf.toml"
    path.write_text(text.replace('name = "lqg"', 'name = "lqg_ekf"'))
    return str(path)


@pytest.mark.parametrize("argv", [["export", "EKF", "--target", "c", "--out", "OUT"], ["sil", "EKF"]])
def test_a_loop_on_the_ekf_is_refused_naming_why(argv, tmp_path, capsys):
    """The EKF relinearizes at every sample: no linear form, one line naming it, nothing written."""
    from segctrl.cli import main

    ekf = _ekf_design(tmp_path)
    argv = [str(tmp_path / "out") if a == "OUT" else (ekf if a == "EKF" else a) for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "[estimator] type = 'ekf'" in err[0] and "not linear" in err[0], err
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("design,states", [("lqg", (0, 7)), ("complementary", (2, 5))])
def test_a_loop_on_a_linear_estimator_takes_the_sensor_readings(design, states, tmp_path, capsys):
    """The C input is the sensor vector and the command, with units; the step is the loop's one linear form."""
    from segctrl.design import load_design
    from segctrl.estimation.settings import loop_from_design

    assert main(["export", design, "--target", "c", "--out", str(tmp_path), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["measurement"] == "sensors"
    assert info["input_fields"] == ["encoder_counts", "gyro", "accel_t", "accel_n", "speed_command"]
    form = loop_from_design(load_design(design)).linear_form()
    assert info["n_states"] == form.n_states == sum(states)
    header = (tmp_path / f"{info['name']}.h").read_text()
    struct = header[header.index("typedef struct"):header.index(f"}} {info['name']}_input;")]
    assert re.findall(r"(?:int32_t|_real) (\w+);", struct) == info["input_fields"]
    assert "    int32_t encoder_counts;" in struct and f"#define {info['name'].upper()}_ENCODER_STEP " in header
    for unit in ("(m)", "(rad/s)", "(m/s^2)", "(m/s)"):
        assert unit in struct
    assert f"{states[0]} controller, {states[1]} estimator" in header
    readme = (tmp_path / "README.md").read_text()
    assert "raw sensor readings" in readme and "w = [encoder_counts, gyro, accel_t, accel_n, speed_command]" in readme


@pytest.mark.parametrize("target", ["c", "matlab"])
@pytest.mark.parametrize("case", ["file", "file_on_the_way", "no_permission"])
def test_out_that_cannot_be_written_is_refused_before_any_work(target, case, tmp_path, capsys, monkeypatch):
    """--out is checked up front (one line, exit 2, nothing written, the design not even loaded)."""
    import os

    import segctrl.cli.export as cli_export

    (tmp_path / "a_file").write_text("x")
    out = {"file": tmp_path / "a_file", "file_on_the_way": tmp_path / "a_file" / "sub",
           "no_permission": tmp_path / "locked" / "sub"}[case]
    if case == "no_permission":  # as root os.access always allows: refuse writing in the locked folder
        (tmp_path / "locked").mkdir()
        real = os.access
        monkeypatch.setattr(os, "access", lambda p, mode, **kw: Path(p) != tmp_path / "locked" and real(p, mode, **kw))
    loaded = []
    monkeypatch.setattr(cli_export, "design_from_args", lambda args: loaded.append(args) or None)
    assert main(["export", "lqr", "--target", target, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    why = {"file": "it is a file, not a folder", "file_on_the_way": "is a file, not a folder",
           "no_permission": "no permission to write"}[case]
    assert len(err) == 1 and "--out" in err[0] and why in err[0], err
    assert not loaded and sorted(p.name for p in tmp_path.iterdir()) == sorted(
        ["a_file"] + (["locked"] if case == "no_permission" else []))
    assert case != "no_permission" or not any((tmp_path / "locked").iterdir())


@pytest.mark.parametrize("target", ["c", "matlab"])
def test_library_export_checks_the_folder_first(target, tmp_path):
    from segctrl.design import load_design
    from segctrl.errors import FileAccessError
    from segctrl.export.c_export import export_c
    from segctrl.export.matlab import export_matlab

    (tmp_path / "a_file").write_text("x")
    with pytest.raises(FileAccessError, match=r"out_dir .* it is a file"):
        (export_c if target == "c" else export_matlab)(load_design("lqr"), tmp_path / "a_file")
