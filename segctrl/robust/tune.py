r"""Robust tuning: a controller's own design weights chosen for the worst rider in the box.

:func:`tune_design` tunes the weights a linear design is written in -- LQR/LQI (and the LQR
of an LQG): the Bryson limits ``max_state``/``max_input``, or ``Q``/``R`` when the design gives
them; pole placement: the poles (conjugate pairs kept, stable); PID: its gains when the design
gives them, else its tuning targets (the crossover frequencies; pid_beta's integral ratio too;
:data:`TUNABLE`) -- to maximize the worst-case
disk margin over the box (:func:`segctrl.robust.wcdiskmargin` of the design's sampled loop,
:func:`segctrl.robust.design_loop.design_loop`, the minimum over the driven inputs), in the
spirit of MATLAB's multi-model ``systune``:

* the weights are searched in log space (positive weights, signs kept), derivative-free
  (scipy's Nelder-Mead, seeded, at most ``max_evals`` candidates), on a finite set of box points
  (nominal, the vertices -- :data:`MAX_VERTICES` of them at most --, axis points, a few random
  points and every worst point found so far), each
  candidate's loop evaluated exactly there (the ZOH of the plant at that point, the same
  output-feedback builder as the design's loop) with its disk margin on a frequency grid;
* each round's best candidate is verified by the full worst-case search over the box; its worst
  point joins the set and the search goes on from it (at most ``rounds`` rounds);
* a candidate is rejected (a penalty) when its *nominal* closed loop is unstable, or breaks the
  nominal bounds: the settling time of the pitch after an initial tilt of :data:`TILT` rad (the
  linear sampled loop, no limits: the first sample time after which \|theta\| stays within
  :data:`SETTLE_FRACTION` of the tilt) at most ``settle_max``, and the peak \|F_T\| of that
  response at most ``peak_thrust_max``.

The answer's guaranteed bounds are the caller's (``wcdiskmargin(..., certify=True)`` and
:func:`~segctrl.robust.robstab` of the written design); the tuning uses the search side only.
"""

from __future__ import annotations

import copy
import inspect
import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import minimize

from segctrl.analysis.margins import frequency_response
from segctrl.analysis.settings import analysis_settings
from segctrl.controllers.common import driven_inputs, unread_states
from segctrl.controllers.lq import DEFAULT_MAX_INPUT, DEFAULT_MAX_STATE
from segctrl.controllers.lqi import DEFAULT_LQI_MAX_STATE
from segctrl.controllers.registry import controller_class, controller_from_design
from segctrl.design import parse_design
from segctrl.errors import ParameterError, SegctrlError
from segctrl.estimation.analysis import output_feedback_loop
from segctrl.estimation.settings import loop_from_design
from segctrl.io import atomic_write_text
from segctrl.linearization import upright_closed_form
from segctrl.robust.design_loop import design_loop
from segctrl.robust.search import candidate_directions
from segctrl.robust.transporter import box_entry
from segctrl.robust.wcdisk import wcdiskmargin
from segctrl.toml_text import dumps
from segctrl.validation import Interval, shown

__all__ = ["SETTLE_FRACTION", "TILT", "TUNABLE", "TuneResult", "check_tune", "design_dt", "nominal_performance",
           "tune_design"]

#: The nominal response the bounds are stated on: an initial pitch of this (rad), at rest.
TILT = 0.1
#: The settling band, a fraction of the tilt (2 %).
SETTLE_FRACTION = 0.02
#: How long the nominal response is followed (s): not settled by then is "never" (inf).
HORIZON_S = 30.0

#: The tunable settings of each linear controller type: groups in order of preference (the
#: first group the design's ``[controller]`` table uses, else the last, at its defaults).
TUNABLE: dict[str, tuple[tuple[str, ...], ...]] = {
    "lqr": (("Q", "R"), ("max_state", "max_input")),
    "lqi": (("Q", "R"), ("max_state", "max_input")),
    "pole_placement": (("poles",),),
    "pid_beta": (("kp", "ki", "kd"), ("crossover", "integral_ratio")),
    "pid_cascade": (("inner_kp", "inner_kd", "outer_kp", "outer_ki"), ("inner_crossover", "outer_crossover")),
}

#: The box's vertices the candidates are evaluated at: all up to three parameters, else this many at random
#: (beside the axis points, 4 random points and every worst point found).
MAX_VERTICES = 8

