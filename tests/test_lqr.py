"""Tests of quadlab.lqr: the linearised RK4 model and the discrete LQR at hover.

The Jacobians are checked against central finite differences of the RK4 map built here; the
gain against the Riccati equation itself and against the closed loop's spectral radius, for the
NMPC's weights and for random ones; one Riccati step against the one-stage LQ problem solved
by its normal equations, and the terminal level sets against a maximisation of each constraint
on the ellipsoid by scipy's optimiser. Yaw symmetry gives an independent check of the heading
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
from quadlab.lqr import (
    LQR,
    constraint_rows,
    dlqr,
    ellipsoid_levels,
    hover_lqr,
    linearise,
    riccati_step,
)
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


# -- one Riccati step --------------------------------------------------------------------------


def random_system(rng, n: int = 4, m: int = 2):
    """A random (A, B), an SPD stage weight Q, R and an SPD cost-to-go P."""
    A, B = rng.normal(size=(n, n)), rng.normal(size=(n, m))
    G, H, S = rng.normal(size=(n, n)), rng.normal(size=(m, m)), rng.normal(size=(n, n))
    return A, B, G @ G.T + np.eye(n), H @ H.T + np.eye(m), S @ S.T + 0.1 * np.eye(n)


@pytest.mark.parametrize("seed", range(3))
def test_riccati_step_is_the_cost_of_one_more_stage(seed):
    # min_u e'Qe + u'Ru + (Ae + Bu)' P (Ae + Bu) is a quadratic in u, minimised here by solving
    # its normal equations for each unit e: the minimum is e' P_next e.
    rng = np.random.default_rng(seed)
    A, B, Q, R, P = random_system(rng)
    P_next = riccati_step(P, A, B, Q, R)
    for e in rng.normal(size=(5, 4)):
        u = np.linalg.lstsq(R + B.T @ P @ B, -B.T @ P @ A @ e, rcond=None)[0]
        cost = e @ Q @ e + u @ R @ u + (A @ e + B @ u) @ P @ (A @ e + B @ u)
        assert e @ P_next @ e == pytest.approx(cost, rel=1e-9)
    assert np.allclose(P_next, P_next.T, atol=1e-9 * np.abs(P_next).max())


def test_the_dare_solution_is_the_fixed_point_of_the_riccati_step(hover_model):
    A, B = hover_model
    Q, R = np.diag(CONFIG.q_diag), np.diag(CONFIG.r_diag)
    _, P = dlqr(A, B, Q, R)
    assert np.abs(riccati_step(P, A, B, Q, R) - P).max() <= 1e-9 * np.abs(P).max()
    # And the recursion from P = 0 converges to it (the LQ cost of ever longer horizons).
    Pk = np.zeros_like(P)
    for _ in range(3000):
        Pk = riccati_step(Pk, A, B, Q, R)
    assert np.abs(Pk - P).max() <= 1e-6 * np.abs(P).max()


# -- terminal level sets -----------------------------------------------------------------------


def largest_value_on_ellipsoid(P, c) -> float:
    """max c'e subject to e' P e <= 1, found by scipy's SLSQP (independent of the formula)."""
    from scipy.optimize import minimize

    cons = {"type": "ineq", "fun": lambda e: 1 - e @ P @ e, "jac": lambda e: -2 * P @ e}
    start = np.linalg.solve(P, c)
    start /= np.sqrt(start @ P @ start) * 2
    res = minimize(lambda e: -c @ e, start, jac=lambda e: -c, constraints=[cons],
                   method="SLSQP", options={"ftol": 1e-12, "maxiter": 500})
    assert res.success, res.message
    return -res.fun


@pytest.mark.parametrize("seed", range(3))
def test_ellipsoid_levels_match_an_optimiser(seed):
    rng = np.random.default_rng(seed)
    *_, P = random_system(rng, n=5)
    C, b = rng.normal(size=(6, 5)), rng.uniform(0.2, 3.0, 6)
    alphas = ellipsoid_levels(P, C, b)
    for c, bi, alpha in zip(C, b, alphas, strict=True):
        # On {e'Pe <= alpha} the largest c'e is sqrt(alpha) times its value on {e'Pe <= 1}.
        assert np.sqrt(alpha) * largest_value_on_ellipsoid(P, c) == pytest.approx(bi, rel=1e-6)


