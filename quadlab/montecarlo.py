"""Monte Carlo robustness: random plants, the full stack, and the pass rate with its interval.

``python -m quadlab robustness --monte-carlo N --seed S`` draws N plants and flies each with the
full stack (:func:`quadlab.presets.full_stack`), like the sweep (:mod:`quadlab.robustness`), in
worker processes or on a Dask cluster (:mod:`quadlab.parallel`). Draw ``i`` of seed ``S`` is a
pure function of ``(S, i)``: numpy's generator seeded with the entropy ``[S, i]`` (a
``SeedSequence``). Any subset of the draws, in any order, on any worker, gives the same plants.

Each draw, independently:

=================  =============================================================================
scenario           uniform over the chosen scenarios (default: all)
wind direction     uniform on [0, 360) deg, horizontal (where it blows to, from +x)
wind force         uniform on [0, 1] N (the sweep's 1 N is 0.2 g on the 0.5 kg vehicle)
gusts              standard deviation uniform on [0, 0.3] N per component, each held 0.5 s
mass factor        log-uniform on [0.7, 1.4] (the sweep's extremes)
inertia factor     log-uniform on [0.7, 1.5], the same factor on Ix, Iy and Iz
noise              notebook 08's standard deviations (:data:`quadlab.robustness.NOISE_STD`)
                   times a factor uniform on [0, 1]
=================  =============================================================================

The gusts and the noise get seeds of their own from the draw. A flight passes by the sweep's
criteria for gusty and noisy plants (:func:`quadlab.robustness.evaluate`): not lost, no contact,
within 5 cm of the target at the end, a mean error over the last 2 s under 2 cm, and the
fallback on no more than 1 % of the samples. The pass rate's confidence interval is Wilson's
score interval (``scipy.stats.binomtest(k, n).proportion_ci(method="wilson")``), which keeps
its coverage near the nominal one for small N and for rates near 0 or 1, where the normal
approximation fails and Clopper-Pearson's exact interval is wider than it needs to be.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from scipy.stats import binomtest

from . import _validate, robustness, scenarios
from .params import QuadParams
from .simulate import Plant, Wind

__all__ = [
    "CI_METHOD",
    "GUST_MAX",
    "INERTIA_RANGE",
    "MASS_RANGE",
    "WIND_MAX",
    "Draw",
    "MonteCarloResult",
    "draw",
    "draws",
    "format_monte_carlo",
    "pass_rate_interval",
    "run_monte_carlo",
    "write_json",
]

WIND_MAX = robustness.WIND
"""The largest steady wind force [N]."""
GUST_MAX = robustness.GUST
"""The largest gust standard deviation [N]."""
MASS_RANGE = (0.7, 1.4)
"""The mass factor's range (log-uniform)."""
INERTIA_RANGE = (0.7, 1.5)
"""The inertia factor's range (log-uniform)."""
CI_METHOD = "wilson"
"""The interval's method, as ``proportion_ci`` of :func:`scipy.stats.binomtest` names it."""


