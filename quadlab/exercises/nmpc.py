"""Self-checks for notebook 02, the multiple-shooting NMPC.

Each check returns a :class:`~quadlab.exercises._feedback.Feedback`: "Right." or a hint. Neither
ever contains the right answer. In a notebook the returned verdict displays itself.

As in notebook 01's checks, ``None`` (the notebooks' placeholder) gets a reminder to fill in the
answer, and an answer of the wrong kind (a bool, NaN, a list where a number belongs) raises
``ValueError``: that is a typing slip, not a wrong answer.

Numeric answers are right within :data:`~quadlab.exercises._feedback.RTOL` (0.5 %), floats and
ints alike; counts only when exact. The build-it checks run the learner's function on random
inputs against the package, with the package's own version of that piece unavailable to it
(:func:`~quadlab.exercises._feedback.without`), and say what differs:

- :func:`check_defects`: one shooting defect, against the package's RK4 model;
- :func:`check_objective`: the NLP's objective J over a plan, against
  :func:`quadlab.ocp.stage_cost` (the NLP's cost Function is the same sum);
- :func:`check_riccati_step`: one step of the Riccati recursion of the LQR terminal cost,
  against :func:`quadlab.lqr.riccati_step` and the fixed point :func:`quadlab.lqr.dlqr` finds.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from .._validate import instance, integer
from ..dynamics import INPUT_NAMES, STATE_NAMES, hover_thrust, make_dynamics
from ..integrators import make_rk4
from ..lqr import dlqr, hover_lqr, riccati_step
from ..nmpc import NMPC
from ..ocp import NLP, build_nlp, stage_cost
from ..params import MPCConfig, QuadParams, Weights
from ..simulate import Plant
from ..sizes import N_INPUTS, N_STATES
from ._feedback import FILL_IN as _FILL_IN
from ._feedback import (
    Feedback,
    _Tripwire,
    is_right,
    learner_function,
    verdict,
    without,
)
from ._feedback import as_count as _as_count
from ._feedback import as_number as _as_number
from .model import call_learner, random_state_and_thrusts

__all__ = [
    "FLIGHT_START",
    "FLIGHT_TARGET",
    "check_active_constraint",
    "check_defects",
    "check_hover_control_cost",
    "check_objective",
    "check_problem_size",
    "check_riccati_step",
]

FLIGHT_START = (0.0, 0.0, 1.0)
"""Start position [m] of notebook 02's obstacle-free flight (at rest, level)."""

FLIGHT_TARGET = (4.0, 1.0, 1.5)
"""Target position [m] of notebook 02's obstacle-free flight (at rest, level)."""

# The state whose bound the plan of that flight touches, with the default MPCConfig. The tests
# re-derive it by solving the flight, so a change of defaults cannot leave it stale.
_ACTIVE_STATE = STATE_NAMES.index("vx")


def check_problem_size(n_w, n_g, N: int = 20) -> Feedback:
    """Check the size of the multiple-shooting NLP without obstacles, with the seed's hard state
    bounds (``MPCConfig(soft_states=False)``, notebook 02's; soft bounds add slacks to W).

    Parameters
    ----------
    n_w : int or None
        Number of decision variables (the length of W).
    n_g : int or None
        Number of constraint rows (the length of g; bounds on W are not rows of g).
    N : int
        Horizon; default 20, the default ``MPCConfig``.

    Returns
    -------
    Feedback

    Raises
    ------
    ValueError
        If an answer is not a whole number (or None), or N < 1.
    """
    integer("N", N, minimum=1)
    if n_w is None or n_g is None:
        return _FILL_IN
    w = _as_count(n_w, "n_w")
    g = _as_count(n_g, "n_g")
    right_w, right_g = _right_problem_size(N)

    hints = []
    if w != right_w:
        hints.append(_n_w_hint(w, N))
    if g != right_g:
        hints.append(_n_g_hint(g, N))
    return verdict(not hints, " ".join(hints))


