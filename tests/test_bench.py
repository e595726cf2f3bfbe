"""Tests of quadlab.bench: its configurations, its measures of a flight against independent
computations (the closed-loop cost written out sum by sum, the dynamics defect with an RK4 map
built here), and its rows, pooled rows, table, report and JSON. No timing is asserted, only how
the timings add up. (What each preset builds and flies is tested in tests/test_presets.py.)
"""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from quadlab import bench, presets, scenarios
from quadlab.dynamics import hover_state, make_dynamics
from quadlab.integrators import make_rk4
from quadlab.nmpc import NMPC
from quadlab.params import MPCConfig, QuadParams
from quadlab.simulate import closed_loop

SCENARIOS = ("two-pillars", "floating-pillar")
CONFIGS = ("seed-like", "default", "rti")
T_END = 0.3  # s: three samples per flight


@pytest.fixture(scope="module")
def run() -> bench.BenchResult:
    return bench.run_bench(SCENARIOS, CONFIGS, t_end=T_END, memory_flights=2,
                           keep_results=True)


# ---------------------------------------------------------------------------------------------
# Configurations
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", presets.names())
def test_a_label_is_a_preset_interpreted_or_compiled(name):
    plain, compiled = bench.Config.parse(name), bench.Config.parse(f"{name}:compiled")
    assert (plain.preset, plain.compiled, plain.name) == (name, False, name)
    assert (compiled.preset, compiled.compiled, compiled.name) == (name, True, f"{name}:compiled")
    assert bench.Config.parse(compiled.name) == compiled
    assert plain.describe() == presets.describe(name)
    assert compiled.describe().startswith(presets.describe(name)) and "compiled" in (
        compiled.describe().removeprefix(presets.describe(name)))


@pytest.mark.parametrize(("label", "match"), [
    ("nope", r"preset must be one of .*'seed-like'"), ("rti:jit", "suffix"),
    ("rti:compiled:x", "suffix"), (":compiled", "preset"),
])
def test_an_unknown_label_is_refused(label, match):
    with pytest.raises(ValueError, match=match):
        bench.Config.parse(label)


def test_unknown_configurations_and_scenarios_are_refused_before_flying():
    with pytest.raises(ValueError, match="seed-like") as info:
        bench.run_bench(("two-pillars",), ("nope",))
    assert "rti" in str(info.value)
    with pytest.raises(ValueError, match="scenario"):
        bench.run_bench(("nowhere",), ("default",))
    with pytest.raises(ValueError, match="at least one"):
        bench.run_bench((), ("default",))
    with pytest.raises(ValueError, match="flights"):
        bench.memory_check(flights=1)


# ---------------------------------------------------------------------------------------------
# The rows of one run
# ---------------------------------------------------------------------------------------------


def test_each_row_reports_its_flight(run):
    for config in CONFIGS:
        for name in SCENARIOS:
            row, result = run.row(config, name), run.results[config, name]
            s = result.summary()
            assert row.n_solves == len(result.solve_t) == round(T_END / MPCConfig().dt)
            assert row.solve_times == tuple(result.solve_time)
            assert row.success_rate == s.success_rate and row.reached == s.reached
            assert row.min_clearance == s.min_clearance and row.final_error == s.final_error
            assert row.solve_max == max(row.solve_times)
            assert row.solve_max_warm == max(row.solve_times[1:])
            assert row.solve_median == pytest.approx(np.median(row.solve_times))
            assert row.solve_total == pytest.approx(sum(row.solve_times))
            assert row.iterations_median == np.median(result.iterations)
            assert row.build_time > 0 and not row.note
            assert row.safe == (s.reached and s.min_clearance > 0)


