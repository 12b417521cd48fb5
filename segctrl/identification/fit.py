r"""Prediction-error estimation of the transporter's parameters by multiple shooting.

The log (:mod:`.log`) is cut into shooting intervals of ``segment`` seconds. Over each interval
the nonlinear plant (:func:`segctrl.plant.equations.ideal_accel`, the one source of the
equations, in casadi symbols) is simulated from that interval's initial state under the
logged inputs (zero-order hold, RK4 with two substeps per sample), and its sensors predicted
with the design's sensor model (:mod:`segctrl.sensors.law`: encoder = wheel travel, gyro = pitch
rate + bias, accelerometer = specific force at its mounting + bias, from the accelerations under
the input held over the previous interval). The unknowns are the chosen parameters (bounded,
started from the design's values), the nuisance parameters (the gyro's and the accelerometer's
constant bias, always estimated when those sensors are used) and every interval's initial
state; consecutive intervals of a contiguous piece of the log are chained by equality constraints
(the state at the start of one is the end of the one before), so each piece is one trajectory of
the model: multiple shooting proper, which keeps the open-loop unstable plant (time constant about
0.4 s) well conditioned over a whole ride, the unstable part of the trajectory fixed from its end.
The residuals are weighted by each channel's noise (the gyro's and accelerometer's noise per
reading); IPOPT solves the bounded, constrained least squares (Gauss-Newton Hessian).

The encoder is fitted at its count edges, not at its readings: where the reading changes between
two samples, the wheel crossed the count boundaries between them (their mean is the mean of the two
readings, the quantizer rounding to the nearest count) at an unknown time in the period; the model's
travel half-way through the period is fitted to it (weight: the travel over the period, at least one
count, over sqrt(12)). A piece with fewer than two edges is fitted at its readings.

Why (measured on 12-s rides with a rider, designs/lqg.toml, rider_mass, com_height and
rider_inertia fitted; truth 80 kg, 0.9 m, 20 kg m^2). Fitted at the readings over free (unchained)
1-s intervals, rider_inertia came out low: 50 seeds, mean 19.84 +- 0.04 kg m^2 (coverage 86 %), the
example log 19.72 [19.47, 19.96]. Two causes, each shown by removing it:
(1) the free initial state of every interval (an incidental-parameter bias, Neyman-Scott-like, worst
where the loop is quiet): with three times the gyro's and accelerometer's noise and an exact encoder
(no bias walk), 10 seeds gave 17.01 +- 0.55 free and 19.75 +- 0.12 chained; with the noise added
after the loop (the controller not reacting to it) 19.79 +- 0.14 free, 19.95 +- 0.07 chained;
(2) the encoder's quantization: a reading is a deterministic sawtooth function of the travel, not a
noise, and the controller reacts to its counts; fitted chained at the readings, rider_mass came out
80.15 +- 0.02 kg (spread 0.07 kg, coverage 60 %) and rider_inertia 19.84 +- 0.02 (10 seeds, the
gyro's bias walk removed); with an exact encoder instead 79.99 +- 0.01 kg and 19.95 +- 0.07. Chained
and fitted at the count edges: 79.98 +- 0.07 kg, 0.8998 +- 0.0024 m, 19.93 +- 0.06 kg m^2 (10 seeds).
Not the cause: the lean's interpolation between samples (held at the next sample's instead: no
change), the gyro's bias walk (removed: no change).

Error bars: :math:`H = J^T J` (the Gauss-Newton Hessian of the weighted residuals) and the
Newey-West (Bartlett) HAC sandwich :math:`H^{-1}\,\Omega\,H^{-1}`, :math:`\Omega` the long-run
covariance of the per-sample scores with a bandwidth of one shooting interval: it holds for
correlated residuals (quantized encoders, a slowly wandering gyro bias) and needs no noise level
(it is the residuals'). The 95 % intervals are :math:`\hat\theta \pm c(b)\,\mathrm{se}` with the
fixed-b critical value of the Bartlett kernel (Kiefer & Vogelsang 2005, Econometric Theory 21,
"A new asymptotic theory for heteroskedasticity-autocorrelation robust tests"),
:math:`c(b) = 1.96 + 2.9694 b + 0.4160 b^2 - 0.5324 b^3`, :math:`b` the bandwidth over the fitted samples:
the scores of a fit sum to zero, so a bandwidth that is a sizeable fraction of the log makes the
HAC variance small, and the normal 1.96 then covers too little (a 4 s log, b = 0.32: 70 % instead of
95 % over 20 seeds; with c(b) = 2.94, 95 %). The polynomial was checked against a simulation of the
demeaned Bartlett t-statistic (b = 0.1, 0.2, 0.32, 0.5: 2.24, 2.56, 2.92, 3.46 against 2.26, 2.57, 2.94,
3.48). The
Gauss-Newton covariance :math:`\hat\sigma^2 H^{-1}` is reported beside it.

Identifiability: the sensitivities of the residuals to the relative parameters, with the
nuisance directions (biases, initial states) projected out; a parameter whose projected
sensitivity is nil, lies in a direction the singular values call rank-deficient (below 1e-6 of
the largest), or whose relative standard error exceeds 25 % (a 95 % interval wider than +-50 %) is not
identifiable from this log: its estimate is reported as null with the reason, it is held at the
design's value, and the others are fitted again without it.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from segctrl.design import Design, load_design
from segctrl.errors import ParameterError
from segctrl.identification.log import RideLog, check_channels, read_log
from segctrl.params import PARAMETER_BOUNDS, PARAMETER_DOCS, DerivedConstants, TransporterParams
from segctrl.plant.equations import ideal_accel
from segctrl.plant.ideal import accel_constants
from segctrl.plotting.identification import plot_identification
from segctrl.sensors.law import encoder_reading, specific_force
from segctrl.validation import check_known

__all__ = ["DEFAULT_BOUNDS", "IdentificationResult", "fixed_b_critical", "identify"]

#: Default search range of each parameter (its unit), inside :data:`segctrl.params.PARAMETER_BOUNDS`:
#: transporters of this class with a person on them.
DEFAULT_BOUNDS: dict[str, tuple[float, float]] = {
    "base_mass": (5.0, 150.0),
    "rider_mass": (30.0, 150.0),
    "wheel_inertia": (1e-4, 1.0),
    "rider_inertia": (1.0, 60.0),
    "wheel_radius": (0.05, 0.5),
    "gravity": (9.0, 10.5),
    "com_height": (0.5, 1.5),
}
#: Relative standard error above which a parameter is called not identifiable.
MAX_RELATIVE_STD = 0.25
#: Singular values below this fraction of the largest are a rank deficiency.
RANK_TOL = 1e-6
#: The normal distribution's 97.5 % quantile.
Z975 = 1.959963984540054


def fixed_b_critical(b: float) -> float:
    """The two-sided 95 % critical value of a Bartlett-kernel HAC t-statistic at bandwidth fraction ``b``
    (the bandwidth over the sample, 0-1; Kiefer & Vogelsang 2005: the module docstring)."""
    b = min(max(float(b), 0.0), 1.0)
    return Z975 + 2.9694 * b + 0.4160 * b * b - 0.5324 * b ** 3


#: Lags of the residual whiteness test (Ljung-Box).
WHITENESS_LAGS = 20


class _SymbolicParams(DerivedConstants):
    """Transporter fields as floats or casadi symbols, with the derived constants of the plant."""

    __slots__ = tuple(PARAMETER_DOCS)

    def __init__(self, **values: Any) -> None:
        for k, v in values.items():
            object.__setattr__(self, k, v)


@dataclass
class IdentificationResult:
    """What :func:`identify` found (see :meth:`to_json` for the keys).

    Attributes
    ----------
    design : Design
        The design identified on.
    estimates, std_errors : dict of str to float or None
        Estimates and (HAC) standard errors, in each parameter's unit; None where not identifiable.
    ci95 : dict of str to [low, high] or None
    identifiable : dict of str to bool
    reasons : dict of str to str
    nuisance : dict of str to float
    nrmse : dict
        ``{"fit": {channel: value}, "validation": {channel: value}}``.
    residual_whiteness : dict
    elapsed_s : float
    t, measured, predicted : arrays for the plot; ``validation_start`` (s).
    """

    design: Any
    params: tuple[str, ...]
    estimates: dict[str, float | None]
    std_errors: dict[str, float | None]
    ci95: dict[str, list[float] | None]
    identifiable: dict[str, bool]
    reasons: dict[str, str]
    nuisance: dict[str, float]
    nrmse: dict[str, dict[str, float]]
    residual_whiteness: dict[str, Any]
    elapsed_s: float
    bounds: dict[str, tuple[float, float]]
    gauss_newton_std: dict[str, float | None] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    channels: tuple[str, ...] = ()
    t: NDArray[np.float64] | None = None
    measured: NDArray[np.float64] | None = None
    predicted: NDArray[np.float64] | None = None
    validation_start: float = math.inf
    solver_status: str = ""
    critical_value: float = Z975

    def identified_params(self) -> TransporterParams:
        """The design's transporter with the identifiable estimates put in."""
        changes = {k: v for k, v in self.estimates.items() if v is not None}
        return self.design.params.replace(**changes)

    def to_json(self) -> dict[str, Any]:
        """JSON-ready: estimates, std_errors, ci95, nrmse, residual_whiteness, identifiable (with
        reasons), nuisance, bounds, covariance, notes, elapsed_s."""
        return {
            "design": self.design.name, "params": list(self.params), "estimates": self.estimates,
            "std_errors": self.std_errors, "ci95": self.ci95, "nrmse": self.nrmse,
            "residual_whiteness": self.residual_whiteness,
            "identifiable": dict(self.identifiable, reasons=self.reasons),
            "nuisance": self.nuisance, "bounds": {k: list(v) for k, v in self.bounds.items()},
            "covariance": "Newey-West HAC sandwich (Bartlett, bandwidth one shooting interval) on the "
                          "Gauss-Newton Hessian (on the continuity constraints' null space); ci95 with the "
                          "fixed-b critical value",
            "critical_value": self.critical_value,
            "gauss_newton_std_errors": self.gauss_newton_std, "solver_status": self.solver_status,
            "notes": self.notes, "elapsed_s": self.elapsed_s}

    def plot(self, *, ax: Any = None, path: str | None = None, title: str | None = None) -> Any:
        """Measured against predicted for each channel, the validation segment shaded
        (:func:`segctrl.plotting.plot_identification`; ``ax``, ``path``, ``title`` as there)."""
        if self.t is None or self.measured is None or self.predicted is None:
            raise ParameterError("identification result: no fitted trajectories to plot (the fit did not run)")
        if title is None:
            title = f"identification on {self.design.name}: " + ", ".join(
                f"{k} = {v:.4g}" if v is not None else f"{k}: not identifiable" for k, v in self.estimates.items())
        return plot_identification(self.t, self.measured, self.predicted, self.channels,
                                   validation_start=self.validation_start, ax=ax, path=path, title=title)

