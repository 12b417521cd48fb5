"""Template files of the generated code: read from ``segctrl/export/templates/``, filled by name.

The C (and its README) lives in template files, not in Python strings, as acados keeps its
``c_templates``: a template is plain text with ``$name`` / ``${name}`` placeholders
(:class:`string.Template`; ``$$`` is a literal ``$``). Filling is strict: a placeholder with no
value, or a value given for no placeholder, is an error, so a template and its caller cannot
drift apart silently.
"""

from __future__ import annotations

import math
import string
from functools import cache
from importlib import resources
from typing import Any

import numpy as np

from segctrl.export.common import ExportError

__all__ = ["c_array", "render", "template_text"]


@cache
def template_text(name: str) -> str:
    """The text of the template file ``name`` (e.g. ``"linear.c.tmpl"``), as shipped in the package."""
    return (resources.files("segctrl.export") / "templates" / name).read_text(encoding="utf-8")


def render(name: str, /, **fields: str) -> str:
    """Fill the template ``name`` with ``fields``.

    Parameters
    ----------
    name : str
        File name under ``segctrl/export/templates/``.
    **fields : str
        One value per placeholder of the template.

    Returns
    -------
    str
        The filled text.

    Raises
    ------
    KeyError
        A placeholder of the template has no value.
    ValueError
        A value names no placeholder of the template (a caller out of step with its template).
    """
    tmpl = string.Template(template_text(name))
    wanted = {m.group("named") or m.group("braced") for m in tmpl.pattern.finditer(tmpl.template)} - {None}
    extra = sorted(set(fields) - wanted)
    if extra:
        raise ValueError(f"template {name}: no placeholder for {', '.join(extra)}")
    return tmpl.substitute(fields)


def c_array(name: str, values: Any, ctype: str = "double") -> str:
    """A ``static const`` C array ``name`` of ``values`` (flattened), six per line, for a template's data block.

    Parameters
    ----------
    name : str
        The C name of the array.
    values : array_like
        Its values; an empty one gives a comment (C has no empty arrays).
    ctype : {"double", "int"}
        Element type: doubles as literals that read back exactly, or integers.

    Returns
    -------
    str
        ``static const <ctype> <name>[<size>] = {...};``.

    Raises
    ------
    ExportError
        A non-finite double (C has no literal for it).
    """
    flat = np.asarray(values).ravel()
    if flat.size == 0:
        return f"/* {name}: empty */"
    if ctype == "double":
        items = []
        for v in flat.astype(float):
            if not math.isfinite(v):
                raise ExportError(f"constant {float(v)!r}: only finite constants can be written to C")
            items.append(repr(float(v)))
    else:
        items = [str(int(v)) for v in flat]
    body = ",\n    ".join(", ".join(items[i:i + 6]) for i in range(0, len(items), 6))
    return f"static const {ctype} {name}[{flat.size}] = {{\n    {body}\n}};"
