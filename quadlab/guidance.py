"""Global guidance: a planned path out of the NMPC's local minima, and references over the horizon.

The NMPC is local. With a 2 s horizon it sees only the stretch of the straight pull towards the
target that lies ahead, and a wall across that line is a local minimum of its cost: the vehicle
flies to the wall and hovers there, every solve successful. A longer horizon does not help, for
the minimum is one of the cost, not of the horizon. This module gives the NMPC a way round.

1. **Free space** (:func:`keep_out`): every obstacle grown by the buffers and by the real keep-out
   margin of the constraint form that the NLP uses. The seed's box keeps out ln(M - 1)/beta
   (0.76 m) beyond its buffered faces (notebook 04); the sdf box and the cylinders keep out their
   buffered shape. The planner keeps a further ``margin`` from that, and flies above a floor.
2. **A global planner** (:func:`plan_path`): the shortest path on a 26-connected occupancy grid,
   searched with :func:`scipy.sparse.csgraph.dijkstra`, then shortened by line-of-sight
   shortcuts (:func:`shortcut`) checked with the exact clearance
   :func:`quadlab.obstacles.min_clearance`. It is
   deterministic, bounded in time (the grid is capped in size), and says so when no path exists.
3. **A time law** (:func:`trapezoid`, :class:`TimeLaw`): arc length over time with a
   trapezoidal speed profile: accelerate, cruise, brake to rest at the end, within the speed
   bound of the state bounds and an acceleration that the tilt bound allows.
4. **A reference that advances with progress** (:class:`PathGuide`): at each sample the vehicle
   is projected onto the path (arc length s*), and node k of the horizon gets the path's state
   at the time law's t(s*) + k dt. A vehicle held back is never chased by a runaway reference.
   The guide replans when the vehicle strays more than ``replan_distance`` from the path.
5. **Tracking** (:class:`Trajectory`, :func:`figure_eight`, :class:`TrackingGuide`): a reference
   given as a function of time, such as a figure-eight, flown by the same stage-wise NLP.

Why a grid and scipy
--------------------
The obstacles here are few and axis-aligned, and the free space is a box a few metres wide: an
occupancy grid of 0.2 m holds it in 20 000-60 000 nodes. ``scipy.sparse.csgraph`` (already a
dependency) finds the shortest path on it in tens of milliseconds, exactly and
deterministically, with no random seeds to manage and no extra binary wheels to install. It also
reports "no path" exactly (an infinite distance), where a sampling planner such as OMPL's RRT*
can only give up after a time limit. A geodesic distance field (scikit-fmm) would give smoother
paths, but the line-of-sight shortcuts already remove the grid's staircase.

Every stage reference carries the estimator's target correction: the steady tilt and thrust that
hold the vehicle under the estimated force d, plus the path's own acceleration as a
feedforward (:func:`quadlab.estimation.steady_target` of the force ``d - m a``).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from . import _validate
from .dynamics import PHI, POS, PSI, THETA, VEL, P, Q, Z, hover_state
from .estimation import steady_target
from .grid import node_offsets
from .obstacles import Box, Cylinder, Obstacle, grown, min_clearance
from .ocp import StageReference
from .params import MPCConfig, QuadParams
from .references import CorrectedTarget
from .scenarios import Scenario, segment_hits
from .sizes import N_INPUTS, N_STATES

__all__ = [
    "GuidanceConfig",
    "GuidanceMode",
    "PathGuide",
    "PlannedPath",
    "TimeLaw",
    "TrackingGuide",
    "Trajectory",
    "figure_eight",
    "figure_eight_scenario",
    "guide",
    "keep_out",
    "keep_out_margin",
    "needs_guidance",
    "plan_path",
    "shortcut",
    "tracking_error",
    "trapezoid",
]

GuidanceMode = Literal["auto", "always"]
"""``"auto"``: plan when the straight line to the target crosses the keep-out region;
``"always"``: plan every flight."""


@dataclass(frozen=True)
class GuidanceConfig:
    """Settings of the planner and of the path reference.

    Parameters
    ----------
    resolution : float
        Grid spacing [m], > 0. The grid is coarsened (deterministically) when the space would
        need more than ``max_nodes`` nodes.
    margin : float
        Clearance the path keeps from the keep-out region [m], >= 0. Grid edges stay clear
        when it is at least resolution * sqrt(3) / 2.
    floor : float
        Lowest height of the grid [m], > 0; the path leaves the start and reaches the target
        in straight lines, whatever their heights.
    pad : float
        Room around the start, the target and the obstacles that the grid covers [m], > 0.
    cruise : float
        Speed of the reference along the path [m/s], > 0; capped at the smallest velocity
        bound (2 m/s per axis by default). The default 1.5 m/s leaves the NMPC a quarter of
        the bound to catch up with.
    accel_share : float
        Share of the tilt bound's acceleration g tan(theta_max) that the time law may use,
        in (0, 1]. The default 0.2 (1.96 m/s^2, a tilt of 11 degrees) keeps the reference
        gentle enough for the NMPC's default weights to follow closely.
    replan_distance : float
        Distance from the path beyond which the guide plans again from where the vehicle is
        [m], > 0.
    lead : float
        How far along the path the reference may run ahead of the vehicle [m], >= 0: the
        reference's time runs on with the clock, but never to a point more than ``lead``
        ahead of the vehicle's projection, nor behind it.
    max_nodes : int
        Largest grid, >= 1000 nodes: it bounds the planner's time.
    """

    resolution: float = 0.2
    margin: float = 0.25
    floor: float = 0.3
    pad: float = 1.0
    cruise: float = 1.5
    accel_share: float = 0.2
    replan_distance: float = 1.0
    lead: float = 0.3
    max_nodes: int = 200_000

    def __post_init__(self) -> None:
        for name in ("resolution", "floor", "pad", "cruise", "replan_distance"):
            _validate.positive(f"GuidanceConfig.{name}", getattr(self, name))
        _validate.nonnegative("GuidanceConfig.margin", self.margin)
        _validate.nonnegative("GuidanceConfig.lead", self.lead)
        share = _validate.positive("GuidanceConfig.accel_share", self.accel_share)
        if share > 1:
            raise ValueError(f"GuidanceConfig.accel_share must be <= 1, got {share!r}")
        _validate.integer("GuidanceConfig.max_nodes", self.max_nodes, minimum=1000)

    def speed(self, config: MPCConfig) -> float:
        """The reference's cruise speed [m/s]: ``cruise``, or the smallest velocity bound of
        ``config`` if that is lower (the speed along any direction then keeps every bound)."""
        bound = min(min(-v for v in config.state_lower[VEL]), min(config.state_upper[VEL]))
        return min(self.cruise, bound)

    def accel(self, config: MPCConfig, params: QuadParams | None = None) -> float:
        """The time law's acceleration [m/s^2]: a share of g tan(theta_max)."""
        g = (QuadParams() if params is None else params).g
        tilt = min(config.state_upper[THETA], -config.state_lower[THETA])
        return self.accel_share * g * math.tan(tilt)


