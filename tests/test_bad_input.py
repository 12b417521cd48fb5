"""Bad input, over the CLI (in-process) and the Python API: one clear error, nothing lost.

Every CLI case asserts exit code 2, exactly one stderr line "segctrl: error: ..." naming the
field or path, the value and what is allowed, no traceback, and that every file of the working
folder -- an existing Monte Carlo store, a report, output files, a non-SQLite file -- is
byte-identical afterwards (and that nothing new appeared: no store, no report, no partial
folder). Every API case asserts the documented exception and its message.

The generic cases iterate the parsers (every subcommand, every typed option, every option with
choices) and the design schema (every key of [transporter], [scenario], [uncertainty],
[montecarlo], [controller.limits]), so a new option or key is covered without editing this file.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import pytest

from segctrl.cli import UsageError, build_parser, main
from segctrl.errors import SegctrlError

# ----------------------------------------------------------------------------- the working folder


def _tree(root: Path) -> dict[str, bytes | None]:
    """Every entry under ``root``: path -> bytes (None for a folder)."""
    return {p.relative_to(root).as_posix(): (None if p.is_dir() else p.read_bytes()) for p in sorted(root.rglob("*"))}


@pytest.fixture(scope="module")
def home(tmp_path_factory):
    """A working folder holding what a user has: a complete store, a report, output files."""
    from segctrl.design import load_design
    from segctrl.robustness.campaign import run_campaign

    root = tmp_path_factory.mktemp("home")
    run_campaign(load_design("robust"), samples=8, seed=3, controllers=["design"], store=root / "store.sqlite")
    (root / "report").mkdir()
    (root / "report" / "index.html").write_text("<html>the last good report</html>\n")
    (root / "report" / "summary.json").write_text('{"report": "kept", "segctrl_version": "0.1"}\n')  # a build's
    (root / "out.png").write_bytes(b"\x89PNG\r\n\x1a\nnot really")
    (root / "out.csv").write_text("t,x\n0,0\n")
    (root / "notdb.sqlite").write_text("this is not SQLite\n")
    (root / "afile").write_text("a file where a folder is expected\n")
    (root / "garbage.toml").write_text("this is [not = TOML\n")
    (root / "binary.toml").write_bytes(b"\x00\xff\xfe binary")
    return root


@pytest.fixture
def cli(home, monkeypatch, capsys):
    """Run ``segctrl ARGV`` in ``home``; assert a one-line error (exit 2) and nothing changed."""
    monkeypatch.chdir(home)
    before = _tree(home)

    def run(argv: list[str], *fragments: str) -> str:
        rc = main([str(a) for a in argv])
        cap = capsys.readouterr()
        err = cap.err
        assert "Traceback" not in err, err
        assert rc == 2, f"exit {rc}; stderr: {err}"
        lines = err.rstrip("\n").split("\n")
        assert len(lines) == 1 and err.endswith("\n"), f"expected one stderr line, got: {err!r}"
        line = lines[0]
        assert line.startswith("segctrl: error: "), line
        for frag in fragments:
            assert frag in line, f"{frag!r} not in: {line}"
        after = _tree(home)
        assert after.keys() == before.keys(), f"files appeared or vanished: {set(after) ^ set(before)}"
        changed = [k for k in before if before[k] != after[k]]
        assert not changed, f"changed by a failed command: {changed}"
        return line

    return run


# ----------------------------------------------------------------------------- generic: every parser
def _subparsers() -> dict[str, argparse.ArgumentParser]:
    parser = build_parser()
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(action.choices)


def _actions(kind: str) -> list[tuple[str, str]]:
    out = []
    for name, sub in _subparsers().items():
        for a in sub._actions:
            if not a.option_strings or a.option_strings[0] in ("-h", "--help"):
                continue
            flag = a.option_strings[-1]
            if kind == "typed" and a.type is not None and a.type is not str:
                out.append((name, flag))
            elif kind == "choices" and a.choices:
                out.append((name, flag))
    return out


def _required(command: str) -> list[str]:
    """Its required options with a plain value, so that the case's own error is the one reported."""
    return [x for a in _subparsers()[command]._actions if a.option_strings and a.required
            for x in (a.option_strings[-1], str(next(iter(a.choices))) if a.choices else "0.1")]


def _design_arg(command: str) -> list[str]:
    """A valid DESIGN argument where the command needs one (a shipped design), and its required options."""
    sub = _subparsers()[command]
    pos = [a for a in sub._actions if not a.option_strings]
    needs = any(a.nargs is None for a in pos)
    return (["robust" if command == "montecarlo" else "lqr"] if needs else []) + _required(command)


def _parse_fails(argv: list[str]) -> None:
    """The command line is refused by the parser itself: no command runs."""
    with pytest.raises(UsageError):
        build_parser().parse_args(argv)


@pytest.mark.parametrize("command,flag", _actions("typed"), ids=lambda v: str(v))
def test_every_typed_option_refuses_a_non_number(cli, command, flag):
    argv = [command, *_design_arg(command), flag, "abc"]
    _parse_fails(argv)
    cli(argv, flag, "'abc'")


@pytest.mark.parametrize("command,flag", _actions("choices"), ids=lambda v: str(v))
def test_every_choice_option_refuses_an_unknown_value(cli, command, flag):
    argv = [command, *_design_arg(command), flag, "bogus"]
    _parse_fails(argv)
    cli(argv, flag, "invalid choice: 'bogus'", "choose from")


