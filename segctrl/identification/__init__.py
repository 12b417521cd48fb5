"""Grey-box identification of the transporter's physical parameters from a ride log.

:func:`identify` fits chosen ``[transporter]`` parameters of the nonlinear plant to a log of
the inputs the vehicle applied and what its sensors measured (prediction-error estimation by
multiple shooting, casadi with IPOPT), with honest error bars; see :mod:`.fit`. The log is read
by :func:`read_log` (:mod:`.log`). casadi is imported only when a fit runs.

Which parameters need which excitation (measured: 20 s rides on designs/lqg.toml, an 80 kg rider
with his COM at 0.9 m, noise seed 3; widths of the 95 % intervals without -> with the 20 N thrust
dither of ``segctrl simulate --excite 20``, :attr:`segctrl.simulate.scenario.Scenario.thrust_dither`;
measured with the fit over free intervals at the encoder's readings, before the chained fit at its
count edges, whose intervals are narrower):

================================  ====================  =======================
parameter (fitted with)           standing still        riding (``--rider``)
================================  ====================  =======================
rider_mass (com_height)           4.0 -> 2.3 kg         0.96 -> 0.87 kg
com_height (rider_mass)           0.047 -> 0.020 m      0.048 -> 0.022 m
rider_inertia (mass, com)         0.43 -> 0.20 kg m^2   0.61 -> 0.24 kg m^2
base_mass (the rider known)       0.46 -> 0.25 kg       0.48 -> 0.28 kg
wheel_inertia (the rider known)   0.007 -> 0.004        0.008 -> 0.004 kg m^2
both base_mass and wheel_inertia  not identifiable      not identifiable
================================  ====================  =======================

Every parameter above comes out ``identifiable`` in each case (the sensor noise alone moves the loop),
but the pitch parameters (com_height, rider_inertia) need the thrust dither: it halves their
intervals, riding or not; the rider's speed changes are what pin the masses (rider_mass four times
narrower riding than standing). Only M + Io/R^2 + Mu is seen of the base and wheels: base_mass and
wheel_inertia are identifiable one at a time, the other known (fitted together, wheel_inertia is
rank-deficient with either excitation).
"""

from __future__ import annotations

from segctrl._lazy import lazy_getattr as _lazy_getattr

__all__ = ["DEFAULT_BOUNDS", "IdentificationResult", "RideLog", "identify", "read_log"]

_LAZY: dict[str, str] = {
    "DEFAULT_BOUNDS": "segctrl.identification.fit",
    "IdentificationResult": "segctrl.identification.fit",
    "identify": "segctrl.identification.fit",
    "RideLog": "segctrl.identification.log",
    "read_log": "segctrl.identification.log",
}

__getattr__ = _lazy_getattr(__name__, _LAZY)
