"""Self-checks for notebooks 03 (cylinder obstacles) and 04 (box obstacles).

Each check returns a :class:`~quadlab.exercises._feedback.Feedback`: "Right." or a hint. Neither
ever contains the right answer. In a notebook the returned verdict displays itself.

``None``, the notebooks' placeholder, gets a reminder to fill in the answer. An answer of the
wrong kind (a string, a bool, a vector, NaN) raises ``ValueError``: that is a typing slip, not a
wrong answer.

Numeric answers are right within :data:`~quadlab.exercises._feedback.RTOL` (0.5 %), floats and
ints alike. The build-it checks :func:`check_cylinder_constraint` and
:func:`check_box_constraint` evaluate the learner's constraint at random points, for obstacles
and configs that differ in every number the constraint reads, against
:func:`quadlab.obstacles.constraint`, while the package's own constraint functions are
unavailable to it (:func:`~quadlab.exercises._feedback.without`), and say what differs.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Literal

import numpy as np

from .._validate import choice, instance, positive, real
from ..obstacles import (
    Box,
    Cylinder,
    box_sdf_constraint,
    box_seed_constraint,
    constraint,
    constraint_field,
    cylinder_constraint,
    smooth_step,
)
from ..params import MPCConfig
from ._feedback import FILL_IN as _FILL_IN
from ._feedback import (
    Feedback,
    is_right,
    learner_function,
    verdict,
    without,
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


def _grade(value: float, right: float, traps, fallback: str) -> Feedback:
    """Right by the one rule :func:`is_right`; else the hint of the first trap it hits by the
    same rule; else ``fallback``."""
    if is_right(value, right):
        return verdict(True, "")
    for trap, hint in traps:
        if is_right(value, trap):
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
        The height z [m] where S(z) = 1/2. Right within
        :data:`~quadlab.exercises._feedback.RTOL` (0.5 %).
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
    shrunk = "Your buffer shrinks the obstacle; the buffers grow it."
    if edge == "top":
        face, other = cylinder.z_max, cylinder.z_min - bz
        traps = [
            (face, "That is the cylinder's own top; the switch sits on the grown obstacle."),
            (face - bz, shrunk),
            (face + bxy, "The vertical switch uses the vertical buffer, buffer_z."),
            (other, "That is the bottom switch; the question asks for the top one."),
        ]
    else:
        face, other = cylinder.z_min, cylinder.z_max + bz
        traps = [
            (face, "That is the cylinder's own bottom; the switch sits on the grown obstacle."),
            (face + bz, shrunk),
            (face - bxy, "The vertical switch uses the vertical buffer, buffer_z."),
            (other, "That is the top switch; the question asks for the bottom one."),
        ]
    (right,) = _right_switch_height(cylinder, cfg, edge)
    if value > 50 * max(abs(right), 1.0):
        return verdict(False, "Give the height in metres.")
    fallback = "S is a logistic function of beta times a height difference: where is it one half?"
    return _grade(value, right, traps, fallback)


def check_switch_width(answer: float | None, steepness: float = 100.0) -> Feedback:
    """Check the height band over which the top switch S(z) falls from 0.9 to 0.1.

    Parameters
    ----------
    answer : float or None
        The width of the band [m]. Right within :data:`~quadlab.exercises._feedback.RTOL`
        (0.5 %).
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
    fallback = "Solve S(z) = 0.9 and S(z) = 0.1 for z, and take the difference."
    return _grade(value, right, traps, fallback)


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
        buffer_z. Right within :data:`~quadlab.exercises._feedback.RTOL` (0.5 %).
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
        (grown_r, "That radius has the switch fully on (S = 1); at this height S has another "
                  "value."),
        (cylinder.r, "That is the cylinder's own radius: at this height the constraint's circle "
                     "depends on the buffer and on S."),
        (grown_r * s, "h compares squared distances: S scales the squared radius."),
        (cylinder.r * math.sqrt(s), "Include the horizontal buffer in the radius."),
    ]
    fallback = "Set h = 0 at that height, with S evaluated there, and solve for the distance."
    return _grade(value, right, traps, fallback)


# ---------------------------------------------------------------------------------------------
# Notebook 04: the box
# ---------------------------------------------------------------------------------------------


