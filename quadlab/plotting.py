"""Figures of closed-loop flights: the path among the obstacles (in 3D, or from above and from
the side), the states, the thrusts, the solver's statistics, the clearance, and an animation;
and the solve times of a benchmark run.

Every flight function takes a :class:`~quadlab.simulate.SimResult` and returns a matplotlib
``Figure`` (or, for the animation, a ``FuncAnimation``). Figures are made with ``plt.figure`` so
that Jupyter's inline backend shows them; follow a call with ``plt.show()`` to show the figure
once. :func:`plot_solve_times` takes a :class:`~quadlab.bench.BenchResult`.

The artists that stand for obstacles and reference lines carry a ``gid`` (see the ``GID_*``
constants), so that tests and callers can find them.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.animation import FuncAnimation
from matplotlib.figure import Figure
from mpl_toolkits.mplot3d.art3d import Poly3DCollection

from ._validate import boolean, integer, nonnegative, positive, real
from .dynamics import (
    ANG,
    INPUT_NAMES,
    POS,
    STATE_NAMES,
    STATE_UNITS,
    X,
    Y,
    Z,
    body_to_world,
    hover_thrust,
)
from .params import MPCConfig, QuadParams
from .simulate import SimResult

if TYPE_CHECKING:  # the benchmark is not imported to draw a flight
    from .bench import BenchResult

__all__ = [
    "GID_BOX",
    "GID_BUDGET",
    "GID_BUFFER",
    "GID_CYLINDER",
    "GID_CYLINDER_CAP",
    "GID_HOVER",
    "GID_MEDIAN",
    "GID_MOVING",
    "GID_MOVING_PREDICTION",
    "GID_OUTLINE",
    "GID_PATH",
    "GID_PREDICTION",
    "GID_REFERENCE",
    "GID_TARGET",
    "GID_THRUST_BOUND",
    "GID_UNDER_PATH",
    "GID_ZERO",
    "PLAN_TIME_LABEL",
    "TYPICAL_BAND",
    "animate_flight",
    "animation_html",
    "plot_clearance",
    "plot_controls",
    "plot_disturbance_estimate",
    "plot_flight_3d",
    "plot_flight_views",
    "plot_moving_clearance",
    "plot_moving_top",
    "plot_position_error",
    "plot_solve_times",
    "plot_solver_stats",
    "plot_states",
    "plot_time_breakdown",
    "plot_top_view",
    "plot_tracker_error",
]

GID_CYLINDER = "cylinder"
"""gid of the side surface of a cylinder: exactly one per cylinder."""
GID_CYLINDER_CAP = "cylinder-cap"
"""gid of a cylinder's top (and, when it floats, bottom) disc."""
GID_BOX = "box"
"""gid of a box's faces: one ``Poly3DCollection`` per box."""
GID_TARGET = "target"
GID_THRUST_BOUND = "thrust-bound"
GID_HOVER = "hover-thrust"
GID_BUDGET = "budget"
GID_BUFFER = "buffer"
GID_ZERO = "zero"
GID_PATH = "planned-path"
"""gid of a guided flight's planned path."""
GID_REFERENCE = "reference"
"""gid of the reference handed to the NMPC (node 0 of each sample's stage references)."""
GID_PREDICTION = "prediction"
"""gid of one solve's predicted path (its N+1 nodes)."""
GID_MEDIAN = "median"
"""gid of the median sample's tick in :func:`plot_time_breakdown`."""
GID_OUTLINE = "outline"
"""gid of an obstacle's outline in the side view of :func:`plot_flight_views`."""
GID_UNDER_PATH = "under-path"
"""gid of the shading of an obstacle in the side view, where a path passes over it."""

_TEX_NAMES = {
    "phi": r"\phi", "theta": r"\theta", "psi": r"\psi", "vx": "v_x", "vy": "v_y", "vz": "v_z",
}
_OBSTACLE_COLOUR = "0.55"
_PREDICTION_COLOUR = "C1"
_MOVING_COLOUR = "C4"
PLAN_TIME_LABEL = "time the plan was made [s]"
"""The label of the colour bar of the plans: each plan is coloured by the time it was made."""
_PATH_STYLE = {"color": "k", "ls": "--", "lw": 1.2, "gid": GID_PATH, "label": "planned path"}
_REFERENCE_STYLE = {"color": "C4", "ls": ":", "lw": 1.6, "gid": GID_REFERENCE,
                    "label": "reference"}


def _state_label(i: int) -> str:
    """'$\\phi$ [rad]' style label of state i."""
    name = STATE_NAMES[i]
    return f"${_TEX_NAMES.get(name, name)}$ [{STATE_UNITS[i]}]"


# -- obstacles in 3D ------------------------------------------------------------------------------


def _draw_cylinder(ax, cx, cy, r, z_min, z_max, n: int = 40) -> None:
    theta = np.linspace(0.0, 2 * np.pi, n)
    th, zz = np.meshgrid(theta, np.array([z_min, z_max]))
    style = {"color": _OBSTACLE_COLOUR, "alpha": 0.45, "linewidth": 0, "shade": True}
    ax.plot_surface(cx + r * np.cos(th), cy + r * np.sin(th), zz, gid=GID_CYLINDER, **style)
    rho, th = np.meshgrid(np.array([0.0, r]), theta)
    caps = (z_min, z_max) if z_min > 0 else (z_max,)
    for z in caps:
        ax.plot_surface(
            cx + rho * np.cos(th), cy + rho * np.sin(th), np.full_like(rho, z),
            gid=GID_CYLINDER_CAP, **style,
        )


def _box_faces(x0, x1, y0, y1, z0, z1) -> list[np.ndarray]:
    c = np.array([[x, y, z] for z in (z0, z1) for y in (y0, y1) for x in (x0, x1)])
    quads = ((0, 1, 3, 2), (4, 5, 7, 6), (0, 1, 5, 4), (2, 3, 7, 6), (0, 2, 6, 4), (1, 3, 7, 5))
    return [c[list(q)] for q in quads]


def _draw_box(ax, x0, x1, y0, y1, z0, z1) -> None:
    faces = Poly3DCollection(
        _box_faces(x0, x1, y0, y1, z0, z1),
        facecolor=_OBSTACLE_COLOUR, edgecolor="0.3", linewidth=0.5, alpha=0.3, gid=GID_BOX,
    )
    ax.add_collection3d(faces)


def _scene_limits(result: SimResult) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper corners (3,) [m] that hold the path, the target and every obstacle."""
    pts = [result.states[:, POS], result.target[None, POS]]
    for cx, cy, r, z0, z1 in result.cylinders:
        pts.append(np.array([[cx - r, cy - r, z0], [cx + r, cy + r, z1]]))
    for x0, x1, y0, y1, z0, z1 in result.boxes:
        pts.append(np.array([[x0, y0, z0], [x1, y1, z1]]))
    pts = np.concatenate(pts)
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    lo[Z] = min(lo[Z], 0.0)
    # The moving obstacles' heights, and their sweep within a metre of the rest of the scene.
    for obstacle in result.moving:
        edges = np.concatenate(_outline_3d(obstacle.shape))
        swept = edges[None] + obstacle.offset(result.t[::10])[:, None]
        swept = swept.reshape(-1, 3).clip(lo - 1.0, hi + 1.0)
        lo, hi = np.minimum(lo, swept.min(axis=0)), np.maximum(hi, swept.max(axis=0))
    pad = 0.05 * max(float(np.max(hi - lo)), 1.0)
    return lo - pad, hi + pad


def _new_3d_axes(figsize=(7.0, 6.0)):
    fig = plt.figure(figsize=figsize)
    return fig, fig.add_subplot(projection="3d")


def _setup_3d(ax, result: SimResult) -> None:
    lo, hi = _scene_limits(result)
    ax.set_xlim(lo[X], hi[X])
    ax.set_ylim(lo[Y], hi[Y])
    ax.set_zlim(lo[Z], hi[Z])
    ax.set_box_aspect(tuple(hi - lo))
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    for row in result.cylinders:
        _draw_cylinder(ax, *row)
    for row in result.boxes:
        _draw_box(ax, *row)


def plot_flight_3d(
    result: SimResult,
    every: int = 5,
    ax=None,
    title: str | None = None,
    *,
    predictions_on_top: bool = False,
) -> Figure:
    """The flown path in 3D among the obstacles, with the NMPC's predictions.

    Parameters
    ----------
    result : SimResult
    every : int
        Draw the predicted trajectory (N+1 nodes) of every ``every``-th solve, >= 1.
    ax : Axes3D, optional
        Draw into this 3D axes; by default a new figure is made.
    title : str, optional
        Default: the scenario's name.
    predictions_on_top : bool
        The predictions lie almost on the flown path. By default they are drawn thin and under
        it; with True the path is a wide light band and the predictions are drawn over it,
        each coloured by the time it was made (a colour bar says which), with a ring at its last
        node, so that the reach of every horizon shows.

    Returns
    -------
    Figure
        Cylinders are shaded surfaces at their true heights (gid ``GID_CYLINDER`` for the side,
        one per cylinder), boxes translucent cuboids (gid ``GID_BOX``); the axes have equal
        scale. A guided flight adds its planned path (gid ``GID_PATH``) and the reference
        (gid ``GID_REFERENCE``). Each prediction is one line (gid ``GID_PREDICTION``). A
        moving obstacle is drawn as its outline where it was at the vehicle's closest
        approach, with the vehicle then (gid ``GID_MOVING``).
    """
    every = integer("every", every, minimum=1)
    predictions_on_top = boolean("predictions_on_top", predictions_on_top)
    if ax is None:
        fig, ax = _new_3d_axes()
    else:
        if not hasattr(ax, "get_zlim"):
            raise ValueError("ax must be a 3D axes (projection='3d')")
        fig = ax.figure
    _setup_3d(ax, result)
    if not predictions_on_top:
        _draw_predictions_under(ax, result, every)
    _draw_guidance(ax, result, dims=3)
    if predictions_on_top:
        # A wide light band under the plans, so both show where they lie on top of each other.
        ax.plot(*result.states[:, POS].T, color="0.65", lw=6.0, label="flown path")
        _draw_predictions_3d(ax, result, every)
    else:
        ax.plot(*result.states[:, POS].T, color="C0", lw=2.2, label="flown path")
    ax.scatter(*result.states[0, POS], color="C2", s=40, marker="o", label="start")
    ax.scatter(*result.target[POS], color="C3", s=90, marker="*", label="target",
               gid=GID_TARGET)
    _draw_moving_at_closest(ax, result)
    ax.set_title(result.scenario if title is None else title)
    ax.legend(loc="upper left", fontsize="small")
    return fig


def _draw_moving_at_closest(ax, result: SimResult) -> None:
    """Each moving obstacle's outline where it was when the vehicle came closest to it, with
    the vehicle's position then."""
    for j, obstacle in enumerate(result.moving):
        k = int(np.argmin(obstacle.clearance(result.states[:, POS], result.t)))
        label = "moving obstacles at the closest approach" if j == 0 else None
        for edge in _outline_3d(obstacle.shape, obstacle.offset(result.t[k])[0]):
            ax.plot(*edge.T, color=_MOVING_COLOUR, lw=1.2, gid=GID_MOVING, label=label)
            label = None
        ax.scatter(*result.states[k, POS], color=_MOVING_COLOUR, s=30, marker="o")


