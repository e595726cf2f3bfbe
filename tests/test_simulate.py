"""Tests of quadlab.simulate: the multi-rate closed loop and its log.

Every built-in scenario, flown with the defaults (the EKF, the target correction, the hold
weights), must reach its target without touching an obstacle (true clearance, not the buffered
constraint). Failed solves are forced with a controller that cuts IPOPT to one iteration on
chosen samples; the loop must log them, fly the controller's fallback (the previous plan
advanced one sample for at most three samples, then the LQR at hover, which is also the law
before any plan), record which law flew, and recover. The floor is an obstacle: a fall through
it after take-off ends the flight as a crash, while a plant resting on it before take-off is
carried. The loop's steps (the argument check, the sensor, one sample, the plant steps) are
tested one by one as well. Disturbances are checked against physics: a constant force on a
hovering vehicle gives a parabola; the nominal loop (``estimator=None``) leaves a heavier plant
below the target, while the default loop is offset-free under steady wind and mass errors.
"""

from __future__ import annotations

import logging
from dataclasses import fields, replace

import numpy as np
import pytest

from quadlab import scenarios
from quadlab import simulate as sim
from quadlab.dynamics import (
    PHI,
    POS,
    PSI,
    THETA,
    VEL,
    VX,
    VZ,
    Z,
    hover_state,
    hover_thrust,
    make_dynamics,
)
from quadlab.estimation import steady_target
from quadlab.integrators import make_rk4
from quadlab.lqr import hover_lqr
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


def lqr_hold_point(s: np.ndarray, s_ref: np.ndarray) -> np.ndarray:
    """Where the LQR fallback holds, as documented: the position where it took over (not
    below the floor) and its heading, at rest, with the steady tilt of s_ref."""
    hold = np.zeros(12)
    hold[POS] = s[POS]
    hold[Z] = max(s[Z], 0.0)
    hold[PHI], hold[THETA], hold[PSI] = s_ref[PHI], s_ref[THETA], s[PSI]
    return hold


def model_step(params: QuadParams, dt: float):
    """The prediction model's RK4 step ``(s, [a; d]) -> s_next`` over dt, built here."""
    return make_rk4(make_dynamics(params, disturbance=True), dt)


class Flaky:
    """A controller that hands the solves at chosen sample indices to a crippled twin.

    The twin has the same NLP structure, so warm starts pass between the two unchanged.
    """

    def __init__(self, good: NMPC, bad: NMPC, fail_at) -> None:
        self.good, self.bad, self.fail_at = good, bad, set(fail_at)
        self.calls = 0

    def solve(self, s0, s_ref, warm_start=None, **kwargs):
        solver = self.bad if self.calls in self.fail_at else self.good
        self.calls += 1
        return solver.solve(s0, s_ref, warm_start, **kwargs)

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
    assert flight.estimated.shape == (M, 12) and flight.disturbance.shape == (M, 3)
    assert flight.ending == "completed"
    # Without noise the sensor reads the true state; each plan starts at the estimate.
    assert np.array_equal(flight.measured, flight.states[::STEPS][:M])
    assert np.allclose(flight.predictions[:, 0], flight.estimated, rtol=0, atol=1e-9)
    # The estimator starts at take-off: until then the controller plans from the measurement
    # with d = 0. After it, with no disturbance, the estimate stays on the true state and d
    # near 0 (the plant's ten RK4 steps and the model's one differ by ~1e-6 per sample).
    grounded = flight.measured[:, Z] <= sim.TAKE_OFF_HEIGHT
    first_air = int(np.argmin(grounded))
    assert grounded[0] and not grounded[first_air] and grounded[:first_air].all()
    assert np.array_equal(flight.estimated[: first_air + 1], flight.measured[: first_air + 1])
    assert np.all(flight.disturbance[: first_air + 1] == 0)
    error = flight.estimated - flight.measured
    assert np.abs(error[:, POS]).max() < 1e-4 and np.abs(error).max() < 1e-3
    assert 0 < np.abs(flight.disturbance).max() < 0.02  # N, against 4.9 N of weight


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


