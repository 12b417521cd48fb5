"""
Bring your own controller (python-control)
==========================================

A controller designed with python-control, brought into segctrl and compared with the shipped
ones; the figure overlays the pitch of both runs.

The design: python-control's ``dlqr`` on the thrust F_T (the shipped LQR's Bryson weights)
plus a Kalman predictor (``dlqe``) that measures only the position x (wheel encoder) and the
pitch theta (IMU angle) and estimates the two rates. The result is a discrete state-space
from the measurement to F_T, handed to segctrl as ``control.StateSpace`` and, through a
design file, as a .npz file. segctrl then gives it the same treatment as LQR: closed-loop
poles and margins (``segctrl design``), the nonlinear engine, and the report.

--quick: the design, its poles and one scenario beside the shipped LQR (the test suite);
without it, also the report of the shipped LQR and cascade PID beside it (``--out DIR``).
"""

import sys
import tempfile
from pathlib import Path

import control
import matplotlib.pyplot as plt
import numpy as np

from segctrl.cli import main
from segctrl.controllers import controller_from_design
from segctrl.controllers.statespace import StateSpaceController
from segctrl.design import load_design
from segctrl.design_analysis import analyze_design
from segctrl.linearization import upright_closed_form
from segctrl.simulate.closedloop import Push, Scenario, simulate

QUICK = "--quick" in sys.argv
DT = 0.01

# ---- designed elsewhere: python-control only
plant = upright_closed_form().discretize(DT)
A, B = plant.A, plant.B[:, :1]                               # drive F_T only
Q = np.diag(1.0 / np.array([1.0, 1.0, 0.1, 0.5]) ** 2)       # Bryson: x, x_dot, theta, theta_dot
R = np.array([[1.0 / 100.0 ** 2]])                           # F_T within 100 N
K, _, _ = control.dlqr(A, B, Q, R)
C = np.array([[1.0, 0, 0, 0], [0, 0, 1.0, 0]])               # measured: x (m), theta (rad)
L, _, _ = control.dlqe(A, np.eye(4), C, np.diag([1e-6, 1e-4, 1e-6, 1e-2]), np.diag([1e-6, 1e-6]))
# controller: xhat+ = (A - B K - L C) xhat + L y_meas, F_T = -K xhat; inputs x, x_dot, theta, theta_dot
Bc = L @ C                                                   # the rates are not read (zero columns)
lqg = control.ss(A - B @ K - L @ C, Bc, -K, np.zeros((1, 4)), DT)
print(f"python-control design: K = {np.array2string(K[0], precision=4)}, observer poles |z| max = "
      f"{np.max(np.abs(np.linalg.eigvals(A - L @ C))):.4f}")

# ---- into segctrl from Python
ctrl = StateSpaceController(system=lqg, drives="F_T", stable=True)
poles = np.abs(ctrl.poles_)
print(f"segctrl closed loop: {len(poles)} poles, max |z| = {poles.max():.5f} (stable: {bool(poles.max() < 1)})")

# ---- and through a design file (what `segctrl design`, `montecarlo` and `report` read)
out = Path(sys.argv[sys.argv.index("--out") + 1]) if "--out" in sys.argv else Path(tempfile.mkdtemp())
out.mkdir(parents=True, exist_ok=True)
np.savez(out / "lqg.npz", Ac=lqg.A, Bc=lqg.B, Cc=lqg.C, Dc=lqg.D, dt=DT)
(out / "lqg.toml").write_text('name = "lqg"\ndescription = "python-control dlqr + dlqe (x, theta measured)"\n\n'
                              '[controller]\ntype = "statespace"\nfile = "lqg.npz"\ndrives = "F_T"\n'
                              'stable = true\n', encoding="utf-8")
rep = analyze_design(load_design(out / "lqg.toml"))
m = rep.margins
print(f"segctrl design lqg.toml: stable {rep.stable}, phase margin {m['phase_margin_deg']:.1f} deg, "
      f"gain margin {m['gain_margin_db']:.1f} dB, delay margin {m['delay_margin_s']:.3f} s")

scenario = Scenario(t_end=5.0 if QUICK else 20.0, theta0=0.1, pushes=(Push(100.0, 0.2, 2.0),))
print(f"{'controller':<12} {'tipped':>6} {'max|theta|':>10} {'settle s':>8} {'peak F_T':>8}")
fig, ax = plt.subplots(figsize=(8, 4), layout="constrained")
for name, c in (("lqr", controller_from_design(load_design("lqr"))), ("lqg", ctrl)):
    run = simulate(c, None, scenario, substep=5e-3 if QUICK else 1e-3)
    r = run.metrics
    ax.plot(run.t, run.states[:, 2], label=name)
    print(f"{name:<12} {r['tipped']!s:>6} {r['max_abs_theta']:10.4f} {r['settling_time']:8.2f} "
          f"{r['peak_thrust']:8.1f}")

ax.set(xlabel="t (s)", ylabel="theta (rad)", title="tilt 0.1 rad, push 100 N at 2 s: shipped LQR vs imported LQG")
ax.legend()

if not QUICK:  # the report: the shipped LQR and cascade PID beside the imported design
    code = main(["report", "lqr", "pid_cascade", str(out / "lqg.toml"), "--out", str(out / "report"),
                 "--samples", "200", "--nonlinear-samples", "2", "--no-animation"])
    print(f"report in {out / 'report'} (exit {code})")
    plt.show()
