"""Robustness: infeasibility, soft constraints, and property tests of the closed loop.

- A bound on the measured s_0 (the seed's formulation) makes the NLP infeasible as soon as the
  plant crosses that bound; leaving s_0 free keeps it feasible.
- From inside an obstacle's buffer the hard NLP is infeasible; the soft one (slacks with an L1
  penalty) is feasible, and its slacks return to zero once the vehicle is out. A controller
  retries a failed hard solve with the soft form on the same sample (law "nmpc-soft"). When
  nothing has to be violated, the L1 penalty is exact: the soft plan equals the hard one as
  soon as the penalty exceeds the largest multiplier of the constraints it softens (obstacles,
  state bounds), and not below it.
- Random layouts of cylinders and boxes: the closed loop never raises, logs no NaN, flies the
  previous plan's next thrust on a failed solve for at most three samples (the LQR at hover
  after them, or before any plan), and its clearance is the true distance (recomputed here by
  projection onto each solid).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, example, given, settings
from hypothesis import strategies as st

from quadlab.dynamics import PHI, POS, THETA, VX, VZ, Z, hover_state, hover_thrust
from quadlab.nmpc import NMPC
from quadlab.obstacles import Box, Cylinder, clearance, min_clearance
from quadlab.params import MPCConfig, QuadParams
from quadlab.scenarios import Scenario
from quadlab.simulate import Plant, Push, Wind, closed_loop

PILLAR = Cylinder(3.0, 3.0, 0.3, 0.0, 2.0)
BUFFER = MPCConfig().buffer_xy
# 0.04 m from the pillar's surface: outside the pillar, inside its 0.08 m buffer, at rest.
IN_BUFFER = hover_state(3.0 - 0.34, 3.0, 1.0)
BEYOND = hover_state(6.0, 3.5, 1.0)
INSIDE_THE_PILLAR = hover_state(2.95, 3.0, 1.0)
"""0.25 m inside the pillar's wall: no plan leaves its buffer within one interval."""
# A penalty above the obstacle multipliers of these flights (see the exact-penalty test).
STIFF = 1e4
SLACK_ZERO = 1e-6  # IPOPT leaves inactive slacks a hair below zero, within its tolerances
A_HOVER = hover_thrust(QuadParams())


@pytest.fixture(scope="module")
def hard():
    """Soft state bounds, hard obstacles and no soft retry: a failed solve stays failed."""
    return NMPC(config=MPCConfig(soft_states=True), obstacles=(PILLAR,), retry_soft=False)


@pytest.fixture(scope="module")
def all_hard():
    """Hard obstacles and hard state bounds: the problem the L1 penalty must reproduce."""
    return NMPC(config=MPCConfig(soft_states=False), obstacles=(PILLAR,), retry_soft=False)


@pytest.fixture(scope="module")
def soft():
    return NMPC(config=MPCConfig(soft=True, soft_penalty=STIFF), obstacles=(PILLAR,))


# -- the bound on s_0 ------------------------------------------------------------------------

CROSSINGS = [
    pytest.param(VZ, 2.05, id="vz=2.05"),
    pytest.param(VX, -2.05, id="vx=-2.05"),
    pytest.param(THETA, math.pi / 4 + 0.02, id="theta=pi/4+0.02"),
    pytest.param(Z, -0.01, id="z=-0.01"),
]


@pytest.fixture(scope="module")
def seed_bounds():
    return NMPC(config=MPCConfig(bound_s0=True))


@pytest.fixture(scope="module")
def free_s0():
    return NMPC(config=MPCConfig(bound_s0=False))


@pytest.mark.parametrize(("index", "value"), CROSSINGS)
def test_bounding_s0_is_infeasible_once_the_plant_crosses_a_bound(seed_bounds, index, value):
    s0 = hover_state(0.0, 0.0, 2.0)
    s0[index] = value
    sol = seed_bounds.solve(s0, hover_state(1.0, 0.0, 2.0))
    assert not sol.success
    assert sol.status == "Infeasible_Problem_Detected"


