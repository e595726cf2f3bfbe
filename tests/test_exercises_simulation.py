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
    check_closed_loop_sample,
    check_plant_steps_per_solve,
    check_shift_index,
    check_solves_per_flight,
    check_substep_error_ratio,
    check_warm_start_shift,
)
from quadlab.exercises import simulation as sim
from quadlab.exercises._feedback import RTOL, is_right
from quadlab.integrators import make_rk4
from quadlab.nmpc import NMPC
from quadlab.scenarios import Scenario
from quadlab.simulate import Plant, closed_loop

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
    [
        (0.1, "upside down"),
        (100, "one second"),
        (20, "horizon"),
        (11, "intervals"),
        (3, "dt"),
        (0, "positive"),
    ],
)
def test_plant_steps_wrong_answers(answer, keyword):
    fb = check_plant_steps_per_solve(answer)
    assert_hint_hides(fb, 10)
    assert keyword in fb.message


def test_plant_steps_follow_the_plant_and_the_config():
    # Re-derived from a real loop on a coarser plant: 0.1 s samples of 0.02 s steps.
    coarse = Plant(dt_plant=0.02)
    scenario = Scenario("hop", (), hover_state(0, 0, 1), hover_state(0.5, 0, 1), 0.5)
    flight = closed_loop(NMPC(QuadParams(), MPCConfig(N=5)), scenario, coarse)
    steps = np.unique(np.diff(np.searchsorted(flight.t, flight.solve_t)))
    assert len(steps) == 1
    assert_right(check_plant_steps_per_solve(int(steps[0]), plant=coarse))
    assert not check_plant_steps_per_solve(int(steps[0])).ok
    assert_right(check_plant_steps_per_solve(2 * int(steps[0]), MPCConfig(dt=0.2), coarse))
    with pytest.raises(ValueError, match="MPCConfig"):
        check_plant_steps_per_solve(10, config="default")
    with pytest.raises(ValueError, match="Plant"):
        check_plant_steps_per_solve(10, plant=0.01)
    with pytest.raises(ValueError, match="whole multiple"):
        check_plant_steps_per_solve(3, plant=Plant(dt_plant=0.03))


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
    ("answer", "keyword"),
    [
        (0, "previous"),
        (10, "dt_plant"),
        (19, "last rows"),
        (3, "nodes"),
        (1.5, "whole"),
        (-1, "whole"),
    ],
)
def test_shift_index_wrong_answers(answer, keyword):
    fb = check_shift_index(answer)
    assert_hint_hides(fb, 1)
    assert keyword in fb.message


# ---------------------------------------------------------------------------------------------
# RK4 substeps: the order predicts 10**4; a measurement scatters round it
# ---------------------------------------------------------------------------------------------


def measured_substep_ratio(dt: float) -> float:
    """(error of one RK4 step of dt) / (error of ten of dt/10), on a manoeuvre."""
    f = make_dynamics(QuadParams())
    one, ten, ref = (make_rk4(f, dt, n) for n in (1, 10, 1000))
    s = hover_state(0, 0, 1)
    s[3:6] = (0.3, -0.2, 0.1)
    s[9:12] = (2.0, -1.5, 0.5)
    a = hover_thrust() + np.array([0.8, -0.3, 0.5, -0.6])
    exact = np.asarray(ref(s, a)).ravel()
    e1 = np.linalg.norm(np.asarray(one(s, a)).ravel() - exact)
    e10 = np.linalg.norm(np.asarray(ten(s, a)).ravel() - exact)
    return float(e1 / e10)


def test_measured_substep_ratio_tends_to_ten_to_the_order():
    # The local error of one step is C h**5: one step of dt against ten of dt/10 gives
    # 10**5 / 10 = 10**4 as dt -> 0, the one right answer of the check.
    ratios = [measured_substep_ratio(dt) for dt in (0.1, 0.05, 0.025, 0.0125)]
    gaps = np.abs(np.log10(ratios) - 4)
    assert np.all(np.diff(gaps) < 0) and gaps[-1] < 0.01
    assert_right(check_substep_error_ratio(10 ** round(np.log10(ratios[-1]))))


def test_a_ratio_measured_at_the_notebooks_step_is_not_the_answer_and_is_named():
    measured = measured_substep_ratio(0.1)
    assert 1e4 / 2 < measured < 1e4 * 2 and not is_right(measured, 1e4)
    fb = check_substep_error_ratio(measured)
    assert_hint_hides(fb, 1e4, 10000)
    assert "measured" in fb.message


@pytest.mark.parametrize("answer", [1e4, 10_000, np.float64(1e4), 1e4 * (1 + 0.99 * RTOL),
                                    1e4 * (1 - 0.99 * RTOL)])
def test_substep_error_ratio_right_answers_pass(answer):
    assert_right(check_substep_error_ratio(answer))


