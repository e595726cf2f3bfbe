"""Tests of quadlab.dynamics: equilibria, symmetries, the sense of each moment, the rotation."""

from __future__ import annotations

from typing import get_args

import casadi as ca
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from quadlab import dynamics, sizes
from quadlab.dynamics import (
    ANG,
    EULER_RATE_VARIANTS,
    INPUT_NAMES,
    PHI,
    POS,
    PSI,
    RATE,
    STATE_NAMES,
    THETA,
    VEL,
    VX,
    VY,
    VZ,
    P,
    Q,
    R,
    X,
    Y,
    Z,
    body_to_world,
    force_moments,
    hover_state,
    hover_thrust,
    make_dynamics,
    rhs,
    rotation_matrix,
)
from quadlab.integrators import make_rk4
from quadlab.params import EulerRates, QuadParams

PARAMS = QuadParams()
F_FULL = make_dynamics(PARAMS)
F_SMALL = make_dynamics(PARAMS, euler_rates="small_angle")
HOVER = hover_thrust(PARAMS)

# Thrust patterns that each excite one moment only (see the force-moment map).
ROLL = np.array([-1.0, 1.0, 1.0, -1.0])
PITCH = np.array([-1.0, -1.0, 1.0, 1.0])
YAW = np.array([1.0, -1.0, 1.0, -1.0])

angle = st.floats(-1.2, 1.2)  # well away from the ZYX singularity at theta = +-pi/2


def sdot(s, a, f=F_FULL) -> np.ndarray:
    return f(s, a).full().ravel()


def state(**values) -> np.ndarray:
    s = np.zeros(12)
    for name, v in values.items():
        s[STATE_NAMES.index(name)] = v
    return s


def elementary_rotation(phi: float, theta: float, psi: float) -> np.ndarray:
    """Rz(psi) Ry(theta) Rx(phi) built from the three elementary rotations in numpy."""
    c, s = np.cos, np.sin
    rx = np.array([[1, 0, 0], [0, c(phi), -s(phi)], [0, s(phi), c(phi)]])
    ry = np.array([[c(theta), 0, s(theta)], [0, 1, 0], [-s(theta), 0, c(theta)]])
    rz = np.array([[c(psi), -s(psi), 0], [s(psi), c(psi), 0], [0, 0, 1]])
    return rz @ ry @ rx


# ---------------------------------------------------------------------------------------------
# Names and indices
# ---------------------------------------------------------------------------------------------


def test_index_constants_match_the_names():
    consts = (X, Y, Z, PHI, THETA, PSI, VX, VY, VZ, P, Q, R)
    assert consts == tuple(range(12))
    assert STATE_NAMES == ("x", "y", "z", "phi", "theta", "psi", "vx", "vy", "vz", "p", "q", "r")
    assert INPUT_NAMES == ("a1", "a2", "a3", "a4")
    blocks = [range(12)[sl] for sl in (POS, ANG, VEL, RATE)]
    assert [list(b) for b in blocks] == [[0, 1, 2], [3, 4, 5], [6, 7, 8], [9, 10, 11]]


def test_dynamics_function_shape():
    assert F_FULL.size_in(0) == (12, 1) and F_FULL.size_in(1) == (4, 1)
    assert F_FULL.size_out(0) == (12, 1)


# ---------------------------------------------------------------------------------------------
# Force-moment map
# ---------------------------------------------------------------------------------------------


def test_force_moments_reads_like_the_map():
    a = np.array([1.0, 2.0, 3.0, 1.5])
    f1, roll, pitch, yaw = force_moments(a, PARAMS)
    L, c = PARAMS.arm, PARAMS.c_yaw
    np.testing.assert_allclose(
        [f1, roll, pitch, yaw],
        [
            7.5,
            L * (2.0 + 3.0 - 1.0 - 1.5),
            L * (3.0 + 1.5 - 1.0 - 2.0),
            c * (1.0 - 2.0 + 3.0 - 1.5),
        ],
        rtol=1e-15,
    )


