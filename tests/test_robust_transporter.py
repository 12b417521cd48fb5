"""The transporter's uncertain upright model and its robust margins under a state-feedback gain."""

from __future__ import annotations

import numpy as np
import pytest

from segctrl.analysis.margins import loop_margins
from segctrl.errors import ParameterError
from segctrl.linearization import upright_closed_form
from segctrl.params import TransporterParams
from segctrl.robust import robstab, wcdiskmargin
from segctrl.robust.transporter import input_loop, state_feedback_loop, upright_plant

pytest.importorskip("clarabel")
control = pytest.importorskip("control")

PARAMS = TransporterParams()
MASS = (41.5, 111.5)   # designs/robust.toml's rider_mass (kg)
COM = (0.85, 1.15)     # m


@pytest.fixture(scope="module")
def gain() -> np.ndarray:
    # the continuous LQR on F_T with designs/lqr.toml's Bryson limits
    lin = upright_closed_form(PARAMS)
    q = np.diag(1 / np.array([1.0, 1.0, 0.1, 0.5]) ** 2)
    k, _, _ = control.lqr(lin.A, lin.B[:, [0]], q, np.diag([1 / 100.0**2]))
    return np.asarray(k)


def test_sampled_plant_is_the_closed_form() -> None:
    plant = upright_plant({"rider_mass": MASS, "com_height": COM, "wheel_radius": (0.122, 0.130)}, PARAMS)
    for mu, lg, r in ((51.5, 1.0, 0.127), (111.5, 0.85, 0.122), (45.0, 1.15, 0.13)):
        lin = upright_closed_form(PARAMS.replace(rider_mass=mu, com_height=lg, wheel_radius=r))
        s = plant.sample({"rider_mass": mu, "com_height": lg, "wheel_radius": r})
        np.testing.assert_allclose(s.A, lin.A, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(s.B, lin.B, rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("name", ["rider_mass", "com_height"])
def test_robust_stability_and_worst_disk_margin(gain: np.ndarray, name: str) -> None:
    box = {name: {"rider_mass": MASS, "com_height": COM}[name]}
    plant = upright_plant(box, PARAMS)
    res = robstab(state_feedback_loop(plant, gain), max_scale=20)
    assert res.upper is not None and 0 < res.lower <= res.upper
    assert res.gap < 0.3  # not vacuous
    s = plant.sample(res.destabilizing)
    assert np.max(np.linalg.eigvals(s.A - s.B[:, [0]] @ gain).real) >= 0  # really unstable
    wc = wcdiskmargin(input_loop(plant, gain))
    assert wc.worst_lower_bound <= wc.worst <= wc.nominal
    assert wc.worst_lower_bound >= 0.7 * wc.worst
    lo, hi = box[name]
    grid = [loop_margins(input_loop(plant, gain).sample({name: v})).disk_alpha for v in np.linspace(lo, hi, 9)]
    assert wc.worst <= min(grid) * (1 + 1e-9)


def test_two_parameter_worst_is_at_least_as_bad_as_a_dense_grid(gain: np.ndarray) -> None:
    loop = input_loop(upright_plant({"rider_mass": MASS, "com_height": COM}, PARAMS), gain)
    found = wcdiskmargin(loop, certify=False)  # the search side alone (the certificate: minutes)
    assert found.worst_lower_bound is None and found.gap is None
    grid = [loop_margins(loop.sample({"rider_mass": mu, "com_height": lg})).disk_alpha
            for mu in np.linspace(*MASS, 5) for lg in np.linspace(*COM, 5)]
    assert found.worst <= min(grid) * (1 + 1e-9)
    assert found.worst == pytest.approx(loop_margins(loop.sample(found.worst_params)).disk_alpha)


def test_bad_input(gain: np.ndarray) -> None:
    with pytest.raises(ParameterError, match=r"'rider_mas'.*no such parameter.*did you mean 'rider_mass'"):
        upright_plant({"rider_mas": MASS})
    with pytest.raises(ParameterError, match=r"uncertain rider_mass: low = 120.* > high = 60"):
        upright_plant({"rider_mass": (120, 60)})
    with pytest.raises(ParameterError, match=r"'rider_mass' nominal = 51.5.*\(60, 120\)"):
        upright_plant({"rider_mass": (60, 120)})
    with pytest.raises(ParameterError, match=r"gain K: shape \(1, 3\)"):
        state_feedback_loop(upright_plant({"rider_mass": MASS}), np.ones((1, 3)))
