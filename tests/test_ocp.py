"""Tests of quadlab.ocp: the layouts of W, g and P, and the transcription of the OCP.

Each layout must use every position exactly once, pack and unpack must be inverse, and the
receding-horizon shift must drop the first node and repeat the last. The expected sizes are
counted here from the OCP (N thrust vectors, N+1 states, one slack per constraint softened:
n_obs per stage for the obstacles, 12 per stage for the state bounds).

The NLP of :func:`build_nlp` is checked without a solver: its dynamics rows vanish on a rollout
of the model built here, its objective is the stage costs summed here, its derivatives match
central differences, its rows touch only the variables of their own stages, and softening puts
one slack on exactly the rows it names.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from quadlab.dynamics import POS, X, Y, Z, hover_state, hover_thrust, make_dynamics
from quadlab.integrators import make_rk4
from quadlab.obstacles import Box, Cylinder, min_clearance
from quadlab.ocp import (
    ConstraintLayout,
    DecisionLayout,
    ParameterLayout,
    StageReference,
    build_nlp,
    shift_rows,
    stage_cost,
    stage_rows,
)
from quadlab.params import MPCConfig, QuadParams, Weights
from quadlab.sizes import N_INPUTS, N_STATES

PARAMS = QuadParams()
A_HOVER = hover_thrust(PARAMS)
PILLARS = (Cylinder(3.0, 3.0, 0.3), Cylinder(5.0, 1.0, 0.4))

horizons = st.integers(min_value=1, max_value=12)
obstacle_counts = st.integers(min_value=0, max_value=4)


@st.composite
def layout_specs(draw) -> tuple[str, int, int, bool, bool]:
    """(kind, N, n_obs, soft_obstacles, soft_states) of any W layout: seed (hard or soft),
    stage-wise (hard only) or single shooting."""
    kind = draw(st.sampled_from(["seed", "stagewise", "single"]))
    soft_obstacles = draw(st.booleans()) and kind != "stagewise"
    soft_states = draw(st.booleans()) and kind != "stagewise"
    return kind, draw(horizons), draw(obstacle_counts), soft_obstacles, soft_states


def build(kind: str, N: int, n_obs: int, soft_obstacles: bool, soft_states: bool):
    if kind == "single":
        return DecisionLayout.single_shooting(N, n_obs, soft_obstacles, soft_states)
    return DecisionLayout.build(N, n_obs, soft_obstacles, kind, soft_states)


decision_layouts = layout_specs().map(lambda spec: build(*spec))


def every_index(*blocks: np.ndarray) -> np.ndarray:
    return np.sort(np.concatenate([np.asarray(b).ravel() for b in blocks]))


def random_blocks(lay: DecisionLayout, seed: int):
    rng = np.random.default_rng(seed)
    return (
        rng.standard_normal(lay.a.shape),
        rng.standard_normal(lay.s.shape),
        rng.standard_normal(lay.slack_obs.shape),
        rng.standard_normal(lay.slack_state.shape),
    )


def functions(nlp) -> ca.Function:
    """``(W, P) -> (f, g)`` of an NLP."""
    p = nlp.problem
    return ca.Function("fg", [p["x"], p["p"]], [p["f"], p["g"]])


def jacobian_triplets(nlp) -> tuple[np.ndarray, np.ndarray]:
    """(rows, cols) of the structural nonzeros of dg/dW."""
    sparsity = ca.jacobian(nlp.problem["g"], nlp.problem["x"]).sparsity()
    return tuple(np.array(v) for v in sparsity.get_triplet())


# ---------------------------------------------------------------------------------------------
# The decision vector W
# ---------------------------------------------------------------------------------------------


@settings(max_examples=60, deadline=None)
@given(layout_specs())
def test_decision_layout_uses_every_index_once(spec):
    kind, N, n_obs, soft_obstacles, soft_states = spec
    lay = build(*spec)
    np.testing.assert_array_equal(
        every_index(lay.a, lay.s, lay.slack_obs, lay.slack_state), np.arange(lay.size)
    )
    n_states = 0 if kind == "single" else (N + 1) * N_STATES
    n_slacks = N * ((n_obs if soft_obstacles else 0) + (N_STATES if soft_states else 0))
    assert lay.size == N * N_INPUTS + n_states + n_slacks
    assert lay.slack_obs.shape == (N, n_obs if soft_obstacles else 0)
    assert lay.slack_state.shape == (N, N_STATES if soft_states else 0)
    assert lay.a.shape == (N, N_INPUTS)
    assert lay.s.shape == (N + 1, 0 if kind == "single" else N_STATES)
    np.testing.assert_array_equal(np.sort(lay.slacks), every_index(lay.slack_obs, lay.slack_state))


def test_seed_layout_order():
    # The seed's W = [a_0 .. a_{N-1}, s_0 .. s_N].
    lay = DecisionLayout.build(4, name="seed")
    np.testing.assert_array_equal(lay.a.ravel(), np.arange(4 * N_INPUTS))
    np.testing.assert_array_equal(lay.s.ravel(), 4 * N_INPUTS + np.arange(5 * N_STATES))


def test_stagewise_layout_interleaves_stages():
    N, stage = 4, N_STATES + N_INPUTS
    lay = DecisionLayout.build(N, name="stagewise")
    for k in range(N):
        np.testing.assert_array_equal(lay.s[k], stage * k + np.arange(N_STATES))
        np.testing.assert_array_equal(lay.a[k], stage * k + N_STATES + np.arange(N_INPUTS))
    np.testing.assert_array_equal(lay.s[N], stage * N + np.arange(N_STATES))


def test_single_shooting_holds_thrusts_then_slacks_and_no_states():
    N, n_obs = 5, 2
    lay = DecisionLayout.single_shooting(N, n_obs, soft_obstacles=True, soft_states=True)
    assert lay.s.shape == (N + 1, 0)
    np.testing.assert_array_equal(lay.a.ravel(), np.arange(N * N_INPUTS))
    first_slack = N * N_INPUTS
    np.testing.assert_array_equal(lay.slack_obs.ravel(), first_slack + np.arange(N * n_obs))
    assert lay.slack_state.min() == first_slack + N * n_obs
    assert DecisionLayout.single_shooting(N, n_obs).size == N * N_INPUTS
    # Soft state bounds alone: the state slacks follow the thrusts directly.
    lay = DecisionLayout.single_shooting(N, n_obs, soft_states=True)
    assert lay.slack_obs.shape == (N, 0)
    np.testing.assert_array_equal(lay.slack_state.ravel(), first_slack + np.arange(N * N_STATES))


@settings(max_examples=60, deadline=None)
@given(decision_layouts, st.integers(0, 2**32 - 1))
def test_pack_unpack_round_trip(lay, seed):
    U, X_, so, ss = random_blocks(lay, seed)
    W = lay.pack(U, X_, so, ss)
    U2, X2 = lay.unpack(W)
    np.testing.assert_array_equal(U2, U)
    np.testing.assert_array_equal(X2, X_)
    np.testing.assert_array_equal(W[lay.slack_obs], so)
    np.testing.assert_array_equal(W[lay.slack_state], ss)
    np.testing.assert_array_equal(lay.pack(*lay.unpack(W), so, ss), W)


@pytest.mark.parametrize("n_obs", [0, 2])
def test_stagewise_and_seed_hold_the_same_variables(n_obs):
    # The same plan packed both ways: W differs only by a permutation, and each block of one
    # layout maps onto the same block of the other.
    N = 6
    seed, stage = (DecisionLayout.build(N, n_obs, name=name) for name in ("seed", "stagewise"))
    assert seed.size == stage.size
    U, X_, _, _ = random_blocks(seed, 3)
    W_seed, W_stage = seed.pack(U, X_), stage.pack(U, X_)
    np.testing.assert_array_equal(np.sort(W_seed), np.sort(W_stage))
    permutation = np.empty(seed.size, dtype=int)
    permutation[seed.a] = stage.a
    permutation[seed.s] = stage.s
    np.testing.assert_array_equal(W_stage[permutation], W_seed)
    assert not np.array_equal(W_seed, W_stage)


@settings(max_examples=40, deadline=None)
@given(decision_layouts, st.integers(0, 2**32 - 1))
def test_shift_drops_the_first_node_and_repeats_the_last(lay, seed):
    U, X_, so, ss = random_blocks(lay, seed)
    W = lay.pack(U, X_, so, ss)
    shifted = lay.shift(W)
    assert shifted.shape == W.shape
    U2, X2 = lay.unpack(shifted)
    for before, after in ((U, U2), (X_, X2), (so, shifted[lay.slack_obs]),
                          (ss, shifted[lay.slack_state])):
        np.testing.assert_array_equal(after[:-1], before[1:])
        np.testing.assert_array_equal(after[-1], before[-1])


@settings(max_examples=30, deadline=None)
@given(decision_layouts, st.integers(0, 2**32 - 1))
def test_shift_fixes_a_steady_plan_and_ends_in_one(lay, seed):
    # A plan whose every node is the same is a fixed point; N shifts of any plan give one.
    U, X_, so, ss = random_blocks(lay, seed)
    steady = lay.pack(np.tile(U[-1], (lay.N, 1)), np.tile(X_[-1], (lay.N + 1, 1)))
    np.testing.assert_array_equal(lay.shift(steady), steady)
    W = lay.pack(U, X_, so, ss)
    for _ in range(lay.N + 1):
        W = lay.shift(W)
    U_end, X_end = lay.unpack(W)
    np.testing.assert_array_equal(U_end, np.tile(U[-1], (lay.N, 1)))
    np.testing.assert_array_equal(X_end, np.tile(X_[-1], (lay.N + 1, 1)))


@settings(max_examples=30, deadline=None)
@given(st.integers(1, 8), st.integers(1, 5), st.integers(0, 2**32 - 1))
def test_shift_rows_drops_the_first_row_and_repeats_the_last(n, m, seed):
    values = np.random.default_rng(seed).standard_normal((n, m))
    out = shift_rows(values)
    assert out.shape == values.shape
    np.testing.assert_array_equal(out[:-1], values[1:])
    np.testing.assert_array_equal(out[-1], values[-1])


# ---------------------------------------------------------------------------------------------
# The constraint vector g
# ---------------------------------------------------------------------------------------------


@settings(max_examples=60, deadline=None)
@given(
    horizons,
    obstacle_counts,
    st.sampled_from([(False, True, False), (False, True, True), (False, False, True),
                     (True, True, False)]),
)
def test_constraint_layout_uses_every_row_once(N, n_obs, flags):
    stagewise, multiple_shooting, state_rows = flags
    glay = ConstraintLayout.build(N, n_obs, multiple_shooting, state_rows, stagewise)
    np.testing.assert_array_equal(
        every_index(glay.init, glay.dynamics, glay.obstacles, glay.state_lower,
                    glay.state_upper),
        np.arange(glay.size),
    )
    n_dynamics = N * N_STATES if multiple_shooting else 0
    n_state = 2 * N * N_STATES if state_rows else 0
    assert glay.size == N_STATES + n_dynamics + N * n_obs + n_state


def test_constraint_shift_keeps_the_initial_condition():
    glay = ConstraintLayout.build(4, 1, state_rows=True)
    lam = np.arange(glay.size, dtype=float)
    out = glay.shift(lam)
    np.testing.assert_array_equal(out[glay.init], lam[glay.init])
    for block in (glay.dynamics, glay.obstacles, glay.state_lower, glay.state_upper):
        np.testing.assert_array_equal(out[block][:-1], lam[block][1:])
        np.testing.assert_array_equal(out[block][-1], lam[block][-1])


@pytest.mark.parametrize(
    ("call", "pattern"),
    [
        (lambda: DecisionLayout.build(3, 1, soft_obstacles=True, name="stagewise"),
         r"stagewise.*soft_obstacles=False, soft_states=False"),
        (lambda: DecisionLayout.build(3, 1, name="stagewise", soft_states=True),
         r"stagewise.*soft_obstacles=False, soft_states=False"),
        (lambda: ConstraintLayout.build(3, 0, state_rows=True, stagewise=True), "state bounds"),
        (lambda: DecisionLayout.build(3, name="diag"),
         r"layout must be one of 'seed', 'stagewise', got 'diag'"),
    ],
)
def test_layouts_reject_what_they_cannot_hold(call, pattern):
    with pytest.raises(ValueError, match=pattern):
        call()


# ---------------------------------------------------------------------------------------------
# The parameter vector P
# ---------------------------------------------------------------------------------------------


def block_shapes(N: int, n_moving: int = 0) -> dict[str, tuple[int, ...]]:
    """The shapes of P's blocks for horizon N: the references hold one row per node, the
    moving obstacles' offsets and margins one per node 1..N."""
    return {
        "s0": (N_STATES,), "s_ref": (N + 1, N_STATES), "q": (N_STATES,), "r": (N_INPUTS,),
        "qf": (N_STATES,), "a_ref": (N, N_INPUTS), "rho": (), "d": (3,),
        "qf_cross": (N_STATES, N_STATES), "moving_offset": (N, n_moving, 3),
        "moving_margin": (N, n_moving),
    }


