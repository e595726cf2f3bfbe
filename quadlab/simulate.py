"""The closed loop: the plant's RK4 every dt_plant, the controller every control period, its first
control held (the control period is the controller's ``control_period``, dt by default).

One controller sample is a few named steps (:func:`closed_loop`):

    y    = plant.measure(s)                        # the true state plus seeded noise
    s, d = estimator.update(y, a)                  # an estimator object (None: s = y, d = 0)
    ref  = reference(t, s, d)                      # a reference object (None: the fixed target)
    plan = controller.step(s, ref, d)              # NMPC, RTI, or a Supervisor wrapping one
    a    = plan.U[0]                               # held for dt / dt_plant plant steps

The loop owns time and the log. The controller owns its plan and its warm start, the supervisor
(:mod:`quadlab.safety`) the retries and the fallback, the estimator its covariance and the
reference its path. The loop never reaches into a plan's decision vector or multipliers.

The plant (:class:`Plant`) may differ from the controller's model, feel a seeded wind
(:class:`Wind`) and a deterministic shove (:class:`Push`), and hand the controller a noisy
measurement. The floor is an obstacle: a plant that drops below z = 0 after take-off has
crashed, and the flight ends there.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field, replace

import casadi as ca
import numpy as np
from tqdm.auto import tqdm

from . import scenarios
from ._validate import choice, instance, nonnegative, positive, seed, vector
from .dynamics import VX, VY, VZ, Z, hover_thrust, make_dynamics
from .flight import (
    NMPC_LAWS,
    REACH_POSITION_TOL,
    REACH_SPEED_TOL,
    SimResult,
    Summary,
    obstacle_table,
)
from .forces import Push, Wind
from .grid import node_offsets
from .integrators import make_rk4
from .ocp import StageReference
from .params import EulerRates, QuadParams
from .sizes import N_INPUTS, N_STATES

log = logging.getLogger(__name__)

__all__ = [
    "NMPC_LAWS",
    "REACH_POSITION_TOL",
    "REACH_SPEED_TOL",
    "Plant",
    "Push",
    "SimResult",
    "Summary",
    "Wind",
    "closed_loop",
    "make_plant_step",
]

TAKE_OFF_HEIGHT = 0.05  # m: above it the vehicle has flown, and the floor becomes an obstacle
# On the floor its reaction holds the vehicle up, so the model cannot tell an upward or a
# sideways disturbance from it; only a missing thrust (a heavier plant, d_z < 0) is visible.
_FLOOR_D_LOWER = np.array([0.0, 0.0, -np.inf])
_FLOOR_D_UPPER = np.zeros(3)
_CONTROLLER = ("step", "reset", "N", "dt", "params")  # what the loop asks of a controller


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
    dt_plant : float
        The plant's RK4 step [s], > 0; the controller's dt must be a whole multiple of it.
        Default 0.01.
    """

    params: QuadParams = field(default_factory=QuadParams)
    euler_rates: EulerRates = "full"
    wind: Wind | None = None
    noise_std: tuple | float = 0.0
    noise_seed: int = 0
    push: Push | None = None
    dt_plant: float = 0.01

    def __post_init__(self) -> None:
        instance("Plant.params", self.params, QuadParams)
        object.__setattr__(self, "dt_plant", positive("Plant.dt_plant", self.dt_plant))
        choice("Plant.euler_rates", self.euler_rates, EulerRates)
        if self.wind is not None:
            instance("Plant.wind", self.wind, Wind)
        if self.push is not None:
            instance("Plant.push", self.push, Push)
        if np.ndim(self.noise_std) == 0:  # one standard deviation for every state
            std = np.full(N_STATES, nonnegative("Plant.noise_std", self.noise_std))
        else:
            std = vector("Plant.noise_std", self.noise_std, N_STATES, minimum=0.0)
        object.__setattr__(self, "noise_std", tuple(np.asarray(std, dtype=float).tolist()))
        object.__setattr__(self, "noise_seed", seed("Plant.noise_seed", self.noise_seed))

    def steps_per_sample(self, dt: float, name: str = "dt") -> int:
        """Plant steps per controller sample of ``dt`` [s]; ``ValueError`` unless dt is a
        whole multiple of dt_plant (the message calls it the controller's ``name``)."""
        # dt / dt_plant is a float quotient: 0.3 / 0.1 is 2.9999999999999996, still whole.
        ratio = positive(name, dt) / self.dt_plant
        if abs(ratio - round(ratio)) > 1e-9 * max(ratio, 1.0) or round(ratio) < 1:
            raise ValueError(f"the controller's {name} = {dt!r} must be a whole multiple of "
                             f"Plant.dt_plant = {self.dt_plant!r}")
        return round(ratio)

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


def make_plant_step(plant: Plant) -> ca.Function:
    """The plant's RK4 step ``(s, [a; F_wind]) -> s_next`` over dt_plant, cached per plant."""
    key = (plant.params, plant.euler_rates, plant.dt_plant)
    if key not in _PLANT_CACHE:
        f = make_dynamics(plant.params, plant.euler_rates, disturbance=True)
        _PLANT_CACHE[key] = make_rk4(f, plant.dt_plant)
    return _PLANT_CACHE[key]


