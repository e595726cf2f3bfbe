"""Tests of quadlab.nmpc: the small NMPC, one stateless solve, a receding-horizon step.

The solutions are checked against independent references: the RK4 map built here from the model,
the objective recomputed in numpy, the finite-horizon LQ controller of the model linearised at
hover (a backward Riccati recursion), the NLP with hard bounds (for the exact L1 penalty of the
soft forms) and the steady state under a disturbance force worked out by hand. The NMPC never
retries and never falls back (that is :mod:`quadlab.safety`, tested in test_safety): a failed
solve comes back with ``success=False``.
"""

from __future__ import annotations

import math
import traceback
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import quadlab
from quadlab import scenarios
from quadlab.dynamics import (
    ANG,
    PHI,
    POS,
    THETA,
    VX,
    VZ,
    Z,
    hover_state,
    hover_thrust,
    make_dynamics,
)
from quadlab.estimation import steady_target
from quadlab.integrators import make_rk4
from quadlab.lqr import hover_lqr
from quadlab.nmpc import NMPC, MPCSolution, WarmStart, build_count
from quadlab.obstacles import Cylinder, clearance, min_clearance
from quadlab.ocp import StageReference, shift_rows
from quadlab.params import TUNING_FIELDS, MPCConfig, QuadParams, Weights
from quadlab.simulate import Plant, make_plant_step
from quadlab.sizes import N_INPUTS, N_STATES

PARAMS = QuadParams()
CONFIG = MPCConfig()
SOFT_STATES = MPCConfig(soft_states=True)
SOFT_BOTH = MPCConfig(soft_obstacles=True, soft_states=True)
A_HOVER = hover_thrust(PARAMS)
START = hover_state(0.0, 0.0, 1.0)
# Far enough that the plan touches the speed bound.
FAR = hover_state(4.0, 1.0, 1.5)
# Near enough that no bound is active.
NEAR = hover_state(1.0, 0.5, 1.5)
TIGHT = {"ipopt.tol": 1e-12}
PILLAR = Cylinder(3.0, 3.0, 0.3, 0.0, 2.0)
# 0.04 m from the pillar's surface: outside the pillar, inside its 0.08 m buffer, at rest.
IN_BUFFER = hover_state(3.0 - 0.34, 3.0, 1.0)
BEYOND = hover_state(6.0, 3.5, 1.0)
SLACK_ZERO = 1e-6  # IPOPT leaves inactive slacks a hair off zero, within its tolerances


@pytest.fixture(scope="module")
def rk4():
    """The prediction model's RK4 map ``(s, [a; d]) -> s_next``, built here."""
    return make_rk4(make_dynamics(PARAMS, disturbance=True), CONFIG.dt)


@pytest.fixture(scope="module")
def controller():
    """The default controller. Tests must not retune it."""
    return NMPC(PARAMS, CONFIG)


@pytest.fixture(scope="module")
def tunable():
    """A default controller that tests may retune; each sets what it relies on."""
    return NMPC(PARAMS, CONFIG)


def restore(nmpc: NMPC, **changes) -> NMPC:
    """Every tuning field back to the default config's, then ``changes``."""
    nmpc.retune(**{**{name: getattr(CONFIG, name) for name in TUNING_FIELDS}, **changes})
    return nmpc


@pytest.fixture(scope="module")
def tight():
    """The default controller with tight IPOPT tolerances."""
    return NMPC(PARAMS, CONFIG, solver_options=TIGHT)


@pytest.fixture(scope="module")
def flight(controller) -> MPCSolution:
    return controller.solve(START, FAR)


@pytest.fixture(scope="module")
def drop(controller) -> MPCSolution:
    """A fast descent: the plan cuts the thrusts to their lower bound."""
    return controller.solve(hover_state(0.0, 0.0, 3.0), hover_state(0.0, 0.0, 0.5))


@pytest.fixture(scope="module")
def pillar_hard():
    """Hard obstacles and hard state bounds next to one pillar."""
    return NMPC(PARAMS, CONFIG, (PILLAR,))


@pytest.fixture(scope="module")
def pillar_soft_states():
    """Soft state bounds, the pillar hard."""
    return NMPC(PARAMS, SOFT_STATES, (PILLAR,))


def seed_objective(sol: MPCSolution, s_ref, config: MPCConfig, a_ref: float) -> float:
    """The seed objective J, recomputed from the returned trajectory."""
    q, r, qf = (np.array(v) for v in (config.q_diag, config.r_diag, config.qf_diag))
    e = sol.X - s_ref
    du = sol.U - a_ref
    return float(np.sum(q * e[:-1] ** 2) + np.sum(r * du**2) + np.sum(qf * e[-1] ** 2))


