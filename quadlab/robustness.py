"""The robustness sweep: every scenario under wind, model mismatch and noise, in one table.

``python -m quadlab robustness`` flies it. Each flight is the default closed loop (the default
controller, the disturbance estimator and the target correction) against one plant:

- steady wind of 1 N from each of 8 horizontal directions, with seeded 0.3 N gusts;
- mass x0.7 and x1.4, inertia x0.7 and x1.5, and the two combinations;
- each of those with the measurement noise of notebook 08;
- and, without gusts or noise, steady wind and mismatch alone (the steady-error check).

A flight passes when the vehicle is not lost, never touches an obstacle or the floor, ends
within 5 cm of its target with a mean error over the last 2 s under 2 cm (5 mm for the steady
set), and the fallback flew no more than 1 % of the samples.

``python -m quadlab robustness --outages`` flies the **outage set** instead (:func:`outage_cases`,
:func:`run_outages`): every scenario under a steady wind of 0.5 N and of 1 N from 4 directions,
with the solver out (:class:`quadlab.safety.Outage`: every solve of those samples fails) for
0.5, 1, 2 or 3 s, starting at the sample of a nominal flight's smallest clearance to the
obstacles or at a seeded random sample; each flight lasts the scenario's time plus the outage.
A flight passes when it never touches an obstacle or the floor (true clearance > 0 at every
plant step), is not lost, and reaches its target.

Both sets fly in worker processes (joblib, ``jobs``; one per core by default) or on a Dask
cluster (``scheduler``), through :mod:`quadlab.parallel`. Each flight's seeds come from its
plant, and each task builds its own controller, so the rows are the same, bit for bit, whatever
the backend and the number of workers; ``SweepRow.states_sha256`` fingerprints each flight to
check that. :mod:`quadlab.montecarlo` flies random plants the same way.
"""

from __future__ import annotations

import hashlib
import json
import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Literal

import numpy as np
from joblib import delayed

from . import _validate, fallbacks, parallel, presets, safety, scenarios
from .dynamics import POS, Z
from .estimation import EstimatorKind
from .params import QuadParams
from .simulate import TAKE_OFF_HEIGHT, Plant, SimResult, Wind, closed_loop

__all__ = [
    "FLIGHTS_PER_TASK",
    "LEAD_TIME",
    "NOISE_STD",
    "OUTAGE_DIRECTIONS",
    "OUTAGE_DURATIONS",
    "OUTAGE_STARTS",
    "OUTAGE_WINDS",
    "Disturbance",
    "OutageCase",
    "OutageRow",
    "OutageStart",
    "SweepRow",
    "disturbances",
    "evaluate",
    "fly_cases",
    "format_outage_table",
    "format_table",
    "outage_cases",
    "run_outages",
    "run_sweep",
    "states_sha256",
    "write_json",
]

NOISE_STD = tuple(np.repeat([0.01, 0.01, 0.05, 0.05], 3))
"""Measurement noise of notebook 08: 1 cm, 0.01 rad, 5 cm/s, 0.05 rad/s."""

WIND = 1.0  # N, 0.2 g on the 0.5 kg vehicle
GUST = 0.3  # N
SETTLE_WINDOW = 2.0  # s, the tail over which the mean error is taken
MEAN_ERROR_TOL = 0.02  # m
STEADY_ERROR_TOL = 0.005  # m, without gusts or noise
FINAL_ERROR_TOL = 0.05  # m
FALLBACK_TOL = 0.01  # fraction of samples


@dataclass(frozen=True)
class Disturbance:
    """One plant of the sweep: a label, whether it is steady, and how to build it."""

    label: str
    steady: bool
    plant: Callable[[], Plant]


def _wind(angle_deg: float, steady: bool, seed: int) -> Plant:
    if steady:
        return Plant(wind=Wind.blowing(WIND, angle_deg))
    return Plant(wind=Wind.blowing(WIND, angle_deg, gust_std=GUST, seed=seed),
                 noise_std=NOISE_STD, noise_seed=seed)


