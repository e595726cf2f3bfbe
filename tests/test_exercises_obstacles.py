"""Tests of quadlab.exercises.obstacles: right answers pass; wrong ones get a hint, never the
answer. The right answers are computed here independently, from the constraint expressions.

The shared rules are held here too: one tolerance (RTOL, 0.5 %, floats and ints alike); hints
that name the slip (a wrong bottom switch gets a hint about the bottom switch, not the radius);
build-it checks that run the learner's constraint without the package's own, for obstacles and
configs that differ in every number the constraint reads.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

import quadlab.obstacles
from quadlab import exercises
from quadlab.exercises import (
    EXERCISE_CYLINDER,
    EXERCISE_FLOATING,
    Feedback,
    check_beta_for_margin,
    check_rim_radius,
    check_sdf_corner_excess,
    check_seed_box_margin,
    check_switch_height,
    check_switch_width,
)
from quadlab.obstacles import (
    Box,
    Cylinder,
    box_sdf_constraint,
    box_seed_constraint,
    constraint,
    constraint_field,
    cylinder_constraint,
    smooth_step,
)
from quadlab.params import MPCConfig

CONFIG = MPCConfig()
_x, _y, _z = ca.SX.sym("x"), ca.SX.sym("y"), ca.SX.sym("z")


def field(builder, obstacle, config=CONFIG) -> ca.Function:
    return ca.Function("h", [_x, _y, _z], [builder(obstacle, _x, _y, _z, config)])


def bisect(f, lo: float, hi: float) -> float:
    """The root of a scalar function with f(lo) and f(hi) of opposite signs."""
    flo = f(lo)
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        if (f(mid) < 0) == (flo < 0):
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def renderings(value: float) -> set[str]:
    """The ways a student or a careless message might write a number."""
    out = {repr(value), str(value), f"{value:g}", f"{value:e}"}
    out |= {f"{value:.{k}f}" for k in range(1, 6)} | {f"{value:.{k}g}" for k in range(2, 6)}
    return {s for s in out if s.strip("0.-") not in ("", "1")}  # "0.0" or "1" would be noise


def assert_hides(feedback: Feedback, *values: float) -> None:
    text = feedback.message + feedback._repr_html_()
    for value in values:
        for s in renderings(value):
            assert s not in text, f"{s!r} leaks in {feedback.message!r}"


def assert_right(feedback: Feedback) -> None:
    assert isinstance(feedback, Feedback) and feedback.ok and bool(feedback)
    assert feedback.message == "Right."


def assert_hint(feedback: Feedback, right: float, keyword: str = "") -> None:
    assert isinstance(feedback, Feedback) and not feedback.ok and not bool(feedback)
    assert feedback.message.startswith("Not yet. Hint:")
    assert keyword.lower() in feedback.message.lower()
    assert_hides(feedback, right)


# Independent right answers ------------------------------------------------------------------


def switch_height(cyl, edge: str) -> float:
    """Where the constraint's switch is one half: found on the axis from h itself."""
    h = field(cylinder_constraint, cyl)
    grown_r2 = (cyl.r + CONFIG.buffer_xy) ** 2

    # On the axis h = -S(z) (r + b)^2, so S = 1/2 where h = -(r + b)^2 / 2.
    def g(z):
        return float(h(cyl.cx, cyl.cy, z)) + grown_r2 / 2

    if edge == "top":
        return bisect(g, cyl.z_max - 0.5, cyl.z_max + 0.5)
    return bisect(g, cyl.z_min - 0.5, cyl.z_min + 0.5)


TOP = switch_height(EXERCISE_CYLINDER, "top")
BOTTOM = switch_height(EXERCISE_FLOATING, "bottom")
WIDTH = 2 * math.log(9) / CONFIG.cyl_steepness


def rim_radius(cyl=EXERCISE_CYLINDER) -> float:
    h = field(cylinder_constraint, cyl)
    top = switch_height(cyl, "top")
    return bisect(lambda d: float(h(cyl.cx + d, cyl.cy, top)), 0.0, 1.0)


RIM = rim_radius()


