"""Excitation monitor (thesis sec. 5.2, eq. 5.37-5.38), drift and bursting monitor (sec. 5.3.4),
torque bound (eq. 5.39-5.51) and the angular-acceleration Kalman filter (eq. 5.56-5.72)."""

import math

import numpy as np
import pytest
from filterpy.kalman import KalmanFilter

from onboard.airframe import Airframe, geometry_rotors
from onboard.control.allocation import Allocator
from onboard.estimation.angular_accel import AngularAccelerationKF, discrete_model
from onboard.estimation.drift_monitor import FLAG_ADAPTATION_FROZEN, FLAG_BURSTING, FLAG_DRIFT, DriftMonitor
from onboard.modes.calibration_manoeuvre import TEST_STAND
from onboard.estimation.excitation_monitor import ExcitationMonitor, information_matrix, regressor_w, sigma_min
from onboard.control.mrac import RateMRAC
from onboard.estimation.torque_bound import TorqueBound, TorqueCapacity, reference_bounds, torque_bound
from test_onboard_modifications import FastPlant, fly, yaw_square
from test_onboard_mrac import J_HUMMINGBIRD, RotationalPlant, stand_rates


def _skew(w):
    p, q, r = w
    return np.array([[0, -r, q], [r, 0, -p], [-q, p, 0]])


def _T(w, n):
    p, q, r = w
    if n == 3:
        return np.diag([p, q, r])
    return np.array([[p, 0, 0, 0, r, q], [0, q, 0, r, 0, p], [0, 0, r, q, p, 0]])   # eq. 5.4


# ----------------------------------------------------------------------------- excitation monitor
@pytest.mark.parametrize("n", [3, 6])
def test_w_is_eq_5_37(n):
    rng = np.random.default_rng(0)
    for _ in range(50):
        w, a = rng.normal(size=3), rng.normal(size=3)
        expected = _skew(w) @ _T(w, n) + _T(a, n)
        assert np.allclose(np.array(regressor_w(*w, *a, n_params=n)), expected, rtol=1e-14, atol=1e-14)


def test_sigma_min_is_the_root_of_the_smallest_eigenvalue_of_the_information():
    rng = np.random.default_rng(1)
    samples = [tuple(rng.normal(size=6)) for _ in range(40)]
    for n in (3, 6):
        lam = np.linalg.eigvalsh(information_matrix(samples, n))
        assert sigma_min(samples, n) == pytest.approx(math.sqrt(lam[0]), rel=1e-9)


def _samples(duration, dt, fn):
    out = []
    for k in range(int(round(duration / dt))):
        t = k * dt
        w = fn(t)
        h = 1e-6
        a = [(x - y) / h for x, y in zip(fn(t + h), w)]
        out.append((*w, *a))
    return out


def test_incremental_window_equals_the_batch_information_matrix():
    dt = 1e-3
    fn = lambda t: (math.sin(2.0 * t), 0.5 * math.sin(3.1 * t + 1), 0.8 * math.cos(1.3 * t))  # noqa: E731
    samples = _samples(12.0, dt, fn)
    for n in (3, 6):
        mon = ExcitationMonitor(n_params=n, window=5.0, block=0.1, full=True)
        for s in samples:
            mon.update(*s, [1.0] * n, dt)
        # the window: the last 50 completed blocks plus the open block (empty here: 12 s = 120 blocks)
        window = samples[-5000:]
        expected = information_matrix(window, n, dt)
        assert np.allclose(np.array(mon.information()), expected, rtol=1e-9)
        assert mon.window_time() == pytest.approx(5.0, rel=1e-9)
        diag = np.sqrt(np.diag(expected) / 5.0)
        assert np.allclose(mon.excitation, diag, rtol=1e-9)
        lean = ExcitationMonitor(n_params=n, window=5.0, block=0.1)
        for s in samples:
            lean.update(*s, [1.0] * n, dt)
        assert np.allclose(lean.excitation, diag, rtol=1e-9)


