"""The reference path: one closed-loop run with solve_ivp between samples.

Same sampled-data loop as :func:`segctrl.simulate.kernel.run_numpy` (noise, delay, rate and
magnitude limits, anti-windup, rider lean, metrics), but the plant is integrated over each
sample interval by ``solve_ivp`` (DOP853, rtol 1e-10, atol 1e-12 by default), with push
edges as breakpoints (the push is the exact rectangular force there, not a substep
average) and the tip |theta| = pi/2 as a terminal event. It exists to check the RK4
engine, so it shares none of its integration code.
"""

from __future__ import annotations

import itertools
from typing import Any

import numpy as np
from numpy.typing import NDArray

from segctrl.constants import TIP_ANGLE
from segctrl.simulate import metrics as M
from segctrl.simulate.kernel import KernelSetup, LinearPolicy, StepPolicy, true_state
from segctrl.simulate.noise import normal_noise

__all__ = ["run_solve_ivp"]



def _segments(setup: KernelSetup, t0: float, t1: float) -> list[tuple[float, float, float]]:
    """Sub-intervals of [t0, t1] between push edges, each with its (constant) push force (N)."""
    starts, ends, forces = setup.push_time[0], setup.push_time[0] + setup.push_duration[0], setup.push_force[0]
    edges = {t0, t1}
    for a, b in zip(starts, ends, strict=True):
        for e in (a, b):
            if t0 < e < t1:
                edges.add(float(e))
    pts = sorted(edges)
    out = []
    for a, b in itertools.pairwise(pts):
        mid = 0.5 * (a + b)
        f = float(np.sum(forces * ((starts <= mid) & (mid < ends))))
        out.append((a, b, f))
    return out


