"""Disturbance estimation: the augmented model, the EKF, the MHE and the steady-state target."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from quadlab.dynamics import (
    ANG,
    POS,
    PSI,
    RATE,
    THETA,
    VEL,
    hover_state,
    hover_thrust,
    make_dynamics,
)
from quadlab.estimation import (
    EKF,
    MHE,
    EstimatorTuning,
    augmented_model,
    kalman_correct,
    make_estimator,
    measured_states,
    measurement_matrix,
    steady_target,
    window_cost,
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


# -- partial measurements ----------------------------------------------------------------------

POS_ATT = (POS, ANG)  # a position fix and an attitude estimate, no velocity, no rates
ROWS = [0, 1, 2, 3, 4, 5]


def test_measured_states_and_the_measurement_matrix():
    assert measured_states() == tuple(range(12))
    assert measured_states(POS_ATT) == tuple(ROWS)
    assert measured_states([ANG, 0]) == (0, 3, 4, 5)
    H = measurement_matrix(POS_ATT)
    assert H.shape == (6, 15)
    z = np.arange(15.0)
    np.testing.assert_array_equal(H @ z, z[ROWS])
    np.testing.assert_array_equal(measurement_matrix(), np.hstack([np.eye(12), np.zeros((12, 3))]))


@pytest.mark.parametrize(
    ("measured", "pattern"),
    [((), "at least one"), ((POS, 2), "distinct"), ((12,), "distinct"), (("x",), "indices"),
     ((True,), "indices")],
)
def test_measured_states_refuses_bad_choices(measured, pattern):
    with pytest.raises(ValueError, match=pattern):
        measured_states(measured)
    with pytest.raises(ValueError, match=pattern):
        EKF(measured=measured)


def test_kalman_correct_is_the_textbook_update():
    rng = np.random.default_rng(5)
    L = rng.normal(size=(15, 15))
    P = L @ L.T + np.eye(15)
    z, H = rng.normal(size=15), measurement_matrix(POS_ATT)
    R = np.diag(rng.uniform(0.1, 1.0, 6))
    y = H @ z + rng.normal(size=6)
    K = P @ H.T @ np.linalg.inv(H @ P @ H.T + R)
    z_post, P_post = kalman_correct(z, P, y, H, R)
    np.testing.assert_allclose(z_post, z + K @ (y - H @ z), rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(P_post, (np.eye(15) - K @ H) @ P, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(P_post, P_post.T, rtol=0, atol=1e-14)


def test_a_partial_ekf_update_against_an_independent_kalman_step():
    ekf = EKF(QuadParams(), DT, measured=POS_ATT)
    rng = np.random.default_rng(0)
    y0 = hover_state(0.0, 0.0, 2.0) + 0.01 * rng.standard_normal(12)
    first = ekf.update(y0)
    # Only the measured rows are read; the rest (and d) start at 0.
    np.testing.assert_array_equal(first.s[ROWS], y0[ROWS])
    np.testing.assert_array_equal(first.s[6:], 0.0)
    a = np.full(4, hover_thrust()) + 0.05
    y1 = hover_state(0.01, -0.02, 2.03) + 0.01 * rng.standard_normal(12)
    # By hand: the prediction through the model and a finite-difference Jacobian, the
    # correction with the rows that are measured.
    model = augmented_model(QuadParams(), DT)
    z0, P0 = np.concatenate([first.s, first.d]), first.cov
    z_pred = np.asarray(model(z0, a)[0]).ravel()
    h = 1e-6
    A = np.column_stack([(np.asarray(model(z0 + h * e, a)[0]) - np.asarray(model(z0 - h * e, a)[0])
                          ).ravel() / (2 * h) for e in np.eye(15)])
    P_pred = A @ P0 @ A.T + EstimatorTuning().process_covariance()
    H = np.eye(15)[ROWS]
    R = np.diag(np.square(np.asarray(EstimatorTuning().measurement_std)[ROWS]))
    K = P_pred @ H.T @ np.linalg.inv(H @ P_pred @ H.T + R)
    z_want = z_pred + K @ (y1[ROWS] - z_pred[ROWS])
    got = ekf.update(y1, a)
    np.testing.assert_allclose(np.concatenate([got.s, got.d]), z_want, atol=1e-6)
    np.testing.assert_allclose(got.cov, (np.eye(15) - K @ H) @ P_pred, atol=1e-6)


@pytest.mark.parametrize("kind", ["ekf", "mhe"])
def test_a_partial_estimator_never_reads_the_unmeasured_rows(kind):
    ys, controls = fly_open_loop(Plant(wind=Wind(mean=(0.5, 0.0, 0.0))), 1.5, noise_std=0.01)
    garbage = ys.copy()
    garbage[:, 6:] = np.random.default_rng(1).normal(0, 5.0, garbage[:, 6:].shape)
    cls = EKF if kind == "ekf" else MHE
    kwargs = {} if kind == "ekf" else {"horizon": 5}
    a, _ = run(cls(QuadParams(), DT, measured=POS_ATT, **kwargs), ys, controls)
    b, _ = run(cls(QuadParams(), DT, measured=POS_ATT, **kwargs), garbage, controls)
    np.testing.assert_array_equal(a.s, b.s)
    np.testing.assert_array_equal(a.d, b.d)


def test_position_and_attitude_see_the_velocity_and_the_force():
    force = (0.6, -0.3, 0.2)
    plant = Plant(wind=Wind(mean=force))
    ys, controls = fly_open_loop(plant, 4.0, noise_std=np.repeat([0.01, 0.01, 0.05, 0.05], 3))
    truth, _ = fly_open_loop(plant, 4.0)
    est = EKF(QuadParams(), DT, measured=POS_ATT)
    est.update(ys[0])
    d_hat, v_err = [], []
    for k in range(1, len(ys)):
        e = est.update(ys[k], controls[k - 1])
        d_hat.append(e.d)
        v_err.append(e.s[VEL] - truth[k][VEL])
    d_hat, v_err = np.array(d_hat), np.array(v_err)
    np.testing.assert_allclose(d_hat[15:].mean(axis=0), force, atol=0.06)
    # The velocity, never measured, is estimated better than by differencing the positions.
    differenced = np.diff(ys[:, POS], axis=0) / DT - truth[1:, VEL]
    rms = np.sqrt(np.mean(v_err[15:] ** 2))
    assert rms < 0.1 and rms < 0.7 * np.sqrt(np.mean(differenced[15:] ** 2))


def hover_jacobian() -> np.ndarray:
    model = augmented_model(QuadParams(), DT)
    z = np.concatenate([hover_state(0.0, 0.0, 2.0), np.zeros(3)])
    return np.asarray(model(z, np.full(4, hover_thrust()))[1])


def observability_rank(measured) -> int:
    A, C = hover_jacobian(), measurement_matrix(measured)
    return int(np.linalg.matrix_rank(np.vstack([C @ np.linalg.matrix_power(A, k)
                                                for k in range(15)])))


def test_the_rank_test_tells_which_sensors_see_the_force():
    assert observability_rank(None) == 15
    assert observability_rank(POS_ATT) == 15
    # Position, velocity and heading: the plain model is observable, the augmented one is not.
    gps = (POS, VEL, PSI)
    A, C = hover_jacobian(), measurement_matrix(gps)
    plain = np.vstack([C[:, :12] @ np.linalg.matrix_power(A[:12, :12], k) for k in range(12)])
    assert np.linalg.matrix_rank(plain) == 12
    assert observability_rank(gps) == 13
    # The lost directions: a tilt and the horizontal force that accelerates the vehicle alike.
    obs = np.vstack([C @ np.linalg.matrix_power(A, k) for k in range(15)])
    null = np.linalg.svd(obs)[2][13:]
    weight = np.abs(null).sum(axis=0)
    assert set(np.flatnonzero(weight > 1e-6)) == {3, 4, 12, 13}  # phi, theta, d_x, d_y
    # No force: attitude and rates alone see neither position nor velocity.
    assert observability_rank((ANG, RATE)) == 6


def test_an_unobservable_force_is_not_learnt():
    # With the attitude unmeasured, a pitch and a force along x move what is measured alike.
    # A still vehicle under a force along x, a nearly constant d: the filter that sees the
    # attitude learns d; the blind one keeps a large uncertainty along the lost direction
    # and settles on a wrong tilt.
    force = (0.5, 0.0, 0.0)
    noise = np.repeat([0.01, 0.01, 0.05, 0.05], 3)
    ys, controls = fly_open_loop(Plant(wind=Wind(mean=force)), 3.0, noise_std=noise)
    tuning = EstimatorTuning(disturbance_std=1e-3)
    blind, _ = run(EKF(QuadParams(), DT, tuning, measured=(POS, VEL, PSI)), ys, controls)
    seeing, _ = run(EKF(QuadParams(), DT, tuning, measured=POS_ATT), ys, controls)
    A, C = hover_jacobian(), measurement_matrix((POS, VEL, PSI))
    obs = np.vstack([C @ np.linalg.matrix_power(A, k) for k in range(15)])
    lost = np.linalg.svd(obs)[2][-2:]  # the two directions the blind sensor never sees
    spread = {k: np.sqrt(np.linalg.eigvalsh(lost @ e.cov @ lost.T).max())
              for k, e in (("blind", blind), ("seeing", seeing))}
    assert spread["blind"] > 4 * spread["seeing"]
    np.testing.assert_allclose(seeing.d, force, atol=0.02)
    assert abs(seeing.s[THETA]) < 0.01 < abs(blind.s[THETA])


def test_mhe_with_partial_measurements_agrees_with_the_ekf():
    force = (0.6, -0.4, 0.0)
    ys, controls = fly_open_loop(Plant(wind=Wind(mean=force)), 2.5, noise_std=0.01)
    _, ekf_d = run(EKF(QuadParams(), DT, measured=POS_ATT), ys, controls)
    _, mhe_d = run(MHE(QuadParams(), DT, horizon=8, measured=POS_ATT), ys, controls)
    np.testing.assert_allclose(mhe_d[10:], ekf_d[10:], atol=0.02)
    np.testing.assert_allclose(mhe_d[10:].mean(axis=0), force, atol=0.1)


def test_the_mhe_minimises_window_cost():
    rng = np.random.default_rng(3)
    mhe = MHE(QuadParams(), DT, horizon=3, measured=POS_ATT)
    Z = np.concatenate([hover_state(0, 0, 1), np.zeros(3)]) + 0.05 * rng.standard_normal((4, 15))
    Y = Z[:, ROWS] + 0.01 * rng.standard_normal((4, 6))
    A = hover_thrust() + 0.1 * rng.standard_normal((3, 4))
    z_bar = Z[0] + 0.01 * rng.standard_normal(15)
    f = mhe.solver.get_function("nlp_f")
    nlp = float(f(mhe.layout.pack(Z), mhe.layout.pack_params(Y, A, z_bar))[0])
    assert mhe.cost(Z, Y, A, z_bar) == pytest.approx(nlp, rel=1e-12)
    model = augmented_model(QuadParams(), DT)
    t = mhe.tuning
    R = np.diag(np.square(np.asarray(t.measurement_std)[ROWS]))
    by_hand = window_cost(Z, Y, A, z_bar, lambda z, a: np.asarray(model(z, a)[0]).ravel(),
                          np.eye(15)[ROWS], t.initial_covariance(), R, t.process_covariance())
    assert by_hand == pytest.approx(nlp, rel=1e-12)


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
