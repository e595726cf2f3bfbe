"""Tests of quadlab.rti: the real-time iteration, its Gauss-Newton Hessian, its lean step and
its warm start.

The Hessian is checked against second differences of the NLP's objective; the iterated RTI
and the converged SQP against a tightly converged IPOPT solve; the lean step's outputs against
the linearisation it solves (its step, its cost, the constraints it keeps); the buffered call
against a plain one; the steps counted through the QP log and the solve log.
"""

from __future__ import annotations

import logging

import casadi as ca
import numpy as np
import pytest

from quadlab import scenarios
from quadlab._validate import choices
from quadlab.dynamics import VX, hover_state, hover_thrust
from quadlab.nmpc import NMPC, WarmStart
from quadlab.obstacles import Cylinder
from quadlab.ocp import StageReference, build_nlp, shift_rows
from quadlab.params import MPCConfig, QuadParams
from quadlab.rti import (
    LEAN_PRIMAL_TOL,
    QP_SOLVERS,
    BufferedCall,
    QPSolver,
    RTIController,
    gauss_newton_hessian,
    lean_step,
    rti_functions,
    shift_index,
)
from quadlab.simulate import closed_loop
from quadlab.sizes import N_INPUTS, N_STATES

PARAMS = QuadParams()
# Hard state bounds: hpipm's stage-wise QP has no slacks.
HARD = MPCConfig(soft_states=False)
START, TARGET = hover_state(0.0, 0.0, 1.0), hover_state(1.0, 0.5, 1.5)
PILLAR = Cylinder(0.5, 0.25, 0.2)
PAST = START.copy()
PAST[VX] = HARD.state_upper[VX] + 0.5
"""0.5 m/s over the speed bound: no s_1 of the hard QP is back inside."""


@pytest.fixture(scope="module")
def rti() -> RTIController:
    return RTIController(PARAMS, HARD)


# ---------------------------------------------------------------------------------------------
# Steps
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("first_iterations", [1, 4])
def test_iterations_count_the_steps_taken(first_iterations):
    rti = RTIController(PARAMS, HARD, first_iterations=first_iterations)
    cold = rti.solve(START, TARGET)
    assert cold.success, cold.status
    # One QP per step, logged against the solve it belongs to.
    assert cold.iterations == len(rti.qp_log) == first_iterations
    assert [q.solve for q in rti.qp_log] == [0] * first_iterations
    assert rti.solve_log[-1].steps == first_iterations
    warm = rti.solve(cold.X[1], TARGET, warm_start=rti.next_warm_start(cold))
    assert warm.iterations == rti.solve_log[-1].steps == 1
    assert len(rti.qp_log) == first_iterations + 1 and rti.qp_log[-1].solve == 1
    # Chained single steps are the steps of one solve.
    one = RTIController(PARAMS, HARD, first_iterations=1)
    chained = one.solve(START, TARGET)
    for _ in range(first_iterations - 1):
        chained = one.solve(START, TARGET, warm_start=WarmStart(chained.W, chained.lam_x,
                                                                chained.lam_g))
    np.testing.assert_allclose(chained.W, cold.W, atol=1e-9)


def test_a_failed_step_ends_the_iteration_and_is_counted():
    rti = RTIController(PARAMS, HARD, first_iterations=5)
    sol = rti.solve(PAST, TARGET)
    assert not sol.success and sol.iterations == len(rti.qp_log) == 1
    assert sol.status.startswith("QP_Failed")
    # The plan is the point the failed step started from: the cold guess at s0.
    np.testing.assert_array_equal(sol.W, rti.problem.initial_guess(PAST))
    assert rti.solve_log[-1].steps == 1 and not rti.solve_log[-1].converged


def test_rti_converges_to_the_nlp_solution_when_iterated():
    exact = NMPC(PARAMS, HARD, solver_options={"ipopt.tol": 1e-10})
    reference = exact.solve(START, TARGET)
    sol = RTIController(PARAMS, HARD, first_iterations=15).solve(START, TARGET)
    assert reference.success and sol.success, (reference.status, sol.status)
    assert sol.cost == pytest.approx(reference.cost, rel=1e-6)
    np.testing.assert_allclose(sol.U, reference.U, atol=1e-4)


