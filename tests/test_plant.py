import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from segctrl.params import BatchParams, TransporterParams
from segctrl.plant import IdealPlant, energy, equilibrium_thrust


def eqs_residual(p, s, u, sd):
    """Residuals of the report's eqs. (1) and (2), written as printed."""
    _, _xd, th, thd = s
    F, beta = u
    xdd, thdd = sd[1], sd[3]
    phi = th + beta
    r1 = F - (p.a1 * xdd + p.rider_mass * p.com_height * np.cos(phi) * thdd
              - p.rider_mass * p.com_height * np.sin(phi) * thd**2)
    r2 = ((p.rider_mass * p.com_height**2 + p.rider_inertia) * thdd
          + p.rider_mass * p.com_height * np.cos(phi) * xdd
          - p.rider_mass * p.com_height * p.gravity * np.sin(phi))
    return r1, r2


@given(st.floats(-1.4, 1.4), st.floats(-3, 3), st.floats(-3, 3), st.floats(-300, 300), st.floats(-0.2, 0.2))
def test_dynamics_satisfy_eqs_1_and_2(th, xd, thd, F, beta):
    p = TransporterParams()
    s = np.array([0.3, xd, th, thd])
    u = np.array([F, beta])
    sd = IdealPlant(p).dynamics(0.0, s, u)
    r1, r2 = eqs_residual(p, s, u, sd)
    assert abs(r1) < 1e-9 * max(1, abs(F))
    assert abs(r2) < 1e-9 * 1e3


def test_batch_equals_loop_and_batch_params():
    rng = np.random.default_rng(0)
    S = rng.normal(size=(50, 4)) * [1, 1, 0.5, 1]
    U = rng.normal(size=(50, 2)) * [100, 0.1]
    masses = rng.uniform(40, 110, 50)
    batch = BatchParams.stack([TransporterParams(rider_mass=m) for m in masses])
    from segctrl.plant import ideal_rhs

    out = ideal_rhs(S, U, batch)
    for i in range(50):
        one = IdealPlant(TransporterParams(rider_mass=masses[i])).dynamics(0, S[i], U[i])
        np.testing.assert_allclose(out[i], one, rtol=1e-13, atol=1e-13)


def test_bad_shapes_rejected():
    plant = IdealPlant()
    with pytest.raises(ValueError, match="state has shape"):
        plant.dynamics(0, np.zeros(3), np.zeros(2))
    with pytest.raises(ValueError, match="input has shape"):
        plant.dynamics(0, np.zeros(4), np.zeros(3))


@pytest.mark.parametrize("beta", [0.0, 0.1, -0.05])
def test_unforced_plant_conserves_energy_until_tip(params, beta):
    plant = IdealPlant(params)
    u = np.array([0.0, beta])

    def tip(t, s):
        return abs(s[2]) - np.pi / 2

    tip.terminal = True
    sol = solve_ivp(lambda t, s: plant.rhs(s, u), (0, 20), [0, 0.2, 0.01, 0.0], method="DOP853",
                    rtol=1e-12, atol=1e-12, events=tip)
    assert sol.t_events[0].size == 1  # it does tip
    e = energy(sol.y.T, np.tile(u, (sol.y.shape[1], 1)), params)
    assert np.max(np.abs(e - e[0])) / abs(e[0]) < 1e-6


def test_energy_balance_with_slope(params):
    plant = IdealPlant(params, slope=0.05)
    u = np.array([0.0, 0.0])
    sol = solve_ivp(lambda t, s: plant.rhs(s, u), (0, 1.0), [0, 1.0, 0.05, 0.0], method="DOP853",
                    rtol=1e-12, atol=1e-12)
    e = plant.energy(sol.y.T, np.tile(u, (sol.y.shape[1], 1)))
    assert np.max(np.abs(e - e[0])) / abs(e[0]) < 1e-8


@pytest.mark.parametrize("phi", [0.0, 0.05, 0.1, -0.2])
def test_equilibrium_thrust_holds_the_lean(params, phi):
    F = equilibrium_thrust(phi, params)
    assert F == pytest.approx(params.a1 * params.gravity * np.tan(phi), abs=1e-12)
    assert equilibrium_thrust(phi, params, linear=True) == pytest.approx(params.a1 * params.gravity * phi)
    sd = IdealPlant(params).dynamics(0, np.array([0, 0, 0, 0.0]), np.array([F, phi]))
    assert sd[3] == pytest.approx(0.0, abs=1e-12)
    assert sd[1] == pytest.approx(params.gravity * np.tan(phi), rel=1e-12, abs=1e-12)


@settings(max_examples=30, deadline=None)
@given(st.floats(-0.2, 0.2))
def test_casadi_rhs_equals_numpy(th):
    plant = IdealPlant()
    f = plant.casadi_rhs()
    s = np.array([0.1, 0.5, th, -0.3])
    u = np.array([40.0, 0.05])
    np.testing.assert_allclose(np.array(f(s, u)).ravel(), plant.dynamics(0, s, u), rtol=1e-13, atol=1e-14)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-2.0, 2.0), min_size=4, max_size=4), st.floats(-800.0, 800.0), st.floats(-0.4, 0.4),
       st.floats(-300.0, 300.0), st.floats(-0.2, 0.2))
def test_one_run_is_bit_identical_to_the_same_run_in_a_batch(state, thrust, beta, push, slope):
    """The one-run form of the batch right-hand side (Python floats) gives the array form's bits."""
    from segctrl.plant.ideal_batch import IdealBatchRHS

    p = TransporterParams()
    one = IdealBatchRHS(p, slope)
    many = IdealBatchRHS(BatchParams.stack([p, p.replace(rider_mass=90.0)]), np.array([slope, 0.1]))
    s, u = np.array([state]), np.array([[thrust, beta]])
    got = one.rhs(s, u, push)
    ref = many.rhs(np.vstack([s, s]), np.vstack([u, u]), np.array([push, 0.0]))[:1]
    assert got.shape == (1, 4) and np.array_equal(got, ref)
    assert np.array_equal(one.step(s, u, push, 0.001), many.step(np.vstack([s, s]), np.vstack([u, u]),
                                                                 np.array([push, 0.0]), 0.001)[:1])
