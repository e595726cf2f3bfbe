"""Self-checks for notebook 02, the multiple-shooting NMPC.

Each check returns a :class:`~quadlab.exercises._feedback.Feedback`: "Right." or a hint. Neither
ever contains the right answer. In a notebook the returned verdict displays itself.

As in notebook 01's checks, ``None`` (the notebooks' placeholder) gets a reminder to fill in the
answer, and an answer of the wrong kind (a bool, NaN, a list where a number belongs) raises
``ValueError``: that is a typing slip, not a wrong answer.

The build-it check :func:`check_defects` runs the learner's shooting defect on random nodes
against the package's RK4 model and says what differs.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from .._validate import instance, integer
from ..dynamics import INPUT_NAMES, STATE_NAMES, hover_thrust, make_dynamics
from ..integrators import make_rk4
from ..params import MPCConfig, QuadParams
from ..simulate import Plant
from ..sizes import N_INPUTS, N_STATES
from ._feedback import FILL_IN as _FILL_IN
from ._feedback import (
    Feedback,
    learner_function,
    verdict,
)
from ._feedback import as_count as _as_count
from ._feedback import as_number as _as_number
from ._feedback import close as _close
from .model import call_learner, random_state_and_thrusts

__all__ = [
    "FLIGHT_START",
    "FLIGHT_TARGET",
    "check_active_constraint",
    "check_defects",
    "check_hover_control_cost",
    "check_problem_size",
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
    nx, nu = N_STATES, N_INPUTS
    right_w, right_g = _right_problem_size(N)

    hints = []
    if w != right_w:
        if w == nu * N:
            hints.append(
                "n_w: that counts only the thrusts, as in single shooting. In multiple shooting "
                "the states are decision variables too."
            )
        elif w in (nu * N + nx * N, nu * (N + 1) + nx * (N + 1)):
            hints.append(
                "n_w: count the nodes. The thrusts act on the N intervals, and the states sit at "
                "their ends, s_0 to s_N."
            )
        elif w == nx * (N + 1):
            hints.append("n_w: the thrusts a_k are decision variables too.")
        else:
            hints.append("n_w: W stacks every a_k and every s_k; count each block's length.")
    if g != right_g:
        if g == nx * N:
            hints.append("n_g: do not forget the row block that pins s_0 to the measured state.")
        elif g > right_g:
            hints.append(
                "n_g: bounds on W (thrust and state bounds) go to the solver as lbw/ubw, not as "
                "rows of g. Without obstacles g holds equalities only."
            )
        else:
            hints.append(
                "n_g: each of the N steps contributes one 12-row defect s_{k+1} - F(s_k, a_k), "
                "and the initial condition adds one more block."
            )
    return verdict(not hints, " ".join(hints))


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
    name = STATE_NAMES[index]
    if name in ("vx", "vy", "vz"):
        hint = (
            f"A velocity bound is a good guess, but {name} stays inside its bounds. In which "
            "direction does the vehicle mostly travel?"
        )
    else:
        hint = (
            f"The plan keeps {name} well inside its bounds. Compare each column of sol.X[1:] "
            "with config.state_lower and config.state_upper: which one touches?"
        )
    return verdict(False, hint)


def check_hover_control_cost(
    answer, params: QuadParams | None = None, config: MPCConfig | None = None
) -> Feedback:
    """Check the seed's control cost sum_k a_k' R a_k of a plan that hovers for the horizon.

    Parameters
    ----------
    answer : float or None
        The control part of J (``"absolute"`` mode) when every a_k is the hover thrust. The check
        accepts a relative error of 0.5 %.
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
    rtol = 5e-3
    if _close(value, right, rtol):
        return verdict(True, "")
    traps = [
        (right / config.N, "That is one stage's share; J sums over k = 0..N-1."),
        (right * (config.N + 1) / config.N, "The thrusts run over k = 0..N-1: there is no a_N."),
        (right / N_INPUTS, "R weighs each of the four rotors."),
        (
            config.N * r_sum / N_INPUTS * (N_INPUTS * a_h) ** 2,
            "R weighs each rotor's thrust, not the total thrust.",
        ),
        (right / a_h, "The cost is quadratic in the thrust."),
    ]
    if abs(value) < 1e-9:
        return verdict(
            False,
            "Zero is the hover-deviation mode's cost; the question is about the seed's a' R a.",
        )
    for trap, hint in traps:
        if _close(value, trap, rtol):
            return verdict(False, hint)
    return verdict(
        False,
        "Write a' R a for one stage with every rotor at hover thrust m g / 4, then sum the "
        "stages (MPCConfig holds N and R).",
    )


# ---------------------------------------------------------------------------------------------
# Build it: the multiple-shooting defect
# ---------------------------------------------------------------------------------------------

_OTHER_STEPS = (0.07, 0.13)
"""Steps [s] other than config.dt, on which the defect must follow its dt argument too."""


def _defect_traps(s, a, s_next, dt, params: QuadParams, config: MPCConfig):
    """(hint, the defect with that slip) for each plausible slip, on one node."""
    f = make_dynamics(params, config.euler_rates)
    F = make_rk4(f, dt)
    other = "small_angle" if config.euler_rates == "full" else "full"

    def flat(v) -> np.ndarray:
        return np.asarray(v).ravel()

    prediction = flat(F(s, a))
    return (
        ("the sign is flipped: the course writes the next node first, as in g.",
         prediction - s_next),
        ("that is an explicit Euler step; the prediction model is one RK4 step.",
         s_next - (s + dt * flat(f(s, a)))),
        ("the step length: the RK4 step spans the whole interval dt, not dt/2.",
         s_next - flat(make_rk4(f, dt / 2)(s, a))),
        ("the step length: one RK4 step spans the interval dt, not 2 dt.",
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
        on every node; otherwise a hint.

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
    for dt in (config.dt,) * trials + _OTHER_STEPS:
        s, a = random_state_and_thrusts(rng)
        s_next = s + rng.normal(0, 0.1, N_STATES)
        got = call_learner(fn, (s, a, s_next, dt), symbolic=(0, 1, 2))
        if isinstance(got, Feedback):
            return got
        if got.shape != (N_STATES,) or not np.all(np.isfinite(got)):
            return verdict(False, "return the 12 rows of one defect, finite, one per state.")
        hint = _defect_hint(got, s, a, s_next, dt, params, config)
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
    return ("the defect is the gap between the next node and one RK4 step of the model from "
            "this node over dt.")


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    return bool(np.allclose(a, b, rtol=1e-7, atol=1e-9))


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
