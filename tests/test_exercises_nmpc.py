"""Tests of quadlab.exercises.nmpc: right answers pass; wrong ones get a hint, not the answer.

The shared rules are held here too: one tolerance (RTOL, 0.5 %) for numbers, exact counts;
hints that name the slip and never single out the answer; build-it checks (the defect, the
objective J, one Riccati step) that run the learner's function without the package's own piece,
against independent computations.
"""

from __future__ import annotations

import numpy as np
import pytest

import quadlab.ocp
from quadlab import exercises
from quadlab.dynamics import STATE_NAMES, hover_state, hover_thrust, make_dynamics
from quadlab.exercises import (
    FLIGHT_START,
    FLIGHT_TARGET,
    Feedback,
    check_active_constraint,
    check_hover_control_cost,
    check_objective,
    check_problem_size,
    check_riccati_step,
)
from quadlab.integrators import make_rk4
from quadlab.lqr import dlqr, riccati_step
from quadlab.nmpc import NMPC
from quadlab.ocp import build_nlp, stage_cost
from quadlab.params import MPCConfig, QuadParams, Weights

CONFIG = MPCConfig()
N = CONFIG.N
N_W, N_G = 4 * N + 12 * (N + 1), 12 + 12 * N
HOVER_COST = N * sum(CONFIG.r_diag) * hover_thrust() ** 2


def renderings(value) -> set[str]:
    """The ways a number might appear in a message."""
    if isinstance(value, str):
        return {value}
    value = float(value)
    out = {repr(value), str(value), f"{value:g}"} | {f"{value:.{k}f}" for k in range(1, 4)}
    if value == round(value):
        out.add(str(round(value)))
    return {s for s in out if s.strip("0.-") not in ("", "1")}


def assert_hides(feedback: Feedback, *values) -> None:
    text = feedback.message + feedback._repr_html_()
    for value in values:
        for s in renderings(value):
            assert s not in text, f"{s!r} leaks in {feedback.message!r}"


@pytest.fixture(scope="module")
def flight():
    """Notebook 02's flight, planned with the default controller."""
    controller = NMPC(QuadParams(), CONFIG)
    return controller.solve(hover_state(*FLIGHT_START), hover_state(*FLIGHT_TARGET)), controller


def test_checks_are_re_exported():
    for name in ("check_problem_size", "check_active_constraint", "check_hover_control_cost",
                 "check_defects", "check_objective", "check_riccati_step"):
        assert name in exercises.__all__ and callable(getattr(exercises, name))


# ---------------------------------------------------------------------------------------------
# Problem size
# ---------------------------------------------------------------------------------------------


def test_problem_size_agrees_with_the_nlp():
    # Notebook 02's NLP: the seed's hard state bounds, so W holds no slacks.
    nlp = build_nlp(QuadParams(), CONFIG.with_(soft_states=False))
    assert check_problem_size(nlp.n_w, nlp.n_g).ok
    short = build_nlp(QuadParams(), MPCConfig(N=5, soft_states=False))
    assert check_problem_size(short.n_w, short.n_g, N=5).ok


@pytest.mark.parametrize("answer", [(N_W, N_G), (np.int64(N_W), float(N_G))])
def test_problem_size_right_answers_pass(answer):
    fb = check_problem_size(*answer)
    assert fb.ok and fb.message == "Right."


@pytest.mark.parametrize(
    ("n_w", "n_g", "keyword"),
    [
        (4 * N, N_G, "single shooting"),
        (4 * N + 12 * N, N_G, "nodes"),
        (12 * (N + 1), N_G, "thrusts"),
        (N_W + 7, N_G, "block"),
        (N_W, 12 * N, "s_0"),
        (N_W, N_G + 8 * N, "lbw"),
        (N_W, N_G + 2 * 12 * N, "lbw"),
        (N_W, N_G + 2 * 12 * N + 8 * N, "lbw"),
        (N_W, N_G + 12, "off by one"),
        (N_W, N_G - 24, "defect"),
        (N_G, N_W, "n_w"),
    ],
)
def test_problem_size_wrong_answers_get_hints(n_w, n_g, keyword):
    fb = check_problem_size(n_w, n_g)
    assert not fb.ok and fb.message.startswith("Not yet. Hint:")
    assert keyword in fb.message
    assert_hides(fb, N_W, N_G)