@pytest.mark.parametrize(("N", "n_moving"), [(1, 0), (20, 0), (20, 2)])
def test_parameter_layout_uses_every_index_once(N, n_moving):
    play = ParameterLayout.build(N, n_moving)
    shapes = block_shapes(N, n_moving)
    assert set(play.names) == set(shapes)
    assert play.size == sum(int(np.prod(shape)) for shape in shapes.values())
    np.testing.assert_array_equal(
        every_index(*(getattr(play, name) for name in play.names)), np.arange(play.size)
    )
    for name, shape in shapes.items():
        assert getattr(play, name).shape == shape


@settings(max_examples=40, deadline=None)
@given(horizons, st.integers(0, 2**32 - 1))
def test_parameter_pack_unpack_round_trip(N, seed):
    play = ParameterLayout.build(N)
    rng = np.random.default_rng(seed)
    values = {name: rng.standard_normal(shape) for name, shape in block_shapes(N).items()}
    P = play.pack(**values)
    assert P.shape == (play.size,)
    back = play.unpack(P)
    assert set(back) == set(values)
    for name, value in values.items():
        np.testing.assert_array_equal(back[name], value)
    np.testing.assert_array_equal(play.pack(**back), P)


def test_parameter_pack_broadcasts_a_number_or_a_row_over_its_block():
    play = ParameterLayout.build(5)
    target, thrust = hover_state(1.0, 2.0, 3.0), np.arange(1.0, 5.0)
    values = dict(s0=0.0, s_ref=target, q=2.0, r=3.0, qf=4.0, a_ref=thrust, rho=6.0)
    blocks = play.unpack(play.pack(**values))
    np.testing.assert_array_equal(blocks["s_ref"], np.tile(target, (6, 1)))  # point-to-point
    np.testing.assert_array_equal(blocks["a_ref"], np.tile(thrust, (5, 1)))
    for name in ("s0", "q", "r", "qf", "rho"):
        np.testing.assert_array_equal(blocks[name], np.full(block_shapes(5)[name], values[name]))
    # The disturbance and the full terminal weight may be left out: nothing then.
    assert not blocks["d"].any() and not blocks["qf_cross"].any()


