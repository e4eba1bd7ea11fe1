"""The vehicle: hover, ground contact, controls sanitising, payload events, determinism, modes."""
import math

import numpy as np
import pytest

from sim.rigid_body import GRAVITY, quat_to_euler
from sim.vehicle import Vehicle
from sim.vehicle_file import load_vehicle, load_vehicle_text

HB = load_vehicle("hummingbird")
PAYLOAD = """
[[payload]]
time = 1.0
action = "pickup"
mass = 0.1
inertia = [2e-4, 2e-4, 1e-4]
[[payload]]
time = 2.5
action = "drop"
mass = 0.1
inertia = [2e-4, 2e-4, 1e-4]
"""


def hb_text():
    return open(HB.source).read()


@pytest.mark.parametrize("name", ["hummingbird", "hexa", "hummingbird_products"])
def test_hover_controls_keep_the_vehicle_still_for_5_s(name):
    v = Vehicle(load_vehicle(name), position=(0.0, 0.0, -10.0), hovering=True)
    u = v.hover_controls()
    for _ in range(5000):
        v.step(u, 0.001)
    assert v.time_us == 5_000_000
    np.testing.assert_allclose(v.position, (0.0, 0.0, -10.0), atol=1e-6)
    np.testing.assert_allclose(v.velocity, 0.0, atol=1e-6)
    np.testing.assert_allclose(v.rates, 0.0, atol=1e-9)
    assert not v.on_ground


def test_hover_controls_of_the_hummingbird():
    v = Vehicle(HB)
    n = math.sqrt(0.298 * GRAVITY / (4 * HB.airframe.kn))
    assert v.hover_controls() == pytest.approx([n / 0.9 / 1000.0] * 4, rel=1e-12)
    assert Vehicle(HB, motor_dynamics=False).hover_controls() == pytest.approx([n / 1000.0] * 4, rel=1e-12)


def test_lies_on_the_ground_with_zero_thrust_and_lifts_off_with_enough():
    v = Vehicle(HB)
    assert v.on_ground and v.position == (0.0, 0.0, 0.0)
    for _ in range(1000):
        v.step([0.0] * 4, 0.001)
    assert v.on_ground and v.position == (0.0, 0.0, 0.0) and v.velocity == (0.0, 0.0, 0.0)
    # just below hover thrust it stays down
    below = [0.98 * c for c in v.hover_controls()]
    for _ in range(1000):
        v.step(below, 0.001)
    assert v.on_ground and v.position[2] == 0.0
    up = [1.2 * c for c in v.hover_controls()]
    for _ in range(1000):
        v.step(up, 0.001)
    assert not v.on_ground and v.position[2] < -0.1 and v.velocity[2] < 0.0


def test_accelerometer_reads_minus_g_at_rest_and_in_hover():
    v = Vehicle(HB)
    v.step([0.0] * 4, 0.001)
    assert v.sensors().accel == pytest.approx((0.0, 0.0, -GRAVITY), abs=1e-12)
    v = Vehicle(HB, position=(0, 0, -5), hovering=True)
    v.step(v.hover_controls(), 0.001)
    assert v.sensors().accel == pytest.approx((0.0, 0.0, -GRAVITY), abs=1e-9)


def test_accelerometer_reads_thrust_over_mass_in_climb():
    v = Vehicle(HB, position=(0, 0, -5), hovering=True)
    u = [1.3 * c for c in v.hover_controls()]
    for _ in range(500):
        v.step(u, 0.001)
    s = v.sensors()
    assert s.accel[2] < -GRAVITY * 1.2
    assert s.accel[2] == pytest.approx(-v.thrust_total / 0.298, rel=1e-3)


def test_pure_pitch_command_pitches_nose_up():
    # more thrust on rotor 1 (front) gives +M: nose up, positive pitch rate q
    v = Vehicle(HB, position=(0, 0, -5), hovering=True, motor_dynamics=False)
    u = v.hover_controls()
    u[0] *= 1.01
    u[2] *= 0.99
    for _ in range(100):
        v.step(u, 0.001)
    p, q, r = v.rates
    assert q > 0.0 and abs(p) < 1e-5 * q and abs(r) < 1e-3 * q  # p, r only through the cross term
    assert quat_to_euler(v.quaternion)[1] > 0.0


