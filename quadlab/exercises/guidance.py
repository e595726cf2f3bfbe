"""Self-checks for notebook 10, global guidance: the time law along a planned path, and the
line-of-sight shortcut of the planner.

Each check returns a :class:`~quadlab.exercises._feedback.Feedback`: "Right." or a hint. Neither
ever contains the right answer, a formula, or the direction of an error. ``None`` (the
notebooks' placeholder) gets a reminder to fill in the answer, and an answer of the wrong kind
raises ``ValueError``.

:func:`check_path_duration` asks for the flight time of a trapezoidal speed profile.
:func:`check_time_law` is build-it: it runs the learner's time law on random paths, long ones
that reach cruise and short ones that do not, against :func:`quadlab.guidance.trapezoid`.
:func:`check_shortcut` is build-it too: the learner's line-of-sight shortening of a polyline,
on random paths among random spheres, against :func:`quadlab.guidance.shortcut`. While the
learner's function runs, the package's own piece (and what calls it) is unavailable.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from itertools import pairwise

import numpy as np

from .._validate import positive
from ..guidance import PathGuide as _PathGuide
from ..guidance import TimeLaw as _TimeLaw
from ..guidance import plan_path as _plan_path
from ..guidance import shortcut as _shortcut
from ..guidance import trapezoid as _trapezoid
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

__all__ = ["DURATION_PATH", "check_path_duration", "check_shortcut", "check_time_law"]

DURATION_PATH = (15.0, 1.2, 1.5)
"""The path of the duration exercise: length [m], cruise speed [m/s], acceleration [m/s^2]."""

_TIME_LAW_PIECES = (_TimeLaw, _trapezoid, _PathGuide)
_SHORTCUT_PIECES = (_shortcut, _plan_path)


def check_path_duration(answer, length: float = DURATION_PATH[0], speed: float = DURATION_PATH[1],
                        accel: float = DURATION_PATH[2]) -> Feedback:
    """The time [s] a trapezoidal profile takes to fly a path of ``length`` [m], from rest to
    rest, cruising at ``speed`` [m/s] and accelerating and braking at ``accel`` [m/s^2]. Right
    within the one tolerance, :data:`~quadlab.exercises._feedback.RTOL`."""
    if answer is None:
        return FILL_IN
    value = as_number(answer, "the duration")
    length, speed, accel = (positive(n, v) for n, v in
                            (("length", length), ("speed", speed), ("accel", accel)))
    right = _TimeLaw(length, speed, accel).duration
    if is_right(value, right):
        return verdict(True, "")
    if is_right(value, length / speed):
        hint = "that is the time at cruise speed all the way; the start and the stop cost extra."
    elif is_right(value, length / speed + 2 * speed / accel):
        hint = (
            "the speeding up takes time, but it covers ground too: while accelerating the "
            "vehicle flies at half the cruise speed on average."
        )
    elif is_right(value, length / speed + speed / (2 * accel)):
        hint = "count both ends: it speeds up at the start and brakes at the end."
    elif is_right(value, 2 * math.sqrt(length / accel)):
        hint = "this path is long enough to reach cruise speed: it does not accelerate all the way."
    else:
        hint = (
            "split it in three: speeding up, cruising the rest of the length, braking like the "
            "speeding up. For each, how long, and how far?"
        )
    return verdict(False, hint)


# ---------------------------------------------------------------------------------------------
# Build it: the time law
# ---------------------------------------------------------------------------------------------

_TIME_LAW_FORM = "two arrays, the arc length and the speed, each shaped like t"


def _cases(rng: np.random.Generator, trials: int):
    """Random (length, speed, accel): first long paths that reach cruise, then short ones."""
    for i in range(trials):
        speed, accel = rng.uniform(0.5, 2.0), rng.uniform(0.5, 4.0)
        reach = speed**2 / accel  # the shortest path on which cruise is reached
        short = i >= trials // 2
        length = rng.uniform(0.2, 0.9) * reach if short else rng.uniform(1.5, 6.0) * reach
        yield float(length), float(speed), float(accel), short


def _arrays(out, t):
    """The learner's (sigma, speed) as float arrays shaped like t, or None."""
    if not isinstance(out, (tuple, list)) or len(out) != 2:
        return None
    try:
        got = tuple(np.asarray(v, dtype=float) for v in out)
    except (TypeError, ValueError):
        return None
    return got if all(g.shape == t.shape for g in got) else None


