"""Tests of quadlab.rti: the real-time iteration, its Gauss-Newton Hessian and its fallback.

The Hessian is checked against second differences of the NLP's objective; the iterated RTI
against a tightly converged IPOPT solve; the step count against the solver calls counted here.
"""

from __future__ import annotations

import logging

import casadi as ca
import numpy as np
import pytest

from quadlab import rti as rti_module
from quadlab import scenarios
from quadlab._validate import choices
from quadlab.dynamics import hover_state, hover_thrust
from quadlab.layout import shift_rows
from quadlab.nmpc import NMPC, build_nlp
from quadlab.obstacles import Cylinder
from quadlab.params import MPCConfig, QuadParams
from quadlab.rti import QP_SOLVERS, QPSolver, RTIController, gauss_newton_hessian
from quadlab.simulate import closed_loop
from quadlab.sizes import N_INPUTS, N_STATES

PARAMS = QuadParams()
# Hard state bounds: hpipm's stage-wise QP has no slacks.
HARD = MPCConfig(soft_states=False)
START, TARGET = hover_state(0.0, 0.0, 1.0), hover_state(1.0, 0.5, 1.5)


@pytest.fixture(scope="module")
def rti() -> RTIController:
    return RTIController(PARAMS, HARD)


class CountingStep:
    """Wraps ``RTIController._step``: counts the Gauss-Newton steps, records the size max |dw|
    of each and makes step number ``fail_at`` fail (its QP reporting an infeasible problem)."""

    def __init__(self, step, fail_at: int | None = None) -> None:
        self.step, self.fail_at, self.calls, self.sizes = step, fail_at, 0, []

    def __call__(self, *args):
        step = self.step(*args)
        self.calls += 1
        self.sizes.append(step.size)
        if self.calls == self.fail_at:
            record = step.record._replace(status="Infeasible_Problem_Detected")
            step = step._replace(ok=False, record=record)
        return step


# ---------------------------------------------------------------------------------------------
# Steps
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("first_iterations", [1, 4])
def test_iterations_count_the_steps_taken(monkeypatch, first_iterations):
    rti = RTIController(PARAMS, HARD, first_iterations=first_iterations)
    spy = CountingStep(rti._step)
    monkeypatch.setattr(rti, "_step", spy)
    cold = rti.solve(START, TARGET)
    assert cold.success, cold.status
    assert cold.iterations == spy.calls == first_iterations
    # One QP per step, logged against the solve it belongs to.
    assert [q.solve for q in rti.qp_log] == [0] * first_iterations
    warm = rti.solve(cold.X[1], TARGET, rti.next_warm_start(cold))
    assert warm.iterations == spy.calls - first_iterations == 1
    assert len(rti.qp_log) == first_iterations + 1 and rti.qp_log[-1].solve == 1
    assert rti.last_qp_iterations == rti.qp_log[-1].iterations > 0


def test_a_failed_step_ends_the_iteration_and_is_counted(monkeypatch):
    rti = RTIController(PARAMS, HARD, first_iterations=5)
    spy = CountingStep(rti._step, fail_at=2)
    monkeypatch.setattr(rti, "_step", spy)
    sol = rti.solve(START, TARGET)
    assert spy.calls == 2
    assert sol.iterations == 2
    assert not sol.success and sol.status == "Infeasible_Problem_Detected"
    # The plan is the point the failed step started from: the first step's.
    one = RTIController(PARAMS, HARD, first_iterations=1).solve(START, TARGET)
    np.testing.assert_allclose(sol.W, one.W, atol=1e-9)


def test_rti_converges_to_the_nlp_solution_when_iterated():
    exact = NMPC(PARAMS, HARD, solver_options={"ipopt.tol": 1e-10})
    reference = exact.solve(START, TARGET)
    sol = RTIController(PARAMS, HARD, first_iterations=15).solve(START, TARGET)
    assert reference.success and sol.success, (reference.status, sol.status)
    assert sol.cost == pytest.approx(reference.cost, rel=1e-6)
    np.testing.assert_allclose(sol.U, reference.U, atol=1e-4)


