"""The rider in the loop: a human-operator model who leans to ride (:mod:`segctrl.rider.settings`)."""

from segctrl.rider.model import RiderDynamics, rider_dynamics, rider_response
from segctrl.rider.settings import RiderSettings, parse_rider_table, rider_settings

__all__ = ["RiderDynamics", "RiderSettings", "parse_rider_table", "rider_dynamics", "rider_response", "rider_settings"]