def test_the_smallest_level_set_fits_and_a_larger_one_does_not():
    rng = np.random.default_rng(7)
    *_, P = random_system(rng, n=3)
    C, b = rng.normal(size=(8, 3)), rng.uniform(0.5, 2.0, 8)
    alpha = ellipsoid_levels(P, C, b).min()
    L = np.linalg.cholesky(P)
    z = rng.normal(size=(20000, 3))
    boundary = np.linalg.solve(L.T, (z / np.linalg.norm(z, axis=1, keepdims=True)).T).T
    assert np.allclose(np.einsum("ij,jk,ik->i", boundary, P, boundary), 1.0)
    assert np.all(np.sqrt(alpha) * boundary @ C.T <= b + 1e-12)
    assert np.any(np.sqrt(1.05 * alpha) * boundary @ C.T > b)


def test_ellipsoid_levels_of_a_diagonal_p_by_hand():
    P = np.diag([2.0, 8.0])
    assert np.allclose(ellipsoid_levels(P, np.eye(2), [1.0, 2.0]), [2.0, 32.0])  # b^2 P_ii
    assert ellipsoid_levels(P, np.eye(2), [1.0, np.inf])[1] == np.inf


@pytest.mark.parametrize(
    ("P", "C", "b", "pattern"),
    [
        (np.diag([1.0, -1.0]), np.eye(2), [1.0, 1.0], "positive definite"),
        (np.array([[1.0, 0.5], [0.0, 1.0]]), np.eye(2), [1.0, 1.0], "symmetric"),
        (np.eye(2), np.eye(3), [1.0, 1.0, 1.0], "C must be"),
        (np.eye(2), np.eye(2), [1.0, 0.0], "> 0"),
        (np.eye(2), np.zeros((1, 2)), [1.0], "zero row"),
    ],
)
def test_ellipsoid_levels_rejects_bad_input(P, C, b, pattern):
    with pytest.raises(ValueError, match=pattern):
        ellipsoid_levels(P, C, b)


def test_constraint_rows_hold_exactly_when_the_bounds_do():
    rng = np.random.default_rng(3)
    K = rng.normal(size=(2, 3))
    e_lo, e_hi, u_lo, u_hi = -np.ones(3), 2 * np.ones(3), -0.5 * np.ones(2), np.ones(2)
    C, b = constraint_rows(K, e_lo, e_hi, u_lo, u_hi)
    assert C.shape == (10, 3) and b.shape == (10,)
    for e in rng.uniform(-1.5, 2.5, size=(500, 3)):
        u = -K @ e
        inside = np.all((e_lo <= e) & (e <= e_hi)) and np.all((u_lo <= u) & (u <= u_hi))
        assert inside == bool(np.all(C @ e <= b))
    with pytest.raises(ValueError, match="e_upper"):
        constraint_rows(K, e_lo, [1.0, np.inf, 1.0], u_lo, u_hi)


def test_the_hover_terminal_set_is_invariant_under_the_lqr():
    # The largest level set of the LQR's P inside the NMPC's state and thrust bounds: started on
    # its boundary, the nonlinear RK4 model under the saturating LQR law stays inside it.
    lqr, hold = hover_lqr(PARAMS, CONFIG), hover_state(0.0, 0.0, 3.0)
    lo, hi = np.array(CONFIG.state_lower), np.array(CONFIG.state_upper)
    C, b = constraint_rows(lqr.K, lo - hold, hi - hold, CONFIG.thrust_min - lqr.a_trim,
                           CONFIG.thrust_max - lqr.a_trim)
    alpha = ellipsoid_levels(lqr.P, C, b).min()
    F, L = rk4_map(PARAMS, CONFIG.dt), np.linalg.cholesky(lqr.P)
    rng = np.random.default_rng(0)
    for z in rng.normal(size=(20, 12)):
        s = hold + np.sqrt(alpha) * np.linalg.solve(L.T, z / np.linalg.norm(z))
        for _ in range(30):
            assert np.all(C @ (s - hold) <= b + 1e-9)
            s = F(s, lqr.control(s, hold))
            assert (s - hold) @ lqr.P @ (s - hold) <= alpha * (1 + 1e-9)
