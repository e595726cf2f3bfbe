"""Tests of quadlab.exercises.simulation: right answers pass, wrong ones get a hint without the
answer, and each right answer is re-derived from the code it is about."""

from __future__ import annotations

import re

import numpy as np
import pytest

from quadlab import MPCConfig, QuadParams, exercises
from quadlab.dynamics import hover_state, hover_thrust, make_dynamics
from quadlab.exercises import (
    Feedback,
    check_plant_steps_per_solve,
    check_shift_index,
    check_solves_per_flight,
    check_substep_error_ratio,
)
from quadlab.integrators import make_rk4
from quadlab.nmpc import NMPC
from quadlab.scenarios import Scenario
from quadlab.simulate import closed_loop

CHECKS = (
    check_plant_steps_per_solve,
    check_shift_index,
    check_solves_per_flight,
    check_substep_error_ratio,
)


def renderings(value: float) -> set[str]:
    """The ways a message might write a number."""
    out = {repr(value), str(value), f"{value:g}", f"{value:e}", f"{value:.0f}"}
    return out | {f"{value:.{k}f}" for k in range(1, 4)}


def assert_hint_hides(feedback: Feedback, *values: float) -> None:
    assert not feedback.ok and not bool(feedback)
    assert feedback.message.startswith("Not yet. Hint:")
    text = feedback.message + feedback._repr_html_()
    for value in values:
        for s in renderings(value):
            assert not re.search(rf"(?<![\d.]){re.escape(s)}(?![\d])", text), (
                f"{s!r} leaks in {feedback.message!r}"
            )


def assert_right(feedback: Feedback) -> None:
    assert isinstance(feedback, Feedback) and feedback.ok and feedback.message == "Right."


def test_checks_are_re_exported():
    for check in CHECKS:
        assert check.__name__ in exercises.__all__
        assert getattr(exercises, check.__name__) is check


@pytest.mark.parametrize("check", CHECKS)
def test_placeholder_asks_to_fill_in(check):
    fb = check(None)
    assert not fb.ok and "None" in fb.message


@pytest.mark.parametrize("check", CHECKS)
@pytest.mark.parametrize("answer", ["10", True, float("nan"), [1, 2], object()])
def test_answers_of_the_wrong_kind_raise(check, answer):
    with pytest.raises(ValueError):
        check(answer)


# ---------------------------------------------------------------------------------------------
# The loop's counts, re-derived from a real closed loop
# ---------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def short_flight():
    """One second of an obstacle-free hop, with the loop's bookkeeping."""
    scenario = Scenario("hop", (), hover_state(0, 0, 1), hover_state(0.5, 0, 1), 1.0)
    return closed_loop(NMPC(QuadParams(), MPCConfig()), scenario)


def test_solves_per_flight_matches_the_loop(short_flight):
    n_solves = len(short_flight.solve_t)
    assert_right(check_solves_per_flight(n_solves, t_end=1.0))
    assert_hint_hides(check_solves_per_flight(n_solves + 1, t_end=1.0), n_solves)


def test_plant_steps_per_solve_matches_the_loop(short_flight):
    steps = np.diff(np.searchsorted(short_flight.t, short_flight.solve_t))
    assert np.all(steps == steps[0])
    assert_right(check_plant_steps_per_solve(int(steps[0])))


@pytest.mark.parametrize(
    ("answer", "keyword"),
    [(101, "fence-post"), (99, "t = 0"), (1000, "plant steps"), (20, "horizon"), (7, "dt")],
)
def test_solves_per_flight_wrong_answers(answer, keyword):
    fb = check_solves_per_flight(answer)
    assert_hint_hides(fb, 100)
    assert keyword in fb.message


def test_solves_per_flight_follows_t_end_and_config():
    assert_right(check_solves_per_flight(50, t_end=5.0))
    assert_right(check_solves_per_flight(25, t_end=5.0, config=MPCConfig(dt=0.2)))
    with pytest.raises(ValueError, match="t_end"):
        check_solves_per_flight(10, t_end=1.05)
    with pytest.raises(ValueError, match="t_end"):
        check_solves_per_flight(10, t_end=-1.0)


@pytest.mark.parametrize(
    ("answer", "keyword"),
    [(0.1, "upside down"), (100, "one second"), (20, "horizon"), (11, "intervals"), (3, "dt"),
     (0, "positive")],
)
def test_plant_steps_wrong_answers(answer, keyword):
    fb = check_plant_steps_per_solve(answer)
    assert_hint_hides(fb, 10)
    assert keyword in fb.message


def test_plant_steps_follows_the_config():
    assert_right(check_plant_steps_per_solve(5, MPCConfig(dt_plant=0.02)))
    assert not check_plant_steps_per_solve(10, MPCConfig(dt_plant=0.02)).ok
    with pytest.raises(ValueError, match="MPCConfig"):
        check_plant_steps_per_solve(10, config="default")


# ---------------------------------------------------------------------------------------------
# Warm start: the shifted guess starts with row 1 of the previous plan
# ---------------------------------------------------------------------------------------------


def test_shift_index_matches_the_shifted_warm_start():
    controller = NMPC(QuadParams(), MPCConfig(N=8))
    sol = controller.solve(hover_state(0, 0, 1), hover_state(1, 0, 1.5))
    warm = controller.next_warm_start(sol)
    U_guess, _ = controller.nlp.layout.unpack(warm.W)
    rows = [k for k in range(controller.N) if np.allclose(U_guess[0], sol.U[k])]
    assert rows and not np.allclose(sol.U[0], sol.U[1])
    assert_right(check_shift_index(rows[0]))


@pytest.mark.parametrize(
    ("answer", "keyword"), [(0, "previous"), (10, "dt_plant"), (19, "last rows"), (3, "nodes"),
                            (1.5, "whole"), (-1, "whole")],
)
def test_shift_index_wrong_answers(answer, keyword):
    fb = check_shift_index(answer)
    assert not fb.ok and keyword in fb.message


# ---------------------------------------------------------------------------------------------
# RK4 substeps: the ratio is about 10**4, measured on a manoeuvre
# ---------------------------------------------------------------------------------------------


def test_substep_error_ratio_matches_a_measurement():
    f = make_dynamics(QuadParams())
    one, ten, ref = (make_rk4(f, 0.1, n) for n in (1, 10, 1000))
    s = hover_state(0, 0, 1)
    s[3:6] = (0.3, -0.2, 0.1)
    s[9:12] = (2.0, -1.5, 0.5)
    a = hover_thrust() + np.array([0.8, -0.3, 0.5, -0.6])
    exact = np.asarray(ref(s, a)).ravel()
    e1 = np.linalg.norm(np.asarray(one(s, a)).ravel() - exact)
    e10 = np.linalg.norm(np.asarray(ten(s, a)).ravel() - exact)
    measured = e1 / e10
    assert 10**3.5 < measured < 10**4.5
    assert_right(check_substep_error_ratio(measured))
    assert_right(check_substep_error_ratio(1e4))


@pytest.mark.parametrize(
    ("answer", "keyword"),
    [(10, "first-order"), (1e5, "add up"), (1e-4, "Upside down"), (100, "h**p"), (0, "positive"),
     (-1e4, "positive")],
)
def test_substep_error_ratio_wrong_answers(answer, keyword):
    fb = check_substep_error_ratio(answer)
    assert_hint_hides(fb, 1e4, 10000)
    assert keyword in fb.message
