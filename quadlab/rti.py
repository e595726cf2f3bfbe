"""The real-time iteration (RTI): one Gauss-Newton SQP step per sample instead of a converged NLP.

At each sample the NLP of :mod:`quadlab.nmpc` is linearised at the shifted previous plan and one
quadratic program is solved (Diehl's real-time iteration):

    min_dw  1/2 dw' H dw + grad J' dw
    s.t.    g(w) + dg/dw dw = 0 (dynamics, initial state),  h(w) + dh/dw dw >= 0 (obstacles),
            bounds on w + dw,

with the Gauss-Newton Hessian H = d^2 J / dw^2, the Hessian of the least-squares objective alone.
It is constant, positive definite and needs no second derivatives of the dynamics or of the
obstacle constraints, so the QP is convex. The full step is taken (no line search). The price:
the plan is optimal only once the iterates have settled, and its dynamics hold up to the
linearisation error of one step.
"""

from __future__ import annotations

import logging
from collections.abc import Iterable
from dataclasses import replace
from typing import Literal

import casadi as ca
import numpy as np

from . import _validate
from .layout import LayoutName
from .nmpc import NLP, NMPC, MPCSolution, WarmStart, build_nlp
from .obstacles import Obstacle
from .params import MPCConfig, QuadParams

log = logging.getLogger(__name__)

__all__ = ["QP_SOLVERS", "QPSolver", "RTIController", "gauss_newton_hessian"]

QPSolver = Literal["hpipm", "osqp", "qrqp"]

# The QP solvers that suit the RTI, with quiet options; hpipm exploits the stage structure.
QP_SOLVERS: dict[QPSolver, dict] = {
    "hpipm": {"error_on_fail": False},
    "osqp": {"error_on_fail": False, "osqp": {"verbose": False, "eps_abs": 1e-6, "eps_rel": 1e-6}},
    "qrqp": {"error_on_fail": False, "print_iter": False, "print_header": False},
}

# sqpmethod stops after max_iter = 1 with this status; for an RTI that is the normal outcome.
_STEP_TAKEN = ("Maximum_Iterations_Exceeded", "Solve_Succeeded")


def gauss_newton_hessian(nlp: NLP) -> ca.Function:
    """The Gauss-Newton Hessian of the Lagrangian as a CasADi ``hess_lag`` Function.

    Parameters
    ----------
    nlp : NLP
        The transcribed problem; its objective is a sum of squares.

    Returns
    -------
    casadi.Function
        ``(x, p, lam_f, lam_g) -> lam_f * d^2 J / dW^2`` (upper triangle), independent of the
        constraint multipliers.
    """
    W, P, J = nlp.problem["x"], nlp.problem["p"], nlp.problem["f"]
    lam_f = ca.SX.sym("lam_f")
    lam_g = ca.SX.sym("lam_g", nlp.n_g)
    H = lam_f * ca.hessian(J, W)[0]
    return ca.Function(
        "hess_gauss_newton",
        [W, P, lam_f, lam_g],
        [ca.triu(H)],
        ["x", "p", "lam_f", "lam_g"],
        ["hess_gamma_x_x"],
    )


