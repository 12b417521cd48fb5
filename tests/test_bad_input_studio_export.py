"""Bad input to the studio's server, the export, the SIL and ``design --delay``: one line, exit 2, or a warning.

The studio's cases never keep a server running: a port is occupied by a socket the test binds
itself, and the host and port are checked (resolved, bound and closed at once) before the app is
built; a command that would serve fails the test. The export's cases check that nothing a user
had in the output folder is changed unless ``--force``.
"""

from __future__ import annotations

import json
import socket
from pathlib import Path

import pytest

from segctrl.cli import main
from segctrl.errors import SegctrlError


def _one_error_line(capsys, rc: int, *fragments: str) -> str:
    """The single stderr line of a refused command (exit 2, no traceback, no internal error)."""
    err = capsys.readouterr().err
    assert rc == 2, err
    assert "Traceback" not in err and "internal error" not in err, err
    lines = err.rstrip("\n").split("\n")
    assert len(lines) == 1 and lines[0].startswith("segctrl: error: "), err
    for frag in fragments:
        assert frag in lines[0], (frag, lines[0])
    return lines[0]


def _tree(root: Path) -> dict[str, bytes | None]:
    return {p.relative_to(root).as_posix(): (None if p.is_dir() else p.read_bytes()) for p in sorted(root.rglob("*"))}


# ----------------------------------------------------------------------------- the studio


@pytest.fixture
def no_serving(monkeypatch, tmp_path):
    """The studio command with its server and its app replaced: anything that would build the app
    before the options are checked, or serve, is recorded."""
    pytest.importorskip("bokeh", reason="the studio extra is not installed")
    import segctrl.studio.app as app
    import segctrl.studio.server as server

    calls: dict[str, object] = {}
    real_app = app.studio_app

    def studio_app(*args, **kw):
        calls["app"] = kw
        return real_app(*args, **kw)

    monkeypatch.setattr(app, "studio_app", studio_app)
    monkeypatch.setattr(server, "serve", lambda app, **kw: calls.update(serve=kw) or 0)
    monkeypatch.chdir(tmp_path)
    return calls


@pytest.fixture
def busy_port():
    """A loopback port another program listens on (a socket of this test)."""
    s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    s.bind(("127.0.0.1", 0))
    s.listen(1)
    yield int(s.getsockname()[1])
    s.close()


def test_studio_port_in_use_is_one_line_naming_the_port_and_what_to_do(no_serving, busy_port, capsys):
    rc = main(["studio", "lqr", "--no-browser", "--port", str(busy_port)])
    _one_error_line(capsys, rc, f"--port {busy_port}", "already in use", "--port 0")
    assert not no_serving, "the app was built or served before the port was checked"


@pytest.mark.parametrize("host,fragment", [
    ("192.0.2.1", "not an address of this machine"),
    ("8.8.8.8", "not an address of this machine"),
    ("not-a-host.invalid", "does not resolve"),
    ("", "empty"),
])
def test_studio_host_not_this_machines_is_one_line(no_serving, host, fragment, capsys):
    rc = main(["studio", "lqr", "--no-browser", "--port", "0", "--host", host])
    _one_error_line(capsys, rc, f"--host {host!r}", fragment, "127.0.0.1")
    assert not no_serving


def test_studio_loopback_and_all_interfaces_still_serve(no_serving, capsys):
    assert main(["studio", "--no-browser", "--port", "0", "--host", "localhost"]) == 0
    assert no_serving["serve"]["host"] == "localhost"
    assert main(["studio", "--no-browser", "--port", "0"]) == 0
    assert no_serving["serve"]["host"] == "127.0.0.1" and "warning" not in capsys.readouterr().err


def test_serve_turns_a_port_taken_since_the_check_into_the_same_error(busy_port):
    """The port may be taken between the check and the server's own bind: the same user error."""
    pytest.importorskip("bokeh")
    from segctrl.studio.server import serve

    with pytest.raises(SegctrlError, match=rf"--port {busy_port}: port {busy_port} on 127.0.0.1 is already in use"):
        serve(lambda doc: None, port=busy_port, open_browser=False, handle_signals=())


