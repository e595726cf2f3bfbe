"""Tests of quadlab.exercises.model: right answers pass; wrong ones get a hint, not the answer.

The shared rules are held here too: one tolerance (RTOL, 0.5 %, floats and ints alike); hints
that name the slip, never the formula or the direction of the answer; a build-it check that
runs the learner's function without the package's own right-hand side, on two vehicles that
differ in every parameter.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import quadlab.dynamics
from quadlab import exercises
from quadlab.dynamics import euler_rates_full, force_moments, hover_thrust, make_dynamics, rhs
from quadlab.exercises import (
    FORCE_MOMENT_THRUSTS,
    Feedback,
    check_force_moments,
    check_hover_thrust,
    check_rk4_order,
)
from quadlab.params import QuadParams

PARAMS = QuadParams()
HOVER = hover_thrust(PARAMS)
MOMENTS = tuple(float(v) for v in force_moments(np.array(FORCE_MOMENT_THRUSTS), PARAMS))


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


def test_checks_are_re_exported():
    for name in ("check_hover_thrust", "check_force_moments", "check_rk4_order"):
        assert name in exercises.__all__ and getattr(exercises, name) is not None


# ---------------------------------------------------------------------------------------------
# Hover thrust
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("answer", [HOVER, round(HOVER, 3), round(HOVER, 2), np.float32(HOVER)])
def test_hover_thrust_right_answers_pass(answer):
    fb = check_hover_thrust(answer)
    assert isinstance(fb, Feedback) and fb.ok and bool(fb)
    assert fb.message == "Right."


@pytest.mark.parametrize(
    ("answer", "keyword"),
    [
        (4 * HOVER, "four rotors"),
        (2 * HOVER, "rotors"),
        (PARAMS.m / 4, "force"),
        (-HOVER, "positive"),
        (round(HOVER, 1), "Close"),
        (1.22, "Close"),
        (9.81, "acceleration"),
        (0, "accelerates"),
        (1, "accelerates"),
    ],
)
def test_hover_thrust_wrong_answers_get_a_hint_without_the_answer(answer, keyword):
    fb = check_hover_thrust(answer)
    assert not fb.ok and not bool(fb)
    assert fb.message.startswith("Not yet. Hint:")
    assert keyword in fb.message
    assert_hides(fb, HOVER)
    # The hint names the slip: never the formula, never the direction of the error.
    for giveaway in ("m g", "mg", "/ 4", "/4", "too ", "higher", "lower", "larger", "smaller"):
        assert giveaway not in fb.message


def test_hover_thrust_follows_the_one_tolerance_rule():
    assert exercises._feedback.RTOL == 5e-3
    assert check_hover_thrust(HOVER * (1 + 0.0049)).ok and check_hover_thrust(HOVER * 0.9951).ok
    assert not check_hover_thrust(HOVER * 1.0051).ok and not check_hover_thrust(HOVER * 0.9949)
    # 1.22 has three significant digits: the hint must not ask for more of them.
    assert "significant" not in check_hover_thrust(1.22).message


def test_hover_thrust_takes_ints_and_floats_alike():
    even = QuadParams(m=0.8, g=10.0)  # hover thrust 2 N exactly
    assert check_hover_thrust(2, even).ok and check_hover_thrust(2.0, even).ok
    assert check_hover_thrust(np.int64(2), even).ok
    assert not check_hover_thrust(1, even).ok


def test_hover_thrust_follows_the_given_parameters():
    heavy = QuadParams(m=1.0)
    assert check_hover_thrust(2 * HOVER, heavy).ok
    assert not check_hover_thrust(HOVER, heavy).ok


def test_placeholder_asks_to_fill_in():
    for fb in (check_hover_thrust(None), check_force_moments(None), check_rk4_order(None)):
        assert not fb.ok and "None" in fb.message


@pytest.mark.parametrize("answer", ["1.23", b"1", True, [1.2, 1.3], float("nan"), {}])
def test_hover_thrust_rejects_answers_of_the_wrong_kind(answer):
    with pytest.raises(ValueError, match="hover thrust"):
        check_hover_thrust(answer)


# ---------------------------------------------------------------------------------------------
# Force-moment map
# ---------------------------------------------------------------------------------------------


def test_force_moments_right_answers_pass():
    assert check_force_moments(MOMENTS).ok
    assert check_force_moments(np.array(MOMENTS)).ok
    assert check_force_moments([round(v, 4) for v in MOMENTS]).ok


def test_the_exercise_is_not_degenerate():
    # Every entry non-zero and distinct, so a sign slip or a swap is always caught.
    assert all(abs(v) > 1e-4 for v in MOMENTS)
    assert len({abs(v) for v in MOMENTS}) == 4


def test_force_moments_with_other_thrusts_and_parameters():
    a = (2.0, 0.5, 1.0, 3.0)
    p = QuadParams(arm=0.2, c_yaw=0.02)
    right = [float(v) for v in force_moments(np.array(a), p)]
    assert check_force_moments(right, thrusts=a, params=p).ok
    assert not check_force_moments(MOMENTS, thrusts=a, params=p).ok


def _with(index: int, value: float) -> list[float]:
    answer = list(MOMENTS)
    answer[index] = value
    return answer


f1, roll, pitch, yaw = MOMENTS
L, C = PARAMS.arm, PARAMS.c_yaw


def test_force_moments_follow_the_one_tolerance_rule():
    assert check_force_moments([v * 1.004 for v in MOMENTS]).ok
    assert not check_force_moments([v * (1.006 if i == 3 else 1) for i, v in enumerate(MOMENTS)])
    assert check_force_moments(FORCE_MOMENT_THRUSTS, thrusts=(1, 1, 1, 1), params=QuadParams(
        arm=0.25, c_yaw=0.01)) == check_force_moments(FORCE_MOMENT_THRUSTS, thrusts=(1, 1, 1, 1))


@pytest.mark.parametrize(
    ("answer", "keyword"),
    [
        (_with(0, f1 / 4), "mean"),
        (_with(1, -roll), "Roll has the wrong sign"),
        (_with(2, -pitch), "Pitch has the wrong sign"),
        (_with(1, roll / L), "lever arm"),
        (_with(2, pitch / L), "lever arm"),
        ([f1, pitch, roll, yaw], "swapped"),
        (_with(3, -yaw), "seed README"),
        (_with(3, yaw * 0.008 / C), "Kd"),
        (_with(3, yaw / C), "c_yaw"),
        (_with(3, 0.0), "term by term"),
        ([0.0, 0.0, 0.0, 0.0], "total thrust"),
    ],
)
def test_force_moments_wrong_answers_get_a_hint_without_the_answer(answer, keyword):
    fb = check_force_moments(answer)
    assert not fb.ok and fb.message.startswith("Not yet. Hint:")
    assert keyword in fb.message
    assert_hides(fb, *MOMENTS)
    assert "a1" not in fb.message and "a2 +" not in fb.message  # no formula of the map


def test_force_moments_hints_each_wrong_entry_only():
    fb = check_force_moments([f1, -roll, pitch, -yaw])
    assert "Roll" in fb.message and "Yaw" in fb.message
    assert "Pitch" not in fb.message and "total thrust" not in fb.message


@pytest.mark.parametrize("answer", ["7.5, 0.6, 0.4, 0.0", 7.5, [1.0, 2.0, 3.0], [1, 2, 3, "x"]])
def test_force_moments_rejects_answers_of_the_wrong_kind(answer):
    with pytest.raises(ValueError, match=r"answer|entry"):
        check_force_moments(answer)


def test_force_moments_rejects_bad_thrusts():
    with pytest.raises(ValueError, match="thrusts"):
        check_force_moments(MOMENTS, thrusts=(1.0, 2.0))


# ---------------------------------------------------------------------------------------------
# Order of RK4
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("answer", [4, 4.0, np.int64(4)])
def test_rk4_order_right_answers_pass(answer):
    assert check_rk4_order(answer).ok


@pytest.mark.parametrize(
    ("answer", "keyword"),
    [
        (1, "Euler"),
        (2, "midpoint"),
        (3, "Taylor"),
        (5, "single step"),
        (6, "Taylor"),
        (0, "positive"),
        (-4, "positive"),
        (3.9, "whole number"),
    ],
)
def test_rk4_order_wrong_answers_get_a_hint_without_the_answer(answer, keyword):
    fb = check_rk4_order(answer)
    assert not fb.ok and fb.message.startswith("Not yet. Hint:")
    assert keyword in fb.message
    text = fb.message.lower()
    assert "4" not in text and "four" not in text and "fourth" not in text
    # No direction: nothing says the answer is above or below the one given.
    for direction in ("better", "more terms", "loses", "one power", "higher", "lower"):
        assert direction not in text


@pytest.mark.parametrize("answer", ["4", True, [4], float("inf")])
def test_rk4_order_rejects_answers_of_the_wrong_kind(answer):
    with pytest.raises(ValueError, match="order"):
        check_rk4_order(answer)


# ---------------------------------------------------------------------------------------------
# Build it: the right-hand side
# ---------------------------------------------------------------------------------------------


def my_rhs(s, a, p, yaw=1.0, g_sign=-1.0, mass=True, small_angle=False, xyz=False,
           plus_frame=False, gyro=True, body_velocity=False, swap_inertia=False, g=None):
    """The 12-state model written from notebook 01's equations, with optional slips (``g``: a
    number typed in for params.g)."""
    import casadi as ca

    phi, th, psi, P, Q, R = s[3], s[4], s[5], s[9], s[10], s[11]
    c, sn = ca.cos, ca.sin
    f1 = a[0] + a[1] + a[2] + a[3]
    if plus_frame:
        tau_phi, tau_theta = p.arm * (a[1] - a[3]), p.arm * (a[2] - a[0])
    else:
        tau_phi = p.arm * (a[1] + a[2] - a[0] - a[3])
        tau_theta = p.arm * (a[2] + a[3] - a[0] - a[1])
    tau_psi = yaw * p.c_yaw * (a[0] - a[1] + a[2] - a[3])
    if xyz:  # third column of Rx(phi) Ry(theta) Rz(psi)
        zb = [sn(th), -sn(phi) * c(th), c(phi) * c(th)]
    else:
        zb = [c(phi) * sn(th) * c(psi) + sn(phi) * sn(psi),
              c(phi) * sn(th) * sn(psi) - sn(phi) * c(psi), c(phi) * c(th)]
    m = p.m if mass else 1.0
    acc = [zb[0] * f1 / m, zb[1] * f1 / m, zb[2] * f1 / m + g_sign * (p.g if g is None else g)]
    if small_angle:
        ang = [P, Q, R]
    else:
        ang = [P + (Q * sn(phi) + R * c(phi)) * ca.tan(th), Q * c(phi) - R * sn(phi),
               (Q * sn(phi) + R * c(phi)) / c(th)]
    ix, iy = (p.Iy, p.Ix) if swap_inertia else (p.Ix, p.Iy)
    k = 1.0 if gyro else 0.0
    rates = [(k * (p.Iy - p.Iz) * Q * R + tau_phi) / ix,
             (k * (p.Iz - p.Ix) * P * R + tau_theta) / iy,
             (k * (p.Ix - p.Iy) * P * Q + tau_psi) / p.Iz]
    vel = [s[6], s[7], s[8]]
    if body_velocity:  # the position's rate from body-frame velocities: R v
        from quadlab.dynamics import rotation_matrix

        vel = list(ca.vertsplit(rotation_matrix(phi, th, psi) @ ca.vertcat(*vel)))
    return ca.vertcat(*vel, *ang, *acc, *rates)


def numpy_rhs(s, a, p):
    """The same model with numpy only: it cannot take CasADi symbols."""
    if not isinstance(s, np.ndarray):
        raise TypeError("numbers only")
    return np.asarray(my_rhs(s, a, p)).ravel()


def symbols_only_rhs(s, a, p):
    import casadi as ca

    if not isinstance(s, ca.SX):
        raise TypeError("symbols only")
    return my_rhs(s, a, p)


@pytest.mark.parametrize("fn", [my_rhs, numpy_rhs, symbols_only_rhs])
def test_rhs_accepts_the_model_on_numbers_or_on_symbols(fn):
    fb = exercises.check_rhs(fn)
    assert fb.ok and fb.message == "Right."


@pytest.mark.parametrize(
    ("slip", "keyword"),
    [
        ({"yaw": -1.0}, "yaw moment has the seed code's sign"),
        ({"g_sign": 1.0}, "gravity has the wrong sign"),
        ({"mass": False}, "without the mass"),
        ({"small_angle": True}, "small-angle"),
        ({"xyz": True}, "XYZ"),
        ({"plus_frame": True}, "arm pattern"),
        ({"gyro": False}, "gyroscopic"),
        ({"body_velocity": True}, "world-frame"),
        ({"swap_inertia": True}, "own moment of inertia"),
    ],
)
def test_rhs_names_the_slip(slip, keyword):
    fb = exercises.check_rhs(lambda s, a, p: my_rhs(s, a, p, **slip))
    assert not fb.ok and fb.message.startswith("Not yet. Hint:")
    assert keyword in fb.message


def test_rhs_names_every_slip_of_a_function_with_several():
    fb = exercises.check_rhs(lambda s, a, p: my_rhs(s, a, p, yaw=-1.0, small_angle=True))
    assert "yaw moment has the seed code's sign" in fb.message and "small-angle" in fb.message
    assert "gravity" not in fb.message and "mass" not in fb.message


def test_the_other_vehicle_differs_in_every_parameter():
    other, default = exercises.model._OTHER_PARAMS, QuadParams()
    for field in dataclasses.fields(QuadParams):
        assert getattr(other, field.name) != getattr(default, field.name), field.name


def test_rhs_with_typed_in_numbers_or_an_unknown_error_gets_a_pointer():
    fb = exercises.check_rhs(lambda s, a, p: my_rhs(s, a, QuadParams()))
    assert not fb.ok and "typing numbers" in fb.message
    fb = exercises.check_rhs(lambda s, a, p: my_rhs(s, a, p, g=9.81))  # 9.81 for params.g
    assert not fb.ok and "typing numbers" in fb.message
    fb = exercises.check_rhs(lambda s, a, p: my_rhs(s, a, p) + np.eye(12)[8] * s[2])
    assert not fb.ok and "rows 6-8" in fb.message


@pytest.mark.parametrize(
    ("fn", "piece"),
    [
        (lambda s, a, p: make_dynamics(p)(s, a), "make_dynamics"),
        (lambda s, a, p: rhs(s, a, p), "rhs"),
        (lambda s, a, p: quadlab.dynamics.make_dynamics(p)(s, a), "make_dynamics"),
        (lambda s, a, p: my_rhs(s, a, p) * 0 + ca_vertcat(
            s[:3] * 0 + s[6:9], euler_rates_full(s[3], s[4], s[9], s[10], s[11]),
            my_rhs(s, a, p)[6:]), "euler_rates_full"),
    ],
    ids=["make_dynamics", "rhs", "module-attribute", "kinematics"],
)
def test_rhs_that_calls_the_package_gets_the_calls_quadlab_hint(fn, piece):
    fb = exercises.check_rhs(fn)
    assert not fb.ok and "calls quadlab's own" in fb.message and piece in fb.message
    # The package is whole again afterwards.
    assert quadlab.dynamics.make_dynamics is make_dynamics and quadlab.dynamics.rhs is rhs
    assert np.allclose(make_dynamics(PARAMS)(np.zeros(12), np.full(4, HOVER)).full()[8], 0)


def ca_vertcat(*parts):
    import casadi as ca

    return ca.vertcat(*parts)


@pytest.mark.parametrize(
    "slip",
    [{"yaw": -1.0}, {"g_sign": 1.0}, {"mass": False}, {"xyz": True}, {"small_angle": True},
     {"swap_inertia": True}, {"plus_frame": True}],
)
def test_rhs_hints_name_the_slip_not_the_formula(slip):
    fb = exercises.check_rhs(lambda s, a, p: my_rhs(s, a, p, **slip))
    for formula in ("a1 - a2", "= Rz", "R = ", "divide", "m g"):
        assert formula not in fb.message


def test_rhs_placeholders_and_broken_functions():
    assert "Replace None" in exercises.check_rhs(None).message
    assert "Replace None" in exercises.check_rhs(lambda s, a, p: None).message
    fb = exercises.check_rhs(lambda s, a, p: [0.0] * 11)
    assert not fb.ok and "12 derivatives" in fb.message
    fb = exercises.check_rhs(lambda s, a, p: 1 / 0)
    assert not fb.ok and "ZeroDivisionError" in fb.message
    with pytest.raises(ValueError, match="fn"):
        exercises.check_rhs(my_rhs(np.zeros(12), np.ones(4), PARAMS))