def _draw_predictions_under(ax, result: SimResult, every: int) -> None:
    """The predictions lie almost on the path: drawn first and thin, the path stays visible on
    top of them."""
    for i, pred in enumerate(result.predictions[::every]):
        ax.plot(*pred[:, POS].T, ".-", color=_PREDICTION_COLOUR, lw=0.7, ms=2.0, alpha=0.6,
                label="NMPC predictions" if i == 0 else None, gid=GID_PREDICTION)


def _draw_guidance(ax, result: SimResult, dims: int, labels: bool = True) -> None:
    """The planned path and the reference (node 0 of every sample) of a guided flight."""
    axes = slice(X, Z + 1) if dims == 3 else slice(X, Y + 1)
    if result.path is not None:
        style = _PATH_STYLE if labels else {**_PATH_STYLE, "label": None}
        ax.plot(*np.asarray(result.path)[:, axes].T, **style)
    if result.references is not None and len(result.references):
        style = _REFERENCE_STYLE if labels else {**_REFERENCE_STYLE, "label": None}
        ax.plot(*result.references[:, 0, axes].T, **style)


def plot_top_view(
    results: SimResult | Mapping[str, SimResult], ax=None, title: str | None = None
) -> Figure:
    """The flights seen from above: obstacles as outlines, the flown paths, and for guided
    flights the planned path and the reference.

    Parameters
    ----------
    results : SimResult or mapping of label to SimResult
        One flight, or several over the same obstacles (plain vs guided, say); the first's
        obstacles, start and target are drawn.
    ax : Axes, optional
        Draw into this 2D axes; by default a new figure is made.
    title : str, optional
        Default: the scenario's name.

    Returns
    -------
    Figure
        Equal scale in x and y. Cylinders are circles (gid ``GID_CYLINDER``), boxes rectangles
        (gid ``GID_BOX``), paths ``GID_PATH``, references ``GID_REFERENCE``. A flown path is a
        wide translucent band in its colour, under the thin planned path and reference: a
        guided flight that follows its path closely shows as the band round the line.
    """
    if isinstance(results, SimResult):
        results = {"flown path": results}
    if not results:
        raise ValueError("plot_top_view needs at least one SimResult")
    first = next(iter(results.values()))
    fig, ax = plt.subplots(figsize=(6.0, 5.5)) if ax is None else (ax.figure, ax)
    style = {"facecolor": _OBSTACLE_COLOUR, "alpha": 0.45, "edgecolor": "0.3"}
    for cx, cy, r, *_ in first.cylinders:
        ax.add_patch(plt.Circle((cx, cy), r, gid=GID_CYLINDER, **style))
    for x0, x1, y0, y1, *_ in first.boxes:
        ax.add_patch(plt.Rectangle((x0, y0), x1 - x0, y1 - y0, gid=GID_BOX, **style))
    labelled = False
    for i, (label, result) in enumerate(results.items()):
        ax.plot(result.states[:, X], result.states[:, Y], color=f"C{i}", lw=6.0, alpha=0.45,
                solid_capstyle="round", zorder=2, label=label)
    for result in results.values():  # thin, over every band
        _draw_guidance(ax, result, dims=2, labels=not labelled)
        labelled = labelled or result.path is not None
    ax.plot(*first.states[0, X:Y + 1], "o", color="C2", label="start")
    ax.plot(*first.target[X:Y + 1], "*", color="C3", ms=14, label="target", gid=GID_TARGET)
    ax.set_aspect("equal")
    ax.autoscale_view()
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(first.scenario if title is None else title)
    ax.legend(fontsize="small", loc="best")
    return fig


# -- top and side views ---------------------------------------------------------------------------


def _track(result: SimResult) -> tuple[np.ndarray, np.ndarray]:
    """The side view's axis: its origin (the start's x, y) and its direction (2,), the unit
    vector from the start towards the target (x when the two are above each other)."""
    start = result.states[0, X:Y + 1]
    way = result.target[X:Y + 1] - start
    length = float(np.linalg.norm(way))
    return start, (way / length if length > 1e-9 else np.array([1.0, 0.0]))


def _silhouettes(result: SimResult, start: np.ndarray, along: np.ndarray):
    """(number, u_min, u_max, z_min, z_max) of every obstacle seen from the side: its extent
    along the side view's axis [m], cylinders first, then boxes."""
    rows = []
    for cx, cy, r, z0, z1 in result.cylinders:
        u = float((np.array([cx, cy]) - start) @ along)
        rows.append((u - r, u + r, z0, z1))
    for x0, x1, y0, y1, z0, z1 in result.boxes:
        corners = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]]) - start
        u = corners @ along
        rows.append((float(u.min()), float(u.max()), z0, z1))
    return [(i, *row) for i, row in enumerate(rows)]


def _views_top(ax, results: Mapping[str, SimResult], buffer_xy: float, legend: bool,
               style=None) -> None:
    """The top view of :func:`plot_flight_views`: obstacles numbered, grown outlines, paths."""
    first = next(iter(results.values()))
    path_style = style or _view_style
    style = {"facecolor": _OBSTACLE_COLOUR, "alpha": 0.45, "edgecolor": "0.3"}
    grown = {"fill": False, "edgecolor": "0.25", "ls": "--", "lw": 0.9, "gid": GID_BUFFER}
    number = {"fontsize": 8, "ha": "center", "va": "bottom"}
    b = buffer_xy
    for i, (cx, cy, r, *_) in enumerate(first.cylinders):
        ax.add_patch(plt.Circle((cx, cy), r, gid=GID_CYLINDER, **style))
        if b > 0:
            ax.add_patch(plt.Circle((cx, cy), r + b, **grown))
        ax.annotate(str(i), (cx, cy + r + b), **number)
    for j, (x0, x1, y0, y1, *_) in enumerate(first.boxes):
        ax.add_patch(plt.Rectangle((x0, y0), x1 - x0, y1 - y0, gid=GID_BOX, **style))
        if b > 0:
            ax.add_patch(plt.Rectangle((x0 - b, y0 - b), x1 - x0 + 2 * b, y1 - y0 + 2 * b,
                                       **grown))
        ax.annotate(str(len(first.cylinders) + j), (0.5 * (x0 + x1), y1 + b), **number)
    for i, (label, result) in enumerate(results.items()):
        ax.plot(result.states[:, X], result.states[:, Y], label=label, **path_style(i))
        _draw_guidance(ax, result, dims=2, labels=i == 0)
    ax.plot(*first.states[0, X:Y + 1], "o", color="C2", ms=7, label="start")
    ax.plot(*first.target[X:Y + 1], "*", color="C3", ms=13, label="target", gid=GID_TARGET)
    if b > 0:
        ax.plot([], [], ls="--", color="0.25", lw=0.9, label=f"grown by buffer_xy {b:g} m")
    ax.set_aspect("equal")
    ax.autoscale_view()
    ax.set(xlabel="x [m]", ylabel="y [m]")
    if legend:
        ax.legend(fontsize="x-small", loc="best")


def _view_style(i: int) -> dict:
    """Line style of the i-th flight of a views figure: colour and dashes differ, so that
    flights drawn on top of each other all show."""
    dashes = ("-", "--", "-.", ":")
    return {"color": f"C{i}", "ls": dashes[i % len(dashes)], "lw": 2.0 if i == 0 else 1.6,
            "zorder": 4}


def _band_style(i: int) -> dict:
    """The flown path as a wide light band, for the plans drawn over it."""
    return {"color": "0.78", "lw": 6.0, "solid_capstyle": "round", "zorder": 3}


def _views_side(ax, results: Mapping[str, SimResult], buffer_xy: float, buffer_z: float,
                legend: bool, style=None) -> None:
    """The side view of :func:`plot_flight_views`: height over the distance along the way from
    the start to the target; every obstacle's outline, and the obstacle shaded where a path
    passes over its grown footprint."""
    first = next(iter(results.values()))
    style = style or _view_style
    start, along = _track(first)
    numbers: dict[tuple[float, float], list] = {}  # outlines that overlap share a label
    for i, u0, u1, z0, z1 in _silhouettes(first, start, along):
        ax.add_patch(plt.Rectangle((u0, z0), u1 - u0, z1 - z0, fill=False, edgecolor="0.55",
                                   ls=":", lw=0.9, gid=GID_OUTLINE))
        at = (round(0.5 * (u0 + u1) / 0.5) * 0.5, round(z1, 1))
        numbers.setdefault(at, [0.5 * (u0 + u1), z1]).append(str(i))
    for u_mid, z_top, *which in numbers.values():
        ax.annotate(", ".join(which), (u_mid, z_top), fontsize=8, ha="center", va="bottom",
                    color="0.35")
    for k, (label, result) in enumerate(results.items()):
        u = (result.states[:, X:Y + 1] - start) @ along
        for _, over, z0, z1, g0, g1 in _footprints(result, buffer_xy, buffer_z):
            for a, b in _intervals(over):
                ax.fill_between(u[a:b], g0, g1, color=_OBSTACLE_COLOUR, alpha=0.2, lw=0,
                                gid=GID_BUFFER)
                ax.fill_between(u[a:b], z0, z1, color=_OBSTACLE_COLOUR, alpha=0.6, lw=0,
                                gid=GID_UNDER_PATH)
        ax.plot(u, result.states[:, Z], label=label, **style(k))
    ax.plot(0.0, first.states[0, Z], "o", color="C2", ms=7)
    u_target = float((first.target[X:Y + 1] - start) @ along)
    ax.plot(u_target, first.target[Z], "*", color="C3", ms=13, gid=GID_TARGET)
    ax.fill_between([], [], color=_OBSTACLE_COLOUR, alpha=0.6, label="under the path")
    ax.autoscale_view()
    ax.set_ylim(bottom=0.0)
    ax.set(xlabel="along the line start → target [m]", ylabel="z [m]")
    if legend:
        ax.legend(fontsize="x-small", loc="best")


