"""Named controller recipes, shared by the command line, the benchmark, the tuning tools and the
notebooks.

A preset turns an obstacle set, a vehicle and a base configuration into a controller for
:func:`quadlab.simulate.closed_loop`. Each recipe changes only what makes it what it is:

=============  ================================================================================
name           what it builds
=============  ================================================================================
seed-like      the seed code: its weights, a'Ra, s_0 bounded, its IPOPT options, the previous
               solution as the next guess, zeros as the first
seed-free-s0   seed-like with the measured s_0 left out of the state bounds
default        the course's NMPC: ``NMPC(params, config, obstacles)`` as it is
fatrop         the same NLP on the stage-wise layout, solved by fatrop
rti            the real-time iteration: one Gauss-Newton SQP step per sample, QP by hpipm
ipopt-jit      default, with the NLP's functions compiled by gcc and cached on disk
rti-compiled   rti, with its linearisation compiled by gcc and cached on disk
fatrop-jit     fatrop, with the NLP's functions compiled by gcc and cached on disk
sqp            a converged SQP: the RTI's step repeated until it is below 1e-4; default's NMPC
               solves a sample whose QP fails
sqp-compiled   sqp, with its linearisation compiled by gcc and cached on disk
=============  ================================================================================

    from quadlab import presets
    controller = presets.build("seed-like", scenario.obstacles)
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass
from functools import partial
from typing import Literal

from ._validate import choice, choices
from .nmpc import NMPC
from .obstacles import Obstacle
from .params import SEED_CODE_WEIGHTS, MPCConfig, QuadParams
from .rti import SQP_TOLERANCE, RTIController

__all__ = [
    "COMPARED",
    "SEED_IPOPT_OPTIONS",
    "Preset",
    "PresetName",
    "build",
    "describe",
    "get",
    "names",
]

PresetName = Literal[
    "seed-like", "seed-free-s0", "default", "fatrop", "rti", "ipopt-jit", "rti-compiled",
    "fatrop-jit", "sqp", "sqp-compiled",
]
"""The presets' names, in the order the tables list them: from the seed to the course's."""

COMPARED: tuple[str, ...] = ("seed-like", "default", "fatrop", "rti", "sqp")
"""The presets compared side by side unless told otherwise (:func:`quadlab.bench.run_bench`):
the seed, the course's setup, the two fast solvers and the converged SQP. seed-free-s0 is a
step between the first two; the compiled presets' first build of each structure takes 10-30 s
of gcc."""

# The seed code's IPOPT options. They override the NMPC's defaults (tol 1e-6, adaptive mu,
# max_iter 200, MUMPS's permuting scaling off) with IPOPT's own defaults, which the seed ran
# with. max_cpu_time makes a result depend on the machine's speed; it is the seed's choice and
# stays.
SEED_IPOPT_OPTIONS: dict = {
    "ipopt.max_iter": 800,
    "ipopt.tol": 1e-8,
    "ipopt.mu_strategy": "monotone",
    "ipopt.acceptable_tol": 1e-8,
    "ipopt.acceptable_obj_change_tol": 1e-7,
    "ipopt.warm_start_init_point": "yes",
    "ipopt.constr_viol_tol": 1e-4,
    "ipopt.max_cpu_time": 60.0,
    "ipopt.mumps_permuting_scaling": 7,
}

# The converged SQP's step caps. Warm-started, the five course scenarios needed 2 steps at the
# median and 20 at most, passing a pillar: with an obstacle constraint active, the curvature the
# Gauss-Newton Hessian leaves out slows the iteration to a crawl. The cold first solve from the
# hover guess needs 16-33 steps to reach SQP_TOLERANCE. It stops at 15 (16-18 ms on the five
# scenarios, against 18-26 ms for 20), flies its plan, as the RTI flies every one, and the next
# sample goes on from there (5-18 steps). Against 20 first steps the five flights' closed-loop
# cost moved by 1e-6 relative, and 98.9 % of the solves converged instead of 99.3 %.
SQP_ITERATIONS = 20
SQP_FIRST_ITERATIONS = 15

Obstacles = Iterable[Obstacle]
Recipe = Callable[[Obstacles, QuadParams, MPCConfig], object]


@dataclass(frozen=True)
class Preset:
    """A named controller recipe.

    Parameters
    ----------
    name : str
    description : str
        One line for a table's legend.
    build : callable
        ``build(obstacles, params, config) -> controller``; ``config`` is the base that the
        recipe changes.
    needs : str
        An executable the build needs on the PATH (e.g. ``"gcc"``), or "".
    """

    name: str
    description: str
    build: Recipe
    needs: str = ""


def _seed(
    obstacles: Obstacles, params: QuadParams, config: MPCConfig, *, bound_s0: bool
) -> NMPC:
    # The seed's hard state bounds, and no soft-obstacle retry.
    config = config.with_(
        bound_s0=bound_s0, control_cost="absolute", soft_states=False, **SEED_CODE_WEIGHTS
    )
    return NMPC(
        params, config, obstacles, solver_options=dict(SEED_IPOPT_OPTIONS),
        warm_start="previous", cold_guess="zeros", retry_soft=False,
    )


def _default(obstacles: Obstacles, params: QuadParams, config: MPCConfig) -> NMPC:
    # The NMPC's own IPOPT options. On the five scenarios none of warm_start_bound_push /
    # mult_bound_push of 1e-3 and 1e-6, the probing and loqo mu oracles, monotone mu from
    # 1e-2..1e-4, mu_init 1e-2, tol 1e-4, a loose acceptable_tol or the limited-memory Hessian
    # beat them on the worst solve (loqo had a lower median once); the small pushes slow the
    # cold first solve most, whose guess is far off.
    return NMPC(params, config, obstacles)


def _fatrop(
    obstacles: Obstacles, params: QuadParams, config: MPCConfig, *, compiled: bool = False
) -> NMPC:
    # The stage-wise layout fatrop needs has no slacks: hard state bounds.
    return NMPC(
        params, config.with_(soft_states=False), obstacles, solver="fatrop", compiled=compiled
    )


def _rti(
    obstacles: Obstacles, params: QuadParams, config: MPCConfig, *, compiled: bool = False,
    **steps,
) -> RTIController:
    # steps: how many Gauss-Newton steps per sample and when to stop (the SQP's SQP_STEPS).
    return RTIController(
        params, config.with_(soft_states=False), obstacles, qpsol="hpipm", compiled=compiled,
        **steps,
    )


# The converged SQP: the RTI's step, repeated until it is below SQP_TOLERANCE; a sample whose
# QP fails goes to the default NMPC and its soft twins, as the default's own failures do.
SQP_STEPS: dict = {
    "iterations": SQP_ITERATIONS, "first_iterations": SQP_FIRST_ITERATIONS,
    "tolerance": SQP_TOLERANCE, "rescue": True,
}


def _ipopt_jit(obstacles: Obstacles, params: QuadParams, config: MPCConfig) -> NMPC:
    # Compiled once per structure and cached (quadlab.codegen), rather than CasADi's jit,
    # which compiles again at every build.
    return NMPC(params, config, obstacles, compiled=True)


_PRESETS: dict[str, Preset] = {
    p.name: p
    for p in (
        Preset(
            "seed-like",
            "the seed: its IPOPT options and weights, a'Ra, s_0 bounded, previous-solution "
            "warm start, zero first guess",
            partial(_seed, bound_s0=True),
        ),
        Preset(
            "seed-free-s0",
            "seed-like, but the measured s_0 is left out of the state bounds",
            partial(_seed, bound_s0=False),
        ),
        Preset(
            "default",
            "the course's setup: IPOPT with the NMPC's default options, shifted warm start "
            "with multipliers, s_0 free, hard state bounds with a soft twin for the samples "
            "that break them, hover-deviation cost",
            _default,
        ),
        Preset(
            "fatrop",
            "fatrop (structure-exploiting interior point) on the stage-wise layout, "
            "shifted warm start",
            _fatrop,
        ),
        Preset(
            "rti",
            "real-time iteration: one Gauss-Newton SQP step per sample, QP by hpipm",
            _rti,
        ),
        Preset(
            "ipopt-jit",
            "default, with the NLP's functions compiled by gcc once per structure and cached "
            "on disk (first build about 30 s, then under 1 s)",
            _ipopt_jit,
            needs="gcc",
        ),
        Preset(
            "rti-compiled",
            "rti, with its linearisation compiled by gcc once per structure and cached on "
            "disk (first build about 10 s, then under 1 s)",
            partial(_rti, compiled=True),
            needs="gcc",
        ),
        Preset(
            "fatrop-jit",
            "fatrop, with the NLP's functions compiled by gcc once per structure and cached "
            "on disk (first build about 30 s, then under 1 s)",
            partial(_fatrop, compiled=True),
            needs="gcc",
        ),
        Preset(
            "sqp",
            "a converged SQP: the RTI's Gauss-Newton step with hpipm, repeated each sample "
            "until max |dw| <= 1e-4; a failed QP is handed to default's NMPC",
            partial(_rti, **SQP_STEPS),
        ),
        Preset(
            "sqp-compiled",
            "sqp, with its linearisation compiled by gcc and cached on disk (the library "
            "rti-compiled uses)",
            partial(_rti, compiled=True, **SQP_STEPS),
            needs="gcc",
        ),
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
        The base configuration the recipe changes (seed-like sets the seed's weights, its
        control cost and ``bound_s0``; the others use it as it is). Default ``MPCConfig()``.

    Returns
    -------
    NMPC or RTIController
    """
    preset = get(name)
    # The controller checks the obstacles (a bare Cylinder is refused there, with its name).
    return preset.build(
        obstacles,
        QuadParams() if params is None else params,
        MPCConfig() if config is None else config,
    )
