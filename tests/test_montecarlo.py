"""Tests of quadlab.montecarlo: the draws are a pure function of (seed, index) and follow their
documented distributions, each draw's plant is the vehicle it describes, the pass rate's
interval is Wilson's (checked against its formula written out here), and a run's rows are the
same in this process and in worker processes.
"""

from __future__ import annotations

import json
import math
import random
from dataclasses import asdict, replace

import numpy as np
import pytest
from scipy.stats import norm

from quadlab import montecarlo, robustness, scenarios
from quadlab.params import QuadParams

MANY = 2000


@pytest.fixture(scope="module")
def many():
    return montecarlo.draws(MANY, 11)


# ---------------------------------------------------------------------------------------------
# The draws
# ---------------------------------------------------------------------------------------------


def test_a_draw_depends_on_its_seed_and_index_only(many):
    # Any subset, in any order, gives the same plants as the whole set.
    order = list(range(0, MANY, 37))
    random.Random(5).shuffle(order)
    assert [montecarlo.draw(11, i) for i in order] == [many[i] for i in order]
    assert montecarlo.draws(10, 11) == many[:10]
    assert all(d.seed == 11 and d.index == i for i, d in enumerate(many))
    # Other seeds, other plants; other indices, other plants.
    assert montecarlo.draw(12, 0) != replace(many[0], seed=12)
    assert len({(d.wind_force, d.mass) for d in many}) == MANY


def test_the_draws_follow_their_distributions(many):
    table = {f: np.array([getattr(d, f) for d in many]) for f in asdict(many[0])
             if f not in ("scenario",)}
    assert set(d.scenario for d in many) == set(scenarios.names())
    for field, (low, high) in {
        "wind_direction": (0.0, 360.0), "wind_force": (0.0, montecarlo.WIND_MAX),
        "gust_std": (0.0, montecarlo.GUST_MAX), "noise_scale": (0.0, 1.0),
    }.items():
        values = table[field]
        assert np.all((low <= values) & (values <= high)), field
        # Uniform: the mean and the quartiles of the interval, within sampling error.
        assert np.mean(values) == pytest.approx((low + high) / 2, abs=0.03 * (high - low)), field
        assert np.quantile(values, 0.25) == pytest.approx(low + (high - low) / 4,
                                                          abs=0.03 * (high - low)), field
    for field, (low, high) in {"mass": montecarlo.MASS_RANGE,
                               "inertia": montecarlo.INERTIA_RANGE}.items():
        logs = np.log(table[field])
        assert np.all((math.log(low) <= logs) & (logs <= math.log(high))), field
        # Log-uniform: the median is the geometric mean of the ends.
        assert np.median(table[field]) == pytest.approx(math.sqrt(low * high), rel=0.03), field
    assert len(set(table["gust_seed"])) == MANY and len(set(table["noise_seed"])) == MANY


def test_a_draw_picks_only_from_the_scenarios_it_is_given():
    chosen = ("cup", "forest")
    assert {montecarlo.draw(3, i, chosen).scenario for i in range(50)} == set(chosen)


def test_a_draws_plant_is_the_vehicle_it_describes(many):
    for d in many[:20]:
        plant = d.plant()
        wind = np.array(plant.wind.mean)
        assert np.linalg.norm(wind) == pytest.approx(d.wind_force, abs=1e-12)
        assert wind[2] == 0.0
        if d.wind_force > 1e-6:
            angle = math.degrees(math.atan2(wind[1], wind[0])) % 360
            assert angle == pytest.approx(d.wind_direction, abs=1e-6)
        assert plant.wind.gust_std == d.gust_std and plant.wind.seed == d.gust_seed
        nominal = QuadParams()
        assert plant.params.m == pytest.approx(nominal.m * d.mass)
        assert (plant.params.Ix, plant.params.Iy, plant.params.Iz) == pytest.approx(
            (nominal.Ix * d.inertia, nominal.Iy * d.inertia, nominal.Iz * d.inertia))
        assert plant.noise_std == pytest.approx(d.noise_scale * np.array(robustness.NOISE_STD))
        assert plant.noise_seed == d.noise_seed
        assert plant == d.plant()
        dist = d.disturbance()
        assert not dist.steady and dist.plant() == plant and str(d.index) in dist.label


@pytest.mark.parametrize(("call", "match"), [
    (lambda: montecarlo.draws(-1, 0), r"n must be >= 1, got -1"),
    (lambda: montecarlo.draws(0, 0), r"n must be >= 1, got 0"),
    (lambda: montecarlo.draws(2.0, 0), r"n must be an integer, got 2.0"),
    (lambda: montecarlo.draw(-3, 0), r"seed must be an integer >= 0, got -3"),
    (lambda: montecarlo.draw(0, -1), r"index must be an integer >= 0, got -1"),
    (lambda: montecarlo.draw(0, 0, ["nowhere"]), "nowhere"),
    (lambda: montecarlo.draw(0, 0, []), "scenario_names"),
    (lambda: montecarlo.run_monte_carlo(-1, 0), r"n must be >= 1, got -1"),
    (lambda: montecarlo.run_monte_carlo(2, 0, confidence=1.5), r"confidence must be < 1"),
    (lambda: montecarlo.run_monte_carlo(2, 0, jobs=0), r"jobs must be >= 1, got 0"),
    (lambda: montecarlo.run_monte_carlo(2, 0, scheduler="x"), r"scheduler .*got 'x'"),
])
def test_bad_input_is_refused_by_name_and_value(call, match):
    with pytest.raises(ValueError, match=match):
        call()


