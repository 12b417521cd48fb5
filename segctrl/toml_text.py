"""A design as TOML text: the values a design file holds (tables, strings, numbers, lists).

:mod:`tomllib` reads TOML but does not write it; the studio edits a design as the dict
``tomllib`` returns and writes it back with :func:`dumps`, so that the text it saves parses
to the same values (``tomllib.loads(dumps(doc)) == doc``, tested on every shipped design).
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from typing import Any

__all__ = ["dumps", "value_text"]

_BARE_KEY = re.compile(r"^[A-Za-z0-9_-]+$")


def _string(text: str) -> str:
    """A TOML basic string: quote, backslash and control characters escaped, the rest as is."""
    out = []
    for ch in text:
        if ch in ('"', "\\"):
            out.append("\\" + ch)
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04x}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def _key(key: str) -> str:
    return key if _BARE_KEY.match(key) else _string(key)


def value_text(value: Any) -> str:
    """One TOML value: a string, bool, integer, float, list or inline table.

    Floats keep their shortest exact form (``repr``), so they read back bit-identical;
    ``inf`` and ``nan`` are TOML's own words.

    Raises
    ------
    TypeError
        For a value TOML cannot hold (None, an object).
    """
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, str):
        return _string(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(value_text(v) for v in value) + "]"
    if isinstance(value, Mapping):
        return "{" + ", ".join(f"{_key(str(k))} = {value_text(v)}" for k, v in value.items()) + "}"
    raise TypeError(f"{type(value).__name__} {value!r} has no TOML form")


def _table(lines: list[str], path: list[str], table: Mapping[str, Any]) -> None:
    plain = {k: v for k, v in table.items() if not isinstance(v, Mapping)}
    subs = {k: v for k, v in table.items() if isinstance(v, Mapping)}
    if path:
        if lines:
            lines.append("")
        lines.append("[" + ".".join(_key(p) for p in path) + "]")
    lines.extend(f"{_key(str(k))} = {value_text(v)}" for k, v in plain.items())
    for k, v in subs.items():
        _table(lines, [*path, str(k)], v)


def dumps(doc: Mapping[str, Any]) -> str:
    """A TOML document of ``doc``: top-level keys first, then one ``[table]`` per dict.

    Parameters
    ----------
    doc : mapping
        What :func:`tomllib.loads` returns (nested dicts are tables, ``[a.b]`` headers).

    Returns
    -------
    str
        The document, ending in a newline.
    """
    lines: list[str] = []
    _table(lines, [], doc)
    return "\n".join(lines) + "\n"