class RTIController:
    """An NMPC that takes one Gauss-Newton SQP step per sample.

    It has the interface that :func:`quadlab.simulate.closed_loop` needs (``solve``,
    ``fallback``, ``next_warm_start``, ``dt``, ``N``, ``params``, ``config``), and its plans
    are :class:`~quadlab.nmpc.MPCSolution` like those of :class:`~quadlab.nmpc.NMPC`.

    Parameters
    ----------
    params : QuadParams, optional
    config : MPCConfig, optional
        Hard constraints only (``soft=False, soft_states=False``, the default here) for the
        stage-wise layout hpipm needs.
    obstacles : iterable of Cylinder or Box
    qpsol : {"hpipm", "osqp", "qrqp"}
        The QP solver. hpipm (default) solves the stage-structured QP by a Riccati recursion.
    first_iterations : int
        SQP steps of the first, cold solve (no previous plan to linearise at), >= 1. Three
        keep that solve short; against ten, they raised the closed-loop cost of the five
        scenarios by 0.5 % in total (1.6 % at most, on floating-pillar) when this was written.
    """

    def __init__(
        self,
        params: QuadParams | None = None,
        config: MPCConfig | None = None,
        obstacles: Iterable[Obstacle] = (),
        qpsol: QPSolver = "hpipm",
        first_iterations: int = 3,
    ) -> None:
        qpsol = _validate.choice("qpsol", qpsol, QPSolver)
        first_iterations = _validate.integer("first_iterations", first_iterations, minimum=1)
        params = QuadParams() if params is None else params
        # The QP keeps the state bounds hard: hpipm's stage-wise layout has no slacks.
        config = MPCConfig(soft_states=False) if config is None else config
        obstacles = tuple(obstacles)
        layout: LayoutName = "stagewise" if qpsol == "hpipm" else "seed"
        # The Hessian Function is built on its own copy of the NLP: it only has to agree with
        # the controller's NLP in its inputs and sparsity, which the same layout guarantees.
        hessian = gauss_newton_hessian(build_nlp(params, config, obstacles, layout=layout))
        options = {
            "max_iter": 1,
            "max_iter_ls": 0,
            "hess_lag": hessian,
            "qpsol": qpsol,
            "qpsol_options": QP_SOLVERS[qpsol],
        }
        self.nmpc = NMPC(
            params, config, obstacles, solver="sqpmethod", solver_options=options, layout=layout
        )
        self.qpsol = qpsol
        self.first_iterations = first_iterations

    # The closed loop and the benchmark read these.
    @property
    def params(self) -> QuadParams:
        """Prediction model parameters."""
        return self.nmpc.params

    @property
    def config(self) -> MPCConfig:
        """The controller's MPCConfig."""
        return self.nmpc.config

    @property
    def N(self) -> int:
        """Horizon length."""
        return self.nmpc.N

    @property
    def dt(self) -> float:
        """Sampling time [s]."""
        return self.nmpc.dt

    @property
    def nlp(self) -> NLP:
        """The transcribed NLP."""
        return self.nmpc.nlp

    @property
    def build_time(self) -> float:
        """Wall time of building the SQP solver [s]."""
        return self.nmpc.build_time

    def control_reference(self, a_steady=None) -> np.ndarray:
        """The a_ref (4,) of the control cost [N] (see :meth:`NMPC.control_reference`)."""
        return self.nmpc.control_reference(a_steady)

    def solve(
        self, s0, s_ref, warm_start: WarmStart | None = None, d=None, a_ref=None, weights=None
    ) -> MPCSolution:
        """One SQP step from the warm start (``first_iterations`` steps from a cold guess).

        ``d``, ``a_ref`` and ``weights`` are the disturbance estimate, the steady thrusts and
        the hold weights, as in :meth:`NMPC.solve`.

        The solution's ``success`` says that the QP was solved and the step is finite, its
        ``iterations`` counts the SQP steps taken (fewer than planned if one failed) and
        ``solve_time`` adds up their wall times [s].
        """
        planned = 1 if warm_start is not None else self.first_iterations
        total_time, ok, sol, taken = 0.0, False, None, 0
        while taken < planned:
            sol = self.nmpc.solve(s0, s_ref, warm_start, d, a_ref, weights)
            taken += 1
            total_time += sol.solve_time
            ok = sol.status in _STEP_TAKEN and bool(np.all(np.isfinite(sol.W)))
            if not ok:
                break
            warm_start = WarmStart(sol.W, sol.lam_x, sol.lam_g)
        status = "RTI_Step" if ok else sol.status
        if not ok:
            log.info("RTI step failed: %s", sol.status)
        return replace(sol, success=ok, status=status, iterations=taken, solve_time=total_time)

    def fallback(
        self, previous: MPCSolution | None, s0, d=None, a_ref=None, s_ref=None
    ) -> MPCSolution:
        """The plan to fly when a step failed (see :meth:`NMPC.fallback`)."""
        return self.nmpc.fallback(previous, s0, d, a_ref, s_ref)

    def next_warm_start(self, plan: MPCSolution | None) -> WarmStart | None:
        """The point the next QP is linearised at: a solved plan shifted with its multipliers,
        a fallback plan as :meth:`NMPC.next_warm_start` gives it."""
        return self.nmpc.next_warm_start(plan)
