"""Tests of quadlab.nmpc: the NLP, the controller and its fallback plan.

The solutions are checked against independent references: the RK4 map built here from the model,
the objective recomputed in numpy, the finite-horizon LQ controller of the model linearised at
hover (a backward Riccati recursion), the NLP with hard state bounds (for the soft default's exact
penalty) and the steady state under a disturbance force worked out by hand.
"""

from __future__ import annotations

from dataclasses import replace

import casadi as ca
import numpy as np
import pytest

from quadlab import scenarios
from quadlab.dynamics import (
    ANG,
    PHI,
    POS,
    PSI,
    THETA,
    VX,
    hover_state,
    hover_thrust,
    make_dynamics,
)
from quadlab.estimation import steady_target
from quadlab.integrators import make_rk4
from quadlab.layout import shift_rows, translate
from quadlab.lqr import hover_lqr
from quadlab.nmpc import NMPC, MPCSolution, WarmStart, build_count, build_nlp, stage_cost
from quadlab.obstacles import Cylinder
from quadlab.params import MPCConfig, QuadParams
from quadlab.sizes import N_INPUTS, N_STATES

PARAMS = QuadParams()
CONFIG = MPCConfig()
# Hard state bounds: the stage-wise layout (fatrop, hpipm) has no room for slacks.
HARD = MPCConfig(soft_states=False)
SOFT_STATES = MPCConfig(soft_states=True)
A_HOVER = hover_thrust(PARAMS)
START = hover_state(0.0, 0.0, 1.0)
# Far enough that the plan touches the speed bound.
FAR = hover_state(4.0, 1.0, 1.5)
# Near enough that no bound is active.
NEAR = hover_state(1.0, 0.5, 1.5)
TIGHT = {"ipopt.tol": 1e-12}


@pytest.fixture(scope="module")
def rk4():
    """The prediction model's RK4 map, built here rather than taken from the controller."""
    return make_rk4(make_dynamics(PARAMS), CONFIG.dt)


@pytest.fixture(scope="module")
def controller():
    """The default controller. Tests must not retune it."""
    return NMPC(PARAMS, CONFIG)


@pytest.fixture(scope="module")
def tunable():
    """A default controller that tests may retune; each sets what it relies on."""
    return NMPC(PARAMS, CONFIG)


@pytest.fixture(scope="module")
def tight():
    """The default controller with tight IPOPT tolerances."""
    return NMPC(PARAMS, CONFIG, solver_options=TIGHT)


@pytest.fixture(scope="module")
def flight(controller) -> MPCSolution:
    return controller.solve(START, FAR)


@pytest.fixture(scope="module")
def hard_flight() -> MPCSolution:
    """The same flight planned with hard state bounds."""
    return NMPC(PARAMS, HARD).solve(START, FAR)


@pytest.fixture(scope="module")
def drop(controller) -> MPCSolution:
    """A fast descent: the plan cuts the thrusts to their lower bound."""
    return controller.solve(hover_state(0.0, 0.0, 3.0), hover_state(0.0, 0.0, 0.5))


def stage_cost_numpy(sol: MPCSolution, s_ref, config: MPCConfig, a_ref: float) -> float:
    """The seed objective J, recomputed from the returned trajectory."""
    q, r, qf = (np.array(v) for v in (config.q_diag, config.r_diag, config.qf_diag))
    e = sol.X - s_ref
    du = sol.U - a_ref
    return float(
        np.sum(q * e[:-1] ** 2) + np.sum(r * du**2) + np.sum(qf * e[-1] ** 2)
    )


def rollout_defects(F: ca.Function, sol: MPCSolution) -> np.ndarray:
    return np.array(
        [
            np.linalg.norm(sol.X[k + 1] - np.asarray(F(sol.X[k], sol.U[k])).ravel())
            for k in range(len(sol.U))
        ]
    )


def assert_within_bounds(sol: MPCSolution, config: MPCConfig, tol: float = 1e-6) -> None:
    assert np.all(sol.U >= config.thrust_min - tol)
    assert np.all(sol.U <= config.thrust_max + tol)
    lo, hi = np.array(config.state_lower), np.array(config.state_upper)
    assert np.all(sol.X[1:] >= lo - tol)
    assert np.all(sol.X[1:] <= hi + tol)


# ---------------------------------------------------------------------------------------------
# Feasibility of the returned solutions
# ---------------------------------------------------------------------------------------------


def test_solution_shapes_and_initial_state(flight):
    assert flight.success, flight.status
    assert flight.U.shape == (CONFIG.N, N_INPUTS)
    assert flight.X.shape == (CONFIG.N + 1, N_STATES)
    np.testing.assert_allclose(flight.X[0], START, atol=1e-10)
    assert flight.iterations > 0 and flight.solve_time > 0


@pytest.mark.parametrize("name", ["flight", "drop"])
def test_solution_satisfies_the_dynamics(rk4, request, name):
    sol = request.getfixturevalue(name)
    assert sol.success, sol.status
    assert rollout_defects(rk4, sol).max() < 1e-8


@pytest.mark.parametrize("name", ["flight", "drop"])
def test_solution_respects_thrust_and_state_bounds(request, name):
    sol = request.getfixturevalue(name)
    assert_within_bounds(sol, CONFIG)


def test_the_bound_checks_are_not_vacuous(flight, drop):
    # The two plans are chosen to press against a bound each; make sure they really do.
    assert np.isclose(flight.X[1:, VX].max(), CONFIG.state_upper[VX], atol=1e-4)
    assert np.isclose(drop.U.min(), CONFIG.thrust_min, atol=1e-4)


