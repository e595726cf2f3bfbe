"""Tests of quadlab.presets: every recipe builds what its description says, and nothing else."""

from __future__ import annotations

from dataclasses import fields

import numpy as np
import pytest

from quadlab import presets, scenarios
from quadlab._validate import choices
from quadlab.dynamics import hover_state
from quadlab.nmpc import NMPC
from quadlab.obstacles import Cylinder
from quadlab.params import SEED_CODE_WEIGHTS, MPCConfig, QuadParams
from quadlab.rti import SQP_TOLERANCE, RTIController

OBSTACLES = scenarios.get("two-pillars").obstacles
# The compiled presets take 10-30 s of gcc per structure (tests/test_codegen.py compiles).
BUILT = [name for name in presets.names() if not presets.get(name).needs]
START, TARGET = hover_state(0.0, 0.0, 1.0), hover_state(1.5, 0.5, 1.2)


@pytest.fixture(scope="module")
def built() -> dict:
    return {name: presets.build(name, OBSTACLES) for name in BUILT}


def changed_fields(a: MPCConfig, b: MPCConfig) -> set[str]:
    return {f.name for f in fields(MPCConfig) if getattr(a, f.name) != getattr(b, f.name)}


def test_the_names_in_table_order():
    assert presets.names() == (
        "seed-like", "seed-free-s0", "default", "fatrop", "rti", "ipopt-jit", "rti-compiled",
        "fatrop-jit", "sqp", "sqp-compiled",
    )
    assert presets.names() == choices(presets.PresetName)
    assert set(presets.COMPARED) <= set(presets.names())


@pytest.mark.parametrize("name", presets.names())
def test_every_preset_has_its_name_and_a_one_line_description(name):
    preset = presets.get(name)
    assert preset.name == name
    assert presets.describe(name) == preset.description
    assert preset.description and "\n" not in preset.description


@pytest.mark.parametrize("name", ["nope", "Default", "", None, 3])
def test_an_unknown_name_is_refused_with_the_choices(name):
    with pytest.raises(ValueError, match="preset") as info:
        presets.build(name)
    message = str(info.value)
    assert repr(name) in message
    assert all(n in message for n in presets.names())


@pytest.mark.parametrize("name", BUILT)
def test_every_preset_builds_a_controller_for_the_closed_loop(built, name):
    controller = built[name]
    for attribute in ("solve", "fallback", "next_warm_start", "control_reference"):
        assert callable(getattr(controller, attribute)), attribute
    assert (controller.N, controller.dt) == (20, 0.1)
    assert controller.params == QuadParams()
    # The obstacles reach the NLP: it has constraint rows for them.
    bare = presets.build(name)
    assert controller.nlp.n_g > bare.nlp.n_g
    sol = controller.solve(START, TARGET)
    assert sol.success, (name, sol.status)
    np.testing.assert_allclose(sol.X[0], START, atol=1e-6)


def test_default_is_the_nmpc_as_it_comes(built):
    default, plain = built["default"], NMPC(obstacles=OBSTACLES)
    assert isinstance(default, NMPC)
    assert default.config == plain.config == MPCConfig()
    assert default.solver_options == plain.solver_options
    assert (default.solver_name, default.warm_start_mode, default.cold_guess) == (
        plain.solver_name, plain.warm_start_mode, plain.cold_guess
    )
    assert default.nlp.layout.name == plain.nlp.layout.name
    a, b = default.solve(START, TARGET), plain.solve(START, TARGET)
    np.testing.assert_array_equal(a.W, b.W)


def test_seed_like_changes_what_its_description_says(built):
    seed, default = built["seed-like"], built["default"]
    assert changed_fields(seed.config, default.config) == {
        "q_diag", "r_diag", "qf_diag", "control_cost", "bound_s0"
    }
    # The seed's state bounds are hard, and it has no soft-obstacle retry.
    assert seed.config.soft_states is False and seed.retry_soft is False
    for key, value in SEED_CODE_WEIGHTS.items():
        assert getattr(seed.config, key) == value
    assert seed.config.control_cost == "absolute" and seed.config.bound_s0 is True
    assert (seed.warm_start_mode, seed.cold_guess) == ("previous", "zeros")
    for key, value in presets.SEED_IPOPT_OPTIONS.items():
        assert seed.solver_options[key] == value
    assert seed.solver_options["ipopt.tol"] != default.solver_options["ipopt.tol"]
    # The seed ran with IPOPT's own MUMPS settings.
    assert seed.solver_options["ipopt.mumps_permuting_scaling"] == 7
    assert default.solver_options["ipopt.mumps_permuting_scaling"] == 0
    # A zero first guess: the cold solve starts from W = 0, not from hover.
    assert not np.any(seed.initial_guess(START))
    np.testing.assert_allclose(seed.control_reference(), 0.0)


