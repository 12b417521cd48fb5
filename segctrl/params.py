"""Physical parameters of the transporter, as a frozen, validated value.

The defaults are the report's (Figure 12, "Base and Derived Constants Used in
Simulink Model"). Field names map to the report's symbols as follows:

==================  ==========  ===========  ===========================================
field               symbol      default      meaning
==================  ==========  ===========  ===========================================
``base_mass``       M           35 kg        wheel-base subsystem incl. both wheels
``rider_mass``      Mu          51.5 kg      rider (50 kg) plus handlebar (1.5 kg)
``wheel_inertia``   (I_O)_w     0.02 kg m²   wheel inertia about the axle O
``rider_inertia``   (I_G)_u     20 kg m²     rider-handlebar inertia about its COM G
``wheel_radius``    R           0.127 m      wheel radius
``gravity``         g           9.81 m/s²    gravitational acceleration
``com_height``      L_G         1.0 m        distance from the axle O to the COM G
==================  ==========  ===========  ===========================================

A variant (one Monte Carlo sample, one ``--set``) is made with
:meth:`TransporterParams.replace`, which validates again.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields
from typing import Any, Self

from segctrl.errors import ParameterError
from segctrl.validation import Interval, check_known

__all__ = ["PARAMETER_BOUNDS", "PARAMETER_CONSTRAINTS", "PARAMETER_DOCS", "BatchParams", "DerivedConstants",
           "TransporterParams", "parse_assignments"]

#: Per-field documentation: (report symbol, unit, description).
PARAMETER_DOCS: dict[str, tuple[str, str, str]] = {
    "base_mass": ("M", "kg", "wheel-base mass including the wheels"),
    "rider_mass": ("Mu", "kg", "rider plus handlebar mass"),
    "wheel_inertia": ("Io_w", "kg*m^2", "wheel inertia about the axle"),
    "rider_inertia": ("Ig_u", "kg*m^2", "rider-handlebar inertia about its COM"),
    "wheel_radius": ("R", "m", "wheel radius"),
    "gravity": ("g", "m/s^2", "gravitational acceleration"),
    "com_height": ("Lg", "m", "axle-to-rider-COM distance"),
}

#: Physical range of each field: (low, high) in its unit, both included. Wide enough for every
#: transporter of this class and for textbook variants, narrow enough to refuse a value that cannot
#: be a transporter (``rider_mass = 1e-300`` or ``1e308``: the dynamics then overflow):
#:
#: - base_mass 1-500 kg: a Ninebot S Max is about 22 kg, a Segway PT i2 about 48 kg;
#: - rider_mass 0.1-500 kg: from the handlebar alone (the report's 1.5 kg) to beyond any rider
#:   (transporters carry 100-120 kg);
#: - wheel_inertia 1e-6-10 kg m^2 and rider_inertia 1e-3-200 kg m^2: the report's 0.02 and 20 kg m^2,
#:   three or more decades either way;
#: - wheel_radius 0.02-1 m: hub-motor wheels are 0.1-0.25 m (the report's 0.127 m);
#: - gravity 0.1-30 m/s^2: from small moons to beyond Jupiter's 24.8 m/s^2;
#: - com_height 0.05-3 m: the rider's COM above the axle (the report's 1.0 m).
PARAMETER_BOUNDS: dict[str, tuple[float, float]] = {
    "base_mass": (1.0, 500.0),
    "rider_mass": (0.1, 500.0),
    "wheel_inertia": (1e-6, 10.0),
    "rider_inertia": (1e-3, 200.0),
    "wheel_radius": (0.02, 1.0),
    "gravity": (0.1, 30.0),
    "com_height": (0.05, 3.0),
}

#: The allowed range of each field (:data:`PARAMETER_BOUNDS`, in its unit).
PARAMETER_CONSTRAINTS: dict[str, Interval] = {
    name: Interval(*PARAMETER_BOUNDS[name], unit=unit) for name, (_, unit, _) in PARAMETER_DOCS.items()
}


class _Derived:
    """Derived constants of the report's section 3.4, for scalar or array fields."""

    __slots__ = ()
    base_mass: Any
    rider_mass: Any
    wheel_inertia: Any
    rider_inertia: Any
    wheel_radius: Any
    gravity: Any
    com_height: Any

    @property
    def a1(self) -> float:
        """Effective translational mass M + Io_w/R^2 + Mu (kg); report's A and C_1."""
        return self.base_mass + self.wheel_inertia / self.wheel_radius**2 + self.rider_mass

    @property
    def coupling(self) -> float:
        """Mu*Lg (kg m); report's B = D (coefficients C_2 and C_5 at the upright)."""
        return self.rider_mass * self.com_height

    @property
    def pitch_inertia(self) -> float:
        """Mu*Lg^2 + Ig_u, rider inertia about the axle (kg m^2); report's C = C_4."""
        return self.rider_mass * self.com_height**2 + self.rider_inertia

    @property
    def gravity_torque(self) -> float:
        """Mu*Lg*g (N m/rad); report's E."""
        return self.rider_mass * self.com_height * self.gravity

    @property
    def axle_pitch_inertia(self) -> float:
        """Mass-matrix entry c = (Mu*Lg)*Lg + Ig_u (kg m^2) of the nonlinear plants.

        The same quantity as :attr:`pitch_inertia`, in the order the simulators have always
        computed it (it may differ from it in the last bit; kept so that simulations stay
        bit-identical).
        """
        return self.coupling * self.com_height + self.rider_inertia

    @property
    def total_mass(self) -> float:
        """M + Mu, base and rider (kg)."""
        return self.base_mass + self.rider_mass

    @property
    def total_weight(self) -> float:
        """(M + Mu)*g, weight of base and rider (N)."""
        return self.total_mass * self.gravity

    @property
    def mass_matrix_det(self) -> float:
        """Determinant a1*C - (Mu*Lg)^2 of the upright mass matrix (kg^2 m^2)."""
        return self.a1 * self.pitch_inertia - self.coupling**2