def test_force_moments_is_linear_and_symbolic():
    a = ca.SX.sym("a", 4)
    jac = ca.jacobian(ca.vertcat(*force_moments(a, PARAMS)), a)
    L, c = PARAMS.arm, PARAMS.c_yaw
    mixer = np.array([[1, 1, 1, 1], [-L, L, L, -L], [-L, -L, L, L], [c, -c, c, -c]])
    np.testing.assert_allclose(ca.DM(jac).full(), mixer, rtol=1e-15)


# ---------------------------------------------------------------------------------------------
# Hover, symmetry, and the sense of each moment
# ---------------------------------------------------------------------------------------------


def test_hover_thrust_is_a_quarter_of_the_weight():
    assert HOVER == pytest.approx(PARAMS.m * PARAMS.g / 4, rel=1e-15)
    heavy = QuadParams(m=1.0)
    assert hover_thrust(heavy) == pytest.approx(2 * HOVER, rel=1e-15)


@pytest.mark.parametrize("euler_rates", ["full", "small_angle"])
@pytest.mark.parametrize("where", [(0, 0, 0, 0), (1.0, -2.0, 3.0, 0.7), (-4.0, 5.0, 1.5, -2.5)])
def test_hover_is_an_equilibrium(euler_rates, where):
    f = make_dynamics(PARAMS, euler_rates=euler_rates)
    s = hover_state(*where)
    assert s[Z] == where[2] and s[PSI] == where[3]
    np.testing.assert_allclose(sdot(s, np.full(4, HOVER), f), 0.0, atol=1e-12)


def test_hover_holds_for_other_parameters():
    p = QuadParams(m=1.3, g=3.7)
    f = make_dynamics(p)
    np.testing.assert_allclose(sdot(hover_state(), np.full(4, hover_thrust(p)), f), 0, atol=1e-12)


@settings(max_examples=60, deadline=None)
@given(phi=angle, theta=angle, psi=st.floats(-3.2, 3.2), thrust=st.floats(0.0, 15.0))
def test_equal_thrusts_never_rotate_the_vehicle(phi, theta, psi, thrust):
    s = state(phi=phi, theta=theta, psi=psi)
    ds = sdot(s, np.full(4, thrust))
    np.testing.assert_allclose(ds[RATE], 0.0, atol=1e-12)
    np.testing.assert_allclose(ds[ANG], 0.0, atol=1e-12)


@pytest.mark.parametrize(
    ("pattern", "axis"), [(ROLL, P), (PITCH, Q), (YAW, R)], ids=["roll", "pitch", "yaw"]
)
def test_each_moment_turns_about_its_own_axis_in_the_positive_sense(pattern, axis):
    s = hover_state()
    ds = sdot(s, HOVER + 0.1 * pattern)
    others = [i for i in (P, Q, R) if i != axis]
    assert ds[axis] > 0
    np.testing.assert_allclose(ds[others], 0.0, atol=1e-12)
    # The moment pattern leaves the total thrust alone, so the vehicle still hovers.
    np.testing.assert_allclose(ds[VEL], 0.0, atol=1e-12)
    # Reversing the pattern reverses the rotation.
    assert sdot(s, HOVER - 0.1 * pattern)[axis] == pytest.approx(-ds[axis], rel=1e-12)


def test_angular_accelerations_are_moment_over_inertia():
    d = 0.1
    ds_roll = sdot(hover_state(), HOVER + d * ROLL)
    ds_pitch = sdot(hover_state(), HOVER + d * PITCH)
    ds_yaw = sdot(hover_state(), HOVER + d * YAW)
    assert ds_roll[P] == pytest.approx(4 * d * PARAMS.arm / PARAMS.Ix, rel=1e-12)
    assert ds_pitch[Q] == pytest.approx(4 * d * PARAMS.arm / PARAMS.Iy, rel=1e-12)
    assert ds_yaw[R] == pytest.approx(4 * d * PARAMS.c_yaw / PARAMS.Iz, rel=1e-12)


