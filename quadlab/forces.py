"""External forces on the simulated vehicle: a seeded gusty wind and a deterministic push.

Both are world-frame forces [N] that :class:`quadlab.simulate.Plant` adds to its dynamics
(re-exported from :mod:`quadlab.simulate`, where the loop uses them).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._validate import nonnegative, positive, seed, vector

__all__ = ["Push", "Wind"]


@dataclass(frozen=True)
class Wind:
    """A world-frame wind force on the vehicle: a constant part plus seeded random gusts.

    Parameters
    ----------
    mean : (3,) tuple of float
        Constant force [N].
    gust_std : float
        Standard deviation of each gust component [N], >= 0.
    gust_period : float
        How long each gust holds before the next is drawn [s], > 0.
    seed : int
        Seed of the gust sequence, >= 0. The same seed gives the same gusts.
    """

    mean: tuple = (0.0, 0.0, 0.0)
    gust_std: float = 0.0
    gust_period: float = 0.5
    seed: int = 0

    def __post_init__(self) -> None:
        # Forces are kept as tuples: hashable, so a Plant stays usable as a cache key.
        object.__setattr__(self, "mean", tuple(vector("Wind.mean", self.mean, 3).tolist()))
        object.__setattr__(self, "gust_std", nonnegative("Wind.gust_std", self.gust_std))
        object.__setattr__(self, "gust_period", positive("Wind.gust_period", self.gust_period))
        object.__setattr__(self, "seed", seed("Wind.seed", self.seed))

    @classmethod
    def blowing(cls, force: float, direction: float, gust_std: float = 0.0,
                gust_period: float = 0.5, seed: int = 0) -> Wind:
        """A horizontal wind of ``force`` [N] blowing towards ``direction`` [deg from +x,
        counter-clockwise], with the gusts as in the class."""
        a = np.deg2rad(direction)
        return cls((force * np.cos(a), force * np.sin(a), 0.0), gust_std, gust_period, seed)

    def forces(self, t: np.ndarray) -> np.ndarray:
        """The force (K, 3) [N] at the times t (K,) [s], t >= 0."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        rng = np.random.default_rng(self.seed)
        # The small offset keeps a time stamp that is a whole number of periods in its own slot
        # despite rounding in t = k dt_plant.
        slot = np.floor(t / self.gust_period + 1e-9).astype(int)
        gusts = rng.normal(0.0, self.gust_std, size=(int(slot.max()) + 1, 3))
        return np.asarray(self.mean) + gusts[slot]


@dataclass(frozen=True)
class Push:
    """A deterministic world-frame force for a while: a shove towards an obstacle, say.

    Parameters
    ----------
    force : (3,) tuple of float
        The force [N] while the push lasts.
    t_start : float
        When it begins [s], >= 0.
    duration : float
        How long it lasts [s], > 0. It acts on the plant steps that start in
        ``[t_start, t_start + duration)``.
    """

    force: tuple = (0.0, 0.0, 0.0)
    t_start: float = 0.0
    duration: float = 0.1

    def __post_init__(self) -> None:
        object.__setattr__(self, "force", tuple(vector("Push.force", self.force, 3).tolist()))
        object.__setattr__(self, "t_start", nonnegative("Push.t_start", self.t_start))
        object.__setattr__(self, "duration", positive("Push.duration", self.duration))

    def forces(self, t: np.ndarray) -> np.ndarray:
        """The force (K, 3) [N] at the times t (K,) [s]."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        # Half a microsecond of slack so that rounding in t = k dt_plant never drops a step.
        on = (t >= self.t_start - 5e-7) & (t < self.t_start + self.duration - 5e-7)
        return on[:, None] * np.asarray(self.force)[None, :]
