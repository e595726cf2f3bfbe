"""The benchmark: every solver configuration flies every scenario in one process and one run.

A configuration is a preset of :mod:`quadlab.presets`, a named recipe that builds a controller
for a scenario's obstacles; each flight gets a fresh one. The benchmark flies each
(configuration, scenario) pair in closed loop and reports, per flight, the solve success rate,
the median / 95th percentile / worst solve time against the 0.1 s sampling budget, the total
compute, whether the target was reached, the minimum true clearance, the build time, the
closed-loop cost and the largest dynamics defect of the plans; and, for the timing figures, the
speed-up over ``seed-like`` in the same run. It also reports the process's peak resident memory
and whether memory grows from one flight to the next. :func:`quadlab.plotting.plot_solve_times`
draws the solve times of a run.

Timings depend on the machine and its load: compare ratios within one run, not absolute times
across runs. No test asserts on them. The timing runs are serial, in this process: solves timed
side by side in parallel workers share the cores and disturb each other's times. Only the
untimed check of the outcomes (``run_bench(jobs=...)``, ``python -m quadlab bench --flights``)
flies its flights in worker processes or on a Dask cluster (:mod:`quadlab.parallel`); its
report leaves the timing columns out.
"""

from __future__ import annotations

import gc
import json
import logging
import os
import platform
import resource
import time
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass, field
from functools import cache
from pathlib import Path

import casadi as ca
import numpy as np
from joblib import delayed
from tqdm.auto import tqdm

from . import parallel, presets, scenarios
from ._validate import integer
from .dynamics import hover_thrust, make_dynamics
from .integrators import make_rk4
from .ocp import stage_cost
from .params import QuadParams
from .scenarios import Scenario
from .simulate import SimResult, closed_loop

__all__ = [
    "BASELINE",
    "BUDGET",
    "TIMING_FIELDS",
    "YARDSTICK",
    "BenchResult",
    "BenchRow",
    "Config",
    "MemoryCheck",
    "closed_loop_cost",
    "current_rss_mb",
    "max_dynamics_defect",
    "memory_check",
    "peak_rss_mb",
    "run_bench",
]

BUDGET = 0.1  # s, the NMPC's sampling time: a solve must finish within it
_MEMORY_T_END = 3.0  # s, flight time of the memory check's flights
BASELINE = "seed-like"
"""The preset that the speed-ups are measured against."""
YARDSTICK = "default"
"""The preset whose NLP stage cost measures every flight's closed-loop cost."""


# ---------------------------------------------------------------------------------------------
# Measures of one flight
# ---------------------------------------------------------------------------------------------


def closed_loop_cost(result: SimResult, yardstick=None) -> float:
    """The sum of stage costs of the flown trajectory, sampled at the NMPC's instants.

    ``sum_k stage_cost(s_k - s_r, a_k - a_ref, q, r)`` (:func:`quadlab.ocp.stage_cost`) over the
    solve times, with the plant's true state s_k and the thrust a_k applied from that sample on.

    Parameters
    ----------
    result : SimResult
    yardstick : NMPC or RTIController, optional
        The controller whose NLP stage cost measures the flight: the diagonals q (12,) and
        r (4,) of its config and its control reference a_ref (4,) [N] (hover thrust, or 0 for
        the absolute control cost). Default: the :data:`YARDSTICK` preset without obstacles,
        so that every controller is measured alike, whatever it was tuned with.
    """
    yardstick = _yardstick() if yardstick is None else yardstick
    cfg = yardstick.config
    q = np.asarray(cfg.q_diag, dtype=float)
    r = np.asarray(cfg.r_diag, dtype=float)
    hover = hover_thrust(yardstick.params) if cfg.control_cost == "hover_deviation" else 0.0
    a_ref = np.full(4, hover)
    stride = round(result.dt / (result.t[1] - result.t[0])) if len(result.t) > 1 else 1
    idx = np.arange(0, len(result.t) - 1, stride)
    costs = stage_cost(result.states[idx] - result.target, result.controls[idx] - a_ref, q, r)
    return float(np.sum(costs))