@pytest.mark.parametrize("n_g", [N_G + 1, N_G + 3, N_G + 100])
def test_problem_size_names_the_bounds_only_when_they_are_the_slip(n_g):
    # 253 is no count of bound rows: the hint must not send the learner to the bounds.
    fb = check_problem_size(N_W, n_g)
    assert not fb.ok and "n_g" in fb.message
    assert "lbw" not in fb.message and "bound" not in fb.message
    assert "n_w" not in fb.message  # n_w is right: no hint about it


def test_problem_size_placeholder_and_typos():
    assert not check_problem_size(None, None).ok
    assert "None" in check_problem_size(N_W, None).message
    for bad in ("332", True, 3.5, float("nan"), [1, 2]):
        with pytest.raises(ValueError):
            check_problem_size(bad, N_G)
    with pytest.raises(ValueError, match="N"):
        check_problem_size(N_W, N_G, N=0)


# ---------------------------------------------------------------------------------------------
# Active constraint
# ---------------------------------------------------------------------------------------------


def active_states(sol, config: MPCConfig, tol: float = 1e-4) -> set[str]:
    lo, hi = np.array(config.state_lower), np.array(config.state_upper)
    X = sol.X[1:]
    touching = np.any((X <= lo + tol) | (X >= hi - tol), axis=0)
    return {STATE_NAMES[i] for i in np.flatnonzero(touching)}


def test_the_graded_answer_is_what_the_flight_shows(flight):
    sol, controller = flight
    assert sol.success, sol.status
    active = active_states(sol, controller.config)
    assert len(active) == 1
    (name,) = active
    assert check_active_constraint(name).ok
    assert check_active_constraint(STATE_NAMES.index(name)).ok
    assert check_active_constraint(f" {name.upper()} ").ok
    for other in set(STATE_NAMES) - active:
        fb = check_active_constraint(other)
        assert not fb.ok and fb.message.startswith("Not yet. Hint:")
        assert_hides(fb, name)


def test_active_constraint_hints_single_out_no_state(flight):
    sol, controller = flight
    (name,) = active_states(sol, controller.config)
    others = [n for n in STATE_NAMES if n != name]
    templates = {check_active_constraint(n).message.replace(f" {n} ", " * ") for n in others}
    assert len(templates) == 1, templates  # the same hint for every wrong state
    (hint,) = templates
    for giveaway in ("velocity", "direction", "travel", "good guess", "close", " x", "speed"):
        assert giveaway not in hint.lower(), giveaway


@pytest.mark.parametrize(
    ("answer", "keyword"),
    [
        ("vy", "inside its bounds"),
        ("vz", "inside its bounds"),
        ("z", "inside its bounds"),
        ("theta", "inside its bounds"),
        ("x", "inside its bounds"),
        (STATE_NAMES.index("vz"), "inside its bounds"),
        ("a1", "inputs"),
        ("thrust", "inputs"),
        ("altitude", "STATE_NAMES"),
        ("speed", "STATE_NAMES"),
    ],
)
def test_active_constraint_wrong_answers_get_hints(flight, answer, keyword):
    sol, controller = flight
    (name,) = active_states(sol, controller.config)
    assert answer not in (name, STATE_NAMES.index(name))
    fb = check_active_constraint(answer)
    assert not fb.ok and fb.message.startswith("Not yet. Hint:")
    assert keyword in fb.message
    assert_hides(fb, name)


def test_active_constraint_placeholder_and_typos():
    assert "None" in check_active_constraint(None).message
    for bad in (True, 12, -1, 3.0, ["vx"]):
        with pytest.raises(ValueError):
            check_active_constraint(bad)


# ---------------------------------------------------------------------------------------------
# Hover control cost
# ---------------------------------------------------------------------------------------------


def test_hover_control_cost_matches_the_nlp_objective(flight):
    _, controller = flight
    controller.retune(control_cost="absolute")
    s_ref = hover_state(*FLIGHT_TARGET)
    lay = controller.nlp.layout
    W = lay.pack(np.full((N, 4), hover_thrust()), np.tile(s_ref, (N + 1, 1)))
    cost = float(controller.nlp.cost(W, controller.parameters(s_ref, s_ref)))
    controller.retune(control_cost=CONFIG.control_cost)
    assert cost == pytest.approx(HOVER_COST, rel=1e-12)
    assert check_hover_control_cost(cost).ok


