"""Tests of quadlab.exercises.robustness: right answers pass; wrong ones get a hint, not the answer.

The answer keys are re-derived here independently: the mismatch thrust and the wind tilt from
force balances, the infeasible states by solving the seed-style NLP from each, and the penalty
threshold from the multipliers of a hard solve.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from quadlab import exercises
from quadlab.dynamics import hover_state, hover_thrust
from quadlab.exercises import (
    BOUND_STATES,
    MISMATCH_MASS,
    PENALTY_PILLAR,
    PENALTY_START,
    PENALTY_TARGET,
    WIND_FORCE,
    Feedback,
    check_exact_penalty,
    check_infeasible_states,
    check_mismatch_thrust,
    check_wind_tilt,
)
from quadlab.exercises import robustness as rob
from quadlab.exercises._feedback import RTOL
from quadlab.nmpc import NMPC
from quadlab.params import MPCConfig, QuadParams

PARAMS = QuadParams()
THRUST = hover_thrust(PARAMS.scaled(mass=MISMATCH_MASS))
TILT = math.atan2(WIND_FORCE, PARAMS.m * PARAMS.g)


def renderings(value: float) -> set[str]:
    out = {repr(value), str(value), f"{value:g}"}
    out |= {f"{value:.{k}f}" for k in range(2, 6)} | {f"{value:.{k}g}" for k in range(3, 6)}
    return {s for s in out if s.strip("0.-") not in ("", "1")}


def assert_hides(feedback: Feedback, *values: float) -> None:
    text = feedback.message + feedback._repr_html_()
    for value in values:
        for s in renderings(value):
            assert s not in text, f"{s!r} leaks in {feedback.message!r}"


SEED_NLP = MPCConfig(soft_states=False, bound_s0=True)  # notebook 08's seed formulation


@pytest.fixture(scope="module")
def seed_nmpc() -> NMPC:
    return NMPC(config=SEED_NLP)


@pytest.fixture(scope="module")
def infeasible_labels(seed_nmpc) -> set[str]:
    """The states from which the NLP with bounds on s_0 finds no solution, by solving."""
    target = hover_state(1.0, 0.0, 2.0)
    return {k for k, s in BOUND_STATES.items() if not seed_nmpc.solve(s, target).success}


@pytest.fixture(scope="module")
def penalty_threshold() -> float:
    hard = NMPC(obstacles=(PENALTY_PILLAR,))
    sol = hard.solve(PENALTY_START, PENALTY_TARGET)
    assert sol.success
    return float(np.abs(sol.lam_g[hard.nlp.glayout.obstacles]).max())


def test_checks_are_re_exported():
    for name in rob.__all__:
        assert name in exercises.__all__ and getattr(exercises, name) is getattr(rob, name)


@pytest.mark.parametrize(
    "check", [check_mismatch_thrust, check_wind_tilt, check_infeasible_states, check_exact_penalty]
)
def test_none_asks_for_an_answer(check):
    fb = check(None)
    assert not fb and "Replace None" in fb.message


# -- mismatch thrust ------------------------------------------------------------------------


@pytest.mark.parametrize("answer", [THRUST, round(THRUST, 3), np.float32(THRUST)])
def test_mismatch_thrust_right(answer):
    fb = check_mismatch_thrust(answer)
    assert fb.ok and fb.message == "Right."


@pytest.mark.parametrize(
    ("answer", "keyword"),
    [
        (hover_thrust(PARAMS), "heavier"),
        (4 * THRUST, "total"),
        (hover_thrust(PARAMS) / MISMATCH_MASS, "not lighter"),
        (THRUST / PARAMS.g, "force"),
        (0.2 * hover_thrust(PARAMS), "extra"),
        (3.0, "weight"),
    ],
)
def test_mismatch_thrust_wrong_gets_a_hint(answer, keyword):
    fb = check_mismatch_thrust(answer)
    assert not fb.ok and fb.message.startswith("Not yet. Hint:")
    assert keyword in fb.message
    assert_hides(fb, THRUST)


def test_the_flown_mismatch_settles_on_that_thrust():
    # Independent of the check: a heavier plant, held at rest, needs MISMATCH_MASS x hover.
    from quadlab.scenarios import Scenario
    from quadlab.simulate import Plant, closed_loop

    sc = Scenario("hold", (), hover_state(0, 0, 1), hover_state(0, 0, 1), 8.0)
    result = closed_loop(NMPC(), sc, plant=Plant(params=PARAMS.scaled(mass=MISMATCH_MASS)))
    assert check_mismatch_thrust(result.controls[-1].mean()).ok


@pytest.mark.parametrize("bad", ["1.47", True, [1.0, 2.0], math.nan])
def test_mismatch_thrust_of_the_wrong_kind_raises(bad):
    with pytest.raises(ValueError, match="thrust"):
        check_mismatch_thrust(bad)


# -- wind tilt --------------------------------------------------------------------------------


@pytest.mark.parametrize("answer", [TILT, -TILT, round(TILT, 4)])
def test_wind_tilt_right(answer):
    assert check_wind_tilt(answer).ok


@pytest.mark.parametrize(
    ("answer", "keyword"),
    [
        (math.degrees(TILT), "radians"),
        (WIND_FORCE / (PARAMS.m * PARAMS.g), "small-angle"),
        (math.asin(WIND_FORCE / (PARAMS.m * PARAMS.g)), "not m g"),
        (math.pi / 2 - TILT, "horizontal"),
        (0.5, "balance"),
    ],
)
def test_wind_tilt_wrong_gets_a_hint(answer, keyword):
    fb = check_wind_tilt(answer)
    assert not fb.ok and fb.message.startswith("Not yet. Hint:")
    assert keyword in fb.message
    assert_hides(fb, TILT, math.degrees(TILT))


def test_the_flown_wind_tilts_the_vehicle_by_that_angle():
    from quadlab.dynamics import PHI, THETA
    from quadlab.scenarios import Scenario
    from quadlab.simulate import Plant, Wind, closed_loop

    sc = Scenario("hold", (), hover_state(0, 0, 1), hover_state(0, 0, 1), 8.0)
    plant = Plant(wind=Wind(mean=(WIND_FORCE, 0.0, 0.0)))
    final = closed_loop(NMPC(), sc, plant=plant).states[-1]
    assert abs(final[PHI]) < 1e-3
    assert check_wind_tilt(final[THETA]).ok


# -- infeasible states ----------------------------------------------------------------------


def test_answer_key_matches_the_solver(infeasible_labels):
    assert rob._outside_bounds(MPCConfig()) == infeasible_labels
    assert 0 < len(infeasible_labels) < len(BOUND_STATES)


def test_an_s0_inside_the_bounds_can_still_be_infeasible(seed_nmpc):
    # Climbing at 1.9 m/s at 5.9 m: even in free fall (g) the vehicle needs 1.9**2 / (2 g)
    # = 0.18 m to stop, and the ceiling is 0.1 m away. Inside the box, yet no plan exists.
    from quadlab.dynamics import VZ, Z

    s0 = hover_state(0.0, 0.0, 5.9)
    s0[VZ] = 1.9
    lo, hi = np.array(SEED_NLP.state_lower), np.array(SEED_NLP.state_upper)
    assert np.all((lo <= s0) & (s0 <= hi)) and s0[Z] + s0[VZ] ** 2 / (2 * PARAMS.g) > hi[Z]
    assert not seed_nmpc.solve(s0, hover_state(1.0, 0.0, 2.0)).success
    # So the hint for a feasible state chosen must not claim that the box alone decides.
    fb = check_infeasible_states(set(BOUND_STATES))
    assert "always" not in fb.message and "brake" in fb.message


def test_infeasible_states_right_in_any_spelling(infeasible_labels):
    letters = "".join(sorted(infeasible_labels))
    for answer in (
        infeasible_labels,
        sorted(infeasible_labels),
        letters,
        letters.lower(),
        ", ".join(letters),
    ):
        assert check_infeasible_states(answer).ok, answer


@pytest.mark.parametrize(
    ("mistake", "keywords"),
    [
        ("one-feasible-too-many", ["inside every bound"]),
        ("one-missed", ["missed"]),
        ("none", ["missed"]),
        ("all", ["inside every bound"]),
        ("the-complement", ["inside every bound", "missed"]),
        ("swap-one", ["inside every bound", "missed"]),
    ],
)
def test_infeasible_states_wrong_gets_a_hint(infeasible_labels, mistake, keywords):
    feasible = set(BOUND_STATES) - infeasible_labels
    answer = {
        "one-feasible-too-many": infeasible_labels | {min(feasible)},
        "one-missed": infeasible_labels - {min(infeasible_labels)},
        "none": set(),
        "all": set(BOUND_STATES),
        "the-complement": feasible,
        "swap-one": (infeasible_labels - {min(infeasible_labels)}) | {min(feasible)},
    }[mistake]
    fb = check_infeasible_states(answer)
    assert not fb.ok and fb.message.startswith("Not yet. Hint:")
    assert all(k in fb.message for k in keywords)
    # Neither the labels nor how many are right.
    assert not any(f"'{k}'" in fb.message or f" {k} " in fb.message for k in BOUND_STATES)
    assert str(len(infeasible_labels)) not in fb.message


@pytest.mark.parametrize("bad", [3, ["A", 2], "AZ"])
def test_infeasible_states_of_the_wrong_kind_raise(bad):
    with pytest.raises(ValueError, match="label"):
        check_infeasible_states(bad)


# -- exact penalty --------------------------------------------------------------------------


def test_stored_threshold_matches_a_fresh_solve(penalty_threshold):
    assert rob._PENALTY_MULTIPLIER == pytest.approx(penalty_threshold, rel=1e-4)


def test_exact_penalty_right_by_the_one_tolerance(penalty_threshold):
    for factor in (1.0, 1 + 0.9 * RTOL, 1 - 0.9 * RTOL):
        assert check_exact_penalty(factor * penalty_threshold).ok
    assert check_exact_penalty(round(penalty_threshold))  # three digits, as elsewhere
    for factor in (1 + 1.1 * RTOL, 1 - 1.1 * RTOL):
        assert not check_exact_penalty(factor * penalty_threshold).ok


def test_a_penalty_that_still_buys_slack_is_not_right(penalty_threshold):
    # 520 used to pass (a 10 % window); the soft plan at 520 buys slack, so it is no threshold.
    soft_config = MPCConfig(soft_obstacles=True, soft_states=True)
    soft = NMPC(config=soft_config, obstacles=(PENALTY_PILLAR,))
    soft.retune(soft_penalty=520.0)
    assert soft.solve(PENALTY_START, PENALTY_TARGET).max_slack > 0.01
    assert not check_exact_penalty(520.0).ok
    soft.retune(soft_penalty=1.01 * penalty_threshold)
    assert soft.solve(PENALTY_START, PENALTY_TARGET).max_slack < 1e-5


@pytest.mark.parametrize(
    ("factor", "keyword"),
    [(3.0, "not this plan's threshold"), (0.3, "not this plan's threshold"),
     (0.9, "not this plan's threshold"), (1.1, "not this plan's threshold"),
     (-1.0, "positive"), (0.0, "positive")],
)
def test_exact_penalty_wrong_gets_a_hint_with_no_direction(penalty_threshold, factor, keyword):
    fb = check_exact_penalty(factor * penalty_threshold)
    assert not fb.ok and fb.message.startswith("Not yet. Hint:")
    assert keyword in fb.message
    assert_hides(fb, penalty_threshold, round(penalty_threshold))
    for word in ("too high", "too low", "smaller", "larger", "lower", "higher", "below", "above"):
        assert word not in fb.message.lower()


@pytest.fixture(scope="module")
def other_multipliers() -> tuple[float, float]:
    """The largest multiplier of every row of g and of the bounds, of the same hard plan."""
    hard = NMPC(obstacles=(PENALTY_PILLAR,))
    sol = hard.solve(PENALTY_START, PENALTY_TARGET)
    return float(np.abs(sol.lam_g).max()), float(np.abs(sol.lam_x).max())


def test_exact_penalty_names_the_wrong_multiplier(penalty_threshold, other_multipliers):
    all_rows, bounds = other_multipliers
    assert rob._PENALTY_ALL_ROWS == pytest.approx(all_rows, rel=1e-3)
    assert rob._PENALTY_BOUNDS == pytest.approx(bounds, rel=1e-3)
    assert "dynamics row" in check_exact_penalty(all_rows).message
    assert "lam_x" in check_exact_penalty(bounds).message
    for rho in (100.0, 300.0, 1000.0, 3000.0):  # the penalties notebook 08 flies
        assert "flown above" in check_exact_penalty(rho).message
    # CasADi's multipliers of g >= 0 are negative: the signed largest is no price.
    assert "positive" in check_exact_penalty(-penalty_threshold).message


def test_exact_penalty_default_is_named():
    fb = check_exact_penalty(MPCConfig().soft_penalty)
    assert not fb.ok and "default" in fb.message


# ---------------------------------------------------------------------------------------------
# Build it: the barrier condition of one cylinder
# ---------------------------------------------------------------------------------------------


def barrier_by_hand(p, v, acc, cylinder, rate, margin):
    """The side's clearance h = |p_xy - c| - r, differentiated by hand along the motion."""
    rel = np.asarray(p[:2]) - np.array([cylinder.cx, cylinder.cy])
    rho = np.linalg.norm(rel)
    n = rel / rho
    h1 = n @ v[:2]
    h2 = n @ acc[:2] + (v[:2] @ v[:2] - h1**2) / rho
    return h2 + 2 * rate * h1 + rate**2 * (rho - cylinder.r - margin)