# -- free space -----------------------------------------------------------------------------------


def keep_out_margin(obstacle: Obstacle, config: MPCConfig) -> float:
    """How far beyond its buffered faces the NLP constraint of ``obstacle`` keeps the vehicle [m].

    The seed box ``1 - M prod sigmoid(beta d_i) >= 0`` reaches zero where one face's sigmoid is
    1/M, at ln(M - 1)/beta outside that face (0.76 m for the seed's M = 2000, beta = 10). The
    sdf box's zero level lies within the buffered box, and the cylinder's on its buffered
    radius: 0 for both.
    """
    if isinstance(obstacle, Box) and config.box_form == "seed":
        return math.log(config.box_M - 1) / config.box_beta
    return 0.0


def keep_out(obstacles: Iterable[Obstacle], config: MPCConfig | None = None) -> tuple:
    """The obstacles grown by the buffers and by their keep-out margins: the region the NLP's
    constraints keep the vehicle out of."""
    config = MPCConfig() if config is None else config
    out = []
    for obs in obstacles:
        extra = keep_out_margin(obs, config)
        out.append(grown(obs, config.buffer_xy + extra, config.buffer_z + extra))
    return tuple(out)


def needs_guidance(scenario: Scenario, config: MPCConfig | None = None) -> bool:
    """Whether the straight segment from start to target crosses the keep-out region."""
    a, b = scenario.start[POS], scenario.target[POS]
    return bool(segment_hits(a, b, keep_out(scenario.obstacles, config)))