def test_the_default_rti_keeps_the_state_bounds_hard():
    # hpipm's stage-wise QP has no slacks: the RTI's config is the hard one (MPCConfig()'s
    # default), and a soft config is refused by name.
    rti = RTIController()
    assert rti.config == HARD
    lay, nlp = rti.nlp.layout, rti.nlp
    assert lay.name == "stagewise" and lay.slacks.size == 0
    np.testing.assert_array_equal(nlp.lbw[lay.s[1:]], np.tile(HARD.state_lower, (rti.N, 1)))
    np.testing.assert_array_equal(nlp.ubw[lay.s[1:]], np.tile(HARD.state_upper, (rti.N, 1)))
    assert nlp.glayout.state_lower.size == 0
    with pytest.raises(ValueError, match=r"soft_states=False"):
        RTIController(PARAMS, MPCConfig(soft_states=True))


# ---------------------------------------------------------------------------------------------
# The QP: its log, its cap
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["two-pillars", "three-pillars"])
def test_every_qp_of_a_flight_is_logged_and_stays_below_its_cap(name):
    sc = scenarios.get(name)
    rti = RTIController(PARAMS, HARD, sc.obstacles)
    result = closed_loop(rti, sc, t_end=2.0, estimator=None)
    # One QP per step: first_iterations for the cold solve, one for each later sample.
    assert len(rti.qp_log) == sum(result.iterations) == len(result.iterations) + 2
    assert [q.solve for q in rti.qp_log] == [0, 0, 0, *range(1, len(result.iterations))]
    iterations = np.array([q.iterations for q in rti.qp_log])
    assert not any(q.capped for q in rti.qp_log)
    assert iterations.min() >= 1 and iterations.max() < rti.qp_cap == 50
    assert all(q.status == "0" for q in rti.qp_log)  # hpipm's success


def test_a_qp_at_its_cap_is_flagged_and_warned_about(caplog):
    capped = {"hpipm": {"iter_max": 2}}
    rti = RTIController(PARAMS, HARD, [Cylinder(0.5, 0.25, 0.2)], qp_options=capped)
    assert rti.qp_cap == 2
    with caplog.at_level(logging.WARNING, logger="quadlab.rti"):
        rti.solve(START, TARGET)
    assert [q.iterations for q in rti.qp_log] == [2, 2, 2]
    assert all(q.capped for q in rti.qp_log)
    assert sum("cap of 2 iterations" in r.getMessage() for r in caplog.records) == 3


# ---------------------------------------------------------------------------------------------
# The Gauss-Newton Hessian
# ---------------------------------------------------------------------------------------------


def second_differences(f: ca.Function, w: np.ndarray, p: np.ndarray, h: float) -> np.ndarray:
    """The Hessian of f(w, p) by central second differences, all points in one mapped call."""
    n = w.size
    eye = np.eye(n) * h
    points, index = [], []
    for i in range(n):
        for j in range(i, n):
            for si, sj in ((1, 1), (1, -1), (-1, 1), (-1, -1)):
                points.append(w + si * eye[i] + sj * eye[j])
            index.append((i, j))
    values = np.asarray(f.map(len(points))(np.array(points).T, p)).ravel().reshape(-1, 4)
    H = np.zeros((n, n))
    for (i, j), (pp, pm, mp, mm) in zip(index, values, strict=True):
        H[i, j] = H[j, i] = (pp - pm - mp + mm) / (4 * h * h)
    return H


