"""``segctrl robust``: the worst case over the riders, through main() in this process.

The robust computations take seconds per parameter: the command runs once (``--json``, module
scope) on a design with one uncertain parameter (rider_mass), and its loop is a stand-in for
:func:`segctrl.robust.design_loop.design_loop` (the continuous LQR of the design's Bryson limits,
:mod:`segctrl.robust.transporter`), so that the command's own work -- box, checks, bounds, Monte
Carlo cross-check, output -- is what is tested here.
"""

from __future__ import annotations

import contextlib
import io
import json
import sys
import types
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pytest
from cli_support import run_main

from segctrl.cli import main
from segctrl.cli.robust import consistency_warnings, format_text
from segctrl.design import parse_design
from segctrl.robust import design_loop as real_design_loop

pytest.importorskip("clarabel")
control = pytest.importorskip("control")

DESIGN = """
name = "one_rider"
[transporter]
rider_mass = 51.5
[controller]
type = "lqr"
inputs = "F_T"
discrete = true
dt = 0.01
max_state = [1.0, 1.0, 0.1, 0.5]
max_input = [100.0]
[uncertainty]
rider_mass = { dist = "uniform", low = 41.5, high = 111.5 }
theta0 = { dist = "uniform", low = -0.1, high = 0.1 }
"""


@dataclass
class StandInLoop:
    closed: Any
    input_loops: dict[str, Any]
    dt: float | None
    delay_s: float
    estimator: str | None
    notes: list[str] = field(default_factory=list)


CALLS: list[dict[str, tuple[float, float]]] = []


def stand_in_design_loop(design: Any, box: Any, max_scale: float = 2.0) -> StandInLoop:
    from segctrl.linearization import upright_closed_form
    from segctrl.robust.transporter import input_loop, state_feedback_loop, upright_plant

    CALLS.append(dict(box))
    lin = upright_closed_form(design.params)
    k, _, _ = control.lqr(lin.A, lin.B[:, [0]], np.diag([1.0, 1.0, 100.0, 4.0]), np.diag([1e-4]))
    plant = upright_plant(box, design.params)
    return StandInLoop(state_feedback_loop(plant, k), {"F_T": input_loop(plant, k)}, None, 0.0, None,
                       ["stand-in loop: continuous LQR"])


@pytest.fixture(scope="module")
def stand_in():
    with pytest.MonkeyPatch.context() as mp:
        module = types.ModuleType("segctrl.robust.design_loop")
        module.design_loop = stand_in_design_loop
        mp.setitem(sys.modules, "segctrl.robust.design_loop", module)
        yield mp


@pytest.fixture
def no_work(monkeypatch):
    """A design_loop that fails at once: a check that lets the work start fails fast (exit 1)."""

    def refuse(design: Any, box: Any, **kwargs: Any) -> None:
        CALLS.append(dict(box))
        raise AssertionError("the loop was built: the expensive work started before the checks")

    module = types.ModuleType("segctrl.robust.design_loop")
    module.design_loop = refuse
    monkeypatch.setitem(sys.modules, "segctrl.robust.design_loop", module)
    CALLS.clear()
    return CALLS


@pytest.fixture(scope="module")
def design_file(tmp_path_factory) -> str:
    path = tmp_path_factory.mktemp("robust") / "one_rider.toml"
    path.write_text(DESIGN, encoding="utf-8")
    return str(path)


@pytest.fixture(scope="module")
def result(stand_in, design_file) -> dict[str, Any]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main(["robust", design_file, "--json", "--samples", "100", "--seed", "3"])
    assert rc == 0, err.getvalue()
    assert err.getvalue() == ""  # --json: nothing on stderr (no announcements, no warnings)
    return json.loads(out.getvalue())


@pytest.mark.slow
def test_json_contract(result: dict[str, Any]) -> None:
    assert {"parameters", "stability_margin", "disk_margin", "monte_carlo", "notes", "warnings", "seconds", "design",
            "dt", "delay_s", "estimator"} <= set(result)
    assert "disk_margins" not in result  # one driven input
    assert result["design"] == "one_rider"
    assert result["parameters"] == [{"name": "rider_mass", "nominal": 51.5, "low": 41.5, "high": 111.5}]
    assert {"lower", "upper", "critical_frequency_rad_s", "destabilizing"} <= set(result["stability_margin"])
    assert {"nominal", "worst_lower_bound", "worst", "worst_params", "frequency_rad_s"} <= set(result["disk_margin"])
    assert set(result["monte_carlo"]) >= {"samples", "min_disk_margin"}
    assert result["monte_carlo"]["samples"] == 100
    assert any("left to the Monte Carlo: theta0" in n for n in result["notes"])
    assert "stand-in loop: continuous LQR" in result["notes"]  # the loop's notes follow the box's
    assert result["warnings"] == []


