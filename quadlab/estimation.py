"""Disturbance estimation on the augmented state [s; d], and the steady state it implies.

An unknown world-frame force d (3,) [N] acts on the vehicle: wind, or the weight a wrong mass
leaves unbalanced. The prediction model is augmented with it as a random walk,

    s_{k+1} = F_rk4(s_k, a_k, d_k),        d_{k+1} = d_k + w_k,

and the sensor measures some of the states with noise, y_k = H z_k + v_k: by default all twelve
(H = [I 0]), or the rows ``measured`` picks (:func:`measurement_matrix`; position and attitude
alone, say). With every state measured the augmented pair is observable: d enters the velocity
equations through d / m, and the velocity is measured, so one sample of velocity change reveals
it. With fewer rows it may not be: a tilt and a horizontal force both accelerate the vehicle
sideways, so a sensor without the attitude cannot tell them apart. Whether a choice of rows
sees every direction of [s; d] is the rank test of the observability matrix of the model
linearised at hover (notebook 09). Two estimators live here:

- :class:`EKF`, the extended Kalman filter; its Jacobians come from CasADi, its measurement
  update is :func:`kalman_correct`;
- :class:`MHE`, a moving-horizon estimator: a least-squares NLP over the last M samples, whose
  objective is :func:`window_cost`.

Both have the same interface: ``update(y, a_applied) -> Estimate``, where y is the plant's
measurement (12,) of which the estimator reads the rows it was told are measured. From the estimate,
:func:`steady_target` computes the pair (s_ref, a_ref) that holds the vehicle still at the
target under d: the offset-free target correction.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field, replace
from typing import Literal

import casadi as ca
import numpy as np

from . import _validate
from .dynamics import ANG, PSI, RATE, VEL, make_dynamics
from .integrators import make_rk4
from .ocp import shift_rows
from .params import EulerRates, QuadParams
from .sizes import N_INPUTS, N_STATES
from .solvers import default_solver_options

__all__ = [
    "EKF",
    "MHE",
    "N_DISTURBANCE",
    "Estimate",
    "EstimatorKind",
    "EstimatorTuning",
    "augmented_model",
    "kalman_correct",
    "make_estimator",
    "measured_states",
    "measurement_matrix",
    "steady_target",
    "window_cost",
]

N_DISTURBANCE = 3
"""Length of the disturbance d: a world-frame force [N]."""

N_AUGMENTED = N_STATES + N_DISTURBANCE

EstimatorKind = Literal["ekf", "mhe"]

# The default noise levels of the state measurement: position [m], angles [rad], velocity
# [m/s], rates [rad/s]. They are the noise that notebook 08 flies with; a noiseless plant is
# still filtered with them, which only makes the filter trust the model a little more.
_MEASUREMENT_STD = np.repeat([0.01, 0.01, 0.05, 0.05], 3)


def measured_states(measured: Iterable[int | slice] | None = None) -> tuple[int, ...]:
    """The indices (sorted, each once) of the states a sensor measures.

    Parameters
    ----------
    measured : iterable of int or slice, optional
        State indices or slices of them, e.g. ``(POS, ANG)`` for position and attitude (the
        named constants of :mod:`quadlab.dynamics`). None: all twelve.

    Raises
    ------
    ValueError
        For an empty choice, an index outside 0..11, or one given twice.
    """
    if measured is None:
        return tuple(range(N_STATES))
    if isinstance(measured, (int, slice)):
        measured = (measured,)
    rows: list[int] = []
    for item in measured:
        if isinstance(item, slice):
            rows.extend(range(N_STATES)[item])
        elif isinstance(item, (int, np.integer)) and not isinstance(item, bool):
            rows.append(int(item))
        else:
            raise ValueError(f"measured must hold state indices or slices, got {item!r}")
    if not rows:
        raise ValueError("measured must name at least one state")
    if any(not 0 <= i < N_STATES for i in rows) or len(set(rows)) != len(rows):
        raise ValueError(f"measured must name distinct states 0..{N_STATES - 1}, got {rows}")
    return tuple(sorted(rows))


def measurement_matrix(measured: Iterable[int | slice] | None = None) -> np.ndarray:
    """H (m, 15): the rows of the identity that pick the measured states out of z = [s; d].

    The disturbance is never measured: its columns are zero. ``measured`` as in
    :func:`measured_states`; None gives H = [I 0] (12, 15).
    """
    return np.eye(N_AUGMENTED)[list(measured_states(measured))]


def kalman_correct(z, P, y, H, R) -> tuple[np.ndarray, np.ndarray]:
    """The Kalman filter's measurement update of the estimate z (n,) and its covariance P (n, n)
    by the measurement y = H z + v (m,), v ~ N(0, R).

    The gain is K = P H' S^-1 with S = H P H' + R, the estimate z + K (y - H z), and the
    covariance in Joseph form, (I - K H) P (I - K H)' + K R K': for this K it equals
    (I - K H) P, and it stays symmetric and positive definite under rounding.
    """
    z, P, y, H, R = (np.asarray(v, dtype=float) for v in (z, P, y, H, R))
    S = H @ P @ H.T + R
    K = np.linalg.solve(S, H @ P).T
    I_KH = np.eye(len(z)) - K @ H
    return z + K @ (y - H @ z), I_KH @ P @ I_KH.T + K @ R @ K.T


def window_cost(Z, Y, A, z_bar, f: Callable, H, P0, R, Q):
    """The moving-horizon estimator's objective over one window of M samples:

        |z_0 - z_bar|^2_{P0^-1} + sum_{j=0}^{M} |y_j - H z_j|^2_{R^-1}
                               + sum_{j=0}^{M-1} |z_{j+1} - f(z_j, a_j)|^2_{Q^-1},

    with |e|^2_W = e' W e: the arrival cost, the measurement residuals and the process
    residuals (the model error on s and the random-walk step of d), each weighted by its
    inverse covariance. Written once for numbers and CasADi symbols alike (the MHE builds its
    NLP from it).

    Parameters
    ----------
    Z : (M+1, n) array, or a sequence of M+1 CasADi columns
        The window's augmented states z_0..z_M.
    Y : (M+1, m) array_like, or a sequence of M+1 columns
        The measurements y_0..y_M.
    A : (M, 4) array_like, or a sequence of M columns
        The thrusts applied between them.
    z_bar : (n,)
        The arrival prior of z_0.
    f : callable
        The model ``f(z, a) -> z_next``.
    H : (m, n) array_like
        The measurement matrix.
    P0, R, Q : (n, n), (m, m), (n, n) array_like
        The covariances of the prior, of the measurement noise and of the process noise.

    Returns
    -------
    float for numbers, a CasADi expression for symbols.
    """
    # Sparse weights: a diagonal covariance gives the NLP a diagonal Hessian block.
    H = ca.sparsify(ca.DM(np.asarray(H, dtype=float)))
    W0, WR, WQ = (ca.sparsify(ca.DM(np.linalg.inv(np.asarray(C, dtype=float))))
                  for C in (P0, R, Q))
    e0 = Z[0] - z_bar
    J = ca.bilin(W0, e0, e0)
    for j in range(len(Y)):
        e = Y[j] - ca.mtimes(H, Z[j])
        J += ca.bilin(WR, e, e)
    for j in range(len(A)):
        gap = Z[j + 1] - f(Z[j], A[j])
        J += ca.bilin(WQ, gap, gap)
    return float(J) if isinstance(J, (ca.DM, float, np.floating)) else J


@dataclass(frozen=True, eq=False)
class EstimationLayout:
    """Index arrays of the moving-horizon estimator's NLP (see :class:`quadlab.estimation.MHE`).

    Its decision vector holds the augmented states ``z_j = [s_j; d_j]`` of the window nodes
    j = 0..M; its parameter vector holds the measurements y_0..y_M (the measured rows only),
    the applied thrusts a_0..a_{M-1} and the arrival prior z_bar.

    Attributes
    ----------
    M : int
        Window length [samples].
    z : (M+1, n_z) int ndarray
        Positions of z_j in the decision vector.
    y : (M+1, n_y) int ndarray
        Positions of the measurements in the parameter vector.
    a : (M, n_a) int ndarray
        Positions of the applied thrusts in the parameter vector.
    prior : (n_z,) int ndarray
        Position of the arrival prior in the parameter vector.
    size, param_size : int
        Lengths of the decision and the parameter vectors.
    """

    M: int
    z: np.ndarray
    y: np.ndarray
    a: np.ndarray
    prior: np.ndarray
    size: int
    param_size: int

    @classmethod
    def build(
        cls, M: int, n_s: int = N_STATES, n_d: int = 3, n_a: int = N_INPUTS,
        n_y: int | None = None,
    ) -> EstimationLayout:
        """Lay out a window of M samples for n_s states, n_d disturbances, n_a inputs and n_y
        measured rows (default n_s: every state measured)."""
        n_z = n_s + n_d
        n_y = n_s if n_y is None else n_y
        z = np.arange((M + 1) * n_z).reshape(M + 1, n_z)
        y = np.arange((M + 1) * n_y).reshape(M + 1, n_y)
        a = y.size + np.arange(M * n_a).reshape(M, n_a)
        prior = y.size + a.size + np.arange(n_z)
        return cls(M, z, y, a, prior, z.size, y.size + a.size + n_z)

    def pack(self, Z) -> np.ndarray:
        """The decision vector from the window's augmented states Z (M+1, n_z)."""
        w = np.zeros(self.size)
        w[self.z] = Z
        return w

    def pack_params(self, Y, A, prior) -> np.ndarray:
        """The parameter vector from Y (M+1, n_y), A (M, n_a) and the prior (n_z,)."""
        p = np.zeros(self.param_size)
        p[self.y], p[self.a], p[self.prior] = Y, A, prior
        return p

    def shift(self, w) -> np.ndarray:
        """The window moved on by one sample, the last node repeated (a warm start)."""
        w = np.asarray(w, dtype=float).ravel()
        out = w.copy()
        out[self.z] = shift_rows(w[self.z])
        return out


