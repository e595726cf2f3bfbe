"""Notebook 09's self-checks accept the right answer and reject plausible wrong ones with a hint.

The right answers are written here independently of the package: the disturbance from the
force balance, the observable sensor sets by the Popov-Belevitch-Hautus test on a Jacobian taken
by finite differences, the Kalman update and the MHE's cost from their textbook formulas.
"""

from __future__ import annotations

import re

import numpy as np
import pytest

from quadlab import estimation
from quadlab.dynamics import hover_state, hover_thrust
from quadlab.estimation import EKF, MHE, N_AUGMENTED, augmented_model, kalman_correct
from quadlab.exercises import offset_free
from quadlab.exercises._feedback import RTOL
from quadlab.exercises.offset_free import (
    MASS_ERROR,
    SENSOR_NAMES,
    SENSOR_SETS,
    check_ekf_correct,
    check_mass_disturbance,
    check_mhe_cost,
    check_observable_sensors,
)
from quadlab.params import QuadParams
from quadlab.sizes import N_STATES

P = QuadParams()
RIGHT_D = -(MASS_ERROR - 1) * P.m * P.g
FORMULA = re.compile(r"K\s*=|P\+?\s*=|\^-1|\(I - K H\)|H P H|e' W e|\^2")


def assert_hint(feedback, keyword: str, answer=None) -> None:
    assert not feedback
    assert feedback.message.startswith("Not yet. Hint:")
    assert keyword in feedback.message, feedback.message
    assert not FORMULA.search(feedback.message), feedback.message
    for word in ("too high", "too low", "too large", "too small"):
        assert word not in feedback.message.lower()
    if answer is not None:
        assert f"{answer:.3f}" not in feedback.message


# -- the steady disturbance ---------------------------------------------------------------------


def test_mass_disturbance_accepts_the_balance_of_the_missing_weight():
    assert check_mass_disturbance(RIGHT_D)
    assert check_mass_disturbance(np.float64(RIGHT_D))
    # An independent route: the thrust that holds the real plant, in the model's balance.
    thrust = MASS_ERROR * P.m * P.g
    assert check_mass_disturbance(P.m * P.g - thrust)


def test_mass_disturbance_follows_the_one_tolerance_rule():
    # Three digits, as the other checks allow: -1.47 for -1.4715 is right (0.1 % off).
    assert check_mass_disturbance(round(RIGHT_D, 2))
    assert check_mass_disturbance(RIGHT_D * (1 + 0.9 * RTOL))
    assert not check_mass_disturbance(RIGHT_D * (1 + 1.1 * RTOL))


@pytest.mark.parametrize(
    ("wrong", "keyword"),
    [
        (-RIGHT_D, "sign"),
        (-(MASS_ERROR - 1) * P.g, "units"),
        ((MASS_ERROR - 1) * P.g, "units"),
        (-MASS_ERROR * P.m * P.g, "only the part"),
        (-P.m * P.g, "only the part"),
        ((1 / MASS_ERROR - 1) * P.m * P.g, "hover thrust"),
        (0.0, "vertical balance"),
    ],
)
def test_mass_disturbance_rejects_plausible_slips(wrong, keyword):
    assert_hint(check_mass_disturbance(wrong), keyword, RIGHT_D)


# -- which sensors see [s; d] -------------------------------------------------------------------


def fd_hover_jacobian() -> np.ndarray:
    """The augmented model's Jacobian at hover by central differences (not CasADi's)."""
    model = augmented_model(P, 0.1)
    z0 = np.concatenate([hover_state(0.0, 0.0, 2.0), np.zeros(3)])
    a = np.full(4, hover_thrust(P))
    h = 1e-6
    def f(z):
        return np.asarray(model(z, a)[0]).ravel()

    return np.column_stack([(f(z0 + h * e) - f(z0 - h * e)) / (2 * h) for e in np.eye(N_AUGMENTED)])