@pytest.mark.slow
def test_bounds_are_consistent(result: dict[str, Any]) -> None:
    s, d, mc = result["stability_margin"], result["disk_margin"], result["monte_carlo"]
    assert 1 < s["lower"] <= s["upper"] < 1.5  # the LQR holds 41.5-111.5 kg and loses it near 238 kg
    plant = stand_in_design_loop(parse_design(DESIGN), {"rider_mass": (41.5, 111.5)}).closed
    assert np.max(np.linalg.eigvals(plant.sample(s["destabilizing"]).A).real) >= -1e-9  # really unstable
    assert 0 < d["worst_lower_bound"] <= d["worst"] <= d["nominal"]
    assert set(d["worst_params"]) == {"rider_mass"} and 41.5 <= d["worst_params"]["rider_mass"] <= 111.5
    # the worst case is never better than a sample, and the guarantee holds for every sample
    assert mc["min_disk_margin"] >= d["worst"] * (1 - 1e-6)
    assert mc["min_disk_margin"] < d["worst"] * 1.05  # and the samples come close to it (the heavy riders)
    assert 41.5 <= mc["worst_params"]["rider_mass"] <= 111.5


@pytest.mark.slow
def test_text_says_it_in_words(result: dict[str, Any], design_file, capsys, monkeypatch) -> None:
    import segctrl.cli.robust as cmd

    def cached(design: Any, **kwargs: Any) -> dict[str, Any]:
        kwargs["announce"]("a phase")  # text mode announces its phases on stderr
        return result

    monkeypatch.setattr(cmd, "robust_summary", cached)  # the text of the module's one run, not a second run
    r = run_main(capsys, "robust", design_file)
    assert r.returncode == 0, r.stderr
    assert r.stderr == "segctrl: a phase\n"
    s = result["stability_margin"]
    assert f"stable for every rider in the box (guaranteed up to {s['lower']:.3g}x the box" in r.stdout
    assert f"worst disk margin {result['disk_margin']['worst']:.3g} at rider_mass" in r.stdout
    assert "loop broken at F_T" in r.stdout
    assert f"guaranteed >= {result['disk_margin']['worst_lower_bound']:.3g}" in r.stdout
    assert "gap" in r.stdout
    assert f"Monte Carlo of the same box: 100 samples, smallest disk margin " \
           f"{result['monte_carlo']['min_disk_margin']:.3g}" in r.stdout


def _summary(lower: float, upper: float | None) -> dict[str, Any]:
    return {"design": "d", "dt": 0.01, "delay_s": 0.02, "estimator": "kalman",
            "parameters": [{"name": "rider_mass", "nominal": 51.5, "low": 41.5, "high": 111.5}],
            "stability_margin": {"lower": lower, "upper": upper, "critical_frequency_rad_s": 2.0,
                                 "destabilizing": None if upper is None else {"rider_mass": 105.0},
                                 "gap": None if upper is None else upper / lower - 1, "max_scale": 10.0},
            "disk_margin": {"input": "F_T", "nominal": 0.8, "worst_lower_bound": 0.3, "worst": 0.31,
                            "gap": 0.31 / 0.3 - 1, "worst_params": {"rider_mass": 111.5}, "frequency_rad_s": 3.0},
            "monte_carlo": {"samples": 100, "min_disk_margin": 0.32, "unstable": 0},
            "notes": [], "warnings": [], "seconds": 1.0}


def test_text_of_a_loop_not_certified() -> None:
    text = format_text(_summary(0.8, 1.3))
    assert "not guaranteed over the whole box: guaranteed up to 0.8x; destabilizing at 1.3x the box: " \
           "rider_mass 105 kg" in text
    assert "stable for every rider" not in text
    assert "NOT stable over the whole box" in format_text(_summary(0.5, 0.9))
    assert "no destabilizing point found up to 10x the box" in format_text(_summary(2.0, None))
    assert "dt 0.01 s, delay 0.02 s, estimator kalman" in text
    assert "worst disk margin 0.31 at rider_mass 111.5 kg (guaranteed >= 0.3, gap 3.3 %; nominal 0.8" in text


