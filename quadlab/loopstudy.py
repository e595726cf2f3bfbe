"""The fast loop measured: the 10 Hz loop against the fast one, and what a solver's delay costs.

:func:`compare_loops` flies the same gusty, noisy plants (:func:`gusty_plants`) with the RTI
stack of :func:`quadlab.fastloop.fast_stack` at 10 Hz on the course's grid and at the fast rate
on the uniform fine grid and on the refined grid; :func:`latency_table` flies them with a
solver delay (:class:`quadlab.latency.Latency`: fixed, or each solve's measured time), with and
without its compensation, at 10 Hz and at the fast rate; :func:`compare_full_stacks` flies the
course's full stack (:func:`quadlab.presets.full_stack`) at 10 Hz and on the fast loop against
the robustness sweep's gusty plants. Each returns named rows, and
:func:`format_loops` / :func:`format_latency` print the medians over the plants and their
ratios to the baseline row:

    rows = loopstudy.compare_loops()
    print(loopstudy.format_loops(rows))
    print(loopstudy.report())          # all three tables, some ten minutes

The flights run one after another in this process, so that the solve times are measured
alone; run it on an otherwise idle machine.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from tqdm.auto import tqdm

from . import presets, scenarios
from .fastloop import FAST_PERIOD, GridKind, fast_config, fast_stack
from .latency import Latency
from .robustness import NOISE_STD, disturbances, mean_tail_error
from .simulate import Plant, SimResult, Wind, closed_loop

__all__ = [
    "FULL_STACKS",
    "LatencyRow",
    "LoopRow",
    "compare_full_stacks",
    "compare_loops",
    "format_latency",
    "format_loops",
    "gusty_plants",
    "latency_table",
    "report",
    "sweep_plants",
]

LOOP_LABELS = {"course": "10 Hz, course grid", "fine": "fast, uniform fine grid",
               "refined": "fast, refined grid"}


def gusty_plants(n: int = 4, wind: float = 0.3, gust: float = 0.3) -> tuple[tuple[str, Plant], ...]:
    """``n`` plants with a steady wind of ``wind`` [N] from evenly spread directions, seeded
    gusts of ``gust`` [N] and the measurement noise of notebook 08, each with a label."""
    plants = []
    for i in range(n):
        a = 2 * np.pi * i / n
        plants.append((f"wind {wind:g} N @ {np.rad2deg(a):3.0f} deg", Plant(
            wind=Wind(mean=(wind * np.cos(a), wind * np.sin(a), 0.0), gust_std=gust, seed=i + 1),
            noise_std=NOISE_STD, noise_seed=i + 1)))
    return tuple(plants)


@dataclass(frozen=True)
class LoopRow:
    """One flight: the loop, what was flown, and the headline numbers [m, s]: the mean
    distance to the target over the last 2 s, the final one, the smallest true clearance to
    the obstacles (a crash into the floor is ``lost``) and every solve's time."""

    loop: str
    latency: str
    compensated: bool
    scenario: str
    plant: str
    tail_error: float
    final_error: float
    min_clearance: float
    solve_times: tuple
    lost: bool


LatencyRow = LoopRow
"""The latency table's rows are flights like the comparison's."""


def _fly(kind: GridKind, period: float, scenario: str, label: str, plant: Plant,
         latency: Latency | None, controllers: dict) -> LoopRow:
    """One flight of the RTI stack; controllers are built once per (scenario, loop)."""
    stack = fast_stack(scenario, kind, period, controller=controllers.get((scenario, kind)))
    controllers[(scenario, kind)] = stack.controller
    result: SimResult = closed_loop(stack.controller, scenario, plant, stack.estimator,
                                    stack.reference, latency=latency)
    summary = result.summary()
    delay = "none" if latency is None else (
        "measured" if latency.delay is None else f"{1e3 * latency.delay:g} ms")
    return LoopRow(LOOP_LABELS[kind], delay, bool(latency and latency.compensate), scenario,
                   label, mean_tail_error(result), summary.final_error, summary.min_clearance,
                   tuple(result.solve_time.tolist()), summary.lost)


def compare_loops(
    scenario_names: Sequence[str] = ("three-pillars", "two-pillars"),
    plants: Sequence[tuple[str, Plant]] | None = None,
    kinds: Sequence[GridKind] = ("course", "fine", "refined"),
    period: float = FAST_PERIOD,
    progress: bool = False,
) -> list[LoopRow]:
    """Every scenario against every plant (default :func:`gusty_plants`) with each loop."""
    plants = gusty_plants() if plants is None else plants
    for name in scenario_names:
        scenarios.get(name)
    cases = [(k, n, p) for k in kinds for n in scenario_names for p in plants]
    controllers: dict = {}
    return [_fly(kind, period, name, label, plant, None, controllers)
            for kind, name, (label, plant) in tqdm(cases, disable=not progress, desc="loops")]


def latency_table(
    scenario_name: str = "three-pillars",
    plants: Sequence[tuple[str, Plant]] | None = None,
    kinds: Sequence[GridKind] = ("course", "refined"),
    delays: Sequence[float | None] = (None, 0.01, 0.02),
    period: float = FAST_PERIOD,
    progress: bool = False,
) -> list[LoopRow]:
    """Each loop without a delay, then with each delay (None: the solve's measured time)
    without and with the compensation, against every plant."""
    plants = gusty_plants() if plants is None else plants
    latencies = [None] + [Latency(d, c) for d in delays for c in (False, True)]
    cases = [(k, lat, p) for k in kinds for lat in latencies for p in plants]
    controllers: dict = {}
    return [_fly(kind, period, scenario_name, label, plant, lat, controllers)
            for kind, lat, (label, plant) in tqdm(cases, disable=not progress, desc="latency")]


