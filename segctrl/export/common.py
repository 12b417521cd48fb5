"""What every export target shares: the exported name, the controller's linear form, or why there is none."""

from __future__ import annotations

import os
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from segctrl.errors import FileAccessError, ParameterError, SegctrlError
from segctrl.estimation.settings import loop_from_design
from segctrl.io import atomic_write_bytes, check_writable

__all__ = ["NONLINEAR_ESTIMATORS", "ExportError", "c_identifier", "check_out_dir", "encoder_step", "export_name",
           "exportable_controller", "is_sensor_loop", "linear_form_for_export", "write_export"]


class ExportError(SegctrlError, ValueError):
    """A design's controller cannot be exported to the target (the message says which and why)."""


def c_identifier(name: str) -> str:
    """``name`` as a C (and MATLAB) identifier: lower case, ``[a-z0-9_]``, not starting with a digit."""
    ident = re.sub(r"[^0-9a-zA-Z_]", "_", str(name)).lower().strip("_") or "controller"
    return ident if not ident[0].isdigit() else f"c_{ident}"


def export_name(name: str | None, design_name: str) -> tuple[str, list[str]]:
    """The exported files' and symbols' prefix, and a ``warning:`` line when it is not the name given.

    Parameters
    ----------
    name : str or None
        The name asked for (``--name``); None: the design's name.
    design_name : str
        The design's name.

    Returns
    -------
    stem : str
        :func:`c_identifier` of the name.
    warnings : list of str
        One ``"warning: ..."`` line when the stem differs from the name (renamed to a C identifier).

    Raises
    ------
    ParameterError
        An empty ``name``.
    """
    if name is not None and not name.strip():
        raise ParameterError(f"--name {name!r}: empty: give the files' and symbols' prefix (a C identifier: "
                             "lower case letters, digits and _, not starting with a digit), or leave --name out "
                             "for the design's name")
    given = design_name if name is None else name
    stem = c_identifier(given)
    if stem == given:
        return stem, []
    what = "--name" if name is not None else "the design's name"
    return stem, [f"warning: {what} {given!r} is not a C identifier (lower case letters, digits and _, not "
                  f"starting with a digit): the files and symbols are named {stem!r}"]


def check_out_dir(out_dir: str | os.PathLike[str], what: str = "out_dir") -> None:
    """Refuse, before any work, an export folder that is empty or cannot be written.

    Raises
    ------
    ParameterError
        An empty path (it is not taken for the current folder: give '.' for that).
    FileAccessError
        A path that cannot be written (:func:`segctrl.io.check_writable`).
    """
    if not os.fspath(out_dir).strip():
        raise ParameterError(f"{what} {os.fspath(out_dir)!r}: empty: give the folder to write into (created if "
                             "missing; '.' for the current folder)")
    check_writable(out_dir, what, folder=True)


def write_export(out_dir: str | os.PathLike[str], files: Mapping[str, str | bytes], *,
                 force: bool = False) -> list[str]:
    """Write an export's files into ``out_dir`` (each atomically), never over a file it did not write.

    A file already there with the same content is left as it is; one with other content (the
    user's own file, or an earlier export of other settings) is not overwritten unless ``force``:
    every file is checked before the first is written, so a refused export writes nothing.

    Parameters
    ----------
    out_dir : path
        The folder (created if missing).
    files : mapping
        ``{relative path: text or bytes}``.
    force : bool
        Replace files that differ (``--force``).

    Returns
    -------
    list of str
        The paths of the export's files (written, or already there as they are).

    Raises
    ------
    FileAccessError
        A file that differs and no ``force`` (naming it and how many more), or a path that cannot be
        written (a folder there, a file on its way).
    """
    out = Path(out_dir)
    data = {fname: text.encode("utf-8") if isinstance(text, str) else bytes(text) for fname, text in files.items()}
    same: set[str] = set()
    differ = []
    for fname, content in data.items():
        path = out / fname
        check_writable(path, "file")  # a folder there, a file on its way: before the first file is written
        if not (path.exists() or path.is_symlink()):
            continue
        try:
            unchanged = path.read_bytes() == content
        except OSError:
            unchanged = False
        if unchanged:
            same.add(fname)
        else:
            differ.append(path)
    if differ and not force:
        more = f" (and {len(differ) - 1} more of the export's files)" if len(differ) > 1 else ""
        raise FileAccessError(f"file '{differ[0]}'{more} exists and is not what this export writes (a file it did "
                              "not write, or an earlier export of other settings): not overwritten; use --force to "
                              "replace it, or choose another --out")
    written = []
    for fname, content in data.items():
        if fname not in same:
            atomic_write_bytes(out / fname, content)
        written.append(str(out / fname))
    return written


