"""Tests of quadlab.params: defaults, and the checks at the door that name the bad field."""

from __future__ import annotations

import math
from dataclasses import fields
from typing import get_args

import casadi as ca
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from quadlab import params
from quadlab.grid import TimeGrid
from quadlab.obstacles import Box, Cylinder
from quadlab.ocp import build_nlp
from quadlab.params import (
    SEED_STATE_LOWER,
    SEED_STATE_UPPER,
    TUNING_FIELDS,
    BoxForm,
    ControlCost,
    EulerRates,
    MPCConfig,
    QuadParams,
    TerminalCost,
    Weights,
)
from quadlab.sizes import N_INPUTS, N_STATES

NAN = float("nan")


# ---------------------------------------------------------------------------------------------
# QuadParams
# ---------------------------------------------------------------------------------------------


def test_quad_params_defaults_are_the_seed_values():
    p = QuadParams()
    assert (p.m, p.g, p.Ix, p.Iy, p.Iz) == (0.5, 9.81, 2.32e-3, 2.32e-3, 4.00e-3)
    assert (p.arm, p.c_yaw, p.thrust_min, p.thrust_max) == (0.25, 0.01, 0.0, 15.0)


def test_quad_params_are_frozen():
    p = QuadParams()
    with pytest.raises(AttributeError):
        p.m = 1.0  # type: ignore[misc]


@pytest.mark.parametrize("name", ["m", "g", "Ix", "Iy", "Iz", "arm", "c_yaw"])
@pytest.mark.parametrize("value", [0.0, -1.0, NAN, math.inf, "1.0", True])
def test_quad_params_reject_non_positive_or_non_numbers(name, value):
    with pytest.raises(ValueError, match=rf"QuadParams\.{name}\b"):
        QuadParams(**{name: value})


@pytest.mark.parametrize(("lo", "hi"), [(5.0, 5.0), (10.0, 2.0)])
def test_quad_params_reject_inverted_thrust_bounds(lo, hi):
    with pytest.raises(ValueError, match="thrust_min"):
        QuadParams(thrust_min=lo, thrust_max=hi)


def test_quad_params_reject_negative_thrust_min():
    with pytest.raises(ValueError, match=r"QuadParams\.thrust_min"):
        QuadParams(thrust_min=-0.1)


@pytest.mark.parametrize("name", ["thrust_min", "thrust_max"])
def test_quad_params_reject_nan_thrust_bounds(name):
    with pytest.raises(ValueError, match=rf"QuadParams\.{name}"):
        QuadParams(**{name: NAN})


def test_quad_params_accept_numpy_scalars():
    p = QuadParams(m=np.float64(0.7), Ix=np.float32(3e-3))
    assert math.isclose(p.m, 0.7)


def test_scaled_multiplies_mass_and_every_inertia():
    p = QuadParams()
    s = p.scaled(mass=1.2, inertia=0.5)
    assert math.isclose(s.m, 1.2 * p.m)
    for name in ("Ix", "Iy", "Iz"):
        assert math.isclose(getattr(s, name), 0.5 * getattr(p, name))
    assert (s.g, s.arm, s.c_yaw) == (p.g, p.arm, p.c_yaw)


def test_scaled_is_validated():
    with pytest.raises(ValueError, match=r"QuadParams\.m\b"):
        QuadParams().scaled(mass=-1.0)


# ---------------------------------------------------------------------------------------------
# MPCConfig
# ---------------------------------------------------------------------------------------------


def test_mpc_config_defaults_are_the_seed_structure():
    c = MPCConfig()
    assert (c.N, c.dt) == (20, 0.1)
    assert (c.thrust_min, c.thrust_max) == (0.0, 15.0)
    assert c.state_lower == SEED_STATE_LOWER and c.state_upper == SEED_STATE_UPPER
    assert all(lo < hi for lo, hi in zip(c.state_lower, c.state_upper, strict=True))


