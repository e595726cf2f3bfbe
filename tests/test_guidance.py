"""Tests of global guidance: stage-wise references the controllers track, the planner, the time
law, the reference objects (PathGuide, TrackingGuide, guide) and the guided closed loop.

The references are checked against independent computations: an exact trajectory of the model
(a constant-velocity glide at hover thrust, which the tracking NLP must reproduce at zero cost),
the exact clearance of the planned path, the speed and acceleration of the time law worked out
by differences, and the thrust that holds a path's acceleration against gravity and the
estimated force. (The NLP's stage-wise cost and the reference's validation are tested in
tests/test_ocp.py and tests/test_nmpc.py.)
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from quadlab import guidance, scenarios
from quadlab.dynamics import (
    PHI,
    POS,
    PSI,
    THETA,
    VEL,
    VX,
    X,
    Y,
    hover_state,
    hover_thrust,
    make_dynamics,
)
from quadlab.estimation import EKF, steady_target
from quadlab.guidance import (
    GuidanceConfig,
    PathGuide,
    TimeLaw,
    TrackingGuide,
    plan_path,
    trapezoid,
)
from quadlab.nmpc import NMPC
from quadlab.obstacles import Box, Cylinder, constraint_field, min_clearance
from quadlab.ocp import StageReference
from quadlab.params import MPCConfig, QuadParams
from quadlab.references import CorrectedTarget, Hold
from quadlab.rti import RTIController
from quadlab.scenarios import Scenario
from quadlab.simulate import SimResult, closed_loop
from quadlab.sizes import N_INPUTS, N_STATES

PARAMS = QuadParams()
CONFIG = MPCConfig()
N = CONFIG.N
A_HOVER = hover_thrust(PARAMS)


# ---------------------------------------------------------------------------------------------
# Stage-wise references in the NLP
# ---------------------------------------------------------------------------------------------


def glide(v: float = 1.0, start=(0.0, 0.0, 1.5), n: int = N + 1) -> np.ndarray:
    """A level glide along x at speed v [m/s]: an exact trajectory of the model at hover
    thrust, sampled at the NMPC's nodes (n, 12)."""
    ref = np.tile(hover_state(*start), (n, 1))
    ref[:, X] += v * CONFIG.dt * np.arange(n)
    ref[:, VX] = v
    return ref


def test_point_to_point_is_every_node_given_the_target():
    sc = scenarios.get("three-pillars")
    nmpc = NMPC(PARAMS, CONFIG, sc.obstacles)
    one = nmpc.solve(sc.start, sc.target)
    every = nmpc.solve(
        sc.start, StageReference(np.tile(sc.target, (N + 1, 1)), np.full((N, N_INPUTS), A_HOVER))
    )
    assert one.success and every.success
    np.testing.assert_array_equal(every.U, one.U)
    np.testing.assert_array_equal(every.X, one.X)
    assert every.cost == one.cost and every.iterations == one.iterations
    # The same holds one warm-started sample later.
    s1 = one.X[1]
    again = nmpc.solve(s1, sc.target, warm_start=nmpc.next_warm_start(one))
    again_every = nmpc.solve(s1, np.tile(sc.target, (N + 1, 1)),
                             warm_start=nmpc.next_warm_start(every))
    np.testing.assert_array_equal(again_every.U, again.U)


@pytest.fixture(scope="module")
def free_nmpc():
    return NMPC(PARAMS, CONFIG, solver_options={"ipopt.tol": 1e-10})


def test_a_moving_reference_that_the_model_can_fly_is_tracked_exactly(free_nmpc):
    ref = glide(1.2)
    sol = free_nmpc.solve(ref[0], ref)
    assert sol.success
    np.testing.assert_allclose(sol.X, ref, atol=1e-5)
    np.testing.assert_allclose(sol.U, A_HOVER, atol=1e-4)
    assert sol.cost < 1e-8
    # One target for every node cannot do that: it pulls the glide to a stop.
    stop = free_nmpc.solve(ref[0], ref[-1])
    assert stop.cost > 1.0 and abs(stop.X[-1, VX]) < abs(ref[-1, VX]) - 0.1


def test_the_rti_tracks_stage_wise_references_too():
    rti = RTIController(PARAMS, CONFIG)
    ref = glide(0.8)
    sol = rti.solve(ref[0], ref)
    assert sol.success
    np.testing.assert_allclose(sol.X[:, POS], ref[:, POS], atol=1e-3)
    np.testing.assert_allclose(sol.X[:, VEL], ref[:, VEL], atol=1e-3)


