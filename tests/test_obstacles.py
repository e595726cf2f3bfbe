"""Tests of quadlab.obstacles: the smooth constraints' signs, gradients and zero level sets, the
exact clearance against brute force, open-loop NMPC paths, and the checks at the door."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest
from scipy.spatial import cKDTree

from quadlab import scenarios
from quadlab.dynamics import POS, X, Y, Z, hover_state, hover_thrust
from quadlab.nmpc import NMPC, WarmStart
from quadlab.obstacles import (
    Box,
    Cylinder,
    box_sdf_constraint,
    box_seed_constraint,
    clearance,
    constraint,
    cylinder_constraint,
    grown,
    min_clearance,
    smooth_step,
)
from quadlab.params import MPCConfig, QuadParams

NAN = float("nan")
CONFIG = MPCConfig()
SDF = MPCConfig(box_form="sdf")
STANDING = Cylinder(1.0, 2.0, 0.3, 0.0, 1.5)
FLOATING = Cylinder(4.0, 4.0, 0.35, 0.5, 2.2)  # seed scenario 3's
BOX = Box(1.0, 3.0, -1.0, 0.5, 0.5, 2.0)
WALL = scenarios.get("crossing-walls").obstacles[0]

_x, _y, _z = ca.SX.sym("x"), ca.SX.sym("y"), ca.SX.sym("z")


def field(expr_builder, obstacle, config: MPCConfig) -> ca.Function:
    """The constraint h(x, y, z) of one obstacle as a numeric CasADi Function."""
    return ca.Function("h", [_x, _y, _z], [expr_builder(obstacle, _x, _y, _z, config)])


def evaluate(f: ca.Function, points) -> np.ndarray:
    """h at each row of points (K, 3); a scalar Function maps over columns by itself."""
    pts = np.atleast_2d(np.asarray(points, dtype=float))
    return np.asarray(f(pts[:, 0][None, :], pts[:, 1][None, :], pts[:, 2][None, :])).ravel()


# ---------------------------------------------------------------------------------------------
# Signs of the smooth constraints (h >= 0 is allowed)
# ---------------------------------------------------------------------------------------------


def test_smooth_step_is_a_logistic_that_never_overflows():
    u = np.array([-1e4, -1.0, 0.0, 1.0, 1e4])
    s = np.asarray(smooth_step(ca.DM(u), 10.0)).ravel()
    np.testing.assert_allclose(s[1:4], 1 / (1 + np.exp(-10 * u[1:4])), rtol=1e-12)
    assert s[0] == 0.0 and s[-1] == 1.0 and np.all(np.isfinite(s))


def test_standing_cylinder_signs():
    h = field(cylinder_constraint, STANDING, CONFIG)
    cx, cy, r, top = STANDING.cx, STANDING.cy, STANDING.r, STANDING.z_max
    inside = [(cx, cy, 0.7), (cx + 0.2, cy, 0.1), (cx, cy - 0.25, top - 0.1)]
    within_buffer = [(cx + r + 0.05, cy, 0.7)]
    outside = [(cx + 1.0, cy, 0.7), (cx, cy - 0.5, 1.4), (cx + 0.3, cy + 0.3, 0.5)]
    above = [(cx + 0.1, cy, top + 0.3), (cx, cy + 0.2, top + 1.0)]
    assert np.all(evaluate(h, inside) < 0)
    assert np.all(evaluate(h, within_buffer) < 0)
    assert np.all(evaluate(h, outside) > 0)
    assert np.all(evaluate(h, above) > 0)


def test_on_the_axis_above_the_top_the_violation_is_far_below_solver_tolerance():
    # h = -S(z) (r + b)^2 on the axis: never > 0, but S vanishes like exp(-k dz) (and rounds
    # to exactly 0 in the tanh form).
    h = field(cylinder_constraint, STANDING, CONFIG)
    values = evaluate(h, [(STANDING.cx, STANDING.cy, STANDING.z_max + dz) for dz in (0.3, 1.0)])
    assert np.all(values <= 0) and np.all(values > -1e-9)


def test_floating_cylinder_signs():
    h = field(cylinder_constraint, FLOATING, CONFIG)
    cx, cy = FLOATING.cx, FLOATING.cy
    inside = [(cx, cy, 1.3), (cx + 0.3, cy, 0.6), (cx, cy, 2.1)]
    outside = [(cx + 1.0, cy, 1.3), (cx, cy - 0.8, 0.2)]
    above = [(cx + 0.1, cy, 2.6)]
    below = [(cx + 0.1, cy, 0.2), (cx + 0.2, cy + 0.1, 0.05)]
    assert np.all(evaluate(h, inside) < 0)
    assert np.all(evaluate(h, outside) > 0)
    assert np.all(evaluate(h, above) > 0)
    assert np.all(evaluate(h, below) > 0)


def test_a_standing_cylinder_has_no_bottom_switch():
    # A standing cylinder ignores its z_min switch, so a point just above the ground is inside.
    h = field(cylinder_constraint, STANDING, CONFIG)
    assert evaluate(h, [(STANDING.cx, STANDING.cy, -0.2)])[0] < 0


@pytest.mark.parametrize("builder", [box_seed_constraint, box_sdf_constraint])
def test_box_signs(builder):
    h = field(builder, BOX, CONFIG)
    c = BOX.centre
    inside = [c, (BOX.x_min + 0.05, c[1], c[2]), (c[0], BOX.y_max - 0.05, BOX.z_max - 0.05)]
    outside = [(BOX.x_max + 1.5, c[1], c[2]), (c[0], BOX.y_min - 1.5, c[2]), (-2.0, 3.0, 4.0)]
    above = [(c[0], c[1], BOX.z_max + 1.5)]
    below = [(c[0], c[1], BOX.z_min - 1.5)]
    assert np.all(evaluate(h, inside) < 0)
    for points in (outside, above, below):
        assert np.all(evaluate(h, points) > 0)


def test_seed_box_keeps_out_far_beyond_the_buffer_and_the_sdf_box_does_not():
    near = [(BOX.x_max + 0.3, BOX.centre[1], BOX.centre[2])]
    assert evaluate(field(box_seed_constraint, BOX, CONFIG), near)[0] < 0
    assert evaluate(field(box_sdf_constraint, BOX, CONFIG), near)[0] > 0


def test_constraint_dispatches_on_type_and_form():
    p = [(BOX.x_max + 0.3, BOX.centre[1], BOX.centre[2]), (1.2, 2.1, 1.5)]
    for obstacle, config, builder in (
        (STANDING, CONFIG, cylinder_constraint),
        (BOX, CONFIG, box_seed_constraint),
        (BOX, SDF, box_sdf_constraint),
    ):
        expected = evaluate(field(builder, obstacle, config), p)
        np.testing.assert_array_equal(evaluate(field(constraint, obstacle, config), p), expected)
    with pytest.raises(ValueError, match="Cylinder or a Box"):
        constraint("wall", 0.0, 0.0, 0.0, CONFIG)


# ---------------------------------------------------------------------------------------------
# Gradients against central finite differences
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("builder", "obstacle"),
    [
        (cylinder_constraint, STANDING),
        (cylinder_constraint, FLOATING),
        (box_seed_constraint, BOX),
        (box_sdf_constraint, BOX),
        (box_seed_constraint, WALL),
        (box_sdf_constraint, WALL),
    ],
    ids=["standing", "floating", "seed-box", "sdf-box", "seed-wall", "sdf-wall"],
)
@pytest.mark.parametrize("steepness", [10.0, 100.0])
def test_gradient_matches_central_differences(builder, obstacle, steepness):
    config = MPCConfig(cyl_steepness=steepness, box_beta=steepness / 10, sdf_sharpness=steepness)
    xyz = ca.vertcat(_x, _y, _z)
    expr = builder(obstacle, _x, _y, _z, config)
    h = ca.Function("h", [xyz], [expr])
    grad = ca.Function("g", [xyz], [ca.gradient(expr, xyz)])
    lo, hi = _bounds(obstacle)
    rng = np.random.default_rng(7)
    step = 1e-6
    for p in rng.uniform(lo - 1.0, hi + 1.0, size=(200, 3)):
        analytic = np.asarray(grad(p)).ravel()
        numeric = np.array(
            [float(h(p + step * e) - h(p - step * e)) / (2 * step) for e in np.eye(3)]
        )
        scale = max(1.0, np.abs(analytic).max(), abs(float(h(p))))
        np.testing.assert_allclose(analytic, numeric, atol=1e-6 * scale, rtol=1e-5)


def _bounds(obstacle) -> tuple[np.ndarray, np.ndarray]:
    if isinstance(obstacle, Cylinder):
        lo = np.array([obstacle.cx - obstacle.r, obstacle.cy - obstacle.r, obstacle.z_min])
        hi = np.array([obstacle.cx + obstacle.r, obstacle.cy + obstacle.r, obstacle.z_max])
        return lo, hi
    return obstacle.centre - obstacle.half_size, obstacle.centre + obstacle.half_size


# ---------------------------------------------------------------------------------------------
# Exact clearance against brute-force sampling of the surface
# ---------------------------------------------------------------------------------------------

SPACING = 0.01  # [m] between surface samples; a surface point is within SPACING of one


def _disc(cx: float, cy: float, r: float, z: float, spacing: float) -> np.ndarray:
    rings = [np.array([[cx, cy, z]])]
    for rho in np.arange(spacing, r + spacing / 2, spacing):
        n = math.ceil(2 * math.pi * rho / spacing)
        t = np.linspace(0, 2 * math.pi, n, endpoint=False)
        rings.append(np.column_stack([cx + rho * np.cos(t), cy + rho * np.sin(t), np.full(n, z)]))
    return np.vstack(rings)


def cylinder_surface(cyl: Cylinder, spacing: float = SPACING) -> np.ndarray:
    """Points on the side and on the two discs, no further apart than ``spacing``."""
    n_t = math.ceil(2 * math.pi * cyl.r / spacing)
    n_z = math.ceil((cyl.z_max - cyl.z_min) / spacing) + 1
    t, z = np.meshgrid(
        np.linspace(0, 2 * math.pi, n_t, endpoint=False), np.linspace(cyl.z_min, cyl.z_max, n_z)
    )
    side = np.column_stack(
        [cyl.cx + cyl.r * np.cos(t).ravel(), cyl.cy + cyl.r * np.sin(t).ravel(), z.ravel()]
    )
    return np.vstack(
        [
            side,
            _disc(cyl.cx, cyl.cy, cyl.r, cyl.z_min, spacing),
            _disc(cyl.cx, cyl.cy, cyl.r, cyl.z_max, spacing),
        ]
    )


def box_surface(box: Box, spacing: float = SPACING) -> np.ndarray:
    """Points on the six faces on grids no coarser than ``spacing``."""
    lo, hi = box.centre - box.half_size, box.centre + box.half_size
    axes = [np.linspace(lo[i], hi[i], math.ceil((hi[i] - lo[i]) / spacing) + 1) for i in range(3)]
    faces = []
    for i in range(3):
        j, k = [a for a in range(3) if a != i]
        u, v = np.meshgrid(axes[j], axes[k])
        for value in (lo[i], hi[i]):
            face = np.empty((u.size, 3))
            face[:, i], face[:, j], face[:, k] = value, u.ravel(), v.ravel()
            faces.append(face)
    return np.vstack(faces)


def inside(points: np.ndarray, obstacle) -> np.ndarray:
    if isinstance(obstacle, Cylinder):
        radial = np.hypot(points[:, 0] - obstacle.cx, points[:, 1] - obstacle.cy)
        return (
            (radial < obstacle.r)
            & (obstacle.z_min < points[:, 2])
            & (points[:, 2] < obstacle.z_max)
        )
    lo, hi = obstacle.centre - obstacle.half_size, obstacle.centre + obstacle.half_size
    return np.all((lo < points) & (points < hi), axis=1)


def brute_force_clearance(points: np.ndarray, surface: np.ndarray, obstacle) -> np.ndarray:
    distance, _ = cKDTree(surface).query(points)
    return np.where(inside(points, obstacle), -distance, distance)


def edge_points(obstacle) -> np.ndarray:
    """Points whose nearest surface point lies on an edge or corner (and a few plain ones)."""
    if isinstance(obstacle, Cylinder):
        cx, cy, r, lo, hi = obstacle.cx, obstacle.cy, obstacle.r, obstacle.z_min, obstacle.z_max
        return np.array(
            [
                [cx + r + 0.2, cy, hi + 0.15],  # beside the rim, above the top: the top edge
                [cx - r - 0.05, cy + 0.1, hi + 0.4],
                [cx, cy - r - 0.3, lo - 0.2],  # below and beside: the bottom edge
                [cx, cy, hi + 0.5],  # above the centre: the top disc
                [cx + 0.5 * r, cy, lo - 0.3],  # below: the bottom disc
                [cx + r + 0.4, cy, 0.5 * (lo + hi)],  # beside: the side
                [cx + 0.1, cy, hi - 0.05],  # inside, near the top
            ]
        )
    lo, hi = obstacle.centre - obstacle.half_size, obstacle.centre + obstacle.half_size
    c = obstacle.centre
    return np.array(
        [
            [hi[0] + 0.2, c[1], hi[2] + 0.3],  # an edge
            [lo[0] - 0.3, lo[1] - 0.2, lo[2] - 0.1],  # a corner
            [hi[0] + 0.1, hi[1] + 0.1, c[2]],  # a vertical edge
            [c[0], c[1], hi[2] + 0.4],  # a face
            c,  # deepest inside
            [hi[0] - 0.05, c[1], c[2]],  # just inside a face
        ]
    )


@pytest.mark.parametrize(
    "obstacle",
    [STANDING, FLOATING, Cylinder(0.0, 0.0, 1.0, 0.0, 1.1), BOX, WALL],
    ids=["standing", "floating", "wide-low", "box", "wall"],
)
def test_clearance_matches_brute_force(obstacle):
    surface = (
        cylinder_surface(obstacle) if isinstance(obstacle, Cylinder) else box_surface(obstacle)
    )
    lo, hi = _bounds(obstacle)
    rng = np.random.default_rng(3)
    points = np.vstack([rng.uniform(lo - 0.8, hi + 0.8, size=(400, 3)), edge_points(obstacle)])
    exact = clearance(points, obstacle)
    brute = brute_force_clearance(points, surface, obstacle)
    # Samples lie on the surface, so brute force can only overestimate the distance to it.
    assert np.all(np.abs(brute) >= np.abs(exact) - 1e-9)
    assert np.all(np.abs(brute) <= np.abs(exact) + SPACING)
    assert np.all(np.sign(brute) == np.sign(exact))


def test_clearance_at_known_points():
    c = STANDING
    rim = clearance([c.cx + c.r + 0.3, c.cy, c.z_max + 0.4], c)[0]
    assert rim == pytest.approx(0.5)  # a 3-4-5 triangle to the rim
    assert clearance([c.cx, c.cy, c.z_max + 0.2], c)[0] == pytest.approx(0.2)
    assert clearance([c.cx, c.cy, 0.75], c)[0] == pytest.approx(-c.r)
    assert clearance(BOX.centre, BOX)[0] == pytest.approx(-BOX.half_size.min())


def test_min_clearance_is_the_smallest_over_obstacles():
    pts = np.array([[0.0, 0.0, 1.0], [2.0, 2.0, 0.5], [5.0, 5.0, 5.0]])
    both = min_clearance(pts, [STANDING, BOX])
    np.testing.assert_allclose(both, np.minimum(clearance(pts, STANDING), clearance(pts, BOX)))
    assert np.all(min_clearance(pts, []) == np.inf)
    with pytest.raises(ValueError, match=r"shape \(K, 3\)"):
        clearance(np.zeros((4, 2)), BOX)


def test_grown_adds_the_buffers():
    g = grown(STANDING, 0.08, 0.05)
    assert (g.r, g.z_min, g.z_max) == pytest.approx((0.38, -0.05, 1.55))
    b = grown(BOX, 0.08, 0.05)
    np.testing.assert_allclose(b.half_size, BOX.half_size + np.array([0.08, 0.08, 0.05]))


# ---------------------------------------------------------------------------------------------
# Where the box constraints' zero level sets sit
# ---------------------------------------------------------------------------------------------


def ray_root(f: ca.Function, origin: np.ndarray, direction: np.ndarray, far: float = 5.0):
    """The point where h crosses zero going out from ``origin`` (h < 0 there) along a ray."""
    lo, hi = 0.0, far
    assert evaluate(f, origin)[0] < 0 < evaluate(f, origin + far * direction)[0]
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if evaluate(f, origin + mid * direction)[0] < 0:
            lo = mid
        else:
            hi = mid
    return origin + 0.5 * (lo + hi) * direction


@pytest.mark.parametrize("box", [BOX, WALL], ids=["box", "wall"])
def test_sdf_zero_level_set_lies_within_2_cm_inside_the_buffered_faces(box):
    f = field(box_sdf_constraint, box, SDF)
    buffered = grown(box, SDF.buffer_xy, SDF.buffer_z)
    rng = np.random.default_rng(11)
    directions = rng.normal(size=(150, 3))
    directions = np.vstack([directions, np.eye(3), -np.eye(3), [[1, 1, 1], [-1, 1, -1]]])
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    roots = np.array([ray_root(f, box.centre, d) for d in directions])
    gap = clearance(roots, buffered)
    # The smooth maximum only overestimates the exact one, so the roots lie on or inside.
    assert np.all(gap <= 1e-9)
    assert np.all(gap >= -0.02)
    # On the middle of a face the smooth maximum is the exact one.
    np.testing.assert_allclose(gap[150:156], 0.0, atol=1e-6)


def test_seed_box_zero_level_set_lies_about_ln_m_over_beta_outside_a_face():
    big = Box(-2.0, 2.0, -2.0, 2.0, 0.0, 4.0)  # large next to 1/beta, so one sigmoid matters
    for M, beta in ((2000.0, 10.0), (200.0, 30.0), (20.0, 10.0)):
        config = MPCConfig(box_M=M, box_beta=beta)
        f = field(box_seed_constraint, big, config)
        root = ray_root(f, big.centre, np.array([1.0, 0.0, 0.0]), far=4.0)
        margin = root[0] - (big.x_max + config.buffer_xy)
        assert margin == pytest.approx(math.log(M) / beta, abs=0.01)


def test_seed_wall_margin_is_smaller_above_a_thin_wall_than_across_it():
    f = field(box_seed_constraint, WALL, CONFIG)
    bx, bz = CONFIG.buffer_xy, CONFIG.buffer_z
    across = ray_root(f, WALL.centre, np.array([1.0, 0.0, 0.0]))[0] - (WALL.x_max + bx)
    above = ray_root(f, WALL.centre, np.array([0.0, 0.0, 1.0]))[2] - (WALL.z_max + bz)
    assert 0.7 < above < across < 0.8
    # Above the wall both sigmoids across its thickness are below 1: their product shrinks M.
    t = WALL.x_max - WALL.x_min + 2 * bx
    s_half = 1 / (1 + math.exp(-CONFIG.box_beta * t / 2))
    expected = math.log(CONFIG.box_M * s_half**2) / CONFIG.box_beta
    assert above == pytest.approx(expected, abs=0.005)


# ---------------------------------------------------------------------------------------------
# Open-loop NMPC paths keep their clearance
# ---------------------------------------------------------------------------------------------


def route_guess(controller: NMPC, waypoints) -> WarmStart:
    """A first guess that follows a polyline at constant speed, hovering thrust throughout."""
    wp = np.asarray(waypoints, dtype=float)
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(wp, axis=0), axis=1))])
    t = np.linspace(0.0, arc[-1], controller.N + 1)
    states = np.zeros((controller.N + 1, 12))
    states[:, POS] = np.column_stack([np.interp(t, arc, wp[:, i]) for i in range(3)])
    thrusts = np.full((controller.N, 4), hover_thrust(controller.params))
    return WarmStart(controller.nlp.layout.pack(thrusts, states))


def required_clearance(config: MPCConfig) -> float:
    return min(config.buffer_xy, config.buffer_z) - 0.01


def assert_safe_progress(sol, start, target, config: MPCConfig, obstacles) -> None:
    assert sol.success, sol.status
    assert np.min(min_clearance(sol.X[1:, POS], obstacles)) >= required_clearance(config)
    # Safety alone would also hold for a plan that stays put.
    assert np.linalg.norm(sol.X[-1, POS] - target[POS]) < 0.5 * np.linalg.norm(
        start[POS] - target[POS]
    )


@pytest.mark.parametrize("target_z", [1.0, 2.5], ids=["around", "over"])
def test_open_loop_path_around_or_over_one_cylinder_keeps_the_buffer(target_z):
    cyl = Cylinder(1.8, 0.15, 0.3, 0.0, 1.5)
    start, target = hover_state(0.0, 0.0, 1.0), hover_state(3.6, 0.0, target_z)
    sol = NMPC(QuadParams(), CONFIG, [cyl]).solve(start, target)
    assert_safe_progress(sol, start, target, CONFIG, [cyl])


def test_open_loop_path_under_a_floating_cylinder_keeps_the_buffer():
    start, target = hover_state(2.8, 2.8, 0.2), hover_state(5.2, 5.2, 0.2)
    sol = NMPC(QuadParams(), CONFIG, [FLOATING]).solve(start, target)
    assert_safe_progress(sol, start, target, CONFIG, [FLOATING])
    assert np.max(sol.X[:, Z]) < FLOATING.z_min  # under it, not around it


@pytest.mark.parametrize("form", ["seed", "sdf"])
def test_open_loop_path_over_the_crossing_walls_keeps_the_buffer(form):
    scenario = scenarios.get("crossing-walls")
    config = MPCConfig(N=40, box_form=form)
    sol = NMPC(QuadParams(), config, scenario.obstacles).solve(scenario.start, scenario.target)
    assert_safe_progress(sol, scenario.start, scenario.target, config, scenario.obstacles)


@pytest.mark.parametrize("form", ["seed", "sdf"])
def test_open_loop_path_under_the_crossing_walls_keeps_the_buffer(form):
    scenario = scenarios.get("crossing-walls")
    config = MPCConfig(N=60, box_form=form)
    controller = NMPC(QuadParams(), config, scenario.obstacles)
    under = [(0, 0, 0), (1, 1, 0.3), (5.5, 5.5, 0.3), tuple(scenario.target[POS])]
    guess = route_guess(controller, under)
    sol = controller.solve(scenario.start, scenario.target, warm_start=guess)
    assert_safe_progress(sol, scenario.start, scenario.target, config, scenario.obstacles)
    below = np.all(np.abs(sol.X[:, [X, Y]] - 4.0) < 0.2, axis=1)  # where the walls cross
    assert np.any(below) and np.all(sol.X[below, Z] < 1.4)


# ---------------------------------------------------------------------------------------------
# Checks at the door
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("r", [0.0, -0.3])
def test_cylinder_rejects_a_non_positive_radius(r):
    with pytest.raises(ValueError, match=r"Cylinder\.r must be > 0"):
        Cylinder(0.0, 0.0, r)


@pytest.mark.parametrize(("lo", "hi"), [(1.0, 1.0), (2.0, 1.0)])
def test_cylinder_rejects_inverted_heights(lo, hi):
    with pytest.raises(ValueError, match="z_min < z_max"):
        Cylinder(0.0, 0.0, 0.3, lo, hi)


@pytest.mark.parametrize("name", ["cx", "cy", "r", "z_min", "z_max"])
@pytest.mark.parametrize(
    ("value", "message"),
    [
        (NAN, "finite"),
        (math.inf, "finite"),
        (-math.inf, "finite"),
        ("1.0", "real number"),
        (None, "real number"),
        (True, "real number"),
        ([1.0], "real number"),
    ],
)
def test_cylinder_rejects_non_finite_or_non_numbers(name, value, message):
    fields = {"cx": 0.0, "cy": 0.0, "r": 0.3, "z_min": 0.0, "z_max": 1.5, name: value}
    with pytest.raises(ValueError, match=rf"Cylinder\.{name} must be .*{message}"):
        Cylinder(**fields)


@pytest.mark.parametrize("axis", "xyz")
@pytest.mark.parametrize("hi", [1.0, 0.5])
def test_box_rejects_inverted_faces(axis, hi):
    faces = {"x_min": 0.0, "x_max": 2.0, "y_min": 0.0, "y_max": 2.0, "z_min": 1.0, "z_max": 2.0}
    faces[f"{axis}_min"], faces[f"{axis}_max"] = 1.0, hi
    with pytest.raises(ValueError, match=f"{axis}_min < {axis}_max"):
        Box(**faces)


@pytest.mark.parametrize("name", ["x_min", "x_max", "y_min", "y_max", "z_min", "z_max"])
@pytest.mark.parametrize(
    ("value", "message"),
    [(NAN, "finite"), (math.inf, "finite"), ("2", "real number"), (None, "real number")],
)
def test_box_rejects_non_finite_or_non_numbers(name, value, message):
    faces = {"x_min": 0.0, "x_max": 2.0, "y_min": 0.0, "y_max": 2.0, "z_min": 1.0, "z_max": 2.0}
    faces[name] = value
    with pytest.raises(ValueError, match=rf"Box\.{name} must be .*{message}"):
        Box(**faces)


def test_numpy_numbers_are_accepted():
    cyl = Cylinder(np.float64(1.0), np.int64(2), np.float32(0.5))
    assert cyl.r == 0.5 and not cyl.floating
    assert FLOATING.floating


@pytest.mark.parametrize("obstacle", [FLOATING, Box(0.0, 1.0, 0.0, 1.0, 0.0, 1.0)])
@pytest.mark.parametrize(("which", "value"), [("buffer_xy", -0.01), ("buffer_z", math.nan)])
def test_grown_refuses_a_negative_or_nan_buffer(obstacle, which, value):
    buffers = {"buffer_xy": 0.1, "buffer_z": 0.1, which: value}
    with pytest.raises(ValueError, match=rf"grown: {which} must be"):
        grown(obstacle, **buffers)


def test_clearance_and_grown_reject_other_types():
    for func, args in ((clearance, ([0.0, 0.0, 0.0], "pillar")), (grown, ("pillar", 0.1, 0.1))):
        with pytest.raises(ValueError, match="Cylinder or a Box"):
            func(*args)
