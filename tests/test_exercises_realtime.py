"""The notebook 07 self-checks accept the right answer, hint at the wrong ones, and never show
the answer."""

from __future__ import annotations

from dataclasses import dataclass

import pytest

from quadlab.exercises import check_budget_fraction, check_stage_sizes, check_which_is_fastest


def test_budget_fraction():
    assert check_budget_fraction(0.25, solve_time=0.025, dt=0.1)
    assert not check_budget_fraction(25, solve_time=0.025)  # a percentage
    assert "percentage" in repr(check_budget_fraction(25, solve_time=0.025))
    assert "other way" in repr(check_budget_fraction(4, solve_time=0.025))
    assert not check_budget_fraction(0.3, solve_time=0.025)
    assert "Replace None" in repr(check_budget_fraction(None, solve_time=0.025))
    assert "0.25" not in repr(check_budget_fraction(0.3, solve_time=0.025))


@pytest.mark.parametrize("bad", ["a quarter", True, [0.1, 0.2], float("nan")])
def test_budget_fraction_rejects_answers_of_the_wrong_kind(bad):
    with pytest.raises(ValueError):
        check_budget_fraction(bad, solve_time=0.025)


def test_budget_fraction_rejects_bad_times():
    with pytest.raises(ValueError, match="solve_time"):
        check_budget_fraction(0.1, solve_time=-1.0)


def test_stage_sizes():
    assert check_stage_sizes(12, 4, 21)
    assert check_stage_sizes(12, 4, 11, N=10)
    assert "swapped" in repr(check_stage_sizes(4, 12, 21))
    assert not check_stage_sizes(12, 4, 20)
    assert not check_stage_sizes(16, 0, 21)
    assert "Replace None" in repr(check_stage_sizes(None, 4, 21))
    assert "21" not in repr(check_stage_sizes(12, 4, 20))


@dataclass
class _Row:
    n_solves: int
    solve_median: float
    solve_max: float


@dataclass
class _Run:
    configs: tuple
    rows: dict

    def row(self, config, scenario="all"):
        return self.rows[config]


RUN = _Run(
    ("seed-like", "default", "rti"),
    {"seed-like": _Row(10, 0.02, 2.0), "default": _Row(10, 0.005, 0.05),
     "rti": _Row(10, 0.002, 0.08)},
)


def test_which_is_fastest():
    assert check_which_is_fastest("default", RUN)
    verdict = check_which_is_fastest("rti", RUN)
    assert not verdict and "median" in repr(verdict)
    assert not check_which_is_fastest("seed-like", RUN)
    assert "configurations" in repr(check_which_is_fastest("ipopt", RUN))
    assert check_which_is_fastest("rti", RUN, statistic="solve_median")
    assert "Replace None" in repr(check_which_is_fastest(None, RUN))
    with pytest.raises(ValueError):
        check_which_is_fastest(3, RUN)
