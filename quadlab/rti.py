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

Each step is one call from Python (:func:`fused_step`): a CasADi Function in which the
linearisation (H, the gradient, g and its Jacobian at w; compiled to C and cached on disk with
``compiled=True``, see :mod:`quadlab.codegen`) feeds one persistent QP solver
(:func:`casadi.conic`) that solves for dw from dw = 0, so the matrices never pass through Python.
Every QP's iteration count and status go to :attr:`RTIController.qp_log`.

Repeated until the step is small (``tolerance``), the same step is a converged SQP: a zero
step means that w is a KKT point of the NLP, whatever the Hessian, so the Gauss-Newton
Hessian changes only how fast it gets there (the ``sqp`` preset).

hpipm runs in its ``speed_abs`` mode: its default ``robust`` mode hit its iteration cap on some
of the course's QPs. CasADi's hpipm interface takes no dual guess, and hpipm's primal-dual warm
start stopped at its minimum step with a wrong step; the primal guess dw = 0 is what the
linearisation point already is. The bench (``python -m quadlab bench``) measures where the time
of a step goes.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Iterable
from typing import Literal, NamedTuple

import casadi as ca
import numpy as np

from . import _validate, codegen
from .nmpc import NMPC, MPCSolution, WarmStart
from .obstacles import Obstacle
from .ocp import NLP, LayoutName
from .params import MPCConfig, QuadParams

log = logging.getLogger(__name__)

__all__ = [
    "QP_SOLVERS",
    "SQP_TOLERANCE",
    "QPRecord",
    "QPSolver",
    "RTIController",
    "SolveRecord",
    "fused_step",
    "gauss_newton_hessian",
    "rti_functions",
]

QPSolver = Literal["hpipm", "osqp", "qrqp"]

SQP_TOLERANCE = 1e-4
"""The step that ends a converged SQP, max |dw| (m, rad, m/s, rad/s, N): at 1e-4 the plan moves
by less than 0.1 mm or 0.1 mN per step."""

# The iteration cap of each QP solver; a QP that reaches it is flagged in the log.
QP_ITERATION_CAP: dict[QPSolver, int] = {"hpipm": 50, "osqp": 4000, "qrqp": 1000}

# The QP solvers that suit the RTI, with quiet options; hpipm exploits the stage structure.
# hpipm's speed_abs mode checks absolute residuals with fewer safeguards than its robust
# default, which hit the iteration cap in flight on the course's pillars.
QP_SOLVERS: dict[QPSolver, dict] = {
    "hpipm": {
        "error_on_fail": False,
        "hpipm": {"mode": "speed_abs", "iter_max": QP_ITERATION_CAP["hpipm"]},
    },
    "osqp": {
        "error_on_fail": False,
        "osqp": {
            "verbose": False, "eps_abs": 1e-6, "eps_rel": 1e-6,
            "max_iter": QP_ITERATION_CAP["osqp"],
        },
    },
    "qrqp": {
        "error_on_fail": False, "print_iter": False, "print_header": False,
        "max_iter": QP_ITERATION_CAP["qrqp"],
    },
}


class QPRecord(NamedTuple):
    """One QP of the RTI.

    Attributes
    ----------
    iterations : int
        The QP solver's iterations (-1 if it raised).
    status : str
        Its return status.
    capped : bool
        Whether it stopped at its iteration cap.
    solve : int
        The index of the controller's solve (the sample) the QP belongs to, from 0.
    """

    iterations: int
    status: str
    capped: bool
    solve: int


class _Step(NamedTuple):
    """One Gauss-Newton step: whether it may be taken, the new point and multipliers (CasADi
    DM, converted to numpy once per solve), the step's infinity norm, its QP's record and the
    wall time of the step outside the QP solver's own iterations [s] (the linearisation and
    the QP's setup)."""

    ok: bool
    W: ca.DM | np.ndarray
    lam_x: ca.DM | np.ndarray
    lam_g: ca.DM | np.ndarray
    record: QPRecord
    outside_qp_time: float = 0.0
    size: float = float("inf")


class SolveRecord(NamedTuple):
    """The SQP steps of one solve of an :class:`RTIController`.

    Attributes
    ----------
    steps : int
        The Gauss-Newton steps taken.
    last_step : float
        The infinity norm of the last step taken, max |dw| (inf if none was taken).
    converged : bool
        Whether that step was within the controller's ``tolerance`` (False without one).
    solve : int
        The index of the solve (the sample), from 0.
    """

    steps: int
    last_step: float
    converged: bool
    solve: int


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