def test_a_single_axis_manoeuvre_excites_only_its_axis_and_is_not_pe_for_six_parameters():
    dt = 1e-3
    only_yaw = _samples(6.0, dt, lambda t: (0.0, 0.0, math.sin(math.pi * t)))
    mon = ExcitationMonitor(n_params=3, threshold=0.5)
    for s in only_yaw:
        mon.update(*s, [1.0, 1.0, 1.0], dt)
    assert mon.excited == [False, False, True]
    assert mon.excitation[2] == pytest.approx(math.pi / math.sqrt(2.0), rel=0.02)   # RMS of pi cos(pi t)
    assert mon.excited_mask == 4
    # the products Jyz, Jxz need rates on two axes: a yaw-only reference leaves the 6-parameter problem singular
    rich = _samples(6.0, dt, lambda t: (math.sin(2.1 * t), math.sin(3.7 * t + 1), 0.8 * math.sin(1.3 * t + 2)))
    assert sigma_min(only_yaw[::10], 6) < 1e-9
    assert sigma_min(rich[::10], 6) > 0.1


def test_convergence_needs_excitation_then_the_band_for_the_hold_time():
    mon = ExcitationMonitor(n_params=3, threshold=0.5, band=0.02, hold=3.0)
    dt = 1e-2
    est = [5e-3, 5e-3, 9e-3]
    # 10 s without excitation, the estimate constant: never converged (no information)
    for _ in range(1000):
        mon.update(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, est, dt)
    assert mon.converged == [False, False, False] and mon.converged_estimate == [None, None, None]
    # yaw excited, estimate constant: converged 3 s after the excitation started
    t = 0.0
    first = None
    while t < 6.0:
        mon.update(0.0, 0.0, math.sin(math.pi * t), 0.0, 0.0, math.pi * math.cos(math.pi * t), est, dt)
        if mon.converged[2] and first is None:
            first = t
        t += dt
    assert first is not None and 2.9 < first < 3.6
    assert mon.converged == [False, False, True]
    assert mon.converged_mask == 4
    assert mon.converged_estimate[2] == 9e-3
    # the estimate leaves the 2 % band: no longer converged, the last converged value is kept
    mon.update(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, [5e-3, 5e-3, 9.3e-3], dt)
    assert not mon.converged[2]
    assert mon.converged_estimate[2] == 9e-3


def test_calibration_manoeuvre_converges_every_axis_near_the_truth():
    ctrl = RateMRAC(k_gain=1.0, gamma=1.0, ref_tau=0.1, actuator_tau=0.0)
    plant = RotationalPlant(J_HUMMINGBIRD)
    mon = ExcitationMonitor(n_params=3, threshold=0.5, hold=2.0)
    rates = stand_rates(TEST_STAND)
    dt = 1e-3
    for k in range(int(TEST_STAND.duration / dt)):
        d = rates(k * dt)
        p, q, r = plant.gyro()
        plant.step(ctrl.update(d[0], d[1], d[2], p, q, r, dt, True), dt)
        ref = ctrl.reference
        mon.update(*ctrl.ref_rate, ref.accel_x, ref.accel_y, ref.accel_z, ctrl.estimate, dt)
    assert all(mon.ever_converged)
    for conv, true in zip(mon.converged_estimate, J_HUMMINGBIRD):
        assert conv == pytest.approx(true, rel=0.03)


# ----------------------------------------------------------------------------- drift monitor
def _feed(mon, n, dt, est_fn, err_fn, excited_fn, conv_fn, t0=0.0):
    t = t0
    for _ in range(n):
        e = err_fn(t)
        if mon.update(est_fn(t), e, 0.0, 0.0, excited_fn(t), conv_fn(t), dt):
            return t
        t += dt
    return None