def test_stagewise_layout_solves_the_same_problem(rk4, hard_flight):
    stagewise = NMPC(PARAMS, HARD, layout="stagewise")
    sol = stagewise.solve(START, FAR)
    assert sol.success and hard_flight.success, (sol.status, hard_flight.status)
    assert rollout_defects(rk4, sol).max() < 1e-8
    assert_within_bounds(sol, HARD)
    assert sol.cost == pytest.approx(hard_flight.cost, rel=1e-6)
    np.testing.assert_allclose(sol.U[0], hard_flight.U[0], atol=1e-3)


@pytest.mark.parametrize("mode", ["hover_deviation", "absolute"])
def test_cost_is_the_seed_objective(tunable, mode):
    tunable.retune(control_cost=mode)
    sol = tunable.solve(START, NEAR)
    assert sol.success, sol.status
    a_ref = A_HOVER if mode == "hover_deviation" else 0.0
    expected = stage_cost_numpy(sol, NEAR, tunable.config, a_ref)
    assert sol.cost == pytest.approx(expected, rel=1e-10)


# ---------------------------------------------------------------------------------------------
# The linear-quadratic limit
# ---------------------------------------------------------------------------------------------


def finite_horizon_lqr(s_ref: np.ndarray, config: MPCConfig) -> tuple[np.ndarray, np.ndarray]:
    """P_0 and K_0 of the Riccati recursion on the RK4 map linearised at hover at s_ref."""
    F = make_rk4(make_dynamics(PARAMS), config.dt)
    s, a = ca.SX.sym("s", N_STATES), ca.SX.sym("a", N_INPUTS)
    jac = ca.Function("linearised", [s, a], [ca.jacobian(F(s, a), s), ca.jacobian(F(s, a), a)])
    A, B = (np.array(m) for m in jac(s_ref, np.full(N_INPUTS, A_HOVER)))
    Q, R, P = np.diag(config.q_diag), np.diag(config.r_diag), np.diag(config.qf_diag)
    K = np.zeros((N_INPUTS, N_STATES))
    for _ in range(config.N):
        K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
        P = Q + A.T @ P @ (A - B @ K)
    return P, K


def offset(scale: float) -> np.ndarray:
    """A small displacement from hover: `scale` metres and radians in position and attitude."""
    dx = np.zeros(N_STATES)
    dx[POS] = (1.0, -1.0, 1.0)
    dx[ANG] = (1.0, -0.5, 1.0)
    return scale * dx


def lq_mismatch(controller: NMPC, s_ref: np.ndarray, dx: np.ndarray) -> tuple[float, float]:
    """Relative differences of the NMPC's cost and first control from the LQ solution.

    The control's difference is relative to the LQ correction ``u - a_hover``, not to the thrust.
    """
    P, K = finite_horizon_lqr(s_ref, controller.config)
    sol = controller.solve(s_ref + dx, s_ref)
    assert sol.success, sol.status
    # The LQ limit only holds while no bound is active.
    assert np.all(sol.U > controller.config.thrust_min + 1e-3)
    u_lq = A_HOVER - K @ dx
    cost_lq = float(dx @ P @ dx)
    return (
        abs(sol.cost - cost_lq) / cost_lq,
        float(np.linalg.norm(sol.U[0] - u_lq) / np.linalg.norm(u_lq - A_HOVER)),
    )


def test_small_offsets_give_the_lq_solution(tight):
    assert tight.config.control_cost == "hover_deviation"
    s_ref = hover_state(1.0, 2.0, 3.0)
    # 0.1 mm and 0.1 mrad: the first control's correction is nonlinear at first order in the
    # offset (thrust change times tilt), and at 1 mm it already differs by about 0.7 %.
    cost_err, u_err = lq_mismatch(tight, s_ref, offset(1e-4))
    assert cost_err < 1e-3
    assert u_err < 1e-3


def test_lq_mismatch_is_first_order_in_the_offset(tight):
    # A linearisation error shrinks with the offset; a modelling error (wrong Q, a missing
    # stage, a wrong a_ref) would not.
    s_ref = hover_state(0.0, 0.0, 2.0)
    big = lq_mismatch(tight, s_ref, offset(1e-2))
    small = lq_mismatch(tight, s_ref, offset(1e-3))
    for b, s in zip(big, small, strict=True):
        assert 5 < b / s < 20


# ---------------------------------------------------------------------------------------------
# Single vs multiple shooting
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("soft_states", [False, True])
def test_single_and_multiple_shooting_reach_the_same_optimum(soft_states):
    config = MPCConfig(N=10, soft_states=soft_states)
    multiple = NMPC(PARAMS, config, solver_options={"ipopt.tol": 1e-10})
    single = NMPC(PARAMS, config, solver_options={"ipopt.tol": 1e-10}, transcription="single")
    a, b = multiple.solve(START, NEAR), single.solve(START, NEAR)
    assert a.success and b.success, (a.status, b.status)
    # Single shooting keeps only the thrusts in W, and one slack per state bound if soft.
    assert single.nlp.n_w == config.N * N_INPUTS + (config.N * N_STATES if soft_states else 0)
    assert b.cost == pytest.approx(a.cost, rel=1e-7)
    np.testing.assert_allclose(b.U[0], a.U[0], atol=1e-5)
    np.testing.assert_allclose(b.X, a.X, atol=1e-5)


