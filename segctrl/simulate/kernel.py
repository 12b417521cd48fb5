r"""The numpy batch kernel: sampled-data closed loops of n runs, vectorized over runs.

One time loop over controller samples, everything inside it array code over the n runs
of a chunk -- no Python loop over runs. Each controller interval of length ``dt``:

1. measure the plant's four canonical states, add the run's noise, push into the delay
   ring and read the sample the controller sees;
2. the controller (a :class:`LinearPolicy` from a :class:`DiscreteLinearForm`, or a
   :class:`StepPolicy` calling ``controller.step``) gives the command u;
3. a thrust dither (``KernelSetup.dither``, an identification excitation) is added to the
   command's F_T; the actuator clips it to the rate limit (from the previous applied input; no rate limit
   at the first sample, where the actuator starts at the first command) and then to the
   magnitude limits; the anti-windup sees ``u_sat - u`` (u with the dither), an estimator the
   applied ``u_sat`` (:meth:`Policy.known_input`);
4. the rider's lean is added to beta and the plant is integrated over ``dt`` in ``n_sub``
   fixed RK4 substeps with the input held (ZOH), the push at its substep average; a rider in
   the loop (``KernelSetup.rider``, :mod:`segctrl.rider.batch`) perceives the true state and
   leans anew at every substep (his delay read between substeps), so the input is then held
   per substep and the compiled interval integrators (which hold it over the interval) are off;
5. after every substep, a run whose |theta| reached pi/2 is marked tipped at the
   interpolated crossing time and frozen there.

The same loop serves any :class:`~segctrl.plant.protocol.Plant` (its ``rhs``, ``step``,
``measure`` and ``monitor``); :class:`IdealBatchRHS` is the ideal plant's fast form with its
constants precomputed (``IdealPlant.kernel_form``). The numba kernel
(:mod:`segctrl.simulate.kernel_numba`) implements exactly this loop for the ideal plant and
linear controllers. Tip detection (the interpolated crossing of |theta| = TIP_ANGLE inside a
substep, then the run frozen) is :func:`tip_crossing`, the one numpy copy of it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from segctrl.constants import TIP_ANGLE
from segctrl.errors import ControllerError
from segctrl.plant.ideal_batch import IdealBatchRHS
from segctrl.sensors.reading import SensorReader
from segctrl.simulate import metrics as M
from segctrl.simulate.noise import normal_noise

__all__ = ["ConstantPolicy", "IdealBatchRHS", "KernelSetup", "LinearPolicy", "Policy", "StepPolicy", "run_numpy",
           "tip_crossing"]


@dataclass
class KernelSetup:
    """Everything a kernel needs for one chunk of n runs (arrays already per run).

    Attributes
    ----------
    dt : float
        Controller sample time (s).
    n_sub : int
        RK4 substeps per sample.
    n_steps : int
        Number of controller intervals K (t_end = K dt).
    s0 : ndarray of shape (n, ns)
        Initial plant states.
    r_grid : ndarray of shape (n, K + 1)
        Speed command at the samples (m/s).
    lean_grid : ndarray of shape (K + 1,)
        Rider lean at the samples (rad), added to beta.
    push_force, push_duration, push_time : ndarray of shape (n, P)
    noise_std : ndarray of shape (n, 4)
    noise_seed, delay : ndarray of int of shape (n,)
    limits : ndarray of shape (n, 4)
        [thrust_max, beta_max, thrust_rate_max, beta_rate_max] (N, rad, N/s, rad/s).
    band : float
        Settling band on |theta| (rad).
    track_start : ndarray of int of shape (n,), optional
        First sample of each run counted in the speed-tracking error (the last change of the
        speed command plus the tracking settle time); ``n_steps + 1`` (never) for a run without
        a speed command. None: no run is tracked.
    sensors : ndarray of shape (n, len(SENSOR_COLUMNS)), optional
        Per-run sensor parameters (:meth:`segctrl.sensors.SensorSet.table`): the controller then
        sees the sensor vector [encoder, gyro, accel_t, accel_n] (:mod:`segctrl.sensors`) instead
        of the four states plus ``noise_std`` (which is then not used). None: the states.
    settle_start : ndarray of int of shape (n,), optional
        First sample of each run's settling window (its last disturbance plus the settle time,
        :meth:`segctrl.simulate.scenario.BatchScenario.settle_start`); None: never.
    hold_start : int
        The sample whose |x_dot| the speed growth over the run's last ``runaway_hold`` starts
        from; -1: none.
    rider : RiderBatch, optional
        A rider in every run (:class:`segctrl.rider.batch.RiderBatch`, stepped at the substeps): his
        lean is added to beta beside ``lean_grid``, and the speed error and its tracking are of his
        wish (capped to the vehicle's top speed) instead of ``r_grid`` and ``track_start``. None: no rider.
    dither : ndarray of shape (n, K + 1), optional
        Thrust dither (N) added to the command's F_T at each sample, before the actuator's limits
        (:meth:`segctrl.simulate.scenario.BatchScenario.dither_on_grid`). None: none.
    """

    dt: float
    n_sub: int
    n_steps: int
    s0: NDArray[np.float64]
    r_grid: NDArray[np.float64]
    lean_grid: NDArray[np.float64]
    push_force: NDArray[np.float64]
    push_duration: NDArray[np.float64]
    push_time: NDArray[np.float64]
    noise_std: NDArray[np.float64]
    noise_seed: NDArray[np.int64]
    delay: NDArray[np.int64]
    limits: NDArray[np.float64]
    band: float
    track_start: NDArray[np.int64] | None = None
    sensors: NDArray[np.float64] | None = None
    settle_start: NDArray[np.int64] | None = None
    hold_start: int = -1
    rider: Any = None
    dither: NDArray[np.float64] | None = None

    def settle_start_or_never(self) -> NDArray[np.int64]:
        """``settle_start``, or ``n_steps + 1`` for every run when it is None."""
        if self.settle_start is None:
            return np.full(self.n, self.n_steps + 1, dtype=np.int64)
        return np.asarray(self.settle_start, dtype=np.int64)

    def track_start_or_never(self) -> NDArray[np.int64]:
        """``track_start``, or ``n_steps + 1`` for every run when it is None."""
        if self.track_start is None:
            return np.full(self.n, self.n_steps + 1, dtype=np.int64)
        return np.asarray(self.track_start, dtype=np.int64)

    @property
    def n(self) -> int:
        return int(self.s0.shape[0])


class Policy:
    """What the kernel's loop asks of a controller policy for n runs; the optional steps default to nothing.

    A policy gives the command of every run (:meth:`command`) after :meth:`reset`; the
    defaults below make :meth:`update` (controller state after the actuator), :meth:`take`
    (restrict to some runs) and :meth:`set_rider_lean` (a measured disturbance) optional.
    """

    #: The policy asks the engine to integrate each chunk's sample interval with the compiled
    #: integrator of the ideal plant (the batched MPCs, whose own step is compiled too).
    compiled_interval: bool = False
    #: The policy reads the rider's lean (:meth:`set_rider_lean`), one for all its runs: under riders,
    #: each leaning his own, the engine steps its runs one at a time (the batched MPCs).
    measures_lean: bool = False

    def reset(self, n: int) -> None:
        """Start n runs."""

    def command(self, w: NDArray[np.float64], t: float) -> NDArray[np.float64]:  # pragma: no cover - abstract
        """Commands u (n, 2) from w = [y, r] (n, 5) at time t (s)."""
        raise NotImplementedError

    def update(self, w: NDArray[np.float64], u: NDArray[np.float64], u_sat: NDArray[np.float64]) -> None:
        """Advance the controller state(s) after the actuator limited u to u_sat."""

    def take(self, idx: NDArray[np.int64]) -> Policy:
        """The policy of runs ``idx`` only."""
        return self

    def known_input(self, extra: NDArray[np.float64]) -> None:
        """The input (n, 2) added to this sample's command before the actuator (a thrust dither), told
        before :meth:`update`: the ``u`` of :meth:`update` includes it. A policy whose state predicts with
        the applied input through its anti-windup term (an estimator joined into a linear form) uses it."""

    def set_rider_lean(self, lean: float) -> None:
        """The rider's lean (rad) at this sample, before :meth:`command`."""

    def set_rider_leans(self, lean: NDArray[np.float64]) -> None:
        """Each run's rider lean (n,) (rad) at this sample, before :meth:`command` (a rider in the loop:
        one per run). By default the first run's to :meth:`set_rider_lean`: right for one run (n = 1)
        and for a policy that does not measure the lean; a policy that measures it in n > 1 runs at once
        overrides this (the engine steps the batched MPCs one run at a time under riders instead)."""
        if lean.size:
            self.set_rider_lean(float(lean[0]))

    def set_upright(self, alive: NDArray[np.bool_]) -> None:
        """Which runs are still upright (n,), before :meth:`command`: a tipped run's command is not
        applied, so a costly policy may skip it."""

    def tilt_back(self) -> NDArray[np.float64] | None:
        """Each run's platform tilt-back (n,) (rad, nose up) after :meth:`command`; None: no pushback
        (:mod:`segctrl.simulate.pushback`)."""
        return None

    def on_states(self, wrap: Callable[[Policy], Policy]) -> Policy:
        """This policy with ``wrap`` applied where the states [x, x_dot, theta, theta_dot] are seen.

        By default the policy is fed the states itself, and the result is ``wrap(self)``. A policy that
        estimates them from sensors first (:class:`~segctrl.estimation.batch.EstimatedPolicy`) wraps the
        state feedback it feeds instead: a law on the states, such as the pushback
        (:func:`segctrl.simulate.pushback.with_pushback`), then runs on the estimates, as firmware does.
        """
        return wrap(self)


class LinearPolicy(Policy):
    """Runs a :class:`DiscreteLinearForm` on n controller states at once."""

    def __init__(self, form: Any) -> None:
        self.form = form
        self.AcT, self.BcT, self.CcT, self.DcT = form.Ac.T, form.Bc.T, form.Cc.T, form.Dc.T
        self.AwT, self.u0 = form.Aw.T, form.u0
        self.has_aw = bool(np.any(form.Aw != 0))
        self.bz = form.bz  # constant term of the state update (a PID's setpoint)
        self.has_bz = self.bz is not None and bool(np.any(self.bz != 0))
        # an estimator joined into the form (EstimatorForm.combine) takes the applied input through the
        # anti-windup rows of its states: those rows also see a known input added to the command
        n_ctrl = int(form.meta.get("controller_states", form.Aw.shape[0])) if "estimator_states" in form.meta \
            else form.Aw.shape[0]
        aw_known = np.array(form.Aw, dtype=float)
        aw_known[:n_ctrl] = 0.0
        self.AwT_known = aw_known.T
        self.extra: NDArray[np.float64] | None = None

    def reset(self, n: int) -> None:
        self.z = np.tile(self.form.z0, (n, 1))

    def take(self, idx: NDArray[np.int64]) -> LinearPolicy:
        out = LinearPolicy(self.form)
        out.z = self.z[idx]
        return out

    def known_input(self, extra: NDArray[np.float64]) -> None:
        self.extra = extra

    def command(self, w: NDArray[np.float64], t: float) -> NDArray[np.float64]:
        u = w @ self.DcT + self.u0
        if self.z.shape[1]:
            u = u + self.z @ self.CcT
        return u

    def update(self, w: NDArray[np.float64], u: NDArray[np.float64], u_sat: NDArray[np.float64]) -> None:
        if self.z.shape[1]:
            z = self.z @ self.AcT + w @ self.BcT
            if self.has_aw:
                z += (u_sat - u) @ self.AwT
                if self.extra is not None:  # the estimator's rows: the applied input, the known one in it
                    z += self.extra @ self.AwT_known
                    self.extra = None
            if self.has_bz:
                z += self.bz
            self.z = z


class ConstantPolicy(Policy):
    """A constant input per run, u (n, 2) = [F_T, beta] (N, rad): the open loop of n runs."""

    def __init__(self, u: NDArray[np.float64]) -> None:
        self.u = np.array(u, dtype=float).reshape(-1, 2)

    def reset(self, n: int) -> None:
        if n != self.u.shape[0]:
            raise ValueError(f"ConstantPolicy holds {self.u.shape[0]} inputs, not {n}")

    def command(self, w: NDArray[np.float64], t: float) -> NDArray[np.float64]:
        return self.u.copy()

    def take(self, idx: NDArray[np.int64]) -> ConstantPolicy:
        return ConstantPolicy(self.u[idx])


class StepPolicy(Policy):
    """Calls ``controller.step(y, t, r)`` (one run: n must be 1)."""

    def __init__(self, controller: Any) -> None:
        self.controller = controller

    def reset(self, n: int) -> None:
        if n != 1:
            raise ValueError("StepPolicy runs one closed loop at a time")
        self.controller.reset()

    def set_rider_lean(self, lean: float) -> None:
        """Tell the controller the rider's lean (rad) before its step (a measured disturbance)."""
        self.controller.set_rider_lean(lean)

    def command(self, w: NDArray[np.float64], t: float) -> NDArray[np.float64]:
        u = np.asarray(self.controller.step(w[0, :4].copy(), t, float(w[0, 4])), dtype=float).reshape(1, 2)
        if not np.all(np.isfinite(u)):
            raise ControllerError(f"controller {self.controller.name!r} returned a non-finite "
                                  f"input {u[0].tolist()} at t = {t:.4f} s")
        return u

    def update(self, w: NDArray[np.float64], u: NDArray[np.float64], u_sat: NDArray[np.float64]) -> None:
        """Tell the controller the input the actuators applied (:meth:`Controller.applied`)."""
        self.controller.applied(u_sat[0].copy())

    def tilt_back(self) -> NDArray[np.float64] | None:
        """The controller's tilt-back (:meth:`Controller.tilt_back`), None without pushback."""
        return None if self.controller.pushback() is None else np.array([self.controller.tilt_back()])


def _push_average(setup: KernelSetup, ts: float, h: float) -> NDArray[np.float64]:
    t0 = setup.push_time
    overlap = np.minimum(ts + h, t0 + setup.push_duration) - np.maximum(ts, t0)
    return np.sum(setup.push_force * np.clip(overlap, 0.0, None), axis=1) / h


def tip_crossing(s: NDArray[np.float64], s_new: NDArray[np.float64], th_new: NDArray[np.float64],
                 abs_old: NDArray[np.float64], alive: NDArray[np.bool_]) -> tuple[NDArray[np.int64], Any]:
    """Runs whose step from s to s_new crossed |theta| = TIP_ANGLE, and where.

    A run crossed when ``|th_new| >= TIP_ANGLE`` (NaN counts as tipped). Its crossing is
    located by linear interpolation of |theta| between ``abs_old`` and ``|th_new|``, at the
    fraction ``frac`` in [0, 1] of the step, and its row of ``s_new`` is replaced by the
    state interpolated there (in place).

    Returns
    -------
    idx : ndarray of int
        The runs that crossed (alive ones only).
    frac : ndarray of shape idx.shape
        Fraction of the step at the crossing.
    """
    crossed = alive & ~(np.abs(th_new) < TIP_ANGLE)
    if not crossed.any():
        return np.empty(0, dtype=np.int64), np.empty(0)
    idx = np.flatnonzero(crossed)
    denom = np.abs(th_new[idx]) - abs_old[idx]
    frac = np.where(np.isfinite(denom) & (denom > 0), (TIP_ANGLE - abs_old[idx]) / np.where(
        denom > 0, denom, 1.0), 1.0)
    frac = np.clip(frac, 0.0, 1.0)
    s_new[idx] = s[idx] + frac[:, None] * (s_new[idx] - s[idx])
    return idx, frac


def true_state(plant: Any, s: NDArray[np.float64], measured: NDArray[np.float64]) -> NDArray[np.float64]:
    """The true [x, x_dot, theta, theta_dot] of states s (:meth:`Plant.canonical`: for the slip plant
    the base on the ground, not the wheel encoder); ``measured`` itself when the plant measures the
    truth (``measures_truth``), so that no copy is made."""
    return measured if plant.measures_truth else np.asarray(plant.canonical(s), dtype=float)


def _single_run_interval(plant: Any, policy: Any, n: int) -> Any:
    """The compiled one-interval integrator for one stepped run on the ideal plant, or None."""
    if n != 1 or not isinstance(plant, IdealBatchRHS) or not isinstance(policy, StepPolicy):
        return None
    try:
        from segctrl.simulate.interval_numba import ideal_interval
    except ImportError:  # numba not installed: the numpy substeps
        return None
    return ideal_interval


def _chunk_interval(plant: Any, policy: Any) -> Any:
    """The compiled interval integrator of every run of a chunk on the ideal plant, for a policy that
    asks for it (``compiled_interval = True``: the batched MPC), or None."""
    if not policy.compiled_interval or not isinstance(plant, IdealBatchRHS):
        return None
    try:
        from segctrl.simulate.interval_numba import ideal_intervals
    except ImportError:  # numba not installed: the numpy substeps
        return None
    return ideal_intervals


#: With ``compact``, every COMPACT_EVERY samples the runs still upright are gathered when fewer
#: than COMPACT_FRACTION of the working set are (tipped runs then cost nothing).
COMPACT_EVERY, COMPACT_FRACTION = 200, 0.6


def run_numpy(setup: KernelSetup, plant: Any, policy: Any, *, record: bool = False,
              compact: bool = False) -> dict[str, Any]:
    """Run n closed loops; returns ``raw`` accumulators, final states and optional trajectories.

    Parameters
    ----------
    setup : KernelSetup
    plant : IdealBatchRHS or Plant
        Anything with ``step(s, u, push, h)``, ``measure(s)`` and ``monitor(n)``.
    policy : LinearPolicy or StepPolicy
    record : bool
        Keep trajectories at the controller samples (NaN after a tip).
    compact : bool
        Drop tipped runs from the working set now and then (plant and policy ``take``);
        for long runs of which many tip (the open-loop sweeps). Applies only without
        ``record``, noise, delay and pushes.

    Returns
    -------
    dict
        ``raw`` (n, N_RAW), ``s_final`` (n, ns), and with ``record``: ``states`` (n, K+1, 4),
        ``inputs`` (n, K+1, 2), ``measurements`` (n, K+1, 4), ``plant_states`` (n, K+1, ns);
        ``extra``: the plant monitor's metrics (and, for a plant whose sensors are not its true
        state, ``final_x_meas``/``final_speed_meas``: what they read at the end), ``monitor``: the
        monitor itself. ``states``, ``final_x``, ``final_speed`` and ``max_speed`` are the true
        state (:func:`true_state`); ``measurements`` and the other metrics are what the plant
        measures.
    """
    n, K, dt, n_sub = setup.n, setup.n_steps, setup.dt, setup.n_sub
    h = dt / n_sub
    s = np.array(setup.s0, dtype=float)
    ns = s.shape[1]
    raw = M.new_raw(n)
    alive = np.ones(n, dtype=bool)
    rows = np.arange(n)
    D = int(setup.delay.max()) if n else 0
    ring = np.zeros((n, D + 1, 4)) if D > 0 else None
    any_noise = bool(np.any(setup.noise_std > 0))
    lim_mag = setup.limits[:, :2]
    rate_step = setup.limits[:, 2:] * dt
    has_rate = bool(np.any(np.isfinite(rate_step)))
    has_push = setup.push_force.size > 0 and bool(np.any(setup.push_force != 0))
    push_end = setup.push_time + setup.push_duration
    track_start = setup.track_start_or_never()
    settle_start = setup.settle_start_or_never()
    sensed = setup.sensors is not None
    reader: Any = None
    if sensed:
        reader = SensorReader(setup.sensors, setup.noise_seed)  # type: ignore[arg-type]
        # the input held before the first command: no thrust, the rider's lean
        u_held = np.column_stack((np.zeros(n), np.full(n, setup.lean_grid[0])))
        push_held: Any = 0.0
    policy.reset(n)
    # a controller that measures the rider's lean (the MPCs) is told it before each step
    u_prev: NDArray[np.float64] | None = None
    traj: dict[str, NDArray[np.float64]] = {}
    if record:
        traj = {"states": np.full((n, K + 1, 4), np.nan), "inputs": np.full((n, K + 1, 2), np.nan),
                "measurements": np.full((n, K + 1, 4), np.nan)}
        if ns != 4:
            traj["plant_states"] = np.full((n, K + 1, ns), np.nan)
    y_true = plant.measure(s)
    abs_old = np.abs(y_true[:, 2])
    raw[:, M.MAX_THETA] = abs_old
    stepper = plant.step
    monitor = plant.monitor(n)
    h_run = np.full(n, h)
    # the working set: rows act of the n runs (all of them until the first compaction)
    rider = setup.rider  # the compiled intervals hold the input over the interval: not with a rider leaning
    if rider is not None:
        rider.reset()
        if record:
            traj["wish"] = np.full((n, K + 1), np.nan)
            traj["rider_lean"] = np.full((n, K + 1), np.nan)
    dither = setup.dither
    compact = compact and not record and ring is None and not any_noise and not has_push and not sensed \
        and rider is None and dither is None
    act = rows
    plant_all, s_all, raw_all, alive_all = plant, s, raw, alive
    fast = None if rider is not None else _single_run_interval(plant, policy, n)
    if fast is not None:
        consts = plant.constants(1)[0]
        pf0, pd0, pt0 = (np.ascontiguousarray(a[0], dtype=float) for a in
                         (setup.push_force, setup.push_duration, setup.push_time))
    chunk = None if fast is not None or compact or rider is not None else _chunk_interval(plant, policy)
    if chunk is not None:
        consts_n = np.ascontiguousarray(plant.constants(n))
        pfn, pdn, ptn = (np.ascontiguousarray(a, dtype=float).reshape(n, -1) for a in
                         (setup.push_force, setup.push_duration, setup.push_time))
    for k in range(K + 1):
        t = k * dt
        if compact and k % COMPACT_EVERY == COMPACT_EVERY - 1 and alive.sum() < COMPACT_FRACTION * alive.size:
            keep = np.flatnonzero(alive)
            if act is rows:
                s_all, raw_all = s.copy(), raw
            s_all[act], raw_all[act] = s, raw
            act = act[keep]
            s, raw, alive, abs_old, h_run = s[keep], raw[keep], alive[keep], abs_old[keep], h_run[keep]
            lim_mag, rate_step = lim_mag[keep], rate_step[keep]
            u_prev = None if u_prev is None else u_prev[keep]
            plant, policy = plant.take(keep), policy.take(keep)
            stepper = plant.step
            alive_all = np.zeros(n, dtype=bool)
        y_true = plant.measure(s)
        y_can = true_state(plant, s, y_true)
        out = alive & (np.abs(y_true[:, 2]) > setup.band)
        raw[out, M.LAST_OUT] = k
        if sensed:  # the sensors read the state and its accelerations under the held input
            acc = plant.rhs(s, u_held, push_held)
            y = reader.read(k, t, y_true, acc[:, 1], acc[:, 3])
        else:
            y = y_true + normal_noise(setup.noise_seed, k, setup.noise_std) if any_noise else y_true
        if ring is not None:
            ring[:, k % (D + 1)] = y
            y = ring[rows, np.maximum(k - setup.delay, 0) % (D + 1)]
        r = setup.r_grid[:, k] if act is rows else setup.r_grid[act, k]
        w = np.empty((s.shape[0], 5))
        w[:, :4] = y
        w[:, 4] = r
        if rider is not None:  # the rider perceives the true speed (his senses), leans; his lean is measured
            lean_r = rider.step(k * n_sub, t, y_can[:, 0], y_can[:, 1], alive)
            r_track, tracked = rider.tracking(t)
            policy.set_rider_leans(setup.lean_grid[k] + lean_r)
        else:
            policy.set_rider_lean(float(setup.lean_grid[k]))
        policy.set_upright(alive)
        u = policy.command(w, t)
        if rider is not None:  # the rider feels the platform tilt back under his feet
            rider.feel_tilt(policy.tilt_back())
        if dither is not None:  # the dither on the thrust command, before the actuator; the loop knows it
            extra = np.zeros_like(u)
            extra[:, 0] = dither[:, k]
            u = u + extra
            policy.known_input(extra)
        u_r = np.clip(u, u_prev - rate_step, u_prev + rate_step) if (has_rate and u_prev is not None) else u
        u_sat = np.clip(u_r, -lim_mag, lim_mag)
        policy.update(w, u, u_sat)
        if record:
            traj["states"][alive, k] = y_can[alive]
            traj["inputs"][alive, k] = u_sat[alive]
            traj["measurements"][alive, k] = y[alive]
            if ns != 4:
                traj["plant_states"][alive, k] = s[alive]
            if rider is not None:
                traj["wish"][alive, k] = rider.wish[alive]
                traj["rider_lean"][alive, k] = setup.lean_grid[k] + lean_r[alive]
        if k == K:
            break
        a = alive.astype(float)
        raw[:, M.N_SAT] += a * np.any(u_sat != u, axis=1)
        raw[:, M.N_APPLIED] += a
        raw[:, M.PEAK_F] = np.maximum(raw[:, M.PEAK_F], a * np.abs(u_sat[:, 0]))
        raw[:, M.PEAK_B] = np.maximum(raw[:, M.PEAK_B], a * np.abs(u_sat[:, 1]))
        if rider is not None:  # the speed to follow is the rider's wish (capped), on its plateaus
            r_err, tr = r_track, a * tracked
        else:
            r_err = r
            tr = a * ((track_start if act is rows else track_start[act]) <= k)
        raw[:, M.SPEED_SQ] += a * (y_can[:, 1] - r_err) ** 2  # the true speed (the slip plant's ground speed)
        raw[:, M.ENERGY] += a * u_sat[:, 0] ** 2 * dt
        raw[:, M.MAX_SPEED] = np.maximum(raw[:, M.MAX_SPEED], a * np.abs(y_can[:, 1]))
        raw[:, M.TRACK_SQ] += tr * (y_can[:, 1] - r_err) ** 2
        raw[:, M.TRACK_N] += tr
        M.accumulate_late(raw, alive, k, dt, settle_start if act is rows else settle_start[act], setup.hold_start,
                          y_can[:, 2], u_sat[:, 0], y_can[:, 1])
        u_prev = u_sat
        u_plant = u_sat.copy()
        u_plant[:, 1] += setup.lean_grid[k]
        if rider is not None:
            u_ctrl = u_plant.copy()
            u_plant[:, 1] += lean_r
        push_on = has_push and bool(np.any((setup.push_time < t + dt) & (push_end > t) & (setup.push_force != 0)))
        if sensed:  # what the accelerometer feels at the next sample: this input, the last substep's push
            u_held = u_plant
            push_held = _push_average(setup, t + (n_sub - 1) * h, h) if push_on else 0.0
        if fast is not None:  # one stepped run on the ideal plant: the interval in one compiled call
            s1, a_old, mx, tip, t_tip, d_tip = fast(s[0], float(u_plant[0, 0]), float(u_plant[0, 1]), consts,
                                                   pf0, pd0, pt0, t, h, n_sub, push_on, float(abs_old[0]))
            s = s1.reshape(1, 4)
            abs_old[0] = a_old
            raw[0, M.MAX_THETA] = max(raw[0, M.MAX_THETA], mx)
            if tip:
                raw[0, M.TIPPED], raw[0, M.TIP_TIME], raw[0, M.TIP_DIR] = 1.0, t_tip, d_tip
                alive[0] = False
                break
            continue
        if chunk is not None:  # every upright run's interval in one compiled call (same numbers per run)
            s, abs_old, mx_n, tip_n, t_tip_n, d_tip_n = chunk(
                s, np.ascontiguousarray(u_plant[:, 0]), np.ascontiguousarray(u_plant[:, 1]), consts_n, pfn, pdn,
                ptn, t, h, n_sub, push_on, abs_old, alive)
            raw[:, M.MAX_THETA] = np.maximum(raw[:, M.MAX_THETA], np.where(alive, mx_n, 0.0))
            tipped = np.flatnonzero(alive & (tip_n > 0))
            if tipped.size:
                raw[tipped, M.TIPPED] = 1.0
                raw[tipped, M.TIP_TIME] = t_tip_n[tipped]
                raw[tipped, M.TIP_DIR] = d_tip_n[tipped]
                alive = alive.copy()
                alive[tipped] = False
            if not alive.any():
                break
            continue
        push: Any = 0.0
        for j in range(n_sub):
            ts = t + j * h
            if push_on:
                push = _push_average(setup, ts, h)
            if rider is not None and j > 0:  # the rider leans at every substep (his lean at j = 0: above)
                y_sub = true_state(plant, s, plant.measure(s))
                u_plant = u_ctrl.copy()
                u_plant[:, 1] += rider.step(k * n_sub + j, ts, y_sub[:, 0], y_sub[:, 1], alive)
            s_new = stepper(s, u_plant, push, h)
            th_new = plant.measure(s_new)[:, 2]
            abs_new = np.abs(th_new)
            idx, frac = tip_crossing(s, s_new, th_new, abs_old, alive)
            h_step: Any = h
            if idx.size:
                raw[idx, M.TIPPED] = 1.0
                raw[idx, M.TIP_TIME] = ts + frac * h
                raw[idx, M.TIP_DIR] = np.where(th_new[idx] > 0, 1.0, -1.0)
                abs_new[idx] = TIP_ANGLE
                h_step = h_run.copy()
                h_step[idx] = frac * h  # a run that tipped was upright for part of the step only
            raw[:, M.MAX_THETA] = np.maximum(raw[:, M.MAX_THETA], np.where(alive, abs_new, 0.0))
            s = np.where(alive[:, None], s_new, s)
            if act is rows:
                monitor.update(s, alive, h_step, ts + h_step)
            else:  # the monitor keeps all n runs: it sees the working set at its rows
                s_all[act] = s
                alive_all[act] = alive
                h_all = np.full(n, h)
                h_all[act] = h_step
                monitor.update(s_all, alive_all, h_all, ts + h_all)
            abs_old = np.where(alive, abs_new, abs_old)
            if idx.size:
                alive = alive.copy()
                alive[idx] = False
        if sensed and rider is not None:  # the accelerometer at the next sample: the last substep's lean
            u_held = u_plant
        if not alive.any():
            break
    if act is not rows:
        s_all[act], raw_all[act] = s, raw
        s, raw, plant = s_all, raw_all, plant_all
    y_meas = plant.measure(s)
    y_fin = true_state(plant, s, y_meas)
    raw[:, M.FINAL_X] = y_fin[:, 0]
    raw[:, M.FINAL_V] = y_fin[:, 1]
    extra = monitor.result()
    if not plant.measures_truth:
        extra = {**extra, "final_x_meas": y_meas[:, 0].copy(), "final_speed_meas": y_meas[:, 1].copy()}
    return {"raw": raw, "s_final": s, "y_final": y_fin, "extra": extra, "monitor": monitor, **traj}