@dataclass(frozen=True)
class EstimatorTuning:
    """Covariances of the augmented model, as standard deviations per NMPC sample.

    Parameters
    ----------
    measurement_std : (12,) tuple of float
        Standard deviation of the measurement noise v, > 0, in each state's unit. Default: the
        noise of notebook 08 (1 cm, 0.01 rad, 5 cm/s, 0.05 rad/s).
    state_std : (12,) tuple of float
        Standard deviation of the model error on s over one sample, > 0. Small: the RK4 model
        is accurate to ~1e-6 over 0.1 s, so what is left is the unmodelled inertia error.
    disturbance_std : float
        Standard deviation of the random-walk step of each component of d over one sample [N],
        > 0. It sets how fast the estimate follows a gust: 0.3 N lets it follow a 0.3 N step
        within one or two samples while the velocity noise (5 cm/s, i.e. 0.25 N of apparent
        force on 0.5 kg over 0.1 s) is averaged over a few.
    initial_disturbance_std : float
        Prior standard deviation of d before the first measurement [N], > 0.
    """

    measurement_std: tuple = tuple(_MEASUREMENT_STD)
    state_std: tuple = tuple(np.repeat([1e-3, 2e-3, 1e-2, 5e-2], 3))
    disturbance_std: float = 0.3
    initial_disturbance_std: float = 1.0

    def __post_init__(self) -> None:
        for name in ("measurement_std", "state_std"):
            vec = _validate.vector(f"EstimatorTuning.{name}", getattr(self, name), N_STATES)
            if np.any(vec <= 0):
                raise ValueError(f"EstimatorTuning.{name} must be > 0, got {vec.tolist()}")
            object.__setattr__(self, name, tuple(float(v) for v in vec))
        for name in ("disturbance_std", "initial_disturbance_std"):
            _validate.positive(f"EstimatorTuning.{name}", getattr(self, name))

    def per_period(self, period: float, tuned_for: float = 0.1) -> EstimatorTuning:
        """This tuning, made for samples every ``tuned_for`` [s], for samples every ``period``
        [s]: a random walk of standard deviation sigma per ``tuned_for`` has sigma
        sqrt(period / tuned_for) per period, so the steps of the model error and of d scale
        by that; the measurement noise is per measurement and stays. Itself when the two
        periods are equal."""
        period, tuned_for = _validate.positive("period", period), _validate.positive(
            "tuned_for", tuned_for)
        if period == tuned_for:
            return self
        scale = np.sqrt(period / tuned_for)
        return replace(self, state_std=tuple(float(scale * v) for v in self.state_std),
                       disturbance_std=float(scale * self.disturbance_std))

    def process_covariance(self) -> np.ndarray:
        """Q (15, 15) of the augmented random walk, per sample."""
        return np.diag(
            np.concatenate([np.square(self.state_std), np.full(3, self.disturbance_std**2)])
        )

    def measurement_covariance(self, measured: Iterable[int | slice] | None = None) -> np.ndarray:
        """R (m, m) of the measured rows (:func:`measured_states`; default all: (12, 12))."""
        std = np.asarray(self.measurement_std)[list(measured_states(measured))]
        return np.diag(np.square(std))

    def initial_covariance(self) -> np.ndarray:
        """P0 (15, 15): the measurement noise on s, the prior on d."""
        return np.diag(
            np.concatenate(
                [np.square(self.measurement_std), np.full(3, self.initial_disturbance_std**2)]
            )
        )


