"""Tests of quadlab.tuning: weights never rebuild, structures build once, flights start cold."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from quadlab import presets
from quadlab.dynamics import POS, hover_state
from quadlab.nmpc import build_count
from quadlab.params import MPCConfig, Weights
from quadlab.safety import ShiftThenLQR, SoftTwins, Supervisor
from quadlab.scenarios import names
from quadlab.tuning import (
    BASE_QF,
    N_MAX,
    N_MIN,
    ControllerCache,
    FlightMetrics,
    Structure,
    WeightGroups,
    flight_metrics,
    fly_tuned,
    metrics_table,
)

T_SHORT = 1.0  # s: ten NMPC solves, enough to see the weights act


@pytest.fixture(scope="module")
def cache():
    return ControllerCache()


@pytest.fixture(scope="module")
def default_flight(cache):
    return fly_tuned(cache, WeightGroups(), Structure(), t_end=T_SHORT)


# ---------------------------------------------------------------------------------------------
# WeightGroups and Structure
# ---------------------------------------------------------------------------------------------


def test_default_weights_reproduce_the_default_config():
    config = MPCConfig()
    fields = WeightGroups().config_fields()
    assert fields == {
        "q_diag": config.q_diag,
        "r_diag": config.r_diag,
        "qf_diag": config.qf_diag,
        "control_cost": config.control_cost,
    }
    assert WeightGroups().apply(config) == config
    assert WeightGroups().weights == config.weights


def test_the_groups_give_the_cost_weights_of_the_config_they_set():
    w = WeightGroups(q_pos=7.0, q_att=0.5, r=3.0, qf_scale=0.25, control_cost="absolute")
    assert isinstance(w.weights, Weights)
    assert w.weights == w.apply(MPCConfig()).weights
    assert w.weights == Weights(w.q_diag, w.r_diag, w.qf_diag)


def test_weight_groups_land_on_their_states():
    w = WeightGroups(q_pos=1.0, q_att=2.0, q_vel=3.0, q_rate=4.0, r=5.0, qf_scale=2.0)
    assert w.q_diag == (1.0,) * 3 + (2.0,) * 3 + (3.0,) * 3 + (4.0,) * 3
    assert w.r_diag == (5.0,) * 4
    assert w.qf_diag == tuple(2.0 * v for v in BASE_QF)
    config = w.apply(MPCConfig())
    assert config.q_diag == w.q_diag and config.qf_diag == w.qf_diag


@pytest.mark.parametrize(
    ("changes", "field"),
    [
        ({"r": 0.0}, "WeightGroups.r"),
        ({"r": -1.0}, "WeightGroups.r"),
        ({"q_pos": -1.0}, "WeightGroups.q_pos"),
        ({"q_att": float("nan")}, "WeightGroups.q_att"),
        ({"q_vel": float("inf")}, "WeightGroups.q_vel"),
        ({"q_rate": "1"}, "WeightGroups.q_rate"),
        ({"qf_scale": -0.5}, "WeightGroups.qf_scale"),
        ({"qf_scale": True}, "WeightGroups.qf_scale"),
        ({"control_cost": "quadratic"}, "WeightGroups.control_cost"),
    ],
)
def test_bad_weights_name_their_field(changes, field):
    with pytest.raises(ValueError, match=field):
        WeightGroups(**changes)


def test_zero_state_weights_are_allowed():
    w = WeightGroups(q_att=0.0, q_rate=0.0, qf_scale=0.0)
    assert min(w.q_diag) == 0.0 and max(w.qf_diag) == 0.0


@pytest.mark.parametrize(
    ("changes", "field"),
    [
        ({"N": N_MIN - 1}, "Structure.N"),
        ({"N": N_MAX + 1}, "Structure.N"),
        ({"N": 20.0}, "Structure.N"),
        ({"N": True}, "Structure.N"),
        ({"scenario": "moon-base"}, "Structure.scenario"),
        ({"cyl_steepness": 0.0}, "Structure.cyl_steepness"),
        ({"buffer_xy": -0.01}, "Structure.buffer_xy"),
        ({"buffer_z": 2.0}, "Structure.buffer_z"),
        ({"box_form": "round"}, "Structure.box_form"),
    ],
)
def test_bad_structures_name_their_field(changes, field):
    with pytest.raises(ValueError, match=field):
        Structure(**changes)


def test_unknown_scenario_message_lists_the_valid_names():
    with pytest.raises(ValueError) as info:
        Structure(scenario="moon-base")
    assert all(name in str(info.value) for name in names())


def test_structure_sets_the_structural_fields():
    s = Structure("forest", N=12, cyl_steepness=30.0, buffer_xy=0.2, buffer_z=0.1, box_form="sdf")
    config = s.apply(MPCConfig())
    assert (config.N, config.cyl_steepness, config.buffer_xy, config.buffer_z) == (
        12, 30.0, 0.2, 0.1
    )
    assert config.box_form == "sdf"
    assert s.get_scenario().name == "forest"


# ---------------------------------------------------------------------------------------------
# The cache: weights retune, structures build once
# ---------------------------------------------------------------------------------------------


def test_new_weights_do_not_build(cache, default_flight):
    builds, global_builds = cache.builds, build_count()
    w = WeightGroups(q_pos=80.0, r=0.5, qf_scale=3.0, control_cost="absolute")
    result = fly_tuned(cache, w, Structure(), t_end=T_SHORT)
    assert cache.builds == builds and build_count() == global_builds
    assert not cache.last_built
    controller = cache.controller(Structure(), w)
    assert controller.config.q_diag == w.q_diag and controller.config.r_diag == w.r_diag
    assert controller.config.control_cost == "absolute"
    assert not np.allclose(result.controls, default_flight.controls)


def test_a_new_horizon_builds_once_and_is_reused(cache, default_flight):
    builds, global_builds = cache.builds, build_count()
    short = Structure(N=10)
    result = fly_tuned(cache, WeightGroups(), short, t_end=T_SHORT)
    assert cache.last_built and cache.builds == builds + 1
    # The controller and its soft twins, built together.
    made = 1 + len(cache.controller(short, WeightGroups()).retries.twins)
    assert made == 3 and build_count() == global_builds + made
    assert result.predictions.shape[1] == 10 + 1
    fly_tuned(cache, WeightGroups(r=10.0), short, t_end=T_SHORT)
    fly_tuned(cache, WeightGroups(), Structure(), t_end=T_SHORT)
    fly_tuned(cache, WeightGroups(), Structure(N=10), t_end=T_SHORT)
    assert cache.builds == builds + 1 and build_count() == global_builds + made
    assert Structure(N=10) in cache


def test_every_structural_field_is_part_of_the_key():
    cache = ControllerCache(max_size=10)
    base = Structure()
    variants = [
        base,
        replace(base, N=8),
        replace(base, cyl_steepness=20.0),
        replace(base, buffer_xy=0.2),
        replace(base, buffer_z=0.2),
        replace(base, box_form="sdf"),
        replace(base, scenario="forest"),
    ]
    keys = {cache._key(s) for s in variants}
    assert len(keys) == len(variants)
    assert cache._key(Structure()) == cache._key(base)


def test_the_least_recently_used_solver_is_dropped():
    cache = ControllerCache(max_size=1)
    a, b = Structure(N=N_MIN), Structure(N=N_MIN + 1)
    cache.controller(a, WeightGroups())
    cache.controller(a, WeightGroups(r=1.0))
    cache.controller(b, WeightGroups())
    assert cache.builds == 2 and len(cache) == 1 and a not in cache and b in cache
    assert cache.last_build_time > 0
    cache.controller(a, WeightGroups())
    assert cache.builds == 3


@pytest.mark.parametrize(
    "kwargs", [{"max_size": 0}, {"max_size": 2.5}, {"config": "default"}, {"params": None}]
)
def test_bad_cache_arguments(kwargs):
    with pytest.raises(ValueError, match="ControllerCache"):
        ControllerCache(**kwargs)


def test_the_cache_builds_the_default_preset():
    cache = ControllerCache(config=MPCConfig(buffer_z=0.1))
    weights, structure = WeightGroups(r=4.0), Structure("forest", N=10)
    built = cache.controller(structure, weights)
    # Supervised: its soft twins (both built already) and the shift-then-LQR fallback.
    assert isinstance(built, Supervisor) and isinstance(built.retries, SoftTwins)
    assert set(built.retries.twins) == {"states", "obstacles"}
    assert isinstance(built.fallback, ShiftThenLQR)
    recipe = presets.build(
        "default", structure.get_scenario().obstacles, cache.params,
        weights.apply(structure.apply(cache.config)),
    )
    assert built.config == recipe.config and built.solver_options == recipe.solver_options
    assert (built.solver_name, built.warm_start_mode, built.cold_guess) == (
        recipe.solver_name, recipe.warm_start_mode, recipe.cold_guess
    )
    assert built.obstacles == recipe.obstacles


def test_controller_rejects_swapped_arguments(cache):
    with pytest.raises(ValueError, match="structure"):
        cache.controller(WeightGroups(), Structure())
    with pytest.raises(ValueError, match="cache"):
        fly_tuned(None, WeightGroups(), Structure())


# ---------------------------------------------------------------------------------------------
# Flights
# ---------------------------------------------------------------------------------------------


def test_flights_start_cold_so_they_repeat(cache, default_flight):
    fly_tuned(cache, WeightGroups(r=20.0), Structure(), t_end=T_SHORT)
    again = fly_tuned(cache, WeightGroups(), Structure(), t_end=T_SHORT)
    np.testing.assert_allclose(again.states, default_flight.states, rtol=0, atol=1e-9)


def test_a_short_flight_heads_for_the_target(default_flight):
    start, target = default_flight.states[0, POS], default_flight.target[POS]
    before = np.linalg.norm(target - start)
    after = np.linalg.norm(target - default_flight.states[-1, POS])
    assert after < before - 0.5
    assert np.all(default_flight.success)


def test_a_larger_r_flies_gentler_thrusts(cache, default_flight):
    gentle = fly_tuned(cache, WeightGroups(r=30.0), Structure(), t_end=T_SHORT)
    assert flight_metrics(gentle).max_thrust_rate < flight_metrics(default_flight).max_thrust_rate


# ---------------------------------------------------------------------------------------------
# Metrics
# ---------------------------------------------------------------------------------------------


def test_metrics_of_a_short_flight(default_flight):
    m = flight_metrics(default_flight)
    assert isinstance(m, FlightMetrics)
    assert not m.reached and np.isnan(m.t_reach)
    assert m.min_clearance == pytest.approx(default_flight.summary().min_clearance)
    assert m.max_altitude == pytest.approx(default_flight.states[:, POS][:, 2].max())
    assert m.success_rate == 1.0
    assert len(m.row()) == len(FlightMetrics.header())


def test_t_reach_is_when_the_vehicle_settles_for_good(default_flight):
    states = default_flight.states.copy()
    k = 60
    states[k:] = default_flight.target
    states[k - 20] = default_flight.target  # a pass through the target that does not settle
    m = flight_metrics(replace(default_flight, states=states))
    assert m.reached and m.t_reach == pytest.approx(default_flight.t[k])


def test_thrust_rate_is_the_largest_jump_per_sample(default_flight):
    controls = np.full_like(default_flight.controls, 1.2)
    steps = round(default_flight.dt / (default_flight.t[1] - default_flight.t[0]))
    controls[3 * steps :, 2] = 1.2 + 0.7  # one rotor steps up by 0.7 N at the fourth sample
    m = flight_metrics(replace(default_flight, controls=controls))
    assert m.max_thrust_rate == pytest.approx(0.7 / default_flight.dt)


def test_overflown_cylinders_are_those_passed_above(default_flight):
    obstacles = default_flight.obstacles
    wide = max(range(len(obstacles)), key=lambda i: obstacles[i].r)
    cyl = obstacles[wide]
    states = default_flight.states.copy()
    states[-5:] = hover_state(cyl.cx, cyl.cy, cyl.z_max + 0.3)
    assert flight_metrics(replace(default_flight, states=states)).overflown == (wide,)
    states[-5:] = hover_state(cyl.cx, cyl.cy, cyl.z_max - 0.3)  # inside: not over
    assert wide not in flight_metrics(replace(default_flight, states=states)).overflown


def test_metrics_reject_other_objects():
    with pytest.raises(ValueError, match="SimResult"):
        flight_metrics({"states": []})


def test_metrics_table_has_one_aligned_line_per_flight(default_flight):
    m = flight_metrics(default_flight)
    table = metrics_table({"default": m, "a longer name": m})
    lines = table.splitlines()
    assert len(lines) == 3 and len({len(line) for line in lines}) == 1
    assert lines[1].startswith("default") and lines[2].startswith("a longer name")


@pytest.mark.parametrize("rows", [{}, {"x": 1.0}])
def test_metrics_table_rejects_bad_rows(rows):
    with pytest.raises(ValueError, match=r"metrics_table|FlightMetrics"):
        metrics_table(rows)


def test_weights_and_structure_from_a_config():
    config = MPCConfig(
        q_diag=(1.0, 2.0, 3.0) + (4.0,) * 3 + (5.0,) * 3 + (6.0,) * 3,
        r_diag=(1.0, 1.0, 3.0, 3.0),
        qf_diag=tuple(0.5 * v for v in BASE_QF),
        control_cost="absolute",
        N=15,
        buffer_z=0.2,
    )
    w = WeightGroups.from_config(config)
    assert (w.q_pos, w.q_att, w.q_vel, w.q_rate, w.r) == (2.0, 4.0, 5.0, 6.0, 2.0)
    assert w.qf_scale == pytest.approx(0.5) and w.control_cost == "absolute"
    s = Structure.from_config(config, "forest")
    assert (s.scenario, s.N, s.buffer_z) == ("forest", 15, 0.2)
    with pytest.raises(ValueError, match="MPCConfig"):
        WeightGroups.from_config(WeightGroups())
