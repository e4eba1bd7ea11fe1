"""Sensor models: gyroscope, accelerometer, magnetometer, barometer (the HIL_SENSOR fields).

    gyro   = w_true + bias + N(0, gyro_noise^2), then quantised to gyro_quantization (rad/s; 0 = off)
    accel  = R(q)^T (a - g) + accel_bias + N(0, accel_noise^2)        specific force, body FRD, m/s^2
             (a: world acceleration, g = (0, 0, 9.80665) NED; at rest reads (0, 0, -9.81);
             hovering reads (0, 0, -T/m))
    mag    = R(q)^T B_ned + N(0, mag_noise^2)                           gauss, body FRD
    baro   = pressure altitude h = home_altitude - z + N(0, baro_noise^2) (m), the ISA pressure for h
             (hPa) and the ISA temperature (degC)

Noise is drawn from `random.Random(seed).gauss`, one draw per noisy channel per sample, in a fixed
order (gyro x y z, accel x y z, mag x y z, baro), and only for channels whose 1-sigma is > 0, so a run
is deterministic for a seed. Biases are constant.
"""
from __future__ import annotations

import math
import random
from typing import NamedTuple

from sim.rigid_body import GRAVITY

# ISA troposphere
_P0_HPA = 1013.25
_T0_K = 288.15
_LAPSE = 0.0065  # K/m
_ISA_EXP = GRAVITY * 0.0289644 / (8.3144598 * _LAPSE)  # g M / (R L) = 5.2559

DEFAULT_MAG_FIELD = (0.216, 0.008, 0.424)  # gauss, NED, Zurich (WMM 2015, ~63 deg inclination)


def pressure_from_altitude(h: float) -> float:
    """ISA static pressure (hPa) at pressure altitude h (m)."""
    return _P0_HPA * (1.0 - _LAPSE * h / _T0_K) ** _ISA_EXP


def altitude_from_pressure(p_hpa: float) -> float:
    """ISA pressure altitude (m) for static pressure p (hPa)."""
    return _T0_K / _LAPSE * (1.0 - (p_hpa / _P0_HPA) ** (1.0 / _ISA_EXP))


class SensorSample(NamedTuple):
    time_us: int
    gyro: tuple[float, float, float]       # rad/s, body FRD
    accel: tuple[float, float, float]      # m/s^2, body FRD, specific force
    mag: tuple[float, float, float]        # gauss, body FRD
    abs_pressure: float                    # hPa
    pressure_alt: float                    # m
    temperature: float                     # degC
    diff_pressure: float = 0.0             # hPa (no airspeed sensor)


class Sensors:
    def __init__(self, *, seed: int = 0, gyro_noise: float = 0.0, gyro_bias=(0.0, 0.0, 0.0),
                 gyro_quantization: float = 0.0, accel_noise: float = 0.0,
                 accel_bias=(0.0, 0.0, 0.0), mag_noise: float = 0.0, mag_field=DEFAULT_MAG_FIELD,
                 baro_noise: float = 0.0, home_altitude: float = 0.0):
        self.rng = random.Random(seed)
        self.gyro_noise = float(gyro_noise)
        self.gyro_bias = tuple(float(v) for v in gyro_bias)
        self.gyro_quantization = float(gyro_quantization)
        self.accel_noise = float(accel_noise)
        self.accel_bias = tuple(float(v) for v in accel_bias)
        self.mag_noise = float(mag_noise)
        self.mag_field = tuple(float(v) for v in mag_field)
        self.baro_noise = float(baro_noise)
        self.home_altitude = float(home_altitude)

    def gyro(self, wx: float, wy: float, wz: float) -> tuple[float, float, float]:
        bx, by, bz = self.gyro_bias
        x, y, z = wx + bx, wy + by, wz + bz
        s = self.gyro_noise
        if s > 0.0:
            g = self.rng.gauss
            x += g(0.0, s)
            y += g(0.0, s)
            z += g(0.0, s)
        qz = self.gyro_quantization
        if qz > 0.0:
            fl = math.floor
            x = fl(x / qz + 0.5) * qz
            y = fl(y / qz + 0.5) * qz
            z = fl(z / qz + 0.5) * qz
        return (x, y, z)

    def sample(self, time_us: int, q, rates, accel_world, z: float) -> SensorSample:
        """All sensors for attitude q (w,x,y,z), true body rates (rad/s), world acceleration
        (NED, m/s^2) and NED height z (m)."""
        qw, qx, qy, qz = q
        # rows of R^T (world -> body) are the columns of R(q)
        r00 = 1.0 - 2.0 * (qy * qy + qz * qz)
        r01 = 2.0 * (qx * qy - qw * qz)
        r02 = 2.0 * (qx * qz + qw * qy)
        r10 = 2.0 * (qx * qy + qw * qz)
        r11 = 1.0 - 2.0 * (qx * qx + qz * qz)
        r12 = 2.0 * (qy * qz - qw * qx)
        r20 = 2.0 * (qx * qz - qw * qy)
        r21 = 2.0 * (qy * qz + qw * qx)
        r22 = 1.0 - 2.0 * (qx * qx + qy * qy)

        gyro = self.gyro(*rates)

        fx, fy, fz = accel_world[0], accel_world[1], accel_world[2] - GRAVITY
        b = self.accel_bias
        ax = r00 * fx + r10 * fy + r20 * fz + b[0]
        ay = r01 * fx + r11 * fy + r21 * fz + b[1]
        az = r02 * fx + r12 * fy + r22 * fz + b[2]
        s = self.accel_noise
        g = self.rng.gauss
        if s > 0.0:
            ax += g(0.0, s)
            ay += g(0.0, s)
            az += g(0.0, s)

        mx_, my_, mz_ = self.mag_field
        mx = r00 * mx_ + r10 * my_ + r20 * mz_
        my = r01 * mx_ + r11 * my_ + r21 * mz_
        mz = r02 * mx_ + r12 * my_ + r22 * mz_
        s = self.mag_noise
        if s > 0.0:
            mx += g(0.0, s)
            my += g(0.0, s)
            mz += g(0.0, s)
        p, h, temp = self.baro(z)
        return SensorSample(time_us, gyro, (ax, ay, az), (mx, my, mz), p, h, temp)

    def baro(self, z: float) -> tuple[float, float, float]:
        """(abs_pressure hPa, pressure_alt m, temperature degC) at NED height z."""
        h = self.home_altitude - z
        if self.baro_noise > 0.0:
            h += self.rng.gauss(0.0, self.baro_noise)
        return pressure_from_altitude(h), h, _T0_K - _LAPSE * h - 273.15