# ---------------------------------------------------------------------------------------------
# Free space and the planner
# ---------------------------------------------------------------------------------------------

SETTINGS = GuidanceConfig()


def dense(points: np.ndarray, step: float = 0.01) -> np.ndarray:
    """The polyline sampled every ``step`` metres or closer, vertices included."""
    out = [points[:1]]
    for a, b in itertools.pairwise(points):
        n = max(2, math.ceil(np.linalg.norm(b - a) / step) + 1)
        out.append(a + np.linspace(0.0, 1.0, n)[1:, None] * (b - a))
    return np.concatenate(out)


@pytest.mark.parametrize("form", ["seed", "sdf"])
def test_keep_out_margin_is_where_the_nlp_constraint_reaches_zero(form):
    config = MPCConfig(box_form=form)
    box = Box(0.0, 4.0, -2.0, 2.0, 0.0, 4.0)
    # Out of the middle of the +x face, the smooth h changes sign at the keep-out surface.
    x = np.linspace(4.0, 6.0, 200001)
    h = constraint_field(box, config)(x, 0.0, 2.0)
    crossing = x[np.argmax(h >= 0)] - (4.0 + config.buffer_xy)
    margin = guidance.keep_out_margin(box, config)
    assert crossing == pytest.approx(margin, abs=2e-3)
    if form == "seed":
        assert margin == pytest.approx(math.log(1999) / 10)
    assert guidance.keep_out_margin(Cylinder(0, 0, 1), config) == 0.0


@pytest.mark.parametrize("name", [n for n in scenarios.names() if n not in scenarios.MOVING])
def test_the_planned_path_is_clear_of_the_keep_out_region(name):
    sc = scenarios.get(name)
    path = plan_path(sc.start[POS], sc.target[POS], sc.obstacles)
    assert path.reachable, path.message
    np.testing.assert_array_equal(path.points[0], sc.start[POS])
    np.testing.assert_array_equal(path.points[-1], sc.target[POS])
    keep = guidance.keep_out(sc.obstacles)
    along = dense(path.points)
    # The true clearance is positive, and the keep-out region is kept at the margin except
    # near an end that is itself nearer than that.
    assert np.min(min_clearance(along, sc.obstacles)) > 0
    ends = min_clearance(path.points[[0, -1]], keep)
    need = min(SETTINGS.margin, float(ends.min()))
    assert np.min(min_clearance(along, keep)) >= need - 0.5 * 0.25 * path.resolution - 1e-9
    # Every grid node kept the margin; the shortcut is never longer than the grid path.
    assert np.all(min_clearance(path.grid_points, keep) > SETTINGS.margin)
    grid_length = np.sum(np.linalg.norm(np.diff(path.grid_points, axis=0), axis=1))
    assert path.length <= grid_length + np.linalg.norm(path.grid_points[0] - sc.start[POS]) + \
        np.linalg.norm(path.grid_points[-1] - sc.target[POS]) + 1e-9
    assert path.length >= np.linalg.norm(sc.target[POS] - sc.start[POS])
    assert path.plan_time < 5.0  # a sanity bound; the 0.5 s target is measured, not tested


def test_planning_is_deterministic():
    sc = scenarios.get("cup")
    first, second = (plan_path(sc.start[POS], sc.target[POS], sc.obstacles) for _ in range(2))
    np.testing.assert_array_equal(first.points, second.points)
    np.testing.assert_array_equal(first.grid_points, second.grid_points)


def shell(centre, inner: float, thick: float = 0.3) -> tuple[Box, ...]:
    """Six walls that close a cube of half-size ``inner`` around ``centre``."""
    c, o = np.asarray(centre, dtype=float), inner + thick
    walls = []
    for axis in range(3):
        for sign in (-1, 1):
            lo, hi = c - o, c + o
            lo[axis], hi[axis] = (c[axis] + inner, c[axis] + o) if sign > 0 else \
                (c[axis] - o, c[axis] - inner)
            walls.append(Box(lo[0], hi[0], lo[1], hi[1], lo[2], hi[2]))
    return tuple(walls)


