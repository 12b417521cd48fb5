r"""A design's uncertain box: the ranges of its ``[transporter]`` parameters its ``[uncertainty]`` gives.

:func:`uncertain_box` reads the distributions the design's ``[uncertainty]`` table already parsed
(:class:`segctrl.robustness.uncertainty.Dist`: the Monte Carlo's own objects, not parsed again)
and gives, for each physical parameter a distribution names (:data:`UNCERTAIN_FIELDS`), the
interval :func:`~segctrl.robust.ureal` takes:

* a ``uniform`` (or any distribution truncated with ``low``/``high``) gives its support;
* an unbounded side -- a ``normal`` without ``low``/``high``, a ``lognormal`` -- is cut at the
  :data:`QUANTILE` (0.1 %) or 1 - :data:`QUANTILE` (99.9 %) quantile of the distribution as the
  Monte Carlo draws it (its own inverse CDF), and a note says so;
* ``rider_height`` is no plant parameter: ``com_height`` and ``rider_inertia`` follow from rider
  mass and stature by the anthropometric rule (:mod:`segctrl.robustness.anthropometry`, Winter
  2009) and enter as the interval of their image over the (mass, height) rectangle: the minimum
  and maximum over a :data:`GRID` x :data:`GRID` grid that holds the corners; where the grid shows
  the rule monotone along both axes the extremes are the corners' (exact), else they are widened
  by :data:`GRID_PAD` of the range, and the note says which;
* a ``fixed`` value other than the design's nominal is the one point the Monte Carlo uses;
* where the design's nominal lies outside (or on the end of) an interval, the interval is widened
  to hold it strictly inside (by :data:`WIDEN_MARGIN` of its width) and a note says so.

A design without ``[uncertainty]`` takes designs/robust.toml's (the box of the report's Monte
Carlo), with a note. Keys that are not parameters of the linear loop (initial state, noise,
delay, pushes, limits, sensors) are listed in a note as left to the Monte Carlo. An explicit box
(``overrides``, the command's ``--box``) is taken as given: it is never widened, so a nominal
outside it is an error.

The module reads the parsed table through its attributes (``dists``, ``anthropometry``,
``pushes``; each ``Dist``'s ``kind``, ``args``, ``transform``): segctrl.robust sits below the
Monte Carlo in the layers and imports none of it.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from segctrl.analysis.margins import loop_margins
from segctrl.design import Design, load_design
from segctrl.errors import ParameterError, suggest
from segctrl.params import PARAMETER_CONSTRAINTS, PARAMETER_DOCS, TransporterParams
from segctrl.robust.system import UncertainSystem
from segctrl.robust.transporter import UNCERTAIN_FIELDS, box_entry
from segctrl.validation import Interval, shown

__all__ = ["DEFAULT_BOX_DESIGN", "GRID", "GRID_PAD", "QUANTILE", "WIDEN_MARGIN", "SampledDiskMargins", "UncertainBox",
           "sampled_disk_margins", "uncertain_box"]

#: Where an unbounded distribution is cut: its QUANTILE and 1 - QUANTILE quantiles (0.1 % and
#: 99.9 %). A worst case over a box reaching the distribution's far tails would be decided by
#: riders the Monte Carlo draws once in thousands of runs (and a normal's support is the whole
#: valid range): 0.1 % per side keeps 99.8 % of the draws inside the box (a normal: mean +- 3.09 std)
#: and is the order of the Monte Carlo's own resolution at its default 1,000-10,000 samples.
QUANTILE = 0.001
#: Points per axis of the (rider_mass, rider_height) grid the derived intervals are taken over
#: (the ends included, so the corners are on it).
GRID = 101
#: Share of a derived interval's width it is widened by on a side where the rule is not monotone on
#: the grid (an interior extreme may lie between grid points).
GRID_PAD = 1e-3
#: Share of an interval's width (after holding the nominal) by which a widened interval reaches past
#: the nominal, so that the nominal is strictly inside (:func:`~segctrl.robust.ureal`).
WIDEN_MARGIN = 0.01
#: The shipped design whose [uncertainty] a design without one takes (the report's campaign).
DEFAULT_BOX_DESIGN = "robust"

_DERIVED = ("com_height", "rider_inertia")
_COUNT = Interval(1, 10**7, integer=True, unit="")
_SEED = Interval(0, 2**63 - 1, integer=True, unit="")


@dataclass(frozen=True)
class UncertainBox:
    """The uncertain box of a design (module docstring).

    Attributes
    ----------
    parameters : list of dict
        ``{"name", "nominal", "low", "high"}`` per uncertain parameter, in ``[transporter]`` names
        (the order of :data:`~segctrl.robust.transporter.UNCERTAIN_FIELDS`), values in the
        parameter's unit.
    box : dict of str -> (float, float)
        ``name -> (low, high)``, what :func:`~segctrl.robust.transporter.upright_plant` takes.
    notes : list of str
        Where the box comes from: quantile cuts, derived intervals, widenings, the default box,
        what is left to the Monte Carlo.
    nominal : TransporterParams
        The design's transporter.
    source : str
        Where the distributions come from: the design's source, or the default box design's.
    """

    parameters: list[dict[str, Any]]
    box: dict[str, tuple[float, float]]
    notes: list[str]
    nominal: TransporterParams
    source: str
    spec: Any = field(default=None, repr=False)  # the parsed [uncertainty] table the draws use
    drawn: dict[str, tuple[float, float]] = field(default_factory=dict, repr=False)  # override-only: uniform

    @property
    def names(self) -> list[str]:
        """The uncertain parameters' names, in order."""
        return [p["name"] for p in self.parameters]

    def sample(self, n: int, seed: int = 0) -> list[dict[str, float]]:
        """Draw ``n`` parameter sets from the same distributions, clipped into the box.

        Each box parameter with a distribution is drawn through that distribution's inverse CDF;
        ``com_height`` and ``rider_inertia`` of a rule are derived per draw from the drawn rider
        mass and height (the rule's own ``derive``); a parameter only an explicit box names is
        drawn uniformly in it. Every value is then clipped into the box (the cut tails).

        Parameters
        ----------
        n : int
            Number of parameter sets (>= 1).
        seed : int
            Seed of the draws (>= 0).

        Returns
        -------
        list of dict of str -> float
            One ``{name: value}`` per set, over :attr:`names`.
        """
        n = int(_COUNT.check("sample n", n))
        seed = int(_SEED.check("sample seed", seed))
        rng = np.random.default_rng(seed)
        dists = self.spec.dists if self.spec is not None else {}
        drawn_keys = [k for k in (*UNCERTAIN_FIELDS, "rider_height") if k in dists]
        u = rng.random((n, len(drawn_keys) + len(self.drawn)))
        cols: dict[str, np.ndarray] = {}
        for j, key in enumerate(drawn_keys):
            cols[key] = np.asarray(dists[key].transform(u[:, j]), dtype=float)
        if self.spec is not None and self.spec.anthropometry is not None:
            mass = cols.get("rider_mass", np.full(n, self.nominal.rider_mass))
            cols["com_height"], cols["rider_inertia"] = self.spec.anthropometry.derive(mass, cols["rider_height"])
        for j, (key, (lo, hi)) in enumerate(self.drawn.items(), start=len(drawn_keys)):
            cols[key] = lo + (hi - lo) * u[:, j]
        out = np.column_stack([np.clip(cols[name], *self.box[name]) if name in cols
                               else np.full(n, getattr(self.nominal, name)) for name in self.names])
        return [dict(zip(self.names, (float(v) for v in row), strict=True)) for row in out]

    def restricted(self, names: list[str]) -> UncertainBox:
        """The same box with only ``names`` uncertain (the others at the design's nominal; a note says so).

        Raises
        ------
        ParameterError
            For a name that is not a parameter of this box (naming the box's).
        """
        for name in names:
            if name not in self.box:
                raise ParameterError(f"--params {name!r}: not an uncertain parameter of this box"
                                     f"{suggest(str(name), self.box)}; allowed: {', '.join(self.names)}")
        keep = [p for p in self.parameters if p["name"] in names]
        rest = [n for n in self.names if n not in names]
        note = (f"only {', '.join(p['name'] for p in keep)} uncertain (--params): {', '.join(rest)} at the design's "
                "nominal") if rest else None
        return replace(self, parameters=keep, box={k: v for k, v in self.box.items() if k in names},
                       notes=[*self.notes, note] if note else list(self.notes))

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready: ``parameters`` and ``notes``."""
        return {"parameters": [dict(p) for p in self.parameters], "notes": list(self.notes)}


def _unit(name: str) -> str:
    return PARAMETER_DOCS[name][1] if name in PARAMETER_DOCS else "m"


def _fmt(value: float) -> str:
    return f"{value:.4g}"


def _implicit_limit(limit: Interval, side: str) -> float:
    """The bound the [uncertainty] parser puts on a side nobody bounded: the valid range's (open: just inside)."""
    if side == "low":
        v = limit.low
        return float(np.nextafter(v, math.inf)) if limit.low_open and math.isfinite(v) else v
    v = limit.high
    return float(np.nextafter(v, -math.inf)) if limit.high_open and math.isfinite(v) else v