@pytest.mark.parametrize(("index", "value"), CROSSINGS)
def test_leaving_s0_free_keeps_the_nlp_feasible(free_s0, index, value):
    s0 = hover_state(0.0, 0.0, 2.0)
    s0[index] = value
    sol = free_s0.solve(s0, hover_state(1.0, 0.0, 2.0))
    assert sol.success, sol.status
    assert np.allclose(sol.X[0], s0)
    lo, hi = np.array(MPCConfig().state_lower), np.array(MPCConfig().state_upper)
    assert np.all((sol.X[1:] >= lo - 1e-6) & (sol.X[1:] <= hi + 1e-6))  # back inside at s_1


def test_soft_constraints_do_not_rescue_a_bound_on_s0():
    # s_0 is fixed by an equality, so a box bound on it is a contradiction, not a violation
    # that a slack could absorb.
    s0 = hover_state(0.0, 0.0, 2.0)
    s0[VZ] = 2.05
    nmpc = NMPC(config=MPCConfig(bound_s0=True, soft=True))
    assert nmpc.solve(s0, hover_state(1.0, 0.0, 2.0)).status == "Infeasible_Problem_Detected"


@given(
    index=st.sampled_from([VX, VZ]),
    excess=st.floats(0.001, 0.2),
    sign=st.sampled_from([-1.0, 1.0]),
)
@settings(max_examples=8, deadline=None, derandomize=True)
def test_any_small_bound_crossing_of_s0_stays_feasible(free_s0, index, excess, sign):
    s0 = hover_state(0.0, 0.0, 2.0)
    s0[index] = sign * (2.0 + excess)
    assert free_s0.solve(s0, hover_state(1.0, 0.0, 2.0)).success


# -- soft constraints ----------------------------------------------------------------------


def test_hard_nlp_is_infeasible_from_inside_a_buffer(all_hard):
    assert clearance(IN_BUFFER[POS], PILLAR)[0] == pytest.approx(0.04)
    sol = all_hard.solve(IN_BUFFER, BEYOND)
    assert not sol.success and sol.status == "Infeasible_Problem_Detected"


def test_soft_state_bounds_let_the_hard_obstacle_nlp_leave_a_buffer(hard):
    # Soft state bounds (the default NMPC's first twin) make the same hard-obstacle NLP
    # feasible: the plan breaks a state bound to be out of the buffer at s_1, and pays for it
    # in the slack.
    sol = hard.solve(IN_BUFFER, BEYOND)
    assert sol.success and sol.max_slack > 1.0
    lo, hi = np.array(MPCConfig().state_lower), np.array(MPCConfig().state_upper)
    assert np.any((sol.X[1:] < lo - 1e-3) | (sol.X[1:] > hi + 1e-3))
    assert np.all(min_clearance(sol.X[1:, POS], (PILLAR,)) > 0)


@pytest.mark.parametrize(("first", "start"), [
    # The default: hard state bounds; a failure from inside them is not the state's doing.
    pytest.param(MPCConfig(), IN_BUFFER, id="hard-states-in-buffer"),
    pytest.param(MPCConfig(soft_states=True), INSIDE_THE_PILLAR, id="soft-states-in-pillar"),
])
def test_a_failed_hard_solve_is_retried_with_soft_obstacles_on_the_same_sample(first, start):
    failed = NMPC(config=first, obstacles=(PILLAR,), retry_soft=False).solve(start, BEYOND)
    assert not failed.success
    retrying = NMPC(config=first, obstacles=(PILLAR,))  # retry_soft: on by default
    sol = retrying.solve(start, BEYOND)
    assert sol.success and sol.law == "nmpc-soft" and sol.max_slack > 1e-3
    # The retry is the all-soft twin's NLP solved from the same cold guess, and it reports
    # both attempts.
    twin = NMPC(config=first.with_(soft_states=True, soft=True), obstacles=(PILLAR,))
    again = twin.solve(start, BEYOND)
    assert np.array_equal(sol.U, again.U) and np.array_equal(sol.X, again.X)
    assert sol.iterations == failed.iterations + again.iterations
    assert sol.solve_time > again.solve_time