# ---------------------------------------------------------------------------------------------
# Retuning without a rebuild
# ---------------------------------------------------------------------------------------------


def test_new_weights_and_targets_change_the_solution_without_a_rebuild(tunable):
    tunable.retune(q_diag=CONFIG.q_diag, control_cost="hover_deviation")
    builds = build_count()
    base = tunable.solve(START, NEAR)
    heavy_z = list(CONFIG.q_diag)
    heavy_z[2] *= 20
    tunable.retune(q_diag=tuple(heavy_z))
    retuned = tunable.solve(START, NEAR)
    moved = tunable.solve(START, hover_state(-1.0, 0.5, 2.0))
    assert build_count() == builds
    assert np.abs(retuned.U[0] - base.U[0]).max() > 1e-3
    assert np.abs(moved.U[0] - retuned.U[0]).max() > 1e-3
    # A retuned controller solves the same problem as one built with those weights.
    fresh = NMPC(PARAMS, CONFIG.with_(q_diag=tuple(heavy_z))).solve(START, NEAR)
    assert retuned.cost == pytest.approx(fresh.cost, rel=1e-8)


@pytest.mark.parametrize("change", [{"N": 10}, {"dt": 0.05}, {"thrust_max": 10.0}])
def test_structural_retune_raises(tunable, change):
    before = tunable.config
    with pytest.raises(ValueError, match="structure"):
        tunable.retune(**change)
    assert tunable.config is before


# ---------------------------------------------------------------------------------------------
# Warm starts
# ---------------------------------------------------------------------------------------------


def test_shifted_warm_start_needs_fewer_iterations(controller):
    first = controller.solve(START, FAR)
    # One sample of the plant: finer RK4 steps than the prediction model, first thrust held.
    plant = make_rk4(make_dynamics(PARAMS), CONFIG.dt_plant)
    s = START
    for _ in range(CONFIG.plant_steps):
        s = np.asarray(plant(s, first.U[0])).ravel()
    cold = controller.solve(s, FAR)
    warm = controller.solve(s, FAR, warm_start=first.shifted())
    assert cold.success and warm.success, (cold.status, warm.status)
    assert warm.iterations < cold.iterations
    assert warm.cost == pytest.approx(cold.cost, rel=1e-4)


# ---------------------------------------------------------------------------------------------
# Soft state bounds (the soft twin's NLP) and the exact penalty
# ---------------------------------------------------------------------------------------------


def state_bound_multipliers(sol: MPCSolution) -> np.ndarray:
    """|multiplier| (N, 12) of each soft state bound of s_1..s_N, lower or upper row."""
    glay = sol.glayout
    return np.maximum(np.abs(sol.lam_g[glay.state_lower]), np.abs(sol.lam_g[glay.state_upper]))


def test_soft_state_bounds_soften_the_state_rows_and_keep_obstacles_hard():
    config = SOFT_STATES
    N, obstacles = config.N, [Cylinder(3.0, 3.0, 0.3), Cylinder(5.0, 1.0, 0.4)]
    nlp = build_nlp(PARAMS, config, obstacles)
    lay, glay = nlp.layout, nlp.glayout
    assert lay.slack_state.shape == (N, N_STATES)
    assert lay.slack_obs.shape == (N, 0)
    np.testing.assert_array_equal(nlp.lbw[lay.slack_state], 0.0)
    assert np.all(np.isinf(nlp.ubw[lay.slack_state]))
    # The states are free in W: their bounds are rows, each softened by its own slack.
    assert np.all(np.isinf(nlp.lbw[lay.s])) and np.all(np.isinf(nlp.ubw[lay.s]))
    np.testing.assert_array_equal(nlp.lbg[glay.state_lower], np.tile(config.state_lower, (N, 1)))
    np.testing.assert_array_equal(nlp.ubg[glay.state_upper], np.tile(config.state_upper, (N, 1)))
    rows, cols = (np.array(v) for v in ca.jacobian(nlp.problem["g"], nlp.problem["x"])
                  .sparsity().get_triplet())
    for k in range(N):
        for i in range(N_STATES):
            for block in (glay.state_lower, glay.state_upper):
                used = np.sort(cols[rows == block[k, i]])
                np.testing.assert_array_equal(
                    used, np.sort([lay.s[k + 1, i], lay.slack_state[k, i]])
                )
    # The obstacle rows touch no slack: obstacles stay hard.
    assert not np.isin(cols[np.isin(rows, glay.obstacles)], lay.slacks).any()
    # The objective is J plus rho times the sum of the slacks.
    rng = np.random.default_rng(8)
    W = rng.standard_normal(nlp.n_w)
    W[lay.slacks] = rng.uniform(0.0, 1.0, lay.slacks.size)
    P = NMPC(PARAMS, config).parameters(START, NEAR)
    f = ca.Function("f", [nlp.problem["x"], nlp.problem["p"]], [nlp.problem["f"]])
    penalty = config.soft_penalty * W[lay.slack_state].sum()
    assert float(f(W, P)) == pytest.approx(float(nlp.cost(W, P)) + penalty, rel=1e-12)