_POSITIVE = Interval(0.0, math.inf, closed="neither")
_EVALS = Interval(1, 100000, integer=True, unit="")
_ROUNDS = Interval(1, 10, integer=True, unit="")
_PENALTY = 10.0


# --- the weights, in log space ---------------------------------------------------------------

def _default_weight(ctype: str, key: str, inputs: str) -> Any:
    """A tunable setting's value when the design leaves it out: the controller's default."""
    if key == "max_state":
        return list(DEFAULT_LQI_MAX_STATE if ctype == "lqi" else DEFAULT_MAX_STATE)
    if key == "max_input":
        return [DEFAULT_MAX_INPUT[("F_T", "beta").index(n)] for n in inputs.split("+")]
    default = inspect.signature(controller_class(ctype).__init__).parameters[key].default
    return None if default is inspect.Parameter.empty else default


def _tunable(design: Any) -> tuple[str, dict[str, Any]]:
    """``(type, weights)``: the design's tunable settings (name -> value as the file holds it)."""
    spec = design.section("controller")
    ctype = str(spec.type) if spec is not None else "?"
    if ctype not in TUNABLE:
        raise ParameterError(f"{design.source}: controller type '{ctype}': allowed for robust tuning: "
                             f"{', '.join(TUNABLE)} (a linear law with design weights; an MPC is nonlinear "
                             "under its constraints: use segctrl montecarlo)")
    table = dict(design.raw.get("controller", {}))
    groups = TUNABLE[ctype]
    keys = next((g for g in groups if any(k in table for k in g)), groups[-1])
    inputs = str(table.get("inputs", "F_T"))
    weights = {}
    for k in keys:
        value = table.get(k, _default_weight(ctype, k, inputs))
        if value is not None:
            weights[k] = copy.deepcopy(value)
    return ctype, weights


def _pole_list(value: Any) -> list[complex]:
    return [complex(v[0], v[1]) if isinstance(v, list) else complex(v, 0.0) for v in value]


def _encode(weights: Mapping[str, Any], dt: float, domain: str) -> NDArray[np.float64]:
    """The free variables: log |w| of each nonzero weight; for poles log(-Re s) and log(Im s)."""
    out: list[float] = []
    for key, value in weights.items():
        if key == "poles":
            for p in _pole_list(value):
                s = np.log(p) / dt if domain == "z" else p
                if s.imag >= 0 and s.real < 0 and (domain == "s" or p.real > 0 or p.imag != 0):
                    out.append(math.log(-s.real))
                    if s.imag > 0:
                        out.append(math.log(s.imag))
        else:
            out.extend(math.log(abs(v)) for v in np.ravel(value) if v != 0)
    return np.array(out)


def _decode(weights: Mapping[str, Any], theta: NDArray[np.float64], dt: float, domain: str) -> dict[str, Any]:
    """The weights at ``theta`` (inverse of :func:`_encode`; values the design file can hold)."""
    it = iter(np.asarray(theta, dtype=float).tolist())
    out: dict[str, Any] = {}
    for key, value in weights.items():
        if key == "poles":
            poles = _pole_list(value)
            new: list[complex | None] = [None] * len(poles)
            for i, p in enumerate(poles):
                s = np.log(p) / dt if domain == "z" else p
                if not (s.imag >= 0 and s.real < 0 and (domain == "s" or p.real > 0 or p.imag != 0)):
                    continue
                re = -math.exp(next(it))
                im = math.exp(next(it)) if s.imag > 0 else 0.0
                snew = complex(re, im)
                new[i] = np.exp(snew * dt) if domain == "z" else snew
                if im > 0:  # its conjugate: the pole listed with -im
                    j = next((j for j, q in enumerate(poles) if j != i and new[j] is None
                              and abs(q - p.conjugate()) < 1e-12 * max(1.0, abs(p))), None)
                    if j is not None:
                        new[j] = complex(new[i] or 0).conjugate()
            out[key] = [[float(q.real), float(q.imag)] if q.imag != 0 or isinstance(v, list) else float(q.real)
                        for q, v in zip((n if n is not None else p for n, p in zip(new, poles, strict=True)),
                                        value, strict=True)]
        else:
            arr = np.array(value, dtype=float)
            flat = arr.ravel()
            for i, v in enumerate(flat):
                if v != 0:
                    flat[i] = math.copysign(math.exp(next(it)), v)
            new_arr = flat.reshape(arr.shape)
            out[key] = float(new_arr) if arr.ndim == 0 else new_arr.tolist()
    return out


