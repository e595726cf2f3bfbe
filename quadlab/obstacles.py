"""Static obstacles: vertical cylinders and boxes.

Each obstacle gives two things:

- a smooth NLP constraint ``h(x, y, z) >= 0`` (a CasADi expression) that keeps the vehicle
  outside the obstacle grown by the buffers, built by :func:`constraint`;
- the exact geometry for checking: :func:`clearance` is the true Euclidean signed distance to
  the solid (positive outside, negative inside), with no buffer and no smoothing.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ._validate import nonnegative, positive, real
from .params import MPCConfig

__all__ = [
    "Box",
    "Cylinder",
    "Obstacle",
    "box_sdf_constraint",
    "box_seed_constraint",
    "clearance",
    "constraint",
    "constraint_field",
    "cylinder_constraint",
    "grown",
    "min_clearance",
    "smooth_step",
]


@dataclass(frozen=True)
class Cylinder:
    """A vertical cylinder the vehicle must not enter.

    Parameters
    ----------
    cx, cy : float
        Centre of the base in the world frame [m].
    r : float
        Radius [m], > 0.
    z_min, z_max : float
        Bottom and top [m], z_min < z_max. A cylinder with z_min > 0 floats, and the vehicle
        may pass under it.
    """

    cx: float
    cy: float
    r: float
    z_min: float = 0.0
    z_max: float = 1.5

    def __post_init__(self) -> None:
        real("Cylinder.cx", self.cx)
        real("Cylinder.cy", self.cy)
        positive("Cylinder.r", self.r)
        real("Cylinder.z_min", self.z_min)
        real("Cylinder.z_max", self.z_max)
        if not self.z_min < self.z_max:
            raise ValueError(f"Cylinder needs z_min < z_max, got {self.z_min!r} >= {self.z_max!r}")

    @property
    def floating(self) -> bool:
        """True when the cylinder's bottom is above the ground."""
        return self.z_min > 0


@dataclass(frozen=True)
class Box:
    """An axis-aligned box (a wall, a block) the vehicle must not enter.

    Parameters
    ----------
    x_min, x_max, y_min, y_max, z_min, z_max : float
        Faces in the world frame [m], each min < max.
    """

    x_min: float
    x_max: float
    y_min: float
    y_max: float
    z_min: float
    z_max: float

    def __post_init__(self) -> None:
        for name in ("x_min", "x_max", "y_min", "y_max", "z_min", "z_max"):
            real(f"Box.{name}", getattr(self, name))
        for axis in "xyz":
            lo, hi = getattr(self, f"{axis}_min"), getattr(self, f"{axis}_max")
            if not lo < hi:
                raise ValueError(f"Box needs {axis}_min < {axis}_max, got {lo!r} >= {hi!r}")

    @property
    def centre(self) -> np.ndarray:
        """Centre (3,) [m]."""
        return np.array(
            [
                (self.x_min + self.x_max) / 2,
                (self.y_min + self.y_max) / 2,
                (self.z_min + self.z_max) / 2,
            ]
        )

    @property
    def half_size(self) -> np.ndarray:
        """Half extents (3,) [m]."""
        return np.array(
            [
                (self.x_max - self.x_min) / 2,
                (self.y_max - self.y_min) / 2,
                (self.z_max - self.z_min) / 2,
            ]
        )


Obstacle = Cylinder | Box


def smooth_step(u, beta: float):
    """Logistic step 1 / (1 + exp(-beta u)), written with tanh so that it never overflows."""
    return 0.5 * (1 + ca.tanh(0.5 * beta * u))