def test_bad_controls_are_sanitised():
    v = Vehicle(HB, motor_dynamics=False, position=(0, 0, -5))
    v.step([float("nan"), float("inf"), -0.5, 7.0], 0.001)
    assert v.rotor_speeds == (0.0, 0.0, 0.0, 1000.0)
    v.step([0.5], 0.001)  # missing entries -> 0
    assert v.rotor_speeds == (500.0, 0.0, 0.0, 0.0)
    v.step([0.1] * 16, 0.001)  # HIL_ACTUATOR_CONTROLS has 16 entries; extra ones are ignored
    assert v.rotor_speeds == (100.0,) * 4
    v.step(["x", None, 0.2, 0.2], 0.001)
    assert v.rotor_speeds == (0.0, 0.0, 200.0, 200.0)
    assert all(math.isfinite(x) for x in v.position + v.rates)


def test_payload_event_changes_mass_at_the_given_time():
    cfg = load_vehicle_text(hb_text() + PAYLOAD)
    v = Vehicle(cfg, position=(0, 0, -5), hovering=True)
    u = v.hover_controls()
    masses = {}
    for _ in range(3000):
        v.step(u, 0.001)
        masses[v.time_us] = v.truth()["mass"]
    assert masses[999_000] == pytest.approx(0.298)
    assert masses[1_000_000] == pytest.approx(0.398)
    assert masses[2_499_000] == pytest.approx(0.398)
    assert masses[2_500_000] == pytest.approx(0.298)
    # the inertia changed too, and the heavier vehicle sank while carrying the payload
    assert v.truth()["inertia"] == pytest.approx((5.6e-3, 5.6e-3, 8.9e-3, 0, 0, 0), abs=1e-15)
    assert v.position[2] > -5.0 + 0.5


def test_payload_inertia_about_offset_com():
    text = hb_text() + """
[[payload]]
time = 0.5
action = "pickup"
mass = 0.1
offset = [0.0, 0.0, 0.1]
"""
    v = Vehicle(load_vehicle_text(text), position=(0, 0, -5), hovering=True)
    for _ in range(600):
        v.step(v.hover_controls(), 0.001)
    t = v.truth()
    m0, mp, d = 0.298, 0.1, 0.1
    c = mp * d / (m0 + mp)
    assert t["com"] == pytest.approx((0.0, 0.0, c))
    # parallel axis: Jxx = J0 + m0 c^2 + mp (d - c)^2
    assert t["inertia"][0] == pytest.approx(5.6e-3 + m0 * c ** 2 + mp * (d - c) ** 2, rel=1e-12)
    assert t["inertia"][2] == pytest.approx(8.9e-3, rel=1e-12)


def test_offset_payload_shifts_hover_controls():
    text = hb_text() + '\n[[payload]]\ntime = 0.0\naction = "pickup"\nmass = 0.05\noffset = [0.05, 0.0, 0.0]\n'
    v = Vehicle(load_vehicle_text(text), position=(0, 0, -5), hovering=True)
    u = v.hover_controls()
    assert u[0] > u[2]  # the front rotor carries more
    for _ in range(2000):
        v.step(u, 0.001)
    np.testing.assert_allclose(v.rates, 0.0, atol=1e-9)
    assert v.position[2] == pytest.approx(-5.0, abs=1e-6)


def test_determinism_for_a_seed():
    def run(seed):
        cfg = load_vehicle_text(hb_text().replace("gyro_noise = 0.0", "gyro_noise = 0.01\naccel_noise = 0.05"))
        v = Vehicle(cfg, seed=seed, position=(0, 0, -5), hovering=True)
        out = []
        u = v.hover_controls()
        for i in range(300):
            v.step([c * (1.0 + 0.01 * math.sin(i * 0.1 + k)) for k, c in enumerate(u)], 0.001)
            out.append((v.sensors(), v.position, v.quaternion))
        return out
    assert run(3) == run(3)
    assert run(3) != run(4)


def test_gyro_noise_override():
    v = Vehicle(HB, gyro_noise=0.05, seed=1)
    xs = [v.sensors().gyro[0] for _ in range(5000)]
    assert np.std(xs) == pytest.approx(0.05, rel=0.05)
    assert Vehicle(HB, gyro_noise=0.0).sensors().gyro == (0.0, 0.0, 0.0)  # and 0 turns the file's noise off


def test_rotational_only_is_a_test_stand():
    v = Vehicle(HB, rotational_only=True)
    assert not v.on_ground
    u = [0.0, 0.0, 0.0, 0.6]  # rotor 4 (left) only: +L, and ccw: +N
    for _ in range(200):
        v.step(u, 0.001)
    assert v.position == (0.0, 0.0, 0.0) and v.velocity == (0.0, 0.0, 0.0)
    p, q, r = v.rates
    # no pitch torque: q grows only through the Euler cross term, q_dot = (Jzz - Jxx) p r / Jyy > 0
    assert p > 0.0 and r > 0.0 and 0.0 < q < 0.05 * p


