"""Named flight scenarios: the seed's four obstacle sets and a five-cylinder forest.

| name              | seed | obstacles                                                  |
|-------------------|------|------------------------------------------------------------|
| three-pillars     | 1    | three cylinders of different heights, one of them wide     |
| two-pillars       | 2    | two tall cylinders                                         |
| floating-pillar   | 3    | two standing cylinders and one floating (z_min = 0.5 m)    |
| crossing-walls    | 4    | two floating walls crossing at right angles                |
| forest            | -    | the seed README's "5 cylinders", in a layout of our design |

The seed's code flew every scenario to (6, 6, 2); here each has a target chosen so that the
straight line from the start passes through an obstacle, which makes avoidance matter.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np

from .dynamics import N_STATES, POS, hover_state
from .obstacles import Box, Cylinder, Obstacle, clearance, grown
from .params import MPCConfig

__all__ = ["Scenario", "get", "names", "segment_hits"]


def _state(value, name: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"Scenario.{name} must be 12 numbers, got {value!r}") from None
    if arr.shape != (N_STATES,):
        raise ValueError(f"Scenario.{name} must have shape ({N_STATES},), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"Scenario.{name} must be finite, got {arr.tolist()}")
    return arr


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

    def __post_init__(self) -> None:
        if not isinstance(self.name, str):
            raise ValueError(f"Scenario.name must be a str, got {self.name!r}")
        object.__setattr__(self, "start", _state(self.start, "start"))
        object.__setattr__(self, "target", _state(self.target, "target"))
        if isinstance(self.obstacles, (Cylinder, Box)) or not isinstance(
            self.obstacles, Iterable
        ):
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
        if isinstance(self.t_end, (bool, np.bool_)) or not isinstance(self.t_end, numbers.Real):
            raise ValueError(f"Scenario.t_end must be a number of seconds, got {self.t_end!r}")
        if not (math.isfinite(self.t_end) and self.t_end > 0):
            raise ValueError(f"Scenario.t_end must be > 0, got {self.t_end!r}")
        for name in ("buffer_xy", "buffer_z"):
            value = getattr(self, name)
            if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real) or not (
                math.isfinite(value) and value >= 0
            ):
                raise ValueError(f"Scenario.{name} must be a finite number >= 0, got {value!r}")
        for which in ("start", "target"):
            point = getattr(self, which)[POS]
            for obs in obstacles:
                if clearance(point, grown(obs, self.buffer_xy, self.buffer_z))[0] <= 0:
                    raise ValueError(
                        f"Scenario {self.name!r}: {which} {point.round(3).tolist()} lies inside "
                        f"(or within the buffer of) {obs!r}"
                    )

    def with_target(self, target) -> Scenario:
        """A copy with another target state (checked like the original)."""
        return Scenario(
            self.name,
            self.obstacles,
            self.start,
            target,
            self.t_end,
            self.seed_number,
            self.description,
            self.buffer_xy,
            self.buffer_z,
        )


def segment_hits(a, b, obstacles, samples: int = 2001) -> list[Obstacle]:
    """The obstacles that the straight segment from point a to point b (3,) passes through."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    pts = a + np.linspace(0.0, 1.0, samples)[:, None] * (b - a)
    return [obs for obs in obstacles if np.min(clearance(pts, obs)) < 0]


_ORIGIN = hover_state(0.0, 0.0, 0.0)


def _build() -> dict[str, Scenario]:
    return {
        s.name: s
        for s in (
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
                    "target lies above their top, in the quadrant they close off."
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
    }


_SCENARIOS = _build()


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
