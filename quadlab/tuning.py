"""Retuning the NMPC: grouped weights, the structural settings, a cache of built solvers.

This is the pure logic behind the tuning panel of :mod:`quadlab.widgets`; it knows nothing of
ipywidgets. The split follows the NLP:

- :class:`WeightGroups` set the cost weights (:class:`quadlab.params.Weights`, NLP parameters)
  in groups, as a person tunes them, and the control-cost mode. Changing them never rebuilds the
  solver: the cached controller is retuned in place.
- :class:`Structure` (scenario, horizon N, obstacle smoothing and buffers) fixes the NLP's shape.
  A new structure builds a new solver once; :class:`ControllerCache` keeps it for when the same
  structure comes back.

:func:`fly_tuned` flies one closed-loop flight with both, and :func:`flight_metrics` condenses it.
(``NMPC.retune`` is the other half: it changes a built controller's weights and nothing else.)
"""

from __future__ import annotations

import math
import time
from collections import OrderedDict
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from . import presets, scenarios
from ._validate import choice, instance, integer, nonnegative, positive, real
from .dynamics import ANG, POS, RATE, VEL, X, Y, Z
from .obstacles import Cylinder
from .params import BoxForm, ControlCost, MPCConfig, QuadParams, Weights
from .safety import ShiftThenLQR, SoftTwins, Supervisor
from .scenarios import Scenario
from .simulate import REACH_POSITION_TOL, REACH_SPEED_TOL, SimResult, closed_loop
from .sizes import N_INPUTS

__all__ = [
    "BUFFER_MAX",
    "N_MAX",
    "N_MIN",
    "ControllerCache",
    "FlightMetrics",
    "Structure",
    "WeightGroups",
    "flight_metrics",
    "fly_tuned",
    "metrics_table",
]

N_MIN, N_MAX = 5, 40
"""Horizon lengths the tuning tools accept [steps]: shorter ones cannot see round a pillar at
the default speeds, longer ones make every rebuild and solve slow for little gain."""

BUFFER_MAX = 0.5
"""Largest safety buffer the tuning tools accept [m]."""

TUNED_PRESET = "default"
"""The preset the cache builds: the course's NMPC, whose weights are NLP parameters."""

_DEFAULT = MPCConfig()
BASE_QF = _DEFAULT.qf_diag
"""The terminal weight that ``WeightGroups.qf_scale`` multiplies: the default
``MPCConfig.qf_diag``."""


