"""Self-checks for notebook 08, robustness: mismatch, wind, infeasibility and soft constraints.

Each check returns a :class:`~quadlab.exercises._feedback.Feedback`: "Right." or a hint. Neither
ever contains the right answer. ``None`` (the notebooks' placeholder) gets a reminder to fill in
the answer; an answer of the wrong kind (a string where a number belongs, NaN) raises
``ValueError``.
"""

from __future__ import annotations

import math

import numpy as np

from .._validate import instance
from ..dynamics import PHI, THETA, VX, VZ, X, Z, hover_state, hover_thrust
from ..obstacles import Cylinder
from ..params import MPCConfig, QuadParams
from ._feedback import FILL_IN as _FILL_IN
from ._feedback import (
    Feedback,
    as_labels,
    verdict,
)
from ._feedback import as_number as _as_number
from ._feedback import is_right as _is_right

__all__ = [
    "BARRIER_CYLINDER",
    "BOUND_STATES",
    "MISMATCH_MASS",
    "PENALTY_PILLAR",
    "PENALTY_START",
    "PENALTY_TARGET",
    "WIND_FORCE",
    "check_cylinder_barrier",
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
_PENALTY_MULTIPLIER = 575.587
# Multipliers of that hard plan that are not the threshold: the largest of all rows of g (a
# dynamics row), and the largest of the bounds on W (lam_x).
_PENALTY_ALL_ROWS = 2948.65
_PENALTY_BOUNDS = 459.966
_PENALTIES_FLOWN = (100.0, 300.0, 1000.0, 3000.0)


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
    if _is_right(value, right):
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
        if _is_right(value, trap):
            return verdict(False, hint)
    return verdict(
        False,
        "At rest the four rotors together carry a weight: whose, the model's or the plant's? "
        "Then share it among the rotors.",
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
    if _is_right(value, right):
        return verdict(True, "")
    if _is_right(value, math.degrees(right)):
        return verdict(False, "Angles in quadlab are in radians.")
    if _is_right(value, ratio):
        return verdict(
            False,
            "Close: that is the small-angle value. Write both force balances and divide them.",
        )
    if _is_right(value, math.asin(ratio)):
        return verdict(False, "The thrust is not m g when tilted. Divide the two balances.")
    if _is_right(value, math.atan(1 / ratio)):
        return verdict(False, "That is the angle from the horizontal; measure it from vertical.")
    return verdict(
        False,
        "Write the two balances of the tilted thrust, the horizontal one against the wind and "
        "the vertical one against the weight, and combine them to lose the thrust.",
    )


def _labels(answer) -> set[str]:
    return as_labels(answer, BOUND_STATES, "states")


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
    ``MPCConfig``. The threshold is the largest multiplier of the hard plan's obstacle rows; an
    answer within the one tolerance (:data:`~quadlab.exercises._feedback.RTOL`, 0.5 %) passes.
    A hint names what the answer is instead (the default, another multiplier, a penalty flown
    in the notebook), never on which side of the threshold it lies.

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
    if _is_right(value, _PENALTY_MULTIPLIER):
        return verdict(True, "")
    if value <= 0:
        return verdict(False, "A penalty must be positive: it is the price of one unit of slack, "
                       "and a multiplier's size is what to compare it with.")
    if _is_right(value, MPCConfig().soft_penalty):
        return verdict(False, "That is the default soft_penalty. The question asks for this "
                       "plan's own threshold.")
    if _is_right(value, _PENALTY_ALL_ROWS):
        return verdict(False, "That multiplier belongs to a row of g that is not an obstacle row "
                       "(a dynamics row): the slack prices only the obstacle rows, "
                       "nlp.glayout.obstacles.")
    if _is_right(value, _PENALTY_BOUNDS):
        return verdict(False, "That is a multiplier of a bound on W (lam_x); the slack relaxes "
                       "the obstacle rows of g, whose multipliers are in lam_g.")
    if any(_is_right(value, rho) for rho in _PENALTIES_FLOWN):
        return verdict(False, "That is one of the penalties flown above, a round number. The "
                       "threshold is read off the hard plan: its multipliers of the obstacle "
                       "rows.")
    return verdict(False, "That is not this plan's threshold. Take the hard plan's multipliers "
                   "of the obstacle rows of g (reference.lam_g[pillar_hard.nlp.glayout.obstacles])"
                   ": the threshold is the largest of them in size.")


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


# ---------------------------------------------------------------------------------------------
# Build it: the barrier condition of one cylinder (the fallback's safety filter)
# ---------------------------------------------------------------------------------------------

BARRIER_CYLINDER = Cylinder(2.0, 1.0, 0.3, 0.0, 2.0)
"""The pillar of the barrier exercise."""
_BARRIER_FORM = "one number: psi for that p, v and acc"


def _barrier_pieces():
    from .. import fallbacks

    return fallbacks, (fallbacks.barrier_rows, fallbacks.clearance_derivatives,
                       fallbacks.Barrier)


def _barrier_cases(rng, trials: int):
    """Positions 0.05..0.8 m from the pillar's side at heights along it, velocities and
    accelerations, a rate lam and a margin."""
    cyl = BARRIER_CYLINDER
    for _ in range(trials):
        angle, gap = rng.uniform(0, 2 * np.pi), rng.uniform(0.05, 0.8)
        p = np.array([cyl.cx + (cyl.r + gap) * np.cos(angle),
                      cyl.cy + (cyl.r + gap) * np.sin(angle), rng.uniform(0.3, 1.7)])
        yield p, rng.normal(0, 1.0, 3), rng.normal(0, 3.0, 3), rng.uniform(1.0, 4.0), \
            rng.uniform(0.0, 0.1)


def _barrier_terms(p, v, acc, rate, margin) -> dict[str, float]:
    """The condition's terms for the side of BARRIER_CYLINDER, from the package's rows."""
    fallbacks, _ = _barrier_pieces()
    barrier = fallbacks.Barrier(rate=rate, margin=margin)
    h, grad, hess = fallbacks.clearance_derivatives(p, BARRIER_CYLINDER)
    return {"h": h - margin, "h1": float(grad @ v), "h2": float(grad @ acc + v @ hess @ v),
            "curve": float(v @ hess @ v), "k1": barrier.gains[0], "k0": barrier.gains[1],
            "margin": margin}


def check_cylinder_barrier(fn, trials: int = 8, seed: int = 0) -> Feedback:
    """Build it: ``fn(p, v, acc, cylinder, rate, margin) -> psi``, the exponential control
    barrier function's condition ``psi = h'' + 2 rate h' + rate^2 (h - margin)`` on the
    clearance h of a cylinder's side, for a vehicle at p (3,) [m] with velocity v (3,) [m/s]
    and acceleration acc (3,) [m/s^2]; the filter keeps psi >= 0. Checked on random states
    beside :data:`BARRIER_CYLINDER` against :func:`quadlab.fallbacks.barrier_rows`, which
    (with the clearance's derivatives) is unavailable to ``fn``."""
    from ._feedback import learner_function, raised, returned, without

    if not learner_function("check_cylinder_barrier", fn,
                            "fn(p, v, acc, cylinder, rate, margin) -> psi"):
        return _FILL_IN
    fallbacks, pieces = _barrier_pieces()
    rng = np.random.default_rng(seed)
    for p, v, acc, rate, margin in _barrier_cases(rng, trials):
        G, b = fallbacks.barrier_rows(p, v, (BARRIER_CYLINDER,),
                                      fallbacks.Barrier(rate=rate, margin=margin), False)
        want = float(G[0] @ acc - b[0])
        terms = _barrier_terms(p, v, acc, rate, margin)
        try:
            with without(fn, *pieces):
                out = fn(p.copy(), v.copy(), acc.copy(), BARRIER_CYLINDER, rate, margin)
        except Exception as exc:  # the learner's code: any error becomes a hint
            return raised(exc)
        if out is None:
            return _FILL_IN
        try:
            got = float(np.asarray(out, dtype=float).reshape(()))
        except (TypeError, ValueError):
            return returned(out, _BARRIER_FORM)
        if abs(got - want) > 1e-6 * (1 + abs(want)):
            return verdict(False, _barrier_hint(got, terms))
    return verdict(True, "")


def _barrier_hint(got: float, t: dict[str, float]) -> str:
    """What differs, read from the terms (never the right number)."""
    def near(x: float) -> bool:
        return abs(got - x) <= 1e-6 * (1 + abs(x))

    psi = t["h2"] + t["k1"] * t["h1"] + t["k0"] * t["h"]
    if near(psi - t["curve"]):
        return ("h'' is missing a term: the side is curved, so moving along it changes the "
                "clearance's rate too (v' hess(h) v), not only the acceleration along grad h.")
    if near(t["h2"] + t["k1"] / 2 * t["h1"] + t["k0"] * t["h"]):
        return "the h' term: for a double root at -rate, the polynomial is (s + rate)^2."
    if near(psi + t["k0"] * t["margin"]):
        return "the margin: the barrier keeps h - margin >= 0, not h itself."
    if near(-psi):
        return "the sign: psi is positive where the motion is safe."
    return ("the clearance of the side is the horizontal distance to the axis less the radius; "
            "differentiate it twice along the motion p + v t + acc t^2 / 2.")
