"""Mass estimation (thesis ch. 6) against closed forms and simulated hover data."""

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from onboard.rotation import quaternion_from_euler, tilt_cosine
from onboard.estimation.mass_estimator import (
    MassEstimator,
    MassMode,
    calibrate_kn,
    thrust_from_speeds,
)

G = 9.80665
KN = 6.0e-6
MAX_SPEED = 900.0
DT = 0.001
MASS = 0.298  # thesis sec. 6.3, case I


def hover_samples(seconds, mass=MASS, seed=0, accel_sigma=0.1, speed_noise=0.005, tilt_sigma=0.05, kn=KN):
    """Rotor speeds, attitude and accelerometer of a multirotor hovering with small random motions.

    Yields (rotor_speeds, q, f_body, true_mass); mass may be a function of time.
    """
    rng = np.random.default_rng(seed)
    for k in range(int(round(seconds / DT))):
        t = k * DT
        m = mass(t) if callable(mass) else mass
        roll, pitch = rng.normal(scale=tilt_sigma, size=2)
        q = quaternion_from_euler(roll, pitch, 0.3)
        c = math.cos(roll) * math.cos(pitch)
        a_up = accel_sigma * rng.normal()
        thrust = m * (G + a_up) / c
        n0 = math.sqrt(thrust / (4.0 * kn))
        speeds = [n0 * (1.0 + speed_noise * rng.normal()) for _ in range(4)]
        f_body = (0.02 * rng.normal(), 0.02 * rng.normal(), -thrust / m + 0.02 * rng.normal())
        yield speeds, q, f_body, m


def settle_time(times, estimates, target, tol=0.01):
    """First time after which the estimate stays within tol of target (inf if never)."""
    inside = np.abs(np.asarray(estimates) / target - 1.0) <= tol
    if not inside[-1]:
        return math.inf
    outside = np.nonzero(~inside)[0]
    return times[0] if outside.size == 0 else times[outside[-1] + 1]


def run(est, samples, airborne=True):
    times, masses = [], []
    for k, (speeds, q, f, _m) in enumerate(samples):
        est.update(speeds, q, f, airborne)
        times.append((k + 1) * DT)
        masses.append(est.mass)
    return np.array(times), np.array(masses)


@pytest.mark.parametrize("mode", list(MassMode))
def test_hover_converges_within_one_percent_in_two_seconds(mode):
    # GIVEN the thesis's case I: m = 0.298 kg, theta0 = 1/(1 kg), P0 = 1, R = 1e-3, 1 kHz
    est = MassEstimator(KN, mode=mode, initial_mass=1.0, P0=1.0, R=1e-3)
    # WHEN it learns from noisy hover data
    times, masses = run(est, hover_samples(10.0))
    # THEN it is within 1 % of the mass in under 2 s and stays there
    assert settle_time(times, masses, MASS) < 2.0
    assert est.mass == pytest.approx(MASS, rel=0.01)
    assert est.converged
    assert est.is_plausible(4 * KN * MAX_SPEED**2)


def test_forgetting_reconverges_after_a_mass_step():
    # GIVEN a payload of 52 g picked up at t = 5 s and lambda = 0.999
    step_mass = 0.35
    est = MassEstimator(KN, mode=MassMode.HOVER, R=1e-3, forgetting=0.999)
    times, masses = run(est, hover_samples(12.0, mass=lambda t: MASS if t < 5.0 else step_mass, seed=1))
    before = masses[times < 5.0]
    assert before[-1] == pytest.approx(MASS, rel=0.01)
    # THEN it is back within 1 % of the new mass in under 3 s
    after = times >= 5.0
    assert settle_time(times[after], masses[after], step_mass) - 5.0 < 3.0
    # while without forgetting it is not
    plain = MassEstimator(KN, mode=MassMode.HOVER, R=1e-3)
    times_p, masses_p = run(plain, hover_samples(12.0, mass=lambda t: MASS if t < 5.0 else step_mass, seed=1))
    assert abs(masses_p[-1] / step_mass - 1.0) > 0.05


