"""The prediction's time grid, and the control period that the loop re-solves at.

The horizon of the NMPC is a grid of N shooting intervals, interval k of length h_k. The course's
grid is uniform, ``h_k = dt = 0.1 s`` (:meth:`TimeGrid.uniform`); a **refined** grid starts with
a few short steps and continues with the course's steps to the same horizon
(:meth:`TimeGrid.refined`), so that a loop closed every 10-20 ms predicts its next few
milliseconds finely without making N large.

The control period is apart from the grid: the loop re-solves every ``control_period`` seconds
(at most the grid's first step), and the warm start is shifted by it on the grid
(:mod:`quadlab.warmshift`).

The stage cost of interval k is weighted by ``h_k / dt``, ``dt`` the config's nominal step: the
sum ``sum_k h_k / dt * l(s_k, a_k)`` is a Riemann sum of ``(1 / dt) * integral of l``, so a fine
and a coarse grid over the same horizon mean the same cost, and on the uniform grid of ``dt``
every weight is 1 (the course's objective, unchanged).

    grid = TimeGrid.refined(fine=0.02, n_fine=5, coarse=0.1, horizon=2.0)   # N = 24
    config = with_grid(MPCConfig(), grid, control_period=0.02)

Nothing here knows about CasADi.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ._validate import instance, integer, positive

__all__ = [
    "TimeGrid",
    "check_timing",
    "control_period",
    "node_offsets",
    "stage_weights",
    "time_grid",
    "with_grid",
    "with_steps",
]

# Relative slack of comparisons between times that are sums of float steps (0.02 * 5 vs 0.1).
TIME_TOL = 1e-9


@dataclass(frozen=True)
class TimeGrid:
    """The step lengths of the prediction's shooting intervals.

    Parameters
    ----------
    steps : tuple of float
        h_0 .. h_{N-1} [s], each finite and > 0; at least one.

    Attributes
    ----------
    N : int
        The number of intervals.
    horizon : float
        The sum of the steps [s].
    node_times : (N+1,) ndarray
        The times of the nodes s_0..s_N from the start of the horizon [s], ``node_times[0] = 0``.
    """

    steps: tuple

    def __post_init__(self) -> None:
        if np.ndim(self.steps) != 1 or len(self.steps) == 0:
            raise ValueError(f"TimeGrid.steps must be a non-empty sequence of step lengths [s], "
                             f"got {self.steps!r}")
        steps = tuple(positive(f"TimeGrid.steps[{i}]", h) for i, h in enumerate(self.steps))
        object.__setattr__(self, "steps", steps)

    @classmethod
    def uniform(cls, dt: float, N: int) -> TimeGrid:
        """N equal steps of ``dt`` [s]: the course's grid."""
        return cls((positive("TimeGrid.uniform: dt", dt),) * integer("TimeGrid.uniform: N", N,
                                                                      minimum=1))

    @classmethod
    def refined(cls, fine: float, n_fine: int, coarse: float = 0.1,
                horizon: float = 2.0) -> TimeGrid:
        """``n_fine`` steps of ``fine`` [s], then steps of ``coarse`` [s] up to ``horizon`` [s].

        ``ValueError`` unless ``horizon - n_fine * fine`` is a whole number (>= 0) of coarse steps.
        """
        fine, coarse = positive("TimeGrid.refined: fine", fine), positive(
            "TimeGrid.refined: coarse", coarse)
        n_fine = integer("TimeGrid.refined: n_fine", n_fine, minimum=0)
        rest = positive("TimeGrid.refined: horizon", horizon) - n_fine * fine
        n_coarse = rest / coarse
        if rest < -TIME_TOL * horizon or abs(n_coarse - round(n_coarse)) > TIME_TOL * max(
                n_coarse, 1.0) or n_fine + round(n_coarse) < 1:
            raise ValueError(
                f"TimeGrid.refined: horizon - n_fine * fine = {rest!r} s must be a whole number "
                f"of coarse steps of {coarse!r} s (horizon = {horizon!r}, n_fine = {n_fine!r})")
        return cls((fine,) * n_fine + (coarse,) * round(n_coarse))

    @property
    def N(self) -> int:
        return len(self.steps)

    @property
    def horizon(self) -> float:
        return math.fsum(self.steps)

    @property
    def node_times(self) -> np.ndarray:
        return np.concatenate([[0.0], np.cumsum(self.steps)])

    def is_uniform(self) -> bool:
        """Whether every step equals the first."""
        return all(h == self.steps[0] for h in self.steps)


def time_grid(config) -> TimeGrid:
    """The config's grid: ``config.grid``, or the uniform grid of N steps of ``config.dt``."""
    return config.grid if config.grid is not None else TimeGrid.uniform(config.dt, config.N)


def control_period(config) -> float:
    """The config's control period [s]: ``config.control_period``, or the grid's first step."""
    if config.control_period is not None:
        return float(config.control_period)
    return time_grid(config).steps[0]


def node_offsets(controller) -> tuple[np.ndarray, float | np.ndarray]:
    """The times of a controller's nodes from the start of its horizon (N+1,) [s], and their
    spacing for ``numpy.gradient``: ``(dt * arange(N + 1), dt)`` on the course's uniform grid
    (exactly as ever), else the grid's node times twice."""
    N, dt, config = controller.N, controller.dt, getattr(controller, "config", None)
    if config is None or config.grid is None or config.grid == TimeGrid.uniform(dt, N):
        return dt * np.arange(N + 1), dt
    return config.grid.node_times, config.grid.node_times


def stage_weights(config) -> tuple[float, ...]:
    """The weight ``h_k / dt`` of each stage cost (N,), ``dt`` the config's nominal step: all
    1.0 on the uniform grid of ``dt``."""
    return tuple(h / config.dt for h in time_grid(config).steps)


def check_timing(config) -> None:
    """The checks of an :class:`~quadlab.params.MPCConfig`'s grid and control period:
    ``ValueError`` naming the field and the value unless the grid has N steps and the control
    period is > 0 and at most the grid's first step."""
    if config.grid is not None:
        instance("MPCConfig.grid", config.grid, TimeGrid)
        if config.grid.N != config.N:
            raise ValueError(f"MPCConfig.grid has {config.grid.N} steps but MPCConfig.N = "
                             f"{config.N!r}; build the config with quadlab.grid.with_grid")
    if config.control_period is not None:
        period = positive("MPCConfig.control_period", config.control_period)
        first = time_grid(config).steps[0]
        if period > first * (1 + TIME_TOL):
            raise ValueError(f"MPCConfig.control_period = {period!r} s must not exceed the "
                             f"grid's first step, {first!r} s")


def with_grid(config, grid: TimeGrid, control_period: float | None = None):
    """A copy of an MPCConfig on ``grid`` (N set to its length) re-solved every
    ``control_period`` [s] (None: the grid's first step)."""
    return config.with_(N=instance("grid", grid, TimeGrid).N, grid=grid,
                        control_period=control_period)


def with_steps(config, N: int):
    """A copy of an MPCConfig with only the first N intervals of its grid (N set; a config on
    the course's grid keeps its dt): a shorter horizon that starts as finely as the long one."""
    N = integer("N", N, minimum=1)
    if config.grid is None:
        return config.with_(N=N)
    return config.with_(N=N, grid=TimeGrid(config.grid.steps[:N]))
