"""Self-checks for notebook 02, the multiple-shooting NMPC.

Each check returns a :class:`~quadlab.exercises._feedback.Feedback`: "Right." or a hint. Neither
ever contains the right answer. In a notebook the returned verdict displays itself.

As in notebook 01's checks, ``None`` (the notebooks' placeholder) gets a reminder to fill in the
answer, and an answer of the wrong kind (a bool, NaN, a list where a number belongs) raises
``ValueError``: that is a typing slip, not a wrong answer.
"""

from __future__ import annotations

from .._validate import instance, integer
from ..dynamics import INPUT_NAMES, STATE_NAMES, hover_thrust
from ..params import MPCConfig, QuadParams
from ..sizes import N_INPUTS, N_STATES
from ._feedback import FILL_IN as _FILL_IN
from ._feedback import (
    Feedback,
    verdict,
)
from ._feedback import as_count as _as_count
from ._feedback import as_number as _as_number
from ._feedback import close as _close

__all__ = [
    "FLIGHT_START",
    "FLIGHT_TARGET",
    "check_active_constraint",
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
    """Check the size of the multiple-shooting NLP without obstacles.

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
    right_w, right_g = nu * N + nx * (N + 1), nx + nx * N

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
    right = config.N * r_sum * a_h**2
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
