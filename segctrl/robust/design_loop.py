r"""A design's loop over an uncertain parameter box: the loop that will be built, sampled.

:func:`design_loop` closes the design's own controller (its linear law, on its sensors and
estimator when it has them, at its dt, with its declared delay ``[analysis] delay``) around the
transporter's uncertain upright model (:func:`segctrl.robust.transporter.upright_plant`, the box's
parameters uncertain and the others at the design's values), sampled by ZOH:

* the LFT -- the exponential's truncated series (:func:`segctrl.robust.sampled.zoh_series`), the
  sensors linearized as functions of the same parameters, assembled by the one output-feedback
  loop builder (:func:`segctrl.estimation.analysis.closed_loop_blocks`, in the LFT algebra);
  the series' remainder bounded and carried as :attr:`UncertainSystem.remainder`, which the
  certificates absorb (with the reduced LFT's own rounding, measured: :func:`_with_rounding`);
* the exact loop -- at any parameter point the same builder on numpy arrays, with scipy's exact
  ZOH: what ``sample``, the searches and the Monte Carlo evaluate.

The plant states the controller does not read and nothing needs (``x``, or ``x`` and
``x_dot``: :func:`segctrl.controllers.common.unread_states`) are left out: their poles sit at
z = 1 whatever the parameters (the uncontrolled position), as in ``segctrl design``'s regulated loop.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from types import SimpleNamespace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from segctrl.analysis.settings import analysis_settings
from segctrl.controllers.common import driven_inputs, unread_states
from segctrl.controllers.registry import controller_from_design
from segctrl.errors import ParameterError
from segctrl.estimation.analysis import closed_loop_blocks, output_feedback_loop, output_feedback_matrix
from segctrl.estimation.settings import loop_from_design
from segctrl.linearization import design_linear_model, upright_closed_form
from segctrl.params import TransporterParams
from segctrl.robust import uncertain
from segctrl.robust.sampled import lft_norm_bound, zoh_series
from segctrl.robust.system import UncertainSystem
from segctrl.robust.transporter import upright_plant
from segctrl.robust.uncertain import LFT
from segctrl.validation import Interval

__all__ = ["DEFAULT_MAX_SCALE", "DesignLoop", "design_loop"]

#: The largest box scaling the sampled loop's remainder is bounded for (and so the largest
#: stability margin a certificate can claim): twice the box.
DEFAULT_MAX_SCALE = 2.0

_SCALE = Interval(1.0, 100.0, unit="")


@dataclass(frozen=True)
class DesignLoop:
    """A design's closed loop over the box, sampled (module docstring).

    Attributes
    ----------
    closed : UncertainSystem
        The closed loop's state matrix (discrete, ``dt``), for :func:`~segctrl.robust.robstab`.
    input_loops : dict of str -> UncertainSystem
        Per driven plant input ("F_T", "beta"): the SISO loop broken there (the estimator's own
        copy of the input left connected), for :func:`~segctrl.robust.wcdiskmargin`.
    dt : float
        Sample time (s).
    delay_s : float
        The analysed delay at the plant input (s).
    estimator : str or None
        The estimator of a loop on sensors; None for state feedback.
    order : int
        The exponential series' order.
    notes : list of str
        What was assumed.
    full : callable or None
        Parameter values -> the whole closed loop's state matrix (exact, sampled) in its own
        coordinates: the plant's [x, x_dot, theta, theta_dot] first, nothing left out (for time
        responses at a parameter point, e.g. the worst rider's).
    """

    closed: UncertainSystem
    input_loops: dict[str, UncertainSystem]
    dt: float
    delay_s: float
    estimator: str | None
    order: int
    notes: list[str] = field(default_factory=list)
    full: Any = field(default=None, repr=False, compare=False)

    def tilt_response(self, values: Mapping[str, float] | None = None, tilt: float = 0.1,
                      t_end: float = 5.0) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(t, theta)``: the linear sampled loop's pitch (rad) after an initial tilt (rad), at ``values``.

        Parameters
        ----------
        values : mapping of str -> float, optional
            The box's parameters (own units); missing: the design's.
        tilt : float
            Initial pitch theta (rad).
        t_end : float
            Duration (s).
        """
        a = np.asarray(self.full(dict(values or {})), dtype=float)
        x = np.zeros(a.shape[0])
        x[2] = tilt
        steps = round(t_end / self.dt)
        out = np.empty(steps + 1)
        for k in range(steps + 1):
            out[k] = x[2]
            x = a @ x
        t: NDArray[np.float64] = np.arange(steps + 1, dtype=float) * self.dt
        return t, out


