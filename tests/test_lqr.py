"""Tests of quadlab.lqr: the linearised RK4 model and the discrete LQR at hover.

The Jacobians are checked against central finite differences of the RK4 map built here; the
gain against the Riccati equation itself and against the closed loop's spectral radius, for the
NMPC's weights and for random ones. Yaw symmetry gives an independent check of the heading
dependence: turning the hover point by psi turns the gain's world-frame x-y columns by psi.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from quadlab.dynamics import (
    PHI,
    POS,
    THETA,
    VEL,
    VX,
    VY,
    VZ,
    X,
    Y,
    Z,
    hover_state,
    hover_thrust,
    make_dynamics,
)
from quadlab.dynamics import R as YAW_RATE
from quadlab.integrators import make_rk4
from quadlab.lqr import LQR, dlqr, hover_lqr, linearise
from quadlab.params import MPCConfig, QuadParams

PARAMS = QuadParams()
CONFIG = MPCConfig()
A_HOVER = np.full(4, hover_thrust(PARAMS))


def rk4_map(params: QuadParams, dt: float):
    """The RK4 map ``(s, a) -> s_next`` over dt, as a numpy function."""
    F = make_rk4(make_dynamics(params), dt)
    return lambda s, a: np.asarray(F(s, a)).ravel()


def central_differences(f, s, a, h: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
    """d f / d s (12, 12) and d f / d a (12, 4) by central differences of step h."""
    A = np.column_stack([(f(s + h * e, a) - f(s - h * e, a)) / (2 * h) for e in np.eye(12)])
    B = np.column_stack([(f(s, a + h * e) - f(s, a - h * e)) / (2 * h) for e in np.eye(4)])
    return A, B


def riccati_residual(A, B, Q, R, P) -> np.ndarray:
    """``A' P A - A' P B (R + B' P B)^-1 B' P A + Q - P``: zero at the DARE's solution."""
    gain = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
    return A.T @ P @ A - A.T @ P @ B @ gain + Q - P


def spectral_radius(M: np.ndarray) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(M))))


def moving_tilted() -> tuple[np.ndarray, np.ndarray]:
    """A point away from hover: tilted, turning, moving, with unequal thrusts."""
    s = hover_state(1.0, -2.0, 1.5, psi=0.4)
    s[PHI], s[THETA] = 0.2, -0.15
    s[VEL] = (0.5, -0.3, 0.2)
    s[9:] = (0.3, -0.2, 0.1)
    return s, A_HOVER + np.array([0.3, -0.2, 0.1, 0.05])


@pytest.fixture(scope="module")
def hover_model() -> tuple[np.ndarray, np.ndarray]:
    return linearise(PARAMS, CONFIG.dt, hover_state(0.0, 0.0, 1.0), A_HOVER)


# -- the linearisation -------------------------------------------------------------------------


@pytest.mark.parametrize(
    "point",
    [
        pytest.param((hover_state(0.0, 0.0, 1.0), A_HOVER), id="hover"),
        pytest.param(moving_tilted(), id="moving-tilted"),
    ],
)
def test_jacobians_match_central_differences_of_the_rk4_map(point):
    s, a = point
    A, B = linearise(PARAMS, CONFIG.dt, s, a)
    assert A.shape == (12, 12) and B.shape == (12, 4)
    A_fd, B_fd = central_differences(rk4_map(PARAMS, CONFIG.dt), s, a)
    assert np.allclose(A, A_fd, rtol=1e-6, atol=1e-7)
    assert np.allclose(B, B_fd, rtol=1e-6, atol=1e-7)


def test_linearisation_at_hover_has_the_structure_of_the_physics(hover_model):
    A, B = hover_model
    dt, g, m = CONFIG.dt, PARAMS.g, PARAMS.m
    # Position integrates velocity; at hover a tilt accelerates the vehicle sideways by g.
    assert np.allclose(A[POS, VEL], dt * np.eye(3), atol=1e-12)
    assert A[X, THETA] == pytest.approx(g * dt**2 / 2, rel=1e-9)
    assert A[Y, PHI] == pytest.approx(-g * dt**2 / 2, rel=1e-9)
    # Each rotor's thrust lifts the vehicle by dt / m in vertical speed.
    assert np.allclose(B[VZ], dt / m, rtol=1e-9)
    assert np.allclose(B[Z], dt**2 / (2 * m), rtol=1e-9)


