"""Composite adaptation (thesis sec. 5.3.5, eq. 5.73, fig. 5.12): the torque regression, the
instrumental-variable estimator against batch solutions and RLS, the sign of the composite term,
and the transient against plain MRAC on the rotational plant with actuator lag and noise."""

import math
import random

import numpy as np
import pytest

from onboard.estimation.angular_accel import AngularAccelerationKF
from onboard.control.composite import CompositeMRAC
from onboard.estimation.recursive_iv import RecursiveIV, torque_regressor
from onboard.modes.calibration_manoeuvre import TEST_STAND
from onboard.control.mrac import RateMRAC
from onboard.control.projection import BoxProjection
from onboard.estimation.rls import RecursiveLeastSquares
from test_onboard_modifications import FastPlant
from test_onboard_mrac import J_HUMMINGBIRD, stand_rates


def _tensor(theta):
    jxx, jyy, jzz, jyz, jxz, jxy = theta
    return np.array([[jxx, jxy, jxz], [jxy, jyy, jyz], [jxz, jyz, jzz]])


@pytest.mark.parametrize("n", [3, 6])
def test_torque_regressor_is_eulers_equation(n):
    rng = np.random.default_rng(0)
    for _ in range(50):
        w, a = rng.normal(size=3), rng.normal(size=3)
        theta = rng.normal(size=n)
        J = _tensor(theta) if n == 6 else np.diag(theta)
        expected = J @ a + np.cross(w, J @ w)
        got = np.array(torque_regressor(*w, *a, n_params=n)) @ theta
        assert np.allclose(got, expected, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("n", [3, 6])
def test_recursive_iv_equals_the_batch_iv_solution_with_its_prior(n):
    rng = np.random.default_rng(1)
    P0, R = 1e-2, 1e-3
    theta0 = rng.normal(size=n)
    truth = rng.normal(size=n)
    iv = RecursiveIV(n, theta0, P0, R)
    A = np.eye(n) / P0                        # prior information
    b = A @ theta0
    for _ in range(200):
        phi = rng.normal(size=n)
        z = phi + 0.3 * rng.normal(size=n)    # an instrument correlated with phi
        y = phi @ truth + 0.01 * rng.normal()
        assert iv.update(list(phi), list(z), float(y))
        A += np.outer(z, phi) / R
        b += z * y / R
    assert np.allclose(iv.theta, np.linalg.solve(A, b), rtol=1e-9, atol=1e-12)
    assert np.allclose(np.array(iv.P), np.linalg.inv(A), rtol=1e-7, atol=1e-15)


@pytest.mark.parametrize("n", [3, 6])
def test_recursive_iv_with_the_regressor_as_instrument_is_rls(n):
    rng = np.random.default_rng(2)
    iv = RecursiveIV(n, [0.0] * n, 1.0, 1e-2, forgetting=0.99)
    rls = RecursiveLeastSquares(n, [0.0] * n, 1.0, 1e-2, forgetting=0.99)
    for _ in range(300):
        phi = list(rng.normal(size=n))
        y = float(np.dot(phi, np.arange(1.0, n + 1.0)) + 0.1 * rng.normal())
        iv.update(phi, phi, y)
        rls.update(phi, y)
    assert np.allclose(iv.theta, rls.theta, rtol=1e-9)
    assert not iv.update([1.0] + [0.0] * (n - 1), [1.0] + [0.0] * (n - 1), float("nan"))


def test_composite_term_converges_to_theta_and_the_printed_sign_would_diverge():
    ctrl = RateMRAC(inertia0=(1e-3, 1e-3, 1e-3), actuator_tau=0.0)
    comp = CompositeMRAC(ctrl, gamma_rls=5.0, rls_p0=1e-4, confidence=1e4, settle_time=0.0)  # pull at once
    comp.rls._theta = [5e-3, 6e-3, 9e-3]
    est = list(ctrl.estimate)
    for _ in range(1000):
        est = comp._modify(est, [0.0, 0.0, 0.0], 0.0, 0.0, 0.0, 1e-3)
    for j, th in zip(est, [5e-3, 6e-3, 9e-3]):
        assert j == pytest.approx(th + (1e-3 - th) * math.exp(-5.0), rel=1e-12)
    # eq. 5.73 as printed, J_hat' = +Gamma_RLS (J_hat - theta): the distance to theta grows
    j = 1e-3
    for _ in range(1000):
        j += 5.0 * (j - 5e-3) * 1e-3
    assert abs(j - 5e-3) > 100 * abs(1e-3 - 5e-3)


def _run(kind, k_gain=0.1, gamma=0.1, noise=0.005, lag=0.05, torque_noise=1e-3, gamma_rls=20.0,
         estimator="iv", seed=3, modification=None, torque_every=1):
    """TEST_STAND on the harness; same inputs and noise for both controllers (fig. 5.12).
    Returns (true tracking RMS per axis, measured-error RMS per axis, estimate, theta)."""
    mrac = RateMRAC(k_gain=k_gain, gamma=gamma, ref_tau=0.1, actuator_tau=lag, inertia0=(0.0, 0.0, 0.0))
    if kind == "composite":
        ctrl = CompositeMRAC(mrac, gamma_rls=gamma_rls, rls_p0=1e-4, rls_r=2e-6, estimator=estimator,
                             kf=AngularAccelerationKF(r_meas=max(noise, 1e-3) ** 2, q_accel=300.0, lag=20),
                             modification=modification)
    else:
        ctrl = mrac
        mrac.modification = modification
    plant = FastPlant(J_HUMMINGBIRD, lag=lag, noise=noise, seed=seed)
    torque_rng = random.Random(seed + 100)
    rates = stand_rates(TEST_STAND)
    dt = 1e-3
    n = int(TEST_STAND.duration / dt)
    true_sq = [0.0, 0.0, 0.0]
    meas_sq = [0.0, 0.0, 0.0]
    for k in range(n):
        d = rates(k * dt)
        p, q, r = plant.gyro()
        if kind == "composite" and k % torque_every == 0:
            # torque from the rotor speeds (here: the lagged torque the plant applies, plus noise)
            ctrl.observe_torque(*(x + torque_rng.gauss(0.0, torque_noise) for x in plant.torque))
        plant.step(ctrl.update(d[0], d[1], d[2], p, q, r, dt, True), dt)
        for i in range(3):
            true_sq[i] += (plant.w[i] - ctrl.model_rate[i]) ** 2
            meas_sq[i] += ctrl.error[i] ** 2
    theta = ctrl.theta if kind == "composite" else None
    return ([math.sqrt(s / n) for s in true_sq], [math.sqrt(s / n) for s in meas_sq], list(ctrl.estimate), theta)


def test_composite_adaptation_tracks_better_than_mrac_with_the_same_inputs_and_noise():
    # GIVEN K = Gamma = 0.1 (slow tracking-error learning), the thesis's 0.05 s motor lag (modelled by
    #       the law), 0.005 rad/s gyro noise, 1e-3 Nm noise on the measured torque
    mrac_true, mrac_meas, mrac_est, _ = _run("mrac")
    comp_true, comp_meas, comp_est, theta = _run("composite")
    # THEN the worst-axis tracking RMS of composite adaptation is at most 0.6 of MRAC's (thesis fig. 5.12),
    #      measured both against the true rates and as the gyro-measured error the law sees
    assert max(comp_true) <= 0.6 * max(mrac_true)
    assert max(comp_meas) <= 0.6 * max(mrac_meas)
    # and the instrumental-variable estimate of the inertia is within 1 %
    for th, true in zip(theta, J_HUMMINGBIRD):
        assert th == pytest.approx(true, rel=0.01)
    for est, true in zip(comp_est, J_HUMMINGBIRD):
        assert est == pytest.approx(true, rel=0.01)


def test_composite_helps_with_noisier_gyros_too():
    mrac_true, _, _, _ = _run("mrac", noise=0.02)
    comp_true, _, _, theta = _run("composite", noise=0.02)
    assert max(comp_true) <= 0.6 * max(mrac_true)
    for th, true in zip(theta, J_HUMMINGBIRD):
        assert th == pytest.approx(true, rel=0.01)


def test_ordinary_rls_on_the_filtered_acceleration_is_biased_low_and_iv_is_not():
    # errors in variables: the noise of w_dot_hat shrinks the least-squares estimate towards zero
    _, _, _, rls_theta = _run("composite", noise=0.02, estimator="rls", gamma_rls=0.0)
    _, _, _, iv_theta = _run("composite", noise=0.02, estimator="iv", gamma_rls=0.0)
    assert all(th < 0.97 * true for th, true in zip(rls_theta, J_HUMMINGBIRD))
    assert all(th == pytest.approx(true, rel=0.01) for th, true in zip(iv_theta, J_HUMMINGBIRD))


def test_composite_has_the_rate_mrac_interface_and_respects_adapt():
    mrac = RateMRAC(inertia0=(1e-3, 1e-3, 1e-3), actuator_tau=0.05)
    comp = CompositeMRAC(mrac)
    for name in ("estimate", "error", "model_rate", "ref_rate", "torque", "reference", "gamma", "k_gain"):
        assert getattr(comp, name) is getattr(mrac, name)
    for _ in range(500):
        comp.observe_torque(1e-3, -1e-3, 2e-3)
        comp.update(1.0, -1.0, 0.5, 0.1, 0.0, 0.0, 1e-3, adapt=False)
    assert comp.estimate == [1e-3, 1e-3, 1e-3]
    assert comp.theta == [1e-3, 1e-3, 1e-3] and comp.rls_updates == 0
    comp.set_estimate([2e-3, 2e-3, 3e-3])
    assert comp.theta == [2e-3, 2e-3, 3e-3]


def test_composite_with_projection_keeps_the_estimate_in_the_box():
    box = BoxProjection([4e-3, 4e-3, 7e-3], [6e-3, 6e-3, 1e-2])
    _, _, est, theta = _run("composite", modification=box)
    assert all(lo <= v <= hi for v, lo, hi in zip(est, box.lo, box.hi))
    for v, true in zip(est, J_HUMMINGBIRD):
        assert v == pytest.approx(true, rel=0.02)


def test_a_slower_rotor_speed_stream_keeps_the_regression_aligned():
    # ESC_STATUS at a quarter of the gyro rate: only those samples regress, at the right instant
    _, _, _, theta = _run("composite", noise=0.005, torque_every=4, gamma_rls=0.0)
    for th, true in zip(theta, J_HUMMINGBIRD):
        assert th == pytest.approx(true, rel=0.01)


def test_six_parameter_composite_learns_the_products_vehicle_with_lag_and_noise():
    # the products vehicle (sim/vehicles/hummingbird_products.toml), rich three-axis excitation,
    # 0.05 s motor lag, 0.02 rad/s gyro noise, 1e-3 Nm torque noise
    from test_onboard_mrac import RotationalPlant

    truth = (5.6e-3, 5.6e-3, 8.9e-3, -1.0e-3, 1.0e-3, 0.8e-3)
    mrac = RateMRAC(k_gain=1.0, gamma=0.2, ref_tau=0.1, actuator_tau=0.05, n_params=6, inertia0=(4e-3, 4e-3, 6e-3))
    comp = CompositeMRAC(mrac, gamma_rls=5.0, rls_p0=1e-4, rls_r=2e-6,
                         kf=AngularAccelerationKF(r_meas=4e-4, q_accel=300.0, lag=20))
    plant = RotationalPlant(_tensor(truth), lag=0.05, noise=0.02, seed=1)
    rng = random.Random(5)
    dt = 1e-3
    for k in range(int(12.0 / dt)):
        t = k * dt
        d = (math.sin(2.1 * t) + 0.5 * math.sin(5.3 * t), math.sin(3.7 * t + 1.0), 0.8 * math.sin(1.3 * t + 2.0))
        p, q, r = plant.gyro()
        comp.observe_torque(*(float(x) + rng.gauss(0.0, 1e-3) for x in plant.torque))
        plant.step(comp.update(d[0], d[1], d[2], p, q, r, dt, True), dt)
        assert all(math.isfinite(x) for x in comp.estimate)
    for est, th, true in zip(comp.estimate, comp.theta, truth):
        assert abs(th - true) < 0.02 * truth[2]
        assert abs(est - true) < 0.05 * truth[2]
