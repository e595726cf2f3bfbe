"""Named controller recipes, and the one named full stack.

A preset turns an obstacle set, a vehicle and a base configuration into a controller for
:func:`quadlab.simulate.closed_loop`. Each recipe changes only what makes it what it is:

=============  ================================================================================
name           what it builds
=============  ================================================================================
seed-like      the seed code: its weights, a'Ra, s_0 bounded, its IPOPT options, the previous
               solution as the next guess, zeros as the first; supervised by the course's
               fallback (shifted plan, then LQR)
seed-free-s0   seed-like with the measured s_0 left out of the state bounds
default        the course's NMPC: ``NMPC(params, config, obstacles)``, plain
fatrop         the same NLP on the stage-wise layout, solved by fatrop
rti            the real-time iteration: one Gauss-Newton SQP step per sample, QP by hpipm
sqp            a converged SQP: the RTI's step repeated until it is below 1e-4, supervised:
               default's NMPC (with its soft twins) rescues a sample whose QP fails
fast           the fast loop: the RTI re-solved every 20 ms on a refined grid of the same
               2 s horizon (:func:`quadlab.fastloop.fast_config`)
=============  ================================================================================

``compiled=True`` runs each recipe's functions from C compiled once per structure and cached on
disk (:mod:`quadlab.codegen`).

The full stack (:func:`full_stack`, flown by :func:`fly`) is what ``python -m quadlab run`` and
``robustness`` fly: the default NMPC supervised by its soft twins and a fallback that knows the
obstacles (:data:`FULL_STACK_FALLBACK`, from :mod:`quadlab.fallbacks`), an EKF on [s; d], and
the guided, corrected reference with the hold weights.

    from quadlab import presets
    controller = presets.build("seed-like", scenario.obstacles)
    result = presets.fly("three-pillars")
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Literal

from . import fallbacks, guidance, scenarios
from ._validate import boolean, choice, choices
from .estimation import EstimatorKind, EstimatorTuning, make_estimator
from .fastloop import fast_config
from .nmpc import NMPC
from .obstacles import Obstacle
from .params import SEED_CODE_WEIGHTS, MPCConfig, QuadParams
from .prediction import make as make_prediction
from .references import Hold, hold_weights
from .rti import SQP_TOLERANCE, RTIController
from .safety import Rescue, ShiftThenLQR, SoftTwins, Supervisor
from .simulate import Plant, SimResult, closed_loop
from .solvers import SEED_IPOPT_OPTIONS

__all__ = [
    "COMPARED",
    "FULL_STACK_FALLBACK",
    "SQP_FIRST_ITERATIONS",
    "SQP_ITERATIONS",
    "Preset",
    "PresetName",
    "Stack",
    "build",
    "describe",
    "fly",
    "full_stack",
    "get",
    "names",
]

PresetName = Literal["seed-like", "seed-free-s0", "default", "fatrop", "rti", "sqp", "fast"]
"""The presets' names, in the order the tables list them: from the seed to the course's."""

COMPARED: tuple[str, ...] = ("seed-like", "default", "fatrop", "rti", "sqp")
"""The presets compared side by side unless told otherwise (:func:`quadlab.bench.run_bench`)."""

FULL_STACK_FALLBACK = "short-nmpc"
"""The full stack's fallback (:func:`quadlab.fallbacks.make`): of the fallbacks flown on the same
forced outages next to the pillars, the one that kept every flight clear. It acts only on
samples whose solves all failed, so a flight without failures is the same with any."""

# The converged SQP's step caps: with an obstacle constraint active, the curvature that the
# Gauss-Newton Hessian leaves out slows the iteration, and a cold first solve from the hover
# guess needs more steps than a warm one. A capped solve still flies its plan, as the RTI's do.
SQP_ITERATIONS = 20
SQP_FIRST_ITERATIONS = 15

Obstacles = Iterable[Obstacle]
Recipe = Callable[[Obstacles, QuadParams, MPCConfig, bool], object]


@dataclass(frozen=True)
class Preset:
    """A named controller recipe.

    Parameters
    ----------
    name : str
    description : str
        One line for a table's legend.
    build : callable
        ``build(obstacles, params, config, compiled) -> controller``; ``config`` is the base
        that the recipe changes.
    """

    name: str
    description: str
    build: Recipe


def _seed(obstacles, params, config, compiled, *, bound_s0: bool) -> Supervisor:
    config = config.with_(
        bound_s0=bound_s0, control_cost="absolute", soft_states=False, **SEED_CODE_WEIGHTS
    )
    nmpc = NMPC(params, config, obstacles, solver_options=dict(SEED_IPOPT_OPTIONS),
                warm_start="previous", cold_guess="zeros", compiled=compiled)
    return Supervisor(nmpc, fallback=ShiftThenLQR(3))


def _default(obstacles, params, config, compiled) -> NMPC:
    return NMPC(params, config, obstacles, compiled=compiled)


def _fatrop(obstacles, params, config, compiled) -> NMPC:
    # The stage-wise layout fatrop needs has no slacks: hard state bounds.
    return NMPC(params, config.with_(soft_states=False), obstacles, solver="fatrop",
                compiled=compiled)


def _rti(obstacles, params, config, compiled) -> RTIController:
    return RTIController(params, config.with_(soft_states=False), obstacles, compiled=compiled)


def _fast(obstacles, params, config, compiled) -> Supervisor:
    # The RTI re-solved every 20 ms on the refined grid: its p99 solve time fits half the
    # period, which the converged solvers' does not (notebook 12). A sample whose QP fails
    # (a moving obstacle's prediction sweeping onto the plan, say) goes to the course's NMPC
    # on the same grid with soft obstacles and bounds (its exact penalty gives the hard plan
    # whenever there is one, without first failing the hard NLP), before any fallback.
    config = fast_config(base=config)
    rescue = NMPC(params, config.with_(soft_obstacles=True, soft_states=True), obstacles)
    return Supervisor(_rti(obstacles, params, config, compiled), Rescue(rescue),
                      fallbacks.make(FULL_STACK_FALLBACK))


def _sqp(obstacles, params, config, compiled) -> Supervisor:
    sqp = RTIController(
        params, config.with_(soft_states=False), obstacles, compiled=compiled,
        iterations=SQP_ITERATIONS, first_iterations=SQP_FIRST_ITERATIONS,
        tolerance=SQP_TOLERANCE,
    )
    rescue = Supervisor(NMPC(params, config, obstacles), SoftTwins())
    return Supervisor(sqp, Rescue(rescue), ShiftThenLQR(3))


_PRESETS: dict[str, Preset] = {
    p.name: p
    for p in (
        Preset("seed-like", "the seed: its IPOPT options and weights, a'Ra, s_0 bounded, "
               "previous-solution warm start, zero first guess",
               lambda *a: _seed(*a, bound_s0=True)),
        Preset("seed-free-s0", "seed-like, but the measured s_0 is left out of the state bounds",
               lambda *a: _seed(*a, bound_s0=False)),
        Preset("default", "the course's NMPC: IPOPT with its default options, shifted warm "
               "start with multipliers, s_0 free, hard bounds, hover-deviation cost", _default),
        Preset("fatrop", "fatrop (structure-exploiting interior point) on the stage-wise "
               "layout, shifted warm start", _fatrop),
        Preset("rti", "real-time iteration: one Gauss-Newton SQP step per sample, QP by hpipm",
               _rti),
        Preset("sqp", "a converged SQP: the RTI's Gauss-Newton step with hpipm, repeated each "
               "sample until max |dw| <= 1e-4; a failed QP is handed to default's NMPC", _sqp),
        Preset("fast", "the fast loop: the RTI re-solved every 20 ms on a refined grid (five "
               "20 ms steps, then 0.1 s steps, to the same 2 s horizon)", _fast),
    )
}


def names() -> tuple[str, ...]:
    """Every preset's name, seed first."""
    return choices(PresetName)