def _sensor_maps(sensors: Any, gravity: float, theta_star: float) -> tuple[NDArray[np.float64], ...]:
    """``(S, C0)`` with the sensors' ``C = S A + C0``, ``D = S B`` (checked on a random model)."""
    zero = SimpleNamespace(A=np.zeros((4, 4)), B=np.zeros((4, 2)))
    c0, d0, _ = sensors.linear_output(zero, gravity, theta_star=theta_star)
    one = SimpleNamespace(A=np.eye(4), B=np.zeros((4, 2)))
    s = sensors.linear_output(one, gravity, theta_star=theta_star)[0] - c0
    rng = np.random.default_rng(0)
    probe = SimpleNamespace(A=rng.normal(size=(4, 4)), B=rng.normal(size=(4, 2)))
    c, d, _ = sensors.linear_output(probe, gravity, theta_star=theta_star)
    if not (np.allclose(c, s @ probe.A + c0, atol=1e-12) and np.allclose(d, s @ probe.B + d0, atol=1e-12)):
        raise ParameterError("the robust analysis needs sensors linear in the plant's (A, B); these are not")
    return s, c0, d0


def _check_box(box: Mapping[str, Any]) -> None:
    if not box:
        raise ParameterError("uncertain box: empty: allowed: at least one [transporter] parameter with (low, high)")
    if "gravity" in box:
        raise ParameterError("uncertain parameter 'gravity': allowed: the rider and vehicle parameters (the "
                             "sensors' model takes g as known)")


def _valid_scale(plant: UncertainSystem, limit: float) -> float:
    """The largest box scaling up to ``limit`` whose every parameter stays in its allowed range."""
    constraints = TransporterParams.constraints()

    def ok(k: float) -> bool:
        return all(constraints[name].contains_range(*par.interval(k)) for name, par in plant.parameters.items())

    if ok(limit):
        return limit
    lo, hi = 0.0, limit
    for _ in range(50):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return lo


