"""Frozen, validated parameter sets: the vehicle (`QuadParams`), the cost weights (`Weights`) and
the controller (`MPCConfig`).

Every field is checked in ``__post_init__``; a bad value raises ``ValueError`` naming the field
and the value. Nothing here knows about CasADi.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from typing import Literal

from ._validate import boolean, choice, integer, nonnegative, positive, real, vector
from .grid import TimeGrid, check_timing
from .sizes import N_INPUTS, N_STATES

__all__ = [
    "SEED_CODE_WEIGHTS",
    "SEED_STATE_LOWER",
    "SEED_STATE_UPPER",
    "TUNING_FIELDS",
    "BoxForm",
    "ControlCost",
    "EulerRates",
    "MPCConfig",
    "QuadParams",
    "TerminalCost",
    "Weights",
]

# The variant names, typed once: every check and every list of choices reads them from here.
ControlCost = Literal["absolute", "hover_deviation"]
EulerRates = Literal["full", "small_angle"]
BoxForm = Literal["seed", "sdf"]
TerminalCost = Literal["diagonal", "lqr"]


@dataclass(frozen=True)
class QuadParams:
    """Physical parameters of the quadcopter (seed defaults).

    Parameters
    ----------
    m : float
        Mass [kg], > 0. Seed: 0.5.
    g : float
        Gravitational acceleration [m/s^2], > 0. Seed: 9.81.
    Ix, Iy, Iz : float
        Principal moments of inertia [kg m^2], > 0. Seed: 2.32e-3, 2.32e-3, 4.00e-3.
    arm : float
        Moment arm L [m], > 0. Seed: 0.25. In the force-moment map every rotor acts on both
        roll and pitch with lever L: an X frame with rotors at (+-L, +-L), each sqrt(2) L from
        the centre.
    c_yaw : float
        Yaw (drag-torque) coefficient [N m / N], > 0. The seed's parameter table and code say
        0.01; its README text says Kd = 0.008. We follow the code and the table.
    thrust_min, thrust_max : float
        Bounds on each rotor's thrust [N], 0 <= thrust_min < thrust_max. Seed: [0, 15].
    """

    m: float = 0.5
    g: float = 9.81
    Ix: float = 2.32e-3
    Iy: float = 2.32e-3
    Iz: float = 4.00e-3
    arm: float = 0.25
    c_yaw: float = 0.01
    thrust_min: float = 0.0
    thrust_max: float = 15.0

    def __post_init__(self) -> None:
        for name in ("m", "g", "Ix", "Iy", "Iz", "arm", "c_yaw"):
            positive(f"QuadParams.{name}", getattr(self, name))
        nonnegative("QuadParams.thrust_min", self.thrust_min)
        real("QuadParams.thrust_max", self.thrust_max)
        if not self.thrust_min < self.thrust_max:
            raise ValueError(
                "QuadParams needs thrust_min < thrust_max, got "
                f"{self.thrust_min!r} >= {self.thrust_max!r}"
            )

    def scaled(self, mass: float = 1.0, inertia: float = 1.0) -> QuadParams:
        """A copy with mass and all inertias multiplied by the given factors (model mismatch).

        Both factors must be finite and > 0.
        """
        positive("QuadParams.scaled: mass (the factor on QuadParams.m)", mass)
        positive("QuadParams.scaled: inertia (the factor on QuadParams.Ix, Iy, Iz)", inertia)
        return replace(
            self,
            m=self.m * mass,
            Ix=self.Ix * inertia,
            Iy=self.Iy * inertia,
            Iz=self.Iz * inertia,
        )


_PI = math.pi
# Seed code's state bounds: x, y in [-15, 15]; z in [0, 6]; phi, theta in [-pi/4, pi/4];
# psi in [-pi, pi]; world velocities in [-2, 2] m/s; body rates in [-3 pi, 3 pi] rad/s.
SEED_STATE_UPPER = (15.0, 15.0, 6.0, _PI / 4, _PI / 4, _PI, 2.0, 2.0, 2.0) + (3 * _PI,) * 3
SEED_STATE_LOWER = (-15.0, -15.0, 0.0, -_PI / 4, -_PI / 4, -_PI, -2.0, -2.0, -2.0) + (-3 * _PI,) * 3


# The seed code's (more aggressive) weights, for comparison: MPCConfig(**SEED_CODE_WEIGHTS).
SEED_CODE_WEIGHTS = {
    "q_diag": (50.0, 50.0, 10.0, 40.0, 40.0, 40.0, 10.0, 10.0, 20.0, 1.0, 1.0, 1.0),
    "r_diag": (0.3,) * 4,
    "qf_diag": (1000.0, 1000.0, 1000.0, 2000.0, 2000.0, 2000.0) + (20.0,) * 3 + (5.0,) * 3,
}


def _weight_vector(field_name: str, value, length: int, positive_only: bool) -> tuple:
    vec = vector(field_name, value, length, minimum=0)
    # R must be positive definite, or the thrusts would be free in the cost.
    if positive_only and min(vec) <= 0:
        raise ValueError(f"{field_name} must be > 0, got {tuple(float(v) for v in vec)}")
    return tuple(float(v) for v in vec)


@dataclass(frozen=True)
class Weights:
    """The diagonals of the cost weights Q, R and Qf: NLP parameters, never a rebuild.

    Parameters
    ----------
    q_diag : tuple of 12 float
        Stage state weight, >= 0.
    r_diag : tuple of 4 float
        Control weight [1/N^2], > 0.
    qf_diag : tuple of 12 float
        Terminal state weight, >= 0.
    """

    q_diag: tuple = (20.0,) * 12
    r_diag: tuple = (3.0,) * 4
    qf_diag: tuple = (200.0,) * 3 + (20.0,) * 9

    def __post_init__(self) -> None:
        for name, length in (("q_diag", N_STATES), ("r_diag", N_INPUTS), ("qf_diag", N_STATES)):
            vec = _weight_vector(f"Weights.{name}", getattr(self, name), length, name == "r_diag")
            object.__setattr__(self, name, vec)


TUNING_FIELDS = frozenset({"q_diag", "r_diag", "qf_diag", "control_cost", "soft_penalty"})
"""The fields of :class:`MPCConfig` that are NLP parameters; every other field fixes the NLP's
structure and needs a new solver."""


@dataclass(frozen=True)
class MPCConfig:
    """Structure and tuning of the NMPC.

    Fields that change the NLP's structure (``N``, ``dt``, bounds, obstacle smoothing,
    ``box_form``, ``soft_obstacles``, ``soft_states``, ``bound_s0``, ``euler_rates``) need a new
    solver. The weights, the control-cost mode and the soft penalty (:data:`TUNING_FIELDS`) are
    NLP parameters and never do.

    Parameters
    ----------
    N : int
        Horizon length [steps], >= 1. Seed: 20.
    dt : float
        NMPC sampling time and RK4 step of the prediction model [s], > 0. Seed: 0.1. With a
        ``grid``, the nominal step: the stage cost of an interval of length h is weighted h / dt.
    q_diag : tuple of 12 float
        Diagonal of the stage state weight Q, >= 0. Default: the seed README's 20 I. (The seed
        code used (50, 50, 10, 40, 40, 40, 10, 10, 20, 1, 1, 1); see ``SEED_CODE_WEIGHTS``.)
    r_diag : tuple of 4 float
        Diagonal of the control weight R [1/N^2], > 0. Default: the seed README's 3 I. The seed
        code's 0.3 I flies far more aggressively: in closed loop its plant tilts past the
        pi/4 bound between samples and 1 % of the solves end infeasible.
    qf_diag : tuple of 12 float
        Diagonal of the terminal weight Qf, >= 0. The seed README gives only four entries
        (100, 200, 2, 0.5, ...), weighting x and y differently and z below the stage weight,
        which a symmetric vehicle gives no reason for. Default: 10x the stage weight on the
        terminal position (200) and the stage weight (20) on the rest, so that the horizon's
        end is pulled to the target without making the last node dominate.
    control_cost : {"hover_deviation", "absolute"}
        ``"absolute"`` is the seed's a' R a; ``"hover_deviation"`` weights (a - a_hover)' R
        (a - a_hover) and removes the steady-state offset that a' R a causes (notebook 02).
        Default ``"hover_deviation"``, so that closed-loop flights settle on their target.
    state_lower, state_upper : tuple of 12 float
        State bounds, applied to s_1..s_N (seed values, see ``SEED_STATE_LOWER``/``UPPER``).
    thrust_min, thrust_max : float
        Per-rotor thrust bounds of the controller [N]. Seed: [0, 15].
    cyl_steepness : float
        Steepness beta of the cylinders' sigmoid height switches [1/m], > 0. Seed: 100.
    box_form : {"seed", "sdf"}
        ``"seed"``: 1 - M prod(sigmoids); ``"sdf"``: a log-sum-exp smooth signed distance.
    box_beta : float
        Steepness of the seed box's face sigmoids [1/m], > 0. Seed: 10.
    box_M : float
        Scale M of the seed box's product [-], > 1. Seed: 2000.
    sdf_sharpness : float
        Sharpness of the log-sum-exp smooth maximum in the ``"sdf"`` box [1/m], > 0. The zero
        level set lies at most ln(6)/sharpness inside the buffered box: 1.8 cm at 100.
    buffer_xy, buffer_z : float
        Safety buffers added to every obstacle horizontally and vertically [m], >= 0.
        Seed: 0.08 and 0.05.
    bound_s0 : bool
        Apply the state bounds to the measured s_0 too, as the seed did. False by default: a
        plant that crosses a bound slightly would otherwise make the NLP infeasible.
    soft_obstacles : bool
        Soften the obstacle constraints with slack variables and an exact L1 penalty. False by
        default: obstacles stay hard; the supervisor (:mod:`quadlab.safety`) retries a failed
        sample with a twin that softens them.
    soft_states : bool
        Soften the state bounds of s_1..s_N with slacks and the same exact L1 penalty. False by
        default: the soft NLP has 240 more variables and 480 more rows (the bench and notebook
        09 measure what they cost). The supervisor hands a measured state outside the bounds
        (a plant pushed past the velocity bound by a gust, say) to a soft-state twin instead.
        Structure-exploiting solvers on the stage-wise layout (fatrop, the RTI's hpipm) need
        both False.
    soft_penalty : float
        Weight rho of the L1 penalty on the slacks, > 0. The penalty is exact (the soft plan
        equals the hard one whenever the hard one exists) only while rho exceeds the largest
        constraint multiplier; obstacle multipliers of ordinary flights reach a few thousand,
        hence 1e4.
    euler_rates : {"full", "small_angle"}
        Euler-rate kinematics of the prediction model.
    terminal_cost : {"diagonal", "lqr"}
        ``"diagonal"``: the terminal weight is ``diag(qf_diag)``. ``"lqr"``: it is the Riccati
        solution P of the LQR at hover with the stage weights Q and R (see :mod:`quadlab.lqr`):
        the infinite-horizon cost-to-go of the linearised model, so that the finite horizon
        approximates the infinite one and the closed loop inherits the LQR's stability near
        hover. P is recomputed from Q and R (an NLP parameter); ``qf_diag`` is then unused.
    grid : TimeGrid, optional
        The step lengths of the N shooting intervals (:mod:`quadlab.grid`), N of them; None
        (default): N steps of ``dt``. Build it with :func:`quadlab.grid.with_grid`.
    control_period : float, optional
        How often the loop re-solves [s], > 0 and at most the grid's first step; the warm start
        shifts by it. None (default): the grid's first step (``dt``).
    """

    N: int = 20
    dt: float = 0.1
    q_diag: tuple = (20.0,) * 12
    r_diag: tuple = (3.0,) * 4
    qf_diag: tuple = (200.0,) * 3 + (20.0,) * 9
    control_cost: ControlCost = "hover_deviation"
    state_lower: tuple = SEED_STATE_LOWER
    state_upper: tuple = SEED_STATE_UPPER
    thrust_min: float = 0.0
    thrust_max: float = 15.0
    cyl_steepness: float = 100.0
    box_form: BoxForm = "seed"
    box_beta: float = 10.0
    box_M: float = 2000.0
    sdf_sharpness: float = 100.0
    buffer_xy: float = 0.08
    buffer_z: float = 0.05
    bound_s0: bool = False
    soft_obstacles: bool = False
    soft_states: bool = False
    soft_penalty: float = 1.0e4
    euler_rates: EulerRates = "full"
    terminal_cost: TerminalCost = "diagonal"
    grid: TimeGrid | None = None
    control_period: float | None = None

    def __post_init__(self) -> None:
        integer("MPCConfig.N", self.N, minimum=1)
        positive("MPCConfig.dt", self.dt)
        check_timing(self)
        self._check_weights()
        self._check_bounds()
        for name in ("cyl_steepness", "box_beta", "sdf_sharpness", "soft_penalty"):
            positive(f"MPCConfig.{name}", getattr(self, name))
        if not real("MPCConfig.box_M", self.box_M) > 1:
            raise ValueError(f"MPCConfig.box_M must be > 1, got {self.box_M!r}")
        for name in ("buffer_xy", "buffer_z"):
            nonnegative(f"MPCConfig.{name}", getattr(self, name))
        choice("MPCConfig.control_cost", self.control_cost, ControlCost)
        choice("MPCConfig.box_form", self.box_form, BoxForm)
        choice("MPCConfig.euler_rates", self.euler_rates, EulerRates)
        choice("MPCConfig.terminal_cost", self.terminal_cost, TerminalCost)
        for name in ("bound_s0", "soft_obstacles", "soft_states"):
            object.__setattr__(self, name, boolean(f"MPCConfig.{name}", getattr(self, name)))

    def _check_weights(self) -> None:
        for name, length in (("q_diag", N_STATES), ("r_diag", N_INPUTS), ("qf_diag", N_STATES)):
            vec = _weight_vector(f"MPCConfig.{name}", getattr(self, name), length, name == "r_diag")
            object.__setattr__(self, name, vec)

    def _check_bounds(self) -> None:
        lower = tuple(float(v) for v in vector("MPCConfig.state_lower", self.state_lower, N_STATES))
        upper = tuple(float(v) for v in vector("MPCConfig.state_upper", self.state_upper, N_STATES))
        for i, (lo, hi) in enumerate(zip(lower, upper, strict=True)):
            if not lo < hi:
                raise ValueError(
                    f"MPCConfig.state_lower[{i}] = {lo!r} must be < state_upper[{i}] = {hi!r}"
                )
        object.__setattr__(self, "state_lower", lower)
        object.__setattr__(self, "state_upper", upper)
        real("MPCConfig.thrust_min", self.thrust_min)
        real("MPCConfig.thrust_max", self.thrust_max)
        if not self.thrust_min < self.thrust_max:
            raise ValueError(
                f"MPCConfig needs thrust_min < thrust_max, got {self.thrust_min!r} >= "
                f"{self.thrust_max!r}"
            )

    @property
    def weights(self) -> Weights:
        """The cost weights of this config."""
        return Weights(self.q_diag, self.r_diag, self.qf_diag)

    def structure_key(self) -> tuple:
        """The fields that fix the NLP's structure (:data:`TUNING_FIELDS` excluded): a cache
        key for solvers."""
        return tuple(getattr(self, f.name) for f in fields(self) if f.name not in TUNING_FIELDS)

    def with_(self, **changes) -> MPCConfig:
        """A validated copy with some fields changed; an unknown field raises ``ValueError``."""
        known = {f.name for f in fields(self)}
        unknown = sorted(set(changes) - known)
        if unknown:
            raise ValueError(
                f"MPCConfig has no field {unknown[0]!r}; the fields are {', '.join(sorted(known))}"
            )
        return replace(self, **changes)