@pytest.fixture(scope="module")
def observable_labels() -> set[str]:
    """PBH: (A, C) is observable iff rank [A - lambda I; C] = n at every eigenvalue lambda. At
    hover A - I is nilpotent (chains of integrators), so lambda = 1 is the only one."""
    A = fd_hover_jacobian()
    assert np.allclose(np.linalg.matrix_power(A - np.eye(N_AUGMENTED), N_AUGMENTED), 0.0,
                       atol=1e-6)
    labels = set()
    for label, measured in SENSOR_SETS.items():
        rows = [i for item in measured for i in np.arange(N_STATES)[item].ravel()]
        C = np.eye(N_AUGMENTED)[rows]
        s = np.linalg.svd(np.vstack([A - np.eye(N_AUGMENTED), C]), compute_uv=False)
        if s.min() > 1e-6 * s.max():
            labels.add(label)
    return labels


def test_the_answer_key_is_the_pbh_test(observable_labels):
    assert offset_free._observable_sets() == observable_labels
    assert 0 < len(observable_labels) < len(SENSOR_SETS)
    assert set(SENSOR_NAMES) == set(SENSOR_SETS)


def test_observable_sensors_right_in_any_spelling(observable_labels):
    letters = "".join(sorted(observable_labels))
    for answer in (observable_labels, sorted(observable_labels), letters, letters.lower(),
                   ", ".join(letters)):
        assert check_observable_sensors(answer), answer


@pytest.mark.parametrize(
    ("mistake", "keywords"),
    [
        ("one-too-many", ["null space"]),
        ("one-missed", ["missed"]),
        ("none", ["missed"]),
        ("all", ["null space"]),
        ("the-complement", ["null space", "missed"]),
    ],
)
def test_observable_sensors_wrong_gets_a_hint(observable_labels, mistake, keywords):
    unobservable = set(SENSOR_SETS) - observable_labels
    answer = {
        "one-too-many": observable_labels | {min(unobservable)},
        "one-missed": observable_labels - {min(observable_labels)},
        "none": set(),
        "all": set(SENSOR_SETS),
        "the-complement": unobservable,
    }[mistake]
    fb = check_observable_sensors(answer)
    for k in keywords:
        assert_hint(fb, k)
    # Neither the labels nor how many are right.
    assert not any(f"'{k}'" in fb.message or f" {k} " in fb.message for k in SENSOR_SETS)
    assert str(len(observable_labels)) not in fb.message


@pytest.mark.parametrize("bad", [3, ["A", 2], "AZ"])
def test_observable_sensors_of_the_wrong_kind_raise(bad):
    with pytest.raises(ValueError, match="label"):
        check_observable_sensors(bad)


# -- build it: the EKF's update -----------------------------------------------------------------


def right_correct(z, P, y, H, R):
    """The textbook update, written independently of the package (standard, not Joseph)."""
    S = H @ P @ H.T + R
    K = P @ H.T @ np.linalg.inv(S)
    return z + K @ (y - H @ z), (np.eye(len(z)) - K @ H) @ P


def joseph(z, P, y, H, R):
    zp, _ = right_correct(z, P, y, H, R)
    K = P @ H.T @ np.linalg.inv(H @ P @ H.T + R)
    I_KH = np.eye(len(z)) - K @ H
    return zp, I_KH @ P @ I_KH.T + K @ R @ K.T


def flipped_innovation(z, P, y, H, R):
    zp, Pp = right_correct(z, P, y, H, R)
    return 2 * z - zp, Pp


def measured_only(z, P, y, H, R):
    zp, Pp = right_correct(z, P, y, H, R)
    unmeasured = ~np.any(H != 0, axis=0)
    zp[unmeasured] = z[unmeasured]
    return zp, Pp


def no_covariance_update(z, P, y, H, R):
    return right_correct(z, P, y, H, R)[0], P


def no_update(z, P, y, H, R):
    return z, P


def gain_without_prior(z, P, y, H, R):
    K = P @ H.T @ np.linalg.inv(R)  # forgets H P H'
    return z + K @ (y - H @ z), P - K @ H @ P


def growing_covariance(z, P, y, H, R):
    zp, _ = right_correct(z, P, y, H, R)
    K = P @ H.T @ np.linalg.inv(H @ P @ H.T + R)
    return zp, (np.eye(len(z)) + K @ H) @ P