@pytest.mark.parametrize("answer", [1e4 * (1 + 1.2 * RTOL), 1e4 * (1 - 1.2 * RTOL), 9900,
                                    10_100, 5000, 20_000, 1.5e4, 6e3])
def test_substep_error_ratio_neighbours_fail(answer):
    # One tolerance, RTOL: a factor-2 window would let 5000 and 20000 pass.
    fb = check_substep_error_ratio(answer)
    assert_hint_hides(fb, 1e4, 10000)
    assert "measured" in fb.message


@pytest.mark.parametrize(
    ("answer", "keyword"),
    [
        # The gains of other orders over ten substeps, 10**p.
        (10, "first-order"),
        (100, "second-order"),
        (1000, "third-order"),
        (1e5, "add up"),
        # Confusions of the order with the gain, and of ten substeps with halving, 2**p.
        (4, "order itself"),
        (40, "multiplies"),
        (16, "halved"),
        (2, "halving"),
        (8, "halving"),
        (32, "halving"),
        # Neither: the generic hint.
        (3e3, "no order's gain"),
        (4e4, "no order's gain"),
        (1e-4, "Upside down"),
        (0, "positive"),
        (-1e4, "positive"),
    ],
)
def test_substep_error_ratio_wrong_answers(answer, keyword):
    fb = check_substep_error_ratio(answer)
    assert_hint_hides(fb, 1e4, 10000)
    assert keyword in fb.message


@pytest.mark.parametrize("answer", [10, 100, 1000, 1e5, 4, 40, 16, 2, 3e3, 4e4, 1.5e4, 1e-4])
def test_substep_ratio_hints_name_the_slip_not_the_formula_or_the_direction(answer):
    text = check_substep_error_ratio(answer).message.lower()
    for giveaway in ("**", "h^", "too ", "larger", "smaller", "bigger", "more than",
                     "less than", "faster"):
        assert giveaway not in text, (answer, text)


# ---------------------------------------------------------------------------------------------
# Build it: the warm-start shift
# ---------------------------------------------------------------------------------------------


def my_shift(U, X):
    """Advance the plan one sample: row k becomes row k + 1, the last row stays."""
    U_next, X_next = U.copy(), X.copy()
    U_next[:-1], X_next[:-1] = U[1:], X[1:]
    return U_next, X_next


def test_warm_start_shift_accepts_the_receding_horizon_shift():
    fb = exercises.check_warm_start_shift(my_shift)
    assert fb.ok and fb.message == "Right."


def wrong_way(U, X):
    return np.vstack([U[:1], U[:-1]]), np.vstack([X[:1], X[:-1]])


def drop_last(U, X):
    return np.vstack([U[:-1], U[-2:-1]]), np.vstack([X[:-1], X[-2:-1]])


def zero_padded(U, X):
    return np.vstack([U[1:], 0 * U[:1]]), np.vstack([X[1:], 0 * X[:1]])


def rolled(U, X):
    return np.roll(U, -1, axis=0), np.roll(X, -1, axis=0)


def hover_padded(U, X):
    # U padded with the hover thrust, X with its last node: the pad of U is the slip.
    return np.vstack([U[1:], np.full((1, 4), hover_thrust())]), np.vstack([X[1:], X[-1:]])


def second_last_padded(U, X):
    return np.vstack([U[1:], U[-2:-1]]), np.vstack([X[1:], X[-2:-1]])


def hover_state_padded(U, X):
    return np.vstack([U[1:], U[-1:]]), np.vstack([X[1:], hover_state(*X[-1, :3])])


@pytest.mark.parametrize(
    ("fn", "keyword"),
    [
        (wrong_way, "wrong way"),
        (drop_last, "dropped the last row"),
        (zero_padded, "zeros"),
        (rolled, "np.roll"),
        (hover_padded, "U: the rest is shifted right, but you pad the end with one thrust"),
        (second_last_padded, "X[-2]"),
        (hover_state_padded, "X: the rest is shifted right, but you pad the end with a hover "
                             "state"),
        (lambda U, X: (U[1:], X[1:]), "one row short"),
        (lambda U, X: (my_shift(U, X)[0], X), "X: nothing shifted"),
        (lambda U, X: my_shift(U, X)[::-1], "U_next first"),
        (lambda U, X: my_shift(U, X)[0], "returned a ndarray"),
        (lambda U, X: {"U": U, "X": X}, "returned a dict"),
        (lambda U, X: (U, X, U), "returned a tuple of length 3"),
        (lambda U, X: ([*U.tolist(), ["a", 1, 2, 3]], X), "numbers"),
    ],
)
def test_warm_start_shift_rejects_plausible_slips_with_a_hint(fn, keyword):
    fb = exercises.check_warm_start_shift(fn)
    assert not fb.ok and fb.message.startswith("Not yet. Hint:")
    assert keyword in fb.message


