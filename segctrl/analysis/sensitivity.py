r"""The open-loop thrust-sensitivity law: time and distance before tipping vs dF.

The report's open loop (section 4.1) holds F_T and beta constant from rest. On the
linearized model (eqs. 3-4, :math:`a_1 = M + I_{O,w}/R^2 + M_u`, :math:`b = M_u L_G`,
:math:`c = M_uL_G^2 + I_{G,u}`, :math:`\Delta = a_1c - b^2`, :math:`E = bg`) the pitch
obeys :math:`\ddot\theta = \lambda^2(\theta + \beta) - (b/\Delta)F_T` with
:math:`\lambda^2 = a_1E/\Delta`, so the thrust that keeps :math:`\theta \equiv 0` is
:math:`F^* = a_1 g\beta` and, with :math:`dF = F_T - F^*`, exactly

.. math::

    \theta(t) = -\frac{dF}{a_1 g}\,(\cosh\lambda t - 1), \qquad
    x(t) = \Big(g\beta + \frac{dF}{a_1}\Big)\frac{t^2}{2}
           + \frac{b^2\,dF}{a_1\Delta\lambda^2}(\cosh\lambda t - 1).

The rider tips (:math:`|\theta| = \pi/2`) at

.. math::

    t_{tip} = \frac{1}{\lambda}\operatorname{arccosh}\Big(1 + \frac{\pi a_1 g}{2|dF|}\Big)
            \approx \frac{1}{\lambda}\ln\frac{c}{|dF|},\quad c = \pi a_1 g,
    \qquad
    x_{tip} = \Big(g\beta + \frac{dF}{a_1}\Big)\frac{t_{tip}^2}{2}
              + \operatorname{sign}(dF)\,\frac{\pi}{2}\frac{b}{a_1},

backward (theta = -pi/2) for dF > 0, forward for dF < 0. The distance is the double
integrator's :math:`g\beta t^2/2` (the base accelerating under the equilibrium lean)
plus the fixed swing :math:`\pm(\pi/2)\,b/a_1` of the fall itself. Each factor 10 in
|dF| buys only :math:`\ln 10/\lambda` = 0.658 s (defaults), and
:math:`dx_{tip}/dF \approx -g\beta\,t_{tip}/(\lambda\,dF)`: about -1.5 km/N near
10 m, which is why the report tuned F_T to five decimals.

On the nonlinear plant (``model="nonlinear"``) the same asymptotic law holds with
:math:`F^* = a_1 g\tan\beta`, :math:`\lambda` from the linearization at that
accelerating equilibrium, :math:`g\tan\beta` for the acceleration, and constants
:math:`c_\pm`, :math:`\Delta x_\pm` (one per tip direction) that encode the nonlinear
escape from the saddle; they do not depend on dF once the trajectory hugs the
unstable manifold and are computed here from one reference run per direction at
``|dF| = 1e-5`` N (stated in the result).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from segctrl.errors import ParameterError
from segctrl.linearization import linearize
from segctrl.params import TransporterParams
from segctrl.simulate.openloop import simulate_open_loop

__all__ = ["SensitivityLaw", "SensitivityPrediction", "derive_law", "sensitivity_check", "sensitivity_law"]

#: |dF| (N) of the reference runs that fix the nonlinear law's constants.
NONLINEAR_REFERENCE_DF = 1e-5


@dataclass(frozen=True)
class SensitivityLaw:
    """Constants of the law for one (params, beta, model); see the module docstring.

    Attributes
    ----------
    model : str
        "linear" (exact closed form) or "nonlinear" (asymptotic, reference-run constants).
    beta : float
        Lean (rad).
    equilibrium_thrust : float
        F* (N).
    lam : float
        Saddle eigenvalue lambda (1/s).
    c : dict
        ``{"backward": c_plus, "forward": c_minus}`` (N) of ``t ~ ln(c/|dF|)/lambda``.
    accel : float
        Equilibrium base acceleration (m/s^2): g beta (linear) or g tan beta.
    swing : dict
        Tip-distance offsets (m) per direction: +-(pi/2) b/a1 (linear).
    """

    model: str
    beta: float
    equilibrium_thrust: float
    lam: float
    c: dict[str, float]
    accel: float
    swing: dict[str, float]
    params: TransporterParams
    notes: str = ""
    meta: dict[str, Any] = field(default_factory=dict)

    def predict(self, dF: ArrayLike) -> SensitivityPrediction:
        """Predicted tip time (s) and base position (m) for thrust errors dF (N)."""
        d = np.asarray(dF, dtype=float)
        if np.any(d == 0) or not np.all(np.isfinite(d)):
            raise ParameterError("dF must be finite and non-zero (at dF = 0 the rider never tips)")
        p = self.params
        back = d > 0
        c = np.where(back, self.c["backward"], self.c["forward"])
        t_approx = np.log(c / np.abs(d)) / self.lam
        if self.model == "linear":
            t = np.arccosh(1 + 0.5 * math.pi * p.a1 * p.gravity / np.abs(d)) / self.lam
            x = (self.accel + d / p.a1) * t**2 / 2 + np.where(back, self.swing["backward"], self.swing["forward"])
        else:
            t = t_approx
            x = self.accel * t**2 / 2 + np.where(back, self.swing["backward"], self.swing["forward"])
        slope = -self.accel * t / (self.lam * d)
        return SensitivityPrediction(dF=d, t_tip=t, x_tip=x, t_tip_approx=t_approx,
                                     direction=np.where(back, "backward", "forward"), dx_dF=slope, law=self)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready constants."""
        return {"model": self.model, "beta": self.beta, "equilibrium_thrust": self.equilibrium_thrust,
                "lambda": self.lam, "c": dict(self.c), "accel": self.accel, "swing": dict(self.swing),
                "seconds_per_decade": math.log(10) / self.lam, "notes": self.notes, **self.meta}

    def to_text(self) -> str:
        """The law with its numbers."""
        return "\n".join([
            f"Open-loop sensitivity law ({self.model} model, beta = {self.beta:g} rad):",
            f"  F* = {self.equilibrium_thrust:.10g} N, lambda = {self.lam:.6g} 1/s "
            f"({math.log(10) / self.lam:.4g} s per decade of |dF|)",
            f"  t_tip ~ ln(c/|dF|)/lambda, c = {self.c['backward']:.6g} N (dF > 0, backward), "
            f"{self.c['forward']:.6g} N (dF < 0, forward)",
            f"  x_tip ~ {self.accel:.6g} t_tip^2/2 + {self.swing['backward']:+.5g} m (backward) / "
            f"{self.swing['forward']:+.5g} m (forward)",
            *([f"  {self.notes}"] if self.notes else []),
        ])

    __str__ = to_text


