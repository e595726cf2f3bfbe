"""Tests of quadlab.scenarios: the built-ins make avoidance matter, and bad scenarios are refused
at the door with a message that names the culprit."""

from __future__ import annotations

import math

import numpy as np
import pytest

from quadlab import scenarios
from quadlab.dynamics import POS, hover_state
from quadlab.obstacles import Box, Cylinder, clearance, grown
from quadlab.scenarios import Scenario, segment_hits
from quadlab.sizes import N_STATES

NAN = float("nan")
PILLAR = Cylinder(2.0, 0.0, 0.3, 0.0, 1.5)
WALL = Box(3.0, 3.5, -1.0, 1.0, 0.5, 2.5)
START, TARGET = hover_state(0.0, 0.0, 1.0), hover_state(5.0, 0.0, 1.0)


def make(start=START, target=TARGET, t_end=8.0, obstacles=(PILLAR, WALL)) -> Scenario:
    return Scenario("test", obstacles, start, target, t_end)


# ---------------------------------------------------------------------------------------------
# The built-in scenarios
# ---------------------------------------------------------------------------------------------


def test_names_are_the_course_scenarios_in_order():
    assert scenarios.names() == (
        "three-pillars",
        "two-pillars",
        "floating-pillar",
        "crossing-walls",
        "forest",
        "wall-across",
        "cup",
        "crossing-walls-mid",
        "crossing-pillar",
        "two-crossing",
        "sliding-door",
        "turning-pillar",
    )
    assert scenarios.TRAPS == ("wall-across", "cup", "crossing-walls-mid")
    assert scenarios.MOVING == ("crossing-pillar", "two-crossing", "sliding-door",
                                "turning-pillar")


def test_crossing_walls_mid_is_the_seed_walls_with_the_mid_height_target():
    walls, mid = scenarios.get("crossing-walls"), scenarios.get("crossing-walls-mid")
    assert mid.obstacles == walls.obstacles and mid.seed_number == 4
    np.testing.assert_array_equal(mid.target[POS], [6.0, 6.0, 3.0])
    np.testing.assert_array_equal(walls.target[POS], [6.0, 6.0, 4.6])
    # The target sits in the corner the walls close off, level with them.
    low, high = walls.obstacles[0].z_min, walls.obstacles[0].z_max
    assert low < mid.target[2] < high
    assert all(mid.target[axis] > 4.25 for axis in (0, 1))


def test_the_wall_across_blocks_the_line_wide_and_high():
    sc = scenarios.get("wall-across")
    (wall,) = sc.obstacles
    a, b = sc.start[POS], sc.target[POS]
    # Across the line, with the line crossing near its middle and well below its top.
    assert wall.x_min > a[0] and wall.x_max < b[0]
    assert wall.y_min < -2 and wall.y_max > 2 and wall.z_max - max(a[2], b[2]) >= 1.5


def test_the_cup_is_open_towards_the_start_and_closed_behind():
    sc = scenarios.get("cup")
    bottom, *sides = sorted(sc.obstacles, key=lambda o: o.y_max - o.y_min, reverse=True)
    a, b = sc.start[POS], sc.target[POS]
    # The bottom lies across the line, between start and target; the sides run towards the
    # start from its ends, one on each side of the line; the mouth faces the start.
    assert a[0] < bottom.x_min < b[0] and bottom.y_min < a[1] < bottom.y_max
    assert sorted(np.sign([side.y_min for side in sides])) == [-1.0, 1.0]
    for side in sides:
        assert side.x_max == bottom.x_min and side.x_min > a[0]
    mouth = np.array([min(side.x_min for side in sides) - 0.1, 0.0, 1.5])
    assert segment_hits(a, mouth, sc.obstacles) == []


STATIC = [n for n in scenarios.names() if n not in scenarios.MOVING]


@pytest.mark.parametrize("name", STATIC)
def test_straight_line_from_start_to_target_hits_an_obstacle(name):
    scenario = scenarios.get(name)
    hits = segment_hits(scenario.start[POS], scenario.target[POS], scenario.obstacles)
    assert len(hits) >= 1
    # The sampled check agrees with the exact clearance along a much finer line.
    t = np.linspace(0.0, 1.0, 20001)[:, None]
    line = scenario.start[POS] + t * (scenario.target[POS] - scenario.start[POS])
    for obstacle in hits:
        assert np.min(clearance(line, obstacle)) < 0