def seed_margin(config=CONFIG) -> float:
    big = Box(-3.0, 3.0, -3.0, 3.0, 0.0, 6.0)
    h = field(box_seed_constraint, big, config)
    face = big.x_max + config.buffer_xy
    return bisect(lambda x: float(h(x, 0.0, 3.0)), 0.0, 6.0) - face


MARGIN = seed_margin()
BETA_5CM = math.log(CONFIG.box_M - 1) / 0.05


def corner_excess() -> float:
    box = Box(0.0, 1.0, 0.0, 1.0, 1.0, 2.0)
    h = field(box_sdf_constraint, box)
    return float(h(1.0 + CONFIG.buffer_xy, 1.0 + CONFIG.buffer_xy, 2.0 + CONFIG.buffer_z))


EXCESS = corner_excess()


def test_independent_answers_are_sane():
    assert TOP == pytest.approx(EXERCISE_CYLINDER.z_max + CONFIG.buffer_z, abs=1e-9)
    assert BOTTOM == pytest.approx(EXERCISE_FLOATING.z_min - CONFIG.buffer_z, abs=1e-9)
    assert 0.2 < RIM < EXERCISE_CYLINDER.r
    assert 0.7 < MARGIN < 0.8
    # A seed box with that beta has a 5 cm margin indeed.
    assert seed_margin(CONFIG.with_(box_beta=BETA_5CM)) == pytest.approx(0.05, abs=1e-4)
    assert 0 < EXCESS < math.log(6) / CONFIG.sdf_sharpness


def test_checks_are_re_exported():
    for name in (
        "check_switch_height",
        "check_switch_width",
        "check_rim_radius",
        "check_seed_box_margin",
        "check_beta_for_margin",
        "check_sdf_corner_excess",
    ):
        assert name in exercises.__all__ and callable(getattr(exercises, name))


# ---------------------------------------------------------------------------------------------
# Notebook 03
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("answer", [TOP, round(TOP, 2), TOP + 0.004, np.float32(TOP)])
def test_switch_height_right_answers_pass(answer):
    assert_right(check_switch_height(answer))


@pytest.mark.parametrize(
    ("answer", "keyword"),
    [
        (EXERCISE_CYLINDER.z_max, "own top"),
        (EXERCISE_CYLINDER.z_max - CONFIG.buffer_z, "buffer"),
        (EXERCISE_CYLINDER.z_max + CONFIG.buffer_xy, "buffer_z"),
        (100 * TOP, "metres"),
        (0.7, "logistic"),
    ],
)
def test_switch_height_wrong_answers_get_a_hint(answer, keyword):
    assert_hint(check_switch_height(answer), TOP, keyword)


def test_bottom_switch_of_a_floating_cylinder():
    assert_right(check_switch_height(BOTTOM, EXERCISE_FLOATING, edge="bottom"))
    assert_hint(
        check_switch_height(EXERCISE_FLOATING.z_min, EXERCISE_FLOATING, edge="bottom"),
        BOTTOM,
        "own bottom",
    )
    top = EXERCISE_FLOATING.z_max + CONFIG.buffer_z
    assert_hint(check_switch_height(top, EXERCISE_FLOATING, edge="bottom"), BOTTOM, "top")
    with pytest.raises(ValueError, match="no bottom switch"):
        check_switch_height(0.0, EXERCISE_CYLINDER, edge="bottom")


def test_switch_height_follows_the_config():
    config = MPCConfig(buffer_z=0.2)
    assert_right(check_switch_height(EXERCISE_CYLINDER.z_max + 0.2, config=config))
    assert not check_switch_height(TOP, config=config)


@pytest.mark.parametrize("answer", [WIDTH, round(WIDTH, 3), 1.0049 * WIDTH])
def test_switch_width_right_answers_pass(answer):
    assert_right(check_switch_width(answer))


@pytest.mark.parametrize(
    ("answer", "keyword"),
    [
        (WIDTH / 2, "half"),
        (1 / CONFIG.cyl_steepness, "length scale"),
        (4 / CONFIG.cyl_steepness, "tangent"),
        (2 * math.log10(9) / CONFIG.cyl_steepness, "natural"),
        (-WIDTH, "positive"),
        (100 * WIDTH, "metres"),
        (0.5 * WIDTH + 0.01, "solve"),
    ],
)
def test_switch_width_wrong_answers_get_a_hint(answer, keyword):
    assert_hint(check_switch_width(answer), WIDTH, keyword)


