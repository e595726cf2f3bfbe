"""Tests of quadlab.robustness: the sweep's plants, its measures of a flight, its verdict, and
the sweep itself (the full stack around a preset, one controller per scenario).

The measures are checked against flights whose states are set here, so that the mean error over
the tail, the floor's clearance and the fallback fraction are known in advance; the sweep's
wiring against a recording stand-in for the closed loop, and its verdict on one real flight
against the offset-free claim: under a steady wind the full stack settles on the target.
(The NMPC's soft twins and fallback, which keep such flights alive, are tested in
tests/test_safety.py.)
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, replace

import numpy as np
import pytest

from quadlab import robustness
from quadlab.dynamics import POS, Z, hover_state
from quadlab.estimation import EKF, MHE
from quadlab.nmpc import NMPC
from quadlab.obstacles import Cylinder
from quadlab.params import QuadParams
from quadlab.rti import RTIController
from quadlab.scenarios import Scenario
from quadlab.simulate import TAKE_OFF_HEIGHT, Plant, Wind, closed_loop

PILLAR = Cylinder(2.0, 1.0, 0.3, 0.0, 2.0)
TARGET = hover_state(0.0, 0.0, 1.0)


@pytest.fixture(scope="module")
def hovering():
    """Three seconds of hover on the target beside a pillar: a flight to edit."""
    sc = Scenario("hover", (PILLAR,), TARGET, TARGET, 3.0)
    return closed_loop(NMPC(obstacles=sc.obstacles), sc)


def with_positions(result, offsets):
    """The flight with its positions at the target plus ``offsets`` (K, 3) [m]."""
    states = result.states.copy()
    states[:, POS] = result.target[POS] + offsets
    return replace(result, states=states)


def by_distance(result, distance):
    """The flight displaced along x by ``distance(t)`` [m] at each plant step."""
    offsets = np.zeros((len(result.t), 3))
    offsets[:, 0] = distance(result.t)
    return with_positions(result, offsets)


STEADY, GUSTY = (robustness.Disturbance("steady", True, Plant),
                 robustness.Disturbance("gusty", False, Plant))


# ---------------------------------------------------------------------------------------------
# The plants
# ---------------------------------------------------------------------------------------------


def test_the_sweep_blows_from_every_side_and_errs_both_ways():
    for steady in (True, False):
        plants = robustness.disturbances(steady)
        assert all(d.steady == steady for d in plants)
        winds = [d.plant().wind for d in plants if d.label.startswith("wind")]
        angles = sorted(round(math.degrees(math.atan2(w.mean[1], w.mean[0]))) % 360
                        for w in winds)
        assert angles == list(range(0, 360, 45))
        assert all(np.linalg.norm(w.mean) == pytest.approx(robustness.WIND) for w in winds)
        mismatched = [d.plant().params for d in plants if d.label.startswith("mass")]
        masses = [p.m / QuadParams().m for p in mismatched]
        inertias = [p.Ix / QuadParams().Ix for p in mismatched]
        assert min(masses) < 1 < max(masses) and min(inertias) < 1 < max(inertias)
    everything = robustness.disturbances()
    assert len(everything) == 2 * len(robustness.disturbances(True))
    assert len({d.label for d in everything}) == len(everything)


def test_only_the_gusty_set_has_gusts_and_noise_each_seeded_apart():
    for d in robustness.disturbances():
        plant = d.plant()
        assert plant == d.plant()  # a fresh, equal plant for every flight
        noisy = any(plant.noise_std)
        gusty = plant.wind is not None and plant.wind.gust_std > 0
        if d.steady:
            assert not noisy and not gusty, d.label
        else:
            assert plant.noise_std == robustness.NOISE_STD, d.label
            assert gusty == d.label.startswith("wind"), d.label
    seeds = [d.plant().noise_seed for d in robustness.disturbances(False)]
    assert len(set(seeds)) == len(seeds)


# ---------------------------------------------------------------------------------------------
# Measures of one flight
# ---------------------------------------------------------------------------------------------


def test_the_mean_tail_error_averages_the_distance_over_the_last_seconds(hovering):
    # 0.1 m per second away from the target: over the last 2 s of 3 s, the mean of 0.1..0.3 m.
    flight = by_distance(hovering, lambda t: 0.1 * t)
    tail = flight.t >= flight.t[-1] - 2.0
    assert robustness.mean_tail_error(flight) == pytest.approx(np.mean(0.1 * flight.t[tail]))
    assert robustness.mean_tail_error(flight) == pytest.approx(0.2, abs=1e-3)
    assert robustness.mean_tail_error(flight, window=0.5) == pytest.approx(0.275, abs=1e-3)
    # The distance, whatever the direction.
    offsets = np.zeros((len(flight.t), 3))
    offsets[:, 1], offsets[:, 2] = -0.03, 0.04
    assert robustness.mean_tail_error(with_positions(hovering, offsets)) == pytest.approx(0.05)


def test_the_floor_clearance_is_the_lowest_height_after_take_off(hovering):
    t, states = hovering.t, hovering.states.copy()
    # On the floor for 0.5 s, up to 1 m, a dip to 0.2 m at t = 2 s, then back up.
    z = np.where(t < 0.5, 0.0, 1.0) - 0.8 * np.exp(-((t - 2.0) / 0.1) ** 2) * (t > 1.0)
    states[:, Z] = z
    flight = replace(hovering, states=states)
    assert robustness.floor_clearance(flight) == pytest.approx(np.min(z[t > 0.5]))
    assert robustness.floor_clearance(flight) == pytest.approx(0.2, abs=1e-6)
    states[:, Z] = 0.5 * TAKE_OFF_HEIGHT  # it never left the floor
    assert robustness.floor_clearance(replace(hovering, states=states)) == math.inf


def test_a_flight_on_its_target_passes(hovering):
    row = robustness.evaluate(hovering, "hover", STEADY)
    s = hovering.summary()
    assert row.passed and row.reached and not row.lost and not row.collided
    assert (row.scenario, row.disturbance, row.steady) == ("hover", "steady", True)
    assert row.final_error == s.final_error and row.mean_error < 1e-6
    # The clearance is the smaller of the pillar's and the floor's: here the floor, 1 m below.
    assert row.min_clearance == pytest.approx(min(s.min_clearance, 1.0), abs=1e-6)
    assert row.fallback_fraction == 0.0 and row.laws == f"nmpc {len(hovering.law)}"


@pytest.mark.parametrize("offset", [0.01, 0.03])
def test_the_steady_set_is_held_to_a_tighter_mean_error(hovering, offset):
    flight = by_distance(hovering, lambda t: np.full_like(t, offset))
    assert robustness.mean_tail_error(flight) == pytest.approx(offset)
    steady, gusty = (robustness.evaluate(flight, "hover", d) for d in (STEADY, GUSTY))
    assert steady.passed == (offset < robustness.STEADY_ERROR_TOL)
    assert gusty.passed == (offset < robustness.MEAN_ERROR_TOL)


def test_a_flight_that_ends_far_off_fails_even_with_a_small_mean(hovering):
    # At the target until the last step, then 10 cm off: the mean is small, the end is not.
    flight = by_distance(hovering, lambda t: np.where(t >= t[-1], 0.1, 0.0))
    row = robustness.evaluate(flight, "hover", GUSTY)
    assert row.mean_error < robustness.MEAN_ERROR_TOL
    assert row.final_error == pytest.approx(0.1) and not row.passed


def test_touching_the_pillar_fails(hovering):
    # Through the pillar's axis half-way.
    inside = np.zeros((len(hovering.t), 3))
    inside[len(inside) // 2, :2] = np.array([PILLAR.cx, PILLAR.cy]) - hovering.target[:2]
    row = robustness.evaluate(with_positions(hovering, inside), "hover", GUSTY)
    assert row.collided and row.min_clearance < 0 and not row.passed


def test_more_than_one_fallback_sample_in_a_hundred_fails(hovering):
    M = len(hovering.law)
    for flown in (0, 1):
        law = np.array(["nmpc"] * M, dtype=object)
        law[:flown] = "lqr"
        flight = replace(hovering, law=law.astype(str), fallback=law != "nmpc")
        row = robustness.evaluate(flight, "hover", STEADY)
        assert row.fallback_fraction == pytest.approx(flown / M)
        assert row.passed == (flown / M <= robustness.FALLBACK_TOL)
        assert row.laws == (f"lqr {flown}, nmpc {M - flown}" if flown else f"nmpc {M}")
    assert M < 100  # one fallback in a 3 s flight is over the 1 %


def test_a_lost_flight_fails(hovering):
    row = robustness.evaluate(replace(hovering, ending="non-finite"), "hover", STEADY)
    assert row.lost and not row.passed


# ---------------------------------------------------------------------------------------------
# The sweep
# ---------------------------------------------------------------------------------------------


class RecordedLoop:
    """Stands in for the closed loop: records its arguments, returns a given flight."""

    def __init__(self, result) -> None:
        self.result, self.calls, self.t_ends = result, [], []

    def __call__(self, controller, scenario, plant, estimator, reference, t_end=None,
                 predictor=None):
        self.calls.append((controller, scenario, plant, estimator, reference))
        self.t_ends.append(t_end)
        return replace(self.result, scenario=scenario.name)


@pytest.fixture
def two_disturbances(monkeypatch):
    chosen = (robustness.disturbances(True)[0], robustness.disturbances(False)[-1])
    monkeypatch.setattr(robustness, "disturbances",
                        lambda steady=None: tuple(d for d in chosen
                                                  if steady is None or d.steady == steady))
    return chosen


@pytest.mark.parametrize(("config", "estimator", "inner", "kind"), [
    ("default", "ekf", NMPC, EKF), ("rti", "mhe", RTIController, MHE), ("default", None, NMPC,
                                                                         type(None)),
])
def test_the_sweep_flies_the_full_stack_with_one_controller_per_scenario(
    monkeypatch, hovering, two_disturbances, config, estimator, inner, kind
):
    loop = RecordedLoop(hovering)
    monkeypatch.setattr(robustness, "closed_loop", loop)
    names = ["two-pillars", "forest"]
    rows = robustness.run_sweep(names, progress=False, estimator=estimator, config=config,
                                jobs=1)
    assert [(r.scenario, r.disturbance) for r in rows] == [
        (n, d.label) for n in names for d in two_disturbances
    ]
    assert len(loop.calls) == 4
    controllers = [call[0] for call in loop.calls]
    assert controllers[0] is controllers[1] and controllers[2] is controllers[3]
    assert controllers[0] is not controllers[2]
    for (controller, sc, plant, est, reference), (name, dist) in zip(
        loop.calls, [(n, d) for n in names for d in two_disturbances], strict=True
    ):
        assert sc.name == name and controller.obstacles == sc.obstacles
        assert isinstance(controller.controller, inner) and controller.fallback is not None
        assert plant == dist.plant() and isinstance(est, kind)
        assert reference.status == "planned"  # both lines are blocked: the guide flies
    # Every flight its own estimator and reference.
    estimators = {id(call[3]) for call in loop.calls if call[3] is not None}
    assert len(estimators) == (0 if estimator is None else 4)
    assert len({id(call[4]) for call in loop.calls}) == 4


def test_only_the_chosen_set_is_flown(monkeypatch, hovering, two_disturbances):
    loop = RecordedLoop(hovering)
    monkeypatch.setattr(robustness, "closed_loop", loop)
    rows = robustness.run_sweep(["cup"], steady=True, progress=False, jobs=1)
    assert [r.disturbance for r in rows] == [two_disturbances[0].label]
    assert all(r.steady for r in rows)


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"scenario_names": ["nowhere"]}, "scenario"),
    ({"config": "nope"}, r"preset must be one of .*'sqp'.*got 'nope'"),
    ({"estimator": "kalman"}, r"estimator must be one of 'ekf', 'mhe'"),
    ({"jobs": 0}, r"jobs must be >= 1, got 0"),
    ({"jobs": 2.0}, r"jobs must be an integer, got 2.0"),
    ({"t_end": -1.0}, r"t_end must be > 0, got -1.0"),
    ({"scheduler": "somewhere"}, r"scheduler must be .*HOST:PORT.*got 'somewhere'"),
    ({"scheduler": "localhost:8786", "jobs": 2}, r"jobs and scheduler exclude each other"),
])
def test_bad_arguments_are_refused_before_any_flight(monkeypatch, hovering, kwargs, match):
    loop = RecordedLoop(hovering)
    monkeypatch.setattr(robustness, "closed_loop", loop)
    with pytest.raises(ValueError, match=match):
        robustness.run_sweep(**{"scenario_names": ["two-pillars"], "progress": False, "jobs": 1,
                                **kwargs})
    assert loop.calls == []


def test_under_a_steady_wind_the_full_stack_settles_on_the_target(monkeypatch):
    # The offset-free claim of the steady set: 1 N of wind, and the estimated force corrects
    # the target so that the vehicle settles within the tight tolerance.
    wind = robustness.Disturbance("wind 1 N along y", True,
                                  lambda: Plant(wind=Wind(mean=(0.0, robustness.WIND, 0.0))))
    monkeypatch.setattr(robustness, "disturbances", lambda steady=None: (wind,))
    (row,) = robustness.run_sweep(["two-pillars"], progress=False, jobs=1)
    assert row.passed, row
    assert row.mean_error < robustness.STEADY_ERROR_TOL and row.min_clearance > 0
    assert row.fallback_fraction == 0.0


def test_the_sweep_flies_each_flight_for_the_time_it_is_told(monkeypatch, hovering,
                                                             two_disturbances):
    loop = RecordedLoop(hovering)
    monkeypatch.setattr(robustness, "closed_loop", loop)
    robustness.run_sweep(["cup"], progress=False, jobs=1, t_end=2.5)
    robustness.run_sweep(["cup"], progress=False, jobs=1)
    assert loop.t_ends == [2.5, 2.5, None, None]


def test_a_flight_group_shares_one_controller_up_to_the_task_size(monkeypatch, hovering):
    loop = RecordedLoop(hovering)
    monkeypatch.setattr(robustness, "closed_loop", loop)
    dists = robustness.disturbances(True)[:3]
    cases = [("cup", d) for d in dists] + [("forest", dists[0])] + [("cup", dists[-1])]
    monkeypatch.setattr(robustness, "FLIGHTS_PER_TASK", 2)
    rows = robustness.fly_cases(cases, jobs=1, progress=False)
    # In the order asked, though the tasks group the flights by scenario.
    assert [(r.scenario, r.disturbance) for r in rows] == [(n, d.label) for n, d in cases]
    by_flight = [(call[1].name, id(call[0])) for call in loop.calls]
    cup = [c for name, c in by_flight if name == "cup"]
    assert cup[0] == cup[1] != cup[2] == cup[3]  # four cup flights in two tasks of two
    assert len({c for _, c in by_flight}) == 3


def test_a_rows_fingerprint_is_the_hash_of_its_states(hovering):
    row = robustness.evaluate(hovering, "hover", STEADY)
    assert row.states_sha256 == robustness.states_sha256(hovering)
    assert len(row.states_sha256) == 64
    moved = by_distance(hovering, lambda t: np.full_like(t, 1e-12))
    assert robustness.evaluate(moved, "hover", STEADY).states_sha256 != row.states_sha256


# ---------------------------------------------------------------------------------------------
# The same rows on every backend
# ---------------------------------------------------------------------------------------------

SHORT = 2.0  # s: long enough for the gusts, the noise and the mismatch to act


@pytest.fixture(scope="module")
def four_flights():
    """Two scenarios, each under seeded gusts and noise and under a mismatch with noise."""
    gusty = robustness.disturbances(False)
    chosen = (gusty[2], gusty[-1])
    return [(name, d) for name in ("two-pillars", "forest") for d in chosen]


@pytest.fixture(scope="module")
def serial_rows(four_flights):
    return robustness.fly_cases(four_flights, jobs=1, progress=False, t_end=SHORT)


def test_worker_processes_fly_the_serial_rows_bit_for_bit(four_flights, serial_rows,
                                                          monkeypatch):
    # One flight per task: every flight with a controller of its own, on two workers.
    monkeypatch.setattr(robustness, "FLIGHTS_PER_TASK", 1)
    rows = robustness.fly_cases(four_flights, jobs=2, progress=False, t_end=SHORT)
    assert rows == serial_rows  # every field, the states' hash included
    assert len({r.states_sha256 for r in rows}) == len(rows)
    assert [(r.scenario, r.disturbance) for r in rows] == [(n, d.label) for n, d in four_flights]


def test_a_dask_cluster_flies_the_serial_rows_bit_for_bit(four_flights, serial_rows,
                                                          monkeypatch):
    distributed = pytest.importorskip("distributed")
    monkeypatch.setattr(robustness, "FLIGHTS_PER_TASK", 1)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        rows = robustness.fly_cases(four_flights, scheduler=cluster.scheduler_address,
                                    progress=False, t_end=SHORT)
    assert [asdict(r) for r in rows] == [asdict(r) for r in serial_rows]


# ---------------------------------------------------------------------------------------------
# The table and the file
# ---------------------------------------------------------------------------------------------


@pytest.fixture
def rows(hovering):
    off = by_distance(hovering, lambda t: np.full_like(t, 0.03))
    return [robustness.evaluate(hovering, "hover", STEADY),
            robustness.evaluate(off, "hover", GUSTY),
            robustness.evaluate(off, "hover", STEADY)]


def test_the_table_has_a_line_per_flight_and_counts_the_passes(rows):
    lines = robustness.format_table(rows).splitlines()
    assert len(lines) == 2 + len(rows) + 1
    assert [("yes" if r.passed else "NO") in line for r, line in zip(rows, lines[2:-1],
                                                                       strict=True)] == [True] * 3
    assert lines[-1] == f"{sum(r.passed for r in rows)} of {len(rows)} flights meet every target"
    assert "3.00" in lines[3]  # the mean error in cm


def test_the_rows_go_to_json_and_back(rows, tmp_path):
    path = robustness.write_json(rows, tmp_path / "sub" / "rows.json")
    assert json.loads(path.read_text()) == [asdict(r) for r in rows]



# ---------------------------------------------------------------------------------------------
# The outage set
# ---------------------------------------------------------------------------------------------


def test_the_outage_set_is_every_combination_in_order():
    cases = robustness.outage_cases(["two-pillars", "forest"], winds=(0.5, 1.0),
                                    durations=(1.0, 3.0), fallback_names=("shift-then-lqr",
                                                                          "short-nmpc"))
    assert len(cases) == 2 * 2 * len(robustness.OUTAGE_DIRECTIONS) * 2 * 2 * 2
    assert len(set(cases)) == len(cases)
    assert [c.fallback for c in cases[:2]] == ["shift-then-lqr", "short-nmpc"]
    assert {c.scenario for c in cases[: len(cases) // 2]} == {"two-pillars"}
    # The full set: 4 lengths, 2 starts, 2 winds from 4 directions, every scenario.
    full = robustness.outage_cases()
    assert len(full) == 4 * 2 * 2 * 4 * len(robustness.scenarios.names())
    for case in full[:8]:
        wind = np.array(case.plant().wind.mean)
        assert np.linalg.norm(wind) == pytest.approx(case.wind)
        assert math.degrees(math.atan2(wind[1], wind[0])) % 360 == pytest.approx(case.direction)


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"scenario_names": ["nowhere"]}, "scenario"),
    ({"starts": ("soon",)}, r"start must be one of 'closest', 'before', 'random'"),
    ({"fallback_names": ("hope",)}, r"fallback must be one of 'shift-then-lqr'"),
    ({"durations": (0.0,)}, r"duration must be"),
])
def test_a_bad_outage_set_is_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        robustness.outage_cases(**kwargs)


def closest_at(result, t_close: float):
    """The flight displaced along +x, towards the pillar, furthest at t_close [s]: there it
    passes closest."""
    return by_distance(result, lambda t: np.maximum(0.0, 1.0 - np.abs(t - t_close)))


def test_an_outage_starts_at_the_closest_approach_before_it_or_at_random(hovering):
    flight = closest_at(hovering, 1.2)
    sample = int(np.argmin(np.abs(flight.solve_t - 1.2)))
    case = robustness.OutageCase("hover", 0.5, 0.0, 1.0, "closest", "shift-then-lqr")
    assert robustness._start_sample(case, flight, 10) == sample
    before = replace(case, start="before")
    assert robustness._start_sample(before, flight, 10) == sample - round(
        robustness.LEAD_TIME / flight.dt)
    starts = set()
    for direction in range(0, 360, 10):
        rand = replace(case, start="random", direction=float(direction))
        k = robustness._start_sample(rand, flight, 10)
        # The same outage for every fallback; inside the window.
        assert k == robustness._start_sample(replace(rand, fallback="short-nmpc"), flight, 10)
        t = flight.solve_t[k]
        assert robustness.RANDOM_START_WINDOW[0] <= t + 1e-9
        assert t <= flight.t[-1] - robustness.RANDOM_START_WINDOW[1] + 1e-9
        starts.add(k)
    # 3 s airborne from the start: the window, from 1 s in to 2 s before the end, is one sample.
    assert starts == {round(robustness.RANDOM_START_WINDOW[0] / flight.dt)}


def test_an_outage_row_fails_a_touch_of_the_pillar_or_the_floor(hovering):
    case = robustness.OutageCase("hover", 0.5, 0.0, 1.0, "closest", "shift-then-lqr")
    row = robustness._outage_row(case, hovering, 5, 10, [1e-3, 3e-3])
    assert row.passed and not row.collided and row.fallback_time == pytest.approx(2e-3)
    assert row.t_start == hovering.solve_t[5] and row.samples == 10
    inside = np.zeros((len(hovering.t), 3))
    inside[len(inside) // 2, :2] = np.array([PILLAR.cx, PILLAR.cy]) - hovering.target[:2]
    touched = robustness._outage_row(case, with_positions(hovering, inside), 5, 10, [])
    assert touched.collided and touched.min_clearance < 0 and not touched.passed
    states = hovering.states.copy()
    states[len(states) // 2, Z] = 0.0  # down on the floor in mid-flight
    floored = robustness._outage_row(case, replace(hovering, states=states), 5, 10, [])
    assert floored.floor_clearance == 0.0 and floored.collided and not floored.passed


@pytest.fixture(scope="module")
def two_winds():
    """Two groups of one outage each: the shortest outage at the closest approach."""
    return robustness.outage_cases(["two-pillars"], winds=(0.5,), directions=(0.0, 90.0),
                                   durations=(0.5,), starts=("closest",))


def timeless(rows):
    return [{k: v for k, v in asdict(r).items() if k != "fallback_time"} for r in rows]


def test_the_outage_set_in_worker_processes_is_the_serial_one_bit_for_bit(two_winds):
    serial = robustness.run_outages(two_winds, jobs=1, progress=False)
    parallel = robustness.run_outages(two_winds, jobs=2, progress=False)
    assert timeless(serial) == timeless(parallel)
    assert [(r.scenario, r.direction) for r in serial] == [(c.scenario, c.direction)
                                                          for c in two_winds]
    for row in serial:
        assert row.samples == 5 and row.fallback_samples == 5 and row.passed, row


def test_the_sweep_flies_a_moving_scenario_with_its_prediction_source():
    rows = robustness.run_sweep(["crossing-pillar"], steady=True, progress=False, jobs=1,
                                t_end=0.6)
    assert len(rows) == len(robustness.disturbances(True))
    assert all(not r.lost and r.min_clearance > 0 for r in rows)