def test_an_estimate_moving_without_excitation_is_drift():
    mon = DriftMonitor(n_params=3, drift_band=0.05)
    dt = 1e-2
    # Jxx creeps at 0.1 %/s while roll is not excited; Jzz moves a lot but is excited (legitimate)
    trip = _feed(mon, 20000, dt,
                 lambda t: [5e-3 * (1.0 + 1e-3 * t), 5e-3, 9e-3 * (1.0 + 0.1 * math.sin(t))],
                 lambda t: 0.01, lambda t: [False, False, True], lambda t: [None, None, None])
    assert trip == pytest.approx(50.0, abs=0.1)        # 5 % of 5e-3 after 50 s
    assert mon.flags == FLAG_DRIFT | FLAG_ADAPTATION_FROZEN
    assert mon.frozen and "Jxx" in mon.reason
    assert mon.restore_estimate[0] == 5e-3             # the value held while unexcited


def test_growing_tracking_error_after_convergence_is_bursting_caught_below_1_rad_s():
    mon = DriftMonitor(n_params=3)
    dt = 1e-3
    conv = [5.6e-3, 5.6e-3, 8.9e-3]
    # 100 s of good tracking (0.02 rad/s), then an exponential burst with a 5 s time constant
    err = lambda t: 0.02 if t < 100.0 else 0.02 * math.exp((t - 100.0) / 5.0)  # noqa: E731
    trip = _feed(mon, 200000, dt, lambda t: conv, err, lambda t: [False, False, False], lambda t: conv)
    assert trip is not None and err(trip) < 1.0
    assert mon.flags == FLAG_BURSTING | FLAG_ADAPTATION_FROZEN
    assert mon.restore_estimate == conv
    # a fast burst (0.1 s time constant) is still caught below 1 rad/s
    fast = DriftMonitor(n_params=3)
    err_fast = lambda t: 0.02 if t < 50.0 else 0.02 * math.exp((t - 50.0) / 0.1)  # noqa: E731
    trip = _feed(fast, 100000, dt, lambda t: conv, err_fast, lambda t: [False] * 3, lambda t: conv)
    assert trip is not None and err_fast(trip) < 1.0
    # a jump the 2 s envelope cannot follow is caught by the error limit (0.8 rad/s)
    jump = DriftMonitor(n_params=3)
    err_jump = lambda t: 0.02 if t < 50.0 else 0.02 + 0.5 * (t - 50.0) / 1e-3  # noqa: E731
    trip = _feed(jump, 100000, dt, lambda t: conv, err_jump, lambda t: [False] * 3, lambda t: conv)
    assert trip is not None and 0.8 < err_jump(trip) < 1.6 and "above 0.8" in jump.reason


def test_neither_a_decaying_learning_transient_nor_periodic_manoeuvre_transients_are_bursting():
    dt = 1e-3
    est = lambda t: [5e-3, 5e-3, 9e-3]  # noqa: E731
    # learning: 0.5 rad/s edges every 2 s that halve each time, no converged estimate yet
    mon = DriftMonitor(n_params=3)
    learn = lambda t: 0.5 * 0.5 ** int(t / 2.0) * math.exp(-(t % 2.0) / 0.1)  # noqa: E731
    assert _feed(mon, 40000, dt, est, learn, lambda t: [False, False, True], lambda t: [None] * 3) is None
    # periodic manoeuvre transients of constant size (0.3 rad/s peaks) after convergence
    mon = DriftMonitor(n_params=3)
    periodic = lambda t: 0.02 + 0.3 * math.exp(-(t % 2.0) / 0.1)  # noqa: E731
    assert _feed(mon, 120000, dt, est, periodic, lambda t: [False, False, True],
                 lambda t: [None, None, 9e-3]) is None
    assert mon.flags == 0


