"""Self-checks for the notebooks' exercises.

Each ``check_...(answer)`` returns a ``Feedback`` that displays itself as "Right." or as a hint,
and is truthy only when the answer is right. It never shows the answer. One module per
notebook; all checks are re-exported here.
"""

from ._feedback import Feedback
from .guidance import DURATION_PATH, check_path_duration, check_time_law
from .model import (
    FORCE_MOMENT_THRUSTS,
    check_force_moments,
    check_hover_thrust,
    check_rhs,
    check_rk4_order,
)
from .nmpc import (
    FLIGHT_START,
    FLIGHT_TARGET,
    check_active_constraint,
    check_defects,
    check_hover_control_cost,
    check_problem_size,
)
from .obstacles import (
    EXERCISE_BOX,
    EXERCISE_CYLINDER,
    EXERCISE_FLOATING,
    check_beta_for_margin,
    check_box_constraint,
    check_cylinder_constraint,
    check_rim_radius,
    check_sdf_corner_excess,
    check_seed_box_margin,
    check_switch_height,
    check_switch_width,
)
from .offset_free import (
    MASS_ERROR,
    check_ekf_correct,
    check_mass_disturbance,
    check_observable_disturbances,
)
from .realtime import check_budget_fraction, check_stage_sizes, check_which_is_fastest
from .robustness import (
    BOUND_STATES,
    MISMATCH_MASS,
    PENALTY_PILLAR,
    PENALTY_START,
    PENALTY_TARGET,
    WIND_FORCE,
    check_exact_penalty,
    check_infeasible_states,
    check_mismatch_thrust,
    check_wind_tilt,
)
from .simulation import (
    check_closed_loop_sample,
    check_plant_steps_per_solve,
    check_shift_index,
    check_solves_per_flight,
    check_substep_error_ratio,
    check_warm_start_shift,
)
from .tuning import FOREST_MARGIN, FOREST_T_LIMIT, check_forest_weights

__all__ = [
    "BOUND_STATES",
    "DURATION_PATH",
    "EXERCISE_BOX",
    "EXERCISE_CYLINDER",
    "EXERCISE_FLOATING",
    "FLIGHT_START",
    "FLIGHT_TARGET",
    "FORCE_MOMENT_THRUSTS",
    "FOREST_MARGIN",
    "FOREST_T_LIMIT",
    "MASS_ERROR",
    "MISMATCH_MASS",
    "PENALTY_PILLAR",
    "PENALTY_START",
    "PENALTY_TARGET",
    "WIND_FORCE",
    "Feedback",
    "check_active_constraint",
    "check_beta_for_margin",
    "check_box_constraint",
    "check_budget_fraction",
    "check_closed_loop_sample",
    "check_cylinder_constraint",
    "check_defects",
    "check_ekf_correct",
    "check_exact_penalty",
    "check_force_moments",
    "check_forest_weights",
    "check_hover_control_cost",
    "check_hover_thrust",
    "check_infeasible_states",
    "check_mass_disturbance",
    "check_mismatch_thrust",
    "check_observable_disturbances",
    "check_path_duration",
    "check_plant_steps_per_solve",
    "check_problem_size",
    "check_rhs",
    "check_rim_radius",
    "check_rk4_order",
    "check_sdf_corner_excess",
    "check_seed_box_margin",
    "check_shift_index",
    "check_solves_per_flight",
    "check_stage_sizes",
    "check_substep_error_ratio",
    "check_switch_height",
    "check_switch_width",
    "check_time_law",
    "check_warm_start_shift",
    "check_which_is_fastest",
    "check_wind_tilt",
]
