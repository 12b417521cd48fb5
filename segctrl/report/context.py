"""What every section function receives: the designs, options, a figure writer, caches."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from segctrl.controllers.base import Controller
from segctrl.design import Design
from segctrl.errors import ParameterError
from segctrl.estimation.registry import ESTIMATOR_TYPES
from segctrl.linearization import design_model
from segctrl.params import TransporterParams
from segctrl.plant.registry import DEFAULT_PLANT, PLANTS, PlantSpec, plant_class, plant_from_design, plant_spec
from segctrl.plotting.style import render
from segctrl.report.background import Gathered, Pending
from segctrl.report.document import Animation, Figure
from segctrl.validation import Choice

__all__ = ["DEFAULT_CONTROLLERS", "DESIGN_FILES", "DESIGN_NAMES", "REPORT_SAMPLES", "REPORT_SEED", "ReportContext",
           "ReportOptions", "campaign_settings", "is_controller_entry", "object_controller", "object_label",
           "report_controller_key", "report_design_model", "resolved_options"]

#: The controllers of the full report, in the order of the recommendation table.
#: Controller name -> its shipped design file.
DESIGN_FILES: dict[str, str] = {
    "open_loop": "open_loop.toml",
    "pid_beta": "pid_beta.toml",
    "pid_cascade": "pid_cascade.toml",
    "lqr": "lqr.toml",
    "lqi": "lqi_speed.toml",
    "mpc_linear": "mpc_linear.toml",
    "mpc_nonlinear": "mpc_nonlinear.toml",
    "mpc_linear_thrust": "mpc_linear_thrust.toml",
    "mpc_nonlinear_thrust": "mpc_nonlinear_thrust.toml",
}
#: Other names of the report's controllers: a shipped design's own name (its file stem) where the
#: report's short name differs (``lqi_speed`` is ``lqi``).
DESIGN_NAMES: dict[str, str] = {f.removesuffix(".toml"): k for k, f in DESIGN_FILES.items()
                                if f.removesuffix(".toml") != k}


def report_controller_key(name: str) -> str:
    """The report's key of a controller named ``name``: the short names of :data:`DESIGN_FILES`
    and the shipped designs' own names (``lqi_speed``) both mean those shipped designs, as in
    every other command (``segctrl.controllers.registry.resolve_controller_name``).

    Raises
    ------
    ParameterError
        Any other name; a bare controller type (``type:KIND``) has no design for the report.
    """
    if name in DESIGN_FILES:
        return name
    if name in DESIGN_NAMES:
        return DESIGN_NAMES[name]
    valid = [*DESIGN_FILES, *DESIGN_NAMES]
    if name.startswith("type:"):
        raise ParameterError(f"controllers = {name!r}: the report compares shipped designs, not bare controller "
                             f"types; valid: {', '.join(valid)} (or give a design file as DESIGN)")
    return Choice(tuple(valid)).check("controllers", name)


#: The default report's controllers. The linear MPC on F_T alone is among them, so that the ranking on
#: thrust alone has an MPC; its nonlinear twin (``mpc_nonlinear_thrust``) is not, for the 60-s budget
#: on 2 cores (``benchmarks/report.py``, measured on a loaded machine): with both twins the build took
#: 313 CPU-s against 185 without them (x 1.69: the README's 33.8-s first run would become about 57 s,
#: its 36.7-s cold run about 62 s), with the linear twin alone 220 (x 1.19); the nonlinear twin is the
#: dear one (a 200-sample campaign: 7.9 CPU-s against 1.2 for the linear twin; its runs and recovery
#: searches step casadi likewise). Name it in ``controllers`` (``--controllers``) to add it.
DEFAULT_CONTROLLERS: tuple[str, ...] = (
    "open_loop", "pid_beta", "pid_cascade", "lqr", "lqi", "mpc_linear_thrust", "mpc_linear", "mpc_nonlinear",
)


#: Monte Carlo samples per controller when neither ``samples`` nor a campaign design sets them: the
#: report's budget (a design's ``[montecarlo] samples`` is a campaign's size, not the report's).
REPORT_SAMPLES: int = 1000
#: Campaign seed when neither ``seed`` nor the campaign design's ``[montecarlo]`` table sets one.
REPORT_SEED: int = 7


def campaign_settings(designs: list[Design] | tuple[Design, ...]) -> tuple[Design | None, dict[str, Any]]:
    """The named design whose ``[uncertainty]`` drives the report's Monte Carlo (None: the shipped
    robust.toml) and the keys its ``[montecarlo]`` table sets explicitly (``seed``, ``samples``, ...)."""
    for d in designs:
        if d.section("uncertainty") is not None:
            table = d.raw.get("montecarlo")
            return d, dict(table) if isinstance(table, dict) else {}
    return None, {}


def resolved_options(designs: list[Design] | tuple[Design, ...], options: ReportOptions) -> ReportOptions:
    """``options`` with ``seed`` and ``samples`` decided: the value given, else the campaign design's
    ``[montecarlo] seed`` (:func:`campaign_settings`) or :data:`REPORT_SEED`, and :data:`REPORT_SAMPLES`."""
    if options.seed is not None and options.samples is not None:
        return options
    _, table = campaign_settings(designs)
    seed = options.seed if options.seed is not None else int(table.get("seed", REPORT_SEED))
    samples = options.samples if options.samples is not None else REPORT_SAMPLES
    return replace(options, seed=seed, samples=samples)


@dataclass(frozen=True)
class ReportOptions:
    """Settings of one report build.

    Attributes
    ----------
    samples : int or None
        Monte Carlo samples per controller (the same samples for every controller). None
        (default): :data:`REPORT_SAMPLES` (1,000), the report's budget; a campaign design's
        ``[montecarlo] samples`` is not used (the build warns that it is not).
    nonlinear_samples : int or None
        Samples for controllers without a linear form (the MPCs): the first ones of the
        same samples. None (default): ``samples`` (up to the budgets of
        :mod:`segctrl.report.sections.montecarlo`, all 1,000) for a controller the engine steps
        for a whole chunk of runs at once (both MPCs), and for one stepped run by run (an
        IPOPT nonlinear MPC, say) as many as the report's time budget allows
        (:data:`~segctrl.report.sections.montecarlo.STEPPED_SAMPLE_BUDGET`); the Monte Carlo
        section says how many each ran.
    seed : int or None
        Campaign seed of the Monte Carlo and of every noisy scenario, an integer >= 0. None
        (default): the seed of the campaign design's ``[montecarlo]`` table (the first named design
        with an ``[uncertainty]`` table), so that the report's samples are the first ones of
        ``segctrl montecarlo DESIGN``; :data:`REPORT_SEED` (7) without one. A seed given that differs
        from the design's is used, with a warning.
    controllers : tuple or None
        Controllers to include: names (of :data:`DEFAULT_CONTROLLERS`, used when no design
        names its own; None: all of them), and controller objects built in Python
        (:class:`~segctrl.controllers.base.Controller`, or ``(label, controller)`` pairs),
        which are always included and run as designed (on the worker processes too: they
        travel as their class and ``get_params()``).
    plant : str or None
        The plant the closed loops run on, overriding the first design's ``[plant]`` type:
        a registered name ("ideal", "slip") or ``"package.module:Class"``. None (default):
        the first design's plant (its ``[plant]`` table; the ideal plant without one). The
        controllers are designed on that plant's design model
        (:func:`~segctrl.linearization.design_model`).
    svg : bool
        Also write each figure as SVG (PNG always).
    animation : bool
        Render the GIF animation (the slowest figure).
    fast : bool
        Coarser sweeps and shorter grids (tests); the full report otherwise.
    workers : int
        Worker processes that run the controllers without a linear form (their scenario
        runs, recovery searches and Monte Carlo samples) while the main process renders;
        0 runs everything in this process. The results do not depend on it.
    strict : bool
        Re-raise errors of a section instead of rendering them as a failed block.
    estimator : str or None
        A state estimator (segctrl.estimation.ESTIMATOR_TYPES) every designed controller runs on,
        overriding the designs' ``[estimator]`` tables (None: each design's own, if any).
    """

    samples: int | None = None
    nonlinear_samples: int | None = None
    seed: int | None = None
    controllers: tuple[Any, ...] | None = None
    plant: str | None = None
    svg: bool = True
    animation: bool = True
    fast: bool = False
    strict: bool = False
    workers: int = 2
    estimator: str | None = None

    def __post_init__(self) -> None:
        for name in ("samples", "nonlinear_samples", "workers", "seed"):
            v = getattr(self, name)
            if v is None and name != "workers":
                continue
            if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                raise ParameterError(f"{name} = {v!r}: must be an integer >= 0")
        if self.plant is not None and (not isinstance(self.plant, str)
                                       or (self.plant not in PLANTS and ":" not in self.plant)):
            raise ParameterError(f"plant = {self.plant!r}: must be None (the design's), one of "
                                 f"{', '.join(PLANTS)}, or 'package.module:Class'")
        if self.estimator is not None:
            Choice(ESTIMATOR_TYPES).check("estimator", self.estimator)
        if self.controllers is not None:
            if isinstance(self.controllers, str) or not isinstance(self.controllers, (tuple, list)):
                raise ParameterError(f"controllers = {self.controllers!r}: must be a tuple of names and "
                                     "Controller objects")
            object.__setattr__(self, "controllers", tuple(self.controllers))
            for c in self.controllers:
                if not (isinstance(c, str) or is_controller_entry(c)):
                    raise ParameterError(f"controllers: {c!r} is neither a controller name, a Controller nor a "
                                         "(label, Controller) pair")

            for c in self.controllers:  # an unknown name is bad input, refused before any work
                if isinstance(c, str):
                    report_controller_key(c)

    def described(self) -> dict[str, Any]:
        """JSON-ready options (a controller object by its label and class)."""
        from dataclasses import asdict, replace

        out = asdict(replace(self, controllers=None))
        if self.controllers is not None:
            out["controllers"] = [c if isinstance(c, str) else
                                  {"label": object_label(c), "class": type(object_controller(c)).__qualname__}
                                  for c in self.controllers]
        return out


def report_design_model(design: Design, params: Any, spec: PlantSpec) -> Any:
    """What a controller of ``design`` is designed for on the plant ``spec`` at the transporter ``params``.

    The transporter parameters for a plant whose design model is the closed form (the ideal
    and the slip plant: :func:`~segctrl.linearization.design_model`), else the plant object
    itself (a user's plant), whose design model is the linearization of its own equations
    (:func:`~segctrl.linearization.design_linear_model`) and which carries the transporter
    an MPC needs too.
    """
    on_plant = replace(design, params=params, sections={**design.sections, "plant": spec})
    model = design_model(on_plant)
    return model if isinstance(model, TransporterParams) else plant_from_design(on_plant)


def is_controller_entry(entry: Any) -> bool:
    """True for a Controller object or a (label, Controller) pair."""
    return isinstance(entry, Controller) or (isinstance(entry, tuple) and len(entry) == 2
                                             and isinstance(entry[0], str) and isinstance(entry[1], Controller))


def object_controller(entry: Any) -> Any:
    """The controller of a Controller / (label, Controller) entry."""
    return entry[1] if isinstance(entry, tuple) else entry


def object_label(entry: Any) -> str:
    """The key of a Controller / (label, Controller) entry: the label, or the controller's name."""
    return entry[0] if isinstance(entry, tuple) else str(entry.name)


@dataclass
class ReportContext:
    """Shared state of one build.

    Files go to ``out_dir``, a private temporary directory the builder publishes
    atomically when the build is complete (so plain writes are enough here).

    Attributes
    ----------
    designs : list of Design
        The designs named on the command line (the built-in default if none); the
        first one's transporter is the report's transporter.
    options : ReportOptions
    out_dir : Path
        The (temporary) directory figures are written to.
    cache : dict
        Results shared between sections (e.g. the closed-loop runs the recommendation
        reuses), keyed by the producing section. A value may be a
        :class:`~segctrl.report.background.Pending` job, resolved on first use.
    background : Background or None
        The build's worker processes (None: everything runs in this process).
    """

    designs: list[Design]
    options: ReportOptions
    out_dir: Path
    cache: dict[str, Any] = field(default_factory=dict)
    background: Any = None
    _keys: set[str] = field(default_factory=set)

    def __post_init__(self) -> None:
        self.options = resolved_options(self.designs, self.options)  # seed and samples decided once

    @property
    def samples(self) -> int:
        """Monte Carlo samples per controller, as decided (:func:`resolved_options`)."""
        return REPORT_SAMPLES if self.options.samples is None else int(self.options.samples)

    @property
    def seed(self) -> int:
        """The campaign seed, as decided (:func:`resolved_options`)."""
        return REPORT_SEED if self.options.seed is None else int(self.options.seed)

    @property
    def design(self) -> Design:
        """The first design: the report's transporter."""
        return self.designs[0]

    @property
    def params(self) -> Any:
        """The report's transporter parameters."""
        return self.design.params

    @property
    def plant_type(self) -> str:
        """The plant the closed loops run on: ``--plant``, else the first design's ``[plant]`` type."""
        return self.options.plant or plant_spec(self.design).type

    @property
    def plant_spec(self) -> PlantSpec:
        """The first design's ``[plant]`` table with :attr:`plant_type` as its type."""
        spec = plant_spec(self.design)
        return spec if spec.type == self.plant_type else PlantSpec(self.plant_type, spec.values, spec.source)

    @property
    def plant_class(self) -> type:
        """The class of :attr:`plant_type`."""
        return plant_class(self.plant_type, where=self.plant_spec.source)

    @property
    def default_plant(self) -> bool:
        """True when the closed loops run on the engine's default plant (the ideal plant, exactly)."""
        return self.plant_class is PLANTS[DEFAULT_PLANT]

    def ideal_plant_note(self, subject: str) -> str | None:
        """A note for a section that studies the ideal plant alone, when the closed loops run on another.

        None on the ideal plant; else "<subject> ... the ideal plant ...; the closed loops run on ...".
        """
        if self.default_plant:
            return None
        return (f"{subject} the ideal plant of eqs. (1)-(2) and does not apply to the {self.plant_type} plant "
                "as such; the controller sections, the Monte Carlo and the recovery run on the "
                f"{self.plant_type} plant, each controller designed on its design model.")

    def design_model(self, design: Design | None, params: Any) -> Any:
        """What a controller of the report is designed for: :func:`report_design_model` on the report's plant."""
        return report_design_model(design if design is not None else self.design, params, self.plant_spec)

    def cached(self, key: str, fn: Callable[[], Any]) -> Any:
        """``fn()`` computed once per build under ``key`` (or the background job's result)."""
        if key not in self.cache:
            self.cache[key] = fn()
        value = self.cache[key]
        if isinstance(value, Pending | Gathered):  # a background job's result, fetched once
            value = self.cache[key] = value.resolve()
        return value

    def _unique(self, key: str) -> str:
        safe = "".join(c if c.isalnum() or c in "-_" else "_" for c in key) or "figure"
        stem, n = safe, 2
        while stem in self._keys:
            stem, n = f"{safe}_{n}", n + 1
        self._keys.add(stem)
        return stem

    def figure(self, fig: Any, key: str, caption: str) -> Figure:
        """Write a matplotlib figure (or an Axes' figure) as PNG (and SVG), return the block.

        Rendered in segctrl's style (:func:`segctrl.plotting.style.render`); the plot
        functions' figures are not registered with pyplot, so there is nothing to close.
        """
        import time

        stem = self._unique(key)
        fig_dir = self.out_dir / "figures"
        fig_dir.mkdir(parents=True, exist_ok=True)
        t0 = time.process_time()
        png = render(fig, "png")
        (fig_dir / f"{stem}.png").write_bytes(png)
        files = [f"figures/{stem}.png"]
        t1 = time.process_time()
        if self.options.svg:
            (fig_dir / f"{stem}.svg").write_bytes(render(fig, "svg"))
            files.append(f"figures/{stem}.svg")
        stats = self.cache.setdefault("figures:cpu_s", {"figures": 0, "png": 0.0, "svg": 0.0})
        stats["figures"] += 1
        stats["png"] += t1 - t0
        stats["svg"] += time.process_time() - t1
        return Figure(stem, caption, png, tuple(files))

    def animation(self, gif: bytes, key: str, caption: str) -> Animation:
        """Write GIF bytes under figures/ and return the block."""
        stem = self._unique(key)
        (self.out_dir / "figures").mkdir(parents=True, exist_ok=True)
        (self.out_dir / "figures" / f"{stem}.gif").write_bytes(gif)
        return Animation(stem, caption, gif, (f"figures/{stem}.gif",))
