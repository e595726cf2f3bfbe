"""Self-checks for notebook 10, global guidance: the time law along a planned path.

Each check returns a :class:`~quadlab.exercises._feedback.Feedback`: "Right." or a hint. Neither
ever contains the right answer. ``None`` (the notebooks' placeholder) gets a reminder to fill in
the answer, and an answer of the wrong kind raises ``ValueError``.

:func:`check_path_duration` asks for the flight time of a trapezoidal speed profile.
:func:`check_time_law` is build-it: it runs the learner's time law on random paths, long ones
that reach cruise and short ones that do not, against :func:`quadlab.guidance.trapezoid`, and
says what differs.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from .._validate import positive
from ..guidance import TimeLaw, trapezoid
from ._feedback import FILL_IN, Feedback, as_number, close, learner_function, raised, verdict

__all__ = ["DURATION_PATH", "check_path_duration", "check_time_law"]

DURATION_PATH = (15.0, 1.2, 1.5)
"""The path of the duration exercise: length [m], cruise speed [m/s], acceleration [m/s^2]."""


def check_path_duration(answer, length: float = DURATION_PATH[0], speed: float = DURATION_PATH[1],
                        accel: float = DURATION_PATH[2]) -> Feedback:
    """The time [s] a trapezoidal profile takes to fly a path of ``length`` [m], from rest to
    rest, cruising at ``speed`` [m/s] and accelerating and braking at ``accel`` [m/s^2]."""
    if answer is None:
        return FILL_IN
    value = as_number(answer, "the duration")
    length, speed, accel = (positive(n, v) for n, v in
                            (("length", length), ("speed", speed), ("accel", accel)))
    right = TimeLaw(length, speed, accel).duration
    if close(value, right, 1e-3):
        return verdict(True, "")
    if close(value, length / speed, 1e-3):
        hint = "that is the time at cruise speed all the way; the start and the stop cost extra."
    elif close(value, length / speed + 2 * speed / accel, 1e-3):
        hint = (
            "the speeding up takes v/a, but it covers ground too: while accelerating the "
            "vehicle flies at half the cruise speed on average."
        )
    elif close(value, length / speed + speed / (2 * accel), 1e-3):
        hint = "count both ends: it speeds up at the start and brakes at the end."
    elif close(value, 2 * math.sqrt(length / accel), 1e-3):
        hint = "this path is long enough to reach cruise speed: it does not accelerate all the way."
    else:
        hint = (
            "split it in three: speeding up (v/a seconds, v^2/(2a) metres), cruising the rest of "
            "the length, braking like the speeding up."
        )
    return verdict(False, hint)


def _cases(rng: np.random.Generator, trials: int):
    """Random (length, speed, accel): first long paths that reach cruise, then short ones."""
    for i in range(trials):
        speed, accel = rng.uniform(0.5, 2.0), rng.uniform(0.5, 4.0)
        reach = speed**2 / accel  # the shortest path on which cruise is reached
        short = i >= trials // 2
        length = rng.uniform(0.2, 0.9) * reach if short else rng.uniform(1.5, 6.0) * reach
        yield float(length), float(speed), float(accel), short


def check_time_law(fn: Callable, trials: int = 6, seed: int = 0) -> Feedback:
    """Build it: ``fn(t, length, speed, accel) -> (s, v)``, the arc length [m] and the speed
    [m/s] at the times t (K,) [s] of a trapezoidal profile along a path of ``length`` [m], from
    rest at the start to rest at the end, never faster than ``speed`` [m/s], accelerating and
    braking at ``accel`` [m/s^2], resting at the end afterwards. Checked on random long and
    short paths against :func:`quadlab.guidance.trapezoid`."""
    if not learner_function("check_time_law", fn, "fn(t, length, speed, accel) -> (s, v)"):
        return FILL_IN
    rng = np.random.default_rng(seed)
    for length, speed, accel, short in _cases(rng, trials):
        t = np.linspace(0.0, TimeLaw(length, speed, accel).duration + 1.0, 241)
        want_s, want_v, _ = trapezoid(t, length, speed, accel)
        try:
            got = fn(t.copy(), length, speed, accel)
            if got is None:  # the notebook's template, not yet written
                return FILL_IN
            got_s, got_v = (np.asarray(v, dtype=float) for v in got)
        except Exception as exc:  # the learner's code: any error becomes a hint
            return raised(exc)
        if got_s.shape != t.shape or got_v.shape != t.shape:
            return verdict(False, "return two arrays, s and v, each shaped like t.")
        if np.allclose(got_s, want_s, atol=1e-6) and np.allclose(got_v, want_v, atol=1e-6):
            continue
        return verdict(False, _time_law_hint(t, got_s, got_v, want_s, length, speed, accel,
                                             short))
    return verdict(True, "")


def _time_law_hint(t, s, v, want_s, length, speed, accel, short) -> str:
    """What differs, read from the learner's profile (never the right numbers)."""
    dt, tol = t[1] - t[0], 1e-6
    early = t <= 0.5 * min(speed / accel, math.sqrt(length / accel))
    if abs(s[0]) > tol or abs(v[0]) > tol:
        return "at t = 0 the vehicle is at rest at the start of the path: s = 0 and v = 0."
    if np.any(v > speed + tol):
        return "the speed must never exceed the cruise speed."
    if np.allclose(s[early], accel * t[early] ** 2, atol=1e-6):
        return "while speeding up from rest the distance covered is a t^2 / 2, not a t^2."
    if not np.allclose(s[early], want_s[early], atol=1e-6):
        return "from rest, the speed grows as a t and the distance as the integral of that."
    after = t > t[-1] - 0.5
    if np.any(np.abs(s[after] - length) > tol) or np.any(np.abs(v[after]) > tol):
        return "after the end the vehicle rests there: s stays at the length and v at 0."
    if np.max(np.abs(np.diff(v))) > accel * dt + 1e-6:
        if short:
            return (
                "on a short path the speed never reaches cruise: it peaks where speeding up "
                "meets braking, and the profile is a triangle."
            )
        return "the speed jumps: it must come down at the rate a, braking to rest at the end."
    return "compare phase by phase: speed up at a, cruise, brake at a to rest at the end."


def _right_path_duration(length: float = DURATION_PATH[0], speed: float = DURATION_PATH[1],
                         accel: float = DURATION_PATH[2]) -> tuple[float]:
    return (TimeLaw(length, speed, accel).duration,)


_ANSWERS = {"check_path_duration": _right_path_duration}
"""Check name -> the right numbers, a function of the check's arguments other than the answer."""