@pytest.mark.parametrize("command", sorted(_subparsers()))
def test_every_command_refuses_an_unknown_option(cli, command):
    argv = [command, *_design_arg(command), "--no-such-option"]
    _parse_fails(argv)
    cli(argv, "unrecognized arguments: --no-such-option")


def _design_commands() -> list[str]:
    return sorted(n for n, sub in _subparsers().items()
                  if any(a.dest in ("design", "designs") for a in sub._actions if not a.option_strings))


@pytest.mark.parametrize("command", _design_commands())
@pytest.mark.parametrize("design,fragment", [
    ("no_such_design.toml", "no_such_design.toml"),
    ("garbage.toml", "garbage.toml"),
    ("binary.toml", "binary.toml"),
    ("report", "report"),  # a folder
], ids=["missing", "not-toml", "binary", "folder"])
def test_every_command_refuses_a_bad_design_file(cli, command, design, fragment):
    cli([command, design, *_required(command)], fragment)


def _set_commands() -> list[str]:
    return sorted(n for n, sub in _subparsers().items() if any(a.dest == "set_" for a in sub._actions))


@pytest.mark.parametrize("command", _set_commands())
@pytest.mark.parametrize("assignment,fragments", [
    ("rider_mass=1e308", ("rider_mass", "1e+308", "[0.1, 500] kg")),
    ("nosuch=1", ("nosuch",)),
    ("rider_mass", ("rider_mass",)),
])
def test_every_set_option_refuses_a_bad_assignment(cli, command, assignment, fragments):
    cli([command, *_design_arg(command), "--set", assignment], *fragments)


# ----------------------------------------------------------------------------- generic: every parameter
def _bad_values():
    from segctrl.params import PARAMETER_BOUNDS

    for name, (_lo, hi) in PARAMETER_BOUNDS.items():
        for text in ("1e308", "1e-300", f"{hi * 10:g}", "-1", "nan", "inf", "abc"):
            yield name, text


@pytest.mark.parametrize("name,text", list(_bad_values()), ids=lambda v: str(v))
def test_every_transporter_parameter_out_of_bounds_is_refused(cli, name, text):
    from segctrl.params import PARAMETER_BOUNDS

    lo, hi = PARAMETER_BOUNDS[name]
    line = cli(["analyze", "--set", f"{name}={text}"], name)
    if text not in ("abc", "nan"):
        assert f"{lo:g}" in line and f"{hi:g}" in line  # what is allowed


# ----------------------------------------------------------------------------- generic: the design schema
def _schema_cases():
    from segctrl.params import PARAMETER_BOUNDS
    from segctrl.robustness.uncertainty import KEYS
    from segctrl.simulate.scenario_table import SCENARIO_KEYS

    for key in PARAMETER_BOUNDS:
        yield "transporter", key, '"abc"'
        yield "transporter", key, "1e308"
    for key in SCENARIO_KEYS:
        yield "scenario", key, '"abc"'
    for key in KEYS:
        yield "uncertainty", key, '"abc"'
    for key in ("samples", "seed", "t_end", "chunk_size", "worst", "bins"):
        yield "montecarlo", key, '"abc"'
    from segctrl.controllers.settings import LIMIT_KEYS

    for key in LIMIT_KEYS:
        yield "controller.limits", key, "-1.0"
        yield "controller.limits", key, '"abc"'
    from dataclasses import fields

    from segctrl.sensors.model import SENSOR_TABLES as _SENSOR_TABLES

    for sensor, cls in _SENSOR_TABLES.items():
        for f in fields(cls):
            yield f"sensors.{sensor}", f.name, '"abc"' if f.type != "str" else "1.5"
    yield "sensors", "fitted", '"gyro"'
    yield "sensors", "fitted", '["gyro", "sonar"]'
    yield "sensors", "fitted", "[]"
    for table in ("transporter", "scenario", "uncertainty", "montecarlo", "controller", "sensors"):
        yield table, "no_such_key", "1"


def _design_text(table: str, key: str, value: str) -> str:
    head = 'name = "bad"\n[controller]\ntype = "lqr"\ninputs = "F_T"\n'
    if table == "controller":
        return head + f"{key} = {value}\n"
    return head + f"[{table}]\n{key} = {value}\n"


def _load_sections(text: str, source: str = "bad.toml"):
    from segctrl.design import parse_design

    d = parse_design(text, source)
    for name in ("transporter", "scenario", "uncertainty", "montecarlo", "controller", "plant", "sensors"):
        d.section(name)
    return d


@pytest.mark.parametrize("table,key,value", list(_schema_cases()), ids=lambda v: str(v))
def test_every_design_key_with_a_bad_value_is_refused_by_the_api(table, key, value):
    with pytest.raises(SegctrlError) as info:
        _load_sections(_design_text(table, key, value))
    msg = str(info.value)
    assert "bad.toml" in msg and key in msg and "\n" not in msg


@pytest.mark.parametrize("table,key,value", [c for c in _schema_cases() if c[1] in ("rider_mass", "t_end",
                                                                                     "no_such_key")],
                         ids=lambda v: str(v))
def test_design_keys_with_a_bad_value_are_refused_by_the_cli(cli, home, tmp_path, table, key, value):
    path = tmp_path / "bad.toml"
    path.write_text(_design_text(table, key, value))
    cli(["design", path], key, str(path))