@pytest.mark.parametrize(
    ("layout", "soft", "soft_states"),
    [("stagewise", False, False), ("seed", True, True), ("seed", False, True)],
)
def test_gauss_newton_hessian_is_the_objectives_hessian(layout, soft, soft_states):
    N = 3
    config = MPCConfig(N=N, soft=soft, soft_states=soft_states)
    nlp = build_nlp(PARAMS, config, [Cylinder(1.0, 1.0, 0.3)], layout=layout)
    hess = gauss_newton_hessian(nlp)
    rng = np.random.default_rng(7)
    U = hover_thrust(PARAMS) + rng.standard_normal((N, N_INPUTS))
    X = rng.standard_normal((N + 1, N_STATES))
    w = nlp.layout.pack(U, X, rng.uniform(0, 1, nlp.layout.slack_obs.shape),
                        rng.uniform(0, 1, nlp.layout.slack_state.shape))
    p = nlp.playout.pack(
        s0=X[0], s_ref=rng.standard_normal(N_STATES), q=rng.uniform(0.5, 20.0, N_STATES),
        r=rng.uniform(0.5, 20.0, N_INPUTS), qf=rng.uniform(0.5, 20.0, N_STATES),
        a_ref=hover_thrust(PARAMS), rho=100.0,
    )
    f = ca.Function("f", [nlp.problem["x"], nlp.problem["p"]], [nlp.problem["f"]])
    expected = second_differences(f, w, p, h=1e-2)
    lam_g = rng.standard_normal(nlp.n_g)
    H = np.asarray(ca.DM(hess(w, p, 1.0, lam_g)).full())
    np.testing.assert_allclose(H, np.triu(expected), atol=1e-6 * np.abs(expected).max())
    # No constraint curvature: the multipliers do not enter, the objective's weight scales it.
    np.testing.assert_array_equal(np.asarray(ca.DM(hess(w, p, 1.0, 0 * lam_g)).full()), H)
    np.testing.assert_allclose(np.asarray(ca.DM(hess(w, p, 2.5, lam_g)).full()), 2.5 * H)
    # A sum of squares: the Hessian is positive semidefinite, so the RTI's QP is convex.
    full = H + H.T - np.diag(np.diag(H))
    assert np.linalg.eigvalsh(full).min() > -1e-9 * np.abs(full).max()


# ---------------------------------------------------------------------------------------------
# Fallback and warm start: the same contract as NMPC
# ---------------------------------------------------------------------------------------------


def test_rti_fallback_and_warm_start_obey_the_controller_contract(rti):
    sol = rti.solve(START, TARGET)
    assert sol.success and sol.law == "nmpc"
    warm = rti.next_warm_start(sol)
    U, X = rti.nlp.layout.unpack(warm.W)
    np.testing.assert_allclose(U, shift_rows(sol.U), atol=1e-12)
    np.testing.assert_allclose(X, shift_rows(sol.X), atol=1e-12)

    shifted = rti.fallback(sol, sol.X[1])
    assert shifted.law == "shifted"
    np.testing.assert_array_equal(shifted.U, shift_rows(sol.U))
    np.testing.assert_array_equal(shifted.X, shift_rows(sol.X))
    again = rti.next_warm_start(shifted)
    np.testing.assert_array_equal(again.W, shifted.W)
    np.testing.assert_array_equal(again.lam_g, shifted.lam_g)

    # No plan: the LQR at hover; at rest at its hold point it commands hover thrust.
    lqr = rti.fallback(None, TARGET)
    assert lqr.law == "lqr"
    np.testing.assert_allclose(lqr.U, np.full((rti.N, N_INPUTS), hover_thrust(PARAMS)), atol=1e-9)
    np.testing.assert_allclose(lqr.X, np.tile(TARGET, (rti.N + 1, 1)), atol=1e-9)
    np.testing.assert_array_equal(rti.next_warm_start(lqr).W, lqr.W)
    assert rti.next_warm_start(None) is None


def test_rti_control_reference_is_the_nlps(rti):
    np.testing.assert_array_equal(rti.control_reference(), np.full(N_INPUTS, hover_thrust(PARAMS)))
    blocks = rti.nlp.playout.unpack(rti.nmpc.parameters(START, TARGET))
    np.testing.assert_array_equal(blocks["a_ref"], np.tile(rti.control_reference(), (rti.N, 1)))


