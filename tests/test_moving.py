"""Moving obstacles: the motions, the true clearance, the stage-wise parameters, the sources."""

from __future__ import annotations

import logging

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.linalg import expm

from quadlab import presets, scenarios
from quadlab.dynamics import POS, hover_state
from quadlab.moving import Circle, ConstantVelocity, Moving, Turn, Waypoints, translated
from quadlab.nmpc import NMPC, build_count
from quadlab.obstacles import Box, Cylinder, clearance
from quadlab.ocp import StageReference
from quadlab.prediction import (
    Frozen,
    GrowingMargin,
    KnownMotion,
    ObstaclePrediction,
    Sighting,
    Tracker,
    kalman_cv_predict,
    snapshot,
)
from quadlab.simulate import closed_loop

PILLAR = Cylinder(3.0, 0.0, 0.3, 0.0, 2.0)
BLOCK = Box(2.0, 2.6, -0.4, 0.4, 0.0, 1.5)
finite = st.floats(-2.0, 2.0, allow_nan=False)
MOTIONS = (
    ConstantVelocity((0.4, -0.7, 0.1)),
    Turn((1.0, 0.0, 0.0), (0.0, -0.8, 0.0), 1.3),
    Waypoints(((0, 0, 0), (1.0, 0.5, 0.0), (1.0, -1.0, 0.2)), (0.5, 2.0, 3.0)),
    Circle(1.2, 4.0, 0.7),
)


def derivative(motion, t: np.ndarray, h: float = 1e-6) -> np.ndarray:
    return (motion.offset(t + h) - motion.offset(t - h)) / (2 * h)


# ---------------------------------------------------------------------------------------------
# The motions against their formulas
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("motion", MOTIONS, ids=lambda m: type(m).__name__)
def test_every_motion_starts_at_zero_and_its_velocity_is_the_offsets_derivative(motion):
    np.testing.assert_array_equal(motion.offset(0.0), np.zeros((1, 3)))
    # Away from the corners of the piecewise motions, where the derivative jumps.
    t = np.array([0.2, 0.9, 1.7, 2.4, 3.6, 5.0])
    np.testing.assert_allclose(motion.velocity_at(t), derivative(motion, t), atol=1e-6)


@settings(max_examples=30, deadline=None)
@given(vx=finite, vy=finite, t=st.floats(0.0, 20.0))
def test_constant_velocity_covers_v_t(vx, vy, t):
    motion = ConstantVelocity((vx, vy, 0.0))
    np.testing.assert_allclose(motion.offset(t)[0], [vx * t, vy * t, 0.0], atol=1e-12)


def test_a_turn_is_continuous_and_changes_velocity_at_its_time():
    motion = Turn((1.0, 0.0, 0.0), (0.0, -0.8, 0.0), 1.3)
    before, after = motion.offset([1.3 - 1e-9])[0], motion.offset([1.3 + 1e-9])[0]
    np.testing.assert_allclose(before, after, atol=1e-8)
    np.testing.assert_allclose(motion.offset(3.3)[0], [1.3, -1.6, 0.0], atol=1e-12)


def test_waypoints_pass_their_points_at_their_times_and_rest_outside():
    motion = MOTIONS[2]
    np.testing.assert_allclose(motion.offset(np.array(motion.times)), np.array(motion.points),
                               atol=1e-12)
    np.testing.assert_allclose(motion.offset([10.0])[0], motion.points[-1])
    np.testing.assert_array_equal(motion.velocity_at([0.2, 9.0]), np.zeros((2, 3)))


@settings(max_examples=30, deadline=None)
@given(radius=st.floats(0.1, 3.0), period=st.floats(0.5, 10.0), phase=st.floats(-3.2, 3.2),
       t=st.floats(0.0, 20.0))
def test_a_circle_keeps_its_radius_and_speed(radius, period, phase, t):
    motion = Circle(radius, period, phase)
    centre = -radius * np.array([np.cos(phase), np.sin(phase), 0.0])
    o = motion.offset(t)[0]
    assert np.linalg.norm(o - centre) == pytest.approx(radius, rel=1e-9)
    assert np.linalg.norm(motion.velocity_at(t)[0]) == pytest.approx(
        2 * np.pi * radius / period, rel=1e-9)


