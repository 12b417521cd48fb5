r"""The one controller protocol every segctrl controller follows.

A controller is *designed* from a plant (parameters + linear model) with keyword-only
settings, *stepped* at its sample time ``dt`` from a measurement to a plant input,
and *reset* for a new run::

    ctrl = LQR(model, Q=..., R=..., dt=0.01)     # design (learned state ends in "_")
    ctrl.reset()
    u = ctrl.step(y, t, r)                        # y: [x, x_dot, theta, theta_dot], r: speed command

``step`` always returns the full plant input ``[F_T, beta]`` (N, rad): a controller
that drives only one input holds the other at its design value (e.g. PID on beta holds
the given thrust; an F_T controller holds the rider's nominal lean).

A *linear* controller also exposes :meth:`Controller.linear_form`, a
:class:`DiscreteLinearForm`: every linear controller (LQR, LQI, pole placement, PID,
cascade PID, open loop) reduces to

.. math::

    z_{k+1} = A_c z_k + B_c w_k + A_w (u^{sat}_k - u_k), \qquad
    u_k = C_c z_k + D_c w_k + u_0, \qquad w_k = [y_k;\ r_k],

with ``y`` the 4 measured states and ``r`` the speed command (m/s), plus the input
limits, so one batch kernel in the closed-loop engine runs them all with no
per-controller code, and the analysis layer gets its loop transfer function from it.
``A_w`` is the anti-windup (back-calculation) gain; ``u^{sat} - u`` is zero when no
limit is active.

Extension (backwards compatible): an optional constant term ``bz`` (nz,) in the state
update, :math:`z_{k+1} = A_c z_k + B_c w_k + A_w (u^{sat}_k - u_k) + b_z`, zero by
default. A PID whose (constant) setpoint is not zero integrates it through ``bz``;
every controller of the standard designs has ``bz = 0``. Engines running the matrices
directly must add ``bz``, call :meth:`DiscreteLinearForm.update`, or run
:meth:`DiscreteLinearForm.fold_constant` (bz as one extra state held at 1). ``nz`` may be 0
(static gains: LQR, open loop): ``Ac`` (0, 0), ``Bc`` (0, 5), ``Cc`` (2, 0).
"""

from __future__ import annotations

import inspect
from abc import ABC, abstractmethod
from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any, ClassVar, Self

import numpy as np
from numpy.typing import NDArray

from segctrl.controllers.input_limits import InputLimits, as_limits
from segctrl.controllers.settings import parse_settings
from segctrl.errors import ControllerError, suggest

__all__ = ["CONTROLLER_INPUTS", "CONTROLLER_OUTPUTS", "Controller", "DiscreteLinearForm", "InputLimits",
           "KeywordParams"]

#: Names of a linear controller's inputs w = [y; r] and outputs u (see :meth:`DiscreteLinearForm.to_control`).
CONTROLLER_INPUTS: tuple[str, ...] = ("x", "x_dot", "theta", "theta_dot", "speed_command")
CONTROLLER_OUTPUTS: tuple[str, ...] = ("F_T", "beta")
#: The inputs of a form whose ``meta["measurement"]`` is "sensors" (segctrl.sensors.SENSOR_CHANNELS, then r).
SENSOR_INPUTS: tuple[str, ...] = ("encoder", "gyro", "accel_t", "accel_n", "speed_command")


