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
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from tqdm.auto import tqdm

from . import _validate, presets, scenarios
from .dynamics import POS, Z
from .estimation import EstimatorKind
from .params import QuadParams
from .simulate import TAKE_OFF_HEIGHT, Plant, SimResult, Wind, closed_loop

__all__ = [
    "NOISE_STD",
    "Disturbance",
    "SweepRow",
    "disturbances",
    "format_table",
    "run_sweep",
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
    a = np.deg2rad(angle_deg)
    mean = (WIND * np.cos(a), WIND * np.sin(a), 0.0)
    if steady:
        return Plant(wind=Wind(mean=mean))
    return Plant(wind=Wind(mean=mean, gust_std=GUST, seed=seed), noise_std=NOISE_STD,
                 noise_seed=seed)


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
    )


def run_sweep(
    scenario_names: Sequence[str] | None = None,
    steady: bool | None = None,
    progress: bool = True,
    estimator: str | None = "ekf",
    config: str = "default",
) -> list[SweepRow]:
    """Fly every scenario against every disturbance with the full stack
    (:func:`quadlab.presets.full_stack`) around a preset's controller (``"default"``, the
    course's NMPC, unless told otherwise)."""
    names = scenarios.names() if scenario_names is None else tuple(scenario_names)
    for name in names:
        scenarios.get(name)
    presets.get(config)
    if estimator is not None:
        _validate.choice("estimator", estimator, EstimatorKind)
    cases = [(n, d) for n in names for d in disturbances(steady)]
    rows = []
    controllers = {}
    for name, dist in tqdm(cases, disable=not progress, desc="robustness", unit="flight"):
        sc = scenarios.get(name)
        stack = presets.full_stack(sc, preset=config, estimator=estimator,
                                   controller=controllers.get(name))
        controllers[name] = stack.controller
        result = closed_loop(stack.controller, sc, dist.plant(), stack.estimator,
                             stack.reference)
        rows.append(evaluate(result, name, dist))
    return rows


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