def test_positive_roll_pushes_towards_minus_y_and_positive_pitch_towards_plus_x():
    """Tilting the thrust vector: R e3 = (cos phi sin theta, -sin phi, ...) at psi = 0."""
    F = make_rk4(F_FULL, 0.01, substeps=2)
    for pattern, axis, vel, sign in ((ROLL, PHI, VY, -1), (PITCH, THETA, VX, +1)):
        s = hover_state()
        for k in range(30):
            a = HOVER + (0.02 * pattern if k < 10 else -0.02 * pattern if k < 20 else 0)
            s = F(s, a).full().ravel()
        assert s[axis] > 0.01
        assert sign * s[vel] > 0
        np.testing.assert_allclose(s[[i for i in (PHI, THETA, PSI) if i != axis]], 0, atol=1e-12)


def test_gyroscopic_coupling_follows_eulers_equations():
    p_, q_, r_ = 0.3, -0.7, 1.1
    ds = sdot(state(p=p_, q=q_, r=r_), np.full(4, HOVER))
    ix, iy, iz = PARAMS.Ix, PARAMS.Iy, PARAMS.Iz
    np.testing.assert_allclose(
        ds[RATE], [(iy - iz) / ix * q_ * r_, (iz - ix) / iy * p_ * r_, (ix - iy) / iz * p_ * q_]
    )


# ---------------------------------------------------------------------------------------------
# Translation: free fall and the rotated thrust
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("euler_rates", ["full", "small_angle"])
def test_free_fall_is_exact_under_rk4(euler_rates):
    f = make_dynamics(PARAMS, euler_rates=euler_rates)
    dt, n = 0.05, 40
    F = make_rk4(f, dt)
    s0 = state(x=1.0, y=-2.0, z=10.0, vx=0.5, vy=-0.3, vz=2.0, phi=0.2, theta=-0.1, psi=0.4)
    s = s0.copy()
    for _ in range(n):
        s = F(s, np.zeros(4)).full().ravel()
    t = dt * n
    g = PARAMS.g
    assert s[Z] == pytest.approx(s0[Z] + s0[VZ] * t - g * t**2 / 2, abs=1e-12)
    assert s[VZ] == pytest.approx(s0[VZ] - g * t, abs=1e-12)
    assert s[X] == pytest.approx(s0[X] + s0[VX] * t, abs=1e-12)
    assert s[Y] == pytest.approx(s0[Y] + s0[VY] * t, abs=1e-12)
    np.testing.assert_allclose(s[ANG], s0[ANG], atol=1e-12)


@settings(max_examples=60, deadline=None)
@given(
    phi=angle,
    theta=angle,
    psi=st.floats(-3.2, 3.2),
    a=st.lists(st.floats(0.0, 15.0), min_size=4, max_size=4),
)
def test_world_acceleration_is_the_rotated_body_thrust(phi, theta, psi, a):
    s = state(phi=phi, theta=theta, psi=psi, vx=0.3, p=0.2, q=-0.1, r=0.5)
    ds = sdot(s, np.array(a))
    thrust_body = np.array([0.0, 0.0, sum(a)])
    expected = elementary_rotation(phi, theta, psi) @ thrust_body / PARAMS.m
    expected[2] -= PARAMS.g
    np.testing.assert_allclose(ds[VEL], expected, atol=1e-12)
    np.testing.assert_allclose(ds[POS], s[VEL], atol=1e-15)


@settings(max_examples=60, deadline=None)
@given(phi=angle, theta=angle, psi=st.floats(-3.2, 3.2))
def test_rotation_matrix_is_intrinsic_zyx(phi, theta, psi):
    rot = ca.DM(rotation_matrix(phi, theta, psi)).full()
    ref = Rotation.from_euler("ZYX", [psi, theta, phi]).as_matrix()
    np.testing.assert_allclose(rot, ref, atol=1e-12)
    np.testing.assert_allclose(rot, elementary_rotation(phi, theta, psi), atol=1e-12)
    np.testing.assert_allclose(rot.T @ rot, np.eye(3), atol=1e-12)
    assert np.linalg.det(rot) == pytest.approx(1.0, abs=1e-12)