@pytest.mark.parametrize(("build", "match"), [
    (lambda: ConstantVelocity((0.0, np.nan, 0.0)), r"ConstantVelocity.velocity"),
    (lambda: Turn((1, 0, 0), (0, 1, 0), -1.0), r"Turn.t_turn must be .*-1.0"),
    (lambda: Waypoints(((0, 0, 0), (1, 0, 0)), (1.0, 1.0)), r"Waypoints.times must increase"),
    (lambda: Waypoints(((1, 0, 0), (2, 0, 0)), (0.0, 1.0)), r"Waypoints.points\[0\] must be"),
    (lambda: Circle(1.0, 0.0), r"Circle.period must be non-zero, got 0.0"),
    (lambda: Moving(PILLAR, "east"), r"Moving.motion must be"),
    (lambda: GrowingMargin(rate=-0.1), r"GrowingMargin.rate must be .*-0.1"),
    (lambda: ObstaclePrediction(np.zeros((3, 1, 3)), -np.ones((3, 1))), r"margins finite and"),
    (lambda: ObstaclePrediction(np.zeros((3, 1, 2)), np.zeros((3, 1))), r"offsets \(N, n, 3\)"),
])
def test_bad_motions_and_predictions_are_refused_by_name(build, match):
    with pytest.raises(ValueError, match=match):
        build()


# ---------------------------------------------------------------------------------------------
# The true clearance of a moving obstacle
# ---------------------------------------------------------------------------------------------