def test_general_mode_is_unbiased_in_vertical_manoeuvres_where_hover_mode_is_not():
    # GIVEN climbs and descents with vertical accelerations of sigma = 1.5 m/s^2
    sigma = 1.5
    results = {}
    for mode in MassMode:
        est = MassEstimator(KN, mode=mode, R=1e-3)
        run(est, hover_samples(20.0, accel_sigma=sigma, seed=2, speed_noise=0.0))
        results[mode] = est.mass
    # THEN eq. 6.7 (and the specific-force form) recover the mass
    assert results[MassMode.GENERAL] == pytest.approx(MASS, rel=0.002)
    assert results[MassMode.SPECIFIC_FORCE] == pytest.approx(MASS, rel=0.002)
    # AND the hover form shows the closed-form bias m (1 + sigma^2 / g^2) of y = g, Phi = m (g + a)
    assert results[MassMode.HOVER] == pytest.approx(MASS * (1.0 + sigma**2 / G**2), rel=0.004)


def test_general_measurement_is_upward_acceleration_plus_g():
    # GIVEN a world acceleration (NED) and an attitude, the accelerometer's specific force
    rng = np.random.default_rng(3)
    est = MassEstimator(KN, mode=MassMode.GENERAL)
    for _ in range(50):
        roll, pitch, yaw = rng.uniform(-0.8, 0.8), rng.uniform(-0.8, 0.8), rng.uniform(-3, 3)
        q = quaternion_from_euler(roll, pitch, yaw)
        rot = Rotation.from_quat([q[1], q[2], q[3], q[0]])  # body to NED, scalar last
        a_ned = rng.normal(size=3) * 3.0
        f_body = rot.inv().apply(a_ned - np.array([0.0, 0.0, G]))
        thrust = 5.0
        y, phi = est.measurement(thrust, q, tuple(f_body))
        # THEN y = z_ddot_up + g (eq. 6.7) and Phi = cos(phi) cos(theta) T
        assert y == pytest.approx(-a_ned[2] + G, abs=1e-12)
        assert phi == pytest.approx(math.cos(roll) * math.cos(pitch) * thrust, rel=1e-12)
        assert tilt_cosine(*q) == pytest.approx(rot.as_matrix()[2, 2], abs=1e-12)


def test_not_airborne_holds_the_estimate():
    est = MassEstimator(KN, initial_mass=1.0)
    run(est, hover_samples(0.5))
    theta, P, t = est.theta, est.P, est.learn_time
    # WHEN on the ground (thrust far below weight: a ground-contact sample would be wrong)
    for speeds, q, f, _m in hover_samples(1.0, mass=0.05):
        assert est.update(speeds, q, f, airborne=False) is False
    assert (est.theta, est.P, est.learn_time) == (theta, P, t)


def test_wrong_kn_by_a_million_is_flagged():
    # thesis sec. 6.3 case II: kn 1e6 too small makes the estimate drift away
    small = MassEstimator(KN * 1e-6, R=1e-3)
    run(small, hover_samples(4.0))
    max_thrust = 4 * small.kn * MAX_SPEED**2
    assert small.check_plausibility(max_thrust) is not None
    # every check fails on its own: the thrust-to-weight ratio is absurd ...
    assert max_thrust / (small.mass * G) < small.thrust_to_weight_min
    # ... the estimate is still moving ...
    assert small.drift > small.max_drift
    # ... and is below any multirotor's mass
    assert small.mass < small.mass_min
    # kn 1e6 too large: converges instantly, but to a mass of hundreds of tonnes
    large = MassEstimator(KN * 1e6, R=1e-3)
    run(large, hover_samples(4.0))
    reason = large.check_plausibility(4 * large.kn * MAX_SPEED**2)
    assert reason is not None and "outside" in reason
    # the right kn is plausible
    good = MassEstimator(KN, R=1e-3)
    run(good, hover_samples(4.0))
    assert good.check_plausibility(4 * KN * MAX_SPEED**2) is None


