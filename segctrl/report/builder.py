"""Build a report: run every section function, render the page, publish atomically.

Each section is produced by its own function ``f(ctx) -> Section | list[Section]``
(:data:`SECTIONS`). A section whose dependency is not on this build renders as a
labelled "not available: <why>" block; a section that raises renders as a failed
block (or re-raises with ``strict``), so one broken part never hides the rest.

The page, the figures (PNG, SVG, GIF) and summary.json are first written to a
temporary directory beside the target; only when all are complete are they moved
into place with :func:`os.replace`, index.html last. An interrupted build (Ctrl-C,
an exception, SIGKILL) therefore leaves the last good index.html in place.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, TextIO

from segctrl import __version__
from segctrl.design import Design, default_design
from segctrl.io import check_writable, to_jsonable
from segctrl.limits import check_campaign
from segctrl.plant.registry import plant_spec
from segctrl.report.context import DEFAULT_CONTROLLERS, ReportContext, ReportOptions
from segctrl.report.document import Failed, Section, SectionUnavailable, Unavailable
from segctrl.report.html import render_html
from segctrl.report.prefetch import prefetch
from segctrl.report.progress import Progress

__all__ = ["OWNER_FILE", "SECTIONS", "STALE_PARTIAL_S", "ReportResult", "build_report", "clean_stale_partials",
           "default_out_dir", "preflight", "report_name"]

SectionFn = Callable[[ReportContext], "Section | list[Section]"]


def _sections() -> list[tuple[str, str]]:
    """(title, "module:function") of every section, in page order."""
    base = "segctrl.report.sections."
    return [
        ("Summary: the case for active feedback", base + "recommendation:conclusion_section"),
        ("The model and its parameters", base + "model:model_section"),
        ("The linearization and the report's errata", base + "model:linearization_section"),
        ("Open-loop poles, controllability and observability", base + "openloop:poles_section"),
        ("Open loop: the report's Table 2 reproduced", base + "openloop:table2_section"),
        ("Open loop: the thrust-sensitivity law and the tuned thrust", base + "openloop:sensitivity_section"),
        ("Controllers", base + "controllers:controller_sections"),
        ("Monte Carlo robustness", base + "montecarlo:montecarlo_section"),
        ("Recovery from a tilt and a push", base + "recovery:recovery_section"),
        ("Sensing and estimation", base + "sensing:sensing_section"),
        ("The slip plant (on the slip plant)", base + "slip:slip_section"),
        ("The quantified recommendation", base + "recommendation:recommendation_section"),
        ("Animation: open loop beside closed loop", base + "animation:animation_section"),
    ]


#: Section titles and their "module:function", in page order.
SECTIONS: list[tuple[str, str]] = _sections()

#: Sections computed after the others (page order is kept): those that wait for worker
#: results go after the animation, which does not; the summary reads every other section.
_RUN_LAST = {"montecarlo_section": 1, "slip_section": 1, "recommendation_section": 1, "conclusion_section": 2}


@dataclass(frozen=True)
class ReportResult:
    """What a build produced.

    Attributes
    ----------
    out_dir : Path
        The report directory (index.html, summary.json, figures/).
    summary : dict
        The content of summary.json.
    sections : list of Section
    """

    out_dir: Path
    summary: dict[str, Any]
    sections: list[Section]

    @property
    def index(self) -> Path:
        """Path of index.html."""
        return self.out_dir / "index.html"

    @property
    def failed(self) -> list[str]:
        """Ids of sections with a failed part."""
        return [s.id for s in self.sections if s.status == "failed"]

    @property
    def status(self) -> str:
        """"failed" if a section has a failed part, "partial" if some are not available, else "ok"."""
        kinds = {s.status for s in self.sections}
        return "failed" if "failed" in kinds else "partial" if kinds - {"ok"} else "ok"

    def __repr__(self) -> str:
        """Short: the folder, the section count and the status (never the embedded figures)."""
        failed = self.failed
        extra = f", failed={failed[:5]!r}{'...' if len(failed) > 5 else ''}" if failed else ""
        return (f"ReportResult(out_dir={str(self.out_dir)!r}, sections={len(self.sections)}, "
                f"status={self.status!r}{extra})")


def report_name(designs: Sequence[Design]) -> str:
    """The report's name: the design names joined by "+", made safe for a folder name."""
    name = "+".join(d.name for d in designs) or "default"
    safe = "".join(c if (c.isalnum() or c in "-_.+") else "_" for c in name).strip(".")
    return safe[:120] or "report"


def default_out_dir(designs: Sequence[Design]) -> Path:
    """reports/<name>/ under the current directory."""
    return Path("reports") / report_name(designs)


def _resolve(spec: str) -> SectionFn:
    import importlib

    module, _, func = spec.partition(":")
    return getattr(importlib.import_module(module), func)


