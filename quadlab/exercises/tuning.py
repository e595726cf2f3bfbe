"""Self-checks for notebook 06, tuning the NMPC.

The check flies the answer and says what went wrong (settled after the limit, came inside the
margin, never settled) with the measured numbers, never with the weights that would do nor the
way to move them.
"""

from __future__ import annotations

from .._validate import positive
from ..params import MPCConfig
from ..simulate import SimResult
from ..tuning import (
    ControllerCache,
    FlightMetrics,
    Structure,
    WeightGroups,
    flight_metrics,
    fly_tuned,
)
from ._feedback import Feedback, verdict

__all__ = ["FOREST_MARGIN", "FOREST_T_LIMIT", "check_forest_weights"]

FOREST_T_LIMIT = 5.0
"""Time [s] by which the forest flight must have settled on its target."""

FOREST_MARGIN = MPCConfig().buffer_xy
"""Distance [m] the flown path must keep from every pillar: the default buffer."""

_FILL_IN = Feedback(False, "Replace None with your WeightGroups(...), then run this cell again.")

# Solvers built for the forest, kept across calls so that trying new weights is quick.
_CACHE = ControllerCache(max_size=4)


def check_forest_weights(
    weights, buffer_xy: float = MPCConfig().buffer_xy, t_limit: float = FOREST_T_LIMIT
) -> Feedback:
    """Fly the forest with these weights and check it is fast and keeps its distance.

    Passes when the vehicle settles on the target (within 5 cm, under 5 cm/s) by ``t_limit``
    and the flown path never comes nearer than :data:`FOREST_MARGIN` to a pillar.

    Parameters
    ----------
    weights : WeightGroups or None
        The answer.
    buffer_xy : float
        The horizontal buffer the NLP keeps its nodes out of [m], in [0, 0.5]. The margin the
        flown path must keep stays :data:`FOREST_MARGIN` whatever this is.
    t_limit : float
        Time limit [s], > 0.

    Returns
    -------
    Feedback
        "Right." with the measured time and clearance, or what failed and a hint.

    Raises
    ------
    ValueError
        If ``weights`` is not a ``WeightGroups`` (or None), ``t_limit`` is not positive, or the
        buffer is out of range.
    """
    t_limit = positive("t_limit", t_limit)
    if weights is None:
        return _FILL_IN
    if not isinstance(weights, WeightGroups):
        raise ValueError(
            f"weights must be a quadlab.tuning.WeightGroups, got {type(weights).__name__}"
        )
    structure = Structure(scenario="forest", buffer_xy=buffer_xy)
    result = fly_tuned(_CACHE, weights, structure)
    m = flight_metrics(result)
    problems = _clearance_problems(m, result, structure.buffer_xy)
    problems += _settling_problems(m, result, t_limit)
    if problems:
        return verdict(False, " ".join(problems))
    return Feedback(
        True,
        f"Right. Settled at {m.t_reach:.1f} s with {m.min_clearance:.3f} m to the nearest pillar.",
    )


def _clearance_problems(m: FlightMetrics, result: SimResult, buffer_xy: float) -> list[str]:
    """What is wrong with the distance the flight kept from the pillars (nothing: [])."""
    if m.min_clearance <= 0 and m.success_rate < 1:
        return [
            f"The vehicle hit a pillar (clearance {m.min_clearance:.3f} m). Only "
            f"{100 * m.success_rate:.0f} % of the solves succeeded, and a sample whose solve "
            "fails flies the last plan, shifted, and then an LQR at hover, not a new plan."
        ]
    if m.min_clearance <= 0:
        return [
            f"The vehicle hit a pillar (clearance {m.min_clearance:.3f} m) although every solve "
            f"succeeded. The NLP keeps only its nodes, one every {result.dt:.1f} s, out of the "
            f"{buffer_xy:.2f} m buffer; between the nodes the path cuts the corner. The buffer "
            "is an argument of this check too."
        ]
    if m.min_clearance < FOREST_MARGIN:
        return [
            f"The path came within {m.min_clearance:.3f} m of a pillar, inside the "
            f"{FOREST_MARGIN:.2f} m margin. The NLP keeps only its nodes, one every "
            f"{result.dt:.1f} s, out of the buffer; between the nodes a fast path cuts the "
            "corner. The buffer is an argument of this check too."
        ]
    return []


def _settling_problems(m: FlightMetrics, result: SimResult, t_limit: float) -> list[str]:
    """What is wrong with when (or whether) the flight settled on the target (nothing: [])."""
    if not m.reached:
        final = result.summary()
        return [
            f"The vehicle did not settle on the target by the end of the flight (final error "
            f"{final.final_error:.2f} m, speed {final.final_speed:.2f} m/s). Section 1's table "
            "says what each weight asks of the flight, and the mode what R weighs."
        ]
    if m.t_reach > t_limit:
        return [
            f"It settled at {m.t_reach:.1f} s, later than the {t_limit:.1f} s limit. Section 1's "
            "table says what each weight asks of the flight."
        ]
    return []