def test_failure_before_any_plan_flies_the_lqr_at_the_start_then_recovers(caplog):
    sc = scenarios.get("three-pillars")
    controller = Flaky(
        NMPC(obstacles=sc.obstacles), NMPC(obstacles=sc.obstacles, solver_options=CUT), {0, 1}
    )
    with caplog.at_level(logging.WARNING, logger="quadlab.simulate"):
        result = closed_loop(controller, sc, t_end=1.0)
    assert result.fallback[:2].all() and result.success[2:].all()
    assert result.law[:2].tolist() == ["lqr", "lqr"] and set(result.law[2:]) == {"nmpc"}
    # With no plan to shift, the LQR holds the start; at its hold point it gives its trim,
    # hover thrust (no estimate before take-off).
    assert np.array_equal(lqr_hold_point(sc.start, sc.target), sc.start)
    assert np.allclose(result.controls[: 2 * STEPS], A_HOVER, rtol=0, atol=1e-12)
    assert sum("flying the lqr fallback" in r.getMessage() for r in caplog.records) == 2
    # Hovering at the start for 0.2 s leaves the vehicle where it was.
    assert np.allclose(result.states[2 * STEPS], sc.start, atol=1e-9)
    assert result.states[-1][Z] > sc.start[Z] + 0.1


def test_a_flight_where_every_solve_fails_goes_on_to_the_end(caplog):
    sc = scenarios.get("two-pillars")
    with caplog.at_level(logging.WARNING, logger="quadlab.simulate"):
        result = closed_loop(NMPC(obstacles=sc.obstacles, solver_options=CUT), sc, t_end=1.0)
    assert len(result.t) == round(1.0 / DT_PLANT) + 1
    assert not result.success.any() and result.fallback.all()
    assert result.law.tolist() == ["lqr"] * 10  # never a plan to advance
    assert result.summary().success_rate == 0.0 and result.summary().n_fallbacks == 10
    assert np.all(np.isfinite(result.states)) and result.ending == "completed"
    # The LQR holds the vehicle at its start, on the floor.
    assert np.allclose(result.states, sc.start, atol=1e-9)
    assert not result.summary().crashed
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

    def solve(self, s0, s_ref, warm_start=None, **kwargs):
        sol = self.nmpc.solve(s0, s_ref, warm_start, **kwargs)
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


def test_a_run_of_failures_ends_in_the_lqr_and_recovers(two_pillar_pair, caplog):
    # Ten failed solves in a row mid-flight (t = 1.0-1.9 s, at speed) under a steady wind, so
    # that the estimate d and the steady thrusts it implies are not zero.
    good, bad, sc = two_pillar_pair
    first, last = 10, 19
    plant = Plant(wind=Wind(mean=(0.5, 0.0, 0.0)))
    with caplog.at_level(logging.WARNING, logger="quadlab.simulate"):
        result = closed_loop(Flaky(good, bad, range(first, last + 1)), sc, plant=plant)
    law = result.law.tolist()
    # The shifted plan flies for three samples, then the LQR, and the NMPC as soon as a solve
    # succeeds again.
    assert law[:first] == ["nmpc"] * first
    assert law[first : first + 3] == ["shifted"] * 3
    assert law[first + 3 : last + 1] == ["lqr"] * (last - first - 2)
    assert set(law[last + 1 :]) == {"nmpc"} and result.success[last + 1 :].all()
    assert np.flatnonzero(~result.success).tolist() == list(range(first, last + 1))
    assert sum("lqr fallback" in r.getMessage() for r in caplog.records) == last - first - 2
    for i in range(first, first + 3):
        assert np.array_equal(result.planned_controls[i], advanced(result.planned_controls[i - 1]))
    # Each LQR sample's first thrust, recomputed: the law at hover follows what is left of the
    # last good plan (the shifted plan of the sample before, advanced once more per sample),
    # its node and its thrust as the reference and the trim, while the plan lasts.
    took_over = first + 3
    track_X = advanced(result.predictions[took_over - 1])
    track_U = advanced(result.planned_controls[took_over - 1])
    s_ref, _ = steady_target(sc.target, result.disturbance[took_over], good.params)
    hold = lqr_hold_point(track_X[-1], s_ref)
    lqr = hover_lqr(good.params, good.config, psi=hold[PSI])
    step = model_step(good.params, good.dt)
    for j, i in enumerate(range(took_over, last + 1)):
        s, d = result.estimated[i], result.disturbance[i]
        assert 4 + j < good.N  # the tracked plan still has nodes of its own
        expected = lqr.control(s, track_X[0], track_U[0])
        assert np.allclose(result.planned_controls[i][0], expected, rtol=0, atol=1e-12), i
        assert np.array_equal(result.controls[i * STEPS], result.planned_controls[i][0])
        predicted = np.asarray(step(s, np.r_[expected, d])).ravel()
        assert np.allclose(result.predictions[i][1], predicted, rtol=0, atol=1e-9), i
        # The vehicle stays close to the node the plan had for it.
        assert np.linalg.norm(result.states[i * STEPS][:3] - track_X[0][:3]) < 0.3, i
        track_X, track_U = advanced(track_X), advanced(track_U)
    assert np.linalg.norm(result.disturbance[took_over] - (0.5, 0.0, 0.0)) < 0.05
    summary = result.summary()
    assert result.ending == "completed" and not summary.crashed and not summary.lost
    assert summary.reached and not summary.collided, summary
    assert summary.n_fallbacks == last - first + 1


