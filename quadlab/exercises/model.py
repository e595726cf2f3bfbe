"""Self-checks for notebook 01, the quadcopter model.

Each check returns a :class:`~quadlab.exercises._feedback.Feedback`: "Right." or a hint. Neither
ever contains the right answer. In a notebook the returned verdict displays itself.

Two kinds of answer are not graded:

- ``None``, the notebooks' placeholder, gets a reminder to fill in the answer;
- an answer of the wrong kind (a string, a bool, a vector of the wrong length, NaN) raises
  ``ValueError``. That is a typing slip rather than a wrong physical answer, and a clear error
  says more than a hint would.
"""

from __future__ import annotations

from .._validate import instance, vector
from ..dynamics import force_moments, hover_thrust
from ..params import QuadParams
from ..sizes import N_INPUTS
from ._feedback import FILL_IN as _FILL_IN
from ._feedback import (
    Feedback,
    verdict,
)
from ._feedback import as_number as _as_number
from ._feedback import close as _close

__all__ = [
    "FORCE_MOMENT_THRUSTS",
    "check_force_moments",
    "check_hover_thrust",
    "check_rk4_order",
]

FORCE_MOMENT_THRUSTS = (1.0, 2.0, 3.0, 1.5)
"""The rotor thrusts ``(a1, a2, a3, a4)`` [N] of the force-moment exercise in notebook 01."""


def _first_match(value: float, traps: list[tuple[float, str]], rtol: float) -> str | None:
    for trap, hint in traps:
        if _close(value, trap, rtol):
            return hint
    return None


def check_hover_thrust(answer: float | None, params: QuadParams | None = None) -> Feedback:
    """Check the per-rotor thrust that holds the vehicle still.

    Parameters
    ----------
    answer : float or None
        The thrust of one rotor at hover [N]. Three significant digits are enough: the check
        accepts a relative error of 0.5 %.
    params : QuadParams, optional
        The vehicle; defaults to ``QuadParams()``.

    Returns
    -------
    Feedback
        Truthy when right; otherwise a hint.

    Raises
    ------
    ValueError
        If ``answer`` is not a single finite number (or None).
    """
    if answer is None:
        return _FILL_IN
    value = _as_number(answer, "The hover thrust")
    params = QuadParams() if params is None else instance("params", params, QuadParams)
    right = hover_thrust(params)
    rtol = 5e-3
    if _close(value, right, rtol):
        return verdict(True, "")
    hint = _first_match(
        value,
        [
            (
                4 * right,
                "That is the thrust of all four rotors together; the question asks for one.",
            ),
            (2 * right, "Count the rotors that share the weight."),
            (right / params.g, "A thrust is a force in newtons: a mass alone is not a force."),
            (-right, "Rotor thrusts push the vehicle up: they are positive."),
        ],
        rtol,
    )
    if hint is None and _close(value, right, 0.05):
        hint = "Close, but keep at least three significant digits."
    if hint is None:
        hint = (
            "At hover nothing accelerates, so the four equal thrusts together balance the "
            "weight m g (see QuadParams)."
        )
    return verdict(False, hint)


def _moment_hint(name: str, value: float, traps: list[tuple[float, str]]) -> str | None:
    """A hint for one moment, or None when it is right; ``traps[0][0]`` is the right value."""
    rtol = 2e-3
    if _close(value, traps[0][0], rtol):
        return None
    hint = _first_match(value, traps[1:], rtol)
    return hint or f"{name}: go through the force-moment map term by term."