def test_parameter_pack_names_what_is_wrong():
    play = ParameterLayout.build(5)
    good = {name: np.zeros(shape) for name, shape in block_shapes(5).items()}
    with pytest.raises(ValueError, match="'rho'"):
        play.pack(**{k: v for k, v in good.items() if k != "rho"})
    with pytest.raises(ValueError, match="wind"):
        play.pack(**good, wind=np.zeros(3))
    with pytest.raises(ValueError, match=r"q must be numbers of shape \(12,\)"):
        play.pack(**{**good, "q": np.zeros(5)})
    with pytest.raises(ValueError, match=rf"P must have shape \({play.size},\), got \(56,\)"):
        play.unpack(np.zeros(56))


# ---------------------------------------------------------------------------------------------
# The references
# ---------------------------------------------------------------------------------------------


def test_stage_rows_takes_one_row_or_one_per_node():
    row = hover_state(1.0, 2.0, 3.0)
    np.testing.assert_array_equal(stage_rows("s_ref", row, 6, N_STATES), row)
    rows = np.tile(row, (6, 1))
    np.testing.assert_array_equal(stage_rows("s_ref", rows, 6, N_STATES), rows)


@pytest.mark.parametrize(
    ("value", "pattern"),
    [
        (np.zeros(11), r"s_ref must have shape \(12,\), got \(11,\)"),
        (np.zeros((5, 12)), r"s_ref must have shape \(12,\) or \(6, 12\), got \(5, 12\)"),
        (np.zeros((6, 4)), r"s_ref must have shape \(12,\) or \(6, 12\), got \(6, 4\)"),
        (np.full((6, 12), np.nan), r"s_ref must be finite"),
        (np.r_[np.zeros(11), np.inf], r"s_ref must be finite"),
        ("hover", r"s_ref must be a sequence of numbers, got 'hover'"),
    ],
)
def test_stage_rows_names_a_bad_reference_and_its_value(value, pattern):
    with pytest.raises(ValueError, match=pattern):
        stage_rows("s_ref", value, 6, N_STATES)


