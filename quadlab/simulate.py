"""The multi-rate closed loop: plant RK4 at dt_plant, NMPC every dt, first control held.

This is the seed's main program (its pseudo-code), made reusable:

    s = scenario.start
    for every plant step t_k:
        if t_k is a multiple of dt:            # the NMPC's turn
            solution = controller.solve(measure(s), target, warm_start)
            a = solution.U[0]                  # or the shifted previous plan, if the solve failed
            warm_start = shifted plan
        s = RK4_plant(s, a [, wind], dt_plant)
        log t, s, a
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field, fields, replace
from pathlib import Path

import casadi as ca
import numpy as np
from tqdm.auto import tqdm

from .dynamics import N_INPUTS, N_STATES, POS, VEL, hover_thrust, make_dynamics
from .integrators import make_rk4
from .layout import shift_rows
from .obstacles import Box, Cylinder, min_clearance
from .params import EulerRates, QuadParams
from .scenarios import Scenario
from .scenarios import get as get_scenario

log = logging.getLogger(__name__)

__all__ = ["Plant", "SimResult", "Summary", "Wind", "closed_loop", "make_plant_step"]

REACH_POSITION_TOL = 0.05  # m
REACH_SPEED_TOL = 0.05  # m/s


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
        Seed of the gust sequence.
    """

    mean: tuple = (0.0, 0.0, 0.0)
    gust_std: float = 0.0
    gust_period: float = 0.5
    seed: int = 0

    def __post_init__(self) -> None:
        mean = np.asarray(self.mean, dtype=float)
        if mean.shape != (3,) or not np.all(np.isfinite(mean)):
            raise ValueError(f"Wind.mean must be 3 finite numbers, got {self.mean!r}")
        object.__setattr__(self, "mean", tuple(float(v) for v in mean))
        if not (np.isfinite(self.gust_std) and self.gust_std >= 0):
            raise ValueError(f"Wind.gust_std must be >= 0, got {self.gust_std!r}")
        if not (np.isfinite(self.gust_period) and self.gust_period > 0):
            raise ValueError(f"Wind.gust_period must be > 0, got {self.gust_period!r}")

    def forces(self, t: np.ndarray) -> np.ndarray:
        """The force (K, 3) [N] at the times t (K,) [s]."""
        rng = np.random.default_rng(self.seed)
        slot = np.floor(np.asarray(t) / self.gust_period + 1e-9).astype(int)
        gusts = rng.normal(0.0, self.gust_std, size=(int(slot.max()) + 1, 3))
        return np.asarray(self.mean) + gusts[slot]


@dataclass(frozen=True)
class Plant:
    """The simulated vehicle: its own parameters and model, which may differ from the NMPC's.

    Parameters
    ----------
    params : QuadParams
        True physical parameters (set them off the controller's for model mismatch).
    euler_rates : {"full", "small_angle"}
    wind : Wind, optional
    noise_std : (12,) tuple of float or float
        Standard deviation of the state-measurement noise the NMPC sees, >= 0.
    noise_seed : int
    """

    params: QuadParams = field(default_factory=QuadParams)
    euler_rates: EulerRates = "full"
    wind: Wind | None = None
    noise_std: tuple | float = 0.0
    noise_seed: int = 0

    def __post_init__(self) -> None:
        if not isinstance(self.params, QuadParams):
            raise ValueError(f"Plant.params must be a QuadParams, got {self.params!r}")
        std = np.broadcast_to(np.asarray(self.noise_std, dtype=float), (N_STATES,))
        if not np.all(np.isfinite(std)) or np.any(std < 0):
            raise ValueError(f"Plant.noise_std must be >= 0 and finite, got {self.noise_std!r}")
        object.__setattr__(self, "noise_std", tuple(float(v) for v in std))
        if self.euler_rates not in ("full", "small_angle"):
            raise ValueError(f"Plant.euler_rates must be 'full' or 'small_angle', got "
                             f"{self.euler_rates!r}")


_PLANT_CACHE: dict = {}


def make_plant_step(plant: Plant, dt_plant: float) -> ca.Function:
    """The plant's RK4 step ``(s, [a; F_wind]) -> s_next`` over dt_plant, cached per plant."""
    key = (plant.params, plant.euler_rates, float(dt_plant))
    if key not in _PLANT_CACHE:
        f = make_dynamics(plant.params, plant.euler_rates, disturbance=True)
        _PLANT_CACHE[key] = make_rk4(f, dt_plant)
    return _PLANT_CACHE[key]