@dataclass(frozen=True)
class DiscreteLinearForm:
    """A linear controller as a discrete state-space system (see the module docstring).

    Attributes
    ----------
    Ac : ndarray of shape (nz, nz)
    Bc : ndarray of shape (nz, 5)
        Input w = [x, x_dot, theta, theta_dot, speed_command].
    Cc : ndarray of shape (2, nz)
    Dc : ndarray of shape (2, 5)
    u0 : ndarray of shape (2,)
        Constant input offset [F_T, beta] (N, rad).
    Aw : ndarray of shape (nz, 2)
        Anti-windup gain on (u_sat - u).
    dt : float
        Sample time (s).
    z0 : ndarray of shape (nz,)
        Controller state after reset.
    meta : dict
        Free-form description (controller name, channels).
    bz : ndarray of shape (nz,)
        Constant term of the state update (zero by default; see the module docstring).
    """

    Ac: NDArray[np.float64]
    Bc: NDArray[np.float64]
    Cc: NDArray[np.float64]
    Dc: NDArray[np.float64]
    u0: NDArray[np.float64]
    dt: float
    Aw: NDArray[np.float64] | None = None
    z0: NDArray[np.float64] | None = None
    meta: dict[str, Any] = field(default_factory=dict)
    bz: NDArray[np.float64] | None = None

    def __post_init__(self) -> None:
        nz = int(np.size(self.Bc) // 5)
        Ac = np.asarray(self.Ac, dtype=float).reshape(nz, nz)
        Bc = np.asarray(self.Bc, dtype=float).reshape(nz, 5)
        Cc = np.asarray(self.Cc, dtype=float).reshape(2, nz)
        Dc = np.asarray(self.Dc, dtype=float).reshape(2, 5)
        u0 = np.asarray(self.u0, dtype=float).reshape(2)
        Aw = np.zeros((nz, 2)) if self.Aw is None else np.asarray(self.Aw, dtype=float).reshape(nz, 2)
        z0 = np.zeros(nz) if self.z0 is None else np.asarray(self.z0, dtype=float).reshape(nz)
        for name, val in (("Ac", Ac), ("Bc", Bc), ("Cc", Cc), ("Dc", Dc), ("u0", u0), ("Aw", Aw)):
            object.__setattr__(self, name, val)
        object.__setattr__(self, "z0", z0)
        bz = np.zeros(nz) if self.bz is None else np.asarray(self.bz, dtype=float).reshape(nz)
        object.__setattr__(self, "bz", bz)

    @property
    def n_states(self) -> int:
        """Controller state dimension nz."""
        return self.Ac.shape[0]

    def fold_constant(self) -> DiscreteLinearForm:
        """An equivalent form with ``bz = 0``: bz moves into one extra state held at 1.

        For kernels that implement only (Ac, Bc, Cc, Dc, u0, Aw, z0). The extra state has
        the eigenvalue 1 (it is the constant itself), so use the original form for poles
        and margins. Returns ``self`` when bz is already zero.
        """
        if not np.any(self.bz):
            return self
        nz = self.n_states
        Ac = np.zeros((nz + 1, nz + 1))
        Ac[:nz, :nz] = self.Ac
        Ac[:nz, nz] = self.bz
        Ac[nz, nz] = 1.0
        return DiscreteLinearForm(Ac, np.vstack((self.Bc, np.zeros((1, 5)))), np.hstack((self.Cc, np.zeros((2, 1)))),
                                  self.Dc, self.u0, self.dt, np.vstack((self.Aw, np.zeros((1, 2)))),
                                  np.r_[self.z0, 1.0], dict(self.meta))

    def to_control(self, name: str = "controller") -> Any:
        """python-control ``StateSpace`` of the controller: from w = [y; r] to u, at its ``dt``.

        The matrices are (Ac, Bc, Cc, Dc); the constant offsets ``u0`` and ``bz`` (an
        operating point) and the anti-windup ``Aw`` (active only while a limit is) are not part
        of the linear system. A static gain (nz = 0) is a system with no states.

        Parameters
        ----------
        name : str
            System name (python-control's ``interconnect`` connects signals by these names).

        Returns
        -------
        control.StateSpace
            Discrete (dt in s); inputs x, x_dot, theta, theta_dot (m, m/s, rad, rad/s) and
            speed_command (m/s); outputs F_T (N) and beta (rad); states z0..z{nz-1}.
        """
        import control

        # a loop on sensors (an estimator joined with a controller) reads the sensor vector
        inputs = SENSOR_INPUTS if self.meta.get("measurement") == "sensors" else CONTROLLER_INPUTS
        return control.ss(self.Ac, self.Bc, self.Cc, self.Dc, self.dt,
                          states=[f"z{i}" for i in range(self.n_states)], inputs=list(inputs),
                          outputs=list(CONTROLLER_OUTPUTS), name=name)

    def output(self, z: NDArray[np.float64], w: NDArray[np.float64]) -> NDArray[np.float64]:
        """Unsaturated input u = Cc z + Dc w + u0 for state(s) z (..., nz) and w (..., 5)."""
        return z @ self.Cc.T + w @ self.Dc.T + self.u0

    def update(self, z: NDArray[np.float64], w: NDArray[np.float64], u: NDArray[np.float64],
               u_sat: NDArray[np.float64]) -> NDArray[np.float64]:
        """Next controller state(s)."""
        return z @ self.Ac.T + w @ self.Bc.T + (u_sat - u) @ self.Aw.T + self.bz


def rebuild(cls: type, params: dict[str, Any]) -> Any:
    """Unpickle a controller or an estimator: design it again from its parameters
    (see :meth:`KeywordParams.__reduce__`)."""
    return cls(**params)


class KeywordParams:
    """The parameter convention shared by controllers and estimators (scikit-learn's pattern).

    Every ``__init__`` parameter after the plant is keyword-only and stored under its own name;
    an unknown keyword is a ControllerError naming the closest setting; :meth:`get_params`
    reads the parameters back by the signature, :meth:`clone` designs a twin with changes, and
    an object pickles as its class and parameters (designed again when unpickled).
    """

    def __new__(cls, *args: Any, **kwargs: Any) -> Self:
        # an unknown keyword is a ControllerError naming the closest setting, not a bare TypeError
        if kwargs:
            valid = cls.param_names()
            for key in kwargs:
                if valid and key not in valid:
                    raise ControllerError(f"unknown setting '{key}' of {cls.__name__}{suggest(key, valid)}; "
                                          f"valid: {', '.join(valid)}")
        return super().__new__(cls)


    # ---------------------------------------------------------- parameters
    @classmethod
    def param_names(cls) -> list[str]:
        """The ``__init__`` parameters, in signature order (no ``*args`` / ``**kwargs``)."""
        sig = inspect.signature(cls.__init__)
        return [p.name for p in sig.parameters.values()
                if p.name != "self" and p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD)]

    def _param_value(self, name: str) -> Any:
        """The stored value of the ``__init__`` parameter ``name`` (the attribute of that name)."""
        try:
            return getattr(self, name)
        except AttributeError:
            raise AttributeError(f"{type(self).__name__} does not store its __init__ parameter {name!r} "
                                 f"as self.{name}: get_params and clone need it") from None

    def get_params(self, deep: bool = False) -> dict[str, Any]:
        """The ``__init__`` parameters of this controller, read back by the signature.

        Parameters
        ----------
        deep : bool
            Also list the parameters of parameters that have ``get_params`` themselves,
            as ``"name__sub"`` (scikit-learn's convention); controllers have none today.

        Returns
        -------
        dict
            ``{name: value}`` for every parameter of ``__init__``: ``type(self)(**params)``
            designs the same controller.
        """
        out: dict[str, Any] = {}
        for name in self.param_names():
            value = self._param_value(name)
            if deep and not isinstance(value, type) and callable(getattr(value, "get_params", None)):
                out.update({f"{name}__{k}": v for k, v in value.get_params(deep=True).items()})
            out[name] = value
        return out

    def clone(self, **overrides: Any) -> Self:
        """A new controller of the same class, designed from :meth:`get_params` with ``overrides``.

        Parameters
        ----------
        **overrides
            Parameters to change (names of ``__init__``).

        Returns
        -------
        Controller
            Unfitted copy in the sense of scikit-learn: same parameters, designed again
            (identical gains), reset.

        Raises
        ------
        ControllerError
            An override that is not a parameter of ``__init__``.
        """
        valid = self.param_names()
        for key in overrides:
            if key not in valid:
                raise ControllerError(f"{key} = {overrides[key]!r}: not a parameter of {type(self).__name__}"
                                      f"{suggest(key, valid)}; valid: {', '.join(valid)}")
        return type(self)(**{**self.get_params(), **overrides})

    def __reduce__(self) -> tuple[Any, ...]:
        """Pickle as (class, parameters): solvers (OSQP, casadi) are rebuilt on unpickling."""
        return (rebuild, (type(self), self.get_params()))



