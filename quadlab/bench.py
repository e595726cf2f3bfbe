"""The benchmark: every solver configuration flies every scenario in one process and one run.

A configuration is a named recipe that builds a controller for a scenario's obstacles. The
benchmark flies each (configuration, scenario) pair in closed loop and reports, per flight,
the solve success rate, the median / 95th percentile / worst solve time against the 0.1 s
sampling budget, the total compute, whether the target was reached, the minimum true
clearance, the build time, the closed-loop cost and the largest dynamics defect of the plans;
and, for the timing figures, the speed-up over ``seed-like`` in the same run. It also reports
the process's peak resident memory and whether memory grows from one flight to the next.

Timings depend on the machine and its load: compare ratios within one run, not absolute times
across runs. No test asserts on them.
"""

from __future__ import annotations

import gc
import json
import os
import platform
import resource
import shutil
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import casadi as ca
import numpy as np
from tqdm.auto import tqdm

from .dynamics import hover_thrust, make_dynamics
from .integrators import make_rk4
from .nmpc import NMPC
from .params import SEED_CODE_WEIGHTS, MPCConfig, QuadParams
from .rti import RTIController
from .scenarios import Scenario
from .scenarios import get as get_scenario
from .scenarios import names as scenario_names
from .simulate import SimResult, closed_loop

__all__ = [
    "BASELINE",
    "BUDGET",
    "CONFIGS",
    "DEFAULT_CONFIGS",
    "FATROP_OPTIONS",
    "SEED_IPOPT_OPTIONS",
    "TUNED_IPOPT_OPTIONS",
    "BenchConfig",
    "BenchResult",
    "BenchRow",
    "MemoryCheck",
    "closed_loop_cost",
    "current_rss_mb",
    "max_dynamics_defect",
    "memory_check",
    "peak_rss_mb",
    "plot_solve_times",
    "run_bench",
]

BUDGET = 0.1  # s, the NMPC's sampling time: a solve must finish within it
_MEMORY_T_END = 3.0  # s, flight time of the memory check's flights
BASELINE = "seed-like"

# The seed code's IPOPT options. Our NMPC defaults (tol 1e-6, adaptive mu, max_iter 200) are
# overridden with IPOPT's own defaults, which the seed ran with. max_cpu_time makes a result
# depend on the machine's speed; it is the seed's choice and stays.
SEED_IPOPT_OPTIONS: dict = {
    "ipopt.max_iter": 800,
    "ipopt.tol": 1e-8,
    "ipopt.mu_strategy": "monotone",
    "ipopt.acceptable_tol": 1e-8,
    "ipopt.acceptable_obj_change_tol": 1e-7,
    "ipopt.warm_start_init_point": "yes",
    "ipopt.constr_viol_tol": 1e-4,
    "ipopt.max_cpu_time": 60.0,
}

# Options on top of the NMPC's defaults (tol 1e-6, adaptive mu, warm_start_init_point yes).
# None: on the five scenarios, none of warm_start_bound_push / mult_bound_push of 1e-3 and
# 1e-6, the probing and loqo mu oracles, monotone mu from 1e-2..1e-4, mu_init 1e-2, tol 1e-4, a
# loose acceptable_tol or the limited-memory Hessian beat them on the worst solve (loqo had a
# lower median once); the small pushes slow the cold first solve most, whose guess is far off.
TUNED_IPOPT_OPTIONS: dict = {}

FATROP_OPTIONS: dict = {}


@dataclass(frozen=True)
class BenchConfig:
    """A named solver configuration of the benchmark.

    Parameters
    ----------
    name : str
    description : str
        One line for the table's legend.
    build : callable
        ``build(scenario) -> controller`` for :func:`quadlab.simulate.closed_loop`.
    needs : str
        An executable that must be on the PATH (e.g. ``"gcc"``); without it the configuration
        is skipped with a note in its rows.
    """

    name: str
    description: str
    build: Callable[[Scenario], object]
    needs: str = ""


