"""Physical and engine constants shared by the plants and the simulators (one definition each).

The noise generator's constants live with the generator, in :mod:`segctrl.simulate.noise`.
"""

from __future__ import annotations

import math

__all__ = ["MAX_SLOPE", "SPEED_MAX", "TIP_ANGLE"]

#: The report's tip criterion (rad): the rider has fallen when |theta| >= pi/2.
TIP_ANGLE: float = math.pi / 2
#: Largest ground slope (rad) a plant accepts (exclusive): |slope| < pi/4.
MAX_SLOPE: float = math.pi / 4
#: Top speed of the class (m/s): 20 km/h, the governed top speed of the Ninebot S Max and of the
#: Segway PT i2/x2 (12.5 mph), the usual limit for personal light electric vehicles. The run
#: verdict's runaway bound and the recovery criterion's speed bound.
SPEED_MAX: float = 20.0 / 3.6
