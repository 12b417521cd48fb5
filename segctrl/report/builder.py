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

import contextlib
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
from segctrl.controllers.base import LinearController
from segctrl.controllers.registry import CONTROLLER_TYPES, controller_class
from segctrl.design import Design, default_design, load_design
from segctrl.errors import FileAccessError, ParameterError, SegctrlError
from segctrl.io import check_writable, to_jsonable
from segctrl.limits import check_campaign
from segctrl.params import TransporterParams
from segctrl.plant.registry import plant_spec
from segctrl.report.catalog import controller_entries, designs_dir
from segctrl.report.context import (
    DEFAULT_CONTROLLERS,
    DESIGN_FILES,
    REPORT_SAMPLES,
    ReportContext,
    ReportOptions,
    campaign_settings,
    is_controller_entry,
    object_controller,
    object_label,
    report_controller_key,
    resolved_options,
)
from segctrl.report.document import Failed, Section, SectionUnavailable, Unavailable
from segctrl.report.html import render_html
from segctrl.report.prefetch import prefetch
from segctrl.report.progress import Progress
from segctrl.rideability import one_blas_thread

__all__ = [
    "OWNER_FILE",
    "SECTIONS",
    "STALE_PARTIAL_S",
    "ReportResult",
    "build_report",
    "check_out_folder",
    "check_report",
    "clean_stale_partials",
    "default_out_dir",
    "preflight",
    "report_name",
]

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
        ("Worst case over the riders", base + "robust:robust_section"),
        ("Recovery from a tilt and a push", base + "recovery:recovery_section"),
        ("With a rider", base + "rider:rider_section"),
        ("Where balance runs out: the envelope and pushback", base + "envelope:envelope_section"),
        ("Sensing and estimation", base + "sensing:sensing_section"),
        ("The slip plant (on the slip plant)", base + "slip:slip_section"),
        ("The quantified recommendation", base + "recommendation:recommendation_section"),
        ("Animation: open loop beside closed loop", base + "animation:animation_section"),
    ]


#: Section titles and their "module:function", in page order.
SECTIONS: list[tuple[str, str]] = _sections()

#: Sections computed after the others (page order is kept): those that wait for worker
#: results go after the animation, which does not; the summary reads every other section.
_RUN_LAST = {"montecarlo_section": 1, "robust_section": 1, "slip_section": 1, "recommendation_section": 1,
             "conclusion_section": 2}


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


def _kind_is_linear(kind: str) -> bool:
    """Whether controllers of the registered type ``kind`` have a linear form (an unknown type: assumed not)."""
    return kind in CONTROLLER_TYPES and issubclass(controller_class(kind), LinearController)


def _shipped_kind(name: str) -> str:
    """The controller type of the report's controller ``name`` (its shipped design's; the name without it)."""
    folder = designs_dir()
    path = folder / DESIGN_FILES[name] if folder is not None else None
    if path is None or not path.is_file():
        return name
    spec = load_design(path).section("controller")
    return str(spec.type) if spec is not None else name


def _planned(designs: Sequence[Design], options: ReportOptions) -> list[tuple[str, str, bool]]:
    """(key, controller type, has a linear form) of every controller the build will cover, building none.

    The rule of :func:`segctrl.report.catalog.controller_entries`: the designs with a
    ``[controller]`` table (plus the controller objects and the open-loop baseline), else the
    named (or default) report controllers and the objects.
    """
    given = options.controllers or ()
    objects = [(object_label(c), str(object_controller(c).name), object_controller(c).linear_form() is not None)
               for c in given if is_controller_entry(c)]
    named = [c for c in given if isinstance(c, str)]
    user = [d for d in designs if d.section("controller") is not None]
    if user or (objects and not named):
        kinds = [(d.name, str(d.section("controller").type)) for d in user]
        out = [(key, kind, _kind_is_linear(kind)) for key, kind in kinds] + objects
        if not any(kind == "open_loop" for _, kind in kinds):
            out.insert(0, ("open_loop", "open_loop", True))
        return out
    keys = [report_controller_key(n) for n in named] or list(DEFAULT_CONTROLLERS)
    return [(k, kind, _kind_is_linear(kind)) for k, kind in ((k, _shipped_kind(k)) for k in keys)] + objects


