"""Tests of quadlab.presets by behaviour: every recipe builds a controller that flies to its
target clear of a pillar, each recipe does what its description says (the seed's bounded s_0,
its absolute control cost, the converged solvers' common optimum), and the full stack that
``presets.fly`` and ``quadlab.fly`` fly is the supervised controller, the estimator and the
guided, held reference.

Independent yardsticks: hover thrust m g / 4 of the vehicle handed in, the apparent force
(m - m') g of a heavier plant, the straight line's clearance (``guidance.needs_guidance``) and
the closed loop flown by hand with the stack's objects.
"""

from __future__ import annotations

import logging

import numpy as np
import pytest

import quadlab
from quadlab import codegen, fallbacks, guidance, presets, scenarios
from quadlab._validate import choices
from quadlab.dynamics import POS, VX, Z, hover_state, hover_thrust
from quadlab.estimation import EKF, MHE, steady_target
from quadlab.fastloop import fast_config
from quadlab.grid import control_period, time_grid
from quadlab.guidance import PathGuide
from quadlab.nmpc import NMPC, build_count
from quadlab.obstacles import Cylinder
from quadlab.params import SEED_CODE_WEIGHTS, MPCConfig, QuadParams
from quadlab.references import HOLD_WEIGHTS, CorrectedTarget, Hold
from quadlab.rti import RTIController
from quadlab.safety import Rescue, ShiftThenLQR, SoftTwins, Supervisor
from quadlab.scenarios import Scenario
from quadlab.simulate import Plant, closed_loop
from quadlab.solvers import SEED_IPOPT_OPTIONS

PARAMS = QuadParams()
# A pillar just beside the straight line of a short hop: the nodes keep its buffer.
PILLAR = Cylinder(1.0, 0.55, 0.25, 0.0, 2.0)
START, TARGET = hover_state(0.0, 0.0, 1.0), hover_state(2.0, 0.6, 1.2)
HOP = Scenario("hop", (PILLAR,), START, TARGET, 5.0)
HOLD_STILL = Scenario("hold", (), START, START, 3.0)
SUPERVISED = ("seed-like", "seed-free-s0", "sqp", "fast")  # the recipes that bring their supervisor


@pytest.fixture(scope="module")
def built() -> dict:
    return {name: presets.build(name, HOP.obstacles) for name in presets.names()}


@pytest.fixture(scope="module", params=presets.names())
def hop(request):
    """Each preset's flight of the hop, with a fresh controller."""
    name = request.param
    return name, closed_loop(presets.build(name, HOP.obstacles), HOP)


# ---------------------------------------------------------------------------------------------
# Names
# ---------------------------------------------------------------------------------------------


def test_the_names_are_the_literal_type_and_the_compared_ones_among_them():
    assert presets.names() == choices(presets.PresetName)
    assert len(set(presets.names())) == len(presets.names())
    assert set(presets.COMPARED) <= set(presets.names())


@pytest.mark.parametrize("name", presets.names())
def test_every_preset_has_its_name_and_a_one_line_description(name):
    preset = presets.get(name)
    assert preset.name == name
    assert presets.describe(name) == preset.description
    assert preset.description and "\n" not in preset.description


@pytest.mark.parametrize("name", ["nope", "Default", "", None, 3, "default:compiled"])
def test_an_unknown_name_is_refused_with_the_choices(name):
    with pytest.raises(ValueError, match="preset") as info:
        presets.build(name)
    message = str(info.value)
    assert repr(name) in message
    assert all(n in message for n in presets.names())


def test_bad_obstacles_and_a_non_boolean_compiled_are_refused_by_name():
    with pytest.raises(ValueError, match="obstacles"):
        presets.build("default", Cylinder(1.0, 1.0, 0.3))
    with pytest.raises(ValueError, match="compiled"):
        presets.build("default", compiled="yes")


# ---------------------------------------------------------------------------------------------
# Every preset flies
# ---------------------------------------------------------------------------------------------


