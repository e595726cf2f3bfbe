"""The live tuning panel: sliders for the weights, the horizon and the obstacle smoothing.

A thin view over :mod:`quadlab.tuning`. Every change of a control re-flies the scenario with
:func:`quadlab.tuning.fly_tuned` and redraws the flight, the thrusts and a summary line. Weight
changes retune the cached solver; structural changes (scenario, N, smoothing, buffer) build a new
one, once per structure. The status line says which happened and how long the redraw took.

    from quadlab.widgets import tuning_panel
    tuning_panel("three-pillars")
"""

from __future__ import annotations

import logging
import math
import time

import ipywidgets as w
import matplotlib.pyplot as plt
from IPython.display import display

from .params import MPCConfig, QuadParams
from .plotting import plot_controls, plot_flight_3d
from .scenarios import names
from .simulate import SimResult
from .tuning import (
    BUFFER_MAX,
    N_MAX,
    N_MIN,
    ControllerCache,
    Structure,
    WeightGroups,
    flight_metrics,
    fly_tuned,
)

log = logging.getLogger(__name__)

__all__ = ["TuningPanel", "summary_line", "tuning_panel"]

REBUILDING = "rebuilding the NLP ..."
REUSING = "reusing the built solver ..."

# (field, label, log10 min, log10 max): the log-scale sliders of the weights.
_LOG_SLIDERS = (
    ("q_pos", "Q position", -1.0, 3.0),
    ("q_att", "Q attitude", -2.0, 3.0),
    ("q_vel", "Q velocity", -2.0, 3.0),
    ("q_rate", "Q rate", -2.0, 2.0),
    ("r", "R thrust", -2.0, 2.0),
    ("qf_scale", "Qf scale", -2.0, 2.0),
)
_STEEPNESS_RANGE = (0.5, 3.0)  # log10 of [1/m]
_BUFFER_SLIDER_MAX = min(0.3, BUFFER_MAX)  # m
_FLIGHT_SIZE, _THRUST_SIZE, _DPI = (5.5, 4.5), (7.5, 3.2), 72  # in, in, 1/in
_WEIGHT_FIELDS = {name for name, *_ in _LOG_SLIDERS} | {"control_cost"}
_STRUCTURE_FIELDS = {"scenario", "N", "cyl_steepness", "buffer_xy", "buffer_z"}


def summary_line(result: SimResult) -> str:
    """One line on a flight: reached (and when), minimum clearance, median solve time."""
    s, m = result.summary(), flight_metrics(result)
    when = f" at {m.t_reach:.1f} s" if s.reached and math.isfinite(m.t_reach) else ""
    return (
        f"reached: {'yes' if s.reached else 'no'}{when} | min clearance: {s.min_clearance:.3f} m"
        f" | solves ok: {100 * s.success_rate:.0f} % | solve median: {1e3 * s.solve_median:.1f} ms"
    )


def _clip(value: float, lo: float, hi: float) -> float:
    return min(max(value, lo), hi)


def _controls(weights: WeightGroups, config: MPCConfig, scenario: str) -> dict:
    """The panel's controls by the field they set, at the start values, clipped to their ranges."""
    slider_style = {"description_width": "90px"}
    layout = w.Layout(width="330px")
    controls: dict = {}
    for name, label, lo, hi in _LOG_SLIDERS:
        controls[name] = w.FloatLogSlider(
            value=_clip(getattr(weights, name), 10**lo, 10**hi),
            base=10, min=lo, max=hi, step=0.1, description=label, readout_format=".3g",
            continuous_update=False, style=slider_style, layout=layout,
        )
    controls["control_cost"] = w.ToggleButtons(
        options=[("hover deviation", "hover_deviation"), ("absolute (seed)", "absolute")],
        value=weights.control_cost, description="R weighs", style=slider_style,
    )
    controls["N"] = w.IntSlider(
        value=int(_clip(config.N, N_MIN, N_MAX)), min=N_MIN, max=N_MAX, description="horizon N",
        continuous_update=False, style=slider_style, layout=layout,
    )
    lo, hi = _STEEPNESS_RANGE
    controls["cyl_steepness"] = w.FloatLogSlider(
        value=_clip(config.cyl_steepness, 10**lo, 10**hi), base=10, min=lo, max=hi, step=0.1,
        description="steepness k", readout_format=".3g", continuous_update=False,
        style=slider_style, layout=layout,
    )
    for name, label in (("buffer_xy", "buffer xy [m]"), ("buffer_z", "buffer z [m]")):
        controls[name] = w.FloatSlider(
            value=_clip(getattr(config, name), 0.0, _BUFFER_SLIDER_MAX), min=0.0,
            max=_BUFFER_SLIDER_MAX, step=0.01, description=label, readout_format=".2f",
            continuous_update=False, style=slider_style, layout=layout,
        )
    controls["scenario"] = w.Dropdown(
        options=list(names()), value=scenario, description="scenario", style=slider_style,
        layout=layout,
    )
    return controls