def _mismatch(mass: float, inertia: float, steady: bool, seed: int) -> Plant:
    params = QuadParams().scaled(mass=mass, inertia=inertia)
    if steady:
        return Plant(params=params)
    return Plant(params=params, noise_std=NOISE_STD, noise_seed=seed)


_MISMATCHES = ((0.7, 1.0), (1.4, 1.0), (1.0, 0.7), (1.0, 1.5), (1.4, 1.5), (0.7, 0.7))


def disturbances(steady: bool | None = None) -> tuple[Disturbance, ...]:
    """The sweep's plants: gusty and noisy ones, then steady ones (``steady`` picks one set)."""
    out = []
    for is_steady in (False, True):
        if steady is not None and steady != is_steady:
            continue
        tag = "" if is_steady else " + gusts + noise"
        for i, angle in enumerate(range(0, 360, 45)):
            out.append(Disturbance(
                f"wind 1 N @ {angle:3d} deg{tag}", is_steady,
                lambda a=angle, s=is_steady, i=i: _wind(a, s, seed=i + 1),
            ))
        for i, (mass, inertia) in enumerate(_MISMATCHES):
            out.append(Disturbance(
                f"mass x{mass:g} inertia x{inertia:g}{'' if is_steady else ' + noise'}",
                is_steady, lambda m=mass, j=inertia, s=is_steady, i=i: _mismatch(m, j, s, 11 + i),
            ))
    return tuple(out)


@dataclass(frozen=True)
class SweepRow:
    """One flight of the sweep, with its verdict."""

    scenario: str
    disturbance: str
    steady: bool
    reached: bool
    final_error: float
    mean_error: float
    min_clearance: float  # m, to the obstacles and, after take-off, to the floor
    lost: bool
    collided: bool
    fallback_fraction: float
    laws: str
    passed: bool
    states_sha256: str  # of the flown states (K, 12): equal for flights equal bit for bit


def states_sha256(result: SimResult) -> str:
    """The SHA-256 (hex) of a flight's states (K, 12), as little-endian float64."""
    states = np.ascontiguousarray(result.states, dtype="<f8")
    return hashlib.sha256(states.tobytes()).hexdigest()


def mean_tail_error(result: SimResult, window: float = SETTLE_WINDOW) -> float:
    """Mean distance [m] to the target over the last ``window`` seconds of the flight."""
    tail = result.t >= result.t[-1] - window
    return float(np.mean(np.linalg.norm(result.states[tail][:, POS] - result.target[POS], axis=1)))


def floor_clearance(result: SimResult) -> float:
    """The lowest height [m] after take-off: the floor's clearance (inf if it never flew)."""
    z = result.states[:, Z]
    flown = np.flatnonzero(z > TAKE_OFF_HEIGHT)
    return float(np.min(z[flown[0]:])) if flown.size else float("inf")


def evaluate(result: SimResult, scenario: str, disturbance: Disturbance) -> SweepRow:
    """Score one flight against the sweep's targets."""
    summary = result.summary()
    mean_error = mean_tail_error(result)
    clearance = min(summary.min_clearance, floor_clearance(result))
    fallback = float(np.mean(result.fallback)) if len(result.fallback) else 1.0
    laws = ", ".join(f"{law} {n}" for law, n in zip(*np.unique(result.law, return_counts=True),
                                                     strict=True))
    tol = STEADY_ERROR_TOL if disturbance.steady else MEAN_ERROR_TOL
    passed = (
        not summary.lost
        and not summary.collided
        and summary.final_error < FINAL_ERROR_TOL
        and mean_error < tol
        and fallback <= FALLBACK_TOL
    )
    return SweepRow(
        scenario, disturbance.label, disturbance.steady, summary.reached, summary.final_error,
        mean_error, clearance, summary.lost, summary.collided, fallback, laws, passed,
        states_sha256(result),
    )


FLIGHTS_PER_TASK = 4
"""Flights of one scenario per task, all with one controller: building one costs about a
quarter of a flight, and smaller tasks share the workers out more evenly."""


def _check_stack(estimator: str | None, config: str, t_end: float | None) -> float | None:
    presets.get(config)
    if estimator is not None:
        _validate.choice("estimator", estimator, EstimatorKind)
    return None if t_end is None else _validate.positive("t_end", t_end)