def test_motor_lag_in_the_vehicle_and_case_i_without_it():
    v = Vehicle(HB, rotational_only=True)
    for _ in range(50):
        v.step([0.5] * 4, 0.001)
    assert v.rotor_speeds[0] == pytest.approx(0.9 * 500 * (1 - math.exp(-1)), rel=1e-12)
    v = Vehicle(HB, rotational_only=True, motor_dynamics=False)
    v.step([0.5] * 4, 0.001)
    assert v.rotor_speeds[0] == 500.0


def test_truth_reports_six_inertia_parameters():
    v = Vehicle(load_vehicle("hummingbird_products"))
    t = v.truth()
    assert t["inertia"] == pytest.approx((5.6e-3, 5.6e-3, 8.9e-3, -1.0e-3, 1.0e-3, 0.95e-3))
    assert t["mass"] == 0.298 and t["kn"] == pytest.approx(8.3929e-6)


def test_propeller_gyro_needs_rotor_inertia():
    cfg = load_vehicle_text(hb_text().replace("rotor_inertia = 2.0e-5", "rotor_inertia = 0.0"))
    with pytest.raises(ValueError, match="rotor_inertia"):
        Vehicle(cfg, propeller_gyro=True)
    Vehicle(HB, propeller_gyro=True)


def test_battery_drains_and_sags_under_load():
    v = Vehicle(HB, position=(0, 0, -5), hovering=True)
    v0 = v.battery_voltage
    u = v.hover_controls()
    for _ in range(2000):
        v.step(u, 0.001)
    assert v.battery_current > 1.0
    assert v.battery_voltage < v0 and v.battery_remaining < 1.0
    assert v.battery_voltage == pytest.approx(v.battery.open_circuit_voltage() - v.battery_current * 0.045)


def test_state_snapshot():
    v = Vehicle(HB, position=(1.0, 2.0, -3.0), hovering=True)
    v.step(v.hover_controls(), 0.001)
    s = v.state
    assert s.time_us == 1000 and s.position == v.position and s.rotor_speeds == v.rotor_speeds
    assert s.thrust_total == pytest.approx(0.298 * GRAVITY)


# -- gyro driver, centre-of-mass offset, motor spread in the vehicle ----------------------------------

def test_gyro_low_pass_is_a_first_order_step_response():
    # GIVEN a 20 Hz gyro low-pass on the test stand, the body at rest, no noise
    text = hb_text().replace("gyro_noise = 0.005", "gyro_noise = 0.0\ngyro_lowpass_hz = 20.0")
    v = Vehicle(load_vehicle_text(text), rotational_only=True, hovering=True)
    u = v.hover_controls()
    v.step(u, 0.001)
    np.testing.assert_allclose(v.sensors().gyro, 0.0, atol=1e-15)
    # WHEN the body's roll rate steps to 1 rad/s (held: no torque, no cross coupling)
    v.body.set_state(rates=(1.0, 0.0, 0.0))
    tau = 1.0 / (2.0 * math.pi * 20.0)
    for j in range(1, 60):
        v.step(u, 0.001)
        # THEN the gyro reads 1 - exp(-t / tau) at every sample, t = j dt
        assert v.sensors().gyro[0] == pytest.approx(1.0 - math.exp(-j * 0.001 / tau), rel=1e-9)
    assert v.rates[0] == pytest.approx(1.0, abs=1e-12)


def test_gyro_delay_shifts_the_samples_by_whole_steps():
    text = hb_text().replace("gyro_noise = 0.005", "gyro_noise = 0.0\ngyro_delay = 0.003")
    v = Vehicle(load_vehicle_text(text), rotational_only=True, hovering=True)
    u = v.hover_controls()
    truth, read = [], []
    for j in range(10):
        v.body.set_state(rates=(0.1 * j, 0.0, 0.0))
        v.step(u, 0.001)
        truth.append(v.rates[0])
        read.append(v.sensors().gyro[0])
    assert read[3:] == truth[:-3]
    assert read[:3] == [0.0, 0.0, 0.0]