def _n_w_hint(w: int, N: int) -> str:
    """The hint for a wrong length of W: the slip it looks like, else where to look."""
    nx, nu = N_STATES, N_INPUTS
    if w == nu * N:
        return ("n_w: that counts only the thrusts, as in single shooting. In multiple shooting "
                "the states are decision variables too.")
    if w in (nu * N + nx * N, nu * (N + 1) + nx * (N + 1)):
        return ("n_w: the count of nodes or of intervals is off by one: the thrusts act on the "
                "intervals, the states sit at the nodes, s_0 included.")
    if w == nx * (N + 1):
        return "n_w: the thrusts a_k are decision variables too."
    return "n_w: W stacks every a_k and every s_k; count each block's length."


def _n_g_hint(g: int, N: int) -> str:
    """The hint for a wrong length of g. The bounds on W are named only when the extra rows are
    exactly a count of bound rows (state bounds on the nodes, thrust bounds on the stages)."""
    nx, nu = N_STATES, N_INPUTS
    right_g = _right_problem_size(N)[1]
    state_rows = (0, nx * N, 2 * nx * N, nx * (N + 1), 2 * nx * (N + 1))
    thrust_rows = (0, nu * N, 2 * nu * N)
    if g - right_g in {x + u for x in state_rows for u in thrust_rows} - {0}:
        return ("n_g: bounds on W (thrust and state bounds) go to the solver as lbw/ubw, not as "
                "rows of g. Without obstacles g holds equalities only.")
    if g == right_g - nx:
        return "n_g: do not forget the row block that pins s_0 to the measured state."
    if g == right_g + nx:
        return "n_g: the count of defects is off by one: there is one per interval."
    return ("n_g: g stacks the initial-condition block and the shooting defects; count the rows "
            "of each block.")


def _state_index(answer) -> int | None:
    """The state index the answer names, or None for a name that is not a state."""
    if isinstance(answer, str):
        name = answer.strip().lower().replace("_", "").replace(" ", "")
        return STATE_NAMES.index(name) if name in STATE_NAMES else None
    index = integer("The answer, a state name such as 'z' or its index,", answer, minimum=0)
    if index >= N_STATES:
        raise ValueError(f"A state index must be in 0..{N_STATES - 1}, got {answer!r}")
    return index


def check_active_constraint(answer) -> Feedback:
    """Check which state bound is active in the plan of notebook 02's flight.

    The flight goes from rest at ``FLIGHT_START`` to rest at ``FLIGHT_TARGET``, planned with the
    default ``MPCConfig`` and no obstacles.

    Parameters
    ----------
    answer : str, int or None
        The state whose bound the plan touches: a name from
        :data:`quadlab.dynamics.STATE_NAMES` (case and underscores do not matter) or its index.

    Returns
    -------
    Feedback

    Raises
    ------
    ValueError
        If ``answer`` is neither a string nor a state index (or None).
    """
    if answer is None:
        return _FILL_IN
    index = _state_index(answer)
    if index == _ACTIVE_STATE:
        return verdict(True, "")
    if index is None:
        name = str(answer).strip().lower()
        if name in INPUT_NAMES or "thrust" in name:
            return verdict(
                False,
                "The thrusts are inputs, with bounds of their own; the question asks for a state.",
            )
        return verdict(False, "Answer with a state name from quadlab.dynamics.STATE_NAMES.")
    # The same hint for every wrong state: no state is singled out as closer to the answer.
    return verdict(False, f"The plan keeps {STATE_NAMES[index]} inside its bounds. Compare each "
                   "column of sol.X[1:] with config.state_lower and config.state_upper: which "
                   "one touches?")