def _views_plans(ax_top, ax_side, result: SimResult, every: int) -> None:
    """Every ``every``-th plan in both views, coloured by the time it was made, its last node
    ringed; the colour bar goes by the side view."""
    chosen = np.arange(0, len(result.solve_t), every)
    if not chosen.size:
        return
    cmap, norm = _plan_colours(result.solve_t[chosen])
    colours = cmap(norm(result.solve_t[chosen]))
    start, along = _track(result)
    for m, colour in zip(chosen, colours, strict=True):
        plan = result.predictions[m]
        u = (plan[:, X:Y + 1] - start) @ along
        for ax, x, y in ((ax_top, plan[:, X], plan[:, Y]), (ax_side, u, plan[:, Z])):
            ax.plot(x, y, color=colour, lw=1.0, zorder=5, gid=GID_PREDICTION)
            ax.plot(x[-1], y[-1], "o", mfc="white", mec=colour, ms=4, zorder=6)
    ax_top.plot([], [], "o", mfc="white", mec="k", ms=4, label="end of a horizon")
    _plan_colourbar(ax_side.figure, cmap, norm, ax=[ax_top, ax_side], shrink=0.8, pad=0.02)


def plot_flight_views(
    results: SimResult | Mapping[str, SimResult],
    config: MPCConfig | None = None,
    *,
    every: int = 0,
    axes=None,
    title: str | None = None,
    legend: bool = True,
) -> Figure:
    """The flights from above and from the side: whether a path goes round an obstacle or
    over it.

    Parameters
    ----------
    results : SimResult or mapping of label to SimResult
        One flight, or several over the same obstacles (tunings, say), each drawn in its own
        colour and dashes; the first's obstacles, start and target are drawn.
    config : MPCConfig, optional
        The controller's buffers grow the obstacles drawn; default ``MPCConfig()``.
    every : int
        Draw every ``every``-th plan too, coloured by the time it was made (one flight only),
        >= 0; 0 (default) draws no plans.
    axes : pair of Axes, optional
        Draw the top view and the side view into these 2D axes; by default a new figure.
    title : str, optional
        Default: the scenario's name.
    legend : bool
        Give both views a legend (default True).

    Returns
    -------
    Figure
        Left (or ``axes[0]``), the top view at equal scale: the obstacles shaded and numbered
        (gid ``GID_CYLINDER``, ``GID_BOX``), dashed grown by ``buffer_xy`` (gid
        ``GID_BUFFER``), the paths, the start and the target (gid ``GID_TARGET``). Right, the
        side view: the height z over the distance along the way from the start to the target;
        each obstacle's outline seen from the side (gid ``GID_OUTLINE``), and, wherever a path
        is over an obstacle's footprint grown by ``buffer_xy``, that obstacle shaded under the
        path (gid ``GID_UNDER_PATH``; lighter to both grown by ``buffer_z``, gid
        ``GID_BUFFER``). Plans have gid ``GID_PREDICTION``.
    """
    if isinstance(results, SimResult):
        results = {"flown path": results}
    if not results or not all(isinstance(r, SimResult) for r in results.values()):
        raise ValueError("plot_flight_views needs one SimResult or a mapping of them")
    every = integer("every", every, minimum=0)
    if every and len(results) > 1:
        raise ValueError("plot_flight_views draws plans (every > 0) of one flight only")
    legend = boolean("legend", legend)
    config = MPCConfig() if config is None else config
    if axes is None:
        fig = plt.figure(figsize=(12.5, 4.6), layout="constrained")
        ax_top, ax_side = fig.subplots(1, 2, width_ratios=(1.0, 1.45))
    else:
        ax_top, ax_side = axes
        if hasattr(ax_top, "get_zlim") or hasattr(ax_side, "get_zlim"):
            raise ValueError("plot_flight_views draws into two 2D axes")
        fig = ax_top.figure
    style = _band_style if every else _view_style
    _views_top(ax_top, results, config.buffer_xy, legend, style)
    _views_side(ax_side, results, config.buffer_xy, config.buffer_z, legend, style)
    if every:
        _views_plans(ax_top, ax_side, next(iter(results.values())), every)
        if legend:
            ax_top.legend(fontsize="x-small", loc="best")
    name = next(iter(results.values())).scenario if title is None else title
    ax_top.set_title(f"{name}: from above", fontsize="medium")
    ax_side.set_title(f"{name}: from the side", fontsize="medium")
    return fig


# -- time series ----------------------------------------------------------------------------------


def plot_states(result: SimResult) -> Figure:
    """The twelve states over time: simulated plant (line) against the NMPC's one-step-ahead
    prediction (markers) and the target (dashed).

    Returns
    -------
    Figure
        4 x 3 panels in the state order of :mod:`quadlab.dynamics`, each with its unit.
    """
    fig, axes = plt.subplots(4, 3, figsize=(10, 8), sharex=True)
    t_pred, s_pred = result.one_step_predictions()
    for i, ax in enumerate(axes.flat):
        ax.plot(result.t, result.states[:, i], color="C0", lw=1.2, label="simulated")
        ax.plot(t_pred, s_pred[:, i], ".", color=_PREDICTION_COLOUR, ms=3,
                label="predicted one step ahead")
        ax.axhline(result.target[i], color="C3", ls="--", lw=0.9, label="target", gid=GID_TARGET)
        ax.set_ylabel(_state_label(i))
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    axes[0, 0].legend(fontsize="x-small", loc="best")
    fig.suptitle(f"{result.scenario}: states")
    fig.tight_layout()
    return fig


def plot_controls(
    result: SimResult,
    params: QuadParams | None = None,
    *,
    config: MPCConfig | None = None,
    zoom: float | None = None,
) -> Figure:
    """The four applied rotor thrusts with their bounds and the hover thrust.

    Parameters
    ----------
    result : SimResult
    params : QuadParams, optional
        Gives the hover thrust m g / 4 and, without ``config``, the bounds. Default
        ``QuadParams()``.
    config : MPCConfig, optional
        The controller's thrust bounds, when they are tighter than the vehicle's.
    zoom : float, optional
        Also draw the first ``zoom`` seconds [s], > 0, of all four rotors in one panel of its
        own on the right, scaled to the thrusts flown there, with a faint line at every solve:
        the transient of a flight is over long before the end of its time axis.

    Returns
    -------
    Figure
        Four panels (five with ``zoom``, the last one the zoom); the bound lines have gid
        ``GID_THRUST_BOUND``, the hover line ``GID_HOVER``.
    """
    params = QuadParams() if params is None else params
    source = params if config is None else config
    bounds = (source.thrust_min, source.thrust_max)
    a_hover = hover_thrust(params)
    if zoom is None:
        fig, axes = plt.subplots(2, 2, figsize=(10, 5), sharex=True, sharey=True)
    else:
        zoom = positive("zoom", zoom)
        fig = plt.figure(figsize=(14, 5))
        grid = fig.add_gridspec(2, 3, width_ratios=(1.0, 1.0, 1.3))
        first = fig.add_subplot(grid[0, 0])
        axes = np.array([[first, fig.add_subplot(grid[0, 1], sharex=first, sharey=first)],
                         [fig.add_subplot(grid[1, j], sharex=first, sharey=first)
                          for j in range(2)]])
    for i, ax in enumerate(axes.flat):
        _thrust_panel(ax, result, i, bounds, a_hover)
        if zoom is not None:  # shared axes as plt.subplots draws them, the zoom shaded
            ax.axvspan(0.0, zoom, color="C1", alpha=0.12, lw=0)
            ax.tick_params(labelbottom=i >= 2, labelleft=i % 2 == 0)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    axes[0, 0].legend(fontsize="x-small", loc="upper right")
    if zoom is not None:
        _thrust_zoom(fig.add_subplot(grid[:, 2]), result, zoom, bounds, a_hover)
    fig.suptitle(f"{result.scenario}: rotor thrusts")
    fig.tight_layout()
    return fig


def _thrust_label(i: int) -> str:
    return f"${INPUT_NAMES[i][0]}_{INPUT_NAMES[i][1]}$"


def _thrust_panel(ax, result: SimResult, i: int, bounds, a_hover: float) -> None:
    """Rotor i's applied thrust over the whole flight, with the bounds and the hover thrust."""
    ax.step(result.t, result.controls[:, i], where="post", color="C0", lw=1.2, label="applied")
    for j, b in enumerate(bounds):
        ax.axhline(b, color="k", ls=":", lw=1, gid=GID_THRUST_BOUND,
                   label="bounds" if j == 0 else None)
    ax.axhline(a_hover, color="C2", ls="--", lw=1, gid=GID_HOVER, label="hover thrust")
    ax.set_ylabel(f"{_thrust_label(i)} [N]")
    margin = 0.05 * (bounds[1] - bounds[0])
    ax.set_ylim(bounds[0] - margin, bounds[1] + margin)


def _thrust_zoom(ax, result: SimResult, zoom: float, bounds, a_hover: float) -> None:
    """All four rotors over [0, zoom] s, scaled to what they did there."""
    window = result.t <= zoom + 1e-9
    for t in result.solve_t[result.solve_t < zoom]:
        ax.axvline(t, color="0.85", lw=0.8, zorder=0)
    for i in range(result.controls.shape[1]):
        ax.step(result.t[window], result.controls[window, i], where="post", lw=1.4,
                color=("C0", "C1", "C3", "C4")[i], label=_thrust_label(i))
    ax.axhline(a_hover, color="C2", ls="--", lw=1, gid=GID_HOVER, label="hover thrust")
    shown = np.concatenate([result.controls[window].ravel(), [a_hover]])
    lo, hi = float(shown.min()), float(shown.max())
    for b in bounds:
        if lo - 0.1 * (hi - lo) <= b <= hi + 0.1 * (hi - lo):  # only a bound the thrusts near
            ax.axhline(b, color="k", ls=":", lw=1, gid=GID_THRUST_BOUND)
    pad = 0.08 * max(hi - lo, 0.1)
    ax.set(xlim=(0.0, zoom), ylim=(lo - pad, hi + pad), xlabel="t [s]", ylabel="thrust [N]",
           title=f"the first {zoom:g} s (grey lines: the solves)")
    ax.legend(fontsize="x-small", loc="upper right", ncol=2)


