"""The MPCs' single-run step on segctrl's compiled solvers, against the reference solvers and the batch.

The linear MPC's step (setting ``solver = "active_set"``, the default) solves the condensed QP by
the compiled dual active-set method, the nonlinear MPC's (``solver = "newton"``, the default) runs
the compiled SQP with casadi's SQP where it does not settle the step. Checked here: the first
moves against the reference solvers (OSQP polished; casadi ``sqpmethod``) on a battery of states,
constrained ones among them, with the same fallback decisions; a run stepped one at a time equal
to the batched Monte Carlo path to rounding; the solver settings' errors and meanings.
"""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest

pytest.importorskip("osqp")
pytest.importorskip("casadi")
pytest.importorskip("numba")

from segctrl.controllers.mpc_linear import LinearMPC
from segctrl.controllers.mpc_nonlinear import NonlinearMPC
from segctrl.controllers.mpc_settings import LinearMPCSettings, NonlinearMPCSettings, settings_from_overrides
from segctrl.errors import ParameterError
from segctrl.params import TransporterParams

#: The shipped designs' limits (designs/mpc_*.toml): with input-rate bounds.
LIMITS = {"thrust_max": 400.0, "beta_max": 0.35, "thrust_rate_max": 10000.0, "beta_rate_max": 3.0}
#: First moves of the compiled solvers against the reference solvers: thrust (N), lean (rad).
TOL_THRUST, TOL_BETA = 0.01, 1e-4


def _battery(n: int, seed: int) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """n (first state, second state, command) triples: near upright, tilted to and past the soft
    pitch bound, fast; the second state kicked in pitch rate (the rate bound binds on the second
    step, from the first step's input)."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        y = rng.uniform(-1.0, 1.0, 4) * np.array([0.5, 2.0, 0.28, 1.5])
        if i % 4 == 1:
            y[2] = np.sign(y[2]) * rng.uniform(0.2, 0.34)   # at and past theta_max = 0.3 rad
        if i % 4 == 2:
            y *= 0.02                                        # near upright: the LQR plan
        second = 0.97 * y + np.array([0.0, 0.0, 0.0, 0.6 if i % 2 else -0.6])  # a pitch-rate kick
        out.append((y, second, float(rng.uniform(-2.0, 2.0))))
    return out


def _step_pair(ctrl, y, second, r, lean=0.02):
    """Two steps from a reset: the first from rest (no rate bound), the second warm started and
    rate-bounded by the first step's input."""
    ctrl.reset()
    ctrl.set_rider_lean(lean)
    return ctrl.step(y, 0.0, r), ctrl.step(second, ctrl.dt, r)


# ------------------------------------------------------------------ the linear MPC
@pytest.fixture(scope="module")
def linear_pair() -> tuple[LinearMPC, LinearMPC, LinearMPC]:
    """The default MPC (compiled active set), on OSQP (the reference), on OSQP solved tightly."""
    params = TransporterParams()
    return (LinearMPC(params, limits=LIMITS, time_limit=0),
            LinearMPC(params, limits=LIMITS, time_limit=0, solver="osqp"),
            LinearMPC(params, limits=LIMITS, time_limit=0, solver="osqp", eps_abs=1e-9, eps_rel=1e-9,
                      max_iter=200000))


def test_linear_step_defaults_to_the_compiled_active_set(linear_pair):
    fast, ref, _ = linear_pair
    assert fast.settings.solver == "active_set" and LinearMPCSettings().solver == "active_set"
    assert ref.settings.solver == "osqp"
    fast.reset()
    fast.step(np.array([0.0, 0.0, 0.25, 0.5]), 0.0)
    s = fast.summary()
    assert s["solver"] == "active_set" and s["osqp_iterations_median"] is None
    assert fast.unconstrained_steps_ == 0 and fast.iterations_[-1] > 0  # the QP ran (the thrust saturates)
    plan = fast.predicted()
    assert plan is not None and np.all(np.abs(plan["du"][:, 0]) <= 400.0 + 1e-6)


def test_linear_first_moves_agree_with_osqp_on_a_battery(linear_pair):
    """Within 0.01 N of OSQP polished, with its fallback decisions where OSQP solves; where ADMM stalls
    (one state of the battery, past the recoverable tilt: "maximum iterations reached") the exact
    active set solves, and agrees with OSQP solved tightly."""
    fast, ref, tight = linear_pair
    d_thrust, d_beta, qp_steps, osqp_failed = 0.0, 0.0, 0, 0
    for y, second, r in _battery(24, seed=11):
        got = _step_pair(fast, y, second, r)
        qp_steps += 2 - fast.unconstrained_steps_
        want = _step_pair(ref, y, second, r)
        if ref.fallbacks_:
            osqp_failed += 1
            want = _step_pair(tight, y, second, r)
            assert tight.fallbacks_ == 0
        assert fast.fallbacks_ == 0 and not fast.fallback_reasons_
        for g, w in zip(got, want, strict=True):
            d_thrust = max(d_thrust, abs(g[0] - w[0]))
            d_beta = max(d_beta, abs(g[1] - w[1]))
    assert qp_steps >= 20  # most steps of the battery are constrained QPs
    assert osqp_failed <= 1
    assert d_thrust <= TOL_THRUST and d_beta <= TOL_BETA, (d_thrust, d_beta)