def test_switch_width_scales_with_steepness():
    assert_right(check_switch_width(WIDTH / 3, steepness=3 * CONFIG.cyl_steepness))
    assert not check_switch_width(WIDTH, steepness=3 * CONFIG.cyl_steepness)


@pytest.mark.parametrize("answer", [RIM, round(RIM, 3), RIM * 0.9951])
def test_rim_radius_right_answers_pass(answer):
    assert_right(check_rim_radius(answer))


def test_rim_radius_of_a_floating_cylinder():
    right = rim_radius(EXERCISE_FLOATING)
    assert_right(check_rim_radius(right, EXERCISE_FLOATING))
    assert_hint(check_rim_radius(EXERCISE_FLOATING.r, EXERCISE_FLOATING), right, "own radius")


@pytest.mark.parametrize(
    ("answer", "keyword"),
    [
        (EXERCISE_CYLINDER.r + CONFIG.buffer_xy, "fully on"),
        (EXERCISE_CYLINDER.r, "own radius"),
        ((EXERCISE_CYLINDER.r + CONFIG.buffer_xy) / 2, "squared"),
        (EXERCISE_CYLINDER.r / math.sqrt(2), "buffer"),
        (0.5, "h = 0"),
    ],
)
def test_rim_radius_wrong_answers_get_a_hint(answer, keyword):
    assert_hint(check_rim_radius(answer), RIM, keyword)


# ---------------------------------------------------------------------------------------------
# Notebook 04
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "answer", [MARGIN, round(MARGIN, 2), math.log(CONFIG.box_M) / CONFIG.box_beta, MARGIN * 0.9951]
)
def test_seed_box_margin_right_answers_pass(answer):
    assert_right(check_seed_box_margin(answer))


@pytest.mark.parametrize(
    ("answer", "keyword"),
    [
        (0.0, "one half"),
        (1 / CONFIG.box_beta, "length scale"),
        (MARGIN + CONFIG.buffer_xy, "buffered face"),
        (math.log10(CONFIG.box_M) / CONFIG.box_beta, "natural"),
        (-MARGIN, "outside"),
        (0.5, "five of the six sigmoids"),
    ],
)
def test_seed_box_margin_wrong_answers_get_a_hint(answer, keyword):
    assert_hint(check_seed_box_margin(answer), MARGIN, keyword)


def test_seed_box_margin_follows_the_config():
    config = MPCConfig(box_M=20.0, box_beta=30.0)
    assert_right(check_seed_box_margin(seed_margin(config), config))
    assert not check_seed_box_margin(MARGIN, config)


@pytest.mark.parametrize("answer", [BETA_5CM, round(BETA_5CM), 1.0049 * BETA_5CM])
def test_beta_for_margin_right_answers_pass(answer):
    assert_right(check_beta_for_margin(answer))


@pytest.mark.parametrize(
    ("answer", "keyword"),
    [
        (1 / 0.05, "M matters"),
        (math.log10(CONFIG.box_M) / 0.05, "natural"),
        (0.05 / math.log(CONFIG.box_M), "upside down"),
        (0.05 * math.log(CONFIG.box_M), "units"),
        (1000.0, "solve your margin"),
    ],
)
def test_beta_for_margin_wrong_answers_get_a_hint(answer, keyword):
    assert_hint(check_beta_for_margin(answer), BETA_5CM, keyword)


def test_beta_for_margin_arguments_are_checked():
    with pytest.raises(ValueError, match="margin must be > 0"):
        check_beta_for_margin(100.0, margin=0.0)
    with pytest.raises(ValueError, match="M must be > 1"):
        check_beta_for_margin(100.0, M=1.0)


@pytest.mark.parametrize("answer", [EXCESS, round(EXCESS, 3), 1.0049 * EXCESS, 0.9951 * EXCESS])
def test_sdf_corner_excess_right_answers_pass(answer):
    assert_right(check_sdf_corner_excess(answer))