def get(name: str) -> Preset:
    """The preset of this name; ``ValueError`` listing the names for an unknown one."""
    return _PRESETS[choice("preset", name, PresetName)]


def describe(name: str) -> str:
    """The one-line description of a preset."""
    return get(name).description


def build(
    name: str,
    obstacles: Iterable[Obstacle] = (),
    params: QuadParams | None = None,
    config: MPCConfig | None = None,
    compiled: bool = False,
):
    """Build the controller of a preset.

    Parameters
    ----------
    name : str
        One of :func:`names`.
    obstacles : iterable of Cylinder or Box
    params : QuadParams, optional
        The prediction model. Default ``QuadParams()``.
    config : MPCConfig, optional
        The base configuration the recipe changes. Default ``MPCConfig()``.
    compiled : bool
        Compile the recipe's functions with the system C compiler (cached on disk).

    Returns
    -------
    NMPC, RTIController or Supervisor
    """
    return get(name).build(obstacles, params or QuadParams(), config or MPCConfig(),
                           boolean("compiled", compiled))


@dataclass(frozen=True, eq=False)
class Stack:
    """The objects a closed-loop flight is handed: controller, estimator, reference, and the
    prediction source of the moving obstacles (None without any)."""

    controller: object
    estimator: object
    reference: object
    predictor: object = None


