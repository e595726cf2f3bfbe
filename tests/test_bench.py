"""Tests of quadlab.bench and quadlab.rti: every configuration flies, its plans obey the model,
and the benchmark's report holds every configuration and scenario. No timing is asserted."""

from __future__ import annotations

import json

import numpy as np
import pytest

from quadlab import bench, presets, scenarios
from quadlab.dynamics import hover_state, make_dynamics
from quadlab.integrators import make_rk4
from quadlab.nmpc import NMPC, WarmStart
from quadlab.obstacles import Cylinder
from quadlab.params import MPCConfig, QuadParams
from quadlab.rti import RTIController
from quadlab.simulate import closed_loop

SHORT = 1.0  # s of flight: ten NMPC samples
SCENARIO = "two-pillars"
# A converged NLP meets its dynamics to the solver's tolerance; an RTI plan only up to the
# linearisation error of one Gauss-Newton step.
DEFECT_TOL = {"rti": 5e-2}
CONVERGED_DEFECT_TOL = 1e-4


def defect(params, dt, X, U) -> float:
    """max |s_{k+1} - F_rk4(s_k, a_k)| of one plan, with an RK4 map built here."""
    F = make_rk4(make_dynamics(params), dt)
    return max(
        float(np.max(np.abs(X[k + 1] - np.asarray(F(X[k], U[k])).ravel())))
        for k in range(len(U))
    )


@pytest.fixture(scope="module", params=[c for c in presets.names() if not presets.get(c).needs])
def short_flight(request):
    name = request.param
    sc = scenarios.get(SCENARIO)
    controller = presets.build(name, sc.obstacles)
    # The bench flies the nominal loop: plans start at the measurement, with d = 0.
    return name, controller, closed_loop(controller, sc, t_end=SHORT, estimator=None)


def test_every_configuration_flies_a_short_scenario(short_flight):
    name, _, result = short_flight
    assert result.states.shape == (round(SHORT / 0.01) + 1, 12)
    assert np.all(np.isfinite(result.states)), name
    assert len(result.solve_time) == 10
    # Ten samples from rest cannot reach the target, but they must not hit anything.
    assert result.summary().min_clearance > 0


def test_plans_satisfy_the_dynamics(short_flight):
    name, controller, result = short_flight
    good = np.flatnonzero(result.success & ~result.fallback)
    assert good.size > 0, f"{name}: no solve succeeded"
    tol = DEFECT_TOL.get(name, CONVERGED_DEFECT_TOL)
    worst = max(
        defect(controller.params, controller.dt, result.predictions[m], result.planned_controls[m])
        for m in good
    )
    assert worst < tol, name
    assert bench.max_dynamics_defect(result, controller.params) == pytest.approx(worst, rel=1e-6)


def test_plans_start_at_the_measured_state(short_flight):
    _, _, result = short_flight
    good = result.success & ~result.fallback
    np.testing.assert_allclose(
        result.predictions[good, 0], result.measured[good], atol=1e-6
    )


def test_bench_json_holds_every_configuration_and_scenario(tmp_path):
    scenarios = ("two-pillars", "floating-pillar")
    configs = presets.COMPARED
    result = bench.run_bench(scenarios, configs, t_end=0.3, memory_flights=2)
    data = json.loads(result.save_json(tmp_path / "bench.json").read_text())
    pairs = {(r["config"], r["scenario"]) for r in data["rows"]}
    for c in configs:
        assert (c, "all") in pairs
        for s in scenarios:
            assert (c, s) in pairs
    assert set(data["configs"]) == set(configs)
    assert data["scenarios"] == list(scenarios)
    assert data["machine"]["nproc"] >= 1
    assert data["peak_rss_mb"] > 0
    assert len(data["memory"]["rss_mb"]) == 2
    for r in data["rows"]:
        assert r["n_solves"] == (3 if r["scenario"] != "all" else 3 * len(scenarios))
        assert set(r["speedup"]) >= {"solve_median", "solve_p95", "solve_max", "solve_total"}
    assert result.speedup(bench.BASELINE) == pytest.approx(1.0)
    assert "seed-like" in result.table() and "cpu med" in result.table()
    assert "med ms" not in result.table(timing=False)
    for name in configs:
        assert data["configs"][name] == presets.describe(name)
        assert presets.describe(name) in result.report()


def test_pooled_row_adds_up_the_scenarios():
    result = bench.run_bench(("two-pillars", "three-pillars"), ("default",), t_end=0.3,
                             memory_flights=0)
    rows = [result.row("default", s) for s in ("two-pillars", "three-pillars")]
    pooled = result.row("default")
    assert pooled.n_solves == sum(r.n_solves for r in rows)
    assert pooled.solve_max == max(r.solve_max for r in rows)
    assert pooled.min_clearance == min(r.min_clearance for r in rows)
    assert pooled.closed_loop_cost == pytest.approx(sum(r.closed_loop_cost for r in rows))
    assert result.memory is None


