"""Tests of global guidance: stage-wise references in the NLP, the planner, the reference that
advances with progress, and the guided closed loop.

The references are checked against independent computations: the objective recomputed in numpy
with a reference per node, an exact trajectory of the model (a constant-velocity glide at hover
thrust, which the tracking NLP must reproduce at zero cost), the exact clearance of the planned
path, and the speed and acceleration of the time law worked out by differences.
"""

from __future__ import annotations

import itertools
import math

import casadi as ca
import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from quadlab import guidance, scenarios
from quadlab.dynamics import POS, VEL, VX, X, Y, hover_state, hover_thrust
from quadlab.guidance import GuidanceConfig, PathGuide, TimeLaw, plan_path, trapezoid
from quadlab.nmpc import NMPC, build_nlp, stage_cost
from quadlab.obstacles import Box, Cylinder, constraint_field, min_clearance
from quadlab.params import MPCConfig, QuadParams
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


@pytest.mark.parametrize("name", ["three-pillars", "crossing-walls"])
def test_point_to_point_is_every_node_given_the_target(name):
    sc = scenarios.get(name)
    nmpc = NMPC(PARAMS, CONFIG, sc.obstacles)
    one = nmpc.solve(sc.start, sc.target)
    every = nmpc.solve(
        sc.start, np.tile(sc.target, (N + 1, 1)), a_ref=np.full((N, N_INPUTS), A_HOVER)
    )
    assert one.success and every.success
    np.testing.assert_array_equal(every.U, one.U)
    np.testing.assert_array_equal(every.X, one.X)
    assert every.cost == one.cost and every.iterations == one.iterations
    # The same holds one warm-started sample later.
    s1 = one.X[1]
    again = nmpc.solve(s1, sc.target, nmpc.next_warm_start(one))
    again_every = nmpc.solve(s1, np.tile(sc.target, (N + 1, 1)), nmpc.next_warm_start(every))
    np.testing.assert_array_equal(again_every.U, again.U)


def test_the_objective_weighs_each_node_against_its_own_reference():
    nlp = build_nlp(PARAMS, CONFIG.with_(N=4), [Cylinder(1.0, 1.0, 0.3)])
    n = 4
    rng = np.random.default_rng(3)
    U = A_HOVER + rng.standard_normal((n, N_INPUTS))
    X = rng.standard_normal((n + 1, N_STATES))
    W = nlp.layout.pack(U, X, slack_state=np.zeros(nlp.layout.slack_state.shape))
    s_ref, a_ref = rng.standard_normal((n + 1, N_STATES)), rng.uniform(0, 3, (n, N_INPUTS))
    q, r, qf = rng.uniform(1, 9, N_STATES), rng.uniform(1, 9, N_INPUTS), rng.uniform(1, 9, 12)
    P = nlp.playout.pack(s0=X[0], s_ref=s_ref, q=q, r=r, qf=qf, a_ref=a_ref, rho=5.0)
    stages = sum(stage_cost(X[k] - s_ref[k], U[k] - a_ref[k], q, r) for k in range(n))
    terminal = (X[n] - s_ref[n]) @ np.diag(qf) @ (X[n] - s_ref[n])
    assert float(nlp.cost(W, P)) == pytest.approx(stages + terminal, rel=1e-12)
    f = ca.Function("f", [nlp.problem["x"], nlp.problem["p"]], [nlp.problem["f"]])
    assert float(f(W, P)) == pytest.approx(stages + terminal, rel=1e-12)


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
    rti = RTIController(PARAMS)
    ref = glide(0.8)
    sol = rti.solve(ref[0], ref)
    assert sol.success
    np.testing.assert_allclose(sol.X[:, POS], ref[:, POS], atol=1e-3)
    np.testing.assert_allclose(sol.X[:, VEL], ref[:, VEL], atol=1e-3)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"s_ref": np.zeros((N, N_STATES))}, r"s_ref must have shape \(12,\) or \(21, 12\)"),
        ({"s_ref": np.zeros(13)}, r"s_ref must have shape \(12,\)"),
        ({"s_ref": np.full((N + 1, N_STATES), np.nan)}, r"s_ref must be finite"),
        ({"a_ref": np.zeros((N + 1, N_INPUTS))}, r"a_ref must have shape \(4,\) or \(20, 4\)"),
        ({"a_ref": np.zeros(3)}, r"a_ref must have shape \(4,\)"),
    ],
)
def test_bad_references_are_refused_by_name(free_nmpc, kwargs, match):
    args = {"s_ref": hover_state(1.0, 0.0, 1.0)} | kwargs
    with pytest.raises(ValueError, match=match):
        free_nmpc.solve(hover_state(0.0, 0.0, 1.0), **args)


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