def half_joseph(z, P, y, H, R):
    zp, _ = right_correct(z, P, y, H, R)
    K = P @ H.T @ np.linalg.inv(H @ P @ H.T + R)
    I_KH = np.eye(len(z)) - K @ H
    return zp, I_KH @ P @ I_KH.T


def raises(z, P, y, H, R):
    raise IndexError("oops")


def calls_the_package(z, P, y, H, R):
    return kalman_correct(z, P, y, H, R)


ekf = EKF()


def calls_an_ekf(z, P, y, H, R):
    return ekf.correct(z, P, np.zeros(12))


def calls_the_module(z, P, y, H, R):
    return estimation.kalman_correct(z, P, y, H, R)


@pytest.mark.parametrize("fn", [right_correct, joseph])
def test_ekf_correct_accepts_the_textbook_update_in_either_form(fn):
    assert check_ekf_correct(fn)
    assert check_ekf_correct(fn, trials=8, seed=4)


@pytest.mark.parametrize(
    ("fn", "keyword"),
    [
        (flipped_innovation, "sign is flipped"),
        (measured_only, "only where something is measured"),
        (no_covariance_update, "P must shrink"),
        (no_update, "nothing changed"),
        (gain_without_prior, "measurement noise alone"),
        (growing_covariance, "P grows"),
        (half_joseph, "second term"),
        (raises, "your function raised IndexError: oops"),
        (calls_the_package, "quadlab's own kalman_correct"),
        (calls_an_ekf, "quadlab's own kalman_correct"),
        (calls_the_module, "quadlab's own kalman_correct"),
        (lambda z, P, y, H, R: (z[:N_STATES], P), "returned a tuple of length 2"),
        (lambda z, P, y, H, R: z, "returned a ndarray"),
        (lambda z, P, y, H, R: (z, P, P), "returned a tuple of length 3"),
    ],
)
def test_ekf_correct_rejects_plausible_slips(fn, keyword):
    assert_hint(check_ekf_correct(fn), keyword)


def test_a_wrong_form_is_the_learners_not_the_checks():
    # The check's own unpacking never raises for the learner: the result's form is named.
    fb = check_ekf_correct(lambda z, P, y, H, R: z)
    assert "raised" not in fb.message and "unpack" not in fb.message
    assert "the pair (z_post, P_post)" in fb.message


def test_the_package_is_back_after_the_check():
    check_ekf_correct(calls_the_package)
    z, P = np.zeros(N_AUGMENTED), np.eye(N_AUGMENTED)
    H, R = np.eye(N_AUGMENTED)[:3], np.eye(3)
    estimation.kalman_correct(z, P, np.ones(3), H, R)
    assert callable(EKF) and EKF().correct(z, P, np.ones(12))[0].shape == (N_AUGMENTED,)


# -- build it: the MHE's cost -------------------------------------------------------------------


def right_cost(Z, Y, A, z_bar, f, H, P0, R, Q):
    """The MHE's objective from its formula: three sums of weighted squares."""
    def sq(e, C):
        return float(e @ np.linalg.inv(C) @ e)

    J = sq(Z[0] - z_bar, P0)
    J += sum(sq(Y[j] - H @ Z[j], R) for j in range(len(Y)))
    J += sum(sq(Z[j + 1] - f(Z[j], A[j]), Q) for j in range(len(A)))
    return J


def slip(kind):
    def fn(Z, Y, A, z_bar, f, H, P0, R, Q):
        def sq(e, C, inverse=True):
            return float(e @ (np.linalg.inv(C) if inverse else C) @ e)

        inv = kind != "covariances"
        J = 0.0 if kind == "no-arrival" else sq(Z[0] - z_bar, P0, inv)
        nodes = range(len(Y) - 1) if kind == "no-last" else range(len(Y))
        if kind != "no-measurements":
            J += sum(sq(Y[j] - H @ Z[j], R, inv) for j in nodes)
        if kind == "states-only":
            J += sum(sq((Z[j + 1] - f(Z[j], A[j]))[:N_STATES], Q[:N_STATES, :N_STATES])
                     for j in range(len(A)))
        elif kind != "no-process":
            J += sum(sq(Z[j + 1] - f(Z[j], A[j]), Q, inv) for j in range(len(A)))
        return J / 2 if kind == "half" else J

    return fn