@pytest.mark.parametrize("name", ["two-pillars", "crossing-walls"])
def test_soft_state_bounds_give_the_hard_plan_exactly(name):
    # The L1 penalty is exact: while rho exceeds the hard plan's multipliers, the soft NLP's
    # minimiser is the hard one, slacks zero, even with a bound active.
    scenario = scenarios.get(name)
    options = {"ipopt.tol": 1e-10}
    soft = NMPC(PARAMS, SOFT_STATES, scenario.obstacles, solver_options=options)
    hard = NMPC(PARAMS, HARD, scenario.obstacles, solver_options=options, retry_soft=False)
    a = soft.solve(scenario.start, scenario.target)
    b = hard.solve(scenario.start, scenario.target)
    assert a.success and b.success, (a.status, b.status)
    # The first plan flies at the speed bound, so the soft bounds are put to work.
    assert np.isclose(np.abs(b.X[1:, VX:VX + 3]).max(), CONFIG.state_upper[VX], atol=1e-6)
    assert np.abs(b.lam_x[hard.nlp.layout.s[1:]]).max() < CONFIG.soft_penalty
    assert a.max_slack < 1e-6
    np.testing.assert_allclose(a.U, b.U, atol=1e-6)
    np.testing.assert_allclose(a.X, b.X, atol=1e-6)
    assert a.cost == pytest.approx(b.cost, rel=1e-6)


@pytest.mark.parametrize("vx", [2.5, 3.0])
def test_a_start_past_the_speed_bound_is_solved_with_soft_bounds(vx):
    s0 = hover_state(0.0, 0.0, 1.5)
    s0[VX] = vx  # above the 2 m/s bound: s_1 cannot get back under it
    target = hover_state(3.0, 0.0, 1.5)
    hard = NMPC(PARAMS, HARD, retry_soft=False).solve(s0, target)
    assert not hard.success, hard.status
    # The default NMPC (hard NLP) hands this s0 to its soft-state twin at once.
    assert not CONFIG.soft_states
    soft = NMPC(PARAMS, CONFIG).solve(s0, target)
    assert soft.success and soft.law == "nmpc", soft.status
    assert soft.layout.slack_state.shape == (CONFIG.N, N_STATES)
    slack = soft.W[soft.layout.slack_state]
    assert soft.max_slack > 1e-3
    # Only the speed bound the start breaks is exceeded, and by no more than its slack.
    assert np.all(slack[:, np.arange(N_STATES) != VX] < 1e-6)
    lo, hi = np.array(CONFIG.state_lower), np.array(CONFIG.state_upper)
    assert np.all(soft.X[1:] <= hi + slack + 1e-6) and np.all(soft.X[1:] >= lo - slack - 1e-6)
    assert CONFIG.state_upper[VX] < soft.X[1, VX] < vx
    # Exact-penalty condition: the multipliers of the bounds the plan keeps stay below rho;
    # a violated bound's multiplier is rho itself (the slack's stationarity).
    lam, rho = state_bound_multipliers(soft), CONFIG.soft_penalty
    kept, broken = slack < 1e-6, slack > 1e-6
    assert lam[kept].max() < rho
    np.testing.assert_allclose(lam[broken], rho, rtol=1e-6)


def lagrangian_gradient(nmpc: NMPC, W, P, lam_x, lam_g) -> np.ndarray:
    """grad_W (J + lam_g' g) + lam_x of the NMPC's NLP: zero at a KKT point (CasADi's sign
    convention for the multipliers)."""
    x, p, f, g = (nmpc.nlp.problem[k] for k in ("x", "p", "f", "g"))
    mu = ca.SX.sym("mu", g.numel())
    grad = ca.Function("grad_L", [x, p, mu], [ca.gradient(f + ca.dot(mu, g), x)])
    return np.asarray(grad(W, P, lam_g)).ravel() + lam_x


def test_a_converged_hard_point_translated_is_a_kkt_point_of_the_soft_twin():
    # two-pillars' first plan flies at the speed bound: state-bound multipliers are active.
    sc = scenarios.get("two-pillars")
    hard = NMPC(PARAMS, HARD, sc.obstacles, solver_options={"ipopt.tol": 1e-10},
                retry_soft=False)
    soft = NMPC(PARAMS, SOFT_STATES, sc.obstacles)
    sol = hard.solve(sc.start, sc.target)
    assert sol.success and np.abs(sol.lam_x[hard.nlp.layout.s[1:]]).max() > 1.0
    P_hard, P_soft = (c.parameters(sc.start, sc.target) for c in (hard, soft))
    scale = 1e-6 * max(1.0, np.abs(sol.lam_g).max())
    assert np.abs(lagrangian_gradient(hard, sol.W, P_hard, sol.lam_x, sol.lam_g)).max() < scale
    hard_side = (hard.nlp.layout, hard.nlp.glayout)
    soft_side = (soft.nlp.layout, soft.nlp.glayout)
    rho = SOFT_STATES.soft_penalty
    W, lam_x, lam_g = translate(sol.W, sol.lam_x, sol.lam_g, hard_side, soft_side, rho)
    # Stationary in the soft NLP too, its slacks included (their multipliers are -(rho-|m|)).
    assert np.abs(lagrangian_gradient(soft, W, P_soft, lam_x, lam_g)).max() < scale
    lay = soft.nlp.layout
    np.testing.assert_array_equal(W[lay.slacks], 0.0)
    assert np.all(lam_x[lay.slack_state] < 0)
    # And back: the hard point, exactly.
    back = translate(W, lam_x, lam_g, soft_side, hard_side, rho)
    for got, want in zip(back, (sol.W, sol.lam_x, sol.lam_g), strict=True):
        np.testing.assert_array_equal(got, want)


