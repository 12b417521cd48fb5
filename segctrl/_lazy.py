"""Lazily resolved public names of a package (PEP 562 module ``__getattr__``).

``import segctrl`` stays light: a package lists the names whose modules pull in heavy
dependencies in a table ``{name: module}`` and resolves them on first use.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

__all__ = ["lazy_getattr"]


def lazy_getattr(package: str, table: Mapping[str, str]) -> Callable[[str], Any]:
    """The module ``__getattr__`` of ``package``: each name of ``table`` from its module, imported then.

    Raises
    ------
    AttributeError
        For a name not in ``table`` (``module 'segctrl.x' has no attribute 'y'``).
    """

    def __getattr__(name: str) -> Any:
        if name in table:
            import importlib

            return getattr(importlib.import_module(table[name]), name)
        raise AttributeError(f"module {package!r} has no attribute {name!r}")

    return __getattr__
