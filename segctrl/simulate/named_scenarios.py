"""The named scenarios every controller is run on: the report's, the SIL's and the studio's.

Each is 16 s long:

- small-signal steps: a 1 m/s speed-command step (``speed_step``), and a 30 N push for
  0.2 s (``push_step``);
- large nonlinear runs: recovery from a 0.2 rad tilt (``tilt``), and a ride
  0 -> 3 -> 5.5 m/s (the S Max tops out near 20 km/h) with a 120 N push (``ride``).
"""

from __future__ import annotations

from segctrl.simulate.scenario import Push, Scenario

__all__ = ["SCENARIO_LABELS", "T_END", "named_scenarios"]

#: Length of every named scenario (s).
T_END = 16.0

#: name -> what the scenario does, as a table or a legend labels it.
SCENARIO_LABELS: dict[str, str] = {
    "speed_step": "speed command step 0 -> 1 m/s at 0.5 s",
    "push_step": "push 30 N for 0.2 s at 0.5 s",
    "tilt": "from theta0 = 0.2 rad, at rest",
    "ride": "ride 0 -> 3 m/s (1 s) -> 5.5 m/s (7 s), push 120 N x 0.3 s at 12 s",
}


def named_scenarios() -> dict[str, Scenario]:
    """The named scenarios, new engine :class:`~segctrl.simulate.scenario.Scenario` objects.

    Returns
    -------
    dict
        ``speed_step``, ``push_step``, ``tilt`` and ``ride`` (see the module docstring), each
        ``T_END`` s long.
    """
    return {
        "speed_step": Scenario(t_end=T_END, speed_command=[(0.0, 0.0), (0.5, 1.0)]),
        "push_step": Scenario(t_end=T_END, pushes=(Push(30.0, 0.2, 0.5),)),
        "tilt": Scenario(t_end=T_END, theta0=0.2),
        "ride": Scenario(t_end=T_END, speed_command=[(0.0, 0.0), (1.0, 3.0), (7.0, 5.5)],
                         pushes=(Push(120.0, 0.3, 12.0),)),
    }