@pytest.mark.parametrize("fn", [hover_padded, second_last_padded, zero_padded, rolled])
def test_a_shift_with_the_right_length_but_a_wrong_pad_hears_of_the_pad_not_the_length(fn):
    text = exercises.check_warm_start_shift(fn).message
    assert "pad" in text or "np.roll" in text
    for about_length in ("short", "length", "shape"):
        assert about_length not in text


def uses_shift_rows(U, X):
    from quadlab.ocp import shift_rows

    return shift_rows(U), shift_rows(X)


def uses_the_layouts_shift(U, X):
    from quadlab.ocp import DecisionLayout

    layout = DecisionLayout.build(len(U))
    U_next, X_next = layout.unpack(layout.shift(layout.pack(U, X)))
    return U_next, X_next


@pytest.mark.parametrize(("fn", "piece"), [(uses_shift_rows, "shift_rows"),
                                           (uses_the_layouts_shift, "DecisionLayout.shift")])
def test_the_packages_shift_is_unavailable_while_the_learners_shift_runs(fn, piece):
    fb = exercises.check_warm_start_shift(fn)
    assert not fb.ok and f"calls quadlab's own {piece}" in fb.message
    # ... and only while it runs: afterwards the package's shifts work again.
    from quadlab.ocp import DecisionLayout, shift_rows

    U, X = np.ones((3, 4)), np.arange(48.0).reshape(4, 12)
    np.testing.assert_array_equal(shift_rows(X)[-1], X[-1])
    layout = DecisionLayout.build(3)
    assert layout.shift(layout.pack(U, X)).shape == (layout.size,)


def test_an_error_of_the_checks_own_is_raised_not_blamed_on_the_learner(monkeypatch):
    def broken(values):
        raise RuntimeError("the check's own reference broke")

    monkeypatch.setattr(sim, "shift_rows", broken)
    with pytest.raises(RuntimeError, match="check's own"):
        check_warm_start_shift(my_shift)


def test_warm_start_shift_placeholders_and_broken_functions():
    assert "Replace None" in exercises.check_warm_start_shift(None).message
    assert "Replace None" in exercises.check_warm_start_shift(lambda U, X: None).message
    assert "TypeError" in exercises.check_warm_start_shift(lambda U: U).message
    with pytest.raises(ValueError, match="fn"):
        exercises.check_warm_start_shift([1, 2])


# ---------------------------------------------------------------------------------------------
# Build it: one closed-loop sample
# ---------------------------------------------------------------------------------------------


def my_sample(controller, s, target, warm):
    plan = controller.solve(s, target, warm_start=warm)
    return plan.U[0], plan, controller.next_warm_start(plan)


def test_closed_loop_sample_accepts_the_controllers_step():
    fb = exercises.check_closed_loop_sample(my_sample)
    assert fb.ok and fb.message == "Right."


def test_the_right_sample_is_what_the_controller_steps():
    # Independent of the check: the learner's samples, chained, fly what NMPC.step flies.
    controller = NMPC(QuadParams(), MPCConfig(N=6))
    s, target, warm = hover_state(z=1.0), hover_state(0.5, -0.2, 1.2), None
    controller.reset()
    for _ in range(3):
        a, plan, warm = my_sample(controller, s, target, warm)
        stepped = controller.step(s, target)
        np.testing.assert_allclose(a, stepped.U[0], atol=1e-9)
        np.testing.assert_allclose(warm.W, controller.warm_start.W, atol=1e-9)
        s = plan.X[1]


def applies_row(row):
    def sample(controller, s, target, warm):
        _, plan, warm_next = my_sample(controller, s, target, warm)
        return plan.U[row], plan, warm_next

    return sample


def reuses_the_warm_start(controller, s, target, warm):
    a, plan, _ = my_sample(controller, s, target, warm)
    return a, plan, warm


def cold_solve(controller, s, target, warm):
    plan = controller.solve(s, target)
    return plan.U[0], plan, controller.next_warm_start(plan)


def warm_start_as_the_third_argument(controller, s, target, warm):
    # The old signature solve(s0, s_ref, warm_start): the third argument is now d.
    plan = controller.solve(s, target, warm)
    return plan.U[0], plan, controller.next_warm_start(plan)


def swapped_arguments(controller, s, target, warm):
    plan = controller.solve(target, s, warm_start=warm)
    return plan.U[0], plan, controller.next_warm_start(plan)


def hovers_when_the_solve_fails(controller, s, target, warm):
    a, plan, warm_next = my_sample(controller, s, target, warm)
    return (a if plan.success else np.full(4, hover_thrust())), plan, warm_next


def no_warm_start_after_a_failure(controller, s, target, warm):
    a, plan, warm_next = my_sample(controller, s, target, warm)
    return a, plan, warm_next if plan.success else None