def _bounds_of(params: Sequence[str], bounds: Mapping[str, tuple[float, float]] | None,
               design_params: TransporterParams) -> dict[str, tuple[float, float]]:
    out = {}
    given = dict(bounds or {})
    check_known(given, TransporterParams.names(), what="parameter")
    for name in given:
        if name not in params:
            raise ParameterError(f"bounds {name}: not one of the parameters fitted ({', '.join(params)})")
    for name in params:
        lo, hi = given.get(name, DEFAULT_BOUNDS[name])
        plo, phi = PARAMETER_BOUNDS[name]
        unit = PARAMETER_DOCS[name][1]
        if not (math.isfinite(lo) and math.isfinite(hi) and plo <= lo < hi <= phi):
            raise ParameterError(f"bounds {name} = {lo:g}:{hi:g}: must be LOW < HIGH within the physical range "
                                 f"{plo:g}:{phi:g} {unit}")
        out[name] = (float(lo), float(hi))
    return out


def _sensors_of(design: Any) -> Any:
    return design.section("sensors")


def _dt_of(design: Any) -> float | None:
    ctrl = design.section("controller")  # a ControllerSpec, or None without a [controller] table
    dt = None if ctrl is None else ctrl.settings.get("dt")
    return float(dt) if dt else None


class _Problem:
    """The casadi model of the log: predictions over shooting intervals of ``length`` samples."""

    def __init__(self, params: Sequence[str], p0: TransporterParams, sensors: Any, channels: Sequence[str],
                 dt: float, length: int, n_seg: int, substeps: int = 2) -> None:
        import casadi as ca

        self.ca = ca
        npar = len(params)
        q = ca.SX.sym("q", npar)  # parameters relative to the design's values
        nu = ca.SX.sym("nu", 2)  # gyro bias (rad/s), accelerometer bias (m/s^2)
        values: dict[str, Any] = {n: p0.to_dict()[n] for n in TransporterParams.names()}
        for i, name in enumerate(params):
            values[name] = values[name] * q[i]
        P = _SymbolicParams(**values)
        consts = accel_constants(P)  # type: ignore[arg-type]  # the same properties, symbolic

        def accel(s: Any, u: Any) -> tuple[Any, Any]:
            phi = s[2] + u[1]
            return ideal_accel(ca.sin(phi), ca.cos(phi), s[3], u[0], 0.0, *consts)

        def f(s: Any, u: Any) -> Any:
            xdd, thdd = accel(s, u)
            return ca.vertcat(s[1], xdd, s[3], thdd)

        s = ca.SX.sym("s", 4)
        u = ca.SX.sym("u", 3)  # thrust (held), lean now and at the next sample (a rider leans between samples)
        up = ca.SX.sym("up", 3)  # thrust and lean under which the accelerometer reads; 1 at an encoder's count edge

        def u_at(frac: float) -> Any:
            return ca.vertcat(u[0], u[1] + frac * (u[2] - u[1]))

        h = dt / substeps
        z = s
        for i in range(substeps):
            a, b, c = i / substeps, (i + 0.5) / substeps, (i + 1.0) / substeps
            k1 = f(z, u_at(a))
            k2 = f(z + 0.5 * h * k1, u_at(b))
            k3 = f(z + 0.5 * h * k2, u_at(b))
            k4 = f(z + h * k3, u_at(c))
            z = z + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        if sensors is None:
            outs = [s[i] for i, c in enumerate(("x_meas", "x_dot_meas", "theta_meas", "theta_dot_meas"))
                    if c in channels]
            fits = outs
        else:
            acc = sensors.accelerometer
            xdd, thdd = accel(s, up)
            f_t, f_n = specific_force(xdd, thdd, s[3], ca.sin(s[2]), ca.cos(s[2]), 0.0, 1.0, acc.height, P.gravity,
                                      math.sin(acc.tilt), math.cos(acc.tilt))
            table = {"encoder": s[0], "gyro": s[3] + nu[0], "accel_t": f_t + nu[1], "accel_n": f_n + nu[1]}
            outs = [table[c] for c in channels]
            # the encoder is fitted at its count edges: the wheel travel half-way to the next sample
            fits = [s[0] + 0.5 * up[2] * (z[0] - s[0]) if c == "encoder" else table[c] for c in channels]
        step = ca.Function("step", [s, u, up, q, nu], [z, ca.vertcat(*fits), ca.vertcat(*outs)])
        seg = step.mapaccum("seg", length)
        S0 = ca.MX.sym("S0", 4)
        U = ca.MX.sym("U", 3, length)
        UP = ca.MX.sym("UP", 3, length)
        Q = ca.MX.sym("Q", npar)
        NU = ca.MX.sym("NU", 2)
        Z, Y, Yout = seg(S0, U, UP, ca.repmat(Q, 1, length), ca.repmat(NU, 1, length))
        one = ca.Function("one", [S0, U, UP, Q, NU], [Y, Yout, Z[:, -1]])
        self.all = one.map(n_seg)
        self.npar, self.n_seg, self.length, self.m = npar, n_seg, length, len(channels)

    def _outputs(self, w: Any) -> Any:
        ca = self.ca
        q = w[:self.npar]
        nu = w[self.npar:self.npar + 2]
        S = ca.reshape(w[self.npar + 2:], 4, self.n_seg)
        return S, (ca.repmat(q, 1, self.n_seg), ca.repmat(nu, 1, self.n_seg))

    def residual(self, w: Any, U: Any, UP: Any, Ymeas: Any, W: Any, links: Sequence[int] = ()) -> tuple[Any, Any]:
        """The weighted residuals (m, N) and the continuity defects (4, len(links)): the state at the start of
        interval i + 1 less the end of interval i, for each i in ``links``."""
        ca = self.ca
        S, (q, nu) = self._outputs(w)
        Y, _, Zend = self.all(S, U, UP, q, nu)
        links = list(links)
        defects = S[:, [i + 1 for i in links]] - Zend[:, links] if links else ca.MX(4, 0)
        return (Y - Ymeas) * W, defects

    def predict(self, w: NDArray[np.float64], U: Any, UP: Any) -> NDArray[np.float64]:
        """The sensor readings (m, N) before quantization."""
        ca = self.ca
        S, (q, nu) = self._outputs(ca.DM(w))
        return np.array(self.all(S, U, UP, q, nu)[1])


