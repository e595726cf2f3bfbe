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
(:func:`casadi.conic`) that solves for dw from dw = 0. The matrices never pass through Python:
on the five course scenarios this cut the compiled step's median from 0.87 ms (the two
called apart) to 0.61 ms. Every QP's iteration count and status go to
:attr:`RTIController.qp_log`, read from the fused Function's statistics.

Repeated until the step is small (``tolerance``), the same step is a converged SQP: a zero
step means that w is a KKT point of the NLP, whatever the Hessian, so the Gauss-Newton
Hessian changes only how fast it gets there. Warm-started from the shifted plan it needs two
steps at the median on the course scenarios, each about 0.6 ms; the ``sqp`` preset.

hpipm runs in its ``speed_abs`` mode. On the flights of two-pillars and three-pillars its
default ``robust`` mode hit the 50-iteration cap on some QPs, speed_abs needed 7 at most.
CasADi's hpipm interface takes no dual guess: the shifted multipliers left the iteration
count unchanged (so they are not handed over), and hpipm's primal-dual warm start
(``warm_start=2``) stopped at its minimum step with a wrong step; the primal guess dw = 0 is
what the linearisation point already is.

Where the rest of the time goes: hpipm's own iterations take about 0.2-0.3 ms of a step (3
iterations at the median). The BLASFEO that CasADi's wheel ships with hpipm is built for its
generic target (C kernels, no AVX2/FMA assembly), which acados builds for the machine; that,
and CasADi's conversion of the sparse QP into hpipm's stages, keep the step above acados's.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from collections.abc import Iterable
from typing import Literal, NamedTuple

import casadi as ca
import numpy as np

