"""The command line: ``python -m quadlab run | scenarios | bench | robustness``.

    python -m quadlab run                          # fly three-pillars, write its figures
    python -m quadlab run --all --out figures      # every scenario, and figures/run.json
    python -m quadlab scenarios                    # what can be flown
    python -m quadlab bench --json b.json --plot b.png
    python -m quadlab bench --flights --jobs 2     # the outcomes only, flights in 2 workers
    python -m quadlab robustness --jobs 2          # the sweep in 2 worker processes
    python -m quadlab robustness --scheduler tcp://10.0.0.5:8786   # on a Dask cluster
    python -m quadlab robustness --monte-carlo 40 --seed 1         # 40 random plants

``run`` exits with 1 if a flight collided or missed its target, else 0. Bad arguments exit
with argparse's code 2 and a usage message.
"""

from __future__ import annotations

import argparse
import json
import logging
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from . import _validate, fallbacks, parallel, presets, robustness, scenarios
from .prediction import PredictionName

__all__ = ["build_parser", "main"]

DEFAULT_SCENARIO = "three-pillars"


def _argument(option: str, parse: Callable[[str], object], kind: str, check: Callable) -> Callable:
    """An argparse type for ``option``: ``parse`` the text (``kind`` says what it must be), then
    ``check`` the value with a :mod:`quadlab._validate` function. Either failure becomes
    argparse's usage error (exit code 2) naming the option and the value."""

    def convert(text: str):
        try:
            value = parse(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{option} must be {kind}, got {text!r}") from None
        try:
            return check(option, value)
        except ValueError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None

    return convert


_t_end = _argument("--t-end", float, "a number of seconds", _validate.positive)
_config = _argument("--configs", str, "NAME or NAME:compiled",
                    lambda option, label: _check_config(label))
_duration = _argument("--durations", float, "a number of seconds", _validate.positive)
_wind = _argument("--winds", float, "a force in N", _validate.nonnegative)
_jobs = _argument("--jobs", int, "an integer",
                  lambda option, n: _validate.integer(option, n, minimum=1))
_memory_flights = _argument(
    "--memory-flights", int, "an integer", lambda option, n: _validate.integer(option, n, minimum=0)
)
_monte_carlo = _argument("--monte-carlo", int, "an integer",
                         lambda option, n: _validate.integer(option, n, minimum=1))
_seed = _argument("--seed", int, "an integer", _validate.seed)


def _check_scheduler(option: str, address: str) -> str:
    address = parallel.scheduler_address(option, address)
    if not parallel.dask_available():
        raise ValueError(f"{option} needs Dask's distributed scheduler, the "
                         f"{parallel.DASK_EXTRA!r} extra: pip install -e "
                         f"\".[{parallel.DASK_EXTRA}]\"")
    return address


_scheduler = _argument("--scheduler", str, "an address", _check_scheduler)


def _where_flights_run(parser, jobs_help: str) -> None:
    """--jobs and --scheduler, which exclude each other."""
    where = parser.add_argument_group(
        "where the flights run", "worker processes on this machine (joblib), or the workers of "
        f"a running Dask cluster (the {parallel.DASK_EXTRA!r} extra); the rows are the same "
        "either way")
    either = where.add_mutually_exclusive_group()
    either.add_argument("--jobs", type=_jobs, default=None, metavar="N", help=jobs_help)
    either.add_argument("--scheduler", type=_scheduler, default=None, metavar="ADDRESS",
                        help="fly on the Dask cluster of this scheduler, [PROTOCOL://]HOST:PORT "
                        "(e.g. tcp://10.0.0.5:8786); every worker must import quadlab")


def _check_config(label: str) -> str:
    from .bench import Config

    return Config.parse(label).name


LOOP_PRESET = "fast"
"""The preset ``run`` and ``robustness`` fly unless told otherwise: the fast loop, whose solve
time's p99 fits half its 20 ms period (``python -m quadlab bench --configs fast``)."""


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``python -m quadlab``."""
    parser = argparse.ArgumentParser(
        prog="python -m quadlab",
        description="Fly the course's quadcopter NMPC, list its scenarios, benchmark solvers, or "
        "sweep disturbances.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    run = sub.add_parser("run", help="fly scenarios in closed loop and write their figures")
    which = run.add_mutually_exclusive_group()
    which.add_argument(
        "--scenario", choices=scenarios.names(), default=DEFAULT_SCENARIO, metavar="NAME",
        help=f"the scenario to fly (default {DEFAULT_SCENARIO}; one of: "
        f"{', '.join(scenarios.names())})",
    )
    which.add_argument("--all", action="store_true", help="fly every scenario")
    run.add_argument("--t-end", type=_t_end, default=None, metavar="S",
                     help="flight time [s] (default: each scenario's own)")
    run.add_argument("--out", type=Path, default=Path("figures"), metavar="DIR",
                     help="where to write the PNGs (default: figures)")
    run.add_argument("--json", type=Path, default=None, metavar="PATH",
                     help="where to write one summary per flight (default: DIR/run.json)")
    run.add_argument("--no-progress", action="store_true", help="no progress bar")
    run.add_argument("--preset", choices=presets.names(), default=LOOP_PRESET, metavar="NAME",
                     help=f"the controller's preset (default: {LOOP_PRESET}, the RTI at 50 Hz; "
                     "default: the course's 10 Hz NMPC)")
    run.add_argument("--prediction", choices=_validate.choices(PredictionName), default="tracker",
                     help="where the moving obstacles' predictions come from (default: tracker)")

    sub.add_parser("scenarios", help="list the scenarios")

    _bench_parser(sub)
    _robustness_parser(sub)
    site = sub.add_parser("site", help="build the course as a static website (the site extra)")
    site.add_argument("--out", type=Path, default=None, metavar="DIR",
                      help="where to write it (default: site/ at the repository root)")
    return parser


def _bench_parser(sub) -> None:
    b = sub.add_parser(
        "bench", help="benchmark solver configurations on the scenarios",
        description="Time every configuration on every scenario. The timing runs are serial, "
        "in one process: solves timed in parallel workers share the cores and disturb each "
        "other's times. --flights flies the same flights in parallel for their outcomes only.")
    course = [n for n in scenarios.names() if n not in scenarios.TRAPS + scenarios.MOVING]
    b.add_argument("--scenarios", nargs="+", choices=scenarios.names(), default=None,
                   metavar="NAME", help=f"default: the course's ({', '.join(course)}; the traps "
                   "are left to guidance, the moving ones to their prediction)")
    b.add_argument("--configs", nargs="+", type=_config, default=None,
                   metavar="NAME", help=f"default: {' '.join(presets.COMPARED)} (all: "
                   f"{', '.join(presets.names())}; NAME:compiled compiles its functions)")
    b.add_argument("--t-end", type=_t_end, default=None, metavar="S",
                   help="flight time [s] of every scenario (default: each scenario's own)")
    b.add_argument("--memory-flights", type=_memory_flights, default=3, metavar="K",
                   help="identical flights for the memory-growth check (0: skip; default 3)")
    b.add_argument("--json", type=Path, default=Path("figures/bench.json"), metavar="PATH",
                   help="where to write the results (default: figures/bench.json)")
    b.add_argument("--plot", type=Path, default=Path("figures/bench_solve_times.png"),
                   metavar="PATH", help="where to write the solve-time figure "
                   "(default: figures/bench_solve_times.png)")
    b.add_argument("--no-progress", action="store_true", help="no progress bar")
    b.add_argument("--flights", action="store_true",
                   help="fly the flights in parallel (--jobs, --scheduler) and report their "
                   "outcomes only (success, reached, clearance, cost, defect), without timings "
                   "or the solve-time figure; without it the bench times its solves serially")
    _where_flights_run(b, "worker processes for --flights (default: every core)")


def _robustness_parser(sub) -> None:
    r = sub.add_parser(
        "robustness",
        help="fly every scenario under wind, gusts, mass and inertia errors and noise",
    )
    r.add_argument("--scenarios", nargs="+", choices=scenarios.names(), default=None,
                   metavar="NAME", help=f"default: all ({', '.join(scenarios.names())})")
    r.add_argument("--set", choices=("all", "gusty", "steady"), default="all",
                   help="the gusty-and-noisy flights, the steady ones, or both (default)")
    r.add_argument("--estimator", choices=("ekf", "mhe", "none"), default="ekf",
                   help="the disturbance estimator (none: the nominal NMPC; default ekf)")
    r.add_argument("--config", choices=presets.names(), default=LOOP_PRESET, metavar="NAME",
                   help=f"the controller's preset (default: {LOOP_PRESET}, the fast loop; "
                   "default: the course's 10 Hz NMPC)")
    r.add_argument("--json", type=Path, default=None, metavar="PATH",
                   help="where to write the rows (default: figures/robustness.json, "
                   "figures/outages.json with --outages, figures/montecarlo.json with "
                   "--monte-carlo)")
    r.add_argument("--no-progress", action="store_true", help="no progress bar")
    o = r.add_argument_group(
        "the outage set", "--outages flies every scenario with the solver out for a while "
        "(every solve of those samples fails), under steady winds, and prints the true "
        "clearance to the obstacles and the floor")
    o.add_argument("--outages", action="store_true", help="fly the outage set")
    o.add_argument("--fallback", nargs="+", choices=fallbacks.names(), default=None,
                   metavar="NAME", help="the fallbacks to fly, each on the same outages "
                   f"(default: the full stack's, {presets.FULL_STACK_FALLBACK}; one of: "
                   f"{', '.join(fallbacks.names())})")
    o.add_argument("--durations", nargs="+", type=_duration, default=None, metavar="S",
                   help="outage lengths [s] (default: "
                   f"{' '.join(f'{t:g}' for t in robustness.OUTAGE_DURATIONS)})")
    o.add_argument("--starts", nargs="+", choices=_validate.choices(robustness.OutageStart),
                   default=None, help="where each outage starts (default: "
                   f"{' '.join(robustness.OUTAGE_STARTS)})")
    o.add_argument("--winds", nargs="+", type=_wind, default=None, metavar="N",
                   help="steady wind forces [N], each from "
                   f"{len(robustness.OUTAGE_DIRECTIONS)} directions (default: "
                   f"{' '.join(f'{w:g}' for w in robustness.OUTAGE_WINDS)})")
    m = r.add_argument_group(
        "the Monte Carlo set", "--monte-carlo N draws N random plants (wind direction and "
        "force, gusts, mass, inertia, noise) from --seed, each on a scenario drawn from "
        "--scenarios, and reports the pass rate with its 95 % Wilson interval")
    m.add_argument("--monte-carlo", type=_monte_carlo, default=None, metavar="N",
                   help="fly N random plants instead of the sweep")
    m.add_argument("--seed", type=_seed, default=None, metavar="S",
                   help="the seed of the draws (default 0); draw i depends on (S, i) only")
    r.add_argument("--t-end", type=_t_end, default=None, metavar="S",
                   help="flight time [s] of every flight of the sweep or the Monte Carlo set "
                   "(default: each scenario's own)")
    _where_flights_run(r, "worker processes (default: every core; the rows are the same "
                       "whatever N)")


def _plural(noun: str, n: int) -> str:
    if n == 1:
        return noun
    return noun + ("es" if noun.endswith(("s", "x")) else "s")


def _cmd_scenarios() -> int:
    print(f"{'name':18s} {'seed':>4s}  {'obstacles':20s} description")
    for name in scenarios.names():
        sc = scenarios.get(name)
        kinds: dict[str, int] = {}
        for obs in sc.all_obstacles:
            kind = type(getattr(obs, "shape", obs)).__name__.lower()
            kind = f"moving {kind}" if obs in sc.moving else kind
            kinds[kind] = kinds.get(kind, 0) + 1
        obstacles = ", ".join(f"{n} {_plural(k, n)}" for k, n in kinds.items())
        seed = "-" if sc.seed_number is None else str(sc.seed_number)
        print(f"{name:18s} {seed:>4s}  {obstacles:20s} {sc.description}")
    return 0


def _summary(result) -> dict:
    """The headline numbers of one flight for ``run --json``."""
    from .robustness import floor_clearance, mean_tail_error

    s = result.summary()
    laws, counts = np.unique(result.law, return_counts=True)
    return {
        "scenario": result.scenario, "reached": s.reached, "final_error_m": s.final_error,
        "mean_error_last_2s_m": mean_tail_error(result),
        "min_clearance_obstacles_m": s.min_clearance,
        "min_clearance_floor_m": floor_clearance(result),
        "solve_median_s": s.solve_median, "solve_p95_s": s.solve_p95, "solve_max_s": s.solve_max,
        "laws": {str(k): int(n) for k, n in zip(laws, counts, strict=True)},
        "moving_obstacles": len(result.moving),
    }


def _cmd_run(args: argparse.Namespace) -> int:
    # Before anything imports pyplot: render off screen.
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .plotting import (
        plot_controls,
        plot_flight_3d,
        plot_moving_top,
        plot_states,
        plot_top_view,
    )

    names = scenarios.names() if args.all else (args.scenario,)
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for name in names:
        result = presets.fly(name, t_end=args.t_end, progress=not args.no_progress,
                             preset=args.preset,
                             prediction=args.prediction)
        rows.append((name, result.summary(), _summary(result)))
        figures = [
            ("3d", plot_flight_3d(result, title=name, predictions_on_top=True)),
            ("top", plot_moving_top(result) if result.moving else plot_top_view(result)),
            ("states", plot_states(result)),
            ("controls", plot_controls(result, zoom=1.0)),
        ]
        for suffix, fig in figures:
            fig.savefig(out / f"{name}_{suffix}.png", dpi=80)
            plt.close(fig)
    print(
        f"{'scenario':18s} {'reached':>7s} {'final err m':>11s} {'min clear m':>11s} "
        f"{'success %':>9s} {'median ms':>9s} {'p95 ms':>7s} {'max ms':>7s}"
    )
    for name, s, _ in rows:
        print(
            f"{name:18s} {s.reached!s:>7s} {s.final_error:11.3f} {s.min_clearance:11.3f} "
            f"{100 * s.success_rate:9.1f} {1e3 * s.solve_median:9.1f} {1e3 * s.solve_p95:7.1f} "
            f"{1e3 * s.solve_max:7.1f}"
        )
    path = out / "run.json" if args.json is None else args.json
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps([row for _, _, row in rows], indent=1) + "\n")
    print(f"figures written to {out}/, summaries to {path}")
    failed = [name for name, s, _ in rows if s.collided or not s.reached]
    if failed:
        print(f"FAILED (collided or target missed): {', '.join(failed)}")
        return 1
    return 0


def _cmd_bench(args: argparse.Namespace) -> int:
    # Imported here: ``run`` needs neither the benchmark nor its figure.
    from . import bench
    from .plotting import plot_solve_times

    # Solver failures are part of what the benchmark measures; their log lines are noise here.
    logging.getLogger("quadlab").setLevel(logging.ERROR)
    where = {"jobs": args.jobs, "scheduler": args.scheduler} if args.flights else {}
    result = bench.run_bench(
        scenarios=args.scenarios,
        configs=args.configs,
        t_end=args.t_end,
        memory_flights=args.memory_flights,
        progress=not args.no_progress,
        **where,
    )
    print(result.report())
    if args.json is not None:
        print(f"results written to {result.save_json(args.json)}")
    if args.plot is not None and result.timed:
        args.plot.parent.mkdir(parents=True, exist_ok=True)
        plot_solve_times(result).savefig(args.plot, dpi=80)
        print(f"figure written to {args.plot}")
    return 0


def _cmd_robustness(args: argparse.Namespace) -> int:
    # Failed solves and fallbacks are what the sweep counts; their log lines are noise here.
    logging.getLogger("quadlab").setLevel(logging.CRITICAL)
    estimator = None if args.estimator == "none" else args.estimator
    if args.outages:
        return _cmd_outages(args, estimator)
    if args.monte_carlo is not None:
        return _cmd_monte_carlo(args, estimator)
    import time

    steady = {"all": None, "gusty": False, "steady": True}[args.set]
    t0 = time.perf_counter()
    rows = robustness.run_sweep(
        args.scenarios, steady, not args.no_progress, estimator, config=args.config,
        jobs=args.jobs, scheduler=args.scheduler, t_end=args.t_end,
    )
    print(robustness.format_table(rows))
    print(f"{len(rows)} flights in {time.perf_counter() - t0:.0f} s")
    path = Path("figures/robustness.json") if args.json is None else args.json
    print(f"rows written to {robustness.write_json(rows, path)}")
    return 0 if all(r.passed for r in rows) else 1


def _cmd_monte_carlo(args: argparse.Namespace, estimator) -> int:
    """``robustness --monte-carlo N``: random plants; 0 if every flight met its targets."""
    import time

    from . import montecarlo

    t0 = time.perf_counter()
    result = montecarlo.run_monte_carlo(
        args.monte_carlo, 0 if args.seed is None else args.seed, args.scenarios, args.jobs,
        args.scheduler, not args.no_progress, estimator, args.config, args.t_end,
    )
    print(montecarlo.format_monte_carlo(result))
    print(f"{result.n} flights in {time.perf_counter() - t0:.0f} s")
    path = Path("figures/montecarlo.json") if args.json is None else args.json
    print(f"rows written to {montecarlo.write_json(result, path)}")
    return 0 if result.passed == result.n else 1


def _cmd_outages(args: argparse.Namespace, estimator) -> int:
    """``robustness --outages``: the outage set, timed; 0 if every flight met its targets."""
    import time

    chosen = {"winds": args.winds, "durations": args.durations, "starts": args.starts}
    cases = robustness.outage_cases(
        args.scenarios, fallback_names=args.fallback or (presets.FULL_STACK_FALLBACK,),
        **{k: v for k, v in chosen.items() if v is not None},
    )
    t0 = time.perf_counter()
    rows = robustness.run_outages(cases, args.jobs, not args.no_progress, estimator,
                                  config=args.config, scheduler=args.scheduler)
    print(robustness.format_outage_table(rows))
    print(f"{len(rows)} flights in {time.perf_counter() - t0:.0f} s")
    path = Path("figures/outages.json") if args.json is None else args.json
    print(f"rows written to {robustness.write_json(rows, path)}")
    return 0 if all(r.passed for r in rows) else 1


def _check_robustness(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """Refuse options of one set given with another (argparse's usage error, exit code 2)."""
    if args.outages and args.monte_carlo is not None:
        parser.error("robustness: --outages and --monte-carlo exclude each other")
    if args.outages and args.t_end is not None:
        parser.error("robustness: --t-end is not for --outages (each outage flight lasts its "
                     "scenario's time plus the outage)")
    if args.seed is not None and args.monte_carlo is None:
        parser.error("robustness: --seed needs --monte-carlo")


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit code (argparse exits with 2 on bad arguments)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command == "run":
        return _cmd_run(args)
    if args.command == "scenarios":
        return _cmd_scenarios()
    if args.command == "bench":
        if not args.flights and (args.jobs is not None or args.scheduler is not None):
            parser.error("bench: --jobs and --scheduler need --flights (the timing runs stay "
                         "serial: solves timed in parallel workers disturb each other)")
        return _cmd_bench(args)
    if args.command == "robustness":
        _check_robustness(parser, args)
        return _cmd_robustness(args)
    if args.command == "site":
        from . import site  # imports Sphinx only when it builds

        return site.cli(args.out)
    parser.print_help()
    return 2