class Controller(KeywordParams, ABC):
    """Base class of every controller: design in ``__init__``, ``reset``, ``step``.

    The one convention (scikit-learn's estimator pattern)::

        Controller(plant=None, *, dt=..., limits=..., **keyword-only settings)

    ``plant`` is what the design starts from (TransporterParams, a LinearModel, or None
    for the report's transporter); every other parameter is keyword-only. ``__init__``
    stores each parameter under its own name (validated, but not otherwise changed) and
    marks what it learned (gains, forms, solvers) with a trailing underscore, e.g. ``K_``.
    :meth:`get_params` reads the parameters back by the ``__init__`` signature, so
    :meth:`clone` rebuilds an identical controller, and a pickled controller travels as
    its class and parameters (it is designed again when unpickled; the copy starts reset).

    Every optional hook has its default here, so callers call it and never probe for it
    (``getattr`` / ``hasattr``; a test parses the package and fails on such a probe):
    :meth:`set_rider_lean` (no-op), :meth:`design_extras` (empty), :meth:`linear_form` (None),
    :meth:`batch_policy` (None: stepped one run at a time), :meth:`sensors` (None: the
    controller reads the states), :meth:`pushback` (None), :meth:`tilt_back` (0),
    :meth:`without_pushback` (itself), :meth:`with_no_load_speed` (itself), :meth:`encoder_step` (None),
    :attr:`estimator` (None), :attr:`SETTINGS` (none of its own) and :meth:`settings_from_table` (the table parsed by
    :attr:`SETTINGS`).

    Attributes
    ----------
    name : str
        Short identifier used in designs, CLI and tables ("lqr", "pid_beta", ...).
    dt : float
        Sample time (s).
    limits : InputLimits, dict or None
        The ``limits`` parameter exactly as given (None: the defaults of :class:`InputLimits`).
    limits_ : InputLimits
        The actuator limits it was designed for, typed and checked (the engine applies them).
    tracks_speed : bool
        Whether it follows a speed command r (m/s); False (the default) for a controller
        that regulates position or cannot regulate speed. A run with a speed command on
        such a controller fails the verdict's speed tracking (:mod:`segctrl.simulate.verdict`).
    speed_note : str
        One line saying why it does or does not track a speed command.
    ridden : bool
        Ridden at speed though it tracks no speed command (the rider leans to ride): True for a
        firmware tune (refloat); :func:`segctrl.envelope.envelope` gives its thrust balance.
    estimator : Estimator or None
        The estimator it measures through (a loop on sensors,
        :class:`~segctrl.estimation.loop.OutputFeedback`); None (the default): it reads the states.
    """

    name: str = "controller"
    estimator: Any = None
    dt: float = 0.01
    limits: InputLimits | Mapping[str, float] | None = None
    #: Range or choices of each keyword setting (an Interval, Choice or Flag of segctrl.validation),
    #: declared once: the Python check, the design file's and the studio's form derive from it.
    CONSTRAINTS: ClassVar[dict[str, Any]] = {}
    tracks_speed: bool = False
    speed_note: str = "does not declare that it follows a speed command"
    #: Ridden at speed without following a speed command: it holds neither position nor speed, only the
    #: pitch, and the rider leans to ride (a firmware tune); the envelope's thrust balance takes it.
    ridden: bool = False
    #: The keyword settings of a design file's ``[controller]`` table: ``{key: (kind, description)}``
    #: (kinds in :mod:`segctrl.controllers.settings`); none beyond the common ones by default.
    SETTINGS: ClassVar[dict[str, tuple[str, str]]] = {}
    #: The dataclass that holds its settings where :attr:`SETTINGS` is empty (the MPCs'
    #: :class:`~segctrl.controllers.mpc_settings.MPCSettings`); None: :attr:`SETTINGS` says it all.
    settings_class: ClassVar[type | None] = None

    @cached_property
    def limits_(self) -> InputLimits:
        """The actuator limits as an :class:`InputLimits`, from the ``limits`` parameter as given.

        A controller that designs with its limits sets ``self.limits_`` in ``__init__``; this
        default converts ``self.limits`` on first use (and keeps the result).
        """
        return as_limits(self.limits)

    @classmethod
    def settings_from_table(cls, table: dict[str, Any], ctx: Any) -> dict[str, Any]:
        """Keyword settings from a design file's ``[controller]`` table (without ``type``).

        Parameters
        ----------
        table : dict
            The table's keys and values.
        ctx : DesignContext
            Where the table is (for the messages).

        Returns
        -------
        dict
            ``{keyword: value}`` for ``__init__``. The default parses ``table`` by
            :attr:`SETTINGS` (:func:`segctrl.controllers.settings.parse_settings`); a type with
            settings that scheme cannot express (the MPCs) overrides it.
        """
        return parse_settings(cls.SETTINGS, table, ctx, cls.CONSTRAINTS)

    @abstractmethod
    def reset(self) -> None:
        """Forget the state of the previous run."""

    @abstractmethod
    def step(self, y: NDArray[np.float64], t: float, r: float = 0.0) -> NDArray[np.float64]:
        """Plant input [F_T, beta] (N, rad) from the measurement y (4,) at time t (s).

        Parameters
        ----------
        y : ndarray of shape (4,)
            Measured [x, x_dot, theta, theta_dot] (m, m/s, rad, rad/s).
        t : float
            Time (s).
        r : float
            Speed command (m/s).
        """

    def linear_form(self) -> DiscreteLinearForm | None:
        """The discrete state-space form of a linear controller; None for nonlinear ones."""
        return None

    def local_linear_form(self) -> DiscreteLinearForm | None:
        """The linear law this controller follows near upright with its constraints inactive.

        What the engine linearizes to judge a run's loop (``loop_spectral_radius``, the verdict's
        ``"unstable_loop"``). Default: :meth:`linear_form` (a linear controller is its own local
        law); an MPC returns its local law (the DARE gain its first move equals there); None when
        the controller has no linear local law.
        """
        return self.linear_form()

    def batch_policy(self) -> Any:
        """A policy that steps this controller for a whole chunk of runs at once; None (the default):
        the engine steps it one run at a time. The MPCs return theirs (:func:`segctrl.simulate.simulate_batch`)."""
        return None

    def to_control(self) -> Any:
        """python-control ``StateSpace`` of a linear controller (:meth:`DiscreteLinearForm.to_control`).

        Raises
        ------
        ControllerError
            The controller has no linear form (the MPCs).
        """
        form = self.linear_form()
        if form is None:
            raise ControllerError(f"controller {self.name!r} is not linear (no DiscreteLinearForm): it has no "
                                  "state-space to give to python-control")
        return form.to_control(name=self.name)

    def sensors(self) -> Any:
        """The :class:`~segctrl.sensors.SensorSet` the controller measures through; None (the default):
        it reads the four states (plus the scenario's noise). An estimator's loop returns its sensors."""
        return None

    def encoder_step(self) -> float | None:
        """Wheel travel per encoder count (m) of the sensors it measures through; None (the default) on
        the states, or for a loop whose estimator names no wheel radius."""
        return None

    def set_rider_lean(self, lean: float) -> None:
        """Measured rider lean (rad) before the next step; ignored unless the controller uses it (the MPCs)."""
        return None

    def pushback(self) -> Any:
        """The pushback it carries: (settings, duty meter) of :mod:`segctrl.controllers.pushback`, which
        the engine runs around its law; None (the default): none."""
        return None

    def tilt_back(self) -> float:
        """The platform's tilt-back (rad, nose up) of the last :meth:`step`; 0 without pushback."""
        return 0.0

    def without_pushback(self) -> Controller:
        """The balance law without the pushback it carries (itself when it carries none)."""
        return self

    def with_input_weight(self, scale: float) -> Controller | None:
        """The same design with its input weight R scaled by ``scale`` (> 0): the root locus over R.
        None (the default): it has no input weight (the LQ designs, LQR and LQI, have one)."""
        return None

    def design_poles(self) -> NDArray[np.complex128] | None:
        """The closed-loop poles (z) of the loop it was designed on, modes it leaves unregulated left
        out; None (the default) for a controller that keeps none."""
        return None

    def solve_times(self) -> list[float]:
        """Wall time (s) of each solve since the last :meth:`reset` (the MPCs solve one per step);
        empty (the default) for a controller that solves nothing while it runs."""
        return []

    def with_no_load_speed(self, no_load_speed: Any) -> Controller:
        """The same controller with its pushback's duty measured against these no-load wheel speeds
        (rad/s, a scalar or one per run of a batch: batteries of their own); itself without pushback."""
        return self

    def applied(self, u: NDArray[np.float64]) -> None:
        """The input [F_T, beta] (N, rad) the actuators applied after the last :meth:`step`.

        The engine calls it after each step with the command as its magnitude and rate limits
        left it; a controller whose state follows the applied input (an estimator's prediction)
        uses it. Without the call (a script stepping the controller itself), the controller
        assumes its own limited command was applied. Default: nothing.
        """
        return None

    def actuators(self) -> tuple[str, ...]:
        """The plant inputs this controller moves by feedback, of ("F_T", "beta") in that order.

        What it needs built: ("F_T",) is the transporter as built (thrust alone); a controller
        listing "beta" needs a lean actuator. An input held constant is not listed (the open loop:
        none). Default: the inputs a linear form drives from the states or from its own states;
        a controller without a linear form (the MPCs) declares its own.
        """
        form = self.linear_form()
        if form is None:
            return ()
        names = ("F_T", "beta")
        return tuple(n for i, n in enumerate(names)
                     if np.any(form.Dc[i, :4] != 0) or (form.Cc.size and np.any(form.Cc[i] != 0)))

    def design_extras(self, *, closed_loop: Any = None) -> dict[str, Any]:
        """Extra results ``segctrl design`` reports (e.g. an MPC's local poles and solve times); empty by default.

        ``closed_loop`` is the engine's one run (:func:`segctrl.recovery.closed_loop`), handed down by
        the caller to a controller that characterizes itself on a short run (the MPCs).
        """
        return {}

    @property
    def is_linear(self) -> bool:
        """True if :meth:`linear_form` is available (batch kernel, margins)."""
        return self.linear_form() is not None

    def summary(self) -> dict[str, Any]:
        """JSON-ready description (name, dt, gains...)."""
        return {"controller": self.name, "dt": self.dt}


class LinearController(Controller):
    """A controller defined by its :class:`DiscreteLinearForm`; ``step`` runs that form.

    Subclasses build ``self.form_`` in ``__init__``. ``step`` applies the limits itself
    only for its anti-windup bookkeeping; the engine applies them to the plant.
    """

    form_: DiscreteLinearForm

    def reset(self) -> None:
        self._z = self.form_.z0.copy()
        self._u_prev: NDArray[np.float64] | None = None

    def step(self, y: NDArray[np.float64], t: float, r: float = 0.0) -> NDArray[np.float64]:
        if not hasattr(self, "_z"):
            self.reset()
        w = np.concatenate((np.asarray(y, dtype=float).reshape(4), [float(r)]))
        u = self.form_.output(self._z, w)
        upper = self.limits_.upper
        u_sat = np.clip(u, -upper, upper)
        self._z = self.form_.update(self._z, w, u, u_sat)
        return u_sat

    def linear_form(self) -> DiscreteLinearForm:
        return self.form_
