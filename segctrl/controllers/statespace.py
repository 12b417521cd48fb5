r"""Bring your own controller: any discrete linear state-space system, run like a shipped one.

A controller designed elsewhere (an H-infinity or loop-shaping design in MATLAB, an
``lqr`` plus an observer in python-control) is given as

.. math::

    z_{k+1} = A_c z_k + B_c w_k + A_w (u^{sat}_k - u_k), \qquad u_k = C_c z_k + D_c w_k + u_0,

with ``w = [x, x_dot, theta, theta_dot(, speed_command)]`` (m, m/s, rad, rad/s, m/s) and
``u`` the driven inputs (``drives``: F_T in N and/or beta in rad), at the sample time dt.
It becomes a :class:`~segctrl.controllers.base.DiscreteLinearForm`, so the engine, the
analysis (poles, margins), the Monte Carlo and the report run it as they run LQR.

Three ways to give it, exactly one at a time:

- the matrices in the design file (``Ac``, ``Bc``, ``Cc``, ``Dc``; omit the first three
  for a static gain)::

      [controller]
      type = "statespace"
      dt = 0.01
      Dc = [[95.1, 232.9, 3193.2, 1013.8]]   # F_T from x, x_dot, theta, theta_dot
      drives = "F_T"

- ``file = "ctrl.npz"`` or ``"ctrl.mat"`` (relative to the design file) holding arrays of
  those names (and optionally ``dt``, ``u0``, ``Aw``), as ``numpy.savez`` or
  ``scipy.io.savemat`` write them;
- from Python, ``system = control.ss(Ac, Bc, Cc, Dc, dt)`` (a discrete python-control system).

A B or D with 4 columns does not see the speed command (a zero column is added).
``stable = true`` declares the controller itself stable (all eigenvalues of Ac strictly
inside the unit circle); a controller that is not is refused, as are wrong shapes.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from segctrl.controllers.base import DiscreteLinearForm, InputLimits, LinearController, rebuild
from segctrl.controllers.common import (
    INPUT_SETS,
    as_limits,
    check_declared,
    check_dt,
    loop_poles,
    plant_model,
)
from segctrl.controllers.settings import ControllerSettingsError
from segctrl.errors import ControllerError
from segctrl.validation import Choice, Flag, SettingError

__all__ = ["StateSpaceController", "SystemMatrices", "load_matrices"]

MATRIX_KEYS = ("Ac", "Bc", "Cc", "Dc")
#: Largest magnitude of an entry of Ac, Bc, Cc, Dc, u0 or Aw. Dc maps [m, m/s, rad, rad/s] to N
#: and rad: 1e8 N/rad would command 10 kN (:data:`segctrl.constants.MAX_PUSH_FORCE`, beyond any
#: hub motor's thrust) from a 1e-4 rad tilt, below the sensors' noise, so a larger gain only
#: saturates the input on noise (the shipped LQR's largest gain is 3.2e3 N/rad). A realization
#: whose entries reach 1e8 is unbalanced beyond what double precision analyses (balance it:
#: scipy.linalg.matrix_balance, MATLAB's balreal); the bound also keeps the closed loop's matrices
#: (products with the plant's) far from overflow.
MATRIX_BOUND: float = 1e8
#: Most controller states (rows of Ac): a controller of this four-state plant has tens (an
#: H-infinity design has the plant's order plus its weights'); the loop analysis costs the cube
#: of the loop's states per frequency.
MAX_CONTROLLER_STATES: int = 1000
INPUT_NAMES = ("F_T", "beta")


def load_matrices(path: str | Path) -> dict[str, Any]:
    """The arrays Ac, Bc, Cc, Dc (and optional dt, u0, Aw) of a .npz or .mat file.

    Raises
    ------
    ControllerError
        Unknown suffix, unreadable file, or no Dc in it.
    """
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix not in (".npz", ".mat"):
        raise ControllerError(f"file = '{p}': expected a .npz or .mat file")
    try:
        if suffix == ".npz":
            with np.load(p, allow_pickle=False) as data:
                raw = {k: np.asarray(data[k]) for k in data.files}
        else:
            from scipy.io import loadmat

            raw = {k: np.asarray(v) for k, v in loadmat(p).items() if not k.startswith("__")}
    except (OSError, ValueError) as exc:
        raise ControllerError(f"file = '{p}': cannot be read ({exc})") from None
    if "Dc" not in raw:
        raise ControllerError(f"file = '{p}': holds {sorted(raw)}; expected Dc (and Ac, Bc, Cc for a dynamic "
                              "controller)")
    out: dict[str, Any] = {k: raw[k].astype(float) for k in (*MATRIX_KEYS, "u0", "Aw") if k in raw}
    if "dt" in raw:
        out["dt"] = float(np.asarray(raw["dt"], dtype=float).reshape(-1)[0])
    return out


def _shaped(field: str, value: Any, shape: tuple[int, int], alt: tuple[int, int] | None = None) -> NDArray[np.float64]:
    """A finite matrix of ``shape`` (or ``alt``); an empty value for a zero-size shape."""
    try:
        M = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ControllerError(f"{field}: expected a numeric matrix of shape {shape}, got {value!r}") from None
    if M.size == 0 and 0 in shape:
        return np.zeros(shape)
    if M.ndim < 2 and M.size == shape[0] * shape[1] and 1 in shape:
        M = M.reshape(shape)
    if M.shape != shape and (alt is None or M.shape != alt):
        want = f"{shape}" + ("" if alt is None else f" or {alt}")
        raise ControllerError(f"{field} has shape {M.shape}: expected {want}")
    bad = np.argwhere(~np.isfinite(M))
    if bad.size:
        i = tuple(int(k) for k in bad[0])
        raise SettingError(f"{field}[{', '.join(map(str, i))}] = {float(M[i])!r}: must be finite ({len(bad)} "
                           f"non-finite entries; every entry in [-{MATRIX_BOUND:g}, {MATRIX_BOUND:g}])")
    big = np.argwhere(np.abs(M) > MATRIX_BOUND)
    if big.size:
        i = tuple(int(k) for k in big[0])
        raise SettingError(f"{field}[{', '.join(map(str, i))}] = {float(M[i])!r}: must be in [-{MATRIX_BOUND:g}, "
                           f"{MATRIX_BOUND:g}] (segctrl.controllers.statespace.MATRIX_BOUND: a larger gain only "
                           "saturates the input on sensor noise; balance the realization)")
    return M


@dataclass(frozen=True)
class SystemMatrices:
    """The matrices and dt of a python-control system (which does not pickle): what a pickled
    :class:`StateSpaceController` given a ``system`` carries instead."""

    A: Any
    B: Any
    C: Any
    D: Any
    dt: float


class StateSpaceController(LinearController):
    """A discrete linear controller given by its state-space matrices (see the module docstring).

    Parameters
    ----------
    plant : TransporterParams, LinearModel or None
        The plant the closed-loop poles are computed on (the report's transporter by default).
    Ac : array_like of shape (nz, nz), optional
        State matrix; omit (with Bc, Cc) for a static gain.
    Bc : array_like of shape (nz, 5) or (nz, 4), optional
        From w = [x, x_dot, theta, theta_dot, speed_command] (the speed command may be left out).
    Cc : array_like of shape (m, nz), optional
        To the m driven inputs.
    Dc : array_like of shape (m, 5) or (m, 4), optional
        Feedthrough; required unless ``file`` or ``system`` is given.
    u0 : array_like of shape (2,), optional
        Constant input offset [F_T, beta] (N, rad); default zero.
    Aw : array_like of shape (nz, 2), optional
        Anti-windup gain on u_sat - u of [F_T, beta]; default zero (none).
    drives : {"F_T", "beta", "F_T+beta"}
        The inputs the m rows of Cc and Dc drive, default "F_T+beta" (m = 2); an input not
        driven is held at its u0.
    file : str, optional
        A .npz or .mat file with the matrices (relative paths from the design file).
    system : control.StateSpace, optional
        A discrete python-control system with those matrices (Python only).
    stable : bool, optional
        True declares the controller stable: every eigenvalue of Ac strictly inside the unit
        circle, else it is refused; None (default) or False: not checked.
    tracks_speed : bool
        Whether it follows the speed command (for the verdict), default False.
    dt : float, optional
        Sample time (s); default the file's or system's, else 0.01. Given with a file or system
        that has another, it is refused.
    limits : InputLimits or dict, optional
        Actuator limits the engine applies (and the anti-windup sees).
    """

    name = "statespace"
    SETTINGS: ClassVar[dict[str, tuple[str, str]]] = {
        "Ac": ("array", "state matrix (nz x nz)"),
        "Bc": ("array", "input matrix from x, x_dot, theta, theta_dot[, speed_command] (nz x 5 or nz x 4)"),
        "Cc": ("array", "output matrix to the driven inputs (m x nz)"),
        "Dc": ("array", "feedthrough (m x 5 or m x 4)"),
        "u0": ("array", "constant input offset [F_T, beta] (N, rad)"),
        "Aw": ("array", "anti-windup gain on u_sat - u (nz x 2)"),
        "drives": ("str", "driven inputs: F_T, beta or F_T+beta"),
        "file": ("str", ".npz or .mat file with Ac, Bc, Cc, Dc (relative to the design file)"),
        "system": ("str", "Python only: a discrete control.StateSpace"),
        "stable": ("bool", "declare the controller stable (checked)"),
        "tracks_speed": ("bool", "whether it follows the speed command"),
    }
    #: Range or choices of each scalar setting, declared once (segctrl.validation): the Python
    #: check, the design file's and the studio's form derive from it.
    CONSTRAINTS: ClassVar[dict[str, Any]] = {
        "drives": Choice(INPUT_SETS),
        "stable": Flag(),
        "tracks_speed": Flag(),
    }

    def __init__(self, plant: Any = None, *, Ac: ArrayLike | None = None, Bc: ArrayLike | None = None,
                 Cc: ArrayLike | None = None, Dc: ArrayLike | None = None, u0: ArrayLike | None = None,
                 Aw: ArrayLike | None = None, drives: str = "F_T+beta", file: str | None = None,
                 system: Any = None, stable: bool | None = None, tracks_speed: bool = False,
                 dt: float | None = None, limits: InputLimits | dict[str, float] | None = None) -> None:
        self.plant, self.Ac, self.Bc, self.Cc, self.Dc, self.u0, self.Aw = plant, Ac, Bc, Cc, Dc, u0, Aw
        self.file, self.system, self.stable = file, system, stable
        self._dt_given = dt
        self.drives = check_declared(self, "drives", drives)
        self.limits = limits
        self.limits_ = as_limits(limits)
        check_declared(self, "tracks_speed", tracks_speed)
        self.tracks_speed = tracks_speed
        self.speed_note = ("declared by its design (tracks_speed = true)" if tracks_speed
                           else "not declared to follow a speed command (tracks_speed = false)")
        check_declared(self, "stable", stable)
        mats, given_dt = self._source()
        self.dt = check_dt(given_dt if given_dt is not None else 0.01)  # stored resolved: get_params gives it
        self.form_ = self._form(mats)
        model, _ = plant_model(plant)
        try:  # every entry is bounded, but their products with the plant's may still not be
            with np.errstate(over="raise", invalid="raise"):
                self.poles_, self.regulated_poles_, self.unregulated_ = loop_poles(model.discretize(self.dt),
                                                                                    self.form_)
        except (FloatingPointError, np.linalg.LinAlgError) as exc:
            raise SettingError(f"the realization (Ac, Bc, Cc, Dc) overflows in the closed loop ({exc}): scale or "
                               "balance it") from None
        if not np.all(np.isfinite(self.poles_)):
            raise SettingError("the realization (Ac, Bc, Cc, Dc) gives non-finite closed-loop poles: scale or "
                               "balance it")
        self.reset()

    def _source(self) -> tuple[dict[str, Any], float | None]:
        """The matrices from exactly one of: the matrix settings, ``file``, ``system``; and the dt."""
        given = [k for k in MATRIX_KEYS if getattr(self, k) is not None]
        sources = [s for s, on in (("matrices", bool(given)), ("file", self.file is not None),
                                   ("system", self.system is not None)) if on]
        if len(sources) != 1:
            raise ControllerError("give the controller one way: Dc (with Ac, Bc, Cc for a dynamic one), file or "
                                  f"system; got {', '.join(sources) if sources else 'none'}")
        dt = self._dt_given
        if sources == ["matrices"]:
            if self.Dc is None:
                raise ControllerError(f"Dc: missing (given {', '.join(given)}); the feedthrough is required")
            return {k: getattr(self, k) for k in (*MATRIX_KEYS, "u0", "Aw")}, dt
        if sources == ["file"]:
            if not isinstance(self.file, (str, Path)):
                raise ControllerError(f"file = {self.file!r}: expected a path to a .npz or .mat file")
            mats = load_matrices(self.file)
            other = mats.pop("dt", None)
            for k in ("u0", "Aw"):
                if getattr(self, k) is not None:
                    mats[k] = getattr(self, k)
            what = f"file '{self.file}'"
        else:
            sys = self.system
            if not all(hasattr(sys, k) for k in ("A", "B", "C", "D", "dt")):
                raise ControllerError(f"system = {type(sys).__name__}: expected a python-control StateSpace")
            if not sys.dt or sys.dt is True:
                raise ControllerError(f"system has dt = {sys.dt!r}: a discrete system with a numeric sample time is "
                                      "needed (control.c2d(sys, dt) or control.ss(..., dt))")
            mats = {"Ac": sys.A, "Bc": sys.B, "Cc": sys.C, "Dc": sys.D, "u0": self.u0, "Aw": self.Aw}
            other, what = float(sys.dt), "system"
        if other is not None and dt is not None and not np.isclose(float(other), float(dt), rtol=0, atol=1e-12):
            raise ControllerError(f"dt = {dt} s conflicts with the {what}'s dt = {other} s: give one")
        return mats, (dt if dt is not None else other)

    def _form(self, mats: dict[str, Any]) -> DiscreteLinearForm:
        idx = [INPUT_NAMES.index(n) for n in self.drives.split("+")]
        m = len(idx)
        Ac = mats.get("Ac")
        if Ac is None or np.size(Ac) == 0:
            Ac = np.zeros((0, 0))
        try:
            nz = int(np.atleast_2d(np.asarray(Ac, dtype=float)).shape[0]) if np.size(Ac) else 0
        except (TypeError, ValueError):
            raise ControllerError(f"Ac: expected a numeric square matrix, got {Ac!r}") from None
        if nz > MAX_CONTROLLER_STATES:
            raise SettingError(f"Ac has {nz} states: at most {MAX_CONTROLLER_STATES} "
                               "(segctrl.controllers.statespace.MAX_CONTROLLER_STATES)")
        Acm = _shaped("Ac", Ac, (nz, nz))
        Bc = _shaped("Bc", np.zeros((nz, 5)) if mats.get("Bc") is None else mats["Bc"], (nz, 5), (nz, 4))
        Cc = _shaped("Cc", np.zeros((m, nz)) if mats.get("Cc") is None else mats["Cc"], (m, nz))
        Dc = _shaped("Dc", mats["Dc"], (m, 5), (m, 4))
        if nz and (mats.get("Bc") is None or mats.get("Cc") is None):
            raise ControllerError(f"Ac has {nz} states: Bc ({nz} x 5) and Cc ({m} x {nz}) are needed too")
        u0 = np.zeros(2) if mats.get("u0") is None else _shaped("u0", mats["u0"], (1, 2)).reshape(2)
        Aw = np.zeros((nz, 2)) if mats.get("Aw") is None else _shaped("Aw", mats["Aw"], (nz, 2))
        if Bc.shape[1] == 4:
            Bc = np.hstack((Bc, np.zeros((nz, 1))))
        if Dc.shape[1] == 4:
            Dc = np.hstack((Dc, np.zeros((m, 1))))
        if self.stable and nz:
            rho = float(np.max(np.abs(np.linalg.eigvals(Acm))))
            if rho >= 1.0:
                raise ControllerError(f"stable = true, but Ac has an eigenvalue of modulus {rho:.6g} >= 1: the "
                                      "controller is not stable (fix Ac or drop stable)")
        Cfull, Dfull = np.zeros((2, nz)), np.zeros((2, 5))
        Cfull[idx], Dfull[idx] = Cc, Dc
        return DiscreteLinearForm(Acm, Bc, Cfull, Dfull, u0, self.dt, Aw,
                                  meta={"controller": self.name, "drives": self.drives})

    def __reduce__(self) -> tuple[Any, ...]:
        """Pickle as (class, parameters), a python-control ``system`` as its :class:`SystemMatrices`."""
        params = self.get_params()
        sys = params["system"]
        if sys is not None and not isinstance(sys, SystemMatrices):
            params["system"] = SystemMatrices(np.array(sys.A), np.array(sys.B), np.array(sys.C), np.array(sys.D),
                                              float(sys.dt))
        return (rebuild, (type(self), params))

    @classmethod
    def settings_from_table(cls, table: dict[str, Any], ctx: Any) -> dict[str, Any]:
        """The table's settings; ``file`` relative to the design file; ``system`` refused (Python only)."""
        out = super().settings_from_table(table, ctx)
        if "system" in out:
            raise ControllerSettingsError(str(ctx.error("system", "a python-control system is given from Python; "
                                                                  "in a design file use the matrices or file")))
        if "file" in out and not Path(out["file"]).is_absolute():
            source = Path(str(ctx.source))
            if source.suffix:  # a design file: paths are relative to its folder
                out["file"] = str(source.parent / out["file"])
        return out

    def summary(self) -> dict[str, Any]:
        f = self.form_
        poles = np.linalg.eigvals(f.Ac)
        return {"controller": self.name, "dt": self.dt, "drives": self.drives, "n_states": f.n_states,
                "gains": {"Ac": f.Ac.tolist(), "Bc": f.Bc.tolist(), "Cc": f.Cc.tolist(), "Dc": f.Dc.tolist()},
                "u0": f.u0.tolist(), "controller_poles": [{"re": float(p.real), "im": float(p.imag)} for p in poles],
                "unregulated_states": self.unregulated_}