# ----------------------------------------------------------------------------- sizes that cannot fit
SIZES = [
    (["montecarlo", "robust", "--samples", "1000000000000"], ["samples", "1000000000000", "10,000,000"]),
    (["montecarlo", "robust", "--samples", "5000000"], ["samples", "5000000", "memory", "2 GiB"]),
    (["montecarlo", "robust", "--samples", "3000000", "--controllers", "mpc_nonlinear"],
     ["samples", "3000000", "compute", "24 h"]),
    (["simulate", "lqr", "--t-end", "1e9"], ["t_end", "1000000000", "3600] s"]),
    (["simulate", "lqr", "--substep", "1e-9"], ["substep", "1e-09", "10,000,000 steps"]),
    (["simulate", "lqr", "--scenario-set", "t_end=1e9"], ["t_end", "3600"]),
    (["simulate", "--open-loop", "--thrust", "80", "--beta", "0.1", "--t-end", "1e9"], ["t_end", "3600 s"]),
    (["simulate", "--open-loop", "--plant", "slip", "--thrust", "80", "--beta", "0.1", "--t-end", "1e9"],
     ["t_end", "3600 s"]),
    (["report", "--samples", "1e11"], ["samples", "100000000000", "10,000,000"]),
    (["report", "--samples", "100000000000", "--out", "report"], ["samples", "10,000,000"]),
    (["report", "--samples", "9000000", "--out", "report"], ["samples", "9000000", "limit"]),
    (["sweep", "--t-end", "1e9"], ["t_end", "3600 s"]),
    (["sweep", "--thrust", "0:150:500", "--beta", "-0.05:0.2:500", "--t-end", "3000"], ["grid", "500x500", "24 h"]),
    (["sweep", "--step", "1e-9", "--t-end", "100"], ["substep", "10,000,000"]),
    (["recovery", "lqr", "--steps", "1000000000"], ["steps", "1000000000", "1,000,000 runs"]),
    (["recovery", "lqr", "--hold", "1e9"], ["run length", "3600 s"]),
    (["recovery", "lqr", "--time", "1e9"], ["run length", "3600 s"]),
]


@pytest.mark.parametrize("argv,fragments", SIZES, ids=lambda v: " ".join(v) if isinstance(v, list) else "")
def test_sizes_that_cannot_fit_are_refused_before_any_work(cli, argv, fragments):
    import time

    t0 = time.perf_counter()
    cli(argv, *fragments)
    assert time.perf_counter() - t0 < 5.0  # refused within seconds, not after a MemoryError


def test_design_file_sizes_are_refused(cli, tmp_path):
    big = tmp_path / "big.toml"
    big.write_text((Path(__file__).parents[1] / "designs" / "robust.toml").read_text()
                   .replace("samples = 10000", "samples = 1000000000000"))
    cli(["montecarlo", big, "--store", tmp_path / "s.sqlite"], "samples", "1000000000000", "10,000,000")
    assert not (tmp_path / "s.sqlite").exists()
    long = tmp_path / "long.toml"
    long.write_text((Path(__file__).parents[1] / "designs" / "lqr.toml").read_text() + "\n[scenario]\nt_end = 1e9\n")
    cli(["simulate", long], "t_end", "3600")