def check_force_moments(
    answer,
    thrusts=FORCE_MOMENT_THRUSTS,
    params: QuadParams | None = None,
) -> Feedback:
    """Check the total thrust and the three body moments for given rotor thrusts.

    Parameters
    ----------
    answer : sequence of 4 float, or None
        ``(f1, roll, pitch, yaw)``: total thrust [N] and roll, pitch and yaw moments [N m].
        Each entry may be off by 0.2 % (relative).
    thrusts : sequence of 4 float
        The rotor thrusts ``(a1, a2, a3, a4)`` [N]. Default: ``FORCE_MOMENT_THRUSTS``, the
        notebook's exercise.
    params : QuadParams, optional
        The vehicle (arm L and c_yaw); defaults to ``QuadParams()``.

    Returns
    -------
    Feedback
        Truthy when all four are right; otherwise a hint for each wrong entry.

    Raises
    ------
    ValueError
        If ``answer`` or ``thrusts`` is not a sequence of 4 finite numbers.
    """
    a = vector("thrusts", thrusts, N_INPUTS)
    if answer is None:
        return _FILL_IN
    f1, roll, pitch, yaw = (
        float(v) for v in vector("The answer (f1, roll, pitch, yaw)", answer, 4)
    )
    params = QuadParams() if params is None else instance("params", params, QuadParams)
    f1_right, roll_right, pitch_right, yaw_right = (float(v) for v in force_moments(a, params))
    hints = []
    if not _close(f1, f1_right, 2e-3):
        hints.append("The total thrust f1 is the sum of the four rotor thrusts.")
    hints += _roll_pitch_hints((roll, pitch), (roll_right, pitch_right), params.arm)
    hints.append(_yaw_hint(yaw, yaw_right, params.c_yaw))
    hints = [h for h in hints if h]
    return verdict(not hints, " ".join(hints))


def _roll_pitch_hints(answer, right, arm: float) -> list[str | None]:
    """Hints for the (roll, pitch) answer against the right (roll, pitch) [N m]."""
    (roll, pitch), (roll_right, pitch_right) = answer, right
    swapped = roll_right != pitch_right and all(
        _close(v, r, 2e-3) for v, r in ((roll, pitch_right), (pitch, roll_right))
    )
    if swapped:
        return ["Roll and pitch look swapped: roll turns about body x, pitch about body y."]
    hints = []
    for name, value, right_value, side in (
        ("Roll", roll, roll_right, "rotors 2 and 3 sit on the +y (left) side."),
        ("Pitch", pitch, pitch_right, "rotors 3 and 4 sit at the rear (-x)."),
    ):
        traps = [
            (right_value, ""),
            (-right_value, f"{name} has the wrong sign: {side}"),
            (right_value / arm, f"{name} is missing its lever arm L (QuadParams.arm)."),
        ]
        hints.append(_moment_hint(name, value, traps))
    return hints


def _yaw_hint(yaw: float, right: float, c_yaw: float) -> str | None:
    """A hint for the yaw moment [N m], or None when it is right."""
    seed_kd = 0.008  # the seed README text's drag-torque coefficient
    traps = [
        (right, ""),
        (
            -right,
            "Yaw has the wrong sign: the course follows the seed README, "
            "c_yaw (a1 - a2 + a3 - a4), not the seed code.",
        ),
        (right / c_yaw, "Yaw is missing its drag-torque coefficient c_yaw."),
        (
            right * seed_kd / c_yaw,
            "Yaw uses the README text's Kd; the course uses QuadParams.c_yaw.",
        ),
    ]
    return _moment_hint("Yaw", yaw, traps)


_ORDER_HINTS: dict[int, str] = {
    1: "That is explicit Euler's order; the classical Runge-Kutta scheme does much better.",
    2: "That is the order of the midpoint and Heun methods; the classical Runge-Kutta scheme "
    "matches more terms of the Taylor series.",
    5: "That is the order of the error made in a single step. Over a fixed time span you take "
    "1/h steps, and the global error loses one power of h.",
}


def check_rk4_order(answer: int | None) -> Feedback:
    """Check the order of accuracy (global error) of the classical Runge-Kutta method.

    Parameters
    ----------
    answer : int or None
        The order p in ``error ~ h**p``. A float is accepted if it is a whole number.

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
    value = _as_number(answer, "The order")
    if value != round(value):
        return verdict(False, "An order is a whole number: round your measured slope.")
    order = round(value)
    if order == 4:
        return verdict(True, "")
    if order <= 0:
        return verdict(False, "An order is positive: the error shrinks as the step shrinks.")
    hint = _ORDER_HINTS.get(
        order,
        "Write one step for s' = lambda s and compare it with the Taylor series of "
        "exp(lambda h): up to which power of h do they agree?",
    )
    return verdict(False, hint)