@dataclass(frozen=True, eq=False)
class Estimate:
    """One estimate of the augmented state.

    Attributes
    ----------
    s : (12,) ndarray
        Estimated state.
    d : (3,) ndarray
        Estimated world-frame disturbance force [N].
    cov : (15, 15) ndarray
        Covariance of [s; d] (the EKF's; for the MHE, the EKF-style arrival covariance).
    solve_time : float
        Wall time of the update [s].
    """

    s: np.ndarray
    d: np.ndarray
    cov: np.ndarray = field(repr=False)
    solve_time: float = 0.0


def augmented_model(params: QuadParams, dt: float, euler_rates: EulerRates = "full") -> ca.Function:
    """The augmented discrete model and its Jacobian as one ``casadi.Function``.

    Returns
    -------
    casadi.Function
        ``(z (15,), a (4,)) -> (z_next (15,), A (15, 15))`` with ``z = [s; d]``,
        ``z_next = [F_rk4(s, [a; d]); d]`` over dt and ``A = d z_next / d z``, derived by CasADi.
    """
    F = make_rk4(make_dynamics(params, euler_rates, disturbance=True), dt)
    z = ca.SX.sym("z", N_AUGMENTED)
    a = ca.SX.sym("a", N_INPUTS)
    s, d = z[:N_STATES], z[N_STATES:]
    z_next = ca.vertcat(F(s, ca.vertcat(a, d)), d)
    return ca.Function(
        "augmented", [z, a], [z_next, ca.jacobian(z_next, z)], ["z", "a"], ["z_next", "A"]
    )


