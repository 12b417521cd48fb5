"""``segctrl identify``: the example log, the identified design through other commands, bad input."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from segctrl.cli import main

REPO = Path(__file__).resolve().parents[1]
EXAMPLE = REPO / "examples" / "ride_log" / "lqg_ride.csv"


@pytest.fixture(scope="module")
def short_log(tmp_path_factory):
    """The first 8 s of the shipped example log, its columns renamed for --columns."""
    lines = EXAMPLE.read_text().splitlines()
    header = lines[0].replace("F_T", "motor_force")
    path = tmp_path_factory.mktemp("cli") / "short.csv"
    path.write_text("\n".join([header, *lines[1:801]]) + "\n")
    return path


@pytest.mark.slow
def test_identify_json_out_plot(short_log, tmp_path, capsys):
    out, plot = tmp_path / "identified.toml", tmp_path / "fit.png"
    code = main(["identify", str(short_log), "--design", "lqg", "--params", "rider_mass,com_height",
                 "--columns", "F_T=motor_force", "--bounds", "rider_mass=40:120", "--out", str(out),
                 "--plot", str(plot), "--json"])
    assert code == 0
    res = json.loads(capsys.readouterr().out)
    assert res["identifiable"]["rider_mass"] is True
    lo, hi = res["ci95"]["rider_mass"]
    assert lo <= 80.0 <= hi
    assert res["bounds"]["rider_mass"] == [40.0, 120.0]
    assert out.exists() and plot.stat().st_size > 0
    text = out.read_text()
    assert "rider_mass = " in text and "[sensors" in text
    # the identified design runs through the other commands
    assert main(["design", str(out), "--json"]) == 0
    capsys.readouterr()
    assert main(["simulate", str(out), "--t-end", "2", "--json"]) == 0


def test_text_output(short_log, capsys):
    assert main(["identify", str(short_log), "--design", "lqg", "--params", "com_height",
                 "--columns", "F_T=motor_force"]) == 0
    out = capsys.readouterr().out
    assert "com_height" in out and "95 %" in out and "gyro_bias" in out


def _one_line_error(argv, capsys, *parts):
    code = main(argv)
    err = capsys.readouterr().err.strip()
    assert code == 2, err
    assert len(err.splitlines()) == 1, err
    for p in parts:
        assert p in err, err


def test_bad_input(tmp_path, short_log, capsys):
    base = ["--design", "lqg", "--params", "rider_mass"]
    _one_line_error(["identify", str(tmp_path / "none.csv"), *base], capsys, "none.csv", "no such file")
    junk = tmp_path / "junk.csv"
    junk.write_bytes(b"\x89PNG\r\n\x1a\n\x00\xff\xfe")
    _one_line_error(["identify", str(junk), *base], capsys, "junk.csv")
    text = tmp_path / "text.csv"
    text.write_text("hello world\n")
    _one_line_error(["identify", str(text), *base], capsys, "not a CSV log")
    _one_line_error(["identify", str(short_log), *base], capsys, "no input column 'F_T'")
    ok = ["--columns", "F_T=motor_force"]
    _one_line_error(["identify", str(short_log), "--design", "lqg", "--params", "rider_mas", *ok], capsys,
                    "rider_mas")
    _one_line_error(["identify", str(short_log), *base, *ok, "--bounds", "rider_mass=9"], capsys, "LOW:HIGH")
    _one_line_error(["identify", str(short_log), *base, *ok, "--bounds", "com_height=0.5:1"], capsys,
                    "not one of the parameters fitted")
    _one_line_error(["identify", str(short_log), *base, "--columns", "F_T=nothing"], capsys, "no column 'nothing'")
    _one_line_error(["identify", str(short_log), "--params", "rider_mass", *ok], capsys,
                    "do not match a design without [sensors]")
    nan = tmp_path / "nan.csv"
    lines = short_log.read_text().splitlines()
    cells = lines[5].split(",")
    cells[0] = "nan"
    nan.write_text("\n".join([lines[0], *lines[1:5], ",".join(cells), *lines[6:]]) + "\n")
    _one_line_error(["identify", str(nan), *base, *ok], capsys, "row 5, column 't'")
    before = short_log.read_bytes()
    _one_line_error(["identify", str(short_log), *base, *ok, "--out", str(tmp_path / "dir" / "x" / "..")], capsys)
    assert short_log.read_bytes() == before  # nothing in the log is changed
