"""Self-checks for notebook 05, the closed-loop simulation.

Each check returns a :class:`~quadlab.exercises._feedback.Feedback`: "Right." or a hint. Neither
ever contains the right answer. In a notebook the returned verdict displays itself.

As in the other notebooks' checks, ``None`` (the placeholder) gets a reminder to fill in the
answer, and an answer of the wrong kind (a string, a bool, NaN) raises ``ValueError``.

Two checks are build-it: :func:`check_warm_start_shift` runs the learner's receding-horizon shift
on random plans against :func:`quadlab.ocp.shift_rows`, and :func:`check_closed_loop_sample`
runs the learner's controller sample with a scripted controller whose solves sometimes fail, and
with a real :class:`quadlab.nmpc.NMPC`. While the learner's function runs, the package's own
version of the piece it builds is unavailable (:func:`~quadlab.exercises._feedback.without`, and
:func:`~quadlab.exercises._feedback.methods_unavailable` for methods); calling it gets a hint
that says so.
"""

from __future__ import annotations

import contextlib
import functools
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .._validate import instance, positive
from ..dynamics import hover_state, hover_thrust, make_dynamics
from ..integrators import make_rk4
from ..nmpc import NMPC, MPCSolution
from ..ocp import ConstraintLayout, DecisionLayout, shift_rows
from ..params import MPCConfig, QuadParams
from ..rti import RTIController, shift_index
from ..safety import Supervisor
from ..simulate import Plant, closed_loop
from ..sizes import N_INPUTS, N_STATES
from ._feedback import FILL_IN as _FILL_IN
from ._feedback import (
    Feedback,
    PackageCalled,
    is_right,
    learner_function,
    raised,
    returned,
    unavailable,
    verdict,
)
from ._feedback import as_number as _as_number

__all__ = [
    "check_closed_loop_sample",
    "check_plant_steps_per_solve",
    "check_shift_index",
    "check_solves_per_flight",
    "check_substep_error_ratio",
    "check_warm_start_shift",
]


def _is(value: float, target: float) -> bool:
    return abs(value - target) <= 1e-9 * max(1.0, abs(target))


def _check_config(config: MPCConfig | None) -> MPCConfig:
    return MPCConfig() if config is None else instance("config", config, MPCConfig)


def _check_plant(plant: Plant | None) -> Plant:
    return Plant() if plant is None else instance("plant", plant, Plant)


def check_plant_steps_per_solve(
    answer, config: MPCConfig | None = None, plant: Plant | None = None
) -> Feedback:
    """Check how many plant RK4 steps the closed loop takes between two NMPC solves.

    Parameters
    ----------
    answer : int or None
    config : MPCConfig, optional
        Gives ``dt``; default ``MPCConfig()``.
    plant : Plant, optional
        Gives ``dt_plant``; default ``Plant()``.

    Returns
    -------
    Feedback
    """
    config, plant = _check_config(config), _check_plant(plant)
    if answer is None:
        return _FILL_IN
    value = _as_number(answer, "The number of plant steps")
    (right,) = _right_plant_steps_per_solve(config, plant)
    if _is(value, right):
        return verdict(True, "")
    if value <= 0:
        return verdict(False, "Count steps: a positive whole number.")
    if _is(value, 1 / right):
        return verdict(
            False, "That is the ratio upside down: how many plant steps fit into one NMPC sample?"
        )
    if _is(value, round(1 / plant.dt_plant)):
        return verdict(
            False, "That is the number of plant steps in one second, not in one NMPC sample."
        )
    if _is(value, config.N):
        return verdict(
            False,
            "That is the horizon length N, which says how far each solve looks "
            "ahead, not how often it runs.",
        )
    if _is(value, right + 1):
        return verdict(
            False,
            "Close, but the steps run from one solve up to, not including, the "
            "next: count intervals, not time stamps.",
        )
    return verdict(False, "Compare MPCConfig.dt with Plant.dt_plant.")