@dataclass(frozen=True)
class SensitivityPrediction:
    """Predicted tip time and distance for thrust errors dF (arrays, or 0-d for a scalar).

    Iterates as ``(t_tip, x_tip)``: ``t, x = sensitivity_law(p, 0.1, 1e-3)``.
    """

    dF: NDArray[np.float64]
    t_tip: Any
    x_tip: Any
    t_tip_approx: Any
    direction: Any
    dx_dF: Any
    law: SensitivityLaw

    def __iter__(self) -> Any:
        yield self._scalar(self.t_tip)
        yield self._scalar(self.x_tip)

    @staticmethod
    def _scalar(v: Any) -> Any:
        return float(v) if np.ndim(v) == 0 else v

    def to_text(self) -> str:
        """One line per dF: predicted tip time, distance and direction."""
        rows = [f"Predicted tips ({self.law.model} model, beta = {self.law.beta:g} rad, F* = "
                f"{self.law.equilibrium_thrust:.10g} N):"]
        for d, t, x, direction, k in zip(np.atleast_1d(self.dF), np.atleast_1d(self.t_tip), np.atleast_1d(self.x_tip),
                                         np.atleast_1d(self.direction), np.atleast_1d(self.dx_dF), strict=True):
            rows.append(f"  dF {d:+.3e} N: tips {direction} at t = {t:.6f} s, x = {x:.6f} m (dx/dF {k:.4g} m/N)")
        return "\n".join(rows)

    __str__ = to_text

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        return {"dF": np.atleast_1d(self.dF).tolist(), "t_tip": np.atleast_1d(self.t_tip).tolist(),
                "x_tip": np.atleast_1d(self.x_tip).tolist(), "t_tip_approx": np.atleast_1d(self.t_tip_approx).tolist(),
                "direction": np.atleast_1d(self.direction).tolist(), "dx_dF": np.atleast_1d(self.dx_dF).tolist(),
                "law": self.law.to_dict()}


def _check_model(model: str) -> None:
    if model not in ("linear", "nonlinear"):
        raise ParameterError(f"model = {model!r}: must be 'linear' or 'nonlinear'")