def test_seed_free_s0_is_seed_like_without_the_bounded_s0(built):
    free, seed = built["seed-free-s0"], built["seed-like"]
    assert changed_fields(free.config, seed.config) == {"bound_s0"}
    assert free.config.bound_s0 is False
    assert free.solver_options == seed.solver_options
    assert (free.warm_start_mode, free.cold_guess) == (seed.warm_start_mode, seed.cold_guess)


def test_fatrop_and_rti_solve_the_default_problem(built):
    fatrop, rti = built["fatrop"], built["rti"]
    assert fatrop.solver_name == "fatrop" and fatrop.nlp.layout.name == "stagewise"
    # The stage-wise layout has no slacks: the default problem with hard state bounds.
    hard = MPCConfig(soft_states=False)
    assert fatrop.config == hard and fatrop.warm_start_mode == "shift"
    assert isinstance(rti, RTIController) and rti.qpsol == "hpipm"
    assert rti.config == hard


def recorded_builds(monkeypatch, controller: str) -> dict:
    """Replace the preset module's ``controller`` class by a recorder: the dict it returns
    holds the args and kwargs of the last build, and each build returns "controller"."""
    made = {}

    def recording(*args, **kwargs):
        made.update(args=args, kwargs=kwargs)
        return "controller"

    monkeypatch.setattr(presets, controller, recording)
    return made


def test_ipopt_jit_compiles_the_default_nmpc(monkeypatch):
    made = recorded_builds(monkeypatch, "NMPC")
    params, config = QuadParams(m=0.9), MPCConfig(N=10)
    assert presets.build("ipopt-jit", OBSTACLES, params, config) == "controller"
    assert made["args"] == (params, config, OBSTACLES)
    assert made["kwargs"] == {"compiled": True}
    assert presets.get("ipopt-jit").needs == "gcc"
    assert all(not presets.get(n).needs for n in BUILT)
    # fatrop-jit: fatrop's recipe, compiled.
    assert presets.build("fatrop-jit", OBSTACLES, params, config) == "controller"
    assert made["args"] == (params, config.with_(soft_states=False), OBSTACLES)
    assert made["kwargs"] == {"solver": "fatrop", "compiled": True}
    presets.build("fatrop", OBSTACLES, params, config)
    assert made["kwargs"] == {"solver": "fatrop", "compiled": False}
    assert presets.get("fatrop-jit").needs == "gcc"


@pytest.mark.parametrize(
    ("plain", "steps"),
    [
        ("rti", {}),
        ("sqp", {
            "iterations": presets.SQP_ITERATIONS,
            "first_iterations": presets.SQP_FIRST_ITERATIONS, "tolerance": SQP_TOLERANCE,
            "rescue": True,
        }),
    ],
)
def test_the_rti_presets_and_their_compiled_twins(monkeypatch, plain, steps):
    # rti-compiled and sqp-compiled: the same recipe with the linearisation compiled; sqp is
    # the RTI's step repeated to its tolerance.
    made = recorded_builds(monkeypatch, "RTIController")
    params, config = QuadParams(m=0.9), MPCConfig(N=10)
    assert presets.build(f"{plain}-compiled", OBSTACLES, params, config) == "controller"
    assert made["args"] == (params, config, OBSTACLES)
    assert made["kwargs"] == {"qpsol": "hpipm", **steps, "compiled": True}
    presets.build(plain, OBSTACLES, params, config)
    assert made["args"] == (params, config, OBSTACLES)
    assert made["kwargs"] == {"qpsol": "hpipm", **steps, "compiled": False}
    assert presets.get(f"{plain}-compiled").needs == "gcc" and not presets.get(plain).needs
    assert presets.SQP_ITERATIONS > 1 and SQP_TOLERANCE > 0


def test_the_base_config_and_params_reach_the_controller():
    params, base = QuadParams(m=0.6), MPCConfig(N=8, buffer_xy=0.2)
    default = presets.build("default", (), params, base)
    assert default.params == params and default.config == base
    seed = presets.build("seed-like", (), params, base)
    assert (seed.config.N, seed.config.buffer_xy) == (8, 0.2)
    assert seed.config.q_diag == SEED_CODE_WEIGHTS["q_diag"]
    rti = presets.build("rti", (), params, base)
    assert rti.params == params and rti.config == base.with_(soft_states=False)


def test_a_bare_obstacle_is_refused_by_name():
    with pytest.raises(ValueError, match="obstacles"):
        presets.build("default", Cylinder(1.0, 1.0, 0.3))