def check_solves_per_flight(
    answer, t_end: float = 10.0, config: MPCConfig | None = None
) -> Feedback:
    """Check how many NMPC solves a closed-loop flight of ``t_end`` seconds makes.

    The loop of :func:`quadlab.simulate.closed_loop` takes ``t_end / dt_plant`` plant steps from
    t = 0 and solves before every ``dt / dt_plant``-th of them, t = 0 included.

    Parameters
    ----------
    answer : int or None
    t_end : float
        Flight time [s], a whole multiple of ``config.dt``; default 10 s.
    config : MPCConfig, optional
        Default ``MPCConfig()``.

    Returns
    -------
    Feedback
    """
    config = _check_config(config)
    t_end = positive("t_end", t_end)
    samples = t_end / config.dt
    if abs(samples - round(samples)) > 1e-9 * max(1.0, samples):
        raise ValueError(f"t_end must be a positive multiple of dt = {config.dt}, got {t_end!r}")
    if answer is None:
        return _FILL_IN
    value = _as_number(answer, "The number of solves")
    (right,) = _right_solves_per_flight(t_end, config)
    if _is(value, right):
        return verdict(True, "")
    if _is(value, right + 1):
        return verdict(
            False,
            "A fence-post slip: the loop solves at t = 0, but its last plant "
            "step starts dt_plant before t_end, so no solve happens at t_end.",
        )
    if _is(value, right - 1):
        return verdict(
            False,
            "Do not forget the solve at t = 0: the loop solves before it first moves the plant.",
        )
    if _is(value, round(t_end / Plant().dt_plant)):
        return verdict(
            False, "That counts plant steps; the NMPC runs only every dt, not every dt_plant."
        )
    if _is(value, config.N) or _is(value, right * config.N):
        return verdict(
            False,
            "The horizon N does not set how often the NMPC solves: each solve "
            "plans N steps ahead, and only the first one is flown.",
        )
    return verdict(False, "How many NMPC sampling intervals dt fit into the flight?")


def check_shift_index(answer) -> Feedback:
    """Check which row of the previous plan's U the shifted warm start puts first.

    The NMPC solves every dt and its plan's nodes are dt apart. The solve at t starts from the
    plan made at t - dt: its guess for the thrusts to apply now is ``previous.U[k]``.

    Parameters
    ----------
    answer : int or None
        The row k.

    Returns
    -------
    Feedback
    """
    if answer is None:
        return _FILL_IN
    value = _as_number(answer, "The row")
    if _is(value, *_right_shift_index()):
        return verdict(True, "")
    if value != round(value) or value < 0:
        return verdict(False, "A row of U is a whole number >= 0.")
    if _is(value, 0):
        return verdict(
            False,
            "Row 0 was flown during the last sample: that is what the seed's "
            "unshifted warm start ('previous') reuses. Where is the plan now?",
        )
    if _is(value, 10):
        return verdict(
            False, "The plant stepped 10 times, but the plan's nodes are dt apart, not dt_plant."
        )
    if value >= MPCConfig().N - 1:
        return verdict(
            False,
            "The last rows are the ones the shift has to invent (it repeats the "
            "final node); look at the front of the plan.",
        )
    return verdict(False, "How many of the plan's nodes has time advanced since it was made?")


_SUBSTEPS = 10
"""Plant substeps per NMPC interval in the exercise: dt / dt_plant of the default MPCConfig."""

_RK4_ORDER = 4

# A ratio measured at a finite step scatters round the one the order predicts (notebook 05
# measures it on a flight); within this factor of it, the hint says so.
_MEASURED_FACTOR = 2.0