def test_text_of_two_driven_inputs() -> None:
    s = _summary(1.5, 2.0)
    beta = {**s["disk_margin"], "input": "beta", "worst": 0.6, "worst_lower_bound": None, "gap": None}
    s["disk_margins"] = {"F_T": s["disk_margin"], "beta": beta}
    s["monte_carlo"]["min_disk_margins"] = {"F_T": 0.32, "beta": 0.65}
    text = format_text(s)
    assert "worst disk margin at F_T 0.31" in text and "worst disk margin at beta 0.6" in text
    assert "(not certified; nominal" in text
    assert "smallest disk margin 0.32 at F_T, 0.65 at beta" in text


def test_a_sample_worse_than_the_worst_case_is_reported_as_a_bug() -> None:
    from types import SimpleNamespace as NS

    stab = NS(lower=1.2)
    disk = NS(worst=0.5, worst_lower_bound=0.45)
    mc = NS(minimum={"F_T": 0.49}, worst_params={"F_T": {"rider_mass": 99.0}}, unstable={"F_T": 0})
    (line,) = consistency_warnings(stab, {"F_T": disk}, mc)
    assert "below the worst case found" in line and "bug" in line and "rider_mass 99" in line
    mc = NS(minimum={"F_T": 0.4}, worst_params={"F_T": {"rider_mass": 99.0}}, unstable={"F_T": 2})
    lines = consistency_warnings(stab, {"F_T": disk}, mc)
    assert len(lines) == 3 and "guaranteed bound" in lines[1] and "unstable although" in lines[2]
    mc = NS(minimum={"F_T": 0.5}, worst_params={"F_T": {}}, unstable={"F_T": 0})
    assert consistency_warnings(stab, {"F_T": disk}, mc) == []


@pytest.mark.parametrize(("argv", "fragment"), [
    (["--samples", "99"], "argument --samples: samples = 99: must be >= 100"),
    (["--samples", "lots"], "argument --samples"),
    (["--seed", "-1"], "argument --seed: seed = -1: must be >= 0"),
    (["--seed", "1.5"], "argument --seed"),
    (["--max-scale", "0.5"], "argument --max-scale: max_scale = 0.5: must be in [1, 100]"),
    (["--box", "rider_mas=40:120"], "'rider_mas': the plant has no such parameter (did you mean 'rider_mass'?)"),
    (["--box", "rider_mass=120:40"], "box rider_mass: low = 120.0 > high = 40.0"),
    (["--box", "rider_mass=60:120"], "nominal 51.5 kg is not strictly inside"),
    (["--box", "rider_mass=60"], "--box 'rider_mass=60': allowed: NAME=LOW:HIGH"),
    (["--box", "rider_mass=4x:120"], "--box rider_mass low"),
])
def test_bad_options_are_one_line_before_any_work(no_work, design_file, capsys, argv, fragment) -> None:
    r = run_main(capsys, "robust", design_file, *argv)
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr.count("\n") == 1 and fragment in r.stderr, r.stderr
    assert CALLS == []  # the loop was never built


def test_bad_designs(no_work, capsys) -> None:
    r = run_main(capsys, "robust", "lqrr")
    assert r.returncode == 2 and "did you mean 'lqr'" in r.stderr and r.stderr.count("\n") == 1
    r = run_main(capsys, "robust", "mpc_linear")
    assert r.returncode == 2 and r.stderr.count("\n") == 1
    assert "controller 'mpc_linear' has no linear law" in r.stderr and "segctrl montecarlo" in r.stderr
    assert CALLS == []


def test_clarabel_missing_is_one_line(no_work, design_file, capsys, monkeypatch) -> None:
    monkeypatch.setitem(sys.modules, "clarabel", None)  # import clarabel raises ImportError
    r = run_main(capsys, "robust", design_file)
    assert r.returncode == 2 and r.stderr.count("\n") == 1
    assert "Clarabel" in r.stderr and "pip install 'segctrl[robust]'" in r.stderr
    assert CALLS == []


def test_the_real_loop_builder_refuses_what_it_cannot_build(design_file, capsys, monkeypatch) -> None:
    # segctrl.robust.design_loop itself (the stand-in lifted): its own check of the box, before any work
    monkeypatch.setitem(sys.modules, "segctrl.robust.design_loop", real_design_loop)
    r = run_main(capsys, "robust", design_file, "--box", "gravity=9.7:9.9")
    assert r.returncode == 2 and r.stderr.count("\n") == 1
    assert "uncertain parameter 'gravity'" in r.stderr