def _seed_config(bound_s0: bool) -> MPCConfig:
    return MPCConfig(bound_s0=bound_s0, control_cost="absolute", **SEED_CODE_WEIGHTS)


def _seed_like(scenario: Scenario) -> NMPC:
    return NMPC(
        QuadParams(), _seed_config(True), scenario.obstacles,
        solver_options=SEED_IPOPT_OPTIONS, warm_start="previous", cold_guess="zeros",
    )


def _seed_free_s0(scenario: Scenario) -> NMPC:
    return NMPC(
        QuadParams(), _seed_config(False), scenario.obstacles,
        solver_options=SEED_IPOPT_OPTIONS, warm_start="previous", cold_guess="zeros",
    )


def _default(scenario: Scenario) -> NMPC:
    return NMPC(QuadParams(), MPCConfig(), scenario.obstacles, solver_options=TUNED_IPOPT_OPTIONS)


def _fatrop(scenario: Scenario) -> NMPC:
    return NMPC(
        QuadParams(), MPCConfig(), scenario.obstacles, solver="fatrop",
        solver_options=FATROP_OPTIONS,
    )


def _rti(scenario: Scenario) -> RTIController:
    return RTIController(QuadParams(), MPCConfig(), scenario.obstacles, qpsol="hpipm")


def _ipopt_jit(scenario: Scenario) -> NMPC:
    return NMPC(
        QuadParams(), MPCConfig(), scenario.obstacles, solver_options=TUNED_IPOPT_OPTIONS,
        jit=True,
    )


CONFIGS: dict[str, BenchConfig] = {
    c.name: c
    for c in (
        BenchConfig(
            "seed-like",
            "the seed: its IPOPT options and weights, a'Ra, s_0 bounded, previous-solution "
            "warm start, zero first guess",
            _seed_like,
        ),
        BenchConfig(
            "seed-free-s0",
            "seed-like, but the measured s_0 is left out of the state bounds",
            _seed_free_s0,
        ),
        BenchConfig(
            "default",
            "the course's setup: IPOPT with the NMPC's default options, shifted warm start "
            "with multipliers, s_0 free, hover-deviation cost",
            _default,
        ),
        BenchConfig(
            "fatrop",
            "fatrop (structure-exploiting interior point) on the stage-wise layout, "
            "shifted warm start",
            _fatrop,
        ),
        BenchConfig(
            "rti",
            "real-time iteration: one Gauss-Newton SQP step per sample, QP by hpipm",
            _rti,
        ),
        BenchConfig(
            "ipopt-jit",
            "default, with the NLP's functions compiled by gcc (the build takes minutes)",
            _ipopt_jit,
            needs="gcc",
        ),
    )
}

DEFAULT_CONFIGS = ("seed-like", "default", "fatrop", "rti")


# ---------------------------------------------------------------------------------------------
# Measures of one flight
# ---------------------------------------------------------------------------------------------


def closed_loop_cost(
    result: SimResult, config: MPCConfig | None = None, params: QuadParams | None = None
) -> float:
    """The sum of stage costs of the flown trajectory, sampled at the NMPC's instants.

    ``sum_k (s_k - s_r)' Q (s_k - s_r) + (a_k - a_ref)' R (a_k - a_ref)`` over the solve times,
    with the plant's true state s_k and the thrust a_k applied from that sample on. One
    yardstick for every controller: the weights and control-cost mode of ``config`` (default
    ``MPCConfig()``, whatever the controller itself was tuned with).
    """
    config = MPCConfig() if config is None else config
    params = QuadParams() if params is None else params
    stride = round(result.dt / (result.t[1] - result.t[0])) if len(result.t) > 1 else 1
    idx = np.arange(0, len(result.t) - 1, stride)
    e = result.states[idx] - result.target
    a_ref = hover_thrust(params) if config.control_cost == "hover_deviation" else 0.0
    u = result.controls[idx] - a_ref
    return float(np.sum(e**2 * np.array(config.q_diag)) + np.sum(u**2 * np.array(config.r_diag)))