def _ratio_traps() -> list[tuple[float, str]]:
    """(wrong ratio, hint) pairs: the gains of other orders, and of halving the step."""
    traps = [
        (_SUBSTEPS, "That is the gain of a first-order method."),
        (_SUBSTEPS**2, "That is the gain of a second-order method, such as the midpoint rule."),
        (_SUBSTEPS**3, "That is the gain of a third-order method."),
        (
            _SUBSTEPS ** (_RK4_ORDER + 1),
            "That is the gain of each substep's local error alone; the plant takes ten "
            "substeps, and their errors add up over the interval.",
        ),
        (_SUBSTEPS * _RK4_ORDER, "That multiplies the number of substeps by the order."),
        (_RK4_ORDER, "That is the order itself, not the factor it gives."),
        (
            2**_RK4_ORDER,
            "That is RK4's gain when the step is halved; here the substeps are ten times shorter.",
        ),
    ]
    halving = "That is the gain of halving the step; here the substeps are ten times shorter."
    traps += [(2**p, halving) for p in (1, 3, 5)]
    return traps


def check_substep_error_ratio(answer) -> Feedback:
    """Check the factor by which 10 RK4 substeps of dt/10 shrink the error of one RK4 step of
    dt, as RK4's order predicts it for small dt.

    The NMPC predicts with one RK4 step of dt = 0.1 s; the plant takes ten of 0.01 s. The
    question asks for the ratio (one-step error) / (ten-substep error) over one interval that
    the order of the method gives as dt shrinks: one number, right within
    :data:`~quadlab.exercises._feedback.RTOL`. A ratio measured at a finite step (within a
    factor of 2 of it) gets a hint that it is a measurement; the gains of the other orders and
    of halving the step get hints that name them.

    Parameters
    ----------
    answer : float or None

    Returns
    -------
    Feedback
    """
    if answer is None:
        return _FILL_IN
    value = _as_number(answer, "The ratio")
    if value <= 0:
        return verdict(False, "A ratio of two error sizes is positive.")
    (right,) = _right_substep_error_ratio()
    if is_right(value, right):
        return verdict(True, "")
    if value < 1:
        return verdict(False, "Upside down: that is the ten substeps' error over the one step's.")
    for trap, hint in _ratio_traps():
        if is_right(value, trap):
            return verdict(False, hint)
    if abs(math.log(value / right)) <= math.log(_MEASURED_FACTOR):
        return verdict(
            False,
            "That looks like a ratio measured at one step size, which scatters round the "
            "factor the order predicts; the question asks for that factor, as dt shrinks.",
        )
    return verdict(
        False,
        "That is no order's gain over ten substeps. How does RK4's error over a fixed interval "
        "depend on its step?",
    )


# ---------------------------------------------------------------------------------------------
# Build it: the warm-start shift
# ---------------------------------------------------------------------------------------------

_SHIFT_PIECES = (shift_rows, shift_index)
_SHIFT_METHODS = ((DecisionLayout, "shift"), (ConstraintLayout, "shift"),
                  (MPCSolution, "shifted"), (MPCSolution, "advanced"))
"""The package's shifts, unavailable while the learner's shift runs."""


def _shift_slips():
    """(hint, the slip) for each plausible way to get the rows of the shift of one (n, m)
    array wrong, other than its last row (:func:`_pad_hint` names those)."""
    return (
        ("nothing shifted: time has moved on one sample since the plan was made.",
         lambda A: A),
        ("shifted the wrong way: the row flown last sample is still first.",
         lambda A: np.concatenate([A[:1], A[:-1]])),
        ("you dropped the last row; drop the one flown during the last sample.",
         lambda A: np.concatenate([A[:-1], A[-2:-1]])),
        ("shift by one sample, not two.", lambda A: np.concatenate([A[2:], A[-1:], A[-1:]])),
        ("the shifted plan is one row short: keep the length, and fill the end.",
         lambda A: A[1:]),
        ("you dropped the last row, and the plan is one row short.", lambda A: A[:-1]),
    )


