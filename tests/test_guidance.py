"""Tests of global guidance: stage-wise references in the NLP, the planner, the reference that
advances with progress, and the guided closed loop.

The references are checked against independent computations: the objective recomputed in numpy
with a reference per node, an exact trajectory of the model (a constant-velocity glide at hover
thrust, which the tracking NLP must reproduce at zero cost), the exact clearance of the planned
path, and the speed and acceleration of the time law worked out by differences.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from quadlab import scenarios
from quadlab.dynamics import POS, VEL, VX, X, hover_state, hover_thrust
from quadlab.nmpc import NMPC, build_nlp, stage_cost
from quadlab.obstacles import Cylinder
from quadlab.params import MPCConfig, QuadParams
from quadlab.rti import RTIController
from quadlab.sizes import N_INPUTS, N_STATES

PARAMS = QuadParams()
CONFIG = MPCConfig()
N = CONFIG.N
A_HOVER = hover_thrust(PARAMS)


# ---------------------------------------------------------------------------------------------
# Stage-wise references in the NLP
# ---------------------------------------------------------------------------------------------


def glide(v: float = 1.0, start=(0.0, 0.0, 1.5), n: int = N + 1) -> np.ndarray:
    """A level glide along x at speed v [m/s]: an exact trajectory of the model at hover
    thrust, sampled at the NMPC's nodes (n, 12)."""
    ref = np.tile(hover_state(*start), (n, 1))
    ref[:, X] += v * CONFIG.dt * np.arange(n)
    ref[:, VX] = v
    return ref


@pytest.mark.parametrize("name", ["three-pillars", "crossing-walls"])
def test_point_to_point_is_every_node_given_the_target(name):
    sc = scenarios.get(name)
    nmpc = NMPC(PARAMS, CONFIG, sc.obstacles)
    one = nmpc.solve(sc.start, sc.target)
    every = nmpc.solve(
        sc.start, np.tile(sc.target, (N + 1, 1)), a_ref=np.full((N, N_INPUTS), A_HOVER)
    )
    assert one.success and every.success
    np.testing.assert_array_equal(every.U, one.U)
    np.testing.assert_array_equal(every.X, one.X)
    assert every.cost == one.cost and every.iterations == one.iterations
    # The same holds one warm-started sample later.
    s1 = one.X[1]
    again = nmpc.solve(s1, sc.target, nmpc.next_warm_start(one))
    again_every = nmpc.solve(s1, np.tile(sc.target, (N + 1, 1)), nmpc.next_warm_start(every))
    np.testing.assert_array_equal(again_every.U, again.U)


def test_the_objective_weighs_each_node_against_its_own_reference():
    nlp = build_nlp(PARAMS, CONFIG.with_(N=4), [Cylinder(1.0, 1.0, 0.3)])
    n = 4
    rng = np.random.default_rng(3)
    U = A_HOVER + rng.standard_normal((n, N_INPUTS))
    X = rng.standard_normal((n + 1, N_STATES))
    W = nlp.layout.pack(U, X, slack_state=np.zeros(nlp.layout.slack_state.shape))
    s_ref, a_ref = rng.standard_normal((n + 1, N_STATES)), rng.uniform(0, 3, (n, N_INPUTS))
    q, r, qf = rng.uniform(1, 9, N_STATES), rng.uniform(1, 9, N_INPUTS), rng.uniform(1, 9, 12)
    P = nlp.playout.pack(s0=X[0], s_ref=s_ref, q=q, r=r, qf=qf, a_ref=a_ref, rho=5.0)
    stages = sum(stage_cost(X[k] - s_ref[k], U[k] - a_ref[k], q, r) for k in range(n))
    terminal = (X[n] - s_ref[n]) @ np.diag(qf) @ (X[n] - s_ref[n])
    assert float(nlp.cost(W, P)) == pytest.approx(stages + terminal, rel=1e-12)
    f = ca.Function("f", [nlp.problem["x"], nlp.problem["p"]], [nlp.problem["f"]])
    assert float(f(W, P)) == pytest.approx(stages + terminal, rel=1e-12)


@pytest.fixture(scope="module")
def free_nmpc():
    return NMPC(PARAMS, CONFIG, solver_options={"ipopt.tol": 1e-10})


def test_a_moving_reference_that_the_model_can_fly_is_tracked_exactly(free_nmpc):
    ref = glide(1.2)
    sol = free_nmpc.solve(ref[0], ref)
    assert sol.success
    np.testing.assert_allclose(sol.X, ref, atol=1e-5)
    np.testing.assert_allclose(sol.U, A_HOVER, atol=1e-4)
    assert sol.cost < 1e-8
    # One target for every node cannot do that: it pulls the glide to a stop.
    stop = free_nmpc.solve(ref[0], ref[-1])
    assert stop.cost > 1.0 and abs(stop.X[-1, VX]) < abs(ref[-1, VX]) - 0.1


def test_the_rti_tracks_stage_wise_references_too():
    rti = RTIController(PARAMS)
    ref = glide(0.8)
    sol = rti.solve(ref[0], ref)
    assert sol.success
    np.testing.assert_allclose(sol.X[:, POS], ref[:, POS], atol=1e-3)
    np.testing.assert_allclose(sol.X[:, VEL], ref[:, VEL], atol=1e-3)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"s_ref": np.zeros((N, N_STATES))}, r"s_ref must have shape \(12,\) or \(21, 12\)"),
        ({"s_ref": np.zeros(13)}, r"s_ref must have shape \(12,\)"),
        ({"s_ref": np.full((N + 1, N_STATES), np.nan)}, r"s_ref must be finite"),
        ({"a_ref": np.zeros((N + 1, N_INPUTS))}, r"a_ref must have shape \(4,\) or \(20, 4\)"),
        ({"a_ref": np.zeros(3)}, r"a_ref must have shape \(4,\)"),
    ],
)
def test_bad_references_are_refused_by_name(free_nmpc, kwargs, match):
    args = {"s_ref": hover_state(1.0, 0.0, 1.0)} | kwargs
    with pytest.raises(ValueError, match=match):
        free_nmpc.solve(hover_state(0.0, 0.0, 1.0), **args)