@cache
def _yardstick():
    # Built once per process: the stage cost needs no obstacles, and a build takes a while.
    return presets.build(YARDSTICK)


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
    flights = integer("flights", flights, minimum=2)  # one flight has nothing to compare with
    chosen = Config.parse(config)
    sc = scenarios.get(scenario)
    rss = []
    for _ in range(flights):
        controller = chosen.build(sc.obstacles)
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
    ``cpu_*`` are process CPU times per solve. ``functions_median``, ``solver_median`` and
    ``python_median`` split the wall time of a solve: the NLP's function evaluations (the
    RTI's linearisation), the solver's own work (IPOPT's or fatrop's linear algebra, the QP)
    and the Python around the solver call; medians over the solves, each part on its own
    (NaN for functions where the solver does not time them). ``qp_*`` count the iterations
    of every QP of a controller that logs them (the RTI's ``qp_log``; NaN otherwise) and the
    QPs that stopped at their cap. ``converged_rate`` is the share of solves of a converged
    SQP (a controller with a step ``tolerance``) that met it within their step cap (NaN for
    the others). ``note`` says why a row holds no flight.
    """

    config: str
    scenario: str
    n_solves: int = 0
    success_rate: float = float("nan")
    solve_median: float = float("nan")
    solve_p95: float = float("nan")
    solve_p99: float = float("nan")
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
    functions_median: float = float("nan")
    solver_median: float = float("nan")
    python_median: float = float("nan")
    sample_median: float = float("nan")
    python_share: float = float("nan")
    qp_iterations_median: float = float("nan")
    qp_iterations_max: float = float("nan")
    qp_capped: int = 0
    converged_rate: float = float("nan")
    note: str = ""
    solve_times: tuple = field(default=(), repr=False)
    cpu_times: tuple = field(default=(), repr=False)
    qp_iterations: tuple = field(default=(), repr=False)
    parts: tuple = field(default=(), repr=False)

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
        "solve_p99": float(np.percentile(times, 99)),
        "solve_max": float(np.max(times)),
        "solve_total": float(np.sum(times)),
        "solve_max_warm": float(np.max(warm)) if warm.size else float("nan"),
    }


def _part_stats(parts: Sequence[tuple[float, float, float]]) -> dict:
    """The median of each part of the solves' wall time, from (function_time, solve_time,
    wall time of solve) per solve: functions, solver (all of solve_time where the solver
    does not time its functions) and Python."""
    if not len(parts):
        return {}
    table = np.asarray(parts, dtype=float)
    functions, solve, wall = table.T
    timed = np.isfinite(functions)
    return {
        "functions_median": float(np.median(functions[timed])) if timed.any() else float("nan"),
        "solver_median": float(np.median(solve - np.nan_to_num(functions))),
        "python_median": float(np.median(wall - solve)),
        "sample_median": float(np.median(wall)),
        "python_share": float(np.median((wall - solve) / wall)),
        "parts": tuple(map(tuple, table.tolist())),
    }


def _qp_stats(iterations: Sequence[int], capped: int) -> dict:
    """The QP iteration fields of a row, from every QP's iteration count."""
    if not len(iterations):
        return {}
    return {
        "qp_iterations_median": float(np.median(iterations)),
        "qp_iterations_max": float(np.max(iterations)),
        "qp_capped": int(capped),
        "qp_iterations": tuple(int(i) for i in iterations),
    }


def _converged_rate(controller) -> float:
    """The share of a converged SQP's solves that met its tolerance (NaN for others)."""
    log = getattr(controller, "solve_log", ())
    if getattr(controller, "tolerance", None) is None or not log:
        return float("nan")
    return float(np.mean([record.converged for record in log]))


@dataclass(frozen=True)
class Config:
    """A configuration of the bench: a preset, interpreted or compiled (``"NAME:compiled"``)."""

    preset: str
    compiled: bool = False

    @classmethod
    def parse(cls, label: str) -> Config:
        """The configuration of a label ``NAME`` or ``NAME:compiled``; ``ValueError`` for an
        unknown preset or suffix."""
        name, _, suffix = str(label).partition(":")
        presets.get(name)
        if suffix not in ("", "compiled"):
            raise ValueError(f"config {label!r}: the only suffix is ':compiled'")
        return cls(name, suffix == "compiled")

    @property
    def name(self) -> str:
        """The label of the configuration."""
        return f"{self.preset}:compiled" if self.compiled else self.preset

    def describe(self) -> str:
        """One line for the legend."""
        text = presets.describe(self.preset)
        return text + ("; its functions compiled and cached on disk" if self.compiled else "")

    def build(self, obstacles):
        """A fresh controller of this configuration for the obstacles."""
        return presets.build(self.preset, obstacles, compiled=self.compiled)