def test_a_start_just_past_a_bound_goes_to_the_hard_nlp_and_far_past_to_the_twin():
    nmpc = NMPC(PARAMS, CONFIG)
    target = hover_state(3.0, 0.0, 1.5)
    near, far = hover_state(0.0, 0.0, 1.5), hover_state(0.0, 0.0, 1.5)
    near[VX], far[VX] = CONFIG.state_upper[VX] + 0.005, 2.5
    a = nmpc.solve(near, target)
    assert a.success and a.layout is nmpc.nlp.layout  # the plan brings s_1 back inside
    b = nmpc.solve(far, target)
    assert b.success and b.law == "nmpc" and b.layout is not nmpc.nlp.layout
    # The twin's plan warm-starts the hard NLP with its multipliers translated back.
    warm = nmpc.next_warm_start(b)
    assert warm.lam_x is not None and warm.W.size == nmpc.nlp.n_w
    assert warm.lam_g.size == nmpc.nlp.n_g
    np.testing.assert_allclose(nmpc.nlp.layout.unpack(warm.W)[0], shift_rows(b.U))


def test_a_disturbance_force_tilts_the_steady_plan_against_it(controller):
    d = np.array([0.5, 0.0, 0.0])
    s_st, a_st = steady_target(hover_state(1.0, 1.0, 1.5), d, PARAMS)
    sol = controller.solve(s_st, s_st, d=d, a_ref=a_st)
    assert sol.success, sol.status
    # At rest the thrust balances m g e3 - d: pitched back by atan(d_x / (m g)), not rolled.
    theta = -np.arctan2(d[0], PARAMS.m * PARAMS.g)
    np.testing.assert_allclose(s_st[ANG], (0.0, theta, 0.0), atol=1e-12)
    np.testing.assert_allclose(sol.X[-1, ANG], s_st[ANG], atol=1e-3)
    assert sol.X[-1, THETA] < -0.05 and abs(sol.X[-1, PHI]) < 1e-3
    np.testing.assert_allclose(sol.U, np.tile(a_st, (CONFIG.N, 1)), atol=1e-3)
    # The plan obeys the prediction model with d as an external force.
    F = make_rk4(make_dynamics(PARAMS, disturbance=True), CONFIG.dt)
    defects = [np.linalg.norm(sol.X[k + 1] - np.asarray(F(sol.X[k], np.r_[sol.U[k], d])).ravel())
               for k in range(CONFIG.N)]
    assert max(defects) < 1e-8
    # Without d the same tilted start is not steady: the plan levels out.
    free = controller.solve(s_st, s_st, a_ref=a_st)
    assert abs(free.X[-1, THETA] - theta) > 0.05


# ---------------------------------------------------------------------------------------------
# The costs and the parameters
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("soft", [True, False])
def test_stage_cost_matches_the_nlp_cost_function(soft):
    # The NLP's own J at random points equals the stage costs summed here, plus the terminal
    # cost written out as e' Qf e.
    N, config = 4, MPCConfig(N=4, soft=soft)
    nlp = build_nlp(PARAMS, config, [Cylinder(1.0, 1.0, 0.3)])
    rng = np.random.default_rng(5)
    for _ in range(5):
        U = A_HOVER + rng.standard_normal((N, N_INPUTS))
        X = rng.standard_normal((N + 1, N_STATES))
        q, qf = rng.uniform(0.1, 10.0, N_STATES), rng.uniform(0.1, 10.0, N_STATES)
        r, a_ref = rng.uniform(0.1, 10.0, N_INPUTS), rng.uniform(0.0, 3.0, N_INPUTS)
        s_ref = rng.standard_normal(N_STATES)
        P = nlp.playout.pack(s0=X[0], s_ref=s_ref, q=q, r=r, qf=qf, a_ref=a_ref, rho=7.0)
        W = nlp.layout.pack(U, X, rng.uniform(0, 1, nlp.layout.slack_obs.shape),
                            rng.uniform(0, 1, nlp.layout.slack_state.shape))
        stages = sum(stage_cost(X[k] - s_ref, U[k] - a_ref, q, r) for k in range(N))
        terminal = (X[N] - s_ref) @ np.diag(qf) @ (X[N] - s_ref)
        assert float(nlp.cost(W, P)) == pytest.approx(stages + terminal, rel=1e-12)


def test_stage_cost_is_the_same_on_numbers_rows_and_symbols():
    rng = np.random.default_rng(6)
    e, a_dev = rng.standard_normal((3, N_STATES)), rng.standard_normal((3, N_INPUTS))
    q, r = rng.uniform(0.1, 5.0, N_STATES), rng.uniform(0.1, 5.0, N_INPUTS)
    by_hand = [e[i] @ np.diag(q) @ e[i] + a_dev[i] @ np.diag(r) @ a_dev[i] for i in range(3)]
    np.testing.assert_allclose(stage_cost(e, a_dev, q, r), by_hand, rtol=1e-13)
    assert isinstance(stage_cost(e[0], a_dev[0], q, r), float)
    es, As = ca.SX.sym("e", N_STATES), ca.SX.sym("a", N_INPUTS)
    fn = ca.Function("l", [es, As], [stage_cost(es, As, q, r)])
    assert float(fn(e[1], a_dev[1])) == pytest.approx(by_hand[1], rel=1e-13)


