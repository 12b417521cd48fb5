"""The design studio's core (no web framework): editing a design, its views, save."""

from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from segctrl.cli import main
from segctrl.design import load_design, shipped_designs
from segctrl.studio.model import (
    RESPONSE_SCENARIOS,
    SaveError,
    StudioSession,
    compare,
    linear_views,
    quick_montecarlo,
    responses,
)
from segctrl.toml_text import dumps


def _cli_design(capsys, path) -> dict:
    assert main(["design", str(path), "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def _cli_error(capsys, path) -> str:
    assert main(["design", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("segctrl: error: ") and "\n" not in err
    return err.removeprefix("segctrl: error: ")


# ------------------------------------------------------------------ TOML text
@pytest.mark.parametrize("name", sorted(shipped_designs()))
def test_every_shipped_design_reads_back_the_same(name):
    raw = tomllib.loads(shipped_designs()[name].read_text(encoding="utf-8"))
    assert tomllib.loads(dumps(raw)) == raw


_keys = st.text(alphabet=st.characters(codec="utf-8", exclude_categories=("Cs", "Cc")), min_size=1, max_size=8)
_scalars = (st.floats(allow_nan=False) | st.integers(-2**63, 2**63 - 1) | st.booleans()
            | st.text(alphabet=st.characters(codec="utf-8", exclude_categories=("Cs",)), max_size=12))
_values = st.recursive(_scalars, lambda inner: st.lists(inner, max_size=4) | st.dictionaries(_keys, inner, max_size=3),
                       max_leaves=10)


@settings(max_examples=150, deadline=None)
@given(st.dictionaries(_keys, _values | st.dictionaries(_keys, _values, max_size=4), max_size=5))
def test_dumps_reads_back_every_document(doc):
    """Any document of TOML values reads back equal: floats bit-identical (shortest repr), inf,
    nested tables, inline tables in lists, keys that need quotes."""
    assert tomllib.loads(dumps(doc)) == doc


# ------------------------------------------------------------------ session
def test_starts_from_the_shipped_lqr_with_units_and_ranges():
    s = StudioSession()
    assert s.controller_type == "lqr" and s.design.name == "lqr"
    by = {x.name: x for x in s.settings()}
    assert by["controller.max_input"].value == "[100.0]"
    assert by["controller.limits.thrust_max"].value == "400.0" and "(N)" in by["controller.limits.thrust_max"].doc
    assert "in [0.1, 500] kg" in by["transporter.rider_mass"].doc
    assert "(m)" in by["transporter.com_height"].doc
    assert {"scenario.noise_std", "scenario.delay_steps"} <= set(by)


def test_a_changed_weight_gives_the_gains_poles_and_margins_of_segctrl_design(tmp_path, capsys):
    s = StudioSession("lqr", start_dir=tmp_path)
    before = linear_views(s.design, s.controller)["report"]
    assert s.set("controller.max_input", "[50.0]") is None
    views = linear_views(s.design, s.controller)
    saved = s.save("tuned.toml")
    assert saved == tmp_path / "tuned.toml"
    cli = _cli_design(capsys, saved)
    rep = json.loads(json.dumps(views["report"], default=float))
    assert cli["gains"] == rep["gains"]                       # bit-identical gains
    assert cli["closed_loop_poles"] == rep["closed_loop_poles"]
    assert cli["margins"] == rep["margins"]
    assert rep["gains"] != json.loads(json.dumps(before, default=float))["gains"]
    assert tomllib.loads(saved.read_text())["controller"]["max_input"] == [50.0]


def test_the_poles_and_margins_agree_with_python_control():
    """Independent check: dLQR with Bryson's weights on the ZOH model (python-control, scipy)."""
    import control
    from scipy.signal import cont2discrete

    from segctrl.linearization import upright_closed_form

    s = StudioSession("lqr")
    assert s.set_many({"controller.max_input": "[60.0]", "transporter.rider_mass": "80.0"}) is None
    views = linear_views(s.design, s.controller)
    lin = upright_closed_form(s.design.params)
    A, B = np.asarray(lin.A), np.asarray(lin.B)[:, :1]
    Ad, Bd, *_ = cont2discrete((A, B, np.eye(4), np.zeros((4, 1))), 0.01, method="zoh")
    Q = np.diag(1 / np.array([1.0, 1.0, 0.1, 0.5]) ** 2)
    K, _, _ = control.dlqr(Ad, Bd, Q, np.array([[1 / 60.0**2]]))
    expect = np.sort_complex(np.linalg.eigvals(Ad - Bd @ K))
    got = np.sort_complex(np.array(views["poles"]["z_re"]) + 1j * np.array(views["poles"]["z_im"]))
    np.testing.assert_allclose(got, expect, atol=1e-9)
    # python-control's margins on its own frequency response of the loop (a dense grid of 20001 points,
    # 0.06 % apart: the margins within 0.05; 200001 points took two CPU minutes for nothing more): its
    # polynomial method loses the crossover on some BLAS kernels (-22 deg instead of 58 deg with
    # OpenBLAS's Haswell kernels on an AVX-512 machine), the pointwise response does not
    loop = control.ss(Ad, Bd, K, 0, 0.01)
    wd = np.logspace(-3, math.log10(math.pi / 0.01) - 1e-9, 20001)
    gm, pm, *_ = control.stability_margins(control.frd(control.frequency_response(loop, wd).complex.ravel(), wd,
                                                       dt=0.01))
    m = views["report"]["margins"]
    assert m["phase_margin_deg"] == pytest.approx(pm, abs=0.05)
    assert m["gain_margin_lower_db"] == pytest.approx(20 * math.log10(gm), abs=0.05)
    # Bode data: python-control's frequency response of the same loop
    w = np.array(views["bode"]["F_T"]["omega"])[::50]
    resp = control.frequency_response(control.ss(Ad, Bd, K, 0, 0.01), w)
    want = 20 * np.log10(np.abs(np.asarray(resp.complex).reshape(-1)))
    np.testing.assert_allclose(np.array(views["bode"]["F_T"]["mag_db"])[::50], want, atol=1e-6)


def test_a_bad_value_gives_the_cli_message_and_keeps_the_previous_design(tmp_path, capsys):
    path = tmp_path / "mine.toml"
    path.write_text(shipped_designs()["lqr"].read_text())
    s = StudioSession(path, start_dir=tmp_path)
    assert s.set("controller.max_input", "[70.0]") is None
    gains = s.controller.K_.copy()
    text = s.toml()
    for name, value in (("controller.max_input", "[-5]"), ("transporter.rider_mass", "1e9"),
                        ("controller.inputs", "beta"), ("controller.limits.thrust_max", "0")):
        error = s.set(name, value)
        assert error is not None and "\n" not in error
        assert s.toml() == text and np.array_equal(s.controller.K_, gains)     # the previous design stays
        doc = tomllib.loads(text)
        *tables, key = name.split(".")
        t = doc
        for p in tables:
            t = t.setdefault(p, {})
        t[key] = tomllib.loads(f"v = {value}")["v"] if value != "beta" else value
        path.write_text(dumps(doc))
        assert error == _cli_error(capsys, path)                              # the CLI's message, verbatim
    assert "not a value" in s.set("controller.max_state", "[1, 2")
    assert "unknown key" in s.set("controller.bogus", "1")


def test_empty_text_restores_the_default_and_switching_type_keeps_the_transporter():
    s = StudioSession("lqr")
    assert s.set("transporter.rider_mass", "90") is None
    assert s.switch_type("pid_beta") is None
    assert s.controller_type == "pid_beta" and s.design.params.rider_mass == 90.0
    assert any(x.name == "controller.crossover" for x in s.settings())
    assert s.set("controller.crossover", "") is None and "crossover" not in s.doc["controller"]
    assert "no shipped design" in s.switch_type("nonsense")


def test_save_stays_inside_the_start_folder_unless_confirmed(tmp_path):
    inside = tmp_path / "start"
    inside.mkdir()
    s = StudioSession("lqr", start_dir=inside)
    with pytest.raises(SaveError, match="outside the folder"):
        s.save(tmp_path / "elsewhere.toml")
    with pytest.raises(SaveError, match="outside the folder"):
        s.save("../escape.toml")
    with pytest.raises(SaveError, match=r"\.toml"):
        s.save("x.txt")
    assert not (tmp_path / "elsewhere.toml").exists() and not (tmp_path / "escape.toml").exists()
    assert s.save(tmp_path / "elsewhere.toml", confirm=True).read_text() == s.toml()
    assert s.save("sub/d.toml") == inside / "sub" / "d.toml"


def test_responses_carry_the_engine_verdicts_and_limits():
    from segctrl.simulate.closedloop import simulate
    from segctrl.simulate.named_scenarios import named_scenarios as scenarios

    s = StudioSession("lqr")
    r = responses(s.design, s.controller)
    assert set(r["runs"]) == set(RESPONSE_SCENARIOS)
    assert r["limits"] == {"thrust_max": 400.0, "beta_max": 0.35}
    single = simulate(s.controller, s.design.params, scenarios()["tilt"])   # a single run, not the batch engine
    assert r["runs"]["tilt"]["verdict"] == single.verdict()
    assert r["runs"]["tilt"]["theta"][0] == pytest.approx(0.2)
    assert r["runs"]["tilt"]["verdict"]["ok"] is True
    # the LQR regulates position and ignores the ride's speed command: the verdict says which criterion failed
    assert r["runs"]["ride"]["verdict"]["failed"] == ["speed_tracking"]
    assert s.switch_type("lqi") is None
    ride = responses(s.design, s.controller)["runs"]["ride"]["verdict"]      # the LQI tracks the command
    assert "speed_tracking" not in ride["failed"] and ride["speed_tracking_rms"] < 0.5


def test_the_design_noise_and_delay_reach_the_responses():
    s = StudioSession("lqr")
    clean = responses(s.design, s.controller)["runs"]["tilt"]["theta"]
    assert s.set_many({"scenario.noise_std": "[0.0, 0.01, 0.002, 0.01]", "scenario.delay_steps": "2"}) is None
    noisy = responses(s.design, s.controller)["runs"]["tilt"]["theta"]
    assert noisy != clean


def test_quick_montecarlo_is_the_campaign_on_the_same_samples(tmp_path):
    from segctrl.robustness import run_campaign

    s = StudioSession("lqr")
    mc = quick_montecarlo(s.design, s.controller, samples=120, chunk=50)
    robust = load_design("robust")        # the same dLQR and uncertainty, as segctrl montecarlo runs it
    res = run_campaign(robust, samples=120, controllers=["design"], store=tmp_path / "mc.sqlite")
    (summary,) = res.controllers.values()
    assert mc["samples"] == 120 and mc["seed"] == robust.section("montecarlo").seed
    assert mc["ok_fraction"] == pytest.approx(summary["ok_fraction"], abs=0)
    assert mc["upright_fraction"] == pytest.approx(summary["upright_fraction"], abs=0)
    lo, hi = mc["ok_interval"]
    assert lo <= mc["ok_fraction"] <= hi
    # the same failure counts as the campaign's summary: every criterion of the verdict, and tipped
    assert {k: v for k, v in mc["failed"].items() if k != "tipped"} == summary["failed"]
    assert mc["failed"]["tipped"] == 120 - round(120 * summary["upright_fraction"])
    assert mc["settle_unjudged"] == summary["settle_unjudged"]


def test_compare_lists_both_designs():
    s = StudioSession("lqr")
    base = linear_views(s.baseline)
    assert s.set("controller.max_input", "[40.0]") is None
    rows = dict((k, (a, b)) for k, a, b in compare(linear_views(s.design, s.controller), base))
    a, b = rows["phase margin (deg)"]
    assert a != b and b == base["report"]["margins"]["phase_margin_deg"]


def test_an_mpc_reports_progress_run_by_run():
    s = StudioSession("mpc_linear")
    assert not s.is_linear
    seen = []
    r = responses(s.design, s.controller, progress=lambda done, total: seen.append((done, total)))
    assert seen == [(1, 3), (2, 3), (3, 3)]
    assert r["runs"]["tilt"]["verdict"]["upright"] is True
    views = linear_views(s.design, s.controller)
    assert views["bode"] == {} and views["report"]["linear"] is False


@pytest.mark.slow
def test_report_job_builds_the_report_in_a_child_process_with_progress(tmp_path, monkeypatch):
    """The Report button's job: ``segctrl report`` on the saved design, its progress read as it runs."""
    import os

    import segctrl
    from segctrl.studio.jobs import ReportJob

    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(Path(segctrl.__file__).resolve().parents[1]),
                                                      os.environ.get("PYTHONPATH", "")]))
    s = StudioSession("lqr", start_dir=tmp_path)
    assert s.set("controller.max_input", "[60.0]") is None
    design = s.save("reports/studio-lqr.toml")
    job = ReportJob(design, tmp_path / "reports" / "studio-lqr",
                    ["--samples", "4", "--nonlinear-samples", "2", "--fast", "--no-svg", "--no-animation"])
    assert job.running and job.returncode is None
    assert job.wait(600) == 0, "\n".join(job.lines)
    assert not job.running and job.status().startswith("report written to")
    assert any(line.startswith("[ 1/") for line in job.lines)         # the progress lines were read
    summary = json.loads((tmp_path / "reports" / "studio-lqr" / "summary.json").read_text())
    assert summary["designs"][0]["source"] == str(design)
    assert job.index.is_file()
