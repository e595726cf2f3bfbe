"""Self-checks for notebook 09, offset-free NMPC: observability, the disturbance, the EKF, the MHE.

Each check returns a :class:`~quadlab.exercises._feedback.Feedback`: "Right." or a hint. Neither
ever contains the right answer, a formula, or the direction of an error. ``None`` (the
notebooks' placeholder) gets a reminder to fill in the answer. The build-it checks run the
learner's function on random inputs against the package's own piece
(:func:`quadlab.estimation.kalman_correct`, :func:`quadlab.estimation.window_cost`), which is
unavailable to the learner's function while it runs, and say what differs.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..dynamics import ANG, PHI, POS, PSI, RATE, THETA, VEL, hover_state, hover_thrust
from ..estimation import EKF as _EKF
from ..estimation import MHE as _MHE
from ..estimation import N_AUGMENTED as _N_AUGMENTED
from ..estimation import augmented_model as _augmented_model
from ..estimation import kalman_correct as _kalman_correct
from ..estimation import measurement_matrix as _measurement_matrix
from ..estimation import window_cost as _window_cost
from ..params import QuadParams
from ..sizes import N_INPUTS, N_STATES
from ._feedback import (
    FILL_IN,
    Feedback,
    as_labels,
    as_number,
    is_right,
    learner_function,
    raised,
    returned,
    verdict,
    without,
)

__all__ = [
    "MASS_ERROR",
    "SENSOR_SETS",
    "check_ekf_correct",
    "check_mass_disturbance",
    "check_mhe_cost",
    "check_observable_sensors",
]

MASS_ERROR = 1.3
"""The plant's mass over the model's in the steady-disturbance exercise."""

SENSOR_SETS = {
    "A": (POS,),
    "B": (POS, PSI),
    "C": (POS, ANG, RATE),
    "D": (VEL, ANG, RATE),
    "E": (POS, VEL, PHI, THETA),
    "F": (POS, VEL, ANG),
}
"""The observability exercise: label -> the states a sensor measures (``measured`` of
:class:`quadlab.estimation.EKF`), with the force d of notebook 09's augmented model."""

SENSOR_NAMES = {
    "A": "position",
    "B": "position and heading",
    "C": "position, attitude and body rates",
    "D": "velocity, attitude and body rates",
    "E": "position, velocity, roll and pitch",
    "F": "position, velocity and attitude",
}
"""What each of :data:`SENSOR_SETS` measures, in words."""

_EKF_PIECES = (_EKF, _kalman_correct)
_MHE_PIECES = (_MHE, _window_cost)


# ---------------------------------------------------------------------------------------------
# The steady disturbance of a mass error
# ---------------------------------------------------------------------------------------------


def check_mass_disturbance(answer, mass_factor: float = MASS_ERROR) -> Feedback:
    """The vertical force d_z [N] the estimator settles on when the plant is ``mass_factor``
    times heavier than the model (the model's mass and g are ``QuadParams()``'s). Right within
    the one tolerance, :data:`~quadlab.exercises._feedback.RTOL`."""
    if answer is None:
        return FILL_IN
    value = as_number(answer, "the disturbance d_z")
    p = QuadParams()
    right = -(mass_factor - 1.0) * p.m * p.g
    if is_right(value, right):
        return verdict(True, "")
    if is_right(value, -right):
        hint = "the sign: a heavier plant sinks, so the force the model is missing points down."
    elif is_right(abs(value), (mass_factor - 1.0) * p.g):
        hint = "units: d is a force in N, not an acceleration; the model's mass enters."
    elif is_right(abs(value), mass_factor * p.m * p.g) or is_right(abs(value), p.m * p.g):
        hint = "d is only the part of the weight that the model does not know about."
    elif is_right(value, (1.0 / mass_factor - 1.0) * p.m * p.g):
        hint = (
            "that is the force while the thrust is still the model's hover thrust; at steady "
            "state the thrust has grown until the plant hovers."
        )
    else:
        hint = (
            "write the model's vertical balance at rest, with the thrust that holds the real "
            "plant still, and solve it for d_z."
        )
    return verdict(False, hint)


# ---------------------------------------------------------------------------------------------
# Which sensors see [s; d]
# ---------------------------------------------------------------------------------------------


def _hover_jacobian(params: QuadParams | None = None, dt: float = 0.1) -> np.ndarray:
    """A (15, 15) of the augmented model at hover."""
    p = QuadParams() if params is None else params
    z = np.concatenate([hover_state(0.0, 0.0, 2.0), np.zeros(_N_AUGMENTED - N_STATES)])
    return np.asarray(_augmented_model(p, dt)(z, np.full(N_INPUTS, hover_thrust(p)))[1])


