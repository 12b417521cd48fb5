"""The sampled uncertain loop: the series and its remainder bound, a design's loop against the
independent builders, the remainder absorbed by the certificate, and the bad input."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from segctrl.analysis.loops import input_loop
from segctrl.design import load_design
from segctrl.errors import ParameterError
from segctrl.linearization import upright_closed_form
from segctrl.robust import robstab, ureal, uss
from segctrl.robust.design_loop import design_loop
from segctrl.robust.sampled import exact_zoh, lft_norm_bound, zoh_series
from segctrl.robust.system import UncertainSystem
from segctrl.robust.transporter import upright_plant
from segctrl.robust.uncertain import deltas_of
from segctrl.simulate.loop import loop_spectral_radius

pytest.importorskip("clarabel")

BOX = {"rider_mass": (41.5, 111.5)}


@pytest.fixture(scope="module")
def plant() -> UncertainSystem:
    return upright_plant(BOX)


@pytest.fixture(scope="module")
def lqr_loop():  # type: ignore[no-untyped-def]
    return design_loop(load_design("lqr"), BOX)


@pytest.fixture(scope="module")
def lqg_loop():  # type: ignore[no-untyped-def]
    return design_loop(load_design("lqg"), BOX)


def test_norm_bound_holds_and_is_tight(plant: UncertainSystem) -> None:
    a = plant.lft[:4, :4].reduced()
    bound = lft_norm_bound(a, 1.0)
    sampled = max(np.linalg.norm(a.evaluate({"rider_mass": d}), 2) for d in np.linspace(-1, 1, 41))
    assert sampled <= bound <= 1.1 * sampled


@pytest.mark.parametrize("order", [2, 3, None])
def test_series_remainder_is_bounded(plant: UncertainSystem, order: int | None) -> None:
    a_l, b_l = plant.lft[:4, :4], plant.lft[:4, 4:]
    sp = zoh_series(a_l, b_l, 0.01, 1.0, order=order)
    assert sp is not None
    worst_phi, worst_gamma = 0.0, np.zeros(2)
    for d in np.linspace(-1, 1, 9):
        values = {"rider_mass": plant.parameters["rider_mass"].value(d)}
        a, b, _, _ = plant.matrices(values)
        phi, gam = exact_zoh(a, b, 0.01)
        dl = deltas_of(plant.parameters, values)
        worst_phi = max(worst_phi, np.linalg.norm(sp.phi.evaluate(dl) - phi, 2))
        worst_gamma = np.maximum(worst_gamma, np.linalg.norm(sp.gamma.evaluate(dl) - gam, axis=0))
    assert worst_phi <= sp.eps_phi and np.all(worst_gamma <= np.array(sp.eps_gamma))
    if order == 2:  # the bound is not vacuous: the low-order series' true error is within 100x of it
        assert sp.eps_phi <= 100 * worst_phi
    if order is None:
        assert sp.eps_phi <= 1e-9


@pytest.mark.parametrize("mass", [41.5, 75.0, 111.5])
def test_state_feedback_loop_matches_the_independent_builder(lqr_loop, mass: float) -> None:  # type: ignore[no-untyped-def]
    ctrl_form = load_design("lqr")
    from segctrl.controllers.registry import controller_from_design

    form = controller_from_design(ctrl_form).linear_form()
    params = replace(ctrl_form.params, rider_mass=mass)
    values = {"rider_mass": mass}
    a_exact = lqr_loop.closed.matrices(values)[0]
    # segctrl.simulate.loop's own loop (form_blocks): the same spectral radius
    assert np.max(np.abs(np.linalg.eigvals(a_exact))) == pytest.approx(loop_spectral_radius(form, params), abs=1e-12)
    # the LFT (the series) agrees with the exact loop within its remainder bound
    a_lft = lqr_loop.closed.lft.evaluate(deltas_of(lqr_loop.closed.parameters, values))
    assert np.linalg.norm(a_lft - a_exact, 2) <= lqr_loop.closed.remainder[0]
    # the loop broken at F_T: the frequency response of segctrl.analysis.loops.input_loop
    import control

    ref = input_loop(upright_closed_form(params), form, "F_T")
    mine = lqr_loop.input_loops["F_T"].sample(values)
    w = np.array([0.1, 1.0, 10.0, 100.0])
    np.testing.assert_allclose(control.frequency_response(mine, w).complex.ravel(),
                               control.frequency_response(ref, w).complex.ravel(), rtol=1e-9, atol=1e-12)


def test_loop_on_the_sensors_matches_the_engine(lqg_loop) -> None:  # type: ignore[no-untyped-def]
    from segctrl.estimation.settings import loop_from_design

    design = load_design("lqg")
    loop = loop_from_design(design)
    form = loop.local_linear_form()
    assert lqg_loop.estimator is not None
    for mass in (41.5, 111.5):
        a = lqg_loop.closed.matrices({"rider_mass": mass})[0]
        radius = loop_spectral_radius(form, replace(design.params, rider_mass=mass), 0, loop.sensors())
        assert np.max(np.abs(np.linalg.eigvals(a))) == pytest.approx(radius, abs=1e-12)
        a_lft = lqg_loop.closed.lft.evaluate(deltas_of(lqg_loop.closed.parameters, {"rider_mass": mass}))
        assert np.linalg.norm(a_lft - a, 2) <= lqg_loop.closed.remainder[0]


def test_the_remainder_is_absorbed_by_the_certificate() -> None:
    # x+ = a x, a in 0.5 +- 0.1: stable up to a = 1 (5x the box); with any extra |e| <= 0.1 on the
    # state matrix only up to a = 0.9 (4x): the guarantee must not claim more
    a = ureal("a", 0.5, 0.4, 0.6)
    exact = uss([[a]], dt=0.1)
    assert robstab(exact).lower > 4.5
    loose = UncertainSystem.from_lft(exact.lft, 1, 0, 0, 0.1, exact.parameters, remainder=(0.1, 0.0))
    lower = robstab(loose).lower
    assert 2.5 < lower <= 4.0


def test_bad_input_is_refused() -> None:
    with pytest.raises(ParameterError, match="montecarlo"):
        design_loop(load_design("mpc_linear"), BOX)
    with pytest.raises(ParameterError, match="gravity"):
        design_loop(load_design("lqr"), {"gravity": (9.7, 9.9)})
    with pytest.raises(ParameterError, match="empty"):
        design_loop(load_design("lqr"), {})
    with pytest.raises(ParameterError, match="rider_mas"):
        design_loop(load_design("lqr"), {"rider_mas": (40.0, 100.0)})


def test_modes_fixed_at_one_and_zero_are_left_out_exactly() -> None:
    # the complementary-filter design regulates speed: a position mode stays at z = 1 through its
    # estimator for every rider; the loop keeps every other pole
    from segctrl.estimation.analysis import output_feedback_matrix
    from segctrl.estimation.settings import loop_from_design

    design = load_design("complementary")
    dl = design_loop(design, BOX)
    loop = loop_from_design(design)
    form = loop.local_linear_form()
    for mass in (41.5, 111.5):
        model = upright_closed_form(replace(design.params, rider_mass=mass))
        c, d, _ = loop.sensors().linear_output(model, design.params.gravity,
                                               theta_star=float(form.meta.get("sensor_theta_star", 0.0)))
        full = np.sort_complex(np.linalg.eigvals(output_feedback_matrix(model, c, d, form)))
        kept = np.linalg.eigvals(dl.closed.matrices({"rider_mass": mass})[0])
        # left out: the position's mode at 1 and the modes at 0 (held inputs, one-sample copies)
        zeros = len(full) - len(kept) - 1
        assert zeros >= 0 and np.max(np.abs(kept)) < 0.999
        np.testing.assert_allclose(np.sort_complex(np.concatenate([kept, [1.0], np.zeros(zeros)])), full, atol=1e-9)


def test_a_box_too_large_for_the_series_is_searched_not_certified() -> None:
    # two parameters: the sampled series would repeat 10 channels several times; the loop is still
    # built exactly (searches, samples) and no guarantee is claimed
    dl = design_loop(load_design("lqr"), {"rider_mass": (41.5, 111.5), "com_height": (0.85, 1.15)})
    assert dl.closed.remainder == (np.inf, np.inf) and not dl.closed.blocks
    assert any("no guarantee" in n for n in dl.notes)
    res = robstab(dl.closed, max_scale=min(2.0, dl.closed.certified_scale))
    assert res.lower == 0.0 and res.solves == 0
    assert res.upper is not None and res.destabilizing is not None
    a = dl.closed.matrices(res.destabilizing)[0]
    assert np.max(np.abs(np.linalg.eigvals(a))) >= 1 - 1e-6