@pytest.mark.parametrize(("mode", "a_ref"), [("hover_deviation", A_HOVER), ("absolute", 0.0)])
def test_control_reference_is_what_the_nlp_weighs(tunable, mode, a_ref):
    tunable.retune(control_cost=mode)
    np.testing.assert_array_equal(tunable.control_reference(), np.full(N_INPUTS, a_ref))
    P = tunable.parameters(START, NEAR)
    blocks = tunable.nlp.playout.unpack(P)
    # One row per stage, every stage the same for a point-to-point solve.
    np.testing.assert_array_equal(blocks["a_ref"], np.full((CONFIG.N, N_INPUTS), a_ref))
    np.testing.assert_array_equal(blocks["s0"], START)
    np.testing.assert_array_equal(blocks["s_ref"], np.tile(NEAR, (CONFIG.N + 1, 1)))
    cfg = tunable.config
    np.testing.assert_array_equal(blocks["q"], cfg.q_diag)
    np.testing.assert_array_equal(blocks["r"], cfg.r_diag)
    np.testing.assert_array_equal(blocks["qf"], cfg.qf_diag)
    assert blocks["rho"] == cfg.soft_penalty


# ---------------------------------------------------------------------------------------------
# The fallback plan and the next warm start
# ---------------------------------------------------------------------------------------------


def test_fallback_flies_the_previous_plan_one_sample_on(controller, flight):
    plan = controller.fallback(flight, flight.X[1])
    assert plan.law == "shifted" and flight.law == "nmpc"
    for before, after in ((flight.U, plan.U), (flight.X, plan.X)):
        np.testing.assert_array_equal(after[:-1], before[1:])
        np.testing.assert_array_equal(after[-1], before[-1])
    # W holds the plan it flies, and the multipliers moved with their nodes.
    U, X = controller.nlp.layout.unpack(plan.W)
    np.testing.assert_allclose(U, plan.U, atol=1e-12)
    np.testing.assert_allclose(X, plan.X, atol=1e-12)
    glay = controller.nlp.glayout
    np.testing.assert_array_equal(plan.lam_g[glay.init], flight.lam_g[glay.init])
    np.testing.assert_array_equal(
        plan.lam_g[glay.state_lower[:-1]], flight.lam_g[glay.state_lower[1:]]
    )
    lay = controller.nlp.layout
    np.testing.assert_array_equal(plan.lam_x[lay.a[:-1]], flight.lam_x[lay.a[1:]])
    # A second failure advances it once more.
    again = controller.fallback(plan, flight.X[2])
    np.testing.assert_array_equal(again.U[0], flight.U[2])


def test_the_shifted_plan_is_its_own_warm_start(controller, flight):
    plan = controller.fallback(flight, flight.X[1])
    warm = controller.next_warm_start(plan)
    np.testing.assert_array_equal(warm.W, plan.W)
    np.testing.assert_array_equal(warm.lam_x, plan.lam_x)
    np.testing.assert_array_equal(warm.lam_g, plan.lam_g)
    # Shifting it again would move the plan two samples on.
    assert not np.array_equal(warm.W, controller.nlp.layout.shift(plan.W))


def test_without_a_plan_the_fallback_flies_the_lqr_at_hover(controller):
    s0 = hover_state(1.0, -2.0, 0.7)
    plan = controller.fallback(None, s0)
    assert plan.law == "lqr" and not plan.success
    # At rest at the hold point the LQR commands hover thrust and the rollout stays put.
    np.testing.assert_allclose(plan.U, np.full((CONFIG.N, N_INPUTS), A_HOVER), atol=1e-9)
    np.testing.assert_allclose(plan.X, np.tile(s0, (CONFIG.N + 1, 1)), atol=1e-9)
    warm = controller.next_warm_start(plan)
    U, X = controller.nlp.layout.unpack(warm.W)
    np.testing.assert_array_equal(U, plan.U)
    np.testing.assert_array_equal(X, plan.X)
    assert warm.lam_x is None and warm.lam_g is None
    # A later failure keeps the hold point where the LQR took over.
    s1 = s0.copy()
    s1[VX] = 0.5
    later = controller.fallback(plan, s1)
    assert later.law == "lqr"
    lqr = hover_lqr(controller.params, controller.config)
    np.testing.assert_allclose(later.U[0], lqr.control(s1, s0), atol=1e-12)
    # ... and the law brakes: the predicted speed decays over the horizon.
    assert abs(later.X[-1, VX]) < 0.5 * abs(later.X[0, VX])
    with pytest.raises(ValueError, match="s0"):
        controller.fallback(None, s0[:3])


def test_shifted_fallback_gives_way_to_the_lqr_after_max_shifted(controller):
    sol = controller.solve(START, NEAR)
    plan = sol
    for age in range(1, controller.max_shifted + 1):
        plan = controller.fallback(plan, plan.X[1])
        assert plan.law == "shifted" and plan.age == age
    assert controller.fallback(plan, plan.X[1]).law == "lqr"


@pytest.mark.parametrize("mode", ["shift", "previous", "none"])
def test_next_warm_start_follows_the_mode_after_a_solve(mode):
    config = MPCConfig(N=5)
    ctrl = NMPC(PARAMS, config, warm_start=mode)
    sol = ctrl.solve(START, NEAR)
    warm = ctrl.next_warm_start(sol)
    if mode == "none":
        assert warm is None
        return
    U, X = ctrl.nlp.layout.unpack(warm.W)
    if mode == "previous":
        np.testing.assert_array_equal(U, sol.U)
        assert warm.lam_x is None and warm.lam_g is None
    else:
        np.testing.assert_allclose(U, shift_rows(sol.U), atol=1e-12)
        np.testing.assert_allclose(X, shift_rows(sol.X), atol=1e-12)
        assert warm.lam_x is not None and warm.lam_g is not None
    assert ctrl.next_warm_start(None) is None