def test_the_pooled_row_adds_up_the_scenarios(run):
    for config in CONFIGS:
        rows = [run.row(config, s) for s in SCENARIOS]
        pooled = run.row(config)
        assert pooled.n_solves == sum(r.n_solves for r in rows)
        assert pooled.solve_times == () or len(pooled.solve_times) == pooled.n_solves
        assert pooled.solve_max == max(r.solve_max for r in rows)
        assert pooled.min_clearance == min(r.min_clearance for r in rows)
        assert pooled.final_error == max(r.final_error for r in rows)
        assert pooled.reached == all(r.reached for r in rows)
        assert pooled.closed_loop_cost == pytest.approx(sum(r.closed_loop_cost for r in rows))
        assert pooled.max_defect == max(r.max_defect for r in rows)
        assert pooled.success_rate == pytest.approx(
            sum(r.success_rate * r.n_solves for r in rows) / pooled.n_solves)
        times = np.concatenate([r.solve_times for r in rows])
        assert pooled.solve_median == pytest.approx(np.median(times))


def test_the_parts_of_each_sample_add_up(run):
    # Per sample: the solver's function evaluations within its call, the call within the
    # controller's whole step; each median taken on its own.
    for config in CONFIGS:
        row = run.row(config, SCENARIOS[0])
        functions, solve, wall = np.asarray(row.parts).T
        assert len(row.parts) == row.n_solves
        np.testing.assert_allclose(solve, row.solve_times)
        assert np.all(solve < wall)
        timed = np.isfinite(functions)
        assert np.all(functions[timed] > 0) and np.all(functions[timed] < solve[timed])
        assert row.solver_median == pytest.approx(np.median(solve - np.nan_to_num(functions)))
        assert row.python_median == pytest.approx(np.median(wall - solve))
        assert row.sample_median == pytest.approx(np.median(wall))
        assert row.python_share == pytest.approx(np.median((wall - solve) / wall))
        assert 0 < row.python_share < 1
    # IPOPT times its function evaluations.
    assert np.all(np.isfinite(np.asarray(run.row("default", SCENARIOS[0]).parts)[:, 0]))


def test_the_speedup_is_the_baselines_statistic_over_the_configurations(run):
    base = run.row(bench.BASELINE)
    for config in CONFIGS:
        row = run.row(config)
        for statistic in bench.TIMING_FIELDS:
            assert run.speedup(config, statistic=statistic) == pytest.approx(
                getattr(base, statistic) / getattr(row, statistic))
    assert run.speedup(bench.BASELINE) == pytest.approx(1.0)
    with pytest.raises(ValueError, match="statistic"):
        run.speedup("default", statistic="iterations_median")
    without = bench.BenchResult(run.rows, ("default",), SCENARIOS, None, 1.0, 1, 1.0)
    assert np.isnan(without.speedup("default"))
    with pytest.raises(ValueError, match="no row"):
        run.row("fatrop")


def test_the_memory_check_flies_the_second_configuration(run):
    m = run.memory
    assert (m.config, m.scenario) == (CONFIGS[1], SCENARIOS[0])
    assert len(m.rss_mb) == 2 and m.growth_mb == pytest.approx(m.rss_mb[-1] - m.rss_mb[0])
    assert min(m.rss_mb) > 0 and run.peak_rss_mb > 0


def test_a_configuration_that_cannot_be_built_is_a_row_with_a_note(monkeypatch):
    real = presets.build

    def build(name, *args, **kwargs):
        if name == "fatrop":
            raise ValueError("solver 'fatrop' rejected its options: none today\nsecond line")
        return real(name, *args, **kwargs)

    monkeypatch.setattr(presets, "build", build)
    result = bench.run_bench(("two-pillars",), ("default", "fatrop"), t_end=0.2,
                             memory_flights=0)
    row = result.row("fatrop", "two-pillars")
    assert row.n_solves == 0 and not row.reached and not row.safe
    assert row.note == "build failed: solver 'fatrop' rejected its options: none today"
    assert result.row("fatrop").note == row.note and result.row("default").n_solves == 2
    assert row.note in result.table() and "fatrop" in result.breakdown()
    data = result.to_dict()
    (flat,) = [r for r in data["rows"] if r["config"] == "fatrop" and r["scenario"] != "all"]
    assert flat["solve_median"] is None and flat["speedup"] == {}