def full_stack(
    scenario: scenarios.Scenario | str,
    params: QuadParams | None = None,
    config: MPCConfig | None = None,
    preset: str = "default",
    estimator: EstimatorKind | None = "ekf",
    controller=None,
    fallback: str | None = None,
    prediction: str = "tracker",
) -> Stack:
    """The course's full stack for a scenario.

    Parameters
    ----------
    scenario : Scenario or str
    params : QuadParams, optional
        The prediction model.
    config : MPCConfig, optional
        The base config of the recipe. One with a control period apart from its grid
        (:func:`quadlab.fastloop.fast_config`) makes the fast loop: the controller re-solves
        every period, and the estimator runs at that rate.
    preset : str
        The controller's recipe; a plain controller is supervised by its soft twins (an NMPC)
        and the fallback; a preset that brings a supervisor keeps it (and its fallback, unless
        ``fallback`` is given).
    estimator : {"ekf", "mhe"} or None
        The disturbance estimator on [s; d], on the controller's model; None plans from the
        measurement (and flies without the hold weights).
    controller : optional
        A controller of an earlier stack for the same obstacles, to fly again (a sweep flies
        many plants with one); it is flown as it is.
    fallback : str, optional
        The fallback's name (:func:`quadlab.fallbacks.names`); default
        :data:`FULL_STACK_FALLBACK`.
    prediction : {"known", "tracker", "frozen"}
        Where the moving obstacles' predictions come from (:func:`quadlab.prediction.make`);
        default the tracker with its growing margin. The planner plans around the static
        obstacles only: the NMPC avoids the moving ones about the guide's path.

    Returns
    -------
    Stack
        The supervised controller, the estimator, and the reference: the planned-path guide
        where the straight line is blocked, else the target corrected by d; with the hold
        weights near the target when there is an estimator.
    """
    sc = scenarios.get(scenario)
    if fallback is not None:
        choice("fallback", fallback, fallbacks.FallbackName)
    predictor = make_prediction(prediction, sc.moving)
    if controller is None:
        controller = build(preset, sc.all_obstacles, params, config)
        if not isinstance(controller, Supervisor):
            twins = SoftTwins() if isinstance(controller, NMPC) else None
            controller = Supervisor(controller, twins,
                                    fallbacks.make(fallback or FULL_STACK_FALLBACK))
        elif fallback is not None:
            controller = Supervisor(controller.controller, controller.retries,
                                    fallbacks.make(fallback))
    if estimator is None:
        return Stack(controller, None, guidance.guide(sc, controller), predictor)
    kind = choice("estimator", estimator, EstimatorKind)
    # The estimator runs at the loop's rate, its per-sample covariances scaled to it.
    period = getattr(controller, "control_period", controller.dt)
    est = make_estimator(kind, controller.params, period, EstimatorTuning().per_period(period),
                         euler_rates=controller.config.euler_rates)
    hold = hold_weights(period)  # stiffer on the fast loop, which holds them
    return Stack(controller, est, Hold(guidance.guide(sc, controller), sc.target, hold), predictor)


def fly(
    scenario: scenarios.Scenario | str,
    plant: Plant | None = None,
    t_end: float | None = None,
    preset: str = "default",
    progress: bool = False,
    prediction: str = "tracker",
    config: MPCConfig | None = None,
) -> SimResult:
    """Fly a scenario (a name or a Scenario) with the full stack (:func:`full_stack`) of a
    preset on a base config (``quadlab.fastloop.fast_config()``: the fast loop)."""
    sc = scenarios.get(scenario)
    stack = full_stack(sc, preset=preset, config=config, prediction=prediction)
    return closed_loop(stack.controller, sc, plant, stack.estimator, stack.reference, t_end,
                       progress, predictor=stack.predictor)
