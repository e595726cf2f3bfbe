"""The discrete LQR at hover: the stabilising law the NMPC falls back on.

Linearise the RK4 model over one sample at hover, ``s_{k+1} - s* = A (s_k - s*) + B (a_k - a*)``
(CasADi's Jacobians, never derived by hand), and solve the discrete algebraic Riccati equation

    P = A' P A - A' P B (R + B' P B)^-1 B' P A + Q,        K = (R + B' P B)^-1 B' P A

with ``scipy.linalg.solve_discrete_are``. The law ``a = a* - K (s - s*)`` stabilises hover
(A - B K is Schur), and its cost-to-go ``(s - s*)' P (s - s*)`` is what a terminal cost Qf = P
would charge. :func:`riccati_step` is one step of the recursion whose fixed point P is; the
level sets ``{e : e' P e <= alpha}`` that fit inside linear constraints
(:func:`constraint_rows`, :func:`ellipsoid_levels`) are the candidate terminal sets of an NMPC
with that terminal cost.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np
from scipy.linalg import solve_discrete_are

from . import _validate
from .dynamics import hover_state, hover_thrust, make_dynamics
from .integrators import make_rk4
from .params import EulerRates, MPCConfig, QuadParams
from .sizes import N_INPUTS, N_STATES

__all__ = [
    "LQR",
    "constraint_rows",
    "dlqr",
    "ellipsoid_levels",
    "hover_lqr",
    "linearise",
    "riccati_step",
]


def linearise(
    params: QuadParams, dt: float, s_lin, a_lin, euler_rates: EulerRates = "full"
) -> tuple[np.ndarray, np.ndarray]:
    """A (12, 12) and B (12, 4) of the RK4 map over ``dt`` at the point (s_lin, a_lin)."""
    F = make_rk4(make_dynamics(params, euler_rates), dt)
    s = ca.SX.sym("s", N_STATES)
    a = ca.SX.sym("a", N_INPUTS)
    s_next = F(s, a)
    jac = ca.Function("linearised", [s, a], [ca.jacobian(s_next, s), ca.jacobian(s_next, a)])
    A, B = jac(_validate.state("s_lin", s_lin), _validate.vector("a_lin", a_lin, N_INPUTS))
    return np.asarray(A), np.asarray(B)


def dlqr(A, B, Q, R) -> tuple[np.ndarray, np.ndarray]:
    """The infinite-horizon discrete LQR: gain K (m, n) and Riccati solution P (n, n)."""
    P = solve_discrete_are(A, B, Q, R)
    K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
    return K, P


def riccati_step(P, A, B, Q, R) -> np.ndarray:
    """One step of the discrete Riccati recursion, the cost-to-go one stage further back.

    ``Q + A' P A - A' P B (R + B' P B)^-1 B' P A``: the optimal cost matrix of a problem one
    stage longer than the one whose cost matrix is ``P``. The DARE's solution (:func:`dlqr`) is
    its fixed point.

    Parameters
    ----------
    P : (n, n) array_like
        The cost-to-go matrix of the shorter problem (symmetric).
    A : (n, n) array_like
    B : (n, m) array_like
    Q : (n, n) array_like
        Stage state weight.
    R : (m, m) array_like
        Stage input weight, positive definite.

    Returns
    -------
    (n, n) ndarray
    """
    P, A, B, Q, R = (np.asarray(v, dtype=float) for v in (P, A, B, Q, R))
    gain = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
    return Q + A.T @ P @ A - A.T @ P @ B @ gain


def constraint_rows(K, e_lower, e_upper, u_lower, u_upper) -> tuple[np.ndarray, np.ndarray]:
    """Bounds on a state error and on the law ``u = -K e`` as linear rows ``C e <= b``.

    Parameters
    ----------
    K : (m, n) array_like
        The gain.
    e_lower, e_upper : (n,) array_like
        Finite bounds on the error e (the state bounds minus the hold point).
    u_lower, u_upper : (m,) array_like
        Finite bounds on u (the input bounds minus the trim input).

    Returns
    -------
    C : (2n + 2m, n) ndarray
    b : (2n + 2m,) ndarray
        The rows in the order: e <= e_upper (n), -e <= -e_lower (n), -K e <= u_upper (m),
        K e <= -u_lower (m).

    Raises
    ------
    ValueError
        If a bound is not a finite vector of the right length.
    """
    K = np.atleast_2d(np.asarray(K, dtype=float))
    m, n = K.shape
    e_lower, e_upper = (_validate.vector(f"constraint_rows: {name}", v, n)
                        for name, v in (("e_lower", e_lower), ("e_upper", e_upper)))
    u_lower, u_upper = (_validate.vector(f"constraint_rows: {name}", v, m)
                        for name, v in (("u_lower", u_lower), ("u_upper", u_upper)))
    C = np.vstack([np.eye(n), -np.eye(n), -K, K])
    b = np.concatenate([e_upper, -e_lower, u_upper, -u_lower])
    return C, b


def ellipsoid_levels(P, C, b) -> np.ndarray:
    """For each half-space ``c_i' e <= b_i``, the largest level alpha whose ellipsoid
    ``{e : e' P e <= alpha}`` lies inside it.

    The largest value of ``c' e`` on that ellipsoid is ``sqrt(alpha c' P^-1 c)``, so
    ``alpha_i = b_i^2 / (c_i' P^-1 c_i)``. The ellipsoid lies inside every half-space (the
    polytope ``C e <= b``) exactly when ``alpha <= min_i alpha_i``.

    Parameters
    ----------
    P : (n, n) array_like
        Symmetric positive definite.
    C : (k, n) array_like
        The rows c_i.
    b : (k,) array_like
        The bounds, each > 0 (the origin strictly inside) or +inf (no bound: alpha_i = inf).

    Returns
    -------
    (k,) ndarray
        alpha_i for each row.

    Raises
    ------
    ValueError
        If P is not symmetric positive definite, the shapes do not fit, a row c_i is zero with a
        finite bound, or a b_i is not > 0.
    """
    P = np.asarray(P, dtype=float)
    C = np.atleast_2d(np.asarray(C, dtype=float))
    b = np.asarray(b, dtype=float).ravel()
    if P.ndim != 2 or P.shape[0] != P.shape[1] or not np.allclose(P, P.T, rtol=1e-10, atol=0):
        raise ValueError(f"P must be a symmetric (n, n) matrix, got shape {P.shape}")
    n = P.shape[0]
    if C.shape[1] != n or b.shape != (C.shape[0],):
        raise ValueError(f"C must be (k, {n}) and b (k,), got {C.shape} and {b.shape}")
    if np.any(np.isnan(b)) or not np.all(b > 0):
        raise ValueError("every bound b_i must be > 0: the origin must lie strictly inside")
    try:
        L = np.linalg.cholesky(0.5 * (P + P.T))
    except np.linalg.LinAlgError:
        raise ValueError("P must be positive definite") from None
    # c' P^-1 c = |L^-1 c|^2 with P = L L'.
    spread = np.sum(np.linalg.solve(L, C.T) ** 2, axis=0)
    finite = np.isfinite(b)
    if np.any(finite & (spread == 0)):
        raise ValueError("a zero row of C has a finite bound")
    return np.where(finite, b**2 / np.where(spread > 0, spread, 1.0), np.inf)


@dataclass(frozen=True, eq=False)
class LQR:
    """A linear state feedback around a hover point.

    Attributes
    ----------
    K : (4, 12) ndarray
        The gain.
    P : (12, 12) ndarray
        The Riccati solution: the cost-to-go of the linearised model.
    a_trim : (4,) ndarray
        The thrusts at the linearisation point [N].
    thrust_min, thrust_max : float
        The thrust bounds the law saturates at [N].
    """

    K: np.ndarray
    P: np.ndarray = field(repr=False)
    a_trim: np.ndarray
    thrust_min: float
    thrust_max: float

    def control(self, s, s_hold, a_trim=None) -> np.ndarray:
        """``a = a_trim - K (s - s_hold)``, saturated at the thrust bounds (4,) [N]."""
        trim = self.a_trim if a_trim is None else np.asarray(a_trim, dtype=float)
        a = trim - self.K @ (np.asarray(s, dtype=float) - np.asarray(s_hold, dtype=float))
        return np.clip(a, self.thrust_min, self.thrust_max)

    def closed_loop_matrix(self, A, B) -> np.ndarray:
        """A - B K, whose spectral radius is below 1 when the law stabilises (A, B)."""
        return np.asarray(A) - np.asarray(B) @ self.K


def hover_lqr(
    params: QuadParams | None = None, config: MPCConfig | None = None, psi: float = 0.0
) -> LQR:
    """The LQR at hover with heading psi, weighted by the NMPC's own Q and R.

    Parameters
    ----------
    params : QuadParams, optional
    config : MPCConfig, optional
        Its ``dt``, ``q_diag``, ``r_diag``, Euler-rate model and thrust bounds are used.
    psi : float
        Heading of the hover point [rad]; the linearisation does not depend on the position.
    """
    params = QuadParams() if params is None else params
    config = MPCConfig() if config is None else config
    s_lin = hover_state(psi=_validate.real("psi", psi))
    a_lin = np.full(N_INPUTS, hover_thrust(params))
    A, B = linearise(params, config.dt, s_lin, a_lin, config.euler_rates)
    # Q may be singular (a zero weight); a small floor keeps the Riccati equation solvable.
    Q = np.diag(np.maximum(config.q_diag, 1e-6))
    K, P = dlqr(A, B, Q, np.diag(config.r_diag))
    return LQR(K, P, a_lin, config.thrust_min, config.thrust_max)