def _fly_sweep_group(name: str, dists: Sequence[Disturbance], estimator: str | None,
                     config: str, t_end: float | None, log_level: int) -> list[SweepRow]:
    """Flights of one scenario, one controller for all (the loop resets it for each flight,
    and each flight gets its own estimator and reference). Runs in a worker process."""
    logging.getLogger("quadlab").setLevel(log_level)
    sc = scenarios.get(name)
    controller, rows = None, []
    for dist in dists:
        stack = presets.full_stack(sc, preset=config, estimator=estimator, controller=controller)
        controller = stack.controller
        result = closed_loop(stack.controller, sc, dist.plant(), stack.estimator,
                             stack.reference, t_end=t_end, predictor=stack.predictor)
        rows.append(evaluate(result, name, dist))
    return rows


def fly_cases(
    cases: Sequence[tuple[str, Disturbance]],
    jobs: int | None = None,
    scheduler: str | None = None,
    progress: bool = True,
    estimator: str | None = "ekf",
    config: str = "default",
    t_end: float | None = None,
    desc: str = "robustness",
) -> list[SweepRow]:
    """Fly (scenario name, disturbance) pairs with the full stack and score each flight.

    The flights of a scenario go in tasks of up to :data:`FLIGHTS_PER_TASK`, each task with
    one controller; the tasks run through :func:`quadlab.parallel.run` (``jobs``,
    ``scheduler``). The disturbances must pickle, and their plants carry their own seeds.

    Returns
    -------
    list of SweepRow
        In the order of ``cases``, the same whatever ``jobs`` and ``scheduler``.
    """
    for name, _ in cases:
        scenarios.get(name)
    t_end = _check_stack(estimator, config, t_end)
    by_scenario: dict[str, list[int]] = {}
    for i, (name, _) in enumerate(cases):
        by_scenario.setdefault(name, []).append(i)
    chunks = [idx[k:k + FLIGHTS_PER_TASK] for idx in by_scenario.values()
              for k in range(0, len(idx), FLIGHTS_PER_TASK)]
    level = logging.getLogger("quadlab").getEffectiveLevel()
    tasks = [delayed(_fly_sweep_group)(cases[chunk[0]][0], [cases[i][1] for i in chunk],
                                       estimator, config, t_end, level) for chunk in chunks]
    done = parallel.run(tasks, jobs, scheduler, progress, desc=desc, unit="task")
    rows: list[SweepRow | None] = [None] * len(cases)
    for chunk, chunk_rows in zip(chunks, done, strict=True):
        for i, row in zip(chunk, chunk_rows, strict=True):
            rows[i] = row
    return rows


def run_sweep(
    scenario_names: Sequence[str] | None = None,
    steady: bool | None = None,
    progress: bool = True,
    estimator: str | None = "ekf",
    config: str = "default",
    jobs: int | None = None,
    scheduler: str | None = None,
    t_end: float | None = None,
) -> list[SweepRow]:
    """Fly every scenario against every disturbance with the full stack
    (:func:`quadlab.presets.full_stack`) around a preset's controller.

    Parameters
    ----------
    scenario_names : sequence of str, optional
        Default: every scenario.
    steady : bool, optional
        Only the steady set (True), only the gusty and noisy one (False), or both (None).
    progress : bool
        A tqdm bar over the tasks.
    estimator : {"ekf", "mhe"} or None
    config : str
        The controller's preset (``"default"``, the course's NMPC, unless told otherwise).
    jobs : int, optional
        Worker processes (None: one per core; 1: in this process).
    scheduler : str, optional
        A Dask scheduler's address, to fly on its cluster instead (:mod:`quadlab.parallel`).
    t_end : float, optional
        Flight time [s] of every flight (default: each scenario's own).

    Returns
    -------
    list of SweepRow
        Scenario by scenario, each in the order of :func:`disturbances`; the same, bit for
        bit, whatever ``jobs`` and ``scheduler``.
    """
    names = scenarios.names() if scenario_names is None else tuple(scenario_names)
    for name in names:
        scenarios.get(name)
    _check_stack(estimator, config, t_end)
    cases = [(n, d) for n in names for d in disturbances(steady)]
    return fly_cases(cases, jobs, scheduler, progress, estimator, config, t_end)