def test_mhe_cost_accepts_the_formula():
    assert check_mhe_cost(right_cost)
    assert check_mhe_cost(right_cost, trials=6, seed=7)
    # Returned as a numpy scalar, a 0-d or a one-element array: all the same number.
    assert check_mhe_cost(lambda *a: np.array([right_cost(*a)]))


@pytest.mark.parametrize(
    ("kind", "keyword"),
    [
        ("no-arrival", "arrival cost is missing"),
        ("covariances", "weighted by the covariances themselves"),
        ("no-last", "the last too"),
        ("half", "factor 1/2"),
        ("states-only", "random walk is missing"),
        ("no-measurements", "measurement residuals are missing"),
        ("no-process", "process residuals"),
    ],
)
def test_mhe_cost_rejects_plausible_slips(kind, keyword):
    assert_hint(check_mhe_cost(slip(kind)), keyword)


def test_mhe_cost_makes_the_package_unavailable_and_names_wrong_forms():
    assert_hint(check_mhe_cost(lambda *a: estimation.window_cost(*a)), "quadlab's own window_cost")
    mhe = MHE(horizon=3)
    assert_hint(check_mhe_cost(lambda Z, Y, A, zb, *rest: mhe.cost(Z, Y[:, :12], A, zb)),
                "quadlab's own")
    assert_hint(check_mhe_cost(lambda *a: [1.0, 2.0]), "returned a list of length 2")
    assert_hint(check_mhe_cost(lambda *a: "1.0"), "returned a str")
    assert_hint(check_mhe_cost(lambda *a: 1 / 0), "ZeroDivisionError")


def test_the_check_compares_with_the_function_the_mhe_minimises():
    # window_cost is the MHE's own objective: its NLP's f at a window equals MHE.cost there.
    rng = np.random.default_rng(2)
    mhe = MHE(horizon=3)
    Z = np.concatenate([hover_state(0, 0, 1), np.zeros(3)]) + 0.05 * rng.standard_normal((4, 15))
    Y = Z[:, :12] + 0.01 * rng.standard_normal((4, 12))
    A = hover_thrust() + 0.1 * rng.standard_normal((3, 4))
    z_bar = Z[0] + 0.01 * rng.standard_normal(15)
    nlp_f = mhe.solver.get_function("nlp_f") if hasattr(mhe.solver, "get_function") else None
    lay = mhe.layout
    p = lay.pack_params(Y, A, z_bar)
    if nlp_f is not None:
        got = float(nlp_f(x=lay.pack(Z), p=p)["f"])
        assert got == pytest.approx(mhe.cost(Z, Y, A, z_bar), rel=1e-12)
    f = augmented_model(P, 0.1)
    t = mhe.tuning
    assert mhe.cost(Z, Y, A, z_bar) == pytest.approx(right_cost(
        Z, Y, A, z_bar, lambda z, a: np.asarray(f(z, a)[0]).ravel(), np.eye(15)[:12],
        t.initial_covariance(), t.measurement_covariance(), t.process_covariance()), rel=1e-10)


# -- placeholders --------------------------------------------------------------------------------


def test_placeholders_and_bad_answers():
    assert not check_mass_disturbance(None)
    assert not check_observable_sensors(None)
    for check, stub in ((check_ekf_correct, lambda z, P, y, H, R: None),
                        (check_mhe_cost, lambda Z, Y, A, z_bar, f, H, P0, R, Q: None)):
        assert not check(None)
        assert "Replace None" in check(stub).message
        with pytest.raises(ValueError, match="needs a function"):
            check(3.0)
    with pytest.raises(ValueError, match=r"the disturbance d_z must be a real number, got .-1\.5."):
        check_mass_disturbance("-1.5")
