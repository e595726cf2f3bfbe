"""Tests of quadlab.widgets: the panel builds, each change flies once, bad values never raise."""

from __future__ import annotations

import ipywidgets as w
import matplotlib
import matplotlib.pyplot as plt
import numpy as np
import pytest

from quadlab import widgets
from quadlab.nmpc import build_count
from quadlab.params import MPCConfig
from quadlab.scenarios import names
from quadlab.tuning import N_MAX, N_MIN, WeightGroups
from quadlab.widgets import REBUILDING, REUSING, TuningPanel, summary_line, tuning_panel

matplotlib.use("Agg")

T_SHORT = 1.0  # s


@pytest.fixture(scope="module")
def box():
    return tuning_panel(t_end=T_SHORT)


@pytest.fixture
def panel(box):
    return box.panel


def test_the_panel_is_a_widget_container_with_every_control(box, panel):
    assert isinstance(box, w.Box) and box is panel.widget
    c = panel.controls
    for name in ("q_pos", "q_att", "q_vel", "q_rate", "r", "qf_scale", "cyl_steepness"):
        assert isinstance(c[name], w.FloatLogSlider), name
    assert isinstance(c["N"], w.IntSlider) and (c["N"].min, c["N"].max) == (N_MIN, N_MAX)
    assert isinstance(c["buffer_xy"], w.FloatSlider) and isinstance(c["buffer_z"], w.FloatSlider)
    assert isinstance(c["control_cost"], w.ToggleButtons)
    assert isinstance(c["scenario"], w.Dropdown) and tuple(c["scenario"].options) == names()
    for control in c.values():
        if isinstance(control, (w.FloatLogSlider, w.IntSlider, w.FloatSlider)):
            assert control.continuous_update is False
    assert isinstance(panel.output, w.Output) and isinstance(panel.status, w.HTML)


def test_the_controls_start_at_the_config(panel):
    fields = WeightGroups.__dataclass_fields__
    assert WeightGroups(**{k: panel.values()[k] for k in fields}) == WeightGroups()
    config = MPCConfig()
    values = panel.values()
    assert (values["N"], values["cyl_steepness"]) == (config.N, config.cyl_steepness)
    assert (values["buffer_xy"], values["buffer_z"]) == (config.buffer_xy, config.buffer_z)


def test_the_panel_flies_once_when_built(panel):
    assert panel.flights >= 1 and panel.last_result is not None
    assert panel.statuses[0] == REBUILDING and panel.statuses[1].startswith("rebuilt the NLP")
    assert panel.last_result.t[-1] == pytest.approx(T_SHORT)
    assert panel.summary_text.startswith("reached:")
    assert plt.get_fignums() == []  # the panel's figures are closed once shown


def test_a_weight_slider_flies_exactly_once_without_a_build(panel):
    flights, builds, global_builds = panel.flights, panel.cache.builds, build_count()
    before = panel.last_result
    panel.controls["r"].value = 20.0
    assert panel.flights == flights + 1
    assert panel.cache.builds == builds and build_count() == global_builds
    assert panel.statuses[-2] == REUSING and panel.statuses[-1].startswith("reused the built")
    assert "redrawn" in panel.status.value
    assert panel.last_result is not before
    assert not np.allclose(panel.last_result.controls, before.controls)
    assert panel.redraw_times[-1] > 0


def test_the_control_cost_toggle_retunes(panel):
    flights, builds = panel.flights, panel.cache.builds
    panel.controls["control_cost"].value = "absolute"
    panel.controls["control_cost"].value = "hover_deviation"
    assert panel.flights == flights + 2 and panel.cache.builds == builds


def test_a_new_horizon_rebuilds_once_and_comes_back_free(panel):
    flights, builds, global_builds = panel.flights, panel.cache.builds, build_count()
    old = panel.controls["N"].value
    panel.controls["N"].value = 12
    assert panel.flights == flights + 1 and panel.cache.builds == builds + 1
    # One controller and its soft twins (one per softer form it may retry with).
    twins = len(panel.cache.controller(*reversed(panel._settings({}))).retries.twins)
    assert build_count() == global_builds + 1 + twins
    assert REBUILDING in panel.statuses[-2:] and "rebuilt the NLP" in panel.status.value
    assert panel.last_result.predictions.shape[1] == 13
    assert len(panel.rebuild_times) >= 2
    panel.controls["N"].value = old
    panel.controls["N"].value = 12
    assert panel.flights == flights + 3 and panel.cache.builds == builds + 1


def test_same_value_does_not_fly(panel):
    flights = panel.flights
    panel.controls["q_pos"].value = panel.controls["q_pos"].value
    assert panel.flights == flights


@pytest.mark.parametrize(
    ("override", "field"),
    [({"N": N_MAX + 60}, "Structure.N"), ({"r": 0.0}, "WeightGroups.r"),
     ({"q_vel": -1.0}, "WeightGroups.q_vel"), ({"scenario": "moon-base"}, "Structure.scenario"),
     ({"buffer_xy": 3.0}, "Structure.buffer_xy"), ({"buffer_z": -0.1}, "Structure.buffer_z")],
)
def test_bad_values_show_a_message_and_do_not_fly(panel, override, field):
    flights, last, summary = panel.flights, panel.last_result, panel.summary_text
    assert panel.update(**override) is False
    assert field in panel.message and field in panel.status.value
    assert panel.flights == flights and panel.last_result is last
    assert panel.summary_text == summary


def test_the_next_good_value_clears_the_message(panel):
    panel.update(r=0.0)
    assert panel.message
    assert panel.update() is True and panel.message == ""


def test_a_slider_cannot_reach_zero_r(panel):
    r = panel.controls["r"]
    r.value = 0.0  # the slider clamps to its lower end, which is > 0
    assert r.value > 0 and panel.message == ""


def test_an_unknown_field_is_a_typing_slip(panel):
    with pytest.raises(ValueError, match="unknown panel fields"):
        panel.update(gravity=1.0)


def test_a_failing_flight_shows_a_message_and_keeps_the_panel(panel, monkeypatch):
    def broken(*args, **kwargs):
        raise RuntimeError("solver crashed")

    monkeypatch.setattr(widgets, "fly_tuned", broken)
    flights = panel.flights
    assert panel.update() is False
    assert "solver crashed" in panel.message and panel.flights == flights


def test_the_scenario_dropdown_rebuilds_for_its_obstacles():
    panel = TuningPanel(fly=False, t_end=0.5)
    assert panel.flights == 0 and panel.last_result is None
    panel.controls["scenario"].value = "forest"
    assert panel.flights == 1 and panel.cache.builds == 1
    assert panel.last_result.scenario == "forest"
    assert len(panel.last_result.cylinders) == 5


def test_bad_start_scenario_raises():
    with pytest.raises(ValueError, match="scenario"):
        TuningPanel("moon-base", fly=False)


def test_summary_line_names_the_headline_numbers(panel):
    line = summary_line(panel.last_result)
    assert "reached: no" in line and "min clearance" in line and "solve median" in line
