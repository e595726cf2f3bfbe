"""Tests of quadlab.exercises.tuning: the forest check flies the answer and says what failed."""

from __future__ import annotations

import pytest

from quadlab import exercises
from quadlab.exercises import FOREST_MARGIN, FOREST_T_LIMIT, Feedback, check_forest_weights
from quadlab.tuning import ControllerCache, Structure, WeightGroups, flight_metrics, fly_tuned

# Fast and clear of the pillars: a lighter velocity weight, and a buffer above the margin so
# that the corners cut between the nodes stay outside it.
GOOD = WeightGroups(q_vel=5.0)
GOOD_BUFFER = 0.1


@pytest.fixture(scope="module")
def default_verdict():
    return check_forest_weights(WeightGroups())


def test_the_check_is_re_exported():
    assert "check_forest_weights" in exercises.__all__
    assert exercises.check_forest_weights is check_forest_weights


def test_none_asks_for_an_answer():
    fb = check_forest_weights(None)
    assert isinstance(fb, Feedback) and not fb.ok and "Replace None" in fb.message


@pytest.mark.parametrize("answer", [{"q_vel": 5.0}, (20, 20, 20, 20, 3, 1), "fast"])
def test_answers_of_the_wrong_kind_raise(answer):
    with pytest.raises(ValueError, match="WeightGroups"):
        check_forest_weights(answer)


@pytest.mark.parametrize("t_limit", [0.0, -1.0, float("nan"), True, "5"])
def test_a_bad_time_limit_raises(t_limit):
    with pytest.raises(ValueError, match="t_limit"):
        check_forest_weights(WeightGroups(), t_limit=t_limit)


def test_a_bad_buffer_raises():
    with pytest.raises(ValueError, match="buffer_xy"):
        check_forest_weights(WeightGroups(), buffer_xy=-0.1)


def test_the_default_weights_are_too_slow_and_too_close(default_verdict):
    flight = flight_metrics(fly_tuned(ControllerCache(), WeightGroups(), Structure("forest")))
    assert flight.reached and flight.t_reach > FOREST_T_LIMIT
    assert 0 < flight.min_clearance < FOREST_MARGIN
    assert not default_verdict.ok and default_verdict.message.startswith("Not yet. Hint:")
    assert "limit" in default_verdict.message and "margin" in default_verdict.message
    assert f"{flight.t_reach:.1f} s" in default_verdict.message


def test_a_good_answer_passes():
    fb = check_forest_weights(GOOD, buffer_xy=GOOD_BUFFER)
    assert fb.ok and fb.message.startswith("Right.")


def test_the_good_answer_fails_a_tighter_limit():
    fb = check_forest_weights(GOOD, buffer_xy=GOOD_BUFFER, t_limit=2.0)
    assert not fb.ok and fb.message.startswith("Not yet. Hint:")
    assert "limit" in fb.message and "margin" not in fb.message


def test_the_good_weights_with_the_default_buffer_cut_the_corners():
    fb = check_forest_weights(GOOD)
    assert not fb.ok and fb.message.startswith("Not yet. Hint:")
    assert "margin" in fb.message and "buffer" in fb.message and "limit" not in fb.message


def test_no_buffer_hits_a_pillar_and_says_why():
    fb = check_forest_weights(GOOD, buffer_xy=0.0)
    assert not fb.ok and fb.message.startswith("Not yet. Hint:")
    assert "hit a pillar" in fb.message and "every solve succeeded" in fb.message
    assert "0.00 m buffer" in fb.message


def test_a_flight_that_never_settles_says_so():
    # The seed's absolute control cost with a heavy R: the thrust stays short of hover.
    fb = check_forest_weights(WeightGroups(r=100.0, control_cost="absolute"))
    assert not fb.ok and fb.message.startswith("Not yet. Hint:")
    assert "did not settle" in fb.message


def test_hints_never_name_a_weight_value(default_verdict):
    for value in ("q_vel=", "q_pos=", "WeightGroups("):
        assert value not in default_verdict.message


@pytest.mark.parametrize(
    "weights", [WeightGroups(), WeightGroups(r=100.0, control_cost="absolute")]
)
def test_hints_name_what_went_wrong_not_which_way_to_turn_a_weight(weights):
    text = check_forest_weights(weights).message.lower()
    for direction in ("less ", "more ", "lower", "higher", "raise", "reduce", "increase",
                      "decrease", "holds the vehicle back"):
        assert direction not in text, text