# ----------------------------------------------------------------------------- overflow, meaningless values
VALUES = [
    (["simulate", "lqr", "--push", "1e308,0.2,1"], ["push force", "1e+308", "10000"]),
    (["simulate", "lqr", "--push", "-1e308,0.2,1"], ["push force", "-1e+308", "10000"]),
    (["simulate", "lqr", "--push", "100,1e308,1"], ["push duration", "1e+308", "3600"]),
    (["simulate", "lqr", "--push", "100,-0.2,1"], ["push duration", "-0.2", "[0, 3600] s"]),
    (["simulate", "lqr", "--push", "100,0.2,1e308"], ["push time", "1e+308", "3600"]),
    (["simulate", "lqr", "--push", "100,0.2,-1"], ["push time", "-1"]),
    (["simulate", "lqr", "--push", "100,0.2,nan"], ["push time", "nan", "finite"]),
    (["simulate", "lqr", "--push", "abc"], ["push 'abc'", "FORCE,DURATION,TIME"]),
    (["simulate", "lqr", "--push", "1,2"], ["push '1,2'", "FORCE,DURATION,TIME"]),
    (["simulate", "lqr", "--push", "a,b,c"], ["push 'a,b,c'", "numbers"]),
    (["simulate", "--open-loop", "--thrust", "1e308", "--beta", "0"], ["thrust", "1e+308", "10000 N"]),
    (["simulate", "--open-loop", "--thrust", "-20000", "--beta", "0"], ["thrust", "-20000", "10000 N"]),
    (["simulate", "--open-loop", "--thrust", "inf", "--beta", "0"], ["thrust", "inf", "finite"]),
    (["simulate", "--open-loop", "--thrust", "nan", "--beta", "0"], ["thrust", "nan"]),
    (["simulate", "--open-loop", "--plant", "slip", "--thrust", "1e308", "--beta", "0"], ["thrust", "10000 N"]),
    (["simulate", "--open-loop", "--thrust", "86", "--beta", "10"], ["beta", "10", "pi/2", "degrees"]),
    (["simulate", "--open-loop", "--thrust", "86", "--beta", "-1.6"], ["beta", "-1.6", "pi/2"]),
    (["simulate", "--open-loop", "--thrust", "86", "--beta", "1.5707963267948966"], ["beta", "pi/2"]),
    (["simulate", "--open-loop", "--plant", "slip", "--thrust", "86", "--beta", "10"], ["beta", "pi/2"]),
    (["simulate", "--open-loop", "--thrust", "86", "--beta", "0.1", "--theta0", "2"], ["theta0", "2", "pi/2"]),
    (["simulate", "lqr", "--theta0", "1.6"], ["theta0", "1.6", "pi/2"]),
    (["simulate", "lqr", "--theta0", "-3"], ["theta0", "-3", "pi/2"]),
    (["simulate", "lqr", "--speed-command", "inf"], ["speed_command", "inf", "finite"]),
    (["simulate", "lqr", "--speed-max", "-1"], ["speed_max", "-1"]),
    (["simulate", "lqr", "--plant-set", "rider_mass=1e308"], ["rider_mass", "1e+308", "500"]),
    (["simulate", "lqr", "--plant-set", "rider_mass=1e-300"], ["rider_mass", "1e-300", "0.1"]),
    (["simulate", "lqr", "--scenario-set", "noise_std='abc'"], ["noise_std", "abc"]),
    (["simulate", "lqr", "--scenario-set", "no_such_key=1"], ["no_such_key"]),
    (["simulate", "lqr", "--scenario-set", "theta0"], ["--scenario-set 'theta0'", "KEY=VALUE"]),
    (["simulate", "lqr", "--scenario-set", "slope=1"], ["slope", "pi/4"]),
    (["simulate", "lqr", "--substep", "0.003"], ["substep", "multiple"]),
    (["simulate", "lqr", "--substep", "-1"], ["substep", "-1"]),
    (["simulate", "lqr", "--thrust", "80"], ["--thrust", "--open-loop"]),
    (["simulate", "--open-loop", "--thrust", "80"], ["--beta", "required"]),
    (["simulate", "--open-loop", "--thrust", "80", "--beta", "0.1", "--plant-set", "rider_mass=80"],
     ["--plant-set", "--open-loop"]),
    (["simulate", "lqr", "--model", "linear"], ["--model linear", "--open-loop"]),
    (["simulate", "default"], ["[controller]"]),
    (["sweep", "--thrust", "1e308"], ["thrust", "1e+308", "10000 N"]),
    (["sweep", "--beta", "10"], ["beta", "10", "pi/2"]),
    (["sweep", "--thrust", "0:150:1000"], ["thrust", "N = 1000", "1..500"]),
    (["sweep", "--thrust", "0:150"], ["thrust", "LO:HI:N"]),
    (["sweep", "--beta", "0:nan:3"], ["beta", "finite"]),
    (["sweep", "--grid", "thrust-beta", "--base-mass", "30"], ["--base-mass", "thrust-beta"]),
    (["sweep", "--theta0", "2"], ["theta0", "pi/2"]),
    (["tune-thrust", "--target-distance", "-5", "--beta", "0.1"], ["target"]),
    (["recovery", "lqr", "--theta-band", "2"], ["theta_band", "pi/2"]),
    (["recovery", "lqr", "--steps", "0"], ["steps", "0", ">= 1"]),
    (["recovery", "lqr", "--kind", "push", "--push-max", "-1"], ["push_max", "-1"]),
    (["montecarlo", "robust", "--samples", "0"], ["samples", "0", ">= 1"]),
    (["montecarlo", "robust", "--samples", "-5"], ["samples", "-5"]),
    (["montecarlo", "robust", "--samples", "1.5"], ["samples", "1.5", "integer"]),
    (["montecarlo", "robust", "--seed", "-1"], ["seed", "-1"]),
    (["montecarlo", "robust", "--chunk-size", "0"], ["chunk_size", "0"]),
    (["montecarlo", "robust", "--workers", "0"], ["workers", "0"]),
    (["montecarlo", "robust", "--controllers", "hinf"], ["hinf", "valid"]),
    (["montecarlo", "robust", "--controllers", "lqr,lqr"], ["duplicate"]),
    (["report", "--controllers", "hinf"], ["controllers", "hinf"]),
    (["report", "--controllers", "lqr,hinf", "--out", "report"], ["hinf"]),
    (["report", "--samples", "-1"], ["samples", "-1"]),
    (["report", "--seed", "x"], ["--seed", "'x'"]),
    (["report", "--workers", "100000"], ["--workers 100000", "256"]),
    (["montecarlo", "robust", "--workers", "100000", "--executor", "processes"], ["--workers 100000", "256"]),
    (["simulate", "lqr", "--speed-command", "1e308"], ["speed_command", "1e+308", "50 m/s"]),
    (["simulate", "lqr", "--scenario-set", "x_dot0=1e308"], ["x_dot0", "1e+308", "[-50, 50] m/s"]),
    (["simulate", "lqr", "--scenario-set", "speed_command=[[0, 1], [1, 1e9]]"], ["speed_command", "1e+09"]),
]


@pytest.mark.parametrize("argv,fragments", VALUES, ids=lambda v: " ".join(v) if isinstance(v, list) else "")
def test_values_out_of_physical_bounds_are_refused(cli, argv, fragments):
    cli(argv, *fragments)