def test_a_start_past_a_bound_is_solved_by_the_soft_state_twin_alone():
    start = hover_state(1.0, 0.0, 1.0)
    start[VX] = 2.5  # 0.5 m/s over: the hard NLP cannot take it back in one interval
    sol = NMPC(obstacles=(PILLAR,)).solve(start, BEYOND)
    twin = NMPC(config=MPCConfig(soft_states=True), obstacles=(PILLAR,), retry_soft=False)
    again = twin.solve(start, BEYOND)
    # Its plan brings the speed back under the bound within a tenth of a m/s by s_1.
    assert sol.success and sol.law == "nmpc" and 0.01 < sol.max_slack < 0.5
    assert np.array_equal(sol.U, again.U) and sol.iterations == again.iterations


def test_a_soft_state_plan_that_breaks_the_bounds_further_is_refused():
    # Inside the buffer, rolled 0.015 rad past the tilt bound: keeping the pillar hard costs
    # a plan that breaks the state bounds by far more than s0 does, so the soft-obstacle twin
    # flies instead and eases out of the buffer.
    start = IN_BUFFER.copy()
    start[PHI] = MPCConfig().state_upper[PHI] + 0.015
    states_only = NMPC(config=MPCConfig(soft_states=True), obstacles=(PILLAR,), retry_soft=False)
    greedy = states_only.solve(start, BEYOND)
    assert greedy.success and greedy.max_slack > 0.015 + 0.1
    sol = NMPC(obstacles=(PILLAR,)).solve(start, BEYOND)
    assert sol.success and sol.law == "nmpc-soft"
    assert sol.max_slack < greedy.max_slack
    assert sol.iterations > greedy.iterations  # both attempts are counted


def test_soft_nlp_is_feasible_from_inside_a_buffer_and_uses_its_slack(soft):
    sol = soft.solve(IN_BUFFER, BEYOND)
    assert sol.success, sol.status
    assert sol.max_slack > 1e-3
    # It plans its way out of the buffer, not through the pillar.
    along = min_clearance(sol.X[:, POS], (PILLAR,))
    assert np.all(along > 0)
    assert along[-1] > BUFFER


@pytest.fixture(scope="module")
def from_inside_buffer():
    # The scenario itself must accept a start within the buffer: give it none.
    return Scenario("pushed", (PILLAR,), IN_BUFFER, BEYOND, 2.0, buffer_xy=0.0, buffer_z=0.0)


def test_soft_flight_recovers_and_its_slack_returns_to_zero(soft, from_inside_buffer):
    result = closed_loop(soft, from_inside_buffer)
    assert result.success.all() and not result.fallback.any()
    assert result.max_slack[0] > 1e-3
    assert np.all(result.max_slack[-10:] < SLACK_ZERO)
    assert np.all(result.clearance() > 0)
    assert result.clearance()[-1] > BUFFER


def test_hard_flight_from_inside_a_buffer_cannot_plan_at_all(all_hard, from_inside_buffer):
    result = closed_loop(all_hard, from_inside_buffer, t_end=0.3)
    assert not result.success.any() and result.fallback.all()
    assert set(result.status) == {"Infeasible_Problem_Detected"}
    # With no plan ever found, the LQR holds the vehicle where it was, in the buffer.
    assert result.law.tolist() == ["lqr"] * 3
    assert np.allclose(result.states[-1], IN_BUFFER, atol=1e-6)


EXACT_PENALTY_CASES = [
    pytest.param(hover_state(1.5, 2.9, 1.0), BEYOND, id="past-the-side"),
    pytest.param(hover_state(0.0, 0.0, 1.0), hover_state(6.0, 6.0, 1.0), id="across"),
]
"""Flights whose first plans press on the pillar and on a state bound."""