def rti_functions(nlp: NLP) -> tuple[ca.Function, ca.Function]:
    """What the RTI evaluates: the linearisation each step, and the cost of the plan.

    Returns
    -------
    linearisation : casadi.Function
        ``(w (n_w,), p) -> (H (n_w, n_w), grad J (n_w,), g (n_g,), dg/dw (n_g, n_w))``, H the
        full symmetric Gauss-Newton Hessian d^2 J / dw^2.
    cost : casadi.Function
        ``(w, p) -> J``, the objective without the slack penalty (as ``nlp.cost``).
    """
    W, P, J, g = (nlp.problem[k] for k in ("x", "p", "f", "g"))
    lin = ca.Function(
        "rti_linearisation", [W, P],
        [ca.hessian(J, W)[0], ca.gradient(J, W), g, ca.jacobian(g, W)],
        ["w", "p"], ["hess", "grad", "g", "jac_g"],
    )
    cost = ca.Function("rti_cost", [W, P], [nlp.cost(W, P)], ["w", "p"], ["cost"])
    return lin, cost


def fused_step(nlp: NLP, linearisation: ca.Function, qp: ca.Function) -> ca.Function:
    """One Gauss-Newton step of the RTI as one CasADi Function, so that a sample is one call
    from Python: the linearisation's matrices go to the QP solver inside CasADi, never
    through Python.

    Parameters
    ----------
    nlp : NLP
        Its bounds on W and g become constants of the step.
    linearisation : casadi.Function
        ``(w, p) -> (H, grad J, g, dg/dw)``, as :func:`rti_functions` builds it (or its
        compiled twin).
    qp : casadi.Function
        A :func:`casadi.conic` solver with the sparsity of H and dg/dw.

    Returns
    -------
    casadi.Function
        ``(w (n_w,), p) -> (w + dw, lam_x, lam_g, max |dw|, sum dw)``: the full step, the
        QP's multipliers (the NLP's after the step; CasADi's hpipm interface leaves those of
        the dynamics rows at zero), the step's infinity norm and its sum
        (finite exactly when the step is). Its ``stats()`` are the QP solver's (iterations,
        status).
    """
    w = ca.MX.sym("w", nlp.n_w)
    p = ca.MX.sym("p", linearisation.size1_in(1))
    H, grad, g, jac = linearisation(w, p)
    lbw, ubw, lbg, ubg = (ca.DM(b) for b in (nlp.lbw, nlp.ubw, nlp.lbg, nlp.ubg))
    out = qp(h=H, g=grad, a=jac, lbx=lbw - w, ubx=ubw - w, lba=lbg - g, uba=ubg - g)
    # The step's size and sum come out as numbers, so that the stopping test and the
    # finiteness check read two floats instead of converting the step to numpy. The sum is
    # there because norm_inf's fmax drops a NaN, which a sum carries.
    dw = out["x"]
    return ca.Function(
        "rti_step", [w, p],
        [w + dw, out["lam_x"], out["lam_a"], ca.norm_inf(dw), ca.sum1(dw)],
        ["w", "p"], ["w_next", "lam_x", "lam_g", "step_inf", "step_sum"],
    )


