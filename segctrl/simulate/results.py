"""Closed-loop results: one run (:class:`ClosedLoopResult`) and a batch (:class:`BatchResult`)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from segctrl.errors import SegctrlError
from segctrl.plant.ideal import INPUT_NAMES, STATE_NAMES
from segctrl.plotting.closedloop import plot_closed_loop
from segctrl.sensors.model import SENSOR_CHANNELS
from segctrl.simulate.metrics import METRIC_NAMES
from segctrl.simulate.scenario import BatchScenario, Scenario
from segctrl.simulate.timeseries import TimeSeriesTable
from segctrl.simulate.verdict import VerdictCriteria, verdict, verdict_arrays

__all__ = ["MEASUREMENT_NAMES", "SENSOR_MEASUREMENT_NAMES", "BatchResult", "ClosedLoopResult", "measurement_names"]

#: The columns of what the controller saw when it feeds back the states (plus the scenario's noise).
MEASUREMENT_NAMES: tuple[str, ...] = tuple(f"{n}_meas" for n in STATE_NAMES)
#: The columns of what it saw through sensors: the raw sensor vector, under the sensors' own channel
#: names (:data:`segctrl.sensors.model.SENSOR_CHANNELS`: encoder m, gyro rad/s, accel_t and accel_n m/s^2).
SENSOR_MEASUREMENT_NAMES: tuple[str, ...] = tuple(name for name, _ in SENSOR_CHANNELS)


def measurement_names(sensed: bool) -> tuple[str, ...]:
    """The measurement columns of a run: the sensor channels when the controller measures through
    sensors (``sensed``), else the measured states ``x_meas``, ..."""
    return SENSOR_MEASUREMENT_NAMES if sensed else MEASUREMENT_NAMES


def _metric_value(v: Any) -> Any:
    if isinstance(v, (np.bool_, bool)):
        return bool(v)
    if isinstance(v, (np.integer,)):
        return int(v)
    return float(v)


@dataclass(frozen=True)
class ClosedLoopResult(TimeSeriesTable):
    """One closed-loop run on the plant, sampled at the controller instants.

    Attributes
    ----------
    t : ndarray of shape (k,)
        Sample times (s); a tipped run ends with the tip instant.
    states : ndarray of shape (k, 4)
        True [x, x_dot, theta, theta_dot] (m, m/s, rad, rad/s).
    inputs : ndarray of shape (k, 2)
        Actuator output [F_T, beta] (N, rad) after the limits, held over the next interval
        (the rider's lean is in ``lean``, not in ``inputs``).
    measurements : ndarray of shape (k, 4)
        What the controller saw (noisy, delayed): the states, or through sensors the raw sensor
        vector (its columns ``measurement_names``).
    reference : ndarray of shape (k,)
        Speed command (m/s).
    lean : ndarray of shape (k,)
        Rider lean added to beta (rad).
    metrics : dict
        Scalar metrics (see :mod:`segctrl.simulate.metrics`).
    controller : str
        Controller name.
    limits : tuple of 4 floats
        [thrust_max, beta_max, thrust_rate_max, beta_rate_max] used (N, rad, N/s, rad/s).
    plant_states : ndarray of shape (k, ns) or None
        The plant's own state where it has more than the four canonical states.
    method : str
        "rk4" or "solve_ivp".
    wish : ndarray of shape (k,) or None
        The rider's wished speed (m/s) with a rider in the loop (his lean is in ``lean``); else None.
    """

    t: NDArray[np.float64]
    states: NDArray[np.float64]
    inputs: NDArray[np.float64]
    measurements: NDArray[np.float64]
    reference: NDArray[np.float64]
    lean: NDArray[np.float64]
    metrics: dict[str, Any]
    controller: str = "controller"
    limits: tuple[float, float, float, float] = (400.0, 0.35, float("inf"), float("inf"))
    plant_states: NDArray[np.float64] | None = None
    method: str = "rk4"
    dt: float = 0.01
    state_names: tuple[str, ...] = STATE_NAMES
    input_names: tuple[str, ...] = INPUT_NAMES
    measurement_names: tuple[str, ...] = MEASUREMENT_NAMES
    scenario: Any = None
    tracks_speed: bool = True
    speed_note: str = ""
    wish: NDArray[np.float64] | None = None

    @property
    def tipped(self) -> bool:
        """True if the rider tipped."""
        return bool(self.metrics["tipped"])

    def verdict(self) -> dict[str, Any]:
        """The run's verdict (:func:`segctrl.simulate.verdict.verdict`): ``upright``, ``overspeed``,
        ``runaway``, ``speed_tracking_rms``, ``settled``, ``ok``, ``failed`` and ``warnings``."""
        scenario = self.scenario if self.scenario is not None else Scenario()
        commanded = bool(BatchScenario.from_scenario(scenario).commanded[0])
        return verdict(self.metrics, VerdictCriteria.of(scenario), commanded=commanded,
                       tracks_speed=self.tracks_speed, controller=self.controller, note=self.speed_note,
                       wished=scenario.rider is not None)

    def verdict_flags(self) -> dict[str, bool]:
        """The run's verdict as the batch's flags (:func:`segctrl.simulate.verdict.verdict_arrays`):
        ``upright``, ``overspeed``, ``runaway``, ``tracking_failed``, ``not_settled``,
        ``settle_unjudged``, ``unstable_loop`` and ``ok``, as bools (what a campaign stores as 0/1)."""
        scenario = self.scenario if self.scenario is not None else Scenario()
        commanded = bool(BatchScenario.from_scenario(scenario).commanded[0])
        flags = verdict_arrays(self.metrics, VerdictCriteria.of(scenario), commanded, self.tracks_speed)
        return {k: bool(v) for k, v in flags.items()}

    @property
    def ok(self) -> bool:
        """The whole verdict: upright, no overspeed or runaway, tracking the speed command if one is
        given, settled, and a stable loop where it is linear."""
        return bool(self.verdict()["ok"])

    def summary(self) -> dict[str, Any]:
        """JSON-ready metrics (NaN as None), the verdict, controller, method and t_end."""
        out: dict[str, Any] = {"controller": self.controller, "method": self.method}
        out.update({k: _metric_value(v) for k, v in self.metrics.items()})
        for k, v in list(out.items()):  # a metric not evaluated (speed tracking, settling, loop poles): null
            if isinstance(v, float) and np.isnan(v):
                out[k] = None
        out.update(self.verdict())
        out["t_end"] = float(self.t[-1])
        return out

    def _columns(self) -> dict[str, NDArray[np.float64]]:
        """t, states, inputs, then rider_lean, speed_command, with a rider ``rider_wish`` (m/s), and the
        measurements (``theta_meas``, ...; through sensors ``encoder``, ``gyro``, ``accel_t``, ``accel_n``)."""
        data = super()._columns()
        data["rider_lean"] = self.lean
        data["speed_command"] = self.reference
        if self.wish is not None:
            data["rider_wish"] = self.wish
        data.update({n: self.measurements[:, i] for i, n in enumerate(self.measurement_names)})
        return data

    def plot(self, path: str | None = None, *, ax: Any = None, title: str | None = None) -> Any:
        """Time responses with the actuator limits drawn (:func:`segctrl.plotting.closedloop.plot_closed_loop`).

        Parameters
        ----------
        path : str, optional
            Where to save (PNG/SVG from the suffix), atomically.
        ax : Axes or sequence of 4 Axes, optional
            Panels [theta (rad), speed (m/s), F_T (N), beta (rad)]; one Axes draws theta(t) only.
        title : str, optional
            The controller by default.

        Returns
        -------
        Figure, or the Axes when one Axes is given
        """
        return plot_closed_loop(self, ax=ax, path=path, title=title)


@dataclass
class BatchResult:
    """Metrics of n closed-loop runs, and optionally their trajectories.

    Attributes
    ----------
    metrics : dict of ndarray of shape (n,)
        See :mod:`segctrl.simulate.metrics`.
    scenario : BatchScenario
        The runs' scenarios.
    params : TransporterParams or BatchParams
        The runs' transporters.
    controller : str
    engine : str
        "numpy", "numba", "step" (per-run controller.step) or "batch" (a controller's own
        batch policy for all runs of a chunk, the linear MPC's).
    elapsed_s : float
        Wall time of the batch (s).
    t : ndarray of shape (K + 1,) or None
        Sample times (s), with ``keep_trajectories``.
    states, inputs, measurements : ndarray of shape (n, K + 1, 4 | 2 | 4) or None
        Trajectories (NaN after a tip), with ``keep_trajectories``.
    reference : ndarray of shape (n, K + 1) or None
    lean : ndarray of shape (K + 1,) or None
    wish, rider_lean : ndarray of shape (n, K + 1) or None
        With riders (and ``keep_trajectories``): each run's wished speed (m/s) and lean (rad, the
        scenario's lean included).
    """

    metrics: dict[str, NDArray[Any]]
    scenario: Any
    params: Any
    controller: str = "controller"
    engine: str = "numpy"
    elapsed_s: float = 0.0
    dt: float = 0.01
    t: NDArray[np.float64] | None = None
    states: NDArray[np.float64] | None = None
    inputs: NDArray[np.float64] | None = None
    measurements: NDArray[np.float64] | None = None
    reference: NDArray[np.float64] | None = None
    lean: NDArray[np.float64] | None = None
    limits: NDArray[np.float64] | None = None
    extra: dict[str, Any] = field(default_factory=dict)
    tracks_speed: bool = True
    wish: NDArray[np.float64] | None = None
    rider_lean: NDArray[np.float64] | None = None
    measurement_names: tuple[str, ...] = MEASUREMENT_NAMES

    def verdict(self) -> dict[str, NDArray[np.bool_]]:
        """Per-run verdict arrays (n,): ``upright``, ``overspeed``, ``runaway``, ``tracking_failed``,
        ``not_settled``, ``settle_unjudged``, ``unstable_loop``, ``ok``
        (:func:`segctrl.simulate.verdict.verdict_arrays`)."""
        return verdict_arrays(self.metrics, VerdictCriteria.of(self.scenario), self.scenario.commanded,
                              self.tracks_speed)

    @property
    def ok_fraction(self) -> float:
        """Fraction of runs whose whole verdict is ok."""
        return float(np.mean(self.verdict()["ok"]))

    @property
    def n(self) -> int:
        """Number of runs."""
        return int(np.size(self.metrics["tipped"]))

    def __len__(self) -> int:
        return self.n

    @property
    def upright_fraction(self) -> float:
        """Fraction of runs that did not tip."""
        return float(np.mean(~np.asarray(self.metrics["tipped"], dtype=bool)))

    @property
    def runs_per_s(self) -> float:
        """Runs per second of wall time."""
        return self.n / self.elapsed_s if self.elapsed_s > 0 else float("inf")

    def to_pandas(self) -> Any:
        """One row per run: scenario columns (theta0, x_dot0, slope, noise_seed, delay_steps),
        the transporter's rider_mass when it varies, and every metric."""
        import pandas as pd

        sc = self.scenario
        data: dict[str, Any] = {"run": np.arange(self.n), "theta0": sc.theta0, "x_dot0": sc.x_dot0,
                                "slope": sc.slope, "noise_seed": sc.noise_seed, "delay_steps": sc.delay_steps}
        for name in ("rider_mass", "base_mass", "com_height", "rider_inertia"):
            v = np.asarray(getattr(self.params, name))
            if v.ndim:
                data[name] = np.broadcast_to(v, (self.n,))
        for name in METRIC_NAMES:
            data[name] = self.metrics[name]
        return pd.DataFrame(data)

    def run(self, i: int) -> ClosedLoopResult:
        """Run ``i`` as a :class:`ClosedLoopResult` (needs ``keep_trajectories=True``)."""
        if self.states is None or self.t is None:
            raise SegctrlError("BatchResult.run: trajectories were not kept (keep_trajectories=False)")
        keep = np.isfinite(self.states[i, :, 2])
        lim = self.limits[i] if self.limits is not None else (400.0, 0.35, np.inf, np.inf)
        return ClosedLoopResult(
            t=self.t[keep], states=self.states[i, keep], inputs=self.inputs[i, keep],
            measurements=self.measurements[i, keep], reference=self.reference[i, keep],
            lean=(self.lean if self.rider_lean is None else self.rider_lean[i])[keep],
            metrics={k: v[i] for k, v in self.metrics.items()},
            controller=self.controller, limits=tuple(float(x) for x in lim), dt=self.dt,
            scenario=self.scenario.scenario(i), tracks_speed=self.tracks_speed,
            wish=None if self.wish is None else self.wish[i, keep], measurement_names=self.measurement_names)