def format_table(rows: Sequence[SweepRow]) -> str:
    """The sweep as a text table, with a count of passes at the end."""
    head = (f"{'scenario':16} {'disturbance':34} {'pass':4} {'reach':5} {'final cm':>8} "
            f"{'mean cm':>7} {'clear m':>7} {'lost':4} {'fb %':>5}  laws")
    lines = [head, "-" * len(head)]
    for r in rows:
        lines.append(
            f"{r.scenario:16} {r.disturbance:34} {'yes' if r.passed else 'NO':4} "
            f"{'yes' if r.reached else 'no':5} {100 * r.final_error:8.2f} "
            f"{100 * r.mean_error:7.2f} {r.min_clearance:7.3f} {'LOST' if r.lost else '-':4} "
            f"{100 * r.fallback_fraction:5.1f}  {r.laws}"
        )
    n_pass = sum(r.passed for r in rows)
    lines.append(f"{n_pass} of {len(rows)} flights meet every target")
    return "\n".join(lines)


def write_json(rows: Sequence[SweepRow], path) -> Path:
    """Write the rows to a JSON file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps([asdict(r) for r in rows], indent=1))
    return path


# ---------------------------------------------------------------------------------------------
# The outage set: the solver out for a while, next to the obstacles
# ---------------------------------------------------------------------------------------------

OUTAGE_DURATIONS = (0.5, 1.0, 2.0, 3.0)
"""How long each outage lasts [s]."""
OUTAGE_WINDS = (0.5, 1.0)
"""The steady winds of the outage set [N]."""
OUTAGE_DIRECTIONS = (0.0, 90.0, 180.0, 270.0)
"""Where the wind blows to [deg from +x]."""
OutageStart = Literal["closest", "before", "random"]
"""Where an outage starts: at the sample of the nominal flight's smallest clearance to the
obstacles, :data:`LEAD_TIME` before it (the outage spans the closest approach), or at a seeded
random sample."""
OUTAGE_STARTS: tuple[str, ...] = ("closest", "random")
"""The starts of the outage set unless told otherwise."""
LEAD_TIME = 1.0
"""How long before the closest approach a ``"before"`` outage starts [s]."""
RANDOM_START_WINDOW = (1.0, 2.0)
"""A random outage starts at least the first [s] after take-off and at least the second [s]
before the nominal flight ends."""


@dataclass(frozen=True)
class OutageCase:
    """One flight of the outage set: a scenario, a steady wind, an outage and a fallback.

    Parameters
    ----------
    scenario : str
    wind : float
        Steady wind force [N], >= 0.
    direction : float
        Where it blows to [deg from +x].
    duration : float
        How long the solver is out [s], > 0.
    start : {"closest", "before", "random"}
        See :data:`OutageStart`.
    fallback : str
        A name of :func:`quadlab.fallbacks.names`.
    """

    scenario: str
    wind: float
    direction: float
    duration: float
    start: OutageStart
    fallback: str

    def plant(self) -> Plant:
        """The plant: the steady wind, no gusts, no noise, no mismatch."""
        return Plant(wind=Wind.blowing(self.wind, self.direction))

    def seed(self) -> int:
        """The seed of the random start, the same for every fallback of this outage."""
        key = f"{self.scenario}|{self.wind:g}|{self.direction:g}|{self.duration:g}"
        return int.from_bytes(hashlib.sha256(key.encode()).digest()[:4], "little")


@dataclass(frozen=True)
class OutageRow:
    """One flight of the outage set, with its verdict.

    ``min_clearance`` is the true clearance to the obstacles over every plant step [m],
    ``floor_clearance`` the lowest height after take-off [m]; ``t_start`` [s] and ``samples``
    place the outage; ``fallback_samples`` counts the samples the fallback flew and
    ``fallback_time`` is the mean wall time of its plan per such sample [s]. ``passed``: no
    contact with an obstacle or the floor, not lost, and the target reached at the end.
    """

    scenario: str
    wind: float
    direction: float
    duration: float
    start: str
    fallback: str
    t_start: float
    samples: int
    min_clearance: float
    floor_clearance: float
    collided: bool
    lost: bool
    reached: bool
    final_error: float
    fallback_samples: int
    fallback_time: float
    laws: str
    passed: bool


class _Timed:
    """A fallback whose plans are timed (wall time per plan [s])."""

    def __init__(self, fallback) -> None:
        self.fallback, self.times = fallback, []

    def plan(self, *args) -> object:
        t0 = time.perf_counter()
        plan = self.fallback.plan(*args)
        self.times.append(time.perf_counter() - t0)
        return plan

    def reset(self) -> None:
        self.fallback.reset()


def outage_cases(
    scenario_names: Sequence[str] | None = None,
    winds: Sequence[float] = OUTAGE_WINDS,
    directions: Sequence[float] = OUTAGE_DIRECTIONS,
    durations: Sequence[float] = OUTAGE_DURATIONS,
    starts: Sequence[str] = OUTAGE_STARTS,
    fallback_names: Sequence[str] = ("shift-then-lqr",),
) -> list[OutageCase]:
    """Every combination, in this order of nesting (scenario outermost, fallback innermost)."""
    names = scenarios.names() if scenario_names is None else tuple(scenario_names)
    for name in names:
        scenarios.get(name)
    for start in starts:
        _validate.choice("start", start, OutageStart)
    for name in fallback_names:
        _validate.choice("fallback", name, fallbacks.FallbackName)
    winds = [_validate.nonnegative("wind", w) for w in winds]
    durations = [_validate.positive("duration", t) for t in durations]
    return [
        OutageCase(n, w, float(a), t, s, f)
        for n in names for w in winds for a in directions for t in durations for s in starts
        for f in fallback_names
    ]


def _closest_sample(result: SimResult) -> int:
    """The sample of the flight's smallest true clearance to the obstacles."""
    k = int(np.argmin(result.clearance()))
    return int(np.searchsorted(result.solve_t, result.t[k], side="right") - 1)


