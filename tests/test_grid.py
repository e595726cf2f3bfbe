"""Tests of quadlab.grid: the time grid, its NLP against an independent integrator, its checks."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from quadlab.dynamics import hover_state, hover_thrust, make_dynamics
from quadlab.grid import (
    TimeGrid,
    control_period,
    stage_weights,
    time_grid,
    with_grid,
    with_steps,
)
from quadlab.nmpc import NMPC
from quadlab.ocp import build_nlp
from quadlab.params import MPCConfig, QuadParams
from quadlab.scenarios import Scenario
from quadlab.simulate import Plant, closed_loop
from quadlab.sizes import N_INPUTS

PARAMS = QuadParams()
REFINED = TimeGrid.refined(fine=0.02, n_fine=5, coarse=0.1, horizon=2.0)
HOVER = Scenario("hover", (), hover_state(0.0, 0.0, 1.0), hover_state(0.0, 0.0, 1.0), 0.2)


def test_refined_grid_keeps_the_horizon_with_few_steps():
    assert REFINED.steps[:5] == (0.02,) * 5 and set(REFINED.steps[5:]) == {0.1}
    assert REFINED.horizon == pytest.approx(2.0, abs=1e-12)
    assert REFINED.N == 24
    t = REFINED.node_times
    assert t[0] == 0.0 and np.allclose(np.diff(t), REFINED.steps)


def test_the_default_config_is_the_uniform_grid_of_its_dt():
    config = MPCConfig()
    assert time_grid(config) == TimeGrid.uniform(0.1, 20)
    assert control_period(config) == config.dt
    assert stage_weights(config) == (1.0,) * 20


def test_an_explicit_uniform_grid_is_the_same_nlp():
    """The course's grid named explicitly transcribes to the very same expressions."""
    plain = build_nlp(PARAMS, MPCConfig())
    named = build_nlp(PARAMS, with_grid(MPCConfig(), TimeGrid.uniform(0.1, 20)))
    for key in ("f", "g"):
        assert str(plain.problem[key]) == str(named.problem[key])


def _ivp_rollout(s0, U, grid):
    """The model's flight under the thrusts U (N, 4), piecewise constant on the grid, by an
    adaptive Runge-Kutta at tight tolerances."""
    f = make_dynamics(PARAMS, "full", disturbance=True)
    X, t = [np.asarray(s0, dtype=float)], grid.node_times
    for k in range(grid.N):
        u = np.concatenate([U[k], np.zeros(3)])
        sol = solve_ivp(lambda _, s, u=u: np.asarray(f(s, u)).ravel(), (t[k], t[k + 1]), X[-1],
                        method="DOP853", rtol=1e-12, atol=1e-12)
        X.append(sol.y[:, -1])
    return np.array(X)


def _thrusts(grid, seed=3, spread=0.01):
    """Thrusts that roll and pitch the vehicle about hover, changing every interval [N]."""
    rng = np.random.default_rng(seed)
    return hover_thrust(PARAMS) + spread * rng.standard_normal((grid.N, N_INPUTS))


@pytest.mark.parametrize("grid", [REFINED, TimeGrid.refined(0.05, 2, 0.1, 1.0),
                                  TimeGrid((0.03, 0.07, 0.1, 0.2))])
def test_each_interval_integrates_over_its_own_step(grid):
    """The rollout of the NLP on a non-uniform grid against solve_ivp: RK4's error, not the
    error of a wrong step (which a uniform step of the first would make)."""
    config = with_grid(MPCConfig(), grid)
    nlp = build_nlp(PARAMS, config, transcription="single")
    s0 = hover_state(0.0, 0.0, 1.0)
    U = _thrusts(grid)
    P = NMPC(PARAMS, config, solver=None, transcription="single").parameters(s0, s0)
    X = np.asarray(nlp.trajectory(U.ravel(), P)[1]).T
    reference = _ivp_rollout(s0, U, grid)
    err = np.max(np.abs(X - reference))
    assert err < 2e-4  # RK4 at steps up to 0.2 s, the vehicle tumbling slowly (~0.5 rad)
    wrong = _ivp_rollout(s0, U, TimeGrid.uniform(grid.steps[0], grid.N))
    assert np.max(np.abs(X[-1] - wrong[-1])) > 1e3 * err