@dataclass(frozen=True)
class WeightGroups:
    """The cost weights in groups, as a person tunes them.

    Q is block diagonal with one weight per group of states; R weighs every rotor alike; Qf is
    the default terminal weight :data:`BASE_QF` times a scale. The defaults reproduce
    ``MPCConfig()``.

    Parameters
    ----------
    q_pos : float
        Weight of the position error x, y, z in Q [1/m^2], >= 0.
    q_att : float
        Weight of the Euler angles phi, theta, psi in Q [1/rad^2], >= 0.
    q_vel : float
        Weight of the velocities in Q [s^2/m^2], >= 0.
    q_rate : float
        Weight of the body rates in Q [s^2/rad^2], >= 0.
    r : float
        Weight of each rotor's thrust in R [1/N^2], > 0 (with R = 0 the NLP has no curvature in
        the thrusts and the plan chatters between the bounds).
    qf_scale : float
        Factor on :data:`BASE_QF` [-], >= 0.
    control_cost : {"hover_deviation", "absolute"}
        What R weighs: the deviation from hover thrust, or the thrust itself (the seed).
    """

    q_pos: float = _DEFAULT.q_diag[0]
    q_att: float = _DEFAULT.q_diag[3]
    q_vel: float = _DEFAULT.q_diag[6]
    q_rate: float = _DEFAULT.q_diag[9]
    r: float = _DEFAULT.r_diag[0]
    qf_scale: float = 1.0
    control_cost: ControlCost = _DEFAULT.control_cost

    def __post_init__(self) -> None:
        for name in ("q_pos", "q_att", "q_vel", "q_rate", "qf_scale"):
            object.__setattr__(self, name, nonnegative(f"WeightGroups.{name}", getattr(self, name)))
        object.__setattr__(self, "r", positive("WeightGroups.r", self.r))
        choice("WeightGroups.control_cost", self.control_cost, ControlCost)

    @classmethod
    def from_config(cls, config: MPCConfig) -> WeightGroups:
        """The grouped weights nearest a config's: each group's mean, and the mean ratio of
        ``qf_diag`` to :data:`BASE_QF` (exact for configs whose groups are uniform)."""
        instance("config", config, MPCConfig)
        q = np.asarray(config.q_diag)
        return cls(
            q_pos=float(q[POS].mean()),
            q_att=float(q[ANG].mean()),
            q_vel=float(q[VEL].mean()),
            q_rate=float(q[RATE].mean()),
            r=float(np.mean(config.r_diag)),
            qf_scale=float(np.mean(np.asarray(config.qf_diag) / np.asarray(BASE_QF))),
            control_cost=config.control_cost,
        )

    @property
    def weights(self) -> Weights:
        """The cost weights these groups give."""
        return Weights(self.q_diag, self.r_diag, self.qf_diag)

    @property
    def q_diag(self) -> tuple[float, ...]:
        """Diagonal of Q (12,)."""
        return (self.q_pos,) * 3 + (self.q_att,) * 3 + (self.q_vel,) * 3 + (self.q_rate,) * 3

    @property
    def r_diag(self) -> tuple[float, ...]:
        """Diagonal of R (4,)."""
        return (self.r,) * 4

    @property
    def qf_diag(self) -> tuple[float, ...]:
        """Diagonal of Qf (12,)."""
        return tuple(self.qf_scale * v for v in BASE_QF)

    def config_fields(self) -> dict:
        """The ``MPCConfig`` fields these weights set, for ``config.with_`` or ``NMPC.retune``."""
        return {
            "q_diag": self.q_diag,
            "r_diag": self.r_diag,
            "qf_diag": self.qf_diag,
            "control_cost": self.control_cost,
        }

    def apply(self, config: MPCConfig) -> MPCConfig:
        """A copy of ``config`` with these weights."""
        return config.with_(**self.config_fields())


@dataclass(frozen=True)
class Structure:
    """What fixes the NLP's shape: the scenario (its obstacles), the horizon, the smoothing.

    Parameters
    ----------
    scenario : str
        A name from :func:`quadlab.scenarios.names`.
    N : int
        Horizon [steps], in [:data:`N_MIN`, :data:`N_MAX`].
    cyl_steepness : float
        Steepness of the cylinders' sigmoid height switch [1/m], > 0.
    buffer_xy, buffer_z : float
        Safety buffers [m], in [0, :data:`BUFFER_MAX`].
    box_form : {"seed", "sdf"}
        Constraint form of the boxes.
    """

    scenario: str = "three-pillars"
    N: int = _DEFAULT.N
    cyl_steepness: float = _DEFAULT.cyl_steepness
    buffer_xy: float = _DEFAULT.buffer_xy
    buffer_z: float = _DEFAULT.buffer_z
    box_form: BoxForm = _DEFAULT.box_form

    def __post_init__(self) -> None:
        if self.scenario not in scenarios.names():
            raise ValueError(
                f"Structure.scenario must be one of {', '.join(scenarios.names())}; "
                f"got {self.scenario!r}"
            )
        n = integer("Structure.N", self.N)
        if not N_MIN <= n <= N_MAX:
            raise ValueError(f"Structure.N must be in [{N_MIN}, {N_MAX}], got {self.N!r}")
        object.__setattr__(self, "N", n)
        steep = positive("Structure.cyl_steepness", self.cyl_steepness)
        object.__setattr__(self, "cyl_steepness", steep)
        for name in ("buffer_xy", "buffer_z"):
            value = real(f"Structure.{name}", getattr(self, name))
            if not 0 <= value <= BUFFER_MAX:
                raise ValueError(f"Structure.{name} must be in [0, {BUFFER_MAX}], got {value!r}")
            object.__setattr__(self, name, value)
        choice("Structure.box_form", self.box_form, BoxForm)

    @classmethod
    def from_config(cls, config: MPCConfig, scenario: str = "three-pillars") -> Structure:
        """The structure of a config (its N, smoothing, buffers and box form) for a scenario."""
        instance("config", config, MPCConfig)
        return cls(
            scenario=scenario,
            N=config.N,
            cyl_steepness=config.cyl_steepness,
            buffer_xy=config.buffer_xy,
            buffer_z=config.buffer_z,
            box_form=config.box_form,
        )

    def get_scenario(self) -> Scenario:
        """The scenario flown."""
        return scenarios.get(self.scenario)

    def apply(self, config: MPCConfig) -> MPCConfig:
        """A copy of ``config`` with this horizon, smoothing and buffers."""
        return config.with_(
            N=self.N,
            cyl_steepness=self.cyl_steepness,
            buffer_xy=self.buffer_xy,
            buffer_z=self.buffer_z,
            box_form=self.box_form,
        )


