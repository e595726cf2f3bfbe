"""Self-checks for notebooks 03 (cylinder obstacles) and 04 (box obstacles).

Each check returns a :class:`~quadlab.exercises._feedback.Feedback`: "Right." or a hint. Neither
ever contains the right answer. In a notebook the returned verdict displays itself.

``None``, the notebooks' placeholder, gets a reminder to fill in the answer. An answer of the
wrong kind (a string, a bool, a vector, NaN) raises ``ValueError``: that is a typing slip, not a
wrong answer.

The build-it check :func:`check_cylinder_constraint` evaluates the learner's cylinder constraint
at random points against :func:`quadlab.obstacles.constraint` and says what differs.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Literal

import numpy as np

from .._validate import choice, instance, positive, real
from ..obstacles import Box, Cylinder, constraint_field
from ..params import MPCConfig
from ._feedback import FILL_IN as _FILL_IN
from ._feedback import (
    Feedback,
    learner_function,
    verdict,
)
from ._feedback import as_number as _as_number
from .model import call_learner

__all__ = [
    "EXERCISE_BOX",
    "EXERCISE_CYLINDER",
    "EXERCISE_FLOATING",
    "SwitchEdge",
    "check_beta_for_margin",
    "check_box_constraint",
    "check_cylinder_constraint",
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

EXERCISE_BOX = Box(1.0, 2.0, -1.0, 1.5, 0.5, 2.5)
"""The box of notebook 04's build-it exercise."""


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
        face, other = cylinder.z_max, cylinder.z_min - bz
        traps = [
            (face, "That is the cylinder's own top; the switch sits on the grown obstacle."),
            (face - bz, "The buffer grows the obstacle: it moves the switch away from it."),
            (face + bxy, "The vertical switch uses the vertical buffer, buffer_z."),
            (other, "That is the bottom switch; the question asks for the top one."),
        ]
    else:
        face, other = cylinder.z_min, cylinder.z_max + bz
        traps = [
            (face, "That is the cylinder's own bottom; the switch sits on the grown obstacle."),
            (face + bz, "The buffer grows the obstacle: the bottom switch moves down."),
            (face - bxy, "The vertical switch uses the vertical buffer, buffer_z."),
            (other, "That is the top switch; the question asks for the bottom one."),
        ]
    (right,) = _right_switch_height(cylinder, cfg, edge)
    if value > 50 * max(abs(right), 1.0):
        return verdict(False, "Give the height in metres.")
    fallback = "S is a logistic function of beta times a height difference: where is it one half?"
    return _grade(value, right, tol, traps, fallback)


def check_switch_width(answer: float | None, steepness: float = 100.0) -> Feedback:
    """Check the height band over which the top switch S(z) falls from 0.9 to 0.1.

    Parameters
    ----------
    answer : float or None
        The width of the band [m]. Accepted within 3 %.
    steepness : float
        The switch's steepness beta [1/m], > 0. Default 100, the seed's.

    Returns
    -------
    Feedback
    """
    k = positive("steepness", steepness)
    if answer is None:
        return _FILL_IN
    value = _as_number(answer, "The band's width")
    (right,) = _right_switch_width(k)
    if value <= 0:
        return verdict(False, "A width is positive: subtract the lower height from the higher.")
    if value > 30 * right:
        return verdict(False, "Give the width in metres, and check how S depends on beta.")
    traps = [
        (right / 2, "That is half the band: from S = 0.9 down to S = 1/2 only."),
        (1 / k, "1/beta is the switch's length scale, not its 90-10 width; solve S(z) = 0.9."),
        (4 / k, "4/beta is where the tangent at the middle reaches 0 and 1; solve S(z) = 0.9."),
        (2 * math.log10(9) / k, "Use the natural logarithm: S is built from exp."),
    ]
    fallback = "Write S(z) = 1 / (1 + exp(beta (z - z_top))), solve S = 0.9 and S = 0.1 for z."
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
    (right,) = _right_rim_radius(cylinder, cfg)
    s = (right / grown_r) ** 2  # the switch S at the top switch height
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
    (right,) = _right_seed_box_margin(cfg)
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
    (right,) = _right_beta_for_margin(margin, M)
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
    (right,) = _right_sdf_corner_excess(config)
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