class _CpuTimed:
    """A controller proxy that records, for every solve, the process CPU time and the parts
    of its wall time [s]: the NLP's function evaluations (``MPCSolution.function_time``), the
    solver's own work (the rest of ``solve_time``) and the Python around the solver call (the
    wall time of ``step`` beyond ``solve_time``: checks, packing P, unpacking the plan, the
    warm start).

    Wall time counts the time the process waits for a core; on a loaded machine that
    dominates. CPU time does not, so it separates the solver's cost from the machine's load.
    """

    def __init__(self, controller) -> None:
        self._controller = controller
        self.cpu_times: list[float] = []
        self.parts: list[tuple[float, float, float]] = []

    def __getattr__(self, name):
        return getattr(self._controller, name)

    def step(self, *args, **kwargs):
        t0, w0 = time.process_time(), time.perf_counter()
        sol = self._controller.step(*args, **kwargs)
        wall = time.perf_counter() - w0
        self.cpu_times.append(time.process_time() - t0)
        self.parts.append((sol.function_time, sol.solve_time, wall))
        return sol


def _fly(preset: Config, sc: Scenario, t_end: float | None) -> tuple[BenchRow, SimResult | None]:
    """Fly one scenario with a fresh controller of the configuration: its row, and the flight."""
    t0 = time.perf_counter()
    try:
        controller = preset.build(sc.obstacles)
    except ValueError as exc:
        note = f"build failed: {str(exc).splitlines()[0]}"
        return BenchRow(preset.name, sc.name, note=note), None
    build_time = getattr(controller, "build_time", time.perf_counter() - t0)
    timed = _CpuTimed(controller)
    result = closed_loop(timed, sc, t_end=t_end)
    s = result.summary()
    times = np.asarray(result.solve_time, dtype=float)
    cpu = np.asarray(timed.cpu_times)
    row = BenchRow(
        preset.name,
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
        converged_rate=_converged_rate(controller),
        **_stats(times, times[1:]),
        **_part_stats(timed.parts),
        **_qp_stats(
            [q.iterations for q in getattr(controller, "qp_log", ()) if q.iterations >= 0],
            sum(q.capped for q in getattr(controller, "qp_log", ())),
        ),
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
        converged_rate=sum(r.converged_rate * r.n_solves for r in flown) / n,
        **_stats(times, warm),
        **_part_stats([p for r in flown for p in r.parts]),
        **_qp_stats([i for r in flown for i in r.qp_iterations], sum(r.qp_capped for r in flown)),
    )