def _pad_hint(got: np.ndarray, A: np.ndarray) -> str:
    """What the end of a shift whose other rows are right is padded with ('' when right)."""
    last = got[-1]
    if np.array_equal(last, A[-1]):
        return ""
    if np.array_equal(last, A[-2]):
        return ("the rest is shifted right, but you pad the end with the row before the plan's "
                "last one (X[-2] for X).")
    if np.array_equal(last, A[0]):
        return ("the rest is shifted right, but the end is the flown row, wrapped round "
                "(np.roll).")
    if not np.any(last):
        return ("the rest is shifted right, but you pad the end with zeros: zero thrust, or a "
                "state at the origin, at rest and level.")
    if last.size == N_INPUTS and (np.allclose(last, hover_thrust(QuadParams()))
                                  or np.allclose(last, last[0])):
        return ("the rest is shifted right, but you pad the end with one thrust for every "
                "rotor (the hover thrust?), a guess that ignores where the plan ends.")
    if np.allclose(last[:3], A[-1, :3]) and not np.any(last[3:]):
        return ("the rest is shifted right, but you pad the end with a hover state at the last "
                "position, which drops the plan's last attitude and speeds.")
    return "the rest is shifted right, but the row you pad the end with is none of the plan's."


def _shift_hint(got, A: np.ndarray, want: np.ndarray) -> str:
    """'' when ``got`` is ``want``, the shift of ``A``; else a hint."""
    try:
        got = np.asarray(got, dtype=float)
    except (TypeError, ValueError):
        return "return arrays of numbers."
    if got.shape == A.shape and np.array_equal(got, want):
        return ""
    if got.shape == A.shape and np.array_equal(got[:-1], want[:-1]):
        return _pad_hint(got, A)
    for hint, slip in _shift_slips():
        wanted = slip(A)
        if got.shape == wanted.shape and np.array_equal(got, wanted):
            return hint
    if got.shape != A.shape:
        return "keep the shape; the shift moves rows, it does not add or remove any."
    return "drop the row flown during the last sample and fill the end, keeping the length."


def _shift_verdict(out, U: np.ndarray, X: np.ndarray) -> Feedback | None:
    """None when ``out`` is the shift of the plan (U, X); else the verdict."""
    if out is None:
        return _FILL_IN
    if not isinstance(out, (tuple, list)) or len(out) != 2:
        return returned(out, "the pair (U_next, X_next)")
    if np.shape(out[0]) == X.shape and np.shape(out[1]) == U.shape:
        return verdict(False, "return U_next first, then X_next.")
    hint_u = _shift_hint(out[0], U, shift_rows(U))
    hint_x = _shift_hint(out[1], X, shift_rows(X))
    if hint_u and hint_u == hint_x:
        return verdict(False, f"U and X: {hint_u}")
    if hint_u or hint_x:
        hints = [f"{name}: {h}" for name, h in (("U", hint_u), ("X", hint_x)) if h]
        return verdict(False, " ".join(hints))
    return None


def check_warm_start_shift(fn: Callable, trials: int = 3, seed: int = 0) -> Feedback:
    """Build it: the receding-horizon shift ``fn(U, X) -> (U_next, X_next)`` of a plan.

    Parameters
    ----------
    fn : callable or None
        ``fn(U, X)`` with the plan's thrusts ``U`` (N, 4) [N] and states ``X`` (N+1, 12); it
        returns the guess for the next sample's solve, the same shapes: the plan advanced one
        sample, with the end filled in.
    trials : int
        Random plans (horizons 20 and 7 alternate).
    seed : int

    Returns
    -------
    Feedback
        "Right." when ``fn`` agrees with :func:`quadlab.ocp.shift_rows` on U and X;
        otherwise a hint. The package's shifts (``shift_rows``, ``rti.shift_index``,
        ``DecisionLayout.shift``, ``ConstraintLayout.shift``, ``MPCSolution.shifted`` and
        ``.advanced``) are unavailable to ``fn`` while it runs.

    Raises
    ------
    ValueError
        If ``fn`` is not callable (nor None).
    """
    if not learner_function("check_warm_start_shift", fn, "fn(U, X)"):
        return _FILL_IN
    rng = np.random.default_rng(seed)
    for trial in range(trials):
        N = (MPCConfig().N, 7)[trial % 2]
        U, X = rng.uniform(0.5, 2.5, (N, N_INPUTS)), rng.normal(0, 1, (N + 1, N_STATES))
        try:
            with unavailable(fn, _SHIFT_PIECES, _SHIFT_METHODS):
                out = fn(U.copy(), X.copy())
        except Exception as exc:  # the learner's code: any error becomes a hint
            return raised(exc)
        feedback = _shift_verdict(out, U, X)
        if feedback is not None:
            return feedback
    return verdict(True, "")