class CutsThrust:
    """Wraps an NMPC; from the first sample above ``height`` [m] on, its plans have no thrust."""

    def __init__(self, nmpc: NMPC, height: float) -> None:
        self.nmpc, self.height = nmpc, height
        self.cut_at: int | None = None
        self.calls = 0

    def solve(self, s0, s_ref, warm_start=None, **kwargs):
        sol = self.nmpc.solve(s0, s_ref, warm_start, **kwargs)
        if self.cut_at is None and s0[Z] > self.height:
            self.cut_at = self.calls
        self.calls += 1
        return sol if self.cut_at is None else replace(sol, U=np.zeros_like(sol.U))

    def __getattr__(self, name):
        return getattr(self.nmpc, name)


def test_a_fall_through_the_floor_is_a_crash_that_ends_the_flight(caplog):
    sc = scenarios.get("two-pillars")
    controller = CutsThrust(NMPC(obstacles=sc.obstacles), height=0.5)
    with caplog.at_level(logging.ERROR, logger="quadlab.simulate"):
        result = closed_loop(controller, sc, t_end=4.0)
    # Without thrust the vehicle falls at g (no drag): z(t) = z0 + vz0 t - g t^2 / 2 from the
    # cut on, and the flight ends at the first plant step below the floor.
    k0 = controller.cut_at * STEPS
    z0, vz0, g = result.states[k0, Z], result.states[k0, VZ], QuadParams().g
    assert z0 > 0.5 and controller.cut_at > 0
    t = result.t[k0:] - result.t[k0]
    assert np.allclose(result.states[k0:, Z], z0 + vz0 * t - g * t**2 / 2, rtol=0, atol=1e-9)
    t_floor = (vz0 + np.sqrt(vz0**2 + 2 * g * z0)) / g
    assert len(result.t) == k0 + int(np.floor(t_floor / DT_PLANT)) + 2
    assert result.states[-1][Z] < 0 <= result.states[-2][Z]
    assert result.t[-1] < 4.0 and len(result.solve_t) < 40
    assert result.ending == "floor"
    assert any("hit the floor" in r.getMessage() for r in caplog.records)
    summary = result.summary()
    assert summary.crashed and summary.collided and summary.lost and not summary.reached
    assert summary.min_clearance > 0  # it missed the pillars: the floor alone is the crash
    assert "LOST" in str(summary)


def test_a_plant_too_heavy_to_take_off_rests_on_the_floor_and_has_not_crashed():
    # 15 times the mass weighs 73.6 N; the four rotors give 60 N at most.
    sc = scenarios.get("two-pillars")
    heavy = Plant(params=QuadParams().scaled(mass=15.0))
    result = closed_loop(NMPC(obstacles=sc.obstacles), sc, t_end=2.0, plant=heavy)
    assert result.ending == "completed" and len(result.t) == 201
    # Without the floor it would sink at once; the floor carries it for the whole flight.
    step = make_plant_step(heavy, DT_PLANT)
    assert np.asarray(step(sc.start, np.r_[result.controls[0], 0.0, 0.0, 0.0])).ravel()[Z] < 0
    assert np.all(result.states[:, Z] == 0) and np.all(result.states[:, VZ] == 0)
    summary = result.summary()
    assert not summary.crashed and not summary.lost and not summary.reached
    # On the floor only a missing thrust is visible: the estimate points down, never up or
    # sideways, and it grows towards the real deficit of weight the model does not know.
    d = result.disturbance
    assert np.all(d[:, :2] == 0) and np.all(d[:, 2] <= 0)
    assert d[-1, 2] < d[5, 2] < 0
    assert np.array_equal(result.estimated, result.measured)