def test_mpc_config_default_weights_are_valid_diagonals():
    # The weights are tuning, so only their shape and signs are fixed here.
    c = MPCConfig()
    assert len(c.q_diag) == len(c.qf_diag) == 12 and len(c.r_diag) == 4
    assert min(c.q_diag) >= 0 and min(c.qf_diag) >= 0 and min(c.r_diag) > 0


def test_seed_state_bounds_match_the_seed_code():
    pi = math.pi
    assert SEED_STATE_UPPER == (15, 15, 6, pi / 4, pi / 4, pi, 2, 2, 2, 3 * pi, 3 * pi, 3 * pi)
    # Symmetric bounds, except that z stays above the ground.
    expected_lower = [-v for v in SEED_STATE_UPPER]
    expected_lower[2] = 0.0
    assert expected_lower == list(SEED_STATE_LOWER)


@pytest.mark.parametrize("n", [0, -3, 2.5, True, "20"])
def test_mpc_config_rejects_bad_horizon(n):
    with pytest.raises(ValueError, match=r"MPCConfig\.N\b"):
        MPCConfig(N=n)


@pytest.mark.parametrize("dt", [0.0, -0.1, NAN])
def test_mpc_config_rejects_non_positive_dt(dt):
    with pytest.raises(ValueError, match=r"MPCConfig\.dt\b"):
        MPCConfig(dt=dt)


def test_the_plant_step_is_not_the_controllers():
    # The plant's RK4 step belongs to simulate.Plant (which checks that dt is a whole multiple
    # of it); the controller's config knows only its own sampling time.
    names = {f.name for f in fields(MPCConfig)}
    assert "dt_plant" not in names and not hasattr(MPCConfig(), "plant_steps")
    assert MPCConfig(dt=0.105).dt == 0.105
    with pytest.raises(TypeError):
        MPCConfig(dt_plant=0.01)  # type: ignore[call-arg]
    # The old all-soft flag is gone too: soft_obstacles and soft_states say what they soften.
    assert "soft" not in names and {"soft_obstacles", "soft_states"} <= names


@pytest.mark.parametrize(("name", "length"), [("q_diag", 12), ("r_diag", 4), ("qf_diag", 12)])
def test_mpc_config_rejects_negative_weight(name, length):
    weights = [1.0] * length
    weights[length - 1] = -1.0
    with pytest.raises(ValueError, match=rf"MPCConfig\.{name}"):
        MPCConfig(**{name: tuple(weights)})


@pytest.mark.parametrize(("name", "length"), [("q_diag", 12), ("r_diag", 4), ("qf_diag", 12)])
@pytest.mark.parametrize("delta", [-1, 1])
def test_mpc_config_rejects_wrong_length_weights(name, length, delta):
    pattern = rf"MPCConfig\.{name} must have shape \({length},\), got \({length + delta},\)"
    with pytest.raises(ValueError, match=pattern):
        MPCConfig(**{name: (1.0,) * (length + delta)})


@pytest.mark.parametrize("name", ["q_diag", "r_diag", "qf_diag", "state_lower", "state_upper"])
def test_mpc_config_rejects_non_numeric_or_nan_vectors(name):
    length = 4 if name == "r_diag" else 12
    with pytest.raises(ValueError, match=rf"MPCConfig\.{name}"):
        MPCConfig(**{name: ("a",) * length})
    with pytest.raises(ValueError, match=rf"MPCConfig\.{name}"):
        MPCConfig(**{name: (NAN,) * length})


def test_mpc_config_rejects_zero_control_weight():
    # R must be positive definite, or the thrusts are free in the cost.
    with pytest.raises(ValueError, match=r"MPCConfig\.r_diag"):
        MPCConfig(r_diag=(0.3, 0.3, 0.0, 0.3))


def test_mpc_config_stores_weights_as_float_tuples():
    c = MPCConfig(q_diag=np.arange(12), r_diag=[1, 2, 3, 4])
    assert isinstance(c.q_diag, tuple) and all(isinstance(v, float) for v in c.q_diag)
    assert c.r_diag == (1.0, 2.0, 3.0, 4.0)
    hash(c.structure_key())  # usable as a solver-cache key


