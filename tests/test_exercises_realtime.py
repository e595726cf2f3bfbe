"""The notebook 07 self-checks accept the right answer, hint at the plausible wrong ones, and
never show the answer."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from quadlab.bench import BenchResult, BenchRow
from quadlab.exercises import (
    check_budget_fraction,
    check_stage_sizes,
    check_which_is_fastest,
    realtime,
)
from quadlab.exercises._feedback import RTOL
from quadlab.exercises.realtime import check_rti_step
from quadlab.rti import RTIController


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
        (0.3, "usual slips"),  # a guess
        (0.0, "usual slips"),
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
        (12, 4, 20, "counts the inputs"),  # N stages: the last one forgotten
        (12, 4, 41, "stage of its own"),  # every s_k and a_k a stage of its own
        (12, 4, 22, "count the stages"),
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
        ("seed-like", "run.row(name).solve_max"),  # the slowest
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


@pytest.mark.parametrize("bad", [12.5, "12", True])
def test_stage_sizes_are_counts(bad):
    with pytest.raises(ValueError):
        check_stage_sizes(bad, 4, 21)


# ---------------------------------------------------------------------------------------------
# Build it: one Gauss-Newton RTI step
# ---------------------------------------------------------------------------------------------


def qp_step(w, H, grad, g, jac, lbw, ubw, lbg, ubg, solver="daqp", change=None):
    """The step of the RTI's QP by casadi.conic on dense matrices; ``change`` alters its data
    (the slips)."""
    data = {"h": H, "g": grad, "a": jac, "lbx": lbw - w, "ubx": ubw - w, "lba": lbg - g,
            "uba": ubg - g} | (change or {})
    options = {"printLevel": "none"} if solver == "qpoases" else {}
    qp = ca.conic("learner", solver, {"h": ca.Sparsity.dense(*H.shape),
                                      "a": ca.Sparsity.dense(*jac.shape)}, options)
    return np.asarray(qp(**data)["x"]).ravel()


def my_rti_step(w, H, grad, g, jac, lbw, ubw, lbg, ubg):
    return qp_step(w, H, grad, g, jac, lbw, ubw, lbg, ubg)


def hinted_with(fn, keyword: str) -> str:
    fb = check_rti_step(fn)
    assert hinted(fb), fb.message
    assert keyword in fb.message, fb.message
    return fb.message


def test_the_exercise_points_make_the_qp_keep_an_obstacle_row_and_a_bound_active():
    # A step that ignored the inequalities or the bounds would pass on points where none is
    # active: these points rule that out.
    cases = realtime._step_cases(4, 0)
    obstacle_active = bound_active = 0
    for c in cases:
        ineq = c.lbg < c.ubg
        row = c.g + c.jac @ c.dw
        obstacle_active += int(np.any(np.abs(row[ineq] - c.lbg[ineq]) < 1e-6))
        bound_active += int(np.any(np.abs(c.w + c.dw - c.lbw) < 1e-6)
                            or np.any(np.abs(c.w + c.dw - c.ubw) < 1e-6))
    assert obstacle_active == len(cases) and bound_active >= 1


def test_the_reference_is_the_packages_lean_step_through_the_rti_controller():
    # Independent of the check: the controller's one-step solve from w moves it by dw.
    from quadlab.nmpc import WarmStart

    case = realtime._step_cases(1, 0)[0]
    rti = RTIController(config=realtime._exercise_rti().config,
                        obstacles=(realtime._EXERCISE_PILLAR,))
    s0 = case.w[rti.nlp.layout.s[0]]
    np.testing.assert_allclose(case.g[:0], [])  # the arrays are numpy
    assert case.H.shape == (rti.nlp.n_w, rti.nlp.n_w) and case.jac.shape == (rti.nlp.n_g,
                                                                              rti.nlp.n_w)
    # The QP's solution by an exact dense solver is the package's step.
    np.testing.assert_allclose(my_rti_step(*case.arrays()), case.dw, atol=1e-3)
    assert np.all(np.isfinite(s0))
    assert isinstance(WarmStart(case.w), WarmStart)


@pytest.mark.parametrize("fn", [
    my_rti_step,
    lambda *a: qp_step(*a, solver="qpoases"),
    lambda *a: list(my_rti_step(*a)),  # a list of numbers is a step too
])
def test_a_right_step_passes(fn):
    fb = check_rti_step(fn)
    assert fb.ok and fb.message == "Right.", fb.message


def test_the_step_is_right_only_within_the_one_tolerance():
    case = realtime._step_cases(1, 0)[0]
    size = np.max(np.abs(case.dw))
    nudge = np.zeros_like(case.dw)
    nudge[0] = 1.0

    def off_by(factor):
        return lambda *a: my_rti_step(*a) + factor * RTOL * size * nudge

    assert check_rti_step(off_by(0.5), trials=1).ok
    assert not check_rti_step(off_by(2.0), trials=1).ok


@pytest.mark.parametrize(("change", "keyword"), [
    ({"h": "2H"}, "twice over"),
    ({"g": "-grad"}, "wrong sign"),
    ({"lbx": "lbw", "ubx": "ubw"}, "bounds of w itself"),
    ({"lbx": "-inf", "ubx": "inf"}, "leaves out the bounds"),
    ({"lba": "lbg", "uba": "ubg"}, "without g(w)"),
    ({"lba": "no inequalities"}, "leaves out the inequality rows"),
])
def test_a_qp_built_with_a_slip_gets_a_hint_that_names_it(change, keyword):
    def slipped(w, H, grad, g, jac, lbw, ubw, lbg, ubg):
        ineq = lbg < ubg
        values = {"2H": 2 * H, "-grad": -grad, "lbw": lbw, "ubw": ubw, "-inf": -np.inf + 0 * w,
                  "inf": np.inf + 0 * w, "lbg": lbg, "ubg": ubg,
                  "no inequalities": np.where(ineq, -np.inf, lbg - g)}
        extra = {k: values[v] for k, v in change.items()}
        if change.get("lba") == "no inequalities":
            extra["uba"] = np.where(ineq, np.inf, ubg - g)
        return qp_step(w, H, grad, g, jac, lbw, ubw, lbg, ubg, change=extra)

    hinted_with(slipped, keyword)


def regularised(w, H, grad, g, jac, lbw, ubw, lbg, ubg):
    return qp_step(w, H, grad, g, jac, lbw, ubw, lbg, ubg, change={"h": H + 10 * np.eye(w.size)})


def relaxed(kind):
    """The right QP with the bounds opened by 5 mm or mrad (or the obstacle rows by 0.3): a
    step that keeps the dynamics rows but breaks the others."""

    def step(w, H, grad, g, jac, lbw, ubw, lbg, ubg):
        if kind == "bounds":
            change = {"lbx": lbw - w - 0.005, "ubx": ubw - w + 0.005}
        else:
            change = {"lba": np.where(lbg < ubg, lbg - g - 0.3, lbg - g)}
        return qp_step(w, H, grad, g, jac, lbw, ubw, lbg, ubg, change=change)

    return step


@pytest.mark.parametrize(("fn", "keyword"), [
    (lambda w, *a: w + my_rti_step(w, *a), "the new point w + dw"),
    (lambda *a: -my_rti_step(*a), "sign flipped"),
    (lambda w, H, grad, *a: np.linalg.solve(H, -grad), "unconstrained Newton step"),
    (regularised, "not its minimiser"),
    (lambda w, *a: np.zeros_like(w), "equality rows"),
    (relaxed("bounds"), "breaks the bounds of w + dw"),
    (relaxed("obstacles"), "breaks the linearised obstacle rows"),
])
def test_other_wrong_steps_get_a_hint_that_names_the_slip(fn, keyword):
    hinted_with(fn, keyword)


@pytest.mark.parametrize(("fn", "keyword"), [
    (lambda *a: my_rti_step(*a)[:-1], "returned a ndarray"),
    (lambda *a: "dw", "returned a str"),
    (lambda *a: (my_rti_step(*a), None), "returned a tuple of length 2"),
    (lambda *a: np.full(a[0].size, np.nan), "finite"),
    (lambda w, H, grad, *a: np.linalg.solve(0 * H, grad), "LinAlgError"),
])
def test_a_step_of_the_wrong_form_or_an_error_gets_a_hint_not_an_error(fn, keyword):
    hinted_with(fn, keyword)


def test_the_packages_step_is_unavailable_while_the_learners_step_runs():
    from quadlab import rti as rti_module

    def uses_the_lean_step(w, H, grad, g, jac, lbw, ubw, lbg, ubg):
        rti_module.lean_step(None, None, None, None)

    def uses_a_controller(w, H, grad, g, jac, lbw, ubw, lbg, ubg):
        controller = realtime._exercise_rti()
        return controller.solve(w[:12], w[:12]).W - w

    lean = rti_module.lean_step
    hinted_with(uses_the_lean_step, "calls quadlab's own lean_step")
    hinted_with(uses_a_controller, "calls quadlab's own RTIController.solve")
    assert rti_module.lean_step is lean  # restored afterwards
    assert RTIController.solve.__name__ == "solve"


def test_an_error_of_the_checks_own_is_raised_not_blamed_on_the_learner(monkeypatch):
    def broken(count, seed):
        raise RuntimeError("the check's own points broke")

    monkeypatch.setattr(realtime, "_step_cases", broken)
    with pytest.raises(RuntimeError, match="check's own"):
        check_rti_step(my_rti_step)


def test_rti_step_placeholders_and_bad_arguments():
    assert "Replace None" in check_rti_step(None).message
    assert "Replace None" in check_rti_step(lambda *a: None).message
    with pytest.raises(ValueError, match="fn"):
        check_rti_step("dw")
    with pytest.raises(ValueError, match="trials"):
        check_rti_step(my_rti_step, trials=0)


def test_rti_step_hints_name_the_slip_not_the_formula():
    for hint, _ in realtime._step_slips(realtime._step_cases(1, 0)[0]):
        for giveaway in ("lbw - w", "ubw - w", "lbg - g", "H^-1", "too ", "larger", "smaller"):
            assert giveaway not in hint, hint
