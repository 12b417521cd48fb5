"""The report as data: sections made of blocks, rendered by :mod:`segctrl.report.html`.

A section function returns a :class:`Section`; it never writes HTML. Each block is a
small value: a paragraph, a table, a figure (PNG bytes plus the names of its PNG and
SVG files), an animation, or a labelled *not available* block that says why a result
is missing (an optional package that is not installed, a controller without a linear form,
no Monte Carlo samples), so a report never shows a number that was not computed. A failure
of segctrl itself is shown as a failure, never as "not available".
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

__all__ = [
    "Animation",
    "Block",
    "Failed",
    "Figure",
    "Paragraph",
    "Preformatted",
    "Section",
    "SectionUnavailable",
    "Table",
    "Unavailable",
    "missing_optional",
    "optional_import",
    "thrust_text",
]



def thrust_text(value: float | None) -> str | None:
    """A thrust (N) to the report's fifth decimal, without trailing zeros: 86.07374, 400.

    The open-loop experiment turns on the fifth decimal of F_T, so no table rounds it away.
    """
    if value is None:
        return None
    return f"{float(value):.5f}".rstrip("0").rstrip(".")

class SectionUnavailable(Exception):
    """Raised by a section (or one of its parts) when a result cannot be computed on this build.

    Only for an optional third-party package that is not installed, or a gap in the data
    (``samples = 0``, a controller without a linear form). A missing or renamed part of segctrl
    itself is a bug and fails the section (:class:`Failed`; raised with ``strict``). The builder
    renders it as a labelled "not available: <reason>" block.
    """


def missing_optional(exc: BaseException) -> str | None:
    """The reason to show if ``exc`` says an optional third-party package is missing, else None.

    An :class:`ImportError` whose ``name`` is a module outside segctrl; an ImportError from
    segctrl's own modules (a renamed function, a missing submodule) is a bug, not a gap.
    """
    if not isinstance(exc, ImportError) or not exc.name:
        return None
    top = exc.name.partition(".")[0]
    if top == "segctrl":
        return None
    return f"needs the optional package '{top}', which is not installed"


def optional_import(module: str) -> Any:
    """Import an optional third-party ``module``, or raise SectionUnavailable saying it is missing.

    Parameters
    ----------
    module : str
        Dotted name of a third-party module (never one of segctrl's: import those plainly).
    """
    import importlib

    if module.partition(".")[0] == "segctrl":
        raise ValueError(f"module = {module!r}: import segctrl's own modules plainly, not as optional")
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        reason = missing_optional(exc)
        if reason is None:
            raise
        raise SectionUnavailable(reason) from None


@dataclass(frozen=True)
class Block:
    """Base of every block."""


@dataclass(frozen=True)
class Paragraph(Block):
    """Plain text (escaped when rendered). ``kind`` "note" renders as a remark box."""

    text: str
    kind: str = "text"


@dataclass(frozen=True)
class Preformatted(Block):
    """Monospaced text (equations, matrices)."""

    text: str


@dataclass(frozen=True)
class Table(Block):
    """A table of already-formatted cells (str) or numbers (formatted with ``fmt``).

    Attributes
    ----------
    columns : sequence of str
    rows : sequence of sequences
    caption : str
    fmt : str
        Format for float cells (default ``"{:.4g}"``).
    """

    columns: Sequence[str]
    rows: Sequence[Sequence[Any]]
    caption: str = ""
    fmt: str = "{:.4g}"


@dataclass(frozen=True)
class Figure(Block):
    """A figure written as PNG and SVG, embedded in the page as base64 PNG.

    Attributes
    ----------
    key : str
        File stem under ``figures/``.
    caption : str
    png : bytes
        The PNG image (embedded).
    files : tuple of str
        Paths of the written files relative to the report directory.
    """

    key: str
    caption: str
    png: bytes
    files: tuple[str, ...] = ()

    def __repr__(self) -> str:
        return f"Figure(key={self.key!r}, png={len(self.png)} bytes, files={self.files!r})"


@dataclass(frozen=True)
class Animation(Block):
    """An animated GIF (embedded as base64)."""

    key: str
    caption: str
    gif: bytes
    files: tuple[str, ...] = ()

    def __repr__(self) -> str:
        return f"Animation(key={self.key!r}, gif={len(self.gif)} bytes, files={self.files!r})"


@dataclass(frozen=True)
class Unavailable(Block):
    """A clearly labelled gap: what is missing and why."""

    what: str
    reason: str


@dataclass(frozen=True)
class Failed(Block):
    """A part that raised: the error, so the failure is visible in the page."""

    what: str
    error: str


@dataclass
class Section:
    """One section of the report.

    Attributes
    ----------
    id : str
        Anchor and summary key.
    title : str
    blocks : list of Block
    summary : dict
        JSON-ready numbers of this section (goes into summary.json under ``id``).
    level : int
        Heading level (2 for a top-level section, 3 for a sub-section).
    """

    id: str
    title: str
    blocks: list[Block] = field(default_factory=list)
    summary: dict[str, Any] = field(default_factory=dict)
    level: int = 2

    def add(self, *blocks: Block) -> Section:
        """Append blocks; return self."""
        self.blocks.extend(blocks)
        return self

    def text(self, text: str, kind: str = "text") -> Section:
        """Append a paragraph."""
        return self.add(Paragraph(text, kind))

    def part(self, what: str, fn: Callable[[], Any], *, strict: bool = False) -> Any:
        """Run ``fn`` (which adds blocks/summary itself); render a gap if it cannot.

        A :class:`SectionUnavailable`, or an ImportError of an optional third-party
        package (:func:`missing_optional`), becomes an :class:`Unavailable` block; any other
        exception a :class:`Failed` block (re-raised when ``strict``). Returns what
        ``fn`` returns, or None.
        """
        import time

        t0 = time.perf_counter()
        try:
            return fn()
        except SectionUnavailable as exc:
            self.add(Unavailable(what, str(exc)))
            self.summary.setdefault("not_available", {})[what] = str(exc)
        except Exception as exc:
            reason = missing_optional(exc)
            if reason is not None:
                self.add(Unavailable(what, reason))
                self.summary.setdefault("not_available", {})[what] = reason
                return None
            if strict:
                raise
            self.add(Failed(what, f"{type(exc).__name__}: {exc}"))
            self.summary.setdefault("failed", {})[what] = f"{type(exc).__name__}: {exc}"
        finally:
            self.summary.setdefault("timings_s", {})[what] = time.perf_counter() - t0
        return None

    def __repr__(self) -> str:
        return f"Section(id={self.id!r}, title={self.title!r}, blocks={len(self.blocks)}, status={self.status!r})"

    @property
    def status(self) -> str:
        """"ok", "partial" (some parts not available), "unavailable" or "failed"."""
        kinds = {type(b) for b in self.blocks}
        if Failed in kinds:
            return "failed"
        if kinds and kinds <= {Unavailable, Paragraph}:
            return "unavailable" if Unavailable in kinds else "ok"
        return "partial" if Unavailable in kinds else "ok"
