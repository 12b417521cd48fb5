"""Compile generated C with the system C compiler and load it with ctypes.

The compiler is ``$CC`` if set (a CC that names no program is refused, never replaced), else
the first of ``cc``, ``gcc``, ``clang`` on the PATH.
Every build goes to its own new folder, so a second build in the same process loads a new
library (the dynamic loader caches by path).
"""

from __future__ import annotations

import ctypes
import os
import shutil
import subprocess
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from segctrl.export.c_mpc import MPC_W_FIELDS
from segctrl.export.c_parts import INT_FIELDS, U_FIELDS, W_FIELDS
from segctrl.export.common import ExportError

__all__ = ["STRICT_FLAGS", "CompiledController", "CompilerError", "compile_shared", "find_compiler", "section_sizes",
           "text_size"]

#: The flags the generated code must compile clean with.
STRICT_FLAGS = ("-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic")
#: No contraction of a * b + c into a fused multiply-add: the same rounding as numpy's separate operations.
FP_FLAGS = ("-ffp-contract=off",)


class CompilerError(ExportError):
    """No C compiler, or the generated code did not compile (the message has the compiler's first line)."""


def find_compiler() -> str:
    """Path of the C compiler: ``$CC`` if set (not empty), else the first of cc, gcc, clang on the PATH.

    Raises
    ------
    CompilerError
        ``$CC`` names no program (it is never replaced by the system's compiler: one line naming CC
        and its value), or there is no compiler (naming what was tried).
    """
    env = os.environ.get("CC", "")
    if env.strip():
        path = shutil.which(env)
        if path:
            return path
        spaced = " (CC names one program here, without options)" if len(env.split()) > 1 else ""
        raise CompilerError(f"CC = {env!r}: no such C compiler (not an executable file, nor a program on the "
                            f"PATH){spaced}: set CC to an installed compiler, or unset it to use the system's "
                            "(cc, gcc or clang)")
    tried = ["cc", "gcc", "clang"]
    for cand in tried:
        path = shutil.which(cand)
        if path:
            return path
    raise CompilerError(f"no C compiler found (tried {', '.join(tried)} on the PATH): install one "
                        "(e.g. apt install gcc) or set CC")


def _run(cmd: list[str], cc: str) -> None:
    try:
        res = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    except (OSError, subprocess.TimeoutExpired) as exc:
        raise CompilerError(f"{cc} could not be run: {exc}") from None
    if res.returncode != 0:
        first = next((ln for ln in res.stderr.splitlines() if "error" in ln), res.stderr.strip()[:300])
        raise CompilerError(f"{Path(cc).name} failed on the generated code: {first}")


def compile_shared(sources: list[Path], out: Path, *, compiler: str | None = None,
                   extra: tuple[str, ...] = (), vendored: list[Path] | None = None) -> Path:
    """Compile ``sources`` (with :data:`STRICT_FLAGS`) and ``vendored`` (a third party's generated
    sources, e.g. OSQP's: -std=c99 only) at -O2 into the shared library ``out``."""
    cc = compiler or find_compiler()
    objects: list[str] = []
    for src, flags in [(s, STRICT_FLAGS) for s in sources] + [(s, ("-std=c99",)) for s in (vendored or [])]:
        obj = out.parent / f"{src.stem}.{len(objects)}.o"
        _run([cc, *flags, *FP_FLAGS, "-O2", "-fPIC", *extra, "-c", "-o", str(obj), str(src)], cc)
        objects.append(str(obj))
    _run([cc, "-shared", "-o", str(out), *objects, "-lm"], cc)
    return out


def text_size(obj_or_lib: Path) -> int | None:
    """Bytes of .text of an object file or library (``size``), None when ``size`` is missing."""
    sizes = section_sizes([obj_or_lib])
    return None if sizes is None else sizes["text"]


def section_sizes(paths: list[Path], tool: str = "size") -> dict[str, int] | None:
    """The columns of ``size`` (Berkeley format) summed over object files or libraries: bytes of
    ``text`` (code and read-only data), ``data``, ``bss`` and ``ram`` (data + bss); None when the
    tool is missing or fails.

    Parameters
    ----------
    paths : list of Path
        Object files or libraries.
    tool : str
        The ``size`` program (e.g. ``arm-none-eabi-size`` for a cross build).
    """
    exe = shutil.which(tool)
    if exe is None:
        return None
    res = subprocess.run([exe, *map(str, paths)], capture_output=True, text=True, timeout=60)
    if res.returncode != 0:
        return None
    rows = [ln.split() for ln in res.stdout.strip().splitlines()[1:]]
    if len(rows) != len(paths):
        return None
    text, data, bss = (sum(int(r[i]) for r in rows) for i in range(3))
    return {"text": text, "data": data, "bss": bss, "ram": data + bss}


