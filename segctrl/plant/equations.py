r"""The ideal plant's accelerations, written once, in plain arithmetic.

:func:`ideal_accel` is the one source of eqs. (1)-(2) (with push and slope, see
:mod:`segctrl.plant.ideal`). It takes the sine and cosine of the rider's angle
:math:`\phi = \theta + \beta` as arguments and uses nothing but ``+ - * /``, so the same
function serves

* numpy arrays (any common broadcast shape): :func:`~segctrl.plant.ideal.ideal_rhs`,
  :class:`~segctrl.plant.ideal.IdealPlant`, :class:`~segctrl.simulate.kernel.IdealBatchRHS`;
* casadi symbols: :meth:`~segctrl.plant.ideal.IdealPlant.casadi_rhs` (the nonlinear MPC);
* numba: the compiled kernels apply ``numba.njit(inline="always")`` to this very function
  (:mod:`segctrl.simulate.kernel_numba`, :mod:`segctrl.simulate.interval_numba`).

This module imports nothing, numba least of all. The order of the operations is the
compiled Monte Carlo kernel's (one reciprocal of the determinant, then products; the
slope enters through its sine and cosine, combined with those of phi by the angle-sum
formulas): changing it changes Monte Carlo results in the last bits.
"""

from __future__ import annotations

from typing import Any

__all__ = ["IDEAL_CONSTANT_NAMES", "ideal_accel"]

#: The per-run constants of :func:`ideal_accel`, in order (see :func:`ideal_accel`).
IDEAL_CONSTANT_NAMES: tuple[str, ...] = ("b", "a1", "c", "bg", "lg", "sa", "ca", "mgsa")


def ideal_accel(sp: Any, cp: Any, theta_dot: Any, thrust: Any, push: Any, b: Any, a1: Any, c: Any,
                bg: Any, lg: Any, sa: Any, ca: Any, mgsa: Any) -> tuple[Any, Any]:
    r"""Accelerations (x_ddot, theta_ddot) of the ideal plant (m/s^2, rad/s^2).

    Solves the 2x2 mass matrix
    :math:`[[a_1, b\cos(\phi+\alpha)], [b\cos(\phi+\alpha), c]]` against the forces
    :math:`f_1 = F_T + F_p\cos\alpha + b\sin(\phi+\alpha)\dot\theta^2 - (M+M_u)g\sin\alpha`,
    :math:`f_2 = b g\sin\phi + F_p L_G\cos\phi`.

    Parameters
    ----------
    sp, cp : float, array or casadi symbol
        sin(phi) and cos(phi) of the rider's angle phi = theta + beta (rad).
    theta_dot : float, array or casadi symbol
        Pitch rate (rad/s).
    thrust : float, array or casadi symbol
        Thrust F_T (N).
    push : float or array
        Horizontal force on the rider's COM (N).
    b : float or array
        Mu Lg (kg m), ``params.coupling``.
    a1 : float or array
        M + Io_w / R^2 + Mu (kg), ``params.a1``.
    c : float or array
        b Lg + Ig_u (kg m^2), ``params.axle_pitch_inertia``.
    bg : float or array
        b g (N m), ``params.gravity_torque``.
    lg : float or array
        Lg (m), ``params.com_height``.
    sa, ca : float or array
        sin and cos of the ground slope alpha (rad).
    mgsa : float or array
        (M + Mu) g sin(alpha) (N), ``params.total_weight * sa``.

    Returns
    -------
    x_ddot, theta_ddot
        Accelerations (m/s^2, rad/s^2).
    """
    s_pa = sp * ca + cp * sa
    m12 = b * (cp * ca - sp * sa)
    f1 = thrust + push * ca + b * s_pa * theta_dot * theta_dot - mgsa
    f2 = bg * sp + push * lg * cp
    inv = 1.0 / (a1 * c - m12 * m12)
    return (c * f1 - m12 * f2) * inv, (a1 * f2 - m12 * f1) * inv