# ---------------------------------------------------------------------------------------------
# Build it: the cylinder constraint
# ---------------------------------------------------------------------------------------------

_OTHER_CONFIG = MPCConfig(cyl_steepness=40.0, buffer_xy=0.12, buffer_z=0.1)
"""Steepness and buffers unlike the default, so that typed-in numbers show."""


def _cylinder_points(rng: np.random.Generator, cyl: Cylinder, cfg: MPCConfig, n: int):
    """Points (x, y, z) [m] around ``cyl``: half anywhere from its foot to above its top, half
    near its switch heights, where the switch is between 0 and 1."""
    angle = rng.uniform(0, 2 * np.pi, n)
    dist = rng.uniform(0, 2 * (cyl.r + cfg.buffer_xy), n)
    # A standing cylinder's points stay 0.3 m above its foot: below it, whether an extra bottom
    # switch is there or not makes no difference worth grading.
    lowest = cyl.z_min - 0.4 if cyl.floating else cyl.z_min + 0.3
    z = rng.uniform(lowest, cyl.z_max + 0.4, n)
    near = rng.random(n) < 0.5
    edges = [cyl.z_max + cfg.buffer_z] + ([cyl.z_min - cfg.buffer_z] if cyl.floating else [])
    z[near] = rng.choice(edges, near.sum()) + rng.normal(0, 2 / cfg.cyl_steepness, near.sum())
    return cyl.cx + dist * np.cos(angle), cyl.cy + dist * np.sin(angle), z


def _switch(u, k: float):
    return 0.5 * (1 + np.tanh(0.5 * k * u))


def _cylinder_traps(cyl: Cylinder, cfg: MPCConfig, x, y, z):
    """(hint, h with that slip) for each plausible slip, at the points (x, y, z)."""
    k, bxy, bz, r = cfg.cyl_steepness, cfg.buffer_xy, cfg.buffer_z, cyl.r
    d2 = (x - cyl.cx) ** 2 + (y - cyl.cy) ** 2
    top, big_r = cyl.z_max + bz, r + bxy

    def bottom(b: float, sign: float = 1.0):
        return _switch(sign * (z - (cyl.z_min - b)), k) if cyl.floating else 1.0

    s = _switch(top - z, k) * bottom(bz)
    with np.errstate(over="ignore"):
        readme = 1 + np.exp(-k * (top - z))
    return (
        ("the buffers: the constraint keeps out the cylinder grown by buffer_xy sideways and "
         "buffer_z over the top.", d2 - _switch(cyl.z_max - z, k) * bottom(0.0) * r**2),
        ("the horizontal buffer: the radius grows by buffer_xy.", d2 - s * r**2),
        ("the vertical buffer: the switch sits buffer_z beyond the cylinder's end.",
         d2 - _switch(cyl.z_max - z, k) * bottom(0.0) * big_r**2),
        ("buffer_xy grows the radius, buffer_z the height; yours are the other way round.",
         d2 - _switch(cyl.z_max + bxy - z, k) * bottom(bxy) * (r + bz) ** 2),
        ("that is the seed README's switch, 1 + e^(-beta (z_cyl - z)), the reciprocal of the "
         "sigmoid: it grows above the top and forbids flying over. S must fall to 0 there.",
         d2 - readme * bottom(bz) * big_r**2),
        ("the switch's sign: S must be 1 below the top (the constraint on) and 0 above it.",
         d2 - _switch(z - top, k) * bottom(bz) * big_r**2),
        ("the bottom switch's sign: it is 1 above the bottom and 0 below it.",
         d2 - _switch(top - z, k) * bottom(bz, -1.0) * big_r**2),
        ("a floating cylinder (z_min > 0) also needs a switch at its bottom, so that the space "
         "underneath is free.", d2 - _switch(top - z, k) * big_r**2),
        ("squares: h compares the squared distance from the axis with the squared radius.",
         d2 - s * big_r),
        ("the course's h compares squared distances (it is in m^2), not distances.",
         np.sqrt(d2) - s * big_r),
        ("the switch multiplies the radius term only: where it is off, h is the squared "
         "distance from the axis.", s * (d2 - big_r**2)),
    )


