"""Tests of the command line, called in-process through quadlab.cli.main."""

from __future__ import annotations

import contextlib
import io
import json
import subprocess
import sys
import typing

import numpy as np
import pytest

from quadlab import presets
from quadlab.cli import LOOP_PRESET, main
from quadlab.dynamics import POS, Z
from quadlab.nmpc import ControlLaw
from quadlab.scenarios import names

SUMMARY_KEYS = {
    "scenario", "reached", "final_error_m", "mean_error_last_2s_m", "min_clearance_obstacles_m",
    "min_clearance_floor_m", "solve_median_s", "solve_p95_s", "solve_max_s", "laws",
    "moving_obstacles",
}


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    """``run`` of a 1 s flight of two-pillars, its exit code, output and folder."""
    out, printed = tmp_path_factory.mktemp("run"), io.StringIO()
    with contextlib.redirect_stdout(printed):
        code = main(["run", "--scenario", "two-pillars", "--t-end", "1", "--out", str(out),
                     "--no-progress"])
    return code, out, printed.getvalue()


def test_short_flight_writes_four_pngs_and_reports_the_missed_target(short_run):
    code, out, printed = short_run
    assert code == 1  # a 1 s flight cannot reach the target
    for suffix in ("3d", "top", "states", "controls"):
        png = out / f"two-pillars_{suffix}.png"
        assert png.is_file() and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "two-pillars" in printed and "FAILED" in printed
    assert str(out / "run.json") in printed


def test_run_writes_one_summary_of_the_full_stacks_flight(short_run):
    _, out, _ = short_run
    (summary,) = json.loads((out / "run.json").read_text())
    assert set(summary) == SUMMARY_KEYS and summary["scenario"] == "two-pillars"
    # The same flight again, measured here: run flies presets.fly.
    result = presets.fly("two-pillars", t_end=1.0, preset=LOOP_PRESET)
    pos, target = result.states[:, POS], result.target[POS]
    error = np.linalg.norm(pos - target, axis=1)
    assert summary["reached"] is False
    assert summary["final_error_m"] == pytest.approx(error[-1], rel=1e-9)
    tail = result.t >= result.t[-1] - 2.0  # the whole of a 1 s flight
    assert tail.all() and summary["mean_error_last_2s_m"] == pytest.approx(np.mean(error[tail]))
    assert summary["min_clearance_obstacles_m"] == pytest.approx(np.min(result.clearance()))
    airborne = np.flatnonzero(result.states[:, Z] > 0.05)
    assert summary["min_clearance_floor_m"] == pytest.approx(
        np.min(result.states[airborne[0]:, Z]))
    times = (summary["solve_median_s"], summary["solve_p95_s"], summary["solve_max_s"])
    assert 0 < times[0] <= times[1] <= times[2]
    laws = summary["laws"]
    assert set(laws) <= set(typing.get_args(ControlLaw))
    assert sum(laws.values()) == len(result.solve_t)
    assert laws == {law: int(np.sum(result.law == law)) for law in laws}


def test_json_goes_where_it_is_told_with_one_summary_per_scenario(tmp_path, monkeypatch):
    # Every scenario, briefly; the figures are stubbed out (test above draws them).
    import matplotlib.pyplot as plt

    from quadlab import plotting

    for name in ("plot_flight_3d", "plot_top_view", "plot_states", "plot_controls",
                 "plot_moving_top"):
        monkeypatch.setattr(plotting, name, lambda *a, **k: plt.figure())
    path = tmp_path / "deep" / "summaries.json"
    code = main(["run", "--all", "--t-end", "0.2", "--out", str(tmp_path / "figs"), "--json",
                 str(path), "--no-progress"])
    assert code == 1
    rows = json.loads(path.read_text())
    assert [r["scenario"] for r in rows] == list(names())
    assert all(set(r) == SUMMARY_KEYS for r in rows)
    assert all(sum(r["laws"].values()) == 10 for r in rows)  # ten of the fast loop's 20 ms
    assert not (tmp_path / "figs" / "run.json").exists()


