"""Tests of quadlab.layout: where every block of W, g and P lives.

Each layout must use every position exactly once, pack and unpack must be inverse, and the
receding-horizon shift must drop the first node and repeat the last. The expected sizes are
counted here from the OCP (N thrust vectors, N+1 states, one slack per constraint softened:
n_obs per stage for the obstacles, 12 per stage for the state bounds).
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from quadlab.layout import ConstraintLayout, DecisionLayout, ParameterLayout, shift_rows
from quadlab.sizes import N_INPUTS, N_STATES

horizons = st.integers(min_value=1, max_value=12)
obstacle_counts = st.integers(min_value=0, max_value=4)


@st.composite
def layout_specs(draw) -> tuple[str, int, int, bool, bool | None]:
    """(kind, N, n_obs, soft, soft_states) of any W layout: seed (hard or soft), stage-wise
    (hard) or single shooting; soft_states None means "as soft"."""
    kind = draw(st.sampled_from(["seed", "stagewise", "single"]))
    soft = draw(st.booleans()) and kind != "stagewise"
    states = [None, False] if kind == "stagewise" else [None, False, True]
    soft_states = draw(st.sampled_from(states))
    return kind, draw(horizons), draw(obstacle_counts), soft, soft_states


def build(kind: str, N: int, n_obs: int, soft: bool, soft_states: bool | None) -> DecisionLayout:
    if kind == "single":
        return DecisionLayout.single_shooting(N, n_obs, soft, soft_states)
    return DecisionLayout.build(N, n_obs, soft, kind, soft_states)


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


# ---------------------------------------------------------------------------------------------
# The decision vector W
# ---------------------------------------------------------------------------------------------


@settings(max_examples=60, deadline=None)
@given(layout_specs())
def test_decision_layout_uses_every_index_once(spec):
    kind, N, n_obs, soft, soft_states = spec
    lay = build(*spec)
    np.testing.assert_array_equal(
        every_index(lay.a, lay.s, lay.slack_obs, lay.slack_state), np.arange(lay.size)
    )
    n_states = 0 if kind == "single" else (N + 1) * N_STATES
    states_softened = soft if soft_states is None else soft_states
    n_slacks = N * ((n_obs if soft else 0) + (N_STATES if states_softened else 0))
    assert lay.size == N * N_INPUTS + n_states + n_slacks
    assert lay.slack_obs.shape == (N, n_obs if soft else 0)
    assert lay.slack_state.shape == (N, N_STATES if states_softened else 0)
    assert lay.a.shape == (N, N_INPUTS)
    assert lay.s.shape == (N + 1, 0 if kind == "single" else N_STATES)
    np.testing.assert_array_equal(np.sort(lay.slacks), every_index(lay.slack_obs, lay.slack_state))


def test_seed_layout_order():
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
    lay = DecisionLayout.single_shooting(N, n_obs, soft=True)
    assert lay.s.shape == (N + 1, 0)
    np.testing.assert_array_equal(lay.a.ravel(), np.arange(N * N_INPUTS))
    first_slack = N * N_INPUTS
    np.testing.assert_array_equal(lay.slack_obs.ravel(), first_slack + np.arange(N * n_obs))
    assert lay.slack_state.min() == first_slack + N * n_obs
    assert DecisionLayout.single_shooting(N, n_obs).size == N * N_INPUTS
    # Soft state bounds alone: the state slacks follow the thrusts directly.
    lay = DecisionLayout.single_shooting(N, n_obs, soft=False, soft_states=True)
    assert lay.slack_obs.shape == (N, 0)
    np.testing.assert_array_equal(lay.slack_state.ravel(), first_slack + np.arange(N * N_STATES))


@settings(max_examples=60, deadline=None)
@given(decision_layouts, st.integers(0, 2**32 - 1))
def test_pack_unpack_round_trip(lay, seed):
    U, X, so, ss = random_blocks(lay, seed)
    W = lay.pack(U, X, so, ss)
    U2, X2 = lay.unpack(W)
    np.testing.assert_array_equal(U2, U)
    np.testing.assert_array_equal(X2, X)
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
    U, X, _, _ = random_blocks(seed, 3)
    W_seed, W_stage = seed.pack(U, X), stage.pack(U, X)
    np.testing.assert_array_equal(np.sort(W_seed), np.sort(W_stage))
    permutation = np.empty(seed.size, dtype=int)
    permutation[seed.a] = stage.a
    permutation[seed.s] = stage.s
    np.testing.assert_array_equal(W_stage[permutation], W_seed)
    assert not np.array_equal(W_seed, W_stage)


@settings(max_examples=40, deadline=None)
@given(decision_layouts, st.integers(0, 2**32 - 1))
def test_shift_drops_the_first_node_and_repeats_the_last(lay, seed):
    U, X, so, ss = random_blocks(lay, seed)
    W = lay.pack(U, X, so, ss)
    shifted = lay.shift(W)
    assert shifted.shape == W.shape
    U2, X2 = lay.unpack(shifted)
    for before, after in ((U, U2), (X, X2), (so, shifted[lay.slack_obs]),
                          (ss, shifted[lay.slack_state])):
        np.testing.assert_array_equal(after[:-1], before[1:])
        np.testing.assert_array_equal(after[-1], before[-1])


@settings(max_examples=30, deadline=None)
@given(decision_layouts, st.integers(0, 2**32 - 1))
def test_shift_fixes_a_steady_plan_and_ends_in_one(lay, seed):
    # A plan whose every node is the same is a fixed point; N shifts of any plan give one.
    U, X, so, ss = random_blocks(lay, seed)
    steady = lay.pack(np.tile(U[-1], (lay.N, 1)), np.tile(X[-1], (lay.N + 1, 1)))
    np.testing.assert_array_equal(lay.shift(steady), steady)
    W = lay.pack(U, X, so, ss)
    for _ in range(lay.N + 1):
        W = lay.shift(W)
    U_end, X_end = lay.unpack(W)
    np.testing.assert_array_equal(U_end, np.tile(U[-1], (lay.N, 1)))
    np.testing.assert_array_equal(X_end, np.tile(X[-1], (lay.N + 1, 1)))


def test_shift_rows():
    values = np.arange(6).reshape(3, 2)
    np.testing.assert_array_equal(shift_rows(values), [[2, 3], [4, 5], [4, 5]])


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


def test_layouts_reject_what_they_cannot_hold():
    with pytest.raises(ValueError, match="soft"):
        DecisionLayout.build(3, 1, soft=True, name="stagewise")
    with pytest.raises(ValueError, match=r"soft_states=False"):
        DecisionLayout.build(3, 1, name="stagewise", soft_states=True)
    with pytest.raises(ValueError, match="soft"):
        DecisionLayout.build(3, 1, soft=True, name="stagewise", soft_states=False)
    with pytest.raises(ValueError, match="state bounds"):
        ConstraintLayout.build(3, 0, state_rows=True, stagewise=True)
    with pytest.raises(ValueError, match=r"layout must be one of 'seed', 'stagewise', got 'diag'"):
        DecisionLayout.build(3, name="diag")


# ---------------------------------------------------------------------------------------------
# The parameter vector P
# ---------------------------------------------------------------------------------------------

def block_shapes(N: int) -> dict[str, tuple[int, ...]]:
    """The shapes of P's blocks for horizon N: the references hold one row per node."""
    return {
        "s0": (N_STATES,), "s_ref": (N + 1, N_STATES), "q": (N_STATES,), "r": (N_INPUTS,),
        "qf": (N_STATES,), "a_ref": (N, N_INPUTS), "rho": (), "d": (3,),
        "qf_cross": (N_STATES, N_STATES),
    }


def test_parameter_layout_uses_every_index_once():
    play = ParameterLayout.build(20)
    assert play.names == tuple(block_shapes(20))
    # s0, diag Q, diag Qf; s_ref of 21 nodes; diag R; a_ref of 20 stages; rho; the force d;
    # the off-diagonal terminal weight.
    assert play.size == (
        3 * N_STATES + 21 * N_STATES + N_INPUTS + 20 * N_INPUTS + 1 + 3 + N_STATES**2
    )
    np.testing.assert_array_equal(
        every_index(*(getattr(play, name) for name in play.names)), np.arange(play.size)
    )
    for name, shape in block_shapes(20).items():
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


def test_parameter_pack_broadcasts_a_number_over_its_block():
    play = ParameterLayout.build(5)
    values = dict(s0=0.0, s_ref=1.0, q=2.0, r=3.0, qf=4.0, a_ref=5.0, rho=6.0)
    P = play.pack(**values)
    for name, value in values.items():
        np.testing.assert_array_equal(P[getattr(play, name)], np.full(block_shapes(5)[name], value))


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
