"""Self-checks for notebook 12, the fast loop: the nodes of a refined grid, and the warm start
shifted by a fraction of an interval.

Each check returns a :class:`~quadlab.exercises._feedback.Feedback`: "Right." or a hint that
never contains the right answer, a formula, or the direction of an error. ``None`` (the
notebook's placeholder) gets a reminder to fill in the answer.

:func:`check_refined_nodes` asks for the number of shooting intervals of a refined grid.
:func:`check_fractional_shift` is build-it: the learner's shift of a state trajectory by a
control period shorter than its intervals, on random grids, against
:func:`quadlab.warmshift.locate` and the linear interpolation it drives; while the learner's
function runs, the package's grid pieces (:class:`~quadlab.warmshift.PlanShift`,
:func:`~quadlab.warmshift.locate`) are unavailable.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from .._validate import integer, positive
from ..grid import TimeGrid as _TimeGrid
from ..warmshift import PlanShift as _PlanShift
from ..warmshift import locate as _locate
from ._feedback import (
    FILL_IN,
    Feedback,
    as_count,
    learner_function,
    raised,
    returned,
    verdict,
    without,
)

__all__ = ["REFINED_CASE", "check_fractional_shift", "check_refined_nodes"]

REFINED_CASE = (0.02, 5, 0.1, 2.0)
"""The refined grid of the node-count exercise: the fine step [s], how many of them, the coarse
step [s] and the horizon [s]."""

_SHIFT_PIECES = (_locate, _PlanShift)
_SHIFT_FORM = "an array shaped like X: the trajectory at each node time plus the shift"


def check_refined_nodes(answer, fine: float = REFINED_CASE[0], n_fine: int = REFINED_CASE[1],
                        coarse: float = REFINED_CASE[2],
                        horizon: float = REFINED_CASE[3]) -> Feedback:
    """The number N of shooting intervals of ``n_fine`` steps of ``fine`` [s] followed by
    steps of ``coarse`` [s] up to ``horizon`` [s]. A count: right only when exact."""
    if answer is None:
        return FILL_IN
    value = as_count(answer, "the number of intervals")
    right = _TimeGrid.refined(positive("fine", fine), integer("n_fine", n_fine, minimum=0),
                              positive("coarse", coarse), positive("horizon", horizon)).N
    if value == right:
        return verdict(True, "")
    if value == right + 1:
        return verdict(False, "count the intervals, not the nodes at their ends.")
    if value == round(horizon / coarse) + n_fine:
        return verdict(False, "the fine steps take up part of the horizon, which the coarse "
                       "ones then need not cover.")
    return verdict(False, "add the fine steps to the coarse steps that fill the rest of the "
                   "horizon.")


def check_fractional_shift(fn: Callable, trials: int = 6, seed: int = 0) -> Feedback:
    """Build it: ``fn(node_times, X, delta) -> X_new``: the state trajectory ``X`` (N+1, n) at
    the ``node_times`` (N+1,) [s], seen ``delta`` [s] later: row k is the trajectory at
    ``node_times[k] + delta``, interpolated linearly between nodes, and the last node past
    the end. Checked on random grids and shifts shorter than an interval against the
    package's interpolation, unavailable to ``fn``."""
    if not learner_function("check_fractional_shift", fn, "fn(node_times, X, delta) -> X_new"):
        return FILL_IN
    rng = np.random.default_rng(seed)
    for _ in range(trials):
        steps = rng.choice([0.02, 0.05, 0.1], size=int(rng.integers(4, 12)))
        times = np.concatenate([[0.0], np.cumsum(steps)])
        X = rng.normal(0, 1, (len(times), 3))
        delta = float(rng.uniform(0.2, 0.9) * steps.min())
        want = _shifted(times, X, delta)
        try:
            with without(fn, *_SHIFT_PIECES):
                out = fn(times.copy(), X.copy(), delta)
        except Exception as exc:  # the learner's code: any error becomes a hint
            return raised(exc)
        if out is None:
            return FILL_IN
        try:
            got = np.asarray(out, dtype=float)
        except (TypeError, ValueError):
            return returned(out, _SHIFT_FORM)
        if got.shape != X.shape:
            return returned(out, _SHIFT_FORM)
        if np.allclose(got, want, atol=1e-9):
            continue
        return verdict(False, _shift_hint(times, X, delta, got, want))
    return verdict(True, "")


def _shifted(times: np.ndarray, X: np.ndarray, delta: float) -> np.ndarray:
    j, w = _locate(times, times + delta)
    nxt = np.minimum(j + 1, len(times) - 1)
    return (1 - w)[:, None] * X[j] + w[:, None] * X[nxt]


def _shift_hint(times, X, delta, got, want) -> str:
    if np.allclose(got, np.vstack([X[1:], X[-1:]]), atol=1e-9):
        return "that is the shift by a whole interval; the control period is shorter."
    if np.allclose(got[:-1], want[:-1], atol=1e-9):
        return "look at the last row: past the horizon's end the trajectory rests at its last node."
    if np.allclose(got, X, atol=1e-9):
        return "the rows must move on by the shift."
    return ("compare one row with the trajectory a fraction of the way from its node to the "
            "next, the fraction measured in that interval's own length.")


def _right_refined_nodes(fine: float = REFINED_CASE[0], n_fine: int = REFINED_CASE[1],
                         coarse: float = REFINED_CASE[2], horizon: float = REFINED_CASE[3]):
    return (_TimeGrid.refined(fine, n_fine, coarse, horizon).N,)


_ANSWERS = {"check_refined_nodes": _right_refined_nodes}
"""Check name -> the right numbers, a function of the check's arguments other than the answer."""
