"""Tests of quadlab.safety: the supervisor, its retries and its fallback.

- :class:`SoftTwins`: a measured state far outside the state bounds goes straight to the
  soft-state twin, a failed hard solve to the soft-obstacle twin, and a soft-state plan that
  breaks a bound by more than s0 does (plus the allowance) is refused. The penalty is exact, so
  the twins fly the hard plan whenever one exists.
- :func:`translate`: a converged hard point carried into a soft twin is a KKT point of the twin
  (the gradient of its Lagrangian vanishes), and back.
- :class:`ShiftThenLQR`: the last good plan advanced for ``max_shifted`` samples, never into the
  floor, then the LQR at hover, whose rollout obeys the model and brakes.
- :class:`Rescue` and :class:`Supervisor`: the warm start follows the plan that flew, the laws
  are recorded, a reset forgets the flight; forced failures in closed loop never crash it.

Failures are real: a twin of the controller cut to one IPOPT iteration fails the samples
chosen (``Maximum_Iterations_Exceeded``), and an NLP from inside a buffer is infeasible.
"""

from __future__ import annotations

import logging
from dataclasses import replace

import casadi as ca
import numpy as np
import pytest
from hypothesis import assume, example, given, settings
from hypothesis import strategies as st

from quadlab.dynamics import (
    PHI,
    POS,
    VEL,
    VX,
    Z,
    hover_state,
    hover_thrust,
    make_dynamics,
    rotation_matrix,
)
from quadlab.estimation import steady_target
from quadlab.fallbacks import (
    Barrier,
    attitude_for,
    barrier_rows,
    clearance_derivatives,
    make,
    nearest_feasible,
)
from quadlab.integrators import make_rk4
from quadlab.nmpc import NMPC, MPCSolution, WarmStart, build_count
from quadlab.obstacles import Cylinder, clearance
from quadlab.ocp import ConstraintLayout, DecisionLayout, StageReference, shift_rows
from quadlab.params import MPCConfig, QuadParams
from quadlab.safety import (
    OUTAGE_STATUS,
    STATE_BOUND_TOLERANCE,
    STATE_SLACK_ALLOWANCE,
    Outage,
    Rescue,
    ShiftThenLQR,
    SoftTwins,
    Supervisor,
    bound_excess,
    carried_over,
    translate,
    usable,
)
from quadlab.scenarios import Scenario
from quadlab.simulate import Plant, Wind, closed_loop, make_plant_step

PARAMS = QuadParams()
CONFIG = MPCConfig()
SMALL = MPCConfig(N=10)
SOFT_STATES = MPCConfig(soft_states=True)
SOFT_BOTH = MPCConfig(soft_obstacles=True, soft_states=True)
A_HOVER = hover_thrust(PARAMS)
CUT = {"ipopt.max_iter": 1}  # IPOPT stops after one iteration: Maximum_Iterations_Exceeded
PILLAR = Cylinder(3.0, 3.0, 0.3, 0.0, 2.0)
# 0.04 m from the pillar's surface: outside the pillar, inside its 0.08 m buffer, at rest.
IN_BUFFER = hover_state(3.0 - 0.34, 3.0, 1.0)
BEYOND = hover_state(6.0, 3.5, 1.0)
START = hover_state(0.0, 0.0, 1.0)
NEAR = hover_state(1.0, 0.5, 1.5)
FAR = hover_state(4.0, 1.0, 1.5)
STEPS = Plant().steps_per_sample(CONFIG.dt)


def past_the_speed_bound(excess: float, at=None) -> np.ndarray:
    s = hover_state(1.0, 0.0, 1.0) if at is None else np.array(at, dtype=float)
    s[VX] = CONFIG.state_upper[VX] + excess
    return s


