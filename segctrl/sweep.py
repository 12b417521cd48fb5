"""Parameter sweeps like the report's Variant Wizard: distance before tipping over a grid.

The report tuned its SimulationX model by hand, varying thrust, lean and friction one
run at a time (section 4.2, Table 4). A sweep runs the whole grid at once -- every
grid point is one run of a batch through :func:`~segctrl.simulate.plant_openloop.open_loop_batch`
(no Python loop over grid points) -- on the ideal plant, the slip plant or both, and
reports per point the distance travelled before tipping, the tip time and direction,
and on the slip plant the wheel-slip metrics.

Grids (:data:`GRIDS`)
---------------------
``thrust-beta``      F_T (N) x beta (rad)
``thrust-mass``      F_T (N) x base_mass M (kg)
``friction-thrust``  friction (mu_k; mu_s scaled with it, keeping the design's mu_s/mu_k) x F_T (N)

Quantities not on the grid are fixed (defaults: the report's Simulink run, F_T =
86.07374 N, beta = 0.1 rad, from rest and upright).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from segctrl.errors import ParameterError, suggest
from segctrl.io import atomic_write_text
from segctrl.limits import check_batch
from segctrl.params import BatchParams, TransporterParams
from segctrl.plant.ideal import equilibrium_thrust
from segctrl.plant.registry import DEFAULT_PLANT, PLANT_TYPES, make_plant, plant_class
from segctrl.plant.slip_params import FRICTION_MAX, BatchSlipParams, SlipParams
from segctrl.plotting.heatmap import plot_sweep
from segctrl.simulate.plant_openloop import open_loop_batch

__all__ = ["AXES", "GRIDS", "SLIP_ONLY_METRICS", "SweepResult", "parse_axis", "plant_lacks", "run_sweep"]

#: Grid name -> (x axis, y axis).
GRIDS: dict[str, tuple[str, str]] = {
    "thrust-beta": ("thrust", "beta"),
    "thrust-mass": ("thrust", "base_mass"),
    "friction-thrust": ("friction", "thrust"),
}

#: Axis name -> (unit, default range (lo, hi, n), description).
AXES: dict[str, tuple[str, tuple[float, float, int], str]] = {
    "thrust": ("N", (0.0, 150.0, 31), "constant thrust F_T"),
    "beta": ("rad", (-0.05, 0.2, 26), "constant lean offset beta"),
    "base_mass": ("kg", (15.0, 75.0, 25), "wheel-base mass M"),
    "friction": ("-", (0.02, 0.3, 15), "kinetic friction mu_k (mu_s = mu_k * design ratio)"),
}

#: The report's Simulink open loop (section 4.1): F_T = 86.07374 N, beta = 0.1 rad.
DEFAULT_FIXED: dict[str, float] = {"thrust": 86.07374, "beta": 0.1}

METRICS: tuple[str, ...] = ("distance", "tip_time", "tipped", "direction", "max_slip_speed", "slip_time")
#: Metrics only a plant whose wheels can slip has (zero on the ideal plant).
SLIP_ONLY_METRICS: tuple[str, ...] = ("max_slip_speed", "slip_time")


def parse_axis(name: str, text: str, warnings: list[str] | None = None) -> NDArray[np.float64]:
    """``"LO:HI:N"`` (N evenly spaced values) or ``"V1,V2,..."`` or ``"V"`` -> array (axis units).

    ``LO:HI:N`` is ``numpy.linspace(LO, HI, N)``: N values from LO to HI, *both ends included*, so
    ``0:150:31`` is 0, 5, ..., 150 N. The third number is a count, never a step: a step or a count
    that would drop HI (``0:150:1``, ``0:1:0.1``) or repeat one value (``5:5:3``) is refused with
    the count that gives that step; a count whose spacing is not round while the same number read
    as a step would land on HI exactly (``0:150:10``: spacing 16.67 N, steps of 10 N are
    ``0:150:16``) adds a ``warning:`` line to ``warnings``, as does a list repeating a value.

    Raises
    ------
    ParameterError
        Malformed text, non-finite values, N < 1 or N > 500, or a range as above.
    """
    unit = AXES[name][0]
    n: int | None = None
    bad = ParameterError(f"{name} = '{text}': expected LO:HI:N, a list V1,V2,... or one value (in {unit})")
    if ":" in text:
        parts = text.split(":")
        if len(parts) != 3:
            raise bad
        lo_text, hi_text, num = parts
        try:
            lo, hi = float(lo_text), float(hi_text)
        except ValueError:
            raise bad from None
        try:
            n = int(num)
        except ValueError:
            try:
                step = float(num)
            except ValueError:
                raise bad from None
            # a step where the count belongs: say which count gives it
            raise ParameterError(f"{name} = '{text}': LO:HI:N takes a count N of values (LO and HI both "
                                 f"included), not a step; N = {num!r} is no whole number"
                                 f"{_count_hint(lo, hi, step, unit)}") from None
        if not 1 <= n <= 500:
            raise ParameterError(f"{name} = '{text}': N = {n} must be in 1..500")
        values = np.linspace(lo, hi, n)
    else:
        try:
            values = np.array([float(v) for v in text.split(",")])
        except ValueError:
            raise bad from None
    if values.size == 0 or not np.all(np.isfinite(values)):
        raise ParameterError(f"{name} = '{text}': values must be finite")
    if n is None:
        if warnings is not None and np.unique(values).size < values.size:
            warnings.append(f"warning: {name} = '{text}' repeats a value: the grid runs those points twice")
        return values
    if n == 1 and lo != hi:
        raise ParameterError(f"{name} = '{text}': LO:HI:N takes N values from LO to HI, both included; N = 1 "
                             f"keeps LO = {lo:g} alone and drops HI = {hi:g}{_count_hint(lo, hi, 1.0, unit)}; "
                             f"or give one value ('{lo_text}')")
    if n > 1 and lo == hi:
        raise ParameterError(f"{name} = '{text}': LO = HI = {lo:g} repeats one value {n} times; give one value "
                             f"('{lo_text}') or LO < HI")
    spacing, steps_of_n = (hi - lo) / (n - 1) if n > 1 else 0.0, abs(hi - lo) / n
    if (warnings is not None and n > 2 and not _round(spacing) and steps_of_n >= 2
            and abs(steps_of_n - round(steps_of_n)) < 1e-9 * steps_of_n):
        warnings.append(f"warning: {name} = '{text}' is {n} values from {lo:g} to {hi:g} {unit} spaced "
                        f"{spacing:.4g} {unit} (LO:HI:N counts values, both ends included); steps of {n} {unit} "
                        f"are '{lo_text}:{hi_text}:{round(steps_of_n) + 1}'")
    return values


def _round(x: float) -> bool:
    """True if ``x`` has at most three decimals (a spacing a user types)."""
    return abs(x * 1000 - round(x * 1000)) < 1e-6 * max(1.0, abs(x * 1000))


def _count_hint(lo: float, hi: float, step: float, unit: str) -> str:
    """``"; steps of 1 N from 0 to 150 are 0:150:151"`` when ``step`` divides HI - LO, else ``""``."""
    if not (math.isfinite(step) and step > 0 and math.isfinite(hi - lo)) or hi == lo:
        return ""
    count = abs(hi - lo) / step
    if abs(count - round(count)) > 1e-9 * max(1.0, count) or not 1 <= round(count) + 1 <= 500:
        return ""
    return f"; steps of {step:g} {unit} from {lo:g} to {hi:g} are {lo:g}:{hi:g}:{round(count) + 1}"


def plant_lacks(what: str, plants: tuple[str, ...]) -> bool:
    """True if no plant of ``plants`` has ``what``: ``"friction"`` (it declares ``friction_kinetic``)
    or a slip metric (one of its ``metric_columns``): on the ideal, no-slip plant they cannot vary."""
    for name in plants:
        cls = plant_class(name)
        declared = () if cls.parameters is None else tuple(cls.parameters.names())  # type: ignore[attr-defined]
        if (what == "friction" and "friction_kinetic" in declared) or what in cls.metric_columns:  # type: ignore[attr-defined]
            return False
    return True


@dataclass
class SweepResult:
    """Grid of open-loop outcomes, per plant.

    Attributes
    ----------
    grid : str
        One of :data:`GRIDS`.
    x_name, y_name : str
        Axis names (see :data:`AXES`).
    x, y : ndarray of shape (nx,), (ny,)
        Axis values (axis units).
    plants : dict
        Plant name -> {metric: ndarray of shape (ny, nx)} with the metrics
        ``distance`` (m; x at the tip, or at t_end if upright), ``tip_time`` (s, NaN if
        upright), ``tipped`` (bool), ``direction`` (+1 forward, -1 backward, 0 upright),
        ``max_slip_speed`` (m/s), ``slip_time`` (s).
    fixed : dict
        The quantities held constant (thrust N, beta rad, theta0 rad, ...).
    t_end, step : float
        Run length and integration step (s).
    elapsed_s : dict
        Wall time per plant (s).
    """

    grid: str
    x_name: str
    y_name: str
    x: NDArray[np.float64]
    y: NDArray[np.float64]
    plants: dict[str, dict[str, NDArray[Any]]] = field(default_factory=dict)
    fixed: dict[str, float] = field(default_factory=dict)
    t_end: float = 10.0
    step: float = 1e-3
    elapsed_s: dict[str, float] = field(default_factory=dict)
    params: Any = None

    def summary(self) -> dict[str, Any]:
        """Per plant: the farthest distance and where, upright and slip fractions."""
        out: dict[str, Any] = {}
        for name, m in self.plants.items():
            d = np.where(m["tipped"], m["distance"], np.nan)
            if np.all(np.isnan(d)):
                best = None
            else:
                iy, ix = np.unravel_index(np.nanargmax(d), d.shape)
                best = {"distance": float(d[iy, ix]), self.x_name: float(self.x[ix]),
                        self.y_name: float(self.y[iy]), "tip_time": float(m["tip_time"][iy, ix])}
            out[name] = {"max_distance_before_tipping": best,
                         "upright_fraction": float(np.mean(~m["tipped"])),
                         "slip_fraction": float(np.mean(m["slip_time"] > 0)),
                         "elapsed_s": self.elapsed_s.get(name)}
        return out

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: axes, fixed values, per-plant metric grids (rows = y, columns = x), summary."""
        return {"grid": self.grid,
                "x": {"name": self.x_name, "unit": AXES[self.x_name][0], "values": self.x},
                "y": {"name": self.y_name, "unit": AXES[self.y_name][0], "values": self.y},
                "fixed": self.fixed, "t_end": self.t_end, "step": self.step,
                "plants": {name: dict(m) for name, m in self.plants.items()},
                "summary": self.summary()}

    def to_csv(self, path: str) -> None:
        """Long-format CSV (one row per plant and grid point), written atomically."""
        lines = [",".join(("plant", self.x_name, self.y_name, *METRICS))]
        for name, m in self.plants.items():
            for iy, yv in enumerate(self.y):
                for ix, xv in enumerate(self.x):
                    vals = [repr(float(m[k][iy, ix])) for k in METRICS]
                    lines.append(",".join((name, repr(float(xv)), repr(float(yv)), *vals)))
        atomic_write_text(path, "\n".join(lines) + "\n")

    def plot(self, path: str | None = None, *, metric: str = "distance", ax: Any = None,
             title: str | None = None) -> Any:
        """Heat maps of ``metric``, one panel per plant (:func:`segctrl.plotting.heatmap.plot_sweep`).

        On the thrust-beta grid the ideal plant's equilibrium thrust
        :math:`F^* = a_1 g \\tan(\\beta + \\theta_0)` is drawn.

        Parameters
        ----------
        path : str, optional
            Where to save (PNG/SVG from the suffix), atomically.
        metric : {"distance", "tip_time", "max_slip_speed", "slip_time"}
        ax : Axes or sequence of Axes (one per plant), optional
            One Axes draws the first plant's map only.
        title : str, optional
            The grid and the fixed values by default.

        Returns
        -------
        Figure, or the Axes when one Axes is given
        """
        if metric in SLIP_ONLY_METRICS and plant_lacks(metric, tuple(self.plants)):
            raise ParameterError(f"metric = {metric!r}: no plant of this sweep ({', '.join(self.plants)}) can slip, "
                                 f"so {metric} is 0 everywhere; map 'distance' or 'tip_time'")
        curves = {}
        if self.grid == "thrust-beta" and DEFAULT_PLANT in self.plants:  # the ideal plant's closed-form F*
            beta = np.linspace(self.y[0], self.y[-1], 100)
            f_star = equilibrium_thrust(beta + self.fixed.get("theta0", 0.0), self.params or TransporterParams())
            curves[DEFAULT_PLANT] = (f_star, beta, "F* = a1 g tan(beta + theta0)")
        fixed = ", ".join(f"{k} = {v:g}" for k, v in self.fixed.items())
        return plot_sweep(self.x, self.y, self.plants, metric=metric,
                          x_label=f"{self.x_name} ({AXES[self.x_name][0]})",
                          y_label=f"{self.y_name} ({AXES[self.y_name][0]})", curves=curves, ax=ax, path=path,
                          title=title or f"open loop, {self.grid} sweep ({fixed}; t_end = {self.t_end:g} s)")