@pytest.mark.parametrize("name", scenarios.names())
def test_built_in_start_and_target_keep_the_buffer(name):
    scenario = scenarios.get(name)
    for state in (scenario.start, scenario.target):
        assert state.shape == (N_STATES,) and np.all(np.isfinite(state))
        for obstacle in scenario.obstacles:
            buffered = grown(obstacle, scenario.buffer_xy, scenario.buffer_z)
            assert clearance(state[POS], buffered)[0] > 0
    assert scenario.t_end > 0 and scenario.name == name


@pytest.mark.parametrize(
    ("name", "number"),
    [
        ("three-pillars", 1),
        ("two-pillars", 2),
        ("floating-pillar", 3),
        ("crossing-walls", 4),
        ("forest", None),
        ("wall-across", None),
        ("cup", None),
        ("crossing-walls-mid", 4),
    ],
)
def test_seed_numbers(name, number):
    assert scenarios.get(name).seed_number == number


def test_seed_obstacles_are_the_seed_codes():
    def cylinders(name):
        return [(c.cx, c.cy, c.r, c.z_min, c.z_max) for c in scenarios.get(name).obstacles]

    assert cylinders("three-pillars") == [
        (3.0, 3.0, 0.2, 0.0, 1.5),
        (4.5, 3.5, 0.2, 0.0, 2.5),
        (5.0, 5.0, 1.0, 0.0, 1.1),
    ]
    assert cylinders("two-pillars") == [(3.0, 2.0, 0.3, 0.0, 2.0), (5.0, 4.0, 0.4, 0.0, 1.8)]
    assert cylinders("floating-pillar") == [
        (2.0, 2.0, 0.25, 0.0, 1.0),
        (4.0, 4.0, 0.35, 0.5, 2.2),
        (3.0, 5.0, 0.2, 0.0, 1.7),
    ]
    assert scenarios.get("crossing-walls").obstacles == (
        Box(3.75, 4.25, 2.0, 5.0, 1.4, 4.0),
        Box(2.0, 5.0, 3.75, 4.25, 1.4, 4.0),
    )
    forest = scenarios.get("forest").obstacles
    assert len(forest) == 5 and all(isinstance(o, Cylinder) for o in forest)


def test_get_returns_the_same_scenario_and_passes_scenarios_through():
    scenario = scenarios.get("forest")
    assert scenarios.get("forest") is scenario
    assert scenarios.get(scenario) is scenario


@pytest.mark.parametrize("name", ["Forest", "four-walls", "", None, 4])
def test_get_of_an_unknown_name_lists_the_valid_ones(name):
    with pytest.raises(ValueError, match="unknown scenario") as info:
        scenarios.get(name)
    for valid in scenarios.names():
        assert valid in str(info.value)


# ---------------------------------------------------------------------------------------------
# segment_hits
# ---------------------------------------------------------------------------------------------


def test_segment_hits_finds_what_the_line_crosses_and_nothing_else():
    assert segment_hits(START[POS], TARGET[POS], (PILLAR, WALL)) == [PILLAR, WALL]
    # Over the pillar and under the floating wall's bottom: nothing is hit.
    low = [0.0, 0.0, 0.3]
    assert segment_hits(low, [5.0, 0.0, 0.3], (WALL,)) == []
    assert segment_hits([0.0, 0.0, 2.0], [5.0, 0.0, 2.0], (PILLAR,)) == []
    assert segment_hits(low, low, ()) == []


A, B = [0.0, 0.0, 1.0], [1.0, 0.0, 1.0]


@pytest.mark.parametrize(
    ("a", "b", "samples", "message"),
    [
        ([0.0, 0.0], B, 11, r"segment_hits: a must have shape \(3,\), got \(2,\)"),
        (A, [1.0, np.nan, 1.0], 11, r"segment_hits: b must be finite"),
        (A, B, 1, r"segment_hits: samples must be >= 2, got 1"),
        (A, B, 10.5, r"segment_hits: samples must be an integer, got 10\.5"),
    ],
)
def test_segment_hits_names_a_bad_argument(a, b, samples, message):
    with pytest.raises(ValueError, match=message):
        segment_hits(a, b, (PILLAR,), samples)


# ---------------------------------------------------------------------------------------------
# Checks at the door
# ---------------------------------------------------------------------------------------------


def test_a_valid_scenario_keeps_its_fields():
    s = make()
    assert s.obstacles == (PILLAR, WALL)
    np.testing.assert_array_equal(s.start, START)
    np.testing.assert_array_equal(s.target, TARGET)
    assert s.seed_number is None


