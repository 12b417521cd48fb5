"""A user's plant class from ``[plant] type = "module:Class"``: design, simulate and montecarlo run on it."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from segctrl.cli import main
from segctrl.design import load_design, parse_design
from segctrl.errors import DesignError, ParameterError
from segctrl.linearization import design_model, linearize, numeric_jacobians, upright_closed_form
from segctrl.params import TransporterParams
from segctrl.plant import IdealPlant, SlipPlant
from segctrl.plant.registry import PLANTS, make_plant, plant_class, plant_from_design, plant_spec
from segctrl.simulate.closedloop import BatchScenario, Scenario, simulate, simulate_batch

GALLERY = Path(__file__).resolve().parents[1] / "examples" / "user_plant"


@pytest.fixture
def gallery(tmp_path, monkeypatch):
    """The gallery's design and plant module copied to a fresh folder, the working directory elsewhere."""
    folder = tmp_path / "user_plant"
    shutil.copytree(GALLERY, folder)
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)  # the module is found beside the design, not in the working directory
    return folder / "viscous.toml"


def _json(capsys, *args):
    assert main(list(args)) == 0
    return json.loads(capsys.readouterr().out)


def test_design_linearizes_the_users_equations(gallery, capsys):
    out = _json(capsys, "design", str(gallery), "--json")
    K = np.asarray(out["gains"]["K"], dtype=float).ravel()
    ideal = gallery.with_name("ideal.toml")
    ideal.write_text("[controller]" + gallery.read_text().split("[controller]", 1)[1])  # no [plant]: ideal
    K0 = np.asarray(_json(capsys, "design", str(ideal), "--json")["gains"]["K"], dtype=float).ravel()
    # the friction damps the base: the speed gain changes, the others barely
    assert abs(K[1] - K0[1]) > 1.0 and np.allclose(K[[0, 2, 3]], K0[[0, 2, 3]], rtol=0.01)
    model = design_model(load_design(str(gallery)))
    c = 8.0
    closed = upright_closed_form(TransporterParams())
    # the friction force -c x_dot enters where F_T does: column x_dot of A gains -c B[:, F_T]
    assert np.allclose(model.A[:, 1], closed.A[:, 1] - c * closed.B[:, 0], atol=1e-8)
    assert np.allclose(model.B, closed.B, atol=1e-8)


def test_simulate_runs_the_users_rhs(gallery, capsys):
    runs = {}
    for friction in ("0", "150"):
        runs[friction] = _json(capsys, "simulate", str(gallery), "--t-end", "2", "--theta0", "0.1",
                               "--plant-set", f"friction={friction}", "--json")
    assert runs["0"]["ok"] and runs["150"]["ok"]
    assert abs(runs["0"]["final_x"] - runs["150"]["final_x"]) > 1e-3  # its friction is what ran
    d = load_design(str(gallery))
    ctrl_plant = plant_from_design(d)
    assert type(ctrl_plant).__name__ == "ViscousPlant" and ctrl_plant.viscous.friction == 8.0


def test_montecarlo_runs_on_the_users_plant(gallery, tmp_path, capsys):
    a = _json(capsys, "montecarlo", str(gallery), "--samples", "4", "--store", str(tmp_path / "a.sqlite"), "--json")
    heavy = gallery.with_name("heavy.toml")
    heavy.write_text(gallery.read_text().replace("friction = 8.0", "friction = 200.0"))
    b = _json(capsys, "montecarlo", str(heavy), "--samples", "4", "--store", str(tmp_path / "b.sqlite"), "--json")
    sa, sb = a["controllers"]["lqr"], b["controllers"]["lqr"]
    assert json.dumps(sa, sort_keys=True, default=str) != json.dumps(sb, sort_keys=True, default=str)


def test_plant_parameters_are_validated_like_every_table(gallery):
    text = gallery.read_text()
    cases = [("friction = 8.0", "friction = -1.0", ["friction", "-1", "[0, 200]"]),
             ("friction = 8.0", 'friction = "a lot"', ["friction", "a lot"]),
             ("friction = 8.0", "fricton = 8.0", ["fricton", "did you mean 'friction'"]),
             ('"viscous_plant:ViscousPlant"', '"viscous_plant:Nope"', ["type", "Nope"]),
             ('"viscous_plant:ViscousPlant"', '"no_such_module_here:Plant"', ["type", "no_such_module_here"]),
             ('"viscous_plant:ViscousPlant"', '"viscus"', ["type", "viscus", "ideal, slip"])]
    for old, new, words in cases:
        bad = gallery.with_name("bad.toml")
        bad.write_text(text.replace(old, new))
        with pytest.raises(DesignError) as err:
            load_design(str(bad))
        for word in words:
            assert word in str(err.value), (word, str(err.value))