def test_unmodelled_actuator_lag_divergence_is_caught_before_1_rad_s_and_stopped():
    # GIVEN the thesis's bursting gains and manoeuvre (K = Gamma = 0.1, yaw square wave, gyro
    #       quantisation) and a 0.02 s actuator lag the law does not model (the thesis had no hedge):
    #       the excited Jzz drifts through zero and the yaw error grows edge by edge past 1 rad/s
    def run(monitored):
        ctrl = RateMRAC(k_gain=0.1, gamma=0.1, ref_tau=0.1, actuator_tau=0.0, inertia0=(0.0, 0.0, 0.0))
        plant = FastPlant(J_HUMMINGBIRD, lag=0.02, noise=0.002, quantization=0.01, seed=1)
        exc = ExcitationMonitor()
        mon = DriftMonitor()
        state = {"trip": None, "before": 0.0, "after": 0.0, "adapt": True}
        dt = 1e-3
        for k in range(int(30.0 / dt)):
            t = k * dt
            d = yaw_square(t)
            p, q, r = plant.gyro()
            plant.step(ctrl.update(d[0], d[1], d[2], p, q, r, dt, state["adapt"]), dt)
            ref = ctrl.reference
            exc.update(*ctrl.ref_rate, ref.accel_x, ref.accel_y, ref.accel_z, ctrl.estimate, dt)
            e = ctrl.error
            en = math.sqrt(e[0] ** 2 + e[1] ** 2 + e[2] ** 2)
            key = "before" if state["trip"] is None else "after"
            state[key] = max(state[key], en)
            if monitored and mon.update(ctrl.estimate, *e, exc.excited, exc.converged_estimate, dt):
                state["trip"] = t
                ctrl.set_estimate(mon.restore_estimate)
                state["adapt"] = False
        return state, mon

    plain, _ = run(False)
    assert plain["before"] > 1.4                       # the unmonitored law passes 1 rad/s
    watched, mon = run(True)
    # THEN the monitor trips before 1 rad/s, freezes, restores, and the error stays below 1 rad/s
    assert watched["trip"] is not None and watched["trip"] < 10.0
    assert watched["before"] < 1.0
    assert watched["after"] < 1.0
    assert mon.flags & FLAG_BURSTING and mon.flags & FLAG_ADAPTATION_FROZEN


def test_a_burst_with_nothing_known_good_restores_zero_not_the_estimate_that_burst():
    # GIVEN Jxx/Jyy split far apart while unexcited (|Jxx - Jyy| |r| > 2K: the roll-pitch loop is
    #       unstable) and a tracking error that was never small (0.15 rad/s, above the 0.1 floor)
    #       and grows after 6 s: no converged value, no snapshot that tracked well
    mon = DriftMonitor(n_params=3)
    dt = 1e-3
    split = [0.25, -0.25, 8.9e-3]
    err = lambda t: 0.15 if t < 6.0 else 0.15 * math.exp((t - 6.0) / 0.5)  # noqa: E731
    trip = _feed(mon, 20000, dt, lambda t: split, err, lambda t: [False, False, True], lambda t: [None] * 3)
    # THEN it trips as a burst below 1 rad/s and hands back zero (tau = -K e, passive), not the split
    assert trip is not None and err(trip) < 1.0
    assert mon.flags & FLAG_BURSTING
    assert mon.restore_estimate == [0.0, 0.0, 0.0]


def test_a_drift_trip_mid_learning_restores_the_prior_for_the_excited_axis():
    # GIVEN Jzz learning from its prior (excited, not converged yet) while Jxx creeps unexcited
    mon = DriftMonitor(n_params=3, drift_band=0.05)
    dt = 1e-2
    est = lambda t: [5e-3 * (1.0 + 1e-2 * t), 5e-3, 2e-3 + 1e-3 * t]  # noqa: E731
    #       with a tracking error (0.2 rad/s) above the floor all along: no snapshot tracked well
    trip = _feed(mon, 2000, dt, est, lambda t: 0.2, lambda t: [False, False, True], lambda t: [None] * 3)
    assert trip == pytest.approx(5.0, abs=0.05)
    # THEN Jxx goes back to its value before the drift and Jzz to the prior it started from, not to
    #      the half-learnt value of the moment
    assert mon.flags & FLAG_DRIFT
    assert mon.restore_estimate == [5e-3, 5e-3, 2e-3]


