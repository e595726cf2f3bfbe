"""Tests of quadlab.simulate: the multi-rate closed loop and its log.

Every built-in scenario, flown with the defaults, must reach its target without touching an
obstacle (true clearance, not the buffered constraint). Failed solves are forced with a controller
that cuts IPOPT to one iteration on chosen samples; the loop must log them, fly the controller's
fallback (the previous plan advanced one sample, or hover thrust before any plan), record which
law flew, and recover. The loop's steps (the argument check, the sensor, one sample, the plant
steps) are tested one by one as well. Disturbances are checked against physics: a constant force
on a hovering vehicle gives a parabola, a heavier plant sags below the target.
"""

from __future__ import annotations

import logging
from dataclasses import fields, replace

import numpy as np
import pytest

from quadlab import scenarios
from quadlab import simulate as sim
from quadlab.dynamics import POS, VEL, VX, Z, hover_state, hover_thrust
from quadlab.nmpc import NMPC
from quadlab.params import MPCConfig, QuadParams
from quadlab.scenarios import Scenario
from quadlab.simulate import Plant, Push, SimResult, Wind, closed_loop, make_plant_step

DT_PLANT = MPCConfig().dt_plant
STEPS = MPCConfig().plant_steps
A_HOVER = hover_thrust(QuadParams())
CUT = {"ipopt.max_iter": 1}  # IPOPT stops after one iteration: Maximum_Iterations_Exceeded


def advanced(rows: np.ndarray) -> np.ndarray:
    """A plan one sample on: drop the first row, repeat the last."""
    return np.concatenate([rows[1:], rows[-1:]])


class Flaky:
    """A controller that hands the solves at chosen sample indices to a crippled twin.

    The twin has the same NLP structure, so warm starts pass between the two unchanged.
    """

    def __init__(self, good: NMPC, bad: NMPC, fail_at) -> None:
        self.good, self.bad, self.fail_at = good, bad, set(fail_at)
        self.calls = 0

    def solve(self, s0, s_ref, warm_start=None):
        solver = self.bad if self.calls in self.fail_at else self.good
        self.calls += 1
        return solver.solve(s0, s_ref, warm_start)

    def __getattr__(self, name):
        return getattr(self.good, name)


def fly(name: str, **kwargs) -> SimResult:
    sc = scenarios.get(name)
    return closed_loop(NMPC(obstacles=sc.obstacles), sc, **kwargs)


# -- every scenario, defaults -------------------------------------------------------------------


@pytest.fixture(scope="module", params=scenarios.names())
def flight(request) -> SimResult:
    return fly(request.param)


def test_every_scenario_reaches_its_target(flight):
    summary = flight.summary()
    assert summary.reached, summary
    assert summary.final_error < sim.REACH_POSITION_TOL


def test_true_clearance_stays_positive_at_every_plant_step(flight):
    clearance = flight.clearance()
    assert clearance.shape == flight.t.shape
    assert np.all(clearance > 0), (
        f"min clearance {clearance.min():.3f} m at t={flight.t[clearance.argmin()]:.2f} s"
    )
    assert not flight.summary().collided


def test_every_solve_succeeds_and_none_falls_back(flight):
    assert flight.success.all(), flight.failures()
    assert not flight.fallback.any()
    assert flight.law.tolist() == ["nmpc"] * len(flight.solve_t)
    assert flight.failures() == {}
    assert flight.summary().success_rate == 1.0