def _start_sample(case: OutageCase, nominal: SimResult, n_out: int) -> int:
    if case.start == "closest":
        return _closest_sample(nominal)
    if case.start == "before":
        return max(0, _closest_sample(nominal) - round(LEAD_TIME / nominal.dt))
    dt = nominal.dt
    flown = np.flatnonzero(nominal.states[:, Z] > TAKE_OFF_HEIGHT)
    t_air = nominal.t[flown[0]] if flown.size else 0.0
    first = int(np.ceil((t_air + RANDOM_START_WINDOW[0]) / dt - 1e-9))
    last = max(first, int((nominal.t[-1] - RANDOM_START_WINDOW[1]) / dt + 1e-9))
    return safety.Outage.seeded(None, n_out, first, last, case.seed()).start


def _fly_group(cases: Sequence[OutageCase], estimator, config: str, log_level: int):
    """The outage flights of one scenario under one wind: a nominal flight first (it places
    the outages), then each case with a stack of its own. Runs in a worker process."""
    logging.getLogger("quadlab").setLevel(log_level)
    sc = scenarios.get(cases[0].scenario)
    plant = cases[0].plant()
    stack = presets.full_stack(sc, preset=config, estimator=estimator)
    nominal = closed_loop(stack.controller, sc, plant, stack.estimator, stack.reference,
                          predictor=stack.predictor)
    safe = stack.controller
    rows = []
    for case in cases:
        n_out = max(1, round(case.duration / nominal.dt))
        start = _start_sample(case, nominal, n_out)
        timed = _Timed(fallbacks.make(case.fallback))
        outage = safety.Outage(safe.retries, start, n_out)
        flown = presets.full_stack(sc, preset=config, estimator=estimator,
                                   controller=safety.Supervisor(safe.controller, outage, timed))
        result = closed_loop(flown.controller, sc, plant, flown.estimator, flown.reference,
                             t_end=sc.t_end + case.duration, predictor=flown.predictor)
        rows.append(_outage_row(case, result, start, n_out, timed.times))
    return rows


