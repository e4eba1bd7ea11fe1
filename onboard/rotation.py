"""Rotation helpers and constants shared by the onboard algorithms.

Quaternions are (w, x, y, z), body (FRD) to NED; angles in rad.  ``tilt_cosine`` normalises the
quaternion it is given; ``tilt_cosine_unit`` assumes a unit quaternion (the core normalises the
attitude once when it arrives) and is the cheaper of the two.
"""

from __future__ import annotations

import math

G = 9.80665  # standard gravity, m/s^2

_atan2 = math.atan2


def quaternion_from_euler(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """Body-to-NED quaternion (w, x, y, z) of Z-Y-X Euler angles [rad] (thesis app. A.2)."""
    cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
    cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
    cy, sy = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


def yaw_from_quaternion(qw: float, qx: float, qy: float, qz: float) -> float:
    """Yaw (heading) [rad] of a body-to-NED quaternion."""
    return _atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))


def euler_from_quaternion(q) -> tuple[float, float, float]:
    """(roll, pitch, yaw) [rad], Z-Y-X, of a unit quaternion; pitch clamped to +-pi/2."""
    w, x, y, z = q
    roll = _atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    sinp = max(-1.0, min(1.0, 2.0 * (w * y - z * x)))
    pitch = math.asin(sinp)
    yaw = _atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, yaw


def tilt_cosine(qw: float, qx: float, qy: float, qz: float) -> float:
    """cos(roll) cos(pitch) = R33 of the body-to-NED rotation of any (non-zero) quaternion."""
    nn = qw * qw + qx * qx + qy * qy + qz * qz
    return (qw * qw - qx * qx - qy * qy + qz * qz) / nn


def tilt_cosine_unit(qx: float, qy: float) -> float:
    """cos(roll) cos(pitch) = R33 = 1 - 2 (x^2 + y^2) of a unit quaternion."""
    return 1.0 - 2.0 * (qx * qx + qy * qy)


def vertical_accel(q, f) -> float:
    """Upward acceleration (m/s^2) from the accelerometer's specific force f (body FRD) and the
    unit attitude q (body to NED): a_up = -(R f)_z - g."""
    qw, qx, qy, qz = q
    r31 = 2.0 * (qx * qz - qw * qy)
    r32 = 2.0 * (qy * qz + qw * qx)
    r33 = 1.0 - 2.0 * (qx * qx + qy * qy)
    return -(r31 * f[0] + r32 * f[1] + r33 * f[2]) - G