def test_full_flight_reaches_its_target_and_exits_0(tmp_path, capsys):
    code = main(["run", "--scenario", "two-pillars", "--out", str(tmp_path), "--no-progress"])
    assert code == 0
    assert len(list(tmp_path.glob("*.png"))) == 4  # 3d, top, states, controls
    assert "True" in capsys.readouterr().out
    (summary,) = json.loads((tmp_path / "run.json").read_text())
    assert summary["reached"] is True and summary["final_error_m"] < 0.05
    assert summary["min_clearance_obstacles_m"] > 0 and summary["min_clearance_floor_m"] > 0
    assert summary["mean_error_last_2s_m"] < 0.05


@pytest.mark.parametrize(("prediction", "code"), [("tracker", 0), ("frozen", 1)])
def test_a_moving_scenario_reports_its_true_clearance_for_each_prediction(tmp_path, prediction,
                                                                         code):
    # The frozen pillar is flown into: the run says so with its exit code, and its summary
    # holds the clearance to where the pillar truly was.
    assert main(["run", "--scenario", "crossing-pillar", "--prediction", prediction, "--out",
                 str(tmp_path), "--no-progress"]) == code
    (summary,) = json.loads((tmp_path / "run.json").read_text())
    assert summary["moving_obstacles"] == 1
    assert (summary["min_clearance_obstacles_m"] > 0) == (prediction == "tracker")
    assert (tmp_path / "crossing-pillar_top.png").exists()


def test_scenarios_lists_every_name(capsys):
    assert main(["scenarios"]) == 0
    out = capsys.readouterr().out
    for name in names():
        assert name in out


@pytest.mark.parametrize(
    "argv",
    [
        ["run", "--scenario", "nowhere"],
        ["run", "--t-end", "-1"],
        ["run", "--t-end", "0"],
        ["run", "--t-end", "soon"],
        ["run", "--scenaro", "two-pillars"],
        ["run", "--all", "--scenario", "forest"],
        ["bench", "--configs", "nope"],
        ["bench", "--memory-flights", "-2"],
        ["fly"],
    ],
)
def test_bad_arguments_exit_with_code_2(argv, capsys):
    with pytest.raises(SystemExit) as info:
        main(argv)
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert "usage:" in err and "Traceback" not in err


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["run", "--t-end", "-1"], "--t-end must be > 0, got -1.0"),
        (["run", "--t-end", "nan"], "--t-end must be finite"),
        (["run", "--t-end", "soon"], "--t-end must be a number of seconds, got 'soon'"),
        (["bench", "--memory-flights", "-2"], "--memory-flights must be >= 0, got -2"),
        (["bench", "--memory-flights", "2.5"], "--memory-flights must be an integer, got '2.5'"),
    ],
)
def test_bad_numbers_are_named_with_their_value(argv, message, capsys):
    with pytest.raises(SystemExit):
        main(argv)
    assert message in capsys.readouterr().err


def test_bench_offers_every_preset(capsys):
    with pytest.raises(SystemExit):
        main(["bench", "--configs", "nope"])
    err = capsys.readouterr().err
    assert all(name in err for name in presets.names())


def test_robustness_flies_the_preset_it_is_told(monkeypatch, capsys, tmp_path):
    from quadlab import robustness

    calls = []
    monkeypatch.setattr(robustness, "run_sweep", lambda *a, **k: calls.append((a, k)) or [])
    out = ["--json", str(tmp_path / "rows.json"), "--no-progress"]
    assert main(["robustness", "--config", "sqp", "--scenarios", "cup", *out]) == 0
    assert calls[0][1]["config"] == "sqp" and calls[0][0][0] == ["cup"]
    main(["robustness", "--scenarios", "cup", *out])
    assert calls[1][1]["config"] == LOOP_PRESET
    # By default on every core, for each scenario's own time.
    assert {k: calls[1][1][k] for k in ("jobs", "scheduler", "t_end")} == {
        "jobs": None, "scheduler": None, "t_end": None}
    main(["robustness", "--scenarios", "cup", "--jobs", "3", "--t-end", "2.5", *out])
    assert {k: calls[2][1][k] for k in ("jobs", "scheduler", "t_end")} == {
        "jobs": 3, "scheduler": None, "t_end": 2.5}
    main(["robustness", "--scenarios", "cup", "--scheduler", "tcp://10.0.0.5:8786", *out])
    assert (calls[3][1]["jobs"], calls[3][1]["scheduler"]) == (None, "tcp://10.0.0.5:8786")
    with pytest.raises(SystemExit):
        main(["robustness", "--config", "nope"])
    assert "sqp" in capsys.readouterr().err


