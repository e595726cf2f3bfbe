"""Self-checks for notebooks 03 (cylinder obstacles) and 04 (box obstacles).

Each check returns a :class:`~quadlab.exercises._feedback.Feedback`: "Right." or a hint. Neither
ever contains the right answer. In a notebook the returned verdict displays itself.

``None``, the notebooks' placeholder, gets a reminder to fill in the answer. An answer of the
wrong kind (a string, a bool, a vector, NaN) raises ``ValueError``: that is a typing slip, not a
wrong answer.
"""

from __future__ import annotations

import math
from typing import Literal

from .._validate import choice, instance, positive, real
from ..obstacles import Cylinder
from ..params import MPCConfig
from ._feedback import FILL_IN as _FILL_IN
from ._feedback import (
    Feedback,
    verdict,
)
from ._feedback import as_number as _as_number

__all__ = [
    "EXERCISE_CYLINDER",
    "EXERCISE_FLOATING",
    "SwitchEdge",
    "check_beta_for_margin",
    "check_rim_radius",
    "check_sdf_corner_excess",
    "check_seed_box_margin",
    "check_switch_height",
    "check_switch_width",
]

EXERCISE_CYLINDER = Cylinder(0.0, 0.0, 0.3, 0.0, 1.5)
"""The standing cylinder of notebook 03's exercises."""

EXERCISE_FLOATING = Cylinder(4.0, 4.0, 0.35, 0.5, 2.2)
"""The floating cylinder of notebook 03's exercises (the seed's scenario 3)."""


SwitchEdge = Literal["top", "bottom"]
"""The two height switches of a cylinder constraint (a standing cylinder has the top one only)."""


def _config(config: MPCConfig | None) -> MPCConfig:
    return MPCConfig() if config is None else instance("config", config, MPCConfig)


def _grade(value: float, right: float, tol: float, traps, fallback: str) -> Feedback:
    """Right within ``tol``; else the hint of the first trap within ``tol``; else ``fallback``."""
    if abs(value - right) <= tol:
        return verdict(True, "")
    for trap, hint in traps:
        if abs(value - trap) <= tol:
            return verdict(False, hint)
    return verdict(False, fallback)


def _sigmoid(u: float) -> float:
    return 0.5 * (1 + math.tanh(0.5 * u))


# ---------------------------------------------------------------------------------------------
# Notebook 03: the cylinder
# ---------------------------------------------------------------------------------------------


def check_switch_height(
    answer: float | None,
    cylinder: Cylinder = EXERCISE_CYLINDER,
    config: MPCConfig | None = None,
    edge: SwitchEdge = "top",
) -> Feedback:
    """Check the height at which the cylinder constraint's switch is half on.

    Parameters
    ----------
    answer : float or None
        The height z [m] where S(z) = 1/2. Accepted within 5 mm.
    cylinder : Cylinder
        Default ``EXERCISE_CYLINDER``.
    config : MPCConfig, optional
        The buffers; default ``MPCConfig()``.
    edge : {"top", "bottom"}
        Which switch: the top one (every cylinder) or the bottom one (floating cylinders only).

    Returns
    -------
    Feedback

    Raises
    ------
    ValueError
        If ``answer`` is not a finite number (or None), or ``edge="bottom"`` for a standing
        cylinder.
    """
    instance("cylinder", cylinder, Cylinder)
    choice("edge", edge, SwitchEdge)
    if edge == "bottom" and not cylinder.floating:
        raise ValueError("a standing cylinder has no bottom switch; use edge='top'")
    if answer is None:
        return _FILL_IN
    value = _as_number(answer, "The switch height")
    cfg = _config(config)
    bz, bxy = cfg.buffer_z, cfg.buffer_xy
    tol = 5e-3
    if edge == "top":
        right, face, other = cylinder.z_max + bz, cylinder.z_max, cylinder.z_min - bz
        traps = [
            (face, "That is the cylinder's own top; the switch sits on the grown obstacle."),
            (face - bz, "The buffer grows the obstacle: it moves the switch away from it."),
            (face + bxy, "The vertical switch uses the vertical buffer, buffer_z."),
            (other, "That is the bottom switch; the question asks for the top one."),
        ]
    else:
        right, face, other = cylinder.z_min - bz, cylinder.z_min, cylinder.z_max + bz
        traps = [
            (face, "That is the cylinder's own bottom; the switch sits on the grown obstacle."),
            (face + bz, "The buffer grows the obstacle: the bottom switch moves down."),
            (face - bxy, "The vertical switch uses the vertical buffer, buffer_z."),
            (other, "That is the top switch; the question asks for the bottom one."),
        ]
    if value > 50 * max(abs(right), 1.0):
        return verdict(False, "Give the height in metres.")
    fallback = "S is a logistic function of k times a height difference: where is it one half?"
    return _grade(value, right, tol, traps, fallback)