class RTIController:
    """An NMPC that takes Gauss-Newton SQP steps instead of a converged interior-point solve.

    It has the controller interface of :class:`~quadlab.nmpc.NMPC` (``solve``, ``step``,
    ``reset``, ``N``, ``dt``, ``params``, ``config``, ``nlp``), and its plans are
    :class:`~quadlab.nmpc.MPCSolution`.

    Parameters
    ----------
    params : QuadParams, optional
    config : MPCConfig, optional
        Hard constraints only (``soft_obstacles=False, soft_states=False``) for the stage-wise
        layout hpipm needs.
    obstacles : iterable of Cylinder or Box
    qpsol : {"hpipm", "osqp", "qrqp"}
        The QP solver. hpipm (default) solves the stage-structured QP by a Riccati recursion.
    first_iterations : int
        SQP steps of a cold solve (no previous plan to linearise at), >= 1; the most steps
        when ``tolerance`` is set.
    compiled : bool
        Evaluate the linearisation from C compiled once per structure and cached on disk
        (:func:`quadlab.codegen.compile_functions`); without a compiler it runs interpreted,
        and says so once in the log. Default False.
    qp_options : dict, optional
        Merged over the QP solver's entry of :data:`QP_SOLVERS` (one level deep).
    iterations : int
        SQP steps of a warm-started solve, >= 1: one is the real-time iteration; with
        ``tolerance`` set, the most steps of a converged SQP.
    tolerance : float, optional
        Stop a solve at the first step with max |dw| <= tolerance (> 0): a zero step means
        that w is a KKT point of the NLP. None (default) always takes the planned steps.

    Attributes
    ----------
    qp_log : list of QPRecord
        Every QP solved, in order.
    solve_log : list of SolveRecord
        Every solve: its steps, the size of its last step and whether it converged.
    warm_start : WarmStart or None
        The point the next :meth:`step` linearises at.
    compiled : bool
        Whether the linearisation runs compiled.
    """

    def __init__(
        self,
        params: QuadParams | None = None,
        config: MPCConfig | None = None,
        obstacles: Iterable[Obstacle] = (),
        qpsol: QPSolver = "hpipm",
        first_iterations: int = 3,
        compiled: bool = False,
        qp_options: dict | None = None,
        iterations: int = 1,
        tolerance: float | None = None,
    ) -> None:
        t0 = time.perf_counter()
        qpsol = _validate.choice("qpsol", qpsol, QPSolver)
        self.first_iterations = _validate.integer("first_iterations", first_iterations, minimum=1)
        self.iterations = _validate.integer("iterations", iterations, minimum=1)
        self.tolerance = None if tolerance is None else _validate.positive("tolerance", tolerance)
        compiled = _validate.boolean("compiled", compiled)
        layout: LayoutName = "stagewise" if qpsol == "hpipm" else "seed"
        # The problem without a solver of its own: the NLP, its parameters, the cold guess.
        self.problem = NMPC(params, config, obstacles, solver=None, layout=layout)
        self.qpsol = qpsol
        qp_options = _merged(QP_SOLVERS[qpsol], qp_options)
        self.qp_cap = _iteration_cap(qpsol, qp_options)
        self._lin, self._cost = rti_functions(self.nlp)
        self.compiled = False
        if compiled:
            self._load_compiled()
        self._qp = ca.conic(
            "rti_qp", qpsol,
            {"h": self._lin.sparsity_out("hess"), "a": self._lin.sparsity_out("jac_g")},
            qp_options,
        )
        self._fused = fused_step(self.nlp, self._lin, self._qp)
        self.qp_log: list[QPRecord] = []
        self.solve_log: list[SolveRecord] = []
        self.warm_start: WarmStart | None = None
        self._solves = 0
        self.build_time = time.perf_counter() - t0

    def _load_compiled(self) -> None:
        """Swap the interpreted linearisation and cost for compiled ones, if a compiler (or
        the cache) has them."""
        library = codegen.compile_functions("rti", [self._lin, self._cost])
        if library is not None:
            self._lin, self._cost = library["rti_linearisation"], library["rti_cost"]
            self.compiled = True
            self.library = library

    params = property(lambda self: self.problem.params, doc="Prediction model parameters.")
    config = property(lambda self: self.problem.config, doc="The controller's MPCConfig.")
    obstacles = property(lambda self: self.problem.obstacles, doc="The obstacles.")
    N = property(lambda self: self.problem.N, doc="Horizon length.")
    dt = property(lambda self: self.problem.dt, doc="Sampling time [s].")
    nlp = property(lambda self: self.problem.nlp, doc="The transcribed NLP.")

    @property
    def last_qp_iterations(self) -> int | None:
        """The iterations of the last QP solved (None before the first)."""
        return self.qp_log[-1].iterations if self.qp_log else None

    def solve(self, s0, reference, d=None, warm_start: WarmStart | None = None) -> MPCSolution:
        """SQP steps from the warm start: ``iterations`` of them (``first_iterations`` from a
        cold guess), fewer if a step is within ``tolerance``.

        The solution's ``success`` says that every QP was solved (or stopped at its cap,
        logged as a warning) and the step is finite; ``iterations`` counts the SQP steps.
        With a ``tolerance`` its status is ``"SQP_Converged"`` or, when the steps ran out
        first, ``"SQP_Step_Cap"``: a plan that is still flown, as an RTI's is.
        """
        p = ca.DM(self.problem.parameters(s0, reference, d))
        W, lam_x, lam_g = self._start(s0, warm_start)
        planned = self.iterations if warm_start is not None else self.first_iterations
        t0 = time.perf_counter()
        taken, step, linearising, converged = 0, None, 0.0, False
        while taken < planned and (step is None or step.ok) and not converged:
            step = self._step(W, p, lam_x, lam_g)
            self.qp_log.append(step.record)
            taken += 1
            linearising += step.outside_qp_time
            if step.ok:
                W, lam_x, lam_g = step.W, step.lam_x, step.lam_g
                converged = self.tolerance is not None and step.size <= self.tolerance
        W, lam_x, lam_g = (np.asarray(v, dtype=float).ravel() for v in (W, lam_x, lam_g))
        solve_time = time.perf_counter() - t0
        self.solve_log.append(SolveRecord(taken, step.size, converged, self._solves))
        self._solves += 1
        U, X = self.nlp.layout.unpack(W)
        if not step.ok:
            log.info("RTI step failed: %s", step.record.status)
        return MPCSolution(
            U, X, float(self._cost(W, p)), self._status(step, converged), step.ok, taken,
            solve_time, W, lam_x, lam_g, self.nlp.layout, self.nlp.glayout,
            function_time=linearising,
        )

    def step(self, s0, reference, d=None) -> MPCSolution:
        """One sample: SQP steps from the shifted last plan; keep the next point."""
        sol = self.solve(s0, reference, d, self.warm_start)
        self.warm_start = self.next_warm_start(sol)
        return sol

    def reset(self) -> None:
        """Forget the warm start: the next :meth:`step` starts cold (a new flight)."""
        self.warm_start = None

    def next_warm_start(self, sol: MPCSolution) -> WarmStart:
        """The point after this controller's own solution: shifted, multipliers included."""
        return sol.shifted()

    def _status(self, step: _Step, converged: bool) -> str:
        """The solve's status: the failed QP's, else how the steps ended."""
        if not step.ok:
            return step.record.status
        if self.tolerance is None:
            return "RTI_Step"
        return "SQP_Converged" if converged else "SQP_Step_Cap"

    def _start(self, s0, warm_start: WarmStart | None):
        """The point of the first linearisation and its multipliers: the warm start's, or a
        hover plan at s0 with zero multipliers."""
        nlp = self.nlp
        if warm_start is None:
            return self.problem.initial_guess(s0), np.zeros(nlp.n_w), np.zeros(nlp.n_g)
        warm_start = _validate.instance("warm_start", warm_start, WarmStart)
        W = _validate.vector("warm_start.W", np.ravel(warm_start.W), nlp.n_w)
        lam_x = np.zeros(nlp.n_w) if warm_start.lam_x is None else warm_start.lam_x
        lam_g = np.zeros(nlp.n_g) if warm_start.lam_g is None else warm_start.lam_g
        return (W, _validate.vector("warm_start.lam_x", np.ravel(lam_x), nlp.n_w),
                _validate.vector("warm_start.lam_g", np.ravel(lam_g), nlp.n_g))

    def _step(self, W, p, lam_x, lam_g) -> _Step:
        """One full Gauss-Newton step from W: one call of the fused step (linearisation and
        QP in dw from dw = 0; the QP's multipliers are the NLP's after a full step)."""
        t0 = time.perf_counter()
        try:
            W_new, lam_x_new, lam_g_new, size, total = self._fused(W, p)
            stats = self._fused.stats()
        except RuntimeError as exc:
            # An evaluation error (NaN, inf) inside CasADi: a failed step like any other.
            status = f"exception: {exc}".splitlines()[0]
            return _Step(False, W, lam_x, lam_g, QPRecord(-1, status, False, self._solves),
                         time.perf_counter() - t0)
        elapsed = time.perf_counter() - t0
        record = self._record(stats)
        size = float(size)
        ok = (bool(stats.get("success", False)) or record.capped) and np.isfinite(float(total))
        # All but the QP solver's own iterations: the linearisation and the QP's setup.
        outside_qp = elapsed - float(stats.get("t_wall_solver", float("nan")))
        return _Step(ok, W_new, lam_x_new, lam_g_new, record, outside_qp, size)

    def _record(self, stats: dict) -> QPRecord:
        """The log entry of one QP; a QP at its iteration cap is flagged and warned about."""
        iterations = int(stats.get("iter_count", -1))
        status = str(stats.get("return_status", stats.get("unified_return_status", "unknown")))
        capped = iterations >= self.qp_cap or stats.get("unified_return_status") == (
            "SOLVER_RET_LIMITED"
        )
        if capped:
            log.warning(
                "RTI's QP stopped at its cap of %d iterations (status %s) in solve %d",
                self.qp_cap, status, self._solves,
            )
        return QPRecord(iterations, status, capped, self._solves)


def _iteration_cap(qpsol: QPSolver, options: dict) -> int:
    """The QP solver's iteration cap in its (merged) options."""
    if qpsol == "hpipm":
        return int(options["hpipm"]["iter_max"])
    if qpsol == "osqp":
        return int(options["osqp"]["max_iter"])
    return int(options["max_iter"])


def _merged(defaults: dict, user: dict | None) -> dict:
    """``defaults`` with ``user`` merged over it, nested dicts merged one level deep."""
    options = {k: dict(v) if isinstance(v, dict) else v for k, v in defaults.items()}
    for key, value in (user or {}).items():
        if isinstance(value, dict) and isinstance(options.get(key), dict):
            options[key].update(value)
        else:
            options[key] = value
    return options
