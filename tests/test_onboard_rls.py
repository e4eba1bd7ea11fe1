"""Recursive least squares (thesis eq. 4.4-4.9) against batch least squares and filterpy."""

import math

import numpy as np
import pytest
from filterpy.kalman import KalmanFilter

from onboard.estimation.rls import RecursiveLeastSquares, ScalarRLS

THETA_TRUE = np.array([0.7, -1.3, 2.1])


def regression_data(n_samples=400, seed=1, noise=0.05, theta=THETA_TRUE):
    rng = np.random.default_rng(seed)
    phi = rng.normal(size=(n_samples, len(theta)))
    y = phi @ theta + noise * rng.normal(size=n_samples)
    return phi, y


def weighted_batch(phi, y, theta0, P0, R, lam):
    """argmin sum lam^(N-j) (y_j - phi_j theta)^2 / R + lam^N (theta-theta0)' P0^-1 (theta-theta0)."""
    n = len(y)
    w = lam ** np.arange(n - 1, -1, -1)
    info = lam**n * np.linalg.inv(P0) + (phi.T * w) @ phi / R
    rhs = lam**n * np.linalg.inv(P0) @ theta0 + (phi.T * w) @ y / R
    return np.linalg.solve(info, rhs), np.linalg.inv(info)


def run(rls, phi, y):
    for f, v in zip(phi, y):
        assert rls.update(list(f), float(v))
    return np.array(rls.theta), np.array(rls.P)


def test_without_forgetting_equals_batch_least_squares_with_prior():
    # GIVEN noisy linear data and a prior theta0, P0
    phi, y = regression_data()
    theta0 = np.array([0.0, 0.5, -0.5])
    P0 = np.diag([2.0, 0.5, 1.0])
    R = 0.05**2
    # WHEN the recursion runs through the data with lambda = 1
    theta, P = run(RecursiveLeastSquares(3, theta0, P0, R), phi, y)
    # THEN it equals the weighted batch solution with the prior as extra rows (numpy lstsq)
    prior_rows = np.linalg.cholesky(np.linalg.inv(P0)).T
    a = np.vstack([phi / math.sqrt(R), prior_rows])
    b = np.concatenate([y / math.sqrt(R), prior_rows @ theta0])
    theta_lstsq = np.linalg.lstsq(a, b, rcond=None)[0]
    np.testing.assert_allclose(theta, theta_lstsq, rtol=0, atol=1e-9)
    np.testing.assert_allclose(P, np.linalg.inv(a.T @ a), rtol=1e-7, atol=1e-12)


def test_with_forgetting_equals_exponentially_weighted_batch():
    phi, y = regression_data(300, seed=2)
    theta0 = np.zeros(3)
    P0 = np.eye(3) * 10.0
    R, lam = 0.01, 0.98
    theta, P = run(RecursiveLeastSquares(3, theta0, P0, R, forgetting=lam), phi, y)
    theta_ref, P_ref = weighted_batch(phi, y, theta0, P0, R, lam)
    np.testing.assert_allclose(theta, theta_ref, rtol=0, atol=1e-9)
    np.testing.assert_allclose(P, P_ref, rtol=1e-7, atol=1e-12)


def test_scalar_rls_equals_weighted_batch():
    rng = np.random.default_rng(4)
    phi = rng.uniform(1.0, 4.0, size=500)
    y = 0.3 * phi + 0.01 * rng.normal(size=500)
    for lam in (1.0, 0.995):
        rls = ScalarRLS(1.0, 1.0, 1e-3, forgetting=lam)
        for f, v in zip(phi, y):
            assert rls.update(float(f), float(v))
        theta_ref, P_ref = weighted_batch(phi[:, None], y, np.array([1.0]), np.eye(1), 1e-3, lam)
        assert rls.theta == pytest.approx(theta_ref[0], abs=1e-9)
        assert rls.P == pytest.approx(P_ref[0, 0], rel=1e-7)


