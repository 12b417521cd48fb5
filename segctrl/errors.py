"""Exception hierarchy of segctrl.

Every error a user can provoke with bad input derives from :class:`SegctrlError`
and names the field, the value and what is allowed (see :mod:`segctrl.validation`).
The CLI turns these into one line on stderr and exit code 2; any other exception is
a bug in segctrl and the CLI shows its traceback (exit code 1).
"""

from __future__ import annotations

import difflib
from collections.abc import Iterable

__all__ = [
    "ControllerError",
    "DesignError",
    "FileAccessError",
    "ParameterError",
    "SegctrlError",
    "suggest",
]


class SegctrlError(Exception):
    """Base class of every error segctrl raises on bad user input."""


class ParameterError(SegctrlError, ValueError):
    """A physical or numerical parameter is missing, mistyped or out of range."""


class DesignError(SegctrlError, ValueError):
    """A design file is missing, malformed, or holds an invalid key or value."""


class ControllerError(SegctrlError, ValueError):
    """Controller settings are invalid or the requested design is impossible."""


class FileAccessError(SegctrlError, OSError):
    """A file or folder the user named cannot be read or written; the message names the path."""


def suggest(name: str, valid: Iterable[str]) -> str:
    """Return ``" (did you mean 'x'?)"`` for the closest valid name, or ``""``.

    Parameters
    ----------
    name : str
        The unknown name the user gave.
    valid : iterable of str
        The names that are allowed.
    """
    close = difflib.get_close_matches(name, list(valid), n=1, cutoff=0.5)
    return f" (did you mean '{close[0]}'?)" if close else ""
