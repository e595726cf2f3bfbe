"""Tests of quadlab.fastloop and quadlab.loopstudy: the fast loop's recipes and measurements."""

from __future__ import annotations

import numpy as np
import pytest

from quadlab import loopstudy, presets
from quadlab.dynamics import hover_state
from quadlab.estimation import EKF, EstimatorTuning
from quadlab.fastloop import fast_config, fast_stack
from quadlab.grid import TimeGrid, control_period, time_grid
from quadlab.params import MPCConfig
from quadlab.rti import RTIController
from quadlab.safety import Outage, Supervisor
from quadlab.scenarios import Scenario
from quadlab.simulate import closed_loop

HOP = Scenario("hop", (), hover_state(0.0, 0.0, 1.0), hover_state(0.5, 0.3, 1.2), 1.0)


@pytest.mark.parametrize(("kind", "grid"), [
    ("refined", TimeGrid.refined(0.02, 5, 0.1, 2.0)), ("fine", TimeGrid.uniform(0.02, 100)),
    ("course", TimeGrid.uniform(0.1, 20)),
])
def test_the_loops_keep_the_course_horizon(kind, grid):
    config = fast_config(kind)
    assert time_grid(config) == grid
    assert time_grid(config).horizon == pytest.approx(MPCConfig().N * MPCConfig().dt)
    assert control_period(config) == (0.1 if kind == "course" else 0.02)


@pytest.mark.parametrize("period", [0.03, 0.3, -0.02])
def test_a_period_that_does_not_divide_the_course_step_is_refused(period):
    with pytest.raises(ValueError, match=rf"period.*{period}"):
        fast_config("refined", period)


def test_the_estimator_keeps_its_random_walk_per_second():
    """Five 20 ms steps of the retuned random walk add up to one 0.1 s step of the course's."""
    base = EstimatorTuning()
    fast = base.per_period(0.02)
    np.testing.assert_allclose(5 * fast.process_covariance(), base.process_covariance())
    np.testing.assert_array_equal(fast.measurement_covariance(), base.measurement_covariance())
    assert base.per_period(0.1) is base


def test_the_full_stack_is_one_config_away_from_the_fast_loop():
    stack = presets.full_stack(HOP, config=fast_config(), preset="rti")
    assert isinstance(stack.controller.controller, RTIController)
    assert isinstance(stack.estimator, EKF) and stack.estimator.dt == 0.02
    result = closed_loop(stack.controller, HOP, None, stack.estimator, stack.reference)
    np.testing.assert_allclose(np.diff(result.solve_t), 0.02)
    assert result.predictions.shape[1:] == (25, 12)
    # The 10 Hz stack is the one it always was.
    assert presets.full_stack(HOP).estimator.dt == 0.1


def test_the_fast_stack_flies_a_gusty_plant_to_its_target():
    label, plant = loopstudy.gusty_plants(1)[0]
    stack = fast_stack(HOP)
    result = closed_loop(stack.controller, HOP, plant, stack.estimator, stack.reference,
                         t_end=4.0)
    assert np.linalg.norm(result.states[-1, :3] - HOP.target[:3]) < 0.05
    assert "wind 0.3 N" in label


def test_the_study_tables_name_every_loop():
    plants = loopstudy.gusty_plants(1)
    rows = [loopstudy.LoopRow("10 Hz, course grid", "none", False, "s", "p", 0.02, 0.01, 0.3,
                              (1e-3, 2e-3), False),
            loopstudy.LoopRow("fast, refined grid", "none", False, "s", "p", 0.01, 0.01, 0.3,
                              (1e-3, 1e-3), False)]
    table = loopstudy.format_loops(rows)
    assert "10 Hz, course grid" in table and "0.50" in table  # the ratio of the tail errors
    assert len(plants) == 1


def test_the_fast_full_stack_flies_its_fallback_through_an_outage():
    """The short NMPC of the fallback keeps the first steps of the fast grid, and the flight
    goes on through samples whose solves all fail."""
    stack = presets.full_stack(HOP, config=fast_config(), preset="rti")
    safe = stack.controller
    forced = Supervisor(safe.controller, Outage(safe.retries, start=10, duration=5),
                        safe.fallback)
    result = closed_loop(forced, HOP, None, stack.estimator, stack.reference, t_end=1.5)
    assert list(result.law[10:15]) == ["short-nmpc"] * 5
    assert not result.summary().lost
    short = safe.fallback.solver(safe.controller)
    assert short.grid.steps == fast_config().grid.steps[:short.N]