def _dist_text(dist: Any) -> str:
    a = dist.args
    if dist.kind == "normal":
        return f"normal(mean {a['mean']:g}, std {a['std']:g})"
    if dist.kind == "lognormal":
        return f"lognormal(median {math.exp(a['mu']):.4g}, sigma {a['sigma']:g})"
    return dist.kind


def _range(key: str, dist: Any, limit: Interval, notes: list[str]) -> tuple[float, float] | None:
    """The interval a distribution gives (module docstring); None for a point."""
    kind = dist.kind
    if kind == "fixed":
        return None
    if kind == "uniform":
        lo, hi = float(dist.args["low"]), float(dist.args["high"])
    elif kind in ("normal", "lognormal"):
        lo, hi = float(dist.args["low"]), float(dist.args["high"])
        # a side the user did not bound holds the valid range's limit: cut it at the quantile
        cut_lo = not math.isfinite(lo) or lo <= _implicit_limit(limit, "low") or (kind == "lognormal" and lo <= 0)
        cut_hi = not math.isfinite(hi) or hi >= _implicit_limit(limit, "high")
        q = np.asarray(dist.transform(np.array([QUANTILE, 1 - QUANTILE])), dtype=float)
        sides = []
        if cut_lo:
            lo = float(q[0])
            sides.append(f"{100 * QUANTILE:g} %")
        if cut_hi:
            hi = float(q[1])
            sides.append(f"{100 * (1 - QUANTILE):g} %")
        if sides:
            notes.append(f"{key}: {_dist_text(dist)} is unbounded; cut at its {' and '.join(sides)} "
                         f"quantile{'s' if len(sides) > 1 else ''}: [{_fmt(lo)}, {_fmt(hi)}] {_unit(key)}")
    else:
        raise ParameterError(f"[uncertainty] {key}: distribution {kind!r} cannot give a range; "
                             "allowed: fixed, uniform, normal, lognormal")
    if not (math.isfinite(lo) and math.isfinite(hi)) or lo > hi:
        raise ParameterError(f"[uncertainty] {key}: {_dist_text(dist)} gives no finite range "
                             f"([{shown(lo)}, {shown(hi)}]); allowed: finite low <= high")
    return lo, hi


