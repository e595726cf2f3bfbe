"""Notebook 09's self-checks accept the right answer and reject plausible wrong ones with a hint."""

from __future__ import annotations

import numpy as np
import pytest

from quadlab.estimation import N_AUGMENTED, N_DISTURBANCE
from quadlab.exercises.offset_free import (
    MASS_ERROR,
    check_ekf_correct,
    check_mass_disturbance,
    check_observable_disturbances,
)
from quadlab.params import QuadParams
from quadlab.sizes import N_STATES

P = QuadParams()
RIGHT_D = -(MASS_ERROR - 1) * P.m * P.g


def assert_hint(feedback, keyword: str, answer) -> None:
    assert not feedback
    assert feedback.message.startswith("Not yet. Hint:")
    assert keyword in feedback.message
    assert f"{answer:.3f}" not in feedback.message


def test_mass_disturbance_accepts_the_balance_of_the_missing_weight():
    assert check_mass_disturbance(RIGHT_D)
    assert check_mass_disturbance(np.float64(RIGHT_D))
    # An independent route: the thrust that holds the real plant, in the model's balance.
    thrust = MASS_ERROR * P.m * P.g
    assert check_mass_disturbance(P.m * P.g - thrust)


@pytest.mark.parametrize(
    ("wrong", "keyword"),
    [
        (-RIGHT_D, "sign"),
        (-(MASS_ERROR - 1) * P.g, "units"),
        (-MASS_ERROR * P.m * P.g, "only the part"),
        ((1 / MASS_ERROR - 1) * P.m * P.g, "hover thrust"),
        (0.0, "vertical balance"),
    ],
)
def test_mass_disturbance_rejects_plausible_slips(wrong, keyword):
    assert_hint(check_mass_disturbance(wrong), keyword, RIGHT_D)


def test_observable_disturbances():
    assert check_observable_disturbances(N_STATES)
    for wrong, keyword in ((N_DISTURBANCE, "count"), (N_AUGMENTED, "told apart"), (6, "rank"),
                           (0, "certainly"), (4, "rank")):
        feedback = check_observable_disturbances(wrong)
        assert not feedback
        assert keyword in feedback.message
        assert "12" not in feedback.message.replace("12 x 12", "")


def test_placeholders_and_bad_answers():
    assert not check_mass_disturbance(None)
    assert not check_ekf_correct(None)
    assert "Replace None" in check_ekf_correct(lambda z, P, y, R: None).message
    with pytest.raises(ValueError, match=r"the disturbance d_z must be a real number, got .-1\.5."):
        check_mass_disturbance("-1.5")
    with pytest.raises(ValueError, match="needs a function"):
        check_ekf_correct(3.0)


H = np.hstack([np.eye(N_STATES), np.zeros((N_STATES, N_DISTURBANCE))])


def right_correct(z, P, y, R):
    """The textbook update, written independently of the package (standard, not Joseph)."""
    S = H @ P @ H.T + R
    K = P @ H.T @ np.linalg.inv(S)
    return z + K @ (y - H @ z), (np.eye(N_AUGMENTED) - K @ H) @ P


def flipped_innovation(z, P, y, R):
    zp, Pp = right_correct(z, P, y, R)
    return 2 * z - zp, Pp


def states_only(z, P, y, R):
    zp, Pp = right_correct(z, P, y, R)
    zp[N_STATES:] = z[N_STATES:]
    return zp, Pp


def no_covariance_update(z, P, y, R):
    return right_correct(z, P, y, R)[0], P


def no_update(z, P, y, R):
    return z, P


def wrong_gain(z, P, y, R):
    K = P @ H.T @ np.linalg.inv(R)  # forgets H P H'
    return z + K @ (y - H @ z), P - K @ H @ P


def raises(z, P, y, R):
    raise IndexError("oops")


def test_ekf_correct_accepts_the_textbook_update():
    assert check_ekf_correct(right_correct)


@pytest.mark.parametrize(
    ("fn", "keyword"),
    [
        (flipped_innovation, "sign of the innovation"),
        (states_only, "d never moved"),
        (no_covariance_update, "P must shrink"),
        (no_update, "nothing changed"),
        (wrong_gain, "estimate differs"),
        (raises, "IndexError"),
        (lambda z, P, y, R: (z[:N_STATES], P), "return z (15,)"),
    ],
)
def test_ekf_correct_rejects_plausible_slips(fn, keyword):
    feedback = check_ekf_correct(fn)
    assert not feedback
    assert keyword in feedback.message
