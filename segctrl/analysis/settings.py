"""The ``[analysis]`` table of a design file: settings of the loop analysis only.

::

    [analysis]
    delay = 0.012                # s, pure delay at the plant input added to the analysed loop
    gain_margin_db = 6.0         # dB each way   } the margin floor (default MIL-F-9490D's,
    phase_margin_deg = 45.0      # deg           } segctrl.analysis.floor); every crossover
    delay_margin_samples = 2.0   # samples left beyond the analysed delay

The delay enters every analysed loop (the state feedback and the output feedback on the
sensors): the margins, Bode and Nyquist of ``segctrl design`` and of the report's
loop analysis (exactly: the plant is discretized with it, whole samples and the fractional
part, :func:`segctrl.analysis.loops.delayed_zoh`). Simulations do not see it: they keep the
``[scenario]`` table's ``delay_steps`` (controller samples).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from segctrl.analysis.floor import MARGIN_FLOOR_SOURCE, MarginFloor
from segctrl.constants import MAX_DELAY_STEPS
from segctrl.design import check_keys, check_value
from segctrl.validation import Interval

__all__ = ["ANALYSIS_KEYS", "DELAY_RANGE", "FLOOR_CONSTRAINTS", "MAX_ANALYSIS_DELAY", "AnalysisSettings",
           "analysis_settings", "parse_analysis_table"]

#: Longest analysed pure delay (s): 10 s, the measurement delay's bound of
#: :data:`segctrl.constants.MAX_DELAY_STEPS` (1000 samples) at the default 100 Hz. The upright's
#: unstable pole (+3.5 rad/s for the report's transporter) doubles an error every 0.2 s, so no
#: loop balances with a delay of seconds; beyond, only the analysed loop's size grows (two
#: states per delayed sample). In samples of the controller's dt the same 1000-sample bound
#: holds (:func:`segctrl.limits.check_delay`, checked before the loop is built).
MAX_ANALYSIS_DELAY: float = MAX_DELAY_STEPS * 0.01
#: A pure delay (s): finite, in [0, MAX_ANALYSIS_DELAY].
DELAY_RANGE = Interval(0.0, MAX_ANALYSIS_DELAY, unit="s")

#: The margin floor's keys and their ranges (the defaults: :class:`~segctrl.analysis.floor.MarginFloor`).
FLOOR_CONSTRAINTS: dict[str, Interval] = {
    "gain_margin_db": Interval(0.0, 60.0, unit="dB"),
    "phase_margin_deg": Interval(0.0, 90.0, unit="deg"),
    "delay_margin_samples": Interval(0.0, 1000.0, unit="samples"),
}

ANALYSIS_KEYS = ("delay", *FLOOR_CONSTRAINTS)


@dataclass(frozen=True)
class AnalysisSettings:
    """Parsed ``[analysis]`` table.

    Attributes
    ----------
    delay : float
        Pure delay (s) at the plant input of the analysed loop (0: none).
    floor : MarginFloor
        The margins the judged loop must keep (source: the design's file where it sets any).
    """

    delay: float = 0.0
    floor: MarginFloor = field(default_factory=MarginFloor)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        return {"delay": self.delay, "margin_floor": self.floor.to_dict()}


def parse_analysis_table(table: Mapping[str, Any], ctx: Any) -> AnalysisSettings:
    """Parser of the ``[analysis]`` table (registered in :data:`segctrl.design.SECTION_PARSERS`)."""
    check_keys(table, ANALYSIS_KEYS, ctx)
    delay = float(check_value(table, "delay", DELAY_RANGE, ctx)) if "delay" in table else 0.0
    floor = {key: float(check_value(table, key, rng, ctx)) for key, rng in FLOOR_CONSTRAINTS.items() if key in table}
    if floor:
        source = f"[analysis] of {ctx.source} (default: {MARGIN_FLOOR_SOURCE})"
        return AnalysisSettings(delay=delay, floor=MarginFloor(**floor, source=source))
    return AnalysisSettings(delay=delay)


def analysis_settings(design: Any) -> AnalysisSettings:
    """A design's ``[analysis]`` settings (defaults if it has no such table, or no design)."""
    if design is None:
        return AnalysisSettings()
    sec = design.section("analysis")
    return sec if isinstance(sec, AnalysisSettings) else AnalysisSettings()