def assert_same_plan(a: MPCSolution, b: MPCSolution) -> None:
    """Bit for bit the same solve (the wall time and the totals of a retry aside)."""
    for name in ("U", "X", "W", "lam_x", "lam_g"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert (a.status, a.cost, a.max_slack) == (b.status, b.cost, b.max_slack)


def plant_sample(s: np.ndarray, a: np.ndarray) -> np.ndarray:
    """One controller sample of the plant with the thrust ``a`` held."""
    step = make_plant_step(Plant())
    for _ in range(STEPS):
        s = np.asarray(step(s, np.r_[a, 0.0, 0.0, 0.0])).ravel()
    return s


class Flaky:
    """A controller whose solves at chosen sample indices go to a crippled twin.

    The twin has the same NLP, so warm starts pass between the two unchanged. The count of
    samples restarts with each flight (``reset``).
    """

    def __init__(self, good: NMPC, bad: NMPC, fail_at=()) -> None:
        self.good, self.bad, self.fail_at = good, bad, set(fail_at)
        self.calls = 0

    @property
    def warm_start(self):
        return self.good.warm_start

    @warm_start.setter
    def warm_start(self, warm) -> None:
        self.good.warm_start = warm

    def solve(self, s0, reference, d=None, warm_start=None) -> MPCSolution:
        solver = self.bad if self.calls in self.fail_at else self.good
        self.calls += 1
        return solver.solve(s0, reference, d, warm_start)

    def step(self, s0, reference, d=None) -> MPCSolution:
        sol = self.solve(s0, reference, d, self.warm_start)
        self.warm_start = self.good.next_warm_start(sol)
        return sol

    def reset(self) -> None:
        self.good.reset()
        self.calls = 0

    def __getattr__(self, name):
        return getattr(self.good, name)


@pytest.fixture(scope="module")
def pillar() -> NMPC:
    """The default (hard) NMPC next to one pillar."""
    return NMPC(PARAMS, CONFIG, (PILLAR,))


@pytest.fixture(scope="module")
def ladder() -> SoftTwins:
    """The soft twins of ``pillar`` (built at their first use, then kept)."""
    return SoftTwins()


@pytest.fixture(scope="module")
def small() -> NMPC:
    return NMPC(PARAMS, SMALL)


@pytest.fixture(scope="module")
def small_cut() -> NMPC:
    """``small`` cut to one IPOPT iteration: every solve fails."""
    return NMPC(PARAMS, SMALL, solver_options=CUT)


# ---------------------------------------------------------------------------------------------
# What may fly
# ---------------------------------------------------------------------------------------------


def test_only_a_successful_finite_plan_is_usable(small):
    sol = small.solve(START, NEAR)
    assert sol.success and usable(sol)
    assert not usable(replace(sol, success=False))
    U = sol.U.copy()
    U[3, 1] = np.nan
    assert not usable(replace(sol, U=U))
    X = sol.X.copy()
    X[-1, Z] = np.inf
    assert not usable(replace(sol, X=X))


@settings(max_examples=60, deadline=None)
@given(index=st.integers(0, 11), excess=st.floats(1e-3, 10.0), upper=st.booleans(),
       inside=st.floats(0.0, 1.0))
def test_bound_excess_is_how_far_outside_the_bounds_a_state_lies(index, excess, upper, inside):
    lo, hi = np.array(CONFIG.state_lower), np.array(CONFIG.state_upper)
    s = lo + inside * (hi - lo)  # inside the bounds, on them at inside = 0 or 1
    assert bound_excess(CONFIG, s) == 0.0
    s[index] = hi[index] + excess if upper else lo[index] - excess
    assert bound_excess(CONFIG, s) == pytest.approx(excess, rel=1e-9)


# ---------------------------------------------------------------------------------------------
# The soft twins
# ---------------------------------------------------------------------------------------------


def test_the_ladder_softens_what_the_nlp_keeps_hard():
    def ladder_of(config, obstacles=(PILLAR,), **kwargs):
        return SoftTwins().ladder(NMPC(PARAMS, config, obstacles, solver=None, **kwargs))

    assert ladder_of(SMALL) == ("states", "obstacles")
    assert ladder_of(SMALL, ()) == ("states",)  # no obstacles to soften
    assert ladder_of(SMALL.with_(soft_states=True)) == ("obstacles",)
    assert ladder_of(SMALL.with_(soft_obstacles=True, soft_states=True)) == ()
    assert ladder_of(SMALL, layout="stagewise") == ()  # no slacks stage-wise


def test_the_twins_are_built_once_and_soften_states_then_obstacles_too():
    nmpc = NMPC(PARAMS, MPCConfig(N=5), (PILLAR,))
    twins = SoftTwins()
    builds = build_count()
    assert twins.build(nmpc) >= 0
    assert build_count() == builds + 2
    twins.build(nmpc)
    assert build_count() == builds + 2
    states, obstacles = (twins.twins[kind].nlp.layout for kind in ("states", "obstacles"))
    assert states.slack_state.shape == (5, 12) and states.slack_obs.size == 0
    assert obstacles.slack_state.shape == (5, 12) and obstacles.slack_obs.shape == (5, 1)


def test_a_state_just_past_a_bound_goes_to_the_hard_nlp(pillar, ladder):
    sol = Supervisor(pillar, ladder).solve(past_the_speed_bound(0.5 * STATE_BOUND_TOLERANCE),
                                           BEYOND)
    assert sol.success and sol.law == "nmpc" and sol.layout is pillar.nlp.layout


def test_a_state_far_past_a_bound_goes_to_the_soft_state_twin_without_a_hard_attempt(
    pillar, ladder
):
    start = past_the_speed_bound(0.5)  # the hard NLP cannot take it back in one interval
    assert not pillar.solve(start, BEYOND).success
    sol = Supervisor(pillar, ladder).solve(start, BEYOND)
    twin = ladder.twins["states"]
    again = twin.solve(start, BEYOND)
    assert sol.success and sol.law == "nmpc" and sol.layout is twin.nlp.layout
    assert_same_plan(sol, again)
    assert sol.iterations == again.iterations  # no hard attempt was made
    # Its plan brings the speed back under the bound within a tenth of a m/s by s_1: it
    # breaks no bound further than s0 does, and is accepted.
    assert 0.01 < sol.max_slack < bound_excess(CONFIG, start) + STATE_SLACK_ALLOWANCE


def test_a_failed_hard_solve_is_retried_with_soft_obstacles_on_the_same_sample(pillar):
    # Inside the buffer at rest: within the state bounds, so the failure is not the state's
    # doing, and the retry skips the soft-state twin.
    start = IN_BUFFER
    failed = pillar.solve(start, BEYOND)
    assert not failed.success
    twins = SoftTwins()
    sol = Supervisor(pillar, twins).solve(start, BEYOND)
    assert sol.success and sol.law == "nmpc-soft" and sol.max_slack > 1e-3
    # The retry is the soft-obstacle twin's NLP solved from the same cold guess, and the
    # result reports both attempts.
    assert list(twins.twins) == ["obstacles"]
    again = twins.twins["obstacles"].solve(start, BEYOND)
    assert_same_plan(sol, again)
    assert sol.iterations == failed.iterations + again.iterations


def test_a_soft_state_plan_that_breaks_the_bounds_further_is_refused(pillar, ladder):
    # Inside the buffer, rolled 0.015 rad past the tilt bound: keeping the pillar hard costs
    # a plan that breaks the state bounds by far more than s0 does, so the soft-obstacle twin
    # flies instead and eases out of the buffer.
    start = IN_BUFFER.copy()
    start[PHI] = CONFIG.state_upper[PHI] + 0.015
    sol = Supervisor(pillar, ladder).solve(start, BEYOND)
    greedy = ladder.twins["states"].solve(start, BEYOND)
    assert greedy.success and greedy.max_slack > 0.015 + STATE_SLACK_ALLOWANCE
    assert sol.success and sol.law == "nmpc-soft" and sol.layout is not greedy.layout
    assert sol.max_slack < greedy.max_slack
    assert sol.iterations > greedy.iterations  # both attempts are counted


def test_with_s0_bounded_no_twin_can_help_and_none_is_tried():
    nmpc = NMPC(PARAMS, SMALL.with_(bound_s0=True))
    twins = SoftTwins()
    sol = Supervisor(nmpc, twins).solve(past_the_speed_bound(0.05), NEAR)
    assert not sol.success and sol.status == "Infeasible_Problem_Detected"
    assert twins.twins == {}


def test_the_twins_fly_the_weights_of_a_retune():
    start = past_the_speed_bound(0.5)
    safe = Supervisor(NMPC(PARAMS, SMALL), SoftTwins())
    before = safe.solve(start, NEAR)
    stiff = (60.0,) * 12
    safe.retune(q_diag=stiff)
    assert safe.config.q_diag == stiff  # the supervisor's config is the controller's
    after = safe.solve(start, NEAR)
    fresh = NMPC(PARAMS, SMALL.with_(soft_states=True, q_diag=stiff)).solve(start, NEAR)
    assert after.success and fresh.success
    np.testing.assert_allclose(after.U, fresh.U, rtol=0, atol=1e-9)
    assert not np.allclose(after.U, before.U, atol=1e-3)


# ---------------------------------------------------------------------------------------------
# translate: primal-dual points between the twins
# ---------------------------------------------------------------------------------------------


def lagrangian_gradient(nmpc: NMPC, W, P, lam_x, lam_g) -> np.ndarray:
    """grad_W (f + lam_g' g) + lam_x of the NMPC's NLP: zero at a KKT point (CasADi's sign
    convention for the multipliers)."""
    x, p, f, g = (nmpc.nlp.problem[k] for k in ("x", "p", "f", "g"))
    mu = ca.SX.sym("mu", g.numel())
    grad = ca.Function("grad_L", [x, p, mu], [ca.gradient(f + ca.dot(mu, g), x)])
    return np.asarray(grad(W, P, lam_g)).ravel() + lam_x


@pytest.fixture(scope="module")
def converged_hard(pillar):
    """A tightly converged hard plan that presses on the pillar and on the speed bound."""
    tight = NMPC(PARAMS, CONFIG, (PILLAR,), solver_options={"ipopt.tol": 1e-10})
    start = hover_state(1.5, 2.9, 1.0)
    sol = tight.solve(start, BEYOND)
    assert sol.success
    assert np.abs(sol.lam_x[tight.nlp.layout.s[1:]]).max() > 1.0
    assert np.abs(sol.lam_g[tight.nlp.glayout.obstacles]).max() > 1.0
    return tight, start, sol


@pytest.mark.parametrize("soft_config", [SOFT_STATES, SOFT_BOTH], ids=["states", "both"])
def test_a_converged_hard_point_translated_is_a_kkt_point_of_the_soft_twin(converged_hard,
                                                                           soft_config):
    hard, start, sol = converged_hard
    soft = NMPC(PARAMS, soft_config, (PILLAR,), solver=None)
    P_hard, P_soft = (c.parameters(start, BEYOND) for c in (hard, soft))
    scale = 1e-6 * max(1.0, np.abs(sol.lam_g).max())
    assert np.abs(lagrangian_gradient(hard, sol.W, P_hard, sol.lam_x, sol.lam_g)).max() < scale
    hard_side = (hard.nlp.layout, hard.nlp.glayout)
    soft_side = (soft.nlp.layout, soft.nlp.glayout)
    rho = soft_config.soft_penalty
    W, lam_x, lam_g = translate(sol.W, sol.lam_x, sol.lam_g, hard_side, soft_side, rho)
    # Stationary in the soft NLP too, its slacks included (their multipliers are -(rho-|m|)).
    assert np.abs(lagrangian_gradient(soft, W, P_soft, lam_x, lam_g)).max() < scale
    lay = soft.nlp.layout
    np.testing.assert_array_equal(W[lay.slacks], 0.0)
    assert np.all(lam_x[lay.slacks] < 0)  # every slack sits on its bound sigma >= 0
    # And back: the hard point, exactly.
    back = translate(W, lam_x, lam_g, soft_side, hard_side, rho)
    for got, want in zip(back, (sol.W, sol.lam_x, sol.lam_g), strict=True):
        np.testing.assert_array_equal(got, want)


@settings(max_examples=40, deadline=None)
@given(N=st.integers(1, 6), n_obs=st.integers(0, 3), soft_obstacles=st.booleans(),
       soft_states=st.booleans(), seed=st.integers(0, 2**32 - 1))
def test_translate_to_a_twin_and_back_is_the_identity(N, n_obs, soft_obstacles, soft_states,
                                                      seed):
    hard = (DecisionLayout.build(N, n_obs), ConstraintLayout.build(N, n_obs))
    soft = (DecisionLayout.build(N, n_obs, soft_obstacles, soft_states=soft_states),
            ConstraintLayout.build(N, n_obs, state_rows=soft_states))
    rng = np.random.default_rng(seed)
    point = (rng.standard_normal(hard[0].size), rng.standard_normal(hard[0].size),
             rng.standard_normal(hard[1].size))
    there = translate(*point, hard, soft, 1e4)
    assert [v.size for v in there] == [soft[0].size, soft[0].size, soft[1].size]
    # The plan carries over unchanged.
    for a, b in zip(hard[0].unpack(point[0]), soft[0].unpack(there[0]), strict=True):
        np.testing.assert_array_equal(a, b)
    for got, want in zip(translate(*there, soft, hard, 1e4), point, strict=True):
        np.testing.assert_array_equal(got, want)


def test_a_plan_carries_over_into_another_layout(pillar, ladder):
    start = past_the_speed_bound(0.5)
    twin_plan = Supervisor(pillar, ladder).solve(start, BEYOND)
    assert twin_plan.layout is not pillar.nlp.layout
    warm = carried_over(twin_plan, pillar.nlp, CONFIG.soft_penalty)
    assert warm.W.size == pillar.nlp.n_w and warm.lam_g.size == pillar.nlp.n_g
    U, X = pillar.nlp.layout.unpack(warm.W)
    np.testing.assert_array_equal(U, twin_plan.U)
    np.testing.assert_array_equal(X, twin_plan.X)
    # An LQR rollout has no multipliers to carry.
    lqr = ShiftThenLQR().plan(pillar, None, START, None, NEAR)
    warm = carried_over(lqr, ladder.twins["states"].nlp, CONFIG.soft_penalty)
    assert warm.lam_x is None and warm.lam_g is None
    np.testing.assert_array_equal(ladder.twins["states"].nlp.layout.unpack(warm.W)[0], lqr.U)


# ---------------------------------------------------------------------------------------------
# The fallback: the shifted plan, then the LQR
# ---------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def model_step():
    """The prediction model's RK4 step ``(s, [a; d]) -> s_next``, built here."""
    return make_rk4(make_dynamics(PARAMS, disturbance=True), SMALL.dt)


def assert_rollout_of_the_model(plan: MPCSolution, step, d=(0.0, 0.0, 0.0)) -> None:
    for k in range(len(plan.U)):
        expected = np.asarray(step(plan.X[k], np.r_[plan.U[k], d])).ravel()
        np.testing.assert_allclose(plan.X[k + 1], expected, rtol=0, atol=1e-12)


@pytest.mark.parametrize("max_shifted", [0, 1, 3])
def test_the_shifted_plan_flies_for_max_shifted_samples_then_the_lqr(small, max_shifted):
    fallback = ShiftThenLQR(max_shifted)
    plan = small.solve(START, NEAR)
    for age in range(1, max_shifted + 1):
        previous, plan = plan, fallback.plan(small, plan, plan.X[1], None, NEAR)
        assert plan.law == "shifted" and plan.age == age
        np.testing.assert_array_equal(plan.U, shift_rows(previous.U))
        np.testing.assert_array_equal(plan.X, shift_rows(previous.X))
    assert fallback.plan(small, plan, plan.X[1], None, NEAR).law == "lqr"


def test_a_shifted_plan_never_flies_into_the_floor(small):
    plan = small.solve(START, NEAR)
    sinking = plan.X.copy()
    sinking[-3:, Z] = -0.1  # a plan whose tail lies under the floor
    s0 = plan.X[1]
    lqr = ShiftThenLQR(3).plan(small, replace(plan, X=sinking), s0, None, NEAR)
    assert lqr.law == "lqr"
    # Nor does the LQR follow it down: it holds where it took over.
    assert lqr.X[:, Z].min() > s0[Z] - 0.05


def test_without_a_plan_the_lqr_holds_the_state_at_rest(small, model_step):
    s0 = hover_state(1.0, -2.0, 0.7)
    plan = ShiftThenLQR(3).plan(small, None, s0, None, NEAR)
    assert plan.law == "lqr" and not plan.success and np.isnan(plan.cost)
    # At rest at the hold point the LQR commands its trim, hover thrust, and nothing moves.
    np.testing.assert_allclose(plan.U, A_HOVER, rtol=0, atol=1e-9)
    np.testing.assert_allclose(plan.X, np.tile(s0, (SMALL.N + 1, 1)), rtol=0, atol=1e-9)
    U, X = small.nlp.layout.unpack(plan.W)
    np.testing.assert_array_equal(U, plan.U)
    np.testing.assert_array_equal(X, plan.X)


def test_the_lqr_holds_the_steady_state_under_a_disturbance(small, model_step):
    # Its trim is the reference's steady thrust, its hold point the steady tilt: under the
    # force d the steady state stays put.
    d = np.array([0.4, -0.3, -0.5])
    s_st, a_st = steady_target(hover_state(1.0, 1.0, 1.5), d, PARAMS)
    plan = ShiftThenLQR(3).plan(small, None, s_st, d, StageReference(s_st, a_st))
    assert_rollout_of_the_model(plan, model_step, d)
    np.testing.assert_allclose(plan.U, np.tile(a_st, (SMALL.N, 1)), rtol=0, atol=1e-9)
    np.testing.assert_allclose(plan.X, np.tile(s_st, (SMALL.N + 1, 1)), rtol=0, atol=1e-9)


def test_the_lqr_brakes_a_moving_vehicle_where_it_took_over(small, model_step):
    s = hover_state(0.5, 0.2, 1.0)
    s[VX], s[PHI] = 0.8, 0.05
    plan = ShiftThenLQR(3).plan(small, None, s, None, NEAR)
    assert plan.law == "lqr"
    assert_rollout_of_the_model(plan, model_step)
    assert np.all((plan.U >= SMALL.thrust_min) & (plan.U <= SMALL.thrust_max))
    assert not np.allclose(plan.U[0], A_HOVER, atol=0.01)
    assert np.linalg.norm(plan.X[-1][VEL]) < 0.5 * np.linalg.norm(s[VEL])
    assert np.linalg.norm(plan.X[-1][POS] - s[POS]) < 0.4


def test_the_lqr_follows_what_is_left_of_the_last_good_plan(small, model_step):
    good = small.solve(START, FAR)
    s0 = good.X[1]
    plan = ShiftThenLQR(0).plan(small, good, s0, None, FAR)
    assert plan.law == "lqr"
    assert_rollout_of_the_model(plan, model_step)
    # The plan's nodes obey the model, so the LQR, aiming at each node with the plan's own
    # thrust as its trim, flies them exactly while the plan has nodes left; then it makes for
    # the plan's last node, to rest there.
    track = good.advanced()
    N = SMALL.N
    np.testing.assert_allclose(plan.X[:N], track.X[:N], rtol=0, atol=1e-9)
    np.testing.assert_allclose(plan.U[:N - 1], track.U[:N - 1], rtol=0, atol=1e-9)
    assert np.linalg.norm(plan.X[N][VEL]) < np.linalg.norm(plan.X[N - 1][VEL])


def test_the_hold_point_stays_where_the_lqr_took_over_until_a_reset(small):
    fallback = ShiftThenLQR(3)
    first = hover_state(0.0, 0.0, 1.0)
    plan = fallback.plan(small, None, first, None, NEAR)
    moved = hover_state(0.5, 0.0, 1.0)
    again = fallback.plan(small, plan, moved, None, NEAR)
    # The second LQR sample heads back to the first hold point, not to where it now is.
    assert again.law == "lqr"
    assert np.linalg.norm(again.X[-1][POS] - first[POS]) < 0.8 * np.linalg.norm(
        moved[POS] - first[POS])
    fallback.reset()
    fresh = fallback.plan(small, again, moved, None, NEAR)
    np.testing.assert_allclose(fresh.X, np.tile(moved, (SMALL.N + 1, 1)), rtol=0, atol=1e-9)


def test_max_shifted_is_a_count():
    for bad in (-1, 1.5, "3"):
        with pytest.raises(ValueError, match=rf"max_shifted must be .*got {bad!r}"):
            ShiftThenLQR(bad)


# ---------------------------------------------------------------------------------------------
# The rescue
# ---------------------------------------------------------------------------------------------


def test_the_rescue_solves_the_samples_the_fast_controller_fails(small, small_cut):
    sol = Supervisor(small_cut, Rescue(small)).solve(START, FAR)
    own = small.solve(START, FAR)
    assert sol.success and sol.law == "nmpc"
    assert_same_plan(sol, own)
    assert sol.iterations == 1 + own.iterations  # the failed attempt and the rescue's
    # From a guess: the rescue starts from the failed controller's guess, primal only.
    guess = own.shifted()
    s = plant_sample(START, own.U[0])
    warm = Supervisor(small_cut, Rescue(small)).solve(s, FAR, warm_start=guess)
    assert_same_plan(warm, small.solve(s, FAR, warm_start=WarmStart(guess.W)))


def test_the_rescue_is_not_asked_when_the_controller_succeeds(small, small_cut):
    sol = Supervisor(small, Rescue(small_cut)).solve(START, NEAR)
    own = small.solve(START, NEAR)
    assert_same_plan(sol, own)
    assert sol.iterations == own.iterations


def test_the_rescue_takes_the_guess_across_layouts(small):
    fast = NMPC(PARAMS, SMALL, layout="stagewise", solver_options=CUT)
    guess = small.solve(START, FAR)
    W = fast.nlp.layout.pack(*small.nlp.layout.unpack(guess.shifted().W))
    s = plant_sample(START, guess.U[0])
    sol = Supervisor(fast, Rescue(small)).solve(s, FAR, warm_start=WarmStart(W))
    assert sol.success and sol.layout is small.nlp.layout
    np.testing.assert_allclose(sol.U, small.solve(s, FAR).U, atol=1e-4)


# ---------------------------------------------------------------------------------------------
# The supervisor
# ---------------------------------------------------------------------------------------------


def test_the_supervisor_has_the_controllers_interface(small):
    safe = Supervisor(small, SoftTwins(), ShiftThenLQR(3))
    for name in ("N", "dt", "params", "config", "nlp", "obstacles", "solver_options"):
        assert getattr(safe, name) is getattr(small, name), name
    with pytest.raises(AttributeError):
        _ = safe.no_such_attribute


def test_without_failures_the_supervised_steps_are_the_controllers(small):
    safe = Supervisor(NMPC(PARAMS, SMALL), SoftTwins(), ShiftThenLQR(3))
    small.reset()
    safe.reset()
    s = START
    for _ in range(3):
        a, b = small.step(s, FAR), safe.step(s, FAR)
        assert_same_plan(a, b)
        assert b.law == "nmpc" and a.iterations == b.iterations
        np.testing.assert_array_equal(small.warm_start.W, safe.controller.warm_start.W)
        s = plant_sample(s, a.U[0])
    small.reset()


def test_a_failed_sample_flies_the_fallback_and_the_warm_start_follows_it(small, small_cut):
    flaky = Flaky(small, small_cut, fail_at={1})
    safe = Supervisor(flaky, None, ShiftThenLQR(3))
    safe.reset()
    first = safe.step(START, FAR)
    s = plant_sample(START, first.U[0])
    plan = safe.step(s, FAR)
    failed = small_cut.solve(s, FAR, warm_start=first.shifted())
    # The shifted plan flies, reporting the failed solve.
    assert plan.law == "shifted" and not plan.success
    assert (plan.status, plan.iterations, plan.cost) == (failed.status, 1, failed.cost)
    np.testing.assert_array_equal(plan.U, shift_rows(first.U))
    # The next solve starts from the plan that flew, as it is: not shifted a second time.
    warm = flaky.warm_start
    for name in ("W", "lam_x", "lam_g"):
        np.testing.assert_array_equal(getattr(warm, name), getattr(plan, name))
    s = plant_sample(s, plan.U[0])
    back = safe.step(s, FAR)
    assert back.success and back.law == "nmpc"
    assert_same_plan(back, small.solve(s, FAR, warm_start=WarmStart(plan.W, plan.lam_x,
                                                                    plan.lam_g)))


def test_after_an_lqr_sample_the_warm_start_is_its_rollout_without_multipliers(small_cut):
    safe = Supervisor(small_cut, None, ShiftThenLQR(3))
    safe.reset()
    plan = safe.step(START, NEAR)
    assert plan.law == "lqr" and plan.status == "Maximum_Iterations_Exceeded"
    warm = small_cut.warm_start
    assert warm.lam_x is None and warm.lam_g is None
    U, X = small_cut.nlp.layout.unpack(warm.W)
    np.testing.assert_array_equal(U, plan.U)
    np.testing.assert_array_equal(X, plan.X)


def test_after_a_twin_flies_the_warm_start_is_in_the_controllers_layout(pillar, ladder):
    safe = Supervisor(pillar, ladder, ShiftThenLQR(3))
    safe.reset()
    plan = safe.step(past_the_speed_bound(0.5), BEYOND)
    assert plan.success and plan.layout is ladder.twins["states"].nlp.layout
    warm = pillar.warm_start
    assert warm.W.size == pillar.nlp.n_w and warm.lam_x is not None
    assert warm.lam_g.size == pillar.nlp.n_g
    np.testing.assert_array_equal(pillar.nlp.layout.unpack(warm.W)[0], shift_rows(plan.U))
    safe.reset()


def test_without_a_fallback_the_failed_plan_flies_and_solve_never_falls_back(small, small_cut):
    small_cut.reset()
    plan = Supervisor(small_cut).step(START, NEAR)
    assert not plan.success and plan.law == "nmpc"
    safe = Supervisor(small_cut, None, ShiftThenLQR(3))
    sol = safe.solve(START, NEAR)
    assert not sol.success and sol.law == "nmpc"


def test_a_reset_starts_the_next_flight_cold_and_forgets_the_last_plan(small, small_cut):
    flaky = Flaky(small, small_cut, fail_at={1})
    safe = Supervisor(flaky, None, ShiftThenLQR(3))
    safe.reset()
    safe.step(START, FAR)
    assert small.warm_start is not None
    safe.reset()
    assert small.warm_start is None
    # A failure on the next flight's first sample: had the last flight's plan been kept,
    # it would fly shifted; the LQR flies instead.
    flaky.fail_at = {0}
    assert safe.step(START, FAR).law == "lqr"
    safe.reset()


# ---------------------------------------------------------------------------------------------
# Forced failures in closed loop
# ---------------------------------------------------------------------------------------------

PAST_A_PILLAR = Scenario("past-a-pillar", (Cylinder(1.5, 0.4, 0.3, 0.0, 2.0),),
                         hover_state(0.0, 0.0, 1.0), hover_state(3.0, 0.5, 1.0), 1.5)
"""A short flight past a pillar, airborne from the start: the floor plays no part."""


@pytest.fixture(scope="module")
def pillar_pair():
    """The NMPC of PAST_A_PILLAR and its twin cut to one iteration."""
    obstacles = PAST_A_PILLAR.obstacles
    return NMPC(PARAMS, CONFIG, obstacles), NMPC(PARAMS, CONFIG, obstacles, solver_options=CUT)


@given(fail_at=st.sets(st.integers(0, 14), max_size=5))
# No plan at the first sample (the LQR), then four failures in a row (three shifted, the LQR).
@example(fail_at={0, 5, 6, 7, 8})
@settings(max_examples=3, deadline=None, derandomize=True)
def test_forced_failures_in_closed_loop_fly_the_fallback_and_recover(pillar_pair, fail_at):
    good, bad = pillar_pair
    result = closed_loop(Supervisor(Flaky(good, bad, fail_at), None, ShiftThenLQR(3)),
                         PAST_A_PILLAR)
    M = len(result.solve_t)
    assert M == 15 and result.ending == "completed"
    for name in ("states", "controls", "predictions", "planned_controls"):
        assert np.all(np.isfinite(getattr(result, name))), name
    failed = np.flatnonzero(~result.success)
    assert failed.tolist() == sorted(fail_at)
    assert result.failures() == ({"Maximum_Iterations_Exceeded": len(fail_at)} if fail_at
                                 else {})
    assert np.array_equal(result.fallback, ~result.success)
    # The plant flew each sample's logged plan: its first thrust, held for the sample. A
    # failed solve never flies: the previous plan's next thrust while that plan is at most
    # three samples old, else the LQR's rollout from the state planned from.
    np.testing.assert_array_equal(result.controls[:-1],
                                  np.repeat(result.planned_controls[:, 0], STEPS, 0))
    age = None  # samples since the plan now flying was solved; None for no plan to shift
    for i in range(M):
        if i not in fail_at:
            assert result.law[i] == "nmpc"
            age = 0
            continue
        expected = "shifted" if age is not None and age < 3 else "lqr"
        assert result.law[i] == expected, (i, result.law.tolist())
        if expected == "shifted":
            np.testing.assert_array_equal(result.planned_controls[i],
                                          shift_rows(result.planned_controls[i - 1]))
            age += 1
        else:
            np.testing.assert_array_equal(result.predictions[i][0], result.measured[i])
            age = None
    summary = result.summary()
    assert summary.n_fallbacks == len(fail_at) and not summary.collided and not summary.lost


def test_a_flight_where_every_solve_fails_holds_its_start(pillar_pair, caplog):
    _, bad = pillar_pair
    with caplog.at_level(logging.WARNING, logger="quadlab.safety"):
        result = closed_loop(Supervisor(bad, None, ShiftThenLQR(3)), PAST_A_PILLAR, t_end=0.5)
    assert not result.success.any() and result.law.tolist() == ["lqr"] * 5
    assert result.ending == "completed" and not result.summary().crashed
    # Never a plan to advance: the LQR holds the vehicle where it was.
    np.testing.assert_allclose(result.states, np.tile(PAST_A_PILLAR.start, (51, 1)), atol=1e-9)
    assert sum("flying the lqr fallback" in r.getMessage() for r in caplog.records) == 5


def test_the_soft_twin_rescues_a_failed_sample_in_closed_loop(pillar_pair):
    good, bad = pillar_pair
    safe = Supervisor(Flaky(good, bad, {3}), SoftTwins(), ShiftThenLQR(3))
    result = closed_loop(safe, PAST_A_PILLAR, t_end=0.6)
    assert result.success.all() and not result.fallback.any()
    assert result.law.tolist() == ["nmpc"] * 3 + ["nmpc-soft"] + ["nmpc"] * 2
    # The failed attempt's iteration counts towards the sample.
    assert result.iterations[3] > 1 and result.max_slack[3] < 1e-6  # the penalty is exact


def test_a_flight_from_inside_a_buffer_eases_out_on_the_soft_obstacle_twin(pillar, ladder):
    # The scenario itself must accept a start within the buffer: give it none.
    sc = Scenario("pushed", (PILLAR,), IN_BUFFER, BEYOND, 2.0, buffer_xy=0.0, buffer_z=0.0)
    result = closed_loop(Supervisor(pillar, ladder, ShiftThenLQR(3)), sc, t_end=1.0)
    assert result.success.all() and not result.fallback.any()
    # The first plan pays for the buffer in its slack; once out, the hard NLP flies again.
    assert result.law[0] == "nmpc-soft" and result.max_slack[0] > 1e-3
    assert set(result.law[1:]) == {"nmpc"} and np.all(result.max_slack[1:] < 1e-6)
    clearance = result.clearance()
    assert np.all(clearance > 0) and clearance[-1] > CONFIG.buffer_xy


@pytest.fixture(scope="module")
def windy():
    """An open flight under a steady 1 N wind along +x that pushes the plant past the speed
    bound 0.3 s in, and the NMPC that flies it."""
    sc = Scenario("open", (), hover_state(0, 0, 0), hover_state(6, 6, 2), 10.0)
    return sc, Plant(wind=Wind(mean=(1.0, 0.0, 0.0))), NMPC(PARAMS, CONFIG)


def test_the_soft_state_twin_keeps_every_sample_solved_under_wind(windy):
    sc, plant, nmpc = windy
    result = closed_loop(Supervisor(nmpc, SoftTwins(), ShiftThenLQR(3)), sc, plant, t_end=1.0)
    assert result.success.all() and set(result.law) == {"nmpc"}
    # The wind pushes the plant past the 2 m/s bound; the twin's slack absorbs it.
    assert np.abs(result.states[:, VEL]).max() > CONFIG.state_upper[VX]
    assert result.max_slack.max() > 0.01
    assert not result.summary().lost


def test_without_the_twins_the_same_wind_makes_the_nlp_infeasible(windy):
    # The hard NLP cannot take the overshoot back in one interval: infeasible from 0.3 s on,
    # and the fallback flies: three shifted samples, then the LQR.
    sc, plant, nmpc = windy
    result = closed_loop(Supervisor(nmpc, None, ShiftThenLQR(3)), sc, plant, t_end=0.7)
    failed = np.flatnonzero(~result.success)
    assert failed.tolist() == [3, 4, 5, 6]
    assert set(result.status[failed]) == {"Infeasible_Problem_Detected"}
    assert result.law[3:].tolist() == ["shifted"] * 3 + ["lqr"]
    assert not result.summary().lost


# ---------------------------------------------------------------------------------------------
# Forced outages
# ---------------------------------------------------------------------------------------------


class Counted:
    """A controller that counts the solves it is asked for."""

    def __init__(self, inner: NMPC) -> None:
        self.inner, self.calls = inner, 0

    def solve(self, *args, **kwargs) -> MPCSolution:
        self.calls += 1
        return self.inner.solve(*args, **kwargs)

    def __getattr__(self, name):
        return getattr(self.inner, name)

    def __setattr__(self, name, value) -> None:
        if name in ("inner", "calls"):
            object.__setattr__(self, name, value)
        else:
            setattr(self.inner, name, value)


@pytest.mark.parametrize(("start", "duration"), [(0, 2), (3, 4), (6, 0)])
def test_an_outage_fails_exactly_its_samples_without_calling_the_solver(pillar_pair, start,
                                                                         duration):
    good, _ = pillar_pair
    counted = Counted(good)
    outage = Outage(SoftTwins(), start=start, duration=duration)
    result = closed_loop(Supervisor(counted, outage, ShiftThenLQR(3)), PAST_A_PILLAR, t_end=1.0)
    out = list(range(start, start + duration))
    assert np.flatnonzero(~result.success).tolist() == out == list(outage.samples)
    assert set(result.status[out]) <= {OUTAGE_STATUS}
    assert np.all(result.iterations[out] == 0) and np.all(result.solve_time[out] == 0.0)
    assert np.all(result.fallback[out]) and not result.fallback[~np.isin(
        np.arange(len(result.law)), out)].any()
    # Every other sample is solved (once: no failure, so no retry), the outage's never.
    assert counted.calls == len(result.solve_t) - duration
    # A second flight counts its samples from 0 again.
    again = closed_loop(Supervisor(counted, outage, ShiftThenLQR(3)), PAST_A_PILLAR, t_end=1.0)
    assert np.flatnonzero(~again.success).tolist() == out


def test_a_seeded_outage_starts_in_its_window_the_same_for_the_same_seed():
    starts = {Outage.seeded(None, 5, 10, 30, seed).start for seed in range(200)}
    assert min(starts) == 10 and max(starts) == 30  # both ends can be drawn
    assert Outage.seeded(None, 5, 10, 30, 7).start == Outage.seeded(SoftTwins(), 5, 10, 30,
                                                                     7).start
    rng = np.random.default_rng(7)
    assert Outage.seeded(None, 5, 10, 30, 7).start == rng.integers(10, 31)


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"start": -1}, r"Outage.start must be .*got -1"),
    ({"duration": 1.5}, r"Outage.duration must be .*got 1.5"),
])
def test_an_outage_refuses_a_bad_sample(kwargs, match):
    with pytest.raises(ValueError, match=match):
        Outage(None, **kwargs)