#: The derived constants for any fields (floats, arrays, casadi symbols): a base for symbolic parameter sets.
DerivedConstants = _Derived


class ValueFields:
    """Validation, variants and plain-dict views shared by the frozen parameter dataclasses.

    Subclasses are frozen dataclasses; ``_kind`` names them in error messages and
    ``_constraints`` maps every field to the :class:`~segctrl.validation.Interval` its
    value must lie in (checked, and stored as the checked float, at construction).
    Constraints between fields go in :meth:`_check_relations`.
    """

    __slots__ = ()
    _kind = "parameter"
    _constraints: Mapping[str, Interval] = {}

    def __post_init__(self) -> None:
        for f in fields(self):  # type: ignore[arg-type]
            object.__setattr__(self, f.name, self._constraints[f.name].check(f.name, getattr(self, f.name)))
        self._check_relations()

    def _check_relations(self) -> None:
        """Constraints between fields (none by default); raise ParameterError naming them."""

    def replace(self, **changes: Any) -> Any:
        """Return a validated copy with some fields changed.

        Raises
        ------
        ParameterError
            For an unknown field name (with the closest valid one) or a bad value.
        """
        check_known(changes, self.names(), what=self._kind)
        return dataclasses.replace(self, **changes)  # type: ignore[type-var]

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> Any:
        """Build from a mapping of field names, rejecting unknown keys."""
        return cls().replace(**dict(values))

    @classmethod
    def names(cls) -> tuple[str, ...]:
        """Field names, in declaration order."""
        return tuple(f.name for f in fields(cls))  # type: ignore[arg-type]

    @classmethod
    def kind(cls) -> str:
        """What the class's values are called in error messages (e.g. ``"parameter"``)."""
        return cls._kind

    @classmethod
    def constraints(cls) -> Mapping[str, Interval]:
        """Every field's :class:`~segctrl.validation.Interval` (its unit and allowed range), by name."""
        return dict(cls._constraints)

    def to_dict(self) -> dict[str, float]:
        """Field values as a plain dict (JSON-ready)."""
        return {name: getattr(self, name) for name in self.names()}