def test_closed_loop_cost_is_zero_when_hovering_on_the_target():
    sc = scenarios.get(SCENARIO).with_target(hover_state(0.0, 0.0, 0.0))
    result = closed_loop(NMPC(obstacles=sc.obstacles), sc, t_end=0.5)
    # zero up to the solver tolerance of the hover thrust
    assert bench.closed_loop_cost(result) == pytest.approx(0.0, abs=1e-4)
    # and it grows with the distance still to fly
    far = closed_loop(NMPC(obstacles=sc.obstacles), scenarios.get(SCENARIO), t_end=0.5)
    assert bench.closed_loop_cost(far) > 100.0


@pytest.fixture(scope="module")
def seed_flight():
    sc = scenarios.get(SCENARIO)
    return closed_loop(presets.build("seed-like", sc.obstacles), sc, t_end=SHORT)


def by_hand(result, q, r, a_ref) -> float:
    """sum over the NMPC samples of e' Q e + (a - a_ref)' R (a - a_ref), written out here."""
    total = 0.0
    for t in result.solve_t:
        k = int(np.argmin(np.abs(result.t - t)))  # the plant sample the solve was made at
        e = result.states[k] - result.target
        u = result.controls[k] - a_ref
        total += sum(qi * ei**2 for qi, ei in zip(q, e, strict=True))
        total += sum(ri * ui**2 for ri, ui in zip(r, u, strict=True))
    return total


def test_closed_loop_cost_measures_every_flight_with_the_default_weights(seed_flight):
    # The seed-like controller weighs a'Ra with its own weights; the yardstick does not care.
    config, params = MPCConfig(), QuadParams()
    a_hover = params.m * params.g / 4
    expected = by_hand(seed_flight, config.q_diag, config.r_diag, a_hover)
    assert len(seed_flight.solve_t) == round(SHORT / config.dt)
    assert bench.closed_loop_cost(seed_flight) == pytest.approx(expected, rel=1e-12)


def test_closed_loop_cost_follows_its_yardstick(seed_flight):
    seed = presets.build("seed-like")
    config = seed.config
    expected = by_hand(seed_flight, config.q_diag, config.r_diag, 0.0)  # a'Ra: a_ref = 0
    assert bench.closed_loop_cost(seed_flight, seed) == pytest.approx(expected, rel=1e-12)
    assert expected != pytest.approx(bench.closed_loop_cost(seed_flight), rel=1e-3)


def test_unknown_configuration_lists_the_valid_ones():
    with pytest.raises(ValueError, match="seed-like") as info:
        bench.run_bench(("two-pillars",), ("nope",))
    assert "rti" in str(info.value)
    with pytest.raises(ValueError, match="scenario"):
        bench.run_bench(("nowhere",), ("default",))


def test_a_configuration_without_its_compiler_is_skipped_with_a_note(monkeypatch):
    monkeypatch.setattr(bench.shutil, "which", lambda name: None)
    result = bench.run_bench(("two-pillars",), ("ipopt-jit",), memory_flights=0)
    row = result.row("ipopt-jit", "two-pillars")
    assert row.n_solves == 0 and "gcc" in row.note and not row.reached
    assert "gcc" in result.table()


def test_memory_check_needs_two_flights():
    with pytest.raises(ValueError, match="flights"):
        bench.memory_check(flights=1)


def test_fatrop_accepts_the_stagewise_structure_and_agrees_with_ipopt():
    obstacles = [Cylinder(2.0, 0.2, 0.3)]
    start, target = hover_state(0.0, 0.0, 1.0), hover_state(3.0, 0.5, 1.5)
    config = MPCConfig(soft_states=False)  # fatrop's stage-wise layout has no slacks
    ip = NMPC(QuadParams(), config, obstacles, solver_options={"ipopt.tol": 1e-8})
    fa = NMPC(QuadParams(), config, obstacles, solver="fatrop",
              solver_options={"fatrop.tol": 1e-6})
    a, b = ip.solve(start, target), fa.solve(start, target)
    assert a.success and b.success, b.status
    assert b.cost == pytest.approx(a.cost, rel=1e-5)
    np.testing.assert_allclose(b.U, a.U, atol=1e-2)


START, TARGET = hover_state(0.0, 0.0, 1.0), hover_state(1.0, 0.5, 1.5)


def test_rti_converges_to_the_nlp_solution_when_iterated():
    exact = NMPC(config=MPCConfig(soft_states=False), solver_options={"ipopt.tol": 1e-10})
    exact = exact.solve(START, TARGET)
    rti = RTIController(first_iterations=15).solve(START, TARGET)
    assert rti.success
    assert rti.cost == pytest.approx(exact.cost, rel=1e-6)