def _region_hint(got, want, cyl: Cylinder, cfg: MPCConfig, z) -> str:
    """Where the points that differ lie: under the switch, beyond it, or in it."""
    s = _switch(cyl.z_max + cfg.buffer_z - z, cfg.cyl_steepness)
    if cyl.floating:
        s = s * _switch(z - (cyl.z_min - cfg.buffer_z), cfg.cyl_steepness)
    bad = ~np.isclose(got, want, rtol=1e-6, atol=1e-7)
    if np.any(bad & (s > 0.999)):
        return ("where the switch is on (below the top), h is wrong: check the distance from "
                "the axis and the grown radius.")
    if np.any(bad & (s < 0.001)):
        return ("where the switch is off (above the top, or under a floating cylinder), h is "
                "wrong.")
    return ("near the switch height h is wrong: check the switch's height, its steepness "
            "config.cyl_steepness and its sign.")


def _field_hint(fn: Callable, obstacle, cfg: MPCConfig, points, traps, otherwise) -> str | Feedback:
    """'' when ``fn`` equals the package's constraint of ``obstacle`` at every point; else the
    hint of the first slip in ``traps`` (pairs of a hint and h with that slip) that ``fn``
    matches, or ``otherwise(got, want)``; or the verdict on a function that fails."""
    x, y, z = points
    got = []
    for args in zip(x, y, z, strict=True):
        value = call_learner(fn, (*args, obstacle, cfg), symbolic=(0, 1, 2))
        if isinstance(value, Feedback):
            return value
        if value.shape != (1,) or not np.isfinite(value[0]):
            return verdict(False, "return one finite number h for the point (x, y, z).")
        got.append(value[0])
    got, want = np.array(got), constraint_field(obstacle, cfg)(x, y, z)
    if np.allclose(got, want, rtol=1e-6, atol=1e-7):
        return ""
    for hint, slipped in traps:
        if not np.allclose(slipped, want) and np.allclose(got, slipped, rtol=1e-6, atol=1e-7):
            return hint
    return otherwise(got, want)


def _cylinder_hint(fn: Callable, cyl: Cylinder, cfg: MPCConfig, points) -> str | Feedback:
    """'' when ``fn`` is right at every point; else a hint (or the verdict on a broken fn)."""
    x, y, z = points
    return _field_hint(fn, cyl, cfg, points, _cylinder_traps(cyl, cfg, x, y, z),
                       lambda got, want: _region_hint(got, want, cyl, cfg, z))


