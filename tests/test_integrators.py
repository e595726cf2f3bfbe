"""Tests of quadlab.integrators: orders of accuracy against independent references."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from quadlab.dynamics import hover_state, hover_thrust, make_dynamics
from quadlab.integrators import euler_step, make_euler, make_rk4, rk4_step
from quadlab.params import QuadParams

OMEGA = 2.0  # harmonic oscillator's angular frequency [rad/s]


def oscillator() -> ca.Function:
    """x'' = -omega^2 x + a: a forced harmonic oscillator, nothing to do with the quadcopter."""
    s, a = ca.SX.sym("s", 2), ca.SX.sym("a", 1)
    return ca.Function("osc", [s, a], [ca.vertcat(s[1], -(OMEGA**2) * s[0] + a)])


def oscillator_exact(s0, a: float, t: float) -> np.ndarray:
    x_eq = a / OMEGA**2
    c, sn = math.cos(OMEGA * t), math.sin(OMEGA * t)
    x = x_eq + (s0[0] - x_eq) * c + s0[1] / OMEGA * sn
    v = -(s0[0] - x_eq) * OMEGA * sn + s0[1] * c
    return np.array([x, v])


def integrate(F: ca.Function, s0, a, n: int) -> np.ndarray:
    """The state after n steps of F with a held constant."""
    a = np.atleast_1d(np.asarray(a, dtype=float))
    return F.mapaccum(n)(s0, np.tile(a[:, None], (1, n))).full()[:, -1]


# ---------------------------------------------------------------------------------------------
# The step functions on their own
# ---------------------------------------------------------------------------------------------


def test_steps_work_on_plain_numpy_callables():
    def f(s, a):
        return np.array([s[1], -(OMEGA**2) * s[0] + a])

    s0 = np.array([1.0, 0.0])
    dt = 0.01
    np.testing.assert_allclose(euler_step(f, s0, 0.0, dt), [1.0, -(OMEGA**2) * dt])
    np.testing.assert_allclose(rk4_step(f, s0, 0.0, dt), oscillator_exact(s0, 0.0, dt), atol=1e-11)


def test_rk4_step_matches_the_taylor_series_of_exp():
    """For s' = lam s one RK4 step multiplies by 1 + z + z^2/2 + z^3/6 + z^4/24, z = lam dt."""
    lam, dt = -1.7, 0.3
    z = lam * dt
    got = rk4_step(lambda s, a: lam * s, 1.0, None, dt)
    assert got == pytest.approx(1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24, rel=1e-15)
    assert euler_step(lambda s, a: lam * s, 1.0, None, dt) == pytest.approx(1 + z, rel=1e-15)


def test_rk4_is_exact_for_cubic_time_derivatives():
    """With time in the state (t' = 1, y' = t^3) RK4 is Simpson's rule: exact for cubics."""
    s, a = ca.SX.sym("s", 2), ca.SX.sym("a", 1)
    f = ca.Function("cubic", [s, a], [ca.vertcat(1, s[0] ** 3)])
    y = integrate(make_rk4(f, 0.25), [0.0, 0.0], 0.0, 8)
    np.testing.assert_allclose(y, [2.0, 2.0**4 / 4], rtol=1e-14)
    # Euler is exact only for constant derivatives.
    g = ca.Function("const", [s, a], [ca.vertcat(1, 3.0)])
    np.testing.assert_allclose(integrate(make_euler(g, 0.25), [0.0, 0.0], 0.0, 8), [2.0, 6.0])


def test_symbolic_and_numeric_steps_agree():
    f = oscillator()
    s, a = ca.SX.sym("s", 2), ca.SX.sym("a", 1)
    sym = ca.Function("step", [s, a], [rk4_step(f, s, a, 0.1)])
    s0 = np.array([0.3, -1.2])
    np.testing.assert_allclose(
        sym(s0, 0.5).full().ravel(), rk4_step(f, ca.DM(s0), 0.5, 0.1).full().ravel(), rtol=1e-15
    )
    np.testing.assert_allclose(make_rk4(f, 0.1)(s0, 0.5).full(), sym(s0, 0.5).full(), rtol=1e-14)


# ---------------------------------------------------------------------------------------------
# Orders of accuracy
# ---------------------------------------------------------------------------------------------


def error_ratios(make, f, s0, a, reference, dts=(0.04, 0.02, 0.01), t_end=1.0) -> np.ndarray:
    errors = []
    for dt in dts:
        n = round(t_end / dt)
        errors.append(np.abs(integrate(make(f, dt), s0, a, n) - reference).max())
    errors = np.array(errors)
    return errors[:-1] / errors[1:]


@pytest.mark.parametrize("s0", [(1.0, 0.0), (-0.5, 2.0)])
def test_orders_on_a_harmonic_oscillator(s0):
    a = 0.8
    exact = oscillator_exact(s0, a, 1.0)
    rk4 = error_ratios(make_rk4, oscillator(), s0, a, exact)
    euler = error_ratios(make_euler, oscillator(), s0, a, exact, dts=(0.004, 0.002, 0.001))
    assert np.all((12 < rk4) & (rk4 < 20)), rk4  # 2**4 = 16
    assert np.all((1.7 < euler) & (euler < 2.3)), euler  # 2**1 = 2


