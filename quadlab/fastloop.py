"""The fast loop's recipes: the RTI re-solved every control period, well inside 0.1 s.

The RTI solves in about a millisecond, but the course's loop closes only every 0.1 s. The fast
loop spends that speed: it re-solves every :data:`FAST_PERIOD` on one of two grids of the same
2 s horizon (:mod:`quadlab.grid`):

- ``"fine"``: a uniform grid of the control period (N = 100 at 20 ms);
- ``"refined"``: one course step cut into steps of the control period, then the course's 0.1 s
  steps (N = 24 at 20 ms);

and ``"course"`` is the course's grid at 10 Hz, for comparison. The stage cost is weighted by
h_k / dt, so the weights of the course mean the same on every grid.

The estimator's covariances are per sample (:class:`quadlab.estimation.EstimatorTuning`): a
random walk of standard deviation sigma per 0.1 s is one of sigma sqrt(T / 0.1) per period T,
so :meth:`~quadlab.estimation.EstimatorTuning.per_period` scales the model and disturbance
steps by that factor; the measurement noise is per measurement and stays.

    stack = fast_stack("three-pillars")              # RTI at 50 Hz, refined grid, EKF, guide
    result = closed_loop(stack.controller, "three-pillars", plant, stack.estimator,
                         stack.reference)
"""

from __future__ import annotations

from typing import Literal

from . import guidance, scenarios
from ._validate import choice, positive
from .estimation import EKF, EstimatorTuning
from .grid import TimeGrid, control_period, with_grid
from .params import MPCConfig, QuadParams
from .references import Hold
from .rti import RTIController

__all__ = [
    "COURSE_PERIOD",
    "FAST_PERIOD",
    "GridKind",
    "fast_config",
    "fast_stack",
]

GridKind = Literal["course", "fine", "refined"]

COURSE_PERIOD = 0.1
"""The course's control period and grid step [s], which the estimator's tuning is per."""

FAST_PERIOD = 0.02
"""The fast loop's control period [s]: 50 Hz, some 20 times the RTI's solve time on the
refined grid, and a whole number of the plant's 0.01 s steps."""


def fast_config(kind: GridKind = "refined", period: float = FAST_PERIOD,
                base: MPCConfig | None = None) -> MPCConfig:
    """The config of a loop re-solved every ``period`` [s] on a grid of the base's horizon.

    Parameters
    ----------
    kind : {"refined", "fine", "course"}
        The grid (see the module's notes); ``"course"`` returns the base as it is.
    period : float
        The control period [s], > 0, a whole fraction of the base's dt.
    base : MPCConfig, optional
        The course's config (default ``MPCConfig()``) whose dt, horizon and weights are kept.
    """
    base = MPCConfig() if base is None else base
    kind = choice("kind", kind, GridKind)
    if kind == "course":
        return base
    period = positive("period", period)
    horizon, per_step = base.N * base.dt, base.dt / period
    if abs(per_step - round(per_step)) > 1e-9 * per_step or round(per_step) < 1:
        raise ValueError(f"period = {period!r} s must divide the course's step dt = "
                         f"{base.dt!r} s a whole number of times")
    if kind == "fine":
        grid = TimeGrid.uniform(period, round(horizon / period))
    else:
        grid = TimeGrid.refined(period, round(per_step), base.dt, horizon)
    return with_grid(base, grid, period)


def fast_stack(
    scenario: scenarios.Scenario | str,
    kind: GridKind = "refined",
    period: float = FAST_PERIOD,
    params: QuadParams | None = None,
    base: MPCConfig | None = None,
    controller=None,
) -> object:
    """The RTI, an EKF at its control period and the guided, corrected reference with the hold
    weights: the full stack's estimator and reference around the fast solver, unsupervised.

    Parameters
    ----------
    scenario : Scenario or str
    kind, period, base
        The loop (:func:`fast_config`); ``kind="course"`` is the RTI at 10 Hz.
    params : QuadParams, optional
        The prediction model.
    controller : RTIController, optional
        One built earlier for the same obstacles and loop, flown again.
    """
    from .presets import Stack  # the recipes build on this module's config

    sc = scenarios.get(scenario)
    if controller is None:
        config = fast_config(kind, period, base).with_(soft_states=False)
        controller = RTIController(params, config, sc.obstacles)
    period = control_period(controller.config)
    est = EKF(controller.params, period, EstimatorTuning().per_period(period, COURSE_PERIOD),
              controller.config.euler_rates)
    return Stack(controller, est, Hold(guidance.guide(sc, controller), sc.target))
