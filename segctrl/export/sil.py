r"""Software in the loop: the generated C controller, compiled, on the nonlinear plant beside the Python one.

For a design, :func:`run_sil` generates the C library (:mod:`segctrl.export.c_linear`),
compiles it into a shared library with the system C compiler and loads it
(:class:`~segctrl.export.build.CompiledController`). The closed loop then runs twice per
scenario through the one engine loop (:func:`segctrl.simulate.kernel.run_numpy`), on the same
plant, setup and substeps: once with the Python controller (its
:class:`~segctrl.simulate.kernel.LinearPolicy`), once with :class:`CompiledPolicy`, whose
command is the compiled ``NAME_step`` (which applies the limits and anti-windup itself). The
scenarios are the report's tilt (0.2 rad at rest), push (30 N for 0.2 s) and ride
(0 -> 3 -> 5.5 m/s with a 120 N push), 16 s each.

Results: ``max_input_diff`` (the largest |difference| of F_T in N and of beta in rad over
all samples of all scenarios), ``max_theta_diff`` (rad), and the step costs:
``step_ns_median`` is the C step -- the median, over repeats, of the mean cost of a step when
the library replays the run's measurements in one C loop (no Python in between);
``python_step_ns_median`` the same for the controller's Python ``step`` on the same measurements.

``replay_max_input_diff`` (per scenario and overall) is the compiled controller fed the Python
loop's own measurement sequence, open loop (one C loop from reset), against the Python loop's
inputs: what the compiled step does with exactly the readings the Python one had, whether or not
the closed loops part (a controller unstable by itself -- ``controller_spectral_radius`` > 1, the
LQG's -- diverges there in any precision). ``harness_replay_diff`` is the timing loop replaying
the compiled run's own readings against that run's inputs: 0, the same code.

Targets (:data:`TARGETS`): double precision max_theta_diff and inputs <= 1e-9;
single precision max_theta_diff <= 1e-4 rad (the input difference is stated; the step is the
compensated float realization of :mod:`segctrl.export.c_float`); the linear MPC
(:mod:`segctrl.export.c_mpc`: OSQP's embedded solver with the design's settings, no polishing: a
solved QP continued to 1e-7 and 1e-9 instead) max_theta_diff <= 1e-6 rad, the input difference
stated. The Python MPC polishes its solution (and, where a first polish fails, continues to a
tighter tolerance and polishes again, and where that fails too continues to 1e-9:
:meth:`~segctrl.controllers.mpc_linear.LinearMPC._repolish`), so both apply the QP's optimum;
``tight_python`` states both differences against the Python MPC solved to 1e-10.

A loop on an estimator (a linear controller on a Kalman or complementary filter) is one
:class:`~segctrl.controllers.base.DiscreteLinearForm` on the sensor vector: both runs measure
through the design's sensors (the engine's sensor model, same seed), the compiled step takes the
readings. Its realization multiplies readings of tens of metres (the encoder on the ride) by gains
of thousands (N/m) whose products cancel, so double rounding alone differs by ~1e-10 N a sample and
the filter's integrators accumulate it: its inputs are held to 1e-9 *relative* to the largest
applied input (``max_input_diff_relative``), its pitch to the 1e-9 rad of every linear controller.
``encoder_diff_samples`` counts the samples whose encoder readings differ between the runs: a
quantized encoder turns a difference of wheel travel into one count when it crosses an edge (a
direct float transcription drifted 1e-5 to 2e-4 m and did; the compensated one does not on these
scenarios). The compiled step reads the encoder as its ``int32_t`` count (the readings' travel
divided by the travel per count, checked exact).

The nonlinear MPC (:mod:`segctrl.export.c_nmpc`: casadi's generated SQP, the same algorithm as the
Python solver) has the MPC target; ``fallbacks`` and ``cold_retries`` per scenario count the LQR
fallbacks and cold-start retries of both (they must agree).

*Random states* (the MPCs): on the scenarios neither MPC needs its LQR fallback, so SIL also steps
both controllers through a battery of random states and commands drawn inside the design's
constraint set (:func:`random_state_battery`): pitch within ``theta_max``, position within
``position_error_max`` of its reference, speed and command within +-:data:`BATTERY_SPEED` m/s,
pitch rate within +-:data:`BATTERY_PITCH_RATE` rad/s, rider lean within +-:data:`BATTERY_LEAN` rad.
The states come in pairs, each pair from a reset: the first step from rest (no rate limit, the
design's OSQP step size), the second warm started from the first, with its rate limit and its
adapted step size. Both must decide alike -- the same LQR fallbacks -- and apply inputs within
:data:`BATTERY_TARGETS` (``"random_states"`` in the result; it is part of ``passed``).

The MPCs run through ``controller.step`` on the kernel's numpy substeps
(:class:`PythonStepPolicy`) beside its compiled step, with the rider's lean passed to both.

*The linear MPC's default C* (:mod:`segctrl.export.c_qp`, ``mpc_solver="active_set"``: the condensed QP
by segctrl's dual active-set method) is compared with the Python step of the same algorithm
(:func:`segctrl.export.sil_qp.python_counterpart`), to rounding: the target ``"mpc_qp"``, inputs within
1e-9 relative (``max_input_diff_relative``: each difference over max(1, |input|)) and the pitch within
1e-9 rad on the scenarios; on the random states the same fallbacks and inputs within 1e-9 relative
(:data:`BATTERY_TARGETS_QP`), and the C's inputs within 1e-6 relative of the design's MPC solved by
OSQP to 1e-10 with polishing (``tight_max_input_diff_relative``: the QP's optimum by another solver).
``mpc_solver="osqp"`` runs the OSQP export against the design's Python MPC as before.
"""