# ---------------------------------------------------------------------------------------------
# Bad input
# ---------------------------------------------------------------------------------------------


def test_every_qp_solver_has_options():
    assert tuple(QP_SOLVERS) == choices(QPSolver)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"qpsol": "nope"}, r"qpsol must be one of 'hpipm', 'osqp', 'qrqp', got 'nope'"),
        ({"first_iterations": 0}, r"first_iterations must be >= 1, got 0"),
        ({"first_iterations": 2.5}, r"first_iterations must be an integer, got 2\.5"),
        ({"first_iterations": True}, r"first_iterations must be an integer, got True"),
        ({"iterations": 0}, r"iterations must be >= 1, got 0"),
        ({"tolerance": -1e-4}, r"tolerance must be > 0, got -0\.0001"),
        ({"tolerance": float("nan")}, r"tolerance must be .*got nan"),
        ({"rescue": 1}, r"rescue must be a bool, got 1"),
    ],
)
def test_rti_rejects_bad_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        RTIController(**kwargs)


# ---------------------------------------------------------------------------------------------
# The converged SQP: the same step, repeated until it is below a tolerance
# ---------------------------------------------------------------------------------------------


def test_a_converged_sqp_finds_the_nlps_kkt_point():
    obstacles = [Cylinder(0.5, 0.25, 0.2)]
    # IPOPT on the same (stage-wise) NLP, so that the multipliers line up row by row.
    exact = NMPC(PARAMS, HARD, obstacles, solver_options={"ipopt.tol": 1e-10}, layout="stagewise")
    reference = exact.solve(START, TARGET)
    sqp = RTIController(PARAMS, HARD, obstacles, first_iterations=80, tolerance=1e-8)
    sol = sqp.solve(START, TARGET)
    assert reference.success and sol.success, (reference.status, sol.status)
    assert sol.status == "SQP_Converged" and sqp.solve_log[-1].converged
    assert sqp.solve_log[-1].last_step <= 1e-8
    assert sol.cost == pytest.approx(reference.cost, rel=1e-7)
    np.testing.assert_allclose(sol.U, reference.U, atol=1e-5)
    # At a zero step the QP's multipliers satisfy the NLP's optimality conditions: they are
    # IPOPT's (up to its interior-point tolerance) for the bounds, s0 and the obstacles.
    # CasADi's hpipm interface hands back no multipliers of the dynamics rows (hpipm's pi).
    gl = sqp.nlp.glayout
    scale = np.abs(reference.lam_g).max()
    rows = np.concatenate([gl.init.ravel(), gl.obstacles.ravel()])
    np.testing.assert_allclose(sol.lam_g[rows], reference.lam_g[rows], atol=1e-6 * scale)
    np.testing.assert_allclose(sol.lam_x, reference.lam_x, atol=1e-6 * scale)
    np.testing.assert_array_equal(sol.lam_g[gl.dynamics.ravel()], 0.0)


def test_the_sqp_stops_at_the_first_step_within_its_tolerance(monkeypatch):
    sqp = RTIController(PARAMS, HARD, first_iterations=50, iterations=50, tolerance=1e-3)
    spy = CountingStep(sqp._step)
    monkeypatch.setattr(sqp, "_step", spy)
    sol = sqp.solve(START, TARGET)
    assert sol.status == "SQP_Converged" and sol.iterations == len(spy.sizes) > 1
    assert all(size > 1e-3 for size in spy.sizes[:-1]) and spy.sizes[-1] <= 1e-3
    assert sqp.solve_log == [rti_module.SolveRecord(sol.iterations, spy.sizes[-1], True, 0)]
    # A warm start from the converged plan: its first step is already small, hence few steps.
    warm = sqp.solve(sol.X[1], TARGET, sqp.next_warm_start(sol))
    assert warm.status == "SQP_Converged" and warm.iterations < sol.iterations