def test_a_plant_twice_as_heavy_takes_off_and_reaches_its_target():
    # Its weight is 9.8 N against the model's 4.9 N: only an estimate on the floor, which sees
    # the missing thrust, lets the controller lift it off.
    sc = scenarios.get("two-pillars")
    result = closed_loop(
        NMPC(obstacles=sc.obstacles), sc, plant=Plant(params=QuadParams().scaled(mass=2.0))
    )
    summary = result.summary()
    assert not summary.lost and not summary.collided
    assert summary.final_error < 0.05
    np.testing.assert_allclose(
        result.disturbance[-1, 2], -QuadParams().m * QuadParams().g, rtol=0.02
    )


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


def test_nominal_loop_leaves_a_heavier_plant_below_the_target_a_lighter_above():
    # The nominal loop has no integral action: the hover-thrust reference is the model's, so a
    # mass error leaves a steady height offset whose sign follows the error.
    sc = scenarios.get("two-pillars")
    controller = NMPC(obstacles=sc.obstacles)
    dz = {}
    for mass in (0.9, 1.1):
        plant = Plant(params=QuadParams().scaled(mass=mass))
        result = closed_loop(controller, sc, plant=plant, estimator=None)
        dz[mass] = result.states[-1][Z] - sc.target[Z]
        assert result.summary().min_clearance > 0
    assert dz[1.1] < -0.005 and dz[0.9] > 0.005


def test_mismatch_shows_in_the_one_step_prediction_error_until_the_estimate_learns_it():
    sc = scenarios.get("two-pillars")
    controller = NMPC(obstacles=sc.obstacles)
    heavier = Plant(params=QuadParams().scaled(mass=1.2))

    def z_errors(plant, estimator):
        """Worst one-step z prediction error [m] over the flight, and over its last 0.5 s."""
        result = closed_loop(controller, sc, t_end=3.0, plant=plant, estimator=estimator)
        t_next, predicted = result.one_step_predictions()
        idx = np.round(t_next / DT_PLANT).astype(int)[:-1]
        error = np.abs(predicted[:-1, Z] - result.states[idx, Z])
        return error.max(), error[t_next[:-1] > 2.5].max()

    nominal, nominal_late = z_errors(heavier, None)
    assert nominal > 3 * z_errors(None, None)[0]
    # The nominal model never learns the missing weight; the EKF's d does, and the predictions
    # of the corrected model fit the heavier plant again.
    assert nominal_late > 5e-3
    assert z_errors(heavier, "ekf")[1] < 0.1 * nominal_late


@pytest.mark.parametrize("estimator", [None, "ekf"])
def test_noise_is_what_the_nmpc_sees_not_what_the_plant_does(estimator):
    sc = scenarios.get("two-pillars")
    std = np.r_[np.full(3, 0.01), np.full(9, 0.0)]
    plant = Plant(noise_std=tuple(std), noise_seed=3)
    nmpc = NMPC(obstacles=sc.obstacles)
    result = closed_loop(nmpc, sc, t_end=3.0, plant=plant, estimator=estimator)
    truth = result.states[::STEPS][: len(result.measured)]
    noise = result.measured - truth
    assert np.all(noise[:, 3:] == 0) and np.all(noise[:, :3] != 0)
    assert 0.005 < noise[:, :3].std() < 0.02
    ok = result.success
    # The plans start where the controller believes the vehicle is.
    assert np.allclose(result.predictions[ok, 0], result.estimated[ok], rtol=0, atol=1e-9)
    if estimator is None:
        assert np.array_equal(result.estimated, result.measured)
        return
    # Once airborne, the EKF filters the position noise: its estimate sits closer to the truth.
    filtered = np.flatnonzero(np.any(result.estimated != result.measured, axis=1))
    assert filtered.size > 0.7 * len(truth)
    estimate_error = (result.estimated - truth)[filtered, :3].std()
    assert estimate_error < 0.7 * noise[filtered, :3].std()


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
    # The default loop: the estimator and the target correction are part of what repeats.
    assert np.abs(runs[0].disturbance).max() > 0.1
    for f in fields(SimResult):
        if f.name != "solve_time":
            assert np.array_equal(getattr(runs[0], f.name), getattr(runs[1], f.name)), f.name
    other = closed_loop(
        NMPC(obstacles=sc.obstacles), sc, t_end=2.5, plant=replace(plant, noise_seed=10)
    )
    assert not np.array_equal(other.states, runs[0].states)