def test_every_preset_flies_the_hop_to_its_target_clear_of_the_pillar(hop):
    name, result = hop
    s = result.summary()
    assert s.reached and not s.lost, (name, s)
    assert s.min_clearance > 0 and np.min(result.states[:, Z]) > 0, (name, s)
    # The controller samples every control period over the horizon of the default config
    # (the fast loop on its refined grid of the same 2 s).
    config = fast_config() if name == "fast" else MPCConfig()
    assert result.predictions.shape[1:] == (config.N + 1, 12)
    np.testing.assert_allclose(np.diff(result.solve_t), control_period(config))
    # Its solves plan from where the vehicle was measured.
    solved = result.success
    assert solved.mean() > 0.9, name
    np.testing.assert_allclose(result.predictions[solved, 0], result.measured[solved], atol=1e-6)


def test_a_supervised_preset_flies_its_fallback_whenever_a_solve_fails(hop):
    name, result = hop
    if name in SUPERVISED:
        np.testing.assert_array_equal(result.fallback, ~result.success)
    else:  # a plain controller flies its own plans, failed or not
        assert not result.fallback.any(), name


@pytest.mark.parametrize("name", presets.names())
def test_the_base_config_and_vehicle_reach_the_controller(name):
    light = QuadParams(m=0.6)
    controller = presets.build(name, (), light, MPCConfig(N=8))
    # The fast loop keeps the base's 0.8 s horizon on its refined grid: 5 + 7 nodes.
    N = 12 if name == "fast" else 8
    assert controller.params == light and (controller.N, controller.config.N) == (N, N)
    assert time_grid(controller.config).horizon == pytest.approx(0.8)
    at_rest = hover_state(1.0, -1.0, 1.5)
    sol = controller.solve(at_rest, at_rest)
    assert sol.success and sol.U.shape == (N, 4) and sol.X.shape == (N + 1, 12)
    if controller.config.control_cost == "hover_deviation":
        # At rest on its target the plan is to hover: a quarter of this vehicle's weight
        # (fatrop's tolerance is looser than IPOPT's).
        np.testing.assert_allclose(sol.U, light.m * light.g / 4, atol=1e-3)
        np.testing.assert_allclose(sol.X, np.tile(at_rest, (N + 1, 1)), atol=1e-3)


# ---------------------------------------------------------------------------------------------
# What each recipe is
# ---------------------------------------------------------------------------------------------


def test_default_is_the_plain_nmpc_as_it_comes(built):
    default = built["default"]
    assert isinstance(default, NMPC)
    plain = NMPC(obstacles=HOP.obstacles)
    assert default.config == plain.config == MPCConfig()
    np.testing.assert_array_equal(default.solve(START, TARGET).W, plain.solve(START, TARGET).W)


def test_the_converged_recipes_find_the_default_nlps_optimum(built):
    # fatrop (stage-wise layout) and the converged SQP solve the default's NLP; the RTI's one
    # Gauss-Newton step per sample does not converge within a solve.
    reference = built["default"].solve(START, TARGET)
    assert reference.success
    for name in ("fatrop", "sqp"):
        sol = built[name].solve(START, TARGET)
        assert sol.success, (name, sol.status)
        assert sol.cost == pytest.approx(reference.cost, rel=1e-6), name
        np.testing.assert_allclose(sol.U, reference.U, atol=1e-3, err_msg=name)
    one_step = built["rti"].solve(START, TARGET)
    assert one_step.success and one_step.cost > reference.cost * (1 + 1e-3)


def test_seed_like_weighs_the_thrust_itself_and_starts_from_zeros(built):
    seed, default = built["seed-like"], built["default"]
    for key, value in SEED_CODE_WEIGHTS.items():
        assert getattr(seed.config, key) == value
    for key, value in SEED_IPOPT_OPTIONS.items():
        assert seed.solver_options[key] == value
    # a'Ra pulls every thrust towards zero: at rest on its target the seed does not plan to
    # stay, and lets the thrust go at the horizon's end, where no later error is paid for; the
    # default's deviation from hover plans exactly hover, at no cost.
    at_rest = hover_state(0.5, 0.5, 1.0)
    sink, hover = seed.solve(at_rest, at_rest), default.solve(at_rest, at_rest)
    assert sink.success and hover.success
    assert np.mean(sink.U) < hover_thrust(PARAMS) and np.all(sink.U[-1] < 0.95 * hover_thrust())
    assert np.ptp(sink.X[:, Z]) > 1e-3
    np.testing.assert_allclose(hover.U, hover_thrust(PARAMS), atol=1e-6)
    assert hover.cost == pytest.approx(0.0, abs=1e-9)
    # A zero first guess; the previous solution, unshifted, as the next.
    assert not np.any(seed.initial_guess(START))
    seed.reset()
    plan = seed.step(START, TARGET)
    np.testing.assert_array_equal(seed.warm_start.W, plan.W)
    assert seed.warm_start.lam_x is None
    seed.reset()