def test_linearisation_does_not_depend_on_the_position(hover_model):
    A, B = hover_model
    A_far, B_far = linearise(PARAMS, CONFIG.dt, hover_state(7.0, -3.0, 4.0), A_HOVER)
    assert np.array_equal(A, A_far) and np.array_equal(B, B_far)


@pytest.mark.parametrize(
    ("s_lin", "a_lin", "pattern"),
    [
        (np.zeros(11), A_HOVER, r"s_lin"),
        (np.full(12, np.nan), A_HOVER, r"s_lin"),
        (np.zeros(12), np.zeros(3), r"a_lin"),
    ],
)
def test_linearise_rejects_bad_points(s_lin, a_lin, pattern):
    with pytest.raises(ValueError, match=pattern):
        linearise(PARAMS, CONFIG.dt, s_lin, a_lin)


# -- the Riccati solution and the gain ---------------------------------------------------------


def check_lqr(A, B, Q, R) -> None:
    """The DARE holds, P is symmetric positive definite, K is its gain, A - B K is Schur."""
    K, P = dlqr(A, B, Q, R)
    assert K.shape == (4, 12) and P.shape == (12, 12)
    scale = max(1.0, np.abs(P).max())
    assert np.abs(riccati_residual(A, B, Q, R, P)).max() < 1e-8 * scale
    assert np.allclose(P, P.T, rtol=0, atol=1e-9 * scale)
    assert np.linalg.eigvalsh((P + P.T) / 2).min() > 0
    assert np.allclose(K, np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A), rtol=1e-9, atol=1e-12)
    assert spectral_radius(A - B @ K) < 1


def test_dlqr_solves_the_riccati_equation_for_the_nmpc_weights(hover_model):
    A, B = hover_model
    check_lqr(A, B, np.diag(CONFIG.q_diag), np.diag(CONFIG.r_diag))
    # Hover itself is not stable: the vehicle drifts (eigenvalues on the unit circle).
    assert spectral_radius(A) >= 1 - 1e-12


@given(
    q=st.lists(st.floats(0.1, 100.0), min_size=12, max_size=12),
    r=st.lists(st.floats(0.1, 10.0), min_size=4, max_size=4),
)
@settings(max_examples=5, deadline=None, derandomize=True)
def test_dlqr_stabilises_hover_for_any_positive_weights(hover_model, q, r):
    A, B = hover_model
    check_lqr(A, B, np.diag(q), np.diag(r))


def test_a_larger_control_weight_gives_a_gentler_gain(hover_model):
    A, B = hover_model
    Q = np.diag(CONFIG.q_diag)
    stiff, _ = dlqr(A, B, Q, np.eye(4))
    gentle, _ = dlqr(A, B, Q, 100 * np.eye(4))
    assert np.linalg.norm(gentle) < np.linalg.norm(stiff)


# -- the law at hover ----------------------------------------------------------------------------


def yaw_turn(psi: float) -> np.ndarray:
    """The (12, 12) map of a state error into a frame turned by psi about z: world-frame x-y
    position and velocity turn; z, the Euler angles (roll and pitch are heading-relative) and
    the body rates do not."""
    c, s = np.cos(psi), np.sin(psi)
    turn = np.array([[c, s], [-s, c]])
    T = np.eye(12)
    T[np.ix_([X, Y], [X, Y])] = turn
    T[np.ix_([VX, VY], [VX, VY])] = turn
    return T


def test_hover_lqr_is_the_nmpc_weighted_lqr_at_hover(hover_model):
    A, B = hover_model
    lqr = hover_lqr(PARAMS, CONFIG)
    K, P = dlqr(A, B, np.diag(CONFIG.q_diag), np.diag(CONFIG.r_diag))
    assert np.allclose(lqr.K, K, rtol=1e-9, atol=1e-12) and np.allclose(lqr.P, P, rtol=1e-9)
    assert np.array_equal(lqr.a_trim, A_HOVER)
    assert (lqr.thrust_min, lqr.thrust_max) == (CONFIG.thrust_min, CONFIG.thrust_max)
    assert spectral_radius(lqr.closed_loop_matrix(A, B)) < 1


