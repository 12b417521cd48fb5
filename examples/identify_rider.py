"""
Identify the rider from a ride log, then redesign the LQR for him
=================================================================

``examples/ride_log/lqg_ride.csv`` is a ride on the LQG design (gyro with bias, accelerometer,
90-count encoders) by an 80 kg rider whose centre of mass is 0.9 m above the axle, while the
controller was designed for the report's 51.5 kg, 1.0 m rider. Fit both by grey-box
prediction-error estimation (the gyro and accelerometer biases come out beside them), print the
95 % intervals against the truth, and redesign the dLQR for the identified rider
(--quick: the first 12 s of the log).
"""

import sys
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

import segctrl
from segctrl.controllers import LQR
from segctrl.identification import read_log

here = Path(__file__).resolve().parent if "__file__" in globals() else Path.cwd()  # the gallery runs it from examples/
design = segctrl.load_design("lqg")
log = read_log(here / "ride_log" / "lqg_ride.csv", design.section("sensors"))
if "--quick" in sys.argv:  # the first 12 s
    n = round(12.0 / log.dt)
    log = read_log({"t": log.t[:n], "F_T": log.thrust[:n], "beta": log.beta[:n],
                    **{k: v[:n] for k, v in log.channels.items()}}, design.section("sensors"))
res = segctrl.identify(log, design, ["rider_mass", "com_height"])
truth = {"rider_mass": 80.0, "com_height": 0.9}
for name, value in res.estimates.items():
    lo, hi = res.ci95[name]
    print(f"{name:11s} {value:8.4g}  95 % [{lo:.4g}, {hi:.4g}]  truth {truth[name]:g}  "
          f"inside: {lo <= truth[name] <= hi}")
print(f"gyro bias {res.nuisance['gyro_bias']:.4g} rad/s (design: {design.section('sensors').gyro.bias:g})")
print(f"fitted in {res.elapsed_s:.1f} s")

params = res.identified_params()
old = LQR(design.params, inputs="F_T", max_state=[1.0, 1.0, 0.1, 0.5], max_input=[100.0])
new = LQR(params, inputs="F_T", max_state=[1.0, 1.0, 0.1, 0.5], max_input=[100.0])
print(f"K for the report's rider:     {np.round(old.K_, 1).tolist()}")
print(f"K for the identified rider:   {np.round(new.K_, 1).tolist()}")
fig, axes = plt.subplots(2, 1, sharex=True, figsize=(8, 4.5))
for ax, name in zip(axes, ("gyro", "accel_t"), strict=True):
    j = res.channels.index(name)
    ax.plot(res.t, res.measured[:, j], ".", ms=1.5, color="0.5", label="measured")
    ax.plot(res.t, res.predicted[:, j], lw=0.8, label="predicted (identified)")
    ax.axvspan(res.validation_start, res.t[-1], color="C1", alpha=0.12, label="validation")
    ax.set_ylabel(name)
axes[0].legend(fontsize=7)
axes[-1].set_xlabel("t (s)")
plt.show()
