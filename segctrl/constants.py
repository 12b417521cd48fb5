"""Physical and engine constants shared by the plants and the simulators (one definition each).

The noise generator's constants live with the generator, in :mod:`segctrl.simulate.noise`.
"""

from __future__ import annotations

import math

__all__ = ["MAX_SLOPE", "TIP_ANGLE"]

#: The report's tip criterion (rad): the rider has fallen when |theta| >= pi/2.
TIP_ANGLE: float = math.pi / 2
#: Largest ground slope (rad) a plant accepts (exclusive): |slope| < pi/4.
MAX_SLOPE: float = math.pi / 4
