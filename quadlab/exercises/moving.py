"""Self-checks for notebook 11, moving obstacles: how far a frozen prediction errs, the
constant-velocity prediction over the horizon, and the tracker's predict step.

Each check returns a :class:`~quadlab.exercises._feedback.Feedback`: "Right." or a hint that
never contains the right answer, a formula, or the direction of an error. ``None`` (the
notebook's placeholder) gets a reminder to fill in the answer.

:func:`check_frozen_error` asks for the distance between where a frozen prediction puts a
moving obstacle at the horizon's last node and where it truly is. :func:`check_cv_prediction`
is build-it: the learner's constant-velocity prediction on random obstacles and horizons, against
:func:`quadlab.prediction.constant_velocity_prediction`. :func:`check_cv_predict` is build-it
too: the Kalman predict step of one constant-velocity filter, against
:func:`quadlab.prediction.kalman_cv_predict`. While the learner's function runs, the package's
own piece (and the tracker that calls it) is unavailable.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from .._validate import nonnegative, positive
from ..prediction import Tracker as _Tracker
from ..prediction import constant_velocity_prediction as _cv_prediction
from ..prediction import kalman_cv_predict as _kalman_cv_predict
from ._feedback import (
    FILL_IN,
    Feedback,
    as_number,
    is_right,
    learner_function,
    raised,
    returned,
    verdict,
    without,
)

__all__ = ["FROZEN_CASE", "check_cv_predict", "check_cv_prediction", "check_frozen_error"]

FROZEN_CASE = (1.0, 2.0)
"""The frozen-prediction exercise: the obstacle's speed [m/s], how far ahead the last node is
[s]."""

_PREDICTION_PIECES = (_cv_prediction, _Tracker)
_PREDICT_PIECES = (_kalman_cv_predict, _Tracker)
_PREDICTION_FORM = "an array of shape (N, 3): one predicted position per time"
_PREDICT_FORM = "a tuple (x, P) of shapes (6,) and (6, 6)"


def check_frozen_error(answer, speed: float = FROZEN_CASE[0],
                       ahead: float = FROZEN_CASE[1]) -> Feedback:
    """The distance [m] between a frozen prediction of an obstacle moving straight at ``speed``
    [m/s] and where it truly is ``ahead`` [s] later. Right within the one tolerance."""
    if answer is None:
        return FILL_IN
    value = as_number(answer, "the distance")
    right = positive("speed", speed) * nonnegative("ahead", ahead)
    if is_right(value, right):
        return verdict(True, "")
    if is_right(value, 0.0):
        return verdict(False, "the frozen prediction holds the obstacle where it was seen; the "
                       "obstacle itself does not stop.")
    return verdict(False, "how far does an obstacle at that speed travel in that time?")


def check_cv_prediction(fn: Callable, trials: int = 6, seed: int = 0) -> Feedback:
    """Build it: ``fn(p, v, t, times) -> positions``, where an obstacle seen at ``p`` (3,) [m]
    moving at ``v`` (3,) [m/s] at the time ``t`` [s] will be at each of ``times`` (N,) [s] if
    it keeps its velocity; ``positions`` (N, 3). Checked on random cases against
    :func:`quadlab.prediction.constant_velocity_prediction`, unavailable to ``fn``."""
    if not learner_function("check_cv_prediction", fn, "fn(p, v, t, times) -> positions"):
        return FILL_IN
    rng = np.random.default_rng(seed)
    for _ in range(trials):
        p, v = rng.normal(0, 2, 3), rng.normal(0, 1, 3)
        t = float(rng.uniform(0.5, 8.0))
        times = t + 0.1 * np.arange(1, int(rng.integers(5, 30)))
        want = _cv_prediction(np.r_[p, v], t, times)[:, 0]
        try:
            with without(fn, *_PREDICTION_PIECES):
                out = fn(p.copy(), v.copy(), t, times.copy())
        except Exception as exc:  # the learner's code: any error becomes a hint
            return raised(exc)
        if out is None:
            return FILL_IN
        got = _array(out, (len(times), 3))
        if got is None:
            return returned(out, _PREDICTION_FORM)
        if np.allclose(got, want, atol=1e-9):
            continue
        if np.allclose(got, p + np.outer(times, v), atol=1e-9):
            return verdict(False, "the times are absolute; the obstacle was seen at t, not at 0.")
        if np.allclose(got, np.broadcast_to(p, got.shape), atol=1e-9):
            return verdict(False, "that is the frozen prediction: let the obstacle move.")
        return verdict(False, "compare your first row with where the obstacle is one node after "
                       "it was seen.")
    return verdict(True, "")


def check_cv_predict(fn: Callable, trials: int = 6, seed: int = 0) -> Feedback:
    """Build it: ``fn(x, P, dt, accel_std) -> (x, P)``, the Kalman predict step of one
    constant-velocity filter on [p; v] (6,) over ``dt`` [s], with the white-noise acceleration
    of density ``accel_std^2``. Checked on random filters against
    :func:`quadlab.prediction.kalman_cv_predict`, unavailable to ``fn``."""
    if not learner_function("check_cv_predict", fn, "fn(x, P, dt, accel_std) -> (x, P)"):
        return FILL_IN
    rng = np.random.default_rng(seed)
    for _ in range(trials):
        x = rng.normal(0, 1, 6)
        L = rng.normal(0, 0.3, (6, 6))
        P = L @ L.T + 0.01 * np.eye(6)
        dt, q = float(rng.uniform(0.02, 0.5)), float(rng.uniform(0.2, 2.0))
        want_x, want_P = (a[0] for a in _kalman_cv_predict(x[None], P[None], dt, q))
        try:
            with without(fn, *_PREDICT_PIECES):
                out = fn(x.copy(), P.copy(), dt, q)
        except Exception as exc:  # the learner's code: any error becomes a hint
            return raised(exc)
        if out is None:
            return FILL_IN
        if not isinstance(out, tuple) or len(out) != 2:
            return returned(out, _PREDICT_FORM)
        got_x, got_P = _array(out[0], (6,)), _array(out[1], (6, 6))
        if got_x is None or got_P is None:
            return returned(out, _PREDICT_FORM)
        if not np.allclose(got_x, want_x, atol=1e-9):
            return verdict(False, "the mean: over dt the position gains what the velocity "
                           "carries it.")
        if np.allclose(got_P, want_P, atol=1e-9):
            continue
        eye = np.eye(3)
        F = np.block([[eye, dt * eye], [np.zeros((3, 3)), eye]])
        if np.allclose(got_P, F @ P @ F.T, atol=1e-9):
            return verdict(False, "the covariance: the unknown acceleration adds its own noise.")
        return verdict(False, "the covariance: check each block of the process noise, and how "
                       "each grows with dt.")
    return verdict(True, "")


def _array(out, shape: tuple[int, ...]) -> np.ndarray | None:
    try:
        got = np.asarray(out, dtype=float)
    except (TypeError, ValueError):
        return None
    return got if got.shape == shape else None


def _right_frozen_error(speed: float = FROZEN_CASE[0], ahead: float = FROZEN_CASE[1]):
    return (speed * ahead,)


_ANSWERS = {"check_frozen_error": _right_frozen_error}
"""Check name -> the right numbers, a function of the check's arguments other than the answer."""
