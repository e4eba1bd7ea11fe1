"""High-level attitude/yaw/altitude hold: quaternion error law, NED thrust feed-forward."""

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from onboard.control.altitude_hold import AltitudeHold, ramp_altitude
from onboard.control.attitude_hold import AttitudeHold, advance_yaw, quaternion_error
from onboard.rotation import quaternion_from_euler, tilt_cosine, yaw_from_quaternion

G = 9.80665


def to_scipy(q):
    return Rotation.from_quat([q[1], q[2], q[3], q[0]])


def from_scipy(rot):
    x, y, z, w = rot.as_quat()
    return (w, x, y, z)


def test_quaternion_from_euler_is_zyx_and_yaw_round_trips():
    rng = np.random.default_rng(0)
    for _ in range(50):
        roll, pitch, yaw = rng.uniform(-1.2, 1.2), rng.uniform(-1.2, 1.2), rng.uniform(-3.1, 3.1)
        q = quaternion_from_euler(roll, pitch, yaw)
        ref = Rotation.from_euler("ZYX", [yaw, pitch, roll])
        np.testing.assert_allclose(to_scipy(q).as_matrix(), ref.as_matrix(), atol=1e-12)
        assert yaw_from_quaternion(*q) == pytest.approx(yaw, abs=1e-12)
        assert tilt_cosine(*q) == pytest.approx(math.cos(roll) * math.cos(pitch), abs=1e-12)


def test_error_is_the_body_frame_rotation_from_current_to_desired():
    rng = np.random.default_rng(1)
    for _ in range(50):
        q = from_scipy(Rotation.random(random_state=rng))
        delta = Rotation.from_rotvec(rng.normal(size=3) * 0.5)
        q_sp = from_scipy(to_scipy(q) * delta)  # desired = current, then rotate about body axes
        e = quaternion_error(q, q_sp)
        # THEN q_e is delta (up to sign)
        np.testing.assert_allclose(to_scipy(e).as_rotvec(), delta.as_rotvec(), atol=1e-9)


def test_rate_command_is_gain_times_twice_error_vector():
    hold = AttitudeHold((4.0, 5.0, 2.0))
    q = quaternion_from_euler(0.1, -0.2, 0.5)
    angle = 0.3
    for axis, gain in zip(np.eye(3), (4.0, 5.0, 2.0)):
        q_sp = from_scipy(to_scipy(q) * Rotation.from_rotvec(axis * angle))
        w = hold.update(q, q_sp)
        np.testing.assert_allclose(w, axis * gain * 2.0 * math.sin(angle / 2.0), atol=1e-12)


def test_sign_of_w_picks_the_short_way_round():
    hold = AttitudeHold(3.0)
    q = (1.0, 0.0, 0.0, 0.0)
    q_sp = quaternion_from_euler(0.0, 0.0, math.radians(350.0))  # = -10 deg
    w = hold.update(q, q_sp)
    w_neg = hold.update(q, tuple(-v for v in q_sp))  # the same attitude
    assert w == pytest.approx(w_neg)
    assert w[2] == pytest.approx(-3.0 * 2.0 * math.sin(math.radians(5.0)))


def test_yaw_hold_turns_towards_the_heading_setpoint():
    hold = AttitudeHold((5.0, 5.0, 2.0))
    q = quaternion_from_euler(0.0, 0.0, 0.0)
    # NED heading +0.4 rad (clockwise seen from above) needs a positive body z rate in FRD
    p, q_rate, r = hold.update(q, quaternion_from_euler(0.0, 0.0, 0.4))
    assert r > 0.0 and abs(p) < 1e-12 and abs(q_rate) < 1e-12


def test_feed_forward_is_added_and_output_clamped():
    hold = AttitudeHold(10.0, max_rate=(1.0, 2.0, 0.5))
    q = (1.0, 0.0, 0.0, 0.0)
    assert hold.update(q, q, rate_ff=(0.3, -0.2, 0.1)) == pytest.approx((0.3, -0.2, 0.1))
    w = hold.update(q, quaternion_from_euler(1.0, -1.0, 1.0))
    assert abs(w[0]) == pytest.approx(1.0) and abs(w[1]) == pytest.approx(2.0) and abs(w[2]) == pytest.approx(0.5)


def test_perfect_rate_tracking_closes_the_attitude_loop():
    # GIVEN body rates that follow w_des exactly (an ideal inner loop)
    k, dt = 4.0, 1e-3
    hold = AttitudeHold(k)
    q_sp = quaternion_from_euler(0.3, -0.2, 1.0)
    rot = to_scipy(quaternion_from_euler(-0.2, 0.1, -0.5))
    for _ in range(int(3.0 / dt)):
        w = hold.update(from_scipy(rot), q_sp)
        rot = rot * Rotation.from_rotvec(np.array(w) * dt)  # body-rate kinematics
    # THEN the attitude converges on the setpoint (error ~ exp(-k t))
    err = (to_scipy(q_sp).inv() * rot).magnitude()
    assert err < 1e-4