def run_solve_ivp(setup: KernelSetup, plant: Any, controller: Any, form: Any, *, rtol: float = 1e-10,
                  atol: float = 1e-12) -> dict[str, Any]:
    """One run (setup.n == 1) with solve_ivp; same outputs as ``run_numpy(..., record=True)``.

    Parameters
    ----------
    setup : KernelSetup
        A batch of one.
    plant : Plant
        Any :class:`~segctrl.plant.protocol.Plant` (``rhs``, ``measure``, ``ivp_method``).
    controller : Controller
        Stepped through its linear form if it has one (as the batch kernel does), else ``step``.
    form : DiscreteLinearForm or None
    """
    from scipy.integrate import solve_ivp

    K, dt = setup.n_steps, setup.dt
    policy: Any = LinearPolicy(form) if form is not None else StepPolicy(controller)
    policy.reset(1)
    s = np.array(setup.s0[0], dtype=float)
    raw = M.new_raw(1)
    D = int(setup.delay[0])
    ring = np.zeros((D + 1, 4))
    lim_mag, rate_step = setup.limits[0, :2], setup.limits[0, 2:] * dt
    u_prev = None
    traj = {"states": np.full((1, K + 1, 4), np.nan), "inputs": np.full((1, K + 1, 2), np.nan),
            "measurements": np.full((1, K + 1, 4), np.nan)}
    ns = s.shape[0]
    if ns != 4:
        traj["plant_states"] = np.full((1, K + 1, ns), np.nan)

    def measure(state: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.asarray(plant.measure(state[None, :]), dtype=float)[0]

    def tip_pos(t: float, st: NDArray[np.float64], *a: Any) -> float:
        return measure(st)[2] - TIP_ANGLE

    def tip_neg(t: float, st: NDArray[np.float64], *a: Any) -> float:
        return measure(st)[2] + TIP_ANGLE

    for ev in (tip_pos, tip_neg):
        ev.terminal = True  # type: ignore[attr-defined]

    def truth(state: NDArray[np.float64], measured: NDArray[np.float64]) -> NDArray[np.float64]:
        return true_state(plant, state[None, :], measured[None, :])[0]

    monitor = plant.monitor(1)  # the plant's own metrics (slip), fed at the dense points of each segment
    upright = np.ones(1, dtype=bool)
    raw[0, M.MAX_THETA] = abs(measure(s)[2])
    track_start = int(setup.track_start_or_never()[0])
    settle_start = setup.settle_start_or_never()[:1]
    one = np.ones(1, dtype=bool)
    alive = True
    for k in range(K + 1):
        t = k * dt
        y_true = measure(s)
        y_can = truth(s, y_true)
        if abs(y_true[2]) > setup.band:
            raw[0, M.LAST_OUT] = k
        y = y_true + normal_noise(setup.noise_seed, k, setup.noise_std)[0] if np.any(setup.noise_std > 0) else y_true
        ring[k % (D + 1)] = y
        y = ring[max(k - D, 0) % (D + 1)]
        r = setup.r_grid[0, k]
        w = np.append(y, r)[None, :]
        u = policy.command(w, t)[0]
        u_r = np.clip(u, u_prev - rate_step, u_prev + rate_step) if u_prev is not None else u
        u_sat = np.clip(u_r, -lim_mag, lim_mag)
        policy.update(w, u[None, :], u_sat[None, :])
        traj["states"][0, k], traj["inputs"][0, k], traj["measurements"][0, k] = y_can, u_sat, y
        if ns != 4:
            traj["plant_states"][0, k] = s
        if k == K:
            break
        raw[0, M.N_SAT] += float(np.any(u_sat != u))
        raw[0, M.N_APPLIED] += 1
        raw[0, M.PEAK_F] = max(raw[0, M.PEAK_F], abs(u_sat[0]))
        raw[0, M.PEAK_B] = max(raw[0, M.PEAK_B], abs(u_sat[1]))
        raw[0, M.SPEED_SQ] += (y_can[1] - r) ** 2  # the true speed
        raw[0, M.ENERGY] += u_sat[0] ** 2 * dt
        raw[0, M.MAX_SPEED] = max(raw[0, M.MAX_SPEED], abs(y_can[1]))
        if k >= track_start:
            raw[0, M.TRACK_SQ] += (y_can[1] - r) ** 2
            raw[0, M.TRACK_N] += 1.0
        M.accumulate_late(raw, one, k, dt, settle_start, setup.hold_start, y_can[2:3], u_sat[0:1], y_can[1:2])
        u_prev = u_sat
        u_plant = u_sat.copy()
        u_plant[1] += setup.lean_grid[k]
        for a, b, force in _segments(setup, t, t + dt):
            def rhs(tt: float, st: NDArray[np.float64], f: float = force,
                    uu: NDArray[np.float64] = u_plant) -> NDArray[np.float64]:
                return np.asarray(plant.rhs(st[None, :], uu[None, :], f), dtype=float)[0]

            n_dense = max(2, round((b - a) / (dt / setup.n_sub)) + 1)
            ivp = plant.ivp_method  # Radau for the stiff slip plant
            sol = solve_ivp(rhs, (a, b), s, method=ivp, rtol=rtol, atol=atol, events=(tip_pos, tip_neg),
                            dense_output=True)
            if sol.status < 0:  # pragma: no cover - solver failure
                raise RuntimeError(f"solve_ivp failed at t = {a:.4f} s: {sol.message}")
            t_hi = float(sol.t[-1])
            t_dense = np.linspace(a, t_hi, n_dense)
            dense = sol.sol(t_dense)
            h_dense = (t_hi - a) / (n_dense - 1)  # the dense points cover [a, t_hi]: to the tip at most
            for j in range(1, n_dense):
                monitor.update(dense[:, j][None, :], upright, h_dense, float(t_dense[j]))
            thetas = np.array([measure(col)[2] for col in dense.T])
            raw[0, M.MAX_THETA] = max(raw[0, M.MAX_THETA], float(np.max(np.abs(thetas))))
            s = sol.y[:, -1].copy()
            if sol.status == 1:  # tip event
                hit = 0 if len(sol.t_events[0]) else 1
                s = sol.y_events[hit][0].copy()
                raw[0, M.TIPPED] = 1.0
                raw[0, M.TIP_TIME] = float(sol.t_events[hit][0])
                raw[0, M.TIP_DIR] = 1.0 if hit == 0 else -1.0
                raw[0, M.MAX_THETA] = TIP_ANGLE
                alive = False
                break
        if not alive:
            break
    y_meas = measure(s)
    y_fin = truth(s, y_meas)
    raw[0, M.FINAL_X], raw[0, M.FINAL_V] = y_fin[0], y_fin[1]
    extra = monitor.result()
    if not plant.measures_truth:
        extra = {**extra, "final_x_meas": y_meas[None, 0].copy(), "final_speed_meas": y_meas[None, 1].copy()}
    return {"raw": raw, "s_final": s[None, :], "y_final": y_fin[None, :], "extra": extra, **traj}