@pytest.mark.parametrize("which", ["start", "target"])
def test_an_enclosed_start_or_target_has_no_path_and_is_named(which):
    inside = np.array([3.0, 3.0, 3.0])
    free = np.array([-2.0, -2.0, 1.0])
    a, b = (inside, free) if which == "start" else (free, inside)
    path = plan_path(a, b, shell(inside, 1.5))
    assert not path.reachable
    assert which in path.message and str(inside.round(3).tolist()) in path.message
    np.testing.assert_array_equal(path.points, np.stack([a, b]))


def test_a_wall_from_bound_to_bound_leaves_no_path():
    config = MPCConfig()
    wall = Box(3.0, 3.5, -16.0, 16.0, -1.0, 7.0)
    path = plan_path([0.0, 0.0, 1.0], [6.0, 0.0, 1.0], [wall], config)
    assert not path.reachable and "no path" in path.message
    assert "start" in path.message and "target" in path.message


def test_needs_guidance_only_when_the_line_crosses_the_keep_out_region():
    for name in scenarios.names():
        if name not in scenarios.MOVING:  # their straight line is blocked only for a while
            assert guidance.needs_guidance(scenarios.get(name))
    pillar = Cylinder(3.0, 1.0, 0.3, 0.0, 2.0)
    clear = Scenario("beside", (pillar,), hover_state(0, 0, 1), hover_state(6, 0, 1), 8.0)
    assert not guidance.needs_guidance(clear)
    # A seed box 0.7 m beside the line: clear of the box, but inside its keep-out margin.
    box = Box(2.0, 3.0, 0.7, 2.0, 0.0, 2.0)
    near = Scenario("near", (box,), hover_state(0, 0, 1), hover_state(6, 0, 1), 8.0)
    assert guidance.needs_guidance(near)
    assert not guidance.needs_guidance(near, MPCConfig(box_form="sdf"))


# ---------------------------------------------------------------------------------------------
# The time law
# ---------------------------------------------------------------------------------------------


@settings(max_examples=60, deadline=None)
@given(
    st.floats(0.0, 30.0), st.floats(0.2, 2.0), st.floats(0.2, 5.0), st.floats(0.0, 2.0),
)
def test_the_trapezoid_is_continuous_and_keeps_its_limits(length, speed, accel, v0):
    law = TimeLaw(length, speed, accel, v0)
    T = law.duration
    t = np.linspace(0.0, T + 1.0, 20001)
    dt = t[1] - t[0]
    s, v, a = law(t)
    assert s[0] == 0.0 and s[-1] == pytest.approx(length, abs=1e-9)
    assert v[-1] == 0.0 and law(T)[1] == pytest.approx(0.0, abs=1e-9)
    # Within the limits: never backwards, never above cruise, never harder than accel.
    assert np.all(v >= -1e-12) and np.all(v <= speed + 1e-12)
    assert np.all(np.abs(a) <= accel + 1e-12)
    assert np.all(np.diff(s) >= -1e-12) and np.all(s <= length + 1e-9)
    # Continuous, and each the derivative of the one before (mid-point rule, exact for a
    # piecewise quadratic s away from the phase switches).
    assert np.max(np.abs(np.diff(s))) <= speed * dt + 1e-9
    assert np.max(np.abs(np.diff(v))) <= accel * dt + 1e-9
    mid = 0.5 * (v[1:] + v[:-1])
    np.testing.assert_allclose(np.diff(s) / dt, mid, atol=accel * dt + 1e-9)
    # On a short path the speed never reaches cruise: it peaks where the branches meet.
    v_start = min(v0, speed, math.sqrt(2 * accel * length))
    peak = min(speed, math.sqrt((2 * accel * length + v_start**2) / 2))
    assert v.max() == pytest.approx(max(peak, v_start), abs=accel * dt + 1e-9)


def test_the_time_law_inverts():
    law = TimeLaw(9.0, 1.5, 2.0)
    arcs = np.linspace(0.0, 9.0, 37)
    np.testing.assert_allclose(law(law.time_at(arcs))[0], arcs, atol=1e-4)
    # The closed form: accelerate 0.5625 m in 0.75 s, cruise 7.875 m in 5.25 s, brake 0.75 s.
    assert law.duration == pytest.approx(0.75 + 7.875 / 1.5 + 0.75, rel=1e-9)
    s, v, a = trapezoid(np.array([0.5, 3.0, 6.5]), 9.0, 1.5, 2.0)
    np.testing.assert_allclose(s, [0.25, 0.5625 + 1.5 * 2.25, 9.0 - 0.5 * 2.0 * 0.25**2])
    np.testing.assert_allclose(v, [1.0, 1.5, 0.5])
    np.testing.assert_allclose(a, [2.0, 0.0, -2.0])


