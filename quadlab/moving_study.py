"""The moving-obstacle study: every moving scenario flown with every prediction source.

:func:`fly_prediction` flies one scenario with the full stack (:func:`quadlab.presets.full_stack`)
and one prediction source; :func:`prediction_table` flies them all, and
:func:`format_prediction_table` prints the rows: reached, the true clearance to where each
obstacle truly was, the final error and the solve times. :func:`standing` is the same scenario
with its moving obstacles standing still where they start, as static obstacles: the yardstick
of the solve times.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from . import presets, scenarios
from ._validate import choice
from .prediction import NO_MARGIN, PredictionName, Tracker
from .scenarios import Scenario
from .simulate import Plant, SimResult, closed_loop

__all__ = ["SOURCES", "PredictionRow", "fly_prediction", "format_prediction_table",
           "prediction_table", "standing", "tracker_without_margin"]

SOURCES: tuple[str, ...] = ("known", "tracker", "frozen")
"""The prediction sources of the table, the ideal first."""


@dataclass(frozen=True)
class PredictionRow:
    """One flight of the study.

    Attributes
    ----------
    scenario, source : str
    reached : bool
    min_clearance : float
        The smallest true clearance over every plant step, to every obstacle where it truly was
        [m] (the floor not included: see ``crashed``).
    final_error : float
        [m].
    success_rate : float
        Share of samples with a successful solve (the soft twin's included).
    soft : int
        Samples that needed the soft twin.
    fallbacks : int
        Samples flown by the fallback.
    crashed : bool
    solve_median, solve_max : float
        [s].
    """

    scenario: str
    source: str
    reached: bool
    min_clearance: float
    final_error: float
    success_rate: float
    soft: int
    fallbacks: int
    crashed: bool
    solve_median: float
    solve_max: float

    @classmethod
    def of(cls, result: SimResult, source: str) -> PredictionRow:
        """The row of a flight."""
        s = result.summary()
        return cls(result.scenario, source, s.reached, s.min_clearance, s.final_error,
                   s.success_rate, int(np.sum(result.law == "nmpc-soft")), s.n_fallbacks,
                   s.crashed, s.solve_median, s.solve_max)


def fly_prediction(scenario: Scenario | str, source: str = "tracker", plant: Plant | None = None,
                   predictor=None, t_end: float | None = None) -> SimResult:
    """Fly a scenario with the full stack and a prediction source.

    Parameters
    ----------
    scenario : Scenario or str
    source : {"known", "tracker", "frozen"}
        The source by name, with its default margin.
    plant : Plant, optional
    predictor : optional
        A prediction source object instead of the named one (a tracker with another margin,
        say).
    t_end : float, optional
    """
    sc = scenarios.get(scenario)
    choice("source", source, PredictionName)
    stack = presets.full_stack(sc, prediction=source)
    return closed_loop(stack.controller, sc, plant, stack.estimator, stack.reference, t_end,
                       predictor=predictor or stack.predictor)


def prediction_table(names: Sequence[str] | None = None, sources: Sequence[str] = SOURCES,
                     plant: Plant | None = None) -> list[PredictionRow]:
    """Fly every moving scenario (``names``, default :data:`quadlab.scenarios.MOVING`) with
    every source; a failed solve is logged at the quadlab logger and counted in the row."""
    rows = []
    quiet = logging.getLogger("quadlab")
    level = quiet.level
    quiet.setLevel(logging.ERROR)  # the soft twins and fallbacks are counted in the rows
    try:
        for name in names or scenarios.MOVING:
            for source in sources:
                rows.append(PredictionRow.of(fly_prediction(name, source, plant), source))
    finally:
        quiet.setLevel(level)
    return rows


def format_prediction_table(rows: Sequence[PredictionRow]) -> str:
    """The rows as a text table."""
    head = (f"{'scenario':16} {'prediction':10} {'reached':7} {'clear m':>8} {'final cm':>8} "
            f"{'solves ok':>9} {'soft':>4} {'fb':>3} {'median ms':>9} {'max ms':>7}")
    lines = [head, "-" * len(head)]
    for r in rows:
        lines.append(
            f"{r.scenario:16} {r.source:10} {'yes' if r.reached else 'NO':7} "
            f"{r.min_clearance:+8.3f} {100 * r.final_error:8.2f} {100 * r.success_rate:8.0f}% "
            f"{r.soft:4d} {r.fallbacks:3d} {1e3 * r.solve_median:9.1f} {1e3 * r.solve_max:7.1f}")
    return "\n".join(lines)


def standing(scenario: Scenario | str) -> Scenario:
    """The scenario with its moving obstacles standing still where they start, as static
    obstacles."""
    sc = scenarios.get(scenario)
    return Scenario(f"{sc.name} (standing)", sc.obstacles + tuple(m.shape for m in sc.moving),
                    sc.start, sc.target, sc.t_end, sc.seed_number, sc.description, sc.buffer_xy,
                    sc.buffer_z)


def tracker_without_margin(scenario: Scenario | str) -> Tracker:
    """The full stack's tracker with no margin: to see what the growing margin buys."""
    return Tracker(scenarios.get(scenario).moving, margin=NO_MARGIN)
