"""Template files of the generated code: read from ``segctrl/export/templates/``, filled by name.

The C (and its README) lives in template files, not in Python strings, as acados keeps its
``c_templates``: a template is plain text with ``$name`` / ``${name}`` placeholders
(:class:`string.Template`; ``$$`` is a literal ``$``). Filling is strict: a placeholder with no
value, or a value given for no placeholder, is an error, so a template and its caller cannot
drift apart silently.
"""

from __future__ import annotations

import string
from functools import cache
from importlib import resources

__all__ = ["render", "template_text"]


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