def test_scalar_and_vector_versions_agree():
    rng = np.random.default_rng(9)
    scalar = ScalarRLS(0.5, 2.0, 0.1, forgetting=0.99)
    vector = RecursiveLeastSquares(1, [0.5], 2.0, 0.1, forgetting=0.99)
    for _ in range(300):
        f, v = rng.normal(), rng.normal()
        assert scalar.update(f, v) and vector.update([f], v)
    assert scalar.theta == pytest.approx(vector.theta[0], rel=1e-12)
    assert scalar.P == pytest.approx(vector.P[0][0], rel=1e-10)


@pytest.mark.parametrize("lam", [1.0, 0.97])
def test_matches_filterpy_kalman_filter_for_constant_parameters(lam):
    # GIVEN filterpy's Kalman filter for a constant state (F = I, Q = 0), H = phi^T, and its
    # fading memory alpha^2 = 1/lambda (the prior covariance inflated by 1/lambda per step)
    phi, y = regression_data(250, seed=3)
    R = 0.05**2
    kf = KalmanFilter(dim_x=3, dim_z=1)
    kf.x = np.zeros((3, 1))
    kf.P = np.eye(3) * 5.0
    kf.F = np.eye(3)
    kf.Q = np.zeros((3, 3))
    kf.R = np.array([[R]])
    kf.alpha = math.sqrt(1.0 / lam)
    rls = RecursiveLeastSquares(3, np.zeros(3), 5.0, R, forgetting=lam)
    for f, v in zip(phi, y):
        kf.predict()
        kf.update(np.array([[v]]), H=f.reshape(1, 3))
        assert rls.update(list(f), float(v))
    # THEN the estimates and covariances coincide
    np.testing.assert_allclose(rls.theta, kf.x.ravel(), rtol=0, atol=1e-9)
    np.testing.assert_allclose(rls.P, kf.P, rtol=1e-6, atol=1e-12)


def test_forgetting_tracks_a_step_change():
    rng = np.random.default_rng(6)
    new_theta = np.array([1.5, 0.2, -0.4])
    rls_forget = RecursiveLeastSquares(3, np.zeros(3), 1.0, 1e-2, forgetting=0.98)
    rls_plain = RecursiveLeastSquares(3, np.zeros(3), 1.0, 1e-2)
    for k in range(1000):
        theta = THETA_TRUE if k < 500 else new_theta
        f = rng.normal(size=3)
        v = f @ theta + 0.05 * rng.normal()
        rls_forget.update(list(f), float(v))
        rls_plain.update(list(f), float(v))
        if k == 499:
            np.testing.assert_allclose(rls_forget.theta, THETA_TRUE, atol=0.05)
    np.testing.assert_allclose(rls_forget.theta, new_theta, atol=0.05)
    # the estimator without forgetting stays between the two parameter sets
    assert np.max(np.abs(np.array(rls_plain.theta) - new_theta)) > 0.3


@pytest.mark.parametrize(
    "phi,y",
    [
        ([float("nan"), 1.0, 0.0], 1.0),
        ([1.0, float("inf"), 0.0], 1.0),
        ([1.0, 0.0, 0.0], float("nan")),
        ([1.0, 0.0, 0.0], float("-inf")),
        ([1e200, 1e200, 0.0], 1.0),  # innovation variance overflows: not finite
    ],
)
def test_bad_samples_are_rejected_without_state_change(phi, y):
    rls = RecursiveLeastSquares(3, [0.1, 0.2, 0.3], 1.0, 1e-2, forgetting=0.99)
    rls.update([1.0, 2.0, 3.0], 1.0)
    theta, P, count = rls.theta, rls.P, rls.n_updates
    assert rls.update(phi, y) is False
    assert rls.theta == theta and rls.P == P and rls.n_updates == count


@pytest.mark.parametrize("phi,y", [(float("nan"), 1.0), (1.0, float("inf")), (1e200, 1.0)])
def test_scalar_bad_samples_are_rejected_without_state_change(phi, y):
    rls = ScalarRLS(1.0, 1.0, 1e-3, forgetting=0.999)
    rls.update(2.0, 1.0)
    before = (rls.theta, rls.P, rls.n_updates)
    assert rls.update(phi, y) is False
    assert (rls.theta, rls.P, rls.n_updates) == before