def assert_exact_only_above(nmpc, lam, factors, reference, start, target) -> None:
    """Solve with rho = factor * lam for each (factor, exact): an exact penalty gives the hard
    plan with the slacks at zero, one below the multiplier pays to violate."""
    for factor, exact in factors:
        nmpc.retune(soft_penalty=factor * lam)
        sol = nmpc.solve(start, target)
        assert sol.success
        if exact:
            assert sol.max_slack < SLACK_ZERO
            assert np.allclose(sol.U, reference.U, atol=1e-4)
        else:
            assert sol.max_slack > 1e-3
            assert not np.allclose(sol.U, reference.U, atol=1e-2)


@pytest.mark.parametrize(("start", "target"), EXACT_PENALTY_CASES)
def test_l1_penalty_is_exact_above_the_largest_multiplier(all_hard, start, target):
    # Exact-penalty theorem: with rho > |lambda| the soft problem has the hard problem's
    # solution, slacks at zero; with rho < |lambda| it pays to violate the constraint.
    # MPCConfig(soft=True) softens the obstacles and the state bounds, so lambda is the
    # largest multiplier of either in the all-hard problem.
    reference = all_hard.solve(start, target)
    assert reference.success
    lam_obstacle = np.abs(reference.lam_g[all_hard.nlp.glayout.obstacles]).max()
    lam_state = np.abs(reference.lam_x[all_hard.nlp.layout.s[1:]]).max()
    assert lam_obstacle > 1.0 and lam_state > 1.0  # the pillar and a state bound are active
    lam = max(lam_obstacle, lam_state)
    nmpc = NMPC(config=MPCConfig(soft=True), obstacles=(PILLAR,))
    assert_exact_only_above(nmpc, lam, ((2.0, True), (1.1, True), (0.5, False)), reference,
                            start, target)


@pytest.mark.parametrize(("start", "target"), EXACT_PENALTY_CASES)
def test_soft_state_bounds_are_exact_above_the_state_multiplier(all_hard, start, target):
    # The soft-state form (the default NMPC's first twin): state bounds soft, obstacles hard.
    reference = all_hard.solve(start, target)
    lam = np.abs(reference.lam_x[all_hard.nlp.layout.s[1:]]).max()
    assert lam > 1.0
    # The default penalty exceeds the largest state multiplier of these flights.
    assert MPCConfig().soft_penalty > 2 * lam
    nmpc = NMPC(config=MPCConfig(soft_states=True), obstacles=(PILLAR,), retry_soft=False)
    assert_exact_only_above(nmpc, lam, ((2.0, True), (0.5, False)), reference, start, target)


PASSING = Cylinder(3.0, 0.45, 0.3, 0.0, 2.0)
"""A pillar 0.15 m beside the straight line from (0, 0, 1) to (6, 0, 1): flown past, not around."""


