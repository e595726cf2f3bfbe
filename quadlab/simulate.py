"""The multi-rate closed loop: plant RK4 at dt_plant, the controller every dt, first control held.

This is the seed's main program (its pseudo-code), made reusable. Each controller sample is a few
named steps:

    y    = sensor.measure(s)                          # the true state plus seeded noise
    s, d = estimator.update(y, a)                     # EKF on [s; d] (None: s = y, d = 0)
    ref  = steady_target(target, d)                   # the (s_ref, a_ref) that d implies
    ref  = guide.references(t, s, d)                  # or one per node along a planned path
    plan = controller.solve(s, ref, warm, d)          # or controller.fallback(previous, s)
    warm = controller.next_warm_start(plan)
    a    = plan.U[0]                                  # held for dt / dt_plant plant steps
    log the sample; fly the plant steps, logging t, s and a

The loop owns time and the log. The controller owns its plan, its warm start and its fallback
(the previous plan advanced one sample, or hover thrust when there is none yet), so the loop never
reaches into a plan's decision vector or multipliers.

The plant may differ from the controller's model (:class:`Plant`: other parameters, the other
Euler-rate model), feel a seeded wind (:class:`Wind`) and a deterministic shove (:class:`Push`),
and hand the controller a noisy measurement. Every random draw is seeded. The floor is an
obstacle: a plant that drops below z = 0 has crashed, and the flight ends there.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import TYPE_CHECKING, Literal

import casadi as ca
import numpy as np
from tqdm.auto import tqdm

from . import guidance as _guidance
from . import scenarios
from ._validate import boolean, choice, instance, integer, nonnegative, positive, seed, vector
from .dynamics import POS, VEL, VX, VY, VZ, Z, make_dynamics
from .estimation import EKF, MHE, EstimatorKind, make_estimator, steady_target
from .integrators import make_rk4
from .obstacles import Box, Cylinder, min_clearance
from .params import EulerRates, HoldWeights, QuadParams
from .sizes import N_INPUTS, N_STATES

if TYPE_CHECKING:
    from .nmpc import MPCSolution, WarmStart

log = logging.getLogger(__name__)

__all__ = ["Plant", "Push", "SimResult", "Summary", "Wind", "closed_loop", "make_plant_step"]

REACH_POSITION_TOL = 0.05  # m
REACH_SPEED_TOL = 0.05  # m/s
HOLD = HoldWeights()
"""The closed loop's default hold weights."""
NMPC_LAWS = ("nmpc", "nmpc-soft")  # the laws that are a successful solve
TAKE_OFF_HEIGHT = 0.05  # m: above it the vehicle has flown, and the floor becomes an obstacle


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
        instance("Plant.params", self.params, QuadParams)
        choice("Plant.euler_rates", self.euler_rates, EulerRates)
        if self.wind is not None:
            instance("Plant.wind", self.wind, Wind)
        if self.push is not None:
            instance("Plant.push", self.push, Push)
        if np.ndim(self.noise_std) == 0:  # one standard deviation for every state
            std = np.full(N_STATES, nonnegative("Plant.noise_std", self.noise_std))
        else:
            std = vector("Plant.noise_std", self.noise_std, N_STATES, minimum=0.0)
        object.__setattr__(self, "noise_std", tuple(float(v) for v in std))
        object.__setattr__(self, "noise_seed", seed("Plant.noise_seed", self.noise_seed))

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
        (``law != "nmpc"``).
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
        The control law that flew each sample: ``"nmpc"`` (the solve), ``"shifted"`` (the
        previous plan advanced one sample) or ``"hold"`` (no plan yet: hover thrust). None for
        a result built without it.
    estimated : (M, 12) ndarray or None
        The state the controller planned from: the estimator's estimate, or the measurement
        without one. None for a result built without it.
    disturbance : (M, 3) ndarray or None
        The disturbance force the controller was handed at each sample [N]: the estimator's
        estimate, 0 without one. None for a result built without it.
    ending : str
        Why the flight ended: ``"completed"`` (at t_end), ``"floor"`` (the plant dropped below
        z = 0: a crash), ``"non-finite"`` (the state blew up) or ``"gave up"``
        (``give_up_after`` failed solves in a row).
    path : (P, 3) ndarray or None
        The planned path flown [m] (the latest plan; a tracked trajectory, sampled), None for a
        plain point-to-point flight.
    references : (M, N+1, 12) ndarray or None
        The stage references handed to the controller at each sample, None when not guided.
    guidance : str
        ``"off"`` (point-to-point), ``"planned"`` (a planned path), ``"no path"`` (the planner
        found none; flown point-to-point) or ``"tracking"`` (a trajectory).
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
        crashed = self.ending == "floor" or bool(np.min(self.states[:, Z]) < 0)
        return Summary(
            reached=finite and not crashed and err < REACH_POSITION_TOL
            and speed < REACH_SPEED_TOL,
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
        _check_shapes(values, path)
        values["scenario"] = str(values["scenario"])
        values["dt"] = float(values["dt"])
        for name in ("ending", "guidance"):
            if name in values:
                values[name] = str(values[name])
        return cls(**values)


# Fields a result may lack (None, or "completed" for ending, when built without them).
_OPTIONAL = (
    "max_slack", "law", "estimated", "disturbance", "ending", "path", "references", "guidance",
)
_PER_SAMPLE = ("max_slack", "law")


def _check_shapes(values: dict, path: Path) -> None:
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
    for name in _PER_SAMPLE:
        if name in values:
            expected[name] = (M,)
    if "disturbance" in values:
        expected["disturbance"] = (M, 3)
    if "estimated" in values:
        expected["estimated"] = (M, N_STATES)
    for name in ("ending", "guidance"):
        if name in values:
            expected[name] = ()
    if "references" in values:
        expected["references"] = (M, N + 1, N_STATES)
    if "path" in values:
        expected["path"] = (length("path", 0, 2), 3)
    expected["cylinders"] = (length("cylinders", 0, 2), 5)
    expected["boxes"] = (length("boxes", 0, 2), 6)
    for name, shape in expected.items():
        got = np.shape(values[name])
        if got != shape or min(shape, default=0) < 0 or K < 1:
            raise ValueError(
                f"SimResult.load: {str(path)!r} has {name} of shape {got}, which does not fit "
                "a saved result"
            )
    text = ("status", "scenario", "law", "ending", "guidance")
    if any(values[name].dtype.kind != "U" for name in text if name in values):
        raise ValueError(f"SimResult.load: {str(path)!r} holds non-text status, scenario or law")


_CONTROLLER_NEEDS = ("solve", "fallback", "next_warm_start", "dt", "N", "params", "config")


def _check_controller(controller) -> None:
    missing = [name for name in _CONTROLLER_NEEDS if not hasattr(controller, name)]
    if missing:
        raise ValueError(
            f"controller must be an NMPC or provide {missing}, got {type(controller).__name__}"
        )


@dataclass(frozen=True)
class _Run:
    """The checked arguments of one flight.

    Attributes
    ----------
    scenario : Scenario
    plant : Plant
    dt_plant : float
        Plant RK4 step [s].
    steps_per_solve : int
        Plant steps per controller sample, dt / dt_plant, >= 1.
    n_steps : int
        Plant steps of the whole flight, >= 1.
    give_up_after : int or None
        Failed solves in a row that end the flight (None: never).
    estimator : EKF, MHE or None
        The disturbance estimator, reset for this flight (None: the nominal controller).
    correct_target : bool
        Hand the controller the steady (s_ref, a_ref) that the estimate implies.
    hold : HoldWeights or None
        The weights for holding the target, near it (None: the controller's own throughout).
    guide : PathGuide, TrackingGuide or None
        Where the stage references come from (None: the target at every node).
    """

    scenario: scenarios.Scenario
    plant: Plant
    dt_plant: float
    steps_per_solve: int
    n_steps: int
    give_up_after: int | None
    estimator: EKF | MHE | None = None
    correct_target: bool = True
    hold: HoldWeights | None = None
    guide: object = None

    @property
    def times(self) -> np.ndarray:
        """Plant time stamps (n_steps + 1,) [s], ``k dt_plant``."""
        return np.arange(self.n_steps + 1) * self.dt_plant


def _check_run(
    controller, scenario, t_end, dt_plant, plant, give_up_after, estimator=None,
    correct_target=True, hold=None, guidance=None,
) -> _Run:
    """The arguments of :func:`closed_loop`, checked, with their defaults filled in."""
    scenario = scenarios.get(scenario)
    _check_controller(controller)
    t_end = scenario.t_end if t_end is None else positive("t_end", t_end)
    if dt_plant is None:
        dt_plant = controller.config.dt_plant
    dt_plant = positive("dt_plant", dt_plant)
    ratio = controller.dt / dt_plant
    if abs(ratio - round(ratio)) > 1e-9 * max(ratio, 1.0) or round(ratio) < 1:
        raise ValueError(
            f"the NMPC's dt = {controller.dt!r} must be a whole multiple of dt_plant = {dt_plant!r}"
        )
    n_steps = round(t_end / dt_plant)
    if n_steps < 1:
        raise ValueError(f"t_end = {t_end!r} s is shorter than one plant step of {dt_plant!r} s")
    if give_up_after is not None:
        give_up_after = integer("give_up_after", give_up_after, minimum=1)
    plant = Plant(params=controller.params) if plant is None else instance("plant", plant, Plant)
    return _Run(
        scenario, plant, dt_plant, round(ratio), n_steps, give_up_after,
        _estimator(estimator, controller), boolean("correct_target", correct_target),
        _hold(hold, estimator), _guidance.make_guide(guidance, scenario, controller.config),
    )


def _hold(hold, estimator) -> HoldWeights | None:
    if isinstance(hold, str):
        choice("hold", hold, Literal["auto"])
        return HOLD if estimator is not None else None
    return None if hold is None else instance("hold", hold, HoldWeights)


def _estimator(estimator, controller) -> EKF | MHE | None:
    """The estimator by name, built on the controller's model, or the one given, reset."""
    if estimator is None:
        return None
    if isinstance(estimator, str):
        kind = choice("estimator", estimator, EstimatorKind)
        return make_estimator(
            kind, controller.params, controller.dt, euler_rates=controller.config.euler_rates
        )
    instance("estimator", estimator, (EKF, MHE))
    estimator.reset()
    return estimator


def _reference(run: _Run, controller, d: np.ndarray | None):
    """The target and thrusts to hand the controller: the steady pair under d, or the plain
    target (and hover thrust) without an estimate or without the correction."""
    target = run.scenario.target
    if d is None or not run.correct_target:
        return target, None
    try:
        return steady_target(target, d, controller.params)
    except ValueError:
        # An estimate that cancels gravity (a transient, far from any real wind) has no upright
        # steady state; aim at the plain target until the estimate settles.
        return target, None


class _Sensor:
    """What the controller sees: the true state plus the plant's seeded Gaussian noise."""

    def __init__(self, plant: Plant) -> None:
        self._std = np.asarray(plant.noise_std)
        self._rng = np.random.default_rng(plant.noise_seed)

    def measure(self, s: np.ndarray) -> np.ndarray:
        """The measurement (12,) of the true state ``s`` (12,); one draw per call."""
        return s + self._std * self._rng.standard_normal(N_STATES)


def _usable(sol: MPCSolution) -> bool:
    """Whether a solve may fly: it succeeded and its plan is finite."""
    return bool(sol.success and np.all(np.isfinite(sol.U)) and np.all(np.isfinite(sol.X)))


def _solve_or_fall_back(
    controller,
    measured: np.ndarray,
    target: np.ndarray,
    previous: MPCSolution | None,
    warm: WarmStart | None,
    t: float,
    d: np.ndarray | None = None,
    a_ref: np.ndarray | None = None,
    weights: HoldWeights | None = None,
) -> tuple[MPCSolution, MPCSolution]:
    """One controller sample: solve from the measurement, or let the controller fall back.

    Parameters
    ----------
    controller
        The NMPC (or any object with ``solve`` and ``fallback``).
    measured, target : (12,) ndarray
        The measured state and the target state.
    previous : MPCSolution or None
        The plan flown at the last sample (None before the first).
    warm : WarmStart or None
        The guess for this solve.
    t : float
        Time of the sample [s], for the log messages.
    d, a_ref : ndarray or None
        The disturbance estimate (3,) [N] and the steady thrusts (4,) [N] for the solve.
    weights : HoldWeights or None
        Weights for this solve instead of the controller's own.

    Returns
    -------
    solution, plan : MPCSolution
        What the solver returned, and the plan to fly: the solution itself when it is usable,
        else ``controller.fallback(previous, measured)``.
    """
    if d is None and weights is None and a_ref is None:
        sol = controller.solve(measured, target, warm)
    else:
        sol = controller.solve(measured, target, warm, d=d, a_ref=a_ref, weights=weights)
    if _usable(sol):
        return sol, sol
    plan = controller.fallback(previous, measured, d, a_ref, target)
    if plan.law in ("hold", "lqr"):
        log.warning(
            "t=%.2f s: solve failed (%s); flying the %s fallback", t, sol.status, plan.law,
        )
    else:
        log.warning("t=%.2f s: solve failed (%s); flying the shifted previous plan", t, sol.status)
    return sol, plan


_SAMPLE_ROWS = (
    "solve_t", "predictions", "planned_controls", "measured", "status", "success", "fallback",
    "iterations", "solve_time", "cost", "max_slack", "law", "estimated", "disturbance",
)


class _FlightLog:
    """The record of one flight as it goes: plant rows per step, controller rows per sample."""

    def __init__(self, run: _Run) -> None:
        self.t = run.times
        self.states = np.zeros((run.n_steps + 1, N_STATES))
        self.controls = np.zeros((run.n_steps + 1, N_INPUTS))
        self.states[0] = run.scenario.start
        self.ending = "completed"
        self.airborne = bool(run.scenario.start[Z] > TAKE_OFF_HEIGHT)
        self._rows: dict[str, list] = {name: [] for name in _SAMPLE_ROWS}
        self.references: list = []

    def sample(
        self, t: float, measured, sol: MPCSolution, plan: MPCSolution, s=None, d=None
    ) -> None:
        """Log one controller sample: the solver's report and the plan that flew."""
        row = {
            "solve_t": t,
            "predictions": plan.X,
            "planned_controls": plan.U,
            "measured": measured,
            "status": sol.status,
            "success": sol.success,
            "fallback": plan.law not in NMPC_LAWS,
            "iterations": sol.iterations,
            "solve_time": sol.solve_time,
            "cost": sol.cost,
            "max_slack": getattr(sol, "max_slack", 0.0),
            "law": plan.law,
            "estimated": measured if s is None else s,
            "disturbance": np.zeros(3) if d is None else d,
        }
        for name, value in row.items():
            self._rows[name].append(value)

    def result(
        self, controller, scenario: scenarios.Scenario, last: int, a, guide=None
    ) -> SimResult:
        """The SimResult of the flight up to plant step ``last``; ``a`` (4,) flew last; the
        guide (None: point-to-point) gives the path."""
        t, states, controls = self.t[: last + 1], self.states[: last + 1], self.controls[: last + 1]
        controls[-1] = controls[-2] if last else a
        rows, N = self._rows, controller.N

        def stacked(name: str, *shape: int) -> np.ndarray:
            return np.asarray(rows[name], dtype=float).reshape(-1, *shape)

        cylinders, boxes = _obstacle_table(scenario.obstacles)
        return SimResult(
            t=t,
            states=states,
            controls=controls,
            solve_t=np.asarray(rows["solve_t"], dtype=float),
            predictions=stacked("predictions", N + 1, N_STATES),
            planned_controls=stacked("planned_controls", N, N_INPUTS),
            measured=stacked("measured", N_STATES),
            status=np.asarray(rows["status"], dtype=str),
            success=np.asarray(rows["success"], dtype=bool),
            fallback=np.asarray(rows["fallback"], dtype=bool),
            iterations=np.asarray(rows["iterations"], dtype=int),
            solve_time=np.asarray(rows["solve_time"], dtype=float),
            cost=np.asarray(rows["cost"], dtype=float),
            target=np.asarray(scenario.target, dtype=float),
            cylinders=cylinders,
            boxes=boxes,
            scenario=scenario.name,
            dt=float(controller.dt),
            max_slack=np.asarray(rows["max_slack"], dtype=float),
            law=np.asarray(rows["law"], dtype=str),
            estimated=stacked("estimated", N_STATES),
            disturbance=stacked("disturbance", 3),
            ending=self.ending,
            path=None if guide is None else np.asarray(guide.path.points, dtype=float),
            references=None if guide is None else np.asarray(self.references, dtype=float),
            guidance="off" if guide is None else guide.status,
        )


def _plant_steps(step, record: _FlightLog, disturbance, a, k0: int, k1: int, bar) -> int | None:
    """Fly the plant steps k0..k1-1 with the thrusts ``a`` (4,) held, logging each.

    Returns the step at which the flight ends, or None when every step went through: the step
    before a state that is no longer finite, or the first state below the floor (z < 0) once
    the vehicle has flown, which is a crash. ``record.ending`` says which. Before take-off the
    floor carries the vehicle: the scenarios start on the ground, and a heavier plant must not
    count as crashed while its thrust is still building up.
    """
    for k in range(k0, k1):
        record.controls[k] = a
        s_next = np.asarray(step(record.states[k], np.concatenate([a, disturbance[k]]))).ravel()
        bar.update(1)
        if not np.all(np.isfinite(s_next)):
            log.error(
                "t=%.2f s: the plant state is no longer finite; the flight ends here", record.t[k]
            )
            record.ending = "non-finite"
            return k
        if s_next[Z] < 0 and not record.airborne:
            # Resting on the floor: its reaction stops the sink and its grip the slide.
            s_next[Z], s_next[VZ] = 0.0, max(s_next[VZ], 0.0)
            s_next[VX] = s_next[VY] = 0.0
        record.airborne = record.airborne or s_next[Z] > TAKE_OFF_HEIGHT
        record.states[k + 1] = s_next
        if s_next[Z] < 0:
            log.error("t=%.2f s: the vehicle hit the floor; the flight ends here", record.t[k + 1])
            record.ending = "floor"
            return k + 1
    return None


def _hold_weights(run: _Run, s: np.ndarray) -> HoldWeights | None:
    """The hold weights once the vehicle is within their radius of the target, else None."""
    hold = run.hold
    if hold is None or np.linalg.norm(s[POS] - run.scenario.target[POS]) >= hold.radius:
        return None
    return hold


# On the floor its reaction holds the vehicle up, so the model cannot tell an upward or a
# sideways disturbance from it; only a missing thrust (a heavier plant, d_z < 0) is visible.
_FLOOR_D_LOWER = np.array([0.0, 0.0, -np.inf])
_FLOOR_D_UPPER = np.zeros(3)


def _estimate(
    estimator, measured: np.ndarray, a_applied, flying: bool = True
) -> tuple[np.ndarray, np.ndarray | None]:
    """The state to plan from and the disturbance estimate: the estimator's, or the raw
    measurement and None without one. Before take-off the estimate is projected onto what the
    floor lets it see (see ``_FLOOR_D_*``), and the raw measurement is planned from."""
    if estimator is None:
        return measured, None
    est = estimator.update(measured, a_applied)
    if flying:
        return est.s, est.d
    return measured, estimator.project(_FLOOR_D_LOWER, _FLOOR_D_UPPER)


def _fly(controller, run: _Run, progress: bool) -> SimResult:
    """The multi-rate loop: one controller sample, then its plant steps, until the end."""
    sc, n = run.scenario, run.n_steps
    step = make_plant_step(run.plant, run.dt_plant)
    disturbance = run.plant.disturbance(run.times)
    sensor, record = _Sensor(run.plant), _FlightLog(run)
    plan, warm, failed_in_a_row, last, a = None, None, 0, n, None
    flying = bool(sc.start[Z] > TAKE_OFF_HEIGHT)
    if run.guide is not None:
        run.guide.begin(sc, controller)
    with tqdm(total=n, disable=not progress, desc=sc.name, unit="step", leave=False) as bar:
        for k in range(0, n, run.steps_per_solve):
            t = record.t[k]
            measured = sensor.measure(record.states[k])
            s, d = _estimate(run.estimator, measured, a, flying)
            flying = flying or measured[Z] > TAKE_OFF_HEIGHT
            s_ref, a_ref = _reference(run, controller, d)
            if run.guide is not None:  # the stage references of the path or trajectory
                s_ref, a_ref = run.guide.references(t, s, d if run.correct_target else None)
                record.references.append(np.broadcast_to(s_ref, (controller.N + 1, N_STATES)))
            weights = _hold_weights(run, s)
            sol, plan = _solve_or_fall_back(
                controller, s, s_ref, plan, warm, t, d, a_ref, weights
            )
            record.sample(t, measured, sol, plan, s, d)
            warm = controller.next_warm_start(plan)
            a = plan.U[0]
            failed_in_a_row = 0 if plan.law in NMPC_LAWS else failed_in_a_row + 1
            if run.give_up_after is not None and failed_in_a_row >= run.give_up_after:
                log.error(
                    "t=%.2f s: %d failed solves in a row; the flight ends here", t, failed_in_a_row
                )
                record.ending, last = "gave up", k
                break
            k_end = min(k + run.steps_per_solve, n)
            stopped = _plant_steps(step, record, disturbance, a, k, k_end, bar)
            if stopped is not None:
                last = stopped
                break
    return record.result(controller, sc, last, a, run.guide)


def closed_loop(
    controller,
    scenario: scenarios.Scenario | str,
    t_end: float | None = None,
    dt_plant: float | None = None,
    plant: Plant | None = None,
    progress: bool = False,
    give_up_after: int | None = None,
    estimator: EstimatorKind | EKF | MHE | None = "ekf",
    correct_target: bool = True,
    hold: HoldWeights | Literal["auto"] | None = "auto",
    guidance: _guidance.GuidanceMode | _guidance.Trajectory | object | None = "auto",
) -> SimResult:
    """Fly a scenario in closed loop.

    Parameters
    ----------
    controller : NMPC or any object with ``solve``, ``fallback``, ``next_warm_start``, ``dt``,
        ``N``, ``params`` and ``config``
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
    estimator : {"ekf", "mhe"}, EKF, MHE or None
        The disturbance estimator (:mod:`quadlab.estimation`), built on the controller's model.
        Default ``"ekf"``: offset-free control. ``None`` flies the nominal controller on the raw
        measurement with d = 0, as notebooks 03-08 do.
    correct_target : bool
        Hand the controller the steady state and thrusts that hold the vehicle at the target
        under the estimated d (:func:`quadlab.estimation.steady_target`). Default True; without
        it the control cost pulls towards hover thrust and leaves an offset.
    hold : HoldWeights, "auto" or None
        Stiffer weights for holding the target against gusts, used while the vehicle is within
        ``hold.radius`` of it. ``"auto"`` (the default): ``HoldWeights()`` (0.5 m) with an
        estimator, None without one, so that ``estimator=None`` alone gives the nominal
        controller of notebooks 03-08. None keeps the controller's own weights throughout.
    guidance : {"auto", "always"}, Trajectory, PathGuide, TrackingGuide or None
        Where the stage references come from (:mod:`quadlab.guidance`). ``"auto"`` (the
        default) plans a path when the straight line to the target crosses the keep-out
        region, and flies point-to-point otherwise; ``"always"`` plans every flight; a
        Trajectory is tracked in time; None flies point-to-point, as notebooks 03-05 do.

    Returns
    -------
    SimResult
        A failed solve never raises. The controller's fallback flies instead (the last good
        plan advanced to the current sample for up to three samples, then the LQR at hover, see
        :meth:`quadlab.nmpc.NMPC.fallback`), the next solve is warm started from it, and a
        warning is logged; ``status``, ``success``, ``fallback`` and ``law`` record every
        sample. A plant below the floor after take-off ends the flight as a crash. If the
        plant state stops being finite (a vehicle tumbling through the Euler-angle
        singularity), the flight ends there with an error in the log, and the result is
        shorter than ``t_end``; so it does after ``give_up_after`` failed solves in a row.

    Notes
    -----
    Every random draw (gusts, measurement noise) comes from a seeded generator, and IPOPT is
    deterministic, so the same inputs give bit-identical results apart from ``solve_time``.
    """
    run = _check_run(
        controller, scenario, t_end, dt_plant, plant, give_up_after, estimator, correct_target,
        hold, guidance,
    )
    return _fly(controller, run, progress)