def check_switch_width(answer: float | None, steepness: float = 100.0) -> Feedback:
    """Check the height band over which the top switch S(z) falls from 0.9 to 0.1.

    Parameters
    ----------
    answer : float or None
        The width of the band [m]. Accepted within 3 %.
    steepness : float
        The switch's k [1/m], > 0. Default 100, the seed's.

    Returns
    -------
    Feedback
    """
    k = positive("steepness", steepness)
    if answer is None:
        return _FILL_IN
    value = _as_number(answer, "The band's width")
    right = 2 * math.log(9) / k
    if value <= 0:
        return verdict(False, "A width is positive: subtract the lower height from the higher.")
    if value > 30 * right:
        return verdict(False, "Give the width in metres, and check how S depends on k.")
    traps = [
        (right / 2, "That is half the band: from S = 0.9 down to S = 1/2 only."),
        (1 / k, "1/k is the switch's length scale, not its 90-10 width; solve S(z) = 0.9."),
        (4 / k, "4/k is where the tangent at the middle reaches 0 and 1; solve S(z) = 0.9."),
        (2 * math.log10(9) / k, "Use the natural logarithm: S is built from exp."),
    ]
    fallback = "Write S(z) = 1 / (1 + exp(k (z - z_top))), solve S = 0.9 and S = 0.1 for z."
    return _grade(value, right, 0.03 * right, traps, fallback)


def check_rim_radius(
    answer: float | None,
    cylinder: Cylinder = EXERCISE_CYLINDER,
    config: MPCConfig | None = None,
) -> Feedback:
    """Check how close to the axis the constraint lets the vehicle come at the top switch height.

    Parameters
    ----------
    answer : float or None
        The smallest horizontal distance from the axis [m] with h >= 0 at z = z_max +
        buffer_z. Accepted within 3 mm.
    cylinder : Cylinder
        Default ``EXERCISE_CYLINDER``.
    config : MPCConfig, optional
        Default ``MPCConfig()``.

    Returns
    -------
    Feedback
    """
    instance("cylinder", cylinder, Cylinder)
    if answer is None:
        return _FILL_IN
    value = _as_number(answer, "The radius")
    cfg = _config(config)
    grown_r = cylinder.r + cfg.buffer_xy
    s = _sigmoid(0.0)  # the top switch, at its own height
    if cylinder.floating:
        height = cylinder.z_max - cylinder.z_min + 2 * cfg.buffer_z
        s *= _sigmoid(cfg.cyl_steepness * height)  # the bottom switch, far below: about 1
    right = grown_r * math.sqrt(s)
    traps = [
        (grown_r, "At this height the switch is not fully on: S < 1 shrinks the circle."),
        (cylinder.r, "That is the cylinder's own radius; at this height S shrinks the circle."),
        (grown_r * s, "h compares squared distances: S scales the squared radius."),
        (cylinder.r * math.sqrt(s), "Include the horizontal buffer in the radius."),
    ]
    fallback = "Set h = 0 at that height, with S evaluated there, and solve for the distance."
    return _grade(value, right, 3e-3, traps, fallback)


# ---------------------------------------------------------------------------------------------
# Notebook 04: the box
# ---------------------------------------------------------------------------------------------