def check_hover_control_cost(
    answer, params: QuadParams | None = None, config: MPCConfig | None = None
) -> Feedback:
    """Check the seed's control cost sum_k a_k' R a_k of a plan that hovers for the horizon.

    Parameters
    ----------
    answer : float or None
        The control part of J (``"absolute"`` mode) when every a_k is the hover thrust, a float
        or an int. Right within :data:`~quadlab.exercises._feedback.RTOL` (0.5 %).
    params : QuadParams, optional
        Defaults to ``QuadParams()``.
    config : MPCConfig, optional
        Defaults to ``MPCConfig()`` (its N and R).

    Returns
    -------
    Feedback

    Raises
    ------
    ValueError
        If ``answer`` is not a single finite number (or None).
    """
    if answer is None:
        return _FILL_IN
    value = _as_number(answer, "The control cost")
    params = QuadParams() if params is None else instance("params", params, QuadParams)
    config = MPCConfig() if config is None else instance("config", config, MPCConfig)
    a_h = hover_thrust(params)
    r_sum = float(sum(config.r_diag))
    (right,) = _right_hover_control_cost(params, config)
    if is_right(value, right):
        return verdict(True, "")
    traps = [
        (right / config.N, "That is one stage's share; J sums over the stages."),
        (right * (config.N + 1) / config.N, "That counts a control at node N: there is no a_N."),
        (right / N_INPUTS, "R weighs each of the four rotors."),
        (
            config.N * r_sum / N_INPUTS * (N_INPUTS * a_h) ** 2,
            "R weighs each rotor's thrust, not the total thrust.",
        ),
        (right / a_h, "The cost is quadratic in the thrust."),
    ]
    if value == 0:
        return verdict(
            False,
            "Zero is the hover-deviation mode's cost; the question is about the seed's a' R a.",
        )
    for trap, hint in traps:
        if is_right(value, trap):
            return verdict(False, hint)
    return verdict(False, "Not the control part of J of a hovering plan: check the hover thrust, "
                          "R and the number of stages (MPCConfig holds N and R).")


# ---------------------------------------------------------------------------------------------
# Build it: the multiple-shooting defect
# ---------------------------------------------------------------------------------------------

_OTHER_STEPS = (0.07, 0.13)
"""Steps [s] other than config.dt, on which the defect must follow its dt argument too."""

_DEFECT_PIECES = (build_nlp,)
"""The package's own dynamics rows of g are built by ``build_nlp``: unavailable to the learner's
defect while it runs (``make_rk4`` and ``make_dynamics``, which the exercise asks for, are not)."""


def _defect_traps(s, a, s_next, dt, params: QuadParams, config: MPCConfig):
    """(hint, the defect with that slip) for each plausible slip, on one node."""
    f = make_dynamics(params, config.euler_rates)
    F = make_rk4(f, dt)
    other = "small_angle" if config.euler_rates == "full" else "full"

    def flat(v) -> np.ndarray:
        return np.asarray(v).ravel()

    prediction = flat(F(s, a))
    return (
        ("the sign is flipped: compare with the rows of g in section 2.", prediction - s_next),
        ("that is an explicit Euler step; the prediction model is one RK4 step.",
         s_next - (s + dt * flat(f(s, a)))),
        ("the step length: yours spans half the interval.",
         s_next - flat(make_rk4(f, dt / 2)(s, a))),
        ("the step length: yours spans two intervals.",
         s_next - flat(make_rk4(f, 2 * dt)(s, a))),
        ("the index: predict from the node where the interval starts, s_k, not from s_{k+1}.",
         s_next - flat(F(s_next, a))),
        ("the index: the prediction from s_k is compared with the next node, s_{k+1}.",
         s - prediction),
        ("a defect is a gap between two states: compare the prediction with the next node, "
         "not with the node it starts from.", prediction - s),
        ("F is the RK4 map over dt, not the right-hand side f (a rate, not a state).",
         s_next - flat(f(s, a))),
        ("one RK4 step over dt, as in the NLP, not the plant's substeps.",
         s_next - flat(make_rk4(f, dt, Plant().steps_per_sample(dt))(s, a))),
        (f"the model: the NLP predicts with euler_rates={config.euler_rates!r}, not {other!r}.",
         s_next - flat(make_rk4(make_dynamics(params, other), dt)(s, a))),
    )