def _channel_sigma(sensors: Any, channels: Sequence[str], p0: TransporterParams,
                   measured: NDArray[np.float64]) -> NDArray[np.float64]:
    """Each channel's noise per reading (the residuals' weights)."""
    if sensors is None:
        # no sensor model: the scale of each channel's sample-to-sample differences
        d = np.diff(measured, axis=0)
        s = np.nanstd(d, axis=0) / math.sqrt(2.0)
        return np.where(np.isfinite(s) & (s > 0), s, 1.0)
    gyro_std, acc_std, _ = sensors.noise_std()
    q = sensors.encoder.step(p0.wheel_radius)
    table = {"encoder": q / math.sqrt(12.0), "gyro": gyro_std, "accel_t": acc_std, "accel_n": acc_std}
    return np.array([max(table[c], 1e-9) for c in channels])


def _count_edges(reading: NDArray[np.float64], pieces: Sequence[tuple[int, int]],
                 step: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The encoder's count edges: where the reading changes between samples k and k + 1, the wheel crossed the
    count boundaries between the two readings (the quantizer rounds to the nearest count, so their mean is the
    readings' mean) at an unknown time in the sample period; the travel half-way through the period is fitted
    to it. Returns the value per sample k (m; 0 where no edge) and its weight (1/m; 0 where no edge): the error,
    the travel from the crossing to the half-period, is at most half the travel over the period, a travel of
    ``max(|change|, step)`` taken for its scale (``/ sqrt(12)``, a crossing uniform over the period)."""
    nxt = np.append(reading[1:], np.nan)
    for _, b in pieces:
        nxt[b - 1] = np.nan
    with np.errstate(invalid="ignore"):
        edge = np.isfinite(reading) & np.isfinite(nxt) & (nxt != reading)
    change = np.abs(np.where(edge, nxt - reading, 0.0))
    value = np.where(edge, 0.5 * (np.nan_to_num(reading) + np.nan_to_num(nxt)), 0.0)
    weight = np.where(edge, math.sqrt(12.0) / np.maximum(change, step), 0.0)
    return value, weight


def _initial_states(sensors: Any, channels: Sequence[str], meas: NDArray[np.float64], dt: float,
                    bias: tuple[float, float]) -> NDArray[np.float64]:
    """A first guess of the state at every sample from the measurements (n, 4)."""
    n = meas.shape[0]
    c = {name: meas[:, i] for i, name in enumerate(channels)}
    out = np.zeros((n, 4))
    if sensors is None:
        for i, name in enumerate(("x_meas", "x_dot_meas", "theta_meas", "theta_dot_meas")):
            if name in c:
                out[:, i] = np.nan_to_num(c[name])
        return out
    if "encoder" in c:
        x = np.nan_to_num(c["encoder"])
        out[:, 0] = x
        k = max(1, round(0.05 / dt))
        v = np.zeros(n)
        v[k:-k] = (x[2 * k:] - x[:-2 * k]) / (2 * k * dt) if n > 2 * k else 0.0
        out[:, 1] = v
    if "gyro" in c:
        out[:, 3] = np.nan_to_num(c["gyro"]) - bias[0]
    if "accel_t" in c and "accel_n" in c:
        out[:, 2] = np.arctan2(-(np.nan_to_num(c["accel_t"]) - bias[1]), np.nan_to_num(c["accel_n"]) - bias[1])
    return out


def _ljung_box(r: NDArray[np.float64], lags: int) -> tuple[float, float]:
    from scipy.special import gammaincc

    r = r[np.isfinite(r)]
    r = r - r.mean()
    n = r.size
    den = float(r @ r)
    if n <= lags + 1 or den == 0.0:
        return math.nan, math.nan
    q = 0.0
    for k in range(1, lags + 1):
        rho = float(r[k:] @ r[:-k]) / den
        q += rho * rho / (n - k)
    q *= n * (n + 2)
    return q, float(gammaincc(0.5 * lags, 0.5 * q))  # chi-square survival, `lags` degrees


def identify(log: Any, design: Any = None, params: Sequence[str] | str = ("rider_mass", "com_height"), *,
             bounds: Mapping[str, tuple[float, float]] | None = None, columns: Mapping[str, str] | None = None,
             start: Mapping[str, float] | None = None, segment: float = 1.0, validation: float = 0.2,
             max_iter: int = 200) -> IdentificationResult:
    """Estimate transporter parameters of ``design`` from a ride ``log`` (see the module docstring).

    Parameters
    ----------
    log : path, mapping or RideLog
        The ride log (:func:`~segctrl.identification.log.read_log`).
    design : Design or str, optional
        The design the log was ridden on (its sensors, its transporter as the starting point);
        a shipped design's name or a path; the report's transporter if omitted.
    params : sequence of str or comma-separated str
        The ``[transporter]`` parameters to estimate.
    bounds : mapping, optional
        ``{name: (low, high)}`` search ranges (default :data:`DEFAULT_BOUNDS`).
    columns : mapping, optional
        Our column name -> the log's (``read_log``).
    start : mapping, optional
        Starting values (default: the design's, moved into the bounds).
    segment : float
        Length of a shooting interval (s), 0.2-5.
    validation : float
        Fraction of the log held out at its end for validation, 0-0.5.
    max_iter : int
        IPOPT's iteration limit.

    Returns
    -------
    IdentificationResult

    Raises
    ------
    ParameterError
        An unknown parameter, bad bounds, a log that does not fit the design or is too short.
    """
    t_start = time.perf_counter()
    if design is None or isinstance(design, (str, os.PathLike)):
        design = load_design(os.fspath(design) if design is not None else None)
    if not isinstance(design, Design):
        raise ParameterError(f"design: expected a Design, a design name or a path, got {type(design).__name__}")
    names = [p.strip() for p in params.split(",")] if isinstance(params, str) else [str(p) for p in params]
    if not names or any(not n for n in names):
        raise ParameterError(f"params = {params!r}: name one or more of {', '.join(TransporterParams.names())}")
    check_known(dict.fromkeys(names, 0.0), TransporterParams.names(), what="parameter")
    if len(set(names)) != len(names):
        raise ParameterError(f"params = {','.join(names)}: a parameter named twice")
    if not 0.2 <= float(segment) <= 5.0:
        raise ParameterError(f"segment = {segment!r}: must be within 0.2-5 s")
    if not 0.0 <= float(validation) <= 0.5:
        raise ParameterError(f"validation = {validation!r}: must be within 0-0.5 (fraction of the log)")
    box = _bounds_of(names, bounds, design.params)
    p0 = design.params
    sensors = _sensors_of(design)
    ride = log if isinstance(log, RideLog) else read_log(log, sensors, columns=columns)
    check_channels(ride, sensors, p0.gravity)
    notes = list(ride.notes)
    dt = ride.dt
    ddt = _dt_of(design)
    if ddt is not None and abs(dt - ddt) > 1e-6 * ddt:
        notes.append(f"the log's period {dt:.6g} s differs from the controller's {ddt:.6g} s: the log's is used")
    channels = tuple(ride.channels)
    meas = np.column_stack([ride.channels[c] for c in channels])
    length = max(2, round(segment / dt))
    # the shooting intervals: whole intervals inside each contiguous piece
    starts = [a + k * length for a, b in ride.pieces for k in range((b - a) // length)]
    n_total = len(starts)
    n_val = math.floor(validation * n_total + 1e-9)
    n_fit = n_total - n_val
    n_unknown = len(names) + 2 + 4 * n_fit
    n_data = n_fit * length * len(channels)
    if n_fit < 2 or n_data < 4 * n_unknown:
        raise ParameterError(f"log {ride.source}: {len(ride) * dt:.3g} s ({n_fit} shooting interval(s) of "
                             f"{segment:g} s "
                             f"to fit) is too short to fit {', '.join(names)}: log at least "
                             f"{(4 + math.ceil(validation * 4 / max(1e-9, 1 - validation))) * segment:g} s")
    sigma = _channel_sigma(sensors, channels, p0, meas)
    uses_gyro = "gyro" in channels
    uses_acc = "accel_t" in channels or "accel_n" in channels
    bias0 = (float(sensors.gyro.bias) if sensors is not None and uses_gyro else 0.0,
             float(sensors.accelerometer.bias) if sensors is not None and uses_acc else 0.0)

    # the lean is interpolated linearly over each interval (to the next sample's, within a piece); the
    # accelerometer reads under the previous thrust and the present lean
    beta_next = np.append(ride.beta[1:], ride.beta[-1])
    for _, b in ride.pieces:
        beta_next[b - 1] = ride.beta[b - 1]
    U_all = np.column_stack((ride.thrust, ride.beta, beta_next))
    UP_all = np.column_stack((np.append(ride.thrust[:1], ride.thrust[:-1]), ride.beta))
    Wm = np.isfinite(meas) / sigma
    if "accel_t" in channels or "accel_n" in channels:  # the first row has no previous input
        for a, _ in ride.pieces:
            for j, c in enumerate(channels):
                if c.startswith("accel"):
                    Wm[a, j] = 0.0
    # the fit reads the encoder at its count edges (a piece with fewer than two: at its readings); the
    # validation's predictions are from the readings
    meas_fit, W_fit = meas.copy(), Wm.copy()
    edge_at = np.zeros(len(meas))
    if sensors is not None and "encoder" in channels:
        je = channels.index("encoder")
        edge_value, edge_weight = _count_edges(meas[:, je], ride.pieces, sensors.encoder.step(p0.wheel_radius))
        for a, b in ride.pieces:
            if np.count_nonzero(edge_weight[a:b]) >= 2:
                meas_fit[a:b, je], W_fit[a:b, je] = edge_value[a:b], edge_weight[a:b]
                edge_at[a:b] = edge_weight[a:b] > 0
    guess = _initial_states(sensors, channels, meas, dt, bias0)
    v0 = {n: float(getattr(p0, n)) for n in names}
    if start:
        check_known(dict(start), names, what="fitted parameter")
        v0.update({k: float(v) for k, v in start.items()})
    v0 = {n: min(max(v0[n], box[n][0]), box[n][1]) for n in names}
    scale = np.array([getattr(p0, n) for n in names], dtype=float)

    def blocks(seg_starts: list[int], edges: bool = True) -> tuple[Any, ...]:
        idx = np.concatenate([np.arange(s, s + length) for s in seg_starts])
        Y, W = (meas_fit, W_fit) if edges else (meas, Wm)
        UP = np.column_stack((UP_all[idx], edge_at[idx] if edges else np.zeros(idx.size)))
        return (U_all[idx].T, UP.T, np.nan_to_num(Y[idx]).T, W[idx].T, idx)

    import casadi as ca

    def solve(seg_starts: list[int], w0: NDArray[np.float64], lbw: NDArray[np.float64], ubw: NDArray[np.float64],
              prob: _Problem, links: Sequence[int] = (), edges: bool = True) -> tuple[NDArray[np.float64], str, Any]:
        U, UP, Y, W, _ = blocks(seg_starts, edges)
        w = ca.MX.sym("w", w0.size)
        r, defects = prob.residual(w, ca.DM(U), ca.DM(UP), ca.DM(Y), ca.DM(W), links)
        g = ca.vec(defects)
        nlp = {"x": w, "f": 0.5 * ca.sumsqr(r), "g": g}
        # the Gauss-Newton Hessian lam_f J'J (upper triangle) in place of the exact one (the continuity
        # constraints' curvature left out)
        jr = ca.jacobian(ca.vec(r), w)
        lam_f, lam_g, par = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", g.shape[0]), ca.MX.sym("p", 0)
        hess = ca.Function("gauss_newton", [w, par, lam_f, lam_g], [ca.triu(lam_f * ca.mtimes(jr.T, jr))],
                           ["x", "p", "lam_f", "lam_g"], ["hess_gamma_x_x"])
        opts: dict[str, Any] = {"ipopt.print_level": 0, "print_time": False, "ipopt.max_iter": max_iter,
                                "ipopt.tol": 1e-8, "ipopt.sb": "yes", "hess_lag": hess}
        solver = ca.nlpsol("ident", "ipopt", nlp, opts)
        sol = solver(x0=w0, lbx=lbw, ubx=ubw, lbg=0.0, ubg=0.0)
        status = str(solver.stats().get("return_status", ""))
        return np.array(sol["x"]).ravel(), status, (w, ca.vec(r), g, U, UP)

    fit_starts, val_starts = starts[:n_fit], starts[n_fit:]
    # consecutive intervals inside a contiguous piece are chained: one trajectory per piece
    links = [i for i in range(n_fit - 1) if fit_starts[i + 1] == fit_starts[i] + length]
    prob = _Problem(names, p0, sensors, channels, dt, length, n_fit)
    q0 = np.array([v0[n] for n in names]) / scale
    w0 = np.concatenate([q0, bias0, guess[fit_starts].ravel()])
    inf = np.full(4 * n_fit, np.inf)
    qlo = np.array([box[n][0] for n in names]) / scale
    qhi = np.array([box[n][1] for n in names]) / scale
    blo = [-1.0 if uses_gyro else 0.0, -5.0 if uses_acc else 0.0]
    bhi = [1.0 if uses_gyro else 0.0, 5.0 if uses_acc else 0.0]
    lbw = np.concatenate([qlo, blo, -inf])
    ubw = np.concatenate([qhi, bhi, inf])
    w_hat, status, (wsym, rvec, gvec, U, UP) = solve(fit_starts, w0, lbw, ubw, prob, links)

    # covariance: Jacobian of the weighted residuals at the estimate, on the continuity constraints' null space
    jac = ca.Function("residual_jacobian", [wsym], [rvec, ca.jacobian(rvec, wsym), ca.jacobian(gvec, wsym)])
    r_dm, J_dm, C_dm = jac(w_hat)
    r = r_dm.full().ravel()
    J = J_dm.full()
    C = C_dm.full()
    m = len(channels)
    # residuals are stored channel-major per sample (casadi's column-major vec of m x N)
    keep = np.flatnonzero(np.array(ca.vec(ca.DM(blocks(fit_starts)[3]))).ravel() > 0)
    n_eff = keep.size
    H = J.T @ J
    npar = len(names)
    if C.shape[0]:
        from scipy.linalg import null_space

        Zc = null_space(C)  # the feasible directions
        Hinv = Zc @ np.linalg.pinv(Zc.T @ H @ Zc, rcond=1e-14) @ Zc.T
    else:
        Hinv = np.linalg.pinv(H, rcond=1e-14)
    # the sandwich's rows of interest: the parameters' and biases' (H^-1 Omega H^-1 restricted to them is the
    # long-run covariance of the per-sample scores projected by those rows of H^-1)
    rows = Hinv[:npar + 2]
    z = ((J @ rows.T) * r[:, None]).reshape(-1, m, npar + 2).sum(axis=1)  # per sample (N, npar + 2)
    cov = z.T @ z
    crit = fixed_b_critical((length + 1.0) / max(1, z.shape[0]))  # the Bartlett weights reach 0 at length + 1
    for lag in range(1, length + 1):
        g = z[lag:].T @ z[:-lag]
        cov += (1.0 - lag / (length + 1.0)) * (g + g.T)
    sigma2 = float(r @ r) / max(1, n_eff - (w_hat.size - C.shape[0]))
    cov_gn = sigma2 * Hinv

    # identifiability: relative-parameter sensitivities with the nuisance directions projected out
    Jp, Jn = J[:, :npar], J[:, npar:]
    if C.shape[0]:  # a parameter moves the chained states with it; the nuisance moves that keep them chained
        Cp, Cn = C[:, :npar], C[:, npar:]
        Jp = Jp - Jn @ (np.linalg.pinv(Cn) @ Cp)
        Jn = Jn @ null_space(Cn)
    coef, *_ = np.linalg.lstsq(Jn, Jp, rcond=None)
    Jperp = Jp - Jn @ coef
    sv = np.linalg.svd(Jperp, compute_uv=True, full_matrices=False)
    s_vals, vt = sv[1], sv[2]
    estimates: dict[str, float | None] = {}
    std_errors: dict[str, float | None] = {}
    gn_std: dict[str, float | None] = {}
    ci95: dict[str, list[float] | None] = {}
    ident: dict[str, bool] = {}
    reasons: dict[str, str] = {}
    smax = float(s_vals.max()) if s_vals.size else 0.0
    for i, name in enumerate(names):
        unit = PARAMETER_DOCS[name][1]
        value = float(w_hat[i] * scale[i])
        std = float(math.sqrt(max(cov[i, i], 0.0)) * scale[i])
        rel = std / abs(value) if value else math.inf
        weak = [k for k in range(s_vals.size) if s_vals[k] <= RANK_TOL * smax and abs(vt[k, i]) > 0.3]
        col = float(np.linalg.norm(Jperp[:, i]))
        if smax == 0.0 or col <= RANK_TOL * max(smax, 1e-300):
            reasons[name] = ("the log does not excite it: its sensitivity (biases and initial states projected out) "
                             "is nil")
        elif weak:
            others = [names[j] for j in range(npar) if j != i and abs(vt[weak[0], j]) > 0.01]
            reasons[name] = ("the sensitivity matrix is rank-deficient in its direction"
                             + (f" (confounded with {', '.join(others)})" if others else "")
                             + f": condition number {smax / max(float(s_vals.min()), 1e-300):.3g}")
        elif not math.isfinite(rel) or rel > MAX_RELATIVE_STD:
            reasons[name] = (f"the log barely excites it: relative standard error {rel:.3g} > {MAX_RELATIVE_STD:g} "
                             f"(condition number {smax / max(float(s_vals.min()), 1e-300):.3g})")
        else:
            reasons[name] = (f"identifiable: relative standard error {rel:.3g}, condition number "
                             f"{smax / max(float(s_vals.min()), 1e-300):.3g}")
            if value <= box[name][0] * (1 + 1e-6) or value >= box[name][1] * (1 - 1e-6):
                reasons[name] += f"; the estimate is at its bound ({box[name][0]:g}:{box[name][1]:g} {unit})"
        ident[name] = reasons[name].startswith("identifiable")
        if ident[name]:
            estimates[name] = value
            std_errors[name] = std
            gn_std[name] = float(math.sqrt(max(cov_gn[i, i], 0.0)) * scale[i])
            ci95[name] = [value - crit * std, value + crit * std]
        else:
            reasons[name] += f"; held at the design's value {getattr(p0, name):g} {unit}"
            estimates[name], std_errors[name], gn_std[name], ci95[name] = None, None, None, None
    held = [n for n in names if not ident[n]]
    if held and len(held) < npar:  # the others again, the non-identifiable held at the design's values
        again = identify(ride, design, [n for n in names if ident[n]],
                         bounds={n: box[n] for n in names if ident[n]},
                         start={n: v0[n] for n in names if ident[n]}, segment=segment, validation=validation,
                         max_iter=max_iter)
        for n in names:
            if ident[n]:
                ident[n] = again.identifiable[n]
                reasons[n] = again.reasons[n] + f" (fitted again with {', '.join(held)} held)"
                estimates[n], std_errors[n] = again.estimates[n], again.std_errors[n]
                gn_std[n], ci95[n] = again.gauss_newton_std[n], again.ci95[n]
            again.identifiable[n], again.reasons[n] = ident[n], reasons[n]
            again.estimates[n], again.std_errors[n], again.ci95[n] = estimates[n], std_errors[n], ci95[n]
            again.gauss_newton_std[n] = gn_std[n]
        again.params = tuple(names)
        again.estimates = {n: estimates[n] for n in names}
        again.std_errors = {n: std_errors[n] for n in names}
        again.ci95 = {n: ci95[n] for n in names}
        again.identifiable = {n: ident[n] for n in names}
        again.reasons = {n: reasons[n] for n in names}
        again.gauss_newton_std = {n: gn_std[n] for n in names}
        again.bounds = box
        again.elapsed_s = time.perf_counter() - t_start
        return again
    nuisance = {}
    if uses_gyro:
        nuisance["gyro_bias"] = float(w_hat[npar])
    if uses_acc:
        nuisance["accel_bias"] = float(w_hat[npar + 1])

    # predictions on the fit and validation intervals (the validation's initial states fitted, all else held)
    def readings(Y: NDArray[np.float64]) -> NDArray[np.float64]:
        """The encoder's predicted travel as it reads it (quantized)."""
        if sensors is not None and "encoder" in channels:
            je = channels.index("encoder")
            Y[je] = encoder_reading(Y[je], sensors.encoder.step(p0.wheel_radius), np.floor)
        return Y

    Yfit = readings(prob.predict(w_hat, ca.DM(U), ca.DM(UP)))
    pred = np.full_like(meas, np.nan)
    idx_fit = blocks(fit_starts)[4]
    pred[idx_fit] = Yfit.T
    nrmse: dict[str, dict[str, float]] = {"fit": {}, "validation": {}}

    def nrmse_of(idx: NDArray[np.int64]) -> dict[str, float]:
        out = {}
        for j, c in enumerate(channels):
            y, yh = meas[idx, j], pred[idx, j]
            ok = np.isfinite(y) & np.isfinite(yh)
            if c.startswith("accel"):
                ok[np.isin(idx, [a for a, _ in ride.pieces])] = False
            spread = float(np.std(y[ok])) if ok.any() else 0.0
            out[c] = float(np.sqrt(np.mean((y[ok] - yh[ok]) ** 2)) / spread) if spread > 0 else math.nan
        return out

    nrmse["fit"] = nrmse_of(idx_fit)
    val_t0 = math.inf
    if val_starts:
        vprob = _Problem(names, p0, sensors, channels, dt, length, len(val_starts))
        vguess = guess[val_starts].ravel()
        fixed = w_hat[:npar + 2]
        wv0 = np.concatenate([fixed, vguess])
        vinf = np.full(4 * len(val_starts), np.inf)
        wv, _, (_, _, _, Uv, UPv) = solve(val_starts, wv0, np.concatenate([fixed, -vinf]),
                                          np.concatenate([fixed, vinf]), vprob, edges=False)
        idx_val = blocks(val_starts)[4]
        pred[idx_val] = readings(vprob.predict(wv, ca.DM(Uv), ca.DM(UPv))).T
        nrmse["validation"] = nrmse_of(idx_val)
        val_t0 = float(ride.t[val_starts[0]])

    # whiteness of the (weighted) fit residuals, per channel
    R = r.reshape(-1, m)
    Wfit = blocks(fit_starts)[3].T
    white: dict[str, Any] = {"test": "Ljung-Box", "lags": WHITENESS_LAGS, "alpha": 0.05, "channels": {}}
    all_white = True
    for j, c in enumerate(channels):
        qstat, pval = _ljung_box(np.where(Wfit[:, j] > 0, R[:, j], np.nan), WHITENESS_LAGS)
        white["channels"][c] = {"Q": qstat, "p_value": pval, "white": bool(pval >= 0.05)}
        all_white = all_white and bool(pval >= 0.05)
    white["white"] = all_white
    if not all_white:
        white["note"] = ("the residuals are correlated (quantized encoders, a wandering gyro bias): the error bars "
                         "are the HAC sandwich's, which allows for it")
    if not status.startswith("Solve_Succeeded") and status != "Solved_To_Acceptable_Level":
        notes.append(f"warning: IPOPT ended with {status}")
    return IdentificationResult(
        design=design, params=tuple(names), estimates=estimates, std_errors=std_errors, ci95=ci95,
        identifiable=ident, reasons=reasons, nuisance=nuisance, nrmse=nrmse, residual_whiteness=white,
        elapsed_s=time.perf_counter() - t_start, bounds=box, gauss_newton_std=gn_std, notes=notes,
        channels=channels, t=ride.t, measured=meas, predicted=pred, validation_start=val_t0, solver_status=status,
        critical_value=crit)
