"""A campaign runs the design its workers rebuild from the design's text, so a design changed
in code without its text is refused rather than run as the text says."""

from __future__ import annotations

import dataclasses

import pytest

from segctrl.design import load_design, shipped_designs
from segctrl.errors import ParameterError
from segctrl.robustness import run_campaign


@pytest.mark.parametrize("name", sorted(shipped_designs()))
def test_a_design_read_from_its_file_equals_its_text(name: str) -> None:
    assert load_design(shipped_designs()[name]).text_differences() == []


def test_changed_parameters_are_refused_naming_the_transporter(tmp_path) -> None:
    design = load_design("designs/robust.toml").with_params(rider_mass=90.0)
    assert design.text_differences() == ["transporter"]
    with pytest.raises(ParameterError, match=r"design 'robust': transporter differ from the design's text"):
        run_campaign(design, samples=2, controllers=["design"], store=tmp_path / "s.sqlite")
    assert not (tmp_path / "s.sqlite").exists()


def test_a_replaced_section_is_refused_naming_it(tmp_path) -> None:
    design = load_design("designs/robust.toml")
    other = load_design("designs/lqr.toml")
    changed = dataclasses.replace(design, sections={**design.sections, "uncertainty": other.section("uncertainty")})
    assert changed.text_differences() == ["uncertainty"]
    with pytest.raises(ParameterError, match="uncertainty differ"):
        run_campaign(changed, samples=2, controllers=["design"], store=tmp_path / "s.sqlite")


def test_the_plant_option_writes_the_text_and_runs(tmp_path) -> None:
    design = load_design("designs/robust.toml")
    res = run_campaign(design, samples=2, controllers=["design"], store=tmp_path / "s.sqlite", plant="slip")
    assert res.samples == 2 and res.ran == 2
