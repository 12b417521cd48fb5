"""A generated C library built for a microcontroller: a Cortex-M4F with its single-precision FPU.

:func:`cortex_m4f_sizes` compiles every C file of an export (the step library and, for the
exports around a third party's generated solver, its sources) with Debian's
``gcc-arm-none-eabi`` (:data:`M4F_FLAGS`: ``-mcpu=cortex-m4 -mthumb -mfloat-abi=hard
-mfpu=fpv4-sp-d16 -Os``) into objects, and sums their sections with ``arm-none-eabi-size``:
``text`` is the flash (code and read-only data), ``ram`` the ``.data`` + ``.bss`` the library's
static state and workspace take. Objects only (nothing is linked): the C library's own functions
(``sqrt``, ``hypot``, soft-float double arithmetic where the library computes in double) come on
top from the toolchain's libraries.
"""

from __future__ import annotations

import shutil
import subprocess
import tempfile
from pathlib import Path
from typing import Any

from segctrl.export.build import section_sizes

__all__ = ["M4F_FLAGS", "arm_compiler", "cortex_m4f_sizes"]

#: The Cortex-M4F build: thumb code, hard-float ABI on the single-precision FPU, optimised for size.
M4F_FLAGS = ("-mcpu=cortex-m4", "-mthumb", "-mfloat-abi=hard", "-mfpu=fpv4-sp-d16", "-Os")
_CC, _SIZE = "arm-none-eabi-gcc", "arm-none-eabi-size"


def arm_compiler() -> str | None:
    """Path of ``arm-none-eabi-gcc`` when it and ``arm-none-eabi-size`` are installed, else None."""
    cc = shutil.which(_CC)
    return cc if cc and shutil.which(_SIZE) else None


def cortex_m4f_sizes(files: dict[str, str]) -> dict[str, Any]:
    """Flash and RAM of an export's C files compiled for a Cortex-M4F.

    Parameters
    ----------
    files : dict
        ``{relative path: text}`` of an export (:func:`segctrl.export.c_export.c_files`); every
        ``.c`` file but the example main loop is compiled (``-std=c99``, :data:`M4F_FLAGS`; OSQP's
        include folders when its sources are there).

    Returns
    -------
    dict
        ``compiled`` (bool), then ``text_bytes``, ``data_bytes``, ``bss_bytes``, ``ram_bytes``
        (data + bss), ``objects`` (how many) and ``flags``; or ``reason`` (no toolchain, or the
        compiler's first error line).
    """
    cc = arm_compiler()
    if cc is None:
        return {"compiled": False, "reason": f"{_CC} / {_SIZE} not installed (Debian: gcc-arm-none-eabi)"}
    tmp = Path(tempfile.mkdtemp(prefix="segctrl-m4f-"))
    try:
        for rel, text in files.items():
            (tmp / rel).parent.mkdir(parents=True, exist_ok=True)
            (tmp / rel).write_text(text, encoding="utf-8")
        osqp = tmp / "osqp"
        inc = [f"-I{d}" for d in (tmp, osqp, osqp / "inc" / "public", osqp / "inc" / "private")]
        objects = []
        for i, src in enumerate(sorted(p for p in tmp.rglob("*.c") if p.name != "example_main.c")):
            obj = tmp / f"m4f_{i}.o"
            res = subprocess.run([cc, "-std=c99", *M4F_FLAGS, *inc, "-c", "-o", str(obj), str(src)],
                                 capture_output=True, text=True, timeout=900)
            if res.returncode != 0:
                first = next((ln for ln in res.stderr.splitlines() if "error" in ln), res.stderr.strip()[:200])
                return {"compiled": False, "reason": f"{src.relative_to(tmp)}: {first}"}
            objects.append(obj)
        sizes = section_sizes(objects, _SIZE)
        if sizes is None:
            return {"compiled": False, "reason": f"{_SIZE} failed"}
        return {"compiled": True, "text_bytes": sizes["text"], "data_bytes": sizes["data"],
                "bss_bytes": sizes["bss"], "ram_bytes": sizes["ram"], "objects": len(objects),
                "flags": " ".join(M4F_FLAGS)}
    except (OSError, subprocess.SubprocessError) as exc:
        return {"compiled": False, "reason": str(exc)}
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
