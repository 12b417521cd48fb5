"""The margin floor a design's loop is judged against, declared once with its source.

Default: the stability margins of the flight-control requirement MIL-F-9490D (Flight Control
Systems -- Design, Installation and Test of Piloted Aircraft, General Specification For, 1975):
a gain margin of 6 dB each way and a phase margin of 45 deg at the loop's break point; plus a
delay margin of two controller samples beyond the analysed delay (the analysed loop already
carries that delay, so what is left must be two samples).
Every crossover counts: each phase crossover's gain (upward and downward) and each gain
crossover's phase and delay margin, not only the nearest. A loop that is unstable has no
margins: it is judged unstable, with its spectral radius.

A design overrides the floor in its ``[analysis]`` table (:mod:`segctrl.analysis.settings`).
:meth:`MarginFloor.judge` is the one judgement: ``segctrl design``
(:class:`segctrl.design_analysis.DesignAnalysis`), the report and the studio show its words.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

__all__ = ["MARGIN_FLOOR_SOURCE", "MarginFloor"]

#: Where the default floor comes from.
MARGIN_FLOOR_SOURCE = ("MIL-F-9490D (flight control systems): gain margin 6 dB each way, phase margin 45 deg; "
                       "delay margin: two samples beyond the analysed delay")


@dataclass(frozen=True)
class MarginFloor:
    """Least margins a loop must keep at every crossover.

    Attributes
    ----------
    gain_margin_db : float
        Gain margin each way (dB): no phase crossover with a gain change within +-this.
    phase_margin_deg : float
        Phase margin (deg) at every gain crossover.
    delay_margin_samples : float
        Delay margin left in the analysed loop (controller samples), beyond its analysed delay.
    source : str
        Where the numbers come from.
    """

    gain_margin_db: float = 6.0
    phase_margin_deg: float = 45.0
    delay_margin_samples: float = 2.0
    source: str = MARGIN_FLOOR_SOURCE

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        return {"gain_margin_db": self.gain_margin_db, "phase_margin_deg": self.phase_margin_deg,
                "delay_margin_samples": self.delay_margin_samples, "source": self.source}

    def judge(self, margins: Mapping[str, Mapping[str, Any]], dt: float, loop: str) -> list[str]:
        """Where the loop falls below the floor: one sentence per shortfall (empty: it meets it).

        Parameters
        ----------
        margins : mapping
            Plant input name -> the margins dict of the loop broken there
            (:meth:`segctrl.analysis.margins.MarginsResult.to_dict`).
        dt : float
            The controller's sample period (s).
        loop : str
            The judged loop's name, for the words ("on the sensors", "state feedback").
        """
        out: list[str] = []
        need_dm = self.delay_margin_samples * dt
        for name, m in margins.items():
            where = f"{loop}, plant input {name}"
            if not m.get("closed_loop_stable", True):
                r = m.get("spectral_radius")
                out.append(f"{where}: the loop is unstable" + (f" (spectral radius {r:.4g})" if r is not None else "")
                           + (f" with its analysed delay of {m['delay_s']:g} s" if m.get("delay_s") else "")
                           + ": it has no margins")
                continue
            lo = 10 ** (-self.gain_margin_db / 20)
            hi = 10 ** (self.gain_margin_db / 20)
            for c in (m.get("crossovers") or {}).get("phase", []):
                g = float(c["gain"])
                if lo < g < hi:
                    db = 20 * math.log10(g)
                    out.append(f"{where}: gain margin {db:+.2f} dB at {c['omega']:.4g} rad/s, "
                               f"{self.gain_margin_db - abs(db):.2f} dB short of +-{self.gain_margin_db:g} dB")
            for c in (m.get("crossovers") or {}).get("gain", []):
                pm = float(c["phase_margin_deg"])
                if pm < self.phase_margin_deg:
                    out.append(f"{where}: phase margin {pm:.2f} deg at {c['omega']:.4g} rad/s, "
                               f"{self.phase_margin_deg - pm:.2f} deg short of {self.phase_margin_deg:g} deg")
            dm = m.get("delay_margin_s")
            if dm is not None and dm < need_dm:
                out.append(f"{where}: delay margin {1e3 * dm:.1f} ms, {1e3 * (need_dm - dm):.1f} ms short of "
                           f"{self.delay_margin_samples:g} samples ({1e3 * need_dm:.0f} ms) beyond the analysed "
                           f"delay of {m.get('delay_s', 0.0):g} s")
        return out
