"""Transfer functions against hand derivations and python-control."""

import math

import numpy as np
import pytest

from segctrl.analysis.transfer import transfer_function, transporter_transfers
from segctrl.linearization import LinearModel, linearize


def test_transporter_channels_hand_derived(params):
    import control

    lin = linearize(params)
    tfs = transporter_transfers(lin)
    lam = math.sqrt(params.a1 * params.gravity_torque / params.mass_matrix_det)
    # F_T -> theta = -(b/det) / (s^2 - lam^2): no zeros, DC gain 1/(a1 g); x, x_dot cancel
    t = tfs["F_T->theta"]
    assert t.zeros == [] and np.allclose(sorted(p.real for p in t.poles), [-lam, lam])
    assert t.gain == pytest.approx(-params.coupling / params.mass_matrix_det)
    assert t.dc_gain == pytest.approx(1 / (params.a1 * params.gravity)) and t.cancelled == [0, 0]
    # F_T -> x = (c/det) (s^2 - b g / c) / (s^2 (s^2 - lam^2)): zeros +-sqrt(b g / c), one in the RHP
    t = tfs["F_T->x"]
    z = math.sqrt(params.coupling * params.gravity / params.pitch_inertia)
    assert z == pytest.approx(2.658, abs=1e-3)
    assert np.allclose(sorted(v.real for v in t.zeros), [-z, z]) and not t.minimum_phase
    assert math.isinf(t.dc_gain)
    assert any("Ms >= |p+z|/|p-z| = 7.32" in s and "parity interlacing" in s for s in t.limits)
    # beta -> theta = lam^2 / (s^2 - lam^2): DC gain -1; beta -> x = A[1,2] / (s^2 - lam^2): gain b/a1
    assert tfs["beta->theta"].dc_gain == pytest.approx(-1.0)
    assert tfs["beta->x"].dc_gain == pytest.approx(params.coupling / params.a1)
    assert tfs["beta->x"].cancelled == [0, 0]  # the uncontrollable double integrator
    for key, t in tfs.items():  # frequency response equals python-control's of the 4-state model
        i = lin.input_names.index(t.input)
        ref = control.ss(lin.A, lin.B[:, [i]], np.eye(4)[[lin.state_names.index(t.output)]], 0)
        w = np.array([0.3, 2.0, 9.0])
        assert np.allclose(control.frequency_response(t.to_control(), w).complex,
                           control.frequency_response(ref, w).complex, rtol=1e-8), key
        # python-control's invariant zeros of the 4-state model = our zeros + the cancelled pairs
        ours = np.sort_complex(np.array(t.zeros + t.cancelled, dtype=complex))
        assert np.allclose(ours, np.sort_complex(control.zeros(ref)), atol=1e-6), key
    assert "NON-MINIMUM PHASE" in str(tfs["F_T->x"])
    assert tfs["F_T->x"].to_dict()["non_minimum_phase"] is True


def test_textbook_lead_and_discrete():
    # G = 2 (s + 1) / ((s + 2)(s + 3)) in controllable canonical form: zero -1, DC gain 1/3
    m = LinearModel([[0, 1], [-6, -5]], [[0], [1]], [[2, 2]])
    t = transfer_function(m, 0, 0)
    assert t.zeros == [-1] and sorted(p.real for p in t.poles) == pytest.approx([-3, -2])
    assert t.dc_gain == pytest.approx(1 / 3) and t.gain == pytest.approx(2) and t.minimum_phase
    # a non-minimum-phase all-pass: (1 - s)/(1 + s) = -1 + 2/(s + 1)
    ap = transfer_function(LinearModel([[-1]], [[1]], [[2]], [[-1]]), 0, 0)
    assert ap.zeros == [1] and not ap.minimum_phase and ap.gain == pytest.approx(-1)
    d = transfer_function(m.discretize(0.1), 0, 0)
    assert d.dc_gain == pytest.approx(1 / 3, rel=1e-9)
