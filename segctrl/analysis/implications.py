"""Plain-language design implications drawn from controllability, observability and zeros.

Every sentence is generated from the computed results (nothing is hard-coded for the
transporter): an input set can *balance* the rider if no unstable mode (Re > 0) is
uncontrollable, and can *also regulate speed and position* if it is stabilizable (the
marginal double integrator of x, x_dot is then reachable too). A sensor set supports
output feedback on the modes it detects.
"""

from __future__ import annotations

from typing import Any

from segctrl.analysis._common import fmt_complex

__all__ = ["design_implications", "modes_text", "subspace_text"]


def modes_text(modes: list[dict[str, Any]]) -> str:
    """``"eigenvalue (direction); ..."`` of hidden modes (``re``, ``im``, ``direction``, ``multiplicity``)."""
    seen: dict[str, str] = {}
    for m in modes:
        key = fmt_complex(complex(m["re"], m["im"]), 5) + (f" x{m['multiplicity']}" if m.get("multiplicity", 1) > 1
                                                           else "")
        terms = [f"{v:+.3g} {n}" for n, v in m["direction"].items() if isinstance(v, float) and abs(v) > 1e-6]
        seen.setdefault(key, " ".join(terms).lstrip("+"))
    return "; ".join(f"{k} ({v})" for k, v in seen.items())


def subspace_text(basis: list[dict[str, float]]) -> str:
    """``span{x, x_dot}`` if the hidden subspace is spanned by state axes, else ``""``."""
    if not basis:
        return ""
    names = [n for n in basis[0] if max(abs(b[n]) if isinstance(b[n], float) else 1.0 for b in basis) > 1e-9]
    return f", subspace span{{{', '.join(names)}}}" if len(names) == len(basis) else ""


def design_implications(controllability: dict[str, Any], observability: dict[str, Any],
                        transfers: dict[str, Any] | None = None) -> list[str]:
    """Sentences for the ``analyze`` report (inputs: the ``to_dict()`` forms, keyed by set name)."""
    out: list[str] = []
    for name, c in controllability.items():
        hidden = c["uncontrollable_modes"]
        unstable_hidden = [m for m in hidden if m["kind"] == "unstable"]
        if c["controllable"]:
            out.append(f"Inputs {name}: controllable (rank {c['rank']}/{c['n_states']}): can balance the rider "
                       "and also regulate speed and position.")
        elif not unstable_hidden and c["stabilizable"]:
            out.append(f"Inputs {name}: stabilizable (rank {c['rank']}): can balance and regulate; the "
                       f"uncontrollable modes {modes_text(hidden)} decay by themselves.")
        elif not unstable_hidden:
            out.append(f"Inputs {name}: rank {c['rank']}/{c['n_states']}, not stabilizable. The unstable mode is "
                       f"controllable, so {name} can balance the rider, but it cannot reach "
                       f"{modes_text(hidden)}: it cannot regulate speed or position (that combination keeps "
                       "whatever value it has, so the base keeps rolling).")
        else:
            out.append(f"Inputs {name}: cannot even balance: unstable mode(s) {modes_text(unstable_hidden)} "
                       "are uncontrollable.")
    for name, o in observability.items():
        hidden = o["unobservable_modes"]
        if o["observable"]:
            out.append(f"Sensors {name}: observable: an observer can estimate the full state.")
        elif o["detectable"]:
            out.append(f"Sensors {name}: detectable: the unseen modes {modes_text(hidden)} are stable.")
        else:
            unstable = [m for m in hidden if m["kind"] == "unstable"]
            what = ("cannot even detect the fall" if unstable else
                    "enough to balance (the pendulum modes are seen), not to regulate speed or position")
            span = subspace_text(o.get("unobservable_subspace", []))
            out.append(f"Sensors {name}: not detectable, blind to {modes_text(hidden)}{span}: {what}.")
    for key, t in (transfers or {}).items():
        if t.get("non_minimum_phase"):
            out.append(f"{key} is non-minimum phase: " + " ".join(t["limits"]))
    return out
