"""Packaging: the wheel holds every package and the shipped designs, and works outside the checkout."""

from __future__ import annotations

import importlib.util
import json
import os
import shutil
import subprocess
import sys
import sysconfig
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _pyproject() -> dict:
    return tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))


def test_package_list_holds_every_package_and_the_designs():
    tool = _pyproject()["tool"]["setuptools"]
    found = sorted(".".join(p.parent.relative_to(ROOT).parts) for p in (ROOT / "segctrl").rglob("__init__.py")
                   if "__pycache__" not in p.parts)
    assert sorted(set(tool["packages"]) - {"segctrl.designs"}) == found
    assert tool["package-dir"] == {"segctrl.designs": "designs"}
    assert tool["package-data"]["segctrl.designs"] == ["*.toml"]
    assert "numba" in " ".join(_pyproject()["project"]["dependencies"])


def _can_build_wheels() -> bool:
    import setuptools

    major, minor = (int(x) for x in setuptools.__version__.split(".")[:2])
    return (major, minor) >= (70, 1) or importlib.util.find_spec("wheel") is not None


def _run(args: list[str], cwd: Path, env: dict[str, str], timeout: float = 300) -> subprocess.CompletedProcess:
    r = subprocess.run(args, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert r.returncode == 0, f"{args}\nstdout:\n{r.stdout[-3000:]}\nstderr:\n{r.stderr[-3000:]}"
    return r


def _source_copy(tmp_path: Path) -> Path:
    """The files a build reads, copied, so the checkout gets no build/ folder and no stale files go in."""
    src = tmp_path / "src"
    src.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, src / name)
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc")
    shutil.copytree(ROOT / "segctrl", src / "segctrl", ignore=ignore)
    shutil.copytree(ROOT / "designs", src / "designs", ignore=ignore)
    return src


def _build_env() -> dict[str, str]:
    """This environment without the checkout on PYTHONPATH (build tools given there are kept)."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    keep = [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p and Path(p).resolve() != ROOT]
    if keep:
        env["PYTHONPATH"] = os.pathsep.join(keep)
    return env


@pytest.mark.slow
@pytest.mark.skipif(not _can_build_wheels(), reason="building a wheel needs setuptools >= 70.1 (test extra) or "
                                                   "the wheel package")
def test_installed_wheel_designs_every_controller_exports_and_reports_from_an_empty_folder(tmp_path):
    """What the wheel must carry, used from a folder outside the checkout: the designs (every report
    controller designs from them), the C templates (an export), the report's assets and its
    campaign (a report). The report runs two controllers on a few samples: the other controllers'
    compiled kernels are the same package files, checked compiled afresh in tests/test_kernel_compile.py,
    and every report controller's build is tested from the source tree (the report tests)."""
    src = _source_copy(tmp_path)
    env = _build_env()
    wheels = tmp_path / "wheels"
    _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "--no-index", "-q",
          "-w", str(wheels), str(src)], cwd=tmp_path, env=env)
    (wheel,) = wheels.glob("segctrl-*.whl")
    site = tmp_path / "site"
    _run([sys.executable, "-m", "pip", "install", "--no-deps", "--no-index", "-q", "--target", str(site),
          str(wheel)], cwd=tmp_path, env=env)

    empty = tmp_path / "empty"
    empty.mkdir()
    run_env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    run_env["PYTHONPATH"] = str(site)
    where = _run([sys.executable, "-c", "import segctrl; print(segctrl.__file__)"], cwd=empty, env=run_env)
    assert Path(where.stdout.strip()).resolve().is_relative_to(site.resolve())

    listed = json.loads(_run([sys.executable, "-m", "segctrl", "designs", "--json"], cwd=empty, env=run_env).stdout)
    assert {"default", "lqr", "mpc_linear", "mpc_nonlinear", "open_loop", "robust"} <= {d["name"] for d in listed}

    # every report controller designs from the installed designs (one process: segctrl design NAME --json each)
    from segctrl.report.context import DEFAULT_CONTROLLERS, DESIGN_FILES

    names = [DESIGN_FILES[k].removesuffix(".toml") for k in DEFAULT_CONTROLLERS]
    script = ("import contextlib, io, json, sys\nfrom segctrl.cli import main\nout = {}\n"
              f"for name in {names!r}:\n"
              "    buf = io.StringIO()\n"
              "    with contextlib.redirect_stdout(buf):\n"
              "        code = main(['design', name, '--json'])\n"
              "    out[name] = (code, json.loads(buf.getvalue())['controller'] if code == 0 else None)\n"
              "print(json.dumps(out))\n")
    designed = json.loads(_run([sys.executable, "-c", script], cwd=empty, env=run_env).stdout.splitlines()[-1])
    assert set(designed) == set(names)
    for name, (code, controller) in designed.items():
        assert code == 0 and controller, (name, code)

    # the C templates travel with the wheel
    _run([sys.executable, "-m", "segctrl", "export", "lqr", "--target", "c", "--out", str(empty / "c")],
         cwd=empty, env=run_env)
    assert (empty / "c" / "lqr.c").is_file() and (empty / "c" / "lqr.h").is_file()

    # a report: its assets and its campaign from the installed package (a guard against a hang: numba
    # compiles the batch kernels afresh for this install)
    r = _run([sys.executable, "-m", "segctrl", "report", "--controllers", "open_loop,lqr", "--samples", "4",
              "--fast", "--no-svg", "--no-animation", "--workers", "0", "--json"], cwd=empty, env=run_env,
             timeout=900)
    summary = json.loads(r.stdout)
    built = {c["key"]: c for c in summary["sections"]["controllers"]["controllers"]}
    assert set(built) == {"open_loop", "lqr"}
    for key, c in built.items():
        assert c["ok"] and c["unavailable"] is None and c["error"] is None, (key, c)
    assert set(summary["sections"]["montecarlo"]["controllers"]) == {"open_loop", "lqr", "lqr+kalman"}
    for sid, sec in summary["sections"].items():
        assert sec["status"] != "failed", (sid, sec.get("failed"))
    assert (empty / "reports").is_dir()


