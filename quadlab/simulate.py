"""The multi-rate closed loop: plant RK4 at dt_plant, NMPC every dt, first control held.

This is the seed's main program (its pseudo-code), made reusable:

    s = scenario.start
    for every plant step t_k:
        if t_k is a multiple of dt:            # the NMPC's turn
            solution = controller.solve(measure(s), target, warm_start)
            a = solution.U[0]                  # or the shifted previous plan, if the solve failed
            warm_start = shifted plan
        s = RK4_plant(s, a [, wind + push], dt_plant)
        log t, s, a

The plant may differ from the controller's model (:class:`Plant`: other parameters, the other
Euler-rate model), feel a seeded wind (:class:`Wind`) and a deterministic shove (:class:`Push`),
and hand the controller a noisy measurement. Every random draw is seeded.
"""

from __future__ import annotations

import logging
import math
import numbers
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

__all__ = ["Plant", "Push", "SimResult", "Summary", "Wind", "closed_loop", "make_plant_step"]

REACH_POSITION_TOL = 0.05  # m
REACH_SPEED_TOL = 0.05  # m/s


def _real(owner: str, name: str, value) -> float:
    """A finite real number, or ``ValueError`` naming the field and the value."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise ValueError(f"{owner}.{name} must be a real number, got {value!r}")
    if not math.isfinite(value):
        raise ValueError(f"{owner}.{name} must be finite, got {value!r}")
    return float(value)


def _seed(owner: str, name: str, value) -> int:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Integral) or value < 0:
        raise ValueError(f"{owner}.{name} must be an integer >= 0, got {value!r}")
    return int(value)


def _force(owner: str, name: str, value) -> tuple[float, float, float]:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{owner}.{name} must be 3 finite numbers [N], got {value!r}") from None
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{owner}.{name} must be 3 finite numbers [N], got {value!r}")
    return tuple(float(v) for v in arr)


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
        object.__setattr__(self, "mean", _force("Wind", "mean", self.mean))
        if not _real("Wind", "gust_std", self.gust_std) >= 0:
            raise ValueError(f"Wind.gust_std must be >= 0, got {self.gust_std!r}")
        if not _real("Wind", "gust_period", self.gust_period) > 0:
            raise ValueError(f"Wind.gust_period must be > 0, got {self.gust_period!r}")
        object.__setattr__(self, "seed", _seed("Wind", "seed", self.seed))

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
        object.__setattr__(self, "force", _force("Push", "force", self.force))
        if not _real("Push", "t_start", self.t_start) >= 0:
            raise ValueError(f"Push.t_start must be >= 0, got {self.t_start!r}")
        if not _real("Push", "duration", self.duration) > 0:
            raise ValueError(f"Push.duration must be > 0, got {self.duration!r}")

    def forces(self, t: np.ndarray) -> np.ndarray:
        """The force (K, 3) [N] at the times t (K,) [s]."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        # Half a microsecond of slack so that rounding in t = k dt_plant never drops a step.
        on = (t >= self.t_start - 5e-7) & (t < self.t_start + self.duration - 5e-7)
        return on[:, None] * np.asarray(self.force)[None, :]