class EKF:
    """Extended Kalman filter on [s; d] with a random-walk disturbance.

    Parameters
    ----------
    params : QuadParams
        The prediction model's parameters (the controller's, not the plant's).
    dt : float
        Sample time [s] between updates.
    tuning : EstimatorTuning, optional
    euler_rates : {"full", "small_angle"}
    measured : iterable of int or slice, optional
        The states the sensor measures (:func:`measured_states`), e.g. ``(POS, ANG)``; the
        filter reads only these rows of each measurement and estimates the others. Default:
        all twelve. Unmeasured states start at 0 (the vehicle at rest, level), with the prior
        covariance of :meth:`EstimatorTuning.initial_covariance`.

    Attributes
    ----------
    measured : tuple of int
    H : (m, 15) ndarray
        The measurement matrix :func:`measurement_matrix`.
    """

    kind: EstimatorKind = "ekf"

    def __init__(
        self,
        params: QuadParams | None = None,
        dt: float = 0.1,
        tuning: EstimatorTuning | None = None,
        euler_rates: EulerRates = "full",
        measured: Iterable[int | slice] | None = None,
    ) -> None:
        self.params = QuadParams() if params is None else params
        self.dt = _validate.positive("EKF.dt", dt)
        self.tuning = EstimatorTuning() if tuning is None else tuning
        _validate.instance("EKF.tuning", self.tuning, EstimatorTuning)
        self.measured = measured_states(measured)
        self.H = measurement_matrix(self.measured)
        self.model = augmented_model(self.params, self.dt, euler_rates)
        self._Q = self.tuning.process_covariance()
        self._R = self.tuning.measurement_covariance(self.measured)
        self.reset()

    def reset(self) -> None:
        """Forget everything: the next update starts from the measurement and d = 0."""
        self._z: np.ndarray | None = None
        self._P = self.tuning.initial_covariance()

    def project(self, lower, upper) -> np.ndarray:
        """Clip the disturbance estimate into [lower, upper] (3,) [N], and return it.

        A projection of the estimate onto what is physically possible: on the floor, the
        floor's upward reaction would otherwise read as an upward disturbance force.
        """
        if self._z is not None:
            self._z[N_STATES:] = np.clip(self._z[N_STATES:], lower, upper)
            return self._z[N_STATES:].copy()
        return np.zeros(N_DISTURBANCE)

    def predict(self, z: np.ndarray, P: np.ndarray, a) -> tuple[np.ndarray, np.ndarray]:
        """The prior over one sample: ``z- = f(z, a)``, ``P- = A P A' + Q``."""
        z_next, A = self.model(z, a)
        A = np.asarray(A)
        return np.asarray(z_next).ravel(), A @ P @ A.T + self._Q

    def correct(self, z: np.ndarray, P: np.ndarray, y) -> tuple[np.ndarray, np.ndarray]:
        """The posterior after measuring the plant's ``y`` (12,), of which the rows
        ``measured`` are read: :func:`kalman_correct` with this filter's H and R."""
        return kalman_correct(z, P, np.asarray(y)[list(self.measured)], self.H, self._R)

    def start(self, y) -> np.ndarray:
        """The first estimate from the plant's measurement ``y`` (12,): the measured rows of
        y, 0 for the unmeasured states and for d."""
        z = np.zeros(N_AUGMENTED)
        rows = list(self.measured)
        z[rows] = np.asarray(y, dtype=float)[rows]
        return z

    def update(self, y, a_applied=None) -> Estimate:
        """Fuse the measurement ``y`` (12,) taken after ``a_applied`` (4,) was held for dt.

        The first call (or a call with ``a_applied=None``) starts from :meth:`start`: with
        every state measured, ``s = y`` and ``d = 0``.
        """
        t0 = time.perf_counter()
        y = _validate.state("y", y)
        if self._z is None or a_applied is None:
            self._z = self.start(y)
            self._P = self.tuning.initial_covariance()
        else:
            a = _validate.vector("a_applied", a_applied, N_INPUTS)
            z, P = self.predict(self._z, self._P, a)
            self._z, self._P = self.correct(z, P, y)
        return Estimate(
            self._z[:N_STATES].copy(),
            self._z[N_STATES:].copy(),
            self._P.copy(),
            time.perf_counter() - t0,
        )