# ---------------------------------------------------------------------------------------------
# Build it: one closed-loop sample
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class _Plan:
    """A scripted controller's plan: what the learner's sample reads of an MPCSolution."""

    U: np.ndarray
    X: np.ndarray
    success: bool
    law: str
    status: str


@dataclass(frozen=True, eq=False)
class _Warm:
    """The scripted controller's warm start: it remembers the plan it came from."""

    plan: _Plan


_NOT_HANDED = object()
"""The scripted controller's own ``warm_start``: not the warm start the sample is handed."""


class _ScriptedController:
    """A stand-in for :class:`quadlab.nmpc.NMPC` whose solves succeed or fail as told, and that
    records every call of the current sample. Its ``step`` is NMPC's, unavailable: the sample
    is what the learner builds."""

    warm_start = _NOT_HANDED

    def __init__(self, rng: np.random.Generator, N: int = 6) -> None:
        self.N, self.dt, self._rng = N, MPCConfig().dt, rng
        self.succeeds, self.calls = True, []

    def step(self, *args, **kwargs):
        raise PackageCalled("NMPC.step")

    def _plan(self, s0, success: bool) -> _Plan:
        U = self._rng.uniform(0.5, 2.5, (self.N, N_INPUTS))
        X = self._rng.normal(0, 1, (self.N + 1, N_STATES))
        with contextlib.suppress(TypeError, ValueError):  # a bad s0 is graded, not raised
            X[0] = np.asarray(s0, dtype=float)
        return _Plan(U, X, success, "nmpc", "Solve_Succeeded" if success else "Infeasible")

    def solve(self, s0, reference, d=None, warm_start=None) -> _Plan:
        plan = self._plan(s0, self.succeeds)
        self.calls.append(("solve", (s0, reference, warm_start), plan))
        return plan

    def next_warm_start(self, plan) -> _Warm:
        warm = _Warm(plan)
        self.calls.append(("next_warm_start", (plan,), warm))
        return warm

    def called(self, name: str) -> list[tuple]:
        return [(args, result) for what, args, result in self.calls if what == name]


_SCRIPT = (False, True, True, False, False, True)
"""Which solves of the scripted run succeed: the plain loop flies a failed solve's plan too."""


_SAMPLE_PIECES = (closed_loop,)
_SAMPLE_METHODS = ((NMPC, "step"), (RTIController, "step"), (Supervisor, "step"))
"""The package's samples, unavailable while the learner's sample runs."""


def _run_sample(fn: Callable, controller, s, target, warm):
    """The learner's (a, plan, warm_next), or the verdict on a function that cannot give it."""
    try:
        with unavailable(fn, _SAMPLE_PIECES, _SAMPLE_METHODS):
            out = fn(controller, s.copy(), target.copy(), warm)
    except Exception as exc:  # the learner's code: any error becomes a hint
        return raised(exc)
    if out is None:
        return _FILL_IN
    if not isinstance(out, (tuple, list)) or len(out) != 3:
        return returned(out, "the triple (a, plan, warm_next)")
    return out


def _same(a, b) -> bool:
    """Whether two arrays have one shape and equal entries (never raises on odd input)."""
    try:
        a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    except (TypeError, ValueError):
        return False
    return a.shape == b.shape and bool(np.allclose(a, b, atol=1e-8))