def run_sweep(
    grid: str,
    params: TransporterParams | None = None,
    plant_params: SlipParams | None = None,
    *,
    axes: dict[str, Any] | None = None,
    fixed: dict[str, float] | None = None,
    theta0: float = 0.0,
    plants: tuple[str, ...] = PLANT_TYPES,
    t_end: float = 10.0,
    step: float = 1e-3,
) -> SweepResult:
    """Run the open loop over a 2-D grid on each plant, as one batch per plant.

    Parameters
    ----------
    grid : {"thrust-beta", "thrust-mass", "friction-thrust"}
    params : TransporterParams, optional
        The transporter (report defaults).
    plant_params : SlipParams, optional
        The plants' own parameters (defaults): each plant takes the ones it declares; the
        friction axis varies ``friction_kinetic`` and ``friction_static``.
    axes : dict, optional
        Axis name -> values (array) for the grid's two axes; :data:`AXES` defaults otherwise.
    fixed : dict, optional
        Values of ``thrust`` (N) and ``beta`` (rad) when they are not on the grid.
    theta0 : float
        Initial pitch (rad).
    plants : tuple of str
        Plant names (:data:`~segctrl.plant.registry.PLANT_TYPES`) or ``"package.module:Class"``.
    t_end, step : float
        Run length and fixed integration step (s).

    Returns
    -------
    SweepResult
    """
    if grid not in GRIDS:
        raise ParameterError(f"grid = {grid!r}: must be one of {', '.join(GRIDS)}{suggest(grid, GRIDS)}")
    for name in plants:
        try:
            plant_class(name)
        except ParameterError as exc:
            raise ParameterError(f"plant: {exc}") from None
    p = params if params is not None else TransporterParams()
    q = plant_params if plant_params is not None else SlipParams()
    x_name, y_name = GRIDS[grid]
    if "friction" in (x_name, y_name) and plant_lacks("friction", plants):
        raise ParameterError(f"grid = {grid!r}: the friction axis varies the wheels' friction, which no plant of "
                             f"plants = {tuple(plants)!r} has (the ideal plant rolls without slipping: every "
                             "friction gives the same run); sweep the slip plant too (--plant slip or both)")
    axes = dict(axes or {})
    for key in axes:
        if key not in (x_name, y_name):
            raise ParameterError(f"axis '{key}' is not on the {grid} grid (axes: {x_name}, {y_name})")
    values = {}
    for name in (x_name, y_name):
        lo, hi, n = AXES[name][1]
        values[name] = np.asarray(axes.get(name, np.linspace(lo, hi, n)), dtype=float)
    fix = {**DEFAULT_FIXED, **(fixed or {})}
    for key in fix:
        if key not in DEFAULT_FIXED:
            raise ParameterError(f"fixed '{key}': only {', '.join(DEFAULT_FIXED)} can be fixed")

    size = values[x_name].size * values[y_name].size
    check_batch("grid", f"{values[x_name].size}x{values[y_name].size} on {len(plants)} plant(s)",
                size * len(plants), t_end, step)  # before the grid is allocated
    X, Y = np.meshgrid(values[x_name], values[y_name])
    cols = {x_name: X.ravel(), y_name: Y.ravel()}
    n = X.size
    thrust = cols.get("thrust", np.full(n, fix["thrust"]))
    beta = cols.get("beta", np.full(n, fix["beta"]))
    batch_p: Any = p
    if "base_mass" in cols:
        if np.any(cols["base_mass"] <= 0):
            bad = float(cols["base_mass"][cols["base_mass"] <= 0][0])
            raise ParameterError(f"base_mass axis: {bad:g} kg: values must be > 0 kg")
        batch_p = BatchParams(**{k: (cols["base_mass"] if k == "base_mass" else np.full(n, v))
                                 for k, v in p.to_dict().items()})
    batch_q: Any = q
    if "friction" in cols:
        mu_k = cols["friction"]
        ratio = q.friction_static / q.friction_kinetic
        if np.any(mu_k <= 0) or np.any(mu_k > FRICTION_MAX):
            bad = float(mu_k[(mu_k <= 0) | (mu_k > FRICTION_MAX)][0])
            raise ParameterError(f"friction axis: {bad:g}: values must be in (0, {FRICTION_MAX}]")
        batch_q = BatchSlipParams.broadcast(q, friction_kinetic=mu_k,
                                            friction_static=np.minimum(mu_k * ratio, FRICTION_MAX))
    result = SweepResult(grid=grid, x_name=x_name, y_name=y_name, x=values[x_name], y=values[y_name],
                         fixed={k: v for k, v in {**fix, "theta0": theta0}.items() if k not in cols},
                         t_end=t_end, step=step, params=p)
    for name in plants:
        t0 = time.perf_counter()
        plant = make_plant(name, batch_p, batch_q)  # each plant takes the parameters it declares
        res, _ = open_loop_batch(plant, thrust, beta, theta0, t_end=t_end, step=step, n=n)
        shape = X.shape
        result.plants[name] = {
            "distance": res.distance.reshape(shape), "tip_time": res.tip_time.reshape(shape),
            "tipped": res.tipped.reshape(shape), "direction": res.direction.reshape(shape),
            "max_slip_speed": res.max_slip_speed.reshape(shape), "slip_time": res.slip_time.reshape(shape)}
        result.elapsed_s[name] = time.perf_counter() - t0
    return result
