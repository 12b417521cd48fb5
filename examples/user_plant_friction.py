"""
A plant of your own: the transporter with viscous wheel friction
================================================================

``examples/user_plant/viscous_plant.py`` holds a plant class written outside segctrl: the
report's transporter with a viscous friction force -c x_dot on the base, its one parameter
``friction`` declared with its range. The design beside it names it with
``[plant] type = "viscous_plant:ViscousPlant"`` and ``friction = 8.0``. segctrl designs the LQR
on the linearization of that plant's own equations, simulates them and runs a small Monte
Carlo on them; the response is drawn beside the same controller on the ideal plant
(--quick: 4 samples, 3 s runs, a 5 ms RK4 step).
"""

import sys
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt

from segctrl.controllers import controller_from_design
from segctrl.design import load_design
from segctrl.linearization import design_linear_model
from segctrl.plant.registry import plant_from_design
from segctrl.robustness.campaign import run_campaign
from segctrl.simulate.closedloop import Scenario, simulate

quick = "--quick" in sys.argv
try:
    HERE = Path(__file__).resolve().parent
except NameError:  # the documentation's gallery runs the example's code from its folder, without __file__
    HERE = Path.cwd()
design = load_design(HERE / "user_plant" / "viscous.toml")
plant = plant_from_design(design)  # the user's class, with friction = 8 N s/m from the table
print(f"plant: {type(plant).__name__}, friction = {plant.viscous.friction:g} N s/m")
model = design_linear_model(design)  # its rhs linearized (central differences: it has no casadi form)
print(f"d x_ddot / d x_dot = {model.A[1, 1]:.4f} 1/s (0 on the ideal plant)")
ctrl = controller_from_design(design)
print(f"K = {ctrl.K_.round(2).tolist()}")

scenario = Scenario(t_end=3.0 if quick else 8.0, theta0=0.1)
substep = 5e-3 if quick else 1e-3
own = simulate(ctrl, design.params, scenario, plant=plant, substep=substep)
ideal = simulate(ctrl, design.params, scenario, substep=substep)
print(f"viscous plant: tipped {own.metrics['tipped']}, final x = {own.metrics['final_x']:.4f} m")
print(f"ideal plant:   tipped {ideal.metrics['tipped']}, final x = {ideal.metrics['final_x']:.4f} m")
assert not own.metrics["tipped"]

with tempfile.TemporaryDirectory() as folder:
    mc = run_campaign(design, samples=4 if quick else 40, store=Path(folder) / "viscous.sqlite")
print(f"Monte Carlo on the viscous plant: {mc.samples} runs, upright fraction "
      f"{mc.controllers['lqr']['upright_fraction']:g}")

fig, ax = plt.subplots(figsize=(7, 3.5), layout="constrained")
ax.plot(own.t, own.states[:, 1], label="viscous plant (its own equations)")
ax.plot(ideal.t, ideal.states[:, 1], "--", label="ideal plant")
ax.set_xlabel("t (s)")
ax.set_ylabel("x_dot (m/s)")
ax.legend()
if not quick:
    plt.show()