# ---------------------------------------------------------------------------------------------
# The reference that advances with progress: PathGuide
# ---------------------------------------------------------------------------------------------


def distance_to_polyline(point: np.ndarray, points: np.ndarray) -> float:
    """The distance from a point (3,) to a polyline (P, 3), segment by segment."""
    best = math.inf
    for a, b in itertools.pairwise(points):
        ab = b - a
        u = np.clip(np.dot(point - a, ab) / max(np.dot(ab, ab), 1e-300), 0.0, 1.0)
        best = min(best, float(np.linalg.norm(point - (a + u * ab))))
    return best


def model_acceleration(ref: StageReference, d) -> np.ndarray:
    """The model's acceleration (K, 3) at each node's state under its thrusts and the force d."""
    f = make_dynamics(PARAMS, disturbance=True)
    force = np.zeros(3) if d is None else np.asarray(d)
    return np.array([np.asarray(f(s, np.concatenate([a, force]))).ravel()[VEL]
                     for s, a in zip(ref.s, ref.a, strict=False)])


@pytest.fixture(scope="module")
def wall():
    return scenarios.get("wall-across")


@pytest.fixture(scope="module")
def model():
    """A controller for its N, dt, params and config (no solver needed)."""
    return NMPC(PARAMS, CONFIG, solver=None)


def test_a_path_guide_plans_once_when_it_is_made(wall, model):
    guide = PathGuide(wall, model)
    assert guide.status == "planned" and len(guide.plans) == 1 and guide.plans[0][0] == 0.0
    path = guide.path
    assert path.reachable and guide.plans[0][1] is path
    np.testing.assert_array_equal(path.points[0], wall.start[POS])
    np.testing.assert_array_equal(path.points[-1], wall.target[POS])
    ref = guide(0.0, wall.start)
    assert isinstance(ref, StageReference) and ref.weights is None
    assert ref.s.shape == (N + 1, N_STATES) and ref.a.shape == (N, N_INPUTS)


def test_stage_references_follow_the_path_within_the_limits(wall, model):
    guide = PathGuide(wall, model)
    speed, bound = SETTINGS.cruise, np.asarray(CONFIG.state_upper)[VEL]
    s = wall.start.copy()
    for k in range(40):
        ref = guide(k * CONFIG.dt, s)
        S = ref.s
        # Continuous along the horizon: no node is farther from the last than cruise * dt.
        steps = np.linalg.norm(np.diff(S[:, POS], axis=0), axis=1)
        assert np.all(steps <= speed * CONFIG.dt + 1e-9)
        # On the path, at the speed of the path, within the velocity bound on every axis.
        assert distance_to_polyline(S[-1, POS], guide.path.points) < 1e-9
        assert np.all(np.linalg.norm(S[:, VEL], axis=1) <= speed + 1e-9)
        assert np.all(np.abs(S[:, VEL]) <= bound)
        np.testing.assert_allclose(np.diff(S[:, POS], axis=0) / CONFIG.dt,
                                   0.5 * (S[1:, VEL] + S[:-1, VEL]), atol=0.2)
        s = S[1].copy()  # a vehicle that flies the reference exactly


@pytest.mark.parametrize("d", [None, np.array([0.4, -0.3, 0.2])])
def test_each_node_holds_the_paths_acceleration_against_gravity_and_d(wall, model, d):
    # Node k's tilt and thrust, under the estimated force d, give the model the acceleration
    # of the time law: from rest, accel along the first leg of the path.
    ref = PathGuide(wall, model)(0.0, wall.start, d)
    first = ref.s[1, POS] - ref.s[0, POS]
    along = first / np.linalg.norm(first)
    acc = model_acceleration(ref, d)
    np.testing.assert_allclose(acc[0], SETTINGS.accel(CONFIG, PARAMS) * along, atol=1e-9)
    # Over each interval of one phase of the law (the same acceleration at both ends), the
    # nodes' velocities change by that acceleration times dt.
    steady = np.all(np.abs(acc[1:] - acc[:-1]) < 1e-9, axis=1)
    assert steady.sum() >= N // 2
    np.testing.assert_allclose((acc[:-1] * CONFIG.dt)[steady],
                               np.diff(ref.s[:N, VEL], axis=0)[steady], atol=1e-9)


