"""Test controllers for the engine tests, built directly as DiscreteLinearForm.

A discrete LQR on the ZOH model (scipy's DARE), independent of the controllers package, so
the engine is tested on its own.
"""

from __future__ import annotations

from collections import deque

import numpy as np
from scipy.linalg import solve_discrete_are

from segctrl.controllers.base import Controller, DiscreteLinearForm, InputLimits, LinearController
from segctrl.linearization import linearize
from segctrl.params import TransporterParams

Q_DEFAULT = np.diag([1.0, 1.0, 100.0, 10.0])
R_DEFAULT = np.array([[1e-4]])


def dlqr_gain(params: TransporterParams | None = None, dt: float = 0.01, Q=Q_DEFAULT, R=R_DEFAULT) -> np.ndarray:
    """K (1, 4) of the discrete LQR u = -K x on F_T."""
    model = linearize(params or TransporterParams()).discretize(dt).select_inputs("F_T")
    A, B = model.A, model.B
    P = solve_discrete_are(A, B, Q, R)
    return np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)


class StateFeedback(LinearController):
    """u = [F_T, beta] = u0 + [-K (x - [0, r, 0, 0]), 0]: static gain, speed reference on x_dot."""

    name = "test_lqr"

    def __init__(self, K: np.ndarray, *, dt: float = 0.01, limits: InputLimits | None = None,
                 u0=(0.0, 0.0)) -> None:
        K = np.asarray(K, dtype=float).reshape(4)
        self.K_ = K
        self.dt = dt
        self.limits = limits or InputLimits()
        Dc = np.zeros((2, 5))
        Dc[0, :4] = -K
        Dc[0, 4] = K[1]
        self.form_ = DiscreteLinearForm(Ac=np.zeros((0, 0)), Bc=np.zeros((0, 5)), Cc=np.zeros((2, 0)),
                                        Dc=Dc, u0=np.asarray(u0, dtype=float), dt=dt)


class SpeedPI(LinearController):
    """State feedback plus an integrator on the speed error (LQI-like), with anti-windup."""

    name = "test_lqi"

    def __init__(self, K: np.ndarray, ki: float, *, dt: float = 0.01, aw: float = 0.0,
                 limits: InputLimits | None = None, bz: float = 0.0) -> None:
        K = np.asarray(K, dtype=float).reshape(4)
        self.dt = dt
        self.limits = limits or InputLimits()
        # z' = z + dt (r - x_dot);  F = -K x + ki z
        Bc = np.zeros((1, 5))
        Bc[0, 1], Bc[0, 4] = -dt, dt
        Dc = np.zeros((2, 5))
        Dc[0, :4] = -K
        Cc = np.array([[ki], [0.0]])
        Aw = np.array([[aw, 0.0]])
        self.form_ = DiscreteLinearForm(Ac=np.eye(1), Bc=Bc, Cc=Cc, Dc=Dc, u0=np.zeros(2), dt=dt, Aw=Aw,
                                        bz=np.array([bz]))


class StepOnly(Controller):
    """A controller seen through ``reset``/``step`` only (no linear form): the engine steps it run by run.

    The one wrapper the tests use to drive the engine's per-run (MPC) path with a linear controller.
    It also records what the controller itself returned: the engine clips its inputs to the
    actuator limits before it records them, so a bound asserted on the engine's record holds
    whatever the controller does; assert bounds on :meth:`outputs` instead.

    Attributes
    ----------
    runs_ : deque of list of ndarray
        Per run (each :meth:`reset` starts one), a copy of every ``inner.step`` return value
        [F_T, beta] (N, rad), in order; the last :data:`KEEP_RUNS` runs only (a Monte Carlo
        campaign through this wrapper does not pile up every sample's outputs).
    """

    KEEP_RUNS = 64

    def __init__(self, inner: Controller, *, name: str = "step_only") -> None:
        self.inner = inner
        self.name = name
        self.dt = inner.dt
        self.limits, self.limits_ = inner.limits, inner.limits_
        self.runs_: deque[list[np.ndarray]] = deque(maxlen=self.KEEP_RUNS)

    def reset(self) -> None:
        self.inner.reset()
        self.runs_.append([])

    def step(self, y, t, r=0.0):
        u = self.inner.step(y, t, r)
        if not self.runs_:
            self.runs_.append([])
        self.runs_[-1].append(np.array(u, dtype=float, copy=True).reshape(2))
        return u

    def set_rider_lean(self, lean: float) -> None:
        self.inner.set_rider_lean(lean)

    def outputs(self, run: int = -1) -> np.ndarray:
        """The controller's own outputs of one run (the last by default), shape (steps, 2).

        Runs are counted among those with at least one step (a reset without a step is none).
        """
        runs = [r for r in self.runs_ if r]
        rows = runs[run] if runs else []
        return np.array(rows, dtype=float).reshape(-1, 2)