def _linear_replay(kwargs: dict, n: int = 5, steps: int = 14, seed: int = 5):
    """A BatchLinearMPC and n single-run LinearMPCs stepped on the same smoothly moving measurements."""
    params = TransporterParams()
    template = LinearMPC(params, time_limit=0, **kwargs)
    policy = template.batch_policy()
    singles = [template.run_copy() for _ in range(n)]
    rng = np.random.default_rng(seed)
    y = rng.uniform(-1.0, 1.0, (n, 4)) * np.array([0.3, 1.0, 0.3, 1.0])
    y[0] *= 0.02  # near upright: LQR-plan steps
    policy.reset(n)
    got, want = [], []
    for k in range(steps):
        y = 0.9 * y + rng.normal(scale=[0.02, 0.05, 0.02, 0.05], size=(n, 4))
        r = np.full(n, 0.5 * np.sin(k / 3.0))
        lean = 0.03 * np.cos(k / 4.0)
        policy.set_rider_lean(lean)
        got.append(policy.command(np.column_stack([y, r]), k * template.dt))
        row = []
        for i, c in enumerate(singles):
            c.set_rider_lean(lean)
            row.append(c.step(y[i], k * template.dt, float(r[i])))
        want.append(row)
    return policy, singles, np.array(got), np.array(want)


@pytest.mark.parametrize("kwargs", [{"limits": LIMITS}, {"inputs": "F_T", "limits": LIMITS}, {"terminal": "Q"}],
                         ids=["rate-bound", "F_T", "no-shortcut"])
def test_linear_step_by_step_equals_the_batched_path(kwargs):
    policy, singles, got, want = _linear_replay(kwargs)
    assert policy.summary()["qp_solver"] == "active_set" and policy.qp_steps_ > 10
    np.testing.assert_allclose(got, want, atol=1e-9, rtol=0)
    assert policy.unconstrained_steps_ == sum(c.unconstrained_steps_ for c in singles)
    assert policy.qp_steps_ == sum(len(c.iterations_) - c.unconstrained_steps_ for c in singles)
    # the same warm starts (each run's last active set moved one stage): the same active-set iterations
    assert sum(policy.iterations_) == sum(sum(c.iterations_) for c in singles) > 0
    assert policy.fallbacks_ == sum(c.fallbacks_ for c in singles)
    if "terminal" not in kwargs:
        assert policy.unconstrained_steps_ > 0  # both branches ran


def test_linear_failed_qps_fall_back_like_the_batched_path(monkeypatch):
    """One active-set iteration per QP: constrained QPs fail "maximum iterations reached" in both."""
    from segctrl.controllers import qp_batch

    real = qp_batch.DenseQP.__init__

    def one_iteration(self, G, C, **kw):
        real(self, G, C, **{**kw, "max_iter": 1})

    monkeypatch.setattr(qp_batch.DenseQP, "__init__", one_iteration)  # the designs below are new: their QPs too
    policy, singles, got, want = _linear_replay({"limits": LIMITS}, steps=8)
    np.testing.assert_allclose(got, want, atol=1e-9, rtol=0)
    reasons = sum((c.fallback_reasons_ for c in singles), Counter())
    assert policy.fallbacks_ == sum(c.fallbacks_ for c in singles) > 0
    assert policy.fallback_reasons_ == reasons and "maximum iterations reached" in reasons


def test_linear_osqp_setting_steps_osqp(linear_pair):
    _, ref, _ = linear_pair
    ref.reset()
    ref.step(np.array([0.0, 0.0, 0.25, 0.5]), 0.0)
    s = ref.summary()
    assert s["solver"] == "osqp" and s["osqp_iterations_median"] > 0 and s["repolished"] >= 0


# ------------------------------------------------------------------ the nonlinear MPC
@pytest.fixture(scope="module")
def nonlinear_pair() -> tuple[NonlinearMPC, NonlinearMPC]:
    params = TransporterParams()
    return (NonlinearMPC(params, limits=LIMITS, time_limit=0),
            NonlinearMPC(params, limits=LIMITS, time_limit=0, solver="sqpmethod"))