def rollout_defects(F: ca.Function, sol: MPCSolution, d=(0.0, 0.0, 0.0)) -> np.ndarray:
    return np.array([
        np.linalg.norm(sol.X[k + 1] - np.asarray(F(sol.X[k], np.r_[sol.U[k], d])).ravel())
        for k in range(len(sol.U))
    ])


def assert_within_bounds(sol: MPCSolution, config: MPCConfig, tol: float = 1e-6) -> None:
    assert np.all(sol.U >= config.thrust_min - tol)
    assert np.all(sol.U <= config.thrust_max + tol)
    lo, hi = np.array(config.state_lower), np.array(config.state_upper)
    assert np.all(sol.X[1:] >= lo - tol)
    assert np.all(sol.X[1:] <= hi + tol)


def assert_same_plan(a: MPCSolution, b: MPCSolution) -> None:
    """Bit for bit the same solve (the wall time aside)."""
    for name in ("U", "X", "W", "lam_x", "lam_g"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert (a.status, a.iterations, a.cost) == (b.status, b.iterations, b.cost)


# ---------------------------------------------------------------------------------------------
# Feasibility of the returned solutions
# ---------------------------------------------------------------------------------------------


def test_solution_shapes_and_initial_state(flight):
    assert flight.success, flight.status
    assert flight.U.shape == (CONFIG.N, N_INPUTS)
    assert flight.X.shape == (CONFIG.N + 1, N_STATES)
    np.testing.assert_allclose(flight.X[0], START, atol=1e-10)
    assert flight.iterations > 0 and flight.solve_time > 0
    assert flight.law == "nmpc" and flight.age == 0 and flight.max_slack == 0.0


def test_the_default_controller_is_interpreted_and_reports_its_build(controller):
    # compiled=True (C code, cached on disk) is tested in test_codegen.
    assert controller.compiled is False
    assert controller.build_time > 0
    assert (controller.N, controller.dt) == (CONFIG.N, CONFIG.dt)


@pytest.mark.parametrize("name", ["flight", "drop"])
def test_solution_satisfies_the_dynamics(rk4, request, name):
    sol = request.getfixturevalue(name)
    assert sol.success, sol.status
    assert rollout_defects(rk4, sol).max() < 1e-8


@pytest.mark.parametrize("name", ["flight", "drop"])
def test_solution_respects_thrust_and_state_bounds(request, name):
    assert_within_bounds(request.getfixturevalue(name), CONFIG)


def test_the_bound_checks_are_not_vacuous(flight, drop):
    # The two plans are chosen to press against a bound each; make sure they really do.
    assert np.isclose(flight.X[1:, VX].max(), CONFIG.state_upper[VX], atol=1e-4)
    assert np.isclose(drop.U.min(), CONFIG.thrust_min, atol=1e-4)


def test_stagewise_layout_solves_the_same_problem(rk4, flight):
    sol = NMPC(PARAMS, CONFIG, layout="stagewise").solve(START, FAR)
    assert sol.success, sol.status
    assert rollout_defects(rk4, sol).max() < 1e-8
    assert_within_bounds(sol, CONFIG)
    assert sol.cost == pytest.approx(flight.cost, rel=1e-6)
    np.testing.assert_allclose(sol.U[0], flight.U[0], atol=1e-3)


@pytest.mark.parametrize("mode", ["hover_deviation", "absolute"])
def test_cost_is_the_seed_objective(tunable, mode):
    restore(tunable, control_cost=mode)
    sol = tunable.solve(START, NEAR)
    assert sol.success, sol.status
    a_ref = A_HOVER if mode == "hover_deviation" else 0.0
    assert sol.cost == pytest.approx(seed_objective(sol, NEAR, tunable.config, a_ref), rel=1e-10)


def test_a_failed_solve_comes_back_unsuccessful_and_never_raises():
    cut = NMPC(PARAMS, MPCConfig(N=5), solver_options={"ipopt.max_iter": 1})
    sol = cut.solve(START, FAR)
    assert not sol.success and sol.status == "Maximum_Iterations_Exceeded"
    assert sol.U.shape == (5, N_INPUTS) and sol.law == "nmpc"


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
    options = {"ipopt.tol": 1e-10}
    multiple = NMPC(PARAMS, config, solver_options=options)
    single = NMPC(PARAMS, config, solver_options=options, transcription="single")
    a, b = multiple.solve(START, NEAR), single.solve(START, NEAR)
    assert a.success and b.success, (a.status, b.status)
    assert b.cost == pytest.approx(a.cost, rel=1e-7)
    np.testing.assert_allclose(b.U[0], a.U[0], atol=1e-5)
    np.testing.assert_allclose(b.X, a.X, atol=1e-5)


# ---------------------------------------------------------------------------------------------
# Retuning without a rebuild
# ---------------------------------------------------------------------------------------------


def test_new_weights_and_targets_change_the_solution_without_a_rebuild(tunable):
    restore(tunable)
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


def test_every_tuning_field_retunes_and_every_other_field_raises(tunable):
    builds = build_count()
    other = {"q_diag": (5.0,) * 12, "r_diag": (1.0,) * 4, "qf_diag": (50.0,) * 12,
             "control_cost": "absolute", "soft_penalty": 2e4}
    assert set(other) == TUNING_FIELDS
    for name, value in other.items():
        tunable.retune(**{name: value})
        assert getattr(tunable.config, name) == value
    assert build_count() == builds
    for name in ("N", "dt", "thrust_max", "soft_states", "buffer_xy", "terminal_cost"):
        before = tunable.config
        value = {"N": 10, "dt": 0.05, "thrust_max": 10.0, "soft_states": True,
                 "buffer_xy": 0.1, "terminal_cost": "lqr"}[name]
        with pytest.raises(ValueError, match=rf"changing \['{name}'\] alters the NLP's structure"):
            tunable.retune(**{name: value})
        assert tunable.config is before


def test_per_solve_weights_are_those_of_a_retuned_controller(tunable):
    # Weights handed in a StageReference act for that solve only, as a retune would.
    restore(tunable)
    stiff = Weights(q_diag=(80.0,) * 12, r_diag=(1.0,) * 4, qf_diag=(400.0,) * 12)
    once = tunable.solve(START, StageReference(NEAR, weights=stiff))
    default = tunable.solve(START, NEAR)
    tunable.retune(q_diag=stiff.q_diag, r_diag=stiff.r_diag, qf_diag=stiff.qf_diag)
    retuned = tunable.solve(START, NEAR)
    assert once.cost == pytest.approx(retuned.cost, rel=1e-10)
    np.testing.assert_allclose(once.U, retuned.U, atol=1e-9)
    assert abs(default.cost - once.cost) > 1.0


# ---------------------------------------------------------------------------------------------
# One solve, one step, warm starts
# ---------------------------------------------------------------------------------------------


def plant_sample(s: np.ndarray, a: np.ndarray) -> np.ndarray:
    """One controller sample of the plant: finer RK4 steps than the model, the thrust held."""
    plant = Plant()
    step = make_plant_step(plant)
    for _ in range(plant.steps_per_sample(CONFIG.dt)):
        s = np.asarray(step(s, np.r_[a, 0.0, 0.0, 0.0])).ravel()
    return s


def test_solve_is_one_stateless_solve(controller, flight):
    controller.reset()
    again = controller.solve(START, FAR)
    assert controller.warm_start is None  # a solve keeps nothing
    assert_same_plan(again, flight)
    # A warm start is used only when it is given.
    s = plant_sample(START, flight.U[0])
    warm = controller.solve(s, FAR, warm_start=flight.shifted())
    cold = controller.solve(s, FAR)
    assert_same_plan(controller.solve(s, FAR), cold)
    assert cold.success and warm.success, (cold.status, warm.status)
    assert warm.iterations < cold.iterations
    assert warm.cost == pytest.approx(cold.cost, rel=1e-4)


def test_step_warm_starts_from_the_last_plan_and_reset_forgets_it():
    nmpc = NMPC(PARAMS, CONFIG)
    first = nmpc.step(START, FAR)
    assert_same_plan(first, nmpc.solve(START, FAR))  # the first step starts cold
    assert nmpc.warm_start is not None
    np.testing.assert_array_equal(nmpc.warm_start.W, first.shifted().W)
    s = plant_sample(START, first.U[0])
    second = nmpc.step(s, FAR)
    assert_same_plan(second, nmpc.solve(s, FAR, warm_start=first.shifted()))
    assert second.iterations < nmpc.solve(s, FAR).iterations
    nmpc.reset()
    assert nmpc.warm_start is None
    assert_same_plan(nmpc.step(s, FAR), nmpc.solve(s, FAR))


def test_a_plan_advanced_one_sample_is_shifted_with_its_multipliers(controller, flight):
    plan = flight.advanced()
    assert plan.law == "shifted" and plan.age == 1 and plan.advanced().age == 2
    for before, after in ((flight.U, plan.U), (flight.X, plan.X)):
        np.testing.assert_array_equal(after, shift_rows(before))
    # W holds the plan it flies, and the multipliers moved with their nodes.
    lay, glay = controller.nlp.layout, controller.nlp.glayout
    U, X = lay.unpack(plan.W)
    np.testing.assert_array_equal(U, plan.U)
    np.testing.assert_array_equal(X, plan.X)
    np.testing.assert_array_equal(plan.lam_g[glay.init], flight.lam_g[glay.init])
    np.testing.assert_array_equal(plan.lam_g[glay.dynamics[:-1]], flight.lam_g[glay.dynamics[1:]])
    np.testing.assert_array_equal(plan.lam_x[lay.a[:-1]], flight.lam_x[lay.a[1:]])
    # The warm start of the next sample is that same point.
    warm = flight.shifted()
    for name in ("W", "lam_x", "lam_g"):
        np.testing.assert_array_equal(getattr(warm, name), getattr(plan, name))


@pytest.mark.parametrize("mode", ["shift", "previous", "none"])
def test_next_warm_start_follows_the_mode(mode):
    ctrl = NMPC(PARAMS, MPCConfig(N=5), warm_start=mode)
    sol = ctrl.step(START, NEAR)
    warm = ctrl.next_warm_start(sol)
    if mode == "none":
        assert warm is None and ctrl.warm_start is None
        return
    np.testing.assert_array_equal(ctrl.warm_start.W, warm.W)
    U, X = ctrl.nlp.layout.unpack(warm.W)
    if mode == "previous":
        np.testing.assert_array_equal(U, sol.U)
        np.testing.assert_array_equal(X, sol.X)
        assert warm.lam_x is None and warm.lam_g is None
    else:
        np.testing.assert_array_equal(U, shift_rows(sol.U))
        np.testing.assert_array_equal(X, shift_rows(sol.X))
        assert warm.lam_x is not None and warm.lam_g is not None


@pytest.mark.parametrize("cold_guess", ["hover", "zeros"])
def test_the_cold_guess(cold_guess):
    ctrl = NMPC(PARAMS, MPCConfig(N=5), solver=None, cold_guess=cold_guess)
    U, X = ctrl.nlp.layout.unpack(ctrl.initial_guess(NEAR))
    if cold_guess == "zeros":
        assert not U.any() and not X.any()
    else:  # hover in place: a point on the dynamics
        np.testing.assert_array_equal(U, np.full((5, N_INPUTS), A_HOVER))
        np.testing.assert_array_equal(X, np.tile(NEAR, (6, 1)))


# ---------------------------------------------------------------------------------------------
# The parameters P
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize(("mode", "a_ref"), [("hover_deviation", A_HOVER), ("absolute", 0.0)])
def test_parameters_hold_the_state_the_references_and_the_weights(tunable, mode, a_ref):
    restore(tunable, control_cost=mode)
    blocks = tunable.nlp.playout.unpack(tunable.parameters(START, NEAR))
    # One row per stage, every stage the same for a point-to-point solve.
    np.testing.assert_array_equal(blocks["a_ref"], np.full((CONFIG.N, N_INPUTS), a_ref))
    np.testing.assert_array_equal(blocks["s0"], START)
    np.testing.assert_array_equal(blocks["s_ref"], np.tile(NEAR, (CONFIG.N + 1, 1)))
    cfg = tunable.config
    np.testing.assert_array_equal(blocks["q"], cfg.q_diag)
    np.testing.assert_array_equal(blocks["r"], cfg.r_diag)
    np.testing.assert_array_equal(blocks["qf"], cfg.qf_diag)
    assert blocks["rho"] == cfg.soft_penalty
    assert not blocks["d"].any() and not blocks["qf_cross"].any()


def test_stage_references_reach_every_node(tunable):
    restore(tunable)
    N = CONFIG.N
    rng = np.random.default_rng(4)
    s_rows = np.tile(NEAR, (N + 1, 1)) + 0.1 * rng.standard_normal((N + 1, N_STATES))
    a_rows = A_HOVER + rng.uniform(-0.5, 0.5, (N, N_INPUTS))
    stiff = Weights(q_diag=(7.0,) * 12, r_diag=(0.5,) * 4, qf_diag=(70.0,) * 12)
    d = np.array([0.3, -0.2, 0.1])
    blocks = tunable.nlp.playout.unpack(
        tunable.parameters(START, StageReference(s_rows, a_rows, stiff), d)
    )
    np.testing.assert_array_equal(blocks["s_ref"], s_rows)
    np.testing.assert_array_equal(blocks["a_ref"], a_rows)
    np.testing.assert_array_equal(blocks["d"], d)
    for name in ("q", "r", "qf"):
        np.testing.assert_array_equal(blocks[name], getattr(stiff, f"{name}_diag"))
    # The seed's absolute control cost weighs a' R a whatever the thrust reference says.
    tunable.retune(control_cost="absolute")
    blocks = tunable.nlp.playout.unpack(tunable.parameters(START, StageReference(NEAR, a_rows)))
    assert not blocks["a_ref"].any()


def test_a_disturbance_force_tilts_the_steady_plan_against_it(rk4, controller):
    d = np.array([0.5, 0.0, 0.0])
    s_st, a_st = steady_target(hover_state(1.0, 1.0, 1.5), d, PARAMS)
    sol = controller.solve(s_st, StageReference(s_st, a_st), d=d)
    assert sol.success, sol.status
    # At rest the thrust balances m g e3 - d: pitched back by atan(d_x / (m g)), not rolled.
    theta = -np.arctan2(d[0], PARAMS.m * PARAMS.g)
    np.testing.assert_allclose(s_st[ANG], (0.0, theta, 0.0), atol=1e-12)
    np.testing.assert_allclose(sol.X[-1, ANG], s_st[ANG], atol=1e-3)
    assert sol.X[-1, THETA] < -0.05 and abs(sol.X[-1, PHI]) < 1e-3
    np.testing.assert_allclose(sol.U, np.tile(a_st, (CONFIG.N, 1)), atol=1e-3)
    # The plan obeys the prediction model with d as an external force.
    assert rollout_defects(rk4, sol, d).max() < 1e-8
    # Without d the same tilted start is not steady: the plan levels out.
    free = controller.solve(s_st, StageReference(s_st, a_st))
    assert abs(free.X[-1, THETA] - theta) > 0.05


# ---------------------------------------------------------------------------------------------
# The terminal cost
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("N", [3, 10])
def test_lqr_terminal_cost_makes_the_horizon_cost_the_infinite_horizon_one(N):
    # In the LQ limit (a tiny offset from hover, no active constraint), a terminal weight equal
    # to the Riccati solution P makes the N-step optimum the infinite-horizon cost e' P e, for
    # every N; a diagonal terminal weight does not.
    config = MPCConfig(N=N, terminal_cost="lqr")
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
    ctrl = NMPC(PARAMS, MPCConfig(N=4, terminal_cost="lqr"), solver=None)
    for q in (20.0, 80.0):
        ctrl.retune(q_diag=(q,) * 12)
        qf, cross = ctrl.terminal_weight(ctrl.config.weights)
        P = hover_lqr(PARAMS, ctrl.config).P
        np.testing.assert_allclose(np.diag(qf) + cross, P, rtol=1e-12, atol=1e-12)
        blocks = ctrl.nlp.playout.unpack(ctrl.parameters(START, NEAR))
        np.testing.assert_allclose(blocks["qf"], qf, atol=0)
        np.testing.assert_allclose(blocks["qf_cross"], cross, atol=0)
    plain = NMPC(PARAMS, MPCConfig(N=4), solver=None)
    qf, cross = plain.terminal_weight(plain.config.weights)
    np.testing.assert_array_equal(qf, plain.config.qf_diag)
    assert not cross.any()


# ---------------------------------------------------------------------------------------------
# The bound on s0
# ---------------------------------------------------------------------------------------------

CROSSINGS = [
    pytest.param(VZ, 2.05, id="vz=2.05"),
    pytest.param(VX, -2.05, id="vx=-2.05"),
    pytest.param(THETA, math.pi / 4 + 0.02, id="theta=pi/4+0.02"),
    pytest.param(Z, -0.01, id="z=-0.01"),
]


@pytest.fixture(scope="module")
def seed_bounds():
    return NMPC(PARAMS, MPCConfig(bound_s0=True))


def crossing(index: int, value: float) -> np.ndarray:
    s0 = hover_state(0.0, 0.0, 2.0)
    s0[index] = value
    return s0


@pytest.mark.parametrize(("index", "value"), CROSSINGS)
def test_bounding_s0_is_infeasible_once_the_plant_crosses_a_bound(seed_bounds, index, value):
    sol = seed_bounds.solve(crossing(index, value), hover_state(1.0, 0.0, 2.0))
    assert not sol.success
    assert sol.status == "Infeasible_Problem_Detected"


@pytest.mark.parametrize(("index", "value"), CROSSINGS)
def test_leaving_s0_free_keeps_the_nlp_feasible(controller, index, value):
    s0 = crossing(index, value)
    sol = controller.solve(s0, hover_state(1.0, 0.0, 2.0))
    assert sol.success, sol.status
    np.testing.assert_allclose(sol.X[0], s0, atol=1e-10)
    assert_within_bounds(sol, CONFIG)  # back inside at s_1


@given(index=st.sampled_from([VX, VZ]), excess=st.floats(0.001, 0.2),
       sign=st.sampled_from([-1.0, 1.0]))
@settings(max_examples=8, deadline=None, derandomize=True)
def test_any_small_bound_crossing_of_s0_stays_feasible(controller, index, excess, sign):
    s0 = crossing(index, sign * (2.0 + excess))
    assert controller.solve(s0, hover_state(1.0, 0.0, 2.0)).success


def test_soft_constraints_do_not_rescue_a_bound_on_s0():
    # s_0 is fixed by an equality, so a box bound on it is a contradiction, not a violation
    # that a slack could absorb.
    nmpc = NMPC(PARAMS, SOFT_BOTH.with_(N=10, bound_s0=True))
    sol = nmpc.solve(crossing(VZ, 2.05), hover_state(1.0, 0.0, 2.0))
    assert sol.status == "Infeasible_Problem_Detected"


# ---------------------------------------------------------------------------------------------
# Soft constraints and the exact L1 penalty
# ---------------------------------------------------------------------------------------------


def state_bound_multipliers(sol: MPCSolution) -> np.ndarray:
    """|multiplier| (N, 12) of each soft state bound of s_1..s_N, lower or upper row."""
    glay = sol.glayout
    return np.maximum(np.abs(sol.lam_g[glay.state_lower]), np.abs(sol.lam_g[glay.state_upper]))


@pytest.mark.parametrize("vx", [2.5, 3.0])
def test_a_start_past_the_speed_bound_is_solved_with_soft_state_bounds(controller, vx):
    s0 = hover_state(0.0, 0.0, 1.5)
    s0[VX] = vx  # above the 2 m/s bound: s_1 cannot get back under it
    target = hover_state(3.0, 0.0, 1.5)
    hard = controller.solve(s0, target)
    assert not hard.success, hard.status
    soft = NMPC(PARAMS, SOFT_STATES).solve(s0, target)
    assert soft.success, soft.status
    slack = soft.W[soft.layout.slack_state]
    assert soft.max_slack == pytest.approx(slack.max()) and soft.max_slack > 1e-3
    # Only the speed bound the start breaks is exceeded, and by no more than its slack.
    assert np.all(slack[:, np.arange(N_STATES) != VX] < SLACK_ZERO)
    lo, hi = np.array(CONFIG.state_lower), np.array(CONFIG.state_upper)
    assert np.all(soft.X[1:] <= hi + slack + 1e-6) and np.all(soft.X[1:] >= lo - slack - 1e-6)
    assert CONFIG.state_upper[VX] < soft.X[1, VX] < vx
    # Exact-penalty condition: the multipliers of the bounds the plan keeps stay below rho;
    # a violated bound's multiplier is rho itself (the slack's stationarity).
    lam, rho = state_bound_multipliers(soft), CONFIG.soft_penalty
    kept, broken = slack < 1e-6, slack > 1e-6
    assert lam[kept].max() < rho
    np.testing.assert_allclose(lam[broken], rho, rtol=1e-6)


def test_soft_state_bounds_give_the_hard_plan_exactly():
    # The L1 penalty is exact: while rho exceeds the hard plan's multipliers, the soft NLP's
    # minimiser is the hard one, slacks zero, even with a bound active.
    scenario = scenarios.get("two-pillars")
    options = {"ipopt.tol": 1e-10}
    soft = NMPC(PARAMS, SOFT_STATES, scenario.obstacles, solver_options=options)
    hard = NMPC(PARAMS, CONFIG, scenario.obstacles, solver_options=options)
    a = soft.solve(scenario.start, scenario.target)
    b = hard.solve(scenario.start, scenario.target)
    assert a.success and b.success, (a.status, b.status)
    # The first plan flies at the speed bound, so the soft bounds are put to work.
    assert np.isclose(np.abs(b.X[1:, VX:VX + 3]).max(), CONFIG.state_upper[VX], atol=1e-6)
    assert 1.0 < np.abs(b.lam_x[hard.nlp.layout.s[1:]]).max() < CONFIG.soft_penalty
    assert a.max_slack < SLACK_ZERO
    np.testing.assert_allclose(a.U, b.U, atol=1e-6)
    np.testing.assert_allclose(a.X, b.X, atol=1e-6)
    assert a.cost == pytest.approx(b.cost, rel=1e-6)


def test_the_hard_nlp_is_infeasible_from_inside_a_buffer(pillar_hard):
    assert clearance(IN_BUFFER[POS], PILLAR)[0] == pytest.approx(0.04)
    sol = pillar_hard.solve(IN_BUFFER, BEYOND)
    assert not sol.success and sol.status == "Infeasible_Problem_Detected"


def test_soft_state_bounds_let_the_hard_obstacle_nlp_leave_a_buffer(pillar_soft_states):
    # The plan breaks a state bound to be out of the buffer at s_1, and pays in the slack.
    sol = pillar_soft_states.solve(IN_BUFFER, BEYOND)
    assert sol.success and sol.max_slack > 1.0
    lo, hi = np.array(CONFIG.state_lower), np.array(CONFIG.state_upper)
    assert np.any((sol.X[1:] < lo - 1e-3) | (sol.X[1:] > hi + 1e-3))
    assert np.all(min_clearance(sol.X[1:, POS], (PILLAR,)) > 0)


def test_soft_obstacles_are_feasible_from_inside_a_buffer_and_plan_out_of_it():
    sol = NMPC(PARAMS, SOFT_BOTH, (PILLAR,)).solve(IN_BUFFER, BEYOND)
    assert sol.success, sol.status
    assert sol.max_slack > 1e-3
    # It plans its way out of the buffer, not through the pillar.
    along = min_clearance(sol.X[:, POS], (PILLAR,))
    assert np.all(along > 0)
    assert along[-1] > CONFIG.buffer_xy


def assert_exact_only_above(nmpc, lam, factors, reference, start, target) -> None:
    """Solve with rho = factor * lam for each (factor, exact): an exact penalty gives the hard
    plan with the slacks at zero, one below the multiplier pays to violate."""
    for factor, exact in factors:
        nmpc.retune(soft_penalty=factor * lam)
        sol = nmpc.solve(start, target)
        assert sol.success, sol.status
        if exact:
            assert sol.max_slack < SLACK_ZERO
            np.testing.assert_allclose(sol.U, reference.U, atol=1e-4)
        else:
            assert sol.max_slack > 1e-3
            assert not np.allclose(sol.U, reference.U, atol=1e-2)


# A flight whose first plan presses on the pillar and on a state bound.
PAST_THE_SIDE = (hover_state(1.5, 2.9, 1.0), BEYOND)


def test_l1_penalty_is_exact_above_the_largest_multiplier(pillar_hard):
    # Exact-penalty theorem: with rho > |lambda| the soft problem has the hard problem's
    # solution, slacks at zero; with rho < |lambda| it pays to violate the constraint. Soft
    # obstacles and soft state bounds: lambda is the largest multiplier of either.
    start, target = PAST_THE_SIDE
    reference = pillar_hard.solve(start, target)
    assert reference.success
    lam_obstacle = np.abs(reference.lam_g[pillar_hard.nlp.glayout.obstacles]).max()
    lam_state = np.abs(reference.lam_x[pillar_hard.nlp.layout.s[1:]]).max()
    assert lam_obstacle > 1.0 and lam_state > 1.0  # the pillar and a state bound are active
    lam = max(lam_obstacle, lam_state)
    nmpc = NMPC(PARAMS, SOFT_BOTH, (PILLAR,))
    assert_exact_only_above(nmpc, lam, ((2.0, True), (1.1, True), (0.5, False)), reference,
                            start, target)


def test_soft_state_bounds_are_exact_above_the_state_multiplier(pillar_hard, pillar_soft_states):
    start, target = PAST_THE_SIDE
    reference = pillar_hard.solve(start, target)
    lam = np.abs(reference.lam_x[pillar_hard.nlp.layout.s[1:]]).max()
    assert lam > 1.0
    # The default penalty exceeds the largest state multiplier of this flight.
    assert CONFIG.soft_penalty > 2 * lam
    assert_exact_only_above(pillar_soft_states, lam, ((2.0, True), (0.5, False)), reference,
                            start, target)
    pillar_soft_states.retune(soft_penalty=CONFIG.soft_penalty)


# ---------------------------------------------------------------------------------------------
# Bad input: a ValueError naming the field and the value, raised by quadlab's own checks
# ---------------------------------------------------------------------------------------------

PACKAGE = Path(quadlab.__file__).resolve().parent
NAN, INF = float("nan"), float("inf")


def assert_named(call, pattern: str) -> None:
    """``call()`` raises a ValueError matching pattern, from quadlab's checks rather than from
    numpy or CasADi tripping over the value further in."""
    with pytest.raises(ValueError, match=pattern) as info:
        call()
    if "rejected its options" not in str(info.value):
        assert "casadi" not in str(info.value).lower()
    origin = Path(traceback.extract_tb(info.tb)[-1].filename).resolve()
    assert PACKAGE in origin.parents, f"raised in {origin}"


def with_entry(state, index: int, value: float) -> np.ndarray:
    out = np.array(state, dtype=float)
    out[index] = value
    return out


SOLVE_CASES = [
    ("s0-short", lambda c: c.solve(np.zeros(11), NEAR), r"s0 must have shape \(12,\), got \(11,\)"),
    ("s0-matrix", lambda c: c.solve(np.zeros((12, 1)), NEAR),
     r"s0 must have shape \(12,\), got \(12, 1\)"),
    ("s0-nan", lambda c: c.solve(with_entry(START, 2, NAN), NEAR),
     r"s0 must be finite, got \[.*nan"),
    ("s0-inf", lambda c: c.solve(with_entry(START, 7, -INF), NEAR),
     r"s0 must be finite, got \[.*-inf"),
    ("s0-text", lambda c: c.solve("hover", NEAR), r"s0 must be a sequence of numbers, got 'hover'"),
    ("s_ref-short", lambda c: c.solve(START, (2.0, 0.0, 1.0)),
     r"s_ref must have shape \(12,\), got \(3,\)"),
    ("s_ref-nan", lambda c: c.solve(START, with_entry(NEAR, 0, NAN)), r"s_ref must be finite"),
    ("s_ref-rows", lambda c: c.solve(START, np.zeros((5, 12))),
     r"s_ref must have shape \(12,\) or \(21, 12\), got \(5, 12\)"),
    ("a_ref-short", lambda c: c.solve(START, StageReference(NEAR, np.zeros(3))),
     r"a_ref must have shape \(4,\), got \(3,\)"),
    ("weights", lambda c: c.solve(START, StageReference(NEAR, weights=(1.0,) * 12)),
     r"reference\.weights must be a Weights, got tuple"),
    ("d-short", lambda c: c.solve(START, NEAR, d=(1.0, 2.0)),
     r"d must have shape \(3,\), got \(2,\): \[1\.0, 2\.0\]"),
    ("d-nan", lambda c: c.solve(START, NEAR, d=(0.0, NAN, 0.0)), r"d must be finite"),
    ("warm-size", lambda c: c.solve(START, NEAR, warm_start=WarmStart(np.zeros(5))),
     r"warm_start\.W must have shape \(\d+,\), got \(5,\): \[0\.0, 0\.0, 0\.0, 0\.0, 0\.0\]"),
    ("warm-nan", lambda c: c.solve(START, NEAR, warm_start=WarmStart(np.full(c.nlp.n_w, NAN))),
     r"warm_start\.W must be finite, got nan at index 0 of \d+"),
    ("warm-lam_g", lambda c: c.solve(START, NEAR, warm_start=WarmStart(
        np.zeros(c.nlp.n_w), np.zeros(c.nlp.n_w), np.zeros(3))),
     r"warm_start\.lam_g must have shape \(\d+,\), got \(3,\)"),
    ("warm-type", lambda c: c.solve(START, NEAR, warm_start=np.zeros(c.nlp.n_w)),
     r"warm_start must be a WarmStart, got ndarray"),
    ("step-s0", lambda c: c.step(np.zeros(11), NEAR), r"s0 must have shape \(12,\)"),
    ("retune-unknown", lambda c: c.retune(Q=(1.0,) * 12), r"MPCConfig has no field 'Q'"),
    ("retune-zero-r", lambda c: c.retune(r_diag=(0.0,) * 4), r"MPCConfig\.r_diag must be > 0"),
]


@pytest.mark.parametrize(("call", "pattern"),
                         [pytest.param(c, p, id=i) for i, c, p in SOLVE_CASES])
def test_solve_names_bad_input(controller, call, pattern):
    config, warm = controller.config, controller.warm_start
    assert_named(lambda: call(controller), pattern)
    assert controller.config is config and controller.warm_start is warm


@pytest.mark.parametrize(
    ("kwargs", "pattern"),
    [
        ({"solver": "ipopt3"}, r"unknown solver 'ipopt3'"),
        ({"solver": 3}, r"unknown solver 3"),
        ({"solver_options": {"ipopt.max_itr": 5}}, r"solver 'ipopt' rejected its options"),
        ({"warm_start": "shifted"},
         r"warm_start must be one of 'shift', 'previous', 'none', got 'shifted'"),
        ({"cold_guess": "random"}, r"cold_guess must be one of 'hover', 'zeros', got 'random'"),
        ({"transcription": "collocation"}, r"transcription must be .*, got 'collocation'"),
        ({"layout": "diagonal"}, r"layout must be .*, got 'diagonal'"),
        ({"transcription": "single", "layout": "stagewise"}, "single shooting"),
        ({"config": {"N": 10}}, r"config must be an? MPCConfig, got dict: \{'N': 10\}"),
        ({"params": MPCConfig()}, r"params must be a QuadParams, got MPCConfig"),
        ({"config": MPCConfig(thrust_max=20.0)},
         r"MPCConfig thrust bounds \[0\.0, 20\.0\] exceed the vehicle's \[0\.0, 15\.0\]"),
        ({"params": QuadParams(thrust_min=0.5)},
         r"MPCConfig thrust bounds \[0\.0, 15\.0\] exceed the vehicle's \[0\.5, 15\.0\]"),
        ({"obstacles": [(3.0, 3.0, 0.3)]},
         r"obstacles\[0\] must be a Cylinder or Box or Moving, got tuple: \(3\.0, 3\.0, 0\.3\)"),
        ({"obstacles": PILLAR}, r"obstacles must be an iterable of obstacles"),
        ({"compiled": "yes"}, r"compiled must be a bool, got 'yes'"),
    ],
)
def test_controller_names_bad_arguments_and_builds_nothing(kwargs, pattern):
    builds = build_count()
    assert_named(lambda: NMPC(**{"config": MPCConfig(N=3), **kwargs}), pattern)
    assert build_count() == builds


def test_without_a_solver_it_builds_the_nlp_and_its_parameters_only():
    builds = build_count()
    ctrl = NMPC(PARAMS, MPCConfig(N=5), (PILLAR,), solver=None)
    assert build_count() == builds and ctrl.solver is None and not ctrl.compiled
    assert ctrl.N == 5 and ctrl.dt == CONFIG.dt and ctrl.obstacles == (PILLAR,)
    assert ctrl.nlp.glayout.obstacles.shape == (5, 1)
    assert ctrl.parameters(START, NEAR).shape == (ctrl.nlp.playout.size,)
