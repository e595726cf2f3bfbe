"""The record of a flight: what the closed loop logged, and the headline numbers it tells.

:class:`SimResult` holds the plant's states and controls at every plant step and the controller's
plan at every sample; :meth:`SimResult.summary` gives a :class:`Summary` (reached, the true
clearance, the solve statistics). The loop that fills it is :func:`quadlab.simulate.closed_loop`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .dynamics import POS, VEL, Z
from .moving import min_clearance_moving
from .obstacles import Box, Cylinder, min_clearance

__all__ = ["NMPC_LAWS", "REACH_POSITION_TOL", "REACH_SPEED_TOL", "SimResult", "Summary",
           "obstacle_table"]

REACH_POSITION_TOL = 0.05  # m
REACH_SPEED_TOL = 0.05  # m/s
NMPC_LAWS = ("nmpc", "nmpc-soft")  # the laws that are a successful solve


def obstacle_table(obstacles) -> tuple[np.ndarray, np.ndarray]:
    """The cylinders (n, 5) as ``cx, cy, r, z_min, z_max`` and the boxes (n, 6) as their faces."""
    cyl = [(o.cx, o.cy, o.r, o.z_min, o.z_max) for o in obstacles if isinstance(o, Cylinder)]
    box = [
        (o.x_min, o.x_max, o.y_min, o.y_max, o.z_min, o.z_max)
        for o in obstacles
        if isinstance(o, Box)
    ]
    return np.array(cyl, dtype=float).reshape(-1, 5), np.array(box, dtype=float).reshape(-1, 6)


@dataclass(frozen=True)
class Summary:
    """The headline numbers of a flight (see :meth:`SimResult.summary`)."""

    reached: bool
    final_error: float
    final_speed: float
    min_clearance: float
    collided: bool
    crashed: bool
    lost: bool
    success_rate: float
    n_solves: int
    n_fallbacks: int
    solve_median: float
    solve_p95: float
    solve_max: float

    def __str__(self) -> str:
        lost = "LOST " if self.lost else ""
        return (
            f"{lost}reached={self.reached} final_error={self.final_error:.3f} m "
            f"min_clearance={self.min_clearance:.3f} m success={100 * self.success_rate:.0f}% "
            f"solve median={1e3 * self.solve_median:.1f} ms p95={1e3 * self.solve_p95:.1f} ms "
            f"max={1e3 * self.solve_max:.1f} ms"
        )


@dataclass(frozen=True, eq=False)
class SimResult:
    """The log of a closed-loop flight.

    Attributes
    ----------
    t : (K,) ndarray
        Plant time stamps [s], ``t[k] = k dt_plant``.
    states : (K, 12) ndarray
        True plant states at ``t``.
    controls : (K, 4) ndarray
        Thrusts applied from ``t[k]`` to ``t[k+1]`` [N] (the last row repeats the one before).
    solve_t : (M,) ndarray
        Times of the NMPC solves [s].
    predictions : (M, N+1, 12) ndarray
        Predicted state trajectory of each solve (of the plan actually used).
    planned_controls : (M, N, 4) ndarray
        Planned thrusts of each solve.
    measured : (M, 12) ndarray
        The state the NMPC saw at each solve (noisy when the plant adds noise).
    status : (M,) str ndarray
        Solver status of each solve.
    success, fallback : (M,) bool ndarray
        Whether the solve succeeded, and whether the controller's fallback flew instead of it
        (``law`` neither ``"nmpc"`` nor ``"nmpc-soft"``).
    iterations : (M,) int ndarray
    solve_time : (M,) ndarray
        Wall time of each solve [s].
    cost : (M,) ndarray
        The objective J of each solve.
    target : (12,) ndarray
    cylinders : (n, 5) ndarray
        ``cx, cy, r, z_min, z_max`` of each cylinder.
    boxes : (n, 6) ndarray
        Faces of each box.
    scenario : str
        Name of the scenario flown.
    dt : float
        NMPC sampling time [s].
    max_slack : (M,) ndarray or None
        Largest slack of each solve (soft constraints; 0 for hard ones), how far it let the
        plan into a buffer [units of the constraint: m^2 for a cylinder]. None for a result
        built without it.
    law : (M,) str ndarray or None
        The control law that flew each sample: ``"nmpc"`` (the solve, failed or not, in the
        plain loop), ``"nmpc-soft"`` (a soft-obstacle twin's solve), ``"shifted"`` (the
        previous plan advanced one sample) or ``"lqr"`` (the LQR at hover), which come from a
        supervisor (:mod:`quadlab.safety`); or one of the fallbacks that know the obstacles
        (:mod:`quadlab.fallbacks`): ``"cbf"`` (the old fallback's command changed by the
        barrier filter), ``"brake"`` (the LQR along a backup plan that brakes to a hover) or
        ``"short-nmpc"`` (the short soft NMPC's plan). Every law but the first two is a
        fallback. None for a result built without it.
    estimated : (M, 12) ndarray or None
        The state the controller planned from: the estimator's estimate, or the measurement
        without one. None for a result built without it.
    disturbance : (M, 3) ndarray or None
        The disturbance force the controller was handed at each sample [N]: the estimator's
        estimate, 0 without one. None for a result built without it.
    ending : str
        Why the flight ended: ``"completed"`` (at t_end), ``"floor"`` (the plant dropped below
        z = 0: a crash) or ``"non-finite"`` (the state blew up).
    path : (P, 3) ndarray or None
        The planned path flown [m] (the latest plan; a tracked trajectory, sampled), None for a
        plain point-to-point flight.
    references : (M, N+1, 12) ndarray or None
        The stage references handed to the controller at each sample, None when not guided.
    guidance : str
        ``"off"`` (point-to-point), ``"planned"`` (a planned path), ``"no path"`` (the planner
        found none; flown point-to-point) or ``"tracking"`` (a trajectory).
    moving : tuple of Moving
        The scenario's moving obstacles (:mod:`quadlab.moving`), empty for none.
    obstacle_predictions : (M, N, n, 3) ndarray or None
        The predicted offsets of the n moving obstacles at the nodes 1..N handed to the
        controller at each sample [m]; None when flown without a prediction source.
    """

    t: np.ndarray
    states: np.ndarray
    controls: np.ndarray
    solve_t: np.ndarray
    predictions: np.ndarray
    planned_controls: np.ndarray
    measured: np.ndarray
    status: np.ndarray
    success: np.ndarray
    fallback: np.ndarray
    iterations: np.ndarray
    solve_time: np.ndarray
    cost: np.ndarray
    target: np.ndarray
    cylinders: np.ndarray
    boxes: np.ndarray
    scenario: str = ""
    dt: float = 0.1
    max_slack: np.ndarray | None = None
    law: np.ndarray | None = None
    estimated: np.ndarray | None = None
    disturbance: np.ndarray | None = None
    ending: str = "completed"
    path: np.ndarray | None = None
    references: np.ndarray | None = None
    guidance: str = "off"
    moving: tuple = ()
    obstacle_predictions: np.ndarray | None = None

    @property
    def obstacles(self) -> tuple:
        """The obstacles flown among, rebuilt from the stored tables."""
        return tuple(Cylinder(*row) for row in self.cylinders) + tuple(
            Box(*row) for row in self.boxes
        )

    def clearance(self) -> np.ndarray:
        """True clearance (K,) [m] of every plant state to the nearest obstacle (+inf if none),
        a moving one where it truly is at that plant step."""
        return np.minimum(min_clearance(self.states[:, POS], self.obstacles),
                          min_clearance_moving(self.states[:, POS], self.t, self.moving))

    def summary(self) -> Summary:
        """Target reached (final position error < 5 cm and speed < 5 cm/s), final error, minimum
        true clearance over every plant step, solve success rate and solve-time statistics."""
        final = self.states[-1]
        err = float(np.linalg.norm(final[POS] - self.target[POS]))
        speed = float(np.linalg.norm(final[VEL]))
        finite = bool(np.all(np.isfinite(self.states)))
        clearance = float(np.min(self.clearance())) if finite else float("nan")
        times = self.solve_time if len(self.solve_time) else np.zeros(1)
        crashed = self.ending == "floor" or bool(np.min(self.states[:, Z]) < 0)
        return Summary(
            reached=finite and not crashed and self.ending == "completed"
            and err < REACH_POSITION_TOL and speed < REACH_SPEED_TOL,
            final_error=err,
            final_speed=speed,
            min_clearance=clearance,
            collided=not (clearance > 0) or crashed,
            crashed=crashed,
            lost=crashed or self.ending != "completed" or not finite,
            success_rate=float(np.mean(self.success)) if len(self.success) else 0.0,
            n_solves=len(self.success),
            n_fallbacks=int(np.sum(self.fallback)),
            solve_median=float(np.median(times)),
            solve_p95=float(np.percentile(times, 95)),
            solve_max=float(np.max(times)),
        )

    def one_step_predictions(self) -> tuple[np.ndarray, np.ndarray]:
        """The one-step-ahead predictions: times (M,) [s] and states (M, 12) that each solve
        predicted for the next sample, ``predictions[:, 1]`` at ``solve_t + dt``."""
        return self.solve_t + self.dt, self.predictions[:, 1]

    def failures(self) -> dict[str, int]:
        """How many solves ended in each failing status, e.g. ``{"Infeasible_Problem_Detected":
        3}``; empty when every solve succeeded."""
        statuses, counts = np.unique(self.status[~self.success], return_counts=True)
        return {str(s): int(n) for s, n in zip(statuses, counts, strict=True)}
