"""Where the moving obstacles will be: predictions over the horizon, and where they come from.

The NLP holds each moving obstacle's offset and margin at every node 1..N as parameters
(:class:`quadlab.ocp.ParameterLayout`); an :class:`ObstaclePrediction` fills them. The loop asks
a **prediction source** for one at every sample (``closed_loop(..., predictor=...)``):

- :class:`KnownMotion`: the true future, for the ideal case;
- :class:`Tracker`: a constant-velocity Kalman filter per obstacle on [p; v], fed with noisy
  sightings of its position, predicting at constant velocity;
- :class:`Frozen`: the obstacle held where it was last seen, the naive baseline.

Every source is called as ``source(t, times) -> ObstaclePrediction`` with the sample's time t
[s] and the absolute times of the nodes 1..N (N,) [s], and has ``reset()`` for a new flight.

The growing margin
------------------
A prediction's error grows with how far ahead it looks: a constant-velocity prediction made just
before an obstacle turns by a velocity change dv is off by ``|dv| tau`` after tau seconds, and a
tracker's own velocity error grows its position error the same way. :class:`GrowingMargin` grows
the obstacle's buffers with the prediction time, ``min(cap, base + rate tau)``. The course's
choice (:data:`TRACKER_MARGIN`): ``rate = 0.3 m/s`` and ``cap = 0.3 m``. The rate is the size of
velocity error a prediction must allow for, a third of the turning scenario's 0.9 m/s velocity
change: a prediction is renewed every sample, and the tracker has learned most of a turn within
half a second, so the error that reaches the vehicle is a fraction of the full turn. The cap keeps
far nodes from closing gaps the vehicle must pass: 0.3 m is the nearest node's reach, not the
horizon's end. Notebook 11 shows the tracker's error against this margin.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

from . import _validate
from .moving import Moving, translated
from .obstacles import grown

__all__ = [
    "TRACKER_MARGIN",
    "Frozen",
    "GrowingMargin",
    "KnownMotion",
    "ObstaclePrediction",
    "PredictionName",
    "PredictionSource",
    "Sighting",
    "Tracker",
    "constant_velocity_prediction",
    "kalman_cv_predict",
    "kalman_position_update",
    "make",
    "prediction_blocks",
    "snapshot",
    "velocities",
]


@dataclass(frozen=True, eq=False)
class ObstaclePrediction:
    """Where each moving obstacle will be at the nodes 1..N, and the margin at each.

    Attributes
    ----------
    offsets : (N, n, 3) ndarray
        The predicted offset of each of the n moving obstacles at each node [m].
    margins : (N, n) ndarray
        How much its buffers grow at each node [m], >= 0.
    """

    offsets: np.ndarray
    margins: np.ndarray

    def __post_init__(self) -> None:
        offsets = np.asarray(self.offsets, dtype=float)
        margins = np.asarray(self.margins, dtype=float)
        if offsets.ndim != 3 or offsets.shape[2] != 3 or margins.shape != offsets.shape[:2]:
            raise ValueError(
                f"ObstaclePrediction needs offsets (N, n, 3) and margins (N, n), got "
                f"{offsets.shape} and {margins.shape}")
        if not (np.all(np.isfinite(offsets)) and np.all(np.isfinite(margins))
                and np.all(margins >= 0)):
            raise ValueError("ObstaclePrediction: offsets must be finite and margins finite "
                             f"and >= 0, got margins {margins.min() if margins.size else 0!r}")
        object.__setattr__(self, "offsets", offsets)
        object.__setattr__(self, "margins", margins)

    def cut(self, n: int) -> ObstaclePrediction:
        """The prediction over the first n nodes."""
        return ObstaclePrediction(self.offsets[:n], self.margins[:n])


def prediction_blocks(prediction: ObstaclePrediction | None, playout) -> dict:
    """The moving-obstacle blocks of P for :meth:`quadlab.ocp.ParameterLayout.pack`.

    An NLP without moving obstacles takes none (and refuses a prediction of some); one with them
    needs a prediction of as many, over its N nodes. ``ValueError`` otherwise.
    """
    N, n = playout.moving_margin.shape
    if prediction is None:
        if n:
            raise ValueError(f"the NLP has {n} moving obstacle(s): the reference needs their "
                             "prediction (StageReference(prediction=...), or closed_loop(..., "
                             "predictor=...))")
        return {}
    _validate.instance("reference.prediction", prediction, ObstaclePrediction)
    if prediction.margins.shape[1] != n or len(prediction.margins) < N:
        raise ValueError(f"the prediction holds {prediction.margins.shape[1]} moving "
                         f"obstacle(s) over {len(prediction.margins)} nodes; the NLP has {n} "
                         f"over {N}")
    return {"moving_offset": prediction.offsets[:N], "moving_margin": prediction.margins[:N]}


@dataclass(frozen=True)
class GrowingMargin:
    """A margin that grows with the prediction time: ``min(cap, base + rate tau)`` [m].

    Parameters
    ----------
    rate : float
        Growth [m/s], >= 0: the velocity error the prediction allows for.
    cap : float
        The largest margin [m], >= 0.
    base : float
        The margin at tau = 0 [m], >= 0.
    """

    rate: float = 0.0
    cap: float = 0.0
    base: float = 0.0

    def __post_init__(self) -> None:
        for name in ("rate", "cap", "base"):
            _validate.nonnegative(f"GrowingMargin.{name}", getattr(self, name))

    def __call__(self, tau) -> np.ndarray:
        """The margin (K,) [m] at the prediction times tau (K,) [s]."""
        return np.minimum(self.cap, self.base + self.rate * np.asarray(tau, dtype=float))


TRACKER_MARGIN = GrowingMargin(rate=0.3, cap=0.3)
"""The course's growing margin for the tracker's predictions (see the module's text)."""
NO_MARGIN = GrowingMargin()


def _moving(name: str, moving) -> tuple[Moving, ...]:
    moving = tuple(moving)
    for i, obstacle in enumerate(moving):
        _validate.instance(f"{name}.moving[{i}]", obstacle, Moving)
    return moving


def _prediction(offsets: np.ndarray, t: float, times, margin: GrowingMargin):
    """Offsets (N, n, 3) with the margins of the prediction times ``times - t``."""
    tau = np.asarray(times, dtype=float) - t
    return ObstaclePrediction(offsets, np.repeat(margin(tau)[:, None], offsets.shape[1], axis=1))


class KnownMotion:
    """The true future: each obstacle's own motion at the node times (the ideal case).

    Parameters
    ----------
    moving : sequence of Moving
    margin : GrowingMargin, optional
        Default none.
    """

    def __init__(self, moving: Sequence[Moving], margin: GrowingMargin = NO_MARGIN) -> None:
        self.moving = _moving("KnownMotion", moving)
        self.margin = _validate.instance("KnownMotion.margin", margin, GrowingMargin)

    def reset(self) -> None:
        """A new flight (nothing to forget)."""

    def __call__(self, t: float, times) -> ObstaclePrediction:
        offsets = np.stack([m.offset(times) for m in self.moving], axis=1)
        return _prediction(offsets.reshape(len(np.atleast_1d(times)), -1, 3), t, times,
                           self.margin)


@dataclass(frozen=True)
class Sighting:
    """How the obstacles are seen: their true offset plus seeded Gaussian noise.

    Parameters
    ----------
    noise_std : float
        Standard deviation of each coordinate [m], >= 0.
    seed : int
        The noise's seed, >= 0.
    """

    noise_std: float = 0.03
    seed: int = 0

    def __post_init__(self) -> None:
        _validate.nonnegative("Sighting.noise_std", self.noise_std)
        _validate.seed("Sighting.seed", self.seed)


class _Sighted:
    """A source fed with sightings: the true offsets at t, plus the sighting's noise."""

    def __init__(self, name: str, moving, sighting: Sighting, margin: GrowingMargin) -> None:
        self.moving = _moving(name, moving)
        self.sighting = _validate.instance(f"{name}.sighting", sighting, Sighting)
        self.margin = _validate.instance(f"{name}.margin", margin, GrowingMargin)
        self.reset()

    def reset(self) -> None:
        """A new flight: the noise from its seed again, and nothing seen yet."""
        self._rng = np.random.default_rng(self.sighting.seed)
        self.log: list[tuple[float, np.ndarray, np.ndarray]] = []

    def sight(self, t: float) -> np.ndarray:
        """One sighting (n, 3) [m] of every obstacle's offset at the time t."""
        true = np.array([m.offset(t)[0] for m in self.moving]).reshape(-1, 3)
        return true + self.sighting.noise_std * self._rng.standard_normal(true.shape)


class Frozen(_Sighted):
    """The obstacle where it was last seen, held there over the whole horizon.

    Parameters
    ----------
    moving : sequence of Moving
    sighting : Sighting, optional
        Default: 3 cm of noise, seed 0.
    margin : GrowingMargin, optional
        Default none.
    """

    def __init__(self, moving: Sequence[Moving], sighting: Sighting = Sighting(),
                 margin: GrowingMargin = NO_MARGIN) -> None:
        super().__init__("Frozen", moving, sighting, margin)

    def __call__(self, t: float, times) -> ObstaclePrediction:
        seen = self.sight(t)
        self.log.append((t, seen, seen))
        times = np.atleast_1d(np.asarray(times, dtype=float))
        return _prediction(np.broadcast_to(seen, (len(times), *seen.shape)).copy(), t, times,
                           self.margin)


class Tracker(_Sighted):
    """A constant-velocity Kalman filter per obstacle, on its offset and velocity [p; v] (6,).

    Between sightings the state moves at constant velocity, driven by a white acceleration of
    spectral density ``accel_std^2`` (the discrete white-noise-acceleration model); a sighting
    measures p with the sighting's noise. The first sighting starts the filter at rest with a
    velocity standard deviation of ``velocity_std``. The prediction over the horizon is
    ``p + v tau``, with the margin of ``tau``.

    Parameters
    ----------
    moving : sequence of Moving
    sighting : Sighting, optional
        Default: 3 cm of noise, seed 0.
    accel_std : float
        Acceleration noise [m/s^2 per sqrt(s)], > 0. The default 0.5 trades the velocity's
        noise (a median error of about 0.18 m/s with 3 cm sightings at 10 Hz) against the lag
        after a turn (about 0.4 s to within 0.3 m/s of the new velocity).
    velocity_std : float
        The first estimate's velocity uncertainty [m/s], > 0 (default 1.0).
    margin : GrowingMargin, optional
        Default :data:`TRACKER_MARGIN`.

    Attributes
    ----------
    log : list of (t, sighting (n, 3), estimate (n, 6))
        Every sample's sighting and the filtered [p; v] of each obstacle.
    """

    def __init__(self, moving: Sequence[Moving], sighting: Sighting = Sighting(),
                 accel_std: float = 0.5, velocity_std: float = 1.0,
                 margin: GrowingMargin = TRACKER_MARGIN) -> None:
        self.accel_std = _validate.positive("Tracker.accel_std", accel_std)
        self.velocity_std = _validate.positive("Tracker.velocity_std", velocity_std)
        super().__init__("Tracker", moving, sighting, margin)

    def reset(self) -> None:
        """A new flight: the filters forget everything."""
        super().reset()
        self.x: np.ndarray | None = None  # (n, 6)
        self.P: np.ndarray | None = None  # (n, 6, 6)
        self.t: float | None = None

    def __call__(self, t: float, times) -> ObstaclePrediction:
        seen = self.sight(t)
        if self.x is None:
            self._start(seen)
        else:
            self.x, self.P = kalman_cv_predict(self.x, self.P, t - self.t, self.accel_std)
            self.x, self.P = kalman_position_update(self.x, self.P, seen,
                                                    self.sighting.noise_std)
        self.t = t
        self.log.append((t, seen, self.x.copy()))
        return _prediction(constant_velocity_prediction(self.x, t, times), t, times,
                           self.margin)

    def _start(self, seen: np.ndarray) -> None:
        n = len(seen)
        self.x = np.hstack([seen, np.zeros((n, 3))])
        var = np.r_[np.full(3, max(self.sighting.noise_std, 1e-3) ** 2),
                    np.full(3, self.velocity_std**2)]
        self.P = np.tile(np.diag(var), (n, 1, 1))


def constant_velocity_prediction(x: np.ndarray, t: float, times) -> np.ndarray:
    """Where obstacles at [p; v] (n, 6) at the time t [s] will be at the times (N,) [s], moving
    on at constant velocity: ``p + v (times - t)``, (N, n, 3) [m]."""
    tau = np.atleast_1d(np.asarray(times, dtype=float)) - t
    x = np.atleast_2d(np.asarray(x, dtype=float))
    return x[None, :, :3] + tau[:, None, None] * x[None, :, 3:]


def kalman_cv_predict(x: np.ndarray, P: np.ndarray, dt: float, accel_std: float):
    """The constant-velocity Kalman predict step over dt [s] of n filters.

    ``x <- F x``, ``P <- F P F' + Q`` with ``F = [[I, dt I], [0, I]]`` and the white-noise
    acceleration ``Q = q [[dt^3/3 I, dt^2/2 I], [dt^2/2 I, dt I]]``, ``q = accel_std^2``.

    Parameters
    ----------
    x : (n, 6) ndarray
        [p; v] of each filter [m, m/s].
    P : (n, 6, 6) ndarray
    dt : float
    accel_std : float

    Returns
    -------
    x, P : (n, 6) and (n, 6, 6) ndarray
    """
    eye = np.eye(3)
    F = np.block([[eye, dt * eye], [np.zeros((3, 3)), eye]])
    q = accel_std**2
    Q = q * np.block([[dt**3 / 3 * eye, dt**2 / 2 * eye], [dt**2 / 2 * eye, dt * eye]])
    return x @ F.T, F @ P @ F.T + Q


def kalman_position_update(x: np.ndarray, P: np.ndarray, z: np.ndarray, noise_std: float):
    """The Kalman update of n constant-velocity filters with a position sighting z (n, 3) [m].

    ``H = [I 0]``, ``R = noise_std^2 I``; the Joseph form keeps P symmetric.
    """
    H = np.hstack([np.eye(3), np.zeros((3, 3))])
    R = max(noise_std, 1e-3) ** 2 * np.eye(3)
    S = H @ P @ H.T + R
    K = P @ H.T @ np.linalg.inv(S)
    x = x + np.einsum("nij,nj->ni", K, z - x[:, :3])
    IKH = np.eye(6) - K @ H
    return x, IKH @ P @ np.transpose(IKH, (0, 2, 1)) + K @ R @ np.transpose(K, (0, 2, 1))


PredictionSource = KnownMotion | Tracker | Frozen
"""The prediction sources the course offers."""

PredictionName = Literal["known", "tracker", "frozen"]
"""The prediction sources by name, the ideal first."""


def make(name: str, moving: Sequence[Moving], sighting: Sighting = Sighting()):
    """The prediction source of this name for these moving obstacles (None for none), with
    its default margin: none for the known motion and the frozen obstacle,
    :data:`TRACKER_MARGIN` for the tracker."""
    name = _validate.choice("prediction", name, PredictionName)
    if not tuple(moving):
        return None
    if name == "known":
        return KnownMotion(moving)
    if name == "frozen":
        return Frozen(moving, sighting)
    return Tracker(moving, sighting)


def snapshot(obstacles, prediction: ObstaclePrediction | None, node: int = 0) -> tuple:
    """Static obstacles for a law that knows no prediction: the static ones as they are, each
    moving one where the prediction puts it at row ``node`` (node ``node + 1``), grown by its
    margin there (where it stands at t = 0 without a prediction)."""
    out, m = [], 0
    for obstacle in obstacles:
        if not isinstance(obstacle, Moving):
            out.append(obstacle)
            continue
        if prediction is None:
            out.append(obstacle.shape)
        else:
            out.append(_grown_by(translated(obstacle.shape, prediction.offsets[node, m]),
                                 float(prediction.margins[node, m])))
        m += 1
    return tuple(out)


def _grown_by(obstacle, margin: float):
    return grown(obstacle, margin, margin) if margin > 0 else obstacle


def velocities(obstacles, prediction: ObstaclePrediction | None, dt: float) -> np.ndarray:
    """Each obstacle's velocity (n, 3) [m/s] by the prediction: 0 for a static one, the change
    of a moving one's offset from node 1 to node 2 over their spacing ``dt`` [s] (0 without a
    prediction or with one node)."""
    obstacles = tuple(obstacles)
    out, m = np.zeros((len(obstacles), 3)), 0
    for i, obstacle in enumerate(obstacles):
        if not isinstance(obstacle, Moving):
            continue
        if prediction is not None and len(prediction.offsets) > 1:
            out[i] = (prediction.offsets[1, m] - prediction.offsets[0, m]) / dt
        m += 1
    return out