# --- a candidate's loop at the box points ------------------------------------------------------

@dataclass
class _Loops:
    """A candidate's SISO loops broken at each driven input, at each box point: (A, B, C) arrays."""

    loops: dict[str, list[tuple[NDArray[np.float64], ...]]]
    theta_index: int
    thrust_driven: bool


class _Evaluator:
    """The exact sampled loops of candidate designs at a fixed set of parameter points."""

    def __init__(self, design: Any, points: list[dict[str, float]]) -> None:
        self.design = design
        self.points: list[dict[str, float]] = []
        self.delay = float(analysis_settings(design).delay)
        self._models: list[Any] = []
        self._disc: dict[tuple[int, float], Any] = {}
        for values in points:
            self.add_point(values)

    def add_point(self, values: Mapping[str, float]) -> None:
        self.points.append(dict(values))
        self._models.append(upright_closed_form(replace(self.design.params, **dict(values))))

    def _model(self, k: int, dt: float) -> Any:
        """The plant at point k: discretized once when there is no delay (the builder's own ZOH)."""
        if self.delay:
            return self._models[k]
        key = (k, dt)
        if key not in self._disc:
            self._disc[key] = self._models[k].discretize(dt)
        return self._disc[key]

    def loops(self, cand: Any) -> _Loops:
        ctrl = controller_from_design(cand)
        lin = ctrl.linear_form()
        if lin is None:
            raise ParameterError(f"{cand.source}: controller '{ctrl.name}' has no linear law")
        on_sensors, loop = False, None
        loop_: Any = None
        if cand.section("estimator") is not None:
            loop = loop_from_design(cand)
            on_sensors = loop.sensors() is not None and loop.linear_form() is not None
        loop_ = loop
        form = loop_.local_linear_form() if on_sensors else lin
        theta_star = float(form.meta.get("sensor_theta_star", -float(loop_.estimator.beta))) if on_sensors else 0.0
        drop = 0 if on_sensors else len(unread_states(form))
        names = driven_inputs(lin)
        out: dict[str, list[tuple[NDArray[np.float64], ...]]] = {n: [] for n in names}
        for k in range(len(self.points)):
            if on_sensors:
                c, d, _ = loop_.sensors().linear_output(self._models[k], cand.params.gravity, theta_star=theta_star)
            else:
                c, d = np.eye(4), np.zeros((4, 2))
            model = self._model(k, float(form.dt))
            for name in names:
                sys = output_feedback_loop(model, c, d, form, ("F_T", "beta").index(name), self.delay)
                a = np.asarray(sys.A)[drop:, drop:]
                out[name].append((a, np.asarray(sys.B)[drop:], np.asarray(sys.C)[:, drop:]))
        return _Loops(out, 2 - drop, "F_T" in names)


def _disk_alpha(a: NDArray[np.float64], b: NDArray[np.float64], c: NDArray[np.float64], dt: float,
                w: NDArray[np.float64]) -> float:
    """Balanced disk margin 1 / max |S - 1/2| on the grid (u = -L u, D = 0); 0 if the loop is unstable."""
    acl = a - b @ c
    if not np.all(np.isfinite(acl)) or np.max(np.abs(np.linalg.eigvals(acl))) >= 1.0:
        return 0.0
    s = frequency_response(acl, b, -c, np.array([[0.5]]), w, dt)  # S - 1/2 = 1/2 - C (zI - A + BC)^-1 B
    peak = float(np.nanmax(np.abs(s)))
    return 1.0 / peak if peak > 0 else math.inf