def _derived_ranges(spec: Any, mass: tuple[float, float], height: tuple[float, float],
                    notes: list[str]) -> dict[str, tuple[float, float]]:
    """Intervals of com_height and rider_inertia over the (mass, height) rectangle (module docstring)."""
    ms = np.linspace(mass[0], mass[1], GRID) if mass[1] > mass[0] else np.array([mass[0]])
    hs = np.linspace(height[0], height[1], GRID)
    mm, hh = np.meshgrid(ms, hs, indexing="ij")
    lg, ig = spec.anthropometry.derive(mm.ravel(), hh.ravel())
    out: dict[str, tuple[float, float]] = {}
    how = []
    for key, vals in zip(_DERIVED, (lg, ig), strict=True):
        v = np.asarray(vals, dtype=float).reshape(mm.shape)
        monotone = all(bool(np.all(d >= 0) or np.all(d <= 0)) for d in
                       (np.diff(v, axis=ax) for ax in (0, 1)) if d.size)
        lo, hi = float(v.min()), float(v.max())
        if not monotone:
            pad = GRID_PAD * (hi - lo)
            lo, hi = lo - pad, hi + pad
        out[key] = (lo, hi)
        how.append(f"{key} [{_fmt(lo)}, {_fmt(hi)}] {_unit(key)}"
                   + (" (monotone on the grid: the corners' values)" if monotone else
                      f" (not monotone: the grid's extremes widened by {100 * GRID_PAD:g} % of the range)"))
    grid = f"{len(ms)} x {len(hs)}" if len(ms) > 1 else f"{len(hs)} heights at the nominal mass"
    notes.append(f"com_height and rider_inertia derive from rider_mass [{_fmt(mass[0])}, {_fmt(mass[1])}] kg "
                 f"and rider_height [{_fmt(height[0])}, {_fmt(height[1])}] m (anthropometric rule, Winter 2009): "
                 f"the image of that rectangle on a {grid} grid with its corners: {'; '.join(how)}")
    return out