def test_a_plan_names_a_known_law(flight):
    with pytest.raises(ValueError, match=r"MPCSolution\.law must be one of .*got 'pid'"):
        replace(flight, law="pid")


# ---------------------------------------------------------------------------------------------
# Bad input
# ---------------------------------------------------------------------------------------------

NAN, INF = float("nan"), float("inf")


def with_entry(value: float) -> np.ndarray:
    s = hover_state(1.0, 1.0, 1.0)
    s[PSI] = value
    return s


@pytest.mark.parametrize(
    ("s0", "s_ref", "match"),
    [
        (np.zeros(11), NEAR, "s0"),
        (START, np.zeros(13), "s_ref"),
        (START.reshape(12, 1), NEAR, "s0"),
        (with_entry(NAN), NEAR, "s0"),
        (START, with_entry(INF), "s_ref"),
        (with_entry(-INF), NEAR, "s0"),
        ("hover", NEAR, "s0"),
    ],
)
def test_solve_rejects_bad_states(controller, s0, s_ref, match):
    with pytest.raises(ValueError, match=match):
        controller.solve(s0, s_ref)


def test_solve_rejects_a_warm_start_of_the_wrong_size(controller):
    with pytest.raises(ValueError, match="warm_start"):
        controller.solve(START, NEAR, WarmStart(np.zeros(5)))


def test_solve_rejects_a_warm_start_with_nan(controller):
    W = np.full(controller.nlp.n_w, np.nan)
    with pytest.raises(ValueError, match=r"warm_start\.W"):
        controller.solve(START, NEAR, WarmStart(W))


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"solver": "no_such_solver"}, "solver"),
        ({"solver": 3}, "solver"),
        ({"warm_start": "sometimes"}, "warm_start"),
        ({"cold_guess": "random"}, "cold_guess"),
        ({"transcription": "collocation"}, "transcription"),
        ({"layout": "diagonal"}, "layout"),
        ({"transcription": "single", "layout": "stagewise"}, "single"),
        ({"config": MPCConfig(thrust_max=20.0)}, "thrust"),
        ({"params": QuadParams(thrust_max=10.0)}, "thrust"),
        ({"params": QuadParams(thrust_min=0.5)}, "thrust"),
        ({"obstacles": ["a cylinder"]}, "obstacles"),
    ],
)
def test_controller_rejects_bad_arguments(kwargs, match):
    builds = build_count()
    with pytest.raises(ValueError, match=match):
        NMPC(**kwargs)
    assert build_count() == builds


# ---------------------------------------------------------------------------------------------
# The NLP's size and structure
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize(("layout", "soft_states"), [("seed", True), ("seed", False),
                                                    ("stagewise", False)])
@pytest.mark.parametrize("n_obs", [0, 2])
def test_problem_size(layout, soft_states, n_obs):
    # W: N thrust vectors, N+1 states, and with soft state bounds one slack per state of
    # s_1..s_N. g: s0, N gaps, the obstacles at s_1..s_N, and with soft state bounds a lower
    # and an upper row per state of s_1..s_N (hard ones are bounds on W, not rows).
    N = 6
    obstacles = [Cylinder(3.0, 3.0, 0.3), Cylinder(5.0, 1.0, 0.4)][:n_obs]
    nlp = build_nlp(PARAMS, MPCConfig(N=N, soft_states=soft_states), obstacles, layout=layout)
    n_soft = N * N_STATES if soft_states else 0
    assert nlp.n_w == N_INPUTS * N + N_STATES * (N + 1) + n_soft
    assert nlp.n_g == N_STATES + N_STATES * N + n_obs * N + 2 * n_soft
    assert nlp.problem["x"].numel() == nlp.n_w and nlp.problem["g"].numel() == nlp.n_g
    assert len(nlp.lbw) == nlp.n_w and len(nlp.lbg) == nlp.n_g


def test_both_layouts_transcribe_the_same_problem():
    N, config = 5, HARD.with_(N=5)
    obstacles = [Cylinder(1.0, 1.0, 0.3)]
    seed = build_nlp(PARAMS, config, obstacles, layout="seed")
    stage = build_nlp(PARAMS, config, obstacles, layout="stagewise")
    rng = np.random.default_rng(1)
    U = A_HOVER + 0.5 * rng.standard_normal((N, N_INPUTS))
    X = 0.3 * rng.standard_normal((N + 1, N_STATES))
    p = rng.uniform(0.5, 2.0, seed.playout.size)

    def evaluate(nlp):
        fn = ca.Function("fg", [nlp.problem["x"], nlp.problem["p"]],
                         [nlp.problem["f"], nlp.problem["g"]])
        f, g = fn(nlp.layout.pack(U, X), p)
        return float(f), np.asarray(g).ravel()

    (f1, g1), (f2, g2) = evaluate(seed), evaluate(stage)
    assert f1 == pytest.approx(f2, rel=1e-12)
    for block in ("init", "dynamics", "obstacles"):
        np.testing.assert_allclose(
            g1[getattr(seed.glayout, block)], g2[getattr(stage.glayout, block)], atol=1e-12
        )
    np.testing.assert_array_equal(seed.lbw[seed.layout.s], stage.lbw[stage.layout.s])
    np.testing.assert_array_equal(seed.ubw[seed.layout.a], stage.ubw[stage.layout.a])


