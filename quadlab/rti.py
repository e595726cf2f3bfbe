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

Each step is one call from Python (:func:`lean_step`): a CasADi Function in which the
linearisation (H, the gradient, g and its Jacobian at w; compiled to C and cached on disk with
``compiled=True``, see :mod:`quadlab.codegen`) feeds one persistent QP solver
(:func:`casadi.conic`) that solves for dw from dw = 0, so the matrices never pass through Python.
The call goes through ``Function.buffer()`` on preallocated arrays (:class:`BufferedCall`): the
point, the parameters (only s0 is written in place when the reference stays) and the results
are numpy arrays that CasADi reads and writes in place, and the warm-start shift happens inside
the Function. A buffered call of the bare QP solver returns wrong steps from its second call on;
wrapped in a Function, as here, it is exact (a test holds it). A buffered call keeps no solver
statistics, so a failed QP is known by the constraints its step breaks; ``qp_stats=True`` calls
plainly and logs the QP's iterations.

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
from .ocp import NLP, LayoutName, StageReference
from .params import MPCConfig, QuadParams
from .sizes import N_STATES
from .warmshift import PlanShift

log = logging.getLogger(__name__)

__all__ = [
    "LEAN_PRIMAL_TOL",
    "QP_SOLVERS",
    "SQP_TOLERANCE",
    "BufferedCall",
    "QPRecord",
    "QPSolver",
    "RTIController",
    "SolveRecord",
    "gauss_newton_hessian",
    "lean_step",
    "rti_functions",
    "shift_index",
]

QPSolver = Literal["hpipm", "osqp", "qrqp"]

LEAN_PRIMAL_TOL = 1e-6
"""The largest violation of a QP's linearised constraints and bounds [their units] that a lean
step accepts; a solved QP leaves round-off, some 1e-13."""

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
    """One Gauss-Newton step: whether it may be taken, the new point and multipliers (views
    of the lean call's output arrays), its QP's record, the wall time of the step outside the
    QP solver's own iterations [s] (the linearisation and the QP's setup), the step's infinity
    norm and the cost at the new point."""

    ok: bool
    W: np.ndarray | None
    lam_x: np.ndarray | None
    lam_g: np.ndarray | None
    record: QPRecord
    outside_qp_time: float = 0.0
    size: float = float("inf")
    cost: float = float("nan")