def surface_samples(obstacle, n: int = 120) -> np.ndarray:
    """Points on the obstacle's surface, dense enough for a brute-force distance."""
    if isinstance(obstacle, Cylinder):
        a, z = np.meshgrid(np.linspace(0, 2 * np.pi, 4 * n), np.linspace(obstacle.z_min,
                                                                          obstacle.z_max, n))
        side = np.stack([obstacle.cx + obstacle.r * np.cos(a), obstacle.cy + obstacle.r
                         * np.sin(a), z], axis=-1).reshape(-1, 3)
        rr, aa = np.meshgrid(np.linspace(0, obstacle.r, n // 4), np.linspace(0, 2 * np.pi, n))
        caps = [np.stack([obstacle.cx + rr * np.cos(aa), obstacle.cy + rr * np.sin(aa),
                          np.full_like(rr, zc)], axis=-1).reshape(-1, 3)
                for zc in (obstacle.z_min, obstacle.z_max)]
        return np.vstack([side, *caps])
    g = np.linspace(0, 1, n)
    u, v = np.meshgrid(g, g)
    lo = np.array([obstacle.x_min, obstacle.y_min, obstacle.z_min])
    hi = np.array([obstacle.x_max, obstacle.y_max, obstacle.z_max])
    faces = []
    for axis in range(3):
        others = [i for i in range(3) if i != axis]
        for side in (lo[axis], hi[axis]):
            pts = np.zeros((u.size, 3))
            pts[:, axis] = side
            pts[:, others[0]] = lo[others[0]] + u.ravel() * (hi - lo)[others[0]]
            pts[:, others[1]] = lo[others[1]] + v.ravel() * (hi - lo)[others[1]]
            faces.append(pts)
    return np.vstack(faces)


@pytest.mark.parametrize("shape", [PILLAR, BLOCK], ids=["cylinder", "box"])
def test_a_moving_obstacles_clearance_is_the_sampled_distance_where_it_is(shape):
    rng = np.random.default_rng(3)
    moving = Moving(shape, Circle(1.0, 5.0, 0.3))
    for t in (0.0, 0.8, 2.9):
        surface = surface_samples(translated(shape, moving.offset(t)[0]))
        points = surface[rng.integers(len(surface), size=8)] + rng.normal(0, 0.6, (8, 3))
        exact = moving.clearance(points, t)
        brute = np.min(np.linalg.norm(points[:, None] - surface[None], axis=2), axis=1)
        outside = exact > 0
        np.testing.assert_allclose(exact[outside], brute[outside], atol=0.03)
        np.testing.assert_allclose(-exact[~outside], brute[~outside], atol=0.03)


def test_the_flights_clearance_is_measured_where_the_obstacle_truly_is():
    sc = scenarios.get("crossing-pillar")
    stack = presets.full_stack(sc, prediction="known")
    result = closed_loop(stack.controller, sc, None, stack.estimator, stack.reference, 3.0,
                         predictor=stack.predictor)
    (pillar,) = sc.moving
    by_hand = [clearance(p, pillar.at(t))[0] for p, t in zip(result.states[:, POS], result.t,
                                                           strict=True)]
    np.testing.assert_allclose(result.clearance(), by_hand, atol=1e-12)
    # Its predictions were where the pillar went, node by node.
    times = result.solve_t[:, None] + 0.1 * np.arange(1, 21)[None, :]
    np.testing.assert_allclose(result.obstacle_predictions[:, :, 0],
                               pillar.offset(times.ravel()).reshape((*times.shape, 3)),
                               atol=1e-12)


# ---------------------------------------------------------------------------------------------
# The stage-wise obstacle parameters in the NLP
# ---------------------------------------------------------------------------------------------

START, TARGET = hover_state(0.5, 0.2, 1.0), hover_state(6.0, 0.0, 1.0)


def still(n_nodes: int, offset=(0.0, 0.0, 0.0), margin: float = 0.0, n: int = 1):
    return ObstaclePrediction(np.tile(np.asarray(offset, float), (n_nodes, n, 1)),
                              np.full((n_nodes, n), margin))


def test_a_moving_obstacle_that_stands_still_plans_bit_for_bit_as_the_static_one():
    static = NMPC(obstacles=(PILLAR,)).solve(START, TARGET)
    moving = NMPC(obstacles=(Moving(PILLAR, ConstantVelocity()),))
    plan = moving.solve(START, StageReference(TARGET, prediction=still(moving.N)))
    assert static.success and plan.success
    np.testing.assert_array_equal(plan.W, static.W)


def test_a_predicted_offset_and_margin_move_and_grow_the_obstacle_without_a_rebuild():
    offset, margin = np.array([0.4, 0.3, 0.0]), 0.15
    moved = Cylinder(PILLAR.cx + 0.4, PILLAR.cy + 0.3, PILLAR.r + margin, PILLAR.z_min - margin,
                     PILLAR.z_max + margin)
    reference = NMPC(obstacles=(moved,)).solve(START, TARGET)
    moving = NMPC(obstacles=(Moving(PILLAR, ConstantVelocity()),))
    builds = build_count()
    moving.solve(START, StageReference(TARGET, prediction=still(moving.N)))
    plan = moving.solve(START, StageReference(TARGET, prediction=still(moving.N, offset,
                                                                       margin)))
    assert build_count() == builds
    np.testing.assert_allclose(plan.X, reference.X, atol=1e-6)


def test_a_controller_with_moving_obstacles_needs_their_prediction():
    moving = NMPC(obstacles=(Moving(PILLAR, ConstantVelocity()),))
    with pytest.raises(ValueError, match=r"1 moving obstacle.*needs their prediction"):
        moving.solve(START, TARGET)
    with pytest.raises(ValueError, match=r"holds 2 moving obstacle.*the NLP has 1"):
        moving.solve(START, StageReference(TARGET, prediction=still(moving.N, n=2)))
    with pytest.raises(ValueError, match=r"holds 1 moving obstacle.*the NLP has 0"):
        NMPC(obstacles=(PILLAR,)).solve(START, StageReference(TARGET, prediction=still(20)))


# ---------------------------------------------------------------------------------------------
# The prediction sources
# ---------------------------------------------------------------------------------------------


def test_known_motion_is_the_true_future_and_frozen_the_last_sighting():
    moving = (Moving(PILLAR, ConstantVelocity((0.0, 1.0, 0.0))),)
    times = 2.0 + 0.1 * np.arange(1, 21)
    known = KnownMotion(moving)(2.0, times)
    np.testing.assert_allclose(known.offsets[:, 0], moving[0].offset(times))
    frozen = Frozen(moving, Sighting(noise_std=0.0))(2.0, times)
    np.testing.assert_allclose(frozen.offsets[:, 0], np.tile([0.0, 2.0, 0.0], (20, 1)))
    assert np.all(known.margins == 0) and np.all(frozen.margins == 0)


def test_the_tracker_converges_on_a_constant_velocity_obstacle():
    v = np.array([0.6, -0.9, 0.0])
    moving = (Moving(PILLAR, ConstantVelocity(tuple(v))),)
    tracker = Tracker(moving, Sighting(noise_std=0.03, seed=5))
    for t in np.arange(0.0, 4.0, 0.1):
        prediction = tracker(t, t + 0.1 * np.arange(1, 21))
    # Over its last second: the position better than one sighting, the velocity to a few
    # tenths of a m/s, and the next node's prediction within a few centimetres.
    late = np.array([x[0] for t_, _, x in tracker.log if t_ > 2.95])
    times = np.arange(3.0, 4.0, 0.1)
    rms = np.sqrt(np.mean(np.sum((late[:, :3] - moving[0].offset(times)) ** 2, axis=1)))
    assert rms < 0.03 * np.sqrt(3)  # a sighting's own error in 3D
    assert np.linalg.norm(late[:, 3:].mean(axis=0) - v) < 0.1
    truth = moving[0].offset(t + 0.1 * np.arange(1, 21))
    errors = np.linalg.norm(prediction.offsets[:, 0] - truth, axis=1)
    assert errors[0] < 0.05 and errors.max() < 0.5
    # Its margin grows with the prediction time, to its cap.
    assert np.all(np.diff(prediction.margins[:, 0]) >= 0) and prediction.margins.max() <= 0.3


@settings(max_examples=20, deadline=None)
@given(dt=st.floats(0.01, 1.0), accel_std=st.floats(0.1, 3.0))
def test_the_trackers_predict_step_is_the_discretised_white_noise_acceleration(dt, accel_std):
    # Van Loan's method: the exact discretisation of dx = A x dt + G dw, independent of the
    # closed form in the code.
    A = np.block([[np.zeros((3, 3)), np.eye(3)], [np.zeros((3, 6))]])
    GG = np.zeros((6, 6))
    GG[3:, 3:] = accel_std**2 * np.eye(3)
    M = expm(np.block([[-A, GG], [np.zeros((6, 6)), A.T]]) * dt)
    F = M[6:, 6:].T
    Q = F @ M[:6, 6:]
    x, P = np.arange(6.0)[None], np.eye(6)[None] * 0.5
    x1, P1 = kalman_cv_predict(x, P, dt, accel_std)
    np.testing.assert_allclose(x1[0], F @ x[0], atol=1e-12)
    np.testing.assert_allclose(P1[0], F @ P[0] @ F.T + Q, atol=1e-9)


def test_a_snapshot_puts_each_moving_obstacle_where_the_first_node_predicts():
    moving = Moving(PILLAR, ConstantVelocity((0.0, 1.0, 0.0)))
    prediction = still(20, (0.0, 1.5, 0.0), 0.1)
    box, pillar = snapshot((BLOCK, moving), prediction)
    assert box is BLOCK
    assert pillar == Cylinder(3.0, 1.5, 0.4, -0.1, 2.1)


def test_a_frozen_prediction_collides_where_the_tracker_does_not():
    logging.disable(logging.WARNING)
    try:
        sc = scenarios.get("crossing-pillar")
        clearances = {}
        for source in ("frozen", "tracker"):
            result = presets.fly(sc, prediction=source, t_end=4.0)
            clearances[source] = result.summary().min_clearance
    finally:
        logging.disable(logging.NOTSET)
    assert clearances["frozen"] < 0 < clearances["tracker"]


@pytest.mark.parametrize("fallback", ["short-nmpc", "cbf"])
def test_a_fallback_keeps_clear_of_a_moving_pillar_through_an_outage(fallback):
    # The solver is out for 1.5 s from 0.8 s on, over the pillar's crossing: the fallback flies
    # with the prediction the loop hands it.
    from quadlab import fallbacks, safety

    sc = scenarios.get("crossing-pillar")
    nominal = presets.full_stack(sc, prediction="known")
    outage = safety.Outage(nominal.controller.retries, start=8, duration=15)
    safe = safety.Supervisor(nominal.controller.controller, outage, fallbacks.make(fallback))
    stack = presets.full_stack(sc, prediction="known", controller=safe)
    logging.disable(logging.WARNING)
    try:
        result = closed_loop(stack.controller, sc, None, stack.estimator, stack.reference, 6.0,
                             predictor=stack.predictor)
    finally:
        logging.disable(logging.NOTSET)
    flown = set(result.law[8:23])
    assert "nmpc" not in flown and result.fallback[8:23].all()
    assert result.summary().min_clearance > 0 and not result.summary().lost


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_the_barrier_row_of_a_moving_obstacle_is_the_condition_along_the_relative_motion(seed):
    from quadlab.fallbacks import Barrier, barrier_rows

    rng = np.random.default_rng(seed)
    barrier = Barrier()
    angle, rho = rng.uniform(0, 2 * np.pi), PILLAR.r + rng.uniform(0.05, 0.6)
    p = np.array([PILLAR.cx + rho * np.cos(angle), PILLAR.cy + rho * np.sin(angle), 1.0])
    v, v_obs, acc = rng.normal(0, 1, 3), rng.normal(0, 1, 3) * [1, 1, 0], rng.normal(0, 3, 3)
    G, b = barrier_rows(p, v, (PILLAR,), barrier, airborne=False, velocities=[v_obs])
    # h'' + k1 h' + k0 (h - margin) of the clearance to the pillar carried at v_obs, in time.
    tau = 1e-4
    h = [clearance(p + v * t + 0.5 * acc * t**2, translated(PILLAR, v_obs * t))[0]
         for t in (-tau, 0.0, tau)]
    k1, k0 = barrier.gains
    by_differences = ((h[2] - 2 * h[1] + h[0]) / tau**2 + k1 * (h[2] - h[0]) / (2 * tau)
                      + k0 * (h[1] - barrier.margin))
    assert by_differences == pytest.approx(float(G[0] @ acc - b[0]), abs=1e-4 * (1 + abs(b[0])))
