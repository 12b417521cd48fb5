"""Helpers of the Monte Carlo tests: a small campaign design and a deliberately slow evaluator.

Importable by worker processes (spawned pools and Dask workers inherit ``sys.path``).
"""

from __future__ import annotations

import os
import time
from typing import Any

from engine_support import StepOnly

#: A small campaign: 3 s runs, anthropometric riders, a push, noise and delay, dLQR on F_T.
DESIGN = """
name = "mc_test"
[controller]
type = "lqr"
inputs = "F_T"
discrete = true
dt = 0.01
max_state = [1.0, 1.0, 0.1, 0.5]
max_input = [100.0]

[uncertainty]
rider_mass = { dist = "uniform", low = 41.5, high = 111.5 }
rider_height = { dist = "normal", mean = 1.72, std = 0.09, low = 1.5, high = 1.95 }
base_mass = { dist = "normal", mean = 35.0, std = 1.0 }
theta0 = { dist = "uniform", low = -0.3, high = 0.3 }
noise_theta = { dist = "uniform", low = 0.0, high = 0.005 }
delay_steps = { dist = "integers", low = 0, high = 3 }
thrust_max = { dist = "uniform", low = 150.0, high = 400.0 }
pushes = 1
push_force = { dist = "normal", mean = 0.0, std = 150.0 }
push_duration = { dist = "uniform", low = 0.05, high = 0.3 }
push_time = { dist = "uniform", low = 0.2, high = 2.0 }

[montecarlo]
samples = 24
seed = 7
t_end = 3.0
chunk_size = 8
"""


def slow_evaluate(*args: Any) -> Any:
    """The engine's evaluator, then a pause of $MC_SLOW seconds (default 0.3): time to kill."""
    from segctrl.robustness.campaign import evaluate_chunk

    out = evaluate_chunk(*args)
    time.sleep(float(os.environ.get("MC_SLOW", "0.3")))
    return out


class StepLQR(StepOnly):
    """The dLQR seen only through ``step`` (no linear form): stands in for the non-vectorizable MPCs."""

    name = "lqr_step"

    from segctrl.controllers.lq import LQR as _LQR

    SETTINGS = _LQR.SETTINGS

    def __init__(self, plant: Any = None, *, inputs: str = "F_T", discrete: bool = True, dt: float = 0.01,
                 max_state: Any = None, max_input: Any = None) -> None:
        from segctrl.controllers.lq import LQR

        self.plant, self.inputs, self.discrete, self.max_state, self.max_input = (plant, inputs, discrete,
                                                                                  max_state, max_input)
        super().__init__(LQR(plant, inputs=inputs, discrete=discrete, dt=dt, max_state=max_state,
                             max_input=max_input), name="lqr_step")

    def linear_form(self) -> None:
        return None

    @property
    def is_linear(self) -> bool:
        return False


def mpc_campaign(kind: str, horizon: int, name: str) -> str:
    """A small MPC campaign's design text: 2 s runs, riders, pushes strong enough to make the
    bounds bind, noise, delay; ``kind`` "mpc_linear" or "mpc_nonlinear"."""
    return (_MPC_CAMPAIGN.replace("@KIND@", kind).replace("@HORIZON@", str(int(horizon)))
            .replace("@NAME@", name))


_MPC_CAMPAIGN = """
name = "@NAME@"
[controller]
type = "@KIND@"
dt = 0.02
horizon = @HORIZON@
inputs = "F_T+beta"
Q = [1.0, 1.0, 100.0, 1.0]
R = [6.25e-6, 8.163265306122449]

[controller.limits]
thrust_max = 400.0
beta_max = 0.35
thrust_rate_max = 10000.0
beta_rate_max = 3.0

[uncertainty]
rider_mass = { dist = "uniform", low = 41.5, high = 111.5 }
rider_height = { dist = "normal", mean = 1.72, std = 0.09, low = 1.5, high = 1.95 }
theta0 = { dist = "uniform", low = -0.2, high = 0.2 }
noise_theta = { dist = "uniform", low = 0.0, high = 0.005 }
delay_steps = { dist = "integers", low = 0, high = 2 }
thrust_max = { dist = "uniform", low = 250.0, high = 400.0 }
pushes = 1
push_force = { dist = "normal", mean = 0.0, std = 250.0, low = -450.0, high = 450.0 }
push_duration = { dist = "uniform", low = 0.1, high = 0.4 }
push_time = { dist = "uniform", low = 0.2, high = 1.0 }

[montecarlo]
samples = 6
seed = 11
t_end = 2.0
chunk_size = 3
"""
