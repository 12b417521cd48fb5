"""build_report(controllers=[...]) with controller objects built in Python: the same sections,
Monte Carlo included, as the same controllers from their design files -- on the build's worker
processes too (the objects travel there as class + get_params)."""

from __future__ import annotations

import pytest

from segctrl.report import ReportOptions, build_report
from segctrl.report.builder import SECTIONS

KEEP = ("controller_sections", "montecarlo_section", "recommendation_section")


def _from_design_file(name: str):
    """The controller of designs/<file>.toml, built in Python for the report's transporter."""
    from segctrl.controllers.registry import controller_class
    from segctrl.design import default_design, load_design
    from segctrl.report.catalog import DESIGN_FILES, designs_dir

    spec = load_design(designs_dir() / DESIGN_FILES[name]).section("controller")
    return controller_class(spec.type)(default_design().params, **spec.settings)


def _build(tmp_path, controllers, workers: int) -> dict:
    sections = [s for s in SECTIONS if s[1].split(":")[1] in KEEP]
    opts = ReportOptions(samples=4, nonlinear_samples=2, fast=True, svg=False, animation=False, strict=True,
                         workers=workers)
    return build_report(out_dir=tmp_path, options=opts, quiet=True, sections=sections,
                        controllers=controllers).summary


WALL_CLOCK = ("timings_s", "elapsed_s", "solve_time_ms")


def _strip(obj):
    """Without wall-clock times, design-file names and the re-run command lines (they name the design
    file, or none for an object)."""
    if isinstance(obj, dict):
        return {k: _strip(v) for k, v in obj.items()
                if k not in (*WALL_CLOCK, "design", "source", "simulate", "rerun") and not k.endswith("_ms")}
    if isinstance(obj, list):
        return [_strip(v) for v in obj]
    return obj


@pytest.fixture(scope="module")
def reports(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("objects")
    names = _build(tmp / "names", ("open_loop", "lqr", "mpc_linear"), 2)
    objects = _build(tmp / "objects", ("open_loop", _from_design_file("lqr"), _from_design_file("mpc_linear")), 2)
    return names, objects


def test_objects_give_the_design_files_results(reports):
    names, objects = (r["sections"] for r in reports)
    for key in ("controller-lqr", "controller-mpc_linear", "montecarlo", "recommendation"):
        assert _strip(names[key]) == _strip(objects[key]), key
    assert set(objects["montecarlo"]["controllers"]) == {"open_loop", "lqr", "mpc_linear", "lqr+kalman",
                                                         "mpc_linear+kalman"}
    assert objects["montecarlo"]["controllers"]["mpc_linear"]["samples"] == 2


def test_options_summary_names_the_objects(reports):
    _, objects = reports
    assert objects["options"]["controllers"] == ["open_loop", {"label": "lqr", "class": "LQR"},
                                                 {"label": "mpc_linear", "class": "LinearMPC"}]


def test_bad_controller_entries_are_refused():
    from segctrl.controllers import LQR
    from segctrl.errors import ParameterError

    with pytest.raises(ParameterError, match="neither a controller name"):
        ReportOptions(controllers=("lqr", 3))
    with pytest.raises(ParameterError, match="must be a tuple"):
        ReportOptions(controllers="lqr")
    opts = ReportOptions(controllers=[LQR(), ("soft", LQR(max_input=[50.0]))])
    assert isinstance(opts.controllers, tuple)


def test_objects_on_the_workers_are_rebuilt_from_their_parameters():
    import pickle

    from segctrl.controllers import LQR
    from segctrl.report.catalog import ControllerEntry, rebuild_args, rebuild_controller

    obj = LQR(max_input=[50.0])
    args = rebuild_args(ControllerEntry("soft", "soft", None, obj, None, from_object=True))
    assert args is not None and args[2] == "soft"
    again = rebuild_controller(pickle.loads(pickle.dumps(args)))
    assert again is not obj and again.K_.tolist() == obj.K_.tolist()