@pytest.mark.parametrize("which", ["start", "target"])
@pytest.mark.parametrize(
    ("obstacle", "point"),
    [
        (PILLAR, (2.0, 0.0, 1.0)),  # inside
        (PILLAR, (2.0 + 0.3 + 0.05, 0.0, 1.0)),  # beside it, within buffer_xy
        (PILLAR, (2.0, 0.0, 1.5 + 0.03)),  # over its top, within buffer_z
        (WALL, (3.2, 0.0, 1.5)),  # inside
        (WALL, (3.2, 0.0, 0.5 - 0.04)),  # under its bottom, within buffer_z
    ],
    ids=["in-pillar", "beside-pillar", "over-pillar", "in-wall", "under-wall"],
)
def test_start_or_target_inside_or_within_the_buffer_is_refused(which, obstacle, point):
    states = {"start": START, "target": TARGET, which: hover_state(*point)}
    with pytest.raises(ValueError, match=which) as info:
        make(**states)
    assert repr(obstacle) in str(info.value)


@pytest.mark.parametrize("which", ["start", "target"])
def test_a_point_just_beyond_the_buffer_is_accepted(which):
    beyond = hover_state(2.0 + 0.3 + 0.09, 0.0, 1.0)
    assert make(**{which: beyond}) is not None


def test_the_buffers_of_the_scenario_are_the_ones_checked():
    point = hover_state(2.0 + 0.3 + 0.05, 0.0, 1.0)
    Scenario("tight", (PILLAR,), point, TARGET, 5.0, buffer_xy=0.02)
    with pytest.raises(ValueError, match="start"):
        Scenario("wide", (PILLAR,), point, TARGET, 5.0, buffer_xy=0.1)


@pytest.mark.parametrize("which", ["start", "target"])
@pytest.mark.parametrize(
    "value",
    [np.zeros(3), np.zeros(13), np.zeros((2, 12)), np.zeros((12, 1)), []],
    ids=["3", "13", "2x12", "12x1", "empty"],
)
def test_start_or_target_of_the_wrong_shape_is_refused(which, value):
    with pytest.raises(ValueError, match=rf"Scenario\.{which} must have shape \(12,\)"):
        make(**{which: value})


@pytest.mark.parametrize("which", ["start", "target"])
@pytest.mark.parametrize("bad", [NAN, math.inf, -math.inf])
def test_start_or_target_that_is_not_finite_is_refused(which, bad):
    state = hover_state(0.0, 3.0, 1.0)
    state[7] = bad
    with pytest.raises(ValueError, match=rf"Scenario\.{which} must be finite"):
        make(**{which: state})


@pytest.mark.parametrize(
    ("t_end", "rule"), [(0.0, "> 0"), (-1.0, "> 0"), (NAN, "finite"), (math.inf, "finite")]
)
def test_non_positive_or_non_finite_t_end_is_refused(t_end, rule):
    with pytest.raises(ValueError, match=rf"Scenario\.t_end must be {rule}, got {t_end!r}"):
        make(t_end=t_end)


@pytest.mark.parametrize("t_end", ["10", None, True, [1.0, 2.0]])
def test_t_end_that_is_not_a_number_is_refused(t_end):
    with pytest.raises(ValueError, match=r"Scenario\.t_end must be a real number, got"):
        make(t_end=t_end)


@pytest.mark.parametrize("which", ["start", "target"])
@pytest.mark.parametrize("value", [["a"] * 12, None, {"x": 1.0}], ids=["strings", "None", "dict"])
def test_start_or_target_that_is_not_numbers_names_the_field(which, value):
    with pytest.raises(ValueError, match=rf"Scenario\.{which} must"):
        make(**{which: value})


@pytest.mark.parametrize("name", ["buffer_xy", "buffer_z"])
@pytest.mark.parametrize("value", [-0.01, NAN, math.inf, "0.1", True])
def test_bad_buffers_are_refused(name, value):
    with pytest.raises(ValueError, match=rf"Scenario\.{name} must be"):
        Scenario("test", (PILLAR,), START, TARGET, 8.0, **{name: value})


def test_name_must_be_a_string():
    with pytest.raises(ValueError, match=r"Scenario\.name must be a str"):
        Scenario(4, (PILLAR,), START, TARGET, 8.0)


def test_obstacles_must_be_cylinders_or_boxes():
    with pytest.raises(ValueError, match="Cylinder or Box"):
        make(obstacles=(PILLAR, (1.0, 2.0, 0.3)))
    # A lone obstacle is not a collection of them.
    with pytest.raises(ValueError, match="tuple of Cylinder or Box"):
        make(obstacles=PILLAR)


def test_with_target_checks_the_new_target():
    s = make()
    moved = s.with_target(hover_state(5.0, 1.0, 2.0))
    assert moved.obstacles == s.obstacles and moved.target[1] == 1.0
    with pytest.raises(ValueError, match="target"):
        s.with_target(hover_state(3.2, 0.0, 1.5))