def check_defects(
    fn: Callable,
    params: QuadParams | None = None,
    config: MPCConfig | None = None,
    trials: int = 4,
    seed: int = 0,
) -> Feedback:
    """Build it: the multiple-shooting defect ``fn(s, a, s_next, dt) -> (12,)``.

    The defect of one interval is the gap between the next node and the model's RK4 prediction
    from this node, ``s_next - F(s, a)``: the rows of g that tie the nodes together.

    Parameters
    ----------
    fn : callable or None
        ``fn(s, a, s_next, dt)`` with the node's state ``s`` (12,), its thrusts ``a`` (4,) [N],
        the next node's state ``s_next`` (12,) and the interval ``dt`` [s]. It is called on
        numbers, or on CasADi ``SX`` symbols for s, a and s_next if numbers fail.
    params : QuadParams, optional
        The model's vehicle; default ``QuadParams()``.
    config : MPCConfig, optional
        ``dt`` and ``euler_rates`` of the model; default ``MPCConfig()``. The last cases use
        other steps than ``config.dt``.
    trials : int
        Random nodes at ``config.dt``.
    seed : int
        Seed of the random nodes.

    Returns
    -------
    Feedback
        "Right." when ``fn`` matches ``s_next - make_rk4(make_dynamics(params), dt)(s, a)``
        on every node; otherwise a hint. ``build_nlp``, the package's own builder of these rows,
        is unavailable to ``fn`` while it runs.

    Raises
    ------
    ValueError
        If ``fn`` is not callable (nor None).
    """
    if not learner_function("check_defects", fn, "fn(s, a, s_next, dt)"):
        return _FILL_IN
    params = QuadParams() if params is None else instance("params", params, QuadParams)
    config = MPCConfig() if config is None else instance("config", config, MPCConfig)
    rng = np.random.default_rng(seed)
    cases = []
    for dt in (config.dt,) * trials + _OTHER_STEPS:
        s, a = random_state_and_thrusts(rng)
        cases.append((s, a, s + rng.normal(0, 0.1, N_STATES), dt))
    got = []
    with without(fn, *_DEFECT_PIECES):
        for s, a, s_next, dt in cases:
            values = call_learner(fn, (s, a, s_next, dt), symbolic=(0, 1, 2), size=N_STATES,
                                  expected="the 12 rows of one defect, finite, one per state")
            if isinstance(values, Feedback):
                return values
            got.append(values)
    for values, (s, a, s_next, dt) in zip(got, cases, strict=True):
        hint = _defect_hint(values, s, a, s_next, dt, params, config)
        if hint:
            return verdict(False, hint)
    return verdict(True, "")


def _defect_hint(got, s, a, s_next, dt, params: QuadParams, config: MPCConfig) -> str:
    """'' when ``got`` is the defect of this node, else what differs."""
    f = make_dynamics(params, config.euler_rates)
    if _same(got, s_next - np.asarray(make_rk4(f, dt)(s, a)).ravel()):
        return ""
    if dt != config.dt and _same(got, s_next - np.asarray(make_rk4(f, config.dt)(s, a)).ravel()):
        return (f"right for dt = {config.dt} s only: build the RK4 step from the dt your "
                "function is given.")
    for hint, slipped in _defect_traps(s, a, s_next, dt, params, config):
        if _same(got, slipped):
            return hint
    return ("the defect differs from the NLP's at these nodes: compare your rows with the rows of "
            "g in section 2.")


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    """Whether a computation equals the package's (to rounding, not to a learner's RTOL)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return a.shape == b.shape and bool(np.allclose(a, b, rtol=1e-7, atol=1e-9))


# ---------------------------------------------------------------------------------------------
# Build it: the objective J
# ---------------------------------------------------------------------------------------------

_OBJECTIVE_PIECES = (stage_cost, build_nlp)
"""The package's stage cost and the builder of the NLP's cost Function: unavailable to the
learner's objective while it runs (so are the NLP and NMPC objects in its notebook)."""

_OTHER_HORIZONS = (7, 3)
"""Horizons other than config.N, on which J must follow the plan's own length."""