def plot_solver_stats(result: SimResult, budget: float = 0.1) -> Figure:
    """Wall time (log scale) and iterations of every solve, against the real-time budget.

    Parameters
    ----------
    result : SimResult
    budget : float
        Time available per solve [s], > 0; the NMPC's sampling time by default.

    Returns
    -------
    Figure
        Two panels. The budget line has gid ``GID_BUDGET``; failed solves are red crosses and
        solves where the controller fell back on its previous plan are ringed.
    """
    budget = positive("budget", budget)
    t = result.solve_t
    failed = ~result.success
    fallback = result.fallback
    fig, (ax_t, ax_i) = plt.subplots(2, 1, figsize=(9, 5), sharex=True)
    for ax, y, label in ((ax_t, result.solve_time, "solve time [s]"),
                         (ax_i, result.iterations, "iterations")):
        ax.plot(t, y, ".-", color="C0", lw=0.6, ms=4, label="solve")
        ax.plot(t[failed], y[failed], "x", color="C3", ms=8, mew=2, label="failed")
        ax.plot(t[fallback], y[fallback], "o", mfc="none", mec="C3", ms=11,
                label="fallback flew (shifted plan or LQR)")
        ax.set_ylabel(label)
    ax_t.axhline(budget, color="k", ls="--", lw=1, gid=GID_BUDGET, label=f"budget {budget:g} s")
    ax_t.set_yscale("log")
    ax_i.set_xlabel("t [s]")
    ax_t.legend(fontsize="x-small", loc="upper right", ncol=2)
    n_over = int(np.sum(result.solve_time > budget))
    ax_t.set_title(f"{result.scenario}: {len(t)} solves, {n_over} over budget, "
                   f"{int(np.sum(failed))} failed")
    fig.tight_layout()
    return fig


def plot_clearance(
    result: SimResult, buffer: float = 0.08, *, buffer_z: float | None = None
) -> Figure:
    """The true clearance of the plant to the nearest obstacle over time.

    Parameters
    ----------
    result : SimResult
    buffer : float
        The controller's horizontal buffer [m] (``MPCConfig.buffer_xy``), drawn for reference.
    buffer_z : float, optional
        The vertical buffer [m] (``MPCConfig.buffer_z``), drawn too when given: it is the margin
        that counts over an obstacle's top or under its bottom.

    Returns
    -------
    Figure
        One axes with the clearance, the buffer(s) (gid ``GID_BUFFER``) and zero (gid
        ``GID_ZERO``). The vertical axis stops at a few buffers, where the close passes are.
    """
    clearance = result.clearance()
    fig, ax = plt.subplots(figsize=(9, 3))
    ax.plot(result.t, clearance, color="C0", lw=1.4, label="true clearance")
    ax.axhline(buffer, color="C1", ls="--", lw=1, gid=GID_BUFFER,
               label=f"buffer {buffer:g} m" if buffer_z is None else f"buffer_xy {buffer:g} m")
    if buffer_z is not None:
        ax.axhline(buffer_z, color="C4", ls="-.", lw=1, gid=GID_BUFFER,
                   label=f"buffer_z {buffer_z:g} m")
    ax.axhline(0.0, color="C3", lw=1, gid=GID_ZERO, label="contact")
    finite = clearance[np.isfinite(clearance)]
    if finite.size:
        k = int(np.argmin(finite))
        ax.plot(result.t[np.isfinite(clearance)][k], finite[k], "v", color="C3",
                label=f"minimum {finite[k]:.3f} m")
        top = min(float(finite.max()), max(0.5, 6 * buffer))
        ax.set_ylim(min(0.0, float(finite.min())) - 0.1 * top, 1.05 * top)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("clearance [m]")
    ax.set_title(f"{result.scenario}: distance to the nearest obstacle (no buffer)")
    ax.legend(fontsize="small", loc="upper right")
    fig.tight_layout()
    return fig


# -- animation ------------------------------------------------------------------------------------

_ANIMATION_SIZE = (7.5, 5.0)
"""The animation's figure [in]: 600 x 400 pixels at its default 80 dpi."""
_ANIMATION_VIEW = (24.0, -62.0)
"""The animation's camera: (elevation, azimuth) [deg], as ``Axes3D.view_init`` takes them."""


def _view_angles(view) -> tuple[float, float]:
    """(elevation, azimuth) [deg] of a camera, checked."""
    if not isinstance(view, (tuple, list)) or len(view) != 2:
        raise ValueError(f"view must be a pair (elevation, azimuth) in degrees, got {view!r}")
    return real("view elevation", view[0]), real("view azimuth", view[1])


def _body_cross(state: np.ndarray, size: float) -> tuple[np.ndarray, np.ndarray]:
    """The two arms (2, 2, 3) and the thrust axis (2, 3) of the vehicle at this state [m]."""
    rot = np.asarray(body_to_world(state[ANG]), dtype=float)
    # Rotors sit at (+-L, +-L) in the body frame: arm 1-3 and arm 2-4 cross at the centre.
    arms_body = size * np.array([[[1, -1, 0], [-1, 1, 0]], [[1, 1, 0], [-1, -1, 0]]]) / np.sqrt(2)
    arms = state[POS] + arms_body @ rot.T
    axis = state[POS] + np.array([[0, 0, 0], [0, 0, 0.6 * size]]) @ rot.T
    return arms, axis


def _rotor_rings(state: np.ndarray, size: float, n: int = 17) -> np.ndarray:
    """The four rotor discs' rims (4, n, 3) [m], at the ends of the arms, in the body's plane."""
    rot = np.asarray(body_to_world(state[ANG]), dtype=float)
    ends = size * np.array([[1, -1], [1, 1], [-1, 1], [-1, -1]]) / np.sqrt(2)
    angle = np.linspace(0.0, 2 * np.pi, n)
    rim = 0.32 * size * np.column_stack([np.cos(angle), np.sin(angle), np.zeros(n)])
    rings = np.stack([rim + np.append(end, 0.0) for end in ends])
    return state[POS] + rings @ rot.T


def _frame_steps(result: SimResult, frames: int | None) -> np.ndarray:
    """The plant steps drawn: one per sample and the last (``frames=None``), or ``frames``
    spread evenly over the flight."""
    if frames is None:
        at_samples = np.searchsorted(result.t, result.solve_t - 1e-9)
        return np.unique(np.append(at_samples, len(result.t) - 1))
    frames = integer("frames", frames, minimum=2)
    return np.linspace(0, len(result.t) - 1, frames).round().astype(int)


def animate_flight(result: SimResult, frames: int | None = 60, dpi: int = 60,
                   view=_ANIMATION_VIEW) -> FuncAnimation:
    """An animation of the flight in 3D: the vehicle (its arms, rotors and thrust axis, drawn
    larger than life) that shows its attitude, the path flown so far and the NMPC's current
    prediction.

    Parameters
    ----------
    result : SimResult
    frames : int or None
        Number of frames, >= 2, spread evenly over the flight; None: one per sample (and one
        at the end).
    dpi : int
        Resolution of the 7.5 x 5 inch figure [dots per inch], > 0.
    view : (float, float)
        The camera's elevation and azimuth [deg]. Matplotlib draws each line wholly in front
        of or behind each surface, so choose a side from which the path passes behind no
        obstacle that it flies beside.

    Returns
    -------
    FuncAnimation
        Its figure stays open; :func:`animation_html` closes it for you.
    """
    return _animation(result, frames, dpi, view)[1]


def _animation_scene(ax, result: SimResult) -> None:
    """What every frame shows: the obstacles, a ground outline, the path's shadow and faint
    line, and the target. Without the panes, grid and ticks a frame renders about three times
    faster and compresses better; the outline, the shadow and a drop line keep the depth."""
    _setup_3d(ax, result)
    ax.set_axis_off()
    # Flat, opaque greys of the GIF's palette: a shaded translucent surface would stripe in
    # its few colours. The sides are darker than the caps, which keeps the shape.
    flat = {GID_CYLINDER: "0.66", GID_CYLINDER_CAP: "0.84", GID_BOX: "0.75"}
    for surface in ax.collections:
        grey = flat.get(surface.get_gid())
        if grey is not None:
            surface.set_facecolor(grey)
            surface.set_edgecolor(grey)
            surface.set_alpha(1.0)
            surface.set_linewidth(0.5)
    lo, hi = _scene_limits(result)
    ground = np.array([[lo[X], lo[Y]], [hi[X], lo[Y]], [hi[X], hi[Y]], [lo[X], hi[Y]],
                       [lo[X], lo[Y]]])
    ax.plot(ground[:, 0], ground[:, 1], 0.0, color="0.6", lw=0.8)
    ax.plot(result.states[:, X], result.states[:, Y], 0.0, color="0.8", lw=0.8)
    ax.plot(*result.states[:, POS].T, color="C0", lw=0.6, alpha=0.3)
    ax.scatter(*result.target[POS], color="C3", s=90, marker="*", gid=GID_TARGET)


def _outline_3d(shape, offset=(0.0, 0.0, 0.0), n: int = 24) -> list[np.ndarray]:
    """The edges (P, 3) of an obstacle moved by ``offset`` [m]: a cylinder's two rims and four
    sides, a box's twelve edges."""
    o = np.asarray(offset, dtype=float)
    if hasattr(shape, "r"):
        a = np.linspace(0.0, 2 * np.pi, n)
        rim = np.stack([shape.cx + shape.r * np.cos(a), shape.cy + shape.r * np.sin(a)], axis=1)
        rims = [np.column_stack([rim, np.full(n, z)]) + o for z in (shape.z_min, shape.z_max)]
        sides = [np.array([[*rim[i], shape.z_min], [*rim[i], shape.z_max]]) + o
                 for i in range(0, n - 1, (n - 1) // 4)][:4]
        return rims + sides
    lo = np.array([shape.x_min, shape.y_min, shape.z_min]) + o
    hi = np.array([shape.x_max, shape.y_max, shape.z_max]) + o
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                        for z in (lo[2], hi[2])])
    return [corners[[i, j]] for i in range(8) for j in range(i + 1, 8)
            if np.sum(corners[i] != corners[j]) == 1]


def _animation(result: SimResult, frames: int | None, dpi: int,
               view=_ANIMATION_VIEW) -> tuple[Figure, FuncAnimation]:
    fig, draw, count = _animation_frames(result, frames, dpi, view)
    return fig, FuncAnimation(fig, draw, frames=count, interval=100, blit=False)