class MHE:
    """Moving-horizon estimator over the last M samples: a least-squares NLP.

    Over the window j = 0..M it estimates the states s_j and a disturbance d_j that follows a
    random walk, by minimising :func:`window_cost`,

        |z_0 - z_bar|^2_{P0^-1} + sum_j |y_j - H z_j|^2_{R^-1}
        + sum_j |s_{j+1} - F(s_j, a_j, d_j)|^2_{Qs^-1} + |d_{j+1} - d_j|^2_{Qd^-1},

    with the arrival prior z_bar from the previous window's estimate of its second node. The
    weights are the EKF's covariances (:class:`EstimatorTuning`), so the two estimators solve
    the same statistical problem; the MHE solves it over a window instead of recursively. The
    NLP is built once (its measurements, controls and prior are parameters) and solved by
    IPOPT with the course's quiet options, warm started from the previous window.

    Parameters
    ----------
    params : QuadParams
    dt : float
        Sample time [s].
    horizon : int
        Window length M in samples, >= 1.
    tuning : EstimatorTuning, optional
    euler_rates : {"full", "small_angle"}
    measured : iterable of int or slice, optional
        The states the sensor measures, as for :class:`EKF`. Default: all twelve.
    """

    kind: EstimatorKind = "mhe"

    def __init__(
        self,
        params: QuadParams | None = None,
        dt: float = 0.1,
        horizon: int = 10,
        tuning: EstimatorTuning | None = None,
        euler_rates: EulerRates = "full",
        measured: Iterable[int | slice] | None = None,
    ) -> None:
        self.params = QuadParams() if params is None else params
        self.dt = _validate.positive("MHE.dt", dt)
        self.M = _validate.integer("MHE.horizon", horizon, minimum=1)
        self.tuning = EstimatorTuning() if tuning is None else tuning
        _validate.instance("MHE.tuning", self.tuning, EstimatorTuning)
        self._ekf = EKF(self.params, self.dt, self.tuning, euler_rates, measured)
        self.measured, self.H = self._ekf.measured, self._ekf.H
        self.layout = EstimationLayout.build(self.M, N_STATES, N_DISTURBANCE, N_INPUTS,
                                             len(self.measured))
        self._model = augmented_model(self.params, self.dt, euler_rates)
        self.solver = ca.nlpsol("mhe", "ipopt", self._problem(), default_solver_options("ipopt"))
        self.reset()

    def _model_step(self, z, a):
        return self._model(z, a)[0]

    def cost(self, Z, Y, A, z_bar) -> float:
        """The objective of the window Z (M+1, 15) for the measured rows Y (M+1, m), the
        thrusts A (M, 4) and the prior z_bar (15,): :func:`window_cost` with this estimator's
        model and covariances, the function its NLP minimises."""
        tun = self.tuning
        return window_cost(np.asarray(Z, float), np.asarray(Y, float), np.asarray(A, float),
                           np.asarray(z_bar, float), self._model_step, self.H,
                           tun.initial_covariance(), tun.measurement_covariance(self.measured),
                           tun.process_covariance())

    def _problem(self) -> dict:
        lay, tun = self.layout, self.tuning
        w = ca.SX.sym("w", lay.size)
        p = ca.SX.sym("p", lay.param_size)
        Z = [w[lay.z[j].tolist()] for j in range(self.M + 1)]
        Y = [p[lay.y[j].tolist()] for j in range(self.M + 1)]
        A = [p[lay.a[j].tolist()] for j in range(self.M)]
        z_bar = p[lay.prior.tolist()]
        J = window_cost(Z, Y, A, z_bar, self._model_step, self.H, tun.initial_covariance(),
                        tun.measurement_covariance(self.measured), tun.process_covariance())
        return {"x": w, "p": p, "f": J}

    def reset(self) -> None:
        """Forget the window."""
        self._ekf.reset()
        self._ys: list[np.ndarray] = []
        self._as: list[np.ndarray] = []
        self._w: np.ndarray | None = None
        self._prior: np.ndarray | None = None

    def update(self, y, a_applied=None) -> Estimate:
        """Add the measurement ``y`` (12,) taken after ``a_applied`` (4,) and re-solve.

        Until the window is full the EKF's estimate is returned (it also supplies the arrival
        covariance), so the first M samples cost one EKF step each.
        """
        t0 = time.perf_counter()
        ekf = self._ekf.update(y, a_applied)
        y = _validate.state("y", y)
        if a_applied is None:
            self._ys, self._as = [], []
        else:
            self._as.append(_validate.vector("a_applied", a_applied, N_INPUTS))
        self._ys.append(y[list(self.measured)])
        self._ys, self._as = self._ys[-(self.M + 1):], self._as[-self.M:]
        if len(self._ys) < self.M + 1:
            self._prior = np.concatenate([ekf.s, ekf.d]) if len(self._ys) == 1 else self._prior
            return Estimate(ekf.s, ekf.d, ekf.cov, time.perf_counter() - t0)
        z = self._solve()
        return Estimate(z[:N_STATES], z[N_STATES:], ekf.cov, time.perf_counter() - t0)

    def project(self, lower, upper) -> np.ndarray:
        """Clip the disturbance estimate into [lower, upper] (3,) [N] (see :meth:`EKF.project`).
        The window restarts: its measurements were taken with the floor's reaction on."""
        d = self._ekf.project(lower, upper)
        self._ys, self._as, self._w = self._ys[-1:], [], None
        if self._prior is not None:
            self._prior[N_STATES:] = np.clip(self._prior[N_STATES:], lower, upper)
        return d

    def _solve(self) -> np.ndarray:
        lay = self.layout
        p = lay.pack_params(np.array(self._ys), np.array(self._as), self._window_prior())
        x0 = self._w if self._w is not None else self._initial_window()
        out = self.solver(x0=x0, p=p)
        W = np.asarray(out["x"]).ravel()
        if not (self.solver.stats().get("success", False) and np.all(np.isfinite(W))):
            # A failed window falls back on the recursive estimate, which is always defined.
            return np.concatenate([self._ekf._z[:N_STATES], self._ekf._z[N_STATES:]])
        Z = W[lay.z]
        self._prior = Z[1]
        self._w = lay.shift(W)
        return Z[-1]

    def _embedded(self, y) -> np.ndarray:
        """z with the measured rows y, 0 elsewhere (d included)."""
        z = np.zeros(N_AUGMENTED)
        z[list(self.measured)] = y
        return z

    def _window_prior(self) -> np.ndarray:
        if self._prior is None:
            return self._embedded(self._ys[0])
        return self._prior

    def _initial_window(self) -> np.ndarray:
        return self.layout.pack(np.array([self._embedded(y) for y in self._ys]))