@dataclass
class ControllerCache:
    """Built NMPC controllers, one per structure, reused across weight changes.

    Parameters
    ----------
    params : QuadParams, optional
        The prediction model. Default ``QuadParams()``.
    config : MPCConfig, optional
        The base configuration; a :class:`Structure` and :class:`WeightGroups` override their
        fields. Default ``MPCConfig()``.
    max_size : int
        How many built solvers to keep (least recently used ones are dropped), >= 1.

    Attributes
    ----------
    builds : int
        How many controllers this cache has built (each with its NLP solver and the solvers
        of its soft twins: three NLPs for a scenario with obstacles).
    last_built : bool
        Whether the last :meth:`controller` call had to build.
    last_build_time : float
        Wall time of the last build [s] (NLP transcriptions and solver creation, the soft
        twins' included), or nan.
    """

    params: QuadParams = field(default_factory=QuadParams)
    config: MPCConfig = field(default_factory=MPCConfig)
    max_size: int = 8
    builds: int = field(default=0, init=False)
    last_built: bool = field(default=False, init=False)
    last_build_time: float = field(default=float("nan"), init=False)
    _store: OrderedDict = field(default_factory=OrderedDict, init=False, repr=False)

    def __post_init__(self) -> None:
        instance("ControllerCache.params", self.params, QuadParams)
        instance("ControllerCache.config", self.config, MPCConfig)
        self.max_size = integer("ControllerCache.max_size", self.max_size, minimum=1)

    def _key(self, structure: Structure) -> tuple:
        # The scenario names the obstacle set; the config's structure key covers the rest.
        return structure.scenario, structure.apply(self.config).structure_key()

    def __contains__(self, structure: Structure) -> bool:
        return self._key(structure) in self._store

    def __len__(self) -> int:
        return len(self._store)

    def controller(self, structure: Structure, weights: WeightGroups) -> Supervisor:
        """The controller for this structure (built now if it is new, the course's NMPC with its
        soft twins and fallback), retuned to ``weights``."""
        instance("structure", structure, Structure)
        instance("weights", weights, WeightGroups)
        key = self._key(structure)
        self.last_built = key not in self._store
        if self.last_built:
            config = weights.apply(structure.apply(self.config))
            t0 = time.perf_counter()
            nmpc = presets.build(
                TUNED_PRESET, structure.get_scenario().obstacles, self.params, config
            )
            twins = SoftTwins()
            # The soft twins too: a retune must never stop a flight to build one.
            twins.build(nmpc)
            self._store[key] = Supervisor(nmpc, twins, ShiftThenLQR(3))
            self.last_build_time = time.perf_counter() - t0
            self.builds += 1
            while len(self._store) > self.max_size:
                self._store.popitem(last=False)
        self._store.move_to_end(key)
        controller = self._store[key]
        controller.retune(**weights.config_fields())
        return controller


def fly_tuned(
    cache: ControllerCache,
    weights: WeightGroups,
    structure: Structure,
    t_end: float | None = None,
) -> SimResult:
    """Fly the structure's scenario in closed loop with these weights.

    Builds a solver only if ``cache`` has none for ``structure``; otherwise the cached one is
    retuned in place. Every flight starts cold, so the result depends on the weights and the
    structure only, not on earlier flights.

    Parameters
    ----------
    cache : ControllerCache
    weights : WeightGroups
    structure : Structure
    t_end : float, optional
        Flight time [s]; default the scenario's.

    Returns
    -------
    SimResult
    """
    instance("cache", cache, ControllerCache)
    controller = cache.controller(structure, weights)
    return closed_loop(controller, structure.get_scenario(), t_end=t_end)