def check_seed_box_margin(answer: float | None, config: MPCConfig | None = None) -> Feedback:
    """Check the real keep-out margin of the seed's box constraint on a face of a large box.

    Parameters
    ----------
    answer : float or None
        The distance [m] from the buffered face, outwards along its normal at the middle of the
        face, to where h = 1 - M prod(sigmoids) crosses zero. Right within
        :data:`~quadlab.exercises._feedback.RTOL` (0.5 %).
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
    fallback = ("Far from the other faces, five of the six sigmoids are about 1: where does h "
                "cross zero with the sixth?")
    return _grade(value, right, traps, fallback)


def check_beta_for_margin(
    answer: float | None, margin: float = 0.05, M: float = 2000.0
) -> Feedback:
    """Check the sigmoid steepness beta that gives the seed box a given keep-out margin.

    Parameters
    ----------
    answer : float or None
        beta [1/m]. Right within :data:`~quadlab.exercises._feedback.RTOL` (0.5 %).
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
    traps = [
        (1 / margin, "Without M in it, the margin would be one length scale; M matters too."),
        (math.log10(M) / margin, "Use the natural logarithm: the sigmoids are built from exp."),
        (margin / math.log(M - 1), "Upside down: beta is in 1/m."),
        (math.log(M - 1) * margin, "Check the units: beta is in 1/m."),
    ]
    return _grade(value, right, traps, "Solve your margin of exercise 1 for beta, with the "
                                       "wanted margin.")


def check_sdf_corner_excess(answer: float | None, config: MPCConfig | None = None) -> Feedback:
    """Check by how much the log-sum-exp box exceeds the exact maximum at a corner.

    Parameters
    ----------
    answer : float or None
        h minus the exact max of the face distances [m], at a corner of the buffered box where
        three faces meet. Right within :data:`~quadlab.exercises._feedback.RTOL` (0.5 %),
        which tells ln(3)/kappa from 1/kappa (10 % apart).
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
        (0.0, "Zero is what the exact max gives; the smooth max differs from it where several "
              "terms of the sum are equal."),
        (
            1 / kappa,
            "1/kappa is the smoothing's length scale, not the excess: evaluate the sum at the "
            "corner, where several of its terms are equal.",
        ),
        (math.log(6) / kappa, "That bound counts all six faces; at a corner how many are zero?"),
        (math.log(2) / kappa, "That is an edge, where two faces meet."),
        (3 / kappa, "The logarithm is missing: the sum goes through it."),
        (math.log10(3) / kappa, "Use the natural logarithm: the sum is of exp terms."),
        (math.log(3), "Divide by the sharpness, and give the excess in metres."),
    ]
    fallback = ("Evaluate h_sdf at the corner, with the face distances the exercise describes, "
                "and subtract the exact max.")
    return _grade(value, right, traps, fallback)


# ---------------------------------------------------------------------------------------------
# Build it: the cylinder constraint
# ---------------------------------------------------------------------------------------------

_OTHER_CONFIG = MPCConfig(cyl_steepness=40.0, buffer_xy=0.12, buffer_z=0.1)
"""Steepness and buffers unlike the default, so that typed-in numbers show."""

_CONSTRAINT_PIECES = (constraint, constraint_field, cylinder_constraint, box_seed_constraint,
                      box_sdf_constraint, smooth_step)
"""The package's own obstacle constraints and their switch: unavailable to the learner's
constraint while a build-it check runs it."""

_H_FORM = "one finite number h for the point (x, y, z)"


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


def _probes(cyl: Cylinder, cfg: MPCConfig) -> dict[str, tuple]:
    """Points of the three regions a cylinder's h is made of, to tell which part of the
    learner's h differs: half-way up, where the switch is fully on ("middle"), and around the
    top and the bottom switch (the bottom only for a floating cylinder)."""
    big_r, k = cyl.r + cfg.buffer_xy, cfg.cyl_steepness
    radii = big_r * np.array([0.0, 0.5, 0.9, 1.2, 2.0])
    bands = np.array([-3.0, -1.0, 0.0, 1.0, 3.0]) / k

    def around(z):
        d = np.resize(big_r * np.array([0.6, 1.3]), np.size(z))
        return cyl.cx + d, np.full(np.size(z), cyl.cy), np.asarray(z, dtype=float)

    out = {"middle": (cyl.cx + radii, np.full(5, cyl.cy), np.full(5, (cyl.z_min + cyl.z_max) / 2)),
           "top": around(cyl.z_max + cfg.buffer_z + bands)}
    if cyl.floating:
        out["bottom"] = around(cyl.z_min - cfg.buffer_z + bands)
    return out


_REGION_HINTS = {
    "middle": "where the switch is fully on (half-way up the cylinder) h differs: check the "
              "distance from the axis and the grown radius.",
    "bottom": "near the bottom of the floating cylinder h differs: check its bottom switch (its "
              "height, its steepness and its sign).",
    "top": "near the top h differs: check the top switch (its height, its steepness "
           "config.cyl_steepness and its sign).",
}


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
    traps = [
        ("the buffers: the constraint keeps out the cylinder grown by buffer_xy sideways and "
         "buffer_z over the top.", d2 - _switch(cyl.z_max - z, k) * bottom(0.0) * r**2),
        ("the horizontal buffer: the radius grows by buffer_xy.", d2 - s * r**2),
        ("the vertical buffer: the switch sits buffer_z beyond the cylinder's end.",
         d2 - _switch(cyl.z_max - z, k) * bottom(0.0) * big_r**2),
        ("the top switch is missing the vertical buffer buffer_z.",
         d2 - _switch(cyl.z_max - z, k) * bottom(bz) * big_r**2),
        ("buffer_xy grows the radius, buffer_z the height; yours are the other way round.",
         d2 - _switch(cyl.z_max + bxy - z, k) * bottom(bxy) * (r + bz) ** 2),
        ("that is the seed README's switch, the reciprocal of the code's sigmoid (section 1): it "
         "forbids flying over.", d2 - readme * bottom(bz) * big_r**2),
        ("the switch's sign: S must be 1 below the top (the constraint on) and 0 above it.",
         d2 - _switch(z - top, k) * bottom(bz) * big_r**2),
        ("the squared distance from the axis is compared with the radius, not its square.",
         d2 - s * big_r),
        ("the course's h compares squared distances (it is in m^2), not distances.",
         np.sqrt(d2) - s * big_r),
        ("the switch multiplies the radius term only: where it is off, h is the squared "
         "distance from the axis.", s * (d2 - big_r**2)),
    ]
    if cyl.floating:
        traps += [
            ("the bottom switch's sign: it is 1 above the bottom and 0 below it.",
             d2 - _switch(top - z, k) * bottom(bz, -1.0) * big_r**2),
            ("a floating cylinder (z_min > 0) also needs a switch at its bottom, so that the "
             "space underneath is free.", d2 - _switch(top - z, k) * big_r**2),
            ("the bottom switch is missing the vertical buffer buffer_z.",
             d2 - _switch(top - z, k) * bottom(0.0) * big_r**2),
        ]
    return traps


def _points_case(obstacle, cfg: MPCConfig, points, traps, probes=None) -> dict:
    """One graded case: its points, the package's h there (computed here, before the learner's
    function runs without the package's constraint), the slips, and the probe regions."""
    field = constraint_field(obstacle, cfg)
    probes = probes or {}
    return {"obstacle": obstacle, "cfg": cfg, "points": points, "want": field(*points),
            "traps": traps, "probes": {name: (pts, field(*pts)) for name, pts in probes.items()}}