def test_an_sqp_out_of_steps_flies_its_plan_and_says_so():
    sqp = RTIController(PARAMS, HARD, first_iterations=3, tolerance=1e-12)
    sol = sqp.solve(START, TARGET)
    assert sol.success and sol.status == "SQP_Step_Cap" and sol.iterations == 3
    record = sqp.solve_log[-1]
    assert not record.converged and record.steps == 3 and record.last_step > 1e-12
    # Without a tolerance the steps are the plan, and the status says it is the RTI's.
    rti = RTIController(PARAMS, HARD, first_iterations=3)
    plain = rti.solve(START, TARGET)
    assert plain.status == "RTI_Step" and not rti.solve_log[-1].converged
    np.testing.assert_allclose(plain.W, sol.W, atol=1e-12)


class NaNStep:
    """The fused step with a NaN in its step (and the real QP statistics)."""

    def __init__(self, fused) -> None:
        self.fused = fused

    def __call__(self, W, p):
        W_new, lam_x, lam_g, size, _ = self.fused(W, p)
        W_new = np.asarray(W_new).ravel()
        W_new[5] = np.nan
        return W_new, lam_x, lam_g, size, ca.DM(np.nan)

    def stats(self):
        return self.fused.stats()


def test_a_step_that_is_not_finite_fails():
    sqp = RTIController(PARAMS, HARD, first_iterations=4, tolerance=1e-6)
    sqp._fused = NaNStep(sqp._fused)
    sol = sqp.solve(START, TARGET)
    assert not sol.success and sol.iterations == 1
    assert np.all(np.isfinite(sol.W))  # the point the failed step started from


def test_the_fused_step_reports_its_size_and_a_nan_in_it():
    rti = RTIController(PARAMS, HARD)
    w = rti.nmpc.initial_guess(START)
    p = rti.nmpc.parameters(START, TARGET)
    W_new, _, _, size, total = rti._fused(w, p)
    dw = np.asarray(W_new).ravel() - w
    assert float(size) == pytest.approx(np.max(np.abs(dw)), rel=1e-12)
    assert float(total) == pytest.approx(np.sum(dw), rel=1e-9, abs=1e-9)


def test_a_failed_step_is_rescued_by_the_nmpc_and_the_next_step_starts_from_its_plan():
    from quadlab.dynamics import VX

    start = hover_state(0.0, 0.0, 1.0)
    start[VX] = 2.5  # 0.5 m/s over its bound: no s_1 of the hard QP is back inside
    plain = RTIController(PARAMS, HARD, first_iterations=5, tolerance=1e-4)
    assert not plain.solve(start, TARGET).success
    assert plain.rescue is None and not plain.solve_log[-1].rescued
    sqp = RTIController(PARAMS, HARD, first_iterations=5, iterations=20, tolerance=1e-4,
                        rescue=True)
    sol = sqp.solve(start, TARGET)
    record = sqp.solve_log[-1]
    # The course's NMPC solved it (its soft-state twin: s0 lies past a bound).
    reference = NMPC(PARAMS, HARD).solve(start, TARGET)
    assert sol.success and record.rescued and not record.converged
    np.testing.assert_allclose(sol.U, reference.U, atol=1e-8)
    assert sol.layout.name == "seed" and sol.layout.slack_state.size > 0  # the twin's
    assert sol.iterations == record.steps + reference.iterations
    assert sol.solve_time > reference.solve_time * 0.5
    # The next sample's SQP starts from that plan, shifted into its own layout.
    warm = sqp.next_warm_start(sol)
    assert warm.W.size == sqp.nlp.n_w
    U, X = sqp.nlp.layout.unpack(warm.W)
    np.testing.assert_allclose(U, shift_rows(sol.U), atol=1e-12)
    np.testing.assert_allclose(X, shift_rows(sol.X), atol=1e-12)
    nxt = sqp.solve(sol.X[1], TARGET, warm)
    assert nxt.success and not sqp.solve_log[-1].rescued
