"""Self-checks for notebook 09, offset-free NMPC: the disturbance model, the EKF, observability.

Each check returns a :class:`~quadlab.exercises._feedback.Feedback`: "Right." or a hint. Neither
ever contains the right answer. ``None`` (the notebooks' placeholder) gets a reminder to fill in
the answer. The build-it check runs the learner's function on random inputs against
:class:`quadlab.estimation.EKF` and says what differs.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..estimation import EKF, N_AUGMENTED, N_DISTURBANCE
from ..params import QuadParams
from ..sizes import N_STATES
from ._feedback import (
    FILL_IN,
    Feedback,
    as_count,
    as_number,
    close,
    learner_function,
    raised,
    verdict,
)

__all__ = [
    "MASS_ERROR",
    "check_ekf_correct",
    "check_mass_disturbance",
    "check_observable_disturbances",
]

MASS_ERROR = 1.3
"""The plant's mass over the model's in the steady-disturbance exercise."""


def check_mass_disturbance(answer, mass_factor: float = MASS_ERROR) -> Feedback:
    """The vertical force d_z [N] the estimator settles on when the plant is ``mass_factor``
    times heavier than the model (the model's mass and g are ``QuadParams()``'s)."""
    if answer is None:
        return FILL_IN
    value = as_number(answer, "the disturbance d_z")
    p = QuadParams()
    right = -(mass_factor - 1.0) * p.m * p.g
    if close(value, right, 1e-3):
        return verdict(True, "")
    if close(value, -right, 1e-3):
        hint = "the sign: a heavier plant sinks, so the force the model is missing points down."
    elif close(value, -(mass_factor - 1.0) * p.g, 1e-3) or close(value, (mass_factor - 1.0) * p.g,
                                                                  1e-3):
        hint = "units: d is a force in N, not an acceleration; the model's mass enters."
    elif close(abs(value), mass_factor * p.m * p.g, 1e-3) or close(abs(value), p.m * p.g, 1e-3):
        hint = "d is only the part of the weight that the model does not know about."
    elif close(value, (1.0 / mass_factor - 1.0) * p.m * p.g, 1e-3):
        hint = (
            "that is the force while the thrust is still the model's hover thrust; at steady "
            "state the thrust has grown until the plant hovers."
        )
    else:
        hint = (
            "write the model's vertical balance at rest, 0 = f1 - m g + d_z, with the thrust f1 "
            "that holds the real plant still."
        )
    return verdict(False, hint)


def check_observable_disturbances(answer) -> Feedback:
    """How many independent disturbance components an offset-free estimator can have when all
    12 states are measured (the rank condition on the augmented model)."""
    if answer is None:
        return FILL_IN
    value = as_count(answer, "the number of disturbance components")
    if value == N_STATES:
        return verdict(True, "")
    hints = {
        N_DISTURBANCE: "3 is how many this course uses, not how many it could; count measurements.",
        N_AUGMENTED: "the augmented state has 15 entries, but they must be told apart by what "
        "is measured.",
        6: "the force and a torque are 6; is that the limit the rank condition sets?",
        0: "with every state measured, some disturbances can certainly be seen.",
    }
    return verdict(
        False,
        hints.get(value, "the condition is rank [[A - I, B_d], [C, 0]] = n + n_d; how large "
                         "can n_d be when C is the 12 x 12 identity?"),
    )


def _random_case(rng: np.random.Generator, ekf: EKF):
    z = np.concatenate([rng.normal(0, 1, N_STATES), rng.normal(0, 0.5, N_DISTURBANCE)])
    L = rng.normal(0, 0.3, (N_AUGMENTED, N_AUGMENTED))
    P = L @ L.T + 0.1 * np.eye(N_AUGMENTED)
    y = z[:N_STATES] + rng.normal(0, 0.2, N_STATES)
    R = np.diag(rng.uniform(0.01, 0.2, N_STATES))
    return z, P, y, R


def check_ekf_correct(fn: Callable, trials: int = 5, seed: int = 0) -> Feedback:
    """Build it: ``fn(z, P, y, R) -> (z_post, P_post)``, the EKF's measurement update on the
    augmented state z = [s; d] (15,) with covariance P (15, 15), the full-state measurement
    y = s + v (12,) and its covariance R (12, 12). Checked on random inputs against the
    package's :meth:`quadlab.estimation.EKF.correct`."""
    if not learner_function("check_ekf_correct", fn, "fn(z, P, y, R)"):
        return FILL_IN
    rng = np.random.default_rng(seed)
    ekf = EKF()
    for _ in range(trials):
        z, P, y, R = _random_case(rng, ekf)
        ekf._R = R
        want_z, want_P = ekf.correct(z, P, y)
        try:
            got = fn(z.copy(), P.copy(), y.copy(), R.copy())
            if got is None:
                return FILL_IN
            got_z, got_P = (np.asarray(v, dtype=float) for v in got)
        except Exception as exc:  # the learner's code: any error becomes a hint
            return raised(exc)
        if got_z.shape != (N_AUGMENTED,) or got_P.shape != (N_AUGMENTED, N_AUGMENTED):
            return verdict(False, "return z (15,) and P (15, 15): the disturbance is part of z.")
        hint = _ekf_hint(z, P, y, want_z, want_P, got_z, got_P)
        if hint:
            return verdict(False, hint)
    return verdict(True, "")


def _ekf_hint(z, P, y, want_z, want_P, got_z, got_P) -> str:
    if np.allclose(got_z, z) and np.allclose(got_P, P):
        return "nothing changed: the measurement must move both the estimate and P."
    if np.allclose(got_z, 2 * z - want_z, atol=1e-8):
        return "the sign of the innovation: it is y - s, the measurement minus the prediction."
    if np.allclose(got_z[:N_STATES], want_z[:N_STATES], atol=1e-8) and np.allclose(
        got_z[N_STATES:], z[N_STATES:], atol=1e-8
    ):
        return "d never moved: the gain K = P H' S^-1 has rows for d too (P couples s and d)."
    if not np.allclose(got_z, want_z, atol=1e-8):
        return "the estimate differs: K = P H' (H P H' + R)^-1 with H = [I 0], z + K (y - H z)."
    if np.allclose(got_P, P, atol=1e-8):
        return "the estimate is right, but P must shrink: P+ = (I - K H) P."
    if not np.allclose(got_P, want_P, atol=1e-8):
        return "the covariance differs: (I - K H) P (I - K H)' + K R K' equals (I - K H) P."
    return ""


def _right_mass_disturbance(mass_factor: float = MASS_ERROR) -> tuple[float]:
    p = QuadParams()
    return (-(mass_factor - 1.0) * p.m * p.g,)


_ANSWERS = {"check_mass_disturbance": _right_mass_disturbance}
"""Check name -> the right numbers, a function of the check's arguments other than the answer."""