def test_the_default_rti_keeps_the_state_bounds_hard():
    # hpipm's stage-wise QP has no slacks: the RTI's config is the hard one (MPCConfig()'s
    # default), and a soft one is refused by name.
    rti = RTIController()
    assert rti.config == HARD
    lay, nlp = rti.nlp.layout, rti.nlp
    assert lay.name == "stagewise" and lay.slacks.size == 0
    np.testing.assert_array_equal(nlp.lbw[lay.s[1:]], np.tile(HARD.state_lower, (rti.N, 1)))
    np.testing.assert_array_equal(nlp.ubw[lay.s[1:]], np.tile(HARD.state_upper, (rti.N, 1)))
    assert nlp.glayout.state_lower.size == 0
    for soft in ({"soft_states": True}, {"soft_obstacles": True}):
        with pytest.raises(ValueError, match=r"soft_obstacles=False, soft_states=False"):
            RTIController(PARAMS, MPCConfig(**soft), [PILLAR])


# ---------------------------------------------------------------------------------------------
# The lean step and its buffered call
# ---------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def lean():
    """The lean step of a small NLP with a pillar, its linearisation and a start point."""
    nlp = build_nlp(PARAMS, HARD.with_(N=6), [PILLAR], layout="stagewise")
    lin, cost = rti_functions(nlp)
    qp = ca.conic("qp", "hpipm", {"h": lin.sparsity_out("hess"), "a": lin.sparsity_out("jac_g")},
                  QP_SOLVERS["hpipm"])
    problem = NMPC(PARAMS, HARD.with_(N=6), [PILLAR], solver=None, layout="stagewise")
    w, p = problem.initial_guess(START), problem.parameters(START, TARGET)
    return nlp, lin, cost, qp, w, p


def outputs(f: ca.Function, *args) -> list[np.ndarray]:
    return [np.asarray(v, dtype=float).ravel() for v in f(*args)]


def test_the_lean_step_is_the_qp_step_of_the_linearisation(lean):
    nlp, lin, cost, qp, w, p = lean
    w_next, _, _, size, total, J, primal = outputs(lean_step(nlp, lin, qp, cost), w, p)
    dw = w_next - w
    assert size[0] == pytest.approx(np.max(np.abs(dw)), rel=1e-12)
    assert total[0] == pytest.approx(np.sum(dw), rel=1e-9, abs=1e-9)
    assert J[0] == pytest.approx(float(cost(w_next, p)), rel=1e-12)
    assert J[0] == pytest.approx(float(nlp.cost(w_next, p)), rel=1e-12)
    # The step keeps the linearised constraints and the bounds: the QP was solved.
    H, grad, g, jac = (np.asarray(ca.DM(v).full()) for v in lin(w, p))
    rows = g.ravel() + jac @ dw
    broken = max(np.max(np.maximum(nlp.lbg - rows, 0)), np.max(np.maximum(rows - nlp.ubg, 0)),
                 np.max(np.maximum(nlp.lbw - w_next, 0)), np.max(np.maximum(w_next - nlp.ubw, 0)))
    assert primal[0] == pytest.approx(broken, abs=1e-12) and primal[0] <= LEAN_PRIMAL_TOL
    # It lowers the QP's model of the cost from dw = 0 (a minimiser of a convex QP).
    assert grad.ravel() @ dw + 0.5 * dw @ H @ dw < 0


def test_the_shifted_lean_step_shifts_its_input_first(lean):
    nlp, lin, cost, qp, w, p = lean
    shift = shift_index(nlp.layout)
    rng = np.random.default_rng(4)
    W = w + 0.05 * rng.standard_normal(w.size)
    np.testing.assert_array_equal(W[shift], nlp.layout.shift(W))
    shifted = outputs(lean_step(nlp, lin, qp, cost, shift), W, p)
    plain = outputs(lean_step(nlp, lin, qp, cost), nlp.layout.shift(W), p)
    for a, b in zip(shifted, plain, strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12)


