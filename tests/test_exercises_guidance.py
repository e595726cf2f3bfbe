"""Notebook 10's self-checks accept the right answer and reject plausible wrong ones with a hint."""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest

from quadlab.exercises import DURATION_PATH, check_path_duration, check_time_law

LENGTH, SPEED, ACCEL = DURATION_PATH
# Worked by hand: 0.8 s to reach 1.2 m/s over 0.48 m, the same to brake, cruise in between.
RIGHT_DURATION = 2 * SPEED / ACCEL + (LENGTH - SPEED**2 / ACCEL) / SPEED


def assert_hint(feedback, keyword: str) -> None:
    assert not feedback
    assert feedback.message.startswith("Not yet. Hint:")
    assert keyword in feedback.message


def test_path_duration_accepts_the_three_phases():
    assert check_path_duration(RIGHT_DURATION)
    assert check_path_duration(np.float64(RIGHT_DURATION))
    # Another route: the cruise time plus the time lost at half speed in each ramp.
    assert check_path_duration(LENGTH / SPEED + SPEED / ACCEL)


@pytest.mark.parametrize(
    ("wrong", "keyword"),
    [
        (LENGTH / SPEED, "cruise speed all the way"),
        (LENGTH / SPEED + 2 * SPEED / ACCEL, "half the cruise speed"),
        (LENGTH / SPEED + SPEED / (2 * ACCEL), "both ends"),
        (2 * math.sqrt(LENGTH / ACCEL), "long enough"),
        (1.0, "split it in three"),
    ],
)
def test_path_duration_rejects_plausible_slips(wrong, keyword):
    feedback = check_path_duration(wrong)
    assert_hint(feedback, keyword)
    assert f"{RIGHT_DURATION:g}" not in feedback.message


def profile(t, L, v, a, *, half=0.5, triangle=True, brake=True, rest=True, moving=False):
    """The trapezoid written out phase by phase, independently of the package, with a switch
    for each plausible slip."""
    vp = min(v, math.sqrt(a * L)) if triangle else v
    t1 = vp / a
    d1 = half * a * t1 * t1
    t2 = (L - 2 * d1) / vp
    T = 2 * t1 + t2
    s, sp = np.empty_like(t), np.empty_like(t)
    for i, ti in enumerate(t):
        if moving:  # at cruise speed from the first instant
            s[i], sp[i] = min(v * ti, L), (v if v * ti < L else 0.0)
        elif ti < t1:
            s[i], sp[i] = half * a * ti * ti, a * ti
        elif ti < t1 + t2 or (not brake and ti < T):
            s[i], sp[i] = min(d1 + vp * (ti - t1), L), vp
            if not brake and s[i] >= L:
                sp[i] = 0.0
        elif ti < T or not rest:
            tb = ti - t1 - t2
            s[i], sp[i] = d1 + vp * t2 + vp * tb - half * a * tb * tb, vp - a * tb
        else:
            s[i], sp[i] = L, 0.0
    return s, sp


def test_time_law_accepts_the_trapezoid():
    assert check_time_law(profile)
    assert check_time_law(profile, trials=10, seed=3)


@pytest.mark.parametrize(
    ("slip", "keyword"),
    [
        ({"moving": True}, "at rest"),
        ({"half": 1.0}, "a t^2 / 2"),
        ({"triangle": False}, "short path"),
        ({"brake": False}, "jumps"),
        ({"rest": False}, "after the end"),
    ],
    ids=["no-speed-up", "no-half", "no-triangle", "no-braking", "no-rest"],
)
def test_time_law_rejects_plausible_slips(slip, keyword):
    assert_hint(check_time_law(functools.partial(profile, **slip)), keyword)


def test_time_law_reports_shapes_and_errors():
    assert_hint(check_time_law(lambda t, L, v, a: (0.0, 0.0)), "shaped like t")
    assert_hint(check_time_law(lambda t, L, v, a: 1 / 0), "ZeroDivisionError")


def test_placeholders_and_bad_answers():
    assert not check_path_duration(None)
    assert not check_time_law(None)
    template = check_time_law(lambda t, length, speed, accel: None)
    assert not template and "Replace None" in template.message
    with pytest.raises(ValueError, match="the duration must be a real number"):
        check_path_duration("8")
    with pytest.raises(ValueError, match="check_time_law needs a function"):
        check_time_law(3.0)