def _obstacle_table(obstacles) -> tuple[np.ndarray, np.ndarray]:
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
    success_rate: float
    n_solves: int
    n_fallbacks: int
    solve_median: float
    solve_p95: float
    solve_max: float

    def __str__(self) -> str:
        return (
            f"reached={self.reached} final_error={self.final_error:.3f} m "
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
        Whether the solve succeeded, and whether the shifted previous plan was used instead.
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

    @property
    def obstacles(self) -> tuple:
        """The obstacles flown among, rebuilt from the stored tables."""
        return tuple(Cylinder(*row) for row in self.cylinders) + tuple(
            Box(*row) for row in self.boxes
        )

    def clearance(self) -> np.ndarray:
        """True clearance (K,) [m] of every plant state to the nearest obstacle (+inf if none)."""
        return min_clearance(self.states[:, POS], self.obstacles)

    def summary(self) -> Summary:
        """Target reached (final position error < 5 cm and speed < 5 cm/s), final error, minimum
        true clearance over every plant step, solve success rate and solve-time statistics."""
        final = self.states[-1]
        err = float(np.linalg.norm(final[POS] - self.target[POS]))
        speed = float(np.linalg.norm(final[VEL]))
        finite = bool(np.all(np.isfinite(self.states)))
        clearance = float(np.min(self.clearance())) if finite else float("nan")
        times = self.solve_time if len(self.solve_time) else np.zeros(1)
        return Summary(
            reached=finite and err < REACH_POSITION_TOL and speed < REACH_SPEED_TOL,
            final_error=err,
            final_speed=speed,
            min_clearance=clearance,
            collided=not (clearance > 0),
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

    def save(self, path) -> Path:
        """Write every array to an ``.npz`` file; :meth:`load` reads it back exactly."""
        path = Path(path)
        data = {f.name: getattr(self, f.name) for f in fields(self)}
        np.savez_compressed(path, **{k: np.asarray(v) for k, v in data.items()})
        return path if path.suffix == ".npz" else path.with_name(path.name + ".npz")

    @classmethod
    def load(cls, path) -> SimResult:
        """Read a result written by :meth:`save`; ``ValueError`` for a missing or bad file."""
        path = Path(path)
        if not path.is_file():
            raise ValueError(f"SimResult.load: no such file {str(path)!r}")
        try:
            with np.load(path, allow_pickle=False) as data:
                missing = [f.name for f in fields(cls) if f.name not in data.files]
                if missing:
                    raise ValueError(f"SimResult.load: {str(path)!r} lacks fields {missing}")
                values = {f.name: data[f.name] for f in fields(cls)}
        except ValueError:
            raise
        except Exception as exc:  # zipfile, pickle and OS errors all mean "not a result file"
            raise ValueError(f"SimResult.load: {str(path)!r} is not a valid .npz: {exc}") from None
        values["scenario"] = str(values["scenario"])
        values["dt"] = float(values["dt"])
        return cls(**values)


def closed_loop(
    controller,
    scenario: Scenario | str,
    t_end: float | None = None,
    dt_plant: float | None = None,
    plant: Plant | None = None,
    progress: bool = False,
) -> SimResult:
    """Fly a scenario in closed loop.

    Parameters
    ----------
    controller : NMPC or any object with ``solve``, ``next_warm_start``, ``dt``, ``N`` and
        ``params``
        Built for the scenario's obstacles.
    scenario : Scenario or str
        What to fly (a name is looked up with :func:`quadlab.scenarios.get`).
    t_end : float, optional
        Flight time [s]; default ``scenario.t_end``.
    dt_plant : float, optional
        Plant RK4 step [s]; ``controller.dt`` must be a whole multiple of it. Default: the
        controller's ``config.dt_plant`` (0.01 s).
    plant : Plant, optional
        The simulated vehicle; default: the controller's parameters, full model, no wind or
        noise.
    progress : bool
        Show a tqdm progress bar.

    Returns
    -------
    SimResult
        A failed solve never raises: the shifted previous plan is used, and the log says so.
    """
    scenario = get_scenario(scenario)
    t_end = scenario.t_end if t_end is None else t_end
    if not (isinstance(t_end, (int, float)) and np.isfinite(t_end) and t_end > 0):
        raise ValueError(f"t_end must be a positive number of seconds, got {t_end!r}")
    if dt_plant is None:
        dt_plant = controller.config.dt_plant
    if not (isinstance(dt_plant, (int, float)) and np.isfinite(dt_plant) and dt_plant > 0):
        raise ValueError(f"dt_plant must be > 0, got {dt_plant!r}")
    ratio = controller.dt / dt_plant
    if abs(ratio - round(ratio)) > 1e-9 * max(ratio, 1.0) or round(ratio) < 1:
        raise ValueError(
            f"the NMPC's dt = {controller.dt!r} must be a whole multiple of dt_plant = {dt_plant!r}"
        )
    steps_per_solve = round(ratio)
    plant = Plant(params=controller.params) if plant is None else plant
    if not isinstance(plant, Plant):
        raise ValueError(f"plant must be a Plant, got {type(plant).__name__}")
    step = make_plant_step(plant, dt_plant)

    n_steps = round(t_end / dt_plant)
    t = np.arange(n_steps + 1) * dt_plant
    wind = plant.wind.forces(t) if plant.wind is not None else np.zeros((n_steps + 1, 3))
    noise_rng = np.random.default_rng(plant.noise_seed)
    noise_std = np.asarray(plant.noise_std)

    states = np.zeros((n_steps + 1, N_STATES))
    controls = np.zeros((n_steps + 1, N_INPUTS))
    states[0] = scenario.start
    log_rows: dict[str, list] = {k: [] for k in (
        "solve_t", "predictions", "planned_controls", "measured", "status", "success",
        "fallback", "iterations", "solve_time", "cost",
    )}
    plan = None
    warm = None
    a = np.full(N_INPUTS, hover_thrust(controller.params))
    bar = tqdm(total=n_steps, disable=not progress, desc=scenario.name, unit="step", leave=False)
    for k in range(n_steps):
        if k % steps_per_solve == 0:
            measured = states[k] + noise_std * noise_rng.standard_normal(N_STATES)
            sol = controller.solve(measured, scenario.target, warm)
            usable = sol.success and np.all(np.isfinite(sol.U)) and np.all(np.isfinite(sol.X))
            if usable:
                plan = sol
                a = sol.U[0]
                warm = controller.next_warm_start(sol)
                predicted_X, predicted_U = sol.X, sol.U
            else:
                log.warning(
                    "t=%.2f s: solve failed (%s); flying the shifted previous plan",
                    t[k], sol.status,
                )
                if plan is not None:
                    # Fall back on the last good plan, shifted to now, and warm start from it.
                    shifted = plan.shifted()
                    plan = _shifted_solution(plan, shifted)
                    a = plan.U[0]
                    warm = shifted
                    predicted_X, predicted_U = plan.X, plan.U
                else:
                    # No plan yet: hold hover thrust and try again cold at the next sample.
                    warm = None
                    predicted_X = np.tile(measured, (controller.N + 1, 1))
                    predicted_U = np.tile(a, (controller.N, 1))
            log_rows["solve_t"].append(t[k])
            log_rows["predictions"].append(predicted_X)
            log_rows["planned_controls"].append(predicted_U)
            log_rows["measured"].append(measured)
            log_rows["status"].append(sol.status)
            log_rows["success"].append(sol.success)
            log_rows["fallback"].append(not usable)
            log_rows["iterations"].append(sol.iterations)
            log_rows["solve_time"].append(sol.solve_time)
            log_rows["cost"].append(sol.cost)
        controls[k] = a
        u = np.concatenate([a, wind[k]])
        states[k + 1] = np.asarray(step(states[k], u)).ravel()
        bar.update(1)
    bar.close()
    controls[-1] = controls[-2] if n_steps else a
    cylinders, boxes = _obstacle_table(scenario.obstacles)
    N = controller.N
    return SimResult(
        t=t,
        states=states,
        controls=controls,
        solve_t=np.asarray(log_rows["solve_t"], dtype=float),
        predictions=np.asarray(log_rows["predictions"], dtype=float).reshape(-1, N + 1, N_STATES),
        planned_controls=np.asarray(log_rows["planned_controls"], dtype=float).reshape(
            -1, N, N_INPUTS
        ),
        measured=np.asarray(log_rows["measured"], dtype=float).reshape(-1, N_STATES),
        status=np.asarray(log_rows["status"], dtype=str),
        success=np.asarray(log_rows["success"], dtype=bool),
        fallback=np.asarray(log_rows["fallback"], dtype=bool),
        iterations=np.asarray(log_rows["iterations"], dtype=int),
        solve_time=np.asarray(log_rows["solve_time"], dtype=float),
        cost=np.asarray(log_rows["cost"], dtype=float),
        target=np.asarray(scenario.target, dtype=float),
        cylinders=cylinders,
        boxes=boxes,
        scenario=scenario.name,
        dt=float(controller.dt),
    )


def _shifted_solution(plan, shifted):
    """The previous plan, advanced by one sample, as a solution-like object."""
    return replace(
        plan,
        U=shift_rows(plan.U),
        X=shift_rows(plan.X),
        W=shifted.W,
        lam_x=shifted.lam_x,
        lam_g=shifted.lam_g,
    )
