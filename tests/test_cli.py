"""The CLI through its console-script entry point (subprocess: the version, and a command from another
folder) and through main() in this process (the rest: the same parser, commands and exit codes)."""

import json
import subprocess
import sys

import pytest
from cli_support import run_main

from segctrl.cli import main


def run_cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "segctrl", *args], capture_output=True, text=True,
                          cwd=cwd, timeout=120)


def test_version():
    r = run_cli("--version")
    assert r.returncode == 0 and r.stdout.startswith("segctrl ")


def test_analyze_json_from_any_folder(tmp_path):
    r = run_cli("analyze", "--json", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["states"] == ["x", "x_dot", "theta", "theta_dot"]
    assert out["inputs"] == ["F_T", "beta"]
    assert len(out["A"]) == 4 and len(out["B"][0]) == 2
    res = sorted(p["re"] for p in out["open_loop_poles"])
    assert res[0] == pytest.approx(-3.4988, abs=1e-4) and res[-1] == pytest.approx(3.4988, abs=1e-4)
    assert {e["entry"] for e in out["report_errata"]} == {"A[1,2]", "B[1,1]", "B[3,1]"}


def test_analyze_set_changes_poles(capsys):
    assert main(["analyze", "--set", "com_height=0.5", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert abs(max(p["re"] for p in out["open_loop_poles"]) - 3.4988) > 0.1


def test_simulate_open_loop_json_csv_plot(tmp_path, capsys):
    csv = tmp_path / "t.csv"
    png = tmp_path / "t.png"
    r = run_main(capsys, "simulate", "--open-loop", "--thrust", "86.07374", "--beta", "0.1", "--model", "linear",
                "--save-trajectory", str(csv), "--plot", str(png), "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["tipped"] is True and out["direction"] == "backward"
    assert out["tip_x"] == pytest.approx(9.9841, rel=0.02)
    assert csv.read_text().splitlines()[0] == "t,x,x_dot,theta,theta_dot,F_T,beta"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_reproduce_json(capsys):
    assert main(["reproduce", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["all_ok"] is True and len(out["rows"]) == 13


@pytest.mark.parametrize("args,fragment", [
    (["simulate", "--open-loop", "--thrust", "abc", "--beta", "0.1"], "not a number"),
    (["simulate", "--open-loop", "--beta", "0.1"], "--thrust"),
    (["analyze", "--set", "rider_mas=3"], "did you mean 'rider_mass'"),
    (["analyze", "--set", "rider_mass=-3"], "rider_mass"),
    (["analyze", "missing.toml"], "does not exist"),
    (["analyze", "--frobnicate"], "unrecognized arguments"),
    (["simulate", "--open-loop", "--thrust", "1", "--beta", "0.1", "--theta0", "3"], "theta0"),
])
def test_bad_input_one_line_exit_2(args, fragment, capsys):
    r = run_main(capsys, *args)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and fragment in lines[0]
    assert "Traceback" not in r.stderr


def test_malformed_design_file(tmp_path, capsys):
    f = tmp_path / "bad.toml"
    f.write_text("[transporter\n")
    r = run_main(capsys, "analyze", str(f))
    assert r.returncode == 2 and "malformed TOML" in r.stderr and len(r.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize("cmd", ["analyze", "simulate", "reproduce"])
def test_help(cmd, capsys):
    r = run_main(capsys, cmd, "--help")
    assert r.returncode == 0 and "usage" in r.stdout


# --- user errors (exit 2, one line) versus bugs (exit 1, traceback) -------------------------------------------

def test_foreign_error_inside_a_command_is_a_bug_with_traceback(monkeypatch, capsys):
    import segctrl.reproduce

    def broken(*args, **kwargs):
        raise ValueError("operands could not be broadcast together with shapes (4,) (5,)")

    monkeypatch.setattr(segctrl.reproduce, "reproduce_table2", broken)
    assert main(["reproduce", "--json"]) == 1
    err = capsys.readouterr().err
    assert "Traceback (most recent call last)" in err and "operands could not be broadcast" in err
    assert "internal error" in err


def test_bad_value_is_one_line_exit_2(capsys):
    assert main(["simulate", "--open-loop", "--thrust", "1", "--beta", "0.1", "--theta0", "3"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "theta0 = 3.0 rad" in err and "Traceback" not in err


def test_bad_option_value_names_option_and_parameter(capsys):
    assert main(["report", "--samples", "-1"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--samples" in err and "samples = -1: must be >= 0" in err


def test_debug_shows_the_traceback_of_a_user_error(capsys):
    assert main(["--debug", "simulate", "--open-loop", "--thrust", "1", "--beta", "0.1", "--theta0", "3"]) == 2
    err = capsys.readouterr().err
    assert "Traceback (most recent call last)" in err and "ParameterError" in err
    assert err.strip().splitlines()[-1].startswith("segctrl: error: theta0 = 3.0 rad")


def test_unwritable_output_path_is_a_user_error(tmp_path, capsys):
    blocker = tmp_path / "not_a_folder"
    blocker.write_text("")
    target = blocker / "run.csv"
    assert main(["simulate", "--open-loop", "--thrust", "86.07374", "--beta", "0.1", "--model", "linear",
                 "--save-trajectory", str(target)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and str(target) in err and "cannot be written" in err


def test_oserror_about_a_path_the_user_gave_is_a_user_error(monkeypatch, tmp_path, capsys):
    import segctrl.reproduce
    from segctrl.cli import _names_user_path

    path = str(tmp_path / "x.csv")

    def unreadable(*args, **kwargs):
        raise PermissionError(13, "Permission denied", path)

    monkeypatch.setattr(segctrl.reproduce, "reproduce_table2", unreadable)
    # an OSError about a file the user never named is a bug
    assert main(["reproduce", "--json"]) == 1
    assert "Traceback" in capsys.readouterr().err
    denied = PermissionError(13, "Permission denied", path)
    assert _names_user_path(denied, ["simulate", "--plot", path])
    assert _names_user_path(denied, [f"--store={path}"])
    assert _names_user_path(denied, ["--out", str(tmp_path)])  # a file in a folder the user named
    missing = FileNotFoundError(2, "No such file or directory", str(tmp_path / "a"))
    assert _names_user_path(missing, ["--store", str(tmp_path / "a" / "b.sqlite")])  # its folder being made
    assert not _names_user_path(denied, ["simulate", "lqr"])
    assert not _names_user_path(OSError("no filename"), [path])


# --- shipped designs by name ------------------------------------------------------------------------------------

def test_designs_json_lists_every_shipped_design(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["designs", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert all(set(r) == {"name", "controller", "description"} for r in rows)
    by_name = {r["name"]: r for r in rows}
    assert {"default", "lqr", "mpc_linear", "open_loop", "pid_beta"} <= set(by_name)
    assert by_name["lqr"]["controller"] == "lqr" and by_name["default"]["controller"] == ""
    assert all(r["description"] for r in rows)
    assert main(["designs"]) == 0
    assert "mpc_linear" in capsys.readouterr().out


def test_design_argument_takes_a_shipped_name(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["design", "lqr", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["controller"] == "lqr"
    assert main(["design", "lqrr"]) == 2
    err = capsys.readouterr().err
    assert "did you mean 'lqr'" in err and err.count("\n") == 1


def test_unwritable_report_folder_is_a_user_error(tmp_path, capsys):
    blocker = tmp_path / "not_a_folder"
    blocker.write_text("")
    assert main(["report", "--samples", "0", "--fast", "--no-svg", "--no-animation", "--out",
                 str(blocker / "r")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "report folder" in err and str(blocker / "r") in err