def test_mpc_config_rejects_inverted_state_bounds():
    upper = list(SEED_STATE_UPPER)
    upper[2] = SEED_STATE_LOWER[2]  # z in [0, 0]: empty
    with pytest.raises(ValueError, match=r"state_lower\[2\].*state_upper\[2\]"):
        MPCConfig(state_upper=tuple(upper))


@pytest.mark.parametrize("name", ["state_lower", "state_upper"])
def test_mpc_config_rejects_wrong_length_state_bounds(name):
    pattern = rf"MPCConfig\.{name} must have shape \(12,\), got \(11,\)"
    with pytest.raises(ValueError, match=pattern):
        MPCConfig(**{name: (0.0,) * 11})


@pytest.mark.parametrize("cost", ["quadratic", "", None, "Absolute"])
def test_mpc_config_rejects_unknown_control_cost(cost):
    with pytest.raises(ValueError, match=r"MPCConfig\.control_cost"):
        MPCConfig(control_cost=cost)


@pytest.mark.parametrize("cost", ["absolute", "hover_deviation"])
def test_mpc_config_accepts_known_control_costs(cost):
    assert MPCConfig(control_cost=cost).control_cost == cost


def test_mpc_config_rejects_inverted_thrust_bounds():
    with pytest.raises(ValueError, match="thrust_min"):
        MPCConfig(thrust_min=15.0, thrust_max=0.0)


@pytest.mark.parametrize(
    ("name", "value"),
    [
        ("cyl_steepness", 0.0),
        ("box_beta", -1.0),
        ("sdf_sharpness", NAN),
        ("soft_penalty", 0.0),
        ("box_M", 1.0),
        ("buffer_xy", -0.01),
        ("buffer_z", NAN),
        ("box_form", "round"),
        ("euler_rates", "small"),
        ("bound_s0", 1),
        ("soft_obstacles", "yes"),
        ("soft_states", 0),
        ("terminal_cost", "riccati"),
    ],
)
def test_mpc_config_rejects_other_bad_fields(name, value):
    with pytest.raises(ValueError, match=rf"MPCConfig\.{name}\b"):
        MPCConfig(**{name: value})


def test_with_changes_a_copy_and_validates():
    c = MPCConfig()
    d = c.with_(N=25)
    assert d.N == 25 and c.N == 20
    with pytest.raises(ValueError, match=r"MPCConfig\.N\b"):
        c.with_(N=0)




@pytest.mark.parametrize(
    ("name", "literal"),
    [("control_cost", ControlCost), ("box_form", BoxForm), ("euler_rates", EulerRates),
     ("terminal_cost", TerminalCost)],
)
def test_variant_fields_accept_exactly_the_names_of_their_literal_type(name, literal):
    allowed = get_args(literal)
    assert len(allowed) >= 2
    for value in allowed:
        assert getattr(MPCConfig(**{name: value}), name) == value
    listed = ", ".join(repr(v) for v in allowed)
    with pytest.raises(ValueError, match=rf"MPCConfig\.{name} must be one of {listed}, got 'x'"):
        MPCConfig(**{name: "x"})


@pytest.mark.parametrize("name", ["bound_s0", "soft_obstacles", "soft_states"])
def test_flags_are_stored_as_python_bools(name):
    c = MPCConfig(**{name: np.True_})
    assert getattr(c, name) is True
    assert c.structure_key() == MPCConfig(**{name: True}).structure_key()


@pytest.mark.parametrize(("factor", "value"), [("mass", 0.0), ("inertia", NAN), ("mass", "2")])
def test_scaled_names_the_bad_factor_and_its_value(factor, value):
    with pytest.raises(ValueError, match=rf"QuadParams\.scaled: {factor} .* got {value!r}"):
        QuadParams().scaled(**{factor: value})


def test_sizes_are_not_part_of_the_parameters_api():
    assert not {"N_STATES", "N_INPUTS"} & set(params.__all__)
    # The vector fields are sized by quadlab.sizes.
    c = MPCConfig()
    assert len(c.q_diag) == len(c.state_lower) == N_STATES and len(c.r_diag) == N_INPUTS


