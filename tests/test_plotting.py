"""Tests of quadlab.plotting: each figure carries the artists that its docstring promises."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")  # headless: before pyplot is imported anywhere below

from dataclasses import replace

import matplotlib.pyplot as plt
import numpy as np
import pytest
from figure_artists import with_gid
from matplotlib.animation import FuncAnimation
from mpl_toolkits.mplot3d import proj3d
from mpl_toolkits.mplot3d.art3d import Poly3DCollection

from quadlab import MPCConfig, QuadParams, plotting, scenarios
from quadlab.bench import BenchResult, BenchRow
from quadlab.dynamics import POS, STATE_UNITS, Z, hover_state, hover_thrust
from quadlab.nmpc import NMPC
from quadlab.scenarios import Scenario
from quadlab.simulate import closed_loop


def fly(name: str, t_end: float):
    """A plain point-to-point flight (no planned path; test_guidance checks the guided plots)."""
    scenario = scenarios.get(name)
    return closed_loop(NMPC(QuadParams(), MPCConfig(), scenario.obstacles), scenario, t_end=t_end)


@pytest.fixture(scope="module")
def pillars():
    """Two seconds among two standing cylinders and one floating cylinder."""
    return fly("floating-pillar", 2.0)


@pytest.fixture(scope="module")
def walls():
    return fly("crossing-walls", 0.5)


# ---------------------------------------------------------------------------------------------
# 3D flight
# ---------------------------------------------------------------------------------------------


def test_flight_3d_draws_one_surface_per_cylinder_at_its_true_height(pillars):
    fig = plotting.plot_flight_3d(pillars)
    (ax,) = fig.axes
    sides = with_gid(ax, plotting.GID_CYLINDER)
    assert len(sides) == len(pillars.cylinders) == 3
    assert all(isinstance(s, Poly3DCollection) for s in sides)
    floating = int(np.sum(pillars.cylinders[:, 3] > 0))
    assert floating == 1
    # A top disc on every cylinder, and a bottom disc on the floating one.
    assert len(with_gid(ax, plotting.GID_CYLINDER_CAP)) == len(sides) + floating
    # Seen from the side in orthographic projection, the screen's vertical is z alone: each
    # side surface spans the projections of its cylinder's bottom and top.
    ax.view_init(elev=0, azim=-90)
    ax.set_proj_type("ortho")
    fig.canvas.draw()
    M = ax.get_proj()
    drawn = sorted(
        (float(v.min()), float(v.max()))
        for v in (np.concatenate([p.vertices[:, 1] for p in s.get_paths()]) for s in sides)
    )
    expected = sorted(
        tuple(float(v) for v in proj3d.proj_transform(
            np.array([cx, cx]), np.array([cy, cy]), np.array([z0, z1]), M)[1])
        for cx, cy, _, z0, z1 in pillars.cylinders
    )
    np.testing.assert_allclose(drawn, expected, rtol=0, atol=1e-9)


def test_flight_3d_draws_one_cuboid_per_box(walls):
    fig = plotting.plot_flight_3d(walls)
    (ax,) = fig.axes
    boxes = with_gid(ax, plotting.GID_BOX)
    assert len(boxes) == len(walls.boxes) == 2
    fig.canvas.draw()  # a 3D collection has its 2D paths once projected
    assert all(len(b.get_paths()) == 6 for b in boxes)
    assert not with_gid(ax, plotting.GID_CYLINDER)


def test_flight_3d_has_labelled_equal_axes_path_and_predictions(pillars):
    every = 4
    fig = plotting.plot_flight_3d(pillars, every=every, title="custom")
    (ax,) = fig.axes
    for label in (ax.get_xlabel(), ax.get_ylabel(), ax.get_zlabel()):
        assert label and "[m]" in label
    assert ax.get_title() == "custom"
    ranges = np.array([np.ptp(ax.get_xlim()), np.ptp(ax.get_ylim()), np.ptp(ax.get_zlim())])
    aspect = np.asarray(ax.get_box_aspect())
    np.testing.assert_allclose(aspect / aspect[0], ranges / ranges[0], rtol=1e-6)
    lines = ax.get_lines()
    path = [ln for ln in lines if ln.get_label() == "flown path"]
    assert len(path) == 1
    np.testing.assert_allclose(path[0].get_data_3d()[2], pillars.states[:, Z])
    n_pred = len(pillars.predictions[::every])
    assert len(lines) == 1 + n_pred
    # Start, target and the scene all lie inside the limits.
    lo = np.array([ax.get_xlim()[0], ax.get_ylim()[0], ax.get_zlim()[0]])
    hi = np.array([ax.get_xlim()[1], ax.get_ylim()[1], ax.get_zlim()[1]])
    for point in (pillars.states[0, POS], pillars.target[POS]):
        assert np.all((lo <= point) & (point <= hi))
    assert len(with_gid(ax, plotting.GID_TARGET)) == 1


def test_flight_3d_draws_into_a_given_axes(pillars):
    fig = plt.figure()
    ax = fig.add_subplot(projection="3d")
    assert plotting.plot_flight_3d(pillars, ax=ax) is fig
    assert len(fig.axes) == 1


@pytest.mark.parametrize("every", [0, -1, 1.5, True])
def test_flight_3d_rejects_a_bad_every(pillars, every):
    with pytest.raises(ValueError, match="every"):
        plotting.plot_flight_3d(pillars, every=every)


def test_flight_3d_rejects_a_2d_axes(pillars):
    _, ax = plt.subplots()
    with pytest.raises(ValueError, match="3D"):
        plotting.plot_flight_3d(pillars, ax=ax)


# ---------------------------------------------------------------------------------------------
# Time series
# ---------------------------------------------------------------------------------------------


def test_states_has_twelve_panels_with_units_data_and_targets(pillars):
    fig = plotting.plot_states(pillars)
    assert len(fig.axes) == 12
    t_pred, s_pred = pillars.one_step_predictions()
    for i, ax in enumerate(fig.axes):
        assert f"[{STATE_UNITS[i]}]" in ax.get_ylabel()
        lines = ax.get_lines()
        simulated = [ln for ln in lines if ln.get_label() == "simulated"]
        predicted = [ln for ln in lines if ln.get_marker() not in ("None", "", None)]
        assert len(simulated) == 1 and len(predicted) == 1
        np.testing.assert_allclose(simulated[0].get_ydata(), pillars.states[:, i])
        np.testing.assert_allclose(predicted[0].get_xdata(), t_pred)
        np.testing.assert_allclose(predicted[0].get_ydata(), s_pred[:, i])
        (target,) = with_gid(ax, plotting.GID_TARGET)
        assert target.get_linestyle() == "--"
        np.testing.assert_allclose(target.get_ydata(), pillars.target[i])
    assert all(ax.get_xlabel() == "t [s]" for ax in fig.axes[-3:])


def test_controls_show_four_thrusts_with_bounds_and_hover(pillars):
    fig = plotting.plot_controls(pillars)
    assert len(fig.axes) == 4
    for i, ax in enumerate(fig.axes):
        bounds = sorted(float(ln.get_ydata()[0]) for ln in with_gid(ax, plotting.GID_THRUST_BOUND))
        assert bounds == [0.0, 15.0]
        (hover,) = with_gid(ax, plotting.GID_HOVER)
        assert float(hover.get_ydata()[0]) == pytest.approx(hover_thrust(QuadParams()))
        assert "[N]" in ax.get_ylabel()
        applied = [ln for ln in ax.get_lines() if ln.get_label() == "applied"]
        np.testing.assert_allclose(applied[0].get_ydata(), pillars.controls[:, i])


def test_controls_follow_the_given_parameters_and_config(pillars):
    heavy = QuadParams(m=1.0)
    fig = plotting.plot_controls(pillars, heavy, config=MPCConfig(thrust_min=1.0, thrust_max=9.0))
    ax = fig.axes[0]
    bounds = sorted(float(ln.get_ydata()[0]) for ln in with_gid(ax, plotting.GID_THRUST_BOUND))
    assert bounds == [1.0, 9.0]
    (hover,) = with_gid(ax, plotting.GID_HOVER)
    assert float(hover.get_ydata()[0]) == pytest.approx(hover_thrust(heavy))


def test_solver_stats_budget_line_log_scale_and_failures(pillars):
    fig = plotting.plot_solver_stats(pillars)
    ax_t, ax_i = fig.axes
    (budget,) = with_gid(ax_t, plotting.GID_BUDGET)
    assert float(budget.get_ydata()[0]) == pytest.approx(0.1)
    assert ax_t.get_yscale() == "log"
    assert ax_t.get_ylabel() and ax_i.get_ylabel() == "iterations"
    solves = [ln for ln in ax_i.get_lines() if ln.get_label() == "solve"]
    np.testing.assert_allclose(solves[0].get_ydata(), pillars.iterations)

    # Mark two solves failed (one of them a fallback): both are highlighted in both panels.
    success = pillars.success.copy()
    fallback = pillars.fallback.copy()
    success[[2, 5]] = False
    fallback[5] = True
    broken = replace(pillars, success=success, fallback=fallback)
    fig = plotting.plot_solver_stats(broken, budget=0.05)
    for ax in fig.axes:
        failed = [ln for ln in ax.get_lines() if ln.get_label() == "failed"]
        ringed = [ln for ln in ax.get_lines() if ln.get_label().startswith("fallback flew")]
        np.testing.assert_allclose(failed[0].get_xdata(), pillars.solve_t[[2, 5]])
        np.testing.assert_allclose(ringed[0].get_xdata(), pillars.solve_t[[5]])
    (budget,) = with_gid(fig.axes[0], plotting.GID_BUDGET)
    assert float(budget.get_ydata()[0]) == pytest.approx(0.05)


@pytest.mark.parametrize("budget", [0.0, -0.1, float("nan")])
def test_solver_stats_rejects_a_bad_budget(pillars, budget):
    with pytest.raises(ValueError, match="budget"):
        plotting.plot_solver_stats(pillars, budget=budget)


def test_clearance_against_buffer_and_zero(pillars):
    fig = plotting.plot_clearance(pillars, buffer=0.08)
    (ax,) = fig.axes
    (line,) = [ln for ln in ax.get_lines() if ln.get_label() == "true clearance"]
    np.testing.assert_allclose(line.get_ydata(), pillars.clearance())
    (buffer,) = with_gid(ax, plotting.GID_BUFFER)
    (zero,) = with_gid(ax, plotting.GID_ZERO)
    assert float(buffer.get_ydata()[0]) == pytest.approx(0.08)
    assert float(zero.get_ydata()[0]) == 0.0
    lo, hi = ax.get_ylim()
    assert lo < 0.0 < 0.08 < hi
    assert ax.get_xlabel() and "[m]" in ax.get_ylabel()


def test_clearance_can_show_the_vertical_buffer_too(pillars):
    fig = plotting.plot_clearance(pillars, buffer=0.08, buffer_z=0.05)
    levels = sorted(float(ln.get_ydata()[0]) for ln in with_gid(fig.axes[0], plotting.GID_BUFFER))
    assert levels == [0.05, 0.08]


def test_clearance_without_obstacles_is_drawn():
    scenario = Scenario("empty", (), hover_state(0, 0, 1), hover_state(0.2, 0, 1), 0.3)
    result = closed_loop(NMPC(QuadParams(), MPCConfig()), scenario)
    assert np.all(np.isinf(result.clearance()))
    fig = plotting.plot_clearance(result)
    fig.canvas.draw()
    fig3d = plotting.plot_flight_3d(result)
    assert not with_gid(fig3d.axes[0], plotting.GID_CYLINDER)


# ---------------------------------------------------------------------------------------------
# Animation
# ---------------------------------------------------------------------------------------------


def test_animate_flight_returns_an_animation(pillars):
    anim = plotting.animate_flight(pillars, frames=3, dpi=30)
    assert isinstance(anim, FuncAnimation)
    assert len(with_gid(anim._fig.axes[0], plotting.GID_CYLINDER)) == 3
    anim.to_jshtml()  # renders every frame without error


def test_animation_html_is_self_contained_and_closes_its_figure(pillars):
    before = plt.get_fignums()
    html = plotting.animation_html(pillars, frames=4, dpi=30)
    assert isinstance(html, str)
    assert "<script" in html and "new Array(4)" in html and "data:image/png;base64" in html
    assert plt.get_fignums() == before


@pytest.mark.parametrize(("frames", "dpi"), [(1, 60), (2.5, 60), (10, 0)])
def test_animation_rejects_bad_arguments(pillars, frames, dpi):
    with pytest.raises(ValueError):
        plotting.animate_flight(pillars, frames=frames, dpi=dpi)


@pytest.mark.parametrize("view", [(20,), "side", (20, float("nan")), (True, 30)])
def test_animation_rejects_a_bad_view(pillars, view):
    with pytest.raises(ValueError, match="view"):
        plotting.animate_flight(pillars, frames=2, dpi=20, view=view)


def test_the_vehicle_is_drawn_with_its_arms_rotors_and_thrust_axis(pillars):
    state = pillars.states[40]
    size = 0.5
    arms, axis = plotting._body_cross(state, size)
    rings = plotting._rotor_rings(state, size)
    assert arms.shape == (2, 2, 3) and rings.shape[0] == 4
    # Each rotor's rim is a circle round an end of an arm, in the plane of the arms.
    ends = arms.reshape(4, 3)
    for ring in rings:
        centre = ring[:-1].mean(axis=0)
        assert np.min(np.linalg.norm(ends - centre, axis=1)) < 1e-9
        np.testing.assert_allclose(np.linalg.norm(ring - centre, axis=1), 0.32 * size)
    normal = axis[1] - axis[0]
    assert abs(np.dot(rings[0][3] - rings[0][0], normal)) < 1e-9


# ---------------------------------------------------------------------------------------------
# Benchmark solve times
# ---------------------------------------------------------------------------------------------

TIMES = {"seed-like": (0.02, 0.5, 0.09, 0.03), "rti": (0.004, 0.002, 0.003)}


@pytest.fixture
def bench_run():
    """A benchmark run built by hand: two configurations flew, a third was skipped."""
    rows = [
        BenchRow(name, "all", n_solves=len(times), solve_times=times)
        for name, times in TIMES.items()
    ]
    rows.append(BenchRow("default:compiled", "all", note="skipped: no gcc on the PATH"))
    return BenchResult(
        rows=tuple(rows), configs=("seed-like", "default:compiled", "rti"),
        scenarios=("two-pillars",), memory=None, peak_rss_mb=100.0, nproc=2, wall_time=1.0,
    )


def test_solve_times_box_and_distribution_per_flown_configuration(bench_run):
    fig = plotting.plot_solve_times(bench_run, budget=0.05)
    ax_box, ax_cdf = fig.axes
    assert [t.get_text() for t in ax_box.get_xticklabels()] == ["seed-like", "rti"]
    assert ax_box.get_yscale() == "log" and ax_cdf.get_xscale() == "log"
    steps = {ln.get_label(): ln for ln in ax_cdf.get_lines() if ln.get_gid() is None}
    assert set(steps) == set(TIMES)
    for name, times in TIMES.items():
        x, y = steps[name].get_data()
        np.testing.assert_allclose(x, 1e3 * np.sort(times))  # in ms
        np.testing.assert_allclose(y, np.arange(1, len(times) + 1) / len(times))
    (level,) = with_gid(ax_box, plotting.GID_BUDGET)
    (edge,) = with_gid(ax_cdf, plotting.GID_BUDGET)
    assert float(level.get_ydata()[0]) == pytest.approx(50.0)
    assert float(edge.get_xdata()[0]) == pytest.approx(50.0)
    assert "2 cores" in ax_cdf.get_title()


def test_solve_times_default_budget_is_the_sampling_time(bench_run):
    (level,) = with_gid(plotting.plot_solve_times(bench_run).axes[0], plotting.GID_BUDGET)
    assert float(level.get_ydata()[0]) == pytest.approx(1e3 * MPCConfig().dt)


def test_time_breakdown_stacks_the_split_of_the_typical_samples_which_adds_up():
    # Per solve: (function time, solve time, wall time of the sample) [s]; fatrop's functions
    # are not timed (NaN). The medians of the parts do not add up to the median sample, and
    # the means are the slow solve's; the bars are the means over the samples between the
    # 40th and 60th percentiles of the wall time, which add up to those samples' mean.
    rng = np.random.default_rng(1)
    wall = np.concatenate([rng.uniform(0.005, 0.007, 20), [0.5]])  # one slow solve
    default = np.column_stack([0.3 * wall, 0.9 * wall, wall])
    default[-1, 1] = 0.1  # the slow solve is mostly Python: the mean alone would say so
    fatrop = np.column_stack([np.full(11, np.nan), 0.8 * wall[:11], wall[:11]])
    parts = {"default": default, "fatrop": fatrop}
    rows = [BenchRow(name, "all", n_solves=len(p), parts=tuple(map(tuple, p)),
                     sample_median=float(np.median(p[:, 2])))
            for name, p in parts.items()]
    rows.append(BenchRow("default:compiled", "all", note="skipped: no gcc on the PATH"))
    run = BenchResult(rows=tuple(rows), configs=("default", "default:compiled", "fatrop"),
                      scenarios=("two-pillars",), memory=None, peak_rss_mb=1.0, nproc=2,
                      wall_time=1.0)
    (ax,) = plotting.plot_time_breakdown(run).axes
    bars = {}
    for container in ax.containers:
        bars[container.get_label()] = [(b.get_x(), b.get_width()) for b in container]
    assert set(bars) == {"functions", "solver", "python"}
    assert [t.get_text() for t in ax.get_yticklabels()] == ["default", "fatrop"]
    for i, p in enumerate(parts.values()):
        lo, hi = np.percentile(p[:, 2], plotting.TYPICAL_BAND)
        typical = p[(lo <= p[:, 2]) & (p[:, 2] <= hi)]
        f, q, w = typical.T
        f = np.nan_to_num(f)
        functions, solver, python = f.mean(), (q - f).mean(), (w - q).mean()
        assert bars["functions"][i] == pytest.approx((0.0, 1e3 * functions))
        assert bars["solver"][i] == pytest.approx((1e3 * functions, 1e3 * solver))  # in ms
        assert bars["python"][i] == pytest.approx((1e3 * (functions + solver), 1e3 * python))
        end = sum(bars[k][i][1] for k in bars)
        assert end == pytest.approx(1e3 * w.mean())  # the parts add up
        assert 1e3 * lo <= end <= 1e3 * hi  # to a typical sample, not the slow one
    (tick,) = with_gid(ax, plotting.GID_MEDIAN)
    np.testing.assert_allclose(tick.get_xdata(), [1e3 * r.sample_median for r in rows[:2]])
    medians = (np.median(default[:, 0]) + np.median(default[:, 1] - default[:, 0])
               + np.median(default[:, 2] - default[:, 1]))
    means = default[:, 2].mean()
    assert medians != pytest.approx(rows[0].sample_median, rel=1e-3)  # why not medians
    assert means > 3 * rows[0].sample_median  # why not means


def test_time_breakdown_of_a_row_without_its_solves_stacks_its_medians():
    row = BenchRow("default", "all", n_solves=3, functions_median=0.002, solver_median=0.004,
                   python_median=0.0005, sample_median=0.0066)
    run = BenchResult(rows=(row,), configs=("default",), scenarios=("two-pillars",),
                      memory=None, peak_rss_mb=1.0, nproc=2, wall_time=1.0)
    (ax,) = plotting.plot_time_breakdown(run).axes
    widths = [c[0].get_width() for c in ax.containers]
    assert widths == pytest.approx([2.0, 4.0, 0.5])


@pytest.mark.parametrize("budget", [0.0, -1.0, float("inf")])
def test_solve_times_rejects_a_bad_budget(bench_run, budget):
    with pytest.raises(ValueError, match="budget"):
        plotting.plot_solve_times(bench_run, budget=budget)