def test_release_unfreezes():
    mon = DriftMonitor()
    mon.update([1e-3] * 3, 2.0, 0.0, 0.0, [False] * 3, [1e-3] * 3, 10.0)  # armed after 10 s, 2 rad/s
    assert mon.frozen
    mon.release()
    assert not mon.frozen and mon.flags == 0 and mon.restore_estimate is None


# ----------------------------------------------------------------------------- torque bound
def test_bound_closed_forms_with_q_equal_gamma():
    m, m1b, m2b = torque_bound(m1=0.5, m2=4e-3, eta1=2.0, eta2=10.0, m_j=1.2e-2, sigma_j_sup=1e-2,
                               sigma_j_inf=5e-3, q_min=0.5, q_max=2.0, k_max=1.0, n_params=3)
    assert m1b == pytest.approx(math.sqrt(1e-2 * 0.25 / 5e-3 + 16e-6 / (0.5 * 5e-3)))
    assert m2b == pytest.approx(math.sqrt(1e-2 * 2.0 * 0.25 + 2.0 / 0.5 * 16e-6))
    assert m == pytest.approx(1.0 * m1b + ((m1b + 2.0) ** 2 + 10.0) * (m2b + 1.2e-2))
    m6, _, _ = torque_bound(0.5, 4e-3, 2.0, 10.0, 1.2e-2, 1e-2, 5e-3, 0.5, 2.0, 1.0, n_params=6)
    assert m6 == pytest.approx(m1b + math.sqrt(6) * (m1b + 2.0) ** 2 * (m2b + 1.2e-2) + math.sqrt(6) * (m2b + 1.2e-2) * 10.0)
    assert m6 > m


def test_the_bound_holds_along_a_closed_loop_run():
    # ideal actuators (the setting of the proof): ||tau(t)|| <= M computed at t = 0
    k, g = 1.0, 1.0
    ctrl = RateMRAC(k_gain=k, gamma=g, ref_tau=0.1, actuator_tau=0.0, inertia0=(2e-3, 2e-3, 4e-3))
    plant = RotationalPlant(J_HUMMINGBIRD)
    rates = stand_rates(TEST_STAND)
    dt = 1e-3
    # eta of the reference model's output (what the law tracks)
    ref_rates, ref_acc = [], []
    probe = RateMRAC(ref_tau=0.1, actuator_tau=0.0)
    for i in range(int(TEST_STAND.duration / dt)):
        d = rates(i * dt)
        probe.update(d[0], d[1], d[2], 0.0, 0.0, 0.0, dt, False)
        ref_rates.append(math.sqrt(sum(x * x for x in probe.ref_rate)))
        r = probe.reference
        ref_acc.append(math.sqrt(r.accel_x ** 2 + r.accel_y ** 2 + r.accel_z ** 2))
    bound = TorqueBound(k, g, j_lo=[4e-3, 4e-3, 6e-3], j_hi=[8e-3, 8e-3, 1.2e-2])
    m, _, m2b = bound.bound(0.0, ctrl.estimate, max(ref_rates), max(ref_acc))
    worst = 0.0
    for i in range(int(TEST_STAND.duration / dt)):
        d = rates(i * dt)
        p, q, r = plant.gyro()
        tau = ctrl.update(d[0], d[1], d[2], p, q, r, dt, True)
        plant.step(tau, dt)
        worst = max(worst, math.sqrt(sum(x * x for x in tau)))
    assert worst <= m
    assert m < 50 * worst   # conservative, but not absurdly so with a tight prior


def _quad():
    return Airframe(name="quad", kn=8.3929e-6, km=0.016, max_speed=1000.0, min_speed=100.0,
                    rotors=tuple(geometry_rotors("quad_plus", 0.17)))


