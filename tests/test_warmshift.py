"""Tests of quadlab.warmshift: the warm start shifted by a control period on the time grid."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from quadlab import presets
from quadlab.dynamics import hover_state
from quadlab.grid import TimeGrid, with_grid
from quadlab.nmpc import NMPC, MPCSolution
from quadlab.params import MPCConfig, QuadParams
from quadlab.sizes import N_INPUTS, N_STATES
from quadlab.warmshift import PlanShift, advanced, locate

PARAMS = QuadParams()
REFINED = TimeGrid.refined(fine=0.02, n_fine=5, coarse=0.1, horizon=2.0)


def _by_hand(X, U, steps, tau):
    """The old plan at t_k + tau, node by node, by walking the grid: states linearly
    interpolated, thrusts piecewise constant, the last node and thrust past the end."""
    times = [0.0]
    for h in steps:
        times.append(times[-1] + h)
    N = len(steps)
    X_new, U_new = [], []
    for k in range(N + 1):
        q = times[k] + tau
        j = 0
        while j < N and times[j + 1] <= q + 1e-12:
            j += 1
        if j == N:
            X_new.append(X[N])
        else:
            w = (q - times[j]) / steps[j]
            X_new.append(X[j] + w * (X[j + 1] - X[j]))
        if k < N:
            U_new.append(U[min(j, N - 1)])
    return np.array(X_new), np.array(U_new)


def _random_plan(N, seed=0):
    rng = np.random.default_rng(seed)
    return rng.standard_normal((N + 1, N_STATES)), rng.uniform(0, 15, (N, N_INPUTS))


@pytest.mark.parametrize(("grid", "tau"), [
    (REFINED, 0.01), (REFINED, 0.02), (REFINED, 0.013), (TimeGrid.uniform(0.1, 20), 0.02),
    (TimeGrid.uniform(0.1, 20), 0.05), (TimeGrid((0.03, 0.07, 0.1, 0.2)), 0.03),
])
def test_the_fractional_shift_is_the_old_plan_at_the_new_node_times(grid, tau):
    config = with_grid(MPCConfig(), grid, control_period=tau)
    nlp = NMPC(PARAMS, config, solver=None).nlp
    shift = PlanShift.build(grid, tau, nlp.layout, nlp.glayout)
    X, U = _random_plan(grid.N)
    U_new, X_new = nlp.layout.unpack(shift.W(nlp.layout.pack(U, X)))
    X_hand, U_hand = _by_hand(X, U, grid.steps, tau)
    np.testing.assert_allclose(X_new, X_hand, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(U_new, U_hand)


def test_on_the_course_grid_it_is_the_one_node_shift_exactly():
    nlp = NMPC(PARAMS, MPCConfig(), solver=None).nlp
    shift = PlanShift.build(TimeGrid.uniform(0.1, 20), 0.1, nlp.layout, nlp.glayout)
    assert shift.one_node
    rng = np.random.default_rng(1)
    W, lam_x, lam_g = rng.standard_normal(nlp.n_w), rng.standard_normal(nlp.n_w), \
        rng.standard_normal(nlp.n_g)
    np.testing.assert_array_equal(shift.W(W), nlp.layout.shift(W))
    np.testing.assert_array_equal(shift.lam_x(lam_x), nlp.layout.shift(lam_x))
    np.testing.assert_array_equal(shift.lam_g(lam_g), nlp.glayout.shift(lam_g))
    # The general rule reaches the same map (all weights 0, nodes one on).
    np.testing.assert_array_equal(W[shift.lo], nlp.layout.shift(W))
    assert not np.any(shift.weight)


def test_multipliers_come_from_the_nearest_node():
    """tau = 0.3 h_0 keeps every node's multipliers, 0.7 h_0 takes the next node's on the fine
    part of the grid."""
    config = with_grid(MPCConfig(), REFINED, control_period=0.02)
    nlp = NMPC(PARAMS, config, solver=None).nlp
    lam = np.arange(nlp.n_w, dtype=float)
    s = nlp.layout.s
    near = PlanShift.build(REFINED, 0.006, nlp.layout, nlp.glayout).lam_x(lam)
    far = PlanShift.build(REFINED, 0.014, nlp.layout, nlp.glayout).lam_x(lam)
    np.testing.assert_array_equal(near[s[:5]], lam[s[:5]])
    np.testing.assert_array_equal(far[s[:5]], lam[s[1:6]])


def test_locate_finds_the_interval_and_fraction():
    t = np.array([0.0, 0.02, 0.04, 0.14, 0.24])
    j, w = locate(t, np.array([0.0, 0.01, 0.04, 0.09, 0.24, 0.3]))
    np.testing.assert_array_equal(j, [0, 0, 2, 2, 4, 4])
    np.testing.assert_allclose(w, [0.0, 0.5, 0.0, 0.5, 0.0, 0.0], atol=1e-12)


def test_the_symbolic_shift_is_the_numeric_one():
    """The RTI shifts inside its CasADi call: the same map as in Python."""
    config = with_grid(MPCConfig(), REFINED, control_period=0.01)
    nlp = NMPC(PARAMS, config, solver=None).nlp
    shift = PlanShift.build(REFINED, 0.01, nlp.layout, nlp.glayout)
    w = ca.MX.sym("w", nlp.n_w)
    f = ca.Function("shift", [w], [shift.symbolic(w)])
    W = np.random.default_rng(2).standard_normal(nlp.n_w)
    np.testing.assert_allclose(np.asarray(f(W)).ravel(), shift.W(W), rtol=0, atol=1e-14)


def test_the_rti_steps_from_its_plan_shifted_by_the_period():
    """A step of the RTI on the refined grid, re-solved every 10 ms, equals a solve from the
    Python shift of its last plan (the lean call shifts inside)."""
    config = with_grid(MPCConfig(), REFINED, control_period=0.01)
    rti = presets.build("rti", (), config=config)
    s0, target = hover_state(0.0, 0.0, 1.0), hover_state(0.5, 0.2, 1.2)
    first = rti.step(s0, target)
    warm = rti.next_warm_start(first)
    stepped = rti.step(s0 + 0.01, target)
    rti.reset()
    solved = rti.solve(s0 + 0.01, target, warm_start=warm)
    np.testing.assert_allclose(stepped.W, solved.W, rtol=0, atol=1e-9)
    assert rti.control_period == 0.01


@pytest.mark.parametrize(("grid", "tau"), [(REFINED, 0.02), (REFINED, 0.01),
                                           (TimeGrid.uniform(0.1, 20), 0.1)])
def test_a_plan_advanced_by_the_period_is_the_old_plan_later(grid, tau):
    """The shifted plan a fallback flies: one control period later on its grid."""
    config = with_grid(MPCConfig(), grid, control_period=tau)
    nlp = NMPC(PARAMS, config, solver=None).nlp
    X, U = _random_plan(grid.N, seed=4)
    W = nlp.layout.pack(U, X)
    plan = MPCSolution(U, X, 0.0, "ok", True, 1, 0.0, W, np.zeros(nlp.n_w), np.zeros(nlp.n_g),
                       nlp.layout, nlp.glayout)
    later = advanced(plan, config)
    X_hand, U_hand = _by_hand(X, U, grid.steps, tau)
    np.testing.assert_allclose(later.X, X_hand, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(later.U, U_hand)
    np.testing.assert_allclose(nlp.layout.unpack(later.W)[1], X_hand, rtol=0, atol=1e-12)
    assert later.law == "shifted" and later.age == 1