def test_a_stage_reference_defaults_to_the_configs_thrust_and_weights_and_is_frozen():
    ref = StageReference(hover_state(1.0, 0.0, 1.0))
    assert ref.a is None and ref.weights is None
    with pytest.raises(AttributeError):
        ref.weights = Weights()  # type: ignore[misc]


# ---------------------------------------------------------------------------------------------
# The NLP: dynamics, cost, derivatives
# ---------------------------------------------------------------------------------------------


def rollout(params: QuadParams, dt: float, s0, U, d=(0.0, 0.0, 0.0)) -> np.ndarray:
    """States s_0..s_N of the model's RK4 map from s0 under the thrusts U and the force d."""
    F = make_rk4(make_dynamics(params, disturbance=True), dt)
    X_ = [np.asarray(s0, dtype=float)]
    for a in U:
        X_.append(np.asarray(F(X_[-1], np.r_[a, d])).ravel())
    return np.array(X_)


def random_plan(N: int, seed: int):
    rng = np.random.default_rng(seed)
    U = A_HOVER + 0.5 * rng.standard_normal((N, N_INPUTS))
    s0 = hover_state(1.0, -1.0, 2.0) + 0.1 * rng.standard_normal(N_STATES)
    d = 0.5 * rng.standard_normal(3)
    return U, s0, d