def test_nonlinear_first_moves_agree_with_sqpmethod_on_a_battery(nonlinear_pair):
    fast, ref = nonlinear_pair
    assert fast.settings.solver == "newton" and NonlinearMPCSettings().solver == "newton"
    d_thrust, d_beta, newton, steps = 0.0, 0.0, 0, 0
    for y, second, r in _battery(12, seed=7):
        got = _step_pair(fast, y, second, r)
        newton += fast.newton_steps_
        steps += 2
        want = _step_pair(ref, y, second, r)
        assert ref.newton_steps_ == 0  # "sqpmethod": casadi's SQP on every step, as before
        assert fast.fallbacks_ == ref.fallbacks_ and fast.fallback_reasons_ == ref.fallback_reasons_
        for g, w in zip(got, want, strict=True):
            d_thrust = max(d_thrust, abs(g[0] - w[0]))
            d_beta = max(d_beta, abs(g[1] - w[1]))
    assert 0 < newton < steps  # both the compiled SQP and casadi's SQP took steps
    assert d_thrust <= TOL_THRUST and d_beta <= TOL_BETA, (d_thrust, d_beta)


def test_nonlinear_step_by_step_equals_the_batched_path(nonlinear_pair):
    fast, _ = nonlinear_pair
    n, steps = 3, 10
    policy = fast.batch_policy()
    singles = [fast.run_copy() for _ in range(n)]
    rng = np.random.default_rng(2)
    y = np.array([[0.0, 0.0, 0.02, 0.0], [0.1, 0.5, -0.12, 0.3], [-0.2, -1.0, 0.29, 1.2]])
    policy.reset(n)
    got, want = [], []
    for k in range(steps):
        y = 0.9 * y + rng.normal(scale=[0.01, 0.03, 0.01, 0.03], size=(n, 4))
        r = np.array([0.0, 1.0, -0.5])
        lean = 0.02 * np.sin(k / 2.0)
        policy.set_rider_lean(lean)
        got.append(policy.command(np.column_stack([y, r]), k * fast.dt))
        row = []
        for i, c in enumerate(singles):
            c.set_rider_lean(lean)
            row.append(c.step(y[i], k * fast.dt, float(r[i])))
        want.append(row)
    np.testing.assert_allclose(np.array(got), np.array(want), atol=1e-9, rtol=0)
    assert policy.newton_steps_ == sum(c.newton_steps_ for c in singles) > 0
    assert policy.sqp_steps_ == 0  # the tilted run's pitch and rate bounds bind: the compiled SQP too
    assert policy.fallbacks_ == sum(c.fallbacks_ for c in singles)


def test_nonlinear_solvers_keep_their_meaning():
    """An explicit "sqpmethod" (the old default of the design files) steps casadi's SQP alone; the
    batched path runs the compiled SQP for it as before; "ipopt" and "rti" are not batched."""
    params = TransporterParams()
    sqp = NonlinearMPC(params, horizon=10, solver="sqpmethod")
    sqp.step(np.array([0.0, 0.0, 0.05, 0.0]), 0.0)
    assert sqp.newton_steps_ == 0 and sqp.summary()["solver"] == "sqpmethod"
    assert sqp.batch_policy() is not None
    newton = NonlinearMPC(params, horizon=10)
    newton.step(np.array([0.0, 0.0, 0.05, 0.0]), 0.0)
    assert newton.newton_steps_ == 1 and newton.summary()["newton_steps"] == 1
    assert NonlinearMPC(params, horizon=10, solver="rti").batch_policy() is None


# ------------------------------------------------------------------ bad settings
@pytest.mark.parametrize(("cls", "value", "allowed"), [
    (LinearMPCSettings, "qpoases", "active_set, osqp"),
    (NonlinearMPCSettings, "newtn", "newton, sqpmethod, ipopt, rti"),
    (LinearMPCSettings, 3, "active_set, osqp"),
])
def test_bad_solver_names_field_value_and_allowed(cls, value, allowed):
    with pytest.raises(ParameterError) as err:
        settings_from_overrides(cls, {"solver": value})
    text = str(err.value)
    assert "solver" in text and repr(value) in text and allowed in text, text


def test_bad_solver_of_a_constructor_and_a_solve_call():
    with pytest.raises(ParameterError, match=r"solver = 'qp'.*active_set, osqp"):
        LinearMPC(solver="qp")
    ctrl = LinearMPC(horizon=5)
    with pytest.raises(ParameterError, match=r"solver = 'quadprog'.*active_set, osqp"):
        ctrl.solve(np.zeros(4), np.zeros(4), np.zeros(2), None, solver="quadprog")
