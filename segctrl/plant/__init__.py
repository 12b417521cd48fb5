"""Plant models: the report's ideal no-slip transporter, and the wheel-slip plant."""

from segctrl.plant.ideal import (
    INPUT_NAMES,
    INPUT_UNITS,
    STATE_NAMES,
    STATE_UNITS,
    IdealPlant,
    accelerations,
    energy,
    equilibrium_thrust,
    ideal_rhs,
)
from segctrl.plant.protocol import NullMonitor, Plant, PlantBase, RunMonitor, rk4_step
from segctrl.plant.registry import PLANT_TYPES, make_plant
from segctrl.plant.slip import SlipPlant
from segctrl.plant.slip_params import SlipParams

__all__ = [
    "INPUT_NAMES",
    "INPUT_UNITS",
    "PLANT_TYPES",
    "STATE_NAMES",
    "STATE_UNITS",
    "IdealPlant",
    "NullMonitor",
    "Plant",
    "PlantBase",
    "RunMonitor",
    "SlipParams",
    "SlipPlant",
    "accelerations",
    "energy",
    "equilibrium_thrust",
    "ideal_rhs",
    "make_plant",
    "rk4_step",
]
