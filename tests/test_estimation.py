"""Disturbance estimation: the augmented model, the EKF, the MHE and the steady-state target."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from quadlab.dynamics import PSI, VEL, hover_state, hover_thrust, make_dynamics
from quadlab.estimation import (
    EKF,
    MHE,
    EstimatorTuning,
    augmented_model,
    make_estimator,
    steady_target,
)
from quadlab.params import QuadParams
from quadlab.simulate import Plant, Wind, make_plant_step

DT = 0.1


def fly_open_loop(plant: Plant, seconds: float, noise_std=0.0, seed=0):
    """Hover thrust held on the plant: the measurements (K, 12) and the controls (K, 4)."""
    step, plant_steps = make_plant_step(plant), plant.steps_per_sample(DT)
    rng = np.random.default_rng(seed)
    a = np.full(4, hover_thrust(QuadParams()))
    s = hover_state(0.0, 0.0, 2.0)
    ys, t = [], 0.0
    for _ in range(round(seconds / DT)):
        ys.append(s + noise_std * rng.standard_normal(12))
        for _ in range(plant_steps):
            force = plant.disturbance(np.array([t]))[0]
            s = np.asarray(step(s, np.concatenate([a, force]))).ravel()
            t += plant.dt_plant
    return np.array(ys), np.tile(a, (len(ys), 1))


def run(estimator, ys, controls):
    """Feed every measurement; the last estimate, and the disturbance estimates (K, 3)."""
    est = estimator.update(ys[0])
    history = [est.d]
    for y, a in zip(ys[1:], controls[:-1], strict=True):
        est = estimator.update(y, a)
        history.append(est.d)
    return est, np.array(history)


def test_augmented_jacobian_matches_finite_differences():
    model = augmented_model(QuadParams(), DT)
    rng = np.random.default_rng(3)
    z = np.concatenate([hover_state(1, 2, 3) + 0.1 * rng.standard_normal(12), [0.3, -0.2, 0.1]])
    a = hover_thrust() + 0.2 * rng.standard_normal(4)
    A = np.asarray(model(z, a)[1])
    h = 1e-6
    fd = np.column_stack([
        (np.asarray(model(z + h * e, a)[0]) - np.asarray(model(z - h * e, a)[0])).ravel() / (2 * h)
        for e in np.eye(15)
    ])
    np.testing.assert_allclose(A, fd, atol=1e-6, rtol=1e-6)
    # d is a random walk: its rows are the identity.
    np.testing.assert_array_equal(A[12:], np.hstack([np.zeros((3, 12)), np.eye(3)]))


def test_disturbance_enters_velocity_as_force_over_mass():
    model = augmented_model(QuadParams(), DT)
    s = hover_state(0, 0, 1)
    a = np.full(4, hover_thrust())
    d = np.array([0.5, -0.25, 0.1])
    z_next = np.asarray(model(np.concatenate([s, d]), a)[0]).ravel()
    np.testing.assert_allclose(z_next[VEL], d / QuadParams().m * DT, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("force", [(1.0, 0.0, 0.0), (-0.7, 0.7, 0.0), (0.0, -1.0, 0.3)])
def test_ekf_converges_to_a_constant_force(force):
    plant = Plant(wind=Wind(mean=force))
    ys, controls = fly_open_loop(plant, 2.0)
    _, history = run(EKF(QuadParams(), DT), ys, controls)
    # Without noise it locks on within a few samples.
    np.testing.assert_allclose(history[5:], np.tile(force, (len(history) - 5, 1)), atol=3e-3)
    # With notebook 08's noise each estimate scatters, but it is unbiased.
    noisy, controls = fly_open_loop(plant, 4.0, noise_std=np.repeat([0.01, 0.01, 0.05, 0.05], 3))
    _, history = run(EKF(QuadParams(), DT), noisy, controls)
    np.testing.assert_allclose(history[10:].mean(axis=0), force, atol=0.05)


@pytest.mark.parametrize("mass", [0.7, 1.2, 1.4])
def test_ekf_sees_a_mass_error_as_a_vertical_force(mass):
    # Hover thrust of the nominal model on a plant of mass m' gives the model an apparent
    # force d_z = m (4 a_h / m' - g) = m g (1 / mass - 1).
    p = QuadParams()
    ys, controls = fly_open_loop(Plant(params=p.scaled(mass=mass)), 2.0)
    est, _ = run(EKF(p, DT), ys, controls)
    expected = p.m * p.g * (1.0 / mass - 1.0)
    np.testing.assert_allclose(est.d, [0.0, 0.0, expected], atol=0.02)


def test_ekf_covariance_stays_symmetric_positive_definite():
    ys, controls = fly_open_loop(Plant(wind=Wind(mean=(0.5, 0, 0))), 2.0, noise_std=0.02)
    est, _ = run(EKF(QuadParams(), DT), ys, controls)
    np.testing.assert_allclose(est.cov, est.cov.T, atol=1e-12)
    assert np.all(np.linalg.eigvalsh(est.cov) > 0)


def test_mhe_converges_to_the_same_force_as_the_ekf():
    force = (0.6, -0.4, 0.0)
    ys, controls = fly_open_loop(Plant(wind=Wind(mean=force)), 2.5, noise_std=0.01)
    ekf, _ = run(EKF(QuadParams(), DT), ys, controls)
    mhe, _ = run(MHE(QuadParams(), DT, horizon=8), ys, controls)
    np.testing.assert_allclose(mhe.d, force, atol=0.08)
    np.testing.assert_allclose(mhe.d, ekf.d, atol=0.08)


@pytest.mark.parametrize("kind", ["ekf", "mhe"])
def test_reset_forgets_the_estimate_and_project_clips_it(kind):
    force = (0.8, 0.0, -0.5)
    ys, controls = fly_open_loop(Plant(wind=Wind(mean=force)), 1.5)
    estimator = make_estimator(kind, QuadParams(), DT, EstimatorTuning())
    est, _ = run(estimator, ys, controls)
    assert est.d[0] > 0.5 and est.d[2] < -0.3
    # The floor's projection: only a downward d_z survives, and the next update starts there.
    d = estimator.project([0.0, 0.0, -np.inf], [0.0, 0.0, 0.0])
    np.testing.assert_allclose(d, [0.0, 0.0, est.d[2]], atol=1e-3)
    # A new flight: even with a control given, the first update is the measurement and d = 0.
    estimator.reset()
    fresh = estimator.update(ys[3], controls[2])
    np.testing.assert_array_equal(fresh.s, ys[3])
    np.testing.assert_array_equal(fresh.d, 0.0)


def test_make_estimator_by_name():
    assert make_estimator(None) is None
    assert isinstance(make_estimator("ekf"), EKF)
    with pytest.raises(ValueError, match="estimator must be one of 'ekf', 'mhe', got 'kalman'"):
        make_estimator("kalman")


@settings(max_examples=40, deadline=None)
@given(
    dx=st.floats(-2.0, 2.0),
    dy=st.floats(-2.0, 2.0),
    dz=st.floats(-2.0, 2.0),
    psi=st.floats(-3.0, 3.0),
    mass=st.floats(0.5, 2.0),
)
def test_steady_target_is_an_equilibrium_under_d(dx, dy, dz, psi, mass):
    p = QuadParams().scaled(mass=mass)
    d = np.array([dx, dy, dz])
    target = hover_state(1.0, -2.0, 3.0, psi)
    s_ref, a_ref = steady_target(target, d, p)
    f = make_dynamics(p, disturbance=True)
    sdot = np.asarray(f(s_ref, np.concatenate([a_ref, d]))).ravel()
    np.testing.assert_allclose(sdot, 0.0, atol=1e-9)
    np.testing.assert_array_equal(s_ref[:3], target[:3])
    assert s_ref[PSI] == psi
    np.testing.assert_allclose(a_ref, np.linalg.norm([dx, dy, p.m * p.g - dz]) / 4)


def test_steady_target_without_force_is_hover():
    s_ref, a_ref = steady_target(hover_state(1, 2, 3), np.zeros(3))
    np.testing.assert_array_equal(s_ref, hover_state(1, 2, 3))
    np.testing.assert_allclose(a_ref, hover_thrust())


@pytest.mark.parametrize(
    ("call", "pattern"),
    [
        (lambda: steady_target(hover_state(), [0, 0, 10.0]), r"d = \[0.0, 0.0, 10.0\] N lifts"),
        (lambda: steady_target(hover_state(), [0, np.nan, 0]), "d must be finite"),
        (lambda: steady_target(np.zeros(11), [0, 0, 0]), r"target must have shape \(12,\)"),
        (lambda: EKF(dt=-0.1), "EKF.dt must be > 0, got -0.1"),
        (lambda: EKF().update(np.zeros(3)), r"y must have shape \(12,\)"),
        (lambda: EstimatorTuning(disturbance_std=0.0), "disturbance_std must be > 0"),
        (lambda: EstimatorTuning(state_std=(1.0,) * 11), r"state_std must have shape \(12,\)"),
        (lambda: MHE(horizon=0), "MHE.horizon must be >= 1, got 0"),
    ],
)
def test_bad_input_names_the_field(call, pattern):
    with pytest.raises(ValueError, match=pattern):
        call()