@dataclass(frozen=True)
class Plant:
    """The simulated vehicle: its own parameters and model, which may differ from the NMPC's.

    Parameters
    ----------
    params : QuadParams
        True physical parameters (set them off the controller's for model mismatch, e.g.
        ``QuadParams().scaled(mass=1.2, inertia=1.2)``).
    euler_rates : {"full", "small_angle"}
    wind : Wind, optional
    noise_std : (12,) tuple of float or float
        Standard deviation of the state-measurement noise the NMPC sees, >= 0, in the units of
        each state.
    noise_seed : int
        Seed of the measurement noise, >= 0.
    push : Push, optional
        A deterministic shove, added to the wind.
    """

    params: QuadParams = field(default_factory=QuadParams)
    euler_rates: EulerRates = "full"
    wind: Wind | None = None
    noise_std: tuple | float = 0.0
    noise_seed: int = 0
    push: Push | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.params, QuadParams):
            raise ValueError(f"Plant.params must be a QuadParams, got {self.params!r}")
        if self.euler_rates not in ("full", "small_angle"):
            raise ValueError(f"Plant.euler_rates must be 'full' or 'small_angle', got "
                             f"{self.euler_rates!r}")
        if self.wind is not None and not isinstance(self.wind, Wind):
            raise ValueError(f"Plant.wind must be a Wind or None, got {self.wind!r}")
        if self.push is not None and not isinstance(self.push, Push):
            raise ValueError(f"Plant.push must be a Push or None, got {self.push!r}")
        try:
            std = np.broadcast_to(np.asarray(self.noise_std, dtype=float), (N_STATES,))
        except (TypeError, ValueError):
            raise ValueError(
                f"Plant.noise_std must be one number or {N_STATES} numbers, got {self.noise_std!r}"
            ) from None
        if not np.all(np.isfinite(std)) or np.any(std < 0):
            raise ValueError(f"Plant.noise_std must be >= 0 and finite, got {self.noise_std!r}")
        object.__setattr__(self, "noise_std", tuple(float(v) for v in std))
        object.__setattr__(self, "noise_seed", _seed("Plant", "noise_seed", self.noise_seed))

    def disturbance(self, t: np.ndarray) -> np.ndarray:
        """The total external force (K, 3) [N], wind plus push, at the times t (K,) [s]."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        force = np.zeros((len(t), 3))
        if self.wind is not None:
            force += self.wind.forces(t)
        if self.push is not None:
            force += self.push.forces(t)
        return force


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
    max_slack : (M,) ndarray or None
        Largest slack of each solve (soft constraints; 0 for hard ones), how far it let the
        plan into a buffer [units of the constraint: m^2 for a cylinder]. None for a result
        built without it.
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

    def failures(self) -> dict[str, int]:
        """How many solves ended in each failing status, e.g. ``{"Infeasible_Problem_Detected":
        3}``; empty when every solve succeeded."""
        statuses, counts = np.unique(self.status[~self.success], return_counts=True)
        return {str(s): int(n) for s, n in zip(statuses, counts, strict=True)}

    def save(self, path) -> Path:
        """Write every array to an ``.npz`` file; :meth:`load` reads it back exactly."""
        path = Path(path)
        data = {f.name: getattr(self, f.name) for f in fields(self)}
        data = {k: v for k, v in data.items() if v is not None}
        np.savez_compressed(path, **{k: np.asarray(v) for k, v in data.items()})
        return path if path.suffix == ".npz" else path.with_name(path.name + ".npz")

    @classmethod
    def load(cls, path) -> SimResult:
        """Read a result written by :meth:`save`; ``ValueError`` for a missing or bad file."""
        path = Path(path)
        if not path.is_file():
            raise ValueError(f"SimResult.load: no such file {str(path)!r}")
        try:
            data = np.load(path, allow_pickle=False)
            if not hasattr(data, "files"):
                raise ValueError("it holds a single array, not a saved result")
            with data:
                names = [f.name for f in fields(cls)]
                missing = [n for n in names if n not in data.files and n not in _OPTIONAL]
                if missing:
                    raise ValueError(f"it lacks the fields {missing}")
                values = {n: data[n] for n in names if n in data.files}
        except Exception as exc:  # zipfile, pickle, OS and format errors: "not a result file"
            raise ValueError(
                f"SimResult.load: {str(path)!r} is not a valid result file: {exc}"
            ) from None
        _check_layout(values, path)
        values["scenario"] = str(values["scenario"])
        values["dt"] = float(values["dt"])
        return cls(**values)


_OPTIONAL = ("max_slack",)  # fields a result may lack (None when built without them)


def _check_layout(values: dict, path: Path) -> None:
    """Raise ``ValueError`` unless the loaded arrays have the shapes a SimResult needs."""

    def length(name: str, axis: int, ndim: int) -> int:
        shape = np.shape(values[name])
        return shape[axis] if len(shape) == ndim else -1

    K, M = length("t", 0, 1), length("solve_t", 0, 1)
    N = length("planned_controls", 1, 3)
    expected = {
        "t": (K,),
        "states": (K, N_STATES),
        "controls": (K, N_INPUTS),
        "solve_t": (M,),
        "predictions": (M, N + 1, N_STATES),
        "planned_controls": (M, N, N_INPUTS),
        "measured": (M, N_STATES),
        "status": (M,),
        "success": (M,),
        "fallback": (M,),
        "iterations": (M,),
        "solve_time": (M,),
        "cost": (M,),
        "target": (N_STATES,),
        "scenario": (),
        "dt": (),
    }
    if "max_slack" in values:
        expected["max_slack"] = (M,)
    expected["cylinders"] = (length("cylinders", 0, 2), 5)
    expected["boxes"] = (length("boxes", 0, 2), 6)
    for name, shape in expected.items():
        got = np.shape(values[name])
        if got != shape or min(shape, default=0) < 0 or K < 1:
            raise ValueError(
                f"SimResult.load: {str(path)!r} has {name} of shape {got}, which does not fit "
                "a saved result"
            )
    if values["status"].dtype.kind != "U" or values["scenario"].dtype.kind != "U":
        raise ValueError(f"SimResult.load: {str(path)!r} holds non-text status or scenario")


def _check_controller(controller) -> None:
    missing = [
        name
        for name in ("solve", "next_warm_start", "dt", "N", "params", "config")
        if not hasattr(controller, name)
    ]
    if missing:
        raise ValueError(
            f"controller must be an NMPC or provide {missing}, got {type(controller).__name__}"
        )


def _positive_time(name: str, value) -> float:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise ValueError(f"{name} must be a positive number of seconds, got {value!r}")
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be a positive number of seconds, got {value!r}")
    return float(value)


def closed_loop(
    controller,
    scenario: Scenario | str,
    t_end: float | None = None,
    dt_plant: float | None = None,
    plant: Plant | None = None,
    progress: bool = False,
    give_up_after: int | None = None,
) -> SimResult:
    """Fly a scenario in closed loop.

    Parameters
    ----------
    controller : NMPC or any object with ``solve``, ``next_warm_start``, ``dt``, ``N``,
        ``params`` and ``config``
        Built for the scenario's obstacles.
    scenario : Scenario or str
        What to fly (a name is looked up with :func:`quadlab.scenarios.get`).
    t_end : float, optional
        Flight time [s], >= dt_plant; default ``scenario.t_end``.
    dt_plant : float, optional
        Plant RK4 step [s]; ``controller.dt`` must be a whole multiple of it. Default: the
        controller's ``config.dt_plant`` (0.01 s).
    plant : Plant, optional
        The simulated vehicle; default: the controller's parameters, full model, no wind or
        noise.
    progress : bool
        Show a tqdm progress bar.
    give_up_after : int, optional
        End the flight after this many failed solves in a row, >= 1: the controller has lost
        the vehicle, and flying a stale plan on would only waste time. Default: fly on to
        ``t_end`` whatever happens.

    Returns
    -------
    SimResult
        A failed solve never raises. The controller flies the last good plan, shifted to the
        current sample (hover thrust if there is none yet), warm starts the next solve from it,
        and logs a warning; ``status``, ``success`` and ``fallback`` record every solve. If the
        plant state stops being finite (a vehicle tumbling through the Euler-angle singularity),
        the flight ends there with an error in the log, and the result is shorter than
        ``t_end``; so it does after ``give_up_after`` failed solves in a row.

    Notes
    -----
    Every random draw (gusts, measurement noise) comes from a seeded generator, and IPOPT is
    deterministic, so the same inputs give bit-identical results apart from ``solve_time``.
    """
    scenario = get_scenario(scenario)
    _check_controller(controller)
    t_end = scenario.t_end if t_end is None else _positive_time("t_end", t_end)
    if dt_plant is None:
        dt_plant = controller.config.dt_plant
    dt_plant = _positive_time("dt_plant", dt_plant)
    ratio = controller.dt / dt_plant
    if abs(ratio - round(ratio)) > 1e-9 * max(ratio, 1.0) or round(ratio) < 1:
        raise ValueError(
            f"the NMPC's dt = {controller.dt!r} must be a whole multiple of dt_plant = {dt_plant!r}"
        )
    steps_per_solve = round(ratio)
    n_steps = round(t_end / dt_plant)
    if n_steps < 1:
        raise ValueError(f"t_end = {t_end!r} s is shorter than one plant step of {dt_plant!r} s")
    if give_up_after is not None and (
        isinstance(give_up_after, (bool, np.bool_))
        or not isinstance(give_up_after, numbers.Integral)
        or give_up_after < 1
    ):
        raise ValueError(f"give_up_after must be an integer >= 1 or None, got {give_up_after!r}")
    plant = Plant(params=controller.params) if plant is None else plant
    if not isinstance(plant, Plant):
        raise ValueError(f"plant must be a Plant, got {type(plant).__name__}")
    step = make_plant_step(plant, dt_plant)

    t = np.arange(n_steps + 1) * dt_plant
    disturbance = plant.disturbance(t)
    noise_rng = np.random.default_rng(plant.noise_seed)
    noise_std = np.asarray(plant.noise_std)

    states = np.zeros((n_steps + 1, N_STATES))
    controls = np.zeros((n_steps + 1, N_INPUTS))
    states[0] = scenario.start
    log_rows: dict[str, list] = {k: [] for k in (
        "solve_t", "predictions", "planned_controls", "measured", "status", "success",
        "fallback", "iterations", "solve_time", "cost", "max_slack",
    )}
    plan = None
    warm = None
    a = np.full(N_INPUTS, hover_thrust(controller.params))
    last = n_steps
    failed_in_a_row = 0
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
            elif plan is not None:
                log.warning(
                    "t=%.2f s: solve failed (%s); flying the shifted previous plan",
                    t[k], sol.status,
                )
                # Fall back on the last good plan, shifted to now, and warm start from it.
                shifted = plan.shifted()
                plan = _shifted_solution(plan, shifted)
                a = plan.U[0]
                warm = shifted
                predicted_X, predicted_U = plan.X, plan.U
            else:
                log.warning(
                    "t=%.2f s: solve failed (%s) and there is no plan yet; holding %s thrust",
                    t[k], sol.status, "hover" if k == 0 else "the last",
                )
                # Try again cold at the next sample.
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
            log_rows["max_slack"].append(getattr(sol, "max_slack", 0.0))
            failed_in_a_row = 0 if usable else failed_in_a_row + 1
            if give_up_after is not None and failed_in_a_row >= give_up_after:
                log.error(
                    "t=%.2f s: %d failed solves in a row; the flight ends here", t[k],
                    failed_in_a_row,
                )
                last = k
                break
        controls[k] = a
        u = np.concatenate([a, disturbance[k]])
        s_next = np.asarray(step(states[k], u)).ravel()
        bar.update(1)
        if not np.all(np.isfinite(s_next)):
            log.error("t=%.2f s: the plant state is no longer finite; the flight ends here", t[k])
            last = k
            break
        states[k + 1] = s_next
    bar.close()
    t, states, controls = t[: last + 1], states[: last + 1], controls[: last + 1]
    controls[-1] = controls[-2] if last else a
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
        max_slack=np.asarray(log_rows["max_slack"], dtype=float),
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