def _animation_frames(result: SimResult, frames: int | None, dpi: int, view):
    """The animation's figure, the function that draws frame i into it, and the number of
    frames."""
    steps = _frame_steps(result, frames)
    dpi = positive("dpi", dpi)
    view = _view_angles(view)
    fig = plt.figure(figsize=_ANIMATION_SIZE, dpi=dpi)
    # A 3D axes fits its scene into a square; a square as wide as the figure, reaching past
    # its top and bottom (where a low, wide scene leaves nothing), lets the scene fill it.
    width, height = _ANIMATION_SIZE
    ax = fig.add_axes((0.0, 0.5 - 0.5 * width / height, 1.0, width / height), projection="3d")
    _animation_scene(ax, result)
    lo, hi = _scene_limits(result)
    ax.view_init(*view)
    (flown,) = ax.plot([], [], [], color="C0", lw=2.2, label="flown")
    (predicted,) = ax.plot([], [], [], color=_PREDICTION_COLOUR, lw=1.6,
                           label="current prediction")
    (drop,) = ax.plot([], [], [], color="0.45", lw=0.8, ls=":")
    (shadow,) = ax.plot([], [], [], "o", color="0.45", ms=4)
    arm_lines = [ax.plot([], [], [], color="k", lw=3.0, solid_capstyle="round")[0]
                 for _ in range(2)]
    rotors = [ax.plot([], [], [], color=colour, lw=1.8)[0]
              for colour in ("C3", "C3", "k", "k")]  # rotors 1 and 2 in front: red
    (thrust_axis,) = ax.plot([], [], [], color="C3", lw=2.0)
    outlines = [[ax.plot([], [], [], color=_MOVING_COLOUR, lw=1.4, gid=GID_MOVING)[0]
                 for _ in _outline_3d(obstacle.shape)] for obstacle in result.moving]
    ax.plot([], [], [], color="k", lw=3.0, label="vehicle (arms; front rotors red)")
    if result.moving:
        ax.plot([], [], [], color=_MOVING_COLOUR, lw=1.4, label="moving obstacles, where they are")
    fig.legend(loc="upper left", fontsize="small", frameon=False)
    title = fig.suptitle("", fontsize="medium")
    size = 0.07 * float(np.max(hi - lo))  # far larger than the real arm, to be seen
    solve_of_step = np.searchsorted(result.solve_t, result.t, side="right") - 1

    def draw(frame: int):
        k = steps[frame]
        s = result.states[k]
        flown.set_data_3d(*result.states[: k + 1, POS].T)
        m = solve_of_step[k]
        if m >= 0 and len(result.predictions):
            predicted.set_data_3d(*result.predictions[m][:, POS].T)
        drop.set_data_3d([s[X], s[X]], [s[Y], s[Y]], [0.0, s[Z]])
        shadow.set_data_3d([s[X]], [s[Y]], [0.0])
        arms, axis = _body_cross(s, size)
        for line, arm in zip(arm_lines, arms, strict=True):
            line.set_data_3d(*arm.T)
        for line, ring in zip(rotors, _rotor_rings(s, size), strict=True):
            line.set_data_3d(*ring.T)
        thrust_axis.set_data_3d(*axis.T)
        for obstacle, lines in zip(result.moving, outlines, strict=True):
            offset = obstacle.offset(result.t[k])[0]
            for line, edge in zip(lines, _outline_3d(obstacle.shape, offset), strict=True):
                line.set_data_3d(*edge.T)
        title.set_text(f"{result.scenario}   t = {result.t[k]:4.1f} s   z = {s[Z]:4.2f} m")
        return [flown, predicted, drop, shadow, *arm_lines, *rotors, thrust_axis, title,
                *(line for lines in outlines for line in lines)]

    return fig, draw, len(steps)


def animation_html(result: SimResult, frames: int | None = 60, dpi: int = 60,
                   view=_ANIMATION_VIEW) -> str:
    """The animation of :func:`animate_flight` as HTML and JavaScript (no ffmpeg).

    Display it with ``IPython.display.HTML``. The figure is closed, so it is not shown twice.
    Its player loads its button icons from a CDN, so offline the buttons are blank: for a
    notebook that must read offline, use :func:`animation_gif`.
    """
    fig, anim = _animation(result, frames, dpi, view)
    try:
        return anim.to_jshtml()
    finally:
        plt.close(fig)


# -- benchmark ------------------------------------------------------------------------------------


def plot_solve_times(result: BenchResult, budget: float = 0.1) -> Figure:
    """The distribution of solve times of each configuration (all scenarios pooled) against
    the sampling budget.

    Parameters
    ----------
    result : BenchResult
        A run of :func:`quadlab.bench.run_bench`; configurations that did not fly are left out.
    budget : float
        Time available per solve [s], > 0; the NMPC's sampling time by default.

    Returns
    -------
    Figure
        A box plot (whiskers at the 5th and 95th percentiles) and the empirical distribution
        function, both in milliseconds on log scales, with the budget drawn in each.
    """
    budget = positive("budget", budget)
    names = [c for c in result.configs if result.row(c).n_solves]
    data = [1e3 * np.asarray(result.row(c).solve_times) for c in names]
    fig = Figure(figsize=(10, 4), dpi=80, layout="constrained")
    ax_box, ax_cdf = fig.subplots(1, 2)
    if data:
        ax_box.boxplot(data, whis=(5, 95), showfliers=True, flierprops={"markersize": 3})
        ax_box.set_xticks(range(1, len(names) + 1), names, rotation=20)
    for name, times in zip(names, data, strict=True):
        x = np.sort(times)
        ax_cdf.step(x, np.arange(1, x.size + 1) / x.size, where="post", label=name)
    for ax in (ax_box, ax_cdf):
        ax.grid(True, which="both", alpha=0.3)
    ax_box.set_yscale("log")
    ax_box.axhline(1e3 * budget, color="crimson", ls="--", label=f"budget {1e3 * budget:.0f} ms",
                   gid=GID_BUDGET)
    ax_box.set_ylabel("solve time [ms]")
    ax_box.set_title("solve times, all scenarios (whiskers: 5-95 %)")
    ax_box.legend(loc="upper right")
    ax_cdf.set_xscale("log")
    ax_cdf.axvline(1e3 * budget, color="crimson", ls="--", label="budget", gid=GID_BUDGET)
    ax_cdf.set_xlabel("solve time [ms]")
    ax_cdf.set_ylabel("fraction of solves at or below")
    ax_cdf.set_title(f"distribution ({result.nproc} cores)")
    ax_cdf.legend(loc="best", fontsize="small")
    return fig


TYPICAL_BAND = (40.0, 60.0)
"""The percentiles of the wall time between which :func:`plot_time_breakdown` takes a
configuration's samples as typical."""


def _typical_parts(row) -> tuple[float, float, float]:
    """The mean function evaluations, solver work and Python [s] of a row's typical samples,
    those whose wall time lies within :data:`TYPICAL_BAND`: they add up to the mean of those
    samples, close to the median sample. A row without its solves' parts gives its medians."""
    if not len(row.parts):
        return tuple(0.0 if not np.isfinite(v) else v for v in
                     (row.functions_median, row.solver_median, row.python_median))
    functions, solve, wall = np.asarray(row.parts, dtype=float).T
    lo, hi = np.percentile(wall, TYPICAL_BAND)
    typical = (lo <= wall) & (wall <= hi)
    functions = np.nan_to_num(functions[typical])
    solve, wall = solve[typical], wall[typical]
    return float(functions.mean()), float((solve - functions).mean()), float((wall - solve).mean())


def plot_time_breakdown(result: BenchResult) -> Figure:
    """Where a typical sample's wall time goes, per configuration (all scenarios pooled).

    Medians do not add: the median of each part, taken on its own, sums to more or less than
    the median sample; and means are the slow solves' (a cold first solve, a failing one). The
    bars stack the parts' means over the **typical** samples, those whose wall time lies between
    the percentiles :data:`TYPICAL_BAND` (40 and 60): they add up to those samples' mean wall
    time, next to which a tick marks the median sample.

    Parameters
    ----------
    result : BenchResult
        A run of :func:`quadlab.bench.run_bench`; configurations that did not fly are left out.

    Returns
    -------
    Figure
        Horizontal stacked bars [ms], one per configuration: over its typical samples
        (``BenchRow.parts``; a row without them stacks its medians), the mean of the NLP's
        function evaluations (nothing where the solver does not time them, as the RTI's
        buffered step), of the solver's own work and of the Python around the call; a black
        tick at the median sample (``BenchRow.sample_median``, gid ``GID_MEDIAN``).
    """
    names = [c for c in result.configs if result.row(c).n_solves]
    parts = (("functions", "tab:blue"), ("solver", "tab:orange"), ("python", "tab:green"))
    fig = Figure(figsize=(8, 0.6 * max(len(names), 1) + 1.4), dpi=80, layout="constrained")
    ax = fig.subplots()
    split = np.array([[1e3 * v for v in _typical_parts(result.row(c))] for c in names])
    left = np.zeros(len(names))
    for j, (label, colour) in enumerate(parts):
        ms = split[:, j] if len(names) else np.zeros(0)
        ax.barh(names, ms, left=left, color=colour, label=label)
        left += ms
    medians = [1e3 * result.row(c).sample_median for c in names]
    ax.plot(medians, range(len(names)), "|", color="k", ms=18, mew=2.0, gid=GID_MEDIAN,
            label="median sample")
    ax.invert_yaxis()
    ax.set_xlabel("time per sample [ms]")
    lo, hi = TYPICAL_BAND
    ax.set_title(f"where a typical sample's time goes: the mean of each part over the samples "
                 f"between the {lo:.0f}th and {hi:.0f}th percentiles", fontsize="small")
    ax.grid(True, axis="x", alpha=0.3)
    ax.legend(loc="lower right")
    return fig


def plot_disturbance_estimate(
    results: Mapping[str, SimResult],
    truth: tuple[np.ndarray, np.ndarray] | None = None,
    difference: bool = False,
) -> Figure:
    """The disturbance force each flight's estimator handed the controller, per axis.

    Parameters
    ----------
    results : mapping of label to SimResult
        Flights flown with an estimator (their ``disturbance`` is logged), on the same sample
        times when ``difference`` is True.
    truth : (t (K,), F (K, 3)), optional
        The force that really acted [N] (``Plant.disturbance(t)``), drawn as a step line.
    difference : bool
        Add a row that shows each later flight's estimate minus the first's [mN]: estimates
        that agree to a few mN overlap in the upper row.

    Returns
    -------
    Figure
        Three panels, d_x, d_y, d_z [N] over t [s] (and below them, the differences). The
        first flight is a wide light line, the others thin and dashed over it, so that
        estimates that lie on top of each other all show.
    """
    difference = boolean("difference", difference)
    rows = 2 if difference and len(results) > 1 else 1
    fig, axes = plt.subplots(rows, 3, figsize=(12, 3.2 * rows), sharex=True, sharey="row",
                             squeeze=False)
    first = next(iter(results.values()))
    for i, ax in enumerate(axes[0]):
        if truth is not None:
            ax.step(truth[0], truth[1][:, i], where="post", color="k", lw=1.0, label="true")
        for j, (label, r) in enumerate(results.items()):
            style = ({"lw": 3.0, "alpha": 0.45} if j == 0 else
                     {"lw": 1.0, "ls": ("--", ":", "-.")[(j - 1) % 3]})
            ax.step(r.solve_t, r.disturbance[:, i], where="post", color=f"C{j}", label=label,
                    **style)
        ax.set_title(f"$d_{'xyz'[i]}$")
        if rows == 2:
            for j, r in list(enumerate(results.values()))[1:]:
                gap = 1e3 * (r.disturbance[:, i] - first.disturbance[:, i])
                axes[1, i].step(r.solve_t, gap, where="post", color=f"C{j}", lw=1.0)
            axes[1, i].axhline(0.0, color="k", lw=0.6)
        axes[-1, i].set_xlabel("t [s]")
    axes[0, 0].set_ylabel("force [N]")
    if rows == 2:
        axes[1, 0].set_ylabel(f"minus {next(iter(results))} [mN]")
    axes[0, 0].legend(fontsize="x-small")
    fig.tight_layout()
    return fig