def solves_twice(controller, s, target, warm):
    controller.solve(s, target, warm_start=warm)
    return my_sample(controller, s, target, warm)


def steps_the_controller(controller, s, target, warm):
    plan = controller.step(s, target)
    return plan.U[0], plan, controller.next_warm_start(plan)


def own_warm_start(controller, s, target, warm):
    plan = controller.solve(s, target, warm_start=controller.warm_start)
    return plan.U[0], plan, controller.next_warm_start(plan)


def odd_control(controller, s, target, warm):
    _, plan, warm_next = my_sample(controller, s, target, warm)
    return ["up", [1, 2]], plan, warm_next


def ragged_state(controller, s, target, warm):
    plan = controller.solve([s[:3], s[3:]], target, warm_start=warm)
    return plan.U[0], plan, controller.next_warm_start(plan)


def flies_the_whole_plan(controller, s, target, warm):
    _, plan, warm_next = my_sample(controller, s, target, warm)
    return plan.U, plan, warm_next


@pytest.mark.parametrize(
    ("fn", "keyword"),
    [
        (applies_row(-1), "last control"),
        (applies_row(1), "U[1]"),
        (reuses_the_warm_start, "warm start you were given"),
        (cold_solve, "hand solve the warm start"),
        (warm_start_as_the_third_argument, "hand solve the warm start"),
        (swapped_arguments, "measured state first"),
        (hovers_when_the_solve_fails, "flies a failed plan too"),
        (no_warm_start_after_a_failure, "next_warm_start(plan)"),
        (solves_twice, "solve once"),
        (flies_the_whole_plan, "not the whole plan"),
        (lambda c, s, t, w: my_sample(c, s, t, w)[::2], "returned a tuple of length 2"),
        (steps_the_controller, "calls quadlab's own NMPC.step"),
        (own_warm_start, "controller's own warm_start"),
        (odd_control, "numbers"),
        (ragged_state, "measured state s"),
    ],
)
def test_closed_loop_sample_rejects_plausible_slips_with_a_hint(fn, keyword):
    fb = exercises.check_closed_loop_sample(fn)
    assert not fb.ok and fb.message.startswith("Not yet. Hint:")
    assert keyword in fb.message


def test_closed_loop_sample_also_runs_a_real_nmpc():
    from quadlab.nmpc import WarmStart

    def unshifted_guess_on_a_real_nmpc(controller, s, target, warm):
        a, plan, warm_next = my_sample(controller, s, target, warm)
        if isinstance(controller, NMPC):  # the seed's 'previous' guess, not the controller's
            warm_next = WarmStart(plan.W)
        return a, plan, warm_next

    fb = exercises.check_closed_loop_sample(unshifted_guess_on_a_real_nmpc)
    assert not fb.ok and "next warm start differs" in fb.message


def test_closed_loop_sample_placeholders_and_broken_functions():
    check = exercises.check_closed_loop_sample
    assert "Replace None" in check(None).message
    assert "Replace None" in check(lambda c, s, t, w: None).message
    assert "AttributeError" in check(lambda c, s, t, w: c.plan()).message
    # The old signature, with the plan flown at the last sample: one argument too many.
    assert "TypeError" in check(lambda c, s, t, p, w: my_sample(c, s, t, w)).message
    with pytest.raises(ValueError, match="fn"):
        check("plan.U[0]")


def test_the_packages_samples_are_unavailable_with_a_real_nmpc_too():
    def steps_a_real_nmpc(controller, s, target, warm):
        if isinstance(controller, NMPC):
            plan = controller.step(s, target)
            return plan.U[0], plan, controller.next_warm_start(plan)
        return my_sample(controller, s, target, warm)

    step = NMPC.step
    fb = check_closed_loop_sample(steps_a_real_nmpc)
    assert not fb.ok and "calls quadlab's own NMPC.step" in fb.message
    assert NMPC.step is step  # restored once the learner's function has run


def test_the_loop_itself_is_unavailable_to_the_learners_sample():
    def flies_the_loop(controller, s, target, warm):
        closed_loop(controller, Scenario("hop", (), s, target, 0.1))

    fb = check_closed_loop_sample(flies_the_loop)
    assert not fb.ok and "calls quadlab's own closed_loop" in fb.message


def test_an_error_of_the_checks_own_real_solve_is_raised_not_blamed_on_the_learner(monkeypatch):
    class Broken:
        params, config, dt = QuadParams(), MPCConfig(N=5), 0.1

        def solve(self, *args, **kwargs):
            raise RuntimeError("the check's own solve broke")

    monkeypatch.setattr(sim, "_tiny_nmpc", Broken)
    with pytest.raises(RuntimeError, match="check's own"):
        check_closed_loop_sample(my_sample)