def test_a_push_towards_a_pillar_breaks_the_all_hard_form_and_not_the_soft_ones():
    # Just before the pillar, a 0.2 s shove of 1.5 N towards it.
    sc = Scenario("passing", (PASSING,), hover_state(0, 0, 1), hover_state(6, 0, 1), 3.0)
    plant = Plant(push=Push(force=(0.0, 1.5, 0.0), t_start=1.4, duration=0.2))
    all_hard = NMPC(config=MPCConfig(soft_states=False), obstacles=sc.obstacles, retry_soft=False)
    hard_run = closed_loop(all_hard, sc, plant=plant)
    soft_nmpc = NMPC(config=MPCConfig(soft=True, soft_penalty=STIFF), obstacles=sc.obstacles)
    soft_run = closed_loop(soft_nmpc, sc, plant=plant)
    before = hard_run.solve_t < 1.4
    assert hard_run.success[before].all() and not hard_run.success.all()
    assert set(hard_run.status[~hard_run.success]) <= {
        "Infeasible_Problem_Detected",
        "Maximum_Iterations_Exceeded",
        "Restoration_Failed",
    }
    assert soft_run.success.all()
    used = np.flatnonzero(soft_run.max_slack > 1e-4)
    assert used.size and soft_run.solve_t[used].min() > 1.4
    assert np.all(soft_run.max_slack[-5:] < SLACK_ZERO)
    assert soft_run.summary().min_clearance > 0
    # With the soft retry on, the all-hard controller flies the same flight up to its first
    # failure, and the retry solves that sample.
    retrying = NMPC(config=all_hard.config, obstacles=sc.obstacles)
    retry_run = closed_loop(retrying, sc, plant=plant)
    first = int(np.argmin(hard_run.success))
    same = first * MPCConfig().plant_steps + 1
    assert np.array_equal(retry_run.states[:same], hard_run.states[:same])
    assert set(retry_run.law[:first]) == {"nmpc"} and retry_run.success[first]
    # The default form (hard NLP, its soft twins in turn) solves every sample,
    # and keeps more clearance than either: it may break a state bound, never the buffer.
    default_run = closed_loop(NMPC(obstacles=sc.obstacles), sc, plant=plant)
    assert default_run.success.all() and not default_run.fallback.any()
    clearance = {
        name: run.summary().min_clearance
        for name, run in (("hard", hard_run), ("soft", soft_run), ("default", default_run))
    }
    assert clearance["default"] > max(clearance["hard"], clearance["soft"]), clearance


# -- property tests: random layouts ---------------------------------------------------------

START = hover_state(0.0, 0.0, 1.0)
TARGET = hover_state(4.0, 3.0, 1.5)

cylinders = st.builds(
    Cylinder,
    cx=st.floats(0.5, 3.5),
    cy=st.floats(0.0, 3.0),
    r=st.floats(0.1, 0.6),
    z_min=st.sampled_from([0.0, 0.0, 0.6]),
    z_max=st.floats(1.2, 3.0),
)


@st.composite
def boxes(draw):
    x0, y0, z0 = draw(st.floats(0.5, 3.0)), draw(st.floats(0.0, 2.5)), draw(st.floats(0.0, 1.5))
    dx, dy, dz = draw(st.floats(0.1, 1.2)), draw(st.floats(0.1, 1.2)), draw(st.floats(0.3, 2.0))
    return Box(x0, x0 + dx, y0, y0 + dy, z0, z0 + dz)


layouts = st.lists(st.one_of(cylinders, boxes()), min_size=1, max_size=3)


def projected_clearance(points: np.ndarray, obstacle) -> np.ndarray:
    """Signed distance (K,) [m] from points (K, 3) to a solid obstacle, by projection.

    Outside, the distance to the nearest point of the solid (the point clipped into it); inside,
    minus the distance to the nearest face.
    """
    p = np.asarray(points, dtype=float)
    if isinstance(obstacle, Box):
        lo = np.array([obstacle.x_min, obstacle.y_min, obstacle.z_min])
        hi = np.array([obstacle.x_max, obstacle.y_max, obstacle.z_max])
        nearest = np.clip(p, lo, hi)
        depth = np.minimum(p - lo, hi - p).min(axis=1)
    else:
        centre = np.array([obstacle.cx, obstacle.cy])
        offset = p[:, :2] - centre
        rho = np.linalg.norm(offset, axis=1)
        scale = np.minimum(1.0, obstacle.r / np.maximum(rho, 1e-300))[:, None]
        z = np.clip(p[:, 2], obstacle.z_min, obstacle.z_max)
        nearest = np.column_stack([centre + offset * scale, z])
        depth = np.minimum(
            obstacle.r - rho, np.minimum(p[:, 2] - obstacle.z_min, obstacle.z_max - p[:, 2])
        )
    outside = np.linalg.norm(p - nearest, axis=1)
    return np.where(outside > 0, outside, -depth)