@dataclass(frozen=True)
class FlightMetrics:
    """What a tuning changes, in numbers.

    Attributes
    ----------
    reached : bool
        The flight ended at the target (see :meth:`SimResult.summary`).
    t_reach : float
        First time from which the vehicle stays within 5 cm of the target at under 5 cm/s to
        the end [s]; nan if it never settles.
    min_clearance : float
        Smallest true distance to an obstacle over the flight [m].
    max_thrust_rate : float
        Largest change of any rotor's thrust from one NMPC sample to the next, over dt [N/s].
    max_altitude : float
        Highest z flown [m].
    overflown : tuple of int
        Indices (into ``SimResult.obstacles``) of the cylinders the vehicle passed over.
    success_rate : float
        Share of the NMPC solves that succeeded [-].
    """

    reached: bool
    t_reach: float
    min_clearance: float
    max_thrust_rate: float
    max_altitude: float
    overflown: tuple
    success_rate: float

    def row(self) -> str:
        """One line for a comparison table."""
        t = f"{self.t_reach:5.1f}" if math.isfinite(self.t_reach) else "  -  "
        over = ",".join(str(i) for i in self.overflown) or "-"
        return (
            f"{'yes' if self.reached else 'no':>7} {t:>9} {self.min_clearance:13.3f} "
            f"{self.max_thrust_rate:15.1f} {self.max_altitude:8.2f} {over:>9}"
        )

    @staticmethod
    def header() -> str:
        """Column titles matching :meth:`row`."""
        return (
            f"{'reached':>7} {'t_reach/s':>9} {'clearance/m':>13} {'thrust rate N/s':>15} "
            f"{'max z/m':>8} {'flew over':>9}"
        )


def flight_metrics(result: SimResult) -> FlightMetrics:
    """Condense a flight into the numbers that tuning trades against each other."""
    instance("result", result, SimResult)
    s = result.states
    pos, vel = s[:, POS], s[:, VEL]
    err = np.linalg.norm(pos - result.target[POS], axis=1)
    speed = np.linalg.norm(vel, axis=1)
    settled = (err < REACH_POSITION_TOL) & (speed < REACH_SPEED_TOL)
    # The last index from which every later sample is settled.
    unsettled = np.flatnonzero(~settled)
    first = 0 if unsettled.size == 0 else unsettled[-1] + 1
    t_reach = float(result.t[first]) if first < len(result.t) else float("nan")
    jumps = np.abs(np.diff(result.controls[:-1], axis=0)) if len(result.controls) > 2 else (
        np.zeros((1, N_INPUTS))
    )
    overflown = tuple(
        i
        for i, obs in enumerate(result.obstacles)
        if isinstance(obs, Cylinder)
        and np.any(
            (np.hypot(s[:, X] - obs.cx, s[:, Y] - obs.cy) < obs.r) & (s[:, Z] >= obs.z_max)
        )
    )
    summary = result.summary()
    return FlightMetrics(
        reached=summary.reached,
        t_reach=t_reach,
        min_clearance=summary.min_clearance,
        max_thrust_rate=float(jumps.max()) / result.dt,
        max_altitude=float(np.max(s[:, Z])),
        overflown=overflown,
        success_rate=summary.success_rate,
    )


def metrics_table(rows: Mapping[str, FlightMetrics]) -> str:
    """A fixed-width table of named flights' metrics, one line each, under a header."""
    if not rows:
        raise ValueError("metrics_table needs at least one row")
    width = max(len(str(name)) for name in rows)
    lines = [f"{'':{width}} {FlightMetrics.header()}"]
    for name, metrics in rows.items():
        instance(f"row {name!r}", metrics, FlightMetrics)
        lines.append(f"{name:{width}} {metrics.row()}")
    return "\n".join(lines)