# ----------------------------------------------------------------------------- files
FILES = [
    (["simulate", "lqr", "--plot", "afile/x.png"], ["--plot", "afile/x.png", "afile' is a file, not a folder"]),
    (["simulate", "lqr", "--save-trajectory", "afile/x.csv"], ["--save-trajectory", "afile/x.csv", "is a file"]),
    (["simulate", "lqr", "--plot", "report"], ["--plot", "'report'", "directory"]),
    (["simulate", "lqr", "--plot", "x.xyz"], ["--plot", "x.xyz", ".png"]),
    (["simulate", "--open-loop", "--thrust", "80", "--beta", "0.1", "--plot", "afile/x.png"], ["afile/x.png"]),
    (["simulate", "--open-loop", "--thrust", "80", "--beta", "0.1", "--save-trajectory", "report"],
     ["--save-trajectory", "'report'", "directory"]),
    (["sweep", "--csv", "afile/s.csv"], ["--csv", "afile/s.csv", "is a file"]),
    (["sweep", "--plot", "afile/s.png"], ["--plot", "afile/s.png"]),
    (["montecarlo", "robust", "--samples", "8", "--store", "afile/s.sqlite"], ["--store", "afile/s.sqlite"]),
    (["montecarlo", "robust", "--samples", "8", "--store", "report"], ["--store", "'report'", "directory"]),
    (["montecarlo", "robust", "--samples", "8", "--store", "notdb.sqlite", "--resume"],
     ["notdb.sqlite", "not a readable SQLite store"]),
    (["montecarlo", "robust", "--samples", "8", "--store", "notdb.sqlite"], ["notdb.sqlite", "SQLite"]),
    (["montecarlo", "robust", "--samples", "8", "--seed", "4", "--store", "store.sqlite"],
     ["store.sqlite", "another campaign", "seed", "another --store"]),
    (["montecarlo", "robust", "--samples", "8", "--seed", "4", "--store", "store.sqlite", "--resume"],
     ["store.sqlite", "another campaign", "seed"]),
    (["montecarlo", "robust", "--samples", "16", "--seed", "3", "--controllers", "design", "--store", "store.sqlite"],
     ["store.sqlite", "samples (stored 8, now 16)", "--resume"]),
    (["montecarlo", "lqr", "--samples", "8", "--seed", "3", "--store", "store.sqlite"],
     ["store.sqlite", "another campaign", "design_sha256"]),
    (["montecarlo", "robust", "--samples", "8", "--store", "s.sqlite", "--export", "x.txt"], ["--export", "x.txt"]),
    (["montecarlo", "robust", "--samples", "8", "--store", "s.sqlite", "--export", "afile/x.csv"],
     ["--export", "afile/x.csv", "is a file"]),
    (["montecarlo", "robust", "--rerun", "3", "--plot", "afile/r.png"], ["--plot", "afile/r.png"]),
    (["montecarlo", "robust", "--rerun", "10000"], ["--rerun 10000", "10000 samples", "0..9999"]),
    (["montecarlo", "robust", "--rerun", "8", "--store", "store.sqlite"], ["--rerun 8", "8 samples", "0..7"]),
    (["montecarlo", "robust", "--rerun", "20", "--samples", "20"], ["--rerun 20", "20 samples"]),
    (["report", "--out", "afile", "--samples", "0", "--fast"], ["report folder", "'afile'", "not a folder"]),
    (["report", "--out", "afile/r", "--samples", "0", "--fast"], ["report folder", "afile/r", "is a file"]),
    (["report", "--out", "out.png", "--samples", "0", "--fast"], ["report folder", "out.png"]),
]


@pytest.mark.parametrize("argv,fragments", FILES, ids=lambda v: " ".join(v) if isinstance(v, list) else "")
def test_files_that_cannot_be_written_or_read(cli, argv, fragments):
    cli(argv, *fragments)


def test_the_error_names_the_users_path_not_the_temporary_file(tmp_path):
    """A write that fails inside the atomic write names the target, never ``.x.png.*.tmp``."""
    from segctrl.errors import FileAccessError
    from segctrl.io import atomic_path

    target = tmp_path / "x.png"
    with pytest.raises(FileAccessError) as info, atomic_path(target) as tmp:
        raise OSError(28, "No space left on device", str(tmp))
    assert str(target) in str(info.value) and ".tmp" not in str(info.value)
    assert list(tmp_path.iterdir()) == []


def test_check_writable_refuses_what_cannot_be_written(tmp_path):
    from segctrl.errors import FileAccessError
    from segctrl.io import check_writable

    (tmp_path / "f").write_text("x")
    for path, kw, frag in [(tmp_path / "f" / "x.png", {}, "is a file, not a folder"),
                           (tmp_path, {}, "directory"),
                           (tmp_path / "f", {"folder": True}, "not a folder"),
                           (tmp_path / "x.bmpx", {"suffixes": (".png",)}, "must end in .png")]:
        with pytest.raises(FileAccessError, match=frag):
            check_writable(path, "--out", **kw)
    check_writable(tmp_path / "new" / "deeper" / "x.png", suffixes=(".png",))  # creatable: fine
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f"]


# ----------------------------------------------------------------------------- MPC limits that cannot hold the rider
def _mpc_design(tmp_path: Path, thrust_max: float, inputs: str = "F_T") -> Path:
    text = (Path(__file__).parents[1] / "designs" / "mpc_linear.toml").read_text()
    text = text.replace("thrust_max = 400.0", f"thrust_max = {thrust_max!r}")
    text = text.replace('inputs = "F_T+beta"', f'inputs = "{inputs}"')
    text = text.replace("R = [6.25e-6, 8.163265306122449]", "R = [6.25e-6]" if inputs == "F_T" else "R = [1.0, 8.0]")
    path = tmp_path / f"mpc_{thrust_max:g}_{inputs.replace('+', '_')}.toml"
    path.write_text(text)
    return path