def test_a_buffered_call_is_the_plain_call_call_after_call(lean):
    nlp, lin, cost, qp, w, p = lean
    f = lean_step(nlp, lin, qp, cost)
    call = BufferedCall(f)
    rng = np.random.default_rng(5)
    for _ in range(4):  # a buffered call of the bare QP goes wrong from its second call on
        point = w + 0.05 * rng.standard_normal(w.size)
        call.inputs[0][:], call.inputs[1][:] = point, p
        call()
        for got, want in zip(call.outputs, outputs(f, point, p), strict=True):
            np.testing.assert_array_equal(got, want)


def test_the_qp_statistics_change_the_log_not_the_plan():
    lean, plain = (RTIController(PARAMS, HARD, [PILLAR], qp_stats=q) for q in (False, True))
    a, b = lean.solve(START, TARGET), plain.solve(START, TARGET)
    np.testing.assert_array_equal(a.W, b.W)
    np.testing.assert_array_equal(a.lam_g, b.lam_g)
    # The lean call keeps no solver statistics; the plain one logs the QP's iterations and
    # the time of the linearisation.
    assert all(q.iterations == -1 and q.status == "QP_Solved" for q in lean.qp_log)
    assert all(q.iterations > 0 for q in plain.qp_log)
    assert np.isnan(a.function_time) and 0 < b.function_time < b.solve_time
    assert plain.last_qp_iterations == plain.qp_log[-1].iterations


# ---------------------------------------------------------------------------------------------
# The QP: its log, its cap
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["two-pillars", "three-pillars"])
def test_every_qp_of_a_flight_is_logged_and_stays_below_its_cap(name):
    sc = scenarios.get(name)
    rti = RTIController(PARAMS, HARD, sc.obstacles, qp_stats=True)
    result = closed_loop(rti, sc, t_end=2.0)
    # One QP per step: first_iterations for the cold solve, one for each later sample.
    assert len(rti.qp_log) == sum(result.iterations) == len(result.iterations) + 2
    assert [q.solve for q in rti.qp_log] == [0, 0, 0, *range(1, len(result.iterations))]
    iterations = np.array([q.iterations for q in rti.qp_log])
    assert not any(q.capped for q in rti.qp_log)
    assert iterations.min() >= 1 and iterations.max() < rti.qp_cap
    assert all(q.status == "0" for q in rti.qp_log)  # hpipm's success


def test_a_qp_at_its_cap_is_flagged_and_warned_about(caplog):
    capped = {"hpipm": {"iter_max": 2}}
    rti = RTIController(PARAMS, HARD, [PILLAR], qp_options=capped, qp_stats=True)
    assert rti.qp_cap == 2
    with caplog.at_level(logging.WARNING, logger="quadlab.rti"):
        sol = rti.solve(START, TARGET)
    assert sol.success  # a capped QP's step still flies, as every RTI step does
    assert [q.iterations for q in rti.qp_log] == [2, 2, 2]
    assert all(q.capped for q in rti.qp_log)
    assert sum("cap of 2 iterations" in r.getMessage() for r in caplog.records) == 3


def test_the_lean_call_knows_an_unfinished_qp_by_the_constraints_it_breaks():
    # Without statistics a QP stopped after two iterations is known by its step, which breaks
    # the linearised constraints: the step is not taken.
    rti = RTIController(PARAMS, HARD, [PILLAR], qp_options={"hpipm": {"iter_max": 2}})
    sol = rti.solve(START, TARGET)
    assert not sol.success and sol.iterations == 1
    assert sol.status.startswith("QP_Failed (constraints broken by")
    np.testing.assert_array_equal(sol.W, rti.problem.initial_guess(START))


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
    ("layout", "soft_obstacles", "soft_states"),
    [("stagewise", False, False), ("seed", True, True), ("seed", False, True),
     ("seed", True, False)],
)
def test_gauss_newton_hessian_is_the_objectives_hessian(layout, soft_obstacles, soft_states):
    N = 3
    config = MPCConfig(N=N, soft_obstacles=soft_obstacles, soft_states=soft_states)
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
# Warm start and references: the controller interface of NMPC
# ---------------------------------------------------------------------------------------------


