"""The MPCs' frozen solver problems, their public run API, and the MPC C from templates."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from segctrl.controllers.mpc_common import MPCProblem
from segctrl.controllers.mpc_linear import NO_BOUND, LinearMPC, LinearMPCProblem
from segctrl.controllers.mpc_nonlinear import NonlinearMPC, NonlinearMPCProblem

EXPORT = Path(__file__).resolve().parents[1] / "segctrl" / "export"
RATES = {"thrust_max": 300.0, "beta_max": 0.3, "thrust_rate_max": 2000.0, "beta_rate_max": 2.0}


@pytest.fixture(scope="module")
def lin() -> LinearMPC:
    return LinearMPC(horizon=8, limits=RATES)


@pytest.fixture(scope="module")
def nl() -> NonlinearMPC:
    return NonlinearMPC(horizon=4, limits=RATES)


def _arrays(pb: MPCProblem) -> dict[str, np.ndarray]:
    return {f.name: getattr(pb, f.name) for f in dataclasses.fields(pb)
            if isinstance(getattr(pb, f.name), np.ndarray)}


@pytest.mark.parametrize("which", ["lin", "nl"])
def test_the_problem_is_frozen_and_read_only(which, request):
    ctrl = request.getfixturevalue(which)
    pb = ctrl.solver_problem()
    assert isinstance(pb, LinearMPCProblem if which == "lin" else NonlinearMPCProblem)
    assert pb is ctrl.solver_problem()  # built once, at design
    with pytest.raises(dataclasses.FrozenInstanceError):
        pb.horizon = 3  # type: ignore[misc]
    arrays = _arrays(pb)
    assert {"state_scale", "input_scale", "gain", "target_map", "u_bound"} <= set(arrays)
    for name, a in arrays.items():
        assert not a.flags.writeable, name
        with pytest.raises(ValueError):
            a.flat[0] = 1.0
    np.testing.assert_array_equal(pb.gain, ctrl.K_)
    np.testing.assert_array_equal(pb.target_map, ctrl.model_.target_map)
    assert pb.horizon == ctrl.settings.horizon and pb.dt == ctrl.dt and pb.has_rate


def test_the_linear_problem_is_the_qp_osqp_solves(lin):
    pb = lin.solver_problem()
    assert pb.H.shape == (pb.n_vars, pb.n_vars) and pb.A.shape == (pb.n_constraints, pb.n_vars)
    for a in (pb.H.data, pb.A.data, pb.A.indices):
        assert not a.flags.writeable
    assert pb.n_vars == lin.qp_size_["variables"] and pb.n_constraints == lin.qp_size_["constraints"]
    assert pb.rows_rate is not None and pb.rows_rate.stop - pb.rows_rate.start == pb.horizon * pb.n_inputs
    assert np.all(pb.rate_scaled < NO_BOUND)
    l0 = pb.l.copy()
    lin.reset()
    for k in range(5):  # constrained steps change the solver's bound vectors, not the problem's
        lin.step(np.array([0.0, 0.0, 0.25, 0.5]), k * lin.dt, 0.0)
    np.testing.assert_array_equal(pb.l, l0)
    # the LQR plan and the primal shift describe the warm start the controller uses
    z, _ = lin.plan_solution(np.array([0.0, 0.0, 0.1, 0.0]))
    np.testing.assert_array_equal(z[: pb.n_state_vars], pb.plan_x @ np.array([0.0, 0.0, 0.1, 0.0]))
    assert pb.shift_primal.shape == (pb.n_vars,) and pb.shift_dual.shape == (pb.n_constraints,)


def test_the_nonlinear_problem_lays_out_the_nlp(nl):
    pb = nl.solver_problem()
    assert pb.ix.shape == (pb.horizon + 1, 4) and pb.iu.shape == (pb.horizon, pb.n_inputs)
    assert pb.ie.shape == (pb.horizon,) and pb.g_rate0 is not None
    assert pb.n_vars == pb.lbw.size == pb.shift.size and pb.n_constraints == pb.lbg.size
    assert pb.solver is nl.solver_ and pb.interval is nl.interval_
    assert int(pb.solver.size1_in(0)) == pb.n_vars


def test_no_rate_limit_no_rate_rows():
    lin = LinearMPC(horizon=4)
    nl = NonlinearMPC(horizon=3, inputs="F_T")
    assert lin.solver_problem().rows_rate is None and not lin.solver_problem().has_rate
    pb = nl.solver_problem()
    assert pb.g_rate0 is None and np.all(np.isinf(pb.rate_scaled))


def test_solve_is_the_step_and_run_copies_share_the_design(nl):
    y = np.array([0.0, 0.1, 0.08, 0.0])
    nl.reset()
    u_step = nl.step(y, 0.0, 0.3)
    ws = nl.warm_start()
    assert ws is not None
    twin = nl.run_copy()
    assert twin.solver_problem() is nl.solver_problem() and twin.warm_start() is None
    xs, us = twin.references(y, 0.3)
    u, status = twin.solve(y, xs, us, None, r=0.3)
    assert status == "solved"
    np.testing.assert_allclose(u, u_step[twin.settings.input_index], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(twin.warm_start()[0], ws[0])
    twin.forget_warm_start()
    assert twin.warm_start() is None and nl.warm_start() is not None
    twin.set_warm_start(*ws)
    assert twin.warm_start()[0] is ws[0]


def test_the_compatibility_params_property_is_gone(lin):
    assert not hasattr(lin, "params")
    assert lin.params_ is not None


def test_the_mpc_c_lives_in_templates_with_one_shared_step():
    """No C in the MPC exporters' Python; the step skeleton (fallback, saturation, output) once."""
    for name in ("c_mpc.py", "c_nmpc.py"):
        text = (EXPORT / name).read_text(encoding="utf-8")
        for c in ("static void", "static double", "++n_fallbacks", "out->F_T", "osqp_solve("):
            assert c not in text, (name, c)
    step = (EXPORT / "templates" / "mpc_step.c.tmpl").read_text(encoding="utf-8")
    assert "++n_fallbacks;" in step and "saturate(uo);" in step and "out->F_T" in step
    for name in ("mpc_linear_solver.c.tmpl", "mpc_nonlinear_solver.c.tmpl"):
        text = (EXPORT / "templates" / name).read_text(encoding="utf-8")
        assert "_step(" not in text and "${saturate}" in text and "out->" not in text, name


def test_both_generated_steps_are_the_shared_skeleton():
    from segctrl.export.c_mpc import generate_mpc_c
    from segctrl.export.c_nmpc import generate_nmpc_c

    lin_c = generate_mpc_c(LinearMPC(horizon=4), "ml")["ml.c"]
    nl_c = generate_nmpc_c(NonlinearMPC(horizon=3), "mn")["mn.c"]

    def tail(c: str, n: str) -> list[str]:
        body = c[c.index(f"void {n}_step("):].replace(n, "NAME").replace("rider_lean", "d").splitlines()
        # the parts the skeleton leaves to each MPC: its locals and the call of its solve
        return [line for line in body if "solve(" not in line and "ok" not in line and "double y[4]" not in line]

    assert tail(lin_c, "ml") == tail(nl_c, "mn")
    assert lin_c.count("static void saturate(double *v)") == nl_c.count("static void saturate(double *v)") == 1