def test_a_class_from_the_working_directory(tmp_path, monkeypatch):
    (tmp_path / "cwd_plant.py").write_text(
        "from segctrl.plant import IdealPlant\n\nclass Heavy(IdealPlant):\n    name = 'heavy'\n")
    monkeypatch.chdir(tmp_path)
    d = parse_design('[plant]\ntype = "cwd_plant:Heavy"\nslope = 0.02\n')
    plant = plant_from_design(d)
    assert type(plant).__name__ == "Heavy" and plant.slope == 0.02
    assert plant.kernel_form(0.0) is not None  # no equations of its own: the ideal plant's fast form


def test_shipped_plants_go_through_the_same_path():
    assert PLANTS["ideal"] is IdealPlant and PLANTS["slip"] is SlipPlant
    by_name = parse_design('[plant]\ntype = "slip"\nfriction_kinetic = 0.05\nfriction_static = 0.0625\n')
    by_path = parse_design('[plant]\ntype = "segctrl.plant.slip:SlipPlant"\nfriction_kinetic = 0.05\n'
                           'friction_static = 0.0625\n')
    assert plant_spec(by_name).params == plant_spec(by_path).params
    assert plant_class("segctrl.plant.slip:SlipPlant") is SlipPlant
    assert isinstance(make_plant("segctrl.plant.ideal:IdealPlant"), IdealPlant)
    with pytest.raises(ParameterError, match="friction_kinetic"):
        make_plant("slip", None, {"friction_kinetic": 3.0})


# ------------------------------------------------------------------ linearization by differences
@pytest.mark.parametrize("slope", [0.0, 0.05])
def test_numeric_linearization_matches_the_closed_form_and_casadi(slope):
    p = TransporterParams(rider_mass=70.0)
    plant = IdealPlant(p, slope=slope)
    A, B = numeric_jacobians(plant.rhs, np.zeros(4), np.zeros(2))
    exact = linearize(plant=plant)  # casadi
    assert np.allclose(A, exact.A, rtol=1e-6, atol=1e-6) and np.allclose(B, exact.B, rtol=1e-6, atol=1e-6)
    if slope == 0.0:
        closed = upright_closed_form(p)
        assert np.max(np.abs(A - closed.A)) < 1e-6 * np.max(np.abs(closed.A))
        assert np.max(np.abs(B - closed.B)) < 1e-6 * np.max(np.abs(closed.B))
    s0, u0 = np.array([0.3, 1.0, 0.05, -0.2]), np.array([40.0, 0.02])  # off the upright point too
    A, B = numeric_jacobians(plant.rhs, s0, u0)
    exact = linearize(plant=plant, state=s0, inputs=u0)
    assert np.allclose(A, exact.A, rtol=1e-6, atol=1e-6) and np.allclose(B, exact.B, rtol=1e-6, atol=1e-6)


# ------------------------------------------------------------------ a subclass of a plant with a fast form
class Drifting(IdealPlant):
    """The ideal plant plus a constant forward acceleration of 1 m/s^2 on the base: its own equations."""

    name = "drifting"

    def rhs(self, s, u, push=0.0):
        out = super().rhs(s, u, push)
        out[..., 1] += 1.0
        return out


def test_a_subclass_with_its_own_rhs_runs_its_own_equations():
    from segctrl.controllers import LQR

    plant = Drifting()
    assert plant.kernel_form(0.0) is None and plant.casadi_rhs() is None and plant.design_params() is None
    ctrl = LQR(TransporterParams(), inputs="F_T", max_state=[1.0, 1.0, 0.1, 0.5], max_input=[100.0])
    sc = Scenario(t_end=1.0)
    ideal = simulate(ctrl, None, sc).metrics
    own = simulate(ctrl, None, sc, plant=plant).metrics
    assert ideal["final_x"] == pytest.approx(0.0, abs=1e-9) and abs(own["final_x"]) > 0.05
    batch = simulate_batch(ctrl, TransporterParams(), BatchScenario.from_scenario(sc, 2),
                           plant_factory=lambda p, slope: Drifting(p))
    assert np.allclose(batch.metrics["final_x"], own["final_x"])


def test_montecarlo_designs_a_linear_mpc_on_the_users_plant(gallery, tmp_path, capsys):
    """The campaign designs its controllers as `segctrl design` does: an MPC on the user plant's
    linearization (its speed target holds the friction), and every run balances."""
    mpc = gallery.with_name("mpc.toml")
    text = gallery.read_text().replace('type = "lqr"\ninputs = "F_T"\n', 'type = "mpc_linear"\n')
    mpc.write_text("\n".join(line for line in text.splitlines() if not line.startswith("max_")) + "\n")
    out = _json(capsys, "montecarlo", str(mpc), "--samples", "2", "--store", str(tmp_path / "m.sqlite"), "--json")
    (summary,) = out["controllers"].values()
    assert summary["ok_fraction"] == 1.0