def test_plausibility_limits():
    est = MassEstimator(KN, initial_mass=1.0)
    weight = 1.0 * G
    assert est.is_plausible(2.0 * weight)
    assert not est.is_plausible(1.1 * weight)  # cannot climb
    assert not est.is_plausible(25.0 * weight)  # no multirotor is that strong
    est.reset(initial_mass=500.0)
    assert "outside" in est.check_plausibility(2.0 * 500.0 * G)


def test_drift_is_flagged_only_after_the_convergence_window():
    est = MassEstimator(KN * 1e-6, R=1e-3, convergence_time=2.0)
    for k, (speeds, q, f, _m) in enumerate(hover_samples(3.0)):
        est.update(speeds, q, f)
        if k == 1500:
            assert est.drift is not None and est.drift > est.max_drift
            assert est.check_plausibility(1e9) is None or "drifting" not in est.check_plausibility(1e9)
    assert not est.converged


def test_mass_variance_is_the_delta_method_and_matches_monte_carlo():
    # GIVEN many independent runs on the same thrust data with accelerometer noise only
    sigma_f = 0.3
    estimates, variances = [], []
    thrust = MASS * G
    for seed in range(300):
        rng = np.random.default_rng(100 + seed)
        est = MassEstimator(KN, mode=MassMode.SPECIFIC_FORCE, R=sigma_f**2, P0=1.0)
        for _ in range(200):
            est.update_thrust(thrust, None, (0.0, 0.0, -thrust / MASS + sigma_f * rng.normal()))
        estimates.append(est.mass)
        variances.append(est.variance)
        assert est.variance == pytest.approx(est.P / est.theta**4, rel=1e-12)
    # THEN the reported variance of m is the spread of m across runs
    assert np.var(estimates) == pytest.approx(np.mean(variances), rel=0.2)


def test_reset_and_rejected_samples():
    est = MassEstimator(KN, initial_mass=1.0)
    run(est, hover_samples(1.0))
    assert est.mass == pytest.approx(MASS, rel=0.02)
    est.reset()
    assert est.mass == 1.0 and est.P == 1.0 and est.learn_time == 0.0 and est.drift is None
    est.reset(initial_mass=0.5, P0=0.1)
    assert est.mass == 0.5 and est.P == 0.1
    theta = est.theta
    # NaN speeds, upside-down attitude, missing sensor for the mode: nothing learnt
    assert not est.update([float("nan")] * 4, (1.0, 0.0, 0.0, 0.0))
    assert not est.update([400.0] * 4, (0.0, 1.0, 0.0, 0.0))
    assert not est.update([400.0] * 4, None)
    assert not MassEstimator(KN, mode=MassMode.GENERAL).update([400.0] * 4, (1.0, 0.0, 0.0, 0.0), None)
    assert est.theta == theta


def test_thrust_from_speeds_is_eq_6_2():
    assert thrust_from_speeds(KN, [100.0, 200.0, 300.0, 400.0]) == pytest.approx(KN * 300000.0)


def test_calibrate_kn_recovers_the_thrust_coefficient():
    # GIVEN hover samples (sum n^2, tilt cosine) of a vehicle with known mass (eq. 6.13)
    samples = []
    for speeds, q, _f, _m in hover_samples(5.0, seed=4, speed_noise=0.0):
        samples.append((sum(n * n for n in speeds), tilt_cosine(*q)))
    # THEN kn comes back (the zero-mean vertical accelerations average out)
    assert calibrate_kn(samples, MASS, g=G) == pytest.approx(KN, rel=2e-3)
    # and the level, steady case is exactly eq. 6.13
    s2 = MASS * G / KN
    assert calibrate_kn([(s2, 1.0)] * 3, MASS, g=G) == pytest.approx(KN, rel=1e-12)


def test_calibrate_kn_refuses_bad_input():
    with pytest.raises(ValueError, match="no samples"):
        calibrate_kn([], 1.0)
    with pytest.raises(ValueError, match="sample 1"):
        calibrate_kn([(1e5, 1.0), (float("nan"), 1.0)], 1.0)
    with pytest.raises(ValueError, match="mass"):
        calibrate_kn([(1e5, 1.0)], 0.0)
