"""Benchmark: per-step solve times of the linear and nonlinear MPC, against do-mpc and IPOPT.

    python benchmarks/mpc.py [--quick] [--json] [--steps N] [--recovery]

One closed loop of 200 steps (dt = 0.02 s, 4 s) from theta0 = 0.15 rad on the nonlinear plant
(RK4 at 1 ms, zero-order hold), for each implementation of the same problem -- inputs F_T and
beta, |F_T| <= 400 N, |beta| <= 0.35 rad, soft |theta| <= 0.3 rad, Q = diag(1, 1, 100, 1),
R = diag(1/400^2, 1/0.35^2), DARE terminal cost, no rate limits:

* linear MPC (N = 50, the ZOH model) -- ``segctrl.controllers.mpc_linear``: its single-run step
  on the compiled active-set method (``solver = "active_set"``, the default; the batched path's
  kernel) with the QP on every step ("linear_active_set") and as a design steps it, the QP only
  where the LQR plan breaks a constraint ("linear_step"); on OSQP (``solver = "osqp"``, the
  reference) with the QP on every step ("linear") and with the shortcut ("linear_shortcut");
* do-mpc 5.x on the same linear problem (discrete model x+ = A x + B u, N = 50, the same
  weights, bounds and terminal cost, soft pitch bound via ``set_nl_cons``; IPOPT) -- an
  optional dependency: skipped with a note when it is not installed;
* nonlinear MPC (casadi, N = 30, multiple shooting with RK4): segctrl's compiled SQP with casadi's
  SQP where it does not settle the step (``solver = "newton"``, the default: "nonlinear_newton"),
  casadi ``sqpmethod`` + ``qrqp`` on every step ("nonlinear"), real-time iteration, and IPOPT
  (the reference path).

The per-step time is the wall time of the solver call including its per-step updates
(bounds, warm start), measured inside the controller (do-mpc: its ``make_step``). Every
first move is compared with a tightly solved reference of the same problem at the same
state: for the QPs an independent active-set solve (casadi ``qrqp``) of the identical QP
data; for the NLPs IPOPT with tol = 1e-11 from a cold start. ``first_move_max_diff`` (N) is
the largest thrust difference over all implementations and steps (target <= 0.01 N: speed
may not come from loose tolerances).

Targets on a 2-core machine: linear (OSQP) <= 0.3 ms median and >= 25x faster than do-mpc;
nonlinear (sqpmethod) <= 1 ms median and >= 3x faster than IPOPT; the default steps on the compiled
solvers: the linear MPC's step >= 150x do-mpc's ("ratio_vs_dompc_step") and the nonlinear MPC's
>= 15x IPOPT's ("ratio_vs_ipopt_newton"), side by side in the same run; "ratio_vs_dompc_active_set"
states the linear ratio with the active-set QP on every step (the solver against do-mpc's, as
"ratio_vs_dompc" for OSQP). The machine (``machine``) and its 1-minute load average are printed
with the numbers: on a shared machine they are upper bounds of what an idle one gives.

Monte Carlo throughput ("linear_mc_samples_per_s", "nonlinear_mc_samples_per_s"): 10 s samples
of ``designs/robust.toml`` through ``run_campaign`` on 2 worker processes (pool started and
warmed up first), the MPCs of ``designs/mpc_linear.toml`` and ``designs/mpc_nonlinear.toml``;
the same samples through the per-run path (``controller.step`` one run at a time, on the designs'
default compiled solvers, ``per_run_evaluate``) in the same run give "linear_mc_speedup" and
"nonlinear_mc_speedup".
Targets: >= 200 and >= 60 samples/s. "nonlinear_kernel_compile_s": the batched nonlinear MPC's
compiled SQP's first call in a fresh process with an empty numba cache (what a fresh clone's
first report pays for it; "nonlinear_kernel_compile_cpu_s" its CPU time). ``--mc-samples N``
sets the batched linear MPC's count, ``--nl-mc-samples N`` the batched nonlinear MPC's (default
1000 each; 100 with --quick). The batched linear MPC solves its QPs with the compiled
active-set method (``batch_qp = "active_set"``, the default; its numba code loaded in the
warm-up); "linear_mc_osqp_samples_per_s" is the same batched path with OSQP per run
(``batch_qp = "osqp"``, the reference) on the same samples, "linear_mc_qp_speedup" the ratio. The batched
nonlinear MPC is :mod:`segctrl.controllers.mpc_nonlinear_batch` (a compiled SQP where only the
input bounds bind, casadi's SQP elsewhere); its per-run baseline makes the same decision one run
at a time (the design's ``solver = "newton"``).

``--recovery`` adds the largest recoverable initial tilt (rad) of LQR, linear MPC and
nonlinear MPC at F_max = 400 N (thrust only, and thrust + beta), by bisection
(:func:`segctrl.recovery.max_recoverable_theta0`; minutes).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from _machine import machine  # noqa: E402 (benchmarks/ is this script's folder)

THETA0 = 0.15
TARGETS = {"linear_median_ms": 0.3, "ratio_vs_dompc": 25.0, "nonlinear_median_ms": 1.0, "ratio_vs_ipopt": 3.0,
           "first_move_max_diff": 0.01, "linear_mc_samples_per_s": 200.0, "nonlinear_mc_samples_per_s": 60.0,
           "ratio_vs_dompc_step": 150.0, "ratio_vs_ipopt_newton": 15.0}
MC_WORKERS = 2


# ------------------------------------------------------------------ Monte Carlo throughput
def per_run_evaluate(controller: Any, *args: Any) -> Any:
    """The campaign's evaluator with the controller stepped one run at a time (no batch policy):
    the per-run baseline. Workers import it as ``mpc:per_run_evaluate`` (this file's folder is on
    their ``sys.path``)."""
    from segctrl.robustness.campaign import evaluate_chunk

    single = object.__new__(type(controller))
    single.__dict__.update(controller.__dict__)
    single.batch_policy = lambda: None  # type: ignore[method-assign]
    return evaluate_chunk(single, *args)


def mc_rate(executor: Any, controller: str, samples: int, *, per_run: bool, tmp: Path) -> dict[str, Any]:
    """Samples per second of one MPC's campaign on ``executor`` (its pool already warm)."""
    from segctrl.design import load_design
    from segctrl.robustness.campaign import BATCH_CHUNK, DEFAULT_EVALUATOR, run_campaign

    design = load_design(ROOT / "designs" / "robust.toml")
    evaluator = "mpc:per_run_evaluate" if per_run else DEFAULT_EVALUATOR
    chunk = max(1, min(BATCH_CHUNK, -(-samples // (2 * MC_WORKERS))))  # at least two tasks per worker
    path = tmp / f"{Path(controller).stem}-{'per_run' if per_run else 'batch'}.sqlite"
    source = ROOT / "designs" / controller  # a bare name: a shipped design; a path: that file
    t0 = time.perf_counter()
    res = run_campaign(design, samples=samples, controllers=[str(source)], executor=executor,
                       store=path, chunk_size=chunk, evaluator=evaluator)
    elapsed = time.perf_counter() - t0
    summary = next(iter(res.controllers.values()))
    return {"samples": samples, "elapsed_s": elapsed, "samples_per_s": samples / elapsed, "chunk_size": chunk,
            "upright_fraction": summary["upright_fraction"], "path": "per-run" if per_run else "batched"}


def kernel_compile_s() -> tuple[float, float]:
    """Cold compile time (s, wall and CPU) of the batched nonlinear MPC's compiled SQP: its first
    call in a fresh process with an empty numba cache, as a fresh clone's first report pays it."""
    import subprocess
    import tempfile

    code = ("import time\nimport numpy as np\n"
            "from segctrl.controllers.mpc_nonlinear import NonlinearMPC\n"
            "pol = NonlinearMPC(time_limit=0).batch_policy()\npol.reset(1)\n"
            "w = np.array([[0.0, 0.0, 0.05, 0.0, 0.0]])\n"
            "t, c = time.perf_counter(), time.process_time()\npol.command(w, 0.0)\n"
            "print(time.perf_counter() - t, time.process_time() - c)\n")
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache,
               "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
        res = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    wall, cpu = res.stdout.split()[-2:]
    return float(wall), float(cpu)


def mc_throughput(quick: bool, mc_samples: int | None, nl_samples: int | None = None) -> dict[str, Any]:
    """Both MPCs' Monte Carlo throughput on 2 worker processes, batched and per run."""
    import tempfile

    from segctrl.robustness.executors import ProcessExecutor

    sys.path.insert(0, str(Path(__file__).resolve().parent))  # workers import this file as "mpc"
    n_lin = mc_samples or (100 if quick else 1000)
    n_base = 8 if quick else 40
    n_nl = 4 if quick else 12
    n_nl_batch = nl_samples or (100 if quick else 1000)
    out: dict[str, Any] = {"workers": MC_WORKERS}
    with tempfile.TemporaryDirectory() as tmp, ProcessExecutor(MC_WORKERS) as ex:
        tmpd = Path(tmp)
        (tmpd / "warm").mkdir()
        # warm-up: spawn the workers, import segctrl, casadi and osqp, design both MPCs, load
        # the compiled kernels (numba's on-disk cache)
        for ctrl in ("mpc_linear.toml", "mpc_nonlinear.toml"):
            mc_rate(ex, ctrl, 2 * MC_WORKERS, per_run=True, tmp=tmpd / "warm")
        # the batched linear MPC with OSQP per run (the reference solver): the same design, batch_qp = "osqp"
        osqp_design = tmpd / "mpc_linear_osqp.toml"
        osqp_design.write_text((ROOT / "designs" / "mpc_linear.toml").read_text().replace(
            "[controller]\n", '[controller]\nbatch_qp = "osqp"\n', 1))
        for ctrl in ("mpc_linear.toml", str(osqp_design), "mpc_nonlinear.toml"):  # load the compiled kernels
            mc_rate(ex, ctrl, 2 * MC_WORKERS, per_run=False, tmp=tmpd / "warm")
        out["linear_batched"] = mc_rate(ex, "mpc_linear.toml", n_lin, per_run=False, tmp=tmpd)
        out["linear_batched_osqp"] = mc_rate(ex, str(osqp_design), n_lin, per_run=False, tmp=tmpd)
        out["linear_per_run"] = mc_rate(ex, "mpc_linear.toml", n_base, per_run=True, tmp=tmpd)
        # the nonlinear MPC: batched (compiled SQP where only input bounds bind, casadi's SQP
        # elsewhere), and stepped run by run with casadi's SQP on every step
        out["nonlinear_batched"] = mc_rate(ex, "mpc_nonlinear.toml", n_nl_batch, per_run=False, tmp=tmpd)
        out["nonlinear_per_run"] = mc_rate(ex, "mpc_nonlinear.toml", n_nl, per_run=True, tmp=tmpd)
    out["linear_mc_samples_per_s"] = out["linear_batched"]["samples_per_s"]
    out["linear_mc_speedup"] = out["linear_mc_samples_per_s"] / out["linear_per_run"]["samples_per_s"]
    out["linear_mc_osqp_samples_per_s"] = out["linear_batched_osqp"]["samples_per_s"]
    out["linear_mc_qp_speedup"] = out["linear_mc_samples_per_s"] / out["linear_mc_osqp_samples_per_s"]
    out["nonlinear_mc_samples_per_s"] = out["nonlinear_batched"]["samples_per_s"]
    out["nonlinear_mc_speedup"] = out["nonlinear_mc_samples_per_s"] / out["nonlinear_per_run"]["samples_per_s"]
    return out


# ------------------------------------------------------------------ closed loop
def run_loop(ctrl: Any, params: Any, steps: int, theta0: float = THETA0, substeps: int = 20) -> dict[str, Any]:
    """Closed loop on the nonlinear plant; records each step's problem (for the references)."""
    from segctrl.plant.ideal import ideal_rhs

    s = np.array([0.0, 0.0, theta0, 0.0])
    ctrl.reset()
    h = ctrl.dt / substeps
    problems, inputs, states = [], [], [s.copy()]
    for k in range(steps):
        u = np.clip(np.asarray(ctrl.step(s, k * ctrl.dt, 0.0), dtype=float), -ctrl.limits_.upper, ctrl.limits_.upper)
        problems.append(getattr(ctrl, "last_problem_", (s.copy(), None, None, None)))
        inputs.append(u)
        for _ in range(substeps):
            k1 = ideal_rhs(s, u, params)
            k2 = ideal_rhs(s + 0.5 * h * k1, u, params)
            k3 = ideal_rhs(s + 0.5 * h * k2, u, params)
            k4 = ideal_rhs(s + h * k3, u, params)
            s = s + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        states.append(s.copy())
    times = np.asarray(ctrl.solve_times_) * 1e3
    cpu = np.asarray(getattr(ctrl, "solve_cpu_times_", [np.nan])) * 1e3
    return {"problems": problems, "inputs": np.array(inputs), "states": np.array(states), "times_ms": times,
            "cpu_ms": cpu,
            "fallbacks": int(getattr(ctrl, "fallbacks_", 0))}


def _stats(run: dict[str, Any]) -> dict[str, float]:
    t = run["times_ms"]
    return {"median_ms": float(np.median(t)), "p95_ms": float(np.percentile(t, 95)), "max_ms": float(np.max(t)),
            "cpu_median_ms": float(np.median(run["cpu_ms"])), "cpu_p95_ms": float(np.percentile(run["cpu_ms"], 95))}


# ------------------------------------------------------------------ references
class QPReference:
    """The linear MPC's QP at a given state, solved by casadi's active-set qrqp (independent of OSQP)."""

    def __init__(self, lin: Any) -> None:
        import casadi as ca

        self.lin = lin
        self.problem = prob = lin.solver_problem()
        H = prob.H.tocsc()
        A = prob.A.tocsc()
        self._H = ca.DM(ca.Sparsity(H.shape[0], H.shape[1], H.indptr.tolist(), H.indices.tolist()), H.data)
        self._A = ca.DM(ca.Sparsity(A.shape[0], A.shape[1], A.indptr.tolist(), A.indices.tolist()), A.data)
        self._solver = ca.conic("ref", "qrqp", {"h": self._H.sparsity(), "a": self._A.sparsity()},
                                {"print_iter": False, "print_header": False, "print_info": False,
                                 "error_on_fail": False, "max_iter": 20000, "constr_viol_tol": 1e-12,
                                 "dual_inf_tol": 1e-12})

    def first_move(self, problem: tuple[Any, ...]) -> np.ndarray | None:
        y, xs, us, u_prev = problem
        lin, prob = self.lin, self.problem
        lb, ub = lin.bounds(y, xs, us, u_prev)
        big = 1e20
        sol = self._solver(h=self._H, g=prob.q, a=self._A, lba=np.maximum(lb, -big), uba=np.minimum(ub, big))
        if not self._solver.stats().get("success", False):
            return None
        z = np.asarray(sol["x"]).ravel()
        nxv = prob.n_state_vars
        return us + z[nxv: nxv + prob.n_inputs] * prob.input_scale


class NLPReference:
    """The nonlinear MPC's NLP at a given state, solved by IPOPT to tol 1e-11 from a cold start."""

    def __init__(self, params: Any, horizon: int) -> None:
        from segctrl.controllers.mpc_nonlinear import NonlinearMPC

        self.ref = NonlinearMPC(params, horizon=horizon, solver="ipopt", tol=1e-11, max_iter=3000)

    def first_move(self, problem: tuple[Any, ...]) -> np.ndarray | None:
        y, xs, us, u_prev = problem
        ref = self.ref
        ref.forget_warm_start()
        u, _ = ref.solve(y, xs, us, u_prev, r=0.0)
        return u


def first_move_diffs(run: dict[str, Any], reference: Any, index: list[int]) -> dict[str, float]:
    dF, dB, failed = [], [], 0
    for problem, u in zip(run["problems"], run["inputs"], strict=True):
        u_ref = reference.first_move(problem)
        if u_ref is None:
            failed += 1
            continue
        d = np.abs(u[index] - u_ref)
        dF.append(d[0])
        if len(d) > 1:
            dB.append(d[1])
    return {"thrust_N": float(max(dF)) if dF else float("nan"), "beta_rad": float(max(dB)) if dB else 0.0,
            "reference_failures": failed}


# ------------------------------------------------------------------ do-mpc
class DoMPC:
    """do-mpc's MPC on the linear MPC's problem, as a controller (step -> [F_T, beta])."""

    name = "do-mpc"

    def __init__(self, lin: Any) -> None:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            import do_mpc
        import casadi as ca

        self.dt = lin.dt
        self.limits, self.limits_ = lin.limits, lin.limits_
        s = lin.settings
        mdl = lin.model_
        model = do_mpc.model.Model("discrete", "SX")
        x = model.set_variable("_x", "x", shape=(4, 1))
        u = model.set_variable("_u", "u", shape=(s.n_inputs, 1))
        model.set_rhs("x", ca.DM(mdl.A) @ x + ca.DM(mdl.B) @ u)
        model.setup()
        mpc = do_mpc.controller.MPC(model)
        mpc.settings.n_horizon = s.horizon
        mpc.settings.t_step = s.dt
        mpc.settings.store_full_solution = False
        # IPOPT to 1e-10 so that do-mpc's first move is as accurate as ours (<= 0.01 N; with
        # its default 1e-8 it differs by ~0.013 N): the ratio compares equal accuracy
        mpc.settings.nlpsol_opts = {"ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": 0,
                                    "ipopt.tol": 1e-10}
        mpc.settings.supress_ipopt_output()
        mpc.set_objective(lterm=ca.bilin(ca.DM(mdl.Q), x, x) + ca.bilin(ca.DM(mdl.R), u, u),
                          mterm=ca.bilin(ca.DM(mdl.P), x, x))
        mpc.set_rterm(u=np.zeros(s.n_inputs))
        mpc.bounds["lower", "_u", "u"] = -mdl.u_bound
        mpc.bounds["upper", "_u", "u"] = mdl.u_bound
        mpc.scaling["_u", "u"] = mdl.u_bound
        mpc.set_nl_cons("theta_hi", x[2], ub=s.theta_max, soft_constraint=True, penalty_term_cons=1e5)
        mpc.set_nl_cons("theta_lo", -x[2], ub=s.theta_max, soft_constraint=True, penalty_term_cons=1e5)
        mpc.setup()
        self.mpc = mpc
        self.index = s.input_index
        self.reset()

    def reset(self) -> None:
        self.mpc.reset_history()
        self._started = False
        self.solve_times_: list[float] = []
        self.solve_cpu_times_: list[float] = []

    def step(self, y: np.ndarray, t: float, r: float = 0.0) -> np.ndarray:
        x0 = np.asarray(y, dtype=float).reshape(4, 1)
        if not self._started:
            self.mpc.x0 = x0
            self.mpc.set_initial_guess()
            self._started = True
        c0 = time.thread_time()
        t0 = time.perf_counter()
        u = np.asarray(self.mpc.make_step(x0)).ravel()
        self.solve_times_.append(time.perf_counter() - t0)
        self.solve_cpu_times_.append(time.thread_time() - c0)
        self.last_problem_ = (np.asarray(y, dtype=float).copy(), np.zeros(4), np.zeros(len(self.index)), None)
        out = np.zeros(2)
        out[self.index] = u
        return out


# ------------------------------------------------------------------ main
def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="60 steps instead of 200")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--steps", type=int, default=None, help="closed-loop steps (default 200; 60 with --quick)")
    ap.add_argument("--recovery", action="store_true", help="also bisect the largest recoverable theta0 (slow)")
    ap.add_argument("--mc-samples", type=int, default=None,
                    help="Monte Carlo samples of the batched linear MPC (default 1000; 100 with --quick)")
    ap.add_argument("--nl-mc-samples", type=int, default=None,
                    help="Monte Carlo samples of the batched nonlinear MPC (default 1000; 100 with --quick)")
    ap.add_argument("--no-mc", action="store_true", help="skip the Monte Carlo throughput")
    args = ap.parse_args(argv)
    steps = args.steps or (60 if args.quick else 200)

    from segctrl.controllers.mpc_linear import LinearMPC
    from segctrl.controllers.mpc_nonlinear import NonlinearMPC
    from segctrl.params import TransporterParams

    params = TransporterParams()
    load_before = os.getloadavg()[0]
    out: dict[str, Any] = {"steps": steps, "theta0": THETA0, "dt": 0.02, "cpu_count": os.cpu_count(),
                           "machine": machine()}

    # the solver comparison: OSQP on every step, as do-mpc solves every QP
    lin = LinearMPC(params, horizon=50, unconstrained_shortcut=False, solver="osqp")
    run_lin = run_loop(lin, params, steps)
    qp_ref = QPReference(lin)
    diffs: dict[str, dict[str, float]] = {"linear": first_move_diffs(run_lin, qp_ref, lin.settings.input_index)}
    out["linear"] = {**_stats(run_lin), "fallbacks": run_lin["fallbacks"],
                     "osqp_iterations_median": float(np.median(lin.iterations_)),
                     "qp_size": lin.qp_size_, "eps_abs": lin.settings.eps_abs, "eps_rel": lin.settings.eps_rel,
                     "polish": lin.settings.polish}

    # OSQP only where the LQR plan would break a constraint (the step before the compiled solver)
    short = LinearMPC(params, horizon=50, solver="osqp")
    run_short = run_loop(short, params, steps)
    diffs["linear_shortcut"] = first_move_diffs(run_short, qp_ref, short.settings.input_index)
    out["linear_shortcut"] = {**_stats(run_short), "fallbacks": run_short["fallbacks"],
                              "unconstrained_steps": int(short.unconstrained_steps_),
                              "steps": len(short.iterations_)}

    # the compiled active-set step: the QP on every step (the solver against OSQP's and do-mpc's),
    # and as the design steps it (the default: the QP only where the LQR plan breaks a constraint)
    for key, shortcut in (("linear_active_set", False), ("linear_step", True)):
        ctrl = LinearMPC(params, horizon=50, unconstrained_shortcut=shortcut)
        ctrl.step(np.zeros(4), 0.0)  # load the compiled kernels (numba's on-disk cache) before timing
        run = run_loop(ctrl, params, steps)
        diffs[key] = first_move_diffs(run, qp_ref, ctrl.settings.input_index)
        it = np.asarray(ctrl.iterations_)
        out[key] = {**_stats(run), "fallbacks": run["fallbacks"], "solver": ctrl.settings.solver,
                    "unconstrained_steps": int(ctrl.unconstrained_steps_), "steps": len(ctrl.iterations_),
                    "qp_iterations_median": float(np.median(it[it > 0])) if np.any(it > 0) else 0.0}

    try:
        dom = DoMPC(lin)
    except ImportError as exc:
        dom = None
        out["dompc"] = {"skipped": f"do-mpc not installed ({exc}); pip install segctrl[benchmark]"}
    if dom is not None:
        run_dom = run_loop(dom, params, steps)
        diffs["dompc"] = first_move_diffs(run_dom, qp_ref, lin.settings.input_index)
        out["dompc"] = _stats(run_dom)

    fast = {"nonlinear": NonlinearMPC(params, horizon=30, solver="sqpmethod"),
            "nonlinear_newton": NonlinearMPC(params, horizon=30),
            "rti": NonlinearMPC(params, horizon=30, solver="rti"),
            "ipopt": NonlinearMPC(params, horizon=30, solver="ipopt", max_iter=200)}
    fast["nonlinear_newton"].step(np.zeros(4), 0.0)  # load the compiled SQP (numba's on-disk cache)
    nlp_ref = NLPReference(params, 30)
    for key, ctrl in fast.items():
        run = run_loop(ctrl, params, steps)
        diffs[key] = first_move_diffs(run, nlp_ref, ctrl.settings.input_index)
        out[key] = {**_stats(run), "fallbacks": run["fallbacks"],
                    "iterations_median": float(np.median(ctrl.iterations_)), "solver": ctrl.settings.solver,
                    "newton_steps": int(ctrl.newton_steps_)}
    if not args.no_mc:
        mc = mc_throughput(args.quick, args.mc_samples, args.nl_mc_samples)
        out["monte_carlo"] = mc
        for key in ("linear_mc_samples_per_s", "nonlinear_mc_samples_per_s", "linear_mc_speedup",
                    "nonlinear_mc_speedup", "linear_mc_osqp_samples_per_s", "linear_mc_qp_speedup"):
            out[key] = mc[key]
        out["nonlinear_kernel_compile_s"], out["nonlinear_kernel_compile_cpu_s"] = kernel_compile_s()
    load_after = os.getloadavg()[0]

    out["first_move_diffs"] = diffs
    out["linear_median_ms"] = out["linear"]["median_ms"]
    out["linear_shortcut_median_ms"] = out["linear_shortcut"]["median_ms"]
    out["linear_p95_ms"] = out["linear"]["p95_ms"]
    out["dompc_median_ms"] = out["dompc"].get("median_ms")
    out["ratio_vs_dompc"] = (out["dompc_median_ms"] / out["linear_median_ms"]) if dom is not None else None
    out["nonlinear_median_ms"] = out["nonlinear"]["median_ms"]
    out["nonlinear_p95_ms"] = out["nonlinear"]["p95_ms"]
    out["rti_median_ms"] = out["rti"]["median_ms"]
    out["ipopt_median_ms"] = out["ipopt"]["median_ms"]
    out["ratio_vs_ipopt"] = out["ipopt_median_ms"] / out["nonlinear_median_ms"]
    # the default steps on the compiled solvers, beside the reference solvers' in the same run
    out["linear_step_median_ms"] = out["linear_step"]["median_ms"]
    out["linear_active_set_median_ms"] = out["linear_active_set"]["median_ms"]
    out["nonlinear_newton_median_ms"] = out["nonlinear_newton"]["median_ms"]
    out["ratio_vs_dompc_step"] = (out["dompc_median_ms"] / out["linear_step_median_ms"]) if dom is not None else None
    out["ratio_vs_dompc_active_set"] = ((out["dompc_median_ms"] / out["linear_active_set_median_ms"])
                                        if dom is not None else None)
    out["ratio_vs_ipopt_newton"] = out["ipopt_median_ms"] / out["nonlinear_newton_median_ms"]
    out["ratio_vs_osqp_active_set"] = out["linear_median_ms"] / out["linear_active_set_median_ms"]
    out["ratio_vs_sqpmethod_newton"] = out["nonlinear_median_ms"] / out["nonlinear_newton_median_ms"]
    # CPU time of the calling thread: what the solve costs, without the wait for a core on a
    # loaded machine (the contract keys above are wall time)
    out["linear_cpu_median_ms"] = out["linear"]["cpu_median_ms"]
    out["nonlinear_cpu_median_ms"] = out["nonlinear"]["cpu_median_ms"]
    if dom is not None:
        out["ratio_vs_dompc_cpu"] = out["dompc"]["cpu_median_ms"] / out["linear_cpu_median_ms"]
        out["ratio_vs_dompc_step_cpu"] = out["dompc"]["cpu_median_ms"] / out["linear_step"]["cpu_median_ms"]
    out["ratio_vs_ipopt_cpu"] = out["ipopt"]["cpu_median_ms"] / out["nonlinear_cpu_median_ms"]
    out["ratio_vs_ipopt_newton_cpu"] = out["ipopt"]["cpu_median_ms"] / out["nonlinear_newton"]["cpu_median_ms"]
    # the RTI plan is one SQP step, not a converged solution: its deviation is reported
    # separately and not held to the 0.01 N accuracy target
    out["first_move_max_diff"] = max(d["thrust_N"] for k, d in diffs.items() if k != "rti")
    out["load_avg_1min"] = [load_before, load_after]
    out["targets"] = TARGETS
    out["meets_targets"] = {
        "linear_median_ms": out["linear_median_ms"] <= TARGETS["linear_median_ms"],
        "ratio_vs_dompc": None if out["ratio_vs_dompc"] is None else out["ratio_vs_dompc"] >= TARGETS["ratio_vs_dompc"],
        "nonlinear_median_ms": out["nonlinear_median_ms"] <= TARGETS["nonlinear_median_ms"],
        "ratio_vs_ipopt": out["ratio_vs_ipopt"] >= TARGETS["ratio_vs_ipopt"],
        "first_move_max_diff": out["first_move_max_diff"] <= TARGETS["first_move_max_diff"],
        "ratio_vs_dompc_step": (None if out["ratio_vs_dompc_step"] is None
                                else out["ratio_vs_dompc_step"] >= TARGETS["ratio_vs_dompc_step"]),
        "ratio_vs_ipopt_newton": out["ratio_vs_ipopt_newton"] >= TARGETS["ratio_vs_ipopt_newton"],
    }
    for key in ("linear_mc_samples_per_s", "nonlinear_mc_samples_per_s"):
        if key in out:
            out["meets_targets"][key] = out[key] >= TARGETS[key]

    if args.recovery:
        from segctrl.recovery import max_recoverable_theta0

        rec = []
        for inputs in ("F_T", "F_T+beta"):
            lm = LinearMPC(params, inputs=inputs)
            nm = NonlinearMPC(params, inputs=inputs)
            for ctrl in (lm.fallback_controller(), lm, nm):
                r = max_recoverable_theta0(ctrl, params, lo=0.1, hi=1.2, tolerance=1e-3)
                rec.append({"inputs": inputs, **r.to_dict()})
        out["recovery"] = rec
        out["static_bound_theta0"] = {
            "F_T": float(np.arctan(400.0 / (params.a1 * params.gravity))),
            "F_T+beta": float(np.arctan(400.0 / (params.a1 * params.gravity)) + 0.35)}

    if args.json:
        json.dump(out, sys.stdout, indent=2, default=float)
        sys.stdout.write("\n")
        return 0
    mach = out["machine"]
    print(f"MPC benchmark: {steps}-step closed loop from theta0 = {THETA0} rad, dt = 0.02 s "
          f"(load average {load_before:.1f} -> {load_after:.1f} on {os.cpu_count()} CPUs; "
          f"{mach['cpu_model']}, Python {mach['python']}, numpy {mach['numpy']})")
    rows = [("linear MPC step (active set, default)", "linear_step"),
            ("linear MPC (active set, QP each step)", "linear_active_set"),
            ("linear MPC (OSQP, QP each step)", "linear"), ("do-mpc (IPOPT, N=50)", "dompc"),
            ("nonlinear MPC step (compiled SQP)", "nonlinear_newton"),
            ("nonlinear MPC sqpmethod+qrqp (N=30)", "nonlinear"), ("nonlinear MPC RTI (N=30)", "rti"),
            ("nonlinear MPC IPOPT (N=30)", "ipopt")]
    for label, key in rows:
        st = out[key]
        if "skipped" in st:
            print(f"  {label:38s} skipped: {st['skipped']}")
            continue
        d = diffs.get(key, {})
        print(f"  {label:38s} median {st['median_ms']:7.3f} ms  p95 {st['p95_ms']:7.3f} ms  "
              f"(CPU median {st['cpu_median_ms']:7.3f} ms)  first-move diff {d.get('thrust_N', float('nan')):.2e} N")
    if out["ratio_vs_dompc"] is not None:
        print(f"linear vs do-mpc: {out['ratio_vs_dompc']:.1f}x (target >= 25x); "
              f"linear median {out['linear_median_ms']:.3f} ms (target <= 0.3 ms)")
    print(f"nonlinear vs IPOPT: {out['ratio_vs_ipopt']:.1f}x (target >= 3x); "
          f"nonlinear median {out['nonlinear_median_ms']:.3f} ms (target <= 1 ms)")
    if out["ratio_vs_dompc_step"] is not None:
        print(f"linear MPC's step vs do-mpc: {out['ratio_vs_dompc_step']:.0f}x (target >= 150x; "
              f"{out['linear_step']['unconstrained_steps']} of {out['linear_step']['steps']} steps the LQR plan); "
              f"with the active-set QP on every step {out['ratio_vs_dompc_active_set']:.0f}x "
              f"({out['ratio_vs_osqp_active_set']:.1f}x OSQP's)")
    print(f"nonlinear MPC's step vs IPOPT: {out['ratio_vs_ipopt_newton']:.1f}x (target >= 15x; "
          f"{out['nonlinear_newton']['newton_steps']} of {steps} steps by the compiled SQP; "
          f"{out['ratio_vs_sqpmethod_newton']:.1f}x sqpmethod's)")
    print(f"first_move_max_diff = {out['first_move_max_diff']:.2e} N (target <= 0.01 N)")
    if "monte_carlo" in out:
        mc = out["monte_carlo"]
        print(f"Monte Carlo on {mc['workers']} worker processes (10 s samples of robust.toml): linear MPC "
              f"{out['linear_mc_samples_per_s']:.1f} samples/s batched ({mc['linear_batched']['samples']} samples; "
              f"target >= 200), {mc['linear_per_run']['samples_per_s']:.1f} per run: "
              f"{out['linear_mc_speedup']:.1f}x; nonlinear MPC {out['nonlinear_mc_samples_per_s']:.1f} samples/s "
              f"batched ({mc['nonlinear_batched']['samples']} samples; target >= 60), "
              f"{mc['nonlinear_per_run']['samples_per_s']:.2f} per run: {out['nonlinear_mc_speedup']:.1f}x")
        print(f"nonlinear MPC's compiled SQP: cold compile {out['nonlinear_kernel_compile_s']:.1f} s "
              f"({out['nonlinear_kernel_compile_cpu_s']:.1f} s CPU; first call, empty numba cache)")
    for r in out.get("recovery", []):
        print(f"  recovery {r['inputs']:8s} {r['controller']:14s} theta0_max = {r['theta0_max']:.4f} rad")
    return 0


if __name__ == "__main__":
    sys.exit(main())