def _learner_h(fn: Callable, case: dict, points) -> np.ndarray | Feedback:
    """The learner's h at the points (called inside ``without``), or the verdict on a broken
    function."""
    got = []
    for args in zip(*points, strict=True):
        value = call_learner(fn, (*args, case["obstacle"], case["cfg"]), symbolic=(0, 1, 2),
                             size=1, expected=_H_FORM)
        if isinstance(value, Feedback):
            return value
        got.append(value[0])
    return np.array(got)


def _run_cases(fn: Callable, cases: list[dict]) -> Feedback | None:
    """The learner's h at every point and probe of every case, with the package's constraint
    functions unavailable; the verdict on a broken function instead, if any."""
    with without(fn, *_CONSTRAINT_PIECES):
        for case in cases:
            got = _learner_h(fn, case, case["points"])
            if isinstance(got, Feedback):
                return got
            case["got"] = got
            for name, (pts, _) in case["probes"].items():
                probe = _learner_h(fn, case, pts)
                if isinstance(probe, Feedback):
                    return probe
                case.setdefault("probe_got", {})[name] = probe
    return None


def _matches(got, want) -> bool:
    return bool(np.allclose(got, want, rtol=1e-6, atol=1e-7))


def _case_hint(case: dict, otherwise: str) -> str:
    """'' when the learner's h is right at every point of the case; else the hint of the first
    slip it matches, else the region where it differs (probes), else ``otherwise``."""
    got, want = case["got"], case["want"]
    if _matches(got, want):
        return ""
    for hint, slipped in case["traps"]:
        if not np.allclose(slipped, want) and _matches(got, slipped):
            return hint
    wrong = [name for name, (_, w) in case["probes"].items()
             if not _matches(case["probe_got"][name], w)]
    if "middle" in wrong:
        return _REGION_HINTS["middle"]
    if wrong:
        return " ".join(_REGION_HINTS[name] for name in wrong)
    return otherwise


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
        Default: the exercise's standing and floating cylinders, which differ in every number.
    points : int
        Random points per cylinder and config.
    seed : int

    Returns
    -------
    Feedback
        "Right." when ``fn`` matches :func:`quadlab.obstacles.constraint` at every point;
        otherwise a hint: the slip, or the part of h that differs (the radius, the top switch,
        the bottom switch). While ``fn`` runs, the package's constraint functions and its
        ``smooth_step`` are unavailable to it.

    Raises
    ------
    ValueError
        If ``fn`` is not callable (nor None).
    """
    if not learner_function("check_cylinder_constraint", fn, "fn(x, y, z, cylinder, config)"):
        return _FILL_IN
    cfg = _config(config)
    rng = np.random.default_rng(seed)
    cases = []
    for cyl in (instance("cylinders", c, Cylinder) for c in cylinders):
        for use in (cfg, _OTHER_CONFIG):
            pts = _cylinder_points(rng, cyl, use, points)
            cases.append(_points_case(cyl, use, pts, _cylinder_traps(cyl, use, *pts),
                                      _probes(cyl, use)))
    broken = _run_cases(fn, cases)
    if broken is not None:
        return broken
    otherwise = ("h differs where the switch is off (above the top, or under a floating "
                 "cylinder).")
    for i, case in enumerate(cases):
        hint = _case_hint(case, otherwise)
        if hint and case["cfg"] is _OTHER_CONFIG and not _case_hint(cases[i - 1], otherwise):
            hint = ("right for this config only: read the steepness and the buffers from "
                    "config instead of typing numbers.")
        if hint:
            return verdict(False, hint)
    return verdict(True, "")


# ---------------------------------------------------------------------------------------------
# Build it: the seed's box constraint
# ---------------------------------------------------------------------------------------------

_OTHER_BOX_CONFIG = MPCConfig(box_beta=6.0, box_M=500.0, buffer_xy=0.12, buffer_z=0.1)
"""Steepness, scale and buffers unlike the default, so that typed-in numbers show."""

_OTHER_BOX = Box(-2.0, -0.6, 0.4, 3.0, 0.0, 1.2)
"""A box unlike ``EXERCISE_BOX`` in every face, so that typed-in faces show."""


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
        ("that is the seed README's form, -prod, not the code's, which the course follows.",
         -product(grown)),
        ("the sign is flipped: h >= 0 must hold outside the box.", M * product(grown) - 1),
        ("M is missing.", 1 - product(grown)),
        ("the buffers are missing: grow each face by buffer_xy (x, y) or buffer_z (z).",
         1 - M * product(_box_distances(box, x, y, z, 0.0, 0.0))),
        ("buffer_xy and buffer_z are swapped.",
         1 - M * product(_box_distances(box, x, y, z, cfg.buffer_z, cfg.buffer_xy))),
        ("each d_i must be positive inside its face: measure it from the face inwards.",
         1 - M * product([-d for d in grown])),
        ("the sigmoids' steepness is box_beta, not cyl_steepness.",
         1 - M * product(grown, cfg.cyl_steepness)),
    ]


def _box_case(rng: np.random.Generator, box: Box, cfg: MPCConfig, n: int) -> dict:
    lo = np.array([box.x_min, box.y_min, box.z_min]) - 0.8
    hi = np.array([box.x_max, box.y_max, box.z_max]) + 0.8
    pts = tuple(rng.uniform(lo, hi, (n, 3)).T)
    return _points_case(box, cfg, pts, _box_traps(box, cfg, *pts))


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
        Default ``EXERCISE_BOX``. The check also uses a box with other faces.
    points : int
        Random points around the box, per case.
    seed : int

    Returns
    -------
    Feedback
        "Right." when ``fn`` matches :func:`quadlab.obstacles.box_seed_constraint` at every
        point; otherwise a hint. While ``fn`` runs, the package's constraint functions and its
        ``smooth_step`` are unavailable to it.
    """
    if not learner_function("check_box_constraint", fn, "fn(x, y, z, box, config)"):
        return _FILL_IN
    cfg = _config(config).with_(box_form="seed")
    box = instance("box", box, Box)
    rng = np.random.default_rng(seed)
    cases = [_box_case(rng, box, cfg, points), _box_case(rng, _OTHER_BOX, cfg, points),
             _box_case(rng, box, _OTHER_BOX_CONFIG, points)]
    broken = _run_cases(fn, cases)
    if broken is not None:
        return broken
    otherwise = ("h differs: compare your d_i, the sigmoids and M with the formula of section 1 "
                 "term by term.")
    hints = [_case_hint(case, otherwise) for case in cases]
    if hints[0]:
        return verdict(False, hints[0])
    if hints[1]:
        return verdict(False, "right for this box only: read its faces from box instead of "
                              "typing numbers.")
    if hints[2]:
        return verdict(False, "right for this config only: read beta, M and the buffers from "
                              "config instead of typing numbers.")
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