def design_loop(design: Any, box: Mapping[str, tuple[float, float]], *,
                max_scale: float = DEFAULT_MAX_SCALE) -> DesignLoop:
    """The design's sampled closed loop over the box (module docstring).

    Parameters
    ----------
    design : Design
        A parsed design (:func:`segctrl.design.load_design`) with a linear controller.
    box : mapping of str -> (low, high)
        The uncertain ``[transporter]`` parameters and their ranges (own units); the nominal is
        the design's value.
    max_scale : float
        The largest box scaling a certificate may claim (the remainder is bounded up to it;
        capped below where a parameter's map reaches infinity).

    Returns
    -------
    DesignLoop

    Raises
    ------
    ParameterError
        For a controller without a linear law (the MPCs: use the Monte Carlo), a design with its
        own plant model, a delay that is not a whole number of samples, or a bad box.
    """
    _check_box(box)
    max_scale = _SCALE.check("robust max_scale", max_scale)
    ctrl = controller_from_design(design)
    if ctrl.linear_form() is None:
        raise ParameterError(f"{design.source}: controller '{ctrl.name}' has no linear law to analyse over the box "
                             "(an MPC: its constraints make it nonlinear); allowed: a linear controller; for this "
                             "design run the sampled robustness instead: segctrl montecarlo")
    params = design.params
    nominal_model = design_linear_model(design)
    closed_form = upright_closed_form(params)
    if not (np.allclose(nominal_model.A, closed_form.A) and np.allclose(nominal_model.B, closed_form.B)):
        raise ParameterError(f"{design.source}: a design with its own plant model: allowed: the transporter's "
                             "parametric model ([transporter]), whose parameters the box varies")
    plant = upright_plant(box, params)
    notes: list[str] = []
    on_sensors = False
    loop: Any = ctrl
    if design.section("estimator") is not None:
        loop = loop_from_design(design)
        on_sensors = loop.sensors() is not None and loop.linear_form() is not None
    form = loop.local_linear_form() if on_sensors else ctrl.linear_form()
    dt = float(form.dt)
    delay = float(analysis_settings(design).delay)
    d = round(delay / dt)
    if abs(delay - d * dt) > 1e-9 * dt:
        raise ParameterError(f"{design.source}: [analysis] delay = {delay:g} s: allowed: a whole number of samples "
                             f"of dt = {dt:g} s for the robust analysis (the sampled plant's series)")
    # the largest box the remainder covers: below every parameter's pole of its Moebius map, and
    # inside the physical ranges (TransporterParams' constraints) where the exact loop is defined
    cap = min((0.98 * par.max_scale for par in plant.parameters.values()), default=math.inf)
    scale = min(max_scale, cap, _valid_scale(plant, min(max_scale, cap)))
    if scale < max_scale:
        notes.append(f"the box can be scaled up to {scale:.3g}x only (beyond, a parameter leaves its physical "
                     "range or its range's map reaches a pole): no margin above that is claimed")
    n = plant.n
    a_l, b_l = plant.lft[:n, :n], plant.lft[:n, n:]
    channels = sum(r for _, r in plant.blocks)
    certify = channels <= MAX_PLANT_CHANNELS
    if not certify:
        notes.append(f"the uncertain model has {channels} channels (more than {MAX_PLANT_CHANNELS}: its sampled "
                     "series would have several times that): no guarantee is computed, the searches and samples run "
                     "on the exact loop; one parameter at a time (--params) is within reach")
        a_l, b_l = LFT.constant(a_l.d), LFT.constant(b_l.d)
    sp = zoh_series(a_l, b_l, dt, scale)
    while sp is None and scale > 1.0:
        # no finite norm bound that far (the parameters' maps near a pole): a smaller largest box
        scale = max(1.0, 0.9 * scale)
        sp = zoh_series(a_l, b_l, dt, scale)
        if sp is not None:
            notes.append(f"the sampled model's norm is bounded up to {scale:.3g}x the box only: no margin above "
                         "that is claimed")
    if sp is None:
        raise ParameterError(f"{design.source}: the uncertain model has no bounded norm over the box scaled by "
                             f"{scale:.3g}: allowed: a smaller box")
    if d == 0:
        phi_s, bs, q = sp.phi, sp.gamma, 0
    else:
        phi_s = uncertain.hstack([sp.phi, np.zeros((4, 2 * (d - 1))), sp.gamma])
        bs, q = LFT.constant(np.zeros((4, 2))), d
    estimator = None
    if on_sensors:
        theta_star = float(form.meta.get("sensor_theta_star", -float(loop.estimator.beta)))
        smap, c0, d0 = _sensor_maps(loop.sensors(), params.gravity, theta_star)
        c_l: Any = smap @ a_l + c0
        d_l: Any = smap @ b_l + d0
        estimator = str(loop.estimator.name)
        notes.append(f"the loop on the sensors through the {estimator} estimator (its gains for the nominal plant)")
    else:
        c_l, d_l = np.eye(4), np.zeros((4, 2))
    drop = [] if on_sensors else unread_states(form)
    keep = np.arange(len(drop), closed_loop_size(form, q, d))

    def exact_model(values: Mapping[str, float]) -> Any:
        return upright_closed_form(replace(params, **dict(values)))

    def exact_sensors(model: Any) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        if on_sensors:
            c, dd, _ = loop.sensors().linear_output(model, params.gravity, theta_star=theta_star)
            return c, dd
        return np.eye(4), np.zeros((4, 2))

    a_cl, _, u_map = closed_loop_blocks(phi_s, bs, q, d, c_l, d_l, form, np.eye(2), stack=uncertain)
    a_cl = a_cl[keep][:, keep]
    # modes fixed at z = 1 for every parameter point (e.g. a position nothing regulates, seen
    # through an estimator): left out, as the unread states
    w = _fixed_mode_basis(a_cl)
    if w.shape[1] < len(keep):
        notes.append(f"{len(keep) - w.shape[1]} mode(s) fixed at z = 1 or z = 0 for every parameter point (a "
                     "position nothing regulates; held inputs) left out of the loop")
    a_cl = w.T @ a_cl @ w
    # the series' remainder in the closed loop: E_Phi on the plant rows, E_Gamma times the command
    # (each input's column times its row of the command map, bounded over the box); with a delay
    # the held input is a state: E_Gamma acts on it directly
    if d == 0:
        ea = sp.eps_phi + sum(eg * lft_norm_bound((u_map[j:j + 1, keep] @ w).reduced(), scale)
                              for j, eg in enumerate(sp.eps_gamma) if eg > 0)
    else:
        ea = sp.eps_phi + float(np.linalg.norm(sp.eps_gamma))

    def full_closed(values: Mapping[str, float]) -> NDArray[np.float64]:
        model = exact_model(values)
        c, dd = exact_sensors(model)
        return np.asarray(output_feedback_matrix(model, c, dd, form, delay), dtype=float)

    def exact_closed(values: Mapping[str, float]) -> tuple[NDArray[np.float64], ...]:
        a = w.T @ full_closed(values)[np.ix_(keep, keep)] @ w
        return a, np.zeros((a.shape[0], 0)), np.zeros((0, a.shape[0])), np.zeros((0, 0))

    closed = UncertainSystem.from_lft(a_cl, w.shape[1], 0, 0, dt, plant.parameters, exact=exact_closed,
                                      remainder=(ea, 0.0), certified_scale=scale)
    points = _check_points(closed, scale)
    closed = _with_rounding(closed, points, certify)
    loops: dict[str, UncertainSystem] = {}
    names = driven_inputs(ctrl.linear_form())
    for name in names:
        i = ("F_T", "beta").index(name)
        p = np.eye(2)
        p[i, i] = 0.0
        a_b, bin_b, u_b = closed_loop_blocks(phi_s, bs, q, d, c_l, d_l, form, p, stack=uncertain)
        e = np.zeros((2, 1))
        e[i, 0] = 1.0
        c_b = -(e.T @ u_b[:, keep])
        wb = _fixed_mode_basis(a_b[keep][:, keep], c_b)
        sys_lft = uncertain.vstack([uncertain.hstack([wb.T @ a_b[keep][:, keep] @ wb, wb.T @ (bin_b[keep] @ e)]),
                                    uncertain.hstack([c_b @ wb, np.zeros((1, 1))])])
        eb = sp.eps_gamma[i] if d == 0 else 0.0

        def exact_loop(values: Mapping[str, float], i: int = i,
                       wb: NDArray[np.float64] = wb) -> tuple[NDArray[np.float64], ...]:
            model = exact_model(values)
            c, dd = exact_sensors(model)
            sys = output_feedback_loop(model, c, dd, form, i, delay)
            return (wb.T @ np.asarray(sys.A)[np.ix_(keep, keep)] @ wb, wb.T @ np.asarray(sys.B)[keep],
                    np.asarray(sys.C)[:, keep] @ wb, np.asarray(sys.D))

        loops[name] = _with_rounding(UncertainSystem.from_lft(sys_lft, wb.shape[1], 1, 1, dt, plant.parameters,
                                                              exact=exact_loop, remainder=(ea, eb),
                                                              certified_scale=scale), points, certify)
    if drop:
        notes.append(f"the loop without {' and '.join(drop)} (not read by the controller: a pole at z = 1 for any "
                     "parameters)")
    return DesignLoop(closed, loops, dt, delay, estimator, sp.order, notes, full=full_closed)