@pytest.mark.parametrize(
    ("answer", "keyword"),
    [
        (0.0, "smooth max"),
        (1 / CONFIG.sdf_sharpness, "length scale"),
        (math.log(6) / CONFIG.sdf_sharpness, "six faces"),
        (math.log(2) / CONFIG.sdf_sharpness, "edge"),
        (3 / CONFIG.sdf_sharpness, "logarithm"),
        (math.log10(3) / CONFIG.sdf_sharpness, "natural"),
        (math.log(3), "divide"),
        (0.05, "evaluate h_sdf"),
        (1.06 * EXCESS, "evaluate h_sdf"),
    ],
)
def test_sdf_corner_excess_wrong_answers_get_a_hint(answer, keyword):
    assert_hint(check_sdf_corner_excess(answer), EXCESS, keyword)


@pytest.mark.parametrize("kappa", [20.0, 100.0, 400.0])
def test_sdf_corner_excess_tells_the_answer_from_one_over_kappa(kappa):
    # 1/kappa is 9 % below the excess at any sharpness: the check's window must exclude it.
    config = CONFIG.with_(sdf_sharpness=kappa)
    box = Box(0.0, 1.0, 0.0, 1.0, 1.0, 2.0)
    h = field(box_sdf_constraint, box, config)
    right = float(h(1.0 + config.buffer_xy, 1.0 + config.buffer_xy, 2.0 + config.buffer_z))
    assert_right(check_sdf_corner_excess(right, config))
    assert_hint(check_sdf_corner_excess(1 / kappa, config), right, "length scale")


# ---------------------------------------------------------------------------------------------
# The one tolerance rule, floats and ints alike, and hints without a direction
# ---------------------------------------------------------------------------------------------

RIGHT = [
    (check_switch_height, TOP),
    (check_switch_width, WIDTH),
    (check_rim_radius, RIM),
    (check_seed_box_margin, MARGIN),
    (check_beta_for_margin, BETA_5CM),
    (check_sdf_corner_excess, EXCESS),
]


@pytest.mark.parametrize(("check", "right"), RIGHT, ids=[c.__name__ for c, _ in RIGHT])
def test_every_numeric_check_accepts_exactly_rtol(check, right):
    assert exercises._feedback.RTOL == 5e-3
    assert check(right * 1.0049).ok and check(right * 0.9951).ok
    assert not check(right * 1.0051).ok and not check(right * 0.9949).ok


def test_ints_are_answers_too():
    # A cylinder whose top switch is at 2 m exactly, and the beta of a margin that is whole.
    assert check_switch_height(2, Cylinder(0.0, 0.0, 0.3, 0.0, 1.95)).ok
    assert not check_switch_height(1, Cylinder(0.0, 0.0, 0.3, 0.0, 1.95)).ok
    assert check_beta_for_margin(round(BETA_5CM)).ok and isinstance(round(BETA_5CM), int)


@pytest.mark.parametrize(
    ("check", "answer"),
    [
        (check_switch_height, EXERCISE_CYLINDER.z_max - CONFIG.buffer_z),
        (check_rim_radius, EXERCISE_CYLINDER.r + CONFIG.buffer_xy),
        (check_rim_radius, EXERCISE_CYLINDER.r),
        (check_sdf_corner_excess, 0.0),
        (check_beta_for_margin, 0.05 / math.log(CONFIG.box_M - 1)),
        (check_sdf_corner_excess, 3 / CONFIG.sdf_sharpness),
    ],
)
def test_hints_give_no_direction_and_no_formula(check, answer):
    text = check(answer).message.lower()
    for giveaway in ("shrinks the circle", "moves the switch", "above the max", "smaller margin",
                     "exp(0) = 1", "too ", "increase", "decrease", "log sum exp(kappa"):
        assert giveaway not in text


# ---------------------------------------------------------------------------------------------
# Placeholders and typing slips, for every check
# ---------------------------------------------------------------------------------------------

CHECKS = [
    check_switch_height,
    check_switch_width,
    check_rim_radius,
    check_seed_box_margin,
    check_beta_for_margin,
    check_sdf_corner_excess,
]


@pytest.mark.parametrize("check", CHECKS)
def test_none_asks_for_an_answer(check):
    fb = check(None)
    assert not fb and "Replace None" in fb.message