def _observable_sets() -> set[str]:
    """The labels of SENSOR_SETS whose observability matrix has full rank."""
    A = _hover_jacobian()
    right = set()
    for label, measured in SENSOR_SETS.items():
        C = _measurement_matrix(measured)
        obs = np.vstack([C @ np.linalg.matrix_power(A, k) for k in range(_N_AUGMENTED)])
        if np.linalg.matrix_rank(obs) == _N_AUGMENTED:
            right.add(label)
    return right


def _labels(answer) -> set[str]:
    return as_labels(answer, SENSOR_SETS, "sets")


def check_observable_sensors(answer) -> Feedback:
    """Which of :data:`SENSOR_SETS` make the augmented model [s; d] (d a force), linearised at
    hover, observable: the labels, e.g. ``{"A", "C"}`` or ``"AC"`` (an empty set if none).
    The hint says whether some chosen sets miss a direction or some observable sets were
    missed, never which, nor how many."""
    if answer is None:
        return FILL_IN
    chosen = _labels(answer)
    right = _observable_sets()
    if chosen == right:
        return verdict(True, "")
    hints = []
    if chosen - right:
        hints.append(
            "Some you chose leave a direction of [s; d] that no sequence of their measurements "
            "reveals: their observability matrix has a null space. Two states, or a state and "
            "the force, can act on what is measured in the same way."
        )
    if right - chosen:
        hints.append(
            "You missed some: a set need not measure a state to see it, if that state moves "
            "what is measured. Compute the rank for every set."
        )
    return verdict(False, " ".join(hints))


# ---------------------------------------------------------------------------------------------
# Build it: the EKF's measurement update
# ---------------------------------------------------------------------------------------------

_EKF_FORM = "the pair (z_post, P_post): z_post shaped like z, P_post like P"


def _ekf_case(rng: np.random.Generator, trial: int):
    """A random prior (z, P), a measurement matrix H that picks some states (all of them in the
    first trial), the measurement y and its covariance R."""
    n = _N_AUGMENTED
    z = np.concatenate([rng.normal(0, 1, N_STATES), rng.normal(0, 0.5, n - N_STATES)])
    L = rng.normal(0, 0.3, (n, n))
    P = L @ L.T + 0.1 * np.eye(n)
    rows = np.arange(N_STATES) if trial == 0 else np.sort(
        rng.choice(N_STATES, size=int(rng.integers(4, N_STATES)), replace=False))
    H = np.eye(n)[rows]
    y = H @ z + rng.normal(0, 0.3, len(rows))
    R = np.diag(rng.uniform(0.01, 0.2, len(rows)))
    return z, P, y, H, R


def _pair(out, z, P):
    """The learner's result as two float arrays, or None if it is not of that form."""
    if not isinstance(out, (tuple, list)) or len(out) != 2:
        return None
    try:
        got_z, got_P = (np.asarray(v, dtype=float) for v in out)
    except (TypeError, ValueError):
        return None
    if got_z.shape != z.shape or got_P.shape != P.shape:
        return None
    return got_z, got_P


def check_ekf_correct(fn: Callable, trials: int = 5, seed: int = 0) -> Feedback:
    """Build it: ``fn(z, P, y, H, R) -> (z_post, P_post)``, the Kalman filter's measurement
    update of the augmented estimate z = [s; d] (15,) with covariance P (15, 15) by the
    measurement y = H z + v (m,), v ~ N(0, R) (m, m). H picks some of the states (all twelve
    in the first trial). Checked on random inputs against
    :func:`quadlab.estimation.kalman_correct`, which (with the EKF) is unavailable to ``fn``."""
    if not learner_function("check_ekf_correct", fn, "fn(z, P, y, H, R)"):
        return FILL_IN
    rng = np.random.default_rng(seed)
    for trial in range(trials):
        z, P, y, H, R = _ekf_case(rng, trial)
        want_z, want_P = _kalman_correct(z, P, y, H, R)
        try:
            with without(fn, *_EKF_PIECES):
                out = fn(z.copy(), P.copy(), y.copy(), H.copy(), R.copy())
        except Exception as exc:  # the learner's code: any error becomes a hint
            return raised(exc)
        if out is None:
            return FILL_IN
        got = _pair(out, z, P)
        if got is None:
            return returned(out, _EKF_FORM)
        hint = _ekf_hint(z, P, y, H, R, want_z, want_P, *got)
        if hint:
            return verdict(False, hint)
    return verdict(True, "")


