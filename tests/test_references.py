"""Tests of quadlab.references: what each solve aims at, given the time, the state and d.

- :class:`Target`: the fixed target, whatever the time, the state or the estimate.
- :class:`CorrectedTarget`: the steady state and thrusts under the estimated force d. Checked
  against the physics, not the formula: at rest the rotors' total thrust along the body z axis
  (the rotation computed here by scipy) balances gravity and d, the thrusts are equal (no
  moment), and the model's derivative vanishes there.
- :class:`Hold`: the inner reference, with the hold weights inside the radius and only there.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from quadlab.dynamics import ANG, POS, PSI, RATE, VEL, hover_state, hover_thrust, make_dynamics
from quadlab.ocp import StageReference
from quadlab.params import QuadParams, Weights
from quadlab.references import HOLD_WEIGHTS, CorrectedTarget, Hold, Target

PARAMS = QuadParams()
TARGET = hover_state(2.0, -1.0, 1.5, psi=0.3)

forces = st.tuples(*[st.floats(-2.0, 2.0)] * 2, st.floats(-3.0, 2.0))
states = st.tuples(*[st.floats(-5.0, 5.0)] * 3).map(lambda p: hover_state(*p))
times = st.floats(0.0, 100.0)


# ---------------------------------------------------------------------------------------------
# Target
# ---------------------------------------------------------------------------------------------


@settings(max_examples=20, deadline=None)
@given(t=times, s=states, d=st.one_of(st.none(), forces))
def test_the_target_is_the_same_whatever_the_time_the_state_and_the_estimate(t, s, d):
    ref = Target(TARGET)(t, s, d)
    assert isinstance(ref, StageReference)
    np.testing.assert_array_equal(ref.s, TARGET)
    assert ref.a is None and ref.weights is None  # the config's hover thrust and weights


def test_the_target_is_a_state():
    with pytest.raises(ValueError, match=r"target must have shape \(12,\), got \(3,\)"):
        Target((1.0, 2.0, 3.0))
    with pytest.raises(ValueError, match="target must be finite"):
        Target(np.full(12, np.nan))


# ---------------------------------------------------------------------------------------------
# CorrectedTarget
# ---------------------------------------------------------------------------------------------


@settings(max_examples=40, deadline=None)
@given(d=forces, psi=st.floats(-3.0, 3.0), mass=st.floats(0.5, 2.0))
def test_the_steady_thrust_balances_gravity_and_the_force(d, psi, mass):
    params = PARAMS.scaled(mass=mass)
    target = hover_state(1.0, 2.0, 3.0, psi=psi)
    ref = CorrectedTarget(target, params)(0.0, target, np.array(d))
    s, a = ref.s, ref.a
    # The position and the heading are the target's; the vehicle is at rest.
    np.testing.assert_array_equal(s[POS], target[POS])
    assert s[PSI] == target[PSI]
    assert not s[VEL].any() and not s[RATE].any()
    # Equal thrusts: no moment. Their sum along the body z axis cancels gravity and d.
    np.testing.assert_allclose(a, a[0], rtol=1e-12)
    phi, theta, yaw = s[ANG]
    body_z = Rotation.from_euler("ZYX", [yaw, theta, phi]).as_matrix()[:, 2]
    weight = np.array([0.0, 0.0, -params.m * params.g])
    np.testing.assert_allclose(a.sum() * body_z + weight + np.array(d), 0.0, atol=1e-9)
    # So the model, pushed by d, stays where it is.
    f = make_dynamics(params, disturbance=True)
    np.testing.assert_allclose(np.asarray(f(s, np.r_[a, d])).ravel(), 0.0, atol=1e-9)


def test_without_an_estimate_it_is_the_plain_target():
    ref = CorrectedTarget(TARGET, PARAMS)(1.0, TARGET, None)
    np.testing.assert_array_equal(ref.s, TARGET)
    assert ref.a is None
    # A zero estimate: the same target, hovering on the thrust of the model it was given.
    heavy = PARAMS.scaled(mass=1.5)
    ref = CorrectedTarget(TARGET, heavy)(1.0, TARGET, np.zeros(3))
    np.testing.assert_allclose(ref.s, TARGET, atol=1e-15)
    np.testing.assert_allclose(ref.a, hover_thrust(heavy), rtol=1e-12)


def test_a_downdraft_raises_the_thrust_and_a_side_wind_tilts_into_it():
    corrected = CorrectedTarget(hover_state(0.0, 0.0, 1.0), PARAMS)
    down = corrected(0.0, TARGET, np.array([0.0, 0.0, -2.0]))
    np.testing.assert_allclose(down.s[ANG], 0.0, atol=1e-15)  # level
    np.testing.assert_allclose(down.a.sum(), PARAMS.m * PARAMS.g + 2.0, rtol=1e-12)
    side = corrected(0.0, TARGET, np.array([0.0, 1.0, 0.0]))
    # The body z axis leans against the wind: the vehicle tilts towards -y.
    body_z = Rotation.from_euler("ZYX", side.s[ANG][::-1]).as_matrix()[:, 2]
    assert body_z[1] < -0.1


def test_an_estimate_that_lifts_the_vehicle_aims_at_the_plain_target():
    # d cancels gravity or more: no upright steady state; the plain target until it settles.
    lift = np.array([0.0, 0.0, 1.5 * PARAMS.m * PARAMS.g])
    ref = CorrectedTarget(TARGET, PARAMS)(0.0, TARGET, lift)
    np.testing.assert_array_equal(ref.s, TARGET)
    assert ref.a is None


def test_the_corrected_target_names_bad_input():
    with pytest.raises(ValueError, match=r"target must have shape \(12,\)"):
        CorrectedTarget(np.zeros(11))
    with pytest.raises(ValueError, match=r"d must have shape \(3,\), got \(2,\)"):
        CorrectedTarget(TARGET)(0.0, TARGET, np.zeros(2))


# ---------------------------------------------------------------------------------------------
# Hold
# ---------------------------------------------------------------------------------------------


class Recording:
    """An inner reference that records its calls and hands back its own StageReference."""

    def __init__(self) -> None:
        self.calls: list = []
        self.ref = StageReference(np.tile(TARGET, (3, 1)), np.full((2, 4), 2.5))
        self.path, self.status = "its path", "planned"

    def __call__(self, t, s, d=None):
        self.calls.append((t, s, d))
        return self.ref


@settings(max_examples=60, deadline=None)
@given(offset=st.tuples(*[st.floats(-2.0, 2.0)] * 3), radius=st.floats(0.1, 2.0))
def test_the_hold_weights_apply_inside_the_radius_only(offset, radius):
    inner = Recording()
    hold = Hold(inner, TARGET, radius=radius)
    s = TARGET.copy()
    s[POS] += offset
    d = np.array([0.1, 0.0, 0.0])
    distance = np.linalg.norm(s[POS] - TARGET[POS])
    assume(abs(distance - radius) > 1e-9)  # on the radius itself rounding decides
    ref = hold(1.5, s, d)
    # The inner reference is asked as it would be without the hold, and its references kept.
    (call,) = inner.calls
    assert call[0] == 1.5 and call[1] is s and call[2] is d
    assert ref.s is inner.ref.s and ref.a is inner.ref.a
    inside = distance < radius
    assert ref.weights is (HOLD_WEIGHTS if inside else None)


def test_the_hold_switches_at_the_radius_on_the_position_alone():
    hold = Hold(Target(TARGET), TARGET, radius=0.5)
    s = TARGET.copy()
    s[VEL] = (3.0, 0.0, 0.0)  # a fast pass through the target still holds: position only
    assert hold(0.0, s).weights is HOLD_WEIGHTS
    s[POS] = TARGET[POS] + (0.0, 0.0, 0.5)  # 0.5 m away: on the radius is outside
    assert hold(0.0, s).weights is None
    s[POS] = TARGET[POS] + (0.0, 0.0, 0.499)
    assert hold(0.0, s).weights is HOLD_WEIGHTS


def test_the_hold_takes_its_own_weights_and_shows_the_inner_path():
    stiff = Weights(q_diag=(900.0,) * 12, r_diag=(1.0,) * 4, qf_diag=(9000.0,) * 12)
    inner = Recording()
    hold = Hold(inner, TARGET, weights=stiff)
    assert hold(0.0, TARGET).weights is stiff
    assert hold.path == inner.path and hold.status == inner.status
    plain = Hold(Target(TARGET), TARGET)
    assert plain.path is None and plain.status == "off"


def test_the_hold_weights_hold_position_stiffer_than_the_default_weights():
    # Holding against gusts: the position weighs more than in the default config, terminally
    # and along the horizon, and the thrusts are cheaper.
    default = Weights()
    assert min(HOLD_WEIGHTS.q_diag[POS]) > max(default.q_diag[POS])
    assert min(HOLD_WEIGHTS.qf_diag[POS]) > max(default.qf_diag[POS])
    assert max(HOLD_WEIGHTS.r_diag) < min(default.r_diag)


@pytest.mark.parametrize(
    ("kwargs", "pattern"),
    [
        ({"radius": 0.0}, r"radius must be > 0, got 0\.0"),
        ({"radius": float("nan")}, r"radius must be finite, got nan"),
        ({"weights": (1.0,) * 12}, r"weights must be a Weights, got tuple"),
        ({"target": np.zeros(4)}, r"target must have shape \(12,\), got \(4,\)"),
    ],
)
def test_the_hold_names_bad_input(kwargs, pattern):
    args = {"inner": Target(TARGET), "target": TARGET, **kwargs}
    with pytest.raises(ValueError, match=pattern):
        Hold(**args)


def test_the_fast_loop_holds_with_its_own_stiffer_weights_and_10_hz_with_the_courses():
    from quadlab import presets
    from quadlab.references import FAST_HOLD_WEIGHTS, HOLD_WEIGHTS, hold_weights

    assert presets.full_stack("two-pillars").reference.weights is HOLD_WEIGHTS
    assert presets.full_stack("two-pillars", preset="fast").reference.weights is FAST_HOLD_WEIGHTS
    assert hold_weights(0.1) is HOLD_WEIGHTS and hold_weights(0.02) is FAST_HOLD_WEIGHTS
    with pytest.raises(ValueError, match="control_period must be > 0"):
        hold_weights(0.0)