def _holding_thrust(theta: float) -> float:
    """Independent: the thrust whose pitch acceleration at rest at ``theta`` is zero, by root
    finding on the plant's right-hand side (scipy), not the closed form of the check."""
    import numpy as np
    from scipy.optimize import brentq

    from segctrl.params import TransporterParams
    from segctrl.plant import IdealPlant

    plant = IdealPlant(TransporterParams())
    return brentq(lambda f: plant.rhs(np.array([0.0, 0.0, theta, 0.0]), np.array([f, 0.0]))[3], 0.0, 5000.0,
                  xtol=1e-9)


def test_mpc_that_cannot_hold_the_rider_is_refused_at_design_time(cli, tmp_path):
    need = _holding_thrust(0.05)  # the balanced band of the recovery criterion
    line = cli(["design", _mpc_design(tmp_path, 1.0)], "limits.thrust_max = 1 N", "|theta| = 0.05 rad",
               "must be >=")
    stated = float(line.split("must be >= ")[1].split(" N")[0])
    assert stated == pytest.approx(need, abs=0.06)
    cli(["simulate", _mpc_design(tmp_path, math.floor(need) - 1.0)], "thrust_max", "must be >=")


def test_mpc_limits_that_hold_the_rider_are_accepted(capsys, tmp_path):
    need = _holding_thrust(0.05)
    assert main(["design", str(_mpc_design(tmp_path, math.ceil(need) + 1.0)), "--json"]) == 0
    assert main(["design", str(_mpc_design(tmp_path, 1.0, "F_T+beta")), "--json"]) == 0  # beta holds it
    capsys.readouterr()


def test_mpc_check_in_the_api():
    from segctrl.controllers.base import InputLimits
    from segctrl.controllers.mpc_settings import LinearMPCSettings, check_holds_rider
    from segctrl.errors import ControllerError
    from segctrl.params import TransporterParams

    p = TransporterParams()
    weak = LinearMPCSettings(inputs="F_T", R=[1e-4], limits=InputLimits(thrust_max=40.0, beta_max=0.35))
    with pytest.raises(ControllerError, match=r"limits.thrust_max = 40 N.*must be >= 43\.[0-9] N"):
        check_holds_rider(weak, p)
    tight = LinearMPCSettings(inputs="F_T", R=[1e-4], theta_max=0.02, limits=InputLimits(thrust_max=10.0))
    with pytest.raises(ControllerError, match=r"theta\| = 0.02 rad \(the soft bound theta_max\)"):
        check_holds_rider(tight, p)
    slip = LinearMPCSettings(inputs="F_T", R=[1e-4], slip_mu=0.01, limits=InputLimits(thrust_max=400.0, beta_max=0.35))
    with pytest.raises(ControllerError, match="slip_mu"):  # 0.01 (M + Mu) g = 8.5 N caps the 400 N
        check_holds_rider(slip, p)
    check_holds_rider(LinearMPCSettings(inputs="F_T", R=[1e-4], limits=InputLimits(thrust_max=44.0)), p)
    check_holds_rider(LinearMPCSettings(inputs="F_T", R=[1e-4], theta_max=1.5), p)  # a loose soft bound


