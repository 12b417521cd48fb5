"""The ``[analysis]`` table of a design file: settings of the loop analysis only.

::

    [analysis]
    delay = 0.012        # s, pure delay at the plant input added to the analysed loop

The delay enters the margins, Bode and Nyquist of ``segctrl design`` and of the report's
loop analysis (exactly: the plant is discretized with it, whole samples and the fractional
part, :func:`segctrl.analysis.loops.delayed_zoh`). Simulations do not see it: they keep the
``[scenario]`` table's ``delay_steps`` (controller samples).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from segctrl.design import check_keys, check_value
from segctrl.validation import Interval

__all__ = ["ANALYSIS_KEYS", "DELAY_RANGE", "AnalysisSettings", "analysis_settings", "parse_analysis_table"]

ANALYSIS_KEYS = ("delay",)

#: A pure delay (s): finite and >= 0.
DELAY_RANGE = Interval(0.0, math.inf, unit="s")


@dataclass(frozen=True)
class AnalysisSettings:
    """Parsed ``[analysis]`` table.

    Attributes
    ----------
    delay : float
        Pure delay (s) at the plant input of the analysed loop (0: none).
    """

    delay: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        return {"delay": self.delay}


def parse_analysis_table(table: Mapping[str, Any], ctx: Any) -> AnalysisSettings:
    """Parser of the ``[analysis]`` table (registered in :data:`segctrl.design.SECTION_PARSERS`)."""
    check_keys(table, ANALYSIS_KEYS, ctx)
    delay = float(check_value(table, "delay", DELAY_RANGE, ctx)) if "delay" in table else 0.0
    return AnalysisSettings(delay=delay)


def analysis_settings(design: Any) -> AnalysisSettings:
    """A design's ``[analysis]`` settings (defaults if it has no such table, or no design)."""
    if design is None:
        return AnalysisSettings()
    sec = design.section("analysis")
    return sec if isinstance(sec, AnalysisSettings) else AnalysisSettings()