def test_the_shooting_gaps_of_the_ivp_solution_are_rk4_small():
    """The dynamics rows of multiple shooting vanish, to RK4's local error, at the states that
    an independent integrator reaches on the refined grid."""
    config = with_grid(MPCConfig(), REFINED)
    nlp = build_nlp(PARAMS, config)
    s0 = hover_state(0.0, 0.0, 1.0)
    U = _thrusts(REFINED)
    X = _ivp_rollout(s0, U, REFINED)
    P = NMPC(PARAMS, config, solver=None).parameters(s0, s0)
    g = np.asarray(ca.Function("g", [nlp.problem["x"], nlp.problem["p"]], [nlp.problem["g"]])(
        nlp.layout.pack(U, X), P)).ravel()
    gaps = np.abs(g[nlp.glayout.dynamics])
    fine, coarse = gaps[:5].max(), gaps[5:].max()
    assert fine < 1e-7 and coarse < 1e-4
    # RK4's local error is O(h^5): (0.1 / 0.02)^5 = 3125 between the two step lengths.
    assert 1000 < coarse / fine < 10000


@pytest.mark.parametrize("grid", [REFINED, TimeGrid.uniform(0.02, 100), TimeGrid.uniform(0.1, 20)])
def test_a_fine_and_a_coarse_grid_mean_the_same_cost(grid):
    """A vehicle hovering still away from its target has the same stage cost l at every node,
    so J = (T / dt) l + terminal on any grid of horizon T."""
    config = with_grid(MPCConfig(), grid)
    nmpc = NMPC(PARAMS, config, solver=None)
    s0, target = hover_state(0.3, -0.2, 1.0), hover_state(0.0, 0.0, 1.0)
    U = np.full((grid.N, N_INPUTS), hover_thrust(PARAMS))
    X = np.tile(s0, (grid.N + 1, 1))
    P = nmpc.parameters(s0, target)
    J = float(nmpc.nlp.cost(nmpc.nlp.layout.pack(U, X), P))
    e = s0 - target
    q, qf = np.array(config.q_diag), np.array(config.qf_diag)
    expected = 2.0 / config.dt * np.sum(q * e * e) + np.sum(qf * e * e)
    assert J == pytest.approx(expected, rel=1e-12)


# ---------------------------------------------------------------------------------------------
# Bad input: a ValueError naming the field and the value
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize(("make", "pattern"), [
    (lambda: TimeGrid((0.02, -0.1)), r"TimeGrid\.steps\[1\] must be > 0, got -0\.1"),
    (lambda: TimeGrid((float("nan"),)), r"TimeGrid\.steps\[0\].*nan"),
    (lambda: TimeGrid((0.1, float("inf"))), r"TimeGrid\.steps\[1\].*inf"),
    (lambda: TimeGrid(()), r"TimeGrid\.steps must be a non-empty"),
    (lambda: TimeGrid.uniform(0.0, 5), r"dt must be > 0, got 0\.0"),
    (lambda: TimeGrid.refined(0.02, 3, 0.1, 2.0), r"1\.94.* whole number of coarse steps"),
    (lambda: TimeGrid.refined(0.02, 200, 0.1, 2.0), r"whole number of coarse steps"),
    (lambda: MPCConfig(grid=REFINED), r"MPCConfig\.grid has 24 steps but MPCConfig\.N = 20"),
    (lambda: MPCConfig(grid=(0.1,) * 20), r"MPCConfig\.grid must be a TimeGrid"),
    (lambda: MPCConfig(control_period=0.2),
     r"MPCConfig\.control_period = 0\.2 s must not exceed the grid's first step, 0\.1"),
    (lambda: with_grid(MPCConfig(), REFINED, 0.05),
     r"control_period = 0\.05 s must not exceed the grid's first step, 0\.02"),
    (lambda: MPCConfig(control_period=-0.01), r"MPCConfig\.control_period must be > 0, got -0\.01"),
    (lambda: MPCConfig(control_period=float("nan")), r"MPCConfig\.control_period.*nan"),
])
def test_bad_grids_and_periods_raise_naming_the_field(make, pattern):
    with pytest.raises(ValueError, match=pattern):
        make()


def test_a_control_period_that_is_not_a_whole_number_of_plant_steps_raises():
    nmpc = NMPC(PARAMS, MPCConfig(control_period=0.025), solver=None)
    with pytest.raises(ValueError, match=r"control_period = 0\.025 must be a whole multiple of "
                                         r"Plant\.dt_plant = 0\.01"):
        closed_loop(nmpc, HOVER, Plant())


def test_a_shorter_horizon_keeps_the_first_steps():
    fast = with_grid(MPCConfig(), REFINED, control_period=0.02)
    short = with_steps(fast, 10)
    assert short.N == 10 and time_grid(short).steps == REFINED.steps[:10]
    assert control_period(short) == 0.02
    assert with_steps(MPCConfig(), 10) == MPCConfig(N=10)
