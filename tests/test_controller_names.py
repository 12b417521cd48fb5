"""A controller name means one thing in every command: a shipped design's name is that design
(``pid_beta``: designs/pid_beta.toml at 86.07374 N), a bare controller type is ``type:KIND``."""

from __future__ import annotations

import pytest

from segctrl.controllers.registry import TYPE_PREFIX, resolve_controller_name
from segctrl.design import load_design
from segctrl.errors import DesignError, ParameterError
from segctrl.report.context import ReportOptions, report_controller_key
from segctrl.robustness.campaign import resolve_controllers


def test_a_shipped_design_name_is_that_design_in_montecarlo():
    shipped = load_design("pid_beta").section("controller")
    for own in (load_design(None), load_design("robust")):
        choice = resolve_controllers(own, ["pid_beta"])[0]
        assert (choice.label, choice.type) == ("pid_beta", "pid_beta")
        assert choice.settings == dict(shipped.settings) and choice.settings["thrust"] == 86.07374
        assert choice.build(own.params).thrust == 86.07374  # not the type's default 0 N


def test_a_bare_type_is_spelled_type_kind():
    choice = resolve_controllers(load_design(None), [f"{TYPE_PREFIX}pid_beta"])[0]
    assert (choice.label, choice.type, choice.settings, choice.source) == ("type:pid_beta", "pid_beta", {}, None)
    assert choice.build(load_design(None).params).thrust == 0.0
    with pytest.raises(DesignError, match="unknown controller type 'hinf'"):
        resolve_controller_name("type:hinf")


def test_a_type_name_without_a_design_of_that_name_is_refused_with_both_spellings():
    with pytest.raises(DesignError) as err:
        resolve_controller_name("lqi", load_design(None))
    assert "'type:lqi'" in str(err.value) and "'lqi_speed'" in str(err.value)


def test_design_and_a_file_path():
    robust = load_design("robust")
    own = resolve_controller_name("design", robust)
    assert (own.label, own.type, own.source) == ("lqr", "lqr", robust.source)
    path = resolve_controller_name(robust.source.replace("robust", "lqi_speed"))
    assert (path.label, path.type) == ("lqi_speed", "lqi")
    with pytest.raises(DesignError, match="no \\[controller\\] table"):
        resolve_controller_name("design", load_design(None))


def test_the_report_reads_names_the_same_way():
    assert report_controller_key("lqi_speed") == "lqi" == report_controller_key("lqi")
    assert report_controller_key("pid_beta") == "pid_beta"
    with pytest.raises(ParameterError, match="not bare controller types"):
        ReportOptions(controllers=("type:pid_beta",))
    with pytest.raises(ParameterError, match="hinf"):
        ReportOptions(controllers=("hinf",))


def test_rerun_lines_name_the_controller_as_it_was_named(tmp_path):
    from segctrl.robustness.campaign import run_campaign

    robust = load_design("robust")
    res = run_campaign(robust, samples=2, controllers=["design", "pid_beta", "type:open_loop"],
                       store=tmp_path / "n.sqlite")
    runs = {k: v["worst"][0]["rerun"].split("--controllers ")[1].split()[0] for k, v in res.controllers.items()}
    assert runs == {"lqr": "design", "pid_beta": "pid_beta", "type:open_loop": "type:open_loop"}