# -- the planner ----------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class PlannedPath:
    """A collision-free path from start to target, or the report that there is none.

    Attributes
    ----------
    points : (P, 3) ndarray
        The shortened path's vertices [m], start first and target last; the straight segment
        from start to target when ``reachable`` is False.
    reachable : bool
        False when no path exists in the free space.
    message : str
        What the planner found ("a path of 9.2 m", or why there is none).
    grid_points : (G, 3) ndarray
        The grid path before shortening [m] (empty when unreachable).
    plan_time : float
        Wall time of the planning [s].
    resolution : float
        The grid spacing used [m].
    """

    points: np.ndarray
    reachable: bool
    message: str
    grid_points: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    plan_time: float = 0.0
    resolution: float = 0.0

    @property
    def arc_length(self) -> np.ndarray:
        """Arc length (P,) [m] at each vertex, 0 at the start."""
        steps = np.linalg.norm(np.diff(self.points, axis=0), axis=1)
        return np.concatenate([[0.0], np.cumsum(steps)])

    @property
    def length(self) -> float:
        """Length of the path [m]."""
        return float(self.arc_length[-1])

    def at(self, arc) -> np.ndarray:
        """Positions (K, 3) [m] at the arc lengths (K,) [m], clipped to the path."""
        arc = np.clip(np.atleast_1d(np.asarray(arc, dtype=float)), 0.0, self.length)
        return _along(self.points, self.arc_length, arc)[0]


@dataclass(frozen=True, eq=False)
class _Grid:
    """An occupancy grid: node (i, j, k) sits at lo + (i, j, k) h."""

    lo: np.ndarray
    h: float
    shape: tuple[int, int, int]
    free: np.ndarray  # (nx, ny, nz) bool

    def point(self, index) -> np.ndarray:
        """Positions (K, 3) of flat node indices (K,)."""
        ijk = np.stack(np.unravel_index(np.asarray(index), self.shape), axis=-1)
        return self.lo + self.h * ijk


def _grid(points: np.ndarray, keep: tuple, settings: GuidanceConfig, config: MPCConfig) -> _Grid:
    """The occupancy grid over the box that holds the points, the obstacles and some room."""
    corners = [points]
    for obs in keep:
        if isinstance(obs, Cylinder):
            corners.append([[obs.cx - obs.r, obs.cy - obs.r, obs.z_min],
                            [obs.cx + obs.r, obs.cy + obs.r, obs.z_max]])
        else:
            corners.append([[obs.x_min, obs.y_min, obs.z_min], [obs.x_max, obs.y_max, obs.z_max]])
    corners = np.concatenate([np.asarray(c, dtype=float) for c in corners])
    room = settings.pad + settings.margin
    lo = np.maximum(corners.min(axis=0) - room, np.asarray(config.state_lower[:3]))
    hi = np.minimum(corners.max(axis=0) + room, np.asarray(config.state_upper[:3]))
    lo[Z] = settings.floor
    # The state bound on z is soft; stay a margin below it.
    hi[Z] = max(min(hi[Z], config.state_upper[Z] - settings.margin - settings.floor),
                lo[Z] + settings.resolution)
    h = max(settings.resolution, float(np.prod(hi - lo) / settings.max_nodes) ** (1 / 3))
    shape = tuple(int(n) for n in np.floor((hi - lo) / h + 1e-9).astype(int) + 1)
    axes = [lo[i] + h * np.arange(shape[i]) for i in range(3)]
    nodes = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    free = (min_clearance(nodes, keep) > settings.margin).reshape(shape)
    return _Grid(lo, h, shape, free)


def _offsets() -> np.ndarray:
    """The 13 neighbour offsets that, with their opposites, make the 26-neighbourhood."""
    steps = [(i, j, k) for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1)]
    return np.array([s for s in steps if s > (0, 0, 0)])


def _graph(grid: _Grid) -> csr_matrix:
    """The free nodes' 26-connected graph, each edge weighted by its length [m]."""
    n = int(np.prod(grid.shape))
    index = np.arange(n).reshape(grid.shape)
    rows, cols, weights = [], [], []
    for off in _offsets():
        src = tuple(slice(max(0, -o), s - max(0, o)) for o, s in zip(off, grid.shape, strict=True))
        dst = tuple(slice(max(0, o), s - max(0, -o)) for o, s in zip(off, grid.shape, strict=True))
        both = grid.free[src] & grid.free[dst]
        rows.append(index[src][both])
        cols.append(index[dst][both])
        weights.append(np.full(int(both.sum()), grid.h * float(np.linalg.norm(off))))
    rows, cols, weights = (np.concatenate(v) for v in (rows, cols, weights))
    return csr_matrix((weights, (rows, cols)), shape=(n, n))