def test_seed_like_bounds_the_measured_s0_and_seed_free_s0_does_not(built):
    past = START.copy()
    past[VX] = MPCConfig().state_upper[VX] + 0.05  # a plant 5 cm/s over the speed bound
    seed, free = built["seed-like"], built["seed-free-s0"]
    for controller in (seed, free):
        controller.reset()
    bounded, unbounded = seed.step(past, TARGET), free.step(past, TARGET)
    # s0 = the measurement outside its own bounds: infeasible; the fallback's LQR flies.
    assert not bounded.success and bounded.law == "lqr"
    # Left free, s0 may lie outside: the plan is back within the bounds at s_1.
    assert unbounded.success and unbounded.law == "nmpc"
    assert unbounded.X[1, VX] <= MPCConfig().state_upper[VX] + 1e-6
    # Inside the bounds the two are the same NLP.
    np.testing.assert_allclose(seed.solve(START, TARGET).U, free.solve(START, TARGET).U,
                               atol=1e-6)
    for controller in (seed, free):
        controller.reset()


def test_sqp_hands_a_sample_its_qp_fails_to_the_default_nmpc(built):
    # 0.5 m/s over the speed bound: no s_1 of the hard QP is back inside, so the RTI fails;
    # the sqp recipe's rescue (the default NMPC with its soft twins) flies a plan.
    past = START.copy()
    past[VX] = MPCConfig().state_upper[VX] + 0.5
    assert not built["rti"].solve(past, TARGET).success
    rescued = built["sqp"].solve(past, TARGET)
    assert rescued.success and rescued.law == "nmpc"
    np.testing.assert_allclose(rescued.X[0], past, atol=1e-6)


@pytest.mark.parametrize("name", presets.names())
def test_compiled_without_a_compiler_runs_interpreted_and_says_so(name, monkeypatch, tmp_path,
                                                                  caplog):
    monkeypatch.setenv("QUADLAB_CACHE", str(tmp_path))  # nothing cached
    monkeypatch.delenv("CC", raising=False)
    monkeypatch.setattr(codegen.shutil, "which", lambda name: None)
    monkeypatch.setattr(codegen, "_SAID", set())  # the reason is logged once per process
    small = MPCConfig(N=5)
    with caplog.at_level(logging.WARNING, logger="quadlab.codegen"):
        compiled = presets.build(name, (), PARAMS, small, compiled=True)
    assert compiled.compiled is False and list(tmp_path.glob("*.so")) == []
    assert any("no C compiler" in r.getMessage() for r in caplog.records)
    interpreted = presets.build(name, (), PARAMS, small)
    np.testing.assert_array_equal(compiled.solve(START, TARGET).W,
                                  interpreted.solve(START, TARGET).W)


# ---------------------------------------------------------------------------------------------
# The full stack
# ---------------------------------------------------------------------------------------------


def test_the_full_stack_supervises_a_plain_nmpc_with_its_twins_and_the_fallback():
    stack = presets.full_stack(HOP)
    safe = stack.controller
    assert isinstance(safe, Supervisor) and isinstance(safe.controller, NMPC)
    chosen = type(fallbacks.make(presets.FULL_STACK_FALLBACK))
    assert isinstance(safe.retries, SoftTwins) and isinstance(safe.fallback, chosen)
    assert safe.controller.obstacles == HOP.obstacles
    # The estimator runs on the controller's model and sampling time.
    assert isinstance(stack.estimator, EKF)
    assert stack.estimator.params == safe.params and stack.estimator.dt == safe.dt


@pytest.mark.parametrize(("preset", "inner", "retries", "own"), [
    ("rti", RTIController, type(None), False), ("sqp", RTIController, Rescue, True),
    ("seed-like", NMPC, type(None), True),
])
def test_a_preset_keeps_its_own_supervisor_and_a_bare_one_gets_the_fallback(preset, inner,
                                                                            retries, own):
    safe = presets.full_stack(HOP, preset=preset).controller
    assert isinstance(safe, Supervisor) and isinstance(safe.controller, inner)
    fallback = ShiftThenLQR if own else type(fallbacks.make(presets.FULL_STACK_FALLBACK))
    assert isinstance(safe.retries, retries) and isinstance(safe.fallback, fallback)