def cylinder_constraint(cyl: Cylinder, x, y, z, config: MPCConfig, grow=0.0):
    """The seed's sigmoid-switched cylinder constraint, extended to floating cylinders.

    ``h = dx^2 + dy^2 - S(z) (r + buffer_xy)^2 >= 0`` with
    ``S(z) = sigmoid(beta (z_top - z))`` and ``z_top = z_max + buffer_z``: S is 1 below the top and
    0 above it, which switches the constraint off over the cylinder. For a floating cylinder S also
    holds a second switch ``sigmoid(beta (z - z_bot))``, ``z_bot = z_min - buffer_z``, so that the
    space underneath is free. The seed used ``z_max`` without a vertical buffer and ignored
    ``z_min``. ``grow`` [m] (a number or a CasADi symbol) adds to both buffers: the growing
    margin of a moving obstacle's prediction (:mod:`quadlab.prediction`).

    Returns
    -------
    CasADi expression [m^2]
    """
    beta = config.cyl_steepness
    s = smooth_step(cyl.z_max + config.buffer_z + grow - z, beta)
    if cyl.floating:
        s = s * smooth_step(z - (cyl.z_min - config.buffer_z - grow), beta)
    dx, dy = x - cyl.cx, y - cyl.cy
    return dx**2 + dy**2 - s * (cyl.r + config.buffer_xy + grow) ** 2


def _inside_distances(box: Box, x, y, z, config: MPCConfig, grow=0.0):
    """Distances from the six buffered faces, positive on the inner side of each."""
    bxy, bz = config.buffer_xy + grow, config.buffer_z + grow
    return [
        x - (box.x_min - bxy),
        (box.x_max + bxy) - x,
        y - (box.y_min - bxy),
        (box.y_max + bxy) - y,
        z - (box.z_min - bz),
        (box.z_max + bz) - z,
    ]


def box_seed_constraint(box: Box, x, y, z, config: MPCConfig, grow=0.0):
    """The seed's smooth box: ``h = 1 - M prod_i sigmoid(beta d_i) >= 0``.

    ``d_i`` is the distance inside the i-th buffered face. Deep inside, every sigmoid is 1 and
    h = 1 - M < 0; far outside, one sigmoid is 0 and h = 1. The zero level set sits where the
    product is 1/M, which for the seed's M = 2000, beta = 10 is about ln(M)/beta = 0.76 m
    *outside* a buffered face: a keep-out margin far larger than the buffer (notebook 04).
    """
    prod = 1
    for d in _inside_distances(box, x, y, z, config, grow):
        prod = prod * smooth_step(d, config.box_beta)
    return 1 - config.box_M * prod


def box_sdf_constraint(box: Box, x, y, z, config: MPCConfig, grow=0.0):
    """A smooth signed distance to the buffered box: a log-sum-exp maximum of face distances.

    ``h = (1/kappa) log sum_i exp(kappa e_i) >= 0`` with ``e_i = -d_i`` the distance outside
    the i-th buffered face. The exact ``max_i e_i`` is zero on the buffered box's surface; the
    smooth maximum exceeds it by at most ln(6)/kappa (1.8 cm at kappa = 100, and only near edges
    and corners), so the zero level set lies within that distance inside the buffered faces. h
    is in metres and grows linearly away from the box, which keeps the NLP well scaled.
    """
    kappa = config.sdf_sharpness
    e = ca.vertcat(*[-d for d in _inside_distances(box, x, y, z, config, grow)])
    # Shifting by the max keeps exp() from overflowing; the shift cancels in value and gradient.
    m = ca.mmax(e)
    return m + ca.log(ca.sum1(ca.exp(kappa * (e - m)))) / kappa


def constraint(obstacle: Obstacle, x, y, z, config: MPCConfig, grow=0.0):
    """The smooth constraint ``h(x, y, z) >= 0`` of any obstacle, in the form the config asks,
    its buffers grown by ``grow`` [m]."""
    if isinstance(obstacle, Cylinder):
        return cylinder_constraint(obstacle, x, y, z, config, grow)
    if isinstance(obstacle, Box):
        if config.box_form == "seed":
            return box_seed_constraint(obstacle, x, y, z, config, grow)
        return box_sdf_constraint(obstacle, x, y, z, config, grow)
    raise ValueError(f"obstacle must be a Cylinder or a Box, got {type(obstacle).__name__}")