def check_time_law(fn: Callable, trials: int = 6, seed: int = 0) -> Feedback:
    """Build it: ``fn(t, length, speed, accel) -> (sigma, sigma_dot)``, the arc length [m] and
    the speed [m/s] at the times t (K,) [s] of a trapezoidal profile along a path of ``length``
    [m], from rest at the start to rest at the end, never faster than ``speed`` [m/s],
    accelerating and braking at ``accel`` [m/s^2], resting at the end afterwards. Checked on
    random long and short paths against :func:`quadlab.guidance.trapezoid`, which (with
    :class:`~quadlab.guidance.TimeLaw` and the guide that uses it) is unavailable to ``fn``."""
    if not learner_function("check_time_law", fn, "fn(t, length, speed, accel) -> (sigma, speed)"):
        return FILL_IN
    rng = np.random.default_rng(seed)
    for length, speed, accel, short in _cases(rng, trials):
        t = np.linspace(0.0, _TimeLaw(length, speed, accel).duration + 1.0, 241)
        want_s, want_v, _ = _trapezoid(t, length, speed, accel)
        try:
            with without(fn, *_TIME_LAW_PIECES):
                out = fn(t.copy(), length, speed, accel)
        except Exception as exc:  # the learner's code: any error becomes a hint
            return raised(exc)
        if out is None:  # the notebook's template, not yet written
            return FILL_IN
        got = _arrays(out, t)
        if got is None:
            return returned(out, _TIME_LAW_FORM)
        got_s, got_v = got
        if np.allclose(got_s, want_s, atol=1e-6) and np.allclose(got_v, want_v, atol=1e-6):
            continue
        return verdict(False, _time_law_hint(t, got_s, got_v, want_s, length, speed, accel,
                                             short))
    return verdict(True, "")


def _time_law_hint(t, s, v, want_s, length, speed, accel, short) -> str:
    """What differs, read from the learner's profile (never the right numbers or a formula)."""
    dt, tol = t[1] - t[0], 1e-6
    early = t <= 0.5 * min(speed / accel, math.sqrt(length / accel))
    if abs(s[0]) > tol or abs(v[0]) > tol:
        return "at t = 0 the vehicle is at rest at the start of the path: no distance, no speed."
    if np.any(v > speed + tol):
        return "the speed must never exceed the cruise speed."
    if np.allclose(s[early], 2 * want_s[early], atol=1e-6):
        return ("while speeding up from rest yours covers twice the distance: the speed grows "
                "from zero, so over that phase the average speed is half the speed reached.")
    if not np.allclose(s[early], want_s[early], atol=1e-6):
        return ("while speeding up from rest the distance is off: the speed grows at the rate "
                "accel from zero, and the distance is what that speed covers.")
    after = t > t[-1] - 0.5
    if np.any(np.abs(s[after] - length) > tol) or np.any(np.abs(v[after]) > tol):
        return "after the end the vehicle rests there: at the path's end, with no speed."
    if np.max(np.abs(np.diff(v))) > accel * dt + 1e-6:
        if short:
            return (
                "on a short path the speed never reaches cruise: it peaks where speeding up "
                "meets braking, and the profile is a triangle."
            )
        return "the speed jumps: it must come down at the rate accel, braking to rest at the end."
    return "compare phase by phase: speed up at accel, cruise, brake at accel to rest at the end."


# ---------------------------------------------------------------------------------------------
# Build it: the line-of-sight shortcut
# ---------------------------------------------------------------------------------------------

_SHORTCUT_FORM = "the kept vertices, an array (K, 3) taken from points, in order"


def _segment_clear(a: np.ndarray, b: np.ndarray, centres: np.ndarray, radii: np.ndarray) -> bool:
    """Whether the segment a-b stays outside every sphere (exact distance)."""
    d = b - a
    u = np.clip(((centres - a) @ d) / max(float(d @ d), 1e-12), 0.0, 1.0)
    nearest = a + u[:, None] * d
    return bool(np.all(np.linalg.norm(centres - nearest, axis=1) > radii))