def plot_position_error(results: Mapping[str, SimResult], log: bool = True) -> Figure:
    """Distance to the target [m] over time for several flights, on a log scale by default;
    each flight in its own colour and dashes, so that flights that coincide all show."""
    fig, ax = plt.subplots(figsize=(8, 3.5))
    for j, (label, r) in enumerate(results.items()):
        err = np.linalg.norm(r.states[:, POS] - r.target[POS], axis=1)
        ax.plot(r.t, err, color=f"C{j}", lw=2.2 if j == 0 else 1.3,
                ls=("-", "--", ":", "-.")[j % 4], label=label)
    if log:
        ax.set_yscale("log")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("|p - p_target| [m]")
    ax.legend(fontsize="small")
    fig.tight_layout()
    return fig


# ---------------------------------------------------------------------------------------------
# Constraint fields (notebooks 03 and 04)
# ---------------------------------------------------------------------------------------------

GID_ZERO_LEVEL = "zero-level"
"""gid of the zero contour of a constraint field: the boundary of what the NLP allows."""


def _centred_levels(H: np.ndarray, levels, per_side: int = 8) -> np.ndarray:
    """Contour levels that span both signs and include 0: the given ones, or ``per_side``
    levels on each side up to the field's 2nd and 98th percentiles."""
    if levels is None:
        lo, hi = np.nanpercentile(H, [2, 98])
        if not (lo < 0 < hi):
            raise ValueError(f"the field must take both signs, got values in [{lo!r}, {hi!r}]")
        levels = np.r_[np.linspace(lo, 0, per_side + 1), np.linspace(0, hi, per_side + 1)[1:]]
    levels = np.unique(np.r_[np.asarray(levels, dtype=float).ravel(), 0.0])
    if not (levels.size >= 3 and levels[0] < 0 < levels[-1] and np.all(np.isfinite(levels))):
        raise ValueError(f"levels must be finite and span both signs of h, got {levels!r}")
    return levels


def plot_constraint_slice(ax, A, B, H, levels=None, cmap: str = "RdBu"):
    """Filled contours of a constraint field h on a slice, on a diverging colour map centred on 0.

    The norm (matplotlib's ``TwoSlopeNorm``) puts the map's neutral middle at h = 0 whatever
    the range of the levels, so that the allowed side (h >= 0, blue with the default map) never
    takes the colour of the forbidden side (h < 0, red): with levels from -0.15 to 0.45 a plain
    linear norm would put the middle at 0.15 and paint the allowed band from 0 to 0.15 red. The
    zero contour, the boundary of what the NLP allows, is drawn thick and black.

    Parameters
    ----------
    ax : matplotlib Axes
    A, B : (m, n) ndarray
        Coordinates of the grid in the slice's plane [m] (as from ``np.meshgrid``).
    H : (m, n) ndarray
        The constraint's value at each grid point (m^2 for a cylinder, - or m for a box).
    levels : 1-D array_like, optional
        Contour levels, spanning both signs; 0 is added if missing. Default: eight levels on
        each side of 0, up to the 2nd and 98th percentiles of H.
    cmap : str
        A diverging colour map whose middle is neutral. Default ``"RdBu"``.

    Returns
    -------
    matplotlib.contour.QuadContourSet
        The filled contours, for ``fig.colorbar``. The zero contour has gid ``GID_ZERO_LEVEL``.

    Raises
    ------
    ValueError
        If the shapes differ, or the levels (given or found) do not span both signs.
    """
    from matplotlib.colors import TwoSlopeNorm

    A, B, H = (np.asarray(v, dtype=float) for v in (A, B, H))
    if not A.shape == B.shape == H.shape or H.ndim != 2:
        raise ValueError(
            f"A, B and H must be 2-D of one shape, got {A.shape}, {B.shape}, {H.shape}"
        )
    levels = _centred_levels(H, levels)
    norm = TwoSlopeNorm(vmin=levels[0], vcenter=0.0, vmax=levels[-1])
    filled = ax.contourf(A, B, H, levels=levels, cmap=cmap, norm=norm, extend="both")
    zero = ax.contour(A, B, H, levels=[0.0], colors="k", linewidths=2)
    zero.set_gid(GID_ZERO_LEVEL)
    return filled


__all__ += ["GID_ZERO_LEVEL", "plot_constraint_slice"]


def _draw_axis_cylinders(ax, cylinders: Mapping, buffer_xy: float, buffer_z: float):
    """The cylinders of :func:`plot_axis_distance` as rectangles; returns their axis (cx, cy)."""
    from matplotlib.patches import Rectangle

    from .obstacles import Cylinder, grown

    cyls = list(cylinders.items())
    if not cyls or not all(isinstance(c, Cylinder) for _, c in cyls):
        raise ValueError(f"cylinders must map labels to Cylinder objects, got {cylinders!r}")
    cx, cy = cyls[0][1].cx, cyls[0][1].cy
    if any(not np.isclose(c.cx, cx) or not np.isclose(c.cy, cy) for _, c in cyls):
        raise ValueError("the cylinders of an axis-distance view must share one axis (cx, cy)")
    for j, (label, cyl) in enumerate(cyls):
        ax.add_patch(Rectangle((0.0, cyl.z_min), cyl.r, cyl.z_max - cyl.z_min, color=f"C{3 + j}",
                               alpha=0.35, hatch="//" if j else None, label=label,
                               gid=GID_CYLINDER))
        if buffer_xy > 0 or buffer_z > 0:
            big = grown(cyl, buffer_xy, buffer_z)
            bottom = big.z_min if cyl.floating else cyl.z_min  # the ground is not grown into
            ax.add_patch(Rectangle((0.0, bottom), big.r, big.z_max - bottom, fill=False,
                                   ls="--", ec="0.3", lw=1, gid=GID_BUFFER))
    return cx, cy


def plot_axis_distance(ax, paths: Mapping, cylinders: Mapping, buffer_xy: float = 0.0,
                       buffer_z: float = 0.0):
    """A side view that cannot hide a detour: height against the distance from a cylinder's axis.

    A side view projected on a vertical plane (x against z, say) draws a path that goes round a
    pillar across the pillar, as if it flew through or under it. Plotted against the horizontal
    distance from the axis, every cylinder on that axis is the rectangle [0, r] x [z_min, z_max],
    and a path is inside a cylinder only where it is inside the rectangle: a detour stays to the
    right of it, a pass over or under comes close to the axis above or below it.

    Parameters
    ----------
    ax : matplotlib Axes
    paths : mapping of str to (K, 3) array_like
        Positions [m] of each path, by legend label.
    cylinders : mapping of str to Cylinder
        Cylinders that share one axis, by legend label (say, one obstacle read two ways). Each
        is a shaded rectangle (gid ``GID_CYLINDER``; the second and later hatched, so that
        overlapping ones stay readable), and its outline grown by the buffers is dashed (gid
        ``GID_BUFFER``) when a buffer is > 0.
    buffer_xy, buffer_z : float
        The buffers [m], >= 0, as in ``MPCConfig``.

    Returns
    -------
    matplotlib Axes
        ``ax``, with labels and a legend.

    Raises
    ------
    ValueError
        If ``cylinders`` is empty, holds something other than a Cylinder, or its cylinders do not
        share one axis; or if a path is not (K, 3).
    """
    cx, cy = _draw_axis_cylinders(ax, cylinders, buffer_xy, buffer_z)
    for label, path in paths.items():
        pts = np.asarray(path, dtype=float)
        if pts.ndim != 2 or pts.shape[1] != 3:
            raise ValueError(f"path {label!r} must be (K, 3) positions, got shape {pts.shape}")
        ax.plot(np.hypot(pts[:, 0] - cx, pts[:, 1] - cy), pts[:, 2], "o-", ms=3, label=label)
    ax.set_xlim(left=0.0)
    ax.set_xlabel("horizontal distance from the axis [m]")
    ax.set_ylabel("z [m]")
    ax.legend(fontsize=8)
    return ax


__all__ += ["plot_axis_distance"]


# -- the receding horizon -------------------------------------------------------------------------

GID_FLOWN_SAMPLE = "flown-sample"
"""gid of the bars of :func:`plot_receding_horizon` that mark the sample each plan flew."""


def _plan_colours(times: np.ndarray):
    """The colour map and its norm over the times [s] at which the plans drawn were made."""
    from matplotlib.colors import Normalize

    lo, hi = (float(times.min()), float(times.max())) if times.size else (0.0, 1.0)
    return plt.get_cmap("viridis"), Normalize(lo, max(hi, lo + 1e-9))


def _plan_colourbar(fig, cmap, norm, **where):
    from matplotlib.cm import ScalarMappable

    return fig.colorbar(ScalarMappable(norm=norm, cmap=cmap), label=PLAN_TIME_LABEL, **where)


def _draw_predictions_3d(ax, result: SimResult, every: int) -> None:
    """Every ``every``-th prediction over the path, coloured by the time it was made, its last node
    ringed (the reach of that horizon)."""
    chosen = np.arange(0, len(result.solve_t), every)
    if not chosen.size:
        return
    cmap, norm = _plan_colours(result.solve_t[chosen])
    colours = cmap(norm(result.solve_t[chosen]))
    for i, m in enumerate(chosen):
        ax.plot(*result.predictions[m][:, POS].T, color=colours[i], lw=1.4, gid=GID_PREDICTION,
                label="NMPC predictions" if i == 0 else None)
    ends = result.predictions[chosen, -1][:, POS]
    ax.scatter(*ends.T, s=16, facecolors="white", edgecolors=colours, linewidths=1.0,
               depthshade=False, label="end of a horizon")
    _plan_colourbar(ax.figure, cmap, norm, ax=ax, shrink=0.5, pad=0.12)


def _intervals(mask: np.ndarray) -> list[tuple[int, int]]:
    """(start, stop) index pairs of the runs of True in a boolean array."""
    edges = np.diff(np.concatenate([[0], mask.astype(int), [0]]))
    return list(zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1), strict=True))