def _outage_row(case: OutageCase, result: SimResult, start: int, n_out: int,
                times: Sequence[float]) -> OutageRow:
    summary = result.summary()
    floor = floor_clearance(result)
    laws = ", ".join(f"{law} {n}" for law, n in zip(*np.unique(result.law, return_counts=True),
                                                     strict=True))
    collided = summary.collided or not floor > 0
    return OutageRow(
        case.scenario, case.wind, case.direction, case.duration, case.start, case.fallback,
        float(result.solve_t[min(start, len(result.solve_t) - 1)]), n_out,
        summary.min_clearance, floor, collided, summary.lost, summary.reached,
        summary.final_error, int(np.sum(result.fallback)),
        float(np.mean(times)) if len(times) else 0.0, laws,
        not collided and not summary.lost and summary.reached,
    )


def run_outages(
    cases: Sequence[OutageCase],
    jobs: int | None = None,
    progress: bool = True,
    estimator: str | None = "ekf",
    config: str = "default",
    scheduler: str | None = None,
) -> list[OutageRow]:
    """Fly the outage cases (:func:`outage_cases`) with the full stack, in worker processes.

    Parameters
    ----------
    cases : sequence of OutageCase
    jobs : int, optional
        Worker processes (None: one per core; 1: in this process). The flights of one
        scenario under one wind go to one worker, each with controllers of its own, so the
        rows are the same, bit for bit, whatever the number of workers.
    progress : bool
    estimator : {"ekf", "mhe"} or None
    config : str
        The controller's preset.
    scheduler : str, optional
        A Dask scheduler's address, to fly on its cluster instead (:mod:`quadlab.parallel`).

    Returns
    -------
    list of OutageRow
        In the order of ``cases``.
    """
    _check_stack(estimator, config, None)
    groups: dict[tuple, list[OutageCase]] = {}
    for case in cases:
        groups.setdefault((case.scenario, case.wind, case.direction), []).append(case)
    level = logging.getLogger("quadlab").getEffectiveLevel()
    tasks = [delayed(_fly_group)(g, estimator, config, level) for g in groups.values()]
    rows = []
    for group_rows in parallel.run(tasks, jobs, scheduler, progress, desc="outages",
                                   unit="wind"):
        rows.extend(group_rows)
    order = {case: i for i, case in enumerate(cases)}
    return sorted(rows, key=lambda r: order[OutageCase(r.scenario, r.wind, r.direction,
                                                        r.duration, r.start, r.fallback)])


def format_outage_table(rows: Sequence[OutageRow]) -> str:
    """The outage set as a text table, with a count per fallback at the end."""
    head = (f"{'scenario':18} {'wind':>4} {'deg':>3} {'out s':>5} {'start':7} {'t0 s':>5} "
            f"{'fallback':14} {'pass':4} {'reach':5} {'clear m':>7} {'floor m':>7} "
            f"{'fb ms':>6}  laws")
    lines = [head, "-" * len(head)]
    for r in rows:
        lines.append(
            f"{r.scenario:18} {r.wind:4.1f} {r.direction:3.0f} {r.duration:5.1f} {r.start:7} "
            f"{r.t_start:5.1f} {r.fallback:14} {'yes' if r.passed else 'NO':4} "
            f"{'yes' if r.reached else 'no':5} {r.min_clearance:7.3f} {r.floor_clearance:7.3f} "
            f"{1e3 * r.fallback_time:6.2f}  {r.laws}"
        )
    for name in dict.fromkeys(r.fallback for r in rows):
        mine = [r for r in rows if r.fallback == name]
        lines.append(
            f"{name}: {sum(r.passed for r in mine)} of {len(mine)} flights meet every target; "
            f"{sum(r.collided for r in mine)} collided, {sum(r.lost for r in mine)} lost, "
            f"{sum(not r.reached for r in mine)} missed the target; min clearance "
            f"{min(r.min_clearance for r in mine):.3f} m (floor "
            f"{min(r.floor_clearance for r in mine):.3f} m)"
        )
    return "\n".join(lines)