def _run_section(title: str, spec: str, ctx: ReportContext) -> list[Section]:
    sid = spec.rsplit(":", 1)[-1].removesuffix("_section").removesuffix("_sections").replace("_", "-")
    try:
        out = _resolve(spec)(ctx)
    except SectionUnavailable as exc:
        return [Section(sid, title, [Unavailable(title, str(exc))], {"not_available": str(exc)})]
    except Exception as exc:
        if ctx.options.strict:
            raise
        msg = f"{type(exc).__name__}: {exc}"
        return [Section(sid, title, [Failed(title, msg)], {"failed": msg})]
    return out if isinstance(out, list) else [out]


def _publish(tmp: Path, out: Path) -> None:
    """Move every file of ``tmp`` into ``out`` (index.html last), drop stale figures."""
    out.mkdir(parents=True, exist_ok=True)
    files = sorted((p.relative_to(tmp) for p in tmp.rglob("*") if p.is_file()),
                   key=lambda r: (r.as_posix() == "index.html", r.as_posix()))
    for rel in files:
        dst = out / rel
        dst.parent.mkdir(parents=True, exist_ok=True)
        os.replace(tmp / rel, dst)
    keep = {r.as_posix() for r in files}
    fig_dir = out / "figures"
    if fig_dir.is_dir():
        for p in fig_dir.iterdir():
            if p.is_file() and p.suffix in (".png", ".svg", ".gif") and f"figures/{p.name}" not in keep:
                p.unlink()


def preflight(options: ReportOptions) -> None:
    """Refuse a report whose Monte Carlo cannot fit (:func:`segctrl.limits.check_campaign`).

    The controllers are the options' (the default report's otherwise); those whose name
    starts with "mpc" are counted as stepped, on ``nonlinear_samples`` samples (all of them when it is
    None, the default: an upper bound, as the batched MPCs run faster and a controller stepped run by
    run fewer).
    """
    names = [c for c in (options.controllers or DEFAULT_CONTROLLERS)]
    stepped = sum(1 for c in names if isinstance(c, str) and c.startswith("mpc"))
    check_campaign(options.samples, 10.0, linear=len(names) - stepped, stepped=stepped,
                   stepped_samples=options.samples if options.nonlinear_samples is None else
                   min(options.samples, options.nonlinear_samples), workers=max(1, options.workers))


#: A partial folder older than this (s) belongs to a build that was killed: far longer than any
#: build of the full report takes.
STALE_PARTIAL_S: float = 6 * 3600.0


#: File in a partial folder naming the build that owns it: "<pid> <host>".
OWNER_FILE: str = ".segctrl-build"


def _stale(owner: Path, age: float, older_than: float) -> bool:
    """Whether the build that owns a partial folder is gone (see :func:`clean_stale_partials`)."""
    import socket

    try:
        pid_text, _, host = owner.read_text(encoding="utf-8").strip().partition(" ")
        pid = int(pid_text)
    except (OSError, ValueError):
        return age >= older_than
    if host != socket.gethostname():
        return age >= older_than
    if pid == os.getpid():
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    except OSError:  # exists, owned by another user
        return False
    return False


def clean_stale_partials(out: Path, *, older_than: float = STALE_PARTIAL_S) -> list[Path]:
    """Remove the hidden ``.<out>.partial-*`` folders a killed build of ``out`` left behind.

    Only folders that are clearly ours are removed: a directory (never a file, never a
    symbolic link) beside ``out`` named ``.<name>.partial-`` plus mkdtemp's suffix, holding
    nothing but what a build writes (a ``figures`` folder, ``montecarlo.sqlite*``, ``*.html``,
    ``*.json``, figures), and stale: its owner file (:data:`OWNER_FILE`: process id and host)
    names a process of this host that no longer runs, or, without an owner file, untouched for
    ``older_than`` seconds. A build running now in another process keeps its folder.

    Returns
    -------
    list of Path
        The folders removed.
    """
    import re

    parent = out.parent
    pattern = re.compile(rf"^\.{re.escape(out.name)}\.partial-[A-Za-z0-9_]{{8}}$")
    allowed = re.compile(rf"^({re.escape(OWNER_FILE)}|figures|montecarlo\.sqlite(-wal|-shm|-journal)?|"
                         r"\..*\.creating(-wal|-shm)?|[\w.+-]+\.(html|json|png|svg|gif|csv))$")
    removed: list[Path] = []
    try:
        entries = list(parent.iterdir())
    except OSError:
        return removed
    now = time.time()
    for d in entries:
        if not pattern.match(d.name) or d.is_symlink() or not d.is_dir():
            continue
        try:
            files = [p for p in d.rglob("*")]
            newest = max([d.stat().st_mtime, *(p.lstat().st_mtime for p in files)])
        except OSError:
            continue
        if not _stale(d / OWNER_FILE, now - newest, older_than):
            continue
        if any(p.is_symlink() or not allowed.match(p.name) or (p.is_dir() and p.name != "figures") for p in files):
            continue
        shutil.rmtree(d, ignore_errors=True)
        removed.append(d)
    return removed