def _arranged(controls: dict, status: w.HTML, output: w.Output) -> w.VBox:
    """The weights beside the structure, then the control-cost toggle, the status, the output."""
    weights_box = w.VBox(
        [w.HTML("<b>Weights</b> (NLP parameters: no rebuild)")]
        + [controls[name] for name, *_ in _LOG_SLIDERS]
    )
    structure_box = w.VBox(
        [w.HTML("<b>Structure</b> (a new NLP, built once)")]
        + [controls[k] for k in ("scenario", "N", "cyl_steepness", "buffer_xy", "buffer_z")]
    )
    return w.VBox(
        [w.HBox([weights_box, structure_box]), controls["control_cost"], status, output]
    )


class TuningPanel:
    """The state and the controls of the tuning panel; :attr:`widget` is what is displayed.

    Parameters
    ----------
    scenario : str
        The scenario flown first.
    config : MPCConfig, optional
        Start values of the controls and every field the panel does not set. Default
        ``MPCConfig()``.
    params : QuadParams, optional
        The vehicle. Default ``QuadParams()``.
    t_end : float, optional
        Flight time of every flight [s]; default each scenario's own.
    fly : bool
        Fly and draw once right away.

    Attributes
    ----------
    widget : ipywidgets.VBox
        The panel.
    controls : dict of str to ipywidgets widget
        The controls by the field they set: ``q_pos``, ``q_att``, ``q_vel``, ``q_rate``, ``r``,
        ``qf_scale``, ``control_cost``, ``N``, ``cyl_steepness``, ``buffer_xy``, ``buffer_z``,
        ``scenario``.
    status : ipywidgets.HTML
        What the panel does or did, how long the last redraw took, or what was wrong.
    output : ipywidgets.Output
        The figures and the summary line.
    cache : ControllerCache
    flights : int
        How many flights the panel has flown.
    last_result : SimResult or None
    summary_text : str
        The summary line of the last flight.
    message : str
        Why the last update did not fly ("" if it did).
    statuses : list of str
        Every status shown, oldest first.
    redraw_times, rebuild_times : list of float
        Wall time from a change to the redrawn figures, and of each solver build [s].
    """

    def __init__(
        self,
        scenario: str = "three-pillars",
        config: MPCConfig | None = None,
        params: QuadParams | None = None,
        t_end: float | None = None,
        fly: bool = True,
    ) -> None:
        config = MPCConfig() if config is None else config
        self.cache = ControllerCache(QuadParams() if params is None else params, config)
        weights = WeightGroups.from_config(config)
        if scenario not in names():
            raise ValueError(f"scenario must be one of {', '.join(names())}; got {scenario!r}")
        self.t_end = t_end
        self.flights = 0
        self.last_result: SimResult | None = None
        self.summary_text = ""
        self.message = ""
        self.statuses: list[str] = []
        self.redraw_times: list[float] = []
        self.rebuild_times: list[float] = []

        self.controls = _controls(weights, config, scenario)
        self.status = w.HTML()
        self.output = w.Output()
        self.widget = _arranged(self.controls, self.status, self.output)
        for control in self.controls.values():
            control.observe(self._on_change, names="value")
        if fly:
            self.update()

    # -- reading the controls -----------------------------------------------------------------
    def values(self) -> dict:
        """The controls' current values by field."""
        return {name: control.value for name, control in self.controls.items()}

    def _settings(self, overrides: dict) -> tuple[WeightGroups, Structure]:
        values = {**self.values(), **overrides}
        weights = WeightGroups(**{k: values[k] for k in _WEIGHT_FIELDS})
        structure = Structure(
            scenario=values["scenario"],
            N=values["N"],
            cyl_steepness=values["cyl_steepness"],
            buffer_xy=values["buffer_xy"],
            buffer_z=values["buffer_z"],
            box_form=self.cache.config.box_form,
        )
        return weights, structure

    # -- acting -------------------------------------------------------------------------------
    def _show(self, text: str, colour: str = "#444") -> None:
        self.statuses.append(text)
        self.status.value = f'<span style="color:{colour}">{text}</span>'

    def _on_change(self, change) -> None:
        self.update()

    def update(self, **overrides) -> bool:
        """Fly with the controls' values, some of them overridden, and redraw.

        Parameters
        ----------
        **overrides
            Field values to use instead of the controls' (for example ``N=30``); the controls
            themselves are left as they are.

        Returns
        -------
        bool
            Whether it flew. A bad value or combination never raises: the status line says what
            is wrong and the last figures stay.

        Raises
        ------
        ValueError
            For an override name that is not a field of the panel (a typing slip).
        """
        unknown = set(overrides) - _WEIGHT_FIELDS - _STRUCTURE_FIELDS
        if unknown:
            raise ValueError(
                f"unknown panel fields {sorted(unknown)}; use "
                f"{sorted(_WEIGHT_FIELDS | _STRUCTURE_FIELDS)}"
            )
        t0 = time.perf_counter()
        try:
            weights, structure = self._settings(overrides)
        except ValueError as exc:
            self.message = str(exc)
            self._show(f"Not flown: {exc}", "#b35900")
            return False
        rebuild = structure not in self.cache
        self._show(REBUILDING if rebuild else REUSING)
        try:
            result = fly_tuned(self.cache, weights, structure, t_end=self.t_end)
            self._draw(result)
        except Exception as exc:  # a view must keep working whatever the model does
            log.exception("tuning panel: flight failed")
            self.message = f"{type(exc).__name__}: {exc}"
            self._show(f"The flight failed: {self.message}", "#b35900")
            return False
        elapsed = time.perf_counter() - t0
        self.flights += 1
        self.last_result = result
        self.message = ""
        self.redraw_times.append(elapsed)
        if rebuild:
            self.rebuild_times.append(self.cache.last_build_time)
            done = f"rebuilt the NLP (build {self.cache.last_build_time:.2f} s)"
        else:
            done = "reused the built solver"
        self._show(f"{done}; change to redrawn figure: {elapsed:.2f} s")
        return True

    def _draw(self, result: SimResult) -> None:
        self.summary_text = summary_line(result)
        flight = plt.figure(figsize=_FLIGHT_SIZE, dpi=_DPI)
        plot_flight_3d(result, every=10, ax=flight.add_subplot(projection="3d"))
        thrusts = plot_controls(result, self.cache.params, config=self.cache.config)
        thrusts.set_size_inches(*_THRUST_SIZE)
        thrusts.set_dpi(_DPI)
        thrusts.tight_layout()
        figures = (flight, thrusts)
        with self.output:
            self.output.clear_output(wait=True)
            for fig in figures:
                display(fig)
            print(self.summary_text)
        for fig in figures:
            # Closed so that the inline backend does not show them a second time below the cell.
            plt.close(fig)


def tuning_panel(
    scenario: str = "three-pillars",
    config: MPCConfig | None = None,
    params: QuadParams | None = None,
    t_end: float | None = None,
) -> w.VBox:
    """The live tuning panel, flown once for a start.

    Parameters
    ----------
    scenario : str
        The scenario flown first (the dropdown switches).
    config : MPCConfig, optional
        Start values of the controls; default ``MPCConfig()``.
    params : QuadParams, optional
    t_end : float, optional
        Flight time [s]; default each scenario's.

    Returns
    -------
    ipywidgets.VBox
        The panel; its ``panel`` attribute is the :class:`TuningPanel` behind it.
    """
    panel = TuningPanel(scenario, config, params, t_end)
    panel.widget.panel = panel
    return panel.widget