@pytest.mark.parametrize("check", CHECKS)
@pytest.mark.parametrize("bad", ["0.7", True, float("nan"), math.inf, [0.7, 0.8], object()])
def test_answers_of_the_wrong_kind_raise(check, bad):
    with pytest.raises(ValueError, match=r"must be (a real number|finite), got"):
        check(bad)


def test_bad_problem_arguments_raise():
    with pytest.raises(ValueError, match="cylinder must be a Cylinder"):
        check_switch_height(1.0, cylinder="pillar")
    with pytest.raises(ValueError, match="edge must be"):
        check_switch_height(1.0, edge="side")
    with pytest.raises(ValueError, match=r"config must be an? MPCConfig"):
        check_seed_box_margin(0.7, config={"box_M": 20})
    with pytest.raises(ValueError, match="steepness must be > 0"):
        check_switch_width(0.04, steepness=-1.0)


# ---------------------------------------------------------------------------------------------
# Build it: the cylinder constraint
# ---------------------------------------------------------------------------------------------


def logistic(u):
    return 1 / (1 + math.exp(-u)) if u > -700 else 0.0


def my_cylinder(x, y, z, cyl, cfg, readme=False, switch_sign=1.0, bottom=True, bxy=True,
                bz=True, squared=True, bottom_buffer=None, bottom_steepness=None):
    """The course's constraint written from notebook 03's formula (math, not CasADi), with
    optional slips (``bottom_buffer``, ``bottom_steepness``: a wrong bottom switch)."""
    k = cfg.cyl_steepness
    top = cyl.z_max + (cfg.buffer_z if bz else 0.0)
    s = 1 + math.exp(-k * (top - z)) if readme else logistic(switch_sign * k * (top - z))
    if cyl.z_min > 0 and bottom:
        b = (cfg.buffer_z if bz else 0.0) if bottom_buffer is None else bottom_buffer
        s *= logistic((bottom_steepness or 1.0) * k * (z - (cyl.z_min - b)))
    radius = cyl.r + (cfg.buffer_xy if bxy else 0.0)
    return (x - cyl.cx) ** 2 + (y - cyl.cy) ** 2 - s * (radius**2 if squared else radius)


def casadi_cylinder(x, y, z, cyl, cfg):
    """The same on CasADi symbols only, as it goes into the NLP."""
    if not isinstance(x, ca.SX):
        raise TypeError("symbols only")
    k, top = cfg.cyl_steepness, cyl.z_max + cfg.buffer_z
    s = 1 / (1 + ca.exp(-k * (top - z)))
    if cyl.floating:
        s = s / (1 + ca.exp(-k * (z - cyl.z_min + cfg.buffer_z)))
    return (x - cyl.cx) ** 2 + (y - cyl.cy) ** 2 - s * (cyl.r + cfg.buffer_xy) ** 2


@pytest.mark.parametrize("fn", [my_cylinder, casadi_cylinder])
def test_cylinder_constraint_accepts_the_course_form(fn):
    fb = exercises.check_cylinder_constraint(fn)
    assert fb.ok and fb.message == "Right."


@pytest.mark.parametrize(
    ("slip", "keyword"),
    [
        ({"readme": True}, "reciprocal"),
        ({"switch_sign": -1.0}, "switch's sign"),
        ({"bottom": False}, "bottom"),
        ({"bxy": False}, "horizontal buffer"),
        ({"bz": False}, "vertical buffer"),
        ({"bxy": False, "bz": False}, "buffers"),
        ({"squared": False}, "squared"),
    ],
)
def test_cylinder_constraint_rejects_plausible_slips_with_a_hint(slip, keyword):
    fb = exercises.check_cylinder_constraint(lambda *args: my_cylinder(*args, **slip))
    assert not fb.ok and fb.message.startswith("Not yet. Hint:")
    assert keyword in fb.message


@pytest.mark.parametrize(
    "slip",
    [{"bottom_buffer": 0.0}, {"bottom_buffer": -CONFIG.buffer_z}, {"bottom_buffer": 0.3},
     {"bottom_steepness": 2.0}, {"bottom_steepness": 0.3}],
    ids=["at-z_min", "wrong-side", "far-below", "too-steep", "too-gentle"],
)
def test_a_wrong_bottom_switch_gets_a_hint_about_the_bottom_switch(slip):
    fb = exercises.check_cylinder_constraint(lambda *args: my_cylinder(*args, **slip))
    assert not fb.ok and "bottom switch" in fb.message
    assert "radius" not in fb.message and "top" not in fb.message