from __future__ import annotations

import statistics
import time
from typing import Any

import numpy as np
from numpy.typing import NDArray

from segctrl.export.build import CompiledController, find_compiler
from segctrl.export.c_export import c_files, check_mpc_solver
from segctrl.export.c_linear import PRECISIONS, input_fields
from segctrl.export.common import ExportError, c_identifier, encoder_step, exportable_controller, is_sensor_loop
from segctrl.export.sil_qp import python_counterpart, relative_input_diff
from segctrl.sensors.model import SENSOR_COLUMNS
from segctrl.simulate.closedloop import single_run_setup
from segctrl.simulate.kernel import LinearPolicy, Policy, run_numpy
from segctrl.simulate.named_scenarios import named_scenarios

__all__ = ["BATTERY_STATES", "BATTERY_TARGETS", "BATTERY_TARGETS_QP", "SCENARIOS", "TARGETS", "CompiledPolicy",
           "battery_states", "random_state_battery", "run_sil", "sil_scenarios"]

#: The report's scenarios SIL runs: our name -> the report's name.
SCENARIOS: dict[str, str] = {"tilt": "tilt", "push": "push_step", "ride": "ride"}
#: precision -> (max theta difference in rad, max input difference in N / rad or None: stated only);
#: "mpc": the MPCs (OSQP's embedded solver stops at its tolerance, no polishing; casadi's SQP at its own).
TARGETS: dict[str, tuple[float, float | None]] = {"double": (1e-9, 1e-9), "single": (1e-4, None),
                                                  "mpc": (1e-6, None), "sensors": (1e-9, 1e-9), "mpc_qp": (1e-9, 1e-9)}
#: The targets whose input bound is relative to the largest applied |input| (per channel, at least 1).
RELATIVE_INPUT_TARGETS = ("sensors", "mpc_qp")
#: The random-state battery of the MPCs: its size (states, in pairs from a reset) and its bounds
#: besides the design's own (speed and command in m/s, pitch rate in rad/s, rider lean in rad).
BATTERY_STATES = 500
BATTERY_SPEED = 3.0
BATTERY_PITCH_RATE = 2.0
BATTERY_LEAN = 0.1
#: The battery's targets: thrust difference (N), lean-actuator difference (rad); the fallback
#: counts must be equal.
BATTERY_TARGETS = {"max_input_diff": 0.05, "max_input_diff_beta": 1e-4}
#: The battery's targets for the linear MPC's active-set C: against the Python step of the same algorithm
#: (relative: each difference over max(1, |input|)), and against the design's MPC on OSQP solved to 1e-10.
BATTERY_TARGETS_QP = {"max_input_diff_relative": 1e-9, "tight_max_input_diff_relative": 1e-6}


class CompiledPolicy(Policy):
    """The kernel's policy for one run whose command is the compiled ``NAME_step``."""

    def __init__(self, compiled: Any) -> None:
        self.compiled = compiled
        self.lean = 0.0

    def reset(self, n: int) -> None:
        if n != 1:
            raise ValueError("CompiledPolicy runs one closed loop at a time (the C state is static)")
        self.compiled.reset()

    def set_rider_lean(self, lean: float) -> None:
        self.lean = float(lean)

    def command(self, w: NDArray[np.float64], t: float) -> NDArray[np.float64]:
        return np.array([self.compiled.step(w[0], self.lean)], dtype=float)