def linear_form_for_export(controller: Any, target: str) -> Any:
    """The controller's :class:`~segctrl.controllers.base.DiscreteLinearForm`, or an ExportError saying why not.

    Parameters
    ----------
    controller : Controller
    target : str
        What it is exported to ("c", "matlab"), for the message.
    """
    form = controller.linear_form()
    if form is None:
        raise ExportError(f"controller {controller.name!r} cannot be exported to {target}: it has no discrete linear "
                          "state-space (it solves an optimization problem at every sample); export a linear "
                          "controller, or its LQR fallback as a statespace design")
    return form


#: Why a loop on an estimator without a linear form has no export, by estimator type.
NONLINEAR_ESTIMATORS: dict[str, str] = {
    "ekf": "the extended Kalman filter is not linear: it integrates the nonlinear plant over each sample, "
           "relinearizes it and the accelerometer's trigonometric model about every new estimate and "
           "updates its covariance, so the loop has no fixed discrete state-space to write",
}


def is_sensor_loop(controller: Any) -> bool:
    """Whether the controller measures through sensors (a loop on an estimator)."""
    return controller.sensors() is not None


def encoder_step(controller: Any) -> float | None:
    """Wheel travel per encoder count (m) of a loop on the sensors (its sensors on its estimator's wheel); None
    for a controller on the states."""
    if not is_sensor_loop(controller):
        return None
    step = controller.encoder_step()
    if step is None:
        raise ExportError(f"controller {controller.name!r} measures through the sensors but its estimator names no "
                          "wheel radius: the encoder's travel per count is unknown")
    return float(step)


def check_no_time_limit(ctrl: Any) -> None:
    """ExportError for an MPC with a wall-clock ``time_limit``: a generated C step has no clock."""
    if ctrl.settings.time_limit_s > 0:
        raise ExportError(f"time_limit = {ctrl.settings.time_limit_s} s: the C step has no wall-clock limit; remove it")


def law_warnings(ctrl: Any) -> list[str]:
    """``warning:`` lines for what an export of ``ctrl`` leaves out: a pushback it carries
    (:meth:`~segctrl.controllers.base.Controller.pushback`) runs around its law in segctrl's engine,
    not in the exported balance law."""
    if ctrl.pushback() is None:
        return []
    return [f"warning: controller {ctrl.name!r} carries a pushback ([controller.pushback]); the export writes its "
            "balance law without it (the tilt-back runs in segctrl's engine only): the firmware must add it"]


def exportable_controller(design: Any, target: str) -> Any:
    """The design's controller for export: with its ``[estimator]``, the loop on the sensors.

    A linear controller on a linear estimator (Kalman, complementary) is one
    :class:`~segctrl.controllers.base.DiscreteLinearForm` on w = [encoder, gyro, accel_t, accel_n,
    speed_command] and is exported as such; a loop that is not linear is refused with the reason
    (an ExportError naming the design, the estimator and why).
    """
    ctrl = loop_from_design(design)
    if not is_sensor_loop(ctrl) or ctrl.linear_form() is not None:
        return ctrl
    spec = design.section("estimator")
    kind = spec.type if spec is not None else "?"
    why = NONLINEAR_ESTIMATORS.get(kind)
    if why is None:  # a linear estimator: the controller is what is not linear
        why = (f"controller {ctrl.name!r} has no discrete linear state-space, so the loop is not one linear "
               "system; its C export takes the states, not the sensors")
    raise ExportError(f"design '{design.name}': [estimator] type = {kind!r}: the loop on the sensors cannot be "
                      f"exported to {target}: {why}")
