"""File output: atomic writes (a reader never sees a half-written file in place of the last
good one), errors that name the path, and JSON-ready values."""

from __future__ import annotations

import contextlib
import math
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from segctrl.errors import FileAccessError

__all__ = ["atomic_path", "atomic_write_bytes", "atomic_write_text", "current_umask", "to_jsonable", "writable"]


@contextlib.contextmanager
def writable(path: str | os.PathLike[str], what: str = "file") -> Iterator[None]:
    """Turn an OSError about ``path`` raised in the block into a :class:`FileAccessError` naming it."""
    try:
        yield
    except FileAccessError:
        raise
    except OSError as exc:
        raise FileAccessError(f"{what} '{os.fspath(path)}' cannot be written: "
                              f"{exc.strerror or exc}") from exc


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it over ``path`` on success.

    On an exception the temporary file is removed and ``path`` is left untouched.
    """
    target = Path(path)
    with writable(target):
        if target.is_dir():
            raise FileAccessError(f"file '{os.fspath(path)}' cannot be written: it is a directory")
        target.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        with writable(target):
            with open(tmp_path, "rb") as fh:
                os.fsync(fh.fileno())
            # mkstemp makes the file 0600; the result gets the mode a plain open() would give it:
            # the existing file's, else 0666 less the umask
            os.chmod(tmp_path, _mode_for(target))
            os.replace(tmp_path, target)
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


def current_umask() -> int:
    """The process's umask (read without changing it where the system tells it, Linux's /proc)."""
    with contextlib.suppress(OSError, ValueError):
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    mask = os.umask(0o022)  # elsewhere: set and restore at once
    os.umask(mask)
    return mask


def _mode_for(target: Path) -> int:
    try:
        return target.stat().st_mode & 0o7777
    except OSError:
        return 0o666 & ~current_umask()


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> None:
    """Write bytes to ``path`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def atomic_write_text(path: str | os.PathLike[str], text: str) -> None:
    """Write UTF-8 text to ``path`` atomically."""
    atomic_write_bytes(path, text.encode("utf-8"))


def to_jsonable(obj: Any) -> Any:
    """Convert numpy scalars/arrays, complex numbers and non-finite floats for JSON.

    NaN becomes ``None``, infinities ``"inf"``/``"-inf"``, a complex ``{"re": .., "im": ..}``.
    """
    import numpy as np

    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, (np.bool_,)):
        return bool(obj)
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (complex, np.complexfloating)):
        return {"re": to_jsonable(float(obj.real)), "im": to_jsonable(float(obj.imag))}
    if isinstance(obj, (float, np.floating)):
        value = float(obj)
        if math.isnan(value):
            return None
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return value
    return obj