# ---------------------------------------------------------------------------------------------
# Weights
# ---------------------------------------------------------------------------------------------


def test_the_default_weights_are_the_default_configs():
    assert MPCConfig().weights == Weights()
    c = MPCConfig(q_diag=(5.0,) * 12, r_diag=(1.0, 2.0, 3.0, 4.0), qf_diag=(50.0,) * 12)
    w = c.weights
    assert (w.q_diag, w.r_diag, w.qf_diag) == (c.q_diag, c.r_diag, c.qf_diag)
    with pytest.raises(AttributeError):
        w.q_diag = (1.0,) * 12  # type: ignore[misc]


def test_weights_are_stored_as_float_tuples():
    w = Weights(q_diag=np.arange(12), r_diag=[1, 2, 3, 4], qf_diag=np.ones(12))
    for vec in (w.q_diag, w.r_diag, w.qf_diag):
        assert isinstance(vec, tuple) and all(isinstance(v, float) for v in vec)
    assert w.r_diag == (1.0, 2.0, 3.0, 4.0)
    hash(w)  # usable as a cache key (the LQR terminal weight is cached per weights)


@pytest.mark.parametrize(
    ("kwargs", "pattern"),
    [
        ({"q_diag": (1.0,) * 11}, r"Weights\.q_diag must have shape \(12,\), got \(11,\)"),
        ({"q_diag": (1.0,) * 11 + (-1.0,)}, r"Weights\.q_diag must be >= 0, got -1\.0"),
        ({"qf_diag": (NAN,) * 12}, r"Weights\.qf_diag must be finite"),
        ({"r_diag": (3.0, 0.0, 3.0, 3.0)}, r"Weights\.r_diag must be > 0, got \(3\.0, 0\.0"),
        ({"r_diag": "heavy"}, r"Weights\.r_diag must be a sequence of numbers, got 'heavy'"),
    ],
)
def test_weights_name_a_bad_diagonal(kwargs, pattern):
    with pytest.raises(ValueError, match=pattern):
        Weights(**kwargs)


# ---------------------------------------------------------------------------------------------
# The structure/tuning split
# ---------------------------------------------------------------------------------------------

# A value of each field other than the default, to change it by.
OTHER = {
    "N": 7, "dt": 0.05, "q_diag": (5.0,) * 12, "r_diag": (1.0,) * 4, "qf_diag": (50.0,) * 12,
    "control_cost": "absolute", "state_lower": (-20.0,) * 12, "state_upper": (20.0,) * 12,
    "thrust_min": 0.5, "thrust_max": 12.0, "cyl_steepness": 50.0, "box_form": "sdf",
    "box_beta": 5.0, "box_M": 100.0, "sdf_sharpness": 50.0, "buffer_xy": 0.1, "buffer_z": 0.1,
    "bound_s0": True, "soft_obstacles": True, "soft_states": True, "soft_penalty": 2e4,
    "euler_rates": "small_angle", "terminal_cost": "lqr",
    "grid": TimeGrid.uniform(0.1, 20), "control_period": 0.05,
}


def test_every_field_is_either_tuning_or_structure():
    names = {f.name for f in fields(MPCConfig)}
    assert set(OTHER) == names
    assert TUNING_FIELDS < names
    base = MPCConfig().structure_key()
    hash(base)  # usable as a solver-cache key
    for name, value in OTHER.items():
        changed = MPCConfig(**{name: value}).structure_key()
        assert (changed == base) == (name in TUNING_FIELDS), name


@settings(max_examples=30, deadline=None)
@given(st.sets(st.sampled_from(sorted(TUNING_FIELDS)), min_size=1))
def test_any_retune_keeps_the_structure_key(names):
    c = MPCConfig()
    assert c.with_(**{n: OTHER[n] for n in names}).structure_key() == c.structure_key()