# ---------------------------------------------------------------------------------------------
# Measures of a flight
# ---------------------------------------------------------------------------------------------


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


def test_the_closed_loop_cost_measures_every_flight_with_the_default_weights(run):
    # The seed-like controller weighs a'Ra with its own weights; the yardstick does not care.
    config, params = MPCConfig(), QuadParams()
    a_hover = params.m * params.g / 4
    for key, result in run.results.items():
        expected = by_hand(result, config.q_diag, config.r_diag, a_hover)
        assert bench.closed_loop_cost(result) == pytest.approx(expected, rel=1e-12)
        assert run.row(*key).closed_loop_cost == pytest.approx(expected, rel=1e-12)


def test_the_closed_loop_cost_follows_its_yardstick(run):
    seed = presets.build("seed-like")
    flight = run.results["seed-like", SCENARIOS[0]]
    expected = by_hand(flight, seed.config.q_diag, seed.config.r_diag, 0.0)  # a'Ra: a_ref = 0
    assert bench.closed_loop_cost(flight, seed) == pytest.approx(expected, rel=1e-12)
    assert expected != pytest.approx(bench.closed_loop_cost(flight), rel=1e-3)


def test_the_closed_loop_cost_is_zero_when_hovering_on_the_target():
    sc = scenarios.get("two-pillars").with_target(hover_state(0.0, 0.0, 0.0))
    result = closed_loop(NMPC(obstacles=sc.obstacles), sc, t_end=0.5)
    # zero up to the solver tolerance of the hover thrust
    assert bench.closed_loop_cost(result) == pytest.approx(0.0, abs=1e-4)


def defect(params, dt, X, U) -> float:
    """max |s_{k+1} - F_rk4(s_k, a_k)| of one plan, with an RK4 map built here."""
    F = make_rk4(make_dynamics(params), dt)
    return max(
        float(np.max(np.abs(X[k + 1] - np.asarray(F(X[k], U[k])).ravel())))
        for k in range(len(U))
    )


def test_the_defect_is_how_far_the_plans_break_the_model(run):
    for key, result in run.results.items():
        good = np.flatnonzero(result.success & ~result.fallback)
        assert good.size > 0, key
        worst = max(defect(QuadParams(), result.dt, result.predictions[m],
                           result.planned_controls[m]) for m in good)
        assert bench.max_dynamics_defect(result) == pytest.approx(worst, rel=1e-6)
        assert run.row(*key).max_defect == pytest.approx(worst, rel=1e-6)
    # A converged NLP meets its dynamics to the solver's tolerance; one Gauss-Newton step only
    # up to its linearisation error.
    assert run.row("default").max_defect < 1e-4 < run.row("rti").max_defect < 5e-2
    # No successful plan, no defect.
    flight = run.results["default", SCENARIOS[0]]
    failed = replace(flight, success=np.zeros_like(flight.success))
    assert bench.max_dynamics_defect(failed) == 0.0


# ---------------------------------------------------------------------------------------------
# Table, report and JSON
# ---------------------------------------------------------------------------------------------


def test_the_json_holds_every_configuration_and_scenario(run, tmp_path):
    data = json.loads(run.save_json(tmp_path / "sub" / "bench.json").read_text())
    pairs = [(r["config"], r["scenario"]) for r in data["rows"]]
    assert pairs == [(c, s) for c in CONFIGS for s in SCENARIOS] + [(c, "all") for c in CONFIGS]
    assert data["configs"] == {c: presets.describe(c) for c in CONFIGS}
    assert data["scenarios"] == list(SCENARIOS) and data["baseline"] == bench.BASELINE
    assert data["budget_s"] == MPCConfig().dt
    assert data["machine"]["nproc"] >= 1 and data["peak_rss_mb"] > 0
    assert data["memory"]["rss_mb"] == list(run.memory.rss_mb)
    for r in data["rows"]:
        row = run.row(r["config"], r["scenario"])
        assert r["n_solves"] == row.n_solves
        assert r["speedup"] == {f: pytest.approx(run.speedup(row.config, row.scenario, f))
                                for f in bench.TIMING_FIELDS}
        # The samples only in the per-scenario rows, rounded to the microsecond.
        assert ("solve_times" in r) == (r["scenario"] != "all")
        if r["scenario"] != "all":
            np.testing.assert_allclose(r["solve_times"], row.solve_times, atol=5e-7)
    # NaN becomes null: the default NMPC logs no QPs.
    assert data["rows"][len(SCENARIOS)]["qp_iterations_median"] is None