@pytest.mark.parametrize("layout", ["seed", "stagewise"])
def test_dynamics_rows_vanish_on_a_rollout_of_the_model_and_only_there(layout):
    N, config = 5, MPCConfig(N=5)
    nlp = build_nlp(PARAMS, config, PILLARS, layout=layout)
    U, s0, d = random_plan(N, 1)
    X_ = rollout(PARAMS, config.dt, s0, U, d)
    P = nlp.playout.pack(s0=s0, s_ref=s0, q=1.0, r=1.0, qf=1.0, a_ref=0.0, rho=1.0, d=d)
    _, g = functions(nlp)(nlp.layout.pack(U, X_), P)
    g = np.asarray(g).ravel()
    assert np.abs(g[nlp.glayout.init]).max() < 1e-12
    assert np.abs(g[nlp.glayout.dynamics]).max() < 1e-12
    # Moving one node off the rollout opens the gaps into and out of it, and no other.
    X_[2, Z] += 0.1
    _, g = functions(nlp)(nlp.layout.pack(U, X_), P)
    gaps = np.abs(np.asarray(g).ravel()[nlp.glayout.dynamics]).max(axis=1)
    assert np.flatnonzero(gaps > 1e-9).tolist() == [1, 2]


def test_single_shooting_rolls_the_model_out_with_the_disturbance():
    N, config = 6, MPCConfig(N=6)
    nlp = build_nlp(PARAMS, config, PILLARS, transcription="single")
    U, s0, d = random_plan(N, 2)
    P = nlp.playout.pack(s0=s0, s_ref=s0, q=1.0, r=1.0, qf=1.0, a_ref=0.0, rho=1.0, d=d)
    U_out, X_out = nlp.trajectory(nlp.layout.pack(U, np.zeros((N + 1, 0))), P)
    np.testing.assert_array_equal(U_out.full().T, U)
    np.testing.assert_allclose(X_out.full().T, rollout(PARAMS, config.dt, s0, U, d),
                               rtol=0, atol=1e-12)
    # No states in W: no gaps to close; the state bounds are rows instead.
    assert nlp.glayout.dynamics.size == 0 and nlp.glayout.state_lower.shape == (N, N_STATES)


@pytest.mark.parametrize(
    ("config", "stage_wise"),
    [
        (MPCConfig(N=4), False),
        (MPCConfig(N=4), True),
        (MPCConfig(N=4, soft_obstacles=True, soft_states=True), True),
        (MPCConfig(N=4, terminal_cost="lqr"), True),
    ],
)
def test_the_nlp_cost_is_the_stage_costs_plus_the_terminal_cost(config, stage_wise):
    # The NLP's own J at random points equals the stage costs summed here against each node's
    # own reference, plus the terminal cost e' (diag(qf) + qf_cross) e; f adds rho times the
    # slacks.
    N = config.N
    nlp = build_nlp(PARAMS, config, PILLARS)
    rng = np.random.default_rng(5)
    f_of = functions(nlp)
    for _ in range(3):
        U = A_HOVER + rng.standard_normal((N, N_INPUTS))
        X_ = rng.standard_normal((N + 1, N_STATES))
        q, qf = rng.uniform(0.1, 10.0, N_STATES), rng.uniform(0.1, 10.0, N_STATES)
        r, rho = rng.uniform(0.1, 10.0, N_INPUTS), 7.0
        rows_s, rows_a = (N + 1, N_STATES), (N, N_INPUTS)
        s_ref = rng.standard_normal(rows_s if stage_wise else N_STATES)
        a_ref = rng.uniform(0.0, 3.0, rows_a if stage_wise else N_INPUTS)
        cross = rng.standard_normal((N_STATES, N_STATES))
        cross = cross + cross.T - 2 * np.diag(np.diag(cross))
        P = nlp.playout.pack(s0=X_[0], s_ref=s_ref, q=q, r=r, qf=qf, a_ref=a_ref, rho=rho,
                             qf_cross=cross)
        slacks = (rng.uniform(0, 1, nlp.layout.slack_obs.shape),
                  rng.uniform(0, 1, nlp.layout.slack_state.shape))
        W = nlp.layout.pack(U, X_, *slacks)
        S_ref = np.broadcast_to(s_ref, rows_s)
        A_ref = np.broadcast_to(a_ref, rows_a)
        stages = sum(stage_cost(X_[k] - S_ref[k], U[k] - A_ref[k], q, r) for k in range(N))
        eN = X_[N] - S_ref[N]
        Qf = np.diag(qf) + (cross if config.terminal_cost == "lqr" else 0.0)
        J = stages + eN @ Qf @ eN
        assert float(nlp.cost(W, P)) == pytest.approx(J, rel=1e-12)
        f, _ = f_of(W, P)
        penalty = rho * sum(s.sum() for s in slacks)
        assert float(f) == pytest.approx(J + penalty, rel=1e-12)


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