def evaluate_nlp(config: MPCConfig, seed: int = 0):
    """f and g of the NLP built for config at one random (W, P), and its bounds."""
    obstacles = (Cylinder(1.0, 1.0, 0.3), Box(2.0, 3.0, 0.0, 1.0, 0.0, 2.0))
    nlp = build_nlp(QuadParams(), config, obstacles)
    rng = np.random.default_rng(seed)
    W, P = rng.uniform(0.5, 1.5, nlp.n_w), rng.uniform(0.5, 1.5, nlp.playout.size)
    fn = ca.Function("fg", [nlp.problem["x"], nlp.problem["p"]],
                     [nlp.problem["f"], nlp.problem["g"]])
    f, g = fn(W, P)
    return float(f), np.asarray(g).ravel(), nlp.lbw, nlp.ubw, nlp.lbg, nlp.ubg


def test_the_tuning_fields_never_reach_the_nlp_and_the_others_do():
    # The weights, the control-cost mode and the penalty enter through P: the NLP built for a
    # retuned config is the same function. A structural field changes it.
    base = MPCConfig(N=3)
    reference = evaluate_nlp(base)
    for name in TUNING_FIELDS:
        for a, b in zip(evaluate_nlp(base.with_(**{name: OTHER[name]})), reference, strict=True):
            np.testing.assert_array_equal(a, b, err_msg=name)
    for name in ("buffer_xy", "cyl_steepness", "euler_rates", "thrust_max", "box_form"):
        other = evaluate_nlp(base.with_(**{name: OTHER[name]}))
        assert any(not np.array_equal(a, b) for a, b in zip(other, reference, strict=True)), name


# ---------------------------------------------------------------------------------------------
# Bad input: the message names the field and the value
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("call", "pattern"),
    [
        (lambda: MPCConfig(N=0), r"MPCConfig\.N must be >= 1, got 0"),
        (lambda: MPCConfig(N=2.5), r"MPCConfig\.N must be an integer, got 2\.5"),
        (lambda: MPCConfig(dt=-0.1), r"MPCConfig\.dt must be > 0, got -0\.1"),
        (lambda: MPCConfig(r_diag=(3.0, 0.0, 3.0, 3.0)),
         r"MPCConfig\.r_diag must be > 0, got \(3\.0, 0\.0"),
        (lambda: MPCConfig(r_diag=(-1.0,) * 4), r"MPCConfig\.r_diag must be >= 0, got -1\.0"),
        (lambda: MPCConfig(q_diag=(20.0,) * 11 + (-5.0,)),
         r"MPCConfig\.q_diag must be >= 0, got -5\.0"),
        (lambda: MPCConfig(qf_diag=(NAN,) * 12), r"MPCConfig\.qf_diag must be finite"),
        (lambda: MPCConfig(state_lower=(0.0,) * 12, state_upper=(0.0,) + (1.0,) * 11),
         r"MPCConfig\.state_lower\[0\] = 0\.0 must be < state_upper\[0\] = 0\.0"),
        (lambda: MPCConfig(thrust_min=15.0, thrust_max=0.0),
         r"MPCConfig needs thrust_min < thrust_max, got 15\.0 >= 0\.0"),
        (lambda: MPCConfig(buffer_xy=-0.01), r"MPCConfig\.buffer_xy must be >= 0, got -0\.01"),
        (lambda: MPCConfig(soft_obstacles="yes"),
         r"MPCConfig\.soft_obstacles must be a bool, got 'yes'"),
        (lambda: MPCConfig(control_cost="hover"),
         r"MPCConfig\.control_cost must be one of .*, got 'hover'"),
        (lambda: MPCConfig().with_(horizon=10), r"MPCConfig has no field 'horizon'"),
        (lambda: QuadParams(m=0.0), r"QuadParams\.m must be > 0, got 0\.0"),
        (lambda: QuadParams(Ix=NAN), r"QuadParams\.Ix must be finite, got nan"),
        (lambda: QuadParams(thrust_min=5.0, thrust_max=2.0),
         r"QuadParams needs thrust_min < thrust_max, got 5\.0 >= 2\.0"),
        (lambda: QuadParams(thrust_min=-1.0), r"QuadParams\.thrust_min must be >= 0, got -1\.0"),
    ],
)
def test_bad_fields_are_named_with_their_value(call, pattern):
    with pytest.raises(ValueError, match=pattern):
        call()