def _widen(key: str, nominal: float, rng: tuple[float, float] | None, notes: list[str]) -> tuple[float, float] | None:
    """The interval holding ``nominal`` strictly inside (module docstring); None: not uncertain."""
    if rng is None:
        return None
    lo, hi = rng
    if lo < nominal < hi:
        return lo, hi
    limit = PARAMETER_CONSTRAINTS[key]
    new_lo, new_hi = min(lo, nominal), max(hi, nominal)
    margin = WIDEN_MARGIN * (new_hi - new_lo) if new_hi > new_lo else WIDEN_MARGIN * abs(nominal)
    if nominal <= lo:
        new_lo = nominal - margin
        if new_lo <= limit.low:
            new_lo = (nominal + limit.low) / 2
    if nominal >= hi:
        new_hi = nominal + margin
        if new_hi >= limit.high:
            new_hi = (nominal + limit.high) / 2
    what = "the value" if lo == hi else "the interval"
    shown_rng = f"{_fmt(lo)}" if lo == hi else f"[{_fmt(lo)}, {_fmt(hi)}]"
    notes.append(f"{key}: the design's nominal {_fmt(nominal)} {_unit(key)} is not inside {what} {shown_rng} "
                 f"the uncertainty gives: widened to [{_fmt(new_lo)}, {_fmt(new_hi)}] to hold it")
    return new_lo, new_hi


def _override(name: Any, rng: Any, nominal: TransporterParams) -> tuple[float, float]:
    """An explicit box entry, checked as given (never widened)."""
    lo, hi = box_entry(name, rng)
    nom = float(getattr(nominal, name))
    if not lo < nom < hi:
        raise ParameterError(f"box {name} = [{shown(lo)}, {shown(hi)}]: the design's nominal {shown(nom)} "
                             f"{_unit(name)} is not strictly inside; allowed: low < {shown(nom)} < high")
    limit = PARAMETER_CONSTRAINTS[name]
    if not limit.contains_range(lo, hi):
        raise ParameterError(f"box {name} = [{shown(lo)}, {shown(hi)}]: outside the valid range "
                             f"{limit.interval_text()}")
    return lo, hi


def uncertain_box(design: Design, overrides: Mapping[str, tuple[float, float]] | None = None) -> UncertainBox:
    """The uncertain box of ``design`` (module docstring).

    Parameters
    ----------
    design : Design
        A parsed design; its ``[uncertainty]`` table, else designs/robust.toml's.
    overrides : mapping of str -> (low, high), optional
        An explicit box for some ``[transporter]`` parameters (their unit), taken as given:
        replacing what the uncertainty gives them (or adding them).

    Returns
    -------
    UncertainBox

    Raises
    ------
    ParameterError
        For an override naming a parameter the plant does not have (with the closest name), a
        range that is not two numbers, low > high, a nominal not strictly inside it or a range
        outside the parameter's valid range; a distribution that cannot give a finite range;
        and a box with no uncertain parameter.
    """
    notes: list[str] = []
    spec = design.section("uncertainty")
    source = design.source
    if spec is None:
        fallback = load_design(DEFAULT_BOX_DESIGN)
        spec, source = fallback.section("uncertainty"), fallback.source
        notes.append(f"design {design.name!r} has no [uncertainty] table: designs/{DEFAULT_BOX_DESIGN}.toml's "
                     "(the box of the report's Monte Carlo) is used")
    p = design.params
    ranges: dict[str, tuple[float, float] | None] = {}
    for key in UNCERTAIN_FIELDS:
        dist = spec.dists.get(key)
        if dist is None:
            continue
        rng = _range(key, dist, PARAMETER_CONSTRAINTS[key], notes)
        if rng is None and dist.args["value"] == getattr(p, key):
            notes.append(f"{key}: fixed at the design's nominal {_fmt(getattr(p, key))} {_unit(key)}: not uncertain")
            continue
        ranges[key] = rng if rng is not None else (float(dist.args["value"]),) * 2
    if spec.anthropometry is not None:
        hdist = spec.dists["rider_height"]
        lo_h, hi_h = spec.anthropometry.HEIGHT_RANGE[0], spec.anthropometry.HEIGHT_RANGE[1]
        height = _range("rider_height", hdist, Interval(lo_h, hi_h, unit="m"), notes)
        height = height if height is not None else (float(hdist.args["value"]),) * 2
        mass = ranges.get("rider_mass") or (p.rider_mass, p.rider_mass)
        ranges.update(_derived_ranges(spec, mass, height, notes))
    box: dict[str, tuple[float, float]] = {}
    for key, rng in ranges.items():
        widened = _widen(key, float(getattr(p, key)), rng, notes)
        if widened is not None:
            box[key] = widened
    drawn: dict[str, tuple[float, float]] = {}
    for name, rng in (overrides or {}).items():
        box[name] = _override(name, rng, p)
        if name not in ranges:
            drawn[name] = box[name]
        notes.append(f"{name}: the explicit box [{_fmt(box[name][0])}, {_fmt(box[name][1])}] {_unit(name)}"
                     + (" (drawn uniformly in the Monte Carlo cross-check)" if name in drawn else
                        " replaces what the uncertainty gives"))
    left = [k for k in spec.dists if k not in UNCERTAIN_FIELDS and k != "rider_height"]
    if spec.pushes:
        left = [k for k in left if not k.startswith("push_")] + [f"pushes ({spec.pushes} per run: push_force, "
                                                                 "push_duration, push_time)"]
    if left:
        notes.append("not parameters of the linear loop, left to the Monte Carlo: " + ", ".join(left))
    if not box:
        raise ParameterError(f"{source}: [uncertainty] gives no uncertain transporter parameter; allowed: "
                             f"a distribution of one of {', '.join((*UNCERTAIN_FIELDS, 'rider_height'))}")
    order = [k for k in UNCERTAIN_FIELDS if k in box]
    parameters = [{"name": k, "nominal": float(getattr(p, k)), "low": float(box[k][0]), "high": float(box[k][1])}
                  for k in order]
    return UncertainBox(parameters=parameters, box={k: box[k] for k in order}, notes=notes, nominal=p,
                        source=source, spec=spec, drawn=drawn)