@pytest.mark.parametrize("config", [MPCConfig(N=3), MPCConfig(N=3, soft_obstacles=True,
                                                                soft_states=True, box_form="sdf")])
def test_the_nlp_derivatives_match_central_differences(config):
    obstacles = (Cylinder(1.0, 1.0, 0.5), Box(-1.0, 0.0, 1.0, 2.0, 0.0, 1.5))
    nlp = build_nlp(PARAMS, config, obstacles)
    x, p = nlp.problem["x"], nlp.problem["p"]
    derivatives = ca.Function("d", [x, p], [ca.gradient(nlp.problem["f"], x),
                                            ca.jacobian(nlp.problem["g"], x)])
    f_of = functions(nlp)
    rng = np.random.default_rng(3)
    U = A_HOVER + 0.3 * rng.standard_normal((config.N, N_INPUTS))
    # Near the obstacles, where their smooth switches bend.
    X_ = np.tile(hover_state(0.6, 1.2, 1.0), (config.N + 1, 1))
    X_ += 0.2 * rng.standard_normal(X_.shape)
    W = nlp.layout.pack(U, X_, rng.uniform(0, 1, nlp.layout.slack_obs.shape),
                        rng.uniform(0, 1, nlp.layout.slack_state.shape))
    P = nlp.playout.pack(s0=X_[0], s_ref=hover_state(2.0, 2.0, 1.0), q=rng.uniform(1, 5, 12),
                         r=1.0, qf=10.0, a_ref=A_HOVER, rho=3.0, d=(0.2, -0.1, 0.3))
    grad, jac = (v.full() for v in derivatives(W, P))
    grad = grad.ravel()
    h = 1e-6
    for i in rng.choice(nlp.n_w, size=25, replace=False):
        step = np.zeros(nlp.n_w)
        step[i] = h
        (f1, g1), (f0, g0) = f_of(W + step, P), f_of(W - step, P)
        fd_f = (float(f1) - float(f0)) / (2 * h)
        fd_g = (np.asarray(g1) - np.asarray(g0)).ravel() / (2 * h)
        assert fd_f == pytest.approx(float(grad[i]), rel=1e-6, abs=1e-5)
        np.testing.assert_allclose(fd_g, jac[:, i], rtol=1e-5, atol=1e-5)


# ---------------------------------------------------------------------------------------------
# The NLP: obstacles, bounds, softening
# ---------------------------------------------------------------------------------------------


def test_each_obstacle_row_guards_its_own_obstacle_at_its_own_node():
    # Every node far from both pillars but one, put on the axis of the second pillar: only
    # that node's row of that pillar is violated.
    N, config = 5, MPCConfig(N=5)
    nlp = build_nlp(PARAMS, config, PILLARS)
    X_ = np.tile(hover_state(-5.0, -5.0, 1.0), (N + 1, 1))
    inside = 3
    X_[inside, [X, Y]] = PILLARS[1].cx, PILLARS[1].cy
    clearance = min_clearance(X_[:, POS], PILLARS)
    assert clearance[inside] < 0 and np.all(np.delete(clearance, inside) > 1.0)
    P = nlp.playout.pack(s0=X_[0], s_ref=X_[0], q=1.0, r=1.0, qf=1.0, a_ref=0.0, rho=1.0)
    _, g = functions(nlp)(nlp.layout.pack(np.full((N, 4), A_HOVER), X_), P)
    h = np.asarray(g).ravel()[nlp.glayout.obstacles]  # row k for node k+1
    assert h.shape == (N, len(PILLARS))
    violated = np.argwhere(h < nlp.lbg[nlp.glayout.obstacles])
    assert violated.tolist() == [[inside - 1, 1]]


