"""Notebook 10's self-checks accept the right answer and reject plausible wrong ones with a hint."""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest

from quadlab import guidance
from quadlab.exercises import DURATION_PATH, check_path_duration, check_shortcut, check_time_law
from quadlab.exercises._feedback import RTOL
from quadlab.exercises.guidance import _shortcut_case
from quadlab.guidance import TimeLaw, trapezoid

LENGTH, SPEED, ACCEL = DURATION_PATH
# Worked by hand: 0.8 s to reach 1.2 m/s over 0.48 m, the same to brake, cruise in between.
RIGHT_DURATION = 2 * SPEED / ACCEL + (LENGTH - SPEED**2 / ACCEL) / SPEED


def assert_hint(feedback, keyword: str) -> None:
    assert not feedback
    assert feedback.message.startswith("Not yet. Hint:")
    assert keyword in feedback.message, feedback.message
    # Hints name the slip: no formula, no direction to bisect on.
    assert not any(f in feedback.message for f in ("t^2", "v/a", "v^2", "= 0 and v"))
    assert not any(w in feedback.message.lower() for w in ("too high", "too low", "too long",
                                                          "too short"))


def test_path_duration_accepts_the_three_phases():
    assert check_path_duration(RIGHT_DURATION)
    assert check_path_duration(np.float64(RIGHT_DURATION))
    # Another route: the cruise time plus the time lost at half speed in each ramp.
    assert check_path_duration(LENGTH / SPEED + SPEED / ACCEL)


def test_path_duration_follows_the_one_tolerance_rule():
    assert check_path_duration(round(RIGHT_DURATION, 1))  # three digits: 13.3
    assert check_path_duration(RIGHT_DURATION * (1 - 0.9 * RTOL))
    assert not check_path_duration(RIGHT_DURATION * (1 - 1.1 * RTOL))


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
        ({"half": 1.0}, "twice the distance"),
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


@pytest.mark.parametrize(
    "fn",
    [lambda t, L, v, a: t, lambda t, L, v, a: (t,), lambda t, L, v, a: (t, t, t),
     lambda t, L, v, a: "s, v", lambda t, L, v, a: (t, None)],
    ids=["one-array", "one-tuple", "three", "str", "none-inside"],
)
def test_time_law_names_a_wrong_form_never_its_own_error(fn):
    feedback = check_time_law(fn)
    assert_hint(feedback, "your function returned")
    assert "raised" not in feedback.message and "unpack" not in feedback.message


@pytest.mark.parametrize(
    "fn",
    [
        lambda t, L, v, a: TimeLaw(L, v, a)(t)[:2],  # notebook 10 imports TimeLaw in its first cell
        lambda t, L, v, a: trapezoid(t, L, v, a)[:2],
        lambda t, L, v, a: guidance.trapezoid(t, L, v, a)[:2],
        lambda t, L, v, a: guidance.TimeLaw(L, v, a)(t)[:2],
    ],
    ids=["TimeLaw", "trapezoid", "guidance.trapezoid", "guidance.TimeLaw"],
)
def test_time_law_cannot_be_answered_with_the_package(fn):
    assert_hint(check_time_law(fn), "quadlab's own")
    # ... and the package is back afterwards.
    assert TimeLaw(1.0, 1.0, 1.0).duration == pytest.approx(2.0)


def test_time_law_cannot_be_answered_with_a_law_made_earlier():
    law = TimeLaw(3.0, 1.0, 1.0)  # as notebook 10 keeps one in a variable
    assert_hint(check_time_law(lambda t, L, v, a: law(t)[:2]), "quadlab's own")


def test_placeholders_and_bad_answers():
    assert not check_path_duration(None)
    assert not check_time_law(None)
    template = check_time_law(lambda t, length, speed, accel: None)
    assert not template and "Replace None" in template.message
    with pytest.raises(ValueError, match="the duration must be a real number"):
        check_path_duration("8")
    with pytest.raises(ValueError, match="check_time_law needs a function"):
        check_time_law(3.0)


