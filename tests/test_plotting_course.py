"""Tests of the course's figure functions in quadlab.plotting: constraint fields on a colour map
centred on zero."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")  # headless: before pyplot is imported anywhere below

import matplotlib.pyplot as plt
import numpy as np
import pytest

from quadlab import MPCConfig, plotting
from quadlab.obstacles import Box, Cylinder, constraint_field


@pytest.fixture
def ax():
    fig, ax = plt.subplots()
    yield ax
    plt.close(fig)


def _band_colours(filled, H_lo: float, H_hi: float) -> np.ndarray:
    """The RGBA colours of the filled bands whose interval lies within [H_lo, H_hi]."""
    levels = np.asarray(filled.levels)
    mids = (levels[:-1] + levels[1:]) / 2
    keep = (levels[:-1] >= H_lo) & (levels[1:] <= H_hi)
    return filled.cmap(filled.norm(mids[keep]))


def _pillar_slice():
    """The xy slice through a pillar below its top: h in m^2, far more positive than negative."""
    u = np.linspace(-0.8, 0.8, 121)
    A, B = np.meshgrid(u, u)
    H = constraint_field(Cylinder(0.0, 0.0, 0.3, 0.0, 1.5), MPCConfig())(A, B, 1.0)
    return A, B, H


def test_zero_sits_at_the_middle_of_the_map_for_lopsided_levels(ax):
    A, B, H = _pillar_slice()
    filled = plotting.plot_constraint_slice(ax, A, B, H, levels=np.linspace(-0.15, 0.45, 13))
    assert filled.norm(0.0) == pytest.approx(0.5)
    assert filled.norm(-0.15) == pytest.approx(0.0) and filled.norm(0.45) == pytest.approx(1.0)


def test_allowed_bands_are_blue_and_forbidden_ones_red(ax):
    # With these levels a linear norm would put the map's middle at h = 0.15 and paint the
    # allowed band 0 < h < 0.15 red: the flaw the centred norm removes.
    A, B, H = _pillar_slice()
    filled = plotting.plot_constraint_slice(ax, A, B, H, levels=np.linspace(-0.15, 0.45, 13))
    allowed, forbidden = _band_colours(filled, 0.0, np.inf), _band_colours(filled, -np.inf, 0.0)
    assert len(allowed) and len(forbidden)
    assert np.all(allowed[:, 2] > allowed[:, 0])  # blue over red on the allowed side
    assert np.all(forbidden[:, 0] > forbidden[:, 2])  # red over blue on the forbidden side


def test_zero_is_a_level_and_its_contour_is_drawn(ax):
    A, B, H = _pillar_slice()
    filled = plotting.plot_constraint_slice(ax, A, B, H, levels=[-0.1, 0.05, 0.2, 0.4])
    assert 0.0 in filled.levels
    zero = [c for c in ax.findobj() if c.get_gid() == plotting.GID_ZERO_LEVEL]
    assert len(zero) == 1
    # The zero contour of this slice is the grown circle: radius r + buffer_xy.
    path = np.vstack([p.vertices for p in zero[0].get_paths()])
    assert np.allclose(np.hypot(*path.T), 0.3 + MPCConfig().buffer_xy, atol=0.01)


def test_default_levels_span_both_signs_of_a_seed_box_field(ax):
    # The seed box's h ranges over [1 - M, 1]: the default levels still centre on zero.
    box = Box(-0.25, 0.25, -1.5, 1.5, 1.4, 4.0)
    X, Z = np.meshgrid(np.linspace(-2, 2, 81), np.linspace(0, 5.5, 111))
    H = constraint_field(box, MPCConfig())(X, 0.0, Z)
    filled = plotting.plot_constraint_slice(ax, X, Z, H)
    assert filled.levels[0] < 0 < filled.levels[-1] and 0.0 in filled.levels
    assert filled.norm(0.0) == pytest.approx(0.5)


@pytest.mark.parametrize("levels", [[0.1, 0.2, 0.3], [-0.3, -0.1], [-1.0, np.nan, 1.0]])
def test_levels_that_miss_a_sign_are_refused(ax, levels):
    A, B, H = _pillar_slice()
    with pytest.raises(ValueError, match="levels"):
        plotting.plot_constraint_slice(ax, A, B, H, levels=levels)


def test_a_field_of_one_sign_or_the_wrong_shape_is_refused(ax):
    A, B, H = _pillar_slice()
    with pytest.raises(ValueError, match="both signs"):
        plotting.plot_constraint_slice(ax, A, B, np.abs(H) + 1.0)
    with pytest.raises(ValueError, match="one shape"):
        plotting.plot_constraint_slice(ax, A, B, H[:-1])


# ---------------------------------------------------------------------------------------------
# The axis-distance side view
# ---------------------------------------------------------------------------------------------

FLOATING = Cylinder(4.0, 4.0, 0.35, 0.5, 2.2)
STANDING = Cylinder(4.0, 4.0, 0.35, 0.0, 2.2)


def _rectangles(ax, gid):
    return [p for p in ax.patches if p.get_gid() == gid]


def test_a_detour_round_the_axis_stays_at_its_radius(ax):
    # Half a circle of radius 0.6 round the axis at z = 1: in an x-z projection it crosses the
    # cylinder; against the distance from the axis it is the single point d = 0.6.
    angle = np.linspace(0, np.pi, 25)
    detour = np.c_[4.0 + 0.6 * np.cos(angle), 4.0 + 0.6 * np.sin(angle), np.ones_like(angle)]
    under = np.c_[np.linspace(3.0, 5.0, 9), np.full(9, 4.0), np.full(9, 0.2)]
    plotting.plot_axis_distance(ax, {"detour": detour, "under": under}, {"standing": STANDING})
    lines = {line.get_label(): line for line in ax.get_lines()}
    assert np.allclose(lines["detour"].get_xdata(), 0.6)
    assert np.allclose(lines["under"].get_xdata(), np.abs(np.linspace(-1.0, 1.0, 9)))
    assert np.allclose(lines["under"].get_ydata(), 0.2)


def test_each_cylinder_and_its_grown_outline_are_drawn(ax):
    plotting.plot_axis_distance(ax, {}, {"floating": FLOATING, "standing": STANDING},
                                buffer_xy=0.08, buffer_z=0.05)
    solid = _rectangles(ax, plotting.GID_CYLINDER)
    grown_ = _rectangles(ax, plotting.GID_BUFFER)
    assert [p.get_label() for p in solid] == ["floating", "standing"]
    boxes = [(p.get_x(), p.get_y(), p.get_width(), p.get_height()) for p in solid]
    assert np.allclose(boxes, [(0.0, 0.5, 0.35, 1.7), (0.0, 0.0, 0.35, 2.2)])
    # The floating one grows below its bottom; the standing one does not grow into the ground.
    outlines = [(p.get_y(), p.get_width(), p.get_y() + p.get_height()) for p in grown_]
    assert np.allclose(outlines, [(0.45, 0.43, 2.25), (0.0, 0.43, 2.25)])
    assert solid[1].get_hatch() and not solid[0].get_hatch()
    assert {t.get_text() for t in ax.get_legend().get_texts()} == {"floating", "standing"}


def test_no_buffer_no_outline(ax):
    plotting.plot_axis_distance(ax, {}, {"standing": STANDING})
    assert _rectangles(ax, plotting.GID_BUFFER) == []


def test_bad_cylinders_or_paths_are_refused(ax):
    with pytest.raises(ValueError, match="share one axis"):
        plotting.plot_axis_distance(ax, {}, {"a": STANDING, "b": Cylinder(0.0, 0.0, 0.3)})
    with pytest.raises(ValueError, match="Cylinder"):
        plotting.plot_axis_distance(ax, {}, {})
    with pytest.raises(ValueError, match="Cylinder"):
        plotting.plot_axis_distance(ax, {}, {"box": Box(0, 1, 0, 1, 0, 1)})
    with pytest.raises(ValueError, match=r"\(K, 3\)"):
        plotting.plot_axis_distance(ax, {"flat": np.zeros((4, 2))}, {"standing": STANDING})