def test_a_vehicle_held_back_is_not_chased_by_the_reference(wall, model):
    guide = PathGuide(wall, model)
    held = wall.start.copy()
    for k in range(100):  # ten seconds, and the vehicle never moves
        S = guide(k * CONFIG.dt, held).s
    assert np.linalg.norm(S[0, POS] - held[POS]) <= SETTINGS.lead + 1e-9
    assert len(guide.plans) == 1


@pytest.mark.parametrize("d", [None, np.array([0.5, 0.0, -0.3])])
def test_past_the_end_the_reference_is_the_steady_target(wall, model, d):
    guide = PathGuide(wall, model)
    law = TimeLaw(guide.path.length, SETTINGS.speed(CONFIG), SETTINGS.accel(CONFIG, PARAMS))
    s, samples = wall.start.copy(), math.ceil(law.duration / CONFIG.dt) + 5
    for k in range(samples):  # fly the reference exactly
        s = guide(k * CONFIG.dt, s, d).s[1].copy()
    ref = guide(samples * CONFIG.dt, wall.target, d)
    s_ref, a_ref = steady_target(wall.target, np.zeros(3) if d is None else d, PARAMS)
    np.testing.assert_allclose(ref.s, np.tile(s_ref, (N + 1, 1)), atol=1e-9)
    np.testing.assert_allclose(ref.a, np.tile(a_ref, (N, 1)), atol=1e-9)


def test_a_vehicle_that_strays_gets_a_new_path_from_where_it_is(wall, model):
    guide = PathGuide(wall, model)
    guide(0.0, wall.start)
    pushed = hover_state(0.5, 1.5, 1.0)
    S = guide(0.1, pushed).s
    assert len(guide.plans) == 2 and guide.plans[1][0] == 0.1
    np.testing.assert_array_equal(guide.path.points[0], pushed[POS])
    assert np.linalg.norm(S[0, POS] - pushed[POS]) < 1e-9


def test_without_a_path_the_guide_aims_at_the_steady_target(model):
    inside = np.array([3.0, 3.0, 3.0])
    sc = Scenario("enclosed", shell(inside, 1.5), hover_state(-2.0, -2.0, 1.0),
                  hover_state(*inside), 5.0, buffer_xy=0.0, buffer_z=0.0)
    guide = PathGuide(sc, model)
    assert guide.status == "no path" and not guide.path.reachable
    d = np.array([0.2, 0.1, 0.0])
    ref = guide(0.0, sc.start, d)
    s_ref, a_ref = steady_target(sc.target, d, PARAMS)
    np.testing.assert_allclose(ref.s, s_ref)
    np.testing.assert_allclose(ref.a, a_ref)


# ---------------------------------------------------------------------------------------------
# TrackingGuide and guide()
# ---------------------------------------------------------------------------------------------


def test_the_tracking_guide_gives_node_k_the_trajectory_at_t_plus_k_dt(model):
    traj = guidance.figure_eight()
    sc = guidance.figure_eight_scenario(traj)
    tracker = TrackingGuide(traj, sc, model)
    assert tracker.status == "tracking" and tracker.path.reachable
    t = 3.7
    d = np.array([-0.3, 0.2, 0.1])
    ref = tracker(t, sc.start, d)
    pos, vel, acc = traj(t + CONFIG.dt * np.arange(N + 1))
    np.testing.assert_allclose(ref.s[:, POS], pos)
    np.testing.assert_allclose(ref.s[:, VEL], vel)
    np.testing.assert_allclose(ref.s[:, PSI], sc.target[PSI])
    # Each node's tilt and thrust under d give the model the trajectory's acceleration.
    np.testing.assert_allclose(model_acceleration(ref, d), acc[:N], atol=1e-9)
    assert np.ptp(ref.s[:, PHI]) > 0 or np.ptp(ref.s[:, THETA]) > 0
    # Its path is the trajectory sampled, for the plots.
    times = np.arange(len(tracker.path.points)) * 0.05
    np.testing.assert_allclose(tracker.path.points, traj(times)[0])