def test_covariance_stays_bounded_without_excitation():
    # GIVEN forgetting and a zero regressor for 100 000 steps: P would grow as lambda^-k, past the
    # largest float (1.8e308) after 70 600 steps; it reaches p_max after 688
    scalar = ScalarRLS(1.0, 1.0, 1e-3, forgetting=0.99, p_max=1e3)
    for _ in range(100_000):
        scalar.update(0.0, 0.0)
    assert scalar.P == 1e3 and scalar.theta == 1.0
    vector = RecursiveLeastSquares(2, [0.0, 0.0], [[1.0, 0.3], [0.3, 2.0]], 1e-3, forgetting=0.99, p_max=1e3)
    for _ in range(100_000):
        vector.update((0.0, 0.0), 0.0)
    # THEN the state is a fixed point of the update: one more step leaves it exactly as it is, so
    # it stays so for every later step
    before = (scalar.theta, scalar.P, list(vector.theta), [list(row) for row in vector.P])
    scalar.update(0.0, 0.0)
    vector.update((0.0, 0.0), 0.0)
    assert (scalar.theta, scalar.P, list(vector.theta), [list(row) for row in vector.P]) == before
    P = np.array(vector.P)
    assert np.max(np.diag(P)) == pytest.approx(1e3)
    assert np.all(np.linalg.eigvalsh(P) > 0.0) and np.allclose(P, P.T)
    # the correlation is kept by the scaling
    assert P[0, 1] / math.sqrt(P[0, 0] * P[1, 1]) == pytest.approx(0.3 / math.sqrt(2.0))


def test_covariance_stays_above_floor_with_rich_excitation():
    rng = np.random.default_rng(8)
    scalar = ScalarRLS(0.0, 1.0, 1e-6, p_min=1e-6)
    vector = RecursiveLeastSquares(2, [0.0, 0.0], 1.0, 1e-6, p_min=1e-6)
    for _ in range(20_000):
        f = rng.normal(size=2) * 10.0
        scalar.update(float(f[0]), 0.0)
        vector.update(list(f), 0.0)
    assert scalar.P == 1e-6
    assert min(vector.P[0][0], vector.P[1][1]) >= 1e-6


def test_reset_restores_or_replaces_the_prior():
    rls = RecursiveLeastSquares(2, [1.0, 2.0], 3.0, 0.1)
    rls.update([1.0, 1.0], 10.0)
    rls.reset()
    assert rls.theta == [1.0, 2.0] and rls.P == [[3.0, 0.0], [0.0, 3.0]] and rls.n_updates == 0
    rls.reset(theta0=[0.0, 0.0], P0=[1.0, 2.0])
    assert rls.theta == [0.0, 0.0] and rls.P == [[1.0, 0.0], [0.0, 2.0]]
    scalar = ScalarRLS(1.0, 1.0, 0.1)
    scalar.update(1.0, 5.0)
    scalar.reset()
    assert (scalar.theta, scalar.P) == (1.0, 1.0)
    scalar.reset(2.0, 0.5)
    assert (scalar.theta, scalar.P) == (2.0, 0.5)


def test_invalid_construction_is_refused():
    with pytest.raises(ValueError):
        RecursiveLeastSquares(2, [0.0], 1.0, 0.1)
    with pytest.raises(ValueError):
        RecursiveLeastSquares(2, [0.0, 0.0], [[1.0, 2.0], [2.0, 1.0]], 0.1)  # not positive definite
    with pytest.raises(ValueError):
        RecursiveLeastSquares(2, [0.0, 0.0], 1.0, 0.0)
    with pytest.raises(ValueError):
        ScalarRLS(0.0, 1.0, 0.1, forgetting=1.5)
    with pytest.raises(ValueError):
        ScalarRLS(0.0, -1.0, 0.1)