class CountedSteps:
    """Wraps an RTI controller's Gauss-Newton step: counts the steps taken, and can fail one."""

    def __init__(self, rti: RTIController, fail_at: int | None = None) -> None:
        self.step, self.calls, self.fail_at = rti._step, 0, fail_at
        rti._step = self

    def __call__(self, *args):
        self.calls += 1
        step = self.step(*args)
        if self.calls == self.fail_at:
            record = step.record._replace(status="Infeasible_Problem_Detected")
            step = step._replace(ok=False, record=record)
        return step


def test_rti_reports_the_sqp_steps_it_took():
    rti = RTIController(first_iterations=3)
    steps = CountedSteps(rti)
    cold = rti.solve(START, TARGET)
    assert steps.calls == cold.iterations == 3
    # Three single steps chained by hand land on the same plan as the three of the cold solve.
    one = RTIController(first_iterations=1)
    chained = one.solve(START, TARGET)
    for _ in range(2):
        chained = one.solve(START, TARGET, WarmStart(chained.W, chained.lam_x, chained.lam_g))
        assert chained.iterations == 1
    np.testing.assert_allclose(cold.W, chained.W, rtol=0, atol=1e-8)
    warm = rti.solve(START, TARGET, rti.next_warm_start(cold))
    assert steps.calls == 4 and warm.iterations == 1


def test_a_failed_rti_step_ends_the_solve_and_is_counted():
    rti = RTIController(first_iterations=4)
    steps = CountedSteps(rti, fail_at=2)
    sol = rti.solve(START, TARGET)
    assert steps.calls == sol.iterations == 2
    assert not sol.success and sol.status == "Infeasible_Problem_Detected"


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [({"qpsol": "nope"}, "qpsol"), ({"first_iterations": 0}, "first_iterations"),
     ({"first_iterations": 2.5}, "first_iterations")],
)
def test_rti_rejects_bad_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        RTIController(**kwargs)


def test_jit_options_need_a_compiler(monkeypatch):
    from quadlab import nmpc

    monkeypatch.setattr(nmpc.shutil, "which", lambda name: None)
    with pytest.raises(ValueError, match="gcc"):
        nmpc.jit_options()
    monkeypatch.setattr(nmpc.shutil, "which", lambda name: "/usr/bin/gcc")
    options = nmpc.jit_options(("-O0",))
    assert options["jit"] is True and options["jit_options"]["flags"] == ["-O0"]


def test_rti_rows_count_the_qp_iterations_and_pool_them():
    result = bench.run_bench(("two-pillars", "three-pillars"), ("rti", "default"), t_end=0.3,
                             memory_flights=0)
    rows = [result.row("rti", s) for s in ("two-pillars", "three-pillars")]
    pooled = result.row("rti")
    # Three QPs for the cold first solve, one for each of the two later samples.
    assert [len(r.qp_iterations) for r in rows] == [5, 5]
    assert pooled.qp_iterations == rows[0].qp_iterations + rows[1].qp_iterations
    assert pooled.qp_iterations_max == max(pooled.qp_iterations) < 50
    assert pooled.qp_iterations_median == float(np.median(pooled.qp_iterations))
    assert pooled.qp_capped == 0
    # A controller without a QP log has none.
    assert np.isnan(result.row("default").qp_iterations_median)
    assert "rti: 10 QPs, iterations median" in result.report()
    assert not any(line.startswith("default: ") and "QPs" in line
                   for line in result.report().splitlines())


def test_the_breakdown_splits_each_solve_into_its_parts():
    result = bench.run_bench(("two-pillars",), ("default", "rti", "fatrop"), t_end=1.0,
                             memory_flights=0)
    for name in ("default", "rti", "fatrop"):
        row = result.row(name, "two-pillars")
        functions, solve, wall = np.asarray(row.parts).T
        assert len(row.parts) == row.n_solves
        np.testing.assert_allclose(solve, row.solve_times)
        # Each part is a piece of the one before: functions within the solver call, the
        # solver call within the wall time of solve().
        assert np.all(functions > 0) and np.all(functions < solve) and np.all(solve < wall)
        assert row.functions_median == pytest.approx(np.median(functions))
        assert row.solver_median == pytest.approx(np.median(solve - functions))
        assert row.python_median == pytest.approx(np.median(wall - solve))
        assert result.row(name).functions_median > 0
    lines = result.breakdown().splitlines()
    assert lines[0].split() == ["config", "med", "ms", "functions", "solver", "python", "iters"]
    assert [line.split()[0] for line in lines[2:]] == ["default", "rti", "fatrop"]
    assert "functions" in result.report()