def test_notebook_port_check_names_its_parameter(busy_port):
    pytest.importorskip("bokeh")
    from segctrl.studio.server import check_address

    with pytest.raises(SegctrlError, match=rf"^port {busy_port}: .* in use .*: choose another with port N, or port 0"):
        check_address("127.0.0.1", busy_port, host_option="address", port_option="port")
    check_address("127.0.0.1", 0)  # a free port: no error


@pytest.mark.parametrize("report_args,fragments", [
    ("--samples -5", ["--report-args '--samples -5'", "--samples", "samples = -5", ">= 0"]),
    ("--samples 5 --fast --workers x", ["--workers", "'x'"]),
    ("--no-such-option", ["unrecognized arguments: --no-such-option"]),
    ("'--fast", ["No closing quotation"]),
    ("--out=elsewhere", ["--out 'elsewhere'", "reports/"]),
    ("--json", ["--json is not an option of the Report button"]),
    ("--help", ["--help is not an option of the Report button"]),
    ("lqr", ["unrecognized arguments: lqr"]),
])
def test_studio_report_args_are_checked_when_it_starts(no_serving, report_args, fragments, capsys):
    rc = main(["studio", "lqr", "--no-browser", "--port", "0", f"--report-args={report_args}"])
    _one_error_line(capsys, rc, *fragments)
    assert not no_serving


def test_studio_good_report_args_reach_the_report_button(no_serving, capsys):
    assert main(["studio", "--no-browser", "--port", "0", "--report-args", "--samples 20 --seed 3 --fast"]) == 0
    # as the child process gets them
    assert no_serving["app"]["report_args"] == ["--samples", "20", "--seed", "3", "--fast"]
    assert "warning" not in capsys.readouterr().err


def test_studio_report_args_the_report_would_warn_about_warn_when_it_starts(no_serving, capsys):
    """The report's own combination checks, on the design the studio starts from."""
    assert main(["studio", "lqr", "--no-browser", "--port", "0", "--report-args", "--nonlinear-samples 5"]) == 0
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith("warning: --report-args: --nonlinear-samples 5 has no effect"), err
    no_serving.clear()
    rc = main(["studio", "lqr", "--no-browser", "--port", "0", "--report-args=--seed -3"])
    _one_error_line(capsys, rc, "--report-args '--seed -3'", "seed = -3")
    assert not no_serving


# ----------------------------------------------------------------------------- the export


def test_export_empty_out_is_an_error_and_the_current_folder_untouched(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "README.md").write_text("my own notes\n")
    before = _tree(tmp_path)
    for target in ("c", "matlab"):
        rc = main(["export", "lqr", "--target", target, "--out", ""])
        _one_error_line(capsys, rc, "--out ''", "empty", "'.' for the current folder")
    assert _tree(tmp_path) == before
    rc = main(["export", "lqr", "--target", "c"])
    _one_error_line(capsys, rc, "--out")  # missing: argparse's "required"


def test_export_library_refuses_an_empty_folder(tmp_path, monkeypatch):
    from segctrl.design import load_design
    from segctrl.errors import ParameterError
    from segctrl.export.c_export import export_c
    from segctrl.export.matlab import export_matlab

    monkeypatch.chdir(tmp_path)  # where an empty path would write
    for export in (export_c, export_matlab):
        with pytest.raises(ParameterError, match=r"out_dir '': empty"):
            export(load_design("lqr"), "")
    assert not any(tmp_path.iterdir())