FULL_STACKS: tuple[tuple[str, str, GridKind], ...] = (
    ("full stack, 10 Hz", "default", "course"),
    ("full stack, fast, refined", "default", "refined"),
    ("full stack, fast, RTI refined", "rti", "refined"),
)
"""The full stacks compared: a label, the preset and the loop (:func:`fastloop.fast_config`)."""


def sweep_plants(n: int = 4) -> tuple[tuple[str, Plant], ...]:
    """The first ``n`` gusty plants of the robustness sweep (1 N of wind from 8 directions,
    0.3 N gusts, the noise of notebook 08), each with its label."""
    return tuple((d.label, d.plant()) for d in disturbances(steady=False)[:n])


def compare_full_stacks(
    scenario_name: str = "three-pillars",
    plants: Sequence[tuple[str, Plant]] | None = None,
    stacks: Sequence[tuple[str, str, GridKind]] = FULL_STACKS,
    period: float = FAST_PERIOD,
    progress: bool = False,
) -> list[LoopRow]:
    """The full stack (:func:`quadlab.presets.full_stack`) at 10 Hz and on the fast loop,
    against the plants (default :func:`sweep_plants`)."""
    plants = sweep_plants() if plants is None else plants
    rows = []
    for label, preset, kind in stacks:
        controller = None
        for name, plant in tqdm(plants, disable=not progress, desc=label):
            stack = presets.full_stack(scenario_name, config=fast_config(kind, period),
                                       preset=preset, controller=controller)
            controller = stack.controller
            result = closed_loop(controller, scenario_name, plant, stack.estimator,
                                 stack.reference)
            summary = result.summary()
            rows.append(LoopRow(label, "none", False, scenario_name, name,
                                mean_tail_error(result), summary.final_error,
                                summary.min_clearance, tuple(result.solve_time.tolist()),
                                summary.lost))
    return rows


def _groups(rows: Sequence[LoopRow], key) -> dict:
    groups: dict = {}
    for row in rows:
        groups.setdefault(key(row), []).append(row)
    return groups


def _stats(rows: list[LoopRow]) -> dict[str, float]:
    """Medians over the flights, and the solve-time median and 99th percentile of them all."""
    times = np.concatenate([r.solve_times for r in rows])
    return {
        "tail": float(np.median([r.tail_error for r in rows])),
        "final": float(np.median([r.final_error for r in rows])),
        "clear": float(np.min([r.min_clearance for r in rows])),
        "med": float(np.median(times)), "p99": float(np.percentile(times, 99)),
        "lost": sum(r.lost for r in rows), "n": len(rows),
    }


def format_loops(rows: Sequence[LoopRow]) -> str:
    """The comparison as a table: per loop the median mean error over the last 2 s, the median
    final error, the smallest clearance, the solve median and p99, and the ratios of the errors
    to the first loop's."""
    groups = _groups(rows, lambda r: r.loop)
    base = _stats(next(iter(groups.values())))
    lines = [f"{'loop':30s} {'flights':>7s} {'tail [cm]':>9s} {'ratio':>6s} {'final [cm]':>10s} "
             f"{'ratio':>6s} {'min clear [m]':>13s} {'solve med [ms]':>14s} {'p99 [ms]':>8s}"]
    for loop, group in groups.items():
        s = _stats(group)
        lines.append(
            f"{loop:30s} {s['n']:7d} {100 * s['tail']:9.2f} {s['tail'] / base['tail']:6.2f} "
            f"{100 * s['final']:10.2f} {s['final'] / base['final']:6.2f} {s['clear']:13.3f} "
            f"{1e3 * s['med']:14.2f} {1e3 * s['p99']:8.2f}" + (f"  LOST {s['lost']}"
                                                              if s["lost"] else ""))
    return "\n".join(lines)


def format_latency(rows: Sequence[LoopRow]) -> str:
    """The latency table: per loop and delay, with and without compensation, the median mean
    error over the last 2 s and its ratio to the same loop without a delay."""
    groups = _groups(rows, lambda r: (r.loop, r.latency, r.compensated))
    lines = [f"{'loop':30s} {'latency':>9s} {'compensated':>11s} {'tail [cm]':>9s} "
             f"{'x no delay':>10s} {'final [cm]':>10s} {'min clear [m]':>13s}"]
    base: dict = {}
    for (loop, delay, comp), group in groups.items():
        s = _stats(group)
        base.setdefault(loop, s["tail"])
        lines.append(
            f"{loop:30s} {delay:>9s} {'yes' if comp else 'no':>11s} {100 * s['tail']:9.2f} "
            f"{s['tail'] / base[loop]:10.2f} {100 * s['final']:10.2f} {s['clear']:13.3f}"
            + (f"  LOST {s['lost']}" if s["lost"] else ""))
    return "\n".join(lines)


def report(scenario_names: Sequence[str] = ("three-pillars", "two-pillars", "floating-pillar"),
           n_plants: int = 8, progress: bool = False) -> str:
    """The three tables: the loops compared over the scenarios on ``n_plants`` gusty plants,
    the latency table on the first scenario, and the full stacks on the first scenario
    against half as many of the robustness sweep's gusty plants."""
    plants = gusty_plants(n_plants)
    loops = format_loops(compare_loops(scenario_names, plants, progress=progress))
    latency = format_latency(latency_table(scenario_names[0], plants, progress=progress))
    full = format_loops(compare_full_stacks(scenario_names[0], sweep_plants(max(n_plants // 2, 1)),
                                            progress=progress))
    return f"{loops}\n\n{latency}\n\n{full}"