def _ekf_hint(z, P, y, H, R, want_z, want_P, got_z, got_P) -> str:
    """What differs, named as a slip (never the update's formula)."""
    def same(a, b):
        return np.allclose(a, b, rtol=1e-6, atol=1e-8)

    n = len(z)
    if same(got_z, z) and same(got_P, P):
        return "nothing changed: the measurement must move both the estimate and P."
    if not same(got_z, want_z):
        if same(got_z, 2 * z - want_z):
            return ("the innovation's sign is flipped: the estimate moves away from what was "
                    "measured.")
        measured = np.any(H != 0, axis=0)
        if same(got_z[measured], want_z[measured]) and same(got_z[~measured], z[~measured]):
            return ("the estimate moves only where something is measured: the gain has a row "
                    "for every entry of z, and P couples the unmeasured ones (d among them) to "
                    "the measured.")
        K_no_prior = P @ H.T @ np.linalg.inv(R)
        if same(got_z, z + K_no_prior @ (y - H @ z)):
            return ("the gain weighs the innovation by the measurement noise alone; the "
                    "innovation's uncertainty also holds the prior's uncertainty in what is "
                    "measured.")
        return ("the estimate differs. Check the gain and the innovation term by term; mind "
                "that H picks only some states here.")
    if same(got_P, P):
        return "the estimate is right, but P must shrink: the measurement removes uncertainty."
    if np.trace(got_P) > np.trace(P):
        return "P grows in yours; a measurement never adds uncertainty."
    K = np.linalg.solve(H @ P @ H.T + R, H @ P).T
    I_KH = np.eye(n) - K @ H
    if same(got_P, I_KH @ P @ I_KH.T):
        return ("that is the Joseph form without its second term, the uncertainty that the "
                "measurement noise brings in through the gain.")
    if not same(got_P, want_P):
        return ("the estimate is right, but the covariance differs. P+ is the covariance of "
                "the error left after the update; the short form and the Joseph form both pass.")
    return ""


# ---------------------------------------------------------------------------------------------
# Build it: the MHE's cost over one window
# ---------------------------------------------------------------------------------------------

_VEHICLES = (
    QuadParams(m=0.8, g=9.6, Ix=0.003, Iy=0.0045, Iz=0.006, arm=0.2, c_yaw=0.02,
               thrust_min=0.2, thrust_max=12.0),
    QuadParams(m=0.35, g=9.9, Ix=1.8e-3, Iy=2.6e-3, Iz=3.1e-3, arm=0.18, c_yaw=0.015,
               thrust_min=0.1, thrust_max=9.0),
)
"""Test vehicles unlike the default and unlike each other in every parameter."""

_MHE_FORM = "the cost, a single number"


def _model(params: QuadParams, dt: float) -> Callable:
    model = _augmented_model(params, dt)

    def f(z, a):
        """The augmented RK4 model: z_next (15,) = f(z (15,), a (4,))."""
        return np.asarray(model(z, a)[0], dtype=float).ravel()

    return f


def _spd_diag(rng: np.random.Generator, n: int, lo: float, hi: float) -> np.ndarray:
    return np.diag(rng.uniform(lo, hi, n) ** 2)


def _mhe_case(rng: np.random.Generator, trial: int):
    """A random window drawn from its own statistics, so that every term of the cost counts:
    M, the states Z (the model plus process noise), the measurements Y of a random choice of
    rows (all of them in the first trial), the thrusts A, the prior, the model f and the
    covariances."""
    n = _N_AUGMENTED
    M = int(rng.integers(3, 7))
    params = _VEHICLES[trial % len(_VEHICLES)]
    f = _model(params, float(rng.choice([0.05, 0.1])))
    rows = np.arange(N_STATES) if trial == 0 else np.sort(
        rng.choice(N_STATES, size=int(rng.integers(5, N_STATES)), replace=False))
    H = np.eye(n)[rows]
    P0 = _spd_diag(rng, n, 0.05, 0.5)
    R = _spd_diag(rng, len(rows), 0.02, 0.2)
    Q = _spd_diag(rng, n, 0.01, 0.3)
    A = hover_thrust(params) + rng.normal(0, 0.1, (M, N_INPUTS))
    Z = np.empty((M + 1, n))
    Z[0] = np.concatenate([hover_state(*rng.normal(0, 1, 3)), rng.normal(0, 0.5, n - N_STATES)])
    for j in range(M):
        Z[j + 1] = f(Z[j], A[j]) + rng.normal(0, np.sqrt(np.diag(Q)))
    Y = Z @ H.T + rng.normal(0, np.sqrt(np.diag(R)), (M + 1, len(rows)))
    z_bar = Z[0] + rng.normal(0, np.sqrt(np.diag(P0)))
    return Z, Y, A, z_bar, f, H, P0, R, Q


def _quad(e, C) -> float:
    return float(e @ np.linalg.solve(C, e))


