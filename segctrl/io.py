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

__all__ = ["atomic_path", "atomic_write_bytes", "atomic_write_text", "check_writable", "complex_json",
           "complex_list_json", "current_umask", "to_jsonable", "writable"]


def _blocking_file(path: Path) -> Path | None:
    """The first folder on ``path``'s way up that exists as something other than a folder."""
    for parent in Path(os.path.abspath(path)).parents:
        if parent.exists() or parent.is_symlink():
            return None if parent.is_dir() else parent
    return None


def _reason(exc: OSError, path: str | os.PathLike[str]) -> str:
    blocking = _blocking_file(Path(path))
    if blocking is not None:
        return f"'{blocking}' is a file, not a folder"
    return str(exc.strerror or exc)


@contextlib.contextmanager
def writable(path: str | os.PathLike[str], what: str = "file") -> Iterator[None]:
    """Turn an OSError raised in the block into a :class:`FileAccessError` naming ``path``.

    The message names the user's ``path`` (never a temporary file beside it) and why: the
    system's reason, or the file that stands where a folder of the path should be.
    """
    try:
        yield
    except FileAccessError:
        raise
    except OSError as exc:
        raise FileAccessError(f"{what} '{os.fspath(path)}' cannot be written: {_reason(exc, path)}") from exc


def check_writable(path: str | os.PathLike[str], what: str = "file", *, folder: bool | None = False,
                   suffixes: tuple[str, ...] | None = None) -> None:
    """Refuse, before any work, an output path that cannot be written.

    Parameters
    ----------
    path : path
        The file (or, with ``folder``, the folder) the user asked for.
    what : str
        What it is, for the message (``"--plot"``).
    folder : bool or None
        ``path`` is a folder to create or fill (a report's ``--out``); None: either.
    suffixes : tuple of str, optional
        The allowed suffixes (``(".png", ".svg")``), lower case.

    Raises
    ------
    FileAccessError
        The path is a folder where a file is wanted (or a file where a folder is), a folder on
        its way is a file, the suffix is not allowed, or the nearest existing folder is not
        writable. Nothing is created.
    """
    p = Path(path)
    text = os.fspath(path)
    if suffixes is not None and p.suffix.lower() not in suffixes:
        raise FileAccessError(f"{what} '{text}': the file must end in {', '.join(x for x in suffixes if x)}")
    if folder is True and p.exists() and not p.is_dir():
        raise FileAccessError(f"{what} '{text}' cannot be written: it is a file, not a folder")
    if folder is False and p.is_dir():
        raise FileAccessError(f"{what} '{text}' cannot be written: it is a directory")
    blocking = _blocking_file(p)
    if blocking is not None:
        raise FileAccessError(f"{what} '{text}' cannot be written: '{blocking}' is a file, not a folder")
    existing = next((q for q in (p, *Path(os.path.abspath(p)).parents) if q.exists()), None)
    target = existing if existing is not None and existing.is_dir() else (existing.parent if existing else None)
    if target is not None and not os.access(target, os.W_OK | os.X_OK):
        raise FileAccessError(f"{what} '{text}' cannot be written: no permission to write in '{target}'")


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
        with writable(target):  # a failed write names the user's path, never the temporary file
            yield tmp_path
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


def complex_json(value: Any) -> dict[str, float]:
    """The one JSON form of a complex number (python or numpy) in every output: ``{"re": .., "im": ..}``."""
    return {"re": float(value.real), "im": float(value.imag)}


def complex_list_json(values: Any) -> list[dict[str, float]]:
    """:func:`complex_json` of each value, in the given order (poles, zeros)."""
    return [complex_json(complex(v)) for v in values]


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
        return {key: to_jsonable(part) for key, part in complex_json(obj).items()}
    if isinstance(obj, (float, np.floating)):
        value = float(obj)
        if math.isnan(value):
            return None
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return value
    return obj