def test_rhs_uses_the_same_rotation_as_rotation_matrix():
    s, a = ca.SX.sym("s", 12), ca.SX.sym("a", 4)
    acc = rhs(s, a, PARAMS)[VEL]
    rot = rotation_matrix(s[PHI], s[THETA], s[PSI])
    gap = acc - (rot @ ca.vertcat(0, 0, ca.sum1(a)) / PARAMS.m - ca.vertcat(0, 0, PARAMS.g))
    check = ca.Function("gap", [s, a], [gap])
    rng = np.random.default_rng(7)
    for _ in range(20):
        sv = rng.uniform(-1.2, 1.2, 12)
        np.testing.assert_allclose(check(sv, rng.uniform(0, 15, 4)).full(), 0, atol=1e-12)


@settings(max_examples=60, deadline=None)
@given(phi=angle, theta=angle, psi=st.floats(-3.2, 3.2))
def test_body_to_world_is_the_numeric_rotation(phi, theta, psi):
    rot = body_to_world(np.array([phi, theta, psi]))
    assert isinstance(rot, np.ndarray) and rot.shape == (3, 3)
    ref = Rotation.from_euler("ZYX", [psi, theta, phi]).as_matrix()
    np.testing.assert_allclose(rot, ref, atol=1e-12)
    # The symbolic rotation, evaluated: the same to round-off.
    np.testing.assert_allclose(rot, ca.DM(rotation_matrix(phi, theta, psi)).full(), atol=1e-15)


def test_body_to_world_takes_the_angles_of_a_state():
    s = state(phi=0.3, theta=-0.2, psi=1.1)
    thrust_axis = body_to_world(s[ANG])[:, 2]
    ds = sdot(s, np.full(4, HOVER))
    # Hover thrust along the tilted body z axis: the acceleration is the rotated thrust minus g.
    np.testing.assert_allclose(ds[VEL], thrust_axis * 4 * HOVER / PARAMS.m - [0, 0, PARAMS.g])


@pytest.mark.parametrize(
    ("angles", "message"),
    [
        ((0.1, 0.2), r"angles must have shape \(3,\), got \(2,\)"),
        (np.zeros(12), r"angles must have shape \(3,\), got \(12,\)"),
        ((0.1, np.nan, 0.0), r"angles must be finite, got \[0\.1, nan, 0\.0\]"),
        ("level", r"angles must be a sequence of numbers, got 'level'"),
    ],
)
def test_body_to_world_rejects_bad_angles(angles, message):
    with pytest.raises(ValueError, match=message):
        body_to_world(angles)


def test_external_force_adds_to_the_acceleration():
    f = make_dynamics(PARAMS, disturbance=True)
    assert f.size_in(1) == (7, 1)
    wind = np.array([0.2, -0.1, 0.05])
    ds = sdot(hover_state(), np.concatenate([np.full(4, HOVER), wind]), f)
    np.testing.assert_allclose(ds[VEL], wind / PARAMS.m, atol=1e-12)


# ---------------------------------------------------------------------------------------------
# The two Euler-rate variants
# ---------------------------------------------------------------------------------------------


def test_full_euler_rates_match_the_zyx_kinematics():
    phi, theta, p_, q_, r_ = 0.4, -0.3, 0.5, -0.2, 0.8
    ds = sdot(state(phi=phi, theta=theta, p=p_, q=q_, r=r_), np.full(4, HOVER))
    # Euler rates from body rates: omega = W(phi, theta) d/dt(phi, theta, psi), inverted here.
    w = np.array(
        [
            [1, 0, -np.sin(theta)],
            [0, np.cos(phi), np.sin(phi) * np.cos(theta)],
            [0, -np.sin(phi), np.cos(phi) * np.cos(theta)],
        ]
    )
    np.testing.assert_allclose(ds[ANG], np.linalg.solve(w, [p_, q_, r_]), atol=1e-12)


def test_small_angle_euler_rates_are_the_body_rates():
    s = state(phi=0.4, theta=-0.3, p=0.5, q=-0.2, r=0.8)
    np.testing.assert_allclose(sdot(s, np.full(4, HOVER), F_SMALL)[ANG], s[RATE], atol=1e-15)