@pytest.mark.parametrize(
    "answer",
    [HOVER_COST, round(HOVER_COST, 1), np.float32(HOVER_COST), round(HOVER_COST),
     HOVER_COST * 1.0049, HOVER_COST * 0.9951],
)
def test_hover_control_cost_right_answers_pass(answer):
    # Within RTOL (0.5 %), a float or an int (361 is a whole number of the same cost).
    assert check_hover_control_cost(answer).message == "Right."


def test_hover_control_cost_follows_the_one_tolerance_rule():
    assert not check_hover_control_cost(HOVER_COST * 1.0051).ok
    assert not check_hover_control_cost(HOVER_COST * 0.9949).ok


@pytest.mark.parametrize(
    ("answer", "keyword"),
    [
        (HOVER_COST / N, "one stage"),
        (HOVER_COST * (N + 1) / N, "a_N"),
        (HOVER_COST / 4, "four rotors"),
        (HOVER_COST * 4, "total thrust"),
        (HOVER_COST / hover_thrust(), "quadratic"),
        (0.0, "hover-deviation"),
        (0, "hover-deviation"),
        (HOVER_COST * 1.3, "number of stages"),
    ],
)
def test_hover_control_cost_wrong_answers_get_hints(answer, keyword):
    fb = check_hover_control_cost(answer)
    assert not fb.ok and fb.message.startswith("Not yet. Hint:")
    assert keyword in fb.message
    assert_hides(fb, HOVER_COST, round(HOVER_COST, 1), round(HOVER_COST))
    assert "m g / 4" not in fb.message and "k = 0..N-1" not in fb.message  # no formula


def test_hover_control_cost_follows_the_config():
    config = MPCConfig(N=10, r_diag=(1.0, 1.0, 1.0, 1.0))
    right = 10 * 4 * hover_thrust() ** 2
    assert check_hover_control_cost(right, config=config).ok
    assert not check_hover_control_cost(HOVER_COST, config=config).ok


def test_hover_control_cost_placeholder_and_typos():
    assert "None" in check_hover_control_cost(None).message
    for bad in ("36", False, float("inf"), [1.0]):
        with pytest.raises(ValueError):
            check_hover_control_cost(bad)


# ---------------------------------------------------------------------------------------------
# Build it: the multiple-shooting defect
# ---------------------------------------------------------------------------------------------

F_MODEL = make_dynamics(QuadParams())


def rk4(f, s, a, h):
    """Classical RK4, written out here rather than taken from quadlab.integrators."""
    k1 = np.asarray(f(s, a)).ravel()
    k2 = np.asarray(f(s + h / 2 * k1, a)).ravel()
    k3 = np.asarray(f(s + h / 2 * k2, a)).ravel()
    k4 = np.asarray(f(s + h * k3, a)).ravel()
    return s + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def my_defects(s, a, s_next, dt):
    return s_next - rk4(F_MODEL, s, a, dt)


def casadi_defects(s, a, s_next, dt):
    """The NLP's way: on CasADi symbols only, with the package's RK4 map."""
    import casadi as ca

    if not isinstance(s, ca.SX):
        raise TypeError("symbols only")
    return s_next - make_rk4(F_MODEL, dt)(s, a)


@pytest.mark.parametrize("fn", [my_defects, casadi_defects])
def test_defects_accepts_the_shooting_gap(fn):
    fb = exercises.check_defects(fn)
    assert fb.ok and fb.message == "Right."


SMALL = make_dynamics(QuadParams(), "small_angle")
FIXED = make_rk4(F_MODEL, CONFIG.dt)


