"""``segctrl report`` through its entry point: files, --json, bad input."""

from __future__ import annotations

import json
import subprocess
import sys

from segctrl.cli import main


def test_report_cli_json_and_files(tmp_path, capsys, monkeypatch):
    import segctrl.report.builder as builder

    quick = [s for s in builder.SECTIONS if s[1].endswith((":model_section", ":conclusion_section"))]
    monkeypatch.setattr(builder, "SECTIONS", quick)
    out = tmp_path / "rep"
    assert main(["report", "--out", str(out), "--samples", "0", "--json", "--no-svg"]) == 0
    captured = capsys.readouterr()
    summary = json.loads(captured.out)
    assert summary["report"] == "default" and summary["options"]["samples"] == 0
    assert captured.err == ""  # --json: no progress display
    assert (out / "index.html").is_file()
    assert json.loads((out / "summary.json").read_text())["sections"].keys() == summary["sections"].keys()


def test_report_default_folder_and_progress(tmp_path, monkeypatch, capsys):
    import segctrl.report.builder as builder

    monkeypatch.setattr(builder, "SECTIONS", [s for s in builder.SECTIONS if s[1].endswith(":model_section")])
    monkeypatch.chdir(tmp_path)
    assert main(["report", "--samples", "0"]) == 0
    err = capsys.readouterr().err
    assert "[ 1/1] The model and its parameters" in err and "reports/default/index.html" in err
    assert (tmp_path / "reports" / "default" / "index.html").is_file()


def test_report_bad_input_one_line_exit_2(tmp_path):
    for args, needle in ((["--samples", "-3"], "--samples"), (["--samples", "many"], "--samples"),
                         ([str(tmp_path / "missing.toml")], "does not exist"),
                         (["--plant", "ice"], "--plant"), (["--workers", "-1"], "--workers"),
                         (["--nonlinear-samples", "x"], "--nonlinear-samples")):
        r = subprocess.run([sys.executable, "-m", "segctrl", "report", "--out", str(tmp_path / "x"), *args],
                           capture_output=True, text=True, timeout=120)
        assert r.returncode == 2, (args, r.stderr)
        assert needle in r.stderr and len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr


def test_readme_shows_a_report_figure_that_exists():
    """The README's report figure is committed under docs/ (reports/ is git-ignored) and is a PNG."""
    import re
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    images = re.findall(r"!\[[^\]]*\]\((docs/[^)]+\.png)\)", (root / "README.md").read_text(encoding="utf-8"))
    assert images, "README shows no figure from docs/"
    for rel in images:
        data = (root / rel).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) < 400_000


def test_run_script_runs_the_report():
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "scripts" / "run.sh").read_text()
    assert "pip install" in text and text.strip().splitlines()[-1].startswith("segctrl report")