@pytest.mark.parametrize("name", scenarios.names())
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
# The reference that advances with progress
# ---------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def wall_guide():
    sc = scenarios.get("wall-across")
    guide = PathGuide()
    guide.begin(sc, NMPC(PARAMS, CONFIG))
    return sc, guide


def test_stage_references_follow_the_path_within_the_limits(wall_guide):
    sc, guide = wall_guide
    guide.begin(sc, NMPC(PARAMS, CONFIG))
    speed, bound = SETTINGS.cruise, np.asarray(CONFIG.state_upper)[VEL]
    s = sc.start.copy()
    for k in range(40):
        S, A = guide.references(k * CONFIG.dt, s)
        assert S.shape == (N + 1, N_STATES) and A.shape == (N, N_INPUTS)
        # Continuous along the horizon: no node is farther from the last than cruise * dt.
        steps = np.linalg.norm(np.diff(S[:, POS], axis=0), axis=1)
        assert np.all(steps <= speed * CONFIG.dt + 1e-9)
        # On the path, at the speed of the path, within the velocity bound on every axis.
        assert np.max(guidance._project(guide.path.points, guide.path.arc_length, S[-1, POS],
                                        0.0, guide.path.length)[1]) < 1e-9
        assert np.all(np.linalg.norm(S[:, VEL], axis=1) <= speed + 1e-9)
        assert np.all(np.abs(S[:, VEL]) <= bound)
        np.testing.assert_allclose(np.diff(S[:, POS], axis=0) / CONFIG.dt,
                                   0.5 * (S[1:, VEL] + S[:-1, VEL]), atol=0.2)
        s = S[1].copy()  # a vehicle that flies the reference exactly


def test_a_vehicle_held_back_is_not_chased_by_the_reference(wall_guide):
    sc, guide = wall_guide
    guide.begin(sc, NMPC(PARAMS, CONFIG))
    held = sc.start.copy()
    for k in range(100):  # ten seconds, and the vehicle never moves
        S, _ = guide.references(k * CONFIG.dt, held)
    assert np.linalg.norm(S[0, POS] - held[POS]) <= SETTINGS.lead + 1e-9
    assert len(guide.plans) == 1


def test_past_the_end_the_reference_is_the_target_at_rest(wall_guide):
    sc, guide = wall_guide
    guide.begin(sc, NMPC(PARAMS, CONFIG))
    guide._progress = guide.path.length - 0.2
    S, A = guide.references(0.0, sc.target)
    np.testing.assert_allclose(S, np.tile(sc.target, (N + 1, 1)), atol=1e-12)
    np.testing.assert_allclose(A, A_HOVER, atol=1e-12)


def test_a_vehicle_that_strays_gets_a_new_path_from_where_it_is(wall_guide):
    sc, guide = wall_guide
    guide.begin(sc, NMPC(PARAMS, CONFIG))
    guide.references(0.0, sc.start)
    pushed = hover_state(0.5, 1.5, 1.0)
    S, _ = guide.references(0.1, pushed)
    assert len(guide.plans) == 2 and guide.plans[1][0] == 0.1
    np.testing.assert_array_equal(guide.path.points[0], pushed[POS])
    assert np.linalg.norm(S[0, POS] - pushed[POS]) < 1e-9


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