@pytest.mark.parametrize("bound_s0", [False, True])
def test_hard_bounds_hold_the_thrusts_and_the_states_after_s0(bound_s0):
    config = MPCConfig(N=4, bound_s0=bound_s0)
    nlp = build_nlp(PARAMS, config, PILLARS)
    lay = nlp.layout
    np.testing.assert_array_equal(nlp.lbw[lay.a], config.thrust_min)
    np.testing.assert_array_equal(nlp.ubw[lay.a], config.thrust_max)
    bounded = lay.s[0 if bound_s0 else 1:]
    np.testing.assert_array_equal(nlp.lbw[bounded], np.tile(config.state_lower, (len(bounded), 1)))
    np.testing.assert_array_equal(nlp.ubw[bounded], np.tile(config.state_upper, (len(bounded), 1)))
    # A measured s0 past a bound is free unless bound_s0 asks otherwise: s_0 = s0 fixes it.
    assert np.all(np.isinf(nlp.lbw[lay.s[0]])) != bound_s0
    # The obstacles are h >= 0, the initial condition and the gaps equalities.
    glay = nlp.glayout
    assert np.all(nlp.lbg[glay.obstacles] == 0) and np.all(np.isinf(nlp.ubg[glay.obstacles]))
    eq = np.concatenate([glay.init, glay.dynamics.ravel()])
    assert np.all(nlp.lbg[eq] == 0) and np.all(nlp.ubg[eq] == 0)
    assert sorted(np.flatnonzero(nlp.equality)) == sorted(eq)


def test_soft_state_bounds_soften_the_state_rows_and_keep_obstacles_hard():
    config = MPCConfig(soft_states=True)
    N = config.N
    nlp = build_nlp(PARAMS, config, PILLARS)
    lay, glay = nlp.layout, nlp.glayout
    assert lay.slack_state.shape == (N, N_STATES)
    assert lay.slack_obs.shape == (N, 0)
    np.testing.assert_array_equal(nlp.lbw[lay.slack_state], 0.0)
    assert np.all(np.isinf(nlp.ubw[lay.slack_state]))
    # The states are free in W: their bounds are rows, each softened by its own slack.
    assert np.all(np.isinf(nlp.lbw[lay.s])) and np.all(np.isinf(nlp.ubw[lay.s]))
    np.testing.assert_array_equal(nlp.lbg[glay.state_lower], np.tile(config.state_lower, (N, 1)))
    np.testing.assert_array_equal(nlp.ubg[glay.state_upper], np.tile(config.state_upper, (N, 1)))
    rows, cols = jacobian_triplets(nlp)
    for k in range(N):
        for i in range(N_STATES):
            for block in (glay.state_lower, glay.state_upper):
                used = np.sort(cols[rows == block[k, i]])
                np.testing.assert_array_equal(
                    used, np.sort([lay.s[k + 1, i], lay.slack_state[k, i]])
                )
    # The obstacle rows touch no slack: obstacles stay hard.
    assert not np.isin(cols[np.isin(rows, glay.obstacles)], lay.slacks).any()


def test_soft_obstacles_soften_the_obstacle_rows_only():
    # MPCConfig.soft_obstacles softens the obstacles and nothing else: the state bounds stay
    # bounds on W, and each obstacle row of node k+1 gets a slack of its own.
    config = MPCConfig(N=5, soft_obstacles=True)
    nlp = build_nlp(PARAMS, config, PILLARS)
    lay, glay = nlp.layout, nlp.glayout
    assert lay.slack_obs.shape == (5, len(PILLARS)) and lay.slack_state.size == 0
    assert glay.state_lower.size == 0
    np.testing.assert_array_equal(nlp.lbw[lay.s[1:]], np.tile(config.state_lower, (5, 1)))
    rows, cols = jacobian_triplets(nlp)
    for k in range(5):
        for j in range(len(PILLARS)):
            used = cols[rows == glay.obstacles[k, j]]
            assert np.isin(used, lay.s[k + 1]).sum() == used.size - 1
            assert lay.slack_obs[k, j] in used
    # A slack lifts its row one for one: h + sigma >= 0.
    P = nlp.playout.pack(s0=0.0, s_ref=0.0, q=1.0, r=1.0, qf=1.0, a_ref=0.0, rho=1.0)
    W = nlp.layout.pack(np.zeros((5, 4)), np.zeros((6, 12)))
    W2 = W.copy()
    W2[lay.slack_obs[2, 1]] = 0.25
    (_, g), (_, g2) = functions(nlp)(W, P), functions(nlp)(W2, P)
    diff = (np.asarray(g2) - np.asarray(g)).ravel()
    np.testing.assert_allclose(diff[glay.obstacles[2, 1]], 0.25, rtol=1e-12)
    assert np.count_nonzero(diff) == 1