# ---------------------------------------------------------------------------------------------
# The barrier filter: the exponential CBF on the clearance
# ---------------------------------------------------------------------------------------------

BARRIER = Barrier()


def near_the_pillar(rng) -> tuple[np.ndarray, np.ndarray]:
    """A position 0.05..0.6 m from PILLAR's side at a random height on it, and a velocity."""
    angle = rng.uniform(0, 2 * np.pi)
    rho = PILLAR.r + rng.uniform(0.05, 0.6)
    p = np.array([PILLAR.cx + rho * np.cos(angle), PILLAR.cy + rho * np.sin(angle),
                  rng.uniform(0.3, 1.7)])
    return p, rng.normal(0.0, 1.0, 3)


def barrier_by_differences(p, v, acc, obstacle, barrier: Barrier, tau: float = 1e-4) -> float:
    """``h'' + k1 h' + k0 (h - margin)`` along the motion ``p + v t + acc t^2 / 2``, its time
    derivatives by central differences of the exact clearance."""
    h = [clearance(p + v * t + 0.5 * acc * t**2, obstacle)[0] for t in (-tau, 0.0, tau)]
    k1, k0 = barrier.gains
    return ((h[2] - 2 * h[1] + h[0]) / tau**2 + k1 * (h[2] - h[0]) / (2 * tau)
            + k0 * (h[1] - barrier.margin))