class PythonStepPolicy(Policy):
    """``controller.step`` for one run, on the kernel's numpy substeps (as :class:`CompiledPolicy`;
    the engine's StepPolicy may integrate an interval in one compiled call instead)."""

    def __init__(self, controller: Any) -> None:
        self.controller = controller

    def reset(self, n: int) -> None:
        self.controller.reset()

    def set_rider_lean(self, lean: float) -> None:
        self.controller.set_rider_lean(lean)

    def command(self, w: NDArray[np.float64], t: float) -> NDArray[np.float64]:
        return np.asarray(self.controller.step(w[0, :4].copy(), t, float(w[0, 4])), dtype=float).reshape(1, 2)


def sil_scenarios() -> dict[str, Any]:
    """The report's tilt, push and ride scenarios (engine Scenario objects)."""
    report = named_scenarios()
    return {ours: report[theirs] for ours, theirs in SCENARIOS.items()}


def _diff(a: NDArray[np.float64], b: NDArray[np.float64]) -> float:
    """max |a - b| over the samples both runs reached; inf if one run ended (tipped) where the other did not."""
    fa, fb = np.isfinite(a), np.isfinite(b)
    if not np.array_equal(fa, fb):
        return float("inf")
    return float(np.max(np.abs(a[fa] - b[fa]))) if fa.any() else 0.0


def _relative(a: NDArray[np.float64], b: NDArray[np.float64]) -> float:
    """:func:`~segctrl.export.sil_qp.relative_input_diff` over the samples both runs reached; inf if one run ended
    (tipped) where the other did not."""
    fa, fb = np.isfinite(a), np.isfinite(b)
    if not np.array_equal(fa, fb):
        return float("inf")
    return relative_input_diff(a[fa], b[fa])


def _python_step_ns(controller: Any, W: NDArray[np.float64], repeats: int) -> float:
    """Median over repeats of the mean cost (ns) of the controller's Python ``step`` over the rows of W."""
    dt = controller.dt
    per = []
    for _ in range(repeats):
        controller.reset()
        t0 = time.perf_counter_ns()
        for k, row in enumerate(W):
            controller.set_rider_lean(row[5])
            controller.step(row[:4], k * dt, row[4])
        per.append((time.perf_counter_ns() - t0) / len(W))
    return float(statistics.median(per))


def battery_states(settings: Any, n: int, seed: int = 0) -> NDArray[np.float64]:
    """n random rows [x, x_dot, theta, theta_dot, speed_command, rider_lean] inside an MPC's constraint set.

    Parameters
    ----------
    settings : MPCSettings
        The MPC's settings (``theta_max`` in rad, ``position_error_max`` in m).
    n : int
        Number of rows.
    seed : int
        Seed of numpy's default generator.

    Returns
    -------
    ndarray of shape (n, 6)
        Position (m; the position reference starts at 0), speed (m/s), pitch (rad), pitch rate
        (rad/s), speed command (m/s), rider lean (rad), each uniform within its bound.
    """
    rng = np.random.default_rng(seed)
    bounds = np.array([settings.position_error_max, BATTERY_SPEED, settings.theta_max, BATTERY_PITCH_RATE,
                       BATTERY_SPEED, BATTERY_LEAN])
    return rng.uniform(-1.0, 1.0, (n, 6)) * bounds


