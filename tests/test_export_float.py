"""The single-precision realization: the encoder shift is an identity, and the float step is as accurate as its I/O."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from segctrl.design import load_design
from segctrl.estimation.settings import loop_from_design
from segctrl.export.c_realize import encoder_shift

needs_cc = pytest.mark.skipif(not any(shutil.which(c) for c in ("cc", "gcc", "clang")),
                              reason="no C compiler on this machine (cc, gcc, clang)")


def _readings(rng, n, q):
    """Sensor rows [encoder (m, on the count grid), gyro, accel_t, accel_n, speed command] of a random ride."""
    counts = np.cumsum(rng.integers(-1, 4, n))  # forward on average, tens of metres after a few thousand samples
    return np.column_stack((counts * q, 0.0087 + 0.05 * rng.normal(size=n), 0.3 * rng.normal(size=n),
                            9.8 + 0.1 * rng.normal(size=n), np.repeat(rng.uniform(0, 3, n // 100 + 1), 100)[:n]))


def _python_inputs(form, W, limits=None):
    """The applied inputs of the form on the rows W, in double: the engine's policy, magnitude limits (the designs
    here have no rate limit) and anti-windup; none without ``limits``."""
    from segctrl.simulate.kernel import LinearPolicy

    policy = LinearPolicy(form)
    policy.reset(1)
    out = []
    for w in W:
        u = policy.command(w.reshape(1, 5), 0.0)
        u_sat = u if limits is None else np.clip(u, -limits.upper, limits.upper)
        policy.update(w.reshape(1, 5), u, u_sat)
        out.append(u_sat[0])
    return np.array(out)


@pytest.mark.parametrize("design,invariant", [("lqg", False), ("complementary", True)])
def test_encoder_shift_is_an_identity(design, invariant):
    """z' = z - v e_{k-1}: the same inputs from the count differences (and the last count, if the position is fed
    back) as the form gives from the absolute travel."""
    loop = loop_from_design(load_design(design))
    form = loop.linear_form()
    sh = encoder_shift(form.Ac, form.Cc, form.Bc[:, 0], form.Dc[:, 0])
    assert sh is not None and sh.invariant is invariant
    assert bool(np.max(np.abs(sh.p_abs)) == 0.0) is invariant
    rng = np.random.default_rng(7)
    W = _readings(rng, 60, 0.0088)
    W[:, 0] += 37.0  # far from the origin: an offset the invariant loop does not see
    zp, e_last, out = form.z0.copy(), 0.0, []
    for w in W:
        de = w[0] - e_last
        u = form.Cc @ zp + sh.d_diff * de + sh.p_abs * e_last + form.Dc[:, 1:] @ w[1:] + form.u0
        zp = form.Ac @ zp + sh.b_diff * de + form.Bc[:, 1:] @ w[1:] + form.bz
        e_last = w[0]
        out.append(u)
    ref = _python_inputs(form, W)
    assert np.max(np.abs(np.array(out) - ref)) <= 1e-9 * max(1.0, np.max(np.abs(ref)))


def test_no_shift_when_the_travel_itself_is_integrated():
    Ac = np.array([[1.0, 0.0], [0.1, 0.9]])  # state 0 integrates the encoder: (Ac - I) v = -b has no solution
    assert encoder_shift(Ac, np.ones((2, 2)), np.array([1.0, 0.0]), np.zeros(2)) is None


def _float_error(design, mode):
    """max |u_C - u| / ulp(max(|u|, 1)) of the compiled single-precision step on 3000 random readings, u the double
    step on the same float readings (open loop)."""
    from segctrl.export.build import CompiledController
    from segctrl.export.c_linear import generate_c, input_fields
    from segctrl.export.common import encoder_step, exportable_controller

    ctrl = exportable_controller(load_design(design), "c")
    form = ctrl.linear_form()
    q = encoder_step(ctrl)
    fields = input_fields(form)[0]
    files = generate_c(form, ctrl.limits_, "fl", precision="single", encoder_step=q, float_mode=mode)
    comp = CompiledController(files, "fl", "single", fields, encoder_step=q)
    try:
        W = _readings(np.random.default_rng(11), 3000, q if q is not None else 0.01)
        if q is None:  # a loop on the states: x, x_dot, theta, theta_dot, r
            t = 0.01 * np.arange(len(W))
            W = np.column_stack((0.5 * np.sin(0.3 * t), 0.15 * np.cos(0.3 * t) + 0.05 * W[:, 2],
                                 0.02 * (W[:, 1] - 0.0087), 0.1 * W[:, 2], 0.15 * np.cos(0.3 * t)))
        W32 = W.astype(np.float32).astype(float)
        W32[:, 0] = W[:, 0] if q is not None else W32[:, 0]  # the count is exact
        u_c, _ = comp.replay(W)
    finally:
        comp.cleanup()
    assert np.all(np.isinf([ctrl.limits_.thrust_rate_max, ctrl.limits_.beta_rate_max]))
    u = _python_inputs(form, W32, ctrl.limits_)[:, 0]
    assert np.sum(np.abs(u) == ctrl.limits_.thrust_max) < len(u) // 2  # mostly the linear form
    # a float's spacing at |u|, at least at 1 N: the double reference itself is off by ~6e-9 N after thousands of
    # samples (its products of the absolute travel cancel), a float ulp at 0.1 N
    ulp = np.spacing(np.maximum(np.abs(u), 1.0).astype(np.float32)).astype(float)
    return float(np.max(np.abs(u_c[:, 0] - u) / ulp))


@needs_cc
@pytest.mark.parametrize("design", ["complementary", "pid_cascade", "lqi_speed"])
def test_float_step_is_as_accurate_as_its_output(design):
    """The compensated float step's input is the double step's rounded to float (within one float ulp; measured
    0.44 ulp before the first limit, 0.7 after: the double reference's own rounding), over 3000 samples, the thrust
    limit reached now and then, tens of metres of encoder travel; a direct float transcription is off by many ulps
    (the guard)."""
    assert _float_error(design, "dot2") <= 1.0
    assert _float_error(design, "plain") > 2.0


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), nz=st.integers(1, 6), integrator=st.booleans(), invariant=st.booleans())
def test_encoder_shift_identity_holds_for_any_form(seed, nz, integrator, invariant):
    """For every form the shift exists for (and for none it refuses wrongly): the shifted realization gives the
    form's inputs for any count sequence; an offset-invariant form (built so) is recognised as one."""
    rng = np.random.default_rng(seed)
    Ac = rng.normal(size=(nz, nz)) * 0.4 / np.sqrt(nz)
    Cc = rng.normal(size=(2, nz)) * 10.0
    b = rng.normal(size=nz)
    if integrator:  # a unit eigenvalue: state 0 keeps its value
        Ac[0] = 0.0
        Ac[0, 0] = 1.0
    if invariant:  # b and d from a chosen shift v: (Ac - I) v = -b, Cc v = -d
        v = rng.normal(size=nz)
        b = -(Ac - np.eye(nz)) @ v
        d = -Cc @ v
    else:
        d = rng.normal(size=2) * 10.0
    sh = encoder_shift(Ac, Cc, b, d)
    if integrator and not invariant and abs(b[0]) > 1e-9:
        assert sh is None  # the encoder drives the integrator itself
        return
    assert sh is not None
    if invariant:
        assert sh.invariant and np.all(sh.p_abs == 0.0)
    counts = np.cumsum(rng.integers(-3, 4, 40)) + int(rng.integers(-2000, 2000))
    e = counts * 0.01
    z, zp, e_last = np.zeros(nz), np.zeros(nz), 0.0
    for ek in e:
        u = Cc @ z + d * ek
        up = Cc @ zp + sh.d_diff * (ek - e_last) + sh.p_abs * e_last
        assert np.allclose(up, u, rtol=1e-8, atol=1e-8 * (1.0 + np.max(np.abs(Cc)) * (1.0 + abs(ek))))
        z = Ac @ z + b * ek
        zp = Ac @ zp + sh.b_diff * (ek - e_last)
        e_last = ek