@pytest.mark.parametrize(
    ("fn", "keyword"),
    [
        (lambda s, a, s_next, dt: rk4(F_MODEL, s, a, dt) - s_next, "sign is flipped"),
        (lambda s, a, s_next, dt: s_next - (s + dt * np.asarray(F_MODEL(s, a)).ravel()),
         "explicit Euler"),
        (lambda s, a, s_next, dt: s_next - rk4(F_MODEL, s, a, dt / 2), "half the interval"),
        (lambda s, a, s_next, dt: s_next - rk4(F_MODEL, s_next, a, dt), "index"),
        (lambda s, a, s_next, dt: s_next - np.asarray(F_MODEL(s, a)).ravel(), "right-hand side"),
        (lambda s, a, s_next, dt: s_next - rk4(SMALL, s, a, dt), "euler_rates"),
        (lambda s, a, s_next, dt: s_next - np.asarray(FIXED(s, a)).ravel(), "dt = 0.1 s only"),
        (lambda s, a, s_next, dt: s_next - rk4(F_MODEL, s, a, dt) + 0.01, "rows of g"),
    ],
    ids=["flipped", "euler", "half-step", "index", "rhs", "small-angle", "fixed-dt", "other"],
)
def test_defects_rejects_plausible_slips_with_a_hint(fn, keyword):
    fb = exercises.check_defects(fn)
    assert not fb.ok and fb.message.startswith("Not yet. Hint:")
    assert keyword in fb.message


def test_defects_that_build_the_nlp_get_the_calls_quadlab_hint():
    def via_the_nlp(s, a, s_next, dt):
        build_nlp(QuadParams(), CONFIG)
        return my_defects(s, a, s_next, dt)

    fb = exercises.check_defects(via_the_nlp)
    assert not fb.ok and "calls quadlab's own build_nlp" in fb.message
    assert quadlab.ocp.build_nlp is build_nlp


def test_defects_placeholders_and_broken_functions():
    assert "Replace None" in exercises.check_defects(None).message
    assert "Replace None" in exercises.check_defects(lambda s, a, s_next, dt: None).message
    fb = exercises.check_defects(lambda s, a, s_next, dt: my_defects(s, a, s_next, dt)[:6])
    assert not fb.ok and "12 rows" in fb.message
    fb = exercises.check_defects(lambda s, a, s_next, dt: s_next[20])
    assert not fb.ok and "IndexError" in fb.message
    with pytest.raises(ValueError, match="fn"):
        exercises.check_defects("s_next - F(s, a)")


# ---------------------------------------------------------------------------------------------
# Build it: the objective J
# ---------------------------------------------------------------------------------------------


def objective(X, U, s_ref, a_ref, w):
    """J written here from notebook 02's formula, with numpy only."""
    e, q, r, qf = X - s_ref, np.array(w.q_diag), np.array(w.r_diag), np.array(w.qf_diag)
    return float(np.sum(e[:-1] ** 2 * q) + np.sum((U - a_ref) ** 2 * r) + np.sum(e[-1] ** 2 * qf))


def objective_matrices(X, U, s_ref, a_ref, w):
    """The same with full matrices and a loop, returned as a 1-element casadi.DM."""
    import casadi as ca

    Q, R, Qf = np.diag(w.q_diag), np.diag(w.r_diag), np.diag(w.qf_diag)
    J = 0.0
    for k in range(len(U)):
        e, u = X[k] - s_ref, U[k] - a_ref
        J += e @ Q @ e + u @ R @ u
    return ca.DM(J + (X[-1] - s_ref) @ Qf @ (X[-1] - s_ref))


@pytest.mark.parametrize("N", [CONFIG.N, 7])
def test_the_objective_agrees_with_the_nlps_cost_function(N):
    # Independent of the check: the formula above against the NLP's own cost Function.
    nlp = build_nlp(QuadParams(), MPCConfig(N=N))
    rng = np.random.default_rng(N)
    for _ in range(3):
        X, U = rng.normal(size=(N + 1, 12)), rng.uniform(0, 3, (N, 4))
        s_ref, a_ref = rng.normal(size=12), rng.uniform(0.5, 2, 4)
        w = Weights(tuple(rng.uniform(1, 9, 12)), tuple(rng.uniform(1, 9, 4)),
                    tuple(rng.uniform(1, 99, 12)))
        P = nlp.playout.pack(s0=X[0], s_ref=s_ref, q=w.q_diag, r=w.r_diag, qf=w.qf_diag,
                             a_ref=a_ref, rho=0.0)
        cost = float(nlp.cost(nlp.layout.pack(U, X), P))
        assert objective(X, U, s_ref, a_ref, w) == pytest.approx(cost, rel=1e-12)