def _nested_venv(venv: Path, env: dict[str, str]) -> Path:
    """A new venv that sees this environment's packages (the test extra's setuptools among them), not the
    base interpreter's: ``--system-site-packages`` would give it the base interpreter's site-packages, whose
    setuptools may be too old to build (setuptools 65 has no ``bdist_wheel``). The running interpreter's
    site-packages go on the new venv's path by a ``.pth`` line, which adds a folder but runs none of that
    folder's own ``.pth`` files, so this environment's editable install of segctrl stays out of it."""
    _run([sys.executable, "-m", "venv", "--without-pip", str(venv)], cwd=venv.parent, env=env)
    python = venv / "bin" / "python"
    site = _run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                cwd=venv.parent, env=env).stdout.strip()
    ours = {sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]}
    (Path(site) / "_outer_environment.pth").write_text("\n".join(sorted(ours)) + "\n", encoding="utf-8")
    return python


@pytest.mark.slow
@pytest.mark.skipif(not _can_build_wheels(), reason="an editable install needs setuptools >= 70.1 (test extra) or "
                                                   "the wheel package")
def test_editable_install_maps_the_designs_folder(tmp_path):
    src = _source_copy(tmp_path)
    venv = tmp_path / "venv"
    env = _build_env()
    python = _nested_venv(venv, env)
    _run([sys.executable, "-m", "pip", "--python", str(python), "install", "--no-deps", "--no-build-isolation",
          "--no-index", "-q", "-e", str(src)], cwd=tmp_path, env=env)
    empty = tmp_path / "empty"
    empty.mkdir()
    run_env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    r = _run([str(python), "-c", "import importlib.resources, segctrl, segctrl.design as d; print(segctrl.__file__); "
              "print(importlib.resources.files('segctrl.designs')); print(d.load_design('lqr').source)"],
             cwd=empty, env=run_env)
    pkg, folder, source = r.stdout.split()
    assert Path(pkg).resolve().is_relative_to(src.resolve())
    assert Path(folder).resolve() == (src / "designs").resolve()  # the package data, not a fallback
    assert Path(source).resolve() == (src / "designs" / "lqr.toml").resolve()