def test_the_exercise_cylinders_and_configs_differ_in_every_number():
    a, b = EXERCISE_CYLINDER, EXERCISE_FLOATING
    assert all(getattr(a, f) != getattr(b, f) for f in ("cx", "cy", "r", "z_min", "z_max"))
    other = exercises.obstacles._OTHER_CONFIG
    for field in ("cyl_steepness", "buffer_xy", "buffer_z"):
        assert getattr(other, field) != getattr(CONFIG, field)
    box, other_box = exercises.EXERCISE_BOX, exercises.obstacles._OTHER_BOX
    faces = ("x_min", "x_max", "y_min", "y_max", "z_min", "z_max")
    assert all(getattr(box, f) != getattr(other_box, f) for f in faces)
    other = exercises.obstacles._OTHER_BOX_CONFIG
    for field in ("box_beta", "box_M", "buffer_xy", "buffer_z"):
        assert getattr(other, field) != getattr(CONFIG, field)


def test_cylinder_constraint_with_typed_in_numbers_or_a_wrong_radius_gets_a_pointer():
    fb = exercises.check_cylinder_constraint(lambda x, y, z, c, cfg: my_cylinder(x, y, z, c,
                                                                                 CONFIG))
    assert exercises.check_cylinder_constraint(my_cylinder, MPCConfig(buffer_xy=0.1)).ok
    assert not fb.ok and "typing numbers" in fb.message
    fb = exercises.check_cylinder_constraint(lambda x, y, z, c, cfg: my_cylinder(x, y, z, c, cfg)
                                             - logistic(100 * (1.5 - z)) * 0.01)
    assert not fb.ok and "fully on" in fb.message and "radius" in fb.message
    fb = exercises.check_cylinder_constraint(
        lambda x, y, z, c, cfg: my_cylinder(x, y, z, c, cfg.with_(cyl_steepness=50.0)))
    assert not fb.ok and "top switch" in fb.message and "radius" not in fb.message


@pytest.mark.parametrize(
    ("fn", "piece"),
    [
        (lambda x, y, z, c, cfg: constraint(c, x, y, z, cfg), "constraint"),
        (lambda x, y, z, c, cfg: cylinder_constraint(c, x, y, z, cfg), "cylinder_constraint"),
        (lambda x, y, z, c, cfg: float(constraint_field(c, cfg)(x, y, z)), "constraint_field"),
        (lambda x, y, z, c, cfg: quadlab.obstacles.constraint(c, x, y, z, cfg), "constraint"),
        (lambda x, y, z, c, cfg: (x - c.cx) ** 2 + (y - c.cy) ** 2 - smooth_step(
            c.z_max + cfg.buffer_z - z, cfg.cyl_steepness) * (c.r + cfg.buffer_xy) ** 2,
         "smooth_step"),
    ],
    ids=["constraint", "cylinder_constraint", "constraint_field", "module-attribute",
         "smooth_step"],
)
def test_cylinder_constraint_that_calls_the_package_gets_the_calls_quadlab_hint(fn, piece):
    fb = exercises.check_cylinder_constraint(fn)
    assert not fb.ok and "calls quadlab's own" in fb.message and piece in fb.message
    assert quadlab.obstacles.constraint is constraint  # the package is whole again


def test_cylinder_constraint_placeholders_and_broken_functions():
    check = exercises.check_cylinder_constraint
    assert "Replace None" in check(None).message
    assert "Replace None" in check(lambda x, y, z, c, cfg: None).message
    assert "one finite number" in check(lambda x, y, z, c, cfg: [x, y]).message
    assert "AttributeError" in check(lambda x, y, z, c, cfg: c.radius).message
    with pytest.raises(ValueError, match="fn"):
        check(0.38)


# -- build it: the seed box's constraint (notebook 04) ----------------------------------------


def _box_sig(u, beta):
    return 1.0 / (1.0 + np.exp(-beta * u))