class _Log:
    """The record of one flight as it goes: plant rows per step, controller rows per sample."""

    def __init__(self, scenario: scenarios.Scenario, n_steps: int, dt_plant: float) -> None:
        self.t = np.arange(n_steps + 1) * dt_plant
        self.states = np.zeros((n_steps + 1, N_STATES))
        self.controls = np.zeros((n_steps + 1, N_INPUTS))
        self.states[0] = scenario.start
        self.airborne = bool(scenario.start[Z] > TAKE_OFF_HEIGHT)
        self.ending = "completed"
        # Per controller sample: t, the measurement, the state planned from, d, the state
        # reference and the plan that flew.
        self.samples: list[tuple] = []

    def fly(self, step, forces: np.ndarray, a: np.ndarray, k0: int, k1: int) -> bool:
        """The plant steps k0..k1-1 with the thrusts ``a`` (4,) held; False once the flight
        ends (a non-finite state, or below the floor after take-off: a crash). Before take-off
        the floor carries the vehicle, whose thrust may still be building up."""
        for k in range(k0, k1):
            self.controls[k] = a
            s = np.asarray(step(self.states[k], np.concatenate([a, forces[k]]))).ravel()
            if not np.all(np.isfinite(s)):
                log.error("t=%.2f s: the plant state is no longer finite; the flight ends",
                          self.t[k])
                self.ending, self.last = "non-finite", k
                return False
            if s[Z] < 0 and not self.airborne:
                s[Z], s[VZ], s[VX], s[VY] = 0.0, max(s[VZ], 0.0), 0.0, 0.0
            self.airborne = self.airborne or s[Z] > TAKE_OFF_HEIGHT
            self.states[k + 1] = s
            if s[Z] < 0:
                log.error("t=%.2f s: the vehicle hit the floor; the flight ends", self.t[k + 1])
                self.ending, self.last = "floor", k + 1
                return False
        return True

    def result(self, scenario: scenarios.Scenario, controller, reference, a) -> SimResult:
        """The SimResult of the flight up to its last plant step."""
        last = getattr(self, "last", len(self.t) - 1)
        t, states, controls = self.t[: last + 1], self.states[: last + 1], self.controls[: last + 1]
        controls[-1] = controls[-2] if last else a
        times, ys, ss, ds, refs, plans, seen = zip(*self.samples, strict=True)
        N = controller.N
        stage_wise = any(np.ndim(r) == 2 for r in refs)
        path = getattr(reference, "path", None)
        cylinders, boxes = obstacle_table(scenario.obstacles)
        return SimResult(
            t=t, states=states, controls=controls, solve_t=np.array(times, dtype=float),
            predictions=np.array([p.X for p in plans]), planned_controls=np.array(
                [p.U for p in plans]), measured=np.array(ys),
            status=np.array([p.status for p in plans], dtype=str),
            success=np.array([p.success for p in plans], dtype=bool),
            fallback=np.array([p.law not in NMPC_LAWS for p in plans], dtype=bool),
            iterations=np.array([p.iterations for p in plans], dtype=int),
            solve_time=np.array([p.solve_time for p in plans], dtype=float),
            cost=np.array([p.cost for p in plans], dtype=float),
            target=np.asarray(scenario.target, dtype=float), cylinders=cylinders, boxes=boxes,
            scenario=scenario.name, dt=float(getattr(controller, "control_period", controller.dt)),
            max_slack=np.array([p.max_slack for p in plans], dtype=float),
            law=np.array([p.law for p in plans], dtype=str), estimated=np.array(ss),
            disturbance=np.array(ds), ending=self.ending,
            path=None if path is None else np.asarray(path.points, dtype=float),
            references=np.array([np.broadcast_to(r, (N + 1, N_STATES)) for r in refs])
            if stage_wise else None,
            guidance=getattr(reference, "status", "off"), moving=scenario.moving,
            obstacle_predictions=None if seen[0] is None else np.array([p.offsets for p in seen]),
        )


def _estimate(estimator, y: np.ndarray, a, airborne: bool):
    """The state to plan from and the disturbance estimate. Before take-off the estimate is
    projected onto what the floor lets it see, and the raw measurement is planned from."""
    est = estimator.update(y, a)
    if airborne:
        return est.s, est.d
    return y, estimator.project(_FLOOR_D_LOWER, _FLOOR_D_UPPER)


def _first_control(plan, a_last: np.ndarray | None, hover: np.ndarray) -> np.ndarray:
    """The thrusts to hold until the next sample: the plan's first, or (a failed plan that is
    not finite) the last ones applied, hover thrust before any."""
    if not plan.success and plan.law in NMPC_LAWS:  # a supervisor's fallback says so itself
        log.warning("solve failed (%s); flying its plan", plan.status)
    if np.all(np.isfinite(plan.U[0])):
        return plan.U[0]
    return hover if a_last is None else a_last