@pytest.mark.parametrize("target,existing", [("c", "README.md"), ("c", "lqr.c"), ("matlab", "lqr.mat")])
def test_export_never_overwrites_a_file_it_did_not_write(target, existing, tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    (out / existing).write_text("the user's own file\n")
    before = _tree(tmp_path)
    rc = main(["export", "lqr", "--target", target, "--out", str(out)])
    _one_error_line(capsys, rc, str(out / existing), "not overwritten", "--force")
    assert _tree(tmp_path) == before  # nothing written, not even the files that were not there
    assert main(["export", "lqr", "--target", target, "--out", str(out), "--force", "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert str(out / existing) in info["files"] and (out / existing).read_bytes() != b"the user's own file\n"


@pytest.mark.parametrize("target", ["c", "matlab"])
def test_export_again_over_its_own_files_is_no_change(target, tmp_path, capsys):
    """The same export twice: the second finds its own files as they are (the .mat has no time stamp)."""
    out = tmp_path / "out"
    assert main(["export", "lqr", "--target", target, "--out", str(out)]) == 0
    first = _tree(out)
    assert main(["export", "lqr", "--target", target, "--out", str(out)]) == 0
    assert _tree(out) == first
    capsys.readouterr()
    if target == "matlab":
        assert b"Created on" not in first["lqr.mat"][:116]


def test_export_of_other_settings_over_an_earlier_export_needs_force(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["export", "lqr", "--target", "c", "--out", str(out)]) == 0
    rc = main(["export", "lqr", "--target", "c", "--out", str(out), "--precision", "single"])
    _one_error_line(capsys, rc, "and 2 more", "--force")
    assert main(["export", "lqr", "--target", "c", "--out", str(out), "--precision", "single", "--force"]) == 0
    assert "float" in (out / "lqr.h").read_text()


def test_export_renaming_warns_and_says_the_name(tmp_path, capsys):
    assert main(["export", "lqr", "--target", "c", "--out", str(tmp_path), "--name", "9-Wheel", "--json"]) == 0
    cap = capsys.readouterr()
    info = json.loads(cap.out)
    line = "warning: --name '9-Wheel' is not a C identifier"
    assert info["name"] == "c_9_wheel" and (tmp_path / "c_9_wheel.c").exists()
    assert cap.err.startswith(line) and "'c_9_wheel'" in cap.err and len(cap.err.splitlines()) == 1
    assert len(info["warnings"]) == 1 and info["warnings"][0].startswith(line)
    assert main(["export", "lqr", "--target", "c", "--out", str(tmp_path / "b"), "--name", "wheel"]) == 0
    assert "warning" not in capsys.readouterr().err


@pytest.mark.parametrize("name,fragments", [
    ("", ["--name ''", "empty"]),
    ("example_main", ["'example_main'", "example main loop", "another name"]),
])
def test_export_names_that_cannot_be_used_are_refused(name, fragments, tmp_path, capsys):
    rc = main(["export", "lqr", "--target", "c", "--out", str(tmp_path / "o"), "--name", name])
    _one_error_line(capsys, rc, *fragments)
    assert not (tmp_path / "o").exists()


def test_export_option_that_does_not_apply_warns(tmp_path, capsys):
    assert main(["export", "lqr", "--target", "matlab", "--out", str(tmp_path), "--precision", "single",
                 "--json"]) == 0
    cap = capsys.readouterr()
    line = "warning: --precision single applies to --target c only; ignored for --target matlab"
    assert cap.err.splitlines() == [line] and json.loads(cap.out)["warnings"] == [line]
    assert main(["export", "lqr", "--target", "c", "--out", str(tmp_path / "c"), "--precision", "single"]) == 0
    assert "warning" not in capsys.readouterr().err


# ----------------------------------------------------------------------------- the compiler


@pytest.mark.parametrize("cc", ["no-such-compiler-xyz", "/nonexistent/bin/gcc", "ccache gcc"])
def test_sil_cc_that_names_no_compiler_is_refused_not_replaced(cc, monkeypatch, capsys):
    import segctrl.cli.sil as cli_sil
    from segctrl.export.build import CompilerError, find_compiler

    monkeypatch.setenv("CC", cc)
    loaded = []
    monkeypatch.setattr(cli_sil, "design_from_args", lambda args: loaded.append(args))
    rc = main(["sil", "lqr"])
    _one_error_line(capsys, rc, f"CC = {cc!r}", "no such C compiler", "unset it")
    assert not loaded, "the design was loaded before the compiler was checked"
    with pytest.raises(CompilerError, match="CC = "):
        find_compiler()


def test_empty_cc_is_unset(monkeypatch, tmp_path):
    from segctrl.export.build import CompilerError, find_compiler

    monkeypatch.setenv("CC", "")
    monkeypatch.setenv("PATH", str(tmp_path))
    with pytest.raises(CompilerError, match=r"no C compiler found \(tried cc, gcc, clang"):
        find_compiler()


# ----------------------------------------------------------------------------- design --delay


def test_design_delay_on_a_loop_without_feedback_warns(capsys):
    assert main(["design", "open_loop", "--delay", "0.02", "--json"]) == 0
    cap = capsys.readouterr()
    rep = json.loads(cap.out)
    line = "--delay 0.02 s: controller 'open_loop' is not analysed with a delay"
    assert f"warning: {line}" in cap.err and any(w.startswith(line) for w in rep["warnings"])


def test_design_delay_on_an_mpc_warns_and_on_the_lqr_does_not(capsys):
    assert main(["design", "mpc_linear", "--delay", "0.02", "--json"]) == 0
    cap = capsys.readouterr()
    rep = json.loads(cap.out)
    line = "--delay 0.02 s: controller 'mpc_linear' is not analysed with a delay (it solves an optimization problem"
    assert cap.err.startswith(f"warning: {line}") and rep["warnings"][0].startswith(line)
    assert main(["design", "lqr", "--delay", "0.02", "--json"]) == 0
    cap = capsys.readouterr()
    assert "not analysed with a delay" not in cap.err
    assert json.loads(cap.out)["delays"]["analysis_delay_s"] == 0.02


def test_linear_mpc_export_again_is_no_change(tmp_path, capsys):
    """OSQP's generated files carry no time of generation: the second export finds them as they are."""
    out = tmp_path / "out"
    assert main(["export", "mpc_linear", "--target", "c", "--mpc-solver", "osqp", "--out", str(out)]) == 0
    first = _tree(out)
    assert not any(b"autogenerated by OSQP on" in v for v in first.values() if v is not None)
    assert main(["export", "mpc_linear", "--target", "c", "--mpc-solver", "osqp", "--out", str(out)]) == 0
    assert _tree(out) == first


def test_export_blocked_inside_the_folder_writes_nothing(tmp_path, capsys):
    """A folder where one of the export's files goes: refused before the first file is written."""
    out = tmp_path / "out"
    (out / "lqr.c").mkdir(parents=True)
    before = _tree(tmp_path)
    rc = main(["export", "lqr", "--target", "c", "--out", str(out), "--force"])
    _one_error_line(capsys, rc, str(out / "lqr.c"), "it is a directory")
    assert _tree(tmp_path) == before


@pytest.mark.parametrize("argv", [["export", "", "--target", "c", "--out", "OUT"], ["sil", ""],
                                  ["design", ""], ["studio", "--no-browser", "--port", "0", "--baseline="]])
def test_an_empty_design_name_is_no_design(argv, tmp_path, monkeypatch, capsys):
    """An empty DESIGN (or --baseline) is not the current folder ("design file '' is a directory" before)."""
    if argv[0] == "studio":
        pytest.importorskip("bokeh")
        import segctrl.studio.server as server

        monkeypatch.setattr(server, "serve", lambda app, **kw: pytest.fail("served"))
    monkeypatch.chdir(tmp_path)
    rc = main([str(tmp_path / "o") if a == "OUT" else a for a in argv])
    _one_error_line(capsys, rc, "design '': empty", "shipped design")
    assert not any(tmp_path.iterdir())


@pytest.mark.parametrize("port", [-1, 65536, 5006.5, True])
def test_check_address_refuses_a_port_outside_the_range(port):
    pytest.importorskip("bokeh")
    from segctrl.studio.server import check_address

    with pytest.raises(SegctrlError, match=r"^port .*: must be an integer in \[0, 65535\]"):
        check_address("127.0.0.1", port, port_option="port")