class _ObjectsUnavailable:
    """A context in which every global of ``fn`` holding an instance of ``types`` (an NLP, an
    NMPC: objects whose cost Function would answer the exercise) raises
    :class:`~quadlab.exercises._feedback.PackageCalled` when used."""

    def __init__(self, fn, types: tuple, name: str) -> None:
        self._space = getattr(fn, "__globals__", {})
        self._types, self._name, self._undo = types, name, []

    def __enter__(self) -> _ObjectsUnavailable:
        for key, value in list(self._space.items()):
            if isinstance(value, self._types) and not key.startswith("_"):
                self._undo.append((key, value))
                self._space[key] = _Tripwire(self._name)
        return self

    def __exit__(self, *exc) -> None:
        for key, value in reversed(self._undo):
            self._space[key] = value
        self._undo.clear()


def _random_plan(rng: np.random.Generator, N: int):
    """A random plan (X (N+1, 12), U (N, 4) [N]), a target, a control reference [N] and weights
    unlike the config's, so that typed-in weights or a dropped a_ref show."""
    X, U = rng.normal(0.0, 1.0, (N + 1, N_STATES)), rng.uniform(0.0, 3.0, (N, N_INPUTS))
    s_ref, a_ref = rng.normal(0.0, 1.0, N_STATES), rng.uniform(0.5, 2.0, N_INPUTS)
    weights = Weights(tuple(rng.uniform(0.5, 50.0, N_STATES)),
                      tuple(rng.uniform(0.1, 5.0, N_INPUTS)),
                      tuple(rng.uniform(1.0, 500.0, N_STATES)))
    return X, U, s_ref, a_ref, weights


def _objective(X, U, s_ref, a_ref, w: Weights, terminal=None, stages=slice(None),
               control_ref=True, extra_node=False) -> float:
    """J of the plan by the package's stage cost, or J with one slip (the traps' arguments)."""
    q, r, qf = (np.asarray(v) for v in (w.q_diag, w.r_diag, w.qf_diag))
    e = X - s_ref
    dev = U - (a_ref if control_ref else 0.0)
    e_stage = e[1:] if stages == "from 1" else e[:-1]
    J = float(np.sum(stage_cost(e_stage, dev, q, r)))
    if extra_node:
        J += float(q @ (e[-1] ** 2))
    if terminal is not False:
        J += float((qf if terminal is None else terminal) @ (e[-1] ** 2))
    return J


def _objective_traps(X, U, s_ref, a_ref, w: Weights, default: Weights):
    """(hint, J with that slip) for each plausible slip, on one plan."""
    return (
        ("the terminal cost is missing.", _objective(X, U, s_ref, a_ref, w, terminal=False)),
        ("s_N is counted in the stage sum as well as in the terminal cost.",
         _objective(X, U, s_ref, a_ref, w, extra_node=True)),
        ("the stage sum leaves s_0 out.", _objective(X, U, s_ref, a_ref, w, stages="from 1")),
        ("the control term ignores a_ref.", _objective(X, U, s_ref, a_ref, w, control_ref=False)),
        ("the terminal cost weighs s_N with Q, not with Qf.",
         _objective(X, U, s_ref, a_ref, w, terminal=np.asarray(w.q_diag))),
        ("this J has no factor 1/2.", 0.5 * _objective(X, U, s_ref, a_ref, w)),
        ("read the diagonals of Q, R and Qf from weights, not from MPCConfig().",
         _objective(X, U, s_ref, a_ref, default)),
    )