def test_the_clearance_derivatives_of_a_cylinder_side_are_the_radial_ones():
    rng = np.random.default_rng(1)
    for _ in range(20):
        p, _ = near_the_pillar(rng)
        h, grad, hess = clearance_derivatives(p, PILLAR)
        r = np.hypot(p[0] - PILLAR.cx, p[1] - PILLAR.cy)
        n = np.array([p[0] - PILLAR.cx, p[1] - PILLAR.cy, 0.0]) / r
        assert h == pytest.approx(r - PILLAR.r, abs=1e-12)
        np.testing.assert_allclose(grad, n, atol=1e-7)
        curvature = (np.diag([1.0, 1.0, 0.0]) - np.outer(n, n)) / r  # of |p_xy - c|
        np.testing.assert_allclose(hess, curvature, atol=1e-4)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_the_filtered_acceleration_meets_the_barrier_along_the_motion(seed):
    rng = np.random.default_rng(seed)
    p, v = near_the_pillar(rng)
    wanted = rng.normal(0.0, 4.0, 3)
    G, b = barrier_rows(p, v, (PILLAR,), BARRIER, airborne=False)
    acc = nearest_feasible(wanted, G, b)
    # The condition, recomputed along the motion the acceleration gives.
    # (Central differences at tau = 1e-4 s: the truncation error, tau^2 / 12 of the fourth
    # derivative, stays below 2e-6 over 3000 seeds; at 1e-3 s it reached 2.6e-4 and beat the
    # tolerance. The rounding error, eps h / tau^2, is about 1e-8.)
    tol = 1e-4 * (1 + abs(b[0]))
    assert barrier_by_differences(p, v, acc, PILLAR, BARRIER) >= -tol
    assert barrier_by_differences(p, v, wanted, PILLAR, BARRIER) == pytest.approx(
        float(G[0] @ wanted - b[0]), abs=tol)
    # And the change is the least there is: scipy's solution of the same QP.
    from scipy.optimize import minimize

    ref = minimize(lambda x: np.sum((x - wanted) ** 2), wanted, jac=lambda x: 2 * (x - wanted),
                   constraints=[{"type": "ineq", "fun": lambda x: G @ x - b, "jac": lambda x: G}],
                   method="SLSQP", options={"ftol": 1e-12})
    np.testing.assert_allclose(acc, ref.x, atol=1e-5)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_the_nearest_feasible_point_solves_the_qp_of_several_rows(seed):
    from scipy.optimize import minimize

    rng = np.random.default_rng(seed)
    G, b, x0 = rng.normal(size=(4, 3)), rng.normal(size=4), rng.normal(size=3) * 3
    b = np.minimum(b, G @ rng.normal(size=3)) - 0.1  # some point meets every row
    x = nearest_feasible(x0, G, b)
    ref = minimize(lambda y: np.sum((y - x0) ** 2), x0, jac=lambda y: 2 * (y - x0),
                   constraints=[{"type": "ineq", "fun": lambda y: G @ y - b, "jac": lambda y: G}],
                   method="SLSQP", options={"ftol": 1e-14, "maxiter": 500})
    assert np.all(G @ x >= b - 1e-7)
    np.testing.assert_allclose(x, ref.x, atol=1e-5)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_the_attitude_for_an_acceleration_gives_it_on_the_model(seed):
    rng = np.random.default_rng(seed)
    acc, d, psi = rng.normal(0, 2.0, 3), rng.normal(0, 0.3, 3), rng.uniform(-np.pi, np.pi)
    # Only an acceleration the tilt limit allows can be had: the thrust vector it needs must
    # point up and lean less than the limit on each angle (checked in the heading's frame).
    need = PARAMS.m * (acc + PARAMS.g * np.array([0.0, 0.0, 1.0])) - d
    c, s = np.cos(psi), np.sin(psi)
    tx, ty = c * need[0] + s * need[1], -s * need[0] + c * need[1]
    assume(need[2] > 0.1)
    assume(abs(np.arctan2(-ty, np.hypot(tx, need[2]))) < np.pi / 3 - 1e-3)
    assume(abs(np.arctan2(tx, need[2])) < np.pi / 3 - 1e-3)
    phi, theta, thrust = attitude_for(acc, psi, d, PARAMS, tilt_max=np.pi / 3)
    R = np.asarray(ca.DM(rotation_matrix(phi, theta, psi)))
    got = R[:, 2] * thrust / PARAMS.m - PARAMS.g * np.array([0, 0, 1]) + d / PARAMS.m
    np.testing.assert_allclose(got, acc, atol=1e-9)