def max_dynamics_defect(result: SimResult, params: QuadParams | None = None, euler_rates="full"):
    """The largest ``|s_{k+1} - F_rk4(s_k, a_k)|`` over every node of every successful plan.

    Returns 0.0 when no solve succeeded. A converged NLP gives a defect at its constraint
    tolerance; an RTI step gives the linearisation error of one step.
    """
    params = QuadParams() if params is None else params
    good = np.flatnonzero(result.success & ~result.fallback)
    if good.size == 0:
        return 0.0
    N = result.predictions.shape[1] - 1
    F = make_rk4(make_dynamics(params, euler_rates), result.dt).map(N)
    worst = 0.0
    for m in good:
        X, U = result.predictions[m], result.planned_controls[m]
        pred = np.asarray(F(X[:-1].T, U.T)).T
        worst = max(worst, float(np.max(np.abs(X[1:] - pred))))
    return worst


# ---------------------------------------------------------------------------------------------
# Memory
# ---------------------------------------------------------------------------------------------


def peak_rss_mb() -> float:
    """The peak resident memory of this process so far [MB] (``resource.getrusage``)."""
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    # Linux reports kilobytes, macOS bytes.
    return peak / 2**20 if platform.system() == "Darwin" else peak / 2**10


def current_rss_mb() -> float:
    """The resident memory of this process now [MB] (the peak where /proc is missing)."""
    try:
        with open("/proc/self/statm") as fh:
            pages = int(fh.read().split()[1])
        return pages * os.sysconf("SC_PAGE_SIZE") / 2**20
    except (OSError, ValueError, IndexError):
        return peak_rss_mb()


@dataclass(frozen=True)
class MemoryCheck:
    """Resident memory after each of several identical flights.

    Attributes
    ----------
    config, scenario : str
    rss_mb : tuple of float
        Resident memory after each flight [MB].
    growth_mb : float
        Last minus first [MB]: what each further flight leaked, summed.
    """

    config: str
    scenario: str
    rss_mb: tuple
    growth_mb: float


def memory_check(config: str = "default", scenario: str = "two-pillars", flights: int = 3,
                 t_end: float | None = None) -> MemoryCheck:
    """Fly the same scenario ``flights`` times, each with a fresh controller, and record the
    resident memory after each flight."""
    if flights < 2:
        raise ValueError(f"flights must be >= 2 to compare, got {flights!r}")
    cfg = _config(config)
    sc = get_scenario(scenario)
    rss = []
    for _ in range(flights):
        controller = cfg.build(sc)
        closed_loop(controller, sc, t_end=t_end)
        del controller
        gc.collect()
        rss.append(round(current_rss_mb(), 1))
    return MemoryCheck(config, sc.name, tuple(rss), round(rss[-1] - rss[0], 1))


# ---------------------------------------------------------------------------------------------
# The benchmark
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class BenchRow:
    """One flight of the benchmark: a configuration on a scenario (or all scenarios pooled).

    Times are in seconds, the clearance in metres. ``solve_max_warm`` is the worst solve
    after the first: the first starts cold (no previous plan) and could be done before take-off.
    ``cpu_*`` are process CPU times per solve. ``note`` says why a row holds no flight.
    """

    config: str
    scenario: str
    n_solves: int = 0
    success_rate: float = float("nan")
    solve_median: float = float("nan")
    solve_p95: float = float("nan")
    solve_max: float = float("nan")
    solve_total: float = float("nan")
    solve_max_warm: float = float("nan")
    iterations_median: float = float("nan")
    reached: bool = False
    min_clearance: float = float("nan")
    final_error: float = float("nan")
    build_time: float = float("nan")
    closed_loop_cost: float = float("nan")
    max_defect: float = float("nan")
    cpu_median: float = float("nan")
    cpu_max: float = float("nan")
    note: str = ""
    solve_times: tuple = field(default=(), repr=False)
    cpu_times: tuple = field(default=(), repr=False)

    @property
    def safe(self) -> bool:
        """Reached the target without touching an obstacle."""
        return bool(self.reached and self.min_clearance > 0)