def scenario_or_reject(obstacles) -> Scenario:
    try:
        return Scenario("random", tuple(obstacles), START, TARGET, 1.5)
    except ValueError:
        assume(False)
        raise  # unreachable: assume(False) raises


class FailsAt:
    """Wraps an NMPC; its solves at the chosen samples run, then report a failure."""

    def __init__(self, nmpc: NMPC, fail_at) -> None:
        self.nmpc, self.fail_at, self.calls = nmpc, set(fail_at), 0

    def solve(self, s0, s_ref, warm_start=None, **kwargs):
        sol = self.nmpc.solve(s0, s_ref, warm_start, **kwargs)
        failed = self.calls in self.fail_at
        self.calls += 1
        return replace(sol, success=False, status="Forced_Failure") if failed else sol

    def __getattr__(self, name):
        return getattr(self.nmpc, name)


# Points on a grid through the random layouts' region, many of them inside an obstacle.
PROBES = np.stack(np.meshgrid(*[np.linspace(0.0, 4.5, 19)] * 2, np.linspace(0.0, 3.5, 15)), -1)
PROBES = PROBES.reshape(-1, 3)


@given(
    layout=layouts,
    box_form=st.sampled_from(["seed", "sdf"]),
    fail_at=st.sets(st.integers(0, 14), max_size=4),
)
# No plan at the first sample (the LQR), then four failures in a row (three shifted, the LQR).
@example(layout=[Cylinder(2.0, 1.5, 0.3, 0.0, 2.0)], box_form="seed", fail_at={0, 5, 6, 7, 8})
@settings(
    max_examples=6,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much],
)
def test_closed_loop_over_random_layouts_never_raises_and_reports_everything(
    layout, box_form, fail_at
):
    sc = scenario_or_reject(layout)
    nmpc = NMPC(config=MPCConfig(box_form=box_form), obstacles=sc.obstacles)
    result = closed_loop(FailsAt(nmpc, fail_at), sc)

    # The log is complete and finite.
    K, M = len(result.t), len(result.solve_t)
    assert K == 151 and M == 15
    for name in ("states", "controls", "measured", "predictions", "planned_controls"):
        assert np.all(np.isfinite(getattr(result, name))), name
    assert np.all(np.isfinite(result.cost[result.success]))

    # The clearance is the true distance to the nearest obstacle, at every plant step, and a
    # collision is a step at or inside an obstacle.
    def true_clearance(points):
        return np.min([projected_clearance(points, o) for o in sc.obstacles], axis=0)

    cl, expected = result.clearance(), true_clearance(result.states[:, POS])
    assert cl.shape == (K,) and np.allclose(cl, expected, atol=1e-12)
    assert result.summary().collided == bool(np.any(expected <= 0))
    probe = replace(result, t=np.zeros(len(PROBES)), states=np.pad(PROBES, ((0, 0), (0, 9))))
    assert np.allclose(probe.clearance(), true_clearance(PROBES), atol=1e-12)
    assert probe.summary().collided == bool(np.any(true_clearance(PROBES) <= 0))

    # The plant flew each sample's logged plan: its first thrust, held for the sample.
    S = MPCConfig().plant_steps
    assert np.array_equal(result.controls[:-1], np.repeat(result.planned_controls[:, 0], S, 0))
    # A failed solve never flies. The plant gets the previous plan's next thrust while that
    # plan is at most three samples old and stays above the floor; else the LQR's rollout from
    # the state planned from. The log names the law that flew.
    failed = np.flatnonzero(~result.success)
    assert set(fail_at) <= set(failed)
    assert result.failures().get("Forced_Failure", 0) == len(fail_at)
    age = None  # samples since the plan now flying was solved; None for no shiftable plan
    for i in range(M):
        law = result.law[i]
        if law in ("nmpc", "nmpc-soft"):
            assert result.success[i] and not result.fallback[i]
            age = 0
            continue
        assert result.fallback[i] and law in ("shifted", "lqr"), (i, law)
        shiftable = age is not None and age < 3
        if shiftable:
            previous = result.predictions[i - 1]
            shiftable = np.concatenate([previous[2:], previous[-1:]])[:, Z].min() >= 0
        assert law == ("shifted" if shiftable else "lqr"), (i, law, age)
        if law == "shifted":
            assert np.array_equal(result.controls[i * S], result.planned_controls[i - 1][1]), i
            age += 1
        else:
            assert np.array_equal(result.predictions[i][0], result.estimated[i]), i
            age = None
    assert set(result.law[result.success]) <= {"nmpc", "nmpc-soft", "shifted"}  # a NaN plan
    assert np.array_equal(result.fallback, ~np.isin(result.law, ("nmpc", "nmpc-soft")))