# ---------------------------------------------------------------------------------------------
# The fallbacks that know the obstacles, in closed loop
# ---------------------------------------------------------------------------------------------

TOWARDS = Scenario("towards-a-pillar", (Cylinder(2.0, 0.0, 0.3, 0.0, 2.0),),
                   hover_state(0.0, 0.4, 1.0), hover_state(4.0, 0.4, 1.0), 2.5)
"""Past a pillar, 0.1 m beside the line, airborne from the start; it passes closest 1.25 s
in. The plain loop plans without the wind's force."""
CROSSWIND = Plant(wind=Wind(mean=(0.0, -0.5, 0.0)))  # towards the pillar


@pytest.fixture(scope="module")
def towards():
    return NMPC(PARAMS, CONFIG, TOWARDS.obstacles)


def outage_flight(nmpc: NMPC, fallback, start: int, duration: int, plant=CROSSWIND):
    safe = Supervisor(nmpc, Outage(SoftTwins(), start, duration), fallback)
    return closed_loop(safe, TOWARDS, plant)


@pytest.mark.parametrize("make_fallback", [lambda: ShiftThenLQR(3), lambda: make("cbf"),
                                           lambda: make("brake"), lambda: make("short-nmpc")],
                         ids=["shift-then-lqr", "cbf", "brake", "short-nmpc"])