def _stats(times: np.ndarray, warm: np.ndarray) -> dict:
    if times.size == 0:
        return {}
    return {
        "solve_median": float(np.median(times)),
        "solve_p95": float(np.percentile(times, 95)),
        "solve_max": float(np.max(times)),
        "solve_total": float(np.sum(times)),
        "solve_max_warm": float(np.max(warm)) if warm.size else float("nan"),
    }


def _config(name: str) -> BenchConfig:
    try:
        return CONFIGS[name]
    except KeyError:
        raise ValueError(
            f"unknown configuration {name!r}; valid names are: {', '.join(CONFIGS)}"
        ) from None


class _CpuTimed:
    """A controller proxy that records the process CPU time of every solve [s].

    Wall time counts the time the process waits for a core; on a loaded machine that
    dominates. CPU time does not, so it separates the solver's cost from the machine's load.
    """

    def __init__(self, controller) -> None:
        self._controller = controller
        self.cpu_times: list[float] = []

    def __getattr__(self, name):
        return getattr(self._controller, name)

    def solve(self, s0, s_ref, warm_start=None):
        t0 = time.process_time()
        sol = self._controller.solve(s0, s_ref, warm_start)
        self.cpu_times.append(time.process_time() - t0)
        return sol


def _fly(cfg: BenchConfig, sc: Scenario, t_end: float | None) -> tuple[BenchRow, SimResult | None]:
    if cfg.needs and shutil.which(cfg.needs) is None:
        return BenchRow(cfg.name, sc.name, note=f"skipped: no {cfg.needs} on the PATH"), None
    t0 = time.perf_counter()
    try:
        controller = cfg.build(sc)
    except ValueError as exc:
        note = f"build failed: {str(exc).splitlines()[0]}"
        return BenchRow(cfg.name, sc.name, note=note), None
    build_time = getattr(controller, "build_time", time.perf_counter() - t0)
    timed = _CpuTimed(controller)
    result = closed_loop(timed, sc, t_end=t_end)
    s = result.summary()
    times = np.asarray(result.solve_time, dtype=float)
    cpu = np.asarray(timed.cpu_times)
    row = BenchRow(
        cfg.name,
        sc.name,
        n_solves=s.n_solves,
        success_rate=s.success_rate,
        iterations_median=float(np.median(result.iterations)),
        reached=s.reached,
        min_clearance=s.min_clearance,
        final_error=s.final_error,
        build_time=float(build_time),
        closed_loop_cost=closed_loop_cost(result),
        max_defect=max_dynamics_defect(result, controller.params, controller.config.euler_rates),
        solve_times=tuple(times.tolist()),
        cpu_times=tuple(cpu.tolist()),
        cpu_median=float(np.median(cpu)),
        cpu_max=float(np.max(cpu)),
        **_stats(times, times[1:]),
    )
    return row, result


def _pooled(config: str, rows: Sequence[BenchRow]) -> BenchRow:
    flown = [r for r in rows if r.n_solves]
    if not flown:
        return BenchRow(config, "all", note=rows[0].note if rows else "")
    times = np.concatenate([np.asarray(r.solve_times) for r in flown])
    warm = np.concatenate([np.asarray(r.solve_times[1:]) for r in flown])
    cpu = np.concatenate([np.asarray(r.cpu_times) for r in flown])
    n = sum(r.n_solves for r in flown)
    return BenchRow(
        config,
        "all",
        n_solves=n,
        success_rate=sum(r.success_rate * r.n_solves for r in flown) / n,
        iterations_median=float(np.median([r.iterations_median for r in flown])),
        reached=all(r.reached for r in rows),
        min_clearance=min(r.min_clearance for r in flown),
        final_error=max(r.final_error for r in flown),
        build_time=max(r.build_time for r in flown),
        closed_loop_cost=sum(r.closed_loop_cost for r in flown),
        max_defect=max(r.max_defect for r in flown),
        note="" if len(flown) == len(rows) else "some scenarios not flown",
        solve_times=tuple(times.tolist()),
        cpu_times=tuple(cpu.tolist()),
        cpu_median=float(np.median(cpu)),
        cpu_max=float(np.max(cpu)),
        **_stats(times, warm),
    )