@dataclass(frozen=True)
class Draw:
    """One random plant of the Monte Carlo set, and the scenario it flies.

    Attributes
    ----------
    seed, index : int
        The set's seed and the draw's place in it: together they fix every other field.
    scenario : str
    wind_direction : float
        Where the steady wind blows to [deg from +x], in [0, 360).
    wind_force : float
        The steady wind [N], >= 0.
    gust_std : float
        The gusts' standard deviation per component [N], >= 0.
    mass, inertia : float
        Factors on the nominal mass and on every inertia (> 0).
    noise_scale : float
        The factor on :data:`quadlab.robustness.NOISE_STD`, in [0, 1].
    gust_seed, noise_seed : int
        Seeds of the gust sequence and of the measurement noise.
    """

    seed: int
    index: int
    scenario: str
    wind_direction: float
    wind_force: float
    gust_std: float
    mass: float
    inertia: float
    noise_scale: float
    gust_seed: int
    noise_seed: int

    def plant(self) -> Plant:
        """The simulated vehicle of this draw."""
        wind = Wind.blowing(self.wind_force, self.wind_direction, gust_std=self.gust_std,
                            seed=self.gust_seed)
        return Plant(params=QuadParams().scaled(mass=self.mass, inertia=self.inertia), wind=wind,
                     noise_std=tuple(self.noise_scale * np.asarray(robustness.NOISE_STD)),
                     noise_seed=self.noise_seed)

    def label(self) -> str:
        """A one-line description of the draw."""
        return (f"#{self.index} wind {self.wind_force:.2f} N @ {self.wind_direction:3.0f} deg, "
                f"gusts {self.gust_std:.2f} N, mass x{self.mass:.2f}, inertia "
                f"x{self.inertia:.2f}, noise x{self.noise_scale:.2f}")

    def disturbance(self) -> robustness.Disturbance:
        """The draw as a disturbance of the sweep, held to the gusty set's tolerances."""
        return robustness.Disturbance(self.label(), False, self.plant)


def _log_uniform(rng: np.random.Generator, bounds: tuple[float, float]) -> float:
    return float(np.exp(rng.uniform(np.log(bounds[0]), np.log(bounds[1]))))


def draw(seed: int, index: int, scenario_names: Sequence[str] | None = None) -> Draw:
    """Draw ``index`` of the set of ``seed``, a pure function of its arguments.

    Parameters
    ----------
    seed, index : int
        Both >= 0.
    scenario_names : sequence of str, optional
        The scenarios to pick from (default: every scenario).
    """
    seed = _validate.seed("seed", seed)
    index = _validate.seed("index", index)
    names = _scenario_names(scenario_names)
    rng = np.random.default_rng([seed, index])
    # Every draw consumes the generator in this fixed order, so fields never shift.
    return Draw(
        seed=seed,
        index=index,
        scenario=names[int(rng.integers(len(names)))],
        wind_direction=float(rng.uniform(0.0, 360.0)),
        wind_force=float(rng.uniform(0.0, WIND_MAX)),
        gust_std=float(rng.uniform(0.0, GUST_MAX)),
        mass=_log_uniform(rng, MASS_RANGE),
        inertia=_log_uniform(rng, INERTIA_RANGE),
        noise_scale=float(rng.uniform(0.0, 1.0)),
        gust_seed=int(rng.integers(2**32)),
        noise_seed=int(rng.integers(2**32)),
    )


def _scenario_names(scenario_names: Sequence[str] | None) -> tuple[str, ...]:
    names = scenarios.names() if scenario_names is None else tuple(scenario_names)
    if not names:
        raise ValueError("scenario_names must name at least one scenario, got none")
    for name in names:
        scenarios.get(name)
    return names


def draws(n: int, seed: int, scenario_names: Sequence[str] | None = None) -> tuple[Draw, ...]:
    """Draws 0 to n - 1 of the set of ``seed`` (n >= 1)."""
    n = _validate.integer("n", n, minimum=1)
    names = _scenario_names(scenario_names)
    return tuple(draw(seed, i, names) for i in range(n))


