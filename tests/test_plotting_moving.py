"""Tests of the moving-obstacle figures: where the obstacles were, the clearance in time, the
tracker's error, and the animation's moving outlines."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")  # headless: before pyplot is imported anywhere below

import numpy as np
import pytest
from figure_artists import with_gid

from quadlab import plotting, presets, scenarios
from quadlab.moving import min_clearance_moving
from quadlab.prediction import TRACKER_MARGIN
from quadlab.simulate import closed_loop


@pytest.fixture(scope="module")
def flights():
    """Three seconds of the crossing pillar, with the tracker and with the frozen pillar."""
    sc = scenarios.get("crossing-pillar")
    out = {}
    for source in ("tracker", "frozen"):
        stack = presets.full_stack(sc, prediction=source)
        out[source] = (closed_loop(stack.controller, sc, None, stack.estimator, stack.reference,
                                   3.0, predictor=stack.predictor), stack.predictor)
    return out


def test_the_top_view_draws_each_obstacle_at_each_time_and_the_plans_prediction(flights):
    result = flights["tracker"][0]
    times = [0.5, 1.5, 2.5]
    fig = plotting.plot_moving_top(result, times, plan_at=1.5)
    ax = fig.axes[0]
    footprints = with_gid(ax, plotting.GID_MOVING)
    assert len(footprints) == len(times)
    # Each footprint is the pillar where it truly was at its time.
    (pillar,) = result.moving
    for patch, t in zip(footprints, times, strict=True):
        np.testing.assert_allclose(patch.center, [pillar.at(t).cx, pillar.at(t).cy])
    m = int(np.argmin(np.abs(result.solve_t - 1.5)))
    predicted = with_gid(ax, plotting.GID_MOVING_PREDICTION)
    assert len(predicted) == 5  # every fourth of the 20 nodes
    np.testing.assert_allclose(predicted[-1].center, [pillar.shape.cx, pillar.shape.cy]
                               + result.obstacle_predictions[m, 16, 0, :2])


def test_the_top_view_needs_moving_obstacles():
    sc = scenarios.get("two-pillars")
    stack = presets.full_stack(sc, estimator=None)
    result = closed_loop(stack.controller, sc, t_end=0.2)
    with pytest.raises(ValueError, match="moving obstacles"):
        plotting.plot_moving_top(result)


def test_the_clearance_figure_plots_the_true_clearance_to_the_moving_obstacles(flights):
    results = {name: flight for name, (flight, _) in flights.items()}
    fig = plotting.plot_moving_clearance(results)
    ax_moving = fig.axes[0]
    for line, result in zip(ax_moving.get_lines(), results.values(), strict=False):
        want = min_clearance_moving(result.states[:, 0:3], result.t, result.moving)
        np.testing.assert_allclose(line.get_ydata(), want)
    assert with_gid(ax_moving, plotting.GID_ZERO)
    assert "min -" in ax_moving.get_legend().get_texts()[1].get_text()  # frozen collides


def test_the_tracker_figure_shows_its_error_against_the_margin(flights):
    result, tracker = flights["tracker"]
    fig = plotting.plot_tracker_error(tracker.log, result.moving, TRACKER_MARGIN)
    ax_p = fig.axes[1]
    margin = next(line for line in ax_p.get_lines() if line.get_label() == "growing margin")
    np.testing.assert_allclose(margin.get_ydata(), TRACKER_MARGIN(margin.get_xdata()))


def test_the_animation_moves_the_obstacles_outline(flights):
    result = flights["tracker"][0]
    fig, draw, count = plotting._animation_frames(result, 10, 40, plotting._ANIMATION_VIEW)
    ax = fig.axes[0]
    outlines = with_gid(ax, plotting.GID_MOVING)
    assert len(outlines) == 6  # a cylinder's two rims and four sides
    centres = []
    for frame in (0, count - 1):
        draw(frame)
        x, y, _ = outlines[0].get_data_3d()
        centres.append([np.mean(x[:-1]), np.mean(y[:-1])])
    (pillar,) = result.moving
    steps = plotting._frame_steps(result, 10)
    for centre, k in zip(centres, (steps[0], steps[-1]), strict=True):
        np.testing.assert_allclose(centre, [pillar.at(result.t[k]).cx, pillar.at(result.t[k]).cy],
                                   atol=1e-9)


def test_the_3d_view_draws_each_moving_obstacle_at_the_closest_approach(flights):
    result = flights["tracker"][0]
    fig = plotting.plot_flight_3d(result)
    outlines = with_gid(fig.axes[0], plotting.GID_MOVING)
    assert len(outlines) == 6
    (pillar,) = result.moving
    k = int(np.argmin(pillar.clearance(result.states[:, 0:3], result.t)))
    x, y, _ = outlines[0].get_data_3d()  # the bottom rim
    np.testing.assert_allclose([np.mean(x[:-1]), np.mean(y[:-1])],
                               [pillar.at(result.t[k]).cx, pillar.at(result.t[k]).cy], atol=1e-9)