# -- offset-free control and soft state bounds -------------------------------------------------

HOP = Scenario("hop", (), hover_state(0, 0, 0), hover_state(1.0, 0, 1.0), 4.0)
"""A take-off from the floor and a 1 m hop: short, and every disturbance shows in 4 s."""

_DIAGONAL = 2**-0.5
STEADY_DISTURBANCES = [
    pytest.param(Plant(wind=Wind(mean=(1.0, 0.0, 0.0))), (1.0, 0.0, 0.0), id="wind+x"),
    pytest.param(Plant(wind=Wind(mean=(0.0, -1.0, 0.0))), (0.0, -1.0, 0.0), id="wind-y"),
    pytest.param(
        Plant(wind=Wind(mean=(-_DIAGONAL, -_DIAGONAL, 0.0))),
        (-_DIAGONAL, -_DIAGONAL, 0.0),
        id="wind-x-y",
    ),
    pytest.param(
        Plant(wind=Wind(mean=(_DIAGONAL, -_DIAGONAL, 0.0))),
        (_DIAGONAL, -_DIAGONAL, 0.0),
        id="wind+x-y",
    ),
    # A wrong mass is a vertical force: the weight the model does not know, (m - m_plant) g.
    pytest.param(
        Plant(params=QuadParams().scaled(mass=0.7)),
        (0.0, 0.0, 0.3 * QuadParams().m * QuadParams().g),
        id="mass*0.7",
    ),
    pytest.param(
        Plant(params=QuadParams().scaled(mass=1.4)),
        (0.0, 0.0, -0.4 * QuadParams().m * QuadParams().g),
        id="mass*1.4",
    ),
]


@pytest.fixture(scope="module")
def hop_nmpc():
    return NMPC()


@pytest.mark.parametrize(("plant", "force"), STEADY_DISTURBANCES)
def test_the_default_loop_is_offset_free_and_the_nominal_is_not(hop_nmpc, plant, force):
    target = HOP.target[POS]
    result = closed_loop(hop_nmpc, HOP, plant=plant)
    assert result.success.all() and result.ending == "completed"
    assert np.linalg.norm(result.states[-1][POS] - target) < 5e-3
    # The estimate has found the force that the plant feels and the model lacks.
    assert np.allclose(result.disturbance[-1], force, rtol=0, atol=0.05)
    nominal = closed_loop(hop_nmpc, HOP, plant=plant, estimator=None)
    assert np.linalg.norm(nominal.states[-1][POS] - target) > 0.05
    assert np.all(nominal.disturbance == 0)


def test_the_target_correction_removes_the_offset_that_the_control_weight_leaves():
    # A 2 N downdraft on a vehicle holding its target: the steady thrusts rise above hover
    # thrust, and the attitude stays level (so the steady state is the target itself and
    # only a_ref differs). With d estimated but a_ref left at hover (correct_target=False),
    # the R term pulls the plan towards hover thrust and the vehicle settles off the target,
    # by an offset that shrinks with R. With the steady (s_ref, a_ref) it settles on it.
    # hold=None keeps each controller's own R throughout.
    start = hover_state(0.0, 0.0, 1.0)
    sc = Scenario("downdraft", (), start, start, 6.0)
    plant = Plant(wind=Wind(mean=(0.0, 0.0, -2.0)))
    s_ref, a_ref = steady_target(start, (0.0, 0.0, -2.0))
    assert np.array_equal(s_ref, start) and np.all(a_ref > A_HOVER + 0.4)
    offset = {}
    for r in (30.0, 3.0):
        nmpc = NMPC(config=MPCConfig(r_diag=(r,) * 4))
        for correct in (False, True):
            result = closed_loop(nmpc, sc, plant=plant, correct_target=correct, hold=None)
            assert np.allclose(result.disturbance[-1], (0.0, 0.0, -2.0), atol=1e-3)
            offset[r, correct] = np.linalg.norm(result.states[-1][POS] - start[POS])
    assert offset[30.0, False] > 0.05 and offset[3.0, False] > 2e-3
    assert offset[3.0, False] < 0.2 * offset[30.0, False]
    assert offset[30.0, True] < 1e-3 and offset[3.0, True] < 1e-3