#: The most channels the uncertain continuous model may have for the sampled series to be built
#: (each copy of the series repeats them; beyond, the LMIs are out of reach on a workstation).
MAX_PLANT_CHANNELS = 6

#: Safety factor on the measured difference between the reduced LFT and the exact loop.
ROUNDING_SAFETY = 10.0


def _check_points(sys: UncertainSystem, scale: float) -> list[NDArray[np.float64]]:
    """Normalized points of the box scaled by ``scale``: the nominal, vertices (up to 3 parameters' worth),
    axis ends and a few seeded random points."""
    k = len(sys.names)
    pts = [np.zeros(k)]
    if k <= 3:
        grid = np.array(np.meshgrid(*[[-scale, scale]] * k)).reshape(k, -1).T
        pts += list(grid)
    for i in range(k):
        for sgn in (-1.0, 1.0):
            e = np.zeros(k)
            e[i] = sgn * scale
            pts.append(e)
    rng = np.random.default_rng(0)
    pts += list(rng.uniform(-scale, scale, size=(8, k)))
    return pts


def _with_rounding(sys: UncertainSystem, points: list[NDArray[np.float64]], certify: bool = True) -> UncertainSystem:
    """The system with its remainder raised by the realization's own error, measured.

    The LFT is reduced to a rank tolerance (1e-10 relative,
    :meth:`~segctrl.robust.uncertain.LFT.reduced`) and evaluated in floating point, so it differs
    from the series it stands for by up to about 1e-10 of its size: the largest difference from
    the exact loop at ``points`` (which also holds the series' own, smaller, remainder there), times
    :data:`ROUNDING_SAFETY`, is added to the remainder. This term is measured, not proved: the one
    estimated step of the guarantee. It is also kept entry by entry (the largest difference of
    each entry, times the same factor: :attr:`UncertainSystem.remainder_split`, beside the series'
    proved bound). ``certify`` False (no LFT of the parameters): the remainder is
    infinite, no guarantee is claimed.
    """
    if not certify:
        return UncertainSystem.from_lft(sys.lft, sys.n, sys.nu, sys.ny, sys.dt, sys.parameters, exact=sys.exact,
                                        remainder=(math.inf, math.inf), certified_scale=sys.certified_scale)
    n, nu = sys.n, sys.nu
    ra = rb = 0.0
    entries = np.zeros((n, n))
    for delta in points:
        exact = sys.matrices_at_deltas(delta)
        m = sys.lft.evaluate(dict(zip(sys.names, delta.tolist(), strict=True)))
        ra = max(ra, float(np.linalg.norm(m[:n, :n] - exact[0], 2)))
        entries = np.maximum(entries, np.abs(m[:n, :n] - exact[0]))
        if nu:
            rb = max(rb, float(np.linalg.norm(m[:n, n:] - exact[1], 2)))
    ea, eb = sys.remainder
    out = UncertainSystem.from_lft(sys.lft, n, nu, sys.ny, sys.dt, sys.parameters, exact=sys.exact,
                                   remainder=(ea + ROUNDING_SAFETY * ra, eb + ROUNDING_SAFETY * rb),
                                   certified_scale=sys.certified_scale)
    # the same, entry by entry (|E| <= entries elementwise implies ||E|| <= || |entries| ||, not the
    # reverse): where the rounding sits in one large row the partition's proof keeps it there
    out.remainder_split = (float(ea), ROUNDING_SAFETY * entries)
    return out