def test_a_hovering_vehicle_with_a_com_offset_needs_the_expected_differential_thrust():
    # GIVEN the Hummingbird (quad-plus, l = 0.17 m) with its CoM 2 cm forward of the rotors' centre
    cx, l = 0.02, 0.17
    text = hb_text().replace("inertia = [5.6e-3, 5.6e-3, 8.9e-3]", f"inertia = [5.6e-3, 5.6e-3, 8.9e-3]\ncom = [{cx}, 0.0, 0.0]")
    v = Vehicle(load_vehicle_text(text), position=(0.0, 0.0, -5.0), hovering=True)
    t = [v.config.airframe.kn * n * n for n in v.hover_speeds()]
    # THEN about the CoM: roll T2 = T4, yaw T2 + T4 = T1 + T3, pitch (l - cx) T1 - (l + cx) T3 - cx (T2 + T4) = 0
    # (the side rotors now have the lever arm -cx too), so (l - 2 cx) T1 = (l + 2 cx) T3: the front one carries more
    assert t[0] / t[2] == pytest.approx((l + 2 * cx) / (l - 2 * cx), rel=1e-9)
    assert t[1] == pytest.approx(t[3], rel=1e-12) and t[1] + t[3] == pytest.approx(t[0] + t[2], rel=1e-12)
    assert sum(t) == pytest.approx(0.298 * GRAVITY, rel=1e-12)
    u = v.hover_controls()
    for _ in range(2000):
        v.step(u, 0.001)
    np.testing.assert_allclose(v.rates, 0.0, atol=1e-9)
    assert v.position[2] == pytest.approx(-5.0, abs=1e-6)
    # and equal thrusts (what an allocation that ignores the offset gives) pitch it nose down at
    # q_dot = -cx m g / Jyy
    w = Vehicle(load_vehicle_text(text), rotational_only=True)
    n_eq = math.sqrt(0.298 * GRAVITY / (4 * w.config.airframe.kn))
    w.motors.speeds = [n_eq] * 4
    w.motors.update_loads_now()
    w.step([n_eq / 0.9 / 1000.0] * 4, 0.001)
    assert w.rates[1] / 0.001 == pytest.approx(-cx * 0.298 * GRAVITY / 5.6e-3, rel=1e-6)


def test_com_offset_the_rotors_cannot_hold_is_refused():
    from sim.vehicle_file import VehicleFileError
    text = hb_text().replace("inertia = [5.6e-3, 5.6e-3, 8.9e-3]", "inertia = [5.6e-3, 5.6e-3, 8.9e-3]\ncom = [0.2, 0.0, 0.0]")
    with pytest.raises(VehicleFileError) as e:
        load_vehicle_text(text)
    assert e.value.key == "vehicle.com" and "negative thrust" in str(e.value)


def test_motor_spread_is_seeded_and_hover_controls_divide_each_gain():
    text = hb_text().replace("gain = 0.9", "gain = 0.9\ngain_spread = 0.1\ntime_constant_spread = 0.2\nspread_seed = 7")
    a, b = load_vehicle_text(text), load_vehicle_text(text)
    assert a.motors.gains == b.motors.gains and len(set(a.motors.gains)) == 4
    assert all(0.81 <= k <= 0.99 for k in a.motors.gains)
    assert all(0.04 <= t <= 0.06 for t in a.motors.time_constants)
    other = load_vehicle_text(text.replace("spread_seed = 7", "spread_seed = 8"))
    assert other.motors.gains != a.motors.gains
    v = Vehicle(a, position=(0.0, 0.0, -5.0), hovering=True)
    u = v.hover_controls()
    for _ in range(3000):
        v.step(u, 0.001)
    np.testing.assert_allclose(v.rates, 0.0, atol=1e-9)
    assert v.truth()["gains"] == list(a.motors.gains)


def test_files_without_the_new_keys_step_bit_identically_to_explicit_defaults():
    # explicit defaults of every new key take the plain path: the same state, bit for bit
    text = hb_text().replace("gain = 0.9", "gain = 0.9\ndead_time = 0.0").replace(
        "gyro_noise = 0.005", "gyro_noise = 0.005\ngyro_lowpass_hz = 0.0\ngyro_delay = 0.0\nesc_rate_hz = 250.0") \
        .replace("inertia = [5.6e-3, 5.6e-3, 8.9e-3]", "inertia = [5.6e-3, 5.6e-3, 8.9e-3]\ncom = [0.0, 0.0, 0.0]")
    a = Vehicle(HB, seed=2, position=(0, 0, -3), hovering=True, rates=(0.3, -0.1, 0.2))
    b = Vehicle(load_vehicle_text(text), seed=2, position=(0, 0, -3), hovering=True, rates=(0.3, -0.1, 0.2))
    assert b._plain and not b.motors._general
    u = a.hover_controls()
    for j in range(500):
        c = [x * (1.0 + 0.02 * math.sin(0.02 * j + i)) for i, x in enumerate(u)]
        a.step(c, 0.001)
        b.step(c, 0.001)
        assert a.state == b.state and a.sensors() == b.sensors()
