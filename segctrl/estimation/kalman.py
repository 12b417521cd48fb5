r"""Steady-state discrete Kalman filter on the linear model, gyro bias augmented.

:func:`dlqe` is the generic estimator gain with python-control's convention: for
:math:`x_{k+1} = A x_k + B u_k + G w_k`, :math:`y_k = C x_k + v_k`,
:math:`E[ww^T] = QN`, :math:`E[vv^T] = RN`, it returns

.. math::

    L = A P C^T (C P C^T + RN)^{-1}, \qquad E = \operatorname{eig}(A - L C),

with P the stabilizing solution of :math:`A P A^T - P - A P C^T (C P C^T + RN)^{-1} C P A^T + G QN G^T = 0`
(the *a-priori* covariance). This L is the **predictor** gain:
:math:`\hat x_{k+1|k} = A\hat x_{k|k-1} + B u_k + L(y_k - C\hat x_{k|k-1})`. The **current**
(filter) form uses :math:`M = P C^T (C P C^T + RN)^{-1}` (:func:`current_gain`; L = A M):
:math:`\hat x_{k|k} = \hat x_{k|k-1} + M(y_k - C\hat x_{k|k-1})`, which uses the newest sample.
Both have the error poles E. Using L in the current form -- the mistake python-control's users
report -- is not the Kalman filter.

:class:`KalmanFilter` runs the current form by default (``form = "predictor"`` for the other):
model [x, x_dot, theta, theta_dot, gyro bias] (ZOH at dt), inputs F_T and beta (the held input,
which also enters the accelerometer reading), channels encoder, gyro and accel_t
(:meth:`~segctrl.sensors.SensorSet.linear_output`). Process noise: a force ``force_noise`` (N) and
a lean ``lean_noise`` (rad) at the plant input and the gyro bias walk ``bias_walk``; measurement
noise: the sensors' (the encoder's quantization as step^2/12). ``recovery`` (N) adds fictitious
noise :math:`q^2` on F_T along the whole input path: :math:`q^2 B B^T` on the state and, through
the accelerometer's :math:`D u_{k-1}` term, on its next reading (:func:`input_path_filter`:
correlated process and measurement noise). That is Doyle-Stein loop-transfer recovery at the
plant input, trading noise on the thrust for margin; noise on the state alone cannot recover the
margins while the accelerometer (which reads the held input) is in the set.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from segctrl.controllers.common import check_declared, describe_mode, uncontrollable_modes
from segctrl.errors import ControllerError
from segctrl.estimation.base import EstimatorForm, LinearEstimator
from segctrl.estimation.common import (
    BIAS_WALK_RANGE,
    FORCE_NOISE_RANGE,
    LEAN_NOISE_RANGE,
    design_inputs,
    fitted_channels,
)
from segctrl.io import complex_list_json
from segctrl.validation import Choice

__all__ = ["KalmanFilter", "augmented_model", "current_gain", "dlqe", "input_path_filter", "unobservable_modes"]

STATE5 = ("x", "x_dot", "theta", "theta_dot", "gyro_bias")


def dlqe(A: ArrayLike, G: ArrayLike, C: ArrayLike, QN: ArrayLike, RN: ArrayLike,
         NN: ArrayLike | None = None) -> tuple[NDArray[np.float64], ...]:
    """Steady-state discrete Kalman predictor gain (python-control's ``dlqe`` convention).

    For :math:`x_{k+1} = A x_k + G w_k`, :math:`y_k = C x_k + v_k` with :math:`E[ww^T] = QN`,
    :math:`E[vv^T] = RN` and, optionally, correlated noise :math:`E[w_k v_k^T] = NN` (the same
    sample), as ``control.dlqe(A, G, C, QN, RN, NN)``.

    Parameters
    ----------
    A : array_like of shape (n, n)
    G : array_like of shape (n, q)
        Process-noise input matrix.
    C : array_like of shape (p, n)
    QN : array_like of shape (q, q)
        Process-noise covariance.
    RN : array_like of shape (p, p)
        Measurement-noise covariance (positive definite).
    NN : array_like of shape (q, p), optional
        Cross-covariance of process and measurement noise (default 0).

    Returns
    -------
    L : ndarray of shape (n, p)
        Predictor gain (A P C^T + G NN)(C P C^T + RN)^-1.
    P : ndarray of shape (n, n)
        A-priori error covariance (DARE solution).
    E : ndarray of shape (n,)
        Estimator poles eig(A - L C).
    """
    from scipy.linalg import solve_discrete_are

    A, G, C = (np.atleast_2d(np.asarray(m, dtype=float)) for m in (A, G, C))
    QN, RN = np.atleast_2d(np.asarray(QN, dtype=float)), np.atleast_2d(np.asarray(RN, dtype=float))
    n, p, q = A.shape[0], C.shape[0], G.shape[1]
    NN = None if NN is None else np.atleast_2d(np.asarray(NN, dtype=float))
    for name, M, shape in (("A", A, (n, n)), ("C", C, (p, n)), ("RN", RN, (p, p)), ("G", G, (n, q)),
                           ("QN", QN, (q, q)), ("NN", NN, (q, p))):
        if M is not None and M.shape != shape:
            raise ControllerError(f"dlqe: {name} has shape {M.shape}, expected {shape}")
    if np.any(np.linalg.eigvalsh(0.5 * (RN + RN.T)) <= 0):
        raise ControllerError("dlqe: RN must be positive definite")
    S = None if NN is None or not np.any(NN) else G @ NN
    try:
        P = solve_discrete_are(A.T, C.T, G @ QN @ G.T, RN, s=S)
    except (ValueError, np.linalg.LinAlgError) as exc:
        raise ControllerError(f"dlqe: no stabilizing DARE solution ({exc}); is (A, C) detectable?") from None
    L = (A @ P @ C.T + (0.0 if S is None else S)) @ np.linalg.inv(C @ P @ C.T + RN)
    return L, P, np.linalg.eigvals(A - L @ C)


def input_path_filter(A: ArrayLike, G: ArrayLike, C: ArrayLike, H: ArrayLike, QN: ArrayLike,
                      RN: ArrayLike) -> tuple[NDArray[np.float64], ...]:
    r"""Steady-state Kalman filter whose process noise also reaches the next measurement.

    For :math:`x_{k+1} = A x_k + G w_k` and :math:`y_k = C x_k + H w_{k-1} + v_k`: noise at
    the plant input, held over a sample, moves the state *and* enters the next reading
    directly (the accelerometer's :math:`D u_{k-1}` term). The process noise is then
    correlated with the next sample's measurement noise, :math:`E[w_{k-1}(H w_{k-1})^T] = QN H^T`.
    Read at the next sample, :math:`y_{k+1} = CA\,x_k + (CG + H) w_k + v_{k+1}` is a measurement
    of :math:`x_k` whose noise is correlated with :math:`w_k` at the same sample, python-control's
    ``NN`` (:func:`dlqe`); its predictor is the filter :math:`\hat x_{k+1|k+1}`. The gain
    :math:`M` and covariances are those of Simon, *Optimal State Estimation* (2006), sec. 7.1:

    .. math:: M = (P C^T + G\,QN H^T)(C P C^T + C G\,QN H^T + H\,QN G^T C^T + H\,QN H^T + RN)^{-1}.

    Returns
    -------
    M : ndarray of shape (n, p)
        Current-form gain: :math:`\hat x_{k|k} = \hat x_{k|k-1} + M(y_k - C\hat x_{k|k-1} - \dots)`.
    P : ndarray of shape (n, n)
        A-priori error covariance.
    E : ndarray of shape (n,)
        Error poles eig(A - A M C).
    """
    A, G, C, H = (np.atleast_2d(np.asarray(m, dtype=float)) for m in (A, G, C, H))
    QN, RN = np.atleast_2d(np.asarray(QN, dtype=float)), np.atleast_2d(np.asarray(RN, dtype=float))
    if H.shape != (C.shape[0], G.shape[1]):
        raise ControllerError(f"input_path_filter: H has shape {H.shape}, expected {(C.shape[0], G.shape[1])}")
    F = C @ G + H
    M, P_post, _ = dlqe(A, G, C @ A, QN, F @ QN @ F.T + RN, QN @ F.T)
    P = A @ P_post @ A.T + G @ QN @ G.T
    return M, P, np.linalg.eigvals(A - A @ M @ C)


def current_gain(P: ArrayLike, C: ArrayLike, RN: ArrayLike) -> NDArray[np.float64]:
    """Current-form (filter) gain M = P C^T (C P C^T + RN)^-1 from dlqe's a-priori P (L = A M)."""
    P, C, RN = (np.atleast_2d(np.asarray(m, dtype=float)) for m in (P, C, RN))
    return P @ C.T @ np.linalg.inv(C @ P @ C.T + RN)


def unobservable_modes(A: NDArray[np.float64], C: NDArray[np.float64], names: tuple[str, ...]) -> list[str]:
    """The modes of the discrete (A, C) that are unobservable and not stable (|z| >= 1), described.

    By duality: the uncontrollable modes of (A^T, C^T), with the analysis layer's one routine
    (:func:`segctrl.analysis.ctrb_obsv.uncontrollable_modes`) and tolerance, as ``analyze`` reports.
    """
    return [describe_mode(m, names) for m in uncontrollable_modes(A.T, C.T, discrete=True) if not m["stable"]]


def augmented_model(model: Any, dt: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """ZOH (Phi, Gamma) of [x, x_dot, theta, theta_dot, gyro bias] at dt (the bias constant)."""
    disc = model.discretize(dt)
    Phi = np.eye(5)
    Phi[:4, :4] = disc.A
    Gam = np.zeros((5, 2))
    Gam[:4] = disc.B
    return Phi, Gam


class KalmanFilter(LinearEstimator):
    """Steady-state Kalman filter on IMU + encoders with the gyro bias augmented.

    Parameters
    ----------
    plant : TransporterParams, LinearModel or None
    sensors : SensorSet, optional
    dt : float
        Sample time (s).
    form : {"current", "predictor"}
        Which estimate the controller gets: x(k|k) (default) or x(k|k-1).
    force_noise : float
        Process-noise force at the plant input (N, standard deviation per sample), default 20.
    lean_noise : float
        Process-noise lean (rad), default 0.01.
    bias_walk : float, optional
        Gyro-bias walk the filter assumes (rad/s per sqrt(s)); default 20 times the sensors' own,
        so that a bias left by the calibration is learnt in seconds.
    recovery : float
        Loop-transfer recovery q (N): fictitious F_T noise q^2 on the state and on the readings
        that carry the held input (the accelerometer); default 0 (none).
    channels : tuple of str, optional
        Sensor channels used, of "encoder", "gyro", "accel_t"; default those of the fitted
        sensors (all three with every sensor fitted). A channel of a sensor that is not fitted is
        refused, and so is a set from which the model is not detectable (naming its modes).
    beta : float
        Nominal rider lean (rad).
    """

    name = "kalman"
    SETTINGS: ClassVar[dict[str, tuple[str, str]]] = {
        "form": ("str", "current (x(k|k), default) or predictor (x(k|k-1))"),
                "force_noise": ("number", "process-noise force at the plant input (N)"),
                "lean_noise": ("number", "process-noise lean (rad)"),
                "bias_walk": ("number", "gyro bias random walk the filter assumes (rad/s/sqrt(s))"),
                "recovery": ("number", "loop-transfer recovery q (N); 0: none"),
                "channels": ("strs", "sensor channels used, a list of at least one of encoder, gyro, accel_t "
                                      "(default: the fitted sensors')")}
    CONSTRAINTS: ClassVar[dict[str, Any]] = {
        "form": Choice(("current", "predictor")),
        "force_noise": FORCE_NOISE_RANGE,
        "lean_noise": LEAN_NOISE_RANGE,
        "bias_walk": BIAS_WALK_RANGE,
        "recovery": FORCE_NOISE_RANGE}
    CHANNELS = ("encoder", "gyro", "accel_t")

    def __init__(self, plant: Any = None, *, sensors: Any = None, dt: float = 0.01, form: str = "current",
                 force_noise: float = 20.0, lean_noise: float = 0.01, bias_walk: float | None = None,
                 recovery: float = 0.0, channels: tuple[str, ...] | None = None, beta: float = 0.0) -> None:
        self.plant, self.sensors = plant, sensors
        model, self.params_, self.sensors_, self.dt, self.beta = design_inputs(plant, sensors, dt, beta)
        self.form = check_declared(type(self), "form", form)
        self.force_noise = check_declared(type(self), "force_noise", force_noise)
        self.lean_noise = check_declared(type(self), "lean_noise", lean_noise)
        self.bias_walk = bias_walk
        walk = 20.0 * self.sensors_.gyro.bias_random_walk if bias_walk is None else \
            check_declared(type(self), "bias_walk", bias_walk)
        self.recovery = check_declared(type(self), "recovery", recovery)
        self.channels = channels
        self.channels_ = fitted_channels(self.name, self.sensors_, channels, self.CHANNELS)
        sel = [self.CHANNELS.index(ch) for ch in self.channels_]
        theta_star = -self.beta
        C4, D4, y_star = self.sensors_.linear_output(model, self.params_.gravity, theta_star=theta_star)
        Phi, Gam = augmented_model(model, self.dt)
        Ca = np.zeros((3, 5))
        Ca[:, :4] = C4[:3]
        Ca[1, 4] = 1.0  # the gyro reads the bias
        Ca, Da = Ca[sel], D4[:3][sel]
        S = np.eye(4)[sel]
        ys = y_star[sel]
        unobs = unobservable_modes(Phi, Ca, STATE5)
        if unobs:
            raise ControllerError(f"channels {', '.join(self.channels_)}: the model [x, x_dot, theta, theta_dot, "
                                  f"gyro_bias] is not detectable from them; unobservable modes: {'; '.join(unobs)}")
        # noise: force and lean at the plant input (on the state), the bias walk, and the recovery's
        # fictitious noise on F_T along the whole input path: the state and, through D, the next
        # reading of the accelerometer (which reads the held input)
        G = np.zeros((5, 4))
        G[:, :2] = Gam
        G[4, 2] = 1.0
        G[:, 3] = Gam[:, 0]
        H = np.zeros((len(sel), 4))
        H[:, 3] = Da[:, 0]
        QN = np.diag([self.force_noise ** 2, self.lean_noise ** 2, walk ** 2 * self.dt, self.recovery ** 2])
        RN = np.diag(self.sensors_.measurement_variance(self.params_.wheel_radius)[:3][sel])
        if self.recovery > 0 and np.any(H):
            self.M_, self.P_, self.poles_ = input_path_filter(Phi, G, Ca, H, QN, RN)
            self.L_ = Phi @ self.M_
        else:  # no noise on the reading's input term: the plain filter (recovery through the state only)
            G, QN = G[:, :3], np.diag([self.force_noise ** 2 + self.recovery ** 2, QN[1, 1], QN[2, 2]])
            H = np.zeros((len(sel), 3))
            self.L_, self.P_, self.poles_ = dlqe(Phi, G, Ca, QN, RN)
            self.M_ = current_gain(self.P_, Ca, RN)
        self.H_ = H
        self.Phi_, self.Gamma_, self.C_, self.D_, self.G_, self.QN_, self.RN_ = Phi, Gam, Ca, Da, G, QN, RN
        x_star = np.array([0.0, 0.0, theta_star, 0.0])
        u_star = np.array([0.0, self.beta])
        self.form_ = _kalman_form(Phi, Gam, Ca, Da, S, ys, x_star, u_star,
                                  self.M_ if self.form == "current" else self.L_, self.form, self.dt)
        self.reset()

    def summary(self) -> dict[str, Any]:
        return {"estimator": self.name, "dt": self.dt, "form": self.form, "channels": list(self.channels_),
                "poles": complex_list_json(self.poles_), "recovery": self.recovery}


def _kalman_form(Phi: NDArray[np.float64], Gam: NDArray[np.float64], Ca: NDArray[np.float64],
                 Da: NDArray[np.float64], S: NDArray[np.float64], ys: NDArray[np.float64], x_star: NDArray[np.float64],
                 u_star: NDArray[np.float64], K: NDArray[np.float64], form: str, dt: float) -> EstimatorForm:
    """The filter as an EstimatorForm; state [xi(k|k-1) (5, deviations), u_applied(k-1) (2)]."""
    Ex = np.eye(5)[:4]
    c = Da @ u_star - ys  # constant of the innovation y - ys - Ca xi - Da (p - u*)
    ne = 7
    Ae, Be, Gu, be = np.zeros((ne, ne)), np.zeros((ne, 4)), np.zeros((ne, 2)), np.zeros(ne)
    if form == "current":
        I_MC = np.eye(5) - K @ Ca
        Ce = np.hstack((Ex @ I_MC, -Ex @ K @ Da))
        De, de = Ex @ K @ S, x_star + Ex @ K @ c
        Ae[:5, :5], Ae[:5, 5:] = Phi @ I_MC, -Phi @ K @ Da
        Be[:5] = Phi @ K @ S
        be[:5] = Phi @ K @ c - Gam @ u_star
    else:
        Ce = np.hstack((Ex, np.zeros((4, 2))))
        De, de = np.zeros((4, 4)), x_star
        Ae[:5, :5], Ae[:5, 5:] = Phi - K @ Ca, -K @ Da
        Be[:5] = K @ S
        be[:5] = K @ c - Gam @ u_star
    Gu[:5] = Gam
    Gu[5:] = np.eye(2)
    z0 = np.concatenate((np.zeros(5), u_star))
    return EstimatorForm(Ae=Ae, Be=Be, Gu=Gu, be=be, Ce=Ce, De=De, de=de, z0=z0, dt=dt)