class SolveRecord(NamedTuple):
    """The SQP steps of one solve of an :class:`RTIController`.

    Attributes
    ----------
    steps : int
        The Gauss-Newton steps taken.
    last_step : float
        The infinity norm of the last step tried, max |dw| (inf if its call raised).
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


def lean_step(
    nlp: NLP, linearisation: ca.Function, qp: ca.Function, cost: ca.Function,
    shift: np.ndarray | PlanShift | None = None,
) -> ca.Function:
    """One Gauss-Newton step of the RTI as one CasADi Function: the linearisation's matrices go
    to the QP solver inside CasADi, never through Python, and with the warm-start shift and the
    cost at the new point a sample is one call with no conversion in Python.

    Parameters
    ----------
    nlp : NLP
        Its bounds on W and g become constants of the step.
    linearisation : casadi.Function
        ``(w, p) -> (H, grad J, g, dg/dw)``, as :func:`rti_functions` builds it (or its
        compiled twin).
    qp : casadi.Function
        A :func:`casadi.conic` solver with the sparsity of H and dg/dw.
    cost : casadi.Function
        ``(w, p) -> J`` (:func:`rti_functions`).
    shift : (n_w,) int ndarray or PlanShift, optional
        The receding-horizon shift as an index map, ``w0 = w_in[shift]``
        (:func:`shift_index`), or the shift by a control period on the grid
        (:class:`quadlab.warmshift.PlanShift`): the input is then the last solution, shifted
        inside.

    Returns
    -------
    casadi.Function
        ``(w_in (n_w,), p) -> (w + dw, lam_x, lam_g, max |dw|, sum dw, J(w + dw), primal)``:
        the full step, the QP's multipliers (the NLP's after the step; CasADi's hpipm
        interface leaves those of the dynamics rows at zero), the step's infinity norm and its
        sum (finite exactly when the step is: norm_inf's fmax drops a NaN, a sum carries it),
        the cost, and ``primal``, the largest violation of the QP's constraints and bounds by
        dw, since a buffered call reports no solver status. A plain call's ``stats()`` are the
        QP solver's.
    """
    w_in = ca.MX.sym("w", nlp.n_w)
    p = ca.MX.sym("p", linearisation.size1_in(1))
    if isinstance(shift, PlanShift):
        w = shift.symbolic(w_in)
    else:
        w = w_in if shift is None else w_in[ca.DM(shift.astype(float)).nonzeros()]
    H, grad, g, jac = linearisation(w, p)
    lbw, ubw, lbg, ubg = (ca.DM(b) for b in (nlp.lbw, nlp.ubw, nlp.lbg, nlp.ubg))
    out = qp(h=H, g=grad, a=jac, lbx=lbw - w, ubx=ubw - w, lba=lbg - g, uba=ubg - g)
    dw, lam_x, lam_g = out["x"], out["lam_x"], out["lam_a"]
    # A buffered call has no solver statistics, so the step reports how far dw breaks the
    # linearised constraints and the bounds: a QP the solver failed on leaves them broken.
    # (Stationarity cannot be checked: CasADi's hpipm interface returns no multipliers for the
    # dynamics rows.)
    row = g + ca.mtimes(jac, dw)
    primal = ca.fmax(ca.norm_inf(ca.fmax(ca.fmax(lbg - row, row - ubg), 0)),
                     ca.norm_inf(ca.fmax(ca.fmax(lbw - w - dw, w + dw - ubw), 0)))
    w_next = w + dw
    return ca.Function(
        "rti_lean" if shift is None else "rti_lean_shifted", [w_in, p],
        [w_next, lam_x, lam_g, ca.norm_inf(dw), ca.sum1(dw), cost(w_next, p), primal],
        ["w", "p"], ["w_next", "lam_x", "lam_g", "step_inf", "step_sum", "cost", "primal"],
    )


def shift_index(layout) -> np.ndarray:
    """The receding-horizon shift of W as an index map: ``layout.shift(W) == W[index]``."""
    return layout.shift(np.arange(layout.size, dtype=float)).astype(int)


class BufferedCall:
    """A CasADi Function called through ``Function.buffer()`` on preallocated numpy arrays.

    A plain call converts every argument and result between numpy and CasADi (tens to
    hundreds of microseconds for the RTI's sizes); a buffered call reads and writes the arrays
    in place. The arrays are overwritten by every call: copy a result to keep it.

    Parameters
    ----------
    function : casadi.Function
        Dense vector inputs and outputs.
    inputs : list of ndarray, optional
        Arrays to read the inputs from (shared between calls, say); default: new zeros.

    Attributes
    ----------
    inputs, outputs : list of ndarray
        The arrays the Function reads and writes.
    """

    def __init__(self, function: ca.Function, inputs: list | None = None) -> None:
        self.function = function
        self._buffer, self._trigger = function.buffer()
        self.inputs = inputs or [np.zeros(function.nnz_in(i)) for i in range(function.n_in())]
        self.outputs = [np.zeros(function.nnz_out(i)) for i in range(function.n_out())]
        for i, array in enumerate(self.inputs):
            self._buffer.set_arg(i, memoryview(array))
        for i, array in enumerate(self.outputs):
            self._buffer.set_res(i, memoryview(array))

    def __call__(self) -> None:
        """Evaluate on the current inputs (a buffered call keeps no solver statistics)."""
        self._trigger()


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
    qp_stats : bool
        Call each step plainly instead of through its buffer, to keep the QP solver's own
        statistics (iterations, status, time) in :attr:`qp_log` and the split of a step's
        time; the conversions of a plain call make it slower. Default False: a buffered
        call, which knows a failed QP by the constraints its step breaks
        (:data:`LEAN_PRIMAL_TOL`).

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
        qp_stats: bool = False,
    ) -> None:
        t0 = time.perf_counter()
        self.qp_stats = _validate.boolean("qp_stats", qp_stats)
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
        # The point and the parameters live in two arrays that both lean calls read in place.
        self._W, self._P = np.zeros(self.nlp.n_w), np.zeros(self.nlp.playout.size)
        self._shift = self.problem.plan_shift  # by the control period, on the grid
        self._lean = BufferedCall(lean_step(self.nlp, self._lin, self._qp, self._cost),
                                  [self._W, self._P])
        self._lean_shifted = BufferedCall(
            lean_step(self.nlp, self._lin, self._qp, self._cost, self._shift), [self._W, self._P])
        self.qp_log: list[QPRecord] = []
        self.solve_log: list[SolveRecord] = []
        self._warm: WarmStart | None = None
        self._own: MPCSolution | None = None  # the last step's plan, whose shift starts the next
        self._reference, self._d = None, None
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
    control_period = property(lambda self: self.problem.control_period, doc="Loop period [s].")
    nlp = property(lambda self: self.problem.nlp, doc="The transcribed NLP.")

    @property
    def last_qp_iterations(self) -> int | None:
        """The iterations of the last QP solved (None before the first)."""
        return self.qp_log[-1].iterations if self.qp_log else None

    @property
    def warm_start(self) -> WarmStart | None:
        """The point the next :meth:`step` linearises at: the last plan shifted (made only
        when asked for: :meth:`step` shifts inside its lean call), or the one set here."""
        if self._warm is None and self._own is not None:
            return self.next_warm_start(self._own)
        return self._warm

    @warm_start.setter
    def warm_start(self, warm: WarmStart | None) -> None:
        self._warm, self._own = warm, None

    def solve(self, s0, reference, d=None, warm_start: WarmStart | None = None) -> MPCSolution:
        """SQP steps from the warm start: ``iterations`` of them (``first_iterations`` from a
        cold guess), fewer if a step is within ``tolerance``.

        The solution's ``success`` says that every QP was solved and the step is finite
        (through the buffer: its step keeps the linearised constraints and bounds to
        :data:`LEAN_PRIMAL_TOL`, so a QP stopped at its iteration cap counts only if its step
        does; with ``qp_stats=True``: the QP solver's status, a capped QP flying with a
        warning); ``iterations`` counts the SQP steps.
        With a ``tolerance`` its status is ``"SQP_Converged"`` or, when the steps ran out
        first, ``"SQP_Step_Cap"``: a plan that is still flown, as an RTI's is.
        """
        self._P[:] = self.problem.parameters(s0, reference, d)
        self._reference, self._d = reference, d
        W, lam_x, lam_g = self._start(s0, warm_start)
        self._W[:] = W  # step() copies its own last plan back in: a solve leaves it alone
        planned = self.iterations if warm_start is not None else self.first_iterations
        return self._iterate(self._lean, planned, lam_x, lam_g)

    def step(self, s0, reference, d=None) -> MPCSolution:
        """One sample: SQP steps from the last plan, shifted inside the lean call; only s0 is
        written into the parameters when the reference and d are those of the last sample."""
        own = self._own
        if own is None or self._warm is not None:
            sol = self.solve(s0, reference, d, self.warm_start)
        else:
            # A StageReference is frozen: the same object means the same references.
            if (isinstance(reference, StageReference) and reference is self._reference
                    and d is self._d):
                s0 = np.asarray(s0, dtype=float)
                if s0.shape != (N_STATES,) or not np.all(np.isfinite(s0)):
                    _validate.state("s0", s0)  # raises, naming the bad value
                self._P[self.nlp.playout.s0] = s0
            else:
                self._P[:] = self.problem.parameters(s0, reference, d)
                self._reference, self._d = reference, d
            # The last plan's W is still in the input array; the call shifts it.
            self._W[:] = own.W
            warm = (self._shift.lam_x, self._shift.lam_g)
            sol = self._iterate(self._lean_shifted, self.iterations, own.lam_x, own.lam_g, warm)
        self._warm, self._own = None, sol
        return sol

    def reset(self) -> None:
        """Forget the warm start: the next :meth:`step` starts cold (a new flight)."""
        self._warm, self._own, self._reference, self._d = None, None, None, None

    def next_warm_start(self, sol: MPCSolution) -> WarmStart:
        """The point after this controller's own solution: shifted by the control period,
        multipliers included."""
        return WarmStart(*self._shift.apply(sol.W, sol.lam_x, sol.lam_g))

    def _iterate(self, first: BufferedCall, planned: int, lam_x, lam_g, shifts=None):
        """SQP steps from the point in the input array: the first by ``first``, the rest by
        the plain lean call; the multipliers of the start (``shifts`` shift them) stand if
        no step succeeds."""
        t0 = time.perf_counter()
        taken, step, linearising, converged, cost = 0, None, 0.0, False, None
        call = first
        while taken < planned and (step is None or step.ok) and not converged:
            step = self._step(call)
            self.qp_log.append(step.record)
            taken += 1
            linearising += step.outside_qp_time
            if step.ok:
                self._W[:] = step.W
                lam_x, lam_g, cost = step.lam_x.copy(), step.lam_g.copy(), step.cost
                shifts = None
                converged = self.tolerance is not None and step.size <= self.tolerance
            call = self._lean
        solve_time = time.perf_counter() - t0
        if shifts is not None:  # no step taken from a shifted start: shift as Python would
            lam_x, lam_g = shifts[0](lam_x), shifts[1](lam_g)
            if first is self._lean_shifted:
                self._W[:] = self._shift.W(self._W)
        W = self._W.copy()
        if cost is None:
            cost = float(self._cost(W, self._P))
        self.solve_log.append(SolveRecord(taken, step.size, converged, self._solves))
        self._solves += 1
        if not step.ok:
            log.info("RTI step failed: %s", step.record.status)
        return MPCSolution(
            W[self.nlp.layout.a], W[self.nlp.layout.s], cost, self._status(step, converged),
            step.ok, taken, solve_time, W, np.asarray(lam_x, dtype=float).ravel(),
            np.asarray(lam_g, dtype=float).ravel(), self.nlp.layout, self.nlp.glayout,
            function_time=linearising,
        )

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

    def _step(self, call: BufferedCall) -> _Step:
        """One full Gauss-Newton step from the point in the input array: one lean call
        (linearisation and QP in dw from dw = 0; the QP's multipliers are the NLP's after a
        full step). The step's arrays are the call's own: the next call overwrites them."""
        if self.qp_stats:
            return self._plain_step(call)
        try:
            call()
        except RuntimeError as exc:
            # An evaluation error (NaN, inf) inside CasADi: a failed step like any other.
            status = f"exception: {exc}".splitlines()[0]
            return _Step(False, None, None, None, QPRecord(-1, status, False, self._solves))
        W_new, lam_x, lam_g, size, total, cost, primal = call.outputs
        ok = bool(np.isfinite(total[0]) and primal[0] <= LEAN_PRIMAL_TOL)
        status = "QP_Solved" if ok else f"QP_Failed (constraints broken by {primal[0]:.2g})"
        record = QPRecord(-1, status, False, self._solves)
        return _Step(ok, W_new, lam_x, lam_g, record, float("nan"), float(size[0]),
                     float(cost[0]))

    def _plain_step(self, call: BufferedCall) -> _Step:
        """The step of :meth:`_step` by a plain call, which keeps the QP solver's statistics."""
        t0 = time.perf_counter()
        try:
            outputs = call.function(*call.inputs)
            stats = call.function.stats()
        except RuntimeError as exc:
            status = f"exception: {exc}".splitlines()[0]
            return _Step(False, None, None, None, QPRecord(-1, status, False, self._solves),
                         time.perf_counter() - t0)
        elapsed = time.perf_counter() - t0
        for array, value in zip(call.outputs, outputs, strict=True):
            array[:] = np.asarray(value).ravel()
        W_new, lam_x, lam_g, size, total, cost, _ = call.outputs
        record = self._record(stats)
        ok = (bool(stats.get("success", False)) or record.capped) and np.isfinite(total[0])
        # All but the QP solver's own iterations: the linearisation and the QP's setup.
        outside_qp = elapsed - float(stats.get("t_wall_solver", float("nan")))
        return _Step(ok, W_new, lam_x, lam_g, record, outside_qp, float(size[0]),
                     float(cost[0]))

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
