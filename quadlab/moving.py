"""Moving obstacles: a cylinder or a box carried along a motion.

A :class:`Moving` obstacle is a static shape (:class:`~quadlab.obstacles.Cylinder` or
:class:`~quadlab.obstacles.Box`, at its position at t = 0) and a motion that says how far it has
been carried at time t: its **offset** o(t) (3,) [m], with o(0) = 0. The shape never turns or
grows, so the obstacle at time t is the shape translated by o(t), and the true clearance of a
point p at time t is the static clearance of p - o(t):

    clearance(p, t) = clearance_static(p - o(t), shape)

The motions:

- :class:`ConstantVelocity`: ``o(t) = v t``;
- :class:`Waypoints`: a path through offsets at given times (a time law), straight between
  them, at rest before the first time and after the last;
- :class:`Circle`: round a circle in the horizontal plane at a constant angular rate;
- :class:`Turn`: one velocity up to a time, another after it (a constant-velocity prediction
  made before the turn errs after it).

The NLP sees a moving obstacle through its predicted offsets at the horizon's nodes, which are
parameters (:mod:`quadlab.prediction`, :mod:`quadlab.ocp`): a new prediction never rebuilds the
solver.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from . import _validate
from .obstacles import Box, Cylinder, Obstacle, clearance

__all__ = [
    "Circle",
    "ConstantVelocity",
    "Motion",
    "Moving",
    "Turn",
    "Waypoints",
    "min_clearance_moving",
    "split",
]


def _times(t) -> np.ndarray:
    t = np.atleast_1d(np.asarray(t, dtype=float))
    if t.ndim != 1 or not np.all(np.isfinite(t)):
        raise ValueError(f"t must be finite times (K,) [s], got {t!r}")
    return t


def _vec3(name: str, value) -> tuple:
    return tuple(_validate.vector(name, value, 3).tolist())


@dataclass(frozen=True)
class ConstantVelocity:
    """``o(t) = v t``: a straight line at a constant velocity.

    Parameters
    ----------
    velocity : (3,) tuple of float
        World-frame velocity [m/s].
    """

    velocity: tuple = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        object.__setattr__(self, "velocity", _vec3("ConstantVelocity.velocity", self.velocity))

    def offset(self, t) -> np.ndarray:
        """The offsets (K, 3) [m] at the times t (K,) [s]."""
        return _times(t)[:, None] * np.asarray(self.velocity)[None, :]

    def velocity_at(self, t) -> np.ndarray:
        """The velocities (K, 3) [m/s] at the times t (K,) [s]."""
        return np.tile(np.asarray(self.velocity), (len(_times(t)), 1))


@dataclass(frozen=True)
class Turn:
    """One constant velocity up to ``t_turn``, another after it.

    Parameters
    ----------
    before, after : (3,) tuple of float
        The velocities before and after the turn [m/s].
    t_turn : float
        When it turns [s], >= 0.
    """

    before: tuple = (0.0, 0.0, 0.0)
    after: tuple = (0.0, 0.0, 0.0)
    t_turn: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "before", _vec3("Turn.before", self.before))
        object.__setattr__(self, "after", _vec3("Turn.after", self.after))
        object.__setattr__(self, "t_turn", _validate.nonnegative("Turn.t_turn", self.t_turn))

    def offset(self, t) -> np.ndarray:
        """The offsets (K, 3) [m] at the times t (K,) [s]."""
        t = _times(t)[:, None]
        t1 = np.minimum(t, self.t_turn)
        return t1 * np.asarray(self.before) + np.maximum(t - self.t_turn, 0.0) * np.asarray(
            self.after)

    def velocity_at(self, t) -> np.ndarray:
        """The velocities (K, 3) [m/s] at the times t (K,) [s] (the new one from t_turn on)."""
        t = _times(t)[:, None]
        return np.where(t < self.t_turn, np.asarray(self.before), np.asarray(self.after))


@dataclass(frozen=True)
class Waypoints:
    """A path through offsets at given times, straight and at constant speed between them.

    Parameters
    ----------
    points : (P, 3) tuple of tuples
        The offsets [m] the obstacle passes; the first must be (0, 0, 0).
    times : (P,) tuple of float
        When it is at each [s], strictly increasing, the first >= 0. Before the first time it
        waits at the first point, after the last at the last.
    """

    points: tuple
    times: tuple

    def __post_init__(self) -> None:
        pts = np.asarray(_validate.vector("Waypoints.points", np.ravel(self.points)),
                         dtype=float)
        if pts.size % 3 or pts.size < 6:
            raise ValueError(f"Waypoints.points must be (P, 3) with P >= 2, got {self.points!r}")
        pts = pts.reshape(-1, 3)
        times = _validate.vector("Waypoints.times", self.times, len(pts))
        if np.any(np.diff(times) <= 0) or times[0] < 0:
            raise ValueError(f"Waypoints.times must increase from >= 0, got {self.times!r}")
        if np.any(pts[0] != 0):
            raise ValueError(f"Waypoints.points[0] must be (0, 0, 0), got {pts[0].tolist()}")
        object.__setattr__(self, "points", tuple(map(tuple, pts.tolist())))
        object.__setattr__(self, "times", tuple(times.tolist()))

    def offset(self, t) -> np.ndarray:
        """The offsets (K, 3) [m] at the times t (K,) [s]."""
        t, pts = _times(t), np.asarray(self.points)
        return np.stack([np.interp(t, self.times, pts[:, i]) for i in range(3)], axis=1)

    def velocity_at(self, t) -> np.ndarray:
        """The velocities (K, 3) [m/s] at the times t (K,) [s] (0 outside the path's times)."""
        t, pts, times = _times(t), np.asarray(self.points), np.asarray(self.times)
        legs = np.diff(pts, axis=0) / np.diff(times)[:, None]
        leg = np.searchsorted(times, t, side="right") - 1
        on = (leg >= 0) & (leg < len(legs))
        out = np.zeros((len(t), 3))
        out[on] = legs[leg[on]]
        return out


@dataclass(frozen=True)
class Circle:
    """Round a horizontal circle at a constant angular rate, from the angle ``phase``.

    ``o(t) = R (cos(w t + phase) - cos(phase), sin(w t + phase) - sin(phase), 0)``, with
    ``w = 2 pi / period`` (counter-clockwise seen from above for a positive period).

    Parameters
    ----------
    radius : float
        [m], > 0.
    period : float
        Time of one lap [s], non-zero; negative runs clockwise.
    phase : float
        Where on the circle the obstacle starts [rad] (0: on the circle's +x side).
    """

    radius: float
    period: float
    phase: float = 0.0

    def __post_init__(self) -> None:
        _validate.positive("Circle.radius", self.radius)
        if not (_validate.real("Circle.period", self.period) != 0):
            raise ValueError(f"Circle.period must be non-zero, got {self.period!r}")
        _validate.real("Circle.phase", self.phase)

    def offset(self, t) -> np.ndarray:
        """The offsets (K, 3) [m] at the times t (K,) [s]."""
        angle = 2 * np.pi / self.period * _times(t) + self.phase
        return self.radius * np.stack([np.cos(angle) - np.cos(self.phase),
                                       np.sin(angle) - np.sin(self.phase),
                                       np.zeros_like(angle)], axis=1)

    def velocity_at(self, t) -> np.ndarray:
        """The velocities (K, 3) [m/s] at the times t (K,) [s]."""
        w = 2 * np.pi / self.period
        angle = w * _times(t) + self.phase
        return self.radius * w * np.stack([-np.sin(angle), np.cos(angle),
                                           np.zeros_like(angle)], axis=1)


Motion = ConstantVelocity | Turn | Waypoints | Circle


@dataclass(frozen=True)
class Moving:
    """An obstacle carried along a motion: ``shape`` translated by ``motion.offset(t)``.

    Parameters
    ----------
    shape : Cylinder or Box
        The obstacle at t = 0.
    motion : ConstantVelocity, Turn, Waypoints or Circle
    name : str
        A label for plots and tables.
    """

    shape: Obstacle
    motion: Motion
    name: str = ""

    def __post_init__(self) -> None:
        _validate.instance("Moving.shape", self.shape, (Cylinder, Box))
        _validate.instance("Moving.motion", self.motion, (ConstantVelocity, Turn, Waypoints,
                                                          Circle))

    def offset(self, t) -> np.ndarray:
        """Where it has been carried (K, 3) [m] at the times t (K,) [s]."""
        return self.motion.offset(t)

    def velocity(self, t) -> np.ndarray:
        """Its velocity (K, 3) [m/s] at the times t (K,) [s]."""
        return self.motion.velocity_at(t)

    def at(self, t: float) -> Obstacle:
        """The static obstacle it is at the time t [s]."""
        return translated(self.shape, self.offset(t)[0])

    def clearance(self, points, t) -> np.ndarray:
        """True signed distance (K,) [m] of the points (K, 3) at the times t (K,) (or one
        time for all) to the obstacle where it is at each time."""
        pts = np.atleast_2d(np.asarray(points, dtype=float))
        t = _times(t)
        if len(t) not in (1, len(pts)):
            raise ValueError(f"t must have one time or one per point ({len(pts)}), got {len(t)}")
        return clearance(pts - self.offset(t), self.shape)


def translated(obstacle: Obstacle, offset) -> Obstacle:
    """The obstacle moved by ``offset`` (3,) [m]."""
    dx, dy, dz = (float(v) for v in offset)
    if isinstance(obstacle, Cylinder):
        return Cylinder(obstacle.cx + dx, obstacle.cy + dy, obstacle.r, obstacle.z_min + dz,
                        obstacle.z_max + dz)
    return Box(obstacle.x_min + dx, obstacle.x_max + dx, obstacle.y_min + dy,
               obstacle.y_max + dy, obstacle.z_min + dz, obstacle.z_max + dz)


def split(obstacles: Iterable) -> tuple[tuple[Obstacle, ...], tuple[Moving, ...]]:
    """The static obstacles and the moving ones of a mixed collection, each in its order."""
    obstacles = tuple(obstacles)
    return (tuple(o for o in obstacles if not isinstance(o, Moving)),
            tuple(o for o in obstacles if isinstance(o, Moving)))


def min_clearance_moving(points, t, moving: Iterable[Moving]) -> np.ndarray:
    """Per point (K, 3) at its time t (K,), the smallest true clearance to the moving
    obstacles where each truly is (+inf for none)."""
    pts = np.atleast_2d(np.asarray(points, dtype=float))
    out = np.full(len(pts), np.inf)
    for obstacle in moving:
        out = np.minimum(out, obstacle.clearance(pts, t))
    return out
