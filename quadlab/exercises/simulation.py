"""Self-checks for notebook 05, the closed-loop simulation.

Each check returns a :class:`~quadlab.exercises._feedback.Feedback`: "Right." or a hint. Neither
ever contains the right answer. In a notebook the returned verdict displays itself.

As in the other notebooks' checks, ``None`` (the placeholder) gets a reminder to fill in the
answer, and an answer of the wrong kind (a string, a bool, NaN) raises ``ValueError``.
"""

from __future__ import annotations

import math

from .._validate import instance, positive
from ..params import MPCConfig
from ._feedback import FILL_IN as _FILL_IN
from ._feedback import (
    Feedback,
    verdict,
)
from ._feedback import as_number as _as_number

__all__ = [
    "check_plant_steps_per_solve",
    "check_shift_index",
    "check_solves_per_flight",
    "check_substep_error_ratio",
]


def _is(value: float, target: float) -> bool:
    return abs(value - target) <= 1e-9 * max(1.0, abs(target))


def _check_config(config: MPCConfig | None) -> MPCConfig:
    return MPCConfig() if config is None else instance("config", config, MPCConfig)


def check_plant_steps_per_solve(answer, config: MPCConfig | None = None) -> Feedback:
    """Check how many plant RK4 steps the closed loop takes between two NMPC solves.

    Parameters
    ----------
    answer : int or None
    config : MPCConfig, optional
        Gives ``dt`` and ``dt_plant``; default ``MPCConfig()``.

    Returns
    -------
    Feedback
    """
    config = _check_config(config)
    if answer is None:
        return _FILL_IN
    value = _as_number(answer, "The number of plant steps")
    right = config.plant_steps
    if _is(value, right):
        return verdict(True, "")
    if value <= 0:
        return verdict(False, "Count steps: a positive whole number.")
    if _is(value, 1 / right):
        return verdict(
            False, "That is the ratio upside down: how many plant steps fit into one NMPC sample?"
        )
    if _is(value, round(1 / config.dt_plant)):
        return verdict(
            False, "That is the number of plant steps in one second, not in one NMPC sample."
        )
    if _is(value, config.N):
        return verdict(
            False,
            "That is the horizon length N, which says how far each solve looks "
            "ahead, not how often it runs.",
        )
    if _is(value, right + 1):
        return verdict(
            False,
            "Close, but the steps run from one solve up to, not including, the "
            "next: count intervals, not time stamps.",
        )
    return verdict(False, "Compare MPCConfig.dt with MPCConfig.dt_plant.")


def check_solves_per_flight(
    answer, t_end: float = 10.0, config: MPCConfig | None = None
) -> Feedback:
    """Check how many NMPC solves a closed-loop flight of ``t_end`` seconds makes.

    The loop of :func:`quadlab.simulate.closed_loop` takes ``t_end / dt_plant`` plant steps from
    t = 0 and solves before every ``dt / dt_plant``-th of them, t = 0 included.

    Parameters
    ----------
    answer : int or None
    t_end : float
        Flight time [s], a whole multiple of ``config.dt``; default 10 s.
    config : MPCConfig, optional
        Default ``MPCConfig()``.

    Returns
    -------
    Feedback
    """
    config = _check_config(config)
    t_end = positive("t_end", t_end)
    samples = t_end / config.dt
    if abs(samples - round(samples)) > 1e-9 * max(1.0, samples):
        raise ValueError(f"t_end must be a positive multiple of dt = {config.dt}, got {t_end!r}")
    if answer is None:
        return _FILL_IN
    value = _as_number(answer, "The number of solves")
    right = round(samples)
    if _is(value, right):
        return verdict(True, "")
    if _is(value, right + 1):
        return verdict(
            False,
            "A fence-post slip: the loop solves at t = 0, but its last plant "
            "step starts dt_plant before t_end, so no solve happens at t_end.",
        )
    if _is(value, right - 1):
        return verdict(
            False,
            "Do not forget the solve at t = 0: the loop solves before it first moves the plant.",
        )
    if _is(value, round(t_end / config.dt_plant)):
        return verdict(
            False, "That counts plant steps; the NMPC runs only every dt, not every dt_plant."
        )
    if _is(value, config.N) or _is(value, right * config.N):
        return verdict(
            False,
            "The horizon N does not set how often the NMPC solves: each solve "
            "plans N steps ahead, and only the first one is flown.",
        )
    return verdict(False, "How many NMPC sampling intervals dt fit into the flight?")


