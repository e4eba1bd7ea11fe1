"""Sensor models: specific force, gyro noise/bias/quantisation, magnetometer, barometer, determinism."""
import math
import statistics

import numpy as np
import pytest

from sim.rigid_body import GRAVITY, quat_from_euler, quat_to_dcm
from sim.sensors import Sensors, altitude_from_pressure, pressure_from_altitude

LEVEL = (1.0, 0.0, 0.0, 0.0)


def test_accelerometer_reads_minus_g_in_body_z_at_rest():
    s = Sensors().sample(0, LEVEL, (0, 0, 0), (0, 0, 0), 0.0)
    assert s.accel == pytest.approx((0.0, 0.0, -GRAVITY), abs=1e-15)


def test_accelerometer_reads_gravity_rotated_when_tilted():
    q = quat_from_euler(0.3, -0.2, 1.1)
    s = Sensors().sample(0, q, (0, 0, 0), (0, 0, 0), 0.0)
    expected = np.array(quat_to_dcm(q)).T @ np.array([0, 0, -GRAVITY])
    np.testing.assert_allclose(s.accel, expected, atol=1e-12)


def test_accelerometer_reads_zero_in_free_fall():
    s = Sensors().sample(0, quat_from_euler(0.5, 0.2, 0.0), (0, 0, 0), (0, 0, GRAVITY), -10.0)
    np.testing.assert_allclose(s.accel, 0.0, atol=1e-12)


def test_gyro_bias_and_quantisation():
    s = Sensors(gyro_bias=(0.01, -0.02, 0.0), gyro_quantization=0.001)
    g = s.gyro(0.10049, 0.2, -0.30051)
    assert g == pytest.approx((0.110, 0.18, -0.301), abs=1e-12)  # 0.11049 -> 0.110, -0.30051 -> -0.301
    assert all(abs(v / 0.001 - round(v / 0.001)) < 1e-9 for v in g)


def test_gyro_noise_has_the_configured_sigma_and_zero_mean():
    s = Sensors(seed=4, gyro_noise=0.02)
    xs = [s.gyro(0.5, 0.0, 0.0)[0] for _ in range(20000)]
    assert statistics.fmean(xs) == pytest.approx(0.5, abs=5 * 0.02 / math.sqrt(20000))
    assert statistics.stdev(xs) == pytest.approx(0.02, rel=0.03)


def test_noise_is_deterministic_for_a_seed():
    def run(seed):
        s = Sensors(seed=seed, gyro_noise=0.01, accel_noise=0.1, mag_noise=0.01, baro_noise=0.5)
        return [s.sample(i, LEVEL, (0, 0, 0), (0, 0, 0), -1.0) for i in range(50)]
    assert run(7) == run(7)
    assert run(7) != run(8)


def test_magnetometer_rotates_with_yaw():
    s = Sensors(mag_field=(0.2, 0.0, 0.4))
    m = s.sample(0, quat_from_euler(0.0, 0.0, math.pi / 2), (0, 0, 0), (0, 0, 0), 0.0).mag
    # facing east, north is to the left (body -y)
    assert m == pytest.approx((0.0, -0.2, 0.4), abs=1e-12)


def test_barometer_pressure_altitude():
    s = Sensors(home_altitude=400.0)
    smp = s.sample(0, LEVEL, (0, 0, 0), (0, 0, 0), -25.0)
    assert smp.pressure_alt == pytest.approx(425.0)
    assert altitude_from_pressure(smp.abs_pressure) == pytest.approx(425.0, abs=1e-6)
    assert pressure_from_altitude(0.0) == pytest.approx(1013.25)
    assert pressure_from_altitude(1000.0) == pytest.approx(898.75, abs=0.1)  # ISA table
    assert smp.temperature == pytest.approx(15.0 - 0.0065 * 425.0)
