r"""The estimator protocol, and the linear form every linear estimator reduces to.

An estimator is *designed* from a plant and a sensor set with keyword-only settings (the
controller convention of :mod:`segctrl.controllers.base`: ``Estimator(plant=None, *, sensors=...,
dt=..., ...)``, learned state with a trailing underscore, :meth:`Estimator.get_params`,
:meth:`Estimator.clone`, pickled as class + parameters), then stepped at the controller's sample::

    est.reset()
    x_hat = est.estimate(y)      # y: sensor vector [encoder, gyro, accel_t, accel_n]
    est.advance(u_applied)       # the input [F_T, beta] the actuator applied over the next interval

A *linear* estimator also gives its :class:`EstimatorForm`

.. math::

    \hat x_k = C_e z_k + D_e y_k + d_e, \qquad z_{k+1} = A_e z_k + B_e y_k + G_u u^{sat}_k + b_e,

which :meth:`EstimatorForm.combine` joins with a linear controller's
:class:`~segctrl.controllers.base.DiscreteLinearForm` into one DiscreteLinearForm whose measurement
is the sensor vector (the applied input enters through the anti-windup term), so the loop runs in
the batch kernels.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from segctrl.controllers.base import DiscreteLinearForm, KeywordParams
from segctrl.errors import ControllerError

__all__ = ["Estimator", "EstimatorForm", "LinearEstimator"]


@dataclass(frozen=True)
class EstimatorForm:
    """A linear estimator as a discrete state-space system (see the module docstring).

    Attributes
    ----------
    Ae : ndarray of shape (ne, ne)
    Be : ndarray of shape (ne, 4)
        On the sensor vector.
    Gu : ndarray of shape (ne, 2)
        On the applied input [F_T, beta] (N, rad).
    be : ndarray of shape (ne,)
    Ce : ndarray of shape (4, ne)
    De : ndarray of shape (4, 4)
    de : ndarray of shape (4,)
        Estimate of [x, x_dot, theta, theta_dot] = Ce z + De y + de.
    z0 : ndarray of shape (ne,)
        State after reset.
    dt : float
        Sample time (s).
    """

    Ae: NDArray[np.float64]
    Be: NDArray[np.float64]
    Gu: NDArray[np.float64]
    be: NDArray[np.float64]
    Ce: NDArray[np.float64]
    De: NDArray[np.float64]
    de: NDArray[np.float64]
    z0: NDArray[np.float64]
    dt: float

    def __post_init__(self) -> None:
        ne = int(np.shape(self.Ae)[0])
        for name, shape in (("Ae", (ne, ne)), ("Be", (ne, 4)), ("Gu", (ne, 2)), ("be", (ne,)), ("Ce", (4, ne)),
                            ("De", (4, 4)), ("de", (4,)), ("z0", (ne,))):
            object.__setattr__(self, name, np.asarray(getattr(self, name), dtype=float).reshape(shape))

    @property
    def n_states(self) -> int:
        """Estimator state dimension ne."""
        return self.Ae.shape[0]

    def estimate(self, z: NDArray[np.float64], y: NDArray[np.float64]) -> NDArray[np.float64]:
        """State estimate(s) (..., 4) from estimator state(s) z (..., ne) and sensor vector(s) y (..., 4)."""
        return z @ self.Ce.T + y @ self.De.T + self.de

    def update(self, z: NDArray[np.float64], y: NDArray[np.float64], u: NDArray[np.float64]) -> NDArray[np.float64]:
        """Next estimator state(s) after sensor vector(s) y and applied input(s) u (..., 2)."""
        return z @ self.Ae.T + y @ self.Be.T + u @ self.Gu.T + self.be

    def combine(self, ctrl: DiscreteLinearForm) -> DiscreteLinearForm:
        r"""The controller ``ctrl`` fed by this estimator: one DiscreteLinearForm on w = [y; r].

        With :math:`\hat x = C_e z_e + D_e y + d_e` in place of the controller's measured states,
        u = Cc zc + Dx xh + Dr r + u0 and the estimator driven by u_sat = u + (u_sat - u), the
        state [zc; ze] evolves as a DiscreteLinearForm whose anti-windup term carries the
        estimator's input matrix Gu.
        """
        if abs(float(ctrl.dt) - float(self.dt)) > 1e-12 * float(self.dt):
            raise ControllerError(f"estimator dt = {self.dt} s differs from the controller's dt = {ctrl.dt} s")
        nc, ne = ctrl.n_states, self.n_states
        Dx, Dr = ctrl.Dc[:, :4], ctrl.Dc[:, 4:]
        Bx, Br = ctrl.Bc[:, :4], ctrl.Bc[:, 4:]
        Ce, De, de, Gu = self.Ce, self.De, self.de, self.Gu
        Cc = np.hstack((ctrl.Cc, Dx @ Ce))
        Dc = np.hstack((Dx @ De, Dr))
        u0 = ctrl.u0 + Dx @ de
        Ac = np.block([[ctrl.Ac, Bx @ Ce], [Gu @ ctrl.Cc, self.Ae + Gu @ Dx @ Ce]])
        Bc = np.vstack((np.hstack((Bx @ De, Br)), np.hstack((self.Be + Gu @ Dx @ De, Gu @ Dr))))
        Aw = np.vstack((ctrl.Aw, Gu))
        bz = np.concatenate((ctrl.bz + Bx @ de, self.be + Gu @ u0))
        z0 = np.concatenate((ctrl.z0, self.z0))
        meta = {**ctrl.meta, "measurement": "sensors", "controller_states": nc, "estimator_states": ne}
        return DiscreteLinearForm(Ac.reshape(nc + ne, nc + ne), Bc.reshape(nc + ne, 5), Cc.reshape(2, nc + ne), Dc,
                                  u0, ctrl.dt, Aw.reshape(nc + ne, 2), z0, meta, bz)


class Estimator(KeywordParams, ABC):
    """Base class of every estimator: design in ``__init__``, ``reset``, ``estimate``, ``advance``.

    The controllers' parameter convention (:class:`~segctrl.controllers.base.KeywordParams`):
    keyword-only settings stored under their names, ``get_params``, ``clone``, pickling as class
    and parameters.

    Attributes
    ----------
    name : str
        Short identifier used in designs, CLI and tables ("kalman", "complementary", ...).
    dt : float
        Sample time (s).
    beta : float
        Nominal rider lean (rad) the estimator is designed at (the equilibrium pitch is -beta).

    Every optional hook has its default here (:meth:`linear_form`, :meth:`estimated_states`,
    :meth:`unestimated_reason`, :attr:`SETTINGS`, :attr:`CONSTRAINTS`), so callers call it and never probe for it.
    """

    name: str = "estimator"
    dt: float = 0.01
    beta: float = 0.0
    #: The transporter it was designed for (:class:`~segctrl.params.TransporterParams`: its wheel radius
    #: turns the encoder's counts into travel); None for an estimator that names none.
    params_: Any = None
    #: The keyword settings of a design file's ``[estimator]`` table: ``{key: (kind, description)}``.
    SETTINGS: ClassVar[dict[str, tuple[str, str]]] = {}
    #: The allowed range or choices of each scalar setting (:mod:`segctrl.validation`), declared
    #: once beside :attr:`SETTINGS`: the constructor checks by it and the studio's form shows it.
    CONSTRAINTS: ClassVar[dict[str, Any]] = {}

    @abstractmethod
    def reset(self) -> None:
        """Forget the previous run: the estimate starts at the upright rest."""

    @abstractmethod
    def estimate(self, y: NDArray[np.float64]) -> NDArray[np.float64]:
        """Estimate [x, x_dot, theta, theta_dot] (m, m/s, rad, rad/s) from the sensor vector y (4,)."""

    @abstractmethod
    def advance(self, u: NDArray[np.float64]) -> None:
        """Time update with the input u = [F_T, beta] (N, rad) applied until the next sample."""

    def linear_form(self) -> EstimatorForm | None:
        """The estimator's linear form; None for a nonlinear estimator (runs stepped)."""
        return None

    def estimated_states(self) -> tuple[bool, bool, bool, bool]:
        """Which of [x, x_dot, theta, theta_dot] the estimate carries (all, unless a sensor for them is missing)."""
        return (True, True, True, True)

    def unestimated_reason(self) -> str:
        """Why the states :meth:`estimated_states` leaves out are not estimated (for the refusal)."""
        return "from the fitted sensors"

    def summary(self) -> dict[str, Any]:
        """JSON-ready description."""
        return {"estimator": self.name, "dt": self.dt}


class LinearEstimator(Estimator):
    """An estimator defined by its :class:`EstimatorForm` (``self.form_``, built in ``__init__``)."""

    form_: EstimatorForm

    def reset(self) -> None:
        self._z = self.form_.z0.copy()
        self._y: NDArray[np.float64] = np.zeros(4)

    def estimate(self, y: NDArray[np.float64]) -> NDArray[np.float64]:
        if not hasattr(self, "_z"):
            self.reset()
        self._y = np.asarray(y, dtype=float).reshape(4)
        return self.form_.estimate(self._z, self._y)

    def advance(self, u: NDArray[np.float64]) -> None:
        self._z = self.form_.update(self._z, self._y, np.asarray(u, dtype=float).reshape(2))

    def linear_form(self) -> EstimatorForm:
        return self.form_