def _mhe_parts(Z, Y, A, z_bar, f, H, P0, R, Q, inverse=True):
    """The arrival cost, the measurement terms (M+1,) and the process terms (M,), weighted by
    the inverse covariances (or, for a slip, by the covariances themselves)."""
    w = _quad if inverse else (lambda e, C: float(e @ C @ e))
    arrival = w(Z[0] - z_bar, P0)
    meas = np.array([w(Y[j] - H @ Z[j], R) for j in range(len(Y))])
    proc = np.array([w(Z[j + 1] - f(Z[j], A[j]), Q) for j in range(len(A))])
    return arrival, meas, proc


def _mhe_traps(Z, Y, A, z_bar, f, H, P0, R, Q):
    """(the cost with a plausible slip, what the slip is)."""
    arrival, meas, proc = _mhe_parts(Z, Y, A, z_bar, f, H, P0, R, Q)
    total = arrival + meas.sum() + proc.sum()
    a_raw, m_raw, p_raw = _mhe_parts(Z, Y, A, z_bar, f, H, P0, R, Q, inverse=False)
    s_only = sum(_quad((Z[j + 1] - f(Z[j], A[j]))[:N_STATES], Q[:N_STATES, :N_STATES])
                 for j in range(len(A)))
    yield total - arrival, ("the arrival cost is missing: the window's first node must also "
                            "be pulled towards the prior z_bar.")
    yield a_raw + m_raw.sum() + p_raw.sum(), (
        "the residuals are weighted by the covariances themselves; an uncertain residual "
        "(a large covariance) must weigh little.")
    yield total - meas[-1], ("a measurement is missing: the window measures every node, the "
                             "last too.")
    yield total - meas[0], ("a measurement is missing: the window measures every node, the "
                            "first too.")
    yield total / 2, "yours is half the package's: the course's cost has no factor 1/2."
    yield arrival + meas.sum() + s_only, (
        "the disturbance's random walk is missing from the process residuals: d's step between "
        "nodes is weighted too.")
    yield arrival + proc.sum(), "the measurement residuals are missing."
    yield arrival + meas.sum(), "the process residuals (the model's error) are missing."


def check_mhe_cost(fn: Callable, trials: int = 4, seed: int = 0) -> Feedback:
    """Build it: ``fn(Z, Y, A, z_bar, f, H, P0, R, Q) -> float``, the moving-horizon estimator's
    cost over one window: the arrival cost of z_0 against the prior z_bar, the measurement
    residuals y_j - H z_j of every node j = 0..M and the process residuals
    z_{j+1} - f(z_j, a_j) of every interval, each weighted by its inverse covariance (P0, R and
    Q). Z (M+1, 15), Y (M+1, m), A (M, 4), z_bar (15,), f(z, a) -> z_next (15,).

    Checked on random windows (random vehicles, sample times, measured rows and covariances)
    against :func:`quadlab.estimation.window_cost`, the function :class:`~quadlab.estimation.MHE`
    minimises; it and the MHE are unavailable to ``fn`` while it runs.
    """
    if not learner_function("check_mhe_cost", fn, "fn(Z, Y, A, z_bar, f, H, P0, R, Q)"):
        return FILL_IN
    rng = np.random.default_rng(seed)
    results = []  # (the learner's cost, the right one, the traps) of each window
    for trial in range(trials):
        case = _mhe_case(rng, trial)
        try:
            with without(fn, *_MHE_PIECES):
                out = fn(*(np.copy(v) if isinstance(v, np.ndarray) else v for v in case))
        except Exception as exc:  # the learner's code: any error becomes a hint
            return raised(exc)
        if out is None:
            return FILL_IN
        got = _number(out)
        if got is None:
            return returned(out, _MHE_FORM)
        if not np.isfinite(got):
            return verdict(False, "your function returned a cost that is not finite.")
        results.append((got, _window_cost(*case), list(_mhe_traps(*case))))
    if all(is_right(got, want) for got, want, _ in results):
        return verdict(True, "")
    # A slip is named only if it explains every window (one window can match by chance).
    for k, (_, hint) in enumerate(results[0][2]):
        if all(is_right(got, traps[k][0]) for got, _, traps in results):
            return verdict(False, hint)
    return verdict(False, "the cost differs. Sum three parts, each residual weighted by its own "
                   "inverse covariance: the prior's, the measurements' and the model's.")


def _number(out) -> float | None:
    """The learner's cost as a float (a number, a 0-d or one-element array), or None."""
    if isinstance(out, (str, bytes, bool)):
        return None
    try:
        value = np.asarray(out, dtype=float)
    except (TypeError, ValueError):
        return None
    if value.size != 1:
        return None
    return float(value.reshape(()))


def _right_mass_disturbance(mass_factor: float = MASS_ERROR) -> tuple[float]:
    p = QuadParams()
    return (-(mass_factor - 1.0) * p.m * p.g,)


_ANSWERS = {"check_mass_disturbance": _right_mass_disturbance}
"""Check name -> the right numbers, a function of the check's arguments other than the answer."""