from . import _validate, codegen
from .layout import LayoutName
from .nmpc import NLP, NMPC, MPCSolution, WarmStart, build_nlp
from .obstacles import Obstacle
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
by less than 0.1 mm or 0.1 mN per step. On the five course scenarios it needed 2 steps at the
median; 1e-6 needed 3, and its p95 solve took 1.6 times as long."""

# The iteration cap of each QP solver; a QP that reaches it is flagged in the log.
QP_ITERATION_CAP: dict[QPSolver, int] = {"hpipm": 50, "osqp": 4000, "qrqp": 1000}

# The QP solvers that suit the RTI, with quiet options; hpipm exploits the stage structure.
# hpipm's speed_abs mode checks absolute residuals with fewer safeguards than its robust
# default: 0.9 against 1.1 ms per QP on a converged three-pillars point, with the same 9
# iterations; in flight robust hit the cap of 50 where speed_abs needed at most 7.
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
    rescued : bool
        Whether a step failed and the controller's ``rescue`` NMPC solved the sample.
    """

    steps: int
    last_step: float
    converged: bool
    solve: int
    rescued: bool = False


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
    """An NMPC that takes one Gauss-Newton SQP step per sample.

    It has the interface that :func:`quadlab.simulate.closed_loop` needs (``solve``,
    ``fallback``, ``next_warm_start``, ``dt``, ``N``, ``params``, ``config``), and its plans
    are :class:`~quadlab.nmpc.MPCSolution` like those of :class:`~quadlab.nmpc.NMPC`.

    Parameters
    ----------
    params : QuadParams, optional
    config : MPCConfig, optional
        Hard constraints only (``soft=False, soft_states=False``, the defaults) for the
        stage-wise layout hpipm needs.
    obstacles : iterable of Cylinder or Box
    qpsol : {"hpipm", "osqp", "qrqp"}
        The QP solver. hpipm (default) solves the stage-structured QP by a Riccati recursion.
    first_iterations : int
        SQP steps of the first, cold solve (no previous plan to linearise at), >= 1; the
        most steps when ``tolerance`` is set. Three keep that solve short; against ten, they
        raised the closed-loop cost of the five scenarios by 0.5 % in total (1.6 % at most,
        on floating-pillar) when this was written.
    iterations : int
        SQP steps of a warm-started solve, >= 1: one is the real-time iteration; with
        ``tolerance`` set, the most steps of a converged SQP.
    tolerance : float, optional
        Stop a solve at the first step with max |dw| <= tolerance (> 0): the SQP then has
        converged to a KKT point of the NLP, since a zero step means the QP's multipliers
        satisfy the NLP's optimality conditions at w. None (default) always takes the planned
        steps. Whether each solve converged goes to :attr:`solve_log`.
    rescue : bool
        Hand a sample whose step failed (an infeasible QP, an evaluation error) to the course's
        NMPC: IPOPT on the same obstacles and config, with its soft twins (notebook 09), from
        the warm start's plan. Its plan flies, and the next sample's step starts from it.
        Default False: the closed loop falls back instead.
    compiled : bool
        Evaluate the linearisation from C compiled with the system compiler and cached on
        disk (:func:`quadlab.codegen.compile_functions`); without a compiler it runs
        interpreted, and says so once in the log. Default False.
    qp_options : dict, optional
        Merged over the QP solver's entry of :data:`QP_SOLVERS` (one level deep, so
        ``{"hpipm": {"mode": "robust"}}`` keeps the iteration cap).

    Attributes
    ----------
    qp_log : list of QPRecord
        Every QP solved, in order: iterations, status, whether it hit the cap, and the solve.
    solve_log : list of SolveRecord
        Every solve: its steps, the size of its last step, whether it converged and whether
        the rescue NMPC solved the sample.
    rescue : NMPC or None
        The NMPC that solves a sample whose step failed (``rescue=True``).
    compiled : bool
        Whether the linearisation runs compiled (False after a fallback to interpreted).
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
        rescue: bool = False,
    ) -> None:
        t0 = time.perf_counter()
        qpsol = _validate.choice("qpsol", qpsol, QPSolver)
        first_iterations = _validate.integer("first_iterations", first_iterations, minimum=1)
        self.iterations = _validate.integer("iterations", iterations, minimum=1)
        self.tolerance = None if tolerance is None else _validate.positive("tolerance", tolerance)
        compiled = _validate.boolean("compiled", compiled)
        params = QuadParams() if params is None else params
        # The QP keeps the state bounds hard: hpipm's stage-wise layout has no slacks.
        config = MPCConfig() if config is None else config
        obstacles = tuple(obstacles)
        layout: LayoutName = "stagewise" if qpsol == "hpipm" else "seed"
        # The NMPC holds the parameters, the first guess and the fallback; its own sqpmethod
        # solver is the same step taken by CasADi, kept for comparison.
        hessian = gauss_newton_hessian(build_nlp(params, config, obstacles, layout=layout))
        options = {
            "max_iter": 1, "max_iter_ls": 0, "hess_lag": hessian, "qpsol": qpsol,
            "qpsol_options": QP_SOLVERS[qpsol],
        }
        self.nmpc = NMPC(
            params, config, obstacles, solver="sqpmethod", solver_options=options, layout=layout
        )
        self.qpsol = qpsol
        self.first_iterations = first_iterations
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
        self.rescue = (
            NMPC(params, config, obstacles) if _validate.boolean("rescue", rescue) else None
        )
        self.qp_log: list[QPRecord] = []
        self.solve_log: list[SolveRecord] = []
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
    def last_qp_iterations(self) -> int | None:
        """The iterations of the last QP solved (None before the first)."""
        return self.qp_log[-1].iterations if self.qp_log else None

    def control_reference(self, a_steady=None) -> np.ndarray:
        """The a_ref (4,) of the control cost [N] (see :meth:`NMPC.control_reference`)."""
        return self.nmpc.control_reference(a_steady)

    def solve(
        self, s0, s_ref, warm_start: WarmStart | None = None, d=None, a_ref=None, weights=None
    ) -> MPCSolution:
        """SQP steps from the warm start: ``iterations`` of them (``first_iterations`` from a
        cold guess), fewer if a step is within ``tolerance``.

        ``d``, ``a_ref`` and ``weights`` are the disturbance estimate, the steady thrusts and
        the hold weights, as in :meth:`NMPC.solve`.

        The solution's ``success`` says that every QP was solved (or stopped at its cap,
        logged as a warning) and the step is finite, its ``iterations`` counts the SQP steps
        taken (fewer than planned if one failed) and ``solve_time`` is the wall time of the
        steps [s]. With a ``tolerance`` its status is ``"SQP_Converged"`` or, when the steps
        ran out first, ``"SQP_Step_Cap"``: a plan that is still flown, as an RTI's is. The QPs'
        own iterations go to :attr:`qp_log`, each solve's steps to :attr:`solve_log`.
        """
        s0 = _validate.state("s0", s0)
        p = ca.DM(self.nmpc.parameters(s0, s_ref, d, a_ref, weights))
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
        rescued = not step.ok and self.rescue is not None
        self.solve_log.append(SolveRecord(taken, step.size, converged, self._solves, rescued))
        self._solves += 1
        U, X = self.nlp.layout.unpack(W)
        sol = MPCSolution(
            U, X, float(self._cost(W, p)), self._status(step, converged), step.ok, taken,
            solve_time, W, lam_x, lam_g, self.nlp.layout, self.nlp.glayout,
            function_time=linearising,
        )
        if rescued:
            return self._rescued(sol, s0, s_ref, warm_start, d, a_ref, weights)
        if not step.ok:
            log.info("RTI step failed: %s", step.record.status)
        return sol

    def _rescued(self, failed: MPCSolution, s0, s_ref, warm_start, d, a_ref, weights):
        """The rescue NMPC's plan for a sample whose step failed, from the warm start's plan;
        the failed steps' time and iterations count with its own."""
        log.info("RTI step failed (%s); the rescue NMPC solves the sample", failed.status)
        guess = None
        if warm_start is not None:
            # Primal only: CasADi's hpipm interface leaves the dynamics rows' multipliers at 0.
            U, X = self.nlp.layout.unpack(np.ravel(warm_start.W))
            guess = WarmStart(self.rescue.nlp.layout.pack(U, X))
        sol = self.rescue.solve(s0, s_ref, guess, d, a_ref, weights)
        return dataclasses.replace(
            sol, solve_time=failed.solve_time + sol.solve_time,
            iterations=failed.iterations + sol.iterations,
            function_time=failed.function_time + sol.function_time,
        )

    def _status(self, step: _Step, converged: bool) -> str:
        """The solve's status: the failed QP's, else how the steps ended."""
        if not step.ok:
            return step.record.status
        if self.tolerance is None:
            return "RTI_Step"
        return "SQP_Converged" if converged else "SQP_Step_Cap"

    def _start(self, s0: np.ndarray, warm_start: WarmStart | None):
        """The point of the first linearisation and its multipliers: the warm start's, or a
        hover plan at s0 with zero multipliers."""
        nlp = self.nlp
        if warm_start is None:
            return self.nmpc.initial_guess(s0), np.zeros(nlp.n_w), np.zeros(nlp.n_g)
        if not isinstance(warm_start, WarmStart):
            raise ValueError(f"warm_start must be a WarmStart or None, got {warm_start!r}")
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

    def fallback(
        self, previous: MPCSolution | None, s0, d=None, a_ref=None, s_ref=None
    ) -> MPCSolution:
        """The plan to fly when a step failed (see :meth:`NMPC.fallback`)."""
        return self.nmpc.fallback(previous, s0, d, a_ref, s_ref)

    def next_warm_start(self, plan: MPCSolution | None) -> WarmStart | None:
        """The point the next QP is linearised at: a solved plan shifted with its multipliers,
        a fallback plan as :meth:`NMPC.next_warm_start` gives it."""
        return self.nmpc.next_warm_start(plan)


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