def check_objective(
    fn: Callable, config: MPCConfig | None = None, trials: int = 2, seed: int = 0
) -> Feedback:
    """Build it: the NLP's objective ``fn(X, U, s_ref, a_ref, weights) -> J`` over a plan.

    ``J = sum_k (s_k - s_ref)' Q (s_k - s_ref) + (a_k - a_ref)' R (a_k - a_ref)`` over the
    stages k = 0..N-1, plus ``(s_N - s_ref)' Qf (s_N - s_ref)``: the sum the NLP's cost
    Function (``NLP.cost``) evaluates.

    Parameters
    ----------
    fn : callable or None
        ``fn(X, U, s_ref, a_ref, weights)`` with the plan's states X (N+1, 12) and thrusts
        U (N, 4) [N], the target s_ref (12,), the control reference a_ref (4,) [N] and a
        :class:`quadlab.params.Weights` (its ``q_diag``, ``r_diag`` and ``qf_diag`` are the
        diagonals of Q, R and Qf); it returns J, one number.
    config : MPCConfig, optional
        Its N is the horizon of the first ``trials`` plans; default ``MPCConfig()``. Two more
        horizons follow, each with ``trials`` plans.
    trials : int
        Random plans per horizon, each with its own random target, a_ref and weights.
    seed : int

    Returns
    -------
    Feedback
        "Right." when ``fn`` matches :func:`quadlab.ocp.stage_cost` summed over the stages plus
        the terminal cost on every plan; otherwise a hint. While ``fn`` runs, ``stage_cost``,
        ``build_nlp`` and the NLP and NMPC objects of its notebook are unavailable to it.

    Raises
    ------
    ValueError
        If ``fn`` is not callable (nor None).
    """
    if not learner_function("check_objective", fn, "fn(X, U, s_ref, a_ref, weights)"):
        return _FILL_IN
    config = MPCConfig() if config is None else instance("config", config, MPCConfig)
    rng = np.random.default_rng(seed)
    plans = [_random_plan(rng, N) for N in (config.N, *_OTHER_HORIZONS) for _ in range(trials)]
    want = np.array([_objective(*plan) for plan in plans])
    got = []
    with without(fn, *_OBJECTIVE_PIECES), _ObjectsUnavailable(fn, (NLP, NMPC), "NLP's cost"):
        for plan in plans:
            value = call_learner(fn, plan, size=1, expected="one number, J")
            if isinstance(value, Feedback):
                return value
            got.append(value[0])
    got = np.array(got)
    if _same(got, want):
        return verdict(True, "")
    if _same(got[:trials], want[:trials]):
        return verdict(False, "right for the default horizon only: take N from the shapes of X "
                              "and U.")
    traps = [_objective_traps(*plan, config.weights) for plan in plans]
    for i, (hint, _) in enumerate(traps[0]):
        if _same(got, np.array([t[i][1] for t in traps])):
            return verdict(False, hint)
    return verdict(False, "J differs from the NLP's objective on these plans: compare your terms "
                          "with the objective of section 1 one by one.")


# ---------------------------------------------------------------------------------------------
# Build it: one Riccati step
# ---------------------------------------------------------------------------------------------

_RICCATI_PIECES = (riccati_step, dlqr, hover_lqr)
"""The package's Riccati step and its LQR solvers: unavailable to the learner's step."""

_RICCATI_SIZES = ((3, 2), (5, 1), (4, 3))
"""The (n, m) of the random systems, so that no fixed size can be typed in."""


def _random_lq(rng: np.random.Generator, n: int, m: int):
    """A random (P, A, B, Q, R) with P, Q symmetric positive semi-definite and R definite."""
    G, H, S = rng.normal(size=(n, n)), rng.normal(size=(m, m)), rng.normal(size=(n, n))
    return (S @ S.T, rng.normal(size=(n, n)), rng.normal(size=(n, m)), G @ G.T + 0.1 * np.eye(n),
            H @ H.T + np.eye(m))


def _riccati_traps(P, A, B, Q, R):
    """(hint, the step with that slip) for each plausible slip, on one case."""
    gain = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
    correction = A.T @ P @ B @ gain
    transposed = A @ P @ B @ np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A.T)
    try:
        fixed_point = dlqr(A, B, Q, R)[1]
    except (ValueError, np.linalg.LinAlgError):
        fixed_point = np.full_like(P, np.nan)
    return (
        ("Q is missing: each step adds one more stage, and so its stage cost.",
         A.T @ P @ A - correction),
        ("the sign of the last term: the feedback lowers the cost to go.",
         Q + A.T @ P @ A + correction),
        ("R is missing from the inverse.",
         Q + A.T @ P @ A - A.T @ P @ B @ np.linalg.pinv(B.T @ P @ B) @ B.T @ P @ A),
        ("the transposes of A sit on the wrong side.", Q + A @ P @ A.T - transposed),
        ("the term A' P A is missing.", Q - correction),
        ("yours ignores P: that is the fixed point (the DARE's solution), not one step from P.",
         fixed_point),
    )


