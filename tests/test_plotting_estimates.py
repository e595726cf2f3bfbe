"""Figures of notebooks 09 and 10: estimates, position errors and top views in which flights that
lie on top of each other all stay visible."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")  # headless: before pyplot is imported anywhere below

import matplotlib.pyplot as plt
import numpy as np
import pytest
from figure_artists import with_gid

from quadlab import guidance, plotting, scenarios
from quadlab.dynamics import ANG, POS, X, Y
from quadlab.estimation import EKF, MHE
from quadlab.nmpc import NMPC
from quadlab.simulate import Plant, Wind, closed_loop


@pytest.fixture(scope="module")
def estimated():
    """Two estimators on the same short windy flight: their estimates agree closely."""
    sc = scenarios.get("two-pillars")
    nmpc = NMPC(obstacles=sc.obstacles)
    plant = Plant(wind=Wind(mean=(0.5, 0.0, 0.0)))
    return {"EKF": closed_loop(nmpc, sc, plant, EKF(), t_end=1.5),
            "MHE": closed_loop(nmpc, sc, plant, MHE(horizon=4), t_end=1.5),
            "EKF, position and attitude": closed_loop(nmpc, sc, plant, EKF(measured=(POS, ANG)),
                                                      t_end=1.5)}


@pytest.fixture(scope="module")
def guided():
    sc = scenarios.get("wall-across")
    nmpc = NMPC(obstacles=sc.obstacles)
    return {"plain": closed_loop(nmpc, sc, t_end=1.0),
            "guided": closed_loop(nmpc, sc, reference=guidance.guide(sc, nmpc), t_end=1.0)}


def steps(ax):
    return [line for line in ax.get_lines() if line.get_label() not in ("true",)
            and not line.get_label().startswith("_")]


def test_estimates_that_overlap_differ_in_width_and_dashes(estimated):
    fig = plotting.plot_disturbance_estimate(estimated, truth=None)
    assert len(fig.axes) == 3
    for ax in fig.axes:
        first, *others = steps(ax)
        assert first.get_linewidth() > max(o.get_linewidth() for o in others)
        assert first.get_alpha() < 1 and all(o.get_linestyle() != "-" for o in others)
        assert len({o.get_linestyle() for o in others}) == len(others)
    plt.close(fig)


def test_the_difference_row_shows_each_estimate_minus_the_first_in_mN(estimated):
    first, second = estimated["EKF"], estimated["MHE"]
    fig = plotting.plot_disturbance_estimate({"EKF": first, "MHE": second},
                                             truth=(first.t, np.zeros((len(first.t), 3))),
                                             difference=True)
    top, bottom = fig.axes[:3], fig.axes[3:]
    assert len(bottom) == 3
    for i, ax in enumerate(bottom):
        (gap, _zero) = ax.get_lines()
        np.testing.assert_allclose(gap.get_ydata(), 1e3 * (second.disturbance[:, i]
                                                            - first.disturbance[:, i]))
    assert "mN" in bottom[0].get_ylabel()
    # The upper panels share their scale, and it holds every estimate (none is cut off).
    lo, hi = top[0].get_ylim()
    assert all(ax.get_ylim() == (lo, hi) for ax in top)
    d = np.concatenate([first.disturbance, second.disturbance])
    assert lo <= d.min() and d.max() <= hi
    plt.close(fig)


def test_one_flight_has_no_difference_row_and_difference_must_be_a_bool(estimated):
    fig = plotting.plot_disturbance_estimate({"EKF": estimated["EKF"]}, difference=True)
    assert len(fig.axes) == 3
    plt.close(fig)
    with pytest.raises(ValueError, match="difference"):
        plotting.plot_disturbance_estimate(estimated, difference="yes")


def test_position_errors_that_coincide_are_drawn_in_distinct_dashes(estimated):
    fig = plotting.plot_position_error(estimated)
    lines = fig.axes[0].get_lines()
    assert len({line.get_linestyle() for line in lines}) == len(lines) == 3
    assert fig.axes[0].get_yscale() == "log"
    plt.close(fig)


def test_the_top_view_draws_each_flight_as_a_band_under_its_planned_path(guided):
    fig = plotting.plot_top_view(guided)
    ax = fig.axes[0]
    lines = ax.get_lines()
    flown = [line for line in lines if line.get_label() in guided]
    (path,) = with_gid(ax, plotting.GID_PATH)
    (reference,) = with_gid(ax, plotting.GID_REFERENCE)
    for line, result in zip(flown, guided.values(), strict=True):
        np.testing.assert_allclose(np.column_stack(line.get_data()), result.states[:, [X, Y]])
        assert line.get_linewidth() > 2 * path.get_linewidth() and line.get_alpha() < 1
        # Drawn before (under) the thin planned path and reference, at no higher zorder.
        assert lines.index(line) < lines.index(path) < lines.index(reference)
        assert line.get_zorder() <= path.get_zorder()
    plt.close(fig)
