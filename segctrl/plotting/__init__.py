"""All matplotlib code of segctrl lives here; results hand their data to these functions.

Every ``plot_*`` function takes its data (arrays or a result object) and the keywords
``ax=None, path=None, title=None``:

* ``ax=None`` makes a Figure of its own; one Axes draws the function's headline panel
  into it (a time response: pitch against time); a sequence of Axes, one per panel in the
  documented order, draws every panel. A single-panel function returns its Axes, a
  multi-panel one its Figure (the Axes, when drawing only the headline panel into one).
* ``path`` saves the figure atomically (format from the suffix).
* Drawing and saving run inside ``matplotlib.rc_context(STYLE)``
  (:mod:`segctrl.plotting.style`): no backend is selected, rcParams are left as they were,
  and no figure is registered with pyplot (figures have an Agg canvas of their own).

matplotlib is imported inside the functions, so ``import segctrl`` stays light; this
package imports nothing of segctrl that imports it (sweep, report, cli, simulate).
"""

from __future__ import annotations

from segctrl.plotting.animation import animate_runs
from segctrl.plotting.closedloop import plot_batch_theta, plot_closed_loop
from segctrl.plotting.envelope import plot_envelope
from segctrl.plotting.estimation import plot_tilt_estimates
from segctrl.plotting.freq import plot_bode, plot_nyquist, plot_root_locus
from segctrl.plotting.gang import plot_gang_of_four
from segctrl.plotting.heatmap import plot_sweep
from segctrl.plotting.identification import plot_identification
from segctrl.plotting.openloop import plot_sensitivity_law, plot_table2
from segctrl.plotting.poles import plot_pole_map
from segctrl.plotting.recommendation import plot_recommendation
from segctrl.plotting.responses import plot_responses, plot_solve_times
from segctrl.plotting.rider import plot_ride, plot_rideability_region, plot_rider_steps
from segctrl.plotting.robustness import plot_failure_vs_parameter, plot_upright_fraction
from segctrl.plotting.slipplot import plot_slip_open_loop
from segctrl.plotting.style import STYLE, styled
from segctrl.plotting.timeplot import plot_open_loop
from segctrl.plotting.worstcase import plot_worst_case

__all__ = [
    "STYLE",
    "animate_runs",
    "plot_batch_theta",
    "plot_bode",
    "plot_closed_loop",
    "plot_envelope",
    "plot_failure_vs_parameter",
    "plot_gang_of_four",
    "plot_identification",
    "plot_nyquist",
    "plot_open_loop",
    "plot_pole_map",
    "plot_recommendation",
    "plot_responses",
    "plot_ride",
    "plot_rideability_region",
    "plot_rider_steps",
    "plot_root_locus",
    "plot_sensitivity_law",
    "plot_slip_open_loop",
    "plot_solve_times",
    "plot_sweep",
    "plot_table2",
    "plot_tilt_estimates",
    "plot_upright_fraction",
    "plot_worst_case",
    "styled",
]
