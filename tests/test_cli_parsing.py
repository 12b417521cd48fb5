"""Command-line parsing: values that start with a minus sign, and help that says what is required."""

from __future__ import annotations

import json

import pytest
from hypothesis import given
from hypothesis import strategies as st

from segctrl.cli import attach_negative_values, main


def test_negative_range_of_the_sweep_is_accepted(capsys):
    # the sweep's documented default lean range starts below zero
    assert main(["sweep", "--beta", "-0.05:0.2:3", "--thrust", "80:90:2", "--t-end", "1", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["y"]["values"] == pytest.approx([-0.05, 0.075, 0.2])


def test_negative_list_and_plain_negative_number(capsys):
    assert main(["simulate", "--open-loop", "--thrust", "86.07374", "--beta", "-0.1", "--t-end", "1",
                 "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["beta"] == -0.1


@given(st.lists(st.sampled_from(["--beta", "--json", "-0.1", "-.5:1:3", "x.toml", "--t-end", "3", "--",
                                 "-v", "--set", "rider_mass=80"]), max_size=8))
def test_only_a_minus_digit_token_after_a_long_option_is_attached(argv):
    out = attach_negative_values(argv)
    # nothing is lost or reordered: joining the attached pairs gives the input back
    assert [piece for tok in out for piece in (tok.split("=", 1) if tok.startswith("--") and "=-" in tok
                                               else [tok])] == argv
    for tok in out:
        if "=-" in tok and tok.startswith("--"):
            opt, val = tok.split("=", 1)
            assert opt != "--" and val[1] in "0123456789."


def test_help_says_a_required_design_is_required(capsys):
    with pytest.raises(SystemExit):
        main(["design", "--help"])
    text = capsys.readouterr().out
    assert "(required)" in text and "if omitted" not in text