def _nominal_response(a: NDArray[np.float64], b: NDArray[np.float64], c: NDArray[np.float64], theta_index: int,
                      dt: float) -> tuple[float, float, float]:
    """``(settling s, peak |u|, spectral radius)`` of the loop closed at its input after the initial tilt."""
    acl = a - b @ c
    radius = float(np.max(np.abs(np.linalg.eigvals(acl))))
    if radius >= 1.0:
        return math.inf, math.inf, radius
    n, block = acl.shape[0], 50
    powers = [np.eye(n)]
    for _ in range(block - 1):
        powers.append(acl @ powers[-1])
    stack = np.vstack(powers)  # rows k n .. (k + 1) n: A^k
    jump = acl @ powers[-1]  # A^block
    x = np.zeros(n)
    x[theta_index] = TILT
    band = SETTLE_FRACTION * TILT
    last_out, peak = -1, 0.0
    for start in range(0, round(HORIZON_S / dt), block):
        xs = (stack @ x).reshape(block, n)  # x_start .. x_(start + block - 1)
        peak = max(peak, float(np.max(np.abs(xs @ c[0]))))  # u = -C x
        out = np.flatnonzero(np.abs(xs[:, theta_index]) > band)
        if out.size:
            last_out = start + int(out[-1])
        x = jump @ x
    if abs(x[theta_index]) > band:
        return math.inf, peak, radius
    return (last_out + 1) * dt if last_out >= 0 else 0.0, peak, radius


def nominal_performance(design: Any) -> dict[str, float]:
    """The nominal bounds' measures of a design (module docstring), on its nominal sampled loop.

    Returns
    -------
    dict
        ``settling_s`` (s; inf if the pitch does not settle within :data:`HORIZON_S`),
        ``peak_thrust_N`` (N; 0 for a design that does not drive F_T) and
        ``spectral_radius`` (the nominal closed loop's largest |z|).
    """
    lp = _Evaluator(design, [{}]).loops(design)
    first = "F_T" if lp.thrust_driven else next(iter(lp.loops))
    a, b, c = lp.loops[first][0]
    settle, peak, radius = _nominal_response(a, b, c, lp.theta_index, design_dt(design))
    return {"settling_s": settle, "peak_thrust_N": peak if lp.thrust_driven else 0.0, "spectral_radius": radius}


def design_dt(design: Any) -> float:
    """The controller's sample time (s) as the design file gives it (default 0.01 s)."""
    return float(design.raw.get("controller", {}).get("dt", 0.01))