def check_shift_index(answer) -> Feedback:
    """Check which row of the previous plan's U the shifted warm start puts first.

    The NMPC solves every dt and its plan's nodes are dt apart. The solve at t starts from the
    plan made at t - dt: its guess for the thrusts to apply now is ``previous.U[k]``.

    Parameters
    ----------
    answer : int or None
        The row k.

    Returns
    -------
    Feedback
    """
    if answer is None:
        return _FILL_IN
    value = _as_number(answer, "The row")
    if _is(value, 1):
        return verdict(True, "")
    if value != round(value) or value < 0:
        return verdict(False, "A row of U is a whole number >= 0.")
    if _is(value, 0):
        return verdict(
            False,
            "Row 0 was flown during the last sample: that is what the seed's "
            "unshifted warm start ('previous') reuses. Where is the plan now?",
        )
    if _is(value, 10):
        return verdict(
            False, "The plant stepped 10 times, but the plan's nodes are dt apart, not dt_plant."
        )
    if value >= MPCConfig().N - 1:
        return verdict(
            False,
            "The last rows are the ones the shift has to invent (it repeats the "
            "final node); look at the front of the plan.",
        )
    return verdict(False, "How many of the plan's nodes has time advanced since it was made?")


_SUBSTEPS = 10
"""Plant substeps per NMPC interval in the exercise: dt / dt_plant of the default MPCConfig."""

_RK4_ORDER = 4

# A measured ratio scatters around the asymptotic one (notebook 05 measures it on a flight); a
# factor of 2 either way keeps the neighbouring orders, a decade away, out.
_RATIO_FACTOR = 2.0


def _ratio_traps() -> list[tuple[float, str]]:
    """(wrong ratio, hint) pairs: the factors of other orders, and of halving the step."""
    traps = [
        (
            _SUBSTEPS,
            "That would hold for a first-order method. RK4's error shrinks far faster "
            "than the step.",
        ),
        (_SUBSTEPS**2, "That is a second-order method's gain, like the midpoint rule's."),
        (_SUBSTEPS**3, "That is a third-order method's gain: one power of the step short."),
        (
            _SUBSTEPS ** (_RK4_ORDER + 1),
            "Each substep's local error is that much smaller, but "
            "the plant takes ten substeps, and their errors add up.",
        ),
        (
            _SUBSTEPS * _RK4_ORDER,
            "The order is an exponent, not a factor: the error goes like h**p.",
        ),
        (_RK4_ORDER, "That is the order itself; the question asks how much smaller the error is."),
        (
            2**_RK4_ORDER,
            "That is RK4's gain when the step is halved; here the substeps are ten times shorter.",
        ),
    ]
    halving = "That is 2**p, the gain of halving the step; here the substeps are ten times shorter."
    traps += [(2**p, halving) for p in (1, 3, 5)]
    return traps


def check_substep_error_ratio(answer) -> Feedback:
    """Check the factor by which 10 RK4 substeps of dt/10 shrink the error of one RK4 step of dt.

    The NMPC predicts with one RK4 step of dt = 0.1 s; the plant takes ten of 0.01 s. The
    question asks for the ratio (one-step error) / (ten-substep error) over one interval, for
    small dt. An answer within a factor of 2 of the asymptotic ratio passes, since a measured
    ratio scatters around it; the ratios of the neighbouring orders lie a decade away and get a
    hint, as do the gains of halving the step (2**p).

    Parameters
    ----------
    answer : float or None

    Returns
    -------
    Feedback
    """
    if answer is None:
        return _FILL_IN
    value = _as_number(answer, "The ratio")
    if value <= 0:
        return verdict(False, "A ratio of two error sizes is positive.")
    right = float(_SUBSTEPS**_RK4_ORDER)
    if abs(math.log(value / right)) <= math.log(_RATIO_FACTOR):
        return verdict(True, "")
    if value < 1:
        return verdict(False, "Upside down: the one-step error is the larger of the two.")
    for trap, hint in _ratio_traps():
        if abs(value - trap) <= 0.05 * trap:
            return verdict(False, hint)
    return verdict(
        False,
        "RK4's error over a fixed interval scales like h**p for its order p; "
        "the substeps are ten times shorter.",
    )