def _visible(a: np.ndarray, b: np.ndarray, keep: tuple, margin: float, step: float) -> bool:
    """Whether the segment a-b keeps ``margin`` from the keep-out region, or, where an end is
    nearer than that, at least that end's clearance; sampled every ``step`` metres with the
    exact clearance. (A vehicle pressed against a constraint, at or just inside the keep-out
    surface, may leave it, but never go deeper.)"""
    ends = min_clearance(np.stack([a, b]), keep)
    need = min(margin, float(ends.min()))
    n = max(2, math.ceil(float(np.linalg.norm(b - a)) / step) + 1)
    pts = a + np.linspace(0.0, 1.0, n)[:, None] * (b - a)
    return bool(np.min(min_clearance(pts, keep)) >= need - 0.5 * step)


def _connect(point: np.ndarray, grid: _Grid, keep: tuple, settings: GuidanceConfig) -> int | None:
    """The nearest free node that the point sees in a straight line, or None."""
    free = np.flatnonzero(grid.free)
    if free.size == 0:
        return None
    nodes = grid.point(free)
    order = np.argsort(np.linalg.norm(nodes - point, axis=1), kind="stable")[:200]
    for i in order:
        if _visible(point, nodes[i], keep, settings.margin, 0.25 * grid.h):
            return int(free[i])
    return None


def shortcut(points, visible: Callable[[np.ndarray, np.ndarray], bool]) -> np.ndarray:
    """Line-of-sight shortening of a polyline: from each kept vertex, jump to the farthest
    later vertex it sees.

    Parameters
    ----------
    points : (P, 3) array_like
        The path's vertices, start first; each one sees the next.
    visible : callable
        ``visible(a, b) -> bool``: whether the straight segment from a to b is free.

    Returns
    -------
    (K, 3) ndarray
        The kept vertices, the first and the last among them, in order.
    """
    points = np.asarray(points, dtype=float)
    kept, i = [0], 0
    while i < len(points) - 1:
        j = len(points) - 1
        while j > i + 1 and not visible(points[i], points[j]):
            j -= 1
        kept.append(j)
        i = j
    return points[kept]


def plan_path(
    start,
    target,
    obstacles: Iterable[Obstacle],
    config: MPCConfig | None = None,
    settings: GuidanceConfig | None = None,
) -> PlannedPath:
    """The shortest collision-free path from start to target, shortened by line of sight.

    Parameters
    ----------
    start, target : (3,) array_like
        Positions [m].
    obstacles : iterable of Cylinder or Box
        As the NMPC sees them; grown here by :func:`keep_out` for ``config``.
    config : MPCConfig, optional
        The NMPC's buffers, box form and state bounds. Default ``MPCConfig()``.
    settings : GuidanceConfig, optional

    Returns
    -------
    PlannedPath
        ``reachable`` False, with a message that names the start or the target, when either
        cannot reach the grid's free space or no path joins them. Never hangs: the grid has at
        most ``settings.max_nodes`` nodes.
    """
    t0 = time.perf_counter()
    a, b = _validate.vector("start", start, 3), _validate.vector("target", target, 3)
    config = MPCConfig() if config is None else _validate.instance("config", config, MPCConfig)
    settings = GuidanceConfig() if settings is None else settings
    keep = keep_out(obstacles, config)
    grid = _grid(np.stack([a, b]), keep, settings, config)

    def failed(message: str) -> PlannedPath:
        return PlannedPath(np.stack([a, b]), False, message, plan_time=time.perf_counter() - t0,
                           resolution=grid.h)

    ends = [_connect(p, grid, keep, settings) for p in (a, b)]
    for name, p, node in (("start", a, ends[0]), ("target", b, ends[1])):
        if node is None:
            return failed(f"no path: the {name} {p.round(3).tolist()} sees no free space")
    dist, pred = dijkstra(_graph(grid), directed=False, indices=ends[0], return_predecessors=True)
    if not np.isfinite(dist[ends[1]]):
        return failed(f"no path from the start {a.round(3).tolist()} to the target "
                      f"{b.round(3).tolist()} through the free space")
    chain = [ends[1]]
    while chain[-1] != ends[0]:
        chain.append(int(pred[chain[-1]]))
    nodes = grid.point(chain[::-1])
    raw = np.concatenate([a[None], nodes, b[None]])
    points = shortcut(raw, lambda p, q: _visible(p, q, keep, settings.margin, 0.25 * grid.h))
    length = float(np.sum(np.linalg.norm(np.diff(points, axis=0), axis=1)))
    return PlannedPath(points, True, f"a path of {length:.2f} m", nodes,
                       time.perf_counter() - t0, grid.h)


# -- the time law ---------------------------------------------------------------------------------


