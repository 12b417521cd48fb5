"""Report sections import segctrl plainly: a renamed segctrl function fails the report loudly,
while only an optional third-party package or a data gap (samples = 0) is "not available"."""

from __future__ import annotations

import json
import pathlib

import pytest

import segctrl
import segctrl.report.sections.controllers as controllers_section
from segctrl.report import ReportOptions, build_report
from segctrl.report.builder import SECTIONS

CONTROLLER_SECTIONS = [s for s in SECTIONS if s[1].endswith("controller_sections")]


def _build(tmp_path, strict):
    opts = ReportOptions(samples=0, controllers=("lqr",), fast=True, svg=False, strict=strict)
    res = build_report(out_dir=tmp_path / "r", options=opts, quiet=True, sections=CONTROLLER_SECTIONS)
    return res, json.loads((tmp_path / "r" / "summary.json").read_text())


def test_renamed_segctrl_function_fails_the_report(tmp_path, monkeypatch):
    monkeypatch.delattr(controllers_section, "closed_loop_poles")  # as if renamed where the section calls it
    with pytest.raises(NameError, match="closed_loop_poles"):
        _build(tmp_path, strict=True)
    _, summary = _build(tmp_path, strict=False)
    sec = summary["sections"]["controller-lqr"]
    assert sec["status"] == "failed"
    assert any("closed_loop_poles" in msg for msg in sec["failed"].values())
    assert not any("closed_loop_poles" in msg for msg in sec.get("not_available", {}).values())


def test_no_require_and_no_tracker_words_in_the_report_package():
    root = pathlib.Path(segctrl.__file__).parent / "report"
    for path in root.rglob("*.py"):
        text = path.read_text(encoding="utf-8")
        assert "require(" not in text, path
        assert "issue" not in text.lower(), path


def test_report_does_not_import_the_cli():
    root = pathlib.Path(segctrl.__file__).parent / "report"
    for path in root.rglob("*.py"):
        assert "segctrl.cli" not in path.read_text(encoding="utf-8"), path