def check_riccati_step(fn: Callable, trials: int = 2, seed: int = 0) -> Feedback:
    """Build it: one step of the discrete Riccati recursion ``fn(P, A, B, Q, R) -> P_next``.

    ``P_next = Q + A' P A - A' P B (R + B' P B)^-1 B' P A``, the cost-to-go of a problem one
    stage longer; the LQR terminal cost's P is its fixed point.

    Parameters
    ----------
    fn : callable or None
        ``fn(P, A, B, Q, R)`` with P (n, n), A (n, n), B (n, m), Q (n, n), R (m, m), numpy
        arrays; it returns P_next (n, n).
    trials : int
        Random cases per size (n, m); sizes (3, 2), (5, 1) and (4, 3).
    seed : int

    Returns
    -------
    Feedback
        "Right." when ``fn`` matches :func:`quadlab.lqr.riccati_step` on every random case and
        leaves the DARE's solution (:func:`quadlab.lqr.dlqr`) of each where it is; otherwise a
        hint. ``riccati_step``, ``dlqr`` and ``hover_lqr`` are unavailable to ``fn`` while it
        runs.

    Raises
    ------
    ValueError
        If ``fn`` is not callable (nor None).
    """
    if not learner_function("check_riccati_step", fn, "fn(P, A, B, Q, R)"):
        return _FILL_IN
    rng = np.random.default_rng(seed)
    cases = [_random_lq(rng, n, m) for n, m in _RICCATI_SIZES for _ in range(trials)]
    # The fixed point: the DARE's solution of the first case, handed in as P.
    _, A0, B0, Q0, R0 = cases[0]
    cases.append((dlqr(A0, B0, Q0, R0)[1], A0, B0, Q0, R0))
    want = [riccati_step(*case) for case in cases]
    got = []
    with without(fn, *_RICCATI_PIECES):
        for case in cases:
            n = case[0].shape[0]
            value = call_learner(fn, case, size=n * n, expected=f"P_next, an ({n}, {n}) array")
            if isinstance(value, Feedback):
                return value
            got.append(value.reshape(n, n))
    if all(_same(g, w) for g, w in zip(got, want, strict=True)):
        return verdict(True, "")
    traps = [_riccati_traps(*case) for case in cases]
    for i, (hint, _) in enumerate(traps[0]):
        if all(_same(g, t[i][1]) for g, t in zip(got, traps, strict=True)):
            return verdict(False, hint)
    if _same(got[-1], want[-1]):
        return verdict(False, "right at the fixed point only: one step from any other P must "
                              "give the cost of a problem one stage longer.")
    return verdict(False, "P_next differs on these random systems: compare your terms with the "
                          "Riccati recursion of section 6 one by one.")


# ---------------------------------------------------------------------------------------------
# The right numbers of the numeric exercises (the checks above use them; so does the notebooks'
# no-leak test)
# ---------------------------------------------------------------------------------------------


def _right_problem_size(N: int = 20) -> tuple[int, int]:
    return N_INPUTS * N + N_STATES * (N + 1), N_STATES + N_STATES * N


def _right_hover_control_cost(params: QuadParams | None = None,
                              config: MPCConfig | None = None) -> tuple[float]:
    config = MPCConfig() if config is None else config
    return (config.N * float(sum(config.r_diag)) * hover_thrust(params) ** 2,)


_ANSWERS = {
    "check_hover_control_cost": _right_hover_control_cost,
    "check_problem_size": _right_problem_size,
}
"""Check name -> the right numbers, a function of the check's arguments other than the answer.
``check_active_constraint`` asks for a state's name, not a number, so it has no entry."""
