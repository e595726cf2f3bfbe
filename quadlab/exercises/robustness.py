"""Self-checks for notebook 08, robustness: mismatch, wind, infeasibility and soft constraints.

Each check returns a :class:`~quadlab.exercises._feedback.Feedback`: "Right." or a hint. Neither
ever contains the right answer. ``None`` (the notebooks' placeholder) gets a reminder to fill in
the answer; an answer of the wrong kind (a string where a number belongs, NaN) raises
``ValueError``.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np

from .._validate import instance
from ..dynamics import PHI, THETA, VX, VZ, X, Z, hover_state, hover_thrust
from ..obstacles import Cylinder
from ..params import MPCConfig, QuadParams
from ._feedback import FILL_IN as _FILL_IN
from ._feedback import (
    Feedback,
    verdict,
)
from ._feedback import as_number as _as_number
from ._feedback import close as _close

__all__ = [
    "BOUND_STATES",
    "MISMATCH_MASS",
    "PENALTY_PILLAR",
    "PENALTY_START",
    "PENALTY_TARGET",
    "WIND_FORCE",
    "check_exact_penalty",
    "check_infeasible_states",
    "check_mismatch_thrust",
    "check_wind_tilt",
]

MISMATCH_MASS = 1.2
"""The plant's mass over the model's in the mismatch exercise."""

WIND_FORCE = 1.0
"""The constant horizontal wind force of the tilt exercise [N]."""


def _hover_with(index: int, value: float) -> np.ndarray:
    s = hover_state(0.0, 0.0, 2.0)
    s[index] = value
    return s


BOUND_STATES = {
    "A": _hover_with(VZ, 1.95),
    "B": _hover_with(VZ, 2.05),
    "C": _hover_with(PHI, 0.7),
    "D": _hover_with(THETA, 0.8),
    "E": _hover_with(Z, 0.02),
    "F": _hover_with(X, 15.01),
    "G": _hover_with(VX, -2.1),
}
"""Measured states (12,) for the bound-on-s_0 exercise: hover at (0, 0, 2) with one entry moved."""

PENALTY_PILLAR = Cylinder(3.0, 3.0, 0.3, 0.0, 2.0)
PENALTY_START = hover_state(1.5, 2.9, 1.0)
PENALTY_TARGET = hover_state(6.0, 3.5, 1.0)
"""The exact-penalty exercise: a plan from PENALTY_START to PENALTY_TARGET past PENALTY_PILLAR."""

# The largest obstacle multiplier of that plan with the default hard NMPC. The tests re-derive it
# by solving, so a change of defaults cannot leave it stale.
_PENALTY_MULTIPLIER = 575.6
_PENALTY_RTOL = 0.1


def check_mismatch_thrust(answer, params: QuadParams | None = None) -> Feedback:
    """Check the thrust per rotor [N] that holds a plant ``MISMATCH_MASS`` times heavier at rest.

    Parameters
    ----------
    answer : float or None
        Per-rotor thrust [N]; a relative error of 0.5 % passes.
    params : QuadParams, optional
        The model's parameters; default ``QuadParams()``.

    Returns
    -------
    Feedback
    """
    if answer is None:
        return _FILL_IN
    value = _as_number(answer, "The thrust")
    params = QuadParams() if params is None else instance("params", params, QuadParams)
    nominal = hover_thrust(params)
    right = MISMATCH_MASS * nominal
    rtol = 5e-3
    if _close(value, right, rtol):
        return verdict(True, "")
    traps = [
        (nominal, "That holds the model's mass. The plant is heavier than the model thinks."),
        (4 * right, "That is the total thrust; the question asks for one rotor's share."),
        (nominal / MISMATCH_MASS, "The plant is heavier, not lighter: scale up."),
        (right / params.g, "Thrust is a force: mass times the acceleration it cancels."),
        (
            (MISMATCH_MASS - 1) * nominal,
            "That is only the extra; each rotor still carries its nominal share too.",
        ),
    ]
    for trap, hint in traps:
        if _close(value, trap, rtol):
            return verdict(False, hint)
    return verdict(
        False,
        "At rest the four rotors together carry the plant's weight m_plant g, with m_plant the "
        "model's m scaled by MISMATCH_MASS.",
    )


def check_wind_tilt(answer, params: QuadParams | None = None) -> Feedback:
    """Check the tilt [rad] at which the vehicle hovers in place against ``WIND_FORCE``.

    A constant horizontal force F pushes the vehicle; to stay put it tilts its thrust so that the
    horizontal part cancels F and the vertical part its weight.

    Parameters
    ----------
    answer : float or None
        The tilt angle [rad] (its size; either sign passes). A relative error of 0.5 % passes.
    params : QuadParams, optional
        Default ``QuadParams()``.

    Returns
    -------
    Feedback
    """
    if answer is None:
        return _FILL_IN
    value = abs(_as_number(answer, "The tilt"))
    params = QuadParams() if params is None else instance("params", params, QuadParams)
    ratio = WIND_FORCE / (params.m * params.g)
    right = math.atan(ratio)
    rtol = 5e-3
    if _close(value, right, rtol):
        return verdict(True, "")
    if _close(value, math.degrees(right), rtol):
        return verdict(False, "Angles in quadlab are in radians.")
    if _close(value, ratio, rtol):
        return verdict(
            False,
            "Close: that is the small-angle value. Write both force balances and divide them.",
        )
    if _close(value, math.asin(ratio), rtol):
        return verdict(False, "The thrust is not m g when tilted. Divide the two balances.")
    if _close(value, math.atan(1 / ratio), rtol):
        return verdict(False, "That is the angle from the horizontal; measure it from vertical.")
    return verdict(
        False,
        "Horizontal balance: T sin(tilt) = F. Vertical balance: T cos(tilt) = m g.",
    )


def _labels(answer) -> set[str]:
    if isinstance(answer, str):
        items = [c for c in answer.upper() if not c.isspace() and c not in ",;"]
    elif isinstance(answer, Iterable):
        items = []
        for item in answer:
            if not isinstance(item, str):
                raise ValueError(f"The answer must hold labels such as 'A', got {item!r}")
            items.append(item.strip().upper())
    else:
        raise ValueError(f"The answer must be labels such as {{'A', 'C'}}, got {answer!r}")
    unknown = sorted(set(items) - set(BOUND_STATES))
    if unknown:
        raise ValueError(
            f"Unknown labels {unknown}; the states are labelled {', '.join(BOUND_STATES)}"
        )
    return set(items)


def _outside_bounds(config: MPCConfig) -> set[str]:
    lo, hi = np.array(config.state_lower), np.array(config.state_upper)
    return {k for k, s in BOUND_STATES.items() if np.any((s < lo) | (s > hi))}


def check_infeasible_states(answer) -> Feedback:
    """Check which of ``BOUND_STATES`` make the seed's NLP (``bound_s0=True``) infeasible.

    With s_0 bounded, every state outside the bounds is infeasible. A state inside them can be
    infeasible too, when it is about to cross a bound faster than the vehicle can brake; none
    of ``BOUND_STATES`` is, so the answer is the states outside the bounds (the tests solve
    from each to confirm).

    Parameters
    ----------
    answer : str, iterable of str, or None
        The labels, e.g. ``{"A", "C"}`` or ``"AC"``; an empty set if none.

    Returns
    -------
    Feedback
    """
    if answer is None:
        return _FILL_IN
    chosen = _labels(answer)
    right = _outside_bounds(MPCConfig())
    if chosen == right:
        return verdict(True, "")
    hints = []
    if chosen - right:
        # Not "an s_0 inside the box is always feasible": a state about to cross a bound
        # faster than the vehicle can brake (climbing at 1.9 m/s at 5.9 m, under a 6 m
        # ceiling) leaves no feasible s_1. No state of BOUND_STATES inside the box is one.
        hints.append(
            "Some you chose sit inside every bound, if close to one. From each of these, a "
            "plan can keep s_1..s_N inside the bounds too, so the NLP has a solution. (Inside "
            "the box, only a state about to cross a bound faster than the vehicle can brake "
            "leaves no solution; none of these is.)"
        )
    if right - chosen:
        hints.append(
            "You missed some: with s_0 bounded, a measured state outside any bound leaves no "
            "solution at all. Compare every entry, positions and angles too, with "
            "MPCConfig().state_lower and state_upper."
        )
    return verdict(False, " ".join(hints))


def check_exact_penalty(answer) -> Feedback:
    """Check the smallest soft-constraint penalty that keeps the soft plan equal to the hard one.

    The flight is ``PENALTY_START`` to ``PENALTY_TARGET`` past ``PENALTY_PILLAR`` with the default
    ``MPCConfig``. Answers within 10 % of the threshold pass.

    Parameters
    ----------
    answer : float or None
        The penalty ``soft_penalty`` at the threshold.

    Returns
    -------
    Feedback
    """
    if answer is None:
        return _FILL_IN
    value = _as_number(answer, "The penalty")
    right = _PENALTY_MULTIPLIER
    if _close(value, right, _PENALTY_RTOL):
        return verdict(True, "")
    if value <= 0:
        return verdict(False, "A penalty must be positive: it is the price of one unit of slack.")
    if _close(value, MPCConfig().soft_penalty, 1e-9):
        return verdict(
            False,
            "That is the default soft_penalty. The question asks where the soft plan starts to "
            "differ from the hard plan.",
        )
    if value > right:
        return verdict(
            False,
            "Too high: that is safe, but smaller penalties work too. Look at the hard plan's "
            "multipliers of the obstacle rows.",
        )
    return verdict(
        False,
        "Too low: the soft plan would buy slack. The threshold is the largest multiplier of the "
        "obstacle rows of g in the hard plan (sol.lam_g at nmpc.nlp.glayout.obstacles).",
    )


def _right_mismatch_thrust(params: QuadParams | None = None) -> tuple[float]:
    return (MISMATCH_MASS * hover_thrust(QuadParams() if params is None else params),)


def _right_wind_tilt(params: QuadParams | None = None) -> tuple[float]:
    p = QuadParams() if params is None else params
    return (math.atan(WIND_FORCE / (p.m * p.g)),)


_ANSWERS = {
    "check_exact_penalty": lambda: (_PENALTY_MULTIPLIER,),
    "check_mismatch_thrust": _right_mismatch_thrust,
    "check_wind_tilt": _right_wind_tilt,
}
"""Check name -> the right numbers, a function of the check's arguments other than the answer."""