def _footprints(result: SimResult, buffer_xy: float, buffer_z: float):
    """(number, over, bottom, top, grown bottom, grown top) of every obstacle: ``over`` (K,) is
    True while the flown path is inside its footprint grown by ``buffer_xy``. Cylinders are
    numbered first, then boxes; a grown obstacle that stands on the ground starts there."""
    x, y = result.states[:, X], result.states[:, Y]
    rows = [(np.hypot(x - cx, y - cy) <= r + buffer_xy, z0, z1)
            for cx, cy, r, z0, z1 in result.cylinders]
    rows += [((x0 - buffer_xy <= x) & (x <= x1 + buffer_xy)
              & (y0 - buffer_xy <= y) & (y <= y1 + buffer_xy), z0, z1)
             for x0, x1, y0, y1, z0, z1 in result.boxes]
    for i, (over, z0, z1) in enumerate(rows):
        yield i, over, z0, z1, (z0 - buffer_z if z0 > 0 else z0), z1 + buffer_z


def _rh_top(ax, result: SimResult, chosen, colours, buffer_xy: float) -> None:
    """Top view: obstacles, their grown outlines, the flown path under the plans."""
    style = {"facecolor": _OBSTACLE_COLOUR, "alpha": 0.45, "edgecolor": "0.3"}
    grown = {"fill": False, "edgecolor": "0.25", "ls": "--", "lw": 1.0, "gid": GID_BUFFER}
    number = {"fontsize": 8, "ha": "center", "va": "bottom"}
    for i, (cx, cy, r, *_) in enumerate(result.cylinders):
        ax.add_patch(plt.Circle((cx, cy), r, gid=GID_CYLINDER, **style))
        ax.add_patch(plt.Circle((cx, cy), r + buffer_xy, **grown))
        ax.annotate(str(i), (cx, cy + r + buffer_xy), **number)
    b = buffer_xy
    for j, (x0, x1, y0, y1, *_) in enumerate(result.boxes):
        ax.add_patch(plt.Rectangle((x0, y0), x1 - x0, y1 - y0, gid=GID_BOX, **style))
        ax.add_patch(plt.Rectangle((x0 - b, y0 - b), x1 - x0 + 2 * b, y1 - y0 + 2 * b, **grown))
        ax.annotate(str(len(result.cylinders) + j), (0.5 * (x0 + x1), y1 + b), **number)
    ax.plot(result.states[:, X], result.states[:, Y], color="0.8", lw=6, zorder=1,
            solid_capstyle="round", label="flown path")
    for m, colour in zip(chosen, colours, strict=True):
        plan = result.predictions[m]
        ax.plot(plan[:, X], plan[:, Y], color=colour, lw=1.0, zorder=2, gid=GID_PREDICTION)
        ax.plot(plan[-1, X], plan[-1, Y], "o", mfc="white", mec=colour, ms=5, zorder=3)
    ax.plot(*result.states[0, X:Y + 1], "o", color="C2", ms=8, label="start")
    ax.plot(*result.target[X:Y + 1], "*", color="C3", ms=14, label="target", gid=GID_TARGET)
    ax.plot([], [], "o", mfc="white", mec="k", ms=5, label="end of a horizon")
    ax.plot([], [], ls="--", color="0.25", lw=1.0, label=f"grown by {buffer_xy:g} m")
    ax.set_aspect("equal")
    ax.autoscale_view()
    ax.set(xlabel="x [m]", ylabel="y [m]", title="top view")
    ax.legend(fontsize="x-small", loc="best")


def _rh_height(ax, result: SimResult, chosen, colours, buffer_xy: float, buffer_z: float):
    """z(t): the flown height under the plans, and every obstacle the path is over."""
    ax.plot(result.t, result.states[:, Z], color="0.8", lw=6, zorder=1, label="flown z(t)")
    nodes = result.dt * np.arange(result.predictions.shape[1])
    for m, colour in zip(chosen, colours, strict=True):
        t0, plan = result.solve_t[m], result.predictions[m]
        ax.plot(t0 + nodes, plan[:, Z], color=colour, lw=1.0, zorder=2, gid=GID_PREDICTION)
        ax.plot(t0 + nodes[-1], plan[-1, Z], "o", mfc="white", mec=colour, ms=5, zorder=3)
    numbers: dict[tuple[float, float], list] = {}  # obstacles passed together share a label
    for i, over, z0, z1, g0, g1 in _footprints(result, buffer_xy, buffer_z):
        for a, b in _intervals(over):
            t = result.t[a:b]
            ax.fill_between(t, g0, g1, color=_OBSTACLE_COLOUR, alpha=0.2, lw=0, gid=GID_BUFFER)
            ax.fill_between(t, z0, z1, color=_OBSTACLE_COLOUR, alpha=0.5, lw=0)
            at = (round(float(t.mean()), 0), round(0.5 * (z0 + z1), 1))
            numbers.setdefault(at, [float(t.mean()), 0.5 * (z0 + z1)]).append(str(i))
    for t_mid, z_mid, *which in numbers.values():
        ax.annotate(", ".join(which), (t_mid, z_mid), ha="center", fontsize=8)
    ax.set(ylabel="z [m]", title="height over time; shaded: the obstacle under the path "
           f"(lighter: grown by {buffer_z:g} m)")
    ax.title.set_fontsize("small")
    ax.tick_params(labelbottom=False)


def _rh_bars(ax, result: SimResult, chosen, colours) -> None:
    """One bar per plan over the time its horizon covers; the sample flown dark."""
    horizon = result.dt * (result.predictions.shape[1] - 1)
    for row, (m, colour) in enumerate(zip(chosen, colours, strict=True)):
        ax.barh(row, horizon, left=result.solve_t[m], height=0.7, color=colour, alpha=0.3)
        ax.barh(row, result.dt, left=result.solve_t[m], height=0.7, color=colour,
                gid=GID_FLOWN_SAMPLE)
    ax.set(xlabel="t [s]", ylabel="plan", yticks=[],
           title="the time each plan covers (dark: the sample it flies)")
    ax.title.set_fontsize("small")
    ax.invert_yaxis()


def plot_receding_horizon(
    result: SimResult,
    config: MPCConfig | None = None,
    *,
    every: int = 2,
    t_max: float | None = None,
) -> Figure:
    """The receding horizon: the plans over the flight from above and as height over time, each
    coloured by the time it was made, and the stretch of time each one covers.

    Parameters
    ----------
    result : SimResult
    config : MPCConfig, optional
        The controller's settings; its buffers grow the obstacles drawn. Default ``MPCConfig()``.
    every : int
        Draw the plan of every ``every``-th solve, >= 1.
    t_max : float, optional
        Draw only the plans made up to ``t_max`` [s], >= 0, and end the time axes where the last
        of them ends. Default: every plan.

    Returns
    -------
    Figure
        Left, the top view: the obstacles shaded (gid ``GID_CYLINDER``, ``GID_BOX``), grown by
        ``buffer_xy`` dashed (gid ``GID_BUFFER``), numbered cylinders first; the flown path a
        wide grey band; each plan a line (gid ``GID_PREDICTION``) with a ring at its last node.
        Right, above: the same as z(t), each plan from the time it was made to the end of its
        horizon; where the flown path is over an obstacle's grown footprint, that obstacle is
        shaded from its bottom to its top, and lighter to both grown by ``buffer_z`` (gid
        ``GID_BUFFER``). Right, below: one bar per plan over the time it covers, dark over the
        sample it flies (gid ``GID_FLOWN_SAMPLE``). A colour bar gives the times the plans
        were made.
    """
    config = MPCConfig() if config is None else config
    every = integer("every", every, minimum=1)
    chosen = np.arange(0, len(result.solve_t), every)
    if t_max is not None:
        t_max = nonnegative("t_max", t_max)
        chosen = chosen[result.solve_t[chosen] <= t_max + 1e-9]
    if not chosen.size:
        raise ValueError(f"plot_receding_horizon: no plan made up to t_max = {t_max!r}")
    cmap, norm = _plan_colours(result.solve_t[chosen])
    colours = cmap(norm(result.solve_t[chosen]))
    fig = plt.figure(figsize=(13, 6), layout="constrained")
    grid = fig.add_gridspec(2, 2, width_ratios=(1.0, 1.35), height_ratios=(2.2, 1.0))
    ax_top, ax_z = fig.add_subplot(grid[:, 0]), fig.add_subplot(grid[0, 1])
    ax_bars = fig.add_subplot(grid[1, 1], sharex=ax_z)
    _rh_top(ax_top, result, chosen, colours, config.buffer_xy)
    _rh_height(ax_z, result, chosen, colours, config.buffer_xy, config.buffer_z)
    _rh_bars(ax_bars, result, chosen, colours)
    horizon = result.dt * (result.predictions.shape[1] - 1)
    ax_z.set_xlim(0.0, float(result.solve_t[chosen[-1]]) + horizon + 2 * result.dt)
    _plan_colourbar(fig, cmap, norm, ax=[ax_z, ax_bars], shrink=0.9)
    fig.suptitle(f"{result.scenario}: the receding horizon")
    return fig


# -- an animation that plays offline -------------------------------------------------------------


def animation_gif(
    result: SimResult, frames: int | None = None, dpi: int = 80, fps: float = 10.0,
    colours: int = 16, view=_ANIMATION_VIEW,
) -> bytes:
    """The animation of :func:`animate_flight` as an animated GIF, written by Pillow.

    A GIF plays wherever an image shows, offline and without a kernel, and loads nothing from
    the network (the HTML of :func:`animation_html` fetches its buttons' icons). Show it with
    ``IPython.display.Image(data=..., format="gif")``. The figure is closed.

    The file is kept small for a notebook: every frame shares one palette of a few colours
    (no dithering), and a frame stores only the pixels that changed since the last one, the
    rest transparent, which the GIF's compression packs into almost nothing.

    Parameters
    ----------
    result : SimResult
    frames : int or None
        None (default): one frame per sample of the controller, and one at the end; else that
        many frames, >= 2, spread evenly over the flight.
    dpi : int
        Resolution [dots per inch], > 0; the figure is 7.5 x 5 inches, 600 x 400 pixels at the
        default 80.
    fps : float
        Frames per second, > 0; the GIF loops. At one frame per sample, ``1 / dt`` plays the
        flight in real time (the default 10 for dt = 0.1 s).
    colours : int
        The palette's colours, 4 to 255.
    view : (float, float)
        The camera's elevation and azimuth [deg], as in :func:`animate_flight`.

    Returns
    -------
    bytes
        The GIF file.
    """
    fps = positive("fps", fps)
    colours = integer("colours", colours, minimum=4)
    if colours > 255:
        raise ValueError(f"colours must be at most 255 (one index is transparent), got {colours}")
    fig, draw, count = _animation_frames(result, frames, dpi, view)
    try:
        images = []
        for frame in range(count):
            draw(frame)
            fig.canvas.draw()
            images.append(np.asarray(fig.canvas.buffer_rgba())[..., :3].copy())
    finally:
        plt.close(fig)
    return _gif_bytes(images, fps, colours)