@pytest.fixture(scope="module")
def windy_nominal_flights():
    """Three-pillars' start and target without the pillars (the velocity bound is what fails,
    0.3 s into the flight), under a steady 1 N wind along +x: the nominal loop with soft and
    with hard state bounds."""
    sc = Scenario("open", (), hover_state(0, 0, 0), hover_state(6, 6, 2), 10.0)
    plant = Plant(wind=Wind(mean=(1.0, 0.0, 0.0)))
    soft = NMPC()
    hard = NMPC(config=MPCConfig(soft_states=False), retry_soft=False)
    return tuple(
        closed_loop(nmpc, sc, t_end=3.0, plant=plant, estimator=None) for nmpc in (soft, hard)
    )


def test_soft_state_bounds_keep_every_solve_feasible_under_wind(windy_nominal_flights):
    soft, _ = windy_nominal_flights
    assert not MPCConfig().soft_states  # hard NLP; the soft-state twin takes over past a bound
    assert soft.success.all() and set(soft.law) == {"nmpc"}
    # The wind pushes the plant past the 2 m/s bound; the twin's slack absorbs it.
    assert np.abs(soft.states[:, VEL]).max() > 2.0 and soft.max_slack.max() > 0.01
    summary = soft.summary()
    assert not summary.lost and not summary.collided and soft.ending == "completed"


def test_hard_state_bounds_make_the_nlp_infeasible_under_the_same_wind(windy_nominal_flights):
    # The contrast (MPCConfig(soft_states=False), no soft retry): once the plant overshoots
    # the velocity bound, the NLP is infeasible. The fallback catches it now: three shifted
    # samples, the LQR, then the NMPC again.
    _, hard = windy_nominal_flights
    failed = np.flatnonzero(~hard.success)
    assert failed.size and set(hard.status[failed]) == {"Infeasible_Problem_Detected"}
    assert hard.solve_t[failed[0]] == pytest.approx(0.3)
    assert set(hard.law[failed]) <= {"shifted", "lqr"}
    assert not hard.summary().lost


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


def test_a_failed_sample_before_any_plan_flies_the_lqr_rollout(two_pillar_pair):
    _, bad, sc = two_pillar_pair
    # Moving and off the hold point's attitude, so that the LQR has work to do.
    s = hover_state(0.5, 0.2, 1.0)
    s[VX], s[PHI] = 0.8, 0.05
    sol, plan = sim._solve_or_fall_back(bad, s, sc.target, None, None, 0.0)
    assert not sol.success and plan.law == "lqr" and np.isnan(plan.cost)
    assert plan.U.shape == (bad.N, 4) and plan.X.shape == (bad.N + 1, 12)
    # It holds where it took over, and each planned thrust is the LQR's on the rollout.
    hold = lqr_hold_point(s, sc.target)
    lqr = hover_lqr(bad.params, bad.config, psi=hold[PSI])
    step = model_step(bad.params, bad.dt)
    assert np.array_equal(plan.X[0], s)
    for k in range(bad.N):
        assert np.allclose(plan.U[k], lqr.control(plan.X[k], hold), rtol=0, atol=1e-12), k
        s_next = np.asarray(step(plan.X[k], np.r_[plan.U[k], 0.0, 0.0, 0.0])).ravel()
        assert np.allclose(plan.X[k + 1], s_next, rtol=0, atol=1e-12), k
    assert not np.allclose(plan.U[0], A_HOVER, atol=0.01)
    # The rollout brakes the vehicle towards the hold point.
    assert np.linalg.norm(plan.X[-1][VEL]) < 0.5 * np.linalg.norm(s[VEL])
    assert np.linalg.norm(plan.X[-1][POS] - hold[POS]) < 0.2
    # The next solve starts from the rollout, without multipliers.
    warm = bad.next_warm_start(plan)
    assert warm.lam_x is None and warm.lam_g is None
    U, X = bad.nlp.layout.unpack(warm.W)
    assert np.array_equal(U, plan.U) and np.array_equal(X, plan.X)