@dataclass(frozen=True)
class SampledDiskMargins:
    """The disk margins of sampled parameter sets of a box, per broken loop (the cross-check).

    Attributes
    ----------
    samples : int
        Parameter sets drawn (:meth:`UncertainBox.sample`).
    minimum : dict of str -> float
        Per loop (plant input), the smallest disk margin of the samples (0: a sample is unstable).
    worst_params : dict of str -> dict of str -> float
        Per loop, the parameter set of that smallest margin.
    unstable : dict of str -> int
        Per loop, how many samples are unstable.
    seconds : float
        Wall-clock time (s).
    """

    samples: int
    minimum: dict[str, float]
    worst_params: dict[str, dict[str, float]]
    unstable: dict[str, int]
    seconds: float


def sampled_disk_margins(loops: Mapping[str, UncertainSystem], box: UncertainBox, samples: int,
                         seed: int = 0) -> SampledDiskMargins:
    """The balanced disk margin of each loop's EXACT system at ``samples`` draws of ``box``.

    Each draw is evaluated on ``loop.sample(values)`` by :func:`segctrl.analysis.margins.loop_margins`
    (the law :func:`~segctrl.robust.wcdiskmargin` evaluates its worst point with): a draw whose closed
    loop has a pole on or outside the stability boundary, hidden ones included, counts 0, as there.

    Parameters
    ----------
    loops : mapping of str -> UncertainSystem
        SISO loops broken at a plant input (``DesignLoop.input_loops``), closed as ``u = -L u``.
    box : UncertainBox
        The box the draws come from (:meth:`UncertainBox.sample`).
    samples : int
        Number of draws (>= 1).
    seed : int
        Seed of the draws (>= 0).

    Returns
    -------
    SampledDiskMargins
    """
    t0 = time.perf_counter()
    draws = box.sample(samples, seed)
    minimum = {name: math.inf for name in loops}
    worst: dict[str, dict[str, float]] = {name: {} for name in loops}
    unstable = dict.fromkeys(loops, 0)
    for values in draws:
        for name, loop in loops.items():
            m = loop_margins(loop.sample({k: v for k, v in values.items() if k in loop.names}))
            alpha = float(m.disk_alpha) if m.all_poles_stable else 0.0
            unstable[name] += alpha == 0.0
            if alpha < minimum[name]:
                minimum[name], worst[name] = alpha, dict(values)
    return SampledDiskMargins(len(draws), minimum, worst, unstable, time.perf_counter() - t0)
