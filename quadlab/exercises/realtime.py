"""Self-checks for notebook 07, real-time NMPC.

Each check returns a :class:`~quadlab.exercises._feedback.Feedback`: "Right." or a hint, never
the answer. ``None`` (the notebooks' placeholder) gets a reminder to fill in the answer; an
answer of the wrong kind raises ``ValueError``.
"""

from __future__ import annotations

from .._validate import positive
from ..bench import TIMING_FIELDS
from ..sizes import N_INPUTS, N_STATES
from ._feedback import FILL_IN as _FILL_IN
from ._feedback import (
    Feedback,
    verdict,
)
from ._feedback import as_number as _as_number

__all__ = ["check_budget_fraction", "check_stage_sizes", "check_which_is_fastest"]


_PRINTED_RESOLUTION = 1e-4  # s: the benchmark table prints milliseconds to one decimal

_RTOL = 5e-3  # the relative error the numeric checks accept: a fraction rounded by the learner


def check_budget_fraction(answer, solve_time: float, dt: float = 0.1) -> Feedback:
    """Check the fraction of the sampling period that one solve uses.

    The exact fraction passes, and so does the one worked out from the time the benchmark
    table prints (milliseconds to one decimal), each also rounded to 0.5 %.

    Parameters
    ----------
    answer : float or None
        Your fraction (0.5 means half of the period).
    solve_time : float
        The solve's wall time [s], > 0.
    dt : float
        The NMPC's sampling period [s], > 0.
    """
    solve_time = positive("solve_time", solve_time)
    dt = positive("dt", dt)
    if answer is None:
        return _FILL_IN
    value = _as_number(answer, "answer")
    right = solve_time / dt
    # How far the table's rounding moves the fraction, and each slip's value with it.
    slack = _PRINTED_RESOLUTION / 2 / dt
    if _near(value, 100 * right, 100 * slack):
        return verdict(False, "that is a percentage; give the fraction, a number near 0..1.")
    if _near(value, 1 / right, slack / right**2):
        return verdict(False, "you divided the period by the solve time; it is the other way.")
    if _near(value, 1e3 * right, 1e3 * slack) or _near(value, 1e-3 * right, 1e-3 * slack):
        return verdict(
            False, "one time is in milliseconds and the other in seconds; use one unit for both."
        )
    return verdict(
        _near(value, right, slack),
        "the fraction is the time one solve uses over the time available, the sampling period.",
    )


def _near(value: float, target: float, slack: float) -> bool:
    """Within ``slack`` (what a printed time's rounding moves it) plus 0.5 % of ``target``."""
    return abs(value - target) <= slack + _RTOL * abs(target)


def check_stage_sizes(nx, nu, n_stages, N: int = 20) -> Feedback:
    """Check the stage structure that fatrop sees in the stage-wise W.

    Parameters
    ----------
    nx, nu : int or None
        States and inputs per stage.
    n_stages : int or None
        Number of stages (each holds one s_k; not all hold an a_k).
    N : int
        Horizon, default 20.
    """
    if nx is None or nu is None or n_stages is None:
        return _FILL_IN
    nx, nu, n_stages = (
        _as_number(v, name) for v, name in ((nx, "nx"), (nu, "nu"), (n_stages, "n_stages"))
    )
    if (nx, nu) == (N_INPUTS, N_STATES):
        return verdict(False, "you swapped states and inputs.")
    if (nx, nu) != (N_STATES, N_INPUTS):
        return verdict(
            False,
            "count the entries of s_k and of a_k in the state and input "
            "conventions of notebook 01.",
        )
    return verdict(
        n_stages == N + 1,
        "W = [s_0, a_0, ..., s_{N-1}, a_{N-1}, s_N]: count the s_k, the last stage has no input.",
    )


def check_which_is_fastest(answer, result, statistic: str = "solve_max") -> Feedback:
    """Check which configuration of a benchmark run has the smallest worst-case solve time.

    Parameters
    ----------
    answer : str or None
        A configuration name of that run.
    result : BenchResult
        The run (:func:`quadlab.bench.run_bench`); its pooled rows (scenario ``"all"``) decide.
    statistic : str
        The row attribute compared, one of :data:`quadlab.bench.TIMING_FIELDS`; default
        ``"solve_max"`` (the worst case, what the budget must hold).
    """
    if statistic not in TIMING_FIELDS:
        raise ValueError(f"statistic must be one of {', '.join(TIMING_FIELDS)}, got {statistic!r}")
    if answer is None:
        return _FILL_IN
    if not isinstance(answer, str):
        raise ValueError(f"answer must be a configuration name (a str), got {answer!r}")
    flown = [c for c in result.configs if result.row(c).n_solves]
    if not flown:
        return Feedback(
            False,
            "No configuration of this run solved anything (the table's notes say why), so none "
            "is fastest. Run the benchmark again with configurations that fly here.",
        )
    if answer not in result.configs:
        return verdict(False, f"the run's configurations are: {', '.join(result.configs)}.")
    if answer not in flown:
        return verdict(False, f"{answer} did not fly in this run: read the note in its row.")
    return _fastest_verdict(answer, result, flown, statistic)


def _fastest_verdict(answer: str, result, flown: list[str], statistic: str) -> Feedback:
    """Right if ``answer`` has the smallest pooled ``statistic``, else the likeliest slip."""

    def pooled(config: str) -> float:
        return getattr(result.row(config), statistic)

    best = min(flown, key=pooled)
    if answer == best:
        return verdict(True, "")
    by_median = min(flown, key=lambda c: result.row(c).solve_median)
    if answer == by_median and statistic != "solve_median":
        return verdict(
            False, "that one is fastest in the median; the budget is about the worst case."
        )
    for scenario in result.scenarios:
        rows = {
            c: getattr(result.row(c, scenario), statistic)
            for c in flown
            if result.row(c, scenario).n_solves
        }
        if rows and min(rows, key=rows.get) == answer:
            return verdict(
                False,
                f"that one is fastest on {scenario} alone; the question is about every "
                "scenario together, the pooled ('all') rows.",
            )
    column = "max ms" if statistic == "solve_max" else statistic
    return verdict(False, f"read the pooled ('all') rows of the table, column {column}.")
