"""Named flight scenarios: the seed's four obstacle sets and a five-cylinder forest.

| name              | seed | obstacles                                                  |
|-------------------|------|------------------------------------------------------------|
| three-pillars     | 1    | three cylinders of different heights, one of them wide     |
| two-pillars       | 2    | two tall cylinders                                         |
| floating-pillar   | 3    | two standing cylinders and one floating (z_min = 0.5 m)    |
| crossing-walls    | 4    | two floating walls crossing at right angles                |
| forest            | -    | the seed README's "5 cylinders", in a layout of our design |
| wall-across       | -    | a wall across the straight line: a trap for the plain NMPC |
| cup               | -    | a U of walls open towards the start, the target behind it  |
| crossing-walls-mid| 4    | the crossing walls with the target at mid-height (6, 6, 3) |

The seed's code flew every scenario to (6, 6, 2); here each has a target chosen so that the
straight line from the start passes through an obstacle, which makes avoidance matter.

The last three are *traps*: the straight pull towards the target ends in a local minimum of the
NMPC's cost in front of a wall, where the plain controller hovers with every solve successful.
They need the global guidance of :mod:`quadlab.guidance` (notebook 10). Crossing-walls keeps
its target above the walls, (6, 6, 4.6), so that the plain NMPC of notebooks 04 and 05 reaches
it; crossing-walls-mid asks for the concave corner itself.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field, replace

import numpy as np

from ._validate import instance, integer, nonnegative, positive, state, vector
from .dynamics import POS, hover_state
from .moving import ConstantVelocity, Moving, Turn
from .obstacles import Box, Cylinder, Obstacle, clearance, grown
from .params import MPCConfig

__all__ = ["MOVING", "TRAPS", "Scenario", "get", "names", "segment_hits"]


@dataclass(frozen=True, eq=False)
class Scenario:
    """A point-to-point flight among static obstacles.

    Parameters
    ----------
    name : str
        Short name, as used by :func:`get` and ``python -m quadlab run --scenario``.
    obstacles : tuple of Cylinder or Box
    start, target : (12,) ndarray
        Initial and target states.
    t_end : float
        Flight time of the closed-loop simulation [s], > 0.
    seed_number : int or None
        The seed project's scenario number, None for scenarios of our own.
    description : str
    buffer_xy, buffer_z : float
        Buffers [m] that start and target must keep from every obstacle (the default
        controller's buffers).
    moving : tuple of Moving
        Obstacles that move (:mod:`quadlab.moving`); the start must keep the buffers from
        each where it is at t = 0.
    """

    name: str
    obstacles: tuple
    start: np.ndarray
    target: np.ndarray
    t_end: float
    seed_number: int | None = None
    description: str = ""
    buffer_xy: float = field(default=MPCConfig.buffer_xy)
    buffer_z: float = field(default=MPCConfig.buffer_z)
    moving: tuple = ()

    def __post_init__(self) -> None:
        instance("Scenario.name", self.name, str)
        object.__setattr__(self, "start", state("Scenario.start", self.start))
        object.__setattr__(self, "target", state("Scenario.target", self.target))
        if isinstance(self.obstacles, (Cylinder, Box)) or not isinstance(self.obstacles, Iterable):
            raise ValueError(
                f"Scenario.obstacles must be a tuple of Cylinder or Box, got {self.obstacles!r}"
            )
        obstacles = tuple(self.obstacles)
        for obs in obstacles:
            if not isinstance(obs, (Cylinder, Box)):
                raise ValueError(
                    f"Scenario.obstacles must hold Cylinder or Box, got {type(obs).__name__}"
                )
        object.__setattr__(self, "obstacles", obstacles)
        object.__setattr__(self, "moving", tuple(
            instance(f"Scenario.moving[{i}]", m, Moving) for i, m in enumerate(self.moving)))
        positive("Scenario.t_end", self.t_end)
        for name in ("buffer_xy", "buffer_z"):
            nonnegative(f"Scenario.{name}", getattr(self, name))
        for which in ("start", "target"):
            point = getattr(self, which)[POS]
            for obs in obstacles:
                if clearance(point, grown(obs, self.buffer_xy, self.buffer_z))[0] <= 0:
                    raise ValueError(
                        f"Scenario {self.name!r}: {which} {point.round(3).tolist()} lies inside "
                        f"(or within the buffer of) {obs!r}"
                    )
        for obs in self.moving:
            if clearance(self.start[POS], grown(obs.shape, self.buffer_xy, self.buffer_z))[0] <= 0:
                raise ValueError(f"Scenario {self.name!r}: start {self.start[POS].tolist()} lies "
                                 f"inside (or within the buffer of) {obs.name or obs!r} at t = 0")

    @property
    def all_obstacles(self) -> tuple:
        """The static obstacles, then the moving ones: what a controller must avoid."""
        return self.obstacles + self.moving

    def with_target(self, target) -> Scenario:
        """A copy with another target state (checked like the original)."""
        return replace(self, target=target)


def segment_hits(a, b, obstacles, samples: int = 2001) -> list[Obstacle]:
    """The obstacles that the straight segment from point a to point b (3,) [m] passes through.

    The segment is sampled at ``samples`` (>= 2) evenly spaced points, ends included.
    """
    a, b = vector("segment_hits: a", a, 3), vector("segment_hits: b", b, 3)
    samples = integer("segment_hits: samples", samples, minimum=2)
    pts = a + np.linspace(0.0, 1.0, samples)[:, None] * (b - a)
    return [obs for obs in obstacles if np.min(clearance(pts, obs)) < 0]


_ORIGIN = hover_state(0.0, 0.0, 0.0)


_BUILT_IN = (
    Scenario(
        "three-pillars",
        (
            Cylinder(3.0, 3.0, 0.2, 0.0, 1.5),
            Cylinder(4.5, 3.5, 0.2, 0.0, 2.5),
            Cylinder(5.0, 5.0, 1.0, 0.0, 1.1),
        ),
        _ORIGIN,
        hover_state(6.0, 6.0, 2.0),
        10.0,
        seed_number=1,
        description="Seed scenario 1: three pillars; the wide, low one can be overflown.",
    ),
    Scenario(
        "two-pillars",
        (Cylinder(3.0, 2.0, 0.3, 0.0, 2.0), Cylinder(5.0, 4.0, 0.4, 0.0, 1.8)),
        _ORIGIN,
        hover_state(6.0, 4.5, 1.5),
        10.0,
        seed_number=2,
        description="Seed scenario 2: two tall pillars across the direct path.",
    ),
    Scenario(
        "floating-pillar",
        (
            Cylinder(2.0, 2.0, 0.25, 0.0, 1.0),
            Cylinder(4.0, 4.0, 0.35, 0.5, 2.2),
            Cylinder(3.0, 5.0, 0.2, 0.0, 1.7),
        ),
        _ORIGIN,
        hover_state(6.0, 6.0, 1.0),
        10.0,
        seed_number=3,
        description="Seed scenario 3: one pillar floats from 0.5 m to 2.2 m.",
    ),
    Scenario(
        "crossing-walls",
        (Box(3.75, 4.25, 2.0, 5.0, 1.4, 4.0), Box(2.0, 5.0, 3.75, 4.25, 1.4, 4.0)),
        _ORIGIN,
        hover_state(6.0, 6.0, 4.6),
        12.0,
        seed_number=4,
        description=(
            "Seed scenario 4: two floating walls that cross at right angles; the "
            "target lies above their top, beyond the corner they make."
        ),
    ),
    Scenario(
        "forest",
        (
            Cylinder(1.5, 1.0, 0.3, 0.0, 3.0),
            Cylinder(3.0, 3.0, 0.35, 0.0, 3.0),
            Cylinder(1.8, 3.8, 0.3, 0.0, 3.0),
            Cylinder(4.2, 1.6, 0.3, 0.0, 3.0),
            Cylinder(4.6, 4.6, 0.3, 0.0, 3.0),
        ),
        _ORIGIN,
        hover_state(6.0, 6.0, 1.5),
        12.0,
        description="Five tall pillars (the seed README's '5 cylinders'); no way over.",
    ),
)
_CROSSING_WALLS = _BUILT_IN[3].obstacles
_TRAPS = (
    Scenario(
        "wall-across",
        (Box(3.25, 3.75, -2.5, 2.5, 0.0, 3.0),),
        _ORIGIN,
        hover_state(7.0, 0.0, 1.5),
        14.0,
        description="A wall 5 m wide and 3 m high across the straight line: flown around or over.",
    ),
    Scenario(
        "cup",
        (
            Box(4.0, 4.5, -2.0, 2.0, 0.0, 3.0),
            Box(2.0, 4.0, -2.0, -1.5, 0.0, 3.0),
            Box(2.0, 4.0, 1.5, 2.0, 0.0, 3.0),
        ),
        _ORIGIN,
        hover_state(7.0, 0.0, 1.5),
        14.0,
        description="A U of walls open towards the start, with the target behind its bottom.",
    ),
    Scenario(
        "crossing-walls-mid",
        _CROSSING_WALLS,
        _ORIGIN,
        hover_state(6.0, 6.0, 3.0),
        12.0,
        seed_number=4,
        description="Seed scenario 4 with the target at mid-height, in the concave corner of "
        "the walls.",
    ),
)
_LINE_TARGET = hover_state(7.0, 0.0, 1.5)
_MOVING = (
    Scenario(
        "crossing-pillar",
        (),
        _ORIGIN,
        _LINE_TARGET,
        10.0,
        description="A pillar crosses the straight line at 1 m/s, at x = 3.5 m, when the "
        "vehicle gets there.",
        moving=(Moving(Cylinder(3.5, -2.0, 0.3, 0.0, 3.0), ConstantVelocity((0.0, 1.0, 0.0)),
                       "pillar"),),
    ),
    Scenario(
        "two-crossing",
        (),
        _ORIGIN,
        _LINE_TARGET,
        10.0,
        description="Two pillars cross the straight line in opposite directions at 0.8 m/s.",
        moving=(
            Moving(Cylinder(2.5, -1.6, 0.3, 0.0, 3.0), ConstantVelocity((0.0, 0.8, 0.0)),
                   "pillar A"),
            Moving(Cylinder(4.5, 2.0, 0.3, 0.0, 3.0), ConstantVelocity((0.0, -0.8, 0.0)),
                   "pillar B"),
        ),
    ),
    Scenario(
        "sliding-door",
        (Box(3.25, 3.75, -4.5, -2.0, 0.0, 3.0), Box(3.25, 3.75, 2.0, 4.5, 0.0, 3.0)),
        _ORIGIN,
        _LINE_TARGET,
        12.0,
        description="A box 0.6 m wide slides at 1 m/s across the 4 m gap between two walls, "
        "closing it when the vehicle gets there.",
        moving=(Moving(Box(3.3, 3.7, -2.6, -2.0, 0.0, 3.0), ConstantVelocity((0.0, 1.0, 0.0)),
                       "door"),),
    ),
    Scenario(
        "turning-pillar",
        (),
        _ORIGIN,
        _LINE_TARGET,
        10.0,
        description="A pillar runs beside the straight line towards the vehicle, then turns "
        "across it at t = 1.4 s: a constant-velocity prediction made before the turn errs.",
        moving=(Moving(Cylinder(6.0, 1.2, 0.3, 0.0, 3.0),
                       Turn((-1.0, 0.0, 0.0), (0.0, -1.0, 0.0), 1.4), "pillar"),),
    ),
)
_SCENARIOS = {s.name: s for s in _BUILT_IN + _TRAPS + _MOVING}
TRAPS = tuple(s.name for s in _TRAPS)
"""The scenarios whose straight line ends in a local minimum of the plain NMPC."""
MOVING = tuple(s.name for s in _MOVING)
"""The scenarios with moving obstacles (notebook 11): flown with a prediction source."""


def names() -> tuple[str, ...]:
    """The names of the built-in scenarios, in course order."""
    return tuple(_SCENARIOS)


def get(name: str) -> Scenario:
    """The built-in scenario of that name; ``ValueError`` lists the valid names otherwise."""
    if isinstance(name, Scenario):
        return name
    try:
        return _SCENARIOS[name]
    except (KeyError, TypeError):
        raise ValueError(
            f"unknown scenario {name!r}; valid names are: {', '.join(names())}"
        ) from None