_RATIO_FIELDS = (
    "solve_median", "solve_p95", "solve_max", "solve_max_warm", "solve_total", "cpu_median",
    "cpu_max",
)


@dataclass(frozen=True)
class BenchResult:
    """Everything one benchmark run measured.

    Attributes
    ----------
    rows : tuple of BenchRow
        One per (configuration, scenario), in the order flown, then one pooled row per
        configuration (scenario ``"all"``).
    configs, scenarios : tuple of str
    memory : MemoryCheck or None
    peak_rss_mb : float
        Peak resident memory of the process at the end of the run [MB].
    nproc : int
        CPU cores available to the process.
    wall_time : float
        Wall time of the whole run [s].
    results : dict
        ``(config, scenario) -> SimResult`` of every flight, if the run kept them.
    """

    rows: tuple
    configs: tuple
    scenarios: tuple
    memory: MemoryCheck | None
    peak_rss_mb: float
    nproc: int
    wall_time: float
    results: dict = field(default_factory=dict, repr=False, compare=False)

    def row(self, config: str, scenario: str = "all") -> BenchRow:
        """The row of one configuration on one scenario (``"all"``: pooled)."""
        for r in self.rows:
            if r.config == config and r.scenario == scenario:
                return r
        raise ValueError(f"no row for configuration {config!r} on scenario {scenario!r}")

    def speedup(self, config: str, scenario: str = "all", statistic: str = "solve_max") -> float:
        """``seed-like``'s value of a timing statistic over this configuration's (same run)."""
        if statistic not in _RATIO_FIELDS:
            raise ValueError(f"statistic must be one of {_RATIO_FIELDS}, got {statistic!r}")
        if BASELINE not in self.configs:
            return float("nan")
        base = getattr(self.row(BASELINE, scenario), statistic)
        value = getattr(self.row(config, scenario), statistic)
        return float(base / value) if value > 0 else float("nan")

    def table(self, scenarios: Iterable[str] | None = None, timing: bool = True) -> str:
        """A plain-text table, one line per row; ``timing=False`` leaves out every column
        that depends on the machine's speed (for reproducible output)."""
        wanted = None if scenarios is None else set(scenarios)
        head = f"{'config':13s} {'scenario':16s} {'ok %':>5s} {'reached':>7s} {'clear m':>7s}"
        head += f" {'cost':>8s} {'defect':>8s}"
        if timing:
            head += (
                f" {'med ms':>7s} {'p95 ms':>7s} {'max ms':>8s} {'max2 ms':>8s} {'total s':>7s}"
                f" {'build s':>7s} {'cpu med':>7s} {'cpu max':>7s}"
                f" {'x med':>6s} {'x p95':>6s} {'x max':>6s} {'x max2':>6s} {'x tot':>6s}"
                f" {'x cpu':>6s} {'x cmax':>6s}"
            )
        lines = [head, "-" * len(head)]
        for r in self.rows:
            if wanted is not None and r.scenario not in wanted:
                continue
            if not r.n_solves:
                lines.append(f"{r.config:13s} {r.scenario:16s} {r.note}")
                continue
            line = (
                f"{r.config:13s} {r.scenario:16s} {100 * r.success_rate:5.1f} {r.reached!s:>7s}"
                f" {r.min_clearance:7.3f} {r.closed_loop_cost:8.0f} {r.max_defect:8.1e}"
            )
            if timing:
                ratios = [self.speedup(r.config, r.scenario, f) for f in _RATIO_FIELDS]
                line += (
                    f" {1e3 * r.solve_median:7.1f} {1e3 * r.solve_p95:7.1f}"
                    f" {1e3 * r.solve_max:8.1f} {1e3 * r.solve_max_warm:8.1f}"
                    f" {r.solve_total:7.2f} {r.build_time:7.2f}"
                    f" {1e3 * r.cpu_median:7.1f} {1e3 * r.cpu_max:7.1f} "
                    + " ".join(f"{x:6.1f}" for x in ratios)
                )
            if r.note:
                line += f"  ({r.note})"
            lines.append(line)
        return "\n".join(lines)

    def report(self) -> str:
        """The table, the legend, memory and the machine."""
        parts = [
            self.table(),
            "",
            "med/p95/max: wall time per solve; max2: worst after the first (cold) solve;",
            "cpu: process CPU time per solve (what the load does not inflate);",
            "x ...: seed-like's value / this configuration's (speed-up), same run.",
        ]
        for name in self.configs:
            parts.append(f"  {name}: {CONFIGS[name].description}")
        if self.memory is not None:
            m = self.memory
            parts.append(
                f"memory: RSS after {len(m.rss_mb)} flights of {m.config} on {m.scenario}: "
                f"{', '.join(f'{v:.1f}' for v in m.rss_mb)} MB (growth {m.growth_mb:+.1f} MB)"
            )
        parts.append(
            f"peak RSS {self.peak_rss_mb:.0f} MB; {self.nproc} cores; run took "
            f"{self.wall_time:.0f} s"
        )
        return "\n".join(parts)

    def to_dict(self) -> dict:
        """A JSON-ready dictionary (NaN becomes null; per-solve times rounded to 1 us)."""

        def clean(value):
            if isinstance(value, float) and not np.isfinite(value):
                return None
            if isinstance(value, dict):
                return {k: clean(v) for k, v in value.items()}
            if isinstance(value, (list, tuple)):
                return [clean(v) for v in value]
            return value

        rows = []
        for r in self.rows:
            d = asdict(r)
            if r.scenario == "all":
                # The pooled rows' samples repeat the per-scenario ones.
                del d["solve_times"], d["cpu_times"]
            else:
                d["solve_times"] = [round(t, 6) for t in r.solve_times]
                d["cpu_times"] = [round(t, 6) for t in r.cpu_times]
            d["speedup"] = {f: self.speedup(r.config, r.scenario, f) for f in _RATIO_FIELDS} if (
                r.n_solves and BASELINE in self.configs and self.row(BASELINE, r.scenario).n_solves
            ) else {}
            rows.append(d)
        return clean({
            "configs": {name: CONFIGS[name].description for name in self.configs},
            "scenarios": list(self.scenarios),
            "budget_s": BUDGET,
            "baseline": BASELINE,
            "rows": rows,
            "memory": asdict(self.memory) if self.memory is not None else None,
            "peak_rss_mb": self.peak_rss_mb,
            "machine": {
                "nproc": self.nproc,
                "python": platform.python_version(),
                "casadi": ca.__version__,
                "platform": platform.platform(),
            },
            "wall_time_s": self.wall_time,
        })

    def save_json(self, path) -> Path:
        """Write :meth:`to_dict` to a JSON file."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(self.to_dict(), indent=1) + "\n")
        return path


def _nproc() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


def run_bench(
    scenarios: Iterable[str] | None = None,
    configs: Iterable[str] | None = None,
    t_end: float | None = None,
    memory_flights: int = 3,
    progress: bool = False,
    keep_results: bool = False,
) -> BenchResult:
    """Fly every scenario with every configuration, in this process.

    Parameters
    ----------
    scenarios : iterable of str, optional
        Default: every built-in scenario.
    configs : iterable of str, optional
        Names from :data:`CONFIGS`; default :data:`DEFAULT_CONFIGS`.
    t_end : float, optional
        Flight time [s] for every scenario; default each scenario's own.
    memory_flights : int
        Identical 3 s flights (of the second configuration on the first scenario) for the
        memory check; 0 to skip it.
    progress : bool
        A tqdm bar over the flights.
    keep_results : bool
        Keep every flight's SimResult in ``BenchResult.results``.
    """
    scenarios = tuple(scenario_names() if scenarios is None else scenarios)
    configs = tuple(DEFAULT_CONFIGS if configs is None else configs)
    if not scenarios or not configs:
        raise ValueError("run_bench needs at least one scenario and one configuration")
    cfgs = [_config(c) for c in configs]
    scs = [get_scenario(s) for s in scenarios]
    t0 = time.perf_counter()
    rows: list[BenchRow] = []
    results: dict = {}
    bar = tqdm(total=len(cfgs) * len(scs), disable=not progress, desc="bench", unit="flight")
    for cfg in cfgs:
        for sc in scs:
            bar.set_postfix_str(f"{cfg.name} / {sc.name}")
            row, flown = _fly(cfg, sc, t_end)
            rows.append(row)
            if keep_results and flown is not None:
                results[cfg.name, sc.name] = flown
            bar.update(1)
    bar.close()
    pooled = [_pooled(c.name, [r for r in rows if r.config == c.name]) for c in cfgs]
    memory = None
    if memory_flights:
        which = configs[1] if len(configs) > 1 else configs[0]
        if not (CONFIGS[which].needs and shutil.which(CONFIGS[which].needs) is None):
            # Short flights suffice to see a leak; the full ones were flown above.
            memory = memory_check(which, scs[0].name, memory_flights, t_end or _MEMORY_T_END)
    return BenchResult(
        rows=tuple(rows + pooled),
        configs=configs,
        scenarios=tuple(sc.name for sc in scs),
        memory=memory,
        peak_rss_mb=peak_rss_mb(),
        nproc=_nproc(),
        wall_time=time.perf_counter() - t0,
        results=results,
    )


def plot_solve_times(result: BenchResult, budget: float = BUDGET):
    """The distribution of solve times of each configuration (all scenarios pooled) against
    the sampling budget: a box plot (whiskers at the 5th and 95th percentiles) and the
    empirical distribution function. Returns a matplotlib Figure."""
    from matplotlib.figure import Figure

    names = [c for c in result.configs if result.row(c).n_solves]
    data = [1e3 * np.asarray(result.row(c).solve_times) for c in names]
    fig = Figure(figsize=(10, 4), dpi=80, layout="constrained")
    ax_box, ax_cdf = fig.subplots(1, 2)
    if data:
        ax_box.boxplot(data, whis=(5, 95), showfliers=True, flierprops={"markersize": 3})
        ax_box.set_xticks(range(1, len(names) + 1), names, rotation=20)
    for name, times in zip(names, data, strict=True):
        x = np.sort(times)
        ax_cdf.step(x, np.arange(1, x.size + 1) / x.size, where="post", label=name)
    for ax in (ax_box, ax_cdf):
        ax.grid(True, which="both", alpha=0.3)
    ax_box.set_yscale("log")
    ax_box.axhline(1e3 * budget, color="crimson", ls="--", label=f"budget {1e3 * budget:.0f} ms")
    ax_box.set_ylabel("solve time [ms]")
    ax_box.set_title("solve times, all scenarios (whiskers: 5-95 %)")
    ax_box.legend(loc="upper right")
    ax_cdf.set_xscale("log")
    ax_cdf.axvline(1e3 * budget, color="crimson", ls="--", label="budget")
    ax_cdf.set_xlabel("solve time [ms]")
    ax_cdf.set_ylabel("fraction of solves at or below")
    ax_cdf.set_title(f"distribution ({result.nproc} cores)")
    ax_cdf.legend(loc="best", fontsize="small")
    return fig