def check_seed_box_margin(answer: float | None, config: MPCConfig | None = None) -> Feedback:
    """Check the real keep-out margin of the seed's box constraint on a face of a large box.

    Parameters
    ----------
    answer : float or None
        The distance [m] from the buffered face, outwards along its normal at the middle of the
        face, to where h = 1 - M prod(sigmoids) crosses zero. Accepted within 2 cm.
    config : MPCConfig, optional
        ``box_M``, ``box_beta`` and the buffers; default ``MPCConfig()``.

    Returns
    -------
    Feedback
    """
    if answer is None:
        return _FILL_IN
    value = _as_number(answer, "The margin")
    cfg = _config(config)
    M, beta = cfg.box_M, cfg.box_beta
    right = math.log(M - 1) / beta
    traps = [
        (0.0, "The zero level set of 1 - M prod is not where one sigmoid is one half."),
        (1 / beta, "1/beta is the sigmoids' length scale; M matters too."),
        (
            right + cfg.buffer_xy,
            "Measure from the buffered face, not from the obstacle's own face.",
        ),
        (math.log10(M) / beta, "Use the natural logarithm: the sigmoids are built from exp."),
        (-right, "The keep-out region reaches outside the buffered face, not inside."),
    ]
    fallback = (
        "Far from the other faces, five sigmoids are 1. Solve M sigmoid(-beta e) = 1 for the "
        "distance e outside the face."
    )
    return _grade(value, right, 0.02, traps, fallback)


def check_beta_for_margin(
    answer: float | None, margin: float = 0.05, M: float = 2000.0
) -> Feedback:
    """Check the sigmoid steepness beta that gives the seed box a given keep-out margin.

    Parameters
    ----------
    answer : float or None
        beta [1/m]. Accepted within 5 %.
    margin : float
        The wanted margin beyond the buffered face [m], > 0. Default 5 cm.
    M : float
        The box's scale, > 1. Default 2000, the seed's.

    Returns
    -------
    Feedback
    """
    margin = positive("margin", margin)
    if not real("M", M) > 1:
        raise ValueError(f"M must be > 1, got {M!r}")
    M = float(M)
    if answer is None:
        return _FILL_IN
    value = _as_number(answer, "beta")
    right = math.log(M - 1) / margin
    if abs(value - right) <= 0.05 * right:
        return verdict(True, "")
    traps = [
        (1 / margin, "Without M in it, the margin would be one length scale; M matters too."),
        (math.log10(M) / margin, "Use the natural logarithm: the sigmoids are built from exp."),
        (margin / math.log(M - 1), "Upside down: a steeper sigmoid gives a smaller margin."),
        (math.log(M - 1) * margin, "Check the units: beta is in 1/m."),
    ]
    for trap, hint in traps:
        if abs(value - trap) <= 0.05 * abs(trap):
            return verdict(False, hint)
    return verdict(False, "Invert your margin formula: the margin is a length over beta.")


def check_sdf_corner_excess(answer: float | None, config: MPCConfig | None = None) -> Feedback:
    """Check by how much the log-sum-exp box exceeds the exact maximum at a corner.

    Parameters
    ----------
    answer : float or None
        h minus the exact max of the face distances [m], at a corner of the buffered box where
        three faces meet. Accepted within 3 % (relative): tight enough to tell ln(3)/kappa from
        1/kappa, which differ by 10 %.
    config : MPCConfig, optional
        ``sdf_sharpness``; default ``MPCConfig()``.

    Returns
    -------
    Feedback
    """
    if answer is None:
        return _FILL_IN
    value = _as_number(answer, "The excess")
    kappa = _config(config).sdf_sharpness
    right = math.log(3) / kappa
    traps = [
        (0.0, "At a corner several terms of the sum are equal; the smooth max is above the max."),
        (
            1 / kappa,
            "1/kappa is the smoothing's length scale, not the excess: evaluate the sum at the "
            "corner, where several of its terms are equal.",
        ),
        (math.log(6) / kappa, "That bound counts all six faces; at a corner how many are zero?"),
        (math.log(2) / kappa, "That is an edge, where two faces meet."),
        (3 / kappa, "Three terms are exp(0) = 1: their sum goes through the logarithm."),
        (math.log10(3) / kappa, "Use the natural logarithm: the sum is of exp terms."),
        (math.log(3), "Divide by the sharpness, and give the excess in metres."),
    ]
    fallback = (
        "At the corner three face distances are 0 and three are large and negative: evaluate "
        "(1/kappa) log sum exp(kappa e_i)."
    )
    return _grade(value, right, 0.03 * right, traps, fallback)