def _solve_hint(ctrl: _ScriptedController, s, target, warm) -> tuple[str, _Plan | None]:
    """How the sample called solve: '' and the solve's plan, or a hint."""
    solves = ctrl.called("solve")
    if not solves:
        return "call controller.solve(s, target, warm_start=warm) first: every sample plans " \
            "afresh.", None
    if len(solves) > 1:
        return "solve once per sample: a second solve costs a second time budget.", None
    (s0, s_ref, warm_start), sol = solves[0]
    if _same(s0, target) and _same(s_ref, s):
        return "solve's arguments: the measured state first, then the target.", None
    if not (_same(s0, s) and _same(s_ref, target)):
        return "solve from the measured state s towards the target.", None
    if warm_start is _NOT_HANDED:
        return ("you handed solve the controller's own warm_start; hand it the warm start the "
                "sample is given, warm.", None)
    if warm_start is not warm:
        return "hand solve the warm start you were given: it starts from the last plan.", None
    return "", sol


def _control_hint(a, plan: _Plan) -> str:
    """'' when ``a`` is the control to apply now; else a hint."""
    try:
        a = np.asarray(a, dtype=float)
    except (TypeError, ValueError):
        return "return the four thrusts to apply now as numbers, shape (4,)."
    if a.shape == plan.U.shape:
        return "return one control (4,), the one to apply now, not the whole plan."
    if a.shape != (N_INPUTS,):
        return "return the four thrusts to apply now, shape (4,)."
    if _same(a, plan.U[0]):
        return ""
    if _same(a, plan.U[-1]):
        return "that is the plan's last control, planned for the end of the horizon."
    if _same(a, plan.U[1]):
        return "U[1] is planned for the next sample, not for now."
    if not plan.success:
        return ("after a failed solve you fly something other than its plan; the plain loop "
                "flies a failed plan too (a fallback is the safety net's job).")
    return "the control you return is none of the plan's: the plain loop flies the plan."


def _warm_hint(warm_next, warm, plan: _Plan) -> str:
    """'' when ``warm_next`` is the controller's next warm start for ``plan``; else a hint."""
    if isinstance(warm_next, _Warm) and warm_next.plan is plan:
        return ""
    if warm_next is warm:
        return ("you handed on the warm start you were given; the next solve needs "
                "controller.next_warm_start(plan) of this sample's plan.")
    return ("hand on controller.next_warm_start(plan) for this sample's plan: the controller "
            "knows how to advance it.")


def _sample_hint(ctrl: _ScriptedController, s, target, warm, out) -> str:
    """Grade one sample of the scripted run: '' when it is right, or a hint."""
    a, plan_out, warm_next = out
    hint, plan = _solve_hint(ctrl, s, target, warm)
    if hint:
        return hint
    hint = _control_hint(a, plan)
    if not hint and plan_out is not plan:
        hint = "return the plan you fly, the solve's (a failed one too: the plain loop flies it)."
    return hint or _warm_hint(warm_next, warm, plan)


def _scripted_hint(fn: Callable, rng: np.random.Generator) -> str | Feedback:
    """Run the learner's sample through :data:`_SCRIPT`: '' when every sample is right."""
    ctrl = _ScriptedController(rng)
    target, warm = hover_state(1.0, -0.5, 1.5), None
    for succeeds in _SCRIPT:
        s = hover_state(z=1.0) + rng.normal(0, 0.1, N_STATES)
        ctrl.succeeds, ctrl.calls = succeeds, []
        out = _run_sample(fn, ctrl, s, target, warm)
        if isinstance(out, Feedback):
            return out
        hint = _sample_hint(ctrl, s, target, warm, out)
        if hint:
            return hint
        warm = out[2]
    return ""


@functools.lru_cache(maxsize=1)
def _tiny_nmpc() -> NMPC:
    """A real controller on a problem small enough to solve in milliseconds."""
    return NMPC(QuadParams(), MPCConfig(N=5))


def _same_warm(got, want) -> bool:
    if want is None or got is None:
        return got is want
    parts = ("W", "lam_x", "lam_g")
    if not all(hasattr(got, p) for p in parts):
        return False
    for p in parts:
        g, w = getattr(got, p), getattr(want, p)
        if (g is None) != (w is None) or (w is not None and not _same(g, w)):
            return False
    return True


