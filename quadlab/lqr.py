"""The discrete LQR at hover: the stabilising law the NMPC falls back on.

Linearise the RK4 model over one sample at hover, ``s_{k+1} - s* = A (s_k - s*) + B (a_k - a*)``
(CasADi's Jacobians, never derived by hand), and solve the discrete algebraic Riccati equation

    P = A' P A - A' P B (R + B' P B)^-1 B' P A + Q,        K = (R + B' P B)^-1 B' P A

with ``scipy.linalg.solve_discrete_are``. The law ``a = a* - K (s - s*)`` stabilises hover
(A - B K is Schur), and its cost-to-go ``(s - s*)' P (s - s*)`` is what a terminal cost Qf = P
would charge.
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

__all__ = ["LQR", "dlqr", "hover_lqr", "linearise"]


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