def test_log_is_multi_rate_and_consistent(flight):
    K, M = len(flight.t), len(flight.solve_t)
    assert np.allclose(flight.t, np.arange(K) * DT_PLANT)
    assert M == -(-(K - 1) // STEPS)  # one solve per started sample
    assert np.allclose(flight.solve_t, flight.t[::STEPS][:M])
    assert flight.predictions.shape == (M, MPCConfig().N + 1, 12)
    assert flight.planned_controls.shape == (M, MPCConfig().N, 4)
    # Without noise the NMPC sees the true state, and each plan starts there.
    assert np.array_equal(flight.measured, flight.states[::STEPS][:M])
    assert np.allclose(flight.predictions[:, 0], flight.measured)


def test_first_planned_thrust_is_held_for_a_sample(flight):
    held = np.repeat(flight.planned_controls[:, 0], STEPS, axis=0)[: len(flight.t) - 1]
    assert np.array_equal(flight.controls[:-1], held)
    # IPOPT may end a hair outside a bound (its bound_relax_factor).
    assert np.all((flight.controls >= -1e-6) & (flight.controls <= 15 + 1e-6))


def test_one_step_prediction_matches_the_plant_without_mismatch(flight):
    # Same model; the only difference is one RK4 step of 0.1 s against ten of 0.01 s.
    t_next, predicted = flight.one_step_predictions()
    idx = np.round(t_next / DT_PLANT).astype(int)
    inside = idx < len(flight.t)
    error = predicted[inside] - flight.states[idx[inside]]
    assert np.abs(error[:, POS]).max() < 2e-3
    assert np.abs(error[:, VEL]).max() < 2e-2


def test_save_load_round_trip_is_exact(flight, tmp_path):
    path = flight.save(tmp_path / "flight")
    assert path.suffix == ".npz" and path.is_file()
    back = SimResult.load(path)
    for f in fields(SimResult):
        a, b = getattr(flight, f.name), getattr(back, f.name)
        assert np.array_equal(a, b), f.name
        assert np.asarray(a).dtype == np.asarray(b).dtype, f.name
    assert back.summary() == flight.summary()


# -- forced solver failures ---------------------------------------------------------------------


@pytest.fixture(scope="module")
def two_pillar_pair():
    """two-pillars, its default NMPC and a twin cut to one IPOPT iteration."""
    sc = scenarios.get("two-pillars")
    return NMPC(obstacles=sc.obstacles), NMPC(obstacles=sc.obstacles, solver_options=CUT), sc


@pytest.fixture()
def failing_mid_flight(two_pillar_pair):
    """A fresh controller whose solves at samples 20, 21, 22 (t = 2.0-2.2 s) fail."""
    good, bad, sc = two_pillar_pair
    return Flaky(good, bad, fail_at={20, 21, 22}), sc


def test_failed_solves_are_logged_survived_and_recovered(failing_mid_flight, caplog):
    controller, sc = failing_mid_flight
    with caplog.at_level(logging.WARNING, logger="quadlab.simulate"):
        result = closed_loop(controller, sc)
    failed = np.flatnonzero(~result.success)
    assert failed.tolist() == [20, 21, 22]
    assert np.array_equal(result.fallback, ~result.success)
    assert np.flatnonzero(result.law != "nmpc").tolist() == [20, 21, 22]
    assert set(result.law[failed]) == {"shifted"}
    assert set(result.status[failed]) == {"Maximum_Iterations_Exceeded"}
    assert result.failures() == {"Maximum_Iterations_Exceeded": 3}
    messages = [r.getMessage() for r in caplog.records if "solve failed" in r.getMessage()]
    assert len(messages) == 3
    assert all(
        "Maximum_Iterations_Exceeded" in m and "shifted previous plan" in m for m in messages
    )
    assert messages[0].startswith("t=2.00 s")
    # The flight goes on: later solves succeed, and it still arrives without a collision.
    assert result.success[23:].all()
    summary = result.summary()
    assert summary.n_fallbacks == 3 and summary.success_rate == pytest.approx(
        1 - 3 / summary.n_solves
    )
    assert summary.reached and not summary.collided


def test_fallback_flies_the_shifted_previous_plan(failing_mid_flight):
    controller, sc = failing_mid_flight
    result = closed_loop(controller, sc, t_end=2.6)
    plan = result.planned_controls
    for i in (20, 21, 22):
        assert np.array_equal(plan[i], advanced(plan[i - 1]))
        assert np.array_equal(result.predictions[i], advanced(result.predictions[i - 1]))
    # So the thrusts of samples 20-22 are the 2nd, 3rd and 4th of the last good plan (19).
    for j, i in enumerate((20, 21, 22), start=1):
        rows = result.controls[i * STEPS : (i + 1) * STEPS]
        assert np.array_equal(rows, np.tile(plan[19][j], (STEPS, 1)))


def test_failure_before_any_plan_holds_hover_thrust_then_recovers(caplog):
    sc = scenarios.get("three-pillars")
    controller = Flaky(
        NMPC(obstacles=sc.obstacles), NMPC(obstacles=sc.obstacles, solver_options=CUT), {0, 1}
    )
    with caplog.at_level(logging.WARNING, logger="quadlab.simulate"):
        result = closed_loop(controller, sc, t_end=1.0)
    assert result.fallback[:2].all() and result.success[2:].all()
    assert result.law[:2].tolist() == ["hold", "hold"] and set(result.law[2:]) == {"nmpc"}
    assert np.allclose(result.controls[: 2 * STEPS], A_HOVER)
    assert sum("no plan yet" in r.getMessage() for r in caplog.records) == 2
    # Hovering at the start for 0.2 s leaves the vehicle where it was.
    assert np.allclose(result.states[2 * STEPS], sc.start, atol=1e-9)
    assert result.states[-1][Z] > sc.start[Z] + 0.1


def test_a_flight_where_every_solve_fails_goes_on_to_the_end(caplog):
    sc = scenarios.get("two-pillars")
    with caplog.at_level(logging.WARNING, logger="quadlab.simulate"):
        result = closed_loop(NMPC(obstacles=sc.obstacles, solver_options=CUT), sc, t_end=1.0)
    assert len(result.t) == round(1.0 / DT_PLANT) + 1
    assert not result.success.any() and result.fallback.all()
    assert result.law.tolist() == ["hold"] * 10  # never a plan to advance
    assert result.summary().success_rate == 0.0 and result.summary().n_fallbacks == 10
    assert np.all(np.isfinite(result.states))
    assert len([r for r in caplog.records if "solve failed" in r.getMessage()]) == 10


def test_give_up_after_ends_a_lost_flight(caplog):
    sc = scenarios.get("two-pillars")
    lost = NMPC(obstacles=sc.obstacles, solver_options=CUT)
    with caplog.at_level(logging.ERROR, logger="quadlab.simulate"):
        result = closed_loop(lost, sc, give_up_after=3)
    # Solves at 0.0, 0.1 and 0.2 s fail; the flight ends at the third, before flying on.
    assert len(result.solve_t) == 3 and np.isclose(result.t[-1], 0.2)
    assert result.states.shape == (21, 12) and result.controls.shape == (21, 4)
    assert any("3 failed solves in a row" in r.getMessage() for r in caplog.records)


def test_give_up_after_counts_only_failures_in_a_row(two_pillar_pair):
    good, bad, sc = two_pillar_pair
    flaky = Flaky(good, bad, fail_at={2, 3, 5, 6})
    result = closed_loop(flaky, sc, t_end=1.0, give_up_after=3)
    assert len(result.solve_t) == 10 and result.fallback.sum() == 4


class NonFinitePlan:
    """Wraps an NMPC; its solves on chosen samples report success but carry a NaN thrust."""

    def __init__(self, nmpc: NMPC, bad_at) -> None:
        self.nmpc, self.bad_at, self.calls = nmpc, set(bad_at), 0

    def solve(self, s0, s_ref, warm_start=None):
        sol = self.nmpc.solve(s0, s_ref, warm_start)
        if self.calls in self.bad_at:
            sol = replace(sol, U=np.full_like(sol.U, np.nan))
        self.calls += 1
        return sol

    def __getattr__(self, name):
        return getattr(self.nmpc, name)


def test_a_successful_solve_with_a_nan_plan_is_not_flown():
    sc = scenarios.get("two-pillars")
    result = closed_loop(NonFinitePlan(NMPC(obstacles=sc.obstacles), {3}), sc, t_end=0.6)
    assert result.success.all()
    assert result.fallback.tolist() == [False, False, False, True, False, False]
    assert result.law[3] == "shifted"
    assert np.array_equal(result.controls[3 * STEPS], result.planned_controls[2][1])
    assert np.all(np.isfinite(result.controls)) and np.all(np.isfinite(result.states))


def test_a_plant_state_that_stops_being_finite_ends_the_flight(monkeypatch, caplog):
    real = make_plant_step(Plant(), DT_PLANT)
    calls = {"n": 0}

    def blows_up_at_step_25(s, u):
        calls["n"] += 1
        return real(s, u) if calls["n"] < 25 else np.full(12, np.nan)

    monkeypatch.setattr(sim, "make_plant_step", lambda plant, dt: blows_up_at_step_25)
    sc = scenarios.get("two-pillars")
    with caplog.at_level(logging.ERROR, logger="quadlab.simulate"):
        result = closed_loop(NMPC(obstacles=sc.obstacles), sc, t_end=1.0)
    assert len(result.t) == 25 and result.states.shape == (25, 12)
    assert np.all(np.isfinite(result.states)) and len(result.solve_t) == 3
    assert any("no longer finite" in r.getMessage() for r in caplog.records)
    assert not result.summary().reached


# -- disturbances, mismatch, noise, determinism ------------------------------------------------


def test_constant_force_on_a_hovering_plant_gives_a_parabola():
    # Hover thrust cancels gravity, so x'' = F/m exactly; RK4 integrates a quadratic exactly.
    force, m, steps = 0.3, QuadParams().m, 100
    step = make_plant_step(Plant(wind=Wind(mean=(force, 0.0, 0.0))), DT_PLANT)
    s = hover_state(0.0, 0.0, 1.0)
    u = np.r_[np.full(4, A_HOVER), force, 0.0, 0.0]
    for _ in range(steps):
        s = np.asarray(step(s, u)).ravel()
    t = steps * DT_PLANT
    assert s[0] == pytest.approx(0.5 * force / m * t**2, rel=1e-9)
    assert s[VX] == pytest.approx(force / m * t, rel=1e-9)
    assert s[Z] == pytest.approx(1.0, abs=1e-12)


def test_wind_gusts_are_seeded_and_held_for_a_period():
    t = np.arange(301) * DT_PLANT
    wind = Wind(mean=(0.1, -0.2, 0.0), gust_std=0.5, gust_period=0.5, seed=7)
    f = wind.forces(t)
    assert f.shape == (301, 3)
    assert np.array_equal(f, replace(wind).forces(t))
    assert not np.array_equal(f, replace(wind, seed=8).forces(t))
    slots = np.unique(f, axis=0)
    assert len(slots) == 7  # 3 s in 0.5 s gusts, plus the one that starts at t = 3 s
    assert np.array_equal(f[:50], np.tile(f[0], (50, 1))) and not np.array_equal(f[49], f[50])
    assert np.allclose(Wind(mean=(0.1, -0.2, 0.0)).forces(t), [0.1, -0.2, 0.0])


def test_wind_gust_statistics_match_their_parameters():
    f = Wind(mean=(1.0, 0.0, -0.5), gust_std=0.3, gust_period=1.0, seed=1).forces(np.arange(4000.0))
    assert np.allclose(f.mean(axis=0), (1.0, 0.0, -0.5), atol=0.03)
    assert np.allclose(f.std(axis=0), 0.3, rtol=0.06)


def test_push_acts_on_the_steps_that_start_inside_its_window():
    t = np.arange(101) * DT_PLANT
    f = Push(force=(0.0, 2.0, 0.0), t_start=0.3, duration=0.2).forces(t)
    on = np.flatnonzero(f[:, 1])
    assert on.tolist() == list(range(30, 50))
    assert np.all(f[on] == (0.0, 2.0, 0.0))
    both = Plant(wind=Wind(mean=(0.5, 0.0, 0.0)), push=Push((0.0, 2.0, 0.0), 0.3, 0.2))
    assert np.allclose(both.disturbance(t), f + np.array([0.5, 0.0, 0.0]))


def test_heavier_plant_settles_below_the_target_lighter_above():
    # No integral action: the hover-thrust reference is the model's, so a mass error leaves a
    # steady height offset whose sign follows the error.
    sc = scenarios.get("two-pillars")
    controller = NMPC(obstacles=sc.obstacles)
    dz = {}
    for mass in (0.9, 1.1):
        plant = Plant(params=QuadParams().scaled(mass=mass))
        result = closed_loop(controller, sc, plant=plant)
        dz[mass] = result.states[-1][Z] - sc.target[Z]
        assert result.summary().min_clearance > 0
    assert dz[1.1] < -0.005 and dz[0.9] > 0.005


def test_mismatch_shows_in_the_one_step_prediction_error():
    sc = scenarios.get("two-pillars")
    controller = NMPC(obstacles=sc.obstacles)

    def worst_z_error(plant):
        result = closed_loop(controller, sc, t_end=2.0, plant=plant)
        t_next, predicted = result.one_step_predictions()
        idx = np.round(t_next / DT_PLANT).astype(int)[:-1]
        return np.abs(predicted[:-1, Z] - result.states[idx, Z]).max()

    assert worst_z_error(Plant(params=QuadParams().scaled(mass=1.2))) > 3 * worst_z_error(None)


def test_noise_is_what_the_nmpc_sees_not_what_the_plant_does():
    sc = scenarios.get("two-pillars")
    std = np.r_[np.full(3, 0.01), np.full(9, 0.0)]
    plant = Plant(noise_std=tuple(std), noise_seed=3)
    result = closed_loop(NMPC(obstacles=sc.obstacles), sc, t_end=3.0, plant=plant)
    noise = result.measured - result.states[::STEPS][: len(result.measured)]
    assert np.all(noise[:, 3:] == 0) and np.all(noise[:, :3] != 0)
    assert 0.005 < noise[:, :3].std() < 0.02
    ok = result.success
    assert np.allclose(result.predictions[ok, 0], result.measured[ok])


def test_same_inputs_give_bit_identical_results():
    sc = scenarios.get("three-pillars")
    plant = Plant(
        params=QuadParams().scaled(mass=1.1, inertia=1.2),
        wind=Wind(mean=(0.2, 0.0, 0.0), gust_std=0.2, gust_period=0.3, seed=5),
        noise_std=0.002,
        noise_seed=9,
        push=Push((0.0, 0.5, 0.0), 1.0, 0.2),
    )
    runs = [closed_loop(NMPC(obstacles=sc.obstacles), sc, t_end=2.5, plant=plant) for _ in range(2)]
    for f in fields(SimResult):
        if f.name != "solve_time":
            assert np.array_equal(getattr(runs[0], f.name), getattr(runs[1], f.name)), f.name
    other = closed_loop(
        NMPC(obstacles=sc.obstacles), sc, t_end=2.5, plant=replace(plant, noise_seed=10)
    )
    assert not np.array_equal(other.states, runs[0].states)


# -- bad arguments ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def plain():
    return NMPC()


START_AT_REST = Scenario("empty", (), hover_state(0, 0, 1), hover_state(1, 0, 1), 2.0)


@pytest.mark.parametrize("dt_plant", [0.03, 0.04, 0.15, 0.07])
def test_dt_not_a_multiple_of_dt_plant_raises(plain, dt_plant):
    with pytest.raises(ValueError, match=r"whole multiple of dt_plant"):
        closed_loop(plain, START_AT_REST, dt_plant=dt_plant)


@pytest.mark.parametrize(
    ("t_end", "pattern"),
    [
        (0.0, r"t_end must be > 0, got 0\.0"),
        (-1.0, r"t_end must be > 0, got -1\.0"),
        (float("nan"), r"t_end must be finite, got nan"),
        (float("inf"), r"t_end must be finite, got inf"),
        ("5", r"t_end must be a real number, got '5'"),
        (True, r"t_end must be a real number, got True"),
    ],
)
def test_t_end_must_be_positive_seconds(plain, t_end, pattern):
    with pytest.raises(ValueError, match=pattern):
        closed_loop(plain, START_AT_REST, t_end=t_end)


def test_t_end_below_one_plant_step_raises(plain):
    with pytest.raises(ValueError, match=r"t_end = 0.001 s is shorter than one plant step"):
        closed_loop(plain, START_AT_REST, t_end=0.001)


def test_a_short_flight_accepts_numpy_times(plain):
    result = closed_loop(plain, START_AT_REST, t_end=np.float32(0.25), dt_plant=np.float64(0.01))
    assert len(result.t) == 26 and len(result.solve_t) == 3


def test_a_controller_without_a_fallback_is_refused():
    class NoFallback:
        def __init__(self, nmpc):
            self.solve, self.next_warm_start = nmpc.solve, nmpc.next_warm_start
            self.dt, self.N, self.params, self.config = nmpc.dt, nmpc.N, nmpc.params, nmpc.config

    with pytest.raises(ValueError, match=r"provide \['fallback'\], got NoFallback"):
        closed_loop(NoFallback(NMPC()), START_AT_REST)


# -- the loop's steps, one at a time ---------------------------------------------------------


def test_the_run_check_fills_in_the_defaults_and_counts_the_steps(plain):
    run = sim._check_run(plain, START_AT_REST, 0.25, None, None, None)
    assert run.dt_plant == DT_PLANT and run.steps_per_solve == 10 and run.n_steps == 25
    assert run.plant == Plant(params=plain.params) and run.give_up_after is None
    assert np.allclose(run.times, np.linspace(0.0, 0.25, 26))
    named = sim._check_run(plain, "two-pillars", None, 0.02, None, 2)
    assert named.scenario == scenarios.get("two-pillars")
    assert named.steps_per_solve == 5 and named.give_up_after == 2
    assert named.n_steps == round(named.scenario.t_end / 0.02)


def test_the_sensor_adds_seeded_noise_of_the_plants_size():
    s = hover_state(1.0, 2.0, 3.0)
    std = np.r_[np.full(3, 0.1), np.zeros(9)]
    plant = Plant(noise_std=tuple(std), noise_seed=4)
    draws = np.random.default_rng(4).standard_normal((2, 12))
    sensor = sim._Sensor(plant)
    assert np.array_equal(sensor.measure(s), s + std * draws[0])
    assert np.array_equal(sensor.measure(s), s + std * draws[1])  # a fresh draw per call
    assert np.array_equal(sim._Sensor(Plant()).measure(s), s)


def test_a_usable_solve_is_flown_as_it_is(two_pillar_pair):
    good, _, sc = two_pillar_pair
    sol, plan = sim._solve_or_fall_back(good, sc.start, sc.target, None, None, 0.0)
    assert sol.success and plan is sol and plan.law == "nmpc"
    assert np.allclose(plan.X[0], sc.start)


def test_a_failed_sample_flies_the_previous_plan_one_sample_on(two_pillar_pair, caplog):
    good, bad, sc = two_pillar_pair
    previous = good.solve(sc.start, sc.target)
    measured = previous.X[1]
    with caplog.at_level(logging.WARNING, logger="quadlab.simulate"):
        sol, plan = sim._solve_or_fall_back(
            bad, measured, sc.target, previous, good.next_warm_start(previous), 0.1
        )
    assert not sol.success and sol.status == "Maximum_Iterations_Exceeded"
    assert plan.law == "shifted"
    assert np.array_equal(plan.U, advanced(previous.U))
    assert np.array_equal(plan.X, advanced(previous.X))
    assert "t=0.10 s: solve failed (Maximum_Iterations_Exceeded)" in caplog.text
    # The next solve starts from the advanced plan as it is: it is not shifted twice.
    warm = good.next_warm_start(plan)
    assert np.array_equal(warm.W, plan.W)


def test_a_failed_sample_before_any_plan_holds_hover_thrust(two_pillar_pair):
    _, bad, sc = two_pillar_pair
    sol, plan = sim._solve_or_fall_back(bad, sc.start, sc.target, None, None, 0.0)
    assert not sol.success and plan.law == "hold"
    assert plan.U.shape == (bad.N, 4) and np.all(plan.U == A_HOVER)
    assert np.array_equal(plan.X, np.tile(sc.start, (bad.N + 1, 1)))
    assert bad.next_warm_start(plan) is None  # the next solve starts cold


def test_each_hold_holds_at_its_own_measurement():
    # A second failure without a plan is a new hold at the new measurement, not the old hold
    # advanced; the noise makes the two measurements differ.
    sc = scenarios.get("three-pillars")
    controller = Flaky(
        NMPC(obstacles=sc.obstacles), NMPC(obstacles=sc.obstacles, solver_options=CUT), {0, 1}
    )
    plant = Plant(noise_std=0.001, noise_seed=1)
    result = closed_loop(controller, sc, t_end=0.3, plant=plant)
    assert result.law.tolist() == ["hold", "hold", "nmpc"]
    assert not np.array_equal(result.measured[0], result.measured[1])
    N = MPCConfig().N
    for i in (0, 1):
        assert np.array_equal(result.predictions[i], np.tile(result.measured[i], (N + 1, 1)))
        assert np.all(result.planned_controls[i] == A_HOVER)


def test_plant_steps_hold_the_thrust_and_stop_at_a_non_finite_state(plain):
    run = sim._check_run(plain, START_AT_REST, 0.1, None, None, None)
    record = sim._FlightLog(run)
    step = make_plant_step(run.plant, DT_PLANT)
    calls = []

    def blows_up_at_the_fourth(s, u):
        calls.append(np.asarray(u).ravel())
        return np.full(12, np.nan) if len(calls) == 4 else step(s, u)

    push = np.tile([0.0, 0.1, 0.0], (11, 1))
    a = np.full(4, A_HOVER)

    class Bar:
        n = 0

        def update(self, k):
            self.n += k

    bar = Bar()
    assert sim._plant_steps(blows_up_at_the_fourth, record, push, a, 0, 10, bar) == 3
    assert bar.n == 4 and np.array_equal(record.controls[:4], np.tile(a, (4, 1)))
    assert np.array_equal(calls[0], np.r_[a, 0.0, 0.1, 0.0])  # thrusts, then the disturbance
    assert np.all(np.isfinite(record.states[:4])) and np.all(record.states[4:] == 0)
    fresh = sim._FlightLog(run)
    assert sim._plant_steps(step, fresh, push, a, 0, 10, Bar()) is None
    assert np.all(np.isfinite(fresh.states))


def test_a_result_saved_without_law_or_max_slack_loads_with_none(flight, tmp_path):
    path = flight.save(tmp_path / "full")
    with np.load(path) as data:
        kept = {k: data[k] for k in data.files if k not in ("law", "max_slack")}
    np.savez(tmp_path / "older.npz", **kept)
    back = SimResult.load(tmp_path / "older.npz")
    assert back.law is None and back.max_slack is None
    assert np.array_equal(back.fallback, flight.fallback)