def trapezoid(t, length: float, speed: float, accel: float, v0: float = 0.0):
    """Arc length and speed over time along a path of ``length``: a trapezoidal speed profile.

    From ``v0`` the speed rises at ``accel`` to ``speed`` (or to the highest speed from which
    the vehicle can still brake in time, on a short path), holds, and falls at ``accel`` to rest
    at the end of the path; past the end the vehicle rests there.

    Parameters
    ----------
    t : float or (K,) array_like
        Times [s] from the start of the path.
    length : float
        Path length [m], >= 0.
    speed, accel : float
        Cruise speed [m/s] and acceleration [m/s^2], > 0.
    v0 : float
        Speed at t = 0 [m/s], >= 0; capped at the speed from which the path's end can still be
        reached braking at ``accel``.

    Returns
    -------
    s, v, a : ndarray, shaped like ``t``
        Arc length [m], speed [m/s] and acceleration along the path [m/s^2].
    """
    t = np.maximum(np.asarray(t, dtype=float), 0.0)
    if length < 1e-9:
        # A path below a nanometre is its end (its peak speed would underflow).
        zero = np.zeros_like(t)
        return np.where(t > 0, length, 0.0), zero, zero
    v0 = min(v0, speed, math.sqrt(2 * accel * length))
    # The peak: cruise, or where the rising and the braking branches meet.
    vp = min(speed, math.sqrt((2 * accel * length + v0**2) / 2))
    t1 = max((vp - v0) / accel, 0.0)
    d1 = max((vp**2 - v0**2) / (2 * accel), 0.0)
    d3 = vp**2 / (2 * accel)
    t2 = max((length - d1 - d3) / vp, 0.0) if vp > 0 else 0.0
    tb = np.clip(t - t1 - t2, 0.0, vp / accel)  # time spent braking
    rising = t < t1
    s = np.where(rising, v0 * t + 0.5 * accel * t**2, d1 + vp * np.clip(t - t1, 0.0, t2))
    s = np.where(rising, s, s + vp * tb - 0.5 * accel * tb**2)
    v = np.where(rising, v0 + accel * t, np.where(t < t1 + t2, vp, vp - accel * tb))
    # Braking while the speed is still positive; at rest (the end, to rounding) no more.
    braking = (t >= t1 + t2) & (v > 1e-9 * max(speed, 1.0))
    a = np.where(rising, accel, np.where(braking, -accel, 0.0))
    done = (t >= t1 + t2 + vp / accel) & ~rising
    return np.where(done, length, s), np.where(done, 0.0, v), a


@dataclass(frozen=True)
class TimeLaw:
    """The trapezoidal time law along one path: :func:`trapezoid` and its inverse.

    Parameters
    ----------
    length : float
        Path length [m].
    speed, accel : float
        Cruise speed [m/s] and acceleration [m/s^2].
    v0 : float
        Speed at the start [m/s].
    """

    length: float
    speed: float
    accel: float
    v0: float = 0.0

    def __call__(self, t):
        """Arc length, speed and acceleration at the times t [s] (see :func:`trapezoid`)."""
        return trapezoid(t, self.length, self.speed, self.accel, self.v0)

    @property
    def duration(self) -> float:
        """The time to the end of the path, at rest [s]."""
        return float(self._table()[0][-1])

    def time_at(self, s) -> np.ndarray:
        """The time [s] at which the law reaches the arc lengths s [m] (clipped to the path)."""
        times, arcs = self._table()
        return np.interp(np.clip(s, 0.0, self.length), arcs, times)

    def _table(self) -> tuple[np.ndarray, np.ndarray]:
        # The law is monotone in t; a fine table inverts it (the phases' closed forms would
        # need their own case analysis).
        v0 = min(self.v0, self.speed, math.sqrt(2 * self.accel * self.length))
        vp = min(self.speed, math.sqrt((2 * self.accel * self.length + v0**2) / 2))
        total = (vp - v0) / self.accel + vp / self.accel
        if vp > 0:
            total += max(self.length - (2 * vp**2 - v0**2) / (2 * self.accel), 0.0) / vp
        times = np.linspace(0.0, total, 2001)
        return times, self(times)[0]


# -- stage references -----------------------------------------------------------------------------


