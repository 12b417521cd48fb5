"""The plant protocol: what the simulators, the open loop, the MPCs and the analysis use.

Every plant -- :class:`~segctrl.plant.ideal.IdealPlant`, :class:`~segctrl.plant.slip.SlipPlant`
or a third one written elsewhere -- offers the members of :class:`Plant`. The optional
capabilities have defaults in :class:`PlantBase`, so a new plant inherits them and
overrides only what it changes; nothing in segctrl probes a plant for a hook.

Members
-------
``name``, ``n_states``, ``state_names``, ``state_units``, ``input_names``, ``input_units``
    Identification; the first four states are [x, x_dot, theta, theta_dot]
    (m, m/s, rad, rad/s) or the plant's own (then :meth:`measure` maps them).
``params``, ``slope``
    Transporter parameters (scalars or per run) and ground slope (rad).
``max_step``
    Largest fixed step (s) at which :meth:`step` is accurate, or None (no bound).
``ivp_method``
    solve_ivp method for reference runs ("DOP853"; "Radau" for a stiff plant).
``dynamics(t, s, u, push=0.0)``
    Checked state derivative of one state (ns,) or a batch (n, ns).
``rhs(s, u, push=0.0)``
    Fast, unchecked derivative on batches (n, ns), (n, 2), push scalar or (n,).
``measure(s)``
    The four canonical states the sensors give, shape (..., 4).
``initial_state(theta0, x_dot0)``
    Plant state (ns,) at rest except for tilt (rad) and speed (m/s).
``step(s, u, push, h)``
    One fixed step of h seconds with u and push held; default: classical RK4 on ``rhs``.
``monitor(n)``
    Per-run metric accumulator for n runs (:class:`RunMonitor`); default :class:`NullMonitor`.
``take(idx)``
    The plant restricted to runs ``idx`` (per-run parameters sliced); default slices
    ``params`` when it is a :class:`~segctrl.params.BatchParams`.
``kernel_form(slope)``
    A faster batch form of the same equations for the engine (the ideal plant's
    precomputed constants), or None: the engine then calls the plant itself.
``parameters``
    The class of the plant's own parameters (a frozen dataclass deriving
    :class:`~segctrl.params.ValueFields`, each field's range an
    :class:`~segctrl.validation.Interval`), read from the rest of a design's ``[plant]``
    table; None for a plant without any. A plant with parameters is built as
    ``cls(params, plant_params, slope=slope)``, one without as ``cls(params, slope=slope)``.
``per_run_slope``
    True if ``slope`` may be an array of shape (n,) (one slope per run of a batch).
``metric_columns``
    Names of the per-run metrics its :meth:`monitor` adds (stored by Monte Carlo campaigns).
``design_params()``
    Transporter parameters whose closed-form upright model (eqs. 3-4) a controller is
    designed on, or None: the design then linearizes :meth:`rhs` (casadi where
    :meth:`casadi_rhs` gives a form, else numeric differences).
``casadi_rhs()``
    A casadi Function ``f(s, u) -> s_dot`` of the same equations, or None.
``campaign_summary(metric)``
    Extra blocks of a campaign's per-controller summary from the stored plant metrics
    (``metric(name)`` gives one metric over the runs, shape (n,)); default none.
``metrics_text(metrics)``
    Lines the command line prints about the plant's own metrics of one run; default none.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from typing import Any, ClassVar, Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from segctrl.params import PARAMETER_DOCS, BatchParams

__all__ = ["NullMonitor", "Plant", "PlantBase", "RunMonitor", "rk4_step", "take_params"]


@runtime_checkable
class RunMonitor(Protocol):
    """Accumulates per-run metrics step by step (fed by the engine after every substep)."""

    def update(self, s: NDArray[np.float64], alive: NDArray[np.bool_], h: Any, t: Any) -> None:
        """Account one step ending at states s (n, ns) at time(s) t (s).

        ``alive`` marks the runs that were upright during the step; ``h`` (s, scalar or (n,))
        is how long each of them was: the full step, or less for a run that tipped inside it.
        """

    def result(self, *, onset: bool = False) -> dict[str, NDArray[Any]]:
        """The metrics, each an array of shape (n,); with ``onset`` also first-event times.

        The closed loop reports ``result()``; the open loop ``result(onset=True)``.
        """


class NullMonitor:
    """The monitor of a plant with no extra metrics: accumulates nothing."""

    def update(self, s: NDArray[np.float64], alive: NDArray[np.bool_], h: Any, t: Any) -> None:
        """Nothing to account."""

    def result(self, *, onset: bool = False) -> dict[str, NDArray[Any]]:
        """No metrics: ``{}``."""
        return {}


@runtime_checkable
class Plant(Protocol):
    """What every plant offers (see the module docstring for the meaning of each member)."""

    name: str
    n_states: int
    state_names: tuple[str, ...]
    state_units: tuple[str, ...]
    input_names: tuple[str, ...]
    input_units: tuple[str, ...]
    max_step: float | None
    ivp_method: str
    measures_truth: bool
    parameters: Any
    per_run_slope: bool
    metric_columns: tuple[str, ...]

    @property
    def params(self) -> Any: ...

    @property
    def slope(self) -> Any: ...

    def dynamics(self, t: float, s: ArrayLike, u: ArrayLike, push: ArrayLike = 0.0) -> NDArray[np.float64]: ...

    def rhs(self, s: NDArray[np.float64], u: NDArray[np.float64], push: ArrayLike = 0.0) -> NDArray[np.float64]: ...

    def measure(self, s: NDArray[np.float64]) -> NDArray[np.float64]: ...

    def canonical(self, s: NDArray[np.float64]) -> NDArray[np.float64]: ...

    def initial_state(self, theta0: float = 0.0, x_dot0: float = 0.0) -> NDArray[np.float64]: ...

    def step(self, s: NDArray[np.float64], u: NDArray[np.float64], push: Any, h: float) -> NDArray[np.float64]: ...

    def monitor(self, n: int) -> RunMonitor: ...

    def take(self, idx: NDArray[np.int64]) -> Plant: ...

    def kernel_form(self, slope: Any) -> Any: ...

    def design_params(self) -> Any: ...

    def casadi_rhs(self) -> Any: ...

    def campaign_summary(self, metric: Callable[[str], NDArray[Any]]) -> dict[str, Any]: ...

    def metrics_text(self, metrics: dict[str, Any]) -> list[str]: ...


def rk4_step(rhs: Any, s: NDArray[np.float64], u: NDArray[np.float64], push: Any, h: float) -> NDArray[np.float64]:
    """One classical RK4 step of h (s) of ``rhs(s, u, push)`` with u and push held.

    The one RK4 of the fixed-step simulators (engine and open loop): same operations in
    the same order as the compiled kernel's substep.
    """
    half_h = 0.5 * h
    k1 = rhs(s, u, push)
    k2 = rhs(s + half_h * k1, u, push)
    k3 = rhs(s + half_h * k2, u, push)
    k4 = rhs(s + h * k3, u, push)
    return s + (h / 6.0) * (k1 + 2.0 * (k2 + k3) + k4)


class PlantBase:
    """Defaults of the optional plant capabilities; plants inherit them.

    A subclass provides ``name``, ``n_states``, the name tuples, ``params``, ``slope``,
    ``dynamics``, ``rhs``, ``measure`` and ``initial_state``.
    """

    name: str = "plant"
    n_states: int = 4
    state_names: tuple[str, ...] = ("x", "x_dot", "theta", "theta_dot")
    state_units: tuple[str, ...] = ("m", "m/s", "rad", "rad/s")
    input_names: tuple[str, ...] = ("F_T", "beta")
    input_units: tuple[str, ...] = ("N", "rad")
    #: True when :meth:`measure` reads the true state (then :meth:`canonical` is the measurement);
    #: False for a plant whose sensors can lie (the slip plant's encoder while the wheel skids).
    measures_truth: bool = True
    #: No bound on the fixed step (the engine's substep decides).
    max_step: float | None = None
    #: Non-stiff: an explicit high-order reference integrator.
    ivp_method: str = "DOP853"
    params: Any = None
    slope: Any = 0.0
    #: The plant's own parameter class (a frozen :class:`~segctrl.params.ValueFields` dataclass), or None.
    parameters: ClassVar[type | None] = None
    #: True if ``slope`` may be one value per run (array of shape (n,)).
    per_run_slope: ClassVar[bool] = False
    #: Metrics the plant's monitor adds to every closed-loop run (none by default).
    metric_columns: ClassVar[tuple[str, ...]] = ()

    def rhs(self, s: NDArray[np.float64], u: NDArray[np.float64],
            push: ArrayLike = 0.0) -> NDArray[np.float64]:  # pragma: no cover - abstract
        raise NotImplementedError(f"{type(self).__name__}.rhs(s, u, push)")

    def dynamics(self, t: float, s: ArrayLike, u: ArrayLike, push: ArrayLike = 0.0) -> NDArray[np.float64]:
        """Checked state derivative of one state (ns,) or a batch (n, ns): :meth:`rhs` on a batch.

        Parameters
        ----------
        t : float
            Time (s); plants are time-invariant, kept for solver signatures.
        s : array_like of shape (ns,) or (n, ns)
            Plant state(s).
        u : array_like of shape (2,) or (n, 2)
            Input(s) [F_T, beta] (N, rad).
        push : array_like, optional
            Horizontal force on the rider's COM (N), scalar or shape (n,).
        """
        s, u = self._checked(s, u)
        ns = int(self.n_states)
        n = max(s.shape[0] if s.ndim == 2 else 1, u.shape[0] if u.ndim == 2 else 1)
        out = np.asarray(self.rhs(np.broadcast_to(s, (n, ns)), np.broadcast_to(u, (n, 2)), push), dtype=float)
        return out[0] if s.ndim == 1 and u.ndim == 1 else out

    def _checked(self, s: ArrayLike, u: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """State(s) (ns,) or (n, ns) and input(s) (2,) or (n, 2) as float arrays; ValueError naming a bad shape."""
        s = np.asarray(s, dtype=float)
        u = np.asarray(u, dtype=float)
        ns = int(self.n_states)
        if s.shape[-1:] != (ns,) or s.ndim > 2:
            raise ValueError(f"state has shape {s.shape}: expected ({ns},) or (n, {ns})")
        if u.shape[-1:] != (2,) or u.ndim > 2:
            raise ValueError(f"input has shape {u.shape}: expected (2,) or (n, 2)")
        return s, u

    def canonical(self, s: NDArray[np.float64]) -> NDArray[np.float64]:
        """The true [x, x_dot, theta, theta_dot] of states s; by default what :meth:`measure` reads.

        A plant whose sensors can lie (the slip plant's wheel encoder while the wheel skids)
        returns the ground truth here; the engine's trajectories, final state and speed metrics
        use it, its measurements what ``measure`` reads.
        """
        return self.measure(s)

    def step(self, s: NDArray[np.float64], u: NDArray[np.float64], push: Any, h: float) -> NDArray[np.float64]:
        """Advance states (n, ns) by one fixed step h (s), u and push held: classical RK4."""
        return rk4_step(self.rhs, s, u, push, h)

    def monitor(self, n: int) -> RunMonitor:
        """No extra per-run metrics: a :class:`NullMonitor`."""
        return NullMonitor()

    def take(self, idx: NDArray[np.int64]) -> Any:
        """A copy restricted to runs ``idx``: per-run ``params`` (BatchParams) sliced."""
        out = copy.copy(self)
        if isinstance(self.params, BatchParams):
            out.params = take_params(self.params, idx)
        return out

    def kernel_form(self, slope: Any) -> Any:
        """No faster batch form: the engine calls :meth:`rhs` and :meth:`step`."""
        return None

    def design_params(self) -> Any:
        """None: a controller is designed on the linearization of :meth:`rhs` at the upright rest state."""
        return None

    def casadi_rhs(self) -> Any:
        """None: no casadi form of the equations (linearized by numeric differences)."""
        return None

    def campaign_summary(self, metric: Callable[[str], NDArray[Any]]) -> dict[str, Any]:
        """No extra summary blocks: ``{}``."""
        return {}

    def metrics_text(self, metrics: dict[str, Any]) -> list[str]:
        """No lines about plant metrics: ``[]``."""
        return []


def take_params(p: Any, idx: NDArray[np.int64]) -> Any:
    """Rows idx of BatchParams (already validated: sliced without re-checking)."""
    out = BatchParams.__new__(BatchParams)
    for name in PARAMETER_DOCS:
        value = getattr(p, name)
        object.__setattr__(out, name, value[idx] if np.ndim(value) else value)
    return out