def altitude_hold(**kw):
    args = dict(k_z=1.5, k_vz=4.0, thrust_min=0.5, thrust_max=40.0)
    args.update(kw)
    return AltitudeHold(**args)


def test_hover_at_setpoint_asks_for_weight():
    ctrl = altitude_hold()
    assert ctrl.update(-2.0, -2.0, 0.0, 1.2, 1.0) == pytest.approx(1.2 * G)


def test_tilt_compensation_and_its_limit():
    ctrl = altitude_hold()
    c = math.cos(0.4) * math.cos(0.3)
    assert ctrl.update(-2.0, -2.0, 0.0, 1.0, c) == pytest.approx(G / c)
    assert ctrl.update(-2.0, -2.0, 0.0, 1.0, 0.2) == pytest.approx(G / 0.5)


def test_below_setpoint_climbs_with_the_cascaded_values():
    # GIVEN the vehicle 0.5 m below its setpoint (NED: z larger) and sinking at 0.1 m/s
    ctrl = altitude_hold()
    T = ctrl.update(-2.0, -1.5, 0.1, 1.0, 1.0)
    vz_sp = 1.5 * (-2.0 - -1.5)  # -0.75 m/s: up
    az_sp = 4.0 * (vz_sp - 0.1)  # -3.4 m/s^2: up
    assert ctrl.vz_sp == pytest.approx(vz_sp) and ctrl.az_sp == pytest.approx(az_sp)
    assert T == pytest.approx(1.0 * (G - az_sp))
    assert T > G


def test_limits_on_rate_acceleration_and_thrust():
    ctrl = altitude_hold(max_climb_rate=1.0, max_descent_rate=0.5, max_accel_up=2.0, max_accel_down=3.0)
    ctrl.update(-100.0, 0.0, 0.0, 1.0, 1.0)
    assert ctrl.vz_sp == -1.0 and ctrl.az_sp == -2.0
    ctrl.update(100.0, 0.0, 0.0, 1.0, 1.0)
    assert ctrl.vz_sp == 0.5 and ctrl.az_sp == pytest.approx(2.0)
    ctrl.update(0.0, 0.0, 5.0, 1.0, 1.0)
    assert ctrl.az_sp == -2.0
    assert ctrl.update(-100.0, 0.0, 0.0, 100.0, 1.0) == 40.0
    assert ctrl.update(100.0, 0.0, 0.0, 0.01, 1.0) == 0.5


def simulate(mass_true, mass_hat, seconds=15.0, dt=1e-3):
    ctrl = altitude_hold()
    z, vz = 0.0, 0.0
    for _ in range(int(seconds / dt)):
        T = ctrl.update(-3.0, z, vz, mass_hat, 1.0)
        az = G - T / mass_true  # NED: gravity down, thrust up
        vz += az * dt
        z += vz * dt
    return z, vz, ctrl


def test_closed_loop_reaches_altitude_with_the_right_mass():
    z, vz, _ = simulate(1.0, 1.0)
    assert z == pytest.approx(-3.0, abs=1e-3) and abs(vz) < 1e-3


def test_wrong_mass_leaves_the_closed_form_offset():
    # steady state: m_hat (g - az_sp) = m g, az_sp = k_vz vz_sp, vz_sp = k_z (z_sp - z)
    z, _vz, ctrl = simulate(1.2, 1.0)
    az_ss = G * (1.0 - 1.2 / 1.0)
    assert ctrl.az_sp == pytest.approx(az_ss, rel=1e-3)
    assert -3.0 - z == pytest.approx(az_ss / (4.0 * 1.5), rel=1e-3)


def test_ramp_moves_at_most_rate_times_dt():
    assert ramp_altitude(0.0, -5.0, 1.0, 0.1) == pytest.approx(-0.1)
    assert ramp_altitude(0.0, 5.0, 1.0, 0.1) == pytest.approx(0.1)
    assert ramp_altitude(-4.95, -5.0, 1.0, 0.1) == -5.0
    sp = 0.0
    for _ in range(60):
        sp = ramp_altitude(sp, -5.0, 1.0, 0.1)
    assert sp == -5.0


def test_invalid_settings_are_refused():
    with pytest.raises(ValueError):
        altitude_hold(thrust_max=0.1)
    with pytest.raises(ValueError):
        altitude_hold(max_accel_down=12.0)
    with pytest.raises(ValueError):
        altitude_hold(min_tilt_cosine=0.0)
    with pytest.raises(ValueError):
        AttitudeHold(-1.0)


def test_held_heading_moves_only_with_a_yaw_rate_and_wraps():
    assert advance_yaw(0.5, 0.0, 0.01) == 0.5
    assert advance_yaw(0.5, 1.0, 0.1) == pytest.approx(0.6)
    assert advance_yaw(math.pi - 0.05, 1.0, 0.1) == pytest.approx(-math.pi + 0.05)