def test_without_an_outage_every_fallback_flies_the_same_flight(towards, make_fallback):
    plain = closed_loop(Supervisor(towards, SoftTwins(), ShiftThenLQR(3)), TOWARDS, CROSSWIND)
    flown = outage_flight(towards, make_fallback(), 0, 0)
    for name in ("states", "controls", "predictions", "planned_controls"):
        np.testing.assert_array_equal(getattr(flown, name), getattr(plain, name), err_msg=name)
    assert set(flown.law) <= {"nmpc", "nmpc-soft"}


def test_an_outage_beside_a_pillar_that_the_old_fallback_touched_keeps_clear(towards):
    # The solver out from 0.6 s to 1.1 s, just before the closest approach. The old
    # fallback flies the last plan open loop for three samples, then the LQR along its nodes;
    # the wind it does not know carries the vehicle into the pillar.
    old = outage_flight(towards, ShiftThenLQR(3), 6, 5)
    new = outage_flight(towards, make("short-nmpc"), 6, 5)
    assert old.clearance().min() < 0
    assert new.clearance().min() > 0 and new.ending == "completed"
    assert new.law[6:11].tolist() == ["short-nmpc"] * 5
    assert set(new.law[:6]) == set(new.law[11:]) == {"nmpc"}
    # Each plan that flew obeys the model from the state it was made at and keeps its
    # predicted nodes out of the pillar's buffer, within the soft NLP's tolerance.
    F = make_rk4(make_dynamics(PARAMS), CONFIG.dt)
    short = make("short-nmpc").horizon
    for i in range(6, 11):
        X, U = new.predictions[i], new.planned_controls[i]
        np.testing.assert_array_equal(X[0], new.measured[i])
        for k in range(len(U)):
            np.testing.assert_allclose(X[k + 1], np.asarray(F(X[k], U[k])).ravel(), atol=1e-6)
        grown_clearance = clearance(X[1:short + 1, POS], TOWARDS.obstacles[0]) - CONFIG.buffer_xy
        assert grown_clearance.min() > -1e-3


def test_the_short_nmpc_fallback_answers_from_random_states_near_a_pillar(towards):
    fallback = make("short-nmpc")
    rng = np.random.default_rng(3)
    pillar = TOWARDS.obstacles[0]
    for _ in range(5):
        s0 = hover_state(pillar.cx + rng.uniform(-1.0, -0.5), rng.uniform(-0.8, 0.8), 1.0)
        s0[VX] = rng.uniform(0.3, 1.2)  # heading for the pillar
        fallback.reset()
        plan = fallback.plan(towards, None, s0, None, TOWARDS.target)
        assert plan.law == "short-nmpc" and plan.X.shape == (CONFIG.N + 1, 12)
        assert np.all(clearance(plan.X[:, POS], pillar) > 0)
