"""Self-checks for notebook 06, tuning the NMPC.

The check flies the answer and says what went wrong (too slow, too close, never settled) with the
measured numbers, never with the weights that would do.
"""

from __future__ import annotations

import math

from ..params import MPCConfig
from ..tuning import ControllerCache, Structure, Weights, flight_metrics, retune
from ._feedback import Feedback, verdict

__all__ = ["FOREST_MARGIN", "FOREST_T_LIMIT", "check_forest_weights"]

FOREST_T_LIMIT = 5.0
"""Time [s] by which the forest flight must have settled on its target."""

FOREST_MARGIN = MPCConfig().buffer_xy
"""Distance [m] the flown path must keep from every pillar: the default buffer."""

_FILL_IN = Feedback(False, "Replace None with your Weights(...), then run this cell again.")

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
    weights : Weights or None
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
        If ``weights`` is not a ``Weights`` (or None), ``t_limit`` is not positive, or the buffer
        is out of range.
    """
    if (
        isinstance(t_limit, bool)
        or not isinstance(t_limit, (int, float))
        or not (math.isfinite(t_limit) and t_limit > 0)
    ):
        raise ValueError(f"t_limit must be a positive number of seconds, got {t_limit!r}")
    if weights is None:
        return _FILL_IN
    if not isinstance(weights, Weights):
        raise ValueError(f"weights must be a quadlab.tuning.Weights, got {type(weights).__name__}")
    structure = Structure(scenario="forest", buffer_xy=buffer_xy)
    result = retune(_CACHE, weights, structure)
    m = flight_metrics(result)
    problems = []
    if m.min_clearance <= 0:
        problems.append(
            f"The vehicle hit a pillar (clearance {m.min_clearance:.3f} m). With a buffer of "
            f"{buffer_xy:.2f} m the NLP should keep it out: did solves fail "
            f"({100 * m.success_rate:.0f} % succeeded)?"
        )
    elif m.min_clearance < FOREST_MARGIN:
        problems.append(
            f"The path came within {m.min_clearance:.3f} m of a pillar, inside the "
            f"{FOREST_MARGIN:.2f} m margin. The NLP keeps only its nodes, one every "
            f"{result.dt:.1f} s, out of the buffer; between the nodes a fast path cuts the "
            "corner. The buffer is an argument of this check too."
        )
    if not m.reached:
        final = result.summary()
        problems.append(
            f"The vehicle did not settle on the target by the end of the flight (final error "
            f"{final.final_error:.2f} m, speed {final.final_speed:.2f} m/s). Look at what R "
            "weighs, and at the weights that pull towards the target."
        )
    elif m.t_reach > t_limit:
        problems.append(
            f"It settled at {m.t_reach:.1f} s, later than the {t_limit:.1f} s limit. Which "
            "weights pull towards the target, and which one holds the vehicle back whenever it "
            "moves?"
        )
    if problems:
        return verdict(False, " ".join(problems))
    return Feedback(
        True,
        f"Right. Settled at {m.t_reach:.1f} s with {m.min_clearance:.3f} m to the nearest pillar.",
    )