class CompiledController:
    """A generated controller library compiled and loaded: ``reset``, ``step``, ``replay``.

    Parameters
    ----------
    files : dict
        ``{file name: text}`` from :func:`segctrl.export.c_linear.generate_c` (its ``NAME.c`` and
        ``NAME.h``).
    name : str
        The library's prefix.
    precision : {"double", "single"}
    input_fields : tuple of str, optional
        The ``NAME_input`` fields in order (:func:`segctrl.export.c_linear.input_fields`); by default
        the states and the speed command (and the rider's lean for the MPC).
    encoder_step : float, optional
        Wheel travel per count (m) of a loop on the sensors, whose first field is the encoder's count:
        :meth:`step` and :meth:`replay` take the sensor model's reading (m) and pass its count.

    Attributes
    ----------
    object_sizes, export_sizes, library_sizes : dict or None
        :func:`section_sizes` (bytes of text, data, bss, ram) of ``NAME.o`` alone (-O2, strict flags),
        of all the export's objects as compiled into the library (a generated solver's included, the
        SIL harness not), and of the shared library; ``object_text_bytes`` and ``library_text_bytes``
        are the first's and the last's text.
    """

    def __init__(self, files: dict[str, str], name: str, precision: str = "double",
                 input_fields: tuple[str, ...] | None = None, encoder_step: float | None = None) -> None:
        self.name, self.precision = name, precision
        self.encoder_step = None if encoder_step is None else float(encoder_step)
        if input_fields and set(input_fields) & set(INT_FIELDS) and self.encoder_step is None:
            raise ExportError("encoder_step = None: the library reads the encoder's count; give the wheel travel "
                              "per count (m)")
        self.folder = Path(tempfile.mkdtemp(prefix=f"segctrl-{name}-"))
        for fname, text in files.items():
            (self.folder / fname).parent.mkdir(parents=True, exist_ok=True)
            (self.folder / fname).write_text(text, encoding="utf-8")
        osqp = self.folder / "osqp"
        vendored = sorted(osqp.rglob("*.c")) if osqp.is_dir() else []
        vendored += sorted(self.folder.glob("*_casadi.c"))  # casadi's generated solver (the nonlinear MPC)
        includes = tuple(f"-I{d}" for d in (osqp, osqp / "inc" / "public", osqp / "inc" / "private")) \
            if osqp.is_dir() else ()
        # an MPC's input has the rider's lean (its header declares it), a linear controller's not
        mpc = " rider_lean;" in files.get(f"{name}.h", "")
        self.input_fields = tuple(input_fields) if input_fields else (MPC_W_FIELDS if mpc or vendored else W_FIELDS)
        real = "double" if precision == "double" else "float"
        harness = self.folder / f"{name}_replay.c"
        harness.write_text(
            f'#include "{name}.h"\n'
            f"/* SIL harness: reset, then one step per input (the timing loop runs in C). */\n"
            f"void {name}_replay(const {name}_input *in, {name}_output *out, long n);\n"
            f"void {name}_replay(const {name}_input *in, {name}_output *out, long n)\n"
            "{\n    long k;\n"
            f"    {name}_reset();\n"
            f"    for (k = 0; k < n; ++k) {name}_step(&in[k], &out[k]);\n}}\n", encoding="utf-8")
        self.library = compile_shared([self.folder / f"{name}.c", harness], self.folder / f"lib{name}.so",
                                      extra=includes, vendored=vendored)
        self._includes = includes
        # the export's own objects (its step library and any generated solver's), the SIL harness left out
        objects = sorted(p for p in self.folder.glob("*.o") if not p.name.startswith(f"{name}_replay."))
        self.export_sizes = section_sizes(objects) if objects else None
        self.object_sizes = self._object_size()
        self.object_text_bytes = None if self.object_sizes is None else self.object_sizes["text"]
        self.library_sizes = section_sizes([self.library])
        self.library_text_bytes = None if self.library_sizes is None else self.library_sizes["text"]
        ctype = ctypes.c_double if real == "double" else ctypes.c_float
        self.Input = type(f"{name}_input", (ctypes.Structure,),
                          {"_fields_": [(f, ctypes.c_int32 if f in INT_FIELDS else ctype) for f in self.input_fields]})
        self.Output = type(f"{name}_output", (ctypes.Structure,), {"_fields_": [(f, ctype) for f in U_FIELDS]})
        lib = ctypes.CDLL(str(self.library))
        self._lib = lib
        self._init, self._reset = getattr(lib, f"{name}_init"), getattr(lib, f"{name}_reset")
        self._step = getattr(lib, f"{name}_step")
        self._step.argtypes = [ctypes.POINTER(self.Input), ctypes.POINTER(self.Output)]
        self._replay = getattr(lib, f"{name}_replay")
        self._replay.argtypes = [ctypes.POINTER(self.Input), ctypes.POINTER(self.Output), ctypes.c_long]
        self._in, self._out = self.Input(), self.Output()
        self._init()

    def _object_size(self) -> dict[str, int] | None:
        obj = self.folder / f"{self.name}.o"
        try:
            cc = find_compiler()
            subprocess.run([cc, *STRICT_FLAGS, "-O2", *self._includes, "-c", "-o", str(obj),
                            str(self.folder / f"{self.name}.c")],
                           capture_output=True, check=True, timeout=120)
        except (ExportError, OSError, subprocess.SubprocessError):
            return None
        return section_sizes([obj])

    def counter(self, what: str) -> int | None:
        """A counter the library exports as ``NAME_<what>()`` (the MPCs: ``fallbacks``, ``retries``), or None."""
        try:
            fn = getattr(self._lib, f"{self.name}_{what}")
        except AttributeError:
            return None
        fn.restype = ctypes.c_long
        return int(fn())

    def reset(self) -> None:
        """The library's ``NAME_reset``."""
        self._reset()

    def step(self, w: Any, lean: float = 0.0) -> tuple[float, float]:
        """One ``NAME_step`` from w = the measurement (the states, or the sensor vector of a loop on an
        estimator) and the speed command (and the rider's lean, rad, for a controller that reads it);
        returns (F_T, beta)."""
        i = self._in
        for f, v in zip(self.input_fields[:5], w[:5], strict=True):
            setattr(i, f, self._count(v) if f in INT_FIELDS else float(v))
        if len(self.input_fields) > 5:
            i.rider_lean = float(lean)
        self._step(ctypes.byref(i), ctypes.byref(self._out))
        return self._out.F_T, self._out.beta

    def _count(self, reading: Any) -> Any:
        """The encoder count(s) of reading(s) in m: exact, or an ExportError (a reading off the count grid)."""
        q = self.encoder_step
        r = np.asarray(reading, dtype=float)
        counts = np.rint(r / q)
        bad = np.isfinite(r) & (counts * q != r)
        if np.any(bad) or np.any(np.abs(counts[np.isfinite(r)]) >= 2.0 ** 31):
            first = float(r[bad][0]) if np.any(bad) else float(np.max(np.abs(r)))
            raise ExportError(f"encoder reading {first!r} m: not a whole number of counts of {q!r} m within int32")
        counts = np.where(np.isfinite(r), counts, 0.0).astype(np.int32)
        return int(counts) if counts.ndim == 0 else counts

    def replay(self, W: Any) -> tuple[Any, float]:
        """Reset, then step through the rows of W (n, 5 or 6) in one C call; (outputs (n, 2), seconds).

        The rows, cut or padded with zeros to the input's fields (the rider's lean, column 5, only for
        the MPC), fill a ``NAME_input`` array in the struct's own layout (the encoder's column, in m,
        as its count).
        """
        dtype = np.float64 if self.precision == "double" else np.float32
        W = np.asarray(W, dtype=float)
        nf = len(self.input_fields)
        if W.shape[1] < nf:
            W = np.hstack((W, np.zeros((W.shape[0], nf - W.shape[1]))))
        W = W[:, :nf]  # a linear controller's input has no rider lean
        ins = np.zeros(W.shape[0], dtype=np.dtype(self.Input))  # the struct's layout (an int32 count, reals)
        for j, f in enumerate(self.input_fields):
            ins[f] = self._count(W[:, j]) if f in INT_FIELDS else W[:, j]
        outs = np.zeros((ins.shape[0], 2), dtype=dtype)
        t0 = time.perf_counter_ns()
        self._replay(ins.ctypes.data_as(ctypes.POINTER(self.Input)), outs.ctypes.data_as(ctypes.POINTER(self.Output)),
                     ins.shape[0])
        elapsed = (time.perf_counter_ns() - t0) * 1e-9
        return outs.astype(float), elapsed

    def cleanup(self) -> None:
        """Remove the build folder (the loaded library stays usable on POSIX)."""
        shutil.rmtree(self.folder, ignore_errors=True)