def derive_law(params: TransporterParams | None = None, beta: float = 0.1, model: str = "linear") -> SensitivityLaw:
    """Constants of the sensitivity law (see the module docstring).

    Parameters
    ----------
    params : TransporterParams, optional
    beta : float
        Constant lean (rad), |beta| < pi/2.
    model : {"linear", "nonlinear"}
    """
    _check_model(model)
    p = params if params is not None else TransporterParams()
    if not (math.isfinite(beta) and abs(beta) < math.pi / 2):
        raise ParameterError(f"beta = {beta!r} rad: must be finite with |beta| < pi/2")
    if model == "linear":
        lam = math.sqrt(p.a1 * p.gravity_torque / p.mass_matrix_det)
        c = math.pi * p.a1 * p.gravity
        swing = 0.5 * math.pi * p.coupling / p.a1
        return SensitivityLaw("linear", float(beta), float(p.a1 * p.gravity * beta), lam,
                              {"backward": c, "forward": c}, float(p.gravity * beta),
                              {"backward": swing, "forward": -swing}, p,
                              notes="exact closed form of the linear model (arccosh); c = pi a1 g, "
                                    "swing = (pi/2) Mu Lg / a1")

    f_star = float(p.a1 * p.gravity * math.tan(beta))
    lin = linearize(p, inputs=[f_star, beta])
    lam = float(np.max(np.linalg.eigvals(lin.A).real))
    accel = float(p.gravity * math.tan(beta))
    c: dict[str, float] = {}
    swing: dict[str, float] = {}
    for sign in (1.0, -1.0):
        d = sign * NONLINEAR_REFERENCE_DF
        r = simulate_open_loop(p, thrust=f_star + d, beta=beta, model="nonlinear", t_end=60.0, atol=1e-20)
        if r.tip is None:  # pragma: no cover - defaults always tip
            raise ParameterError(f"nonlinear reference run at dF = {d:g} N did not tip within 60 s")
        c[r.tip.direction] = abs(d) * math.exp(lam * r.tip.time)
        swing[r.tip.direction] = r.tip.x - accel * r.tip.time**2 / 2
    if set(c) != {"backward", "forward"}:  # pragma: no cover - geometry guarantees both
        raise ParameterError(f"nonlinear reference runs tipped only {sorted(c)}")
    return SensitivityLaw("nonlinear", float(beta), f_star, lam, c, accel, swing, p,
                          notes=f"asymptotic; c and swing per direction from reference runs at |dF| = "
                                f"{NONLINEAR_REFERENCE_DF:g} N; lambda from the linearization at F*",
                          meta={"reference_dF": NONLINEAR_REFERENCE_DF})


def sensitivity_law(params: TransporterParams | None, beta: float, dF: ArrayLike,
                    model: str = "linear") -> SensitivityPrediction:
    """Predicted tip time t_tip (s) and position x_tip (m) for thrust error(s) dF (N).

    ``t, x = sensitivity_law(params, 0.1, 1e-3)``; the result also holds the law's
    constants (``.law``), the ln-approximation and ``dx_tip/dF`` (m/N).
    """
    return derive_law(params, beta, model).predict(dF)


def sensitivity_check(params: TransporterParams | None = None, beta: float = 0.1,
                      dFs: ArrayLike | None = None, model: str = "linear", *, rtol: float = 1e-11,
                      atol: float = 1e-12) -> list[dict[str, Any]]:
    """The law against :func:`~segctrl.simulate.openloop.simulate_open_loop`, one row per dF.

    Default dFs: +-10^-1 ... +-10^-9 N. Each row: dF, law and simulated t_tip / x_tip, their
    differences, and ``dF_equiv`` (N), the thrust error that would explain the time
    difference, ``|dF| (1 - exp(-lambda dt))``: the simulator's effective thrust resolution.
    """
    law = derive_law(params, beta, model)
    p = law.params
    d = np.asarray(dFs if dFs is not None else [s * 10.0**-k for k in range(1, 10) for s in (1, -1)], dtype=float)
    pred = law.predict(d)
    rows = []
    for i, dfi in enumerate(d):
        r = simulate_open_loop(p, thrust=law.equilibrium_thrust + float(dfi), beta=beta, model=model,  # type: ignore[arg-type]
                               t_end=float(pred.t_tip[i]) * 1.5 + 5.0, rtol=rtol, atol=atol)
        t_sim = r.tip.time if r.tip else math.nan
        x_sim = r.tip.x if r.tip else math.nan
        dt = t_sim - float(pred.t_tip[i])
        rows.append({"dF": float(dfi), "t_law": float(pred.t_tip[i]), "t_sim": t_sim, "dt": dt,
                     "x_law": float(pred.x_tip[i]), "x_sim": x_sim, "dx": x_sim - float(pred.x_tip[i]),
                     "direction_law": str(pred.direction[i]),
                     "direction_sim": r.tip.direction if r.tip else None,
                     "dF_equiv": abs(float(dfi)) * -math.expm1(-law.lam * dt) if math.isfinite(dt) else math.nan})
    return rows