@pytest.mark.parametrize("psi", [0.7, -2.0, np.pi])
def test_hover_lqr_depends_on_the_heading_by_a_yaw_turn(psi):
    K0, K = hover_lqr(PARAMS, CONFIG).K, hover_lqr(PARAMS, CONFIG, psi=psi).K
    assert not np.allclose(K, K0, atol=1e-3)
    # The same error seen from the turned frame gets the same thrusts.
    assert np.allclose(K, K0 @ yaw_turn(psi), rtol=0, atol=1e-9)


def test_hover_lqr_holds_any_position_with_the_same_law():
    lqr = hover_lqr(PARAMS, CONFIG)
    offset = hover_state(0.3, -0.2, 0.1)
    offset[VX] = 0.4
    near = lqr.control(hover_state(0.0, 0.0, 1.0) + offset, hover_state(0.0, 0.0, 1.0))
    far = lqr.control(hover_state(8.0, -5.0, 3.0) + offset, hover_state(8.0, -5.0, 3.0))
    assert np.allclose(near, far, rtol=0, atol=1e-12)
    assert np.array_equal(lqr.control(hover_state(8, -5, 3), hover_state(8, -5, 3)), A_HOVER)


def test_hover_lqr_brings_the_nonlinear_model_back_to_its_hold_point():
    lqr = hover_lqr(PARAMS, CONFIG)
    step = rk4_map(PARAMS, CONFIG.dt)
    hold = hover_state(2.0, 1.0, 1.5)
    s = hold + hover_state(0.3, -0.2, 0.2)
    s[VX] = 0.5
    start = np.abs(s - hold).max()
    for _ in range(60):  # 6 s
        s = step(s, lqr.control(s, hold))
    assert np.abs(s - hold).max() < 0.01 * start


def test_hover_lqr_uses_the_model_it_is_given():
    heavy = PARAMS.scaled(mass=1.5)
    lqr = hover_lqr(heavy, CONFIG)
    assert np.allclose(lqr.a_trim, hover_thrust(heavy))
    assert not np.allclose(lqr.K, hover_lqr(PARAMS, CONFIG).K, atol=1e-3)


@pytest.mark.parametrize("psi", [float("nan"), "0", None])
def test_hover_lqr_rejects_a_bad_heading(psi):
    with pytest.raises(ValueError, match=r"psi"):
        hover_lqr(PARAMS, CONFIG, psi=psi)


# -- saturation --------------------------------------------------------------------------------


def test_control_saturates_at_the_thrust_bounds():
    lqr = hover_lqr(PARAMS, CONFIG)
    hold = hover_state(0.0, 0.0, 1.0)
    # Far below the hold point, sinking, turned away and spinning: the yaw moment asks two
    # rotors for more than 15 N and the other two for less than 0.
    s = hover_state(0.0, 0.0, -4.0, psi=3.0)
    s[VZ], s[YAW_RATE] = -2.0, 9.0
    raw = lqr.a_trim - lqr.K @ (s - hold)
    assert raw.max() > CONFIG.thrust_max and raw.min() < CONFIG.thrust_min
    a = lqr.control(s, hold)
    assert np.array_equal(a, np.clip(raw, CONFIG.thrust_min, CONFIG.thrust_max))
    assert a.max() == CONFIG.thrust_max and a.min() == CONFIG.thrust_min
    # Inside the bounds the law is linear and unclipped, around the trim it is given.
    small = hold.copy()
    small[X] = 0.01
    trim = A_HOVER + 0.2
    assert np.allclose(lqr.control(small, hold, trim), trim - lqr.K @ (small - hold), atol=1e-15)


def test_control_saturates_at_the_bounds_of_the_law():
    law = LQR(np.eye(4, 12), np.eye(12), A_HOVER, thrust_min=1.0, thrust_max=1.5)
    s = np.zeros(12)
    s[:4] = (-10.0, 10.0, 0.0, 0.1)
    assert np.array_equal(law.control(s, np.zeros(12)), [1.5, 1.0, A_HOVER[2], A_HOVER[3] - 0.1])
