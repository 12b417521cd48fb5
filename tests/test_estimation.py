"""Estimators: dlqe against python-control, the Kalman filter's two forms, the separation
principle, the estimator contract, the linear form against the stepped loop, and detectability."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

import segctrl
from segctrl.controllers.common import plant_model
from segctrl.controllers.lq import LQR
from segctrl.errors import ControllerError
from segctrl.estimation import OutputFeedback, current_gain, dlqe, estimator_class, with_estimator
from segctrl.estimation.analysis import output_feedback_matrix
from segctrl.params import TransporterParams
from segctrl.sensors import SensorSet
from segctrl.simulate.closedloop import Scenario, simulate_batch
from segctrl.simulate.kernel import IdealBatchRHS, LinearPolicy, StepPolicy, run_numpy

control = pytest.importorskip("control")

LINEAR = ("first_order", "complementary", "kalman")


@pytest.mark.parametrize("seed", range(6))
def test_dlqe_equals_python_control(seed):
    rng = np.random.default_rng(seed)
    n, p, q = 3 + seed % 3, 1 + seed % 2, 2
    A = rng.normal(size=(n, n)) * 0.6
    G = rng.integers(-3, 4, size=(n, q)).astype(float)  # exact products: G QN G^T exactly symmetric
    G[0, 0] = 1.0
    C = rng.normal(size=(p, n))
    QN = np.diag(rng.integers(1, 8, q) / 4.0)
    RN = np.diag(rng.uniform(0.1, 2.0, p))
    L, P, E = dlqe(A, G, C, QN, RN)
    Lc, Pc, Ec = control.dlqe(A, G, C, QN, RN)
    np.testing.assert_allclose(L, Lc, atol=1e-9, rtol=1e-9)
    np.testing.assert_allclose(P, Pc, atol=1e-9, rtol=1e-9)
    np.testing.assert_allclose(np.sort_complex(E), np.sort_complex(Ec), atol=1e-9)
    assert segctrl.dlqe is dlqe


def test_kalman_filter_gain_equals_python_control():
    kf = estimator_class("kalman")()
    Lc, Pc, _ = control.dlqe(kf.Phi_, kf.G_, kf.C_, kf.QN_, kf.RN_)
    np.testing.assert_allclose(kf.L_, Lc, atol=1e-9, rtol=1e-9)
    np.testing.assert_allclose(kf.M_, current_gain(Pc, kf.C_, kf.RN_), atol=1e-12)
    np.testing.assert_allclose(kf.L_, kf.Phi_ @ kf.M_, atol=1e-9)


def _error_covariance(gain: str, n_steps: int = 40000):
    """Empirical covariance of the error of the estimate handed to the controller, on the filter's own
    linear model driven by its own noises (the error dynamics, since the plant itself is unstable).

    gain: "predictor" (x(k|k-1)), "current" (x(k|k) with M) or "current_with_L" (the mistake: L in
    the current form's update).
    """
    kf = estimator_class("kalman")()
    rng = np.random.default_rng(3)
    Phi, G, C, QN, RN = kf.Phi_, kf.G_, kf.C_, kf.QN_, kf.RN_
    e = np.zeros(5)  # a-priori error x - x(k|k-1)
    errs = []
    sq, sr = np.sqrt(np.diag(QN)), np.sqrt(np.diag(RN))
    for _ in range(n_steps):
        v = rng.normal(size=C.shape[0]) * sr
        nu = C @ e + v
        if gain == "predictor":
            errs.append(e.copy())
        else:
            errs.append(e - (kf.M_ if gain == "current" else kf.L_) @ nu)
        e = Phi @ e + G @ (rng.normal(size=G.shape[1]) * sq) - kf.L_ @ nu
    E = np.array(errs[1000:])
    return kf, E.T @ E / len(E)


def test_current_and_predictor_forms_have_their_covariances():
    kf, cov_pred = _error_covariance("predictor")
    _, cov_cur = _error_covariance("current")
    _, cov_wrong = _error_covariance("current_with_L")
    P = kf.P_
    P_post = P - kf.M_ @ kf.C_ @ P
    for i in (2, 3, 4):  # theta, theta_dot, gyro bias
        assert cov_pred[i, i] == pytest.approx(P[i, i], rel=0.1)
        assert cov_cur[i, i] == pytest.approx(P_post[i, i], rel=0.1)
    assert cov_cur[2, 2] < cov_pred[2, 2]
    # L in the current form is not the Kalman filter: its covariance is the larger Joseph form
    I_LC = np.eye(5) - kf.L_ @ kf.C_
    P_wrong = I_LC @ P @ I_LC.T + kf.L_ @ kf.RN_ @ kf.L_.T
    assert np.trace(P_wrong) > np.trace(P_post)
    for i in (2, 3):
        assert cov_wrong[i, i] == pytest.approx(P_wrong[i, i], rel=0.1)
    # the shipped filter's forms use these gains
    cur = estimator_class("kalman")(form="current").linear_form()
    pred = estimator_class("kalman")(form="predictor").linear_form()
    np.testing.assert_allclose(cur.De[:, :3], kf.M_[:4], atol=1e-12)
    np.testing.assert_allclose(pred.Be[:5, :3], kf.L_, atol=1e-12)
    assert not np.any(pred.De)


@pytest.mark.parametrize("form", ["current", "predictor"])
def test_separation_principle(form):
    p = TransporterParams()
    lqr = LQR(p)
    loop = with_estimator(lqr, "kalman", plant=p, settings={"form": form})
    model, _ = plant_model(p)
    C, D, _ = loop.sensors().linear_output(model, p.gravity)
    poles = np.linalg.eigvals(output_feedback_matrix(model, C, D, loop.linear_form()))
    disc = model.discretize(0.01)
    ctrl = np.linalg.eigvals(disc.A - disc.B[:, :1] @ lqr.K_)
    est = loop.estimator.poles_
    expect = np.concatenate((ctrl, est, np.zeros(poles.size - ctrl.size - est.size)))
    np.testing.assert_allclose(np.sort_complex(np.round(poles, 7)), np.sort_complex(np.round(expect, 7)), atol=1e-6)


@pytest.mark.parametrize("name", (*LINEAR, "ekf"))
def test_estimator_contract(name):
    cls = estimator_class(name)
    est = cls()
    twin = est.clone()
    assert twin.get_params().keys() == est.get_params().keys()
    copy = pickle.loads(pickle.dumps(est))
    y = np.array([0.01, 0.02, -0.3, 9.8])
    for e in (est, twin, copy):
        e.reset()
    outs = [e.estimate(y) for e in (est, twin, copy)]
    for o in outs[1:]:
        np.testing.assert_array_equal(o, outs[0])
    with pytest.raises(ControllerError, match="did you mean 'dt'"):
        cls(dtt=0.01)


@pytest.mark.parametrize("name", LINEAR)
def test_linear_form_runs_the_stepped_loop(name):
    """The combined DiscreteLinearForm (kernel path) and OutputFeedback.step agree sample by sample."""
    p = TransporterParams()
    # a low thrust limit: the estimator must see the saturated input (the form's anti-windup term)
    loop = with_estimator(LQR(p, limits={"thrust_max": 150.0}), name, plant=p,
                          sensors=SensorSet().with_gyro_bias(0.01))
    assert isinstance(loop, OutputFeedback)
    from segctrl.simulate.closedloop import single_run_setup

    setup, plant = single_run_setup(loop, p, Scenario(t_end=3.0, theta0=0.1, noise_seed=4))
    assert isinstance(plant, IdealBatchRHS)
    assert (setup.n_steps, setup.n_sub, setup.dt) == (300, 10, 0.01)
    np.testing.assert_array_equal(setup.s0, [[0.0, 0.0, 0.1, 0.0]])
    np.testing.assert_array_equal(setup.sensors, loop.sensors().table(1, 0.01, p))
    a = run_numpy(setup, plant, LinearPolicy(loop.linear_form()), record=True)
    b = run_numpy(setup, plant, StepPolicy(loop), record=True)
    assert np.nanmax(np.abs(a["inputs"][0, :, 0])) == pytest.approx(150.0)  # saturated for a while
    np.testing.assert_allclose(a["inputs"], b["inputs"], atol=1e-9)
    np.testing.assert_allclose(a["states"], b["states"], atol=1e-10)


def test_batch_is_chunk_independent_and_numba_matches_numpy():
    p = TransporterParams()
    loop = with_estimator(LQR(p), "kalman", plant=p)
    scs = [Scenario(t_end=2.0, theta0=0.02 * i, noise_seed=i) for i in range(5)]
    ref = simulate_batch(loop, p, scs, engine="numpy")
    chunked = simulate_batch(loop, p, scs, engine="numpy", chunk_size=2)  # BLAS may sum in another order
    np.testing.assert_allclose(ref.metrics["final_x"], chunked.metrics["final_x"], atol=1e-12)
    pytest.importorskip("numba")
    fast = simulate_batch(loop, p, scs, engine="numba")
    assert fast.engine == "numba"
    fast_chunked = simulate_batch(loop, p, scs, engine="numba", chunk_size=2)
    np.testing.assert_array_equal(fast.metrics["final_x"], fast_chunked.metrics["final_x"])
    np.testing.assert_allclose(fast.metrics["final_x"], ref.metrics["final_x"], atol=1e-9)
    np.testing.assert_allclose(fast.metrics["max_abs_theta"], ref.metrics["max_abs_theta"], atol=1e-9)


def test_undetectable_channels_name_the_modes():
    with pytest.raises(ControllerError, match="unobservable modes: eigenvalue 1"):
        estimator_class("kalman")(channels=("gyro", "accel_t"))


def test_estimator_and_controller_dt_must_agree():
    est = estimator_class("kalman")(dt=0.02)
    with pytest.raises(ControllerError, match="dt"):
        OutputFeedback(LQR(), estimator=est)