def _as_points(points) -> np.ndarray:
    pts = np.asarray(points, dtype=float)
    if pts.ndim == 1:
        pts = pts[None, :]
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"points must have shape (K, 3), got {np.shape(points)}")
    return pts


def clearance(points, obstacle: Obstacle) -> np.ndarray:
    """Exact signed Euclidean distance from points to the solid obstacle.

    Parameters
    ----------
    points : (K, 3) or (3,) array_like
        Positions [m].
    obstacle : Cylinder or Box

    Returns
    -------
    (K,) ndarray
        Distance [m]: positive outside, negative inside (minus the depth), zero on the surface.
        No buffer, no smoothing.
    """
    pts = _as_points(points)
    if isinstance(obstacle, Cylinder):
        radial = np.hypot(pts[:, 0] - obstacle.cx, pts[:, 1] - obstacle.cy) - obstacle.r
        zc = (obstacle.z_min + obstacle.z_max) / 2
        vertical = np.abs(pts[:, 2] - zc) - (obstacle.z_max - obstacle.z_min) / 2
        q = np.stack([radial, vertical], axis=1)
    elif isinstance(obstacle, Box):
        q = np.abs(pts - obstacle.centre) - obstacle.half_size
    else:
        raise ValueError(f"obstacle must be a Cylinder or a Box, got {type(obstacle).__name__}")
    outside = np.linalg.norm(np.maximum(q, 0.0), axis=1)
    inside = np.minimum(q.max(axis=1), 0.0)
    return outside + inside


def min_clearance(points, obstacles: Iterable[Obstacle]) -> np.ndarray:
    """Per point, the smallest :func:`clearance` over a set of obstacles (+inf for none)."""
    pts = _as_points(points)
    out = np.full(len(pts), np.inf)
    for obstacle in obstacles:
        out = np.minimum(out, clearance(pts, obstacle))
    return out


def grown(obstacle: Obstacle, buffer_xy: float, buffer_z: float) -> Obstacle:
    """The obstacle enlarged by the buffers [m], each >= 0: the region the NLP constraints keep
    out of."""
    nonnegative("grown: buffer_xy", buffer_xy)
    nonnegative("grown: buffer_z", buffer_z)
    if isinstance(obstacle, Cylinder):
        return Cylinder(
            obstacle.cx,
            obstacle.cy,
            obstacle.r + buffer_xy,
            obstacle.z_min - buffer_z,
            obstacle.z_max + buffer_z,
        )
    if isinstance(obstacle, Box):
        return Box(
            obstacle.x_min - buffer_xy,
            obstacle.x_max + buffer_xy,
            obstacle.y_min - buffer_xy,
            obstacle.y_max + buffer_xy,
            obstacle.z_min - buffer_z,
            obstacle.z_max + buffer_z,
        )
    raise ValueError(f"obstacle must be a Cylinder or a Box, got {type(obstacle).__name__}")


def constraint_field(obstacle: Obstacle, config: MPCConfig):
    """The smooth constraint h of one obstacle as a numpy function on grids.

    Parameters
    ----------
    obstacle : Cylinder or Box
    config : MPCConfig
        Steepness, buffers and box form.

    Returns
    -------
    callable
        ``h(px, py, pz) -> ndarray``: px, py, pz broadcast together [m]; the result has their
        broadcast shape (``h >= 0`` is allowed).
    """
    x, y, z = ca.SX.sym("x"), ca.SX.sym("y"), ca.SX.sym("z")
    f = ca.Function("h", [x, y, z], [constraint(obstacle, x, y, z, config)])

    def h(px, py, pz) -> np.ndarray:
        px, py, pz = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (px, py, pz)))
        if px.size == 0:
            return np.zeros(px.shape)
        # One mapped call evaluates the whole grid in a compiled loop.
        rows = (v.ravel()[None, :] for v in (px, py, pz))
        return np.asarray(f.map(px.size)(*rows)).reshape(px.shape)

    return h