def _fixed_mode_basis(a: LFT, c: LFT | None = None, tol: float = 1e-12) -> NDArray[np.float64]:
    """An orthonormal basis W of the complement of the modes fixed at z = 1 or z = 0 for every parameter point.

    v with :math:`A_0 v = \\lambda v` (:math:`\\lambda` 1 or 0) and :math:`R_x v = 0` (no parameter
    channel sees it; and :math:`C v = 0`, no output, for a loop with an output) satisfies
    :math:`A(\\Delta)v = \\lambda v` for every :math:`\\Delta`: the span V of all such v is invariant, so
    with :math:`T = [V\\ W]` orthogonal the loop is block triangular and :math:`W^T A W`
    (:math:`W^T B`, :math:`C W`) carries every other pole (and the same transfer function). The
    modes at 1 are a position nothing regulates; those at 0 the held inputs and copies a loop
    reads one sample late (they only make the eigenvectors ill-conditioned). Repeated on what is
    left until nothing more goes (a chain of such modes: a Jordan block, whose eigenvector goes
    first). Identity when there is none.
    """
    total = np.eye(a.shape[0])
    while True:
        w = _fixed_mode_step(a, c, tol)
        if w.shape[1] == a.shape[0]:
            return total
        total = total @ w
        a = w.T @ a @ w
        c = None if c is None else c @ w


def _fixed_mode_step(a: LFT, c: LFT | None, tol: float) -> NDArray[np.float64]:
    """One step of :func:`_fixed_mode_basis`: the complement of the fixed modes' eigenvectors."""
    n = a.shape[0]
    nulls = []
    for lam in (1.0, 0.0):
        rows = [a.d - lam * np.eye(n), a.b]
        if c is not None:
            rows += [c.d, c.b]
        stack = np.vstack(rows)
        _, sv, vt = np.linalg.svd(stack)
        scale = max(1.0, float(sv[0]) if sv.size else 1.0)
        rank = int(np.sum(sv > tol * scale))
        nulls.append(vt[rank:].T)
    null = np.hstack(nulls)
    if null.shape[1] == 0:
        return np.eye(n)
    u, sv, _ = np.linalg.svd(null, full_matrices=True)
    r = int(np.sum(sv > 1e-9))
    return _aligned(np.asarray(u[:, r:], dtype=float))


def _aligned(w: NDArray[np.float64]) -> NDArray[np.float64]:
    """The same subspace's orthonormal basis, as close to the coordinate axes as it allows.

    Pivoted QR of its projector: an axis inside the subspace comes back as itself (the states
    keep their meaning, e.g. theta stays the third), in the axes' order.
    """
    from scipy.linalg import qr

    k = w.shape[1]
    q, r, piv = qr(w @ w.T, pivoting=True)
    q = q[:, :k] * np.sign(np.where(np.diag(r)[:k] == 0, 1.0, np.diag(r)[:k]))[None, :]
    return np.asarray(q[:, np.argsort(piv[:k])], dtype=float)


def closed_loop_size(form: Any, q: int, d: int) -> int:
    """States of :func:`~segctrl.estimation.analysis.closed_loop_blocks`' loop: 4 + 2 max(q, d + 1) + nz."""
    return 4 + 2 * max(q, d + 1) + form.n_states