def _stage_rows(pos, vel, acc, psi: float, d, params: QuadParams, dt=None):
    """The reference states (K, 12) and thrusts (K, 4) of nodes at positions, velocities and
    accelerations (K, 3): each node's steady tilt and thrust under the force d - m acc, so the
    estimator's correction and the path's acceleration both enter (d None: no estimate).
    ``dt``: the nodes' spacing [s] (a step, or the K node times), for the tilt rates."""
    force = np.zeros(3) if d is None else np.asarray(d, dtype=float)
    S, A = np.zeros((len(pos), N_STATES)), np.zeros((len(pos), N_INPUTS))
    for k, (p, v, a) in enumerate(zip(pos, vel, acc, strict=True)):
        node = hover_state(*p)
        node[PSI] = psi
        try:
            S[k], A[k] = steady_target(node, force - params.m * a, params)
        except ValueError:  # a force that cancels gravity: no upright steady state; go level
            S[k], A[k] = steady_target(node, np.zeros(3), params)
        S[k, VEL] = v
    if dt is not None and len(S) > 1:
        # The tilt changes along the reference: its rates (small-angle body rates p = phi',
        # q = theta') keep the rate weights from pulling against the turn.
        S[:, [P, Q]] = np.gradient(S[:, [PHI, THETA]], dt, axis=0)
    return S, A


def _along(points: np.ndarray, arcs: np.ndarray, sigma: np.ndarray):
    """Positions (K, 3) and unit directions (K, 3) at arc lengths sigma (K,) of a polyline."""
    seg = np.clip(np.searchsorted(arcs, sigma, side="right") - 1, 0, len(points) - 2)
    lengths = np.maximum(arcs[seg + 1] - arcs[seg], 1e-12)
    direction = (points[seg + 1] - points[seg]) / lengths[:, None]
    return points[seg] + (sigma - arcs[seg])[:, None] * direction, direction


def _project(points: np.ndarray, arcs: np.ndarray, p: np.ndarray, lo: float, hi: float):
    """The arc length in [lo, hi] of the path point nearest to p, and the distance [m]."""
    a, b = points[:-1], points[1:]
    ab = b - a
    u = np.clip(np.sum((p - a) * ab, axis=1) / np.maximum(np.sum(ab * ab, axis=1), 1e-12), 0, 1)
    sigma = np.clip(arcs[:-1] + u * (arcs[1:] - arcs[:-1]), lo, hi)
    near, _ = _along(points, arcs, sigma)
    dist = np.linalg.norm(near - p, axis=1)
    i = int(np.argmin(dist))
    return float(sigma[i]), float(dist[i])


class PathGuide:
    """References over the horizon along a planned path, advancing with the vehicle's progress.

    At each sample the vehicle's position is projected onto the path, near where it was last
    (arc length s*); node k of the horizon gets the path's state at the time law's
    ``t(s*) + k dt``: its position, its velocity along the path (zero at the end) and the steady
    tilt and thrust for the path's acceleration under the estimated force. Past the end it is
    the target. When the vehicle is more than ``settings.replan_distance`` from the path, the
    guide plans again from where the vehicle is, starting the new time law at its speed.

    It is a reference object for :func:`quadlab.simulate.closed_loop`, made for one flight: it
    plans from the scenario's start when it is made.

    Parameters
    ----------
    scenario : Scenario
    controller
        The controller to guide (its N, dt, params and config).
    settings : GuidanceConfig, optional

    Attributes
    ----------
    plans : list of (float, PlannedPath)
        Every plan made in this flight, with its time [s].
    """

    def __init__(self, scenario: Scenario, controller, settings: GuidanceConfig | None = None):
        self.settings = GuidanceConfig() if settings is None else _validate.instance(
            "settings", settings, GuidanceConfig
        )
        self._times, self._spacing = node_offsets(controller)  # the nodes' times on its grid
        self._params, self._config = controller.params, controller.config
        self._scenario = scenario
        self.plans = []
        self._plan(0.0, scenario.start[POS], scenario.start[VEL])

    @property
    def path(self) -> PlannedPath:
        """The path being flown (the latest plan)."""
        return self.plans[-1][1]

    @property
    def status(self) -> str:
        """``"planned"``, or ``"no path"`` when the first plan found none."""
        return "planned" if self.plans[0][1].reachable else "no path"

    def _plan(self, t: float, start: np.ndarray, velocity: np.ndarray) -> None:
        """Plan from ``start``; the time law starts at the speed along the new path."""
        plan = plan_path(start, self._scenario.target[POS], self._scenario.obstacles,
                         self._config, self.settings)
        if self.plans and not plan.reachable:
            return  # no way from here: keep flying the last path
        self.plans.append((float(t), plan))
        speed, accel = self.settings.speed(self._config), self.settings.accel(self._config,
                                                                               self._params)
        v0 = 0.0
        if plan.length > 0:
            first = plan.points[1] - plan.points[0]
            v0 = max(0.0, float(velocity @ first) / max(float(np.linalg.norm(first)), 1e-12))
        self._law = TimeLaw(plan.length, speed, accel, v0)
        self._arcs, self._progress = plan.arc_length, 0.0
        self._tau, self._t_last = 0.0, t

    def __call__(self, t: float, s, d=None) -> StageReference:
        """The stage references (N+1, 12) and thrusts (N, 4) at time t [s] for the state s
        (12,) under the estimated force d (3,) [N] (None: no estimate). Without a path, the
        steady target (12,) and its thrusts (4,): the plain point-to-point flight."""
        s = np.asarray(s, dtype=float)
        if not self.path.reachable:
            S, A = _stage_rows(self._scenario.target[None, POS], np.zeros((1, 3)),
                               np.zeros((1, 3)), self._scenario.target[PSI], d, self._params)
            return StageReference(S[0], A[0])
        sigma, dist = _project(self.path.points, self._arcs, s[POS], self._progress - 0.5,
                               self._progress + 1.0)
        if dist > self.settings.replan_distance and len(self.plans) < 50:
            self._plan(t, s[POS], s[VEL])
            sigma = 0.0
        self._progress = sigma
        # The law's time runs with the clock, held between where the vehicle is and ``lead``
        # ahead of it: a vehicle held back is not chased by a runaway reference, and one that
        # has stopped short of the end still gets the end.
        behind, ahead = self._law.time_at([sigma, sigma + self.settings.lead])
        self._tau = float(np.clip(self._tau + t - self._t_last, behind, ahead))
        self._t_last = t
        tau = self._tau + self._times
        arc, speed, accel = self._law(tau)
        pos, direction = _along(self.path.points, self._arcs, arc)
        S, A = _stage_rows(pos, speed[:, None] * direction, accel[:, None] * direction,
                           self._scenario.target[PSI], d, self._params, self._spacing)
        return StageReference(S, A[:-1])