def test_the_barrier_condition_by_hand_is_right():
    assert rob.check_cylinder_barrier(barrier_by_hand).ok
    assert rob.check_cylinder_barrier(None).message == rob._FILL_IN.message


@pytest.mark.parametrize(("wrong", "keyword"), [
    (lambda p, v, a, c, k, m: barrier_by_hand(p, v, a, c, k, m)
     - (v[:2] @ v[:2] - ((p[:2] - [c.cx, c.cy]) @ v[:2]) ** 2
        / np.sum((p[:2] - [c.cx, c.cy]) ** 2)) / np.linalg.norm(p[:2] - [c.cx, c.cy]),
     "curved"),
    (lambda p, v, a, c, k, m: barrier_by_hand(p, v, a, c, k, m) + k**2 * m, "margin"),
    (lambda p, v, a, c, k, m: -barrier_by_hand(p, v, a, c, k, m), "sign"),
    (lambda p, v, a, c, k, m: barrier_by_hand(p, v, a, c, k, m) + 1.0, "axis"),
])
def test_a_wrong_barrier_gets_a_hint_without_the_answer(wrong, keyword):
    fb = rob.check_cylinder_barrier(wrong)
    assert not fb.ok and keyword in fb.message


def test_the_barrier_exercise_may_not_call_the_package():
    from quadlab import fallbacks

    def lazy(p, v, a, c, k, m):
        G, b = fallbacks.barrier_rows(p, v, (c,), fallbacks.Barrier(k, m), False)
        return float(G[0] @ a - b[0])

    fb = rob.check_cylinder_barrier(lazy)
    assert not fb.ok and "quadlab's own" in fb.message
