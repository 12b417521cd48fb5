"""The discrete-to-continuous pole map s = log(z) / dt."""

from __future__ import annotations

import warnings

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from segctrl.analysis._common import continuous_equivalent


def test_a_pole_at_the_origin_maps_to_minus_infinity_without_a_warning():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        s = continuous_equivalent(np.array([0.0, 0.5, -0.25]), 0.02)
    assert s[0] == -np.inf and s[0].imag == 0.0
    assert np.isfinite(s[1:]).all()


@given(r=st.floats(1e-6, 10.0), phi=st.floats(-3.1, 3.1), dt=st.floats(1e-4, 1.0))
def test_the_map_inverts_exp(r, phi, dt):
    z = r * np.exp(1j * phi)
    s = continuous_equivalent(z, dt)
    assert np.isclose(np.exp(s * dt), z, rtol=1e-12, atol=0.0)
    assert np.isclose(s, np.log(z) / dt, rtol=1e-14, atol=0.0)