@pytest.mark.parametrize("fn", [objective, objective_matrices])
def test_objective_accepts_j_on_numbers_in_any_form(fn):
    assert check_objective(fn).message == "Right."


def _j(X, U, s_ref, a_ref, w, **slip):
    e, q, r, qf = X - s_ref, np.array(w.q_diag), np.array(w.r_diag), np.array(w.qf_diag)
    stages = e[1:] if slip.get("from_one") else e[:-1]
    J = np.sum(stages**2 * q) + np.sum((U - slip.get("control_ref", a_ref)) ** 2 * r)
    if slip.get("extra_node"):
        J += np.sum(e[-1] ** 2 * q)
    if not slip.get("no_terminal"):
        J += np.sum(e[-1] ** 2 * (q if slip.get("q_terminal") else qf))
    return slip.get("scale", 1.0) * float(J)


DEFAULT_WEIGHTS = CONFIG.weights


@pytest.mark.parametrize(
    ("fn", "keyword"),
    [
        (lambda X, U, s, a, w: _j(X, U, s, a, w, no_terminal=True), "terminal cost is missing"),
        (lambda X, U, s, a, w: _j(X, U, s, a, w, extra_node=True), "counted in the stage sum"),
        (lambda X, U, s, a, w: _j(X, U, s, a, w, from_one=True), "leaves s_0 out"),
        (lambda X, U, s, a, w: _j(X, U, s, a, w, control_ref=0.0), "ignores a_ref"),
        (lambda X, U, s, a, w: _j(X, U, s, a, w, q_terminal=True), "with Q, not with Qf"),
        (lambda X, U, s, a, w: _j(X, U, s, a, w, scale=0.5), "factor 1/2"),
        (lambda X, U, s, a, w: _j(X, U, s, a, DEFAULT_WEIGHTS), "from weights"),
        (lambda X, U, s, a, w: _j(X[:21], U[:20], s, a, w) if len(U) == 20 else 0.0,
         "default horizon only"),
        (lambda X, U, s, a, w: _j(X, U, s, a, w) + 1.0, "one by one"),
    ],
    ids=["no-terminal", "s_N-twice", "no-s_0", "absolute", "Q-terminal", "half", "typed-weights",
         "fixed-N", "other"],
)
def test_objective_names_the_slip(fn, keyword):
    fb = check_objective(fn)
    assert not fb.ok and fb.message.startswith("Not yet. Hint:")
    assert keyword in fb.message


GAMING_NLP = build_nlp(QuadParams(), CONFIG)


def by_the_nlps_cost(X, U, s_ref, a_ref, w):
    """J taken from an NLP object of the learner's notebook: its cost Function answers it."""
    P = GAMING_NLP.playout.pack(s0=X[0], s_ref=s_ref, q=w.q_diag, r=w.r_diag, qf=w.qf_diag,
                                a_ref=a_ref, rho=0.0)
    return GAMING_NLP.cost(GAMING_NLP.layout.pack(U, X), P)


@pytest.mark.parametrize(
    ("fn", "piece"),
    [
        (lambda X, U, s, a, w: float(np.sum(stage_cost(X[:-1] - s, U - a, w.q_diag, w.r_diag)))
         + float(np.sum(np.array(w.qf_diag) * (X[-1] - s) ** 2)), "stage_cost"),
        (by_the_nlps_cost, "NLP's cost"),
        (lambda X, U, s, a, w: build_nlp(QuadParams(), CONFIG) and 0.0, "build_nlp"),
    ],
    ids=["stage_cost", "nlp-object", "build_nlp"],
)
def test_objective_that_calls_the_package_gets_the_calls_quadlab_hint(fn, piece):
    fb = check_objective(fn)
    assert not fb.ok and "calls quadlab's own" in fb.message and piece in fb.message
    assert isinstance(GAMING_NLP, quadlab.ocp.NLP) and quadlab.ocp.stage_cost is stage_cost