def _flight(controller, scenario, plant, t_end) -> tuple:
    """The scenario, the plant, the plant steps of the flight and those of one period, each
    checked."""
    needs = _CONTROLLER if plant is None else _CONTROLLER[:-1]  # params: for the default plant
    missing = [name for name in needs if not hasattr(controller, name)]
    if missing:
        raise ValueError(f"controller must provide {missing}, got {type(controller).__name__}")
    sc = scenarios.get(scenario)
    plant = Plant(params=controller.params) if plant is None else instance("plant", plant, Plant)
    t_end = sc.t_end if t_end is None else positive("t_end", t_end)
    period = getattr(controller, "control_period", controller.dt)
    n, every = round(t_end / plant.dt_plant), plant.steps_per_sample(
        period, "dt" if period == controller.dt else "control_period")
    if n < 1:
        raise ValueError(f"t_end = {t_end!r} s is shorter than one plant step")
    return sc, plant, n, every


def _reference(reference, target, predictor, t: float, s, d, controller):
    """The sample's StageReference, with the moving obstacles' prediction at the node times
    when there is a prediction source, and that prediction (None without one)."""
    ref = target if reference is None else reference(t, s, d)
    if predictor is None:
        return ref, None
    seen = predictor(t, t + node_offsets(controller)[0][1:])
    return replace(ref, prediction=seen), seen


def closed_loop(
    controller,
    scenario: scenarios.Scenario | str,
    plant: Plant | None = None,
    estimator=None,
    reference=None,
    t_end: float | None = None,
    progress: bool = False,
    latency=None,
    predictor=None,
) -> SimResult:
    """Fly a scenario in closed loop, re-solving every control period of the controller.

    Parameters
    ----------
    controller : NMPC, RTIController or Supervisor
        Anything with ``step(s, reference, d)``, ``reset()``, ``N``, ``dt`` and ``params``,
        built for the scenario's obstacles; re-solved every ``control_period`` (else ``dt``).
    scenario : Scenario or str
        What to fly (a name is looked up with :func:`quadlab.scenarios.get`).
    plant : Plant, optional
        The simulated vehicle; default: the controller's parameters, no wind or noise.
    estimator : EKF or MHE, optional
        The disturbance estimator (:mod:`quadlab.estimation`), reset for the flight. None
        (default) plans from the raw measurement with d = 0.
    reference : callable, optional
        ``reference(t, s, d) -> StageReference`` (:mod:`quadlab.references`,
        :mod:`quadlab.guidance`). None (default): the scenario's target at every node.
    t_end : float, optional
        Flight time [s]; default ``scenario.t_end``.
    progress : bool
        Show a tqdm progress bar.
    latency : Latency, optional
        The solver's delay (:class:`quadlab.latency.Latency`), the previous thrusts held until
        the new ones act. None (default): a control acts at its sample's instant.
    predictor : callable, optional
        ``predictor(t, times) -> ObstaclePrediction``: where the moving obstacles will be at
        the node times (:mod:`quadlab.prediction`), reset for the flight; handed to the
        controller with the reference. None (default): no prediction.

    Returns
    -------
    SimResult
        A failed solve never raises: its plan is logged and flown as it is, unless a
        supervisor flies a fallback instead. A crash or a non-finite state ends the flight
        early, with an error in the log.
    """
    sc, plant, n, every = _flight(controller, scenario, plant, t_end)
    target = StageReference(sc.target)
    step, forces, record = make_plant_step(plant), plant.disturbance(
        np.arange(n + 1) * plant.dt_plant), _Log(sc, n, plant.dt_plant)
    rng, std = np.random.default_rng(plant.noise_seed), np.asarray(plant.noise_std)
    hover = np.full(N_INPUTS, hover_thrust(controller.params))
    controller.reset()
    for extension in (estimator, latency, predictor):
        if extension is not None:
            extension.reset()
    a, airborne = None, record.airborne
    for k in tqdm(range(0, n, every), disable=not progress, desc=sc.name, leave=False):
        t = record.t[k]
        y = record.states[k] + std * rng.standard_normal(N_STATES)
        a_est = a if latency is None else latency.applied(a)  # what flew over the last period
        s, d = (y, None) if estimator is None else _estimate(estimator, y, a_est, airborne)
        airborne = airborne or y[Z] > TAKE_OFF_HEIGHT
        held = hover if a is None else a
        t_plan, s = (t, s) if latency is None else latency.predicted(t, s, held, d, controller)
        ref, seen = _reference(reference, target, predictor, t_plan, s, d, controller)
        plan = controller.step(s, ref, d)
        record.samples.append((t, y, s, np.zeros(3) if d is None else d, ref.s, plan, seen))
        a, k1 = _first_control(plan, a, hover), min(k + every, n)
        if not (record.fly(step, forces, a, k, k1) if latency is None else latency.fly(
                record, step, plant, forces, held, a, plan, k, k1)):
            break
    return record.result(sc, controller, reference, a)