# ----------------------------------------------------------------------------- the Python API
def _api_cases():
    from segctrl.errors import ParameterError
    from segctrl.limits import ResourceLimitError

    def scenario(**kw):
        from segctrl.simulate import Scenario

        return lambda: Scenario(**kw)

    def push(*a):
        from segctrl.simulate import Push

        return lambda: Push(*a)

    def open_loop(**kw):
        from segctrl.simulate.openloop import simulate_open_loop

        return lambda: simulate_open_loop(**{"thrust": 80.0, "beta": 0.1, **kw})

    def params(**kw):
        from segctrl.params import TransporterParams

        return lambda: TransporterParams(**kw)

    def closed(**kw):
        def run():
            from segctrl.controllers import LQR
            from segctrl.simulate import Scenario, simulate

            return simulate(LQR(), None, Scenario(t_end=kw.get("t_end", 1.0)), substep=kw.get("substep", 1e-3))
        return run

    def sweep(**kw):
        from segctrl.sweep import run_sweep

        return lambda: run_sweep(**kw)

    def limits(fn, *a, **kw):
        import segctrl.limits as lim

        return lambda: getattr(lim, fn)(*a, **kw)

    return [
        ("Scenario t_end 1e9", scenario(t_end=1e9), ParameterError, "t_end"),
        ("Scenario t_end 0", scenario(t_end=0.0), ParameterError, "t_end"),
        ("Scenario theta0 2", scenario(theta0=2.0), ParameterError, "theta0"),
        ("Scenario slope 1", scenario(slope=1.0), ParameterError, "slope"),
        ("Scenario noise_std str", scenario(noise_std="abc"), ParameterError, "noise_std"),
        ("Scenario noise_std -1", scenario(noise_std=[0, -1, 0, 0]), ParameterError, "noise_std"),
        ("Push force 1e308", push(1e308, 0.2, 1.0), ParameterError, "push force"),
        ("Push duration 1e308", push(100.0, 1e308, 1.0), ParameterError, "push duration"),
        ("Push time -1", push(100.0, 0.2, -1.0), ParameterError, "push time"),
        ("Push time inf", push(100.0, 0.2, math.inf), ParameterError, "push time"),
        ("open loop thrust 1e308", open_loop(thrust=1e308), ParameterError, "thrust"),
        ("open loop beta 10", open_loop(beta=10.0), ParameterError, "beta"),
        ("open loop theta0 2", open_loop(theta0=2.0), ParameterError, "theta0"),
        ("open loop t_end 1e9", open_loop(t_end=1e9), ResourceLimitError, "t_end"),
        ("params rider_mass 1e-300", params(rider_mass=1e-300), ParameterError, "rider_mass"),
        ("params gravity 1e308", params(gravity=1e308), ParameterError, "gravity"),
        ("closed loop t_end 1e9", closed(t_end=1e9), ParameterError, "t_end"),
        ("closed loop substep 1e-9", closed(substep=1e-9), ResourceLimitError, "substep"),
        ("sweep t_end 1e9", sweep(grid="thrust-beta", t_end=1e9), ResourceLimitError, "t_end"),
        ("BatchScenario n 1e12", lambda: __import__("segctrl.simulate", fromlist=["BatchScenario"])
         .BatchScenario(n=10**12), ResourceLimitError, "BatchScenario n = 1000000000000"),
        ("check_count", limits("check_count", "samples", 11, 10, "samples"), ResourceLimitError, "samples = 11"),
        ("check_run", limits("check_run", 3601.0, 1e-3), ResourceLimitError, "3600"),
        ("check_run nan", limits("check_run", math.nan, 1e-3), ParameterError, "finite"),
        ("check_campaign", limits("check_campaign", 10**7, 10.0, linear=2, param_columns=19, metric_columns=16),
         ResourceLimitError, "memory"),
        ("check_batch", limits("check_batch", "grid", "2000x2000", 4 * 10**6, 10.0, 1e-3), ResourceLimitError,
         "4,000,000 runs"),
    ]


@pytest.mark.parametrize("name,call,exc,fragment", _api_cases(), ids=lambda v: v if isinstance(v, str) else "")
def test_api_refuses_bad_input_with_the_documented_exception(name, call, exc, fragment):
    with pytest.raises(exc) as info:
        call()
    assert isinstance(info.value, SegctrlError) and fragment in str(info.value)


def test_run_campaign_refuses_a_huge_campaign_before_any_store(tmp_path):
    from segctrl.design import load_design
    from segctrl.limits import ResourceLimitError
    from segctrl.robustness.campaign import run_campaign

    store = tmp_path / "x.sqlite"
    with pytest.raises(ResourceLimitError, match="samples = 1000000000000"):
        run_campaign(load_design("robust"), samples=10**12, store=store)
    with pytest.raises(ResourceLimitError, match="memory"):
        run_campaign(load_design("robust"), samples=9 * 10**6, store=store)
    assert list(tmp_path.iterdir()) == []


def test_build_report_refuses_a_huge_report_before_any_folder(tmp_path):
    from segctrl.limits import ResourceLimitError
    from segctrl.report import ReportOptions, build_report

    with pytest.raises(ResourceLimitError, match="samples"):
        build_report(out_dir=tmp_path / "r", options=ReportOptions(samples=10**11))
    assert list(tmp_path.iterdir()) == []


def test_recovery_refuses_a_huge_grid():
    from segctrl.controllers import LQR
    from segctrl.limits import ResourceLimitError
    from segctrl.recovery import recovery_boundary

    with pytest.raises(ResourceLimitError, match="steps = 1000000000"):
        recovery_boundary(LQR(), steps=10**9)


def test_estimates_scale_with_the_request():
    """The estimate is the product of its factors (a check that fails on a constant estimate)."""
    from segctrl.limits import ENGINE_RATE, check_campaign, check_run

    one = check_run(10.0, 1e-3)
    assert one.steps == pytest.approx(10_000) and one.seconds == pytest.approx(10_000 / ENGINE_RATE)
    a = check_campaign(1000, 10.0, linear=2, param_columns=19, metric_columns=16)
    b = check_campaign(2000, 10.0, linear=2, param_columns=19, metric_columns=16)
    assert b.bytes == pytest.approx(2 * a.bytes) and b.seconds == pytest.approx(2 * a.seconds)
    assert a.bytes == pytest.approx(2 * 8 * (1000 * 19 + 2000 * 16))


# ----------------------------------------------------------------------------- warnings, re-runs
def test_push_after_the_end_of_the_run_warns(capsys):
    assert main(["simulate", "lqr", "--push", "100,0.2,50", "--t-end", "6", "--json"]) == 0
    cap = capsys.readouterr()
    lines = [ln for ln in cap.err.splitlines() if ln]
    assert len(lines) == 1 and lines[0].startswith("warning: push 100 N at t = 50 s starts after the run ends")
    assert lines[0] in json.loads(cap.out)["warnings"]


def test_a_push_within_the_run_does_not_warn(capsys):
    assert main(["simulate", "lqr", "--push", "100,0.2,0.5", "--t-end", "6.7", "--json"]) == 0
    cap = capsys.readouterr()
    assert cap.err == "" and json.loads(cap.out)["warnings"] == []