@dataclass(frozen=True, slots=True)
class TransporterParams(ValueFields, _Derived):
    """Parameters of the planar wheeled inverted pendulum (report section 3.2).

    Parameters
    ----------
    base_mass : float
        M, wheel-base mass including both wheels (kg).
    rider_mass : float
        Mu, rider-handlebar mass (kg).
    wheel_inertia : float
        (I_O)_w, wheel inertia about the axle (kg m^2).
    rider_inertia : float
        (I_G)_u, rider-handlebar inertia about its centre of mass G (kg m^2).
    wheel_radius : float
        R, wheel radius (m).
    gravity : float
        g, gravitational acceleration (m/s^2).
    com_height : float
        L_G, distance from the axle O to G (m).

    Raises
    ------
    ParameterError
        If any value is not a finite number > 0; the message names the field.
    """

    base_mass: float = 35.0
    rider_mass: float = 51.5
    wheel_inertia: float = 0.02
    rider_inertia: float = 20.0
    wheel_radius: float = 0.127
    gravity: float = 9.81
    com_height: float = 1.0

    _constraints = PARAMETER_CONSTRAINTS


def _number_or_text(text: str) -> Any:
    try:
        return float(text)
    except ValueError:
        return text


def _is_nan(text: str) -> bool:
    v = _number_or_text(text)
    return isinstance(v, float) and math.isnan(v)


def parse_assignments(items: list[str] | tuple[str, ...]) -> dict[str, float]:
    """Parse ``NAME=VALUE`` strings (the CLI's ``--set``) into a dict.

    A NaN is refused here for a transporter parameter (with its range); for any other name it
    is passed on, for the declaration of that name to refuse where the value is applied.

    Raises
    ------
    ParameterError
        If an item has no ``=``, or its value is not a number.
    """
    out: dict[str, float] = {}
    for item in items:
        if "=" not in item:
            raise ParameterError(f"assignment '{item}': expected NAME=VALUE, e.g. rider_mass=80")
        name, _, text = item.partition("=")
        name = name.strip()
        text = text.strip()
        if _is_nan(text):
            known = PARAMETER_CONSTRAINTS.get(name)
            if known is not None:  # say the parameter's range, not only "must be finite"
                known.parse(name, text)
            # another layer's name (a plant parameter): its own declaration refuses NaN with its
            # range when the value is applied (segctrl.plant.registry.apply_assignments)
            out[name] = math.nan
            continue
        out[name] = Interval(finite=False).parse(name, text)
    return out


class BatchFields:
    """What the batch parameter classes share: one array of shape (n,) per field of ``_item``.

    ``_item`` is the scalar parameter class (a :class:`ValueFields` dataclass) whose fields
    the batch holds.
    """

    __slots__ = ()
    _item: type[ValueFields]

    @classmethod
    def _check_names(cls, arrays: Mapping[str, Any]) -> None:
        """Every field of ``_item`` given, and nothing else (the closest name suggested)."""
        names = cls._item.names()
        missing = set(names) - set(arrays)
        if missing:
            raise ParameterError(f"{cls.__name__}: missing fields {sorted(missing)}")
        check_known(arrays, names, what=cls._item.kind())

    @classmethod
    def stack(cls, items: Sequence[Any]) -> Self:
        """Stack a sequence of ``_item`` values into arrays of shape (n,)."""
        import numpy as np

        return cls(**{n: np.array([getattr(p, n) for p in items]) for n in cls._item.names()})


class BatchParams(BatchFields, _Derived):
    """Parameters of a batch of transporters, each field an array of shape (n,).

    Built with :meth:`stack`; the plant's fast path broadcasts over it exactly as
    over a scalar :class:`TransporterParams`, so a Monte Carlo chunk is one call.

    Attributes
    ----------
    base_mass, rider_mass, wheel_inertia, rider_inertia, wheel_radius, gravity, \
com_height : ndarray of shape (n,)
        As in :class:`TransporterParams` (kg, kg, kg m^2, kg m^2, m, m/s^2, m).
    """

    __slots__ = tuple(PARAMETER_DOCS)
    _item = TransporterParams

    def __init__(self, **arrays: Any) -> None:
        import numpy as np

        self._check_names(arrays)
        for name, value in arrays.items():
            arr = np.asarray(value, dtype=float)
            if not np.all(np.isfinite(arr)) or np.any(arr <= 0):  # whole-array test first: batches are large
                PARAMETER_CONSTRAINTS[name].check(name, arr[~(np.isfinite(arr) & (arr > 0))].ravel()[0].item())
            object.__setattr__(self, name, arr)

    def __len__(self) -> int:
        return int(self.base_mass.shape[0]) if self.base_mass.ndim else 1

    def __getitem__(self, i: int) -> TransporterParams:
        return TransporterParams(**{n: float(getattr(self, n)[i]) for n in PARAMETER_DOCS})

