"""Tests of quadlab.exercises.nmpc: right answers pass; wrong ones get a hint, not the answer."""

from __future__ import annotations

import numpy as np
import pytest

from quadlab import exercises
from quadlab.dynamics import STATE_NAMES, hover_state, hover_thrust, make_dynamics
from quadlab.exercises import (
    FLIGHT_START,
    FLIGHT_TARGET,
    Feedback,
    check_active_constraint,
    check_hover_control_cost,
    check_problem_size,
)
from quadlab.integrators import make_rk4
from quadlab.nmpc import NMPC
from quadlab.ocp import build_nlp
from quadlab.params import MPCConfig, QuadParams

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
    for name in ("check_problem_size", "check_active_constraint", "check_hover_control_cost"):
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
        (N_W, N_G - 24, "defect"),
        (N_G, N_W, "n_w"),
    ],
)
def test_problem_size_wrong_answers_get_hints(n_w, n_g, keyword):
    fb = check_problem_size(n_w, n_g)
    assert not fb.ok and fb.message.startswith("Not yet. Hint:")
    assert keyword in fb.message
    assert_hides(fb, N_W, N_G)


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


@pytest.mark.parametrize(
    ("answer", "keyword"),
    [
        ("vy", "velocity bound"),
        ("vz", "velocity bound"),
        ("z", "well inside"),
        ("theta", "well inside"),
        ("x", "well inside"),
        (STATE_NAMES.index("vz"), "velocity bound"),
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


@pytest.mark.parametrize("answer", [HOVER_COST, round(HOVER_COST, 1), np.float32(HOVER_COST)])
def test_hover_control_cost_right_answers_pass(answer):
    assert check_hover_control_cost(answer).message == "Right."


@pytest.mark.parametrize(
    ("answer", "keyword"),
    [
        (HOVER_COST / N, "one stage"),
        (HOVER_COST * (N + 1) / N, "a_N"),
        (HOVER_COST / 4, "four rotors"),
        (HOVER_COST * 4, "total thrust"),
        (HOVER_COST / hover_thrust(), "quadratic"),
        (0.0, "hover-deviation"),
        (HOVER_COST * 1.3, "m g / 4"),
    ],
)
def test_hover_control_cost_wrong_answers_get_hints(answer, keyword):
    fb = check_hover_control_cost(answer)
    assert not fb.ok and fb.message.startswith("Not yet. Hint:")
    assert keyword in fb.message
    assert_hides(fb, HOVER_COST, round(HOVER_COST, 1), round(HOVER_COST))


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
        (lambda s, a, s_next, dt: s_next - rk4(F_MODEL, s, a, dt / 2), "dt/2"),
        (lambda s, a, s_next, dt: s_next - rk4(F_MODEL, s_next, a, dt), "index"),
        (lambda s, a, s_next, dt: s_next - np.asarray(F_MODEL(s, a)).ravel(), "right-hand side"),
        (lambda s, a, s_next, dt: s_next - rk4(SMALL, s, a, dt), "euler_rates"),
        (lambda s, a, s_next, dt: s_next - np.asarray(FIXED(s, a)).ravel(), "dt = 0.1 s only"),
        (lambda s, a, s_next, dt: s_next - rk4(F_MODEL, s, a, dt) + 0.01, "gap between"),
    ],
    ids=["flipped", "euler", "half-step", "index", "rhs", "small-angle", "fixed-dt", "other"],
)
def test_defects_rejects_plausible_slips_with_a_hint(fn, keyword):
    fb = exercises.check_defects(fn)
    assert not fb.ok and fb.message.startswith("Not yet. Hint:")
    assert keyword in fb.message


def test_defects_placeholders_and_broken_functions():
    assert "Replace None" in exercises.check_defects(None).message
    assert "Replace None" in exercises.check_defects(lambda s, a, s_next, dt: None).message
    fb = exercises.check_defects(lambda s, a, s_next, dt: my_defects(s, a, s_next, dt)[:6])
    assert not fb.ok and "12 rows" in fb.message
    fb = exercises.check_defects(lambda s, a, s_next, dt: s_next[20])
    assert not fb.ok and "IndexError" in fb.message
    with pytest.raises(ValueError, match="fn"):
        exercises.check_defects("s_next - F(s, a)")