def test_guide_plans_only_where_the_straight_line_is_blocked(model):
    blocked = scenarios.get("cup")
    pillar = Cylinder(3.0, 1.2, 0.3, 0.0, 2.0)
    free = Scenario("beside", (pillar,), hover_state(0, 0, 1), hover_state(6, 0, 1), 6.0)
    assert guidance.needs_guidance(blocked) and not guidance.needs_guidance(free)
    assert isinstance(guidance.guide(blocked, model), PathGuide)
    straight = guidance.guide(free, model)
    assert isinstance(straight, CorrectedTarget)
    d = np.array([0.3, 0.0, -0.2])
    s_ref, a_ref = steady_target(free.target, d, PARAMS)
    np.testing.assert_allclose(straight(0.0, free.start, d).s, s_ref)
    np.testing.assert_allclose(straight(0.0, free.start, d).a, a_ref)
    assert isinstance(guidance.guide(free, model, mode="always"), PathGuide)
    with pytest.raises(ValueError, match="mode must be one of 'auto', 'always'"):
        guidance.guide(free, model, mode="sometimes")


# ---------------------------------------------------------------------------------------------
# The guided closed loop
# ---------------------------------------------------------------------------------------------


def reach_time(result: SimResult) -> float:
    """The first time from which the vehicle stays at the target (5 cm, 5 cm/s); inf if never."""
    err = np.linalg.norm(result.states[:, POS] - result.target[POS], axis=1)
    speed = np.linalg.norm(result.states[:, VEL], axis=1)
    away = np.flatnonzero((err >= 0.05) | (speed >= 0.05))
    if away.size and away[-1] == len(err) - 1:
        return math.inf
    return float(result.t[away[-1] + 1]) if away.size else 0.0


@pytest.mark.parametrize("name", scenarios.TRAPS)
def test_each_trap_traps_the_plain_nmpc_and_the_guided_one_escapes(name):
    sc = scenarios.get(name)
    nmpc = NMPC(PARAMS, CONFIG, sc.obstacles)
    plain = closed_loop(nmpc, sc, t_end=8.0)
    summary = plain.summary()
    # A local minimum, not a failure: every solve succeeded, and the vehicle has come to rest
    # short of the target.
    assert plain.success.all() and summary.final_error > 1.0 and summary.final_speed < 0.05
    assert plain.guidance == "off" and plain.path is None and plain.references is None
    guided = closed_loop(nmpc, sc, reference=guidance.guide(sc, nmpc))
    summary = guided.summary()
    assert guided.guidance == "planned", guided.guidance
    assert summary.reached and summary.min_clearance > 0 and guided.success.all(), summary
    path_length = float(np.sum(np.linalg.norm(np.diff(guided.path, axis=0), axis=1)))
    assert reach_time(guided) <= 1.5 * path_length / SETTINGS.cruise
    assert guided.references.shape == (len(guided.solve_t), N + 1, N_STATES)


def test_auto_flies_point_to_point_where_the_line_is_free():
    pillar = Cylinder(3.0, 1.2, 0.3, 0.0, 2.0)
    sc = Scenario("beside", (pillar,), hover_state(0, 0, 1), hover_state(6, 0, 1), 6.0)
    nmpc = NMPC(PARAMS, CONFIG, sc.obstacles)
    auto = closed_loop(nmpc, sc, reference=guidance.guide(sc, nmpc), t_end=2.0)
    plain = closed_loop(nmpc, sc, t_end=2.0)
    assert auto.guidance == "off" and auto.path is None
    np.testing.assert_array_equal(auto.states, plain.states)
    always = closed_loop(nmpc, sc, reference=guidance.guide(sc, nmpc, mode="always"))
    assert always.guidance == "planned" and always.summary().reached


def test_the_figure_eight_is_tracked_to_a_centimetre():
    # One lap, flown as the full stack flies: the estimator, and the hold weights at the end.
    traj = guidance.figure_eight(laps=1)
    sc = guidance.figure_eight_scenario(traj)
    nmpc = NMPC(PARAMS, CONFIG, sc.obstacles)
    reference = Hold(TrackingGuide(traj, sc, nmpc), sc.target)
    result = closed_loop(nmpc, sc, None, EKF(PARAMS, CONFIG.dt), reference)
    summary = result.summary()
    assert result.guidance == "tracking" and summary.reached and result.success.all()
    assert summary.min_clearance > 0
    assert guidance.tracking_error(result, traj) < 0.01
    # It really flies the eight at speed: 1.5 m/s, round both lobes.
    speed = np.linalg.norm(result.states[:, VEL], axis=1)
    assert 1.4 < speed.max() < 1.6
    assert np.ptp(result.states[:, X]) > 4.5 and np.ptp(result.states[:, Y]) > 2.0