def _gif_palette(colours: int) -> list[int]:
    """The animation's palette, RGB flat: white, black, the colours the frames draw in (and
    their blends with white, which anti-aliased edges and translucent surfaces make), then
    greys for the shaded obstacles, ``colours`` entries in all."""
    from matplotlib.colors import to_rgb

    named = ["w", "k", "C0", _PREDICTION_COLOUR, "C3", _MOVING_COLOUR]  # C2 is not animated
    rgb = [np.array(to_rgb(c)) for c in named]
    rgb += [0.5 * (c + 1.0) for c in rgb[2:]]  # half-way to white
    rgb += [np.full(3, g) for g in (0.66, 0.84, 0.75, 0.3, 0.45)]  # obstacles, dots, lines
    greys = max(colours - len(rgb), 0)
    rgb += [np.full(3, g) for g in np.linspace(0.55, 0.95, greys)]
    return [round(255 * float(v)) for c in rgb[:colours] for v in c]


def _gif_bytes(images: list[np.ndarray], fps: float, colours: int) -> bytes:
    """An animated GIF of RGB frames (H, W, 3): one shared palette of ``colours`` colours plus
    a transparent index, which marks every pixel that did not change since the last frame."""
    import io

    from PIL import Image

    rgb = _gif_palette(colours)
    palette = Image.new("P", (1, 1))
    palette.putpalette(rgb + rgb[:3] * (256 - colours))  # unused entries repeat white
    indices = [np.asarray(Image.fromarray(image).quantize(palette=palette,
                                                          dither=Image.Dither.NONE))
               for image in images]
    clear = colours  # an index no pixel of a frame's own takes
    full = rgb + [255, 0, 255] * (256 - colours)
    frames = []
    for i, index in enumerate(indices):
        shown = index.copy()
        if i:
            shown[index == indices[i - 1]] = clear
        image = Image.fromarray(shown.astype(np.uint8), mode="P")
        image.putpalette(full)
        frames.append(image)
    out = io.BytesIO()
    frames[0].save(out, format="GIF", save_all=True, append_images=frames[1:], loop=0,
                   duration=round(1000 / fps), disposal=1, transparency=clear, optimize=False)
    return out.getvalue()


__all__ += ["GID_FLOWN_SAMPLE", "animation_gif", "plot_receding_horizon"]


# -- moving obstacles ------------------------------------------------------------------------

GID_MOVING = "moving-obstacle"
"""gid of a moving obstacle's footprint or outline at one time."""
GID_MOVING_PREDICTION = "moving-prediction"
"""gid of a moving obstacle's predicted footprint at one node of a plan."""


def _footprint(ax, shape, offset, **style):
    """The obstacle's outline seen from above, moved by ``offset`` (3,) [m]."""
    if hasattr(shape, "r"):
        patch = plt.Circle((shape.cx + offset[0], shape.cy + offset[1]), shape.r, **style)
    else:
        patch = plt.Rectangle((shape.x_min + offset[0], shape.y_min + offset[1]),
                              shape.x_max - shape.x_min, shape.y_max - shape.y_min, **style)
    ax.add_patch(patch)
    return patch


def plot_moving_top(result: SimResult, times=None, plan_at: float | None = None) -> Figure:
    """A flight among moving obstacles from above, with where each obstacle was at a few times.

    Parameters
    ----------
    result : SimResult
        A flight of a scenario with moving obstacles.
    times : (T,) array_like, optional
        When to draw the obstacles and the vehicle [s]; default 6 times over the first 4 s.
    plan_at : float, optional
        Also draw the plan made at the sample nearest this time [s]: its predicted path and
        the obstacles' predicted footprints at its nodes (dashed, gid
        ``GID_MOVING_PREDICTION``).

    Returns
    -------
    Figure
        The static obstacles grey; each moving obstacle's footprint at each time in that time's
        colour (gid ``GID_MOVING``), with the vehicle's position then as a dot of the same
        colour: a dot inside its footprint's colour is a collision.
    """
    if not result.moving:
        raise ValueError("plot_moving_top needs a flight with moving obstacles")
    times = np.linspace(0.0, min(4.0, result.t[-1]), 6) if times is None else np.atleast_1d(
        np.asarray(times, dtype=float))
    fig, ax = plt.subplots(figsize=(10.0, 4.5))
    plot_top_view(result, ax=ax)
    colours = plt.cm.viridis(np.linspace(0.0, 0.9, len(times)))
    for t, colour in zip(times, colours, strict=True):
        k = int(np.argmin(np.abs(result.t - t)))
        for obstacle in result.moving:
            _footprint(ax, obstacle.shape, obstacle.offset(t)[0], facecolor=colour, alpha=0.35,
                       edgecolor=colour, gid=GID_MOVING)
        ax.plot(*result.states[k, X:Y + 1], "o", color=colour, ms=7, mec="k",
                label=f"t = {t:.1f} s")
    if plan_at is not None and result.obstacle_predictions is not None:
        m = int(np.argmin(np.abs(result.solve_t - plan_at)))
        ax.plot(result.predictions[m][:, X], result.predictions[m][:, Y], color=_PREDICTION_COLOUR,
                lw=1.5, label=f"plan made at {result.solve_t[m]:.1f} s")
        for node in range(0, result.obstacle_predictions.shape[1], 4):
            for j, obstacle in enumerate(result.moving):
                _footprint(ax, obstacle.shape, result.obstacle_predictions[m, node, j],
                           fill=False, ls="--", edgecolor=_PREDICTION_COLOUR, lw=0.9,
                           gid=GID_MOVING_PREDICTION)
    ax.autoscale_view()
    ax.legend(fontsize="small", loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.tight_layout()
    return fig


def plot_moving_clearance(results: Mapping[str, SimResult], horizon: float | None = None
                          ) -> Figure:
    """The true clearance to the moving obstacles against time, one line per flight.

    Parameters
    ----------
    results : mapping of label to SimResult
        Flights of the same scenario (with different prediction sources, say).
    horizon : float, optional
        The time axis' end [s]; default the longest flight.

    Returns
    -------
    Figure
        Top: the clearance to the nearest moving obstacle where it truly is [m], the zero line
        (gid ``GID_ZERO``) marking a collision. Bottom: the same to every obstacle, the static
        ones and the floor included.
    """
    if not results:
        raise ValueError("plot_moving_clearance needs at least one SimResult")
    from .moving import min_clearance_moving

    fig, (ax_m, ax_all) = plt.subplots(2, 1, figsize=(7.5, 5.0), sharex=True)
    for i, (label, result) in enumerate(results.items()):
        moving = min_clearance_moving(result.states[:, POS], result.t, result.moving)
        ax_m.plot(result.t, moving, color=f"C{i}", label=f"{label} (min {moving.min():+.2f} m)")
        every = np.minimum(result.clearance(), result.states[:, Z])
        ax_all.plot(result.t, every, color=f"C{i}", label=label)
    for ax in (ax_m, ax_all):
        ax.axhline(0.0, color="k", lw=0.8, gid=GID_ZERO)
        ax.set_ylim(-0.4, 2.5)
        ax.grid(alpha=0.3)
    ax_m.set_ylabel("to the moving\nobstacles [m]")
    ax_all.set_ylabel("to every obstacle\nand the floor [m]")
    ax_all.set_xlabel("t [s]")
    ax_all.set_xlim(0.0, horizon or max(r.t[-1] for r in results.values()))
    ax_m.legend(fontsize="small", loc="upper right")
    ax_m.set_title(next(iter(results.values())).scenario)
    fig.tight_layout()
    return fig


def plot_tracker_error(log, moving, margin=None, ahead: float = 2.0, dt: float = 0.1,
                       settle: float = 1.0) -> Figure:
    """A tracker's error: its position and velocity error in time, and the error of its
    predictions against how far they look ahead, beside a growing margin.

    Parameters
    ----------
    log : list of (t, sighting (n, 3), estimate (n, 6))
        :attr:`quadlab.prediction.Tracker.log` of a flight.
    moving : sequence of Moving
        The obstacles it tracked (their true motion is the reference).
    margin : GrowingMargin, optional
        Drawn over the prediction error.
    ahead, dt : float
        The prediction times shown, ``dt, 2 dt, ..., ahead`` [s].
    settle : float
        The prediction errors are those of the samples after this time [s]: the filter's
        start, at rest with its first sighting, is left out.

    Returns
    -------
    Figure
        Left: the estimate's position and velocity error against time. Right: the median and
        the worst prediction error against the prediction time, and the margin.
    """
    t = np.array([row[0] for row in log])
    est = np.array([row[2] for row in log])  # (T, n, 6)
    taus = np.arange(1, round(ahead / dt) + 1) * dt
    fig, (ax_t, ax_p) = plt.subplots(1, 2, figsize=(10.0, 3.8))
    for j, obstacle in enumerate(moving):
        true_p, true_v = obstacle.offset(t), obstacle.velocity(t)
        ax_t.plot(t, np.linalg.norm(est[:, j, :3] - true_p, axis=1), color=f"C{j}",
                  label=f"{obstacle.name or j}: position [m]")
        ax_t.plot(t, np.linalg.norm(est[:, j, 3:] - true_v, axis=1), color=f"C{j}", ls="--",
                  label=f"{obstacle.name or j}: velocity [m/s]")
        pred = est[:, j, None, :3] + taus[None, :, None] * est[:, j, None, 3:]
        truth = obstacle.offset((t[:, None] + taus[None, :]).ravel()).reshape(pred.shape)
        err = np.linalg.norm(pred - truth, axis=2)[t >= t[0] + settle]
        ax_p.plot(taus, np.median(err, axis=0), color=f"C{j}", label=f"{obstacle.name or j}: "
                  "median")
        ax_p.plot(taus, err.max(axis=0), color=f"C{j}", ls=":", label="worst")
    if margin is not None:
        ax_p.plot(taus, margin(taus), color="k", lw=2.0, label="growing margin")
    ax_t.set_xlabel("t [s]")
    ax_t.set_ylabel("estimate's error")
    ax_p.set_xlabel("prediction time tau [s]")
    ax_p.set_ylabel("prediction error [m]")
    for ax in (ax_t, ax_p):
        ax.grid(alpha=0.3)
        ax.legend(fontsize="x-small")
    fig.tight_layout()
    return fig