def test_step_keeps_the_shifted_plan_and_reset_forgets_it(rti):
    rti.reset()
    assert rti.warm_start is None
    sol = rti.step(START, TARGET)
    assert sol.success and sol.law == "nmpc" and sol.iterations == rti.first_iterations
    warm = rti.warm_start
    U, X = rti.nlp.layout.unpack(warm.W)
    np.testing.assert_allclose(U, shift_rows(sol.U), atol=1e-12)
    np.testing.assert_allclose(X, shift_rows(sol.X), atol=1e-12)
    np.testing.assert_array_equal(warm.lam_g, rti.nlp.glayout.shift(sol.lam_g))
    # The next step linearises at that point (shifted inside its call): one step, the same
    # plan as a solve from the shifted plan.
    again = rti.solve(sol.X[1], TARGET, warm_start=warm)
    nxt = rti.step(sol.X[1], TARGET)
    assert nxt.iterations == again.iterations == rti.iterations == 1
    np.testing.assert_allclose(nxt.W, again.W, rtol=0, atol=1e-12)
    rti.reset()
    assert rti.warm_start is None
    assert rti.step(START, TARGET).iterations == rti.first_iterations
    rti.reset()


def test_a_solve_between_two_steps_leaves_the_second_alone():
    # solve is stateless: it does not touch the warm start that step keeps.
    a, b = RTIController(PARAMS, HARD), RTIController(PARAMS, HARD)
    first = a.step(START, TARGET)
    b.step(START, TARGET)
    b.solve(hover_state(2.0, 2.0, 2.0), TARGET, d=np.ones(3))
    after_a, after_b = a.step(first.X[1], TARGET), b.step(first.X[1], TARGET)
    assert after_b.iterations == after_a.iterations == 1
    np.testing.assert_array_equal(after_b.W, after_a.W)


def test_a_supervisor_setting_the_warm_start_is_obeyed(rti):
    rti.reset()
    sol = rti.step(START, TARGET)
    rti.warm_start = None  # as after a fallback without a plan: the next step starts cold
    assert rti.step(sol.X[1], TARGET).iterations == rti.first_iterations
    guess = WarmStart(rti.problem.initial_guess(TARGET))
    rti.warm_start = guess
    assert rti.warm_start is guess
    stepped = rti.step(TARGET, TARGET)
    np.testing.assert_array_equal(stepped.W, rti.solve(TARGET, TARGET, warm_start=guess).W)
    rti.reset()


def test_at_rest_on_the_target_the_plan_is_hover(rti):
    # The hover equilibrium is the NLP's minimum: zero error, thrust at its reference, m g / 4.
    sol = rti.solve(TARGET, TARGET)
    assert sol.success and sol.cost == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(sol.U, hover_thrust(PARAMS), atol=1e-9)
    np.testing.assert_allclose(sol.X, np.tile(TARGET, (rti.N + 1, 1)), atol=1e-9)


def test_a_stage_reference_reaches_the_qp(rti):
    # Stage-wise thrust references and per-solve weights go in the parameters, as for NMPC: the
    # RTI's P is its problem's, so a solve with another a_ref plans other thrusts.
    ref = StageReference(TARGET, a=np.full(4, 1.1 * hover_thrust(PARAMS)))
    np.testing.assert_array_equal(rti.problem.parameters(START, ref),
                                  NMPC(PARAMS, HARD, solver=None).parameters(START, ref))
    plain, pulled = rti.solve(START, TARGET), rti.solve(START, ref)
    assert plain.success and pulled.success
    assert pulled.U.mean() > plain.U.mean()


def test_a_warm_start_of_the_wrong_size_is_refused(rti):
    with pytest.raises(ValueError, match=r"warm_start\.W"):
        rti.solve(START, TARGET, warm_start=WarmStart(np.zeros(3)))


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
        ({"compiled": 1}, r"compiled must be a bool, got 1"),
        ({"qp_stats": "yes"}, r"qp_stats must be a bool, got 'yes'"),
    ],
)
def test_rti_rejects_bad_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        RTIController(**kwargs)