def check_cylinder_constraint(
    fn: Callable,
    config: MPCConfig | None = None,
    cylinders: tuple[Cylinder, ...] = (EXERCISE_CYLINDER, EXERCISE_FLOATING),
    points: int = 24,
    seed: int = 0,
) -> Feedback:
    """Build it: the sigmoid-switched cylinder constraint ``fn(x, y, z, cylinder, config) -> h``.

    Parameters
    ----------
    fn : callable or None
        ``fn(x, y, z, cylinder, config)`` with a point (x, y, z) [m], a ``Cylinder`` and an
        ``MPCConfig`` (its ``cyl_steepness``, ``buffer_xy`` and ``buffer_z``); it returns the
        constraint's value h [m^2], allowed where h >= 0. It is called on numbers, or on CasADi
        ``SX`` symbols for x, y, z if numbers fail.
    config : MPCConfig, optional
        Default ``MPCConfig()``. The check also uses a config with other steepness and buffers.
    cylinders : tuple of Cylinder
        Default: the exercise's standing and floating cylinders.
    points : int
        Random points per cylinder and config.
    seed : int

    Returns
    -------
    Feedback
        "Right." when ``fn`` matches :func:`quadlab.obstacles.constraint` at every point;
        otherwise a hint.

    Raises
    ------
    ValueError
        If ``fn`` is not callable (nor None).
    """
    if not learner_function("check_cylinder_constraint", fn, "fn(x, y, z, cylinder, config)"):
        return _FILL_IN
    cfg = _config(config)
    rng = np.random.default_rng(seed)
    for cyl in (instance("cylinders", c, Cylinder) for c in cylinders):
        for other in (False, True):
            use = _OTHER_CONFIG if other else cfg
            hint = _cylinder_hint(fn, cyl, use, _cylinder_points(rng, cyl, use, points))
            if isinstance(hint, Feedback):
                return hint
            if hint and other and not _cylinder_hint(fn, cyl, cfg, _cylinder_points(
                    rng, cyl, cfg, points)):
                hint = ("right for this config only: read the steepness and the buffers from "
                        "config instead of typing numbers.")
            if hint:
                return verdict(False, hint)
    return verdict(True, "")


_OTHER_BOX_CONFIG = MPCConfig(box_beta=6.0, box_M=500.0, buffer_xy=0.12, buffer_z=0.1)
"""Steepness, scale and buffers unlike the default, so that typed-in numbers show."""


def _box_distances(box: Box, x, y, z, bxy: float, bz: float) -> list:
    """The distances inside the six faces of the box grown by (bxy, bz), positive inside."""
    return [x - (box.x_min - bxy), (box.x_max + bxy) - x, y - (box.y_min - bxy),
            (box.y_max + bxy) - y, z - (box.z_min - bz), (box.z_max + bz) - z]


def _box_traps(box: Box, cfg: MPCConfig, x, y, z) -> list[tuple[str, np.ndarray]]:
    """(hint, h with that slip) for each plausible slip, at the points (x, y, z)."""
    beta, M = cfg.box_beta, cfg.box_M

    def product(ds, b=beta):
        out = np.ones_like(x)
        for d in ds:
            out = out * _switch(d, b)
        return out

    grown = _box_distances(box, x, y, z, cfg.buffer_xy, cfg.buffer_z)
    return [
        ("that is the seed README's form, -prod: it has no M and no '1 -' and is negative "
         "everywhere; the code's is 1 - M prod.", -product(grown)),
        ("the sign: h >= 0 must hold outside the box, so 1 - M prod, not M prod - 1.",
         M * product(grown) - 1),
        ("M is missing: 1 - prod never reaches 0, since the product stays below 1.",
         1 - product(grown)),
        ("the buffers are missing: grow each face by buffer_xy (x, y) or buffer_z (z).",
         1 - M * product(_box_distances(box, x, y, z, 0.0, 0.0))),
        ("buffer_xy and buffer_z are swapped.",
         1 - M * product(_box_distances(box, x, y, z, cfg.buffer_z, cfg.buffer_xy))),
        ("each d_i must be positive inside its face: measure it from the face inwards.",
         1 - M * product([-d for d in grown])),
        ("the sigmoids' steepness is box_beta, not cyl_steepness.",
         1 - M * product(grown, cfg.cyl_steepness)),
    ]


def _box_hint(fn: Callable, box: Box, cfg: MPCConfig, points) -> str | Feedback:
    """'' when ``fn`` is right at every point; else a hint (or the verdict on a broken fn)."""
    return _field_hint(
        fn, box, cfg, points, _box_traps(box, cfg, *points),
        lambda got, want: "h differs: grow the box by the buffers, take d_i inside each face, "
        "and write h = 1 - M prod_i sigmoid(beta d_i).",
    )