def right_box(x, y, z, box, cfg, *, bxy=None, bz=None, beta=None, M=None, sign=1.0):
    """The product of sigmoids written here from its formula, with optional slips."""
    bxy = cfg.buffer_xy if bxy is None else bxy
    bz = cfg.buffer_z if bz is None else bz
    beta = cfg.box_beta if beta is None else beta
    M = cfg.box_M if M is None else M
    d = [x - (box.x_min - bxy), (box.x_max + bxy) - x, y - (box.y_min - bxy),
         (box.y_max + bxy) - y, z - (box.z_min - bz), (box.z_max + bz) - z]
    p = 1.0
    for di in d:
        p = p * _box_sig(sign * di, beta)
    return 1.0 - M * p


def test_box_check_accepts_the_formula_on_numbers_and_on_symbols():
    assert exercises.check_box_constraint(right_box)

    def symbolic(x, y, z, box, cfg):
        d = [x - (box.x_min - cfg.buffer_xy), (box.x_max + cfg.buffer_xy) - x,
             y - (box.y_min - cfg.buffer_xy), (box.y_max + cfg.buffer_xy) - y,
             z - (box.z_min - cfg.buffer_z), (box.z_max + cfg.buffer_z) - z]
        p = 1
        for di in d:
            p = p / (1 + ca.exp(-cfg.box_beta * di))
        return 1 - cfg.box_M * p

    assert exercises.check_box_constraint(symbolic)


@pytest.mark.parametrize(
    ("wrong", "keyword"),
    [
        # The seed README's -prod: (h - 1) / M of the code's h.
        (lambda x, y, z, b, c: (right_box(x, y, z, b, c) - 1.0) / c.box_M, "README"),
        (lambda x, y, z, b, c: -right_box(x, y, z, b, c), "sign"),
        (lambda x, y, z, b, c: right_box(x, y, z, b, c, M=1.0), "M is missing"),
        (lambda x, y, z, b, c: right_box(x, y, z, b, c, bxy=0.0, bz=0.0), "buffers are missing"),
        (lambda x, y, z, b, c: right_box(x, y, z, b, c, bxy=c.buffer_z, bz=c.buffer_xy),
         "swapped"),
        (lambda x, y, z, b, c: right_box(x, y, z, b, c, sign=-1.0), "positive inside"),
        (lambda x, y, z, b, c: right_box(x, y, z, b, c, beta=c.cyl_steepness), "box_beta"),
        (lambda x, y, z, b, c: right_box(x, y, z, b, MPCConfig()), "config only"),
    ],
)
def test_box_check_rejects_plausible_slips_with_a_hint(wrong, keyword):
    feedback = exercises.check_box_constraint(wrong)
    assert not feedback
    assert feedback.message.startswith("Not yet. Hint:")
    assert keyword in feedback.message


def test_box_check_with_typed_in_faces_gets_a_pointer():
    box = exercises.EXERCISE_BOX
    fb = exercises.check_box_constraint(lambda x, y, z, b, c: right_box(x, y, z, box, c))
    assert not fb and "box only" in fb.message


@pytest.mark.parametrize(
    ("fn", "piece"),
    [
        (lambda x, y, z, b, c: box_seed_constraint(b, x, y, z, c), "box_seed_constraint"),
        (lambda x, y, z, b, c: constraint(b, x, y, z, c), "constraint"),
        (lambda x, y, z, b, c: float(constraint_field(b, c)(x, y, z)), "constraint_field"),
        (lambda x, y, z, b, c: box_sdf_constraint(b, x, y, z, c), "box_sdf_constraint"),
    ],
)
def test_box_check_that_calls_the_package_gets_the_calls_quadlab_hint(fn, piece):
    fb = exercises.check_box_constraint(fn)
    assert not fb and "calls quadlab's own" in fb.message and piece in fb.message
    assert quadlab.obstacles.box_seed_constraint is box_seed_constraint


def test_box_check_placeholder_and_bad_argument():
    assert "Replace None" in exercises.check_box_constraint(None).message
    assert "Replace None" in exercises.check_box_constraint(lambda x, y, z, b, c: None).message
    with pytest.raises(ValueError, match="check_box_constraint needs a function"):
        exercises.check_box_constraint(1.0)
