"""Real-time iteration (one SQP step per sample) against the full SQP reference, closed loop.

Measured max |theta| differences of the closed loops (nonlinear plant, F_T + beta, the shipped
design's settings): report ride 2.0e-4 rad, push 300 N x 0.3 s 7e-5 rad, recovery from 0.3 rad
2e-15 rad -- but from 0.45-0.55 rad the RTI loop tips where the full SQP recovers (and with F_T alone
RTI tips on the ride, where the SQP holds at the soft pitch bound). So RTI is no substitute for
the converged SQP in the Monte Carlo, whose pushes and tilts reach those states: campaigns keep
the full SQP (``solver = "sqpmethod"``). Between 0.38 and 0.42 rad whether the RTI loop tips
depends on the last bits of the LQR gains it starts from (OpenBLAS's Haswell and SkylakeX kernels
disagree there, and neither is monotone in the tilt), so the test probes 0.5 rad.
"""

from __future__ import annotations

import numpy as np
import pytest

from segctrl.params import TransporterParams
from segctrl.simulate.closedloop import simulate
from segctrl.simulate.scenario import Scenario

pytest.importorskip("casadi")


def _theta_pair(scenario, **kw):
    from segctrl.controllers.mpc_nonlinear import NonlinearMPC

    p = TransporterParams()
    return [simulate(NonlinearMPC(p, solver=solver, time_limit=0, **kw), p, scenario)
            for solver in ("sqpmethod", "rti")]


def test_rti_follows_the_full_sqp_on_the_ride():
    from segctrl.simulate.named_scenarios import named_scenarios as scenarios

    sqp, rti = _theta_pair(scenarios()["ride"])
    assert not sqp.metrics["tipped"] and not rti.metrics["tipped"]
    assert np.abs(sqp.states[:, 2] - rti.states[:, 2]).max() < 1e-3  # rad; measured 2.0e-4


def test_rti_follows_the_full_sqp_recovering_from_0p3_but_not_0p5_rad():
    sqp, rti = _theta_pair(Scenario(t_end=3.0, theta0=0.3))
    assert np.abs(sqp.states[:, 2] - rti.states[:, 2]).max() < 1e-6  # rad; measured 2e-15
    sqp, rti = _theta_pair(Scenario(t_end=3.0, theta0=0.5))
    assert not sqp.metrics["tipped"] and rti.metrics["tipped"]  # the documented limit of one step per sample