# ---------------------------------------------------------------------------------------------
# The interval
# ---------------------------------------------------------------------------------------------


def wilson(k: int, n: int, confidence: float) -> tuple[float, float]:
    """Wilson's score interval, written out: (p + z^2/2n -+ z sqrt(p(1-p)/n + z^2/4n^2)) /
    (1 + z^2/n)."""
    z = norm.ppf(1 - (1 - confidence) / 2)
    p = k / n
    centre = (p + z**2 / (2 * n)) / (1 + z**2 / n)
    half = z * math.sqrt(p * (1 - p) / n + z**2 / (4 * n**2)) / (1 + z**2 / n)
    return centre - half, centre + half


@pytest.mark.parametrize(("k", "n"), [(0, 5), (3, 5), (5, 5), (37, 40), (40, 40), (1, 1)])
@pytest.mark.parametrize("confidence", [0.9, 0.95])
def test_the_interval_is_wilsons(k, n, confidence):
    low, high = montecarlo.pass_rate_interval(k, n, confidence)
    assert (low, high) == pytest.approx(wilson(k, n, confidence), abs=1e-12)
    assert 0 <= low <= k / n <= high <= 1
    if 0 < k < n:
        assert low < k / n < high


def test_the_interval_narrows_with_more_flights_and_widens_with_more_confidence():
    widths = [np.subtract(*montecarlo.pass_rate_interval(9 * m, 10 * m)[::-1])
              for m in (1, 4, 16)]
    assert widths[0] > widths[1] > widths[2] > 0
    narrow, wide = (montecarlo.pass_rate_interval(9, 10, c) for c in (0.8, 0.99))
    assert wide[0] < narrow[0] and narrow[1] < wide[1]


@pytest.mark.parametrize(("args", "match"), [
    ((6, 5), "passed must be <= n"), ((-1, 5), "passed must be >= 0"), ((0, 0), "n must be"),
    ((1, 2, 0.0), "confidence must be > 0"),
])
def test_an_impossible_count_is_refused(args, match):
    with pytest.raises(ValueError, match=match):
        montecarlo.pass_rate_interval(*args)


# ---------------------------------------------------------------------------------------------
# A run
# ---------------------------------------------------------------------------------------------


def fake_row(name: str, dist, passed: bool) -> robustness.SweepRow:
    return robustness.SweepRow(name, dist.label, dist.steady, passed, 0.01, 0.01, 0.5, False,
                               False, 0.0, "nmpc 10", passed, "0" * 64)


def test_a_run_flies_each_draw_on_its_scenario_and_reports_the_interval(monkeypatch, tmp_path):
    flown = []

    def fly_cases(cases, jobs, scheduler, progress, estimator, config, t_end, desc):
        flown.append((cases, jobs, scheduler, estimator, config, t_end))
        # Every third plant fails.
        return [fake_row(name, dist, i % 3 != 0) for i, (name, dist) in enumerate(cases)]

    monkeypatch.setattr(robustness, "fly_cases", fly_cases)
    result = montecarlo.run_monte_carlo(9, 4, ["cup", "forest"], jobs=2, progress=False,
                                        estimator="mhe", config="rti", t_end=3.0)
    (cases, jobs, scheduler, estimator, config, t_end), = flown
    assert (jobs, scheduler, estimator, config, t_end) == (2, None, "mhe", "rti", 3.0)
    assert result.draws == montecarlo.draws(9, 4, ["cup", "forest"])
    assert [(name, dist.plant()) for name, dist in cases] == [
        (d.scenario, d.plant()) for d in result.draws]
    assert (result.n, result.passed) == (9, 6) and result.pass_rate == pytest.approx(6 / 9)
    assert result.interval == pytest.approx(wilson(6, 9, 0.95), abs=1e-12)
    text = montecarlo.format_monte_carlo(result)
    assert len(text.splitlines()) == 2 + 9 + 1
    assert "6 of 9" in text.splitlines()[-1] and "Wilson" in text.splitlines()[-1]
    data = json.loads(montecarlo.write_json(result, tmp_path / "mc.json").read_text())
    assert (data["n"], data["passed"], data["seed"]) == (9, 6, 4)
    assert data["interval"] == pytest.approx(list(result.interval))
    assert [f["index"] for f in data["flights"]] == list(range(9))
    assert data["flights"][0] == {**asdict(result.draws[0]), **asdict(result.rows[0])}


def test_a_run_in_worker_processes_flies_the_serial_rows(monkeypatch):
    monkeypatch.setattr(robustness, "FLIGHTS_PER_TASK", 1)
    kwargs = {"scenario_names": ["two-pillars"], "progress": False, "t_end": 1.0}
    serial = montecarlo.run_monte_carlo(3, 9, jobs=1, **kwargs)
    workers = montecarlo.run_monte_carlo(3, 9, jobs=2, **kwargs)
    assert workers == serial
    assert len({r.states_sha256 for r in serial.rows}) == 3
