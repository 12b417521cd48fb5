r"""Automatic open-loop thrust tuning: the F_T that tips the rider at a target distance.

The report tuned F_T by hand to five decimals (Table 2) to reach 10 m at beta = 0.1 rad.
:func:`tune_thrust` does it by root finding on the simulator
(:func:`~segctrl.simulate.openloop.simulate_open_loop`): with
:math:`F_T = F^* + s\,10^u` (s = +1 tips backward, the report's side; s = -1 forward),
the travelled distance :math:`x_{tip}\,\mathrm{sign}(\beta)` falls monotonically with u
(see :mod:`segctrl.analysis.sensitivity`), so u is bracketed around the linear law's
prediction and solved with Brent's method. Root finding in :math:`u = \log_{10}|dF|`
keeps the problem well scaled although :math:`dx/dF` is of order -1.5 km/N.

Precision. The tip distance is ill-conditioned in F_T; the result states

* ``dx_dF_m_per_N``: the measured slope (central difference on the simulator);
* ``thrust_ulp_N``: the float spacing of F_T (1.4e-14 N at 86 N), the hard floor;
* ``integrator_thrust_N``: the thrust error equivalent to the integrator's own error,
  ``|x(rtol) - x(rtol/100)| / |dx/dF|``;
* ``tip_x_m``: the resulting uncertainty of the tip distance, and ``thrust_N``, the
  thrust precision (the largest of the above and the root-finder's step).

The tuner integrates with ``atol = 1e-20`` by default: with the simulator's default
``atol = 1e-12`` rad the tiny initial pitch (theta ~ dF/(a1 g)) sits under the absolute
tolerance and the run behaves as if F_T were off by about 1e-10 N
(:func:`~segctrl.analysis.sensitivity.sensitivity_check`), i.e. 0.15 micrometre at 10 m.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from segctrl.analysis.sensitivity import derive_law
from segctrl.errors import ParameterError
from segctrl.params import TransporterParams
from segctrl.simulate.openloop import simulate_open_loop

__all__ = ["ThrustTuning", "tune_thrust"]

_SIDES = {"backward": 1.0, "forward": -1.0}


@dataclass(frozen=True)
class ThrustTuning:
    """Result of :func:`tune_thrust`.

    Attributes
    ----------
    thrust : float
        Tuned F_T (N).
    tip_x, tip_time : float
        Simulated tip position (m) and time (s) at that thrust.
    equilibrium_thrust : float
        F* (N) of the model: a1 g beta (linear) or a1 g tan(beta) (nonlinear).
    dF : float
        thrust - F* (N).
    direction : str
        Tip direction ("backward": dF > 0).
    precision : dict
        See the module docstring.
    law_thrust : float
        The thrust the sensitivity law predicts for the target (N), for comparison.
    """

    thrust: float
    tip_x: float
    tip_time: float
    equilibrium_thrust: float
    dF: float
    direction: str
    target_distance: float
    beta: float
    model: str
    precision: dict[str, float]
    law_thrust: float
    evaluations: int
    meta: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        return {"thrust": self.thrust, "tip_x": self.tip_x, "tip_time": self.tip_time,
                "equilibrium_thrust": self.equilibrium_thrust, "dF": self.dF, "direction": self.direction,
                "target_distance": self.target_distance, "beta": self.beta, "model": self.model,
                "precision": dict(self.precision), "law_thrust": self.law_thrust,
                "evaluations": self.evaluations, **self.meta}

    def to_text(self) -> str:
        """Readable summary."""
        pr = self.precision
        return "\n".join([
            f"Thrust tuning ({self.model} model, beta = {self.beta:g} rad, target {self.target_distance:g} m, "
            f"{self.direction} tip):",
            f"  F_T = {self.thrust:.12f} N  (F* = {self.equilibrium_thrust:.12f} N, dF = {self.dF:+.6e} N)",
            f"  tips {self.direction} at x = {self.tip_x:.9f} m, t = {self.tip_time:.6f} s "
            f"({self.evaluations} simulations)",
            f"  sensitivity law predicts F_T = {self.law_thrust:.12f} N",
            f"  precision: dx/dF = {pr['dx_dF_m_per_N']:.5g} m/N; thrust {pr['thrust_N']:.2g} N "
            f"(float spacing {pr['thrust_ulp_N']:.2g} N, integrator {pr['integrator_thrust_N']:.2g} N); "
            f"tip x {pr['tip_x_m']:.2g} m",
            f"  the report's 5 decimals (1e-5 N) move the tip by {abs(pr['dx_dF_m_per_N']) * 1e-5:.3g} m",
        ])

    __str__ = to_text


def tune_thrust(params: TransporterParams | None, target_distance: float, beta: float,
                model: str = "linear", *, side: str = "backward", rtol: float = 1e-11,
                atol: float = 1e-20) -> ThrustTuning:
    """Find the constant F_T that tips the rider after ``target_distance`` metres.

    Parameters
    ----------
    params : TransporterParams or None
        Physical parameters (defaults if None).
    target_distance : float
        Distance travelled before the tip (m), along the lean direction:
        ``x_tip * sign(beta)``; > 0.
    beta : float
        Constant lean (rad), non-zero, |beta| < pi/2.
    model : {"linear", "nonlinear"}
    side : {"backward", "forward"}
        Which root: F_T above F* (tips backward, theta -> -pi/2, the report's Table 2
        choice for beta > 0) or below F* (tips forward).
    rtol, atol : float
        Integrator tolerances (see the module docstring for the default atol).

    Returns
    -------
    ThrustTuning

    Raises
    ------
    ParameterError
        For a bad argument, or a target the open loop cannot reach on that side.
    """
    from scipy.optimize import brentq

    if model not in ("linear", "nonlinear"):
        raise ParameterError(f"model = {model!r}: must be 'linear' or 'nonlinear'")
    if side not in _SIDES:
        raise ParameterError(f"side = {side!r}: must be 'backward' (F_T > F*) or 'forward' (F_T < F*)")
    if not (math.isfinite(target_distance) and target_distance > 0):
        raise ParameterError(f"target_distance = {target_distance!r} m: must be finite and > 0")
    if not (math.isfinite(beta) and 0 < abs(beta) < math.pi / 2):
        raise ParameterError(f"beta = {beta!r} rad: must be non-zero with |beta| < pi/2 (beta = 0 never "
                             "accelerates the base)")
    p = params if params is not None else TransporterParams()
    sb = math.copysign(1.0, beta)
    s = _SIDES[side]  # sign of dF: theta = -dF (cosh - 1)/(a1 g), so dF > 0 tips backward
    lin_law = derive_law(p, beta, "linear")
    f_star = float(p.a1 * p.gravity * (beta if model == "linear" else math.tan(beta)))
    evals = 0

    def run(thrust: float, tol: float = rtol) -> Any:
        nonlocal evals
        evals += 1
        r = simulate_open_loop(p, thrust=thrust, beta=beta, model=model, t_end=120.0, rtol=tol, atol=atol)  # type: ignore[arg-type]
        if r.tip is None:
            raise ParameterError(f"F_T = {thrust!r} N did not tip within 120 s: target too far")
        return r.tip

    def g(u: float) -> float:
        return run(f_star + s * 10.0**u).x * sb - target_distance

    # far beyond reach: the law's distance at the smallest resolvable |dF| (the search would spend
    # seconds of simulations finding that out)
    reach = float(lin_law.predict(s * 1e-14).x_tip) * sb
    if target_distance > 2.0 * reach:
        raise ParameterError(f"target {target_distance} m is beyond what double precision in F_T can resolve "
                             f"(|dF| < 1e-14 N): the sensitivity law reaches about {reach:.0f} m at |dF| = 1e-14 N")
    # initial guess from the linear law: distance ~ g|beta| t^2/2 + swing
    swing = lin_law.swing[side] * sb
    t_guess = math.sqrt(max(2 * (target_distance - swing) / (p.gravity * abs(beta)), 1e-6))
    u0 = math.log10(max(min(lin_law.c["backward"] * math.exp(-lin_law.lam * t_guess), 1e3), 1e-13))
    lo, hi = u0 - 0.5, u0 + 0.5
    g_lo, g_hi = g(lo), g(hi)
    for _ in range(30):
        if g_lo > 0 > g_hi:
            break
        if g_lo <= 0:
            lo -= 1.0
            if lo < -14:
                raise ParameterError(f"target {target_distance} m is beyond what double precision in F_T "
                                     "can resolve (|dF| < 1e-14 N)")
            g_lo = g(lo)
        if g_hi >= 0:
            hi += 1.0
            if hi > 4:
                raise ParameterError(f"target {target_distance} m is too short for a {side} tip at "
                                     f"beta = {beta} rad: even |dF| = 1e4 N travels further")
            g_hi = g(hi)
    u = float(brentq(g, lo, hi, xtol=1e-15, rtol=4 * np.finfo(float).eps, maxiter=200))
    dF = s * 10.0**u
    thrust = f_star + dF
    tip = run(thrust)
    h = abs(dF) * 1e-4
    slope = (run(thrust + h).x - run(thrust - h).x) / (2 * h)
    fine = run(thrust, rtol * 1e-2)
    integ = abs(fine.x - tip.x) / abs(slope)
    ulp = float(np.spacing(abs(thrust)))
    step = abs(dF) * math.log(10) * 1e-15
    thrust_prec = max(ulp, integ, step)
    law_u = brentq(lambda uu: float(lin_law.predict(s * 10.0**uu).x_tip) * sb - target_distance, lo - 2, hi + 2,
                   xtol=1e-15)
    law_thrust = lin_law.equilibrium_thrust + s * 10.0**law_u
    if model == "nonlinear":
        nl = derive_law(p, beta, "nonlinear")
        d = "backward" if s > 0 else "forward"
        t_nl = math.sqrt(max(2 * (target_distance * sb - nl.swing[d]) * sb / (nl.accel * sb), 0.0))
        law_thrust = nl.equilibrium_thrust + s * nl.c[d] * math.exp(-nl.lam * t_nl)
    return ThrustTuning(
        thrust=float(thrust), tip_x=tip.x, tip_time=tip.time, equilibrium_thrust=f_star, dF=float(dF),
        direction=tip.direction, target_distance=float(target_distance), beta=float(beta), model=model,
        precision={"thrust_N": thrust_prec, "thrust_ulp_N": ulp, "integrator_thrust_N": integ,
                   "dx_dF_m_per_N": float(slope), "tip_x_m": abs(slope) * thrust_prec},
        law_thrust=float(law_thrust), evaluations=evals,
        meta={"rtol": rtol, "atol": atol, "side": side},
    )