def build_report(
    designs: Sequence[Design] | None = None,
    *,
    out_dir: str | os.PathLike[str] | None = None,
    options: ReportOptions | None = None,
    quiet: bool = False,
    stream: TextIO | None = None,
    sections: Sequence[tuple[str, str]] | None = None,
    controllers: Sequence[Any] | None = None,
) -> ReportResult:
    """Build the report of ``designs`` into ``out_dir``.

    Parameters
    ----------
    designs : sequence of Design, optional
        The designs to report on; the built-in default transporter (with every
        controller) if omitted.
    out_dir : path, optional
        Report directory; ``reports/<name>/`` if omitted.
    options : ReportOptions, optional
    quiet : bool
        No progress display.
    stream : file, optional
        Where the progress goes (stderr by default).
    sections : sequence of (title, "module:function"), optional
        Build only these sections (default :data:`SECTIONS`).
    controllers : sequence of str, Controller or (label, Controller), optional
        Replaces ``options.controllers``: names of the default controllers, and controller
        objects built in Python (always included, run as designed; they reach the worker
        processes as their class and ``get_params()``).

    Returns
    -------
    ReportResult

    Notes
    -----
    With controllers that have no linear form (the MPCs) and ``options.workers > 0``, the
    build starts spawned worker processes (:mod:`segctrl.report.prefetch`): a script that
    calls this needs the ``if __name__ == "__main__":`` guard of :mod:`multiprocessing`.
    """
    designs = list(designs) if designs else [default_design()]
    options = options or ReportOptions()
    if controllers is not None:
        options = replace(options, controllers=tuple(controllers))
    out = Path(out_dir) if out_dir is not None else default_out_dir(designs)
    preflight(options)  # a size that cannot fit is refused before any folder or store exists

    check_writable(out, "report folder", folder=True)
    out.parent.mkdir(parents=True, exist_ok=True)
    clean_stale_partials(out)
    plan = list(sections if sections is not None else SECTIONS)
    t0 = time.perf_counter()
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.partial-", dir=out.parent))
    ctx: ReportContext | None = None
    try:
        import socket

        (tmp / OWNER_FILE).write_text(f"{os.getpid()} {socket.gethostname()}\n", encoding="utf-8")
        (tmp / "figures").mkdir()
        ctx = ReportContext(designs=designs, options=options, out_dir=tmp)
        progress = Progress(len(plan), stream=stream, quiet=quiet)
        # The stepped controllers' runs start on worker processes now; the sections wait for them.
        prefetch(ctx, [spec for _, spec in plan], announce=progress.message)
        built: list[tuple[int, list[Section]]] = []
        order = sorted(range(len(plan)), key=lambda i: _RUN_LAST.get(plan[i][1].rsplit(":", 1)[-1], 0))
        for i in order:
            title, spec = plan[i]
            progress.start(title)
            ctx.cache["sections"] = [s for _, ss in built for s in ss]
            secs = _run_section(title, spec, ctx)
            built.append((i, secs))
            worst = ("skipped" if not secs else
                     "failed" if any(s.status == "failed" for s in secs) else
                     "not available" if all(s.status == "unavailable" for s in secs) else
                     "partly not available" if any(s.status != "ok" for s in secs) else "ok")
            progress.finish(title, worst)
        all_secs = [s for _, ss in sorted(built, key=lambda b: b[0]) for s in ss]
        elapsed = time.perf_counter() - t0
        name = report_name(designs)
        summary: dict[str, Any] = {
            "report": name,
            "segctrl_version": __version__,
            "designs": [{"name": d.name, "source": d.source} for d in designs],
            "options": options.described(),
            "elapsed_s": elapsed,
            "section_timings_s": progress.timings,
            "sections": {s.id: {"title": s.title, "status": s.status, **s.summary} for s in all_secs},
        }
        summary = to_jsonable(summary)
        (tmp / "summary.json").write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
        meta = [f"Designs: {', '.join(f'{d.name} ({d.source})' for d in designs)}",
                f"Plant: {options.plant or plant_spec(designs[0]).type}; Monte Carlo: {options.samples} samples per "
                f"controller, seed "
                f"{options.seed}; built in {elapsed:.1f} s with segctrl {__version__}."]
        page = render_html(f"segctrl design report: {name}", all_secs, meta=meta,
                           footer="Every number on this page was computed by segctrl for this build; "
                                  "sections marked 'not available' name what is missing.")
        (tmp / "index.html").write_text(page, encoding="utf-8")
        (tmp / OWNER_FILE).unlink(missing_ok=True)  # the build's own marker is not part of the report
        _publish(tmp, out)
    finally:
        if ctx is not None and ctx.background is not None:
            ctx.background.close()
        shutil.rmtree(tmp, ignore_errors=True)
    progress.message(f"report written to {out / 'index.html'}")
    return ReportResult(out, summary, all_secs)