def test_objective_placeholders_and_broken_functions():
    assert "Replace None" in check_objective(None).message
    assert "Replace None" in check_objective(lambda X, U, s, a, w: None).message
    fb = check_objective(lambda X, U, s, a, w: [1.0, 2.0])
    assert not fb.ok and "one number" in fb.message
    fb = check_objective(lambda X, U, s, a, w: w.Q)
    assert not fb.ok and "AttributeError" in fb.message
    with pytest.raises(ValueError, match="check_objective"):
        check_objective(3.0)


# ---------------------------------------------------------------------------------------------
# Build it: one Riccati step
# ---------------------------------------------------------------------------------------------


def step(P, A, B, Q, R):
    """One Riccati step written here from the recursion, with numpy only."""
    BtP = B.T @ P
    return Q + A.T @ P @ A - A.T @ P @ B @ np.linalg.inv(R + BtP @ B) @ BtP @ A


def test_the_riccati_step_of_the_check_is_the_lqr_cost_recursion():
    # Independent of the check: iterated from zero, the step converges to scipy's DARE solution.
    rng = np.random.default_rng(1)
    A, B = rng.normal(size=(3, 3)) * 0.5, rng.normal(size=(3, 2))
    Q, R = np.eye(3), np.eye(2)
    P = np.zeros((3, 3))
    for _ in range(500):
        P = step(P, A, B, Q, R)
    from scipy.linalg import solve_discrete_are

    assert np.allclose(P, solve_discrete_are(A, B, Q, R), rtol=1e-8)
    assert np.allclose(riccati_step(P, A, B, Q, R), step(P, A, B, Q, R))


def test_riccati_step_accepts_the_recursion():
    assert check_riccati_step(step).message == "Right."
    assert check_riccati_step(lambda P, A, B, Q, R: step(P, A, B, Q, R).tolist()).ok


@pytest.mark.parametrize(
    ("fn", "keyword"),
    [
        (lambda P, A, B, Q, R: step(P, A, B, 0 * Q, R), "Q is missing"),
        (lambda P, A, B, Q, R: 2 * (Q + A.T @ P @ A) - step(P, A, B, Q, R), "sign"),
        (lambda P, A, B, Q, R: step(P, A, B, Q, 0 * R), "R is missing"),
        (lambda P, A, B, Q, R: Q + A @ P @ A.T - A @ P @ B @ np.linalg.solve(
            R + B.T @ P @ B, B.T @ P @ A.T), "transposes"),
        (lambda P, A, B, Q, R: step(P, A, B, Q, R) - A.T @ P @ A, "A' P A is missing"),
        (lambda P, A, B, Q, R: __import__("scipy.linalg").linalg.solve_discrete_are(A, B, Q, R),
         "ignores P"),
        (lambda P, A, B, Q, R: step(P, A, B, Q, R) + 1e-3, "one by one"),
    ],
    ids=["no-Q", "sign", "no-R", "transposed", "no-APA", "dare", "other"],
)
def test_riccati_step_names_the_slip(fn, keyword):
    fb = check_riccati_step(fn)
    assert not fb.ok and fb.message.startswith("Not yet. Hint:")
    assert keyword in fb.message


@pytest.mark.parametrize(
    ("fn", "piece"),
    [
        (lambda P, A, B, Q, R: riccati_step(P, A, B, Q, R), "riccati_step"),
        (lambda P, A, B, Q, R: dlqr(A, B, Q, R)[1], "dlqr"),
    ],
)
def test_riccati_step_that_calls_the_package_gets_the_calls_quadlab_hint(fn, piece):
    fb = check_riccati_step(fn)
    assert not fb.ok and "calls quadlab's own" in fb.message and piece in fb.message


def test_riccati_step_placeholders_and_broken_functions():
    assert "Replace None" in check_riccati_step(None).message
    assert "Replace None" in check_riccati_step(lambda P, A, B, Q, R: None).message
    fb = check_riccati_step(lambda P, A, B, Q, R: np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A))
    assert not fb.ok and "array" in fb.message  # the gain K: a result of the wrong shape
    fb = check_riccati_step(lambda P, A, B, Q, R: P @ B @ A)
    assert not fb.ok and "ValueError" in fb.message
    with pytest.raises(ValueError, match="check_riccati_step"):
        check_riccati_step("P")