# -- build it: the line-of-sight shortcut ----------------------------------------------------------


def farthest_visible(points, visible):
    """The shortcut, written out here: from each kept vertex, the farthest one it sees."""
    kept = [0]
    while kept[-1] < len(points) - 1:
        i = kept[-1]
        kept.append(max(j for j in range(i + 1, len(points)) if visible(points[i], points[j])))
    return points[kept]


def first_blocked(points, visible):
    """The slip: walk on from each kept vertex while the next vertex is in sight."""
    kept = [0]
    while kept[-1] < len(points) - 1:
        j = kept[-1] + 1
        while j + 1 < len(points) and visible(points[kept[-1]], points[j + 1]):
            j += 1
        kept.append(j)
    return points[kept]


def test_shortcut_cases_are_paths_whose_visibility_is_not_monotone():
    rng = np.random.default_rng(0)
    cases = [_shortcut_case(rng) for _ in range(8)]
    for points, visible in cases:
        assert all(visible(points[i], points[i + 1]) for i in range(len(points) - 1))
    # In some, a vertex out of sight is followed by one in sight again: the greedy slip shows.
    assert any(not np.array_equal(farthest_visible(*c), first_blocked(*c)) for c in cases)
    # And most keep more than the two ends.
    assert sum(len(farthest_visible(*c)) > 2 for c in cases) >= 3


def test_shortcut_accepts_the_farthest_visible_vertex():
    assert check_shortcut(farthest_visible)
    assert check_shortcut(farthest_visible, trials=12, seed=5)
    assert check_shortcut(lambda p, v: [list(q) for q in farthest_visible(p, v)])


@pytest.mark.parametrize(
    ("fn", "keyword"),
    [
        (first_blocked, "stops at the first vertex it cannot see"),
        (lambda p, v: p, "nothing was shortened"),
        (lambda p, v: p[[0, -1]], "crosses an obstacle"),
        (lambda p, v: farthest_visible(p, v)[1:], "start where the path starts"),
        (lambda p, v: farthest_visible(p, v)[:-1], "end at the target"),
        (lambda p, v: farthest_visible(p, v)[::-1], "start where the path starts"),
        (lambda p, v: farthest_visible(p, v) + 0.01, "start where the path starts"),
        (lambda p, v: np.arange(3), "returned a ndarray"),
        (lambda p, v: "path", "returned a str"),
        (lambda p, v: p[:, :2], "returned a ndarray"),
        (lambda p, v: guidance.shortcut(p, v), "quadlab's own shortcut"),
        (lambda p, v: v[0], "your function raised TypeError"),
    ],
    ids=["first-blocked", "unchanged", "ends-only", "no-start", "no-end", "reversed", "moved",
         "indices", "str", "2d", "package", "raises"],
)
def test_shortcut_rejects_plausible_slips(fn, keyword):
    assert_hint(check_shortcut(fn), keyword)


def test_shortcut_placeholders():
    assert not check_shortcut(None)
    assert "Replace None" in check_shortcut(lambda points, visible: None).message
    with pytest.raises(ValueError, match="check_shortcut needs a function"):
        check_shortcut([1, 2])


def test_the_planner_uses_the_shortcut_piece():
    # plan_path shortens its grid path with guidance.shortcut: each kept vertex sees the next.
    from quadlab import scenarios

    sc = scenarios.get("cup")
    path = guidance.plan_path(sc.start[:3], sc.target[:3], sc.obstacles)
    keep = guidance.keep_out(sc.obstacles)
    from quadlab.obstacles import min_clearance
    for a, b in zip(path.points[:-1], path.points[1:], strict=True):
        pts = a + np.linspace(0, 1, 50)[:, None] * (b - a)
        assert min_clearance(pts, keep).min() > 0
    raw = np.concatenate([sc.start[None, :3], path.grid_points, sc.target[None, :3]])
    assert len(path.points) < len(raw)