def _json_ready(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, Mapping):
        return {k: _json_ready(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_ready(v) for v in value]
    return value


def _bound(v: float, unit: str) -> str:
    return f"{v:.4g} {unit}" if math.isfinite(v) else "none"


# --- the result --------------------------------------------------------------------------------

@dataclass(frozen=True)
class TuneResult:
    """Robust tuning's answer (module docstring).

    Attributes
    ----------
    before, after : dict
        ``worst_disk_margin`` (the worst-case search over the box), ``worst_params`` (its
        point, [transporter] names), ``nominal_disk_margin``, ``settling_s`` (nominal, s),
        ``peak_thrust_N`` (nominal, N), ``weights`` (the tuned settings as the file holds them).
    improved : bool
        The worst case was raised within the nominal bounds (else ``after`` is ``before``).
    message : str
        What happened, in words.
    design_text : str
        The tuned design file (the original's weights when not improved).
    name : str
        The tuned design's name (the original's + ``_tuned``).
    constraints : dict
        ``settle_max_s``, ``peak_thrust_max_N``, ``tilt_rad``, ``settle_band_rad``.
    evaluations : int
        Candidates evaluated; ``rounds`` the rounds whose answer was verified over the box.
    seconds : float
        Wall-clock time (s).
    notes : list of str
    """

    before: dict[str, Any]
    after: dict[str, Any]
    improved: bool
    message: str
    design_text: str
    name: str
    constraints: dict[str, float]
    evaluations: int
    rounds: int
    seconds: float
    notes: list[str] = field(default_factory=list)

    def design(self) -> Any:
        """The tuned design, parsed from :attr:`design_text` (for the caller's guaranteed bounds)."""
        return parse_design(self.design_text, source=f"{self.name}.toml", name=self.name)

    def write(self, path: str | Path | None = None) -> Path:
        """Write the tuned design file atomically (default: ``<name>.toml`` in the current folder)."""
        target = Path(path) if path is not None else Path(f"{self.name}.toml")
        atomic_write_text(target, self.design_text)
        return target

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready (not the design text; a bound not set, a response that never settles: null)."""
        return _json_ready({"before": self.before, "after": self.after, "improved": self.improved,
                            "message": self.message, "name": self.name, "constraints": self.constraints,
                            "evaluations": self.evaluations, "rounds": self.rounds, "seconds": self.seconds,
                            "notes": list(self.notes)})

    def to_text(self) -> str:
        """Before and after, in words."""
        def row(tag: str, r: Mapping[str, Any]) -> str:
            where = ", ".join(f"{k} {v:.4g}" for k, v in r["worst_params"].items())
            return (f"  {tag}: worst disk margin {r['worst_disk_margin']:.3f} (at {where}), nominal "
                    f"{r['nominal_disk_margin']:.3f}; settling {r['settling_s']:.3g} s, peak F_T "
                    f"{r['peak_thrust_N']:.4g} N; weights {r['weights']}")
        c = self.constraints
        lines = [self.message, row("before", self.before), row("after ", self.after),
                 f"  bounds on the nominal loop (initial tilt {c['tilt_rad']:g} rad): settling <= "
                 f"{_bound(c['settle_max_s'], 's')}, peak F_T <= {_bound(c['peak_thrust_max_N'], 'N')}; "
                 f"{self.evaluations} candidates, {self.rounds} verified round(s), {self.seconds:.1f} s"]
        lines += [f"  note: {n}" for n in self.notes]
        return "\n".join(lines)


# --- the tuning -------------------------------------------------------------------------------

def _check_box_names(box: Mapping[str, Any]) -> None:
    if not isinstance(box, Mapping) or not box:
        raise ParameterError(f"tune box = {shown(box)}: allowed: a mapping of [transporter] parameter -> (low, high)")
    for name, rng in box.items():
        box_entry(name, rng, what="tune box")


def _design_doc(design: Any, weights: Mapping[str, Any], name: str) -> dict[str, Any]:
    doc = copy.deepcopy(design.raw)
    doc["name"] = name
    doc.setdefault("controller", {}).update(copy.deepcopy(dict(weights)))
    return doc


def _candidate(design: Any, weights: Mapping[str, Any], name: str) -> Any:
    """The design with these weights, as its written file parses (the file and the search agree)."""
    return parse_design(dumps(_design_doc(design, weights, name)), source=design.source, name=name)


def _worst(design: Any, box: Mapping[str, tuple[float, float]], seed: int) -> tuple[float, dict[str, float], float,
                                                                                  Any]:
    """``(worst, worst_params, nominal, loop)``: the worst-case search over the box (min over the driven inputs)."""
    dl = design_loop(design, box, max_scale=1.0)  # the box itself: the search claims nothing beyond it
    res = [wcdiskmargin(loop, certify=False, seed=seed) for loop in dl.input_loops.values()]
    w = min(res, key=lambda r: r.worst)
    return float(w.worst), dict(w.worst_params), float(min(r.nominal for r in res)), next(iter(dl.input_loops.values()))


def _same_point(a: Mapping[str, float], b: Mapping[str, float], box: Mapping[str, tuple[float, float]]) -> bool:
    """Two box points within 1 % of the box's width in every parameter (a missing value: nominal)."""
    return all(abs(a.get(k, math.nan) - b.get(k, math.nan)) <= 0.01 * (float(hi) - float(lo)) or
               (k not in a and k not in b) for k, (lo, hi) in box.items())


def check_tune(design: Any, box: Mapping[str, tuple[float, float]], *, settle_max: float | None = None,
               peak_thrust_max: float | None = None, max_evals: int = 60, rounds: int = 3) -> None:
    """The checks :func:`tune_design` makes before any work, alone (for a command to run them first).

    Raises
    ------
    ParameterError
        Naming the field, the value and what is allowed (see :func:`tune_design`).
    """
    if settle_max is not None:
        _POSITIVE.check("settle_max", settle_max)
    if peak_thrust_max is not None:
        _POSITIVE.check("peak_thrust_max", peak_thrust_max)
    _EVALS.check("max_evals", max_evals)
    _ROUNDS.check("rounds", rounds)
    _tunable(design)
    _check_box_names(box)


def tune_design(design: Any, box: Mapping[str, tuple[float, float]], *, settle_max: float | None = None,
                peak_thrust_max: float | None = None, seed: int = 0, max_evals: int = 60,
                rounds: int = 3, name: str | None = None) -> TuneResult:
    """Tune a linear design's weights for the worst-case disk margin over ``box`` (module docstring).

    Parameters
    ----------
    design : Design
        A parsed design (:func:`segctrl.design.load_design`) of a type in :data:`TUNABLE`.
    box : mapping of str -> (low, high)
        The uncertain ``[transporter]`` parameters and their ranges (own units).
    settle_max : float, optional
        Bound on the nominal settling time (s) after the initial tilt; default the design's own
        times 1.5.
    peak_thrust_max : float, optional
        Bound on the nominal peak |F_T| (N) of that response; default the design's own times
        1.2, or its ``thrust_max`` limit if lower.
    seed : int
        Seed of the random box points and the worst-case searches.
    max_evals : int
        Candidates evaluated per round (the Nelder-Mead budget).
    rounds : int
        Verified rounds (each adds the worst point found to the search's points).
    name : str, optional
        The tuned design's name; default the design's + ``_tuned``.

    Returns
    -------
    TuneResult

    Raises
    ------
    ParameterError
        For a controller type without tunable weights (the MPCs), a box parameter the plant does
        not have, a bad range, a non-positive bound, or a design whose nominal loop is unstable --
        all checked before any search.
    """
    t0 = time.perf_counter()
    check_tune(design, box, settle_max=settle_max, peak_thrust_max=peak_thrust_max, max_evals=max_evals,
               rounds=rounds)
    settle_max = None if settle_max is None else float(settle_max)
    peak_thrust_max = None if peak_thrust_max is None else float(peak_thrust_max)
    max_evals, rounds = int(max_evals), int(rounds)
    ctype, weights0 = _tunable(design)
    table = design.raw.get("controller", {})
    dt = design_dt(design)
    domain = str(table.get("domain", "s"))
    name = name or f"{design.name}_tuned"
    theta0 = _encode(weights0, dt, domain)
    notes: list[str] = []

    ev = _Evaluator(design, [{}])  # the nominal first: the box points join after the original's search
    w = np.linspace(0.0, math.pi / dt, 400)
    ctrl0 = controller_from_design(design)
    thrust_limit = float(ctrl0.limits_.thrust_max)

    def measure(cand: Any) -> tuple[float, float, float, float] | None:
        """``(min alpha over the points, settling, peak F_T, nominal radius)``; None if it cannot be built."""
        try:
            lp = ev.loops(cand)
        except (SegctrlError, np.linalg.LinAlgError, ValueError):
            return None
        alpha = min(_disk_alpha(a, b, c, dt, w) for ls in lp.loops.values() for a, b, c in ls)
        first = "F_T" if lp.thrust_driven else next(iter(lp.loops))
        a, b, c = lp.loops[first][0]
        settle, peak, radius = _nominal_response(a, b, c, lp.theta_index, dt)
        return alpha, settle, peak if lp.thrust_driven else 0.0, radius

    m0 = measure(design)
    if m0 is None or m0[3] >= 1.0:
        raise ParameterError(f"{design.source}: the nominal closed loop is not stable: allowed: a stabilizing "
                             "design to tune")
    _, settle0, peak0, _ = m0
    if settle_max is None:
        settle_max = 1.5 * settle0 if math.isfinite(settle0) else math.inf
        if not math.isfinite(settle0):
            notes.append(f"the design's own pitch does not settle within {HORIZON_S:g} s: no settling bound")
    if peak_thrust_max is None:
        peak_thrust_max = min(1.2 * peak0, thrust_limit) if peak0 > 0 else math.inf
    if peak0 == 0:
        notes.append("the design does not drive F_T: no peak-thrust bound")

    # the original's worst case over the box; the search's points: vertices, axis and random points, that worst
    worst0, wp0, nom0, loop_any = _worst(design, box, seed)
    nq = len(loop_any.names)
    dirs = candidate_directions(nq, n_random=4, max_vertices=MAX_VERTICES, seed=seed) if nq else np.zeros((0, 0))
    for values in [loop_any.values_at_deltas(d) for d in np.unique(dirs, axis=0)] + [wp0]:
        ev.add_point(values)

    evals = 0

    def objective(theta: NDArray[np.float64]) -> float:
        nonlocal evals
        evals += 1
        if not np.all(np.abs(theta - theta0) < 12):  # e^12: far outside any sensible weight
            return _PENALTY * 10
        try:
            cand = _candidate(design, _decode(weights0, theta, dt, domain), name)
        except SegctrlError:
            return _PENALTY * 10
        m = measure(cand)
        if m is None or m[3] >= 1.0:
            return _PENALTY * 5
        alpha, settle, peak, _ = m
        over = max(0.0, settle / settle_max - 1) + max(0.0, peak / peak_thrust_max - 1)
        return _PENALTY + over if over > 0 else -alpha

    best_theta, best_worst, best_wp, best_nom = theta0, worst0, wp0, nom0
    start = theta0
    done_rounds = 0
    for _ in range(rounds):
        simplex = np.vstack([start] + [start + 0.3 * e for e in np.eye(len(start))])
        r = minimize(objective, start, method="Nelder-Mead",
                     options={"maxfev": max_evals, "initial_simplex": simplex, "xatol": 1e-3, "fatol": 1e-4})
        if r.fun >= 0:  # no feasible candidate better than nothing
            break
        cand = _candidate(design, _decode(weights0, r.x, dt, domain), name)
        try:
            worst, wp, nom, _ = _worst(cand, box, seed)
        except np.linalg.LinAlgError:  # a loop marginal at some frequency: not a candidate to keep
            break
        done_rounds += 1
        if worst > best_worst:
            best_theta, best_worst, best_wp, best_nom = r.x, worst, wp, nom
        if any(_same_point(wp, p, box) for p in ev.points):  # its worst point was searched on
            if r.success:  # and the search converged there: done
                break
        else:
            ev.add_point(wp)
        start = r.x

    improved = best_worst > worst0 * (1 + 1e-3)
    weights1 = _decode(weights0, best_theta, dt, domain) if improved else copy.deepcopy(weights0)
    tuned = _candidate(design, weights1, name) if improved else design
    m1 = measure(tuned) if improved else m0
    assert m1 is not None
    before = {"worst_disk_margin": worst0, "worst_params": wp0, "nominal_disk_margin": nom0,
              "settling_s": settle0, "peak_thrust_N": peak0, "weights": weights0}
    after = {"worst_disk_margin": best_worst if improved else worst0, "worst_params": best_wp if improved else wp0,
             "nominal_disk_margin": best_nom if improved else nom0, "settling_s": m1[1],
             "peak_thrust_N": m1[2], "weights": weights1}
    if improved:
        message = (f"{design.name}: the worst-case disk margin over the box rose from {worst0:.3f} to "
                   f"{best_worst:.3f} with the nominal bounds kept (settling {m1[1]:.3g} s <= "
                   f"{_bound(settle_max, 's')}, peak F_T {m1[2]:.4g} N <= {_bound(peak_thrust_max, 'N')})")
    elif worst0 <= 0:
        where = ", ".join(f"{k} {v:.4g}" for k, v in wp0.items())
        message = (f"{design.name}: the loop is not stable at every point of the box (disk margin 0 at {where}; a "
                   "pole on the unit circle counts) and no weights tried make it so within the nominal bounds "
                   f"(settling <= {_bound(settle_max, 's')}, peak F_T <= {_bound(peak_thrust_max, 'N')}): the "
                   "design's own weights are kept")
    else:
        message = (f"{design.name}: the worst-case disk margin over the box ({worst0:.3f}) cannot be improved "
                   f"without losing the nominal bounds (settling <= {_bound(settle_max, 's')}, peak F_T <= "
                   f"{_bound(peak_thrust_max, 'N')}): the design's own weights are kept")
    doc = _design_doc(design, weights1, name)
    desc = str(doc.get("description", ""))
    doc["description"] = (f"{desc}; " if desc else "") + (
        f"weights tuned for the worst case over {', '.join(box)} (worst disk margin {worst0:.3f} -> "
        f"{after['worst_disk_margin']:.3f})")
    text = f"# {ctype} design tuned by robust tuning (segctrl robust --tune) from {design.source}\n" + dumps(doc)
    parse_design(text, source=f"<{name}>", name=name)  # the file every command takes
    constraints = {"settle_max_s": float(settle_max), "peak_thrust_max_N": float(peak_thrust_max),
                   "tilt_rad": TILT, "settle_band_rad": SETTLE_FRACTION * TILT}
    return TuneResult(before, after, improved, message, text, name, constraints, evals, done_rounds,
                      time.perf_counter() - t0, notes)