# -- tracking a trajectory ------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Trajectory:
    """A reference given as a function of time.

    Parameters
    ----------
    fn : callable
        ``fn(t) -> (pos, vel, acc)``: for times t (K,) [s], positions [m], velocities [m/s] and
        accelerations [m/s^2], each (K, 3).
    duration : float
        When it ends [s]; it rests at its last point after that.
    name : str
    """

    fn: Callable
    duration: float
    name: str = "trajectory"

    def __call__(self, t):
        """Positions, velocities and accelerations (K, 3) at the times t (K,) [s]."""
        t = np.clip(np.atleast_1d(np.asarray(t, dtype=float)), 0.0, self.duration)
        return self.fn(t)


def _lissajous(theta: np.ndarray, size: float):
    """The figure-eight's shape c(theta) = size (sin theta, sin(2 theta) / 2, 0) and its first
    and second derivatives in theta, each (K, 3)."""
    zero = 0 * theta
    c = np.stack([np.sin(theta), 0.5 * np.sin(2 * theta), zero], axis=1)
    d1 = np.stack([np.cos(theta), np.cos(2 * theta), zero], axis=1)
    d2 = np.stack([-np.sin(theta), -2 * np.sin(2 * theta), zero], axis=1)
    return size * c, size * d1, size * d2


def figure_eight(
    centre=(5.0, 5.0, 1.5), size: float = 2.5, speed: float = 1.5, laps: int = 2,
    accel: float = 1.0,
) -> Trajectory:
    """A closed, level figure-eight (a 1:2 Lissajous lemniscate) flown at constant speed.

    The shape is ``c(theta) = (cx + size sin(theta), cy + size/2 sin(2 theta), cz)``; it is
    flown along its arc length with the :func:`trapezoid` time law over ``laps`` laps: from
    rest at the crossing up to ``speed``, round and round, and back to rest at the crossing.
    The phase follows the arc length, theta'= v / |c'(theta)|, so the velocity is
    c' theta' and the acceleration c'' theta'^2 + c' theta''.

    Parameters
    ----------
    centre : (3,) array_like
        Crossing point [m].
    size : float
        Half-width along x [m], > 0 (one lap is 6.1 size long).
    speed : float
        Cruise speed [m/s], > 0.
    laps : int
        Laps, >= 1.
    accel : float
        Acceleration of the start and the stop [m/s^2], > 0.
    """
    c0 = _validate.vector("centre", centre, 3)
    size, speed = _validate.positive("size", size), _validate.positive("speed", speed)
    laps, accel = _validate.integer("laps", laps, minimum=1), _validate.positive("accel", accel)
    # Arc length against phase, tabulated finely enough that the inverse is exact to 0.1 mm.
    theta_table = np.linspace(0.0, 2 * np.pi * laps, 4000 * laps + 1)
    rate = np.linalg.norm(_lissajous(theta_table, size)[1], axis=1)
    arc_table = np.concatenate([[0.0], np.cumsum(np.diff(theta_table) * 0.5
                                                 * (rate[1:] + rate[:-1]))])
    law = TimeLaw(float(arc_table[-1]), speed, accel)

    def fn(t):
        arc, v, a = law(t)
        theta = np.interp(arc, arc_table, theta_table)
        c, d1, d2 = _lissajous(theta, size)
        norm = np.linalg.norm(d1, axis=1)
        w = v / norm
        dw = a / norm - w**2 * np.sum(d1 * d2, axis=1) / norm**2
        return c0 + c, w[:, None] * d1, (w**2)[:, None] * d2 + dw[:, None] * d1

    return Trajectory(fn, law.duration, "figure-eight")