def _real_hint(fn: Callable, samples: int = 3) -> str | Feedback:
    """Run the learner's sample with a real NMPC against what its own ``step`` does."""
    ctrl = _tiny_nmpc()
    F = make_rk4(make_dynamics(ctrl.params, ctrl.config.euler_rates), ctrl.dt)
    s, target, warm = hover_state(z=1.0), hover_state(0.6, -0.3, 1.3), None
    for _ in range(samples):
        plan = ctrl.solve(s, target, warm_start=warm)
        want_warm = ctrl.next_warm_start(plan)
        out = _run_sample(fn, ctrl, s, target, warm)
        if isinstance(out, Feedback):
            return out
        if not _same(out[0], plan.U[0]):
            return "with a real NMPC your control is not the one its plan applies now."
        if not _same_warm(out[2], want_warm):
            return ("with a real NMPC your next warm start differs from "
                    "controller.next_warm_start(plan).")
        s = np.asarray(F(s, plan.U[0])).ravel()
        warm = want_warm
    return ""


def check_closed_loop_sample(fn: Callable, seed: int = 0) -> Feedback:
    """Build it: one controller sample ``fn(controller, s, target, warm) -> (a, plan,
    warm_next)``, what :meth:`quadlab.nmpc.NMPC.step` does.

    The sample solves from the measured state towards the target from the warm start, takes
    the control to apply now and hands on the next warm start, all with the controller's own
    methods: ``solve(s, target, warm_start=warm)`` and ``next_warm_start(plan)``.

    Parameters
    ----------
    fn : callable or None
        ``fn(controller, s, target, warm)`` with the controller, the measured state ``s``
        (12,), the target state (12,) and the warm start for this solve (None at the first).
        It returns the thrusts to apply now ``a`` (4,) [N], the plan it flies and the warm
        start for the next sample.
    seed : int
        Seed of the scripted controller's plans and states.

    Returns
    -------
    Feedback
        "Right." when ``fn`` does what the controller's ``step`` does, both with a scripted
        controller whose solves sometimes fail and with a real :class:`~quadlab.nmpc.NMPC`;
        otherwise a hint. The package's own samples (``NMPC.step``, ``RTIController.step``,
        ``Supervisor.step``, ``closed_loop``) are unavailable to ``fn`` while it runs.

    Raises
    ------
    ValueError
        If ``fn`` is not callable (nor None).
    """
    signature = "fn(controller, s, target, warm)"
    if not learner_function("check_closed_loop_sample", fn, signature):
        return _FILL_IN
    for hint in (_scripted_hint(fn, np.random.default_rng(seed)), _real_hint(fn)):
        if isinstance(hint, Feedback):
            return hint
        if hint:
            return verdict(False, hint)
    return verdict(True, "")


# ---------------------------------------------------------------------------------------------
# The right numbers of the numeric exercises (the checks above use them; so does the notebooks'
# no-leak test)
# ---------------------------------------------------------------------------------------------


def _right_plant_steps_per_solve(
    config: MPCConfig | None = None, plant: Plant | None = None
) -> tuple[int]:
    return (_check_plant(plant).steps_per_sample(_check_config(config).dt),)


def _right_solves_per_flight(t_end: float = 10.0, config: MPCConfig | None = None) -> tuple[int]:
    return (round(t_end / _check_config(config).dt),)


def _right_shift_index() -> tuple[int]:
    return (1,)


def _right_substep_error_ratio() -> tuple[float]:
    return (float(_SUBSTEPS**_RK4_ORDER),)


_ANSWERS = {
    "check_plant_steps_per_solve": _right_plant_steps_per_solve,
    "check_shift_index": _right_shift_index,
    "check_solves_per_flight": _right_solves_per_flight,
    "check_substep_error_ratio": _right_substep_error_ratio,
}
"""Check name -> the right numbers, a function of the check's arguments other than the answer."""
