"""Self-checks for notebook 07, real-time NMPC.

Each check returns a :class:`~quadlab.exercises._feedback.Feedback`: "Right." or a hint, never
the answer. ``None`` (the notebooks' placeholder) gets a reminder to fill in the answer; an
answer of the wrong kind raises ``ValueError``. One check is build-it:
:func:`check_rti_step` runs the learner's Gauss-Newton step on linearisation points of the
course's NLP against the package's lean step, which is unavailable while the learner's function
runs.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass

import casadi as ca
import numpy as np

from .._validate import integer, positive
from ..bench import TIMING_FIELDS
from ..dynamics import ANG, VEL, hover_state
from ..nmpc import WarmStart
from ..obstacles import Cylinder
from ..params import MPCConfig, QuadParams
from ..rti import (
    BufferedCall,
    RTIController,
    gauss_newton_hessian,
    lean_step,
    rti_functions,
)
from ..sizes import N_INPUTS, N_STATES
from ._feedback import FILL_IN as _FILL_IN
from ._feedback import (
    RTOL,
    Feedback,
    learner_function,
    raised,
    returned,
    unavailable,
    verdict,
)
from ._feedback import as_count as _as_count
from ._feedback import as_number as _as_number

__all__ = [
    "check_budget_fraction",
    "check_rti_step",
    "check_stage_sizes",
    "check_which_is_fastest",
]


_PRINTED_RESOLUTION = 1e-4  # s: the benchmark table prints milliseconds to one decimal



def check_budget_fraction(answer, solve_time: float, dt: float = 0.1) -> Feedback:
    """Check the fraction of the sampling period that one solve uses.

    The exact fraction passes, and so does the one worked out from the time the benchmark
    table prints (milliseconds to one decimal), each also rounded to 0.5 %.

    Parameters
    ----------
    answer : float or None
        Your fraction (0.5 means half of the period).
    solve_time : float
        The solve's wall time [s], > 0.
    dt : float
        The NMPC's sampling period [s], > 0.
    """
    solve_time = positive("solve_time", solve_time)
    dt = positive("dt", dt)
    if answer is None:
        return _FILL_IN
    value = _as_number(answer, "answer")
    right = solve_time / dt
    # How far the table's rounding moves the fraction, and each slip's value with it.
    slack = _PRINTED_RESOLUTION / 2 / dt
    if _near(value, 100 * right, 100 * slack):
        return verdict(False, "that is a percentage; give the fraction, a number near 0..1.")
    if _near(value, 1 / right, slack / right**2):
        return verdict(False, "you divided the period by the solve time; it is the other way.")
    if _near(value, 1e3 * right, 1e3 * slack) or _near(value, 1e-3 * right, 1e-3 * slack):
        return verdict(
            False, "one time is in milliseconds and the other in seconds; use one unit for both."
        )
    return verdict(
        _near(value, right, slack),
        "that is not the share of the sampling period the median solve used, nor one of the "
        "usual slips (a percentage, the ratio upside down, mixed units).",
    )


def _near(value: float, target: float, slack: float) -> bool:
    """Within ``slack`` (what a printed time's rounding moves it) plus the one tolerance
    :data:`~quadlab.exercises._feedback.RTOL` of ``target``."""
    return abs(value - target) <= slack + RTOL * abs(target)


def check_stage_sizes(nx, nu, n_stages, N: int = 20) -> Feedback:
    """Check the stage structure that fatrop sees in the stage-wise W.

    Parameters
    ----------
    nx, nu : int or None
        States and inputs per stage.
    n_stages : int or None
        Number of stages (each holds one s_k; not all hold an a_k).
    N : int
        Horizon, default 20.
    """
    if nx is None or nu is None or n_stages is None:
        return _FILL_IN
    nx, nu, n_stages = (
        _as_count(v, name) for v, name in ((nx, "nx"), (nu, "nu"), (n_stages, "n_stages"))
    )
    if (nx, nu) == (N_INPUTS, N_STATES):
        return verdict(False, "you swapped states and inputs.")
    if (nx, nu) != (N_STATES, N_INPUTS):
        return verdict(
            False,
            "count the entries of s_k and of a_k in the state and input "
            "conventions of notebook 01.",
        )
    if n_stages == N + 1:
        return verdict(True, "")
    if n_stages == N:
        return verdict(False, "that counts the inputs a_k, or the intervals; a stage holds one "
                       "state s_k, and not every stage holds an input.")
    if n_stages == 2 * N + 1:
        return verdict(False, "that counts every s_k and every a_k as a stage of its own; a stage "
                       "holds one s_k together with its a_k.")
    return verdict(False, "count the stages of the stage-wise W of step 3.")


def check_which_is_fastest(answer, result, statistic: str = "solve_max") -> Feedback:
    """Check which configuration of a benchmark run has the smallest worst-case solve time.

    Parameters
    ----------
    answer : str or None
        A configuration name of that run.
    result : BenchResult
        The run (:func:`quadlab.bench.run_bench`); its pooled rows (scenario ``"all"``) decide.
    statistic : str
        The row attribute compared, one of :data:`quadlab.bench.TIMING_FIELDS`; default
        ``"solve_max"`` (the worst case, what the budget must hold).
    """
    if statistic not in TIMING_FIELDS:
        raise ValueError(f"statistic must be one of {', '.join(TIMING_FIELDS)}, got {statistic!r}")
    if answer is None:
        return _FILL_IN
    if not isinstance(answer, str):
        raise ValueError(f"answer must be a configuration name (a str), got {answer!r}")
    flown = [c for c in result.configs if result.row(c).n_solves]
    if not flown:
        return Feedback(
            False,
            "No configuration of this run solved anything (the table's notes say why), so none "
            "is fastest. Run the benchmark again with configurations that fly here.",
        )
    if answer not in result.configs:
        return verdict(False, f"the run's configurations are: {', '.join(result.configs)}.")
    if answer not in flown:
        return verdict(False, f"{answer} did not fly in this run: read the note in its row.")
    return _fastest_verdict(answer, result, flown, statistic)


def _fastest_verdict(answer: str, result, flown: list[str], statistic: str) -> Feedback:
    """Right if ``answer`` has the smallest pooled ``statistic``, else the likeliest slip."""

    def pooled(config: str) -> float:
        return getattr(result.row(config), statistic)

    best = min(flown, key=pooled)
    if answer == best:
        return verdict(True, "")
    by_median = min(flown, key=lambda c: result.row(c).solve_median)
    if answer == by_median and statistic != "solve_median":
        return verdict(
            False, "that one is fastest in the median; the budget is about the worst case."
        )
    for scenario in result.scenarios:
        rows = {
            c: getattr(result.row(c, scenario), statistic)
            for c in flown
            if result.row(c, scenario).n_solves
        }
        if rows and min(rows, key=rows.get) == answer:
            return verdict(
                False,
                f"that one is fastest on {scenario} alone; the question is about every "
                "scenario together: run.row(name), the pooled row.",
            )
    return verdict(False, f"compare run.row(name).{statistic} over every configuration of the "
                   "run (the pooled rows).")


# ---------------------------------------------------------------------------------------------
# Build it: one Gauss-Newton RTI step
# ---------------------------------------------------------------------------------------------

RTI_STEP_SIGNATURE = "fn(w, H, grad, g, jac, lbw, ubw, lbg, ubg)"

_STEP_PIECES = (lean_step, rti_functions, gauss_newton_hessian, BufferedCall)
_STEP_METHODS = ((RTIController, "solve"), (RTIController, "step"))
"""The package's RTI step, unavailable while the learner's step runs."""

_EXERCISE_PILLAR = Cylinder(1.0, 0.05, 0.3, 0.0, 2.5)
"""The pillar of the exercise's QPs: in the way of a vehicle flying fast along x."""


@functools.lru_cache(maxsize=1)
def _exercise_rti() -> RTIController:
    """The package's RTI on a short horizon, with a pillar: the reference steps."""
    return RTIController(QuadParams(), MPCConfig(N=6), (_EXERCISE_PILLAR,))


@dataclass(frozen=True)
class _StepCase:
    """One linearisation point of the exercise: the arrays the learner is handed, and the
    package's step from there."""

    w: np.ndarray
    H: np.ndarray
    grad: np.ndarray
    g: np.ndarray
    jac: np.ndarray
    lbw: np.ndarray
    ubw: np.ndarray
    lbg: np.ndarray
    ubg: np.ndarray
    dw: np.ndarray

    def arrays(self) -> tuple[np.ndarray, ...]:
        """Fresh copies of what the learner's function is called with."""
        return tuple(getattr(self, k).copy() for k in
                     ("w", "H", "grad", "g", "jac", "lbw", "ubw", "lbg", "ubg"))


def _step_cases(count: int, seed: int) -> list[_StepCase]:
    """``count`` points where the package's lean step succeeds: a vehicle fast towards the
    pillar, at a hover guess or after a few RTI steps, nudged at random. At some of them the
    QP's solution keeps an obstacle row and a bound active."""
    rti = _exercise_rti()
    nlp = rti.nlp
    lin, _ = rti_functions(nlp)
    rng = np.random.default_rng(seed)
    cases: list[_StepCase] = []
    for attempt in range(20 * count):
        if len(cases) == count:
            break
        s0 = hover_state(0.1 + rng.uniform(0, 0.2), rng.normal(0, 0.05), 1.0)
        s0[ANG] = rng.normal(0, 0.1, 3)
        s0[VEL] = (rng.uniform(1.5, 1.95), rng.normal(0, 0.2), rng.uniform(-1.9, 1.9))
        target = hover_state(3.0, rng.normal(0, 0.2), 1.0 + rng.uniform(-0.8, 2.0))
        w = rti.problem.initial_guess(s0)
        for _ in range(attempt % 3):
            w = rti.solve(s0, target, warm_start=WarmStart(w)).W
        w = w + rng.normal(0, 0.02, nlp.n_w)
        step = rti.solve(s0, target, warm_start=WarmStart(w))
        if not step.success:
            continue
        P = rti.problem.parameters(s0, target)
        H, grad, g, jac = (np.array(v, dtype=float) for v in lin(w, P))
        cases.append(_StepCase(w, H, grad.ravel(), g.ravel(), jac, nlp.lbw.copy(),
                               nlp.ubw.copy(), nlp.lbg.copy(), nlp.ubg.copy(), step.W - w))
    return cases


def _dense_qp(case: _StepCase, **changes) -> np.ndarray | None:
    """The step of the QP of ``case`` with some of its data changed (the slips), by a dense
    active-set solve; None if that QP has no solution."""
    data = {"h": case.H, "g": case.grad, "a": case.jac, "lbx": case.lbw - case.w,
            "ubx": case.ubw - case.w, "lba": case.lbg - case.g, "uba": case.ubg - case.g}
    data.update(changes)
    qp = _dense_solver(*case.jac.shape)
    out = qp(**{k: ca.DM(v) for k, v in data.items()})
    if not qp.stats().get("success", False):
        return None
    return np.asarray(out["x"], dtype=float).ravel()


@functools.lru_cache(maxsize=4)
def _dense_solver(n_g: int, n_w: int) -> ca.Function:
    """A dense active-set QP solver (DAQP: exact on these small QPs, and quiet)."""
    sparsity = {"h": ca.Sparsity.dense(n_w, n_w), "a": ca.Sparsity.dense(n_g, n_w)}
    return ca.conic("exercise_qp", "daqp", sparsity, {"error_on_fail": False})


def _step_slips(case: _StepCase) -> list[tuple[str, np.ndarray | None]]:
    """(hint, the step that slip gives) for the plausible slips of building the QP."""
    ineq = case.lbg < case.ubg
    inf = np.full(case.w.size, np.inf)
    return [
        ("that is the new point w + dw; return the step dw.", case.w + case.dw),
        ("your step is the right one with its sign flipped.", -case.dw),
        ("your QP weighs the quadratic term twice over: mind the one half in the QP's "
         "objective.", _dense_qp(case, h=2 * case.H)),
        ("the gradient of J enters your QP with the wrong sign.", _dense_qp(case, g=-case.grad)),
        ("your QP bounds the step dw by the bounds of w itself.",
         _dense_qp(case, lbx=case.lbw, ubx=case.ubw)),
        ("your QP leaves out the bounds on w (the thrusts' and the states').",
         _dense_qp(case, lbx=-inf, ubx=inf)),
        ("your QP bounds the rows jac dw by the bounds of g, without g(w) itself.",
         _dense_qp(case, lba=case.lbg, uba=case.ubg)),
        ("your QP leaves out the inequality rows of g (the obstacle).",
         _dense_qp(case, lba=np.where(ineq, -np.inf, case.lbg - case.g),
                   uba=np.where(ineq, np.inf, case.ubg - case.g))),
        ("that is the unconstrained Newton step, which leaves out every constraint of the QP.",
         np.linalg.solve(case.H, -case.grad)),
    ]


def _step_is(dw: np.ndarray, right: np.ndarray) -> bool:
    """The one tolerance rule on a step: within RTOL of its size, max |dw|."""
    return bool(np.max(np.abs(dw - right)) <= RTOL * max(float(np.max(np.abs(right))), 1e-3))


def _step_hint(dw: np.ndarray, case: _StepCase) -> str:
    """'' when ``dw`` is the package's step at ``case``; else what differs."""
    if _step_is(dw, case.dw):
        return ""
    for hint, slipped in _step_slips(case):
        if slipped is not None and not _step_is(slipped, case.dw) and _step_is(dw, slipped):
            return hint
    row = case.g + case.jac @ dw
    equal = case.lbg == case.ubg
    broken = {
        "the linearised equality rows of g (the dynamics and the initial state)":
            np.abs(row[equal] - case.lbg[equal]),
        "the linearised obstacle rows of g":
            np.maximum(case.lbg[~equal] - row[~equal], row[~equal] - case.ubg[~equal]),
        "the bounds of w + dw (the thrusts' or the states')":
            np.maximum(case.lbw - case.w - dw, case.w + dw - case.ubw),
    }
    for what, excess in broken.items():
        worst = float(np.max(excess, initial=0.0))
        if worst > _FEASIBLE:
            return f"your step breaks {what}, by up to {worst:.1e}."
    return ("your step keeps the QP's constraints but is not its minimiser: check the "
            "objective you hand the QP solver, and its solution.")


_FEASIBLE = 1e-6
"""How far [their units] a step may break the QP's constraints: a QP solved to its usual
tolerance stays well inside."""


def check_rti_step(fn: Callable, trials: int = 4, seed: int = 0) -> Feedback:
    """Build it: one Gauss-Newton step of the RTI, ``fn(w, H, grad, g, jac, lbw, ubw, lbg, ubg)
    -> dw``: the solution of the QP of the NLP linearised at w.

    The QP (:mod:`quadlab.rti`) is

        min_dw  1/2 dw' H dw + grad' dw
        s.t.    lbg <= g + jac dw <= ubg,   lbw <= w + dw <= ubw,

    with H the Gauss-Newton Hessian of J, grad its gradient, g the constraint rows and jac
    their Jacobian, all at w (what :func:`quadlab.rti.rti_functions` evaluates), and the NLP's
    bounds on W and g.

    Parameters
    ----------
    fn : callable or None
        ``fn(w, H, grad, g, jac, lbw, ubw, lbg, ubg)`` with numpy arrays: the point w (n_w,),
        H (n_w, n_w), grad (n_w,), g (n_g,), jac (n_g, n_w), and the bounds (infinite where
        a side is open). It returns the step dw (n_w,), for instance from a QP solver of
        :func:`casadi.conic` or a dense QP of its own.
    trials : int
        Linearisation points, >= 1, of the course's NLP on a short horizon (N = 6) with a
        pillar in the way of a fast vehicle; at some of them the step keeps an obstacle row
        and a bound active.
    seed : int
        Seed of the points.

    Returns
    -------
    Feedback
        "Right." when ``fn``'s step agrees with the package's lean step
        (:func:`quadlab.rti.lean_step`, through :class:`~quadlab.rti.RTIController`) within
        :data:`~quadlab.exercises._feedback.RTOL` of the step's size at every point; otherwise
        a hint. The package's step (``lean_step``, ``rti_functions``,
        ``gauss_newton_hessian``, ``BufferedCall``, ``RTIController.solve`` and ``.step``) is
        unavailable to ``fn`` while it runs.

    Raises
    ------
    ValueError
        If ``fn`` is not callable (nor None), or ``trials`` is not a whole number >= 1.
    """
    if not learner_function("check_rti_step", fn, RTI_STEP_SIGNATURE):
        return _FILL_IN
    trials = integer("trials", trials, minimum=1)
    for case in _step_cases(trials, seed):  # the package's steps, before fn runs
        try:
            with unavailable(fn, _STEP_PIECES, _STEP_METHODS):
                out = fn(*case.arrays())
        except Exception as exc:  # the learner's code: any error becomes a hint
            return raised(exc)
        if out is None:
            return _FILL_IN
        try:
            dw = np.asarray(out, dtype=float).ravel()
        except (TypeError, ValueError):
            return returned(out, f"the step dw, {case.w.size} numbers")
        if dw.size != case.w.size or not np.all(np.isfinite(dw)):
            return returned(out, f"the step dw, {case.w.size} finite numbers")
        hint = _step_hint(dw, case)  # graded with the package's pieces available again
        if hint:
            return verdict(False, hint)
    return verdict(True, "")