def figure_eight_scenario(trajectory: Trajectory | None = None) -> Scenario:
    """Four pillars around a figure-eight (:func:`figure_eight`'s default): one in each lobe
    and one on either side of the crossing. The flight starts and ends hovering at the
    crossing, and lasts the trajectory and 2 s more."""
    trajectory = figure_eight() if trajectory is None else trajectory
    cx, cy, cz = trajectory(np.array([0.0]))[0][0]
    xs = trajectory(np.linspace(0.0, trajectory.duration, 2001))[0][:, 0]
    size = 0.5 * float(xs.max() - xs.min())  # the half-width of the eight
    pillars = (
        Cylinder(cx - 0.6 * size, cy, 0.3, 0.0, 3.0),
        Cylinder(cx + 0.6 * size, cy, 0.3, 0.0, 3.0),
        Cylinder(cx, cy - 0.72 * size, 0.3, 0.0, 3.0),
        Cylinder(cx, cy + 0.72 * size, 0.3, 0.0, 3.0),
    )
    start = hover_state(cx, cy, cz)
    return Scenario("figure-eight", pillars, start, start, trajectory.duration + 2.0,
                    description="Track a figure-eight among four pillars.")


class TrackingGuide:
    """References over the horizon from a trajectory: node k gets its state at t + t_k.

    Parameters
    ----------
    trajectory : Trajectory
    scenario : Scenario
        The flight (its target's heading is held).
    controller
        The controller (its N, dt and params).
    """

    def __init__(self, trajectory: Trajectory, scenario: Scenario, controller) -> None:
        self.trajectory = _validate.instance("trajectory", trajectory, Trajectory)
        self.plans: list[tuple[float, PlannedPath]] = []
        self.status = "tracking"
        self._times, self._spacing = node_offsets(controller)
        self._params = controller.params
        self._psi = float(scenario.target[PSI])

    @property
    def path(self) -> PlannedPath:
        """The trajectory sampled every 0.05 s, as a path (for plots)."""
        times = np.arange(0.0, self.trajectory.duration + 0.05, 0.05)
        return PlannedPath(self.trajectory(times)[0], True, self.trajectory.name)

    def __call__(self, t: float, s, d=None) -> StageReference:
        """The stage references (N+1, 12) and thrusts (N, 4) at time t [s]."""
        pos, vel, acc = self.trajectory(t + self._times)
        S, A = _stage_rows(pos, vel, acc, self._psi, d, self._params, self._spacing)
        return StageReference(S, A[:-1])


def tracking_error(result, trajectory: Trajectory, t_from: float = 0.0,
                   t_to: float | None = None) -> float:
    """The RMS distance [m] between the flown positions of a :class:`SimResult` and the
    trajectory, over the plant steps with t_from <= t <= t_to (default: its duration)."""
    t_to = trajectory.duration if t_to is None else t_to
    on = (result.t >= t_from) & (result.t <= t_to)
    if not np.any(on):
        raise ValueError(f"no plant step between t_from = {t_from!r} s and t_to = {t_to!r} s")
    ref = trajectory(result.t[on])[0]
    return float(np.sqrt(np.mean(np.sum((result.states[on][:, POS] - ref) ** 2, axis=1))))


def guide(scenario: Scenario, controller, mode: GuidanceMode = "auto"):
    """The reference of a guided flight: a :class:`PathGuide` when the straight line to the
    target crosses the keep-out region (``"auto"``, see :func:`needs_guidance`) or always
    (``"always"``), else the target corrected by the estimate
    (:class:`quadlab.references.CorrectedTarget`)."""
    mode = _validate.choice("mode", mode, GuidanceMode)
    if mode == "always" or needs_guidance(scenario, controller.config):
        return PathGuide(scenario, controller)
    return CorrectedTarget(scenario.target, controller.params)