def make_estimator(
    kind: EstimatorKind | None,
    params: QuadParams | None = None,
    dt: float = 0.1,
    tuning: EstimatorTuning | None = None,
    euler_rates: EulerRates = "full",
) -> EKF | MHE | None:
    """An estimator by name (``"ekf"``, ``"mhe"``), or None for ``None``."""
    if kind is None:
        return None
    kind = _validate.choice("estimator", kind, EstimatorKind)
    cls = EKF if kind == "ekf" else MHE
    return cls(params, dt, tuning=tuning, euler_rates=euler_rates)


def steady_target(target, d, params: QuadParams | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The steady state and thrusts that hold the vehicle still at the target under force d.

    At rest, the thrust vector must balance gravity and d: ``R e3 f1 = m g e3 - d``. So
    ``f1 = |m g e3 - d|``, shared equally by the four rotors (no moment), and the body z axis
    points along ``m g e3 - d``. With the target's heading psi, ZYX Euler angles give
    ``Rz(-psi) R e3 = (sin(theta) cos(phi), -sin(phi), cos(theta) cos(phi))``, which fixes
    phi and theta.

    Parameters
    ----------
    target : (12,) array_like
        The target state; its position and heading are kept, its tilt, velocity and rates are
        replaced by the steady values.
    d : (3,) array_like
        World-frame disturbance force [N].
    params : QuadParams, optional

    Returns
    -------
    s_ref : (12,) ndarray
    a_ref : (4,) ndarray
        Thrust of each rotor [N].

    Raises
    ------
    ValueError
        If d cancels gravity or more (the vehicle cannot hold still upright).
    """
    params = QuadParams() if params is None else params
    s_ref = _validate.state("target", target).copy()
    d = _validate.vector("d", d, N_DISTURBANCE)
    n = np.array([0.0, 0.0, params.m * params.g]) - d
    if not n[2] > 0:
        raise ValueError(f"d = {d.tolist()} N lifts the vehicle: no upright steady state")
    f1 = float(np.linalg.norm(n))
    psi = s_ref[PSI]
    c, s = np.cos(psi), np.sin(psi)
    nb = np.array([c * n[0] + s * n[1], -s * n[0] + c * n[1], n[2]]) / f1
    phi = float(np.arcsin(np.clip(-nb[1], -1.0, 1.0)))
    theta = float(np.arctan2(nb[0], nb[2]))
    s_ref[ANG] = (phi, theta, psi)
    s_ref[VEL] = 0.0
    s_ref[RATE] = 0.0
    return s_ref, np.full(N_INPUTS, f1 / N_INPUTS)
