"""Tests of quadlab.nmpc and quadlab.layout: the NLP, the controller, and where W's blocks live.

The solutions are checked against independent references: the RK4 map built here from the model,
the objective recomputed in numpy, and the finite-horizon LQ controller of the model linearised at
hover (a backward Riccati recursion).
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from quadlab.dynamics import PSI, VX, hover_state, hover_thrust, make_dynamics
from quadlab.integrators import make_rk4
from quadlab.layout import ConstraintLayout, DecisionLayout, shift_rows
from quadlab.nmpc import NMPC, MPCSolution, ParamLayout, WarmStart, build_count, build_nlp
from quadlab.obstacles import Cylinder
from quadlab.params import N_INPUTS, N_STATES, MPCConfig, QuadParams

PARAMS = QuadParams()
CONFIG = MPCConfig()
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


def test_stagewise_layout_solves_the_same_problem(rk4, flight):
    stagewise = NMPC(PARAMS, CONFIG, layout="stagewise")
    sol = stagewise.solve(START, FAR)
    assert sol.success, sol.status
    assert rollout_defects(rk4, sol).max() < 1e-8
    assert_within_bounds(sol, CONFIG)
    assert sol.cost == pytest.approx(flight.cost, rel=1e-6)
    np.testing.assert_allclose(sol.U[0], flight.U[0], atol=1e-3)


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
    dx[0:3] = (1.0, -1.0, 1.0)
    dx[3:6] = (1.0, -0.5, 1.0)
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


def test_single_and_multiple_shooting_reach_the_same_optimum():
    config = MPCConfig(N=10)
    multiple = NMPC(PARAMS, config, solver_options={"ipopt.tol": 1e-10})
    single = NMPC(PARAMS, config, solver_options={"ipopt.tol": 1e-10}, transcription="single")
    a, b = multiple.solve(START, NEAR), single.solve(START, NEAR)
    assert a.success and b.success, (a.status, b.status)
    assert single.nlp.n_w == config.N * N_INPUTS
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


@pytest.mark.parametrize("layout", ["seed", "stagewise"])
@pytest.mark.parametrize("n_obs", [0, 2])
def test_problem_size(layout, n_obs):
    N = 6
    obstacles = [Cylinder(3.0, 3.0, 0.3), Cylinder(5.0, 1.0, 0.4)][:n_obs]
    nlp = build_nlp(PARAMS, MPCConfig(N=N), obstacles, layout=layout)
    assert nlp.n_w == N_INPUTS * N + N_STATES * (N + 1)
    assert nlp.n_g == N_STATES + N_STATES * N + n_obs * N
    assert nlp.problem["x"].numel() == nlp.n_w and nlp.problem["g"].numel() == nlp.n_g
    assert len(nlp.lbw) == nlp.n_w and len(nlp.lbg) == nlp.n_g


def test_both_layouts_transcribe_the_same_problem():
    N, config = 5, MPCConfig(N=5)
    obstacles = [Cylinder(1.0, 1.0, 0.3)]
    seed = build_nlp(PARAMS, config, obstacles, layout="seed")
    stage = build_nlp(PARAMS, config, obstacles, layout="stagewise")
    rng = np.random.default_rng(1)
    U = A_HOVER + 0.5 * rng.standard_normal((N, N_INPUTS))
    X = 0.3 * rng.standard_normal((N + 1, N_STATES))
    p = rng.uniform(0.5, 2.0, ParamLayout.size)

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
    np.testing.assert_array_equal(seed.lbw[seed.layout.x], stage.lbw[stage.layout.x])
    np.testing.assert_array_equal(seed.ubw[seed.layout.u], stage.ubw[stage.layout.u])


def test_stagewise_constraints_couple_neighbouring_stages_only():
    N, n_obs = 5, 1
    nlp = build_nlp(PARAMS, MPCConfig(N=N), [Cylinder(1.0, 1.0, 0.3)], layout="stagewise")
    sparsity = ca.jacobian(nlp.problem["g"], nlp.problem["x"]).sparsity()
    rows, cols = (np.array(v) for v in (sparsity.get_triplet()))
    lay, glay = nlp.layout, nlp.glayout
    for k in range(N):
        allowed = np.concatenate([lay.x[k], lay.u[k], lay.x[k + 1]])
        used = cols[np.isin(rows, glay.dynamics[k])]
        assert np.isin(used, allowed).all()
        used = cols[np.isin(rows, glay.obstacles[k])]
        assert np.isin(used, lay.x[k + 1]).all() and used.size > 0
    assert n_obs == glay.obstacles.shape[1]


# ---------------------------------------------------------------------------------------------
# Layouts
# ---------------------------------------------------------------------------------------------

LAYOUTS = [
    ("seed", 0, False),
    ("seed", 3, True),
    ("stagewise", 0, False),
    ("stagewise", 3, False),
]


@pytest.mark.parametrize(("name", "n_obs", "soft"), LAYOUTS)
def test_decision_layout_covers_every_index_once(name, n_obs, soft):
    lay = DecisionLayout.build(7, n_obs, soft, name)
    every = np.concatenate(
        [lay.u.ravel(), lay.x.ravel(), lay.slack_obs.ravel(), lay.slack_state.ravel()]
    )
    np.testing.assert_array_equal(np.sort(every), np.arange(lay.size))
    n_slacks = 7 * (n_obs + N_STATES) if soft else 0
    assert lay.size == 7 * N_INPUTS + 8 * N_STATES + n_slacks


def test_seed_layout_order():
    lay = DecisionLayout.build(4, name="seed")
    np.testing.assert_array_equal(lay.u.ravel(), np.arange(16))
    np.testing.assert_array_equal(lay.x.ravel(), 16 + np.arange(5 * N_STATES))


def test_stagewise_layout_interleaves_stages():
    N, stage = 4, N_STATES + N_INPUTS
    lay = DecisionLayout.build(N, name="stagewise")
    for k in range(N):
        np.testing.assert_array_equal(lay.x[k], stage * k + np.arange(N_STATES))
        np.testing.assert_array_equal(lay.u[k], stage * k + N_STATES + np.arange(N_INPUTS))
    np.testing.assert_array_equal(lay.x[N], stage * N + np.arange(N_STATES))


@pytest.mark.parametrize(("name", "n_obs", "soft"), LAYOUTS)
def test_pack_unpack_round_trip(name, n_obs, soft):
    N = 6
    lay = DecisionLayout.build(N, n_obs, soft, name)
    rng = np.random.default_rng(0)
    U, X = rng.standard_normal((N, N_INPUTS)), rng.standard_normal((N + 1, N_STATES))
    so = rng.standard_normal(lay.slack_obs.shape)
    ss = rng.standard_normal(lay.slack_state.shape)
    W = lay.pack(U, X, so, ss)
    U2, X2 = lay.unpack(W)
    np.testing.assert_array_equal(U2, U)
    np.testing.assert_array_equal(X2, X)
    np.testing.assert_array_equal(W[lay.slack_obs], so)
    np.testing.assert_array_equal(W[lay.slack_state], ss)
    np.testing.assert_array_equal(lay.pack(*lay.unpack(W), so, ss), W)


@pytest.mark.parametrize(("name", "n_obs", "soft"), LAYOUTS)
def test_shift_drops_the_first_node_and_repeats_the_last(name, n_obs, soft):
    N = 5
    lay = DecisionLayout.build(N, n_obs, soft, name)
    rng = np.random.default_rng(2)
    U, X = rng.standard_normal((N, N_INPUTS)), rng.standard_normal((N + 1, N_STATES))
    so = rng.standard_normal(lay.slack_obs.shape)
    W = lay.pack(U, X, so)
    U2, X2 = lay.unpack(lay.shift(W))
    np.testing.assert_array_equal(U2[:-1], U[1:])
    np.testing.assert_array_equal(U2[-1], U[-1])
    np.testing.assert_array_equal(X2[:-1], X[1:])
    np.testing.assert_array_equal(X2[-1], X[-1])
    np.testing.assert_array_equal(lay.shift(W)[lay.slack_obs], shift_rows(so))
    assert W.shape == lay.shift(W).shape


def test_shift_rows():
    values = np.arange(6).reshape(3, 2)
    np.testing.assert_array_equal(shift_rows(values), [[2, 3], [4, 5], [4, 5]])


@pytest.mark.parametrize(
    ("stagewise", "multiple_shooting"), [(False, True), (False, False), (True, True)]
)
def test_constraint_layout_covers_every_row_once(stagewise, multiple_shooting):
    N, n_obs = 6, 2
    glay = ConstraintLayout.build(N, n_obs, multiple_shooting, not stagewise, stagewise)
    every = np.concatenate(
        [glay.init, *(b.ravel() for b in (glay.dynamics, glay.obstacles,
                                           glay.state_lower, glay.state_upper))]
    )
    np.testing.assert_array_equal(np.sort(every), np.arange(glay.size))


def test_stagewise_constraints_are_ordered_by_stage():
    # Stage k holds s_k, a_k, the dynamics from s_k and the path constraints on s_k. Ordered
    # stage by stage, the stage of the first variable each row of g touches never decreases.
    nlp = build_nlp(
        PARAMS, MPCConfig(N=5), [Cylinder(1.0, 1.0, 0.3), Cylinder(2.0, 0.0, 0.2)],
        layout="stagewise",
    )
    rows, cols = (np.array(v) for v in ca.jacobian(nlp.problem["g"], nlp.problem["x"])
                  .sparsity().get_triplet())
    first = np.array([cols[rows == i].min() for i in range(nlp.n_g)])
    stage_of_variable = np.zeros(nlp.n_w, dtype=int)
    for k in range(nlp.layout.N + 1):
        stage_of_variable[nlp.layout.x[k]] = k
        if k < nlp.layout.N:
            stage_of_variable[nlp.layout.u[k]] = k
    assert np.all(np.diff(stage_of_variable[first]) >= 0)
    np.testing.assert_array_equal(stage_of_variable[first[nlp.glayout.init]], 0)
    for k in range(nlp.layout.N):
        np.testing.assert_array_equal(stage_of_variable[first[nlp.glayout.dynamics[k]]], k)
        np.testing.assert_array_equal(stage_of_variable[first[nlp.glayout.obstacles[k]]], k + 1)


def test_constraint_shift_keeps_the_initial_condition():
    N = 4
    glay = ConstraintLayout.build(N, 1)
    lam = np.arange(glay.size, dtype=float)
    out = glay.shift(lam)
    np.testing.assert_array_equal(out[glay.init], lam[glay.init])
    np.testing.assert_array_equal(out[glay.dynamics], shift_rows(lam[glay.dynamics]))
    np.testing.assert_array_equal(out[glay.obstacles], shift_rows(lam[glay.obstacles]))


def test_stagewise_layout_rejects_what_it_cannot_hold():
    with pytest.raises(ValueError, match="soft"):
        DecisionLayout.build(3, 1, soft=True, name="stagewise")
    with pytest.raises(ValueError, match="state bounds"):
        ConstraintLayout.build(3, 0, state_rows=True, stagewise=True)