@settings(max_examples=3, deadline=None)
@example(x=3.0, thick=0.5, half=16.0, top=7.0, y0=0.0)  # from bound to bound: no path
@given(
    st.floats(2.0, 4.5), st.floats(0.3, 0.8), st.one_of(st.floats(0.5, 3.5), st.just(16.0)),
    st.one_of(st.floats(0.5, 3.5), st.just(7.0)), st.floats(-1.0, 1.0),
)
def test_random_walls_across_the_line_are_flown_round_or_reported(x, thick, half, top, y0):
    wall = Box(x, x + thick, y0 - half, y0 + half, -1.0 if top > 6 else 0.0, top)
    sc = Scenario("random-wall", (wall,), hover_state(0, 0, 1), hover_state(7, 0, 1), 1.0)
    path = plan_path(sc.start[POS], sc.target[POS], sc.obstacles)
    # No path: the flight reports it from its first sample on, and need not go on.
    t_end = 4.0 + 1.5 * path.length / SETTINGS.cruise if path.reachable else 0.3
    nmpc = NMPC(PARAMS, CONFIG, sc.obstacles)
    result = closed_loop(nmpc, sc, reference=guidance.guide(sc, nmpc), t_end=t_end)
    summary = result.summary()
    if not path.reachable:
        assert result.guidance == "no path" and half > 15 and top > 6
    else:
        assert result.guidance == "planned"
        assert summary.reached and summary.min_clearance > 0, (result.guidance, summary)


# ---------------------------------------------------------------------------------------------
# Plots of a guided flight
# ---------------------------------------------------------------------------------------------


def test_the_plots_draw_the_planned_path_and_the_reference():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from quadlab import plotting

    sc = scenarios.get("cup")
    nmpc = NMPC(PARAMS, CONFIG, sc.obstacles)
    guided = closed_loop(nmpc, sc, reference=guidance.guide(sc, nmpc), t_end=1.0)
    plain = closed_loop(nmpc, sc, t_end=1.0)

    def lines(fig, gid):
        return [line for ax in fig.axes for line in ax.get_lines() if line.get_gid() == gid]

    fig3d = plotting.plot_flight_3d(guided)
    (path,) = lines(fig3d, plotting.GID_PATH)
    np.testing.assert_allclose(np.column_stack(path.get_data_3d()), guided.path)
    (ref,) = lines(fig3d, plotting.GID_REFERENCE)
    np.testing.assert_allclose(np.column_stack(ref.get_data_3d()), guided.references[:, 0, :3])
    assert not lines(plotting.plot_flight_3d(plain), plotting.GID_PATH)

    top = plotting.plot_top_view({"plain": plain, "guided": guided})
    ax = top.axes[0]
    (path,) = lines(top, plotting.GID_PATH)
    np.testing.assert_allclose(np.column_stack(path.get_data()), guided.path[:, :2])
    boxes = [p for p in ax.patches if p.get_gid() == plotting.GID_BOX]
    assert len(boxes) == len(sc.obstacles)
    assert ax.get_aspect() == 1.0
    with pytest.raises(ValueError, match="at least one"):
        plotting.plot_top_view({})
    plt.close("all")


def test_the_cruise_speed_keeps_the_velocity_bounds_and_the_accel_the_tilt_bound():
    lower = list(CONFIG.state_lower)
    lower[VX] = -0.8
    slow = MPCConfig(state_lower=tuple(lower))
    assert SETTINGS.speed(CONFIG) == SETTINGS.cruise == 1.5
    assert SETTINGS.speed(slow) == 0.8
    assert SETTINGS.accel(CONFIG) == pytest.approx(0.2 * 9.81 * math.tan(math.pi / 4))
    for bad in ({"accel_share": 1.5}, {"cruise": 0.0}, {"margin": -0.1}, {"max_nodes": 10}):
        with pytest.raises(ValueError, match=f"GuidanceConfig.{next(iter(bad))}"):
            GuidanceConfig(**bad)