def _check_unique(designs: Sequence[Design], options: ReportOptions) -> None:
    """Refuse a design given twice, two designs of one name, and a controller named twice."""
    seen: dict[str, Design] = {}
    for d in designs:
        if d.name in seen:
            first = seen[d.name]
            if first.source == d.source:
                raise ParameterError(f"DESIGN {d.name!r} ({d.source}) is given twice: each design is reported "
                                     "once; name each design one time")
            raise ParameterError(f"DESIGN {d.source!r}: its name {d.name!r} is the name of {first.source!r} too: "
                                 "each design of a report needs its own name (the 'name' key of its file)")
        seen[d.name] = d
    user = [d for d in designs if d.section("controller") is not None]
    if not any(d.section("controller").type == "open_loop" for d in user):
        for d in user:
            if d.name == "open_loop":  # the key of the open-loop baseline set beside the designs
                raise ParameterError(f"DESIGN {d.source!r}: its name 'open_loop' is the report's open-loop baseline's "
                                     f"and its controller a {d.section('controller').type}; give it another name "
                                     "(the 'name' key of its file)")
    named = [c for c in options.controllers or () if isinstance(c, str)]
    keys = [report_controller_key(c) for c in named]
    for i, k in enumerate(keys):
        if k in keys[:i]:
            j = keys.index(k)
            same = f"{named[j]!r} and {named[i]!r} are the same design" if named[i] != named[j] else \
                f"{named[i]!r} is given twice"
            raise ParameterError(f"controllers = {','.join(named)!r}: {same}; name each controller once")


def _as_typed(design: Design) -> str:
    """How a user names ``design`` on the command line: a shipped design by its name, else its file."""
    folder = designs_dir()
    return design.name if folder is not None and Path(design.source).parent == folder else design.source


def check_report(designs: Sequence[Design], options: ReportOptions) -> tuple[ReportOptions, list[str]]:
    """Check a report's designs and options together, before any work; decide its seed and samples.

    Parameters
    ----------
    designs : sequence of Design
        The designs of the report (the built-in default if empty).
    options : ReportOptions

    Returns
    -------
    options : ReportOptions
        With ``seed`` and ``samples`` decided (:func:`segctrl.report.context.resolved_options`).
    warnings : list of str
        "warning: ..." lines for settings that are legal but probably not meant: ``nonlinear_samples``
        with no controller it applies to or above ``samples``, a seed given over the campaign design's,
        a campaign design's ``[montecarlo] samples`` not used, the shipped campaign run for a
        transporter that is not the report's.

    Raises
    ------
    ParameterError
        A design given twice (or two of one name), a controller named twice, controller names beside
        designs with a ``[controller]`` table (those designs are what the report covers), a size
        above the limits (:func:`preflight`).
    """
    designs = list(designs) or [default_design()]
    _check_unique(designs, options)
    named = [c for c in options.controllers or () if isinstance(c, str)]
    user = [d for d in designs if d.section("controller") is not None]
    if named and user:
        raise ParameterError(
            f"controllers = {','.join(named)!r}: not used beside designs with a [controller] table "
            f"({', '.join(d.name for d in user)}): the report covers those designs; name the shipped designs "
            f"as DESIGN beside them instead (segctrl report {' '.join([*map(_as_typed, user), *named])})")
    warnings: list[str] = []
    resolved = resolved_options(designs, options)
    campaign, table = campaign_settings(designs)
    n = REPORT_SAMPLES if resolved.samples is None else resolved.samples
    if campaign is not None and options.seed is not None and "seed" in table and int(table["seed"]) != options.seed:
        warnings.append(f"warning: --seed {options.seed} overrides the [montecarlo] seed {table['seed']} of "
                        f"{campaign.source}: the report's samples are not that campaign's")
    if campaign is not None and options.samples is None and "samples" in table and int(table["samples"]) != n:
        warnings.append(f"warning: the report runs {n} Monte Carlo samples per controller (--samples, default "
                        f"{REPORT_SAMPLES}), not the [montecarlo] samples = {table['samples']} of {campaign.source}; "
                        f"give --samples {table['samples']} to run them")
    if campaign is None and n > 0 and designs[0].params != TransporterParams():
        warnings.append(f"warning: no design has an [uncertainty] table: the Monte Carlo runs the shipped campaign "
                        f"robust.toml (riders on the report's transporter, seed {resolved.seed}), not on the "
                        f"transporter of {designs[0].source}; add an [uncertainty] table to it for its own")
    planned = _planned(designs, options)
    if options.estimator not in (None, "none") and all(kind == "open_loop" for _, kind, _ in planned):
        warnings.append(f"warning: --estimator {options.estimator} has no effect: the report's only controller is "
                        "an open loop, which measures nothing")
    if options.nonlinear_samples is not None:
        k = options.nonlinear_samples
        nonlinear = [key for key, _, linear in planned if not linear]
        if not nonlinear:
            warnings.append(f"warning: --nonlinear-samples {k} has no effect: no controller of this report lacks a "
                            "linear form (it sets the Monte Carlo samples of the MPCs)")
        elif k > n:
            warnings.append(f"warning: --nonlinear-samples {k} is above --samples {n}: "
                            f"{', '.join(nonlinear)} run {n} (the first N of the same samples, N <= --samples)")
    preflight(resolved, designs)
    return resolved, warnings