TIMING_FIELDS = (
    "solve_median", "solve_p95", "solve_max", "solve_max_warm", "solve_total", "cpu_median",
    "cpu_max",
)
"""The :class:`BenchRow` statistics that the machine's speed sets, each with a speed-up."""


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
    timed : bool
        Whether the flights were flown one after the other in this process, so that their
        solve times mean something; False for flights flown in parallel workers.
    """

    rows: tuple
    configs: tuple
    scenarios: tuple
    memory: MemoryCheck | None
    peak_rss_mb: float
    nproc: int
    wall_time: float
    results: dict = field(default_factory=dict, repr=False, compare=False)
    timed: bool = True

    def row(self, config: str, scenario: str = "all") -> BenchRow:
        """The row of one configuration on one scenario (``"all"``: pooled)."""
        for r in self.rows:
            if r.config == config and r.scenario == scenario:
                return r
        raise ValueError(f"no row for configuration {config!r} on scenario {scenario!r}")

    def speedup(self, config: str, scenario: str = "all", statistic: str = "solve_max") -> float:
        """``seed-like``'s value of a timing statistic over this configuration's (same run)."""
        if statistic not in TIMING_FIELDS:
            raise ValueError(f"statistic must be one of {TIMING_FIELDS}, got {statistic!r}")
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
                ratios = [self.speedup(r.config, r.scenario, f) for f in TIMING_FIELDS]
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

    def breakdown(self) -> str:
        """Where a solve's wall time goes, per configuration (pooled): the medians of the
        NLP's function evaluations, the solver's own work and the Python around it [ms]."""
        head = (f"{'config':13s} {'med ms':>7s} {'functions':>9s} {'solver':>7s} {'python':>7s}"
                f" {'sample':>7s} {'py %':>5s} {'iters':>5s}")
        lines = [head, "-" * len(head)]
        for name in self.configs:
            r = self.row(name)
            if not r.n_solves:
                lines.append(f"{name:13s} {r.note}")
                continue
            lines.append(
                f"{name:13s} {1e3 * r.solve_median:7.2f} {1e3 * r.functions_median:9.2f}"
                f" {1e3 * r.solver_median:7.2f} {1e3 * r.python_median:7.2f}"
                f" {1e3 * r.sample_median:7.2f} {100 * r.python_share:5.0f}"
                f" {r.iterations_median:5.0f}"
            )
        return "\n".join(lines)

    def report(self) -> str:
        """The table, the time breakdown, the legend, memory and the machine (without the
        timing columns and the breakdown when the flights were flown in parallel)."""
        if not self.timed:
            return self._untimed_report()
        parts = [
            self.table(),
            "",
            self.breakdown(),
            "functions: the NLP's function evaluations (RTI: its linearisation; nan for a lean",
            "buffered call, which keeps no timers); solver: the rest of the solver call (IPOPT's",
            "or fatrop's linear algebra, the QP); python: the controller's Python around the",
            "call; sample: the whole controller call of a sample; py %: the Python's share of",
            "it; each a median over the samples on its own.",
            "",
            "med/p95/max: wall time per solve; max2: worst after the first (cold) solve;",
            "cpu: process CPU time per solve (what the load does not inflate);",
            "x ...: seed-like's value / this configuration's (speed-up), same run.",
        ]
        for name in self.configs:
            parts.append(f"  {name}: {Config.parse(name).describe()}")
        for name in self.configs:
            r = self.row(name)
            if r.qp_iterations:
                parts.append(
                    f"{name}: {len(r.qp_iterations)} QPs, iterations median "
                    f"{r.qp_iterations_median:.0f}, max {r.qp_iterations_max:.0f}, "
                    f"{r.qp_capped} at the iteration cap"
                )
            if np.isfinite(r.converged_rate):
                parts.append(
                    f"{name}: {100 * r.converged_rate:.1f} % of solves converged within "
                    "their step cap"
                )
        return "\n".join(parts + self._machine_lines())

    def _untimed_report(self) -> str:
        parts = [
            self.table(timing=False),
            "",
            "The flights were flown in parallel workers: their solve times are left out, since",
            "solves timed side by side share the cores and disturb each other. The timing runs",
            "stay serial, in one process (python -m quadlab bench, without --flights).",
        ]
        parts += [f"  {name}: {Config.parse(name).describe()}" for name in self.configs]
        return "\n".join(parts + self._machine_lines())

    def _machine_lines(self) -> list[str]:
        lines = []
        if self.memory is not None:
            m = self.memory
            lines.append(
                f"memory: RSS after {len(m.rss_mb)} flights of {m.config} on {m.scenario}: "
                f"{', '.join(f'{v:.1f}' for v in m.rss_mb)} MB (growth {m.growth_mb:+.1f} MB)"
            )
        lines.append(
            f"peak RSS {self.peak_rss_mb:.0f} MB; {self.nproc} cores; run took "
            f"{self.wall_time:.0f} s"
        )
        return lines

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
                del d["solve_times"], d["cpu_times"], d["qp_iterations"], d["parts"]
            else:
                d["solve_times"] = [round(t, 6) for t in r.solve_times]
                d["cpu_times"] = [round(t, 6) for t in r.cpu_times]
                d["parts"] = [[round(t, 7) for t in p] for p in r.parts]
            d["speedup"] = {f: self.speedup(r.config, r.scenario, f) for f in TIMING_FIELDS} if (
                r.n_solves and BASELINE in self.configs and self.row(BASELINE, r.scenario).n_solves
            ) else {}
            rows.append(d)
        return clean({
            "configs": {name: Config.parse(name).describe() for name in self.configs},
            "scenarios": list(self.scenarios),
            "budget_s": BUDGET,
            "baseline": BASELINE,
            "timed": self.timed,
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


def _scenarios(names: Iterable[str] | None) -> list[Scenario]:
    """The scenarios of these names (None: the course's, every built-in one but the traps,
    which the bench's plain point-to-point flights could not reach by design, and the moving
    ones, which need a prediction source)."""
    if names is None:
        names = [n for n in scenarios.names() if n not in scenarios.TRAPS + scenarios.MOVING]
    return [scenarios.get(n) for n in names]


def _fly_all(
    chosen: Sequence[Config], scs: Sequence[Scenario], t_end: float | None, progress: bool,
    keep_results: bool,
) -> tuple[list[BenchRow], dict]:
    """Every (preset, scenario) flight in order: the rows, and the kept SimResults."""
    rows: list[BenchRow] = []
    results: dict = {}
    bar = tqdm(total=len(chosen) * len(scs), disable=not progress, desc="bench", unit="flight")
    for preset in chosen:
        for sc in scs:
            bar.set_postfix_str(f"{preset.name} / {sc.name}")
            row, flown = _fly(preset, sc, t_end)
            rows.append(row)
            if keep_results and flown is not None:
                results[preset.name, sc.name] = flown
            bar.update(1)
    bar.close()
    return rows, results


def _fly_untimed(preset: Config, sc: Scenario, t_end: float | None, keep_results: bool,
                 log_level: int) -> tuple[BenchRow, SimResult | None]:
    """One flight of :func:`_fly`, in a worker process; its SimResult only if kept."""
    logging.getLogger("quadlab").setLevel(log_level)
    row, flown = _fly(preset, sc, t_end)
    return row, flown if keep_results else None


def _fly_parallel(
    chosen: Sequence[Config], scs: Sequence[Scenario], t_end: float | None, progress: bool,
    keep_results: bool, jobs: int | None, scheduler: str | None,
) -> tuple[list[BenchRow], dict]:
    """Every (preset, scenario) flight in worker processes: the rows in order, and the kept
    SimResults."""
    pairs = [(preset, sc) for preset in chosen for sc in scs]
    level = logging.getLogger("quadlab").getEffectiveLevel()
    tasks = [delayed(_fly_untimed)(preset, sc, t_end, keep_results, level)
             for preset, sc in pairs]
    done = parallel.run(tasks, jobs, scheduler, progress, desc="bench", unit="flight")
    results = {(preset.name, sc.name): flown
               for (preset, sc), (_, flown) in zip(pairs, done, strict=True)
               if flown is not None}
    return [row for row, _ in done], results


def run_bench(
    scenarios: Iterable[str] | None = None,
    configs: Iterable[str] | None = None,
    t_end: float | None = None,
    memory_flights: int = 3,
    progress: bool = False,
    keep_results: bool = False,
    jobs: int | None = 1,
    scheduler: str | None = None,
) -> BenchResult:
    """Fly every scenario with every configuration: timed, in this process, by default.

    Parameters
    ----------
    scenarios : iterable of str, optional
        Default: every built-in scenario.
    configs : iterable of str, optional
        Preset names (:func:`quadlab.presets.names`), each optionally ``NAME:compiled``;
        default :data:`quadlab.presets.COMPARED`.
    t_end : float, optional
        Flight time [s] for every scenario; default each scenario's own.
    memory_flights : int
        Identical 3 s flights (of the second configuration on the first scenario) for the
        memory check; 0 to skip it.
    progress : bool
        A tqdm bar over the flights.
    keep_results : bool
        Keep every flight's SimResult in ``BenchResult.results``.
    jobs : int, optional
        1 (default): the timing run, serial in this process. Otherwise the flights run in
        worker processes (None: one per core), and the result is not ``timed``: solves timed
        side by side disturb each other, so only the outcomes (success, reached, clearance,
        cost, defect) mean something. The memory check stays in this process.
    scheduler : str, optional
        A Dask scheduler's address: the untimed flights on its cluster instead
        (:mod:`quadlab.parallel`; not with ``jobs``).
    """
    scs = _scenarios(scenarios)
    configs = tuple(presets.COMPARED if configs is None else configs)
    if not scs or not configs:
        raise ValueError("run_bench needs at least one scenario and one configuration")
    chosen = [Config.parse(c) for c in configs]
    configs = tuple(c.name for c in chosen)
    timed = jobs == 1 and scheduler is None
    if scheduler is not None:
        parallel.scheduler_address("scheduler", scheduler)
        jobs = None if jobs == 1 else jobs  # the default 1 means the timing run, not a cap
    elif not timed:
        parallel.resolve_jobs(jobs)
    t0 = time.perf_counter()
    if timed:
        rows, results = _fly_all(chosen, scs, t_end, progress, keep_results)
    else:
        rows, results = _fly_parallel(chosen, scs, t_end, progress, keep_results, jobs,
                                      scheduler)
    pooled = [_pooled(p.name, [r for r in rows if r.config == p.name]) for p in chosen]
    memory = None
    which = chosen[1] if len(chosen) > 1 else chosen[0]
    if memory_flights:
        # Short flights suffice to see a leak; the full ones were flown above.
        memory = memory_check(which.name, scs[0].name, memory_flights, t_end or _MEMORY_T_END)
    return BenchResult(
        rows=tuple(rows + pooled),
        configs=configs,
        scenarios=tuple(sc.name for sc in scs),
        memory=memory,
        peak_rss_mb=peak_rss_mb(),
        nproc=_nproc(),
        wall_time=time.perf_counter() - t0,
        results=results,
        timed=timed,
    )
