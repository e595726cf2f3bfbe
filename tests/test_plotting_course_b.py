"""Tests of the course's flight figures in quadlab.plotting: predictions drawn over the path,
the flights from above and from the side, the receding horizon, the thrusts' first second, and
an animation that plays offline."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")  # headless: before pyplot is imported anywhere below

import io
from dataclasses import replace

import matplotlib.pyplot as plt
import numpy as np
import pytest
from figure_artists import with_gid
from matplotlib.collections import PolyCollection
from PIL import Image

from quadlab import MPCConfig, QuadParams, plotting, scenarios
from quadlab.dynamics import POS, X, Y, Z
from quadlab.nmpc import NMPC
from quadlab.simulate import closed_loop


@pytest.fixture(scope="module")
def flight():
    """One second of the floating-pillar scenario: two standing cylinders, one floating."""
    scenario = scenarios.get("floating-pillar")
    controller = NMPC(QuadParams(), MPCConfig(), scenario.obstacles)
    return closed_loop(controller, scenario, t_end=1.0)


# ---------------------------------------------------------------------------------------------
# plot_flight_3d(..., predictions_on_top=True)
# ---------------------------------------------------------------------------------------------


def test_predictions_on_top_are_drawn_after_the_path_coloured_by_the_time_made(flight):
    every = 3
    fig = plotting.plot_flight_3d(flight, every=every, predictions_on_top=True)
    ax = fig.axes[0]
    lines = ax.get_lines()
    (path,) = [i for i, ln in enumerate(lines) if ln.get_label() == "flown path"]
    preds = [i for i, ln in enumerate(lines) if ln.get_gid() == plotting.GID_PREDICTION]
    chosen = np.arange(0, len(flight.solve_t), every)
    assert len(preds) == len(chosen)
    assert min(preds) > path  # drawn later: on top of the path
    for i, m in zip(preds, chosen, strict=True):
        drawn = np.array(lines[i].get_data_3d()).T
        np.testing.assert_allclose(drawn, flight.predictions[m][:, POS])
    # Later plans get colours further along the map: the first and the last differ, and each
    # is the map's colour at its solve time.
    colours = np.array([matplotlib.colors.to_rgba(lines[i].get_color()) for i in preds])
    cmap = plt.get_cmap("viridis")
    t = flight.solve_t[chosen]
    np.testing.assert_allclose(colours, cmap((t - t[0]) / (t[-1] - t[0])), atol=1e-12)
    assert not np.allclose(colours[0], colours[-1])
    assert len(fig.axes) == 2  # the colour bar: when each plan was made, not how long it took
    assert fig.axes[1].get_ylabel() == plotting.PLAN_TIME_LABEL == "time the plan was made [s]"


def test_predictions_on_top_ring_the_last_node_of_every_horizon(flight):
    every = 4
    fig = plotting.plot_flight_3d(flight, every=every, predictions_on_top=True)
    ax = fig.axes[0]
    (rings,) = [c for c in ax.collections if c.get_label() == "end of a horizon"]
    xs, ys, zs = rings._offsets3d
    np.testing.assert_allclose(np.column_stack([xs, ys, zs]),
                               flight.predictions[::every, -1][:, POS])


def test_by_default_the_predictions_stay_under_the_path_and_no_colour_bar(flight):
    fig = plotting.plot_flight_3d(flight, every=2)
    lines = fig.axes[0].get_lines()
    (path,) = [i for i, ln in enumerate(lines) if ln.get_label() == "flown path"]
    preds = [i for i, ln in enumerate(lines) if ln.get_gid() == plotting.GID_PREDICTION]
    assert preds and max(preds) < path
    assert len(fig.axes) == 1


@pytest.mark.parametrize("value", [1, "yes", None])
def test_predictions_on_top_must_be_a_bool(flight, value):
    with pytest.raises(ValueError, match="predictions_on_top"):
        plotting.plot_flight_3d(flight, predictions_on_top=value)


# ---------------------------------------------------------------------------------------------
# plot_flight_views: from above and from the side
# ---------------------------------------------------------------------------------------------


def along_the_way(result, xy):
    """Distance along the line from the start towards the target [m] of points (K, 2)."""
    start, target = result.states[0, X:Y + 1], result.target[X:Y + 1]
    return (xy - start) @ ((target - start) / np.linalg.norm(target - start))


def test_the_top_view_holds_each_obstacle_its_grown_outline_and_the_path(flight):
    config = MPCConfig(buffer_xy=0.12)
    fig = plotting.plot_flight_views(flight, config)
    ax_top = fig.axes[0]
    circles = with_gid(ax_top, plotting.GID_CYLINDER)
    np.testing.assert_allclose(sorted(c.get_radius() for c in circles),
                               sorted(flight.cylinders[:, 2]))
    grown = with_gid(ax_top, plotting.GID_BUFFER)
    np.testing.assert_allclose(sorted(c.get_radius() for c in grown),
                               sorted(flight.cylinders[:, 2] + 0.12))
    (path,) = [ln for ln in ax_top.get_lines() if ln.get_label() == "flown path"]
    np.testing.assert_allclose(np.column_stack(path.get_data()), flight.states[:, X:Y + 1])
    assert ax_top.get_aspect() == 1.0  # equal scale: round obstacles look round
    assert len(with_gid(ax_top, plotting.GID_TARGET)) == 1


def test_the_side_view_is_height_over_the_way_with_every_obstacle_outlined(flight):
    fig = plotting.plot_flight_views(flight)
    ax_side = fig.axes[1]
    (path,) = [ln for ln in ax_side.get_lines() if ln.get_label() == "flown path"]
    u, z = path.get_data()
    np.testing.assert_allclose(u, along_the_way(flight, flight.states[:, X:Y + 1]))
    np.testing.assert_allclose(z, flight.states[:, Z])
    outlines = with_gid(ax_side, plotting.GID_OUTLINE)
    assert len(outlines) == len(flight.cylinders)
    for box, (cx, cy, r, z0, z1) in zip(outlines, flight.cylinders, strict=True):
        centre = along_the_way(flight, np.array([[cx, cy]]))[0]
        np.testing.assert_allclose((box.get_x(), box.get_width()), (centre - r, 2 * r))
        np.testing.assert_allclose((box.get_y(), box.get_y() + box.get_height()), (z0, z1))
    assert not with_gid(ax_side, plotting.GID_UNDER_PATH)  # this second flies over nothing


def test_the_side_view_shades_an_obstacle_exactly_where_the_path_is_over_it(flight):
    # A made-up path along y = 2 at z = 1.5 over the first cylinder, (2, 2), r = 0.25, 1 m tall:
    # x = 1 + 2 t is inside the grown radius 0.25 + 0.1 from t = 0.325 s to t = 0.675 s.
    states = flight.states.copy()
    states[:, X], states[:, Y], states[:, Z] = 1.0 + 2.0 * flight.t, 2.0, 1.5
    over = replace(flight, states=states)
    fig = plotting.plot_flight_views(over, MPCConfig(buffer_xy=0.1, buffer_z=0.05))
    ax_side = fig.axes[1]
    (solid,) = with_gid(ax_side, plotting.GID_UNDER_PATH)
    (grown,) = with_gid(ax_side, plotting.GID_BUFFER)
    dt_plant = flight.t[1] - flight.t[0]
    for band, top in ((grown, 1.05), (solid, 1.0)):
        v = np.concatenate([p.vertices for p in band.get_paths()])
        u = along_the_way(over, np.array([[1.0 + 2.0 * 0.325, 2.0], [1.0 + 2.0 * 0.675, 2.0]]))
        step = 2.0 * dt_plant  # the path's x moves 2 dt_plant per plant step
        assert abs(v[:, 0].min() - u[0]) <= step and abs(v[:, 0].max() - u[1]) <= step
        np.testing.assert_allclose((v[:, 1].min(), v[:, 1].max()), (0.0, top))  # from the ground


def test_several_flights_are_drawn_in_colours_and_dashes_of_their_own(flight):
    other = replace(flight, states=flight.states + np.array([0, 0, 0.1] + [0] * 9))
    fig = plotting.plot_flight_views({"a": flight, "b": other})
    for ax in fig.axes[:2]:
        lines = {ln.get_label(): ln for ln in ax.get_lines() if ln.get_label() in "ab"}
        assert set(lines) == {"a", "b"}
        assert lines["a"].get_color() != lines["b"].get_color()
        assert lines["a"].get_linestyle() != lines["b"].get_linestyle()
    np.testing.assert_allclose(
        next(ln for ln in fig.axes[1].get_lines() if ln.get_label() == "b").get_ydata(),
        other.states[:, Z])


def test_the_plans_are_drawn_in_both_views_coloured_by_the_time_they_were_made(flight):
    every = 3
    fig = plotting.plot_flight_views(flight, every=every)
    ax_top, ax_side, bar = fig.axes
    chosen = np.arange(0, len(flight.solve_t), every)
    top = with_gid(ax_top, plotting.GID_PREDICTION)
    side = with_gid(ax_side, plotting.GID_PREDICTION)
    assert len(top) == len(side) == len(chosen)
    for line_top, line_side, m in zip(top, side, chosen, strict=True):
        plan = flight.predictions[m]
        np.testing.assert_allclose(np.column_stack(line_top.get_data()), plan[:, X:Y + 1])
        np.testing.assert_allclose(line_side.get_xdata(), along_the_way(flight, plan[:, X:Y + 1]))
        np.testing.assert_allclose(line_side.get_ydata(), plan[:, Z])
        np.testing.assert_array_equal(line_top.get_color(), line_side.get_color())
    assert bar.get_ylabel() == plotting.PLAN_TIME_LABEL


def test_plot_flight_views_draws_into_given_axes(flight):
    fig, axes = plt.subplots(1, 2)
    assert plotting.plot_flight_views(flight, axes=axes, legend=False) is fig
    assert axes[0].get_legend() is None and axes[1].get_legend() is None


@pytest.mark.parametrize(("args", "kwargs", "field"), [
    ((), {"every": -1}, "every"), ((), {"every": 1.5}, "every"), ((), {"legend": 1}, "legend"),
])
def test_plot_flight_views_refuses_bad_input(flight, args, kwargs, field):
    with pytest.raises(ValueError, match=field):
        plotting.plot_flight_views(flight, *args, **kwargs)


def test_plot_flight_views_refuses_what_it_cannot_draw(flight):
    with pytest.raises(ValueError, match="SimResult"):
        plotting.plot_flight_views({})
    with pytest.raises(ValueError, match="one flight"):
        plotting.plot_flight_views({"a": flight, "b": flight}, every=2)
    fig = plt.figure()
    ax3d = fig.add_subplot(1, 2, 1, projection="3d")
    with pytest.raises(ValueError, match="2D"):
        plotting.plot_flight_views(flight, axes=(ax3d, fig.add_subplot(1, 2, 2)))


# ---------------------------------------------------------------------------------------------
# plot_controls(..., zoom=...)
# ---------------------------------------------------------------------------------------------


def test_the_zoom_panel_holds_the_first_second_of_all_four_rotors_at_their_own_scale(flight):
    zoom = 0.5
    fig = plotting.plot_controls(flight, zoom=zoom)
    assert len(fig.axes) == 5
    ax = fig.axes[-1]
    assert ax.get_xlim() == (0.0, zoom)
    window = flight.t <= zoom + 1e-9
    rotors = [ln for ln in ax.get_lines() if ln.get_label().startswith("$a_")]
    assert len(rotors) == 4
    for i, line in enumerate(rotors):
        np.testing.assert_allclose(line.get_xdata(), flight.t[window])
        np.testing.assert_allclose(line.get_ydata(), flight.controls[window, i])
    lo, hi = ax.get_ylim()
    shown = flight.controls[window]
    assert lo < shown.min() and shown.max() < hi
    # Scaled to the transient, not to the bounds [0, 15] N of the full panels.
    assert hi - lo < 0.5 * np.ptp(fig.axes[0].get_ylim())
    solves = [ln for ln in ax.get_lines() if ln.get_label().startswith("_") and
              np.ptp(ln.get_xdata()) == 0 and ln.get_gid() is None]
    assert len(solves) == int(np.sum(flight.solve_t < zoom))
    assert len(with_gid(ax, plotting.GID_HOVER)) == 1


def test_the_full_panels_keep_their_labels_and_shade_the_zoomed_window(flight):
    fig = plotting.plot_controls(flight, zoom=0.3)
    for i, ax in enumerate(fig.axes[:4]):
        assert ax.get_ylabel() == f"$a_{i + 1}$ [N]"
        (shade,) = ax.patches  # axvspan: a rectangle, x in data units
        np.testing.assert_allclose((shade.get_x(), shade.get_x() + shade.get_width()), (0.0, 0.3))
    assert len(plotting.plot_controls(flight).axes) == 4


@pytest.mark.parametrize("zoom", [0.0, -1.0, float("nan"), "1"])
def test_a_bad_zoom_is_refused(flight, zoom):
    with pytest.raises(ValueError, match="zoom"):
        plotting.plot_controls(flight, zoom=zoom)


# ---------------------------------------------------------------------------------------------
# plot_receding_horizon
# ---------------------------------------------------------------------------------------------


def test_every_plan_is_drawn_from_its_solve_time_over_its_horizon(flight):
    every = 2
    fig = plotting.plot_receding_horizon(flight, every=every)
    ax_top, ax_z, ax_bars = fig.axes[:3]
    chosen = np.arange(0, len(flight.solve_t), every)
    top = with_gid(ax_top, plotting.GID_PREDICTION)
    height = with_gid(ax_z, plotting.GID_PREDICTION)
    assert len(top) == len(height) == len(chosen)
    nodes = flight.dt * np.arange(flight.predictions.shape[1])
    for line_top, line_z, m in zip(top, height, chosen, strict=True):
        np.testing.assert_allclose(line_top.get_xdata(), flight.predictions[m][:, X])
        np.testing.assert_allclose(line_top.get_ydata(), flight.predictions[m][:, Y])
        np.testing.assert_allclose(line_z.get_xdata(), flight.solve_t[m] + nodes)
        np.testing.assert_allclose(line_z.get_ydata(), flight.predictions[m][:, Z])
        np.testing.assert_array_equal(matplotlib.colors.to_rgba(line_top.get_color()),
                                      matplotlib.colors.to_rgba(line_z.get_color()))
    # One bar per plan over the sample it flies: from its solve time, dt long.
    flown = with_gid(ax_bars, plotting.GID_FLOWN_SAMPLE)
    assert len(flown) == len(chosen)
    np.testing.assert_allclose([b.get_x() for b in flown], flight.solve_t[chosen])
    np.testing.assert_allclose([b.get_width() for b in flown], flight.dt)


def test_the_grown_obstacles_are_the_buffered_ones(flight):
    config = MPCConfig(buffer_xy=0.13, buffer_z=0.07)
    fig = plotting.plot_receding_horizon(flight, config)
    ax_top = fig.axes[0]
    grown = sorted(p.get_radius() for p in with_gid(ax_top, plotting.GID_BUFFER))
    np.testing.assert_allclose(grown, sorted(flight.cylinders[:, 2] + 0.13))
    solid = sorted(p.get_radius() for p in with_gid(ax_top, plotting.GID_CYLINDER))
    np.testing.assert_allclose(solid, sorted(flight.cylinders[:, 2]))


def test_the_height_view_shades_an_obstacle_exactly_while_the_path_is_over_it(flight):
    # A made-up path along y = 2 at z = 1.5 over the first cylinder, (2, 2), r = 0.25, 1 m tall:
    # x = 1 + 2 t is inside the grown radius 0.25 + 0.1 from t = 0.325 s to t = 0.675 s.
    states = flight.states.copy()
    states[:, X], states[:, Y], states[:, Z] = 1.0 + 2.0 * flight.t, 2.0, 1.5
    over = replace(flight, states=states)
    fig = plotting.plot_receding_horizon(over, MPCConfig(buffer_xy=0.1, buffer_z=0.05))
    ax_z = fig.axes[1]
    bands = [c for c in ax_z.collections if isinstance(c, PolyCollection)]
    assert len(bands) == 2  # the cylinder, and the cylinder grown
    (grown,) = [c for c in bands if c.get_gid() == plotting.GID_BUFFER]
    (solid,) = [c for c in bands if c.get_gid() != plotting.GID_BUFFER]
    dt_plant = flight.t[1] - flight.t[0]
    for band, top in ((grown, 1.05), (solid, 1.0)):
        v = np.concatenate([p.vertices for p in band.get_paths()])
        assert abs(v[:, 0].min() - 0.325) <= dt_plant and abs(v[:, 0].max() - 0.675) <= dt_plant
        np.testing.assert_allclose((v[:, 1].min(), v[:, 1].max()), (0.0, top))  # from the ground


def test_t_max_keeps_the_plans_made_until_then(flight):
    fig = plotting.plot_receding_horizon(flight, every=1, t_max=0.45)
    kept = int(np.sum(flight.solve_t <= 0.45 + 1e-9))
    assert len(with_gid(fig.axes[0], plotting.GID_PREDICTION)) == kept == 5
    horizon = flight.dt * (flight.predictions.shape[1] - 1)
    assert fig.axes[1].get_xlim()[1] == pytest.approx(flight.solve_t[kept - 1] + horizon
                                                       + 2 * flight.dt)


@pytest.mark.parametrize(("kwargs", "field"), [
    ({"every": 0}, "every"), ({"every": 1.5}, "every"), ({"t_max": -0.1}, "t_max"),
])
def test_plot_receding_horizon_refuses_bad_input(flight, kwargs, field):
    with pytest.raises(ValueError, match=field):
        plotting.plot_receding_horizon(flight, **kwargs)


def test_a_flight_without_a_plan_before_t_max_is_refused(flight):
    late = replace(flight, solve_t=flight.solve_t + 5.0)
    with pytest.raises(ValueError, match="t_max"):
        plotting.plot_receding_horizon(late, t_max=1.0)


# ---------------------------------------------------------------------------------------------
# animation_gif
# ---------------------------------------------------------------------------------------------


def test_the_animation_is_a_looping_gif_with_one_image_per_frame(flight):
    open_before = plt.get_fignums()
    data = plotting.animation_gif(flight, frames=5, dpi=20, fps=4)
    assert data[:6] == b"GIF89a"
    gif = Image.open(io.BytesIO(data))
    assert gif.n_frames == 5
    assert gif.size == (150, 100)  # 7.5 x 5 inches at 20 dpi
    assert gif.info["duration"] == 250  # ms per frame at 4 frames per second
    assert gif.info["loop"] == 0  # loops forever
    assert plt.get_fignums() == open_before  # its figure is closed
    assert b"http" not in data


def test_by_default_every_sample_is_a_frame_600_pixels_wide_in_real_time(flight):
    data = plotting.animation_gif(flight)
    gif = Image.open(io.BytesIO(data))
    assert gif.n_frames == len(flight.solve_t) + 1  # each sample, and the end
    assert gif.size[0] >= 600
    assert gif.info["duration"] == round(1000 * flight.dt)  # one sample per dt: real time


def test_the_gif_frames_are_the_drawn_frames_in_a_few_colours(flight):
    # Decoded, every frame is what the figure showed, in the palette's colours: the frames
    # store only the pixels that changed (the rest transparent), and replaying them rebuilds
    # each picture.
    colours = 12
    fig, draw, count = plotting._animation_frames(flight, None, 20, (24.0, -62.0))
    drawn = []
    try:
        for i in range(count):
            draw(i)
            fig.canvas.draw()
            drawn.append(np.asarray(fig.canvas.buffer_rgba())[..., :3].copy())
    finally:
        plt.close(fig)
    data = plotting._gif_bytes(drawn, fps=10.0, colours=colours)
    gif = Image.open(io.BytesIO(data))
    rgb = plotting._gif_palette(colours)
    palette = Image.new("P", (1, 1))
    palette.putpalette(rgb + rgb[:3] * (256 - colours))
    colour_table = np.array(rgb).reshape(-1, 3)
    moved = 0
    for i, picture in enumerate(drawn):
        gif.seek(i)
        shown = np.asarray(gif.convert("RGB")).astype(int)
        assert len(np.unique(shown.reshape(-1, 3), axis=0)) <= colours
        # The replayed frame is the drawn picture in the palette, pixel for pixel ...
        want = Image.fromarray(picture).quantize(palette=palette, dither=Image.Dither.NONE)
        np.testing.assert_array_equal(shown, np.asarray(want.convert("RGB")))
        # ... and nearly every pixel is the palette's colour nearest to what was drawn.
        nearest = colour_table[np.argmin(
            ((picture[:, :, None, :].astype(int) - colour_table) ** 2).sum(axis=-1), axis=-1)]
        assert np.mean(np.all(shown == nearest, axis=-1)) > 0.99
        moved += i and not np.array_equal(drawn[i], drawn[i - 1])
    assert moved > count // 2  # the vehicle moves: most frames differ from the last


@pytest.mark.parametrize(("kwargs", "field"), [
    ({"frames": 1}, "frames"), ({"dpi": 0}, "dpi"), ({"fps": 0.0}, "fps"),
    ({"colours": 3}, "colours"), ({"colours": 256}, "colours"), ({"view": (1, 2, 3)}, "view"),
])
def test_animation_gif_refuses_bad_input(flight, kwargs, field):
    with pytest.raises(ValueError, match=field):
        plotting.animation_gif(flight, **kwargs)