@pytest.fixture(scope="module")
def manoeuvre():
    """Roll and yaw together for 1 s from hover: gyroscopic coupling and large angles."""
    params = QuadParams()
    f = make_dynamics(params)
    a = hover_thrust(params) + 0.005 * np.array([-1, 1, 1, -1]) + 0.1 * np.array([1, -1, 1, -1])
    s0 = hover_state(z=1.0)
    sol = solve_ivp(
        lambda t, s: f(s, a).full().ravel(),
        (0.0, 1.0),
        s0,
        method="DOP853",
        rtol=1e-12,
        atol=1e-12,
    )
    assert sol.success
    reference = sol.y[:, -1]
    # The manoeuvre must be far from trivial: a large roll angle and a real yaw rate.
    assert abs(reference[3]) > 0.5 and abs(reference[11]) > 0.5
    return f, s0, a, reference


def test_rk4_is_fourth_order_on_the_quadcopter(manoeuvre):
    ratios = error_ratios(make_rk4, *manoeuvre)
    assert np.all((12 < ratios) & (ratios < 20)), ratios  # 2**4 = 16


def test_euler_is_first_order_on_the_quadcopter(manoeuvre):
    ratios = error_ratios(make_euler, *manoeuvre)
    assert np.all((1.7 < ratios) & (ratios < 2.3)), ratios  # 2**1 = 2


def test_rk4_beats_euler_by_orders_of_magnitude(manoeuvre):
    f, s0, a, reference = manoeuvre
    err_rk4 = np.abs(integrate(make_rk4(f, 0.01), s0, a, 100) - reference).max()
    err_euler = np.abs(integrate(make_euler(f, 0.01), s0, a, 100) - reference).max()
    assert err_rk4 < 1e-6 < 1e-2 < err_euler


# ---------------------------------------------------------------------------------------------
# Substeps and the Function interface
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("make", [make_rk4, make_euler])
@pytest.mark.parametrize("k", [1, 2, 5])
def test_substeps_equal_repeated_short_steps(make, k):
    f = make_dynamics()
    dt = 0.1
    rng = np.random.default_rng(k)
    s0 = rng.uniform(-0.5, 0.5, 12)
    a = rng.uniform(0.5, 2.0, 4)
    once = make(f, dt, substeps=k)(s0, a).full().ravel()
    short = make(f, dt / k)
    s = s0
    for _ in range(k):
        s = short(s, a).full().ravel()
    np.testing.assert_allclose(once, s, rtol=1e-13, atol=1e-13)


def test_substeps_reduce_the_error_like_a_shorter_step():
    f = oscillator()
    s0, a = (1.0, 0.0), 0.0
    exact = oscillator_exact(s0, a, 1.0)
    coarse = np.abs(integrate(make_rk4(f, 0.1), s0, a, 10) - exact).max()
    fine = np.abs(integrate(make_rk4(f, 0.1, substeps=2), s0, a, 10) - exact).max()
    assert 12 < coarse / fine < 20


def test_stepper_is_a_casadi_function_usable_symbolically():
    f = make_dynamics()
    F = make_rk4(f, 0.1, substeps=2)
    assert isinstance(F, ca.Function)
    assert F.size_in(0) == (12, 1) and F.size_in(1) == (4, 1) and F.size_out(0) == (12, 1)
    s, a = ca.MX.sym("s", 12), ca.MX.sym("a", 4)
    jac = ca.Function("J", [s, a], [ca.jacobian(F(s, a), a)])
    assert jac(hover_state(), np.full(4, hover_thrust())).shape == (12, 4)


def test_stepper_takes_the_input_size_from_f():
    f = make_dynamics(disturbance=True)
    F = make_rk4(f, 0.01)
    assert F.size_in(1) == (7, 1)
    u = np.concatenate([np.full(4, hover_thrust()), [0.0, 0.0, 0.0]])
    np.testing.assert_allclose(F(hover_state(), u).full().ravel(), hover_state(), atol=1e-12)


@pytest.mark.parametrize("make", [make_rk4, make_euler])
@pytest.mark.parametrize(
    ("dt", "rule"),
    [(0.0, "> 0"), (-0.1, "> 0"), (float("nan"), "finite"), ("0.1", "a real number")],
)
def test_integrators_reject_bad_dt(make, dt, rule):
    with pytest.raises(ValueError, match=rf"dt must be {rule}, got {dt!r}"):
        make(oscillator(), dt)


@pytest.mark.parametrize("make", [make_rk4, make_euler])
@pytest.mark.parametrize("substeps", [0, -2, 1.5, True, "2"])
def test_integrators_reject_bad_substeps(make, substeps):
    with pytest.raises(ValueError, match=r"substeps must be (an integer|>= 1), got"):
        make(oscillator(), 0.1, substeps=substeps)


@pytest.mark.parametrize("make", [make_rk4, make_euler])
def test_integrators_want_a_casadi_function(make):
    with pytest.raises(ValueError, match=r"casadi\.Function"):
        make(lambda s, a: s, 0.1)