def _distance_to_segment(c: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    d = b - a
    u = float(np.clip((c - a) @ d / max(float(d @ d), 1e-12), 0.0, 1.0))
    return float(np.linalg.norm(c - (a + u * d)))


def _shortcut_case(rng: np.random.Generator):
    """A random winding polyline (P, 3), and spheres that block some of its chords but none of
    its edges; its ``visible(a, b)``."""
    P = int(rng.integers(12, 20))
    heading = np.cumsum(rng.normal(0.0, 0.7, P - 1))
    steps = 0.6 * np.stack([np.cos(heading), np.sin(heading), rng.normal(0.0, 0.3, P - 1)], axis=1)
    points = np.concatenate([np.zeros((1, 3)), np.cumsum(steps, axis=0)])
    centres, radii = [], []
    for _ in range(int(rng.integers(6, 12))):
        i = int(rng.integers(0, P - 3))
        j = int(rng.integers(i + 3, P))
        c = points[i] + rng.uniform(0.3, 0.7) * (points[j] - points[i]) + rng.normal(0, 0.1, 3)
        room = min(_distance_to_segment(c, points[k], points[k + 1]) for k in range(P - 1))
        if room > 0.15:
            centres.append(c)
            radii.append(rng.uniform(0.5, 0.9) * room)
    centres, radii = np.array(centres).reshape(-1, 3), np.array(radii)

    def visible(a, b) -> bool:
        """Whether the straight segment from a to b misses every sphere."""
        return _segment_clear(np.asarray(a, float), np.asarray(b, float), centres, radii)

    return points, visible


def _greedy(points: np.ndarray, visible) -> np.ndarray:
    """The slip: from each kept vertex, walk on while the vertices stay visible."""
    kept, i = [0], 0
    while i < len(points) - 1:
        j = i + 1
        while j + 1 < len(points) and visible(points[i], points[j + 1]):
            j += 1
        kept.append(j)
        i = j
    return points[kept]


def _shortcut_hint(points, visible, got: np.ndarray, want: np.ndarray) -> str:
    if got.shape[0] < 2 or not np.array_equal(got[0], points[0]):
        return "the shortened path must start where the path starts, at its first vertex."
    if not np.array_equal(got[-1], points[-1]):
        return "the shortened path must end at the target, the path's last vertex."
    index = {tuple(p): i for i, p in enumerate(points)}
    if any(tuple(p) not in index for p in got):
        return "keep vertices of the path itself: the shortcut only leaves some of them out."
    order = [index[tuple(p)] for p in got]
    if any(b <= a for a, b in pairwise(order)):
        return "the kept vertices must follow the path's order, each after the one before."
    if any(not visible(p, q) for p, q in pairwise(got)):
        return "a jump of yours crosses an obstacle: each kept vertex must see the next kept one."
    if len(got) == len(points):
        return "nothing was shortened: from each kept vertex, jump as far along as it sees."
    if np.array_equal(got, _greedy(points, visible)):
        return ("from a kept vertex yours stops at the first vertex it cannot see; one farther "
                "on may be in sight again, round the obstacle.")
    return ("your path keeps other vertices: from each kept vertex, jump to the farthest one it "
            "sees.")


def check_shortcut(fn: Callable, trials: int = 8, seed: int = 0) -> Feedback:
    """Build it: ``fn(points, visible) -> kept``, the line-of-sight shortening of a path: from
    its first vertex, jump to the farthest later vertex that the current one sees
    (``visible(a, b)`` is True), and on from there, until the last vertex. ``points`` (P, 3);
    ``kept`` (K, 3), the first and the last vertex among them. Checked on random paths among
    random spheres against :func:`quadlab.guidance.shortcut`, which (with the planner) is
    unavailable to ``fn``."""
    if not learner_function("check_shortcut", fn, "fn(points, visible) -> kept"):
        return FILL_IN
    rng = np.random.default_rng(seed)
    for _ in range(trials):
        points, visible = _shortcut_case(rng)
        want = _shortcut(points, visible)
        try:
            with without(fn, *_SHORTCUT_PIECES):
                out = fn(points.copy(), visible)
        except Exception as exc:  # the learner's code: any error becomes a hint
            return raised(exc)
        if out is None:
            return FILL_IN
        try:
            got = np.asarray(out, dtype=float)
        except (TypeError, ValueError):
            return returned(out, _SHORTCUT_FORM)
        if got.ndim != 2 or got.shape[1] != 3:
            return returned(out, _SHORTCUT_FORM)
        if got.shape == want.shape and np.array_equal(got, want):
            continue
        return verdict(False, _shortcut_hint(points, visible, got, want))
    return verdict(True, "")


def _right_path_duration(length: float = DURATION_PATH[0], speed: float = DURATION_PATH[1],
                         accel: float = DURATION_PATH[2]) -> tuple[float]:
    return (_TimeLaw(length, speed, accel).duration,)


_ANSWERS = {"check_path_duration": _right_path_duration}
"""Check name -> the right numbers, a function of the check's arguments other than the answer."""