@pytest.mark.parametrize(("layout", "soft_states"), [("seed", True), ("seed", False),
                                                    ("stagewise", False)])
@pytest.mark.parametrize("n_obs", [0, 2])
def test_problem_size(layout, soft_states, n_obs):
    # W: N thrust vectors, N+1 states, and with soft state bounds one slack per state of
    # s_1..s_N. g: s0, N gaps, the obstacles at s_1..s_N, and with soft state bounds a lower
    # and an upper row per state of s_1..s_N (hard ones are bounds on W, not rows).
    N = 6
    nlp = build_nlp(PARAMS, MPCConfig(N=N, soft_states=soft_states), PILLARS[:n_obs],
                    layout=layout)
    n_soft = N * N_STATES if soft_states else 0
    assert nlp.n_w == N_INPUTS * N + N_STATES * (N + 1) + n_soft
    assert nlp.n_g == N_STATES + N_STATES * N + n_obs * N + 2 * n_soft
    assert nlp.problem["x"].numel() == nlp.n_w and nlp.problem["g"].numel() == nlp.n_g
    assert len(nlp.lbw) == nlp.n_w and len(nlp.lbg) == nlp.n_g


def test_both_layouts_transcribe_the_same_problem():
    N, config = 5, MPCConfig(N=5)
    obstacles = [Cylinder(1.0, 1.0, 0.3)]
    seed = build_nlp(PARAMS, config, obstacles, layout="seed")
    stage = build_nlp(PARAMS, config, obstacles, layout="stagewise")
    rng = np.random.default_rng(1)
    U = A_HOVER + 0.5 * rng.standard_normal((N, N_INPUTS))
    X_ = 0.3 * rng.standard_normal((N + 1, N_STATES))
    p = rng.uniform(0.5, 2.0, seed.playout.size)

    def evaluate(nlp):
        f, g = functions(nlp)(nlp.layout.pack(U, X_), p)
        return float(f), np.asarray(g).ravel()

    (f1, g1), (f2, g2) = evaluate(seed), evaluate(stage)
    assert f1 == pytest.approx(f2, rel=1e-12)
    for block in ("init", "dynamics", "obstacles"):
        np.testing.assert_allclose(
            g1[getattr(seed.glayout, block)], g2[getattr(stage.glayout, block)], atol=1e-12
        )
    for bounds in ("lbw", "ubw"):
        a, b = getattr(seed, bounds), getattr(stage, bounds)
        np.testing.assert_array_equal(a[seed.layout.s], b[stage.layout.s])
        np.testing.assert_array_equal(a[seed.layout.a], b[stage.layout.a])


def test_stagewise_constraints_couple_neighbouring_stages_only():
    N = 5
    nlp = build_nlp(PARAMS, MPCConfig(N=N), [Cylinder(1.0, 1.0, 0.3)], layout="stagewise")
    rows, cols = jacobian_triplets(nlp)
    lay, glay = nlp.layout, nlp.glayout
    for k in range(N):
        allowed = np.concatenate([lay.s[k], lay.a[k], lay.s[k + 1]])
        used = cols[np.isin(rows, glay.dynamics[k])]
        assert np.isin(used, allowed).all()
        used = cols[np.isin(rows, glay.obstacles[k])]
        assert np.isin(used, lay.s[k + 1]).all() and used.size > 0


def test_stagewise_constraints_are_ordered_by_stage():
    # Stage k holds s_k, a_k, the dynamics from s_k and the path constraints on s_k. Ordered
    # stage by stage, the stage of the first variable each row of g touches never decreases.
    nlp = build_nlp(PARAMS, MPCConfig(N=5), PILLARS, layout="stagewise")
    rows, cols = jacobian_triplets(nlp)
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


@pytest.mark.parametrize(
    ("kwargs", "pattern"),
    [
        ({"transcription": "collocation"},
         r"transcription must be one of 'multiple', 'single', got 'collocation'"),
        ({"layout": "diagonal"}, r"layout must be one of 'seed', 'stagewise', got 'diagonal'"),
        ({"transcription": "single", "layout": "stagewise"}, "single shooting"),
        ({"obstacles": [(3.0, 3.0, 0.3)]},
         r"obstacles\[0\] must be a Cylinder or Box or Moving, got tuple: \(3\.0, 3\.0, 0\.3\)"),
        ({"config": MPCConfig(soft_states=True), "layout": "stagewise"}, "stagewise"),
    ],
)
def test_build_nlp_names_what_it_cannot_build(kwargs, pattern):
    args = {"params": PARAMS, "config": MPCConfig(N=3), **kwargs}
    with pytest.raises(ValueError, match=pattern):
        build_nlp(**args)
