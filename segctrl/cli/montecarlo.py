"""``segctrl montecarlo``: robustness campaign over a design's [uncertainty], several controllers."""

from __future__ import annotations

import argparse
import math
import sys
from typing import Any

from segctrl.cli.common import add_command, add_json_arg, count_arg, emit_json
from segctrl.errors import SegctrlError

__all__ = ["MAX_WORKERS", "register", "run"]

#: Most local worker processes ``--workers`` starts.
MAX_WORKERS: int = 256


def _positive_int(name: str, minimum: int = 1) -> Any:
    """argparse type: an integer >= ``minimum`` (default 1) for the option ``name``."""
    return count_arg(name, minimum)


def register(sub: Any) -> None:
    p = add_command(
        sub, "montecarlo", design=None,
        help="robustness Monte Carlo: upright fraction per controller over uncertain riders",
        description="Run the same random samples of a design's [uncertainty] (rider mass and height, "
                    "pushes, noise, delay, limits...) through several controllers on the nonlinear plant, "
                    "store every sample in SQLite (resumable) and tabulate the upright fraction with its "
                    "Wilson 95% interval, percentiles and the worst samples.")
    p.add_argument("design", metavar="DESIGN", help="design file (TOML) or shipped design name (robust) with "
                                                    "[uncertainty] (and [montecarlo])")
    p.add_argument("--samples", type=_positive_int("--samples"), metavar="N",
                   help="number of samples (default [montecarlo])")
    p.add_argument("--seed", type=_positive_int("--seed", 0), metavar="S", help="campaign seed (default [montecarlo])")
    p.add_argument("--executor", choices=("serial", "processes", "dask"), default="serial",
                   help="serial (this process; the engine uses both cores), processes, or dask")
    p.add_argument("--scheduler", metavar="ADDRESS", help="Dask scheduler address (tcp://host:8786); "
                                                           "without it --executor dask starts a local cluster")
    p.add_argument("--workers", type=_positive_int("--workers"), metavar="K",
                   help="worker processes (default: CPU count)")
    p.add_argument("--store", metavar="PATH", help="SQLite results file (default <design>-seed<S>-n<N>-<hash>"
                                                   ".mc.sqlite, one per campaign, announced on stderr)")
    p.add_argument("--resume", action="store_true", help="continue the campaign in --store where it stopped "
                                                         "(without --samples: all the samples it holds)")
    p.add_argument("--controllers", metavar="NAME,NAME,...",
                   help="controllers to compare: 'design' (the design's [controller]), a shipped design's "
                        "name (pid_beta means designs/pid_beta.toml, as in segctrl simulate pid_beta), a design "
                        "file PATH.toml, or type:KIND for a bare controller type with its class defaults "
                        "(type:pid_beta: thrust 0 N), or CONTROLLER+ESTIMATOR (lqr+kalman: the label a campaign "
                        "on --estimator prints, that loop); default [montecarlo] controllers")
    p.add_argument("--estimator", "--estimators", dest="estimator", metavar="NAME,NAME,...",
                   help="run each controller on these state estimators (none, first_order, complementary, kalman, "
                        "ekf) on the design's [sensors]; per-estimator summaries on the same samples "
                        "(--estimators: the same option)")
    p.add_argument("--chunk-size", type=_positive_int("--chunk-size"), metavar="N", help="samples per task")
    p.add_argument("--export", metavar="FILE", action="append", default=[],
                   help="also write every sample to FILE.csv or FILE.parquet (repeatable)")
    p.add_argument("--rerun", type=_positive_int("--rerun", 0), metavar="IDX",
                   help="re-run sample IDX alone (redrawn from --seed; first of --controllers) and compare "
                        "with --store if given")
    p.add_argument("--plot", metavar="FILE.png", help="with --rerun: save the run's time responses")
    from segctrl.cli.simulate import add_rider_args

    add_rider_args(p, "a rider in every run (the design's [rider], else the default rider), the riders sampled: "
                      "delay uniform 0.10-0.25 s, gain from half to twice the rider's, lag from half to twice his "
                      "(unless [uncertainty] declares rider_delay, rider_gain, rider_lag); runs at least as long as "
                      "the ride (its wish, then tracking and settling judged)")
    add_json_arg(p, run, help="print one JSON object (no progress bar)")
    from segctrl.cli.plant_option import add_plant_arg

    add_plant_arg(p)


def _fmt(v: float, scale: float = 1.0, digits: int = 3) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    if math.isinf(v):
        return "inf"
    return f"{v * scale:.{digits}g}"


