"""Tests of quadlab.latency: the solver's delay in the loop, and its compensation."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from quadlab import presets
from quadlab.dynamics import hover_state, hover_thrust, make_dynamics
from quadlab.estimation import EKF
from quadlab.grid import TimeGrid, with_grid
from quadlab.latency import Latency, predict
from quadlab.params import MPCConfig, QuadParams
from quadlab.scenarios import Scenario
from quadlab.simulate import Plant, closed_loop

PARAMS = QuadParams()
PERIOD = 0.05
CONFIG = with_grid(MPCConfig(), TimeGrid.refined(PERIOD, 2, 0.1, 2.0), control_period=PERIOD)
# A hop sideways and up: every sample's thrusts differ from the last.
HOP = Scenario("hop", (), hover_state(0.0, 0.0, 1.0), hover_state(0.6, -0.3, 1.3), 0.6)


@pytest.fixture(scope="module")
def rti():
    return presets.build("rti", (), config=CONFIG)


def _reference_flight(result, delay):
    """The plant's flight rebuilt by an adaptive integrator: each period holds the previous
    sample's thrusts (hover before the first) for ``delay``, then the new ones."""
    f = make_dynamics(PARAMS, "full", disturbance=True)
    s, held, states = result.states[0], np.full(4, hover_thrust(PARAMS)), []
    for t, plan_u in zip(result.solve_t, result.planned_controls[:, 0], strict=True):
        for t0, t1, a in ((t, t + delay, held), (t + delay, t + PERIOD, plan_u)):
            if t1 > t0:
                u = np.concatenate([a, np.zeros(3)])
                s = solve_ivp(lambda _, x, u=u: np.asarray(f(x, u)).ravel(), (t0, t1), s,
                              method="DOP853", rtol=1e-12, atol=1e-12).y[:, -1]
        states.append(s)
        held = plan_u
    return np.array(states)


def test_a_new_control_takes_effect_exactly_after_its_delay(rti):
    delay = 0.015  # not a whole number of plant steps: the plant step it falls in is split
    result = closed_loop(rti, HOP, Plant(), latency=Latency(delay))
    every = round(PERIOD / 0.01)
    flown = result.states[every::every]
    err = np.max(np.abs(flown - _reference_flight(result, delay)[: len(flown)]))
    assert err < 1e-7
    for wrong in (0.01, 0.02):  # a switch one half plant step early or late
        off = np.max(np.abs(flown - _reference_flight(result, wrong)[: len(flown)]))
        assert off > 100 * err


def test_the_compensation_predicts_the_plant_where_the_control_takes_effect(rti):
    """Noise-free plant of the controller's model, known latency: the state planned from is the
    plant's state at the instant the new control takes effect."""
    delay = 0.03
    latency = Latency(delay, compensate=True)
    result = closed_loop(rti, HOP, Plant(), latency=latency)
    later = np.searchsorted(result.t, result.solve_t + delay - 1e-9)
    np.testing.assert_allclose(result.estimated, result.states[later], rtol=0, atol=1e-10)
    assert latency.delays == [delay] * len(result.solve_t)
    # Without the compensation the plan starts from the measurement, which the delay outdates.
    plain = closed_loop(rti, HOP, Plant(), latency=Latency(delay))
    stale = np.max(np.abs(plain.estimated - plain.states[later]))
    assert stale > 1e-3


def test_the_prediction_over_a_partial_step_matches_an_adaptive_integrator():
    f = make_dynamics(PARAMS, "full", disturbance=True)
    s0 = hover_state(0.1, 0.0, 1.0) + np.r_[np.zeros(6), 0.3, -0.2, 0.1, 0.5, -0.4, 0.2]
    a, d = hover_thrust(PARAMS) + np.array([0.1, -0.05, 0.02, 0.0]), np.array([0.2, -0.1, 0.0])
    u = np.concatenate([a, d])
    ref = solve_ivp(lambda _, x: np.asarray(f(x, u)).ravel(), (0, 0.027), s0, method="DOP853",
                    rtol=1e-12, atol=1e-12).y[:, -1]
    # Two RK4 steps of 10 ms and one of 7 ms: an error of some 1e-9.
    err = np.max(np.abs(predict(s0, a, d, 0.027, PARAMS) - ref))
    assert err < 1e-8
    # RK4 is of order 4: halving the step cuts the error some 16 times.
    assert err / np.max(np.abs(predict(s0, a, d, 0.027, PARAMS, substep=0.005) - ref)) > 8
    np.testing.assert_array_equal(predict(s0, a, d, 0.0, PARAMS), s0)


def test_a_measured_latency_is_each_solves_own_time(rti):
    latency = Latency()
    result = closed_loop(rti, HOP, Plant(), latency=latency)
    np.testing.assert_allclose(latency.delays, np.minimum(result.solve_time, PERIOD))


@pytest.mark.parametrize(("kwargs", "pattern"), [
    ({"delay": -0.01}, r"Latency\.delay must be >= 0, got -0\.01"),
    ({"delay": float("nan")}, r"Latency\.delay.*nan"),
    ({"substep": 0.0}, r"Latency\.substep must be > 0, got 0\.0"),
    ({"compensate": "yes"}, r"Latency\.compensate"),
])
def test_bad_latencies_raise_naming_the_field(kwargs, pattern):
    with pytest.raises(ValueError, match=pattern):
        Latency(**kwargs)


def test_the_estimator_is_told_the_thrusts_that_flew(rti):
    """A windless plant: with a delay of a whole period the thrusts that flew over a period are
    the last sample's, and the disturbance estimate stays near zero (told the new ones instead,
    the EKF would blame their effect on a force of some 0.7 N)."""
    result = closed_loop(rti, HOP, Plant(), EKF(PARAMS, PERIOD), latency=Latency(PERIOD))
    assert np.max(np.abs(result.disturbance)) < 0.05