# crossing-walls-mid: the default soft-bound NMPC happens to slip under the walls (they float
# from 1.4 m); with the seed's hard state bounds it hovers in the corner, as the issue found.
TRAP_CONFIGS = {
    "wall-across": CONFIG, "cup": CONFIG, "crossing-walls-mid": MPCConfig(soft_states=False),
}


@pytest.mark.parametrize("name", scenarios.TRAPS)
def test_each_trap_traps_the_plain_nmpc_and_the_guided_one_escapes(name):
    sc = scenarios.get(name)
    nmpc = NMPC(PARAMS, TRAP_CONFIGS[name], sc.obstacles)
    plain = closed_loop(nmpc, sc, guidance=None)
    summary = plain.summary()
    # A local minimum, not a failure: every solve succeeded, and the vehicle is stuck short.
    assert plain.success.all() and not summary.reached and summary.final_error > 1.0
    assert plain.guidance == "off" and plain.path is None and plain.references is None
    guided = closed_loop(nmpc, sc)  # the default: "auto" plans here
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
    auto, plain = closed_loop(nmpc, sc), closed_loop(nmpc, sc, guidance=None)
    assert auto.guidance == "off" and auto.path is None
    np.testing.assert_array_equal(auto.states, plain.states)
    always = closed_loop(nmpc, sc, guidance="always")
    assert always.guidance == "planned" and always.summary().reached


def test_a_guided_result_saves_and_loads_its_path_and_references(tmp_path):
    sc = scenarios.get("cup")
    result = closed_loop(NMPC(PARAMS, CONFIG, sc.obstacles), sc, t_end=1.0)
    back = SimResult.load(result.save(tmp_path / "cup"))
    assert back.guidance == "planned"
    np.testing.assert_array_equal(back.path, result.path)
    np.testing.assert_array_equal(back.references, result.references)
    with pytest.raises(ValueError, match="guidance"):
        closed_loop(NMPC(PARAMS, CONFIG, sc.obstacles), sc, guidance="sometimes")


def test_the_figure_eight_is_tracked_to_a_centimetre():
    traj = guidance.figure_eight()
    sc = guidance.figure_eight_scenario(traj)
    result = closed_loop(NMPC(PARAMS, CONFIG, sc.obstacles), sc, guidance=traj)
    summary = result.summary()
    assert result.guidance == "tracking" and summary.reached and result.success.all()
    assert summary.min_clearance > 0
    assert guidance.tracking_error(result, traj) < 0.01
    # It really flies the eight at speed: 1.5 m/s, round both lobes.
    speed = np.linalg.norm(result.states[:, VEL], axis=1)
    assert 1.4 < speed.max() < 1.6
    assert np.ptp(result.states[:, X]) > 4.5 and np.ptp(result.states[:, Y]) > 2.0


@settings(max_examples=4, deadline=None)
@example(x=3.0, thick=0.5, half=16.0, top=7.0, y0=0.0)  # from bound to bound: no path
@given(
    st.floats(2.0, 4.5), st.floats(0.3, 0.8), st.one_of(st.floats(0.5, 3.5), st.just(16.0)),
    st.one_of(st.floats(0.5, 3.5), st.just(7.0)), st.floats(-1.0, 1.0),
)
def test_random_walls_across_the_line_are_flown_round_or_reported(x, thick, half, top, y0):
    wall = Box(x, x + thick, y0 - half, y0 + half, -1.0 if top > 6 else 0.0, top)
    sc = Scenario("random-wall", (wall,), hover_state(0, 0, 1), hover_state(7, 0, 1), 1.0)
    path = plan_path(sc.start[POS], sc.target[POS], sc.obstacles)
    t_end = 4.0 + 1.5 * path.length / SETTINGS.cruise
    result = closed_loop(NMPC(PARAMS, CONFIG, sc.obstacles), sc, t_end=t_end)
    summary = result.summary()
    if result.guidance == "no path":
        assert not path.reachable and half > 15 and top > 6
    else:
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
    guided = closed_loop(nmpc, sc, t_end=1.0)
    plain = closed_loop(nmpc, sc, t_end=1.0, guidance=None)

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