# ---------------------------------------------------------------------------------------------
# The converged SQP: the same step, repeated until it is below a tolerance
# ---------------------------------------------------------------------------------------------


def test_a_converged_sqp_finds_the_nlps_kkt_point():
    obstacles = [PILLAR]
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


def test_the_sqp_stops_at_the_first_step_within_its_tolerance():
    sqp = RTIController(PARAMS, HARD, first_iterations=50, iterations=50, tolerance=1e-3)
    sol = sqp.solve(START, TARGET)
    record = sqp.solve_log[-1]
    assert sol.status == "SQP_Converged" and record.converged and sol.iterations > 1
    assert record.steps == sol.iterations and record.last_step <= 1e-3
    # One step fewer and the last step is still above the tolerance.
    short = RTIController(PARAMS, HARD, first_iterations=sol.iterations - 1, tolerance=1e-3)
    assert short.solve(START, TARGET).status == "SQP_Step_Cap"
    assert short.solve_log[-1].last_step > 1e-3
    # A warm start from the converged plan: its first step is already small, hence few steps.
    warm = sqp.solve(sol.X[1], TARGET, warm_start=sqp.next_warm_start(sol))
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


def test_a_buffered_bare_qp_solver_is_the_trap_the_lean_step_avoids():
    # Why the QP is called inside a Function: a Function.buffer() of the bare conic returns a
    # wrong step for a second, different QP, where the lean step (the conic wrapped in a
    # Function, tested above call after call) stays exact. If an upgrade of CasADi fixes the
    # bare conic, this test says so.
    sc = scenarios.get("three-pillars")
    rti = RTIController(obstacles=sc.obstacles)
    nlp, qp = rti.nlp, rti._qp
    P = rti.problem.parameters(sc.start, sc.target)
    first = rti.problem.initial_guess(sc.start)
    points = [first, first + 1e-2 * np.random.default_rng(1).standard_normal(first.size)]
    buf, trigger = qp.buffer()
    arrays = [np.zeros(qp.nnz_in(i)) for i in range(qp.n_in())]
    outputs = [np.zeros(qp.nnz_out(i)) for i in range(qp.n_out())]
    for i, array in enumerate(arrays):
        buf.set_arg(i, memoryview(array))
    for i, array in enumerate(outputs):
        buf.set_res(i, memoryview(array))
    errors = []
    for W in points:
        H, g, gg, A = rti._lin(W, P)
        gg = np.asarray(gg).ravel()
        values = {"h": ca.DM(H), "g": g, "a": ca.DM(A), "lbx": nlp.lbw - W, "ubx": nlp.ubw - W,
                  "lba": nlp.lbg - gg, "uba": nlp.ubg - gg}
        for i, name in enumerate(qp.name_in()):
            if name in ("h", "a"):
                arrays[i][:] = np.asarray(ca.project(values[name], qp.sparsity_in(i)).nonzeros())
            elif name in values:
                arrays[i][:] = np.asarray(values[name], dtype=float).ravel()
        trigger()
        plain = np.asarray(qp(**values)["x"]).ravel()
        errors.append(float(np.max(np.abs(outputs[qp.name_out().index("x")] - plain))))
    assert errors[0] <= 1e-12
    assert errors[1] > 1e-6, "the buffered bare QP solver is exact now: the trap is gone"


def test_step_writes_each_new_s0_in_place_and_never_plans_from_a_stale_one():
    # The mutation test of the fast path, which writes only s0 into P: every plan starts at
    # the s0 it was given, and P is what a full pack of that s0 gives.
    sc = scenarios.get("three-pillars")
    rti = RTIController(obstacles=sc.obstacles)
    target = StageReference(sc.target)
    s0 = hover_state(0.0, 0.0, 1.0)
    rti.step(s0, target)
    for dz in (0.05, 0.10, 0.15):
        s = s0.copy()
        s[2] += dz
        plan = rti.step(s, target)
        np.testing.assert_allclose(plan.X[0], s, atol=1e-9)
        np.testing.assert_array_equal(rti._P, rti.problem.parameters(s, target))
