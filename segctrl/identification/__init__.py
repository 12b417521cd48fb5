"""Grey-box identification of the transporter's physical parameters from a ride log.

:func:`identify` fits chosen ``[transporter]`` parameters of the nonlinear plant to a log of
the inputs the vehicle applied and what its sensors measured (prediction-error estimation by
multiple shooting, casadi with IPOPT), with honest error bars; see :mod:`.fit`. The log is read
by :func:`read_log` (:mod:`.log`). casadi is imported only when a fit runs.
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
