"""Open-loop output names the model it comes from and keeps the thrust's fifth decimal."""

from __future__ import annotations

import pytest

from segctrl.cli import main
from segctrl.report.document import thrust_text


@pytest.mark.parametrize(("model", "words", "side"), [("nonlinear", "nonlinear plant", "forward"),
                                                       ("linear", "linearized model", "backward")])
def test_simulate_open_loop_text_names_the_model_and_the_thrust(capsys, model, words, side):
    assert main(["simulate", "--open-loop", "--thrust", "86.07374", "--beta", "0.1", "--model", model]) == 0
    out = capsys.readouterr().out
    assert "F_T = 86.07374 N" in out and words in out and f"tipped {side}" in out


@pytest.mark.parametrize(("value", "text"), [(86.07374, "86.07374"), (86.07375, "86.07375"), (400.0, "400"),
                                             (86.1, "86.1"), (None, None)])
def test_thrust_text_keeps_five_decimals_without_trailing_zeros(value, text):
    assert thrust_text(value) == text
