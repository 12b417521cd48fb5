"""segctrl report: an unknown controller is bad input before any work; a failed section says why."""

from __future__ import annotations

import pytest

from segctrl.cli import main
from segctrl.errors import ParameterError
from segctrl.report import ReportOptions

QUICK = ["--samples", "0", "--fast", "--no-svg", "--no-animation", "--workers", "0"]


def test_unknown_controller_is_refused_before_any_work(tmp_path, capsys):
    out = tmp_path / "rep"
    assert main(["report", "--controllers", "hinf,lqr", "--out", str(out), *QUICK]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "controllers = 'hinf'" in err[0] and "lqr" in err[0]
    assert not out.exists()  # nothing was built


def test_report_options_refuse_an_unknown_name_with_the_valid_ones():
    with pytest.raises(ParameterError, match=r"controllers = 'lqrr' \(did you mean 'lqr'\?\): must be one of .*lqi"):
        ReportOptions(controllers=("lqrr",))


def test_a_failed_section_says_why_on_stderr(tmp_path, capsys, monkeypatch):
    from segctrl.report.sections import model

    def broken(ctx):
        raise RuntimeError("the model section broke")

    monkeypatch.setattr(model, "model_section", broken)
    assert main(["report", "--controllers", "open_loop", "--out", str(tmp_path / "rep"), *QUICK]) == 1
    err = capsys.readouterr().err
    assert "section model failed: RuntimeError: the model section broke" in err
