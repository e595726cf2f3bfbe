"""The notebook 07 self-checks accept the right answer, hint at the plausible wrong ones, and
never show the answer."""

from __future__ import annotations

import numpy as np
import pytest

from quadlab.bench import BenchResult, BenchRow
from quadlab.exercises import check_budget_fraction, check_stage_sizes, check_which_is_fastest


def hinted(feedback) -> bool:
    """A wrong answer's verdict: not ok, and a hint."""
    return not feedback.ok and feedback.message.startswith("Not yet. Hint:")


# ---------------------------------------------------------------------------------------------
# The budget fraction
# ---------------------------------------------------------------------------------------------

SOLVE, DT = 0.025, 0.1  # s: the right fraction is 0.25


def test_budget_fraction_accepts_the_fraction_and_its_rounding():
    assert check_budget_fraction(0.25, solve_time=SOLVE, dt=DT)
    assert check_budget_fraction(0.2501, solve_time=SOLVE, dt=DT)
    assert check_budget_fraction(np.float64(0.25), solve_time=SOLVE, dt=DT)


@pytest.mark.parametrize("median", [0.014937, 0.00125, 0.0031, 0.04996])
def test_budget_fraction_accepts_the_fraction_read_off_the_table(median):
    # The benchmark table prints milliseconds to one decimal; that rounded time, over the
    # period, is the fraction a learner reads off it. The row's own table is the reference.
    row = BenchRow("default", "all", n_solves=1, solve_times=(median,), solve_median=median,
                   solve_max=median, solve_p95=median, solve_max_warm=median, solve_total=median,
                   cpu_median=median, cpu_max=median)
    run = BenchResult(rows=(row,), configs=("default",), scenarios=("all",), memory=None,
                      peak_rss_mb=0.0, nproc=1, wall_time=0.0)
    header, _, line = run.table().splitlines()
    printed_ms = float(line.split()[header.split().index("med") + 1])  # "med ms" is two words
    assert printed_ms == round(1e3 * median, 1)
    assert check_budget_fraction(printed_ms / 1e3 / DT, solve_time=median, dt=DT)
    assert check_budget_fraction(median / DT, solve_time=median, dt=DT)
    # And its slips, worked out from the same printed time, are still named.
    assert "percentage" in check_budget_fraction(printed_ms / DT / 10, solve_time=median).message
    assert "milliseconds" in check_budget_fraction(printed_ms / DT, solve_time=median).message
    assert "other way" in check_budget_fraction(DT * 1e3 / printed_ms, solve_time=median).message


def test_budget_fraction_still_rejects_a_different_fraction():
    # The rounding slack is half a printed unit, not a licence: 0.27 for 0.25 is wrong.
    for answer in (0.27, 0.23, 0.252):  # 0.25 +- (5e-4 + 0.5 %) passes
        assert hinted(check_budget_fraction(answer, solve_time=SOLVE, dt=DT)), answer


@pytest.mark.parametrize(
    ("answer", "hint"),
    [
        (25.0, "percentage"),  # 100 x the fraction
        (4.0, "other way"),  # dt / solve_time
        (250.0, "milliseconds"),  # solve time in ms over dt in s
        (0.00025, "milliseconds"),  # solve time in s over dt in ms
        (0.3, "time one solve uses"),  # a guess
        (0.0, "time one solve uses"),
    ],
)
def test_budget_fraction_hints_at_each_slip(answer, hint):
    fb = check_budget_fraction(answer, solve_time=SOLVE, dt=DT)
    assert hinted(fb) and hint in fb.message
    assert "0.25" not in fb.message


def test_budget_fraction_placeholder():
    assert "Replace None" in repr(check_budget_fraction(None, solve_time=SOLVE))


@pytest.mark.parametrize("bad", ["a quarter", True, [0.1, 0.2], float("nan")])
def test_budget_fraction_rejects_answers_of_the_wrong_kind(bad):
    with pytest.raises(ValueError):
        check_budget_fraction(bad, solve_time=SOLVE)


@pytest.mark.parametrize(("solve_time", "dt", "field"), [(-1.0, DT, "solve_time"),
                                                         (SOLVE, 0.0, "dt"),
                                                         ("fast", DT, "solve_time")])
def test_budget_fraction_rejects_bad_times(solve_time, dt, field):
    with pytest.raises(ValueError, match=field):
        check_budget_fraction(0.1, solve_time=solve_time, dt=dt)


# ---------------------------------------------------------------------------------------------
# The stage sizes
# ---------------------------------------------------------------------------------------------


def test_stage_sizes_accepts_the_right_sizes():
    assert check_stage_sizes(12, 4, 21)
    assert check_stage_sizes(12, 4, 11, N=10)