def random_state_battery(ctrl: Any, compiled: Any, n: int = BATTERY_STATES, seed: int = 0, *,
                         active_set: bool = False, tight: Any = None) -> dict[str, Any]:
    """The MPC's Python step and its compiled step on n random states, in pairs from a reset.

    Parameters
    ----------
    ctrl : MPCBase
        The Python MPC (reset and stepped here).
    compiled : CompiledController
        Its compiled library.
    n : int
        Number of states (an odd n is rounded up to a whole pair), >= 2.
    seed : int
        Seed of :func:`battery_states`.
    active_set : bool
        The compiled library is the linear MPC's active-set C: compared with the Python step of the
        same algorithm (:func:`~segctrl.export.sil_qp.python_counterpart`) to :data:`BATTERY_TARGETS_QP`.
    tight : MPCBase, optional
        With ``active_set``, the MPC on OSQP solved to a tight tolerance, stepped on the same states:
        ``tight_max_input_diff_relative`` (pairs where it fell back are left out, counted in
        ``tight_fallbacks``).

    Returns
    -------
    dict
        ``n``, ``fallbacks_c``, ``fallbacks_python``, ``max_input_diff`` (F_T, N),
        ``max_input_diff_beta`` (rad), ``max_input_diff_relative``, ``differing_decisions`` (pairs
        whose fallback counts differ), ``targets``, ``passed``, and the draw's bounds ``bounds``.
    """
    pairs = max(1, (int(n) + 1) // 2)
    W = battery_states(ctrl.settings, 2 * pairs, seed)
    dt = ctrl.dt
    py = python_counterpart(ctrl, "active_set" if active_set else "osqp")
    fb_py = fb_c = differ = 0
    du = np.zeros(2)
    rel = tight_rel = 0.0
    tight_fb = 0

    def pair(c: Any, rows: NDArray[np.float64]) -> tuple[NDArray[np.float64], int]:
        c.reset()
        out = []
        for k, row in enumerate(rows):
            c.set_rider_lean(row[5])
            out.append(c.step(row[:4], k * dt, row[4]))
        return np.asarray(out, dtype=float), int(c.fallbacks_)

    for i in range(pairs):
        rows = W[2 * i: 2 * i + 2]
        u_py, f_py = pair(py, rows)
        u_c, _ = compiled.replay(rows)
        f_c = int(compiled.counter("fallbacks") or 0)
        fb_py += f_py
        fb_c += f_c
        differ += int(f_py != f_c)
        du = np.maximum(du, np.max(np.abs(u_c - u_py), axis=0))
        rel = max(rel, relative_input_diff(u_c, u_py))
        if active_set and tight is not None:
            u_t, f_t = pair(tight, rows)
            if f_t or f_c:
                tight_fb += 1
            else:
                tight_rel = max(tight_rel, relative_input_diff(u_c, u_t))
    s = ctrl.settings
    if active_set:
        targets: dict[str, Any] = dict(BATTERY_TARGETS_QP)
        passed = fb_c == fb_py and rel <= targets["max_input_diff_relative"] \
            and (tight is None or tight_rel <= targets["tight_max_input_diff_relative"])
        if tight is None:
            del targets["tight_max_input_diff_relative"]
    else:
        targets = dict(BATTERY_TARGETS)
        passed = fb_c == fb_py and du[0] <= BATTERY_TARGETS["max_input_diff"] \
            and du[1] <= BATTERY_TARGETS["max_input_diff_beta"]
    extra: dict[str, Any] = {}
    if active_set:
        extra["python_step"] = "active_set"
        if tight is not None:
            extra.update(tight_max_input_diff_relative=tight_rel, tight_fallbacks=tight_fb)
    return {"n": 2 * pairs, "pairs_from_reset": pairs, "fallbacks_c": fb_c, "fallbacks_python": fb_py,
            "differing_decisions": differ, "max_input_diff": float(du[0]), "max_input_diff_beta": float(du[1]),
            "max_input_diff_relative": rel, **extra,
            "bounds": {"theta": s.theta_max, "position_error": s.position_error_max, "speed": BATTERY_SPEED,
                       "speed_command": BATTERY_SPEED, "theta_dot": BATTERY_PITCH_RATE, "rider_lean": BATTERY_LEAN},
            "seed": int(seed), "targets": {**targets, "fallbacks": "equal"}, "passed": bool(passed)}


def run_sil(design: Any, *, precision: str = "double", substep: float = 1e-3, repeats: int = 21,
            python_repeats: int = 3, scenario_names: tuple[str, ...] | None = None,
            t_end: float | None = None, compare_tight: bool = True,
            random_states: int = BATTERY_STATES, mpc_solver: str = "active_set") -> dict[str, Any]:
    """Generate, compile, load and run a design's controller in the loop (see the module docstring).

    Parameters
    ----------
    design : Design
        A design with a linear controller (on its sensors with a linear ``[estimator]``) or an MPC.
    precision : {"double", "single"}
        Arithmetic of the generated code.
    substep : float
        The engine's RK4 step (s).
    repeats, python_repeats : int
        Repeats of the C replay and of the Python replay for the step costs.
    scenario_names : tuple of str, optional
        A subset of :data:`SCENARIOS` (all by default).
    t_end : float, optional
        Shorter scenarios (s); the report's 16 s by default.
    compare_tight : bool
        For the linear MPC, also run the Python MPC solved to eps = 1e-10 (polished): the QP's
        optimum, against which ``tight_python`` states both differences.
    random_states : int
        Size of the MPCs' random-state battery (:func:`random_state_battery`); 0: none.
    mpc_solver : {"active_set", "osqp"}
        The linear MPC's C (:func:`~segctrl.export.c_export.c_files`): the active-set QP (default),
        compared with the Python step of the same algorithm, or OSQP's embedded code, compared with
        the design's Python MPC.

    Returns
    -------
    dict
        ``compiled`` (bool), ``max_input_diff``, ``max_input_diff_thrust`` (N),
        ``max_input_diff_beta`` (rad), ``max_input_diff_relative`` (each input's difference over its
        largest applied magnitude, at least 1), ``max_theta_diff`` (rad), ``measurement``, ``step_ns_median``,
        ``python_step_ns_median``, ``replay_max_input_diff`` (N or rad: the compiled controller on the
        Python loop's readings), ``harness_replay_diff``, ``controller_spectral_radius`` (None for the
        MPCs and a stateless controller), ``per_scenario``, ``targets``, ``passed``, ``text_bytes``
        (.text of the object file), ``compiler``.

    Raises
    ------
    ExportError
        The controller cannot be exported (a loop on the EKF, the nonlinear MPC on IPOPT, single
        precision for an MPC), or no C compiler (CompilerError).
    """
    if precision not in PRECISIONS:
        raise ExportError(f"precision = {precision!r}: expected one of {', '.join(PRECISIONS)}")
    check_mpc_solver(mpc_solver)
    ctrl = exportable_controller(design, "c")
    name = c_identifier(design.name)
    files = c_files(ctrl, name, precision, mpc_solver=mpc_solver)
    compiler = find_compiler()
    form = ctrl.linear_form()
    sensed = is_sensor_loop(ctrl)
    step_m = encoder_step(ctrl)
    compiled = CompiledController(files, name, precision, None if form is None else input_fields(form)[0],
                                  encoder_step=step_m)
    names = tuple(SCENARIOS) if scenario_names is None else scenario_names
    scen = sil_scenarios()
    per: dict[str, Any] = {}
    tight_diff: dict[str, Any] = {}
    tight = None
    active_set = form is None and ctrl.name in ("mpc_linear", "mpc_nonlinear") and mpc_solver == "active_set"
    # the Python step the compiled one is held to: of the same algorithm (the active-set C), else the controller's
    py = python_counterpart(ctrl, mpc_solver)
    if form is None and compare_tight and ctrl.name == "mpc_linear":
        tight = ctrl.clone(solver="osqp", eps_abs=1e-10, eps_rel=1e-10, max_iter=100000)
    W_all, U_all = [], []
    try:
        for sname in names:
            scenario = scen[sname] if t_end is None else scen[sname].replace(t_end=t_end)
            setup, plant = single_run_setup(ctrl, design.params, scenario, substep=substep)
            sensors = setup.sensors
            if step_m is not None and (sensors is None
                                       or not np.all(sensors[:, SENSOR_COLUMNS.index("enc_step")] == step_m)):
                raise ExportError(f"the loop's encoder travel per count {step_m!r} m differs from the sensors' "
                                  "in the loop")
            ref = run_numpy(setup, plant, LinearPolicy(form) if form is not None else PythonStepPolicy(py),
                            record=True)
            sil = run_numpy(setup, plant, CompiledPolicy(compiled), record=True)
            du = [_diff(sil["inputs"][0, :, j], ref["inputs"][0, :, j]) for j in range(2)]
            if tight is not None:  # the MPC solved to 1e-10 with polishing: the QP's optimum
                opt = run_numpy(setup, plant, PythonStepPolicy(tight), record=True)
                tight_diff[sname] = {"max_theta_diff": _diff(sil["states"][0, :, 2], opt["states"][0, :, 2]),
                                     "max_input_diff": max(_diff(sil["inputs"][0, :, j], opt["inputs"][0, :, j])
                                                           for j in range(2)),
                                     "max_input_diff_relative": _relative(sil["inputs"][0], opt["inputs"][0]),
                                     "python_max_theta_diff": _diff(ref["states"][0, :, 2], opt["states"][0, :, 2])}
            scale = [max(1.0, float(np.nanmax(np.abs(ref["inputs"][0, :, j])))) for j in range(2)]
            per[sname] = {"max_input_diff_thrust": du[0], "max_input_diff_beta": du[1],
                          "max_input_diff_relative": max(du[0] / scale[0], du[1] / scale[1]),
                          "max_theta_diff": _diff(sil["states"][0, :, 2], ref["states"][0, :, 2]),
                          "tipped": bool(np.isnan(ref["states"][0, -1, 2])),
                          "samples": int(np.sum(np.isfinite(ref["states"][0, :, 2])))}
            if form is None:  # the MPCs: how often each fell back to the LQR input (and retried cold)
                per[sname]["fallbacks"] = {"python": int(py.fallbacks_), "c": compiled.counter("fallbacks")}
                retries = py.summary().get("cold_retries")  # the nonlinear MPC's, as it reports them
                if retries is not None and compiled.counter("retries") is not None:  # (its own SQP C: none)
                    per[sname]["cold_retries"] = {"python": int(retries), "c": compiled.counter("retries")}
            if sensed:
                ea, eb = sil["measurements"][0, :, 0], ref["measurements"][0, :, 0]
                both = np.isfinite(ea) & np.isfinite(eb)
                per[sname]["encoder_diff_samples"] = int(np.sum(ea[both] != eb[both]))
            keep = np.isfinite(sil["measurements"][0, :, 0])
            W = np.column_stack((sil["measurements"][0, keep], setup.r_grid[0, keep], setup.lean_grid[keep]))
            W_all.append(W)
            U_all.append(sil["inputs"][0, keep])
            # the compiled controller on the Python loop's own readings, open loop (one C loop from reset)
            keep_ref = np.isfinite(ref["measurements"][0, :, 0])
            out_ref, _ = compiled.replay(np.column_stack((ref["measurements"][0, keep_ref], setup.r_grid[0, keep_ref],
                                                          setup.lean_grid[keep_ref])))
            per[sname]["replay_max_input_diff"] = float(np.max(np.abs(out_ref - ref["inputs"][0, keep_ref])))
        W = np.vstack(W_all)
        # the timing loop (one C loop) must reproduce the compiled run's inputs: the same code, the same inputs
        out, _ = compiled.replay(W_all[0])
        harness_diff = float(np.max(np.abs(out - U_all[0])))
        costs = []
        for _ in range(repeats):
            _, sec = compiled.replay(W)
            costs.append(sec * 1e9 / len(W))
        step_ns = float(statistics.median(costs))
        rows = 3000 if form is not None else (600 if ctrl.name == "mpc_linear" else 150)
        py_ns = _python_step_ns(ctrl, W[: min(len(W), rows)], python_repeats)
        py_as_ns = _python_step_ns(py, W[: min(len(W), rows)], python_repeats) if active_set else None
        battery = (random_state_battery(ctrl, compiled, random_states, active_set=active_set,
                                        tight=tight if active_set else None)
                   if form is None and random_states > 0 else None)
    finally:
        compiled.cleanup()
    radius = None if form is None or form.n_states == 0 else float(np.max(np.abs(np.linalg.eigvals(form.Ac))))
    kind = ("mpc_qp" if active_set else "mpc") if form is None else \
        ("sensors" if sensed and precision == "double" else precision)
    theta_target, input_target = TARGETS[kind]
    relative = kind in RELATIVE_INPUT_TARGETS
    max_theta = max(p["max_theta_diff"] for p in per.values())
    du_f = max(p["max_input_diff_thrust"] for p in per.values())
    du_b = max(p["max_input_diff_beta"] for p in per.values())
    du_rel = max(p["max_input_diff_relative"] for p in per.values())
    du_checked = du_rel if relative else max(du_f, du_b)
    passed = max_theta <= theta_target and (input_target is None or du_checked <= input_target) \
        and (battery is None or battery["passed"])
    return {"design": design.name, "controller": ctrl.name, "precision": precision, "compiled": True,
            "compiler": compiler, "scenarios": list(names),
            "measurement": "sensors" if sensed else "states",
            "max_input_diff": max(du_f, du_b), "max_input_diff_thrust": du_f, "max_input_diff_beta": du_b,
            "max_input_diff_relative": du_rel,
            "max_theta_diff": max_theta, "step_ns_median": step_ns, "python_step_ns_median": py_ns,
            **({"mpc_solver": mpc_solver, "python_step_ns_active_set": py_as_ns} if active_set else {}),
            "replay_max_input_diff": max(p["replay_max_input_diff"] for p in per.values()),
            "harness_replay_diff": harness_diff, "controller_spectral_radius": radius,
            "text_bytes": compiled.object_text_bytes,
            "targets": {"max_theta_diff": theta_target, "max_input_diff": input_target,
                        "input_diff_relative": relative},
            "passed": bool(passed), "per_scenario": per,
            **({"tight_python": tight_diff} if tight_diff else {}),
            **({"random_states": battery} if battery is not None else {})}