def test_capacity_ball_is_what_the_allocator_delivers_unscaled():
    alloc = Allocator(_quad())
    cap = TorqueCapacity.from_allocator(alloc)
    thrust = 0.4 * alloc.max_thrust
    r = cap.ball(thrust)
    rng = np.random.default_rng(5)
    for _ in range(300):
        u = rng.normal(size=3)
        u /= np.linalg.norm(u)
        alloc.allocate(*(0.999 * r * u), thrust)
        assert not alloc.saturated
    # about a single axis the limit is larger than the ball, and exactly where the allocator saturates
    axes = cap.per_axis(thrust)
    for a in range(3):
        assert axes[a] >= r - 1e-12
        tau = [0.0, 0.0, 0.0]
        tau[a] = 0.999 * axes[a]
        alloc.allocate(*tau, thrust)
        assert not alloc.saturated
        tau[a] = 1.01 * axes[a]
        alloc.allocate(*tau, thrust)
        assert alloc.saturated


def test_would_saturate_is_reported_before_the_rotors_saturate():
    alloc = Allocator(_quad())
    cap = TorqueCapacity.from_allocator(alloc)
    thrust = 0.4 * alloc.max_thrust
    bound = TorqueBound(1.0, 1.0, j_lo=[5e-3, 5e-3, 8e-3], j_hi=[6e-3, 6e-3, 1e-2], capacity=cap)
    gentle = bound.check(0.0, [5.6e-3, 5.6e-3, 8.9e-3], eta1=1.0, eta2=3.0, thrust=thrust)
    assert not gentle.would_saturate and gentle.bound < gentle.available
    eta1, eta2 = reference_bounds(lambda t: (0.0, 0.0, 40.0 * math.sin(20.0 * t)), 1.0)
    assert eta2 == pytest.approx(800.0, rel=1e-3)
    violent = bound.check(0.0, [5.6e-3, 5.6e-3, 8.9e-3], eta1, eta2, thrust)
    assert violent.would_saturate and bound.last is violent
    assert violent.available_axes == cap.per_axis(thrust)


# ----------------------------------------------------------------------------- angular acceleration
def _filterpy(dt, R, qa, qr=0.0, p0=(1.0, 100.0)):
    F, Q = discrete_model(dt, qr, qa)
    kf = KalmanFilter(dim_x=2, dim_z=1)
    kf.F = np.array(F)
    kf.Q = np.array(Q)
    kf.H = np.array([[1.0, 0.0]])
    kf.R = np.array([[R]])
    kf.P = np.diag(p0)
    kf.x = np.zeros((2, 1))
    return kf


def _gyro_record(n, dt, noise, seed):
    rng = np.random.default_rng(seed)
    t = np.arange(n) * dt
    w = np.stack([np.sin(3 * t) + 0.5 * np.sin(11 * t), 0.3 * np.cos(5 * t), np.sin(1.7 * t)], axis=1)
    return w + rng.normal(0.0, noise, w.shape)


def test_causal_filter_matches_filterpy():
    dt, R, qa, qr = 1e-3, 0.02 ** 2, 1e3, 1e-4
    z = _gyro_record(3000, dt, 0.02, 2)
    ours = AngularAccelerationKF(R, qa, q_rate=qr)
    refs = [_filterpy(dt, R, qa, qr) for _ in range(3)]
    worst = 0.0
    for row in z:
        ours.update(*row, dt)
        for i, ref in enumerate(refs):
            ref.predict()
            ref.update(row[i])
            worst = max(worst, abs(ours.rate[i] - ref.x[0, 0]), abs(ours.accel[i] - ref.x[1, 0]))
    assert worst < 1e-9
    assert np.allclose([ours.P[0], ours.P[1], ours.P[2]], [refs[0].P[0, 0], refs[0].P[0, 1], refs[0].P[1, 1]],
                       rtol=1e-9)