def pass_rate_interval(passed: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson's score interval of a pass rate: ``passed`` of ``n`` flights (n >= 1)."""
    n = _validate.integer("n", n, minimum=1)
    passed = _validate.integer("passed", passed, minimum=0)
    if passed > n:
        raise ValueError(f"passed must be <= n = {n}, got {passed!r}")
    confidence = _validate.positive("confidence", confidence)
    if not confidence < 1:
        raise ValueError(f"confidence must be < 1, got {confidence!r}")
    ci = binomtest(passed, n).proportion_ci(confidence_level=confidence, method=CI_METHOD)
    return float(ci.low), float(ci.high)


@dataclass(frozen=True)
class MonteCarloResult:
    """A Monte Carlo run: its draws, their rows, and the pass rate with its interval.

    Attributes
    ----------
    seed : int
    draws : tuple of Draw
    rows : tuple of SweepRow
        One per draw, in the same order.
    confidence : float
        Of the interval, e.g. 0.95.
    interval : (float, float)
        Wilson's score interval of the pass rate (:data:`CI_METHOD`).
    """

    seed: int
    draws: tuple
    rows: tuple
    confidence: float
    interval: tuple

    @property
    def n(self) -> int:
        """The number of flights."""
        return len(self.rows)

    @property
    def passed(self) -> int:
        """The number of flights that met every target."""
        return sum(r.passed for r in self.rows)

    @property
    def pass_rate(self) -> float:
        """passed / n."""
        return self.passed / self.n


def run_monte_carlo(
    n: int,
    seed: int = 0,
    scenario_names: Sequence[str] | None = None,
    jobs: int | None = None,
    scheduler: str | None = None,
    progress: bool = True,
    estimator: str | None = "ekf",
    config: str = "default",
    t_end: float | None = None,
    confidence: float = 0.95,
) -> MonteCarloResult:
    """Draw ``n`` plants from ``seed`` (:func:`draws`), fly them and score them.

    ``jobs``, ``scheduler``, ``progress``, ``estimator``, ``config`` and ``t_end`` are those
    of :func:`quadlab.robustness.run_sweep`; the rows are the same whatever the backend.
    """
    chosen = draws(n, seed, scenario_names)
    pass_rate_interval(0, 1, confidence)  # refuse a bad confidence before any flight
    cases = [(d.scenario, d.disturbance()) for d in chosen]
    rows = robustness.fly_cases(cases, jobs, scheduler, progress, estimator, config, t_end,
                                desc="monte carlo")
    passed = sum(r.passed for r in rows)
    return MonteCarloResult(_validate.seed("seed", seed), chosen, tuple(rows), confidence,
                            pass_rate_interval(passed, len(rows), confidence))


def format_monte_carlo(result: MonteCarloResult) -> str:
    """The flights as a table, one line per draw, then the pass rate with its interval."""
    head = (f"{'#':>4} {'scenario':18} {'wind N':>6} {'deg':>3} {'gust N':>6} {'mass':>4} "
            f"{'inert':>5} {'noise':>5} {'pass':4} {'final cm':>8} {'mean cm':>7} "
            f"{'clear m':>7} {'fb %':>5}")
    lines = [head, "-" * len(head)]
    for d, r in zip(result.draws, result.rows, strict=True):
        lines.append(
            f"{d.index:4d} {d.scenario:18} {d.wind_force:6.2f} {d.wind_direction:3.0f} "
            f"{d.gust_std:6.2f} {d.mass:4.2f} {d.inertia:5.2f} {d.noise_scale:5.2f} "
            f"{'yes' if r.passed else 'NO':4} {100 * r.final_error:8.2f} "
            f"{100 * r.mean_error:7.2f} {r.min_clearance:7.3f} {100 * r.fallback_fraction:5.1f}"
            + ("  LOST" if r.lost else "")
        )
    low, high = result.interval
    lines.append(
        f"{result.passed} of {result.n} random plants (seed {result.seed}) meet every target: "
        f"pass rate {100 * result.pass_rate:.1f} %, {100 * result.confidence:g} % confidence "
        f"interval {100 * low:.1f} to {100 * high:.1f} % (Wilson score)"
    )
    return "\n".join(lines)


def write_json(result: MonteCarloResult, path) -> Path:
    """Write the run to a JSON file: the summary, then one record per flight (its draw's
    fields and its row's)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    data = {
        "seed": result.seed, "n": result.n, "passed": result.passed,
        "pass_rate": result.pass_rate, "confidence": result.confidence,
        "interval": list(result.interval), "interval_method": CI_METHOD,
        "flights": [{**asdict(d), **asdict(r)}
                    for d, r in zip(result.draws, result.rows, strict=True)],
    }
    path.write_text(json.dumps(data, indent=1))
    return path