def test_run_flies_the_default_preset_without_the_benchmark(tmp_path):
    # A fresh interpreter: in this one the tests have imported the benchmark already.
    code = (
        "import sys; from quadlab.cli import main; "
        f"main(['run', '--scenario', 'two-pillars', '--t-end', '0.2', '--out', {str(tmp_path)!r},"
        " '--no-progress']); "
        "print(sorted(m for m in sys.modules if m.startswith('quadlab')))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    loaded = out.stdout.strip().splitlines()[-1]
    assert "quadlab.presets" in loaded and "quadlab.bench" not in loaded


def test_unknown_scenario_message_lists_the_valid_names(capsys):
    with pytest.raises(SystemExit):
        main(["run", "--scenario", "nowhere"])
    err = capsys.readouterr().err
    assert "nowhere" in err
    for name in names():
        assert name in err


def test_no_command_prints_help_and_returns_2(capsys):
    assert main([]) == 2
    assert "run" in capsys.readouterr().out


def test_bench_writes_json_and_figure(tmp_path, capsys):
    js, png = tmp_path / "b.json", tmp_path / "b.png"
    code = main(["bench", "--scenarios", "two-pillars", "--configs", "seed-like", "default",
                 "--t-end", "0.3", "--memory-flights", "0", "--json", str(js), "--plot",
                 str(png), "--no-progress"])
    assert code == 0
    data = json.loads(js.read_text())
    assert {r["config"] for r in data["rows"]} == {"seed-like", "default"}
    assert png.read_bytes()[:4] == b"\x89PNG"
    assert "peak RSS" in capsys.readouterr().out


def test_robustness_outages_flies_the_chosen_outage_set(monkeypatch, capsys, tmp_path):
    from quadlab import robustness

    calls = []

    def run_outages(cases, jobs, progress, estimator, config, scheduler):
        calls.append((cases, jobs, progress, estimator, config))
        return []

    monkeypatch.setattr(robustness, "run_outages", run_outages)
    out = ["--json", str(tmp_path / "rows.json"), "--no-progress"]
    argv = ["robustness", "--outages", "--scenarios", "forest", "--durations", "1", "3",
            "--starts", "closest", "--winds", "0.5", "--fallback", "shift-then-lqr",
            "short-nmpc", "--jobs", "2", *out]
    assert main(argv) == 0
    cases, jobs, progress, estimator, config = calls[0]
    assert (jobs, progress, estimator, config) == (2, False, "ekf", LOOP_PRESET)
    assert cases == robustness.outage_cases(
        ["forest"], winds=(0.5,), durations=(1.0, 3.0), starts=("closest",),
        fallback_names=("shift-then-lqr", "short-nmpc"))
    # By default: the full set, with the full stack's fallback, on every core.
    main(["robustness", "--outages", *out])
    cases, jobs = calls[1][:2]
    assert jobs is None and cases == robustness.outage_cases(
        fallback_names=(presets.FULL_STACK_FALLBACK,))
    assert json.loads((tmp_path / "rows.json").read_text()) == []


@pytest.mark.parametrize(("option", "value"), [("--jobs", "0"), ("--jobs", "two"),
                                               ("--durations", "-1"), ("--fallback", "hope")])
def test_robustness_outages_refuses_bad_options(option, value, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["robustness", "--outages", option, value])
    assert exc.value.code == 2
    assert option in capsys.readouterr().err


def test_robustness_monte_carlo_draws_from_the_seed_it_is_told(monkeypatch, capsys, tmp_path):
    from quadlab import montecarlo

    calls = []

    def run_monte_carlo(*args):
        calls.append(args)
        draws = montecarlo.draws(args[0], args[1], args[2])
        rows = [robustness_row(d) for d in draws]
        return montecarlo.MonteCarloResult(args[1], draws, tuple(rows), 0.95,
                                           montecarlo.pass_rate_interval(len(rows), len(rows)))

    monkeypatch.setattr(montecarlo, "run_monte_carlo", run_monte_carlo)
    path = tmp_path / "mc.json"
    argv = ["robustness", "--monte-carlo", "5", "--seed", "7", "--scenarios", "cup", "--jobs",
            "2", "--t-end", "3", "--json", str(path), "--no-progress"]
    assert main(argv) == 0
    n, seed, names, jobs, scheduler, progress, estimator, config, t_end = calls[0]
    assert (n, seed, names, jobs, scheduler, progress) == (5, 7, ["cup"], 2, None, False)
    assert (estimator, config, t_end) == ("ekf", LOOP_PRESET, 3.0)
    out = capsys.readouterr().out
    assert "5 of 5 random plants (seed 7)" in out and "Wilson" in out
    assert json.loads(path.read_text())["n"] == 5
    main(["robustness", "--monte-carlo", "2", "--json", str(path), "--no-progress"])
    assert calls[1][:3] == (2, 0, None)  # seed 0 and every scenario unless told


def robustness_row(draw):
    from quadlab import robustness

    return robustness.SweepRow(draw.scenario, draw.label(), False, True, 0.0, 0.0, 1.0, False,
                               False, 0.0, "nmpc 1", True, "0" * 64)


@pytest.mark.parametrize(("argv", "message"), [
    (["robustness", "--jobs", "0"], "--jobs must be >= 1, got 0"),
    (["robustness", "--jobs", "two"], "--jobs must be an integer, got 'two'"),
    (["robustness", "--monte-carlo", "-1"], "--monte-carlo must be >= 1, got -1"),
    (["robustness", "--monte-carlo", "0"], "--monte-carlo must be >= 1, got 0"),
    (["robustness", "--monte-carlo", "many"], "--monte-carlo must be an integer, got 'many'"),
    (["robustness", "--monte-carlo", "3", "--seed", "-2"],
     "--seed must be an integer >= 0, got -2"),
    (["robustness", "--scheduler", "somewhere"], "--scheduler must be a Dask scheduler address"),
    (["robustness", "--scheduler", "http://host:8786"], "got 'http://host:8786'"),
    (["robustness", "--t-end", "0"], "--t-end must be > 0, got 0.0"),
    (["robustness", "--jobs", "2", "--scheduler", "localhost:8786"], "not allowed with"),
    (["robustness", "--seed", "3"], "--seed needs --monte-carlo"),
    (["robustness", "--outages", "--monte-carlo", "3"], "exclude each other"),
    (["robustness", "--outages", "--t-end", "3"], "--t-end is not for --outages"),
    (["bench", "--jobs", "2"], "--jobs and --scheduler need --flights"),
    (["bench", "--flights", "--jobs", "0"], "--jobs must be >= 1, got 0"),
])
def test_bad_parallel_options_exit_with_code_2_naming_the_option(argv, message, capsys):
    with pytest.raises(SystemExit) as info:
        main(argv)
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err


def test_without_dask_the_scheduler_option_names_the_extra(monkeypatch, capsys):
    from quadlab import parallel

    monkeypatch.setattr(parallel, "dask_available", lambda: False)
    with pytest.raises(SystemExit) as info:
        main(["robustness", "--scheduler", "localhost:8786"])
    assert info.value.code == 2
    assert f".[{parallel.DASK_EXTRA}]" in capsys.readouterr().err


def test_bench_flights_flies_in_parallel_and_leaves_the_timings_out(monkeypatch, capsys,
                                                                     tmp_path):
    from quadlab import bench

    calls = []
    real = bench.run_bench
    monkeypatch.setattr(bench, "run_bench", lambda **k: calls.append(k) or real(**k))
    js, png = tmp_path / "b.json", tmp_path / "b.png"
    argv = ["bench", "--scenarios", "two-pillars", "--configs", "default", "--t-end", "0.2",
            "--memory-flights", "0", "--json", str(js), "--plot", str(png), "--no-progress"]
    assert main([*argv, "--flights", "--jobs", "2"]) == 0
    assert (calls[0]["jobs"], calls[0]["scheduler"]) == (2, None)
    out = capsys.readouterr().out
    assert "med ms" not in out and "serial" in out
    assert json.loads(js.read_text())["timed"] is False and not png.exists()
    main([*argv, "--flights"])
    assert (calls[1]["jobs"], calls[1]["scheduler"]) == (None, None)  # every core
    main(argv)
    assert "jobs" not in calls[2]  # the timing run: the bench's serial default