@pytest.mark.parametrize(
    ("nx", "nu", "n_stages", "hint"),
    [
        (4, 12, 21, "swapped"),
        (16, 0, 21, "count the entries"),  # state and input as one stage vector
        (12, 4, 20, "count the s_k"),  # N stages: the last one forgotten
        (12, 4, 41, "count the s_k"),  # every s_k and a_k a stage of its own
        (12, 4, 22, "count the s_k"),
    ],
)
def test_stage_sizes_hints_at_each_slip(nx, nu, n_stages, hint):
    fb = check_stage_sizes(nx, nu, n_stages)
    assert hinted(fb) and hint in fb.message
    assert "21" not in fb.message


def test_stage_sizes_placeholder():
    assert "Replace None" in repr(check_stage_sizes(None, 4, 21))


# ---------------------------------------------------------------------------------------------
# Which configuration is fastest: a real BenchResult with per-scenario and pooled rows
# ---------------------------------------------------------------------------------------------

SCENARIOS = ("two-pillars", "forest")
TIMES = {  # s, per scenario
    "seed-like": ((0.02, 0.03, 2.0), (0.02, 0.04, 0.5)),
    "default": ((0.01, 0.012, 0.05), (0.011, 0.013, 0.06)),
    "fatrop": ((0.02, 0.03, 0.04), (0.03, 0.05, 0.9)),
    "rti": ((0.002, 0.003, 0.08), (0.002, 0.004, 0.03)),
}
CONFIGS = (*TIMES, "default:compiled")
# Worked out from TIMES: the smallest pooled worst case is default's 0.06 s; rti has the
# smallest median; fatrop has the smallest worst case on two-pillars alone, but not pooled.


def row(config: str, scenario: str, times: tuple) -> BenchRow:
    return BenchRow(
        config, scenario, n_solves=len(times), solve_times=times,
        solve_max=float(np.max(times)), solve_median=float(np.median(times)),
    )


def make_run(times: dict, skipped: tuple = ("default:compiled",)) -> BenchResult:
    rows = [row(c, s, t) for c, per in times.items() for s, t in zip(SCENARIOS, per, strict=True)]
    rows += [BenchRow(c, s, note="skipped: no gcc on the PATH") for c in skipped for s in SCENARIOS]
    rows += [row(c, "all", sum(per, ())) for c, per in times.items()]
    rows += [BenchRow(c, "all", note="skipped: no gcc on the PATH") for c in skipped]
    return BenchResult(
        rows=tuple(rows), configs=(*times, *skipped), scenarios=SCENARIOS, memory=None,
        peak_rss_mb=100.0, nproc=2, wall_time=1.0,
    )


RUN = make_run(TIMES)


def test_the_run_holds_what_the_cases_need():
    assert RUN.row("default").solve_max == 0.06
    assert min(TIMES, key=lambda c: RUN.row(c).solve_median) == "rti"
    assert min(TIMES, key=lambda c: RUN.row(c, "two-pillars").solve_max) == "fatrop"


def test_which_is_fastest_accepts_the_smallest_pooled_worst_case():
    assert check_which_is_fastest("default", RUN)
    assert check_which_is_fastest("rti", RUN, statistic="solve_median")


@pytest.mark.parametrize(
    ("answer", "hint"),
    [
        ("rti", "median"),  # fastest in the median, not in the worst case
        ("fatrop", "two-pillars alone"),  # fastest on one scenario, not pooled
        ("seed-like", "pooled ('all') rows"),  # the slowest
        ("default:compiled", "did not fly"),  # skipped in this run
        ("ipopt", "configurations are"),  # not a name of this run
    ],
)
def test_which_is_fastest_hints_at_each_slip(answer, hint):
    fb = check_which_is_fastest(answer, RUN)
    assert hinted(fb) and hint in fb.message


def test_which_is_fastest_reads_the_pooled_rows_not_the_first_scenario():
    # Make fatrop's forest row fast too: now it is fastest pooled, and the check follows.
    times = dict(TIMES, fatrop=(TIMES["fatrop"][0], (0.03, 0.05, 0.045)))
    assert check_which_is_fastest("fatrop", make_run(times))
    assert hinted(check_which_is_fastest("default", make_run(times)))


def test_which_is_fastest_says_so_when_nothing_flew():
    empty = make_run({}, skipped=("seed-like", "default"))
    fb = check_which_is_fastest("default", empty)
    assert not fb.ok and "No configuration" in fb.message
    assert "Replace None" in repr(check_which_is_fastest(None, empty))


def test_which_is_fastest_placeholder_and_wrong_kinds():
    assert "Replace None" in repr(check_which_is_fastest(None, RUN))
    with pytest.raises(ValueError, match="answer"):
        check_which_is_fastest(3, RUN)
    with pytest.raises(ValueError, match="statistic"):
        check_which_is_fastest("default", RUN, statistic="speed")