def test_stagewise_constraints_couple_neighbouring_stages_only():
    N, n_obs = 5, 1
    nlp = build_nlp(PARAMS, HARD.with_(N=N), [Cylinder(1.0, 1.0, 0.3)], layout="stagewise")
    sparsity = ca.jacobian(nlp.problem["g"], nlp.problem["x"]).sparsity()
    rows, cols = (np.array(v) for v in (sparsity.get_triplet()))
    lay, glay = nlp.layout, nlp.glayout
    for k in range(N):
        allowed = np.concatenate([lay.s[k], lay.a[k], lay.s[k + 1]])
        used = cols[np.isin(rows, glay.dynamics[k])]
        assert np.isin(used, allowed).all()
        used = cols[np.isin(rows, glay.obstacles[k])]
        assert np.isin(used, lay.s[k + 1]).all() and used.size > 0
    assert n_obs == glay.obstacles.shape[1]


def test_stagewise_constraints_are_ordered_by_stage():
    # Stage k holds s_k, a_k, the dynamics from s_k and the path constraints on s_k. Ordered
    # stage by stage, the stage of the first variable each row of g touches never decreases.
    nlp = build_nlp(
        PARAMS, HARD.with_(N=5), [Cylinder(1.0, 1.0, 0.3), Cylinder(2.0, 0.0, 0.2)],
        layout="stagewise",
    )
    rows, cols = (np.array(v) for v in ca.jacobian(nlp.problem["g"], nlp.problem["x"])
                  .sparsity().get_triplet())
    first = np.array([cols[rows == i].min() for i in range(nlp.n_g)])
    stage_of_variable = np.zeros(nlp.n_w, dtype=int)
    for k in range(nlp.layout.N + 1):
        stage_of_variable[nlp.layout.s[k]] = k
        if k < nlp.layout.N:
            stage_of_variable[nlp.layout.a[k]] = k
    assert np.all(np.diff(stage_of_variable[first]) >= 0)
    np.testing.assert_array_equal(stage_of_variable[first[nlp.glayout.init]], 0)
    for k in range(nlp.layout.N):
        np.testing.assert_array_equal(stage_of_variable[first[nlp.glayout.dynamics[k]]], k)
        np.testing.assert_array_equal(stage_of_variable[first[nlp.glayout.obstacles[k]]], k + 1)


# ---------------------------------------------------------------------------------------------
# The terminal cost
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("N", [3, 5, 10])
def test_lqr_terminal_cost_makes_the_horizon_cost_the_infinite_horizon_one(N):
    # In the LQ limit (a tiny offset from hover, no active constraint), a terminal weight equal
    # to the Riccati solution P makes the N-step optimum the infinite-horizon cost e' P e, for
    # every N; a diagonal terminal weight does not.
    config = MPCConfig(N=N, soft_states=False, terminal_cost="lqr")
    target = hover_state(0.0, 0.0, 1.0)
    s0 = target.copy()
    s0[[0, 1, 7]] = (1e-3, -5e-4, 1e-3)
    e = s0 - target
    P = hover_lqr(PARAMS, config).P
    lqr_cost = NMPC(PARAMS, config).solve(s0, target).cost
    assert lqr_cost == pytest.approx(e @ P @ e, rel=1e-5)
    diagonal = NMPC(PARAMS, config.with_(terminal_cost="diagonal")).solve(s0, target).cost
    assert abs(diagonal - e @ P @ e) > 1e-3 * (e @ P @ e)


def test_terminal_weight_is_the_riccati_solution_of_the_current_weights():
    ctrl = NMPC(PARAMS, MPCConfig(N=4, terminal_cost="lqr"))
    for q in (20.0, 80.0):
        ctrl.retune(q_diag=(q,) * 12)
        qf, cross = ctrl.terminal_weight()
        P = hover_lqr(PARAMS, ctrl.config).P
        np.testing.assert_allclose(np.diag(qf) + cross, P, rtol=1e-12, atol=1e-12)
        blocks = ctrl.nlp.playout.unpack(ctrl.parameters(START, NEAR))
        np.testing.assert_allclose(blocks["qf_cross"], cross, atol=0)
    plain = NMPC(PARAMS, MPCConfig(N=4))
    qf, cross = plain.terminal_weight()
    np.testing.assert_array_equal(qf, plain.config.qf_diag)
    assert not cross.any()
    with pytest.raises(ValueError, match="terminal_cost must be one of 'diagonal', 'lqr'"):
        MPCConfig(terminal_cost="riccati")


def test_the_retry_ladder_softens_what_the_nlp_keeps_hard():
    pillar = (Cylinder(3.0, 3.0, 0.3),)
    assert NMPC(PARAMS, CONFIG, pillar).retries == ("states", "obstacles")
    assert NMPC(PARAMS, CONFIG).retries == ("states",)  # no obstacles to soften
    assert NMPC(PARAMS, SOFT_STATES, pillar).retries == ("obstacles",)
    assert NMPC(PARAMS, CONFIG.with_(soft=True), pillar).retries == ()
    assert NMPC(PARAMS, CONFIG, pillar, retry_soft=False).retries == ()
    assert NMPC(PARAMS, CONFIG, pillar, solver="fatrop").retries == ()  # no slacks stage-wise
    nmpc = NMPC(PARAMS, CONFIG, pillar)
    builds = build_count()
    nmpc.build_twins()
    assert build_count() == builds + 2
    nmpc.build_twins()  # built once
    assert build_count() == builds + 2