def check_box_constraint(
    fn: Callable, config: MPCConfig | None = None, box: Box = EXERCISE_BOX, points: int = 30,
    seed: int = 0,
) -> Feedback:
    """Build it: the seed's product-of-sigmoids box constraint ``fn(x, y, z, box, config) -> h``.

    Parameters
    ----------
    fn : callable or None
        ``fn(x, y, z, box, config)`` with a point (x, y, z) [m], a ``Box`` and an ``MPCConfig``
        (its ``box_beta``, ``box_M``, ``buffer_xy`` and ``buffer_z``); it returns h, allowed
        where h >= 0. Called on numbers, or on CasADi ``SX`` symbols if numbers fail.
    config : MPCConfig, optional
        Default ``MPCConfig()``. The check also uses a config with other beta, M and buffers.
    box : Box
        Default ``EXERCISE_BOX``.
    points : int
        Random points around the box, per config.
    seed : int

    Returns
    -------
    Feedback
        "Right." when ``fn`` matches :func:`quadlab.obstacles.box_seed_constraint` at every
        point; otherwise a hint.
    """
    if not learner_function("check_box_constraint", fn, "fn(x, y, z, box, config)"):
        return _FILL_IN
    cfg = _config(config).with_(box_form="seed")
    box = instance("box", box, Box)
    rng = np.random.default_rng(seed)
    lo = np.array([box.x_min, box.y_min, box.z_min]) - 0.8
    hi = np.array([box.x_max, box.y_max, box.z_max]) + 0.8
    pts = rng.uniform(lo, hi, (points, 3)).T
    for use in (cfg, _OTHER_BOX_CONFIG):
        hint = _box_hint(fn, box, use, pts)
        if isinstance(hint, Feedback):
            return hint
        if hint and use is _OTHER_BOX_CONFIG:
            hint = ("right for this config only: read beta, M and the buffers from config "
                    "instead of typing numbers.")
        if hint:
            return verdict(False, hint)
    return verdict(True, "")


# ---------------------------------------------------------------------------------------------
# The right numbers of the numeric exercises (the checks above use them; so does the notebooks'
# no-leak test)
# ---------------------------------------------------------------------------------------------


def _right_switch_height(cylinder: Cylinder = EXERCISE_CYLINDER, config: MPCConfig | None = None,
                         edge: SwitchEdge = "top") -> tuple[float]:
    cfg = _config(config)
    return (cylinder.z_max + cfg.buffer_z if edge == "top" else cylinder.z_min - cfg.buffer_z,)


def _right_switch_width(steepness: float = 100.0) -> tuple[float]:
    return (2 * math.log(9) / steepness,)


def _right_rim_radius(cylinder: Cylinder = EXERCISE_CYLINDER,
                      config: MPCConfig | None = None) -> tuple[float]:
    cfg = _config(config)
    s = _sigmoid(0.0)  # the top switch, at its own height
    if cylinder.floating:
        height = cylinder.z_max - cylinder.z_min + 2 * cfg.buffer_z
        s *= _sigmoid(cfg.cyl_steepness * height)  # the bottom switch, far below: about 1
    return ((cylinder.r + cfg.buffer_xy) * math.sqrt(s),)


def _right_seed_box_margin(config: MPCConfig | None = None) -> tuple[float]:
    cfg = _config(config)
    return (math.log(cfg.box_M - 1) / cfg.box_beta,)


def _right_beta_for_margin(margin: float = 0.05, M: float = 2000.0) -> tuple[float]:
    return (math.log(M - 1) / margin,)


def _right_sdf_corner_excess(config: MPCConfig | None = None) -> tuple[float]:
    return (math.log(3) / _config(config).sdf_sharpness,)


_ANSWERS = {
    "check_beta_for_margin": _right_beta_for_margin,
    "check_rim_radius": _right_rim_radius,
    "check_sdf_corner_excess": _right_sdf_corner_excess,
    "check_seed_box_margin": _right_seed_box_margin,
    "check_switch_height": _right_switch_height,
    "check_switch_width": _right_switch_width,
}
"""Check name -> the right numbers, a function of the check's arguments other than the answer."""