def test_the_stack_guides_where_the_line_is_blocked_and_holds_near_the_target():
    free_line = Scenario("beside", (Cylinder(1.0, 1.5, 0.25, 0.0, 2.0),), START, TARGET, 5.0)
    assert guidance.needs_guidance(HOP) and not guidance.needs_guidance(free_line)
    blocked, clear = presets.full_stack(HOP), presets.full_stack(free_line)
    for stack in (blocked, clear):
        assert isinstance(stack.reference, Hold)
    assert blocked.reference.status == "planned" and blocked.reference.path.reachable
    assert clear.reference.status == "off" and clear.reference.path is None
    # The clear line: the target corrected by the estimate, stiff weights within reach of it.
    d = np.array([0.3, -0.2, -0.4])
    far = clear.reference(0.0, START, d)
    s_ref, a_ref = steady_target(TARGET, d, PARAMS)
    np.testing.assert_allclose(far.s, s_ref)
    np.testing.assert_allclose(far.a, a_ref)
    assert far.weights is None
    near = clear.reference(0.0, TARGET, d)
    assert near.weights == HOLD_WEIGHTS


def test_without_an_estimator_the_stack_plans_from_the_measurement_unheld():
    stack = presets.full_stack(HOP, estimator=None)
    assert stack.estimator is None and isinstance(stack.reference, PathGuide)
    clear = Scenario("beside", (), START, TARGET, 5.0)
    stack = presets.full_stack(clear, estimator=None)
    assert isinstance(stack.reference, CorrectedTarget)
    np.testing.assert_array_equal(stack.reference(0.0, TARGET, None).s, TARGET)
    assert isinstance(presets.full_stack(clear, estimator="mhe").estimator, MHE)
    with pytest.raises(ValueError, match="estimator"):
        presets.full_stack(clear, estimator="kalman")


def test_the_stack_takes_the_vehicle_and_reuses_a_controller_without_a_build():
    light = QuadParams(m=0.6)
    stack = presets.full_stack("two-pillars", params=light, config=MPCConfig(N=10))
    assert stack.controller.params == light and stack.controller.N == 10
    assert stack.estimator.params == light
    builds = build_count()
    again = presets.full_stack("two-pillars", controller=stack.controller)
    assert again.controller is stack.controller and build_count() == builds
    assert again.estimator is not stack.estimator  # a fresh estimator and guide per flight
    assert again.reference is not stack.reference


@pytest.mark.parametrize("preset", ["default", "rti"])
def test_fly_is_the_closed_loop_of_the_full_stack(preset):
    sc = scenarios.get("two-pillars")
    flown = presets.fly(sc, t_end=1.0, preset=preset)
    stack = presets.full_stack(sc, preset=preset)
    by_hand = closed_loop(stack.controller, sc, None, stack.estimator, stack.reference, 1.0)
    np.testing.assert_array_equal(flown.states, by_hand.states)
    assert flown.guidance == by_hand.guidance == "planned"
    assert flown.scenario == "two-pillars" and flown.t[-1] == pytest.approx(1.0)


def test_quadlab_fly_is_presets_fly():
    a = quadlab.fly("two-pillars", t_end=0.5)
    b = presets.fly("two-pillars", t_end=0.5)
    np.testing.assert_array_equal(a.states, b.states)
    np.testing.assert_array_equal(a.controls, b.controls)


def test_the_full_stack_holds_a_heavier_plant_on_its_target():
    # Hover thrust of the model on a plant 20 % heavier: the EKF sees the missing lift as a
    # force (m - m') g, and the corrected target holds the height where the plain NMPC sags.
    heavy = Plant(params=PARAMS.scaled(mass=1.2))
    result = presets.fly(HOLD_STILL, plant=heavy)
    expected = (PARAMS.m - heavy.params.m) * PARAMS.g
    np.testing.assert_allclose(result.disturbance[-1], [0.0, 0.0, expected], atol=1e-2)
    assert result.summary().reached and result.summary().final_error < 5e-3
    plain = closed_loop(presets.build("default"), HOLD_STILL, heavy)
    sag = START[Z] - plain.states[-1, Z]
    assert sag > 0.1 and np.linalg.norm(plain.states[-1, POS] - START[POS]) > 0.1