def test_fixed_lag_smoother_equals_the_rts_smoother_at_lag_n():
    dt, R, qa, lag = 1e-3, 0.02 ** 2, 300.0, 15
    z = _gyro_record(600, dt, 0.02, 3)
    ours = AngularAccelerationKF(R, qa, lag=lag)
    ref = _filterpy(dt, R, qa)
    xs, ps, smoothed = [], [], []
    for row in z:
        ours.update(*row, dt)
        ref.predict()
        ref.update(row[0])
        xs.append(ref.x.copy())
        ps.append(ref.P.copy())
        smoothed.append((ours.smoothed_valid, ours.smoothed_rate[0], ours.smoothed_accel[0]))
    assert not smoothed[lag - 1][0] and smoothed[lag][0]
    for k in (lag, 100, 377, len(z) - 1):
        m, _, _, _ = ref.rts_smoother(np.array(xs[: k + 1]), np.array(ps[: k + 1]))
        assert smoothed[k][1] == pytest.approx(m[k - lag, 0, 0], abs=1e-9)
        assert smoothed[k][2] == pytest.approx(m[k - lag, 1, 0], abs=1e-9)


def test_smoother_removes_the_phase_lag_of_the_causal_estimate():
    dt, noise = 1e-3, 0.005
    t = np.arange(8000) * dt
    w = np.sin(2 * np.pi * t)
    acc = 2 * np.pi * np.cos(2 * np.pi * t)
    z = w + np.random.default_rng(4).normal(0, noise, len(t))
    lag = 40
    kf = AngularAccelerationKF(noise ** 2, 100.0, lag=lag)
    causal_err, smooth_err = [], []
    for k, zk in enumerate(z):
        kf.update(zk, 0.0, 0.0, dt)
        if k > 2000:
            causal_err.append(kf.accel[0] - acc[k])
            smooth_err.append(kf.smoothed_accel[0] - acc[k - lag])
    assert np.sqrt(np.mean(np.square(smooth_err))) < 0.5 * np.sqrt(np.mean(np.square(causal_err)))


def test_kalman_rejects_nan_samples():
    kf = AngularAccelerationKF(1e-4, 100.0)
    kf.update(0.1, 0.2, 0.3, 1e-3)
    before = (list(kf.rate), list(kf.accel), list(kf.P))
    assert not kf.update(float("nan"), 0.0, 0.0, 1e-3)
    assert (list(kf.rate), list(kf.accel), list(kf.P)) == before


# ---------------------------------------------------------------- the way back and "converged"

def test_a_frozen_monitor_releases_itself_on_a_new_excitation_while_tracking_well():
    from onboard.estimation.drift_monitor import DriftMonitor
    mon = DriftMonitor(3)
    est = [5.6e-3, 5.6e-3, 8.9e-3]
    dt = 0.004
    # GIVEN an armed monitor that trips on a drift of Jzz while yaw is not excited
    for _ in range(int(5.0 / dt)):
        mon.update(est, 0.01, 0.01, 0.01, [True, False, False], [None] * 3, dt)
    assert not mon.frozen
    assert mon.update([5.6e-3, 5.6e-3, 9.9e-3], 0.01, 0.01, 0.01, [True, False, False], [None] * 3, dt)
    assert mon.frozen
    # WHEN the same excitation goes on (no new window), it stays frozen
    for _ in range(int(2.0 / dt)):
        mon.update(est, 0.01, 0.01, 0.01, [True, False, False], [None] * 3, dt)
    assert mon.frozen
    # THEN a new excitation (pitch starts) with a small tracking error releases it
    mon.update(est, 0.01, 0.01, 0.01, [True, True, False], [None] * 3, dt)
    assert not mon.frozen and mon.resumed


