"""Tests of quadlab.exercises.model: right answers pass; wrong ones get a hint, not the answer."""

from __future__ import annotations

import numpy as np
import pytest

from quadlab import exercises
from quadlab.dynamics import force_moments, hover_thrust
from quadlab.exercises import (
    FORCE_MOMENT_THRUSTS,
    Feedback,
    check_force_moments,
    check_hover_thrust,
    check_rk4_order,
)
from quadlab.params import QuadParams

PARAMS = QuadParams()
HOVER = hover_thrust(PARAMS)
MOMENTS = tuple(float(v) for v in force_moments(np.array(FORCE_MOMENT_THRUSTS), PARAMS))


def renderings(value: float) -> set[str]:
    """The ways a student or a careless message might write a number."""
    out = {repr(value), str(value), f"{value:g}", f"{value:e}"}
    out |= {f"{value:.{k}f}" for k in range(1, 6)} | {f"{value:.{k}g}" for k in range(2, 6)}
    return {s for s in out if s.strip("0.-") not in ("", "1")}  # "0.0" or "1" would be noise


def assert_hides(feedback: Feedback, *values: float) -> None:
    text = feedback.message + feedback._repr_html_()
    for value in values:
        for s in renderings(value):
            assert s not in text, f"{s!r} leaks in {feedback.message!r}"


def test_checks_are_re_exported():
    for name in ("check_hover_thrust", "check_force_moments", "check_rk4_order"):
        assert name in exercises.__all__ and getattr(exercises, name) is not None


# ---------------------------------------------------------------------------------------------
# Hover thrust
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("answer", [HOVER, round(HOVER, 3), round(HOVER, 2), np.float32(HOVER)])
def test_hover_thrust_right_answers_pass(answer):
    fb = check_hover_thrust(answer)
    assert isinstance(fb, Feedback) and fb.ok and bool(fb)
    assert fb.message == "Right."


@pytest.mark.parametrize(
    ("answer", "keyword"),
    [
        (4 * HOVER, "four rotors"),
        (2 * HOVER, "rotors"),
        (PARAMS.m / 4, "force"),
        (-HOVER, "positive"),
        (round(HOVER, 1), "significant"),
        (9.81, "weight"),
        (0, "weight"),
    ],
)
def test_hover_thrust_wrong_answers_get_a_hint_without_the_answer(answer, keyword):
    fb = check_hover_thrust(answer)
    assert not fb.ok and not bool(fb)
    assert fb.message.startswith("Not yet. Hint:")
    assert keyword in fb.message
    assert_hides(fb, HOVER)


def test_hover_thrust_follows_the_given_parameters():
    heavy = QuadParams(m=1.0)
    assert check_hover_thrust(2 * HOVER, heavy).ok
    assert not check_hover_thrust(HOVER, heavy).ok


def test_placeholder_asks_to_fill_in():
    for fb in (check_hover_thrust(None), check_force_moments(None), check_rk4_order(None)):
        assert not fb.ok and "None" in fb.message


@pytest.mark.parametrize("answer", ["1.23", b"1", True, [1.2, 1.3], float("nan"), {}])
def test_hover_thrust_rejects_answers_of_the_wrong_kind(answer):
    with pytest.raises(ValueError, match="hover thrust"):
        check_hover_thrust(answer)


# ---------------------------------------------------------------------------------------------
# Force-moment map
# ---------------------------------------------------------------------------------------------


def test_force_moments_right_answers_pass():
    assert check_force_moments(MOMENTS).ok
    assert check_force_moments(np.array(MOMENTS)).ok
    assert check_force_moments([round(v, 4) for v in MOMENTS]).ok


def test_the_exercise_is_not_degenerate():
    # Every entry non-zero and distinct, so a sign slip or a swap is always caught.
    assert all(abs(v) > 1e-4 for v in MOMENTS)
    assert len({abs(v) for v in MOMENTS}) == 4


def test_force_moments_with_other_thrusts_and_parameters():
    a = (2.0, 0.5, 1.0, 3.0)
    p = QuadParams(arm=0.2, c_yaw=0.02)
    right = [float(v) for v in force_moments(np.array(a), p)]
    assert check_force_moments(right, thrusts=a, params=p).ok
    assert not check_force_moments(MOMENTS, thrusts=a, params=p).ok


def _with(index: int, value: float) -> list[float]:
    answer = list(MOMENTS)
    answer[index] = value
    return answer


f1, roll, pitch, yaw = MOMENTS
L, C = PARAMS.arm, PARAMS.c_yaw


@pytest.mark.parametrize(
    ("answer", "keyword"),
    [
        (_with(0, f1 / 4), "sum"),
        (_with(1, -roll), "Roll has the wrong sign"),
        (_with(2, -pitch), "Pitch has the wrong sign"),
        (_with(1, roll / L), "lever arm"),
        (_with(2, pitch / L), "lever arm"),
        ([f1, pitch, roll, yaw], "swapped"),
        (_with(3, -yaw), "seed README"),
        (_with(3, yaw * 0.008 / C), "Kd"),
        (_with(3, yaw / C), "c_yaw"),
        (_with(3, 0.0), "term by term"),
        ([0.0, 0.0, 0.0, 0.0], "sum"),
    ],
)
def test_force_moments_wrong_answers_get_a_hint_without_the_answer(answer, keyword):
    fb = check_force_moments(answer)
    assert not fb.ok and fb.message.startswith("Not yet. Hint:")
    assert keyword in fb.message
    assert_hides(fb, *MOMENTS)


def test_force_moments_hints_each_wrong_entry_only():
    fb = check_force_moments([f1, -roll, pitch, -yaw])
    assert "Roll" in fb.message and "Yaw" in fb.message
    assert "Pitch" not in fb.message and "total thrust" not in fb.message


@pytest.mark.parametrize("answer", ["7.5, 0.6, 0.4, 0.0", 7.5, [1.0, 2.0, 3.0], [1, 2, 3, "x"]])
def test_force_moments_rejects_answers_of_the_wrong_kind(answer):
    with pytest.raises(ValueError, match=r"answer|entry"):
        check_force_moments(answer)


def test_force_moments_rejects_bad_thrusts():
    with pytest.raises(ValueError, match="thrusts"):
        check_force_moments(MOMENTS, thrusts=(1.0, 2.0))


# ---------------------------------------------------------------------------------------------
# Order of RK4
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("answer", [4, 4.0, np.int64(4)])
def test_rk4_order_right_answers_pass(answer):
    assert check_rk4_order(answer).ok


@pytest.mark.parametrize(
    ("answer", "keyword"),
    [
        (1, "Euler"),
        (2, "midpoint"),
        (3, "Taylor"),
        (5, "single step"),
        (6, "Taylor"),
        (0, "positive"),
        (-4, "positive"),
        (3.9, "whole number"),
    ],
)
def test_rk4_order_wrong_answers_get_a_hint_without_the_answer(answer, keyword):
    fb = check_rk4_order(answer)
    assert not fb.ok and fb.message.startswith("Not yet. Hint:")
    assert keyword in fb.message
    text = fb.message.lower()
    assert "4" not in text and "four" not in text and "fourth" not in text


@pytest.mark.parametrize("answer", ["4", True, [4], float("inf")])
def test_rk4_order_rejects_answers_of_the_wrong_kind(answer):
    with pytest.raises(ValueError, match="order"):
        check_rk4_order(answer)
