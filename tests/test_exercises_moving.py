"""The self-checks of notebook 11: right answers pass, slips get their hint, shortcuts fail."""

from __future__ import annotations

import numpy as np

from quadlab import exercises
from quadlab.exercises import FROZEN_CASE, check_cv_predict, check_cv_prediction, check_frozen_error
from quadlab.prediction import constant_velocity_prediction, kalman_cv_predict


def test_the_frozen_error_is_the_distance_travelled():
    speed, ahead = FROZEN_CASE
    assert check_frozen_error(speed * ahead)
    assert check_frozen_error(speed * ahead * 1.004)
    assert not check_frozen_error(speed * ahead * 1.01)
    assert "does not stop" in check_frozen_error(0.0).message
    assert check_frozen_error(None) == exercises._feedback.FILL_IN


def test_a_right_constant_velocity_prediction_passes():
    def right(p, v, t, times):
        return p + np.outer(np.asarray(times) - t, v)

    assert check_cv_prediction(right)


def test_the_prediction_slips_get_their_hints():
    def absolute(p, v, t, times):
        return p + np.outer(times, v)

    def frozen(p, v, t, times):
        return np.tile(p, (len(times), 1))

    assert "absolute" in check_cv_prediction(absolute).message
    assert "frozen" in check_cv_prediction(frozen).message
    assert "returned" in check_cv_prediction(lambda p, v, t, times: p).message
    assert not check_cv_prediction(lambda p, v, t, times: p + np.outer(times - t, 2 * v))


def test_a_prediction_that_calls_the_package_fails():
    def copied(p, v, t, times):
        return constant_velocity_prediction(np.r_[p, v], t, times)[:, 0]

    assert "quadlab's own" in check_cv_prediction(copied).message


def by_hand(x, P, dt, accel_std):
    F = np.eye(6)
    F[:3, 3:] = dt * np.eye(3)
    q = accel_std**2
    Q = np.zeros((6, 6))
    Q[:3, :3], Q[:3, 3:] = q * dt**3 / 3 * np.eye(3), q * dt**2 / 2 * np.eye(3)
    Q[3:, :3], Q[3:, 3:] = q * dt**2 / 2 * np.eye(3), q * dt * np.eye(3)
    return F @ x, F @ P @ F.T + Q


def test_a_right_predict_step_passes_and_its_slips_get_hints():
    assert check_cv_predict(by_hand)

    def no_noise(x, P, dt, accel_std):
        x1 = by_hand(x, P, dt, accel_std)[0]
        F = np.eye(6)
        F[:3, 3:] = dt * np.eye(3)
        return x1, F @ P @ F.T

    def still(x, P, dt, accel_std):
        return x, by_hand(x, P, dt, accel_std)[1]

    assert "adds its own noise" in check_cv_predict(no_noise).message
    assert "the mean" in check_cv_predict(still).message
    assert "returned" in check_cv_predict(lambda x, P, dt, q: x).message

    def copied(x, P, dt, accel_std):
        x1, P1 = kalman_cv_predict(x[None], P[None], dt, accel_std)
        return x1[0], P1[0]

    assert "quadlab's own" in check_cv_predict(copied).message