@given(
    mean=st.tuples(*[st.floats(-2.0, 2.0)] * 3),
    std=st.floats(0.0, 1.0),
    period=st.floats(0.05, 2.0),
    seed=st.integers(0, 2**32 - 1),
)
@settings(max_examples=30, deadline=None, derandomize=True)
def test_wind_is_piecewise_constant_and_reproducible(mean, std, period, seed):
    t = np.arange(301) * 0.01
    wind = Wind(mean=mean, gust_std=std, gust_period=period, seed=seed)
    f = wind.forces(t)
    assert f.shape == (301, 3) and np.all(np.isfinite(f))
    assert np.array_equal(f, Wind(mean, std, period, seed).forces(t))
    slot = np.floor(t / period + 1e-9)
    change = np.flatnonzero(np.any(np.diff(f, axis=0) != 0, axis=1)) + 1
    assert set(change) <= set(np.flatnonzero(np.diff(slot)) + 1)
    if std == 0:
        assert np.allclose(f, mean)


# ---------------------------------------------------------------------------------------------
# The sweep (quadlab.robustness): its plants, and the preset it flies
# ---------------------------------------------------------------------------------------------


def test_the_sweep_blows_from_every_side_and_errs_both_ways():
    from quadlab import robustness

    for steady in (True, False):
        plants = robustness.disturbances(steady)
        assert all(d.steady == steady for d in plants)
        winds = [d.plant().wind for d in plants if d.label.startswith("wind")]
        angles = sorted(round(math.degrees(math.atan2(w.mean[1], w.mean[0]))) % 360
                        for w in winds)
        assert angles == list(range(0, 360, 45))
        assert all(np.linalg.norm(w.mean) == pytest.approx(robustness.WIND) for w in winds)
        masses = [d.plant().params.m / QuadParams().m for d in plants if d.label.startswith("mass")]
        assert min(masses) < 1 < max(masses)
    assert len(robustness.disturbances()) == 2 * len(robustness.disturbances(True))


def test_the_sweep_flies_the_preset_it_is_given(monkeypatch):
    from quadlab import presets, robustness

    built = []
    real_build = presets.build

    def build(name, *args, **kwargs):
        built.append(name)
        return real_build(name, *args, **kwargs)

    monkeypatch.setattr(presets, "build", build)
    one = robustness.disturbances(True)[:1]
    monkeypatch.setattr(robustness, "disturbances", lambda steady=None: one)
    rows = robustness.run_sweep(["two-pillars"], progress=False, estimator=None, config="sqp")
    assert built == ["sqp"]
    (row,) = rows
    assert row.scenario == "two-pillars" and row.disturbance == one[0].label
    assert row.passed == (not row.lost and not row.collided and row.final_error < 0.05
                          and row.mean_error < robustness.STEADY_ERROR_TOL
                          and row.fallback_fraction <= robustness.FALLBACK_TOL)
    with pytest.raises(ValueError, match=r"preset must be one of .*'sqp'.*got 'nope'"):
        robustness.run_sweep(["two-pillars"], config="nope")