def test_the_table_has_a_line_per_row_and_drops_timing_on_request(run):
    lines = run.table().splitlines()
    assert len(lines) == 2 + len(run.rows)
    assert [line.split()[:2] for line in lines[2:]] == [[r.config, r.scenario] for r in run.rows]
    assert "cpu med" in lines[0] and "x max" in lines[0]
    plain = run.table(timing=False)
    assert "med ms" not in plain and "cpu" not in plain
    assert len(run.table(scenarios=["all"]).splitlines()) == 2 + len(CONFIGS)


def test_the_report_has_the_table_breakdown_legend_and_memory(run):
    report = run.report()
    assert run.table() in report and run.breakdown() in report
    for name in CONFIGS:
        assert f"  {name}: {bench.Config.parse(name).describe()}" in report
    assert f"memory: RSS after 2 flights of {CONFIGS[1]} on {SCENARIOS[0]}" in report
    assert "peak RSS" in report
    lines = run.breakdown().splitlines()
    assert [line.split()[0] for line in lines[2:]] == list(CONFIGS)


# ---------------------------------------------------------------------------------------------
# Untimed flights in parallel
# ---------------------------------------------------------------------------------------------

OUTCOMES = ("n_solves", "success_rate", "iterations_median", "reached", "min_clearance",
            "final_error", "closed_loop_cost", "max_defect", "note")


def test_flights_in_worker_processes_have_the_serial_outcomes_and_no_timings(run):
    flown = bench.run_bench(SCENARIOS, CONFIGS, t_end=T_END, memory_flights=0, jobs=2,
                            keep_results=True)
    assert run.timed and not flown.timed
    assert [(r.config, r.scenario) for r in flown.rows] == [(r.config, r.scenario)
                                                            for r in run.rows]
    for mine, serial in zip(flown.rows, run.rows, strict=True):
        assert {f: getattr(mine, f) for f in OUTCOMES} == {f: getattr(serial, f)
                                                           for f in OUTCOMES}
    for key, result in flown.results.items():
        assert np.array_equal(result.states, run.results[key].states), key
    report = flown.report()
    assert report.splitlines()[0] == flown.table(timing=False).splitlines()[0]
    assert "med ms" not in report and "serial" in report
    assert flown.to_dict()["timed"] is False and run.to_dict()["timed"] is True


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"jobs": 0}, r"jobs must be >= 1, got 0"),
    ({"scheduler": "nowhere"}, r"scheduler must be .*got 'nowhere'"),
    ({"scheduler": "localhost:8786", "jobs": 2}, "jobs and scheduler exclude each other"),
])
def test_bad_parallel_options_are_refused_before_flying(monkeypatch, kwargs, match):
    monkeypatch.setattr(bench, "_fly", lambda *a: pytest.fail("flew"))
    with pytest.raises(ValueError, match=match):
        bench.run_bench(("two-pillars",), ("default",), memory_flights=0, **kwargs)


def test_the_bench_flies_the_course_scenarios_without_the_traps_and_the_moving_ones():
    from quadlab import bench, scenarios

    flown = [sc.name for sc in bench._scenarios(None)]
    assert flown and not set(flown) & set(scenarios.TRAPS + scenarios.MOVING)