def test_a_tilt_beyond_the_controllers_bound_warns(capsys):
    assert main(["simulate", "lqr", "--theta0", "1.2", "--t-end", "2", "--json"]) == 0
    cap = capsys.readouterr()
    assert cap.err.startswith("warning: theta0 = 1.2 rad is beyond the tilt bound")
    assert any(w.startswith("warning: theta0") for w in json.loads(cap.out)["warnings"])


def test_speed_command_a_controller_cannot_follow_warns_in_json(capsys):
    assert main(["simulate", "lqr", "--speed-command", "1", "--t-end", "2", "--json"]) == 0
    cap = capsys.readouterr()
    assert cap.err.startswith("warning: ") and json.loads(cap.out)["warnings"]


def test_resume_of_a_missing_store_warns_and_starts_it(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["montecarlo", "robust", "--samples", "4", "--controllers", "design", "--store", "new.sqlite",
                 "--resume", "--json"]) == 0
    cap = capsys.readouterr()
    assert cap.err.startswith("warning: --resume: store 'new.sqlite' does not exist")
    assert json.loads(cap.out)["warnings"] == [cap.err.strip()]
    assert (tmp_path / "new.sqlite").is_file()


def test_an_identical_complete_campaign_returns_the_stored_result(home, capsys, monkeypatch):
    monkeypatch.chdir(home)
    before = (home / "store.sqlite").read_bytes()
    argv = ["montecarlo", "robust", "--samples", "8", "--seed", "3", "--controllers", "design",
            "--store", "store.sqlite", "--json"]
    assert main(argv) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["stored"] is True and out["ran"] == 0 and out["controllers"]["lqr"]["samples"] == 8
    assert (home / "store.sqlite").read_bytes() == before  # nothing recomputed, nothing rewritten
    assert main(argv[:-1]) == 0
    assert "the stored result: nothing recomputed" in capsys.readouterr().out


# ----------------------------------------------------------------------------- a killed report's partial folder
def test_a_killed_reports_partial_folder_is_cleaned_and_nothing_else(tmp_path):
    import os
    import subprocess
    import sys

    from segctrl.report.builder import OWNER_FILE, clean_stale_partials

    out = tmp_path / "rep"
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True,
                          text=True, check=True)
    stale = tmp_path / ".rep.partial-abcd1234"
    (stale / "figures").mkdir(parents=True)
    (stale / "figures" / "f.png").write_bytes(b"png")
    (stale / "montecarlo.sqlite").write_bytes(b"db")
    import socket

    (stale / OWNER_FILE).write_text(f"{dead.stdout.strip()} {socket.gethostname()}\n")
    alive = tmp_path / ".rep.partial-efgh5678"  # a build running now (this process)
    alive.mkdir()
    (alive / OWNER_FILE).write_text(f"{os.getpid()} {socket.gethostname()}\n")
    users = tmp_path / ".rep.partial-ijkl9012"  # same name pattern, but holds a user's file
    users.mkdir()
    (users / OWNER_FILE).write_text(f"{dead.stdout.strip()} {socket.gethostname()}\n")
    (users / "thesis.docx").write_bytes(b"mine")
    other = tmp_path / ".other.partial-abcd1234"  # another report's
    other.mkdir()
    plain = tmp_path / ".rep.partial-mnop3456"  # a file, not a folder
    plain.write_text("x")
    young = tmp_path / ".rep.partial-qrst7890"  # no owner file, recent: kept
    young.mkdir()
    assert clean_stale_partials(out) == [stale]
    assert not stale.exists() and alive.is_dir() and (users / "thesis.docx").exists() and other.is_dir()
    assert plain.is_file() and young.is_dir()
    old = time_shift = 7 * 3600
    os.utime(young, (os.path.getatime(young) - old, os.path.getmtime(young) - time_shift))
    assert clean_stale_partials(out) == [young]


@pytest.mark.parametrize("argv, fragment", [
    (["simulate", "lqr", "--set", "rider_mass=nan"], "rider_mass = nan kg: must be finite and in [0.1, 500] kg"),
    (["simulate", "lqr", "--set", "friction_static=nan"], "friction_static = nan: must be finite and in (0, 1.5]"),
    (["simulate", "lqr", "--scenario-set", "delay_steps=100000000"], "delay_steps = 100000000 samples: must be in "
                                                                      "[0, 1000]"),
])
def test_nan_names_the_range_and_delays_are_bounded(argv, fragment, capsys):
    from segctrl.cli import main

    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and fragment in err[0]


def test_delay_bound_holds_in_the_api():
    from segctrl.errors import ParameterError
    from segctrl.simulate import BatchScenario, Scenario

    assert Scenario(delay_steps=1000).delay_steps == 1000
    with pytest.raises(ParameterError, match="delay_steps = 1001"):
        Scenario(delay_steps=1001)
    with pytest.raises(ParameterError, match="delay_steps = 5000"):
        BatchScenario(n=2, delay_steps=[0, 5000])


def test_unreachable_tune_target_is_refused_before_simulating(monkeypatch, capsys):
    """1000 m needs |dF| far below 1e-14 N: refused from the sensitivity law, without a simulation."""
    import segctrl.simulate.openloop as openloop
    from segctrl.cli import main

    def no_simulation(*a, **k):
        raise AssertionError("simulated before refusing")

    monkeypatch.setattr(openloop, "simulate_open_loop", no_simulation)
    assert main(["tune-thrust", "--target-distance", "1000", "--beta", "0.1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "1000.0 m is beyond what double precision" in err[0] and "reaches about" in err[0]
