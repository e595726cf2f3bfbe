"""Tests of quadlab.simulate: the plain multi-rate closed loop and its log.

The loop is tested through :func:`closed_loop` and the objects it takes. Hover is an
equilibrium of the loop; a plain flight past a pillar reaches its target without touching it
(true clearance, recomputed here by projection onto the solid); the log is multi-rate and each
plan's first thrust is held for its sample. The plain loop has no safety net: a failed solve
flies as it is (a non-finite first thrust holds the last one) and never raises. The floor is an
obstacle: a fall through it after take-off is a crash that ends the flight, a plant resting on
it before take-off is carried. Disturbances are checked against physics (a constant force on a
hovering vehicle gives a parabola) and are seeded: the same inputs give the same flight, bit for
bit. The estimator and the reference objects are what the controller is handed: an EKF and the
corrected target make the loop offset-free under a steady force, where the plain target leaves
the offset that the control weight causes.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, fields, replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from quadlab import scenarios
from quadlab import simulate as sim
from quadlab.dynamics import POS, VEL, VX, VZ, Z, hover_state, hover_thrust
from quadlab.estimation import EKF
from quadlab.nmpc import NMPC, WarmStart
from quadlab.obstacles import Box, Cylinder
from quadlab.ocp import StageReference
from quadlab.params import MPCConfig, QuadParams
from quadlab.references import CorrectedTarget, Target
from quadlab.scenarios import Scenario
from quadlab.simulate import Plant, Push, SimResult, Wind, closed_loop, make_plant_step

PARAMS = QuadParams()
CONFIG = MPCConfig()
DT_PLANT = Plant().dt_plant
STEPS = Plant().steps_per_sample(CONFIG.dt)
A_HOVER = hover_thrust(PARAMS)
CUT = {"ipopt.max_iter": 1}  # IPOPT stops after one iteration: Maximum_Iterations_Exceeded

PAST_A_PILLAR = Scenario("past-a-pillar", (Cylinder(0.6, 0.1, 0.15, 0.0, 2.0),),
                         hover_state(0.0, 0.0, 1.0), hover_state(1.2, 0.0, 1.0), 4.5)
"""A short flight that passes a pillar close by, airborne from the start."""
HOVER = Scenario("hover", (), hover_state(0.0, 0.0, 1.0), hover_state(0.0, 0.0, 1.0), 1.0)
HOP = Scenario("hop", (), hover_state(0.0, 0.0, 0.0), hover_state(1.0, 0.0, 1.0), 3.0)
"""A take-off from the floor and a 1 m hop."""


@pytest.fixture(scope="module")
def plain() -> NMPC:
    """The default NMPC, no obstacles."""
    return NMPC(PARAMS, CONFIG)


@pytest.fixture(scope="module")
def pillar_nmpc() -> NMPC:
    return NMPC(PARAMS, CONFIG, PAST_A_PILLAR.obstacles)


@pytest.fixture(scope="module")
def flight(pillar_nmpc) -> SimResult:
    """The plain loop past the pillar."""
    return closed_loop(pillar_nmpc, PAST_A_PILLAR)


class Wrapped:
    """A controller that hands each plan of the NMPC it wraps to ``change(sample, s0, plan)``."""

    def __init__(self, nmpc: NMPC, change) -> None:
        self.nmpc, self.change, self.calls = nmpc, change, 0

    def step(self, s0, reference, d=None):
        plan = self.change(self.calls, s0, self.nmpc.step(s0, reference, d))
        self.calls += 1
        return plan

    def reset(self) -> None:
        self.nmpc.reset()
        self.calls = 0

    def __getattr__(self, name):
        return getattr(self.nmpc, name)


def same_flight(a: SimResult, b: SimResult) -> None:
    """Every field of the log equal, bit for bit, the wall times aside."""
    for f in fields(SimResult):
        if f.name != "solve_time":
            assert np.array_equal(getattr(a, f.name), getattr(b, f.name)), f.name


# ---------------------------------------------------------------------------------------------
# A plain flight
# ---------------------------------------------------------------------------------------------


def test_hover_is_an_equilibrium_of_the_loop(plain):
    result = closed_loop(plain, HOVER)
    assert result.success.all() and result.ending == "completed"
    np.testing.assert_allclose(result.states, np.tile(HOVER.start, (len(result.t), 1)),
                               rtol=0, atol=1e-6)
    np.testing.assert_allclose(result.controls, A_HOVER, rtol=0, atol=1e-5)
    assert result.summary().reached


def test_a_plain_flight_reaches_its_target_without_touching_the_pillar(flight):
    summary = flight.summary()
    assert summary.reached and not summary.lost, summary
    assert summary.final_error < sim.REACH_POSITION_TOL
    clearance = flight.clearance()
    assert clearance.shape == flight.t.shape
    assert np.all(clearance > 0), f"touched at t={flight.t[clearance.argmin()]:.2f} s"
    # It does pass close by: the pillar is in the way, not beside it.
    assert clearance.min() < 0.15 and not summary.collided
    assert flight.success.all() and set(flight.law) == {"nmpc"} and not flight.fallback.any()
    assert flight.failures() == {} and summary.success_rate == 1.0


def test_the_log_is_multi_rate_and_consistent(flight):
    K, M = len(flight.t), len(flight.solve_t)
    np.testing.assert_allclose(flight.t, np.arange(K) * DT_PLANT, rtol=0, atol=1e-12)
    assert K == round(PAST_A_PILLAR.t_end / DT_PLANT) + 1
    assert M == -(-(K - 1) // STEPS)  # one solve per started sample
    np.testing.assert_array_equal(flight.solve_t, flight.t[::STEPS][:M])
    assert flight.predictions.shape == (M, CONFIG.N + 1, 12)
    assert flight.planned_controls.shape == (M, CONFIG.N, 4)
    assert flight.ending == "completed" and flight.dt == CONFIG.dt
    # Without noise or an estimator the controller plans from the true state, with d = 0.
    np.testing.assert_array_equal(flight.measured, flight.states[::STEPS][:M])
    np.testing.assert_array_equal(flight.estimated, flight.measured)
    assert not flight.disturbance.any()
    np.testing.assert_allclose(flight.predictions[:, 0], flight.estimated, rtol=0, atol=1e-9)
    assert flight.references is None and flight.path is None and flight.guidance == "off"


def test_each_plans_first_thrust_is_held_for_its_sample(flight):
    held = np.repeat(flight.planned_controls[:, 0], STEPS, axis=0)[: len(flight.t) - 1]
    np.testing.assert_array_equal(flight.controls[:-1], held)
    np.testing.assert_array_equal(flight.controls[-1], flight.controls[-2])


def test_the_one_step_prediction_matches_the_plant_without_mismatch(flight):
    # Same model; the only difference is one RK4 step of 0.1 s against ten of 0.01 s.
    t_next, predicted = flight.one_step_predictions()
    idx = np.round(t_next / DT_PLANT).astype(int)
    inside = idx < len(flight.t)
    error = predicted[inside] - flight.states[idx[inside]]
    assert np.abs(error[:, POS]).max() < 2e-3
    assert np.abs(error[:, VEL]).max() < 2e-2


@pytest.mark.parametrize("dt_plant", [0.02, 0.05, 0.1])
def test_a_coarser_plant_step_holds_each_thrust_for_fewer_steps(plain, dt_plant):
    plant = Plant(dt_plant=dt_plant)
    result = closed_loop(plain, HOVER, plant, t_end=0.5)
    steps = plant.steps_per_sample(CONFIG.dt)
    assert steps == round(CONFIG.dt / dt_plant)
    assert len(result.t) == round(0.5 / dt_plant) + 1 and len(result.solve_t) == 5
    np.testing.assert_allclose(result.t, np.arange(len(result.t)) * dt_plant, atol=1e-12)
    held = np.repeat(result.planned_controls[:, 0], steps, axis=0)[: len(result.t) - 1]
    np.testing.assert_array_equal(result.controls[:-1], held)


def test_the_loop_resets_the_controller_and_the_estimator(plain):
    # A stale warm start and an estimator that has seen another flight: the loop resets both,
    # so the flight is the one a fresh controller and estimator fly.
    plant = Plant(wind=Wind(mean=(0.5, 0.0, 0.0)))
    fresh = closed_loop(plain, HOVER, plant, EKF(PARAMS, CONFIG.dt))
    far = plain.solve(HOVER.start, hover_state(3.0, 3.0, 3.0))
    plain.warm_start = WarmStart(far.W, far.lam_x, far.lam_g)
    used = EKF(PARAMS, CONFIG.dt)
    for _ in range(10):
        used.update(hover_state(5.0, 5.0, 2.0), np.full(4, 3.0))
    same_flight(closed_loop(plain, HOVER, plant, used), fresh)
    # Without the reset its first solve would start from the stale guess.
    stale = plain.solve(HOVER.start, HOVER.target, warm_start=WarmStart(far.W, far.lam_x,
                                                                        far.lam_g))
    assert stale.iterations != fresh.iterations[0]


# ---------------------------------------------------------------------------------------------
# Failed solves: the plain loop flies them and never raises
# ---------------------------------------------------------------------------------------------


def test_a_failed_solve_flies_its_plan_and_the_loop_goes_on(caplog):
    cut = NMPC(PARAMS, CONFIG, solver_options=CUT)
    with caplog.at_level(logging.WARNING, logger="quadlab.simulate"):
        result = closed_loop(cut, HOVER, t_end=0.5)
    assert result.ending == "completed" and len(result.t) == 51
    assert not result.success.any()
    assert result.failures() == {"Maximum_Iterations_Exceeded": 5}
    assert result.summary().success_rate == 0.0
    # No fallback in the plain loop: each failed plan's own first thrust flies.
    assert set(result.law) == {"nmpc"} and not result.fallback.any()
    np.testing.assert_array_equal(result.controls[::STEPS][:5], result.planned_controls[:, 0])
    warnings = [r.getMessage() for r in caplog.records if "solve failed" in r.getMessage()]
    assert len(warnings) == 5 and all("Maximum_Iterations_Exceeded" in m for m in warnings)


@pytest.mark.parametrize("bad_at", [0, 3])
def test_a_plan_that_is_not_finite_holds_the_last_thrust(plain, bad_at):
    def nan_plan(i, s0, plan):
        if i != bad_at:
            return plan
        return replace(plan, U=np.full_like(plan.U, np.nan), success=False)

    result = closed_loop(Wrapped(plain, nan_plan), PAST_A_PILLAR, t_end=0.6)
    assert np.all(np.isfinite(result.controls)) and np.all(np.isfinite(result.states))
    held = result.controls[bad_at * STEPS:(bad_at + 1) * STEPS]
    # Before any thrust was applied, hover thrust; after, the last one.
    last = np.full(4, A_HOVER) if bad_at == 0 else result.planned_controls[bad_at - 1][0]
    np.testing.assert_array_equal(held, np.tile(last, (STEPS, 1)))
    assert result.ending == "completed"


def test_a_plant_state_that_stops_being_finite_ends_the_flight(plain, caplog):
    def overflow(i, s0, plan):  # thrusts whose sum overflows to inf
        return replace(plan, U=np.full_like(plan.U, 1e308)) if i == 2 else plan

    with caplog.at_level(logging.ERROR, logger="quadlab.simulate"):
        result = closed_loop(Wrapped(plain, overflow), HOVER, t_end=1.0)
    assert result.ending == "non-finite" and len(result.solve_t) == 3
    assert len(result.t) == 2 * STEPS + 1 and np.all(np.isfinite(result.states))
    assert any("no longer finite" in r.getMessage() for r in caplog.records)
    # It ended at the target, still: lost all the same, and not a flight that arrived.
    summary = result.summary()
    assert summary.final_error < sim.REACH_POSITION_TOL
    assert summary.lost and not summary.reached


# ---------------------------------------------------------------------------------------------
# The floor
# ---------------------------------------------------------------------------------------------


def test_a_fall_through_the_floor_is_a_crash_that_ends_the_flight(plain, caplog):
    cut_at = []

    def no_thrust_above(i, s0, plan):  # from the first sample above 0.5 m on, no thrust
        if not cut_at and s0[Z] > 0.5:
            cut_at.append(i)
        return replace(plan, U=np.zeros_like(plan.U)) if cut_at else plan

    with caplog.at_level(logging.ERROR, logger="quadlab.simulate"):
        result = closed_loop(Wrapped(plain, no_thrust_above), HOP, t_end=4.0)
    # Without thrust the vehicle falls at g (no drag): z(t) = z0 + vz0 t - g t^2 / 2 from the
    # cut on, and the flight ends at the first plant step below the floor.
    k0 = cut_at[0] * STEPS
    z0, vz0, g = result.states[k0, Z], result.states[k0, VZ], PARAMS.g
    t = result.t[k0:] - result.t[k0]
    np.testing.assert_allclose(result.states[k0:, Z], z0 + vz0 * t - g * t**2 / 2, rtol=0,
                               atol=1e-9)
    t_floor = (vz0 + np.sqrt(vz0**2 + 2 * g * z0)) / g
    assert len(result.t) == k0 + int(np.floor(t_floor / DT_PLANT)) + 2
    assert result.states[-1][Z] < 0 <= result.states[-2][Z]
    assert result.ending == "floor" and result.t[-1] < 4.0
    assert any("hit the floor" in r.getMessage() for r in caplog.records)
    summary = result.summary()
    assert summary.crashed and summary.collided and summary.lost and not summary.reached
    assert "LOST" in str(summary)


def test_a_plant_too_heavy_to_take_off_rests_on_the_floor(plain):
    # 15 times the mass weighs 73.6 N; the four rotors give 60 N at most.
    heavy = Plant(params=PARAMS.scaled(mass=15.0))
    result = closed_loop(plain, HOP, heavy, EKF(PARAMS, CONFIG.dt), t_end=1.0)
    assert result.ending == "completed" and len(result.t) == 101
    # Without the floor it would sink at once; the floor carries it for the whole flight.
    step = make_plant_step(heavy)
    assert np.asarray(step(HOP.start, np.r_[result.controls[0], 0.0, 0.0, 0.0])).ravel()[Z] < 0
    assert np.all(result.states[:, Z] == 0) and np.all(result.states[:, VZ] == 0)
    summary = result.summary()
    assert not summary.crashed and not summary.lost and not summary.reached
    # On the floor only a missing thrust is visible to the estimator: its estimate points
    # down, never up or sideways, and it grows; the controller plans from the measurement.
    d = result.disturbance
    assert not d[:, :2].any() and np.all(d[:, 2] <= 0)
    assert d[-1, 2] < d[5, 2] < 0
    np.testing.assert_array_equal(result.estimated, result.measured)


# ---------------------------------------------------------------------------------------------
# Disturbances, noise, reproducibility
# ---------------------------------------------------------------------------------------------


def test_a_constant_force_on_a_hovering_plant_gives_a_parabola():
    # Hover thrust cancels gravity, so x'' = F/m exactly; RK4 integrates a quadratic exactly.
    force, steps = 0.3, 100
    step = make_plant_step(Plant())
    s = hover_state(0.0, 0.0, 1.0)
    u = np.r_[np.full(4, A_HOVER), force, 0.0, 0.0]
    for _ in range(steps):
        s = np.asarray(step(s, u)).ravel()
    t = steps * DT_PLANT
    assert s[0] == pytest.approx(0.5 * force / PARAMS.m * t**2, rel=1e-9)
    assert s[VX] == pytest.approx(force / PARAMS.m * t, rel=1e-9)
    assert s[Z] == pytest.approx(1.0, abs=1e-12)


@given(
    mean=st.tuples(*[st.floats(-2.0, 2.0)] * 3),
    std=st.floats(0.0, 1.0),
    period=st.floats(0.05, 2.0),
    seed=st.integers(0, 2**32 - 1),
)
@settings(max_examples=30, deadline=None, derandomize=True)
def test_wind_is_piecewise_constant_and_reproducible(mean, std, period, seed):
    t = np.arange(301) * DT_PLANT
    wind = Wind(mean=mean, gust_std=std, gust_period=period, seed=seed)
    f = wind.forces(t)
    assert f.shape == (301, 3) and np.all(np.isfinite(f))
    np.testing.assert_array_equal(f, Wind(mean, std, period, seed).forces(t))
    slot = np.floor(t / period + 1e-9)
    change = np.flatnonzero(np.any(np.diff(f, axis=0) != 0, axis=1)) + 1
    assert set(change) <= set(np.flatnonzero(np.diff(slot)) + 1)
    if std == 0:
        np.testing.assert_allclose(f, np.broadcast_to(mean, f.shape))


def test_wind_gusts_are_seeded_and_held_for_a_period():
    t = np.arange(301) * DT_PLANT
    wind = Wind(mean=(0.1, -0.2, 0.0), gust_std=0.5, gust_period=0.5, seed=7)
    f = wind.forces(t)
    assert not np.array_equal(f, replace(wind, seed=8).forces(t))
    assert len(np.unique(f, axis=0)) == 7  # 3 s in 0.5 s gusts, and the one from t = 3 s
    np.testing.assert_array_equal(f[:50], np.tile(f[0], (50, 1)))
    assert not np.array_equal(f[49], f[50])


def test_wind_gust_statistics_match_their_parameters():
    f = Wind(mean=(1.0, 0.0, -0.5), gust_std=0.3, gust_period=1.0, seed=1).forces(np.arange(4000.0))
    np.testing.assert_allclose(f.mean(axis=0), (1.0, 0.0, -0.5), atol=0.03)
    np.testing.assert_allclose(f.std(axis=0), 0.3, rtol=0.06)


def test_a_push_acts_on_the_steps_that_start_inside_its_window():
    t = np.arange(101) * DT_PLANT
    f = Push(force=(0.0, 2.0, 0.0), t_start=0.3, duration=0.2).forces(t)
    on = np.flatnonzero(f[:, 1])
    assert on.tolist() == list(range(30, 50))
    assert np.all(f[on] == (0.0, 2.0, 0.0))
    both = Plant(wind=Wind(mean=(0.5, 0.0, 0.0)), push=Push((0.0, 2.0, 0.0), 0.3, 0.2))
    np.testing.assert_allclose(both.disturbance(t), f + np.array([0.5, 0.0, 0.0]))


@pytest.mark.parametrize("estimator", [False, True])
def test_noise_is_what_the_controller_sees_not_what_the_plant_does(plain, estimator):
    std = np.r_[np.full(3, 0.01), np.zeros(9)]
    plant = Plant(noise_std=tuple(std), noise_seed=3)
    ekf = EKF(PARAMS, CONFIG.dt) if estimator else None
    result = closed_loop(plain, HOVER, plant, ekf, t_end=3.0)
    truth = result.states[::STEPS][: len(result.measured)]
    noise = result.measured - truth
    assert not noise[:, 3:].any() and np.all(noise[:, :3] != 0)
    assert 0.005 < noise[:, :3].std() < 0.02
    # The plans start where the controller believes the vehicle is.
    np.testing.assert_allclose(result.predictions[:, 0], result.estimated, rtol=0, atol=1e-9)
    if not estimator:
        np.testing.assert_array_equal(result.estimated, result.measured)
        return
    # The EKF filters the position noise: its estimate sits closer to the truth.
    estimate_error = (result.estimated - truth)[:, :3].std()
    assert estimate_error < 0.7 * noise[:, :3].std()


def test_the_same_inputs_give_the_same_flight_bit_for_bit(plain):
    plant = Plant(
        params=PARAMS.scaled(mass=1.1, inertia=1.2),
        wind=Wind(mean=(0.2, 0.0, 0.0), gust_std=0.2, gust_period=0.3, seed=5),
        noise_std=0.002,
        noise_seed=9,
        push=Push((0.0, 0.5, 0.0), 0.5, 0.2),
    )

    def fly(p):
        return closed_loop(plain, HOP, p, EKF(PARAMS, CONFIG.dt),
                           CorrectedTarget(HOP.target, PARAMS), t_end=1.5)

    first = fly(plant)
    assert np.abs(first.disturbance).max() > 0.1  # the estimate is part of what repeats
    same_flight(first, fly(plant))
    for other in (replace(plant, noise_seed=10), replace(plant, wind=replace(plant.wind, seed=6))):
        assert not np.array_equal(fly(other).states, first.states)


# ---------------------------------------------------------------------------------------------
# The estimator and the reference objects
# ---------------------------------------------------------------------------------------------


@dataclass
class Path:
    points: np.ndarray


class Recording:
    """A reference that records what the loop hands it and returns its inner's, or a row
    per node."""

    def __init__(self, inner, stage_wise: bool = False) -> None:
        self.inner, self.stage_wise, self.calls = inner, stage_wise, []
        self.status, self.path = "planned", Path(np.zeros((2, 3)))

    def __call__(self, t, s, d=None) -> StageReference:
        self.calls.append((t, np.array(s), None if d is None else np.array(d)))
        ref = self.inner(t, s, d)
        if self.stage_wise:
            # Nodes moving along x: the reference of a moving target.
            rows = np.tile(ref.s, (CONFIG.N + 1, 1))
            rows[:, 0] += 0.02 * np.arange(CONFIG.N + 1)
            return StageReference(rows, ref.a, ref.weights)
        return ref


@pytest.mark.parametrize("estimator", [False, True])
def test_the_reference_is_asked_once_a_sample_with_what_the_controller_plans_from(plain,
                                                                                 estimator):
    reference = Recording(Target(HOVER.target))
    ekf = EKF(PARAMS, CONFIG.dt) if estimator else None
    plant = Plant(wind=Wind(mean=(0.3, 0.0, 0.0)))
    result = closed_loop(plain, HOVER, plant, ekf, reference, t_end=0.5)
    assert len(reference.calls) == len(result.solve_t) == 5
    for i, (t, s, d) in enumerate(reference.calls):
        assert t == result.solve_t[i]
        np.testing.assert_array_equal(s, result.estimated[i])
        if estimator:
            np.testing.assert_array_equal(d, result.disturbance[i])
        else:
            assert d is None
    assert result.guidance == "planned"
    np.testing.assert_array_equal(result.path, reference.path.points)
    if estimator:  # the estimate follows the wind the plant feels
        assert result.disturbance[-1, 0] > 0.1
        assert not np.array_equal(result.estimated, result.measured)


def test_stage_wise_references_are_flown_and_logged(plain):
    reference = Recording(Target(HOVER.target), stage_wise=True)
    result = closed_loop(plain, HOVER, reference=reference, t_end=0.5)
    refs = result.references
    assert refs.shape == (5, CONFIG.N + 1, 12)
    np.testing.assert_allclose(refs[:, -1, 0], 0.02 * CONFIG.N)
    # The plans follow the nodes forward.
    assert np.all(result.predictions[:, -1, 0] > 0.1)
    default = closed_loop(plain, HOVER, reference=Target(HOVER.target), t_end=0.5)
    same_flight(default, closed_loop(plain, HOVER, t_end=0.5))  # None: the fixed target


def test_the_estimate_and_the_corrected_target_make_the_loop_offset_free():
    # A 2 N downdraft on a vehicle holding its target, with a heavy control weight. The EKF
    # finds the force either way. With the plain target the R term pulls the plan towards
    # hover thrust and the vehicle settles below its target; with the corrected target (the
    # steady thrusts under d as the control reference) it settles on it.
    nmpc = NMPC(PARAMS, CONFIG.with_(r_diag=(30.0,) * 4))
    plant = Plant(wind=Wind(mean=(0.0, 0.0, -2.0)))
    offset = {}
    for name, reference in (("target", Target(HOVER.target)),
                            ("corrected", CorrectedTarget(HOVER.target, PARAMS))):
        result = closed_loop(nmpc, HOVER, plant, EKF(PARAMS, CONFIG.dt), reference, t_end=4.0)
        assert result.success.all()
        np.testing.assert_allclose(result.disturbance[-1], (0.0, 0.0, -2.0), atol=1e-3)
        offset[name] = np.linalg.norm(result.states[-1][POS] - HOVER.target[POS])
    assert offset["target"] > 0.05
    assert offset["corrected"] < 0.01 and offset["corrected"] < 0.1 * offset["target"]


def test_the_plain_loop_cannot_hold_a_steady_wind():
    # Without an estimate the model lacks the force; the same wind pushes the plain loop off.
    plant = Plant(wind=Wind(mean=(1.0, 0.0, 0.0)))
    nmpc = NMPC(PARAMS, CONFIG)
    nominal = closed_loop(nmpc, HOVER, plant, t_end=3.0)
    estimated = closed_loop(nmpc, HOVER, plant, EKF(PARAMS, CONFIG.dt),
                            CorrectedTarget(HOVER.target, PARAMS), t_end=3.0)
    error = {name: np.linalg.norm(r.states[-1][POS] - HOVER.target[POS])
             for name, r in (("nominal", nominal), ("estimated", estimated))}
    assert error["nominal"] > 0.3 and error["estimated"] < 0.1 * error["nominal"]


# ---------------------------------------------------------------------------------------------
# The clearance of the log
# ---------------------------------------------------------------------------------------------


def projected_clearance(points: np.ndarray, obstacle) -> np.ndarray:
    """Signed distance (K,) [m] from points (K, 3) to a solid obstacle, by projection.

    Outside, the distance to the nearest point of the solid (the point clipped into it); inside,
    minus the distance to the nearest face.
    """
    p = np.asarray(points, dtype=float)
    if isinstance(obstacle, Box):
        lo = np.array([obstacle.x_min, obstacle.y_min, obstacle.z_min])
        hi = np.array([obstacle.x_max, obstacle.y_max, obstacle.z_max])
        nearest = np.clip(p, lo, hi)
        depth = np.minimum(p - lo, hi - p).min(axis=1)
    else:
        centre = np.array([obstacle.cx, obstacle.cy])
        offset = p[:, :2] - centre
        rho = np.linalg.norm(offset, axis=1)
        scale = np.minimum(1.0, obstacle.r / np.maximum(rho, 1e-300))[:, None]
        z = np.clip(p[:, 2], obstacle.z_min, obstacle.z_max)
        nearest = np.column_stack([centre + offset * scale, z])
        depth = np.minimum(
            obstacle.r - rho, np.minimum(p[:, 2] - obstacle.z_min, obstacle.z_max - p[:, 2])
        )
    outside = np.linalg.norm(p - nearest, axis=1)
    return np.where(outside > 0, outside, -depth)


cylinders = st.builds(Cylinder, cx=st.floats(0.5, 3.5), cy=st.floats(0.0, 3.0),
                      r=st.floats(0.1, 0.6), z_min=st.sampled_from([0.0, 0.0, 0.6]),
                      z_max=st.floats(1.2, 3.0))


@st.composite
def boxes(draw):
    x0, y0, z0 = draw(st.floats(0.5, 3.0)), draw(st.floats(0.0, 2.5)), draw(st.floats(0.0, 1.5))
    dx, dy, dz = draw(st.floats(0.1, 1.2)), draw(st.floats(0.1, 1.2)), draw(st.floats(0.3, 2.0))
    return Box(x0, x0 + dx, y0, y0 + dy, z0, z0 + dz)


# Points on a grid through the layouts' region, many of them inside an obstacle.
PROBES = np.stack(np.meshgrid(*[np.linspace(0.0, 4.5, 19)] * 2, np.linspace(0.0, 3.5, 15)),
                  -1).reshape(-1, 3)


@given(layout=st.lists(st.one_of(cylinders, boxes()), min_size=1, max_size=3))
@settings(max_examples=25, deadline=None)
def test_the_clearance_is_the_true_distance_to_the_nearest_obstacle(flight, layout):
    # The tables of SimResult: cx, cy, r, z_min, z_max of each cylinder; the faces of each box.
    cyl = np.array([(o.cx, o.cy, o.r, o.z_min, o.z_max) for o in layout
                    if isinstance(o, Cylinder)]).reshape(-1, 5)
    box = np.array([(o.x_min, o.x_max, o.y_min, o.y_max, o.z_min, o.z_max) for o in layout
                    if isinstance(o, Box)]).reshape(-1, 6)
    probe = replace(flight, t=np.zeros(len(PROBES)), states=np.pad(PROBES, ((0, 0), (0, 9))),
                    cylinders=cyl, boxes=box)
    expected = np.min([projected_clearance(PROBES, o) for o in layout], axis=0)
    np.testing.assert_allclose(probe.clearance(), expected, rtol=0, atol=1e-12)
    if abs(expected.min()) > 1e-9:  # on a face itself rounding decides
        assert probe.summary().collided == bool(expected.min() <= 0)


# ---------------------------------------------------------------------------------------------
# Bad input: a ValueError naming the field and the value
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("dt_plant", [0.03, 0.04, 0.15, 0.07])
def test_a_dt_that_is_not_a_whole_multiple_of_the_plant_step_raises(plain, dt_plant):
    with pytest.raises(ValueError, match=rf"dt = 0\.1 must be a whole multiple of "
                                         rf"Plant\.dt_plant = {dt_plant}"):
        closed_loop(plain, HOVER, Plant(dt_plant=dt_plant))


@settings(max_examples=60, deadline=None)
@given(steps=st.integers(1, 50), dt_plant=st.sampled_from([0.001, 0.01, 0.02, 0.05, 0.1]),
       off=st.floats(0.01, 0.99))
def test_steps_per_sample_counts_whole_multiples_despite_rounding(steps, dt_plant, off):
    plant = Plant(dt_plant=dt_plant)
    assert plant.steps_per_sample(steps * dt_plant) == steps
    with pytest.raises(ValueError, match="whole multiple"):
        plant.steps_per_sample((steps + off) * dt_plant)


@pytest.mark.parametrize(
    ("kwargs", "pattern"),
    [
        ({"t_end": 0.0}, r"t_end must be > 0, got 0\.0"),
        ({"t_end": -1.0}, r"t_end must be > 0, got -1\.0"),
        ({"t_end": float("nan")}, r"t_end must be finite, got nan"),
        ({"t_end": float("inf")}, r"t_end must be finite, got inf"),
        ({"t_end": "5"}, r"t_end must be a real number, got '5'"),
        ({"t_end": True}, r"t_end must be a real number, got True"),
        ({"t_end": 0.004}, r"t_end = 0\.004 s is shorter than one plant step"),
        ({"plant": "windy"}, r"plant must be a Plant, got str: 'windy'"),
        ({"scenario": "forrest"}, r"unknown scenario 'forrest'"),
    ],
)
def test_closed_loop_names_bad_arguments(plain, kwargs, pattern):
    args = {"scenario": HOVER, **kwargs}
    with pytest.raises(ValueError, match=pattern):
        closed_loop(plain, **args)


def test_a_controller_must_have_the_controller_interface(plain):
    class SolveOnly:  # an NMPC's solve without its step, reset, N, dt and params
        solve = plain.solve

    with pytest.raises(ValueError, match=r"controller must provide \['step', 'reset', 'N', "
                                         r"'dt', 'params'\], got SolveOnly"):
        closed_loop(SolveOnly(), HOVER)


def test_a_short_flight_accepts_numpy_numbers(plain):
    result = closed_loop(plain, HOVER, Plant(dt_plant=np.float64(0.01)), t_end=np.float32(0.25))
    assert len(result.t) == 26 and len(result.solve_t) == 3


def test_a_scenario_may_be_named(plain):
    result = closed_loop(plain, scenarios.names()[0], t_end=0.1)
    assert result.scenario == scenarios.names()[0] and len(result.solve_t) == 1


NAN = float("nan")


@pytest.mark.parametrize(
    ("call", "pattern"),
    [
        (lambda: Wind(gust_std=-0.1), r"Wind\.gust_std must be >= 0, got -0\.1"),
        (lambda: Wind(gust_period=0.0), r"Wind\.gust_period must be > 0, got 0\.0"),
        (lambda: Wind(mean=(1.0, 2.0)), r"Wind\.mean must have shape \(3,\), got \(2,\)"),
        (lambda: Wind(mean=(0.0, NAN, 0.0)), r"Wind\.mean must be finite, got \[0\.0, nan, 0\.0\]"),
        (lambda: Wind(mean="east"), r"Wind\.mean must be a sequence of numbers, got 'east'"),
        (lambda: Wind(gust_std="0.1"), r"Wind\.gust_std must be a real number, got '0\.1'"),
        (lambda: Wind(seed=-1), r"Wind\.seed must be an integer >= 0, got -1"),
        (lambda: Wind(seed=1.5), r"Wind\.seed must be an integer >= 0, got 1\.5"),
        (lambda: Push((1.0, 0.0, 0.0), 1.0, 0.0), r"Push\.duration must be > 0, got 0\.0"),
        (lambda: Push((1.0, 0.0, 0.0), -1.0, 0.5), r"Push\.t_start must be >= 0, got -1\.0"),
        (lambda: Push((1.0, 0.0)), r"Push\.force must have shape \(3,\), got \(2,\)"),
        (lambda: Plant(noise_std=-0.01), r"Plant\.noise_std must be >= 0, got -0\.01"),
        (lambda: Plant(noise_std=(0.01,) * 11), r"Plant\.noise_std must have shape \(12,\)"),
        (lambda: Plant(noise_seed=2.5), r"Plant\.noise_seed must be an integer >= 0, got 2\.5"),
        (lambda: Plant(params=MPCConfig()), r"Plant\.params must be a QuadParams, got MPCConfig"),
        (lambda: Plant(euler_rates="small"), r"Plant\.euler_rates must be .*, got 'small'"),
        (lambda: Plant(wind=(0.1, 0.0, 0.0)), r"Plant\.wind must be a Wind, got tuple"),
        (lambda: Plant(push=1.0), r"Plant\.push must be a Push, got float: 1\.0"),
        (lambda: Plant(dt_plant=0.0), r"Plant\.dt_plant must be > 0, got 0\.0"),
        (lambda: Plant().steps_per_sample(-0.1), r"dt must be > 0, got -0\.1"),
    ],
)
def test_the_plant_and_its_disturbances_name_bad_fields(call, pattern):
    with pytest.raises(ValueError, match=pattern):
        call()


@pytest.mark.parametrize("direction", [0.0, 90.0, 135.0, 270.0])
def test_a_wind_blowing_towards_a_direction_pushes_that_way_with_its_force(direction):
    wind = Wind.blowing(0.7, direction)
    mean = np.asarray(wind.mean)
    assert np.linalg.norm(mean) == pytest.approx(0.7) and mean[2] == 0.0
    assert np.degrees(np.arctan2(mean[1], mean[0])) % 360 == pytest.approx(direction % 360)