def _ok_cells(s: dict[str, Any]) -> list[str]:
    """The ok fraction and its Wilson interval (a run upright, without runaway, tracking its command)."""
    if s.get("ok_fraction") is None:
        return ["-", "-"]
    lo, hi = s["ok_ci95"]
    return [f"{100 * s['ok_fraction']:.2f}%", f"[{100 * lo:.2f}, {100 * hi:.2f}]%"]


def _table(result: Any) -> str:
    head = ["controller", "upright", "95% CI", "|theta| p95 (rad)", "settle p95 (s)", "F_T p95 (N)",
            "sat. p95", "speed err p95 (m/s)", "ok", "ok 95% CI"]
    rows = [head]
    for name, s in result.controllers.items():
        pc = s["percentiles"]
        lo, hi = s["ci95"]
        rows.append([name, f"{100 * s['upright_fraction']:.2f}%", f"[{100 * lo:.2f}, {100 * hi:.2f}]%",
                     _fmt(pc["max_abs_theta"]["p95"]), _fmt(pc["settling_time"]["p95"]),
                     _fmt(pc["peak_thrust"]["p95"]), _fmt(pc["time_saturated"]["p95"]),
                     _fmt(pc["speed_error"]["p95"]), *_ok_cells(s)])
    widths = [max(len(r[i]) for r in rows) for i in range(len(head))]
    return "\n".join("  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip() for r in rows)


def _print_report(result: Any) -> None:
    rate = result.ran / result.elapsed_s if result.elapsed_s > 0 else 0.0
    ex = result.executor
    print(f"{result.samples} samples, seed {result.seed}, {result.settings['t_end']:g} s runs; "
          f"uncertain: {', '.join(result.settings['uncertain']) or 'none'}")
    print(f"ran {result.ran} runs in {result.elapsed_s:.1f} s ({rate:,.0f} runs/s) on {ex['executor']}"
          f"{' x' + str(ex['workers']) if ex['executor'] != 'serial' else ''}"
          f"{' (resumed)' if result.resumed else ''}"
          f"{' (the stored result: nothing recomputed)' if result.stored else ''}; store {result.store}")
    print()
    print(_table(result))
    for name, s in result.controllers.items():
        if s.get("failed"):
            counts = ", ".join(f"{k} {v}" for k, v in s["failed"].items())
            print(f"{name}: failed {counts}, tipped {s['tipped']} (of {s['samples']}); settling not judged in "
                  f"{s['settle_unjudged']} (runs too short after their last disturbance, counted ok)")
    for name, s in result.controllers.items():
        bad = [w for w in s["worst"] if w["tipped"]][:3]
        if bad:
            print(f"\nworst samples of {name} (re-run alone with):")
            for w in bad:
                print(f"  #{w['idx']}: tipped at {w['time_upright']:.2f} s; {w['rerun']}")
        by = s["failure_by_parameter"].get("rider_mass")
        if by and s["tipped"]:
            cells = [f"{b['lo']:.0f}-{b['hi']:.0f}: {100 * b['rate']:.0f}%" for b in by if b["n"]]
            print(f"  {name} failure rate by rider_mass (kg): " + ", ".join(cells))


def _names(option: str, text: str | None) -> list[str] | None:
    """The comma-separated names of ``option`` (None when it is not given); an empty list is refused."""
    from segctrl.cli import UsageError

    if text is None:
        return None
    names = [c.strip() for c in text.split(",") if c.strip()]
    if not names:
        what, default = (("estimator", "the full state") if option == "--estimator" else
                         ("controller", "the design's [montecarlo] controllers"))
        raise UsageError(f"{option} {text!r}: names no {what}; give NAME,NAME,... or leave {option} out for "
                         f"{default}")
    return names


def check_options(args: argparse.Namespace) -> list[str]:
    """Refuse combinations of options that cannot mean what they say; the warnings of ignored ones.

    Run before the design is loaded or anything is run.
    """
    from segctrl.cli import UsageError

    controllers = _names("--controllers", args.controllers)
    estimators = _names("--estimator", args.estimator)
    from segctrl.cli.simulate import rider_from_args

    rider_from_args(args, None)  # --rider-delay / --rider-speed: with --rider, in range (before any work)
    if args.plot and args.rerun is None:
        raise UsageError(f"--plot {args.plot}: draws the re-run of one sample; give --rerun IDX (a campaign "
                         "has no time responses to draw)")
    if args.rerun is not None:
        if estimators is not None:
            raise UsageError(f"--estimator {args.estimator}: --rerun re-runs one loop: name it in --controllers as "
                             f"CONTROLLER+ESTIMATOR (e.g. --controllers lqr+{estimators[0]})")
        ignored = [opt for opt, given in (
            ("--resume", args.resume), ("--export", bool(args.export)), ("--chunk-size", args.chunk_size is not None),
            ("--workers", args.workers is not None), ("--scheduler", args.scheduler is not None),
            ("--executor", args.executor != "serial")) if given]
        if ignored:
            raise UsageError(f"--rerun {args.rerun}: re-runs one sample in this process; "
                             f"{', '.join(ignored)} apply to a campaign (leave them out)")
        return []
    if estimators is not None and controllers:
        joined = [c for c in controllers if "+" in c]
        if joined:
            raise UsageError(f"--controllers {joined[0]}: already names its estimator; with --estimator give the "
                             f"controllers alone (--controllers {joined[0].rpartition('+')[0]} --estimator "
                             f"{args.estimator})")
    warnings = []
    if args.workers is not None and args.executor == "serial":
        warnings.append(f"warning: --workers {args.workers} is ignored with --executor serial (this process); "
                        "--executor processes or dask starts workers")
    elif args.workers is not None and args.scheduler is not None:
        warnings.append(f"warning: --workers {args.workers} is ignored with --scheduler: the cluster at "
                        f"{args.scheduler} has its own workers")
    return warnings


def _rerun(args: argparse.Namespace, design: Any) -> int:
    from pathlib import Path

    from segctrl.cli import UsageError
    from segctrl.errors import SegctrlError
    from segctrl.robustness.campaign import rerun_sample

    names: list[Any] = _names("--controllers", args.controllers) or [None]
    if len(names) > 1:
        raise UsageError("--rerun: give one controller in --controllers")
    size, seed = args.samples, args.seed
    if args.store:  # the campaign to compare with: its seed and size, and it must be this design's
        import hashlib
        import json

        from segctrl.robustness.store import ResultStore

        if not Path(args.store).is_file():
            raise UsageError(f"--store {args.store}: does not exist; --rerun compares with the store of the "
                             "campaign that ran the sample (leave --store out to re-run it alone)")
        with ResultStore.open(args.store) as db:
            held = json.loads(db.meta.get("fingerprint", "{}"))
            size = size if size is not None else int(db.meta.get("samples", 0)) or None
        if held.get("design_sha256") not in (None, hashlib.sha256(design.text.encode()).hexdigest()):
            raise UsageError(f"--store {args.store}: holds a campaign of another design (or of other design "
                             f"text) than {args.design}; give the design the campaign ran")
        if seed is None:
            seed = held.get("seed")
        elif held.get("seed") is not None and int(held["seed"]) != seed:
            raise UsageError(f"--seed {seed}: store {args.store} ran seed {held['seed']}, so its sample "
                             f"{args.rerun} is another one; leave --seed out (or give {held['seed']})")
    try:
        res, sample, choice = rerun_sample(design, args.rerun, names[0], seed=seed, samples=size)
    except SegctrlError as exc:
        if not str(exc).startswith("index = "):
            raise
        raise UsageError(f"--rerun {args.rerun}: {str(exc).partition(': ')[2]}") from None
    stored = None
    if args.store:
        from segctrl.robustness.store import ResultStore

        with ResultStore.open(args.store) as db:
            rows = [r for r in db.rows(choice.label, order=(("idx", False),), n_samples=args.rerun + 1)
                    if r["idx"] == args.rerun]
            stored = {m: rows[0][m] for m in db.metrics} if rows else None
            held_labels = ", ".join(db.controllers_run()) or "none recorded"
        if stored is None:
            print(f"warning: store {args.store} holds no run of '{choice.label}' for sample {args.rerun}: nothing "
                  f"to compare with (its controllers: {held_labels})", file=sys.stderr)
    if args.plot:
        res.plot(args.plot, title=f"{design.name} sample {args.rerun}: {choice.label}")
    metrics = {k: (v.item() if hasattr(v, "item") else v) for k, v in res.metrics.items()}
    verdict = res.verdict_flags()  # stored as 0/1 like the campaign's columns
    metrics.update({k: int(verdict[k]) for k in ("overspeed", "runaway", "not_settled", "settle_unjudged",
                                                 "unstable_loop", "ok")})
    if args.rider:  # stored under riders (segctrl.robustness.campaign.RIDER_FLAG)
        metrics["speed_tracking"] = int(verdict["tracking_failed"])
    if args.json:
        emit_json({"sample": args.rerun, "controller": choice.label, "parameters": sample, "metrics": metrics,
                   "stored_metrics": stored})
        return 0
    print(f"sample {args.rerun} ({choice.label}): " + ", ".join(f"{k}={v:.6g}" if isinstance(v, float) else
                                                                 f"{k}={v}" for k, v in sample.items()))
    for k, v in metrics.items():
        ref = "" if stored is None else f"   (stored {stored.get(k)})"
        print(f"  {k:16s} {v}{ref}")
    return 0


def run(args: argparse.Namespace) -> int:
    from segctrl.design import load_design
    from segctrl.robustness.campaign import run_campaign
    from segctrl.robustness.executors import make_executor
    from segctrl.robustness.progress import Progress

    warnings = check_options(args)  # before the design is loaded or anything runs
    design = load_design(args.design)
    if getattr(args, "plant", None):  # written into the design text: the workers re-parse it
        from segctrl.plant.registry import design_with_plant

        design = design_with_plant(design, args.plant)  # (also for --rerun)
    if args.rider:  # written into the design text too: [montecarlo] rider = true, the riders' spread
        from segctrl.cli.simulate import rider_warnings
        from segctrl.rider.settings import rider_settings
        from segctrl.robustness.campaign import base_scenario, design_with_rider

        design = design_with_rider(design, delay=args.rider_delay, top_speed_kmh=args.rider_speed)
        mc = design.section("montecarlo")
        warnings += rider_warnings(rider_settings(design), base_scenario(design, mc.t_end).speed_max)
    if args.rerun is not None:
        return _rerun(args, design)
    if design.section("uncertainty") is None:
        warnings.append(f"warning: {args.design} has no [uncertainty] table: every sample is the nominal "
                        "transporter")  # printed with the campaign's own warnings, once it ran
    controllers: Any = _names("--controllers", args.controllers)
    estimators = _names("--estimator", args.estimator)
    if estimators is not None:
        from segctrl.robustness.campaign import campaign_controllers

        if controllers is None and design.section("montecarlo") is not None:
            controllers = list(design.section("montecarlo").controllers) or None  # a MonteCarloSettings
        controllers = campaign_controllers(design, controllers, estimators)
    for path in args.export:
        if not path.endswith((".csv", ".parquet")):
            from segctrl.cli import UsageError

            raise UsageError(f"--export {path}: the file must end in .csv or .parquet")
    progress = Progress(enabled=False if args.json else None)
    from segctrl.cli import UsageError

    if args.workers is not None and args.workers > MAX_WORKERS:
        raise UsageError(f"--workers {args.workers}: at most {MAX_WORKERS} worker processes on one machine (each "
                         "one is a Python process; a cluster takes --executor dask --scheduler ADDRESS)")
    try:
        executor = make_executor(args.executor, workers=args.workers, scheduler=args.scheduler)
    except ValueError as exc:  # dask's own check of the address: bad input, not a bug
        if args.scheduler is None or isinstance(exc, SegctrlError):
            raise
        raise UsageError(f"--scheduler {args.scheduler!r}: {exc} (expected tcp://HOST:PORT)") from None
    chosen: list[str] = []

    def announce(line: str) -> None:  # the default store's path, a resume's sample count: before any run
        chosen.append(line)
        print(line, file=sys.stderr)

    try:
        result = run_campaign(design, samples=args.samples, seed=args.seed, controllers=controllers,
                              executor=executor, store=args.store, resume=args.resume,
                              chunk_size=args.chunk_size, progress=progress, announce=announce)
    except KeyboardInterrupt:
        progress.close()
        store = args.store or ("the store named above" if chosen else "the store")
        print(f"segctrl: interrupted; every finished chunk is in {store}: continue with --resume", file=sys.stderr)
        raise
    finally:
        progress.close()
        executor.close()
    result.warnings[:0] = warnings
    for line in result.warnings:
        print(line, file=sys.stderr)
    if args.export:
        from segctrl.robustness.metrics import to_csv, to_parquet
        from segctrl.robustness.store import ResultStore

        with ResultStore.open(result.store) as db:
            for path in args.export:
                (to_csv if path.endswith(".csv") else to_parquet)(db, path)
    if args.json:
        d = result.to_dict()
        d["samples_per_s"] = result.ran / result.elapsed_s if result.elapsed_s > 0 else None
        emit_json(d)
    else:
        _print_report(result)
    return 0