def test_the_lqr_keeps_the_hold_point_where_it_took_over():
    # A second failure in a row holds the point of the first, not the new measurement; the
    # noise makes the two measurements differ, and the LQR's thrusts feed back on each.
    sc = scenarios.get("three-pillars")
    controller = Flaky(
        NMPC(obstacles=sc.obstacles), NMPC(obstacles=sc.obstacles, solver_options=CUT), {0, 1}
    )
    plant = Plant(noise_std=0.001, noise_seed=1)
    result = closed_loop(controller, sc, t_end=0.3, plant=plant)
    assert result.law.tolist() == ["lqr", "lqr", "nmpc"]
    measured = result.measured
    assert not np.array_equal(measured[0], measured[1])
    hold = lqr_hold_point(measured[0], sc.target)
    lqr = hover_lqr(controller.params, controller.config, psi=hold[PSI])
    for i in (0, 1):
        assert np.array_equal(result.predictions[i][0], measured[i])
        # The trim is the steady thrust under the estimate the loop handed over (on the floor
        # it sees only a missing thrust, d_z <= 0).
        a_trim = steady_target(sc.target, result.disturbance[i], controller.params)[1]
        expected = lqr.control(measured[i], hold, a_trim)
        assert np.allclose(result.planned_controls[i][0], expected, rtol=0, atol=1e-12), i
        assert not np.allclose(expected, A_HOVER, rtol=0, atol=1e-6)
    other = lqr.control(
        measured[1], lqr_hold_point(measured[1], sc.target),
        steady_target(sc.target, result.disturbance[1], controller.params)[1],
    )
    assert not np.allclose(result.planned_controls[1][0], other, rtol=0, atol=1e-9)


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


class _NoBar:
    def update(self, k):
        pass


def test_plant_steps_rest_on_the_floor_before_take_off_and_crash_after(plain):
    on_ground = Scenario("ground", (), hover_state(0, 0, 0), hover_state(1, 0, 1), 1.0)
    run = sim._check_run(plain, on_ground, 0.3, None, None, None)
    a = np.zeros(4)  # no thrust: the plant falls at g
    step = make_plant_step(run.plant, DT_PLANT)
    still = np.zeros((31, 3))
    # On the ground, never airborne: the floor stops the fall, and the flight goes on.
    record = sim._FlightLog(run)
    assert not record.airborne
    assert sim._plant_steps(step, record, still, a, 0, 30, _NoBar()) is None
    assert np.all(record.states == hover_state(0, 0, 0)) and record.ending == "completed"
    # Once it has flown, the same fall ends the flight at the first state below z = 0.
    record = sim._FlightLog(run)
    record.states[0] = hover_state(0, 0, 0.1)
    record.airborne = True
    g = QuadParams().g
    first_below = int(np.floor(np.sqrt(2 * 0.1 / g) / DT_PLANT)) + 1  # 0.1 = g t^2 / 2
    assert first_below == 15
    assert sim._plant_steps(step, record, still, a, 0, 30, _NoBar()) == first_below
    assert record.ending == "floor"
    assert record.states[first_below][Z] < 0 <= record.states[first_below - 1][Z]


def test_a_result_saved_without_the_optional_fields_loads_with_none(flight, tmp_path):
    path = flight.save(tmp_path / "full")
    optional = ("law", "max_slack", "estimated", "disturbance", "ending")
    with np.load(path) as data:
        kept = {k: data[k] for k in data.files if k not in optional}
    np.savez(tmp_path / "older.npz", **kept)
    back = SimResult.load(tmp_path / "older.npz")
    assert back.law is None and back.max_slack is None
    assert back.estimated is None and back.disturbance is None and back.ending == "completed"
    assert np.array_equal(back.fallback, flight.fallback)
    assert back.summary() == flight.summary()
