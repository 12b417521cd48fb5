"""A user's plant (``[plant] type = "module:Class"``) in the report, the MPCs and the estimators.

The report runs the design's plant (its equations in the recovery and Monte Carlo runs, the
controllers designed on its linearization; ``--plant`` overrides it), a section that belongs to
another plant says it does not apply, and a linear MPC and a Kalman filter designed from a
user-plant design use that plant's linearization (:func:`~segctrl.linearization.design_linear_model`).
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from segctrl.controllers.registry import controller_from_design
from segctrl.design import load_design
from segctrl.estimation.kalman import augmented_model
from segctrl.estimation.settings import loop_from_design
from segctrl.linearization import design_linear_model, upright_closed_form
from segctrl.report import ReportOptions, build_report
from segctrl.report.builder import SECTIONS

GALLERY = Path(__file__).resolve().parents[1] / "examples" / "user_plant"
#: A friction large enough to move the recovery boundaries (N s/m).
FRICTION = 200.0


@pytest.fixture
def heavy(tmp_path, monkeypatch):
    """The gallery's design with a heavy friction, beside its plant module; the working directory elsewhere."""
    folder = tmp_path / "user_plant"
    shutil.copytree(GALLERY, folder)
    path = folder / "heavy.toml"
    path.write_text((folder / "viscous.toml").read_text().replace("friction = 8.0", f"friction = {FRICTION}"))
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    monkeypatch.syspath_prepend(str(folder))  # the module, for the worker-free build's rebuilds too
    return path


def _report(tmp_path, design, keep, **options):
    sections = [s for s in SECTIONS if s[1].split(":")[1] in keep]
    opts = ReportOptions(samples=4, nonlinear_samples=2, fast=True, svg=False, animation=False, strict=True,
                         workers=0, **options)
    return build_report(designs=[design], out_dir=tmp_path / "report", options=opts, quiet=True,
                        sections=sections).summary["sections"]


def _boundaries(sections):
    out = sections["recovery"]["controllers"]["viscous"]
    return {k: out[k]["max_recovered"] for k in ("tilt", "push")}


def test_report_runs_the_users_plant_and_plant_overrides_it(heavy, tmp_path, monkeypatch):
    design = load_design(heavy)
    import viscous_plant  # the module the design names (on sys.path by the fixture)

    calls = []
    rhs = viscous_plant.ViscousPlant.rhs
    monkeypatch.setattr(viscous_plant.ViscousPlant, "rhs", lambda self, *a, **k: calls.append(1) or rhs(self, *a, **k))
    own = _report(tmp_path / "own", design, ("recovery_section",))
    ran = len(calls)
    ideal = _report(tmp_path / "ideal", design, ("recovery_section",), plant="ideal")
    assert ran > 1000 and len(calls) == ran  # its equations ran, and --plant ideal ran none of them
    a, b = _boundaries(own), _boundaries(ideal)
    # the friction damps the base and eats thrust: the LQR recovers from less on the user's plant
    assert a["tilt"] < b["tilt"] - 0.05 and a["push"] < b["push"]


def test_report_sections_of_the_users_plant(heavy, tmp_path):
    design = load_design(heavy)
    out = _report(tmp_path, design, ("linearization_section", "montecarlo_section", "slip_section"))
    assert out["slip"]["status"] == "unavailable" and "viscous_plant:ViscousPlant" in out["slip"]["not_available"]
    model = design_linear_model(design)
    shown = out["linearization"]["design_model"]
    assert np.allclose(shown["A"], model.A) and np.allclose(shown["B"], model.B)
    closed = upright_closed_form(design.params)
    assert np.allclose(model.A[:, 1], closed.A[:, 1] - FRICTION * closed.B[:, 0], atol=1e-6)
    mc = out["montecarlo"]
    assert mc["source"] == str(heavy) and mc["controllers"]["viscous"]["samples"] == 4


def test_linear_mpc_and_kalman_from_a_user_plant_design_use_its_linearization(heavy):
    text = heavy.read_text()
    lqr = text.split("[controller]", 1)[1].split("[uncertainty]", 1)[0]
    mpc_path = heavy.with_name("mpc.toml")
    mpc_path.write_text(text.replace(lqr, '\ntype = "mpc_linear"\nhorizon = 10\n\n')
                        + '\n[estimator]\ntype = "kalman"\n')
    design = load_design(mpc_path)
    model = design_linear_model(design)
    assert not np.allclose(model.A, upright_closed_form(design.params).A)  # the friction is in it
    mpc = controller_from_design(design)
    disc = model.discretize(mpc.dt)
    assert np.allclose(mpc.model_.A, disc.A, rtol=0.0, atol=1e-12)
    assert np.allclose(mpc.model_.B, disc.B[:, list(mpc.settings.input_index)], rtol=0.0, atol=1e-12)
    # the speed target holds r against the friction: F_T = c r
    assert mpc.model_.target_map[4, 0] == pytest.approx(FRICTION)
    loop = loop_from_design(design)
    Phi, Gam = augmented_model(model, loop.estimator.dt)
    assert np.allclose(loop.estimator.Phi_, Phi, rtol=0.0, atol=1e-12)
    assert np.allclose(loop.estimator.Gamma_, Gam, rtol=0.0, atol=1e-12)
    ideal_phi, _ = augmented_model(upright_closed_form(design.params), loop.estimator.dt)
    assert not np.allclose(loop.estimator.Phi_, ideal_phi)
