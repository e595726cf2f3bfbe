"""Tests of the course's flight figures in quadlab.plotting: predictions drawn over the path,
the receding horizon, the thrusts' first second, and an animation that plays offline."""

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


def test_predictions_on_top_are_drawn_after_the_path_coloured_by_solve_time(flight):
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
    assert len(fig.axes) == 2  # the colour bar
    assert "solve time" in fig.axes[1].get_ylabel()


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
    data = plotting.animation_gif(flight, frames=5, dpi=30, fps=4)
    assert data[:6] == b"GIF89a"
    gif = Image.open(io.BytesIO(data))
    assert gif.n_frames == 5
    assert gif.size == (150, 120)  # 5 x 4 inches at 30 dpi
    assert gif.info["duration"] == 250  # ms per frame at 4 frames per second
    assert gif.info["loop"] == 0  # loops forever
    assert plt.get_fignums() == open_before  # its figure is closed
    assert b"http" not in data


@pytest.mark.parametrize(("kwargs", "field"), [
    ({"frames": 1}, "frames"), ({"dpi": 0}, "dpi"), ({"fps": 0.0}, "fps"),
])
def test_animation_gif_refuses_bad_input(flight, kwargs, field):
    with pytest.raises(ValueError, match=field):
        plotting.animation_gif(flight, **kwargs)