def _relative_gap(tilt: float) -> float:
    s = state(phi=tilt, theta=tilt, psi=0.3, p=0.5, q=-0.4, r=0.8)
    full = sdot(s, np.full(4, HOVER))[ANG]
    small = sdot(s, np.full(4, HOVER), F_SMALL)[ANG]
    return float(np.linalg.norm(full - small) / np.linalg.norm(full))


def test_euler_rate_variants_agree_at_small_angles_and_differ_at_large():
    assert _relative_gap(1e-3) < 2e-3
    assert _relative_gap(0.5) > 0.2
    # The gap is first order in the tilt.
    assert _relative_gap(1e-4) == pytest.approx(_relative_gap(1e-3) / 10, rel=0.02)


def _manoeuvre_gap(tilt: float) -> float:
    """Largest Euler-angle gap between the variants after 1 s of yawing from a tilted hover."""
    angles = []
    for f in (F_FULL, F_SMALL):
        F = make_rk4(f, 0.02)
        s = state(phi=tilt, theta=tilt)
        for _ in range(50):
            s = F(s, HOVER + 0.05 * YAW).full().ravel()
        angles.append(s[ANG])
    return float(np.abs(angles[0] - angles[1]).max())


def test_euler_rate_variants_over_a_manoeuvre():
    """Yawing while tilted: the small-angle model misses how the Euler angles mix."""
    # The manoeuvre turns psi by about 0.25 rad; the gap is a fraction of the tilt.
    assert _manoeuvre_gap(1e-3) < 1e-3
    assert _manoeuvre_gap(0.5) > 0.1
    assert _manoeuvre_gap(1e-2) == pytest.approx(10 * _manoeuvre_gap(1e-3), rel=0.01)


def test_euler_rate_variants_are_the_literal_type():
    assert EULER_RATE_VARIANTS == get_args(EulerRates) == ("full", "small_angle")
    # Every variant builds, and each one gives a different model away from level flight.
    s, a = state(phi=0.4, theta=-0.3, p=0.5, q=-0.2, r=0.8), np.full(4, HOVER)
    rates = {v: tuple(sdot(s, a, make_dynamics(PARAMS, v))[ANG]) for v in EULER_RATE_VARIANTS}
    assert len(set(rates.values())) == len(EULER_RATE_VARIANTS)


@pytest.mark.parametrize("bad", ["exact", "Full", "", None, 1])
def test_rhs_rejects_an_unknown_euler_rate_variant(bad):
    s, a = ca.SX.sym("s", 12), ca.SX.sym("a", 4)
    listed = ", ".join(repr(v) for v in get_args(EulerRates))
    with pytest.raises(ValueError, match=rf"euler_rates must be one of {listed}, got {bad!r}"):
        rhs(s, a, PARAMS, euler_rates=bad)
    with pytest.raises(ValueError, match="euler_rates"):
        make_dynamics(PARAMS, euler_rates=bad)


def test_model_builders_refuse_other_parameter_objects():
    for build in (make_dynamics, hover_thrust):
        with pytest.raises(ValueError, match=r"params must be a QuadParams, got dict"):
            build({"m": 0.5})


@pytest.mark.parametrize(("name", "value"), [("x", np.nan), ("z", "1.0"), ("psi", True)])
def test_hover_state_rejects_a_bad_coordinate(name, value):
    with pytest.raises(ValueError, match=rf"hover_state: {name} must be"):
        hover_state(**{name: value})


def test_sizes_have_one_home():
    assert (sizes.N_STATES, sizes.N_INPUTS) == (len(STATE_NAMES), len(INPUT_NAMES)) == (12, 4)
    assert "N_STATES" not in dynamics.__all__ and "N_INPUTS" not in dynamics.__all__


def test_make_dynamics_defaults_to_the_seed_parameters():
    s, a = hover_state(z=1.0), np.array([0.5, 1.0, 2.0, 3.0])
    np.testing.assert_array_equal(sdot(s, a, make_dynamics()), sdot(s, a, F_FULL))
