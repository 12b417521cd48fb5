"""What a benchmark ran on, for its JSON: the machine differs from session to session.

Two runs of the same benchmark compare only on the same machine (or beside a baseline measured
in the same run); these keys say which machine and which BLAS kernels a figure came from.
"""

from __future__ import annotations

import os
import platform
from typing import Any


def _cpu_model() -> str | None:
    """The processor's model name (Linux ``/proc/cpuinfo``), or the platform's, or None."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            for line in f:
                if line.lower().startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or None


def machine() -> dict[str, Any]:
    """``{"cpu_model", "cpus", "openblas_coretype", "python", "numpy"}``: the machine of a benchmark run.

    ``openblas_coretype`` is the environment's ``OPENBLAS_CORETYPE`` (None when OpenBLAS picks
    its kernels for the processor): it changes LAPACK's last bits.
    """
    import numpy as np

    return {"cpu_model": _cpu_model(), "cpus": os.cpu_count(), "openblas_coretype": os.environ.get("OPENBLAS_CORETYPE"),
            "python": platform.python_version(), "numpy": np.__version__}