def test_a_frozen_monitor_stays_frozen_while_the_error_is_large():
    from onboard.estimation.drift_monitor import DriftMonitor
    mon = DriftMonitor(3)
    est = [5.6e-3, 5.6e-3, 8.9e-3]
    dt = 0.004
    for _ in range(int(5.0 / dt)):
        mon.update(est, 0.01, 0.01, 0.01, [False] * 3, [None] * 3, dt)
    assert mon.update(est, 0.9, 0.0, 0.0, [False] * 3, [None] * 3, dt)  # above error_limit
    for k in range(int(3.0 / dt)):  # a new excitation, but the error is still 0.3 rad/s
        mon.update(est, 0.3, 0.0, 0.0, [k > 400, False, False], [None] * 3, dt)
    assert mon.frozen


def test_converged_needs_a_physical_estimate_and_no_freeze():
    from onboard.estimation.excitation_monitor import ExcitationMonitor
    dt = 0.001

    def run(estimate, suspended=False, j_max=1.0):
        mon = ExcitationMonitor(3, j_min=1e-5, j_max=j_max)
        mon.suspended = suspended
        for k in range(6000):
            t = k * dt
            mon.update(math.sin(6 * t), math.sin(5 * t), math.sin(4 * t),
                       6 * math.cos(6 * t), 5 * math.cos(5 * t), 4 * math.cos(4 * t), estimate, dt)
        return mon.converged_mask
    assert run([5.6e-3, 5.6e-3, 8.9e-3]) == 7
    assert run([0.0, 0.0, 0.0]) == 0                    # zero: not converged, however still
    assert run([5.6e-3, -1e-3, 8.9e-3]) == 5            # negative Jyy
    assert run([5.6e-3, 5.6e-3, 20e-3]) == 3            # Jzz > Jxx + Jyy
    assert run([5.6e-3, 5.6e-3, 8.9e-3], j_max=6e-3) == 3  # Jzz above ARC_J_MAX
    assert run([5.6e-3, 5.6e-3, 8.9e-3], suspended=True) == 0


def test_the_drift_floor_follows_the_vehicle_size():
    # the floor is the largest torque authority over 1400 rad/s^2: the Hummingbird keeps the
    # 1e-3 kg m^2 it had as a constant, a heavier airframe gets a proportionally larger one
    from tests.inproc import Flight
    small, large = Flight("hummingbird").core, Flight("hexa").core
    assert abs(small.drift.abs_floor / 1.0e-3 - 1.0) < 0.05
    assert large.drift.abs_floor > 1.5 * small.drift.abs_floor


def test_a_first_learning_transient_is_not_a_burst_but_the_error_limit_still_is():
    from onboard.estimation.drift_monitor import DriftMonitor
    # GIVEN 10 s of good tracking, then yaw excited for the first time with an error of 0.15 rad/s
    # (the missing feed-forward of an axis not learnt yet) and no converged yaw value
    mon = DriftMonitor(3)
    conv = [0.005, 0.005, None]
    est = [0.005, 0.005, 0.0]
    for _ in range(2500):
        assert not mon.update(est, 0.005, 0.005, 0.005, [False, False, False], conv, 0.004)
    tripped = False
    for k in range(1000):
        est[2] += 1e-6   # learning (excited: no drift)
        tripped = tripped or mon.update(est, 0.005, 0.005, 0.15, [False, False, True], conv, 0.004)
    # THEN no trip while the axis is learnt for the first time
    assert not tripped
    # AND once yaw has a converged value, the same rise is a burst
    mon2 = DriftMonitor(3)
    for _ in range(2500):
        mon2.update(est, 0.005, 0.005, 0.005, [False, False, False], [0.005, 0.005, 0.009], 0.004)
    assert any(mon2.update(est, 0.005, 0.005, 0.15, [False, False, True], [0.005, 0.005, 0.009], 0.004)
               for _ in range(1000))
    # AND an error above the limit trips even while learning
    mon3 = DriftMonitor(3)
    for _ in range(2500):
        mon3.update(est, 0.005, 0.005, 0.005, [False, False, False], conv, 0.004)
    assert mon3.update(est, 0.005, 0.005, 0.9, [False, False, True], conv, 0.004)