def preflight(options: ReportOptions, designs: Sequence[Design] | None = None) -> None:
    """Refuse a report whose Monte Carlo cannot fit (:func:`segctrl.limits.check_campaign`).

    The controllers are those the build will cover (:func:`check_report`'s rule; the default
    report's without ``designs``); those without a linear form (the MPCs) are counted as stepped, on
    ``nonlinear_samples`` samples (all of them when it is None, the default: an upper bound, as the
    batched MPCs run faster and a controller stepped run by run fewer).
    """
    samples = REPORT_SAMPLES if options.samples is None else options.samples
    planned = _planned(list(designs) if designs else [default_design()], options)
    stepped = sum(1 for _, _, linear in planned if not linear)
    check_campaign(samples, 10.0, linear=len(planned) - stepped, stepped=stepped,
                   stepped_samples=samples if options.nonlinear_samples is None else
                   min(samples, options.nonlinear_samples), workers=max(1, options.workers))


def _refuse_unbuildable(ctx: ReportContext) -> None:
    """Raise the error of a design named for the report whose controller cannot be designed (an
    uncontrollable input set, say): bad input, as in ``segctrl design``, refused before any section
    runs rather than shown as a failed section. The controllers are built once per build (cached)."""
    for e in controller_entries(ctx):
        if isinstance(e.cause, SegctrlError) and any(e.design is d for d in ctx.designs):
            raise e.cause


def _is_report_folder(out: Path) -> bool:
    """True if ``out`` holds a report segctrl wrote (its summary.json names the report and the version)."""
    try:
        summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    return isinstance(summary, dict) and "report" in summary and "segctrl_version" in summary


def check_out_folder(out: str | os.PathLike[str], what: str = "report folder") -> None:
    """Refuse, before any work, a report folder that holds anything but a previous report.

    A build writes index.html, summary.json and figures/ into its folder and removes the figures
    of the previous build it replaces: into a folder of the user's (``--out .``, ``--out ~/Documents``)
    it would overwrite and remove their files. A new or empty folder, or one a build wrote (its
    summary.json), is accepted.

    Raises
    ------
    FileAccessError
        ``out`` is a folder with files, and no report of segctrl.
    """
    path = Path(out)
    if not path.is_dir():
        return
    try:
        names = sorted(p.name for p in path.iterdir())
    except OSError:
        return  # check_writable names what is wrong with the folder itself
    if not names or _is_report_folder(path):
        return
    shown = ", ".join(names[:3]) + (f" and {len(names) - 3} more" if len(names) > 3 else "")
    raise FileAccessError(f"{what} '{os.fspath(out)}' holds files that are not a segctrl report ({shown}): a report "
                          "would overwrite index.html and summary.json and remove figures there; choose a new or "
                          "empty folder")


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
    if os.fspath(out_dir if out_dir is not None else out) == "":
        raise ParameterError("out_dir = '': an empty path is no report folder; name the folder to write")
    # bad combinations and a size that cannot fit are refused before any folder or store exists
    options, warnings = check_report(designs, options)

    check_writable(out, "report folder", folder=True)
    check_out_folder(out)  # nothing a user keeps in a folder is overwritten or removed
    out.parent.mkdir(parents=True, exist_ok=True)
    clean_stale_partials(out)
    plan = list(sections if sections is not None else SECTIONS)
    t0 = time.perf_counter()
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.partial-", dir=out.parent))
    ctx: ReportContext | None = None
    blas = contextlib.ExitStack()
    # BLAS on one thread in this process for the build (the workers have one each): its matrices are
    # small (6 x 6 exponentials, eigenvalues, solves), and a second BLAS thread waking for each of them
    # while the workers hold both cores made a 6 x 6 matrix exponential take about 1 ms instead of 15 us
    import scipy.linalg  # noqa: F401  (scipy's own BLAS loaded, so that the limit covers it)

    blas.enter_context(one_blas_thread())
    try:
        import socket

        (tmp / OWNER_FILE).write_text(f"{os.getpid()} {socket.gethostname()}\n", encoding="utf-8")
        (tmp / "figures").mkdir()
        ctx = ReportContext(designs=designs, options=options, out_dir=tmp)
        if any(d.section("controller") is not None for d in designs):
            _refuse_unbuildable(ctx)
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
            "warnings": warnings,
            "elapsed_s": elapsed,
            "section_timings_s": progress.timings,
            "section_cpu_s": progress.cpu_timings,
            "background_wait_s": ctx.background.waited_s if ctx.background is not None else 0.0,
            "background_jobs_cpu_s": dict(ctx.background.job_cpu_s) if ctx.background is not None else {},
            # the figures' count and this process's CPU rendering them (PNG, SVG; their drawing and
            # layout are in the sections' times)
            "figure_render_cpu_s": dict(ctx.cache.get("figures:cpu_s", {"figures": 0, "png": 0.0, "svg": 0.0})),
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
        blas.close()
        shutil.rmtree(tmp, ignore_errors=True)
    progress.message(f"report written to {out / 'index.html'}")
    return ReportResult(out, summary, all_secs)
