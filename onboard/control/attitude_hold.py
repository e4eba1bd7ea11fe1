"""High-level controller: attitude/yaw hold to body-rate setpoints, altitude hold to thrust.

The thesis's rate controller takes w_des from a "high-level controller" (sec. 2.2, fig. 2.4:
the AscTec SDK's default proportional attitude controller); its thrust feed-forward uses the
mass estimate (fig. 6.1, eq. 6.1). Frames: world NED, body FRD; quaternions (w, x, y, z)
rotate body to world (MAVLink's ATTITUDE_QUATERNION convention), Hamilton product.

Attitude (P on the quaternion error, as PX4's AttitudeControl):

    q_e   = q^-1 (x) q_sp                 rotation from the current to the desired body frame,
                                           in body axes
    w_des = K_att .* 2 sign(q_e,w) vec(q_e) + w_ff          (clamped per axis to +-max_rate)

2 vec(q_e) = 2 sin(a/2) u ~ a u for a rotation by a about u; the sign picks the shorter way
round. Yaw hold is the yaw of q_sp (``quaternion_from_euler(roll_sp, pitch_sp, yaw_hold)``),
with the held heading moved by a commanded yaw rate (``advance_yaw``).

Altitude (cascaded P, NED, z down):

    vz_sp = clamp(K_z (z_sp - z) + vz_ff, -max_climb_rate, +max_descent_rate)
    az_sp = clamp(K_vz (vz_sp - vz) + az_ff, -max_accel_up, +max_accel_down)

Vertical force balance in NED: m z_ddot = m g - cos(phi) cos(theta) T (thrust acts along
-z_b, and the world-z component of z_b is R33 = cos(phi) cos(theta)). Solving for the thrust
that gives z_ddot = az_sp (eq. 6.1 with the estimate m_hat, the feed-forward of fig. 6.1):

    T = m_hat (g - az_sp) / max(cos(phi) cos(theta), min_tilt_cosine)     clamped to [T_min, T_max]

(an upward acceleration is a negative az_sp and increases T). The tilt compensation is
limited at min_tilt_cosine = 0.5 (60 deg) so a large tilt cannot ask for unbounded thrust.
T_max should stay below the allocator's torque-free maximum so some torque headroom remains.
Takeoff and landing are setpoint ramps the node runs with ``ramp_altitude``.
All per-step code is plain floats.
"""

from __future__ import annotations

import math
from typing import Sequence

__all__ = [
    "AltitudeHold",
    "AttitudeHold",
    "advance_yaw",
    "STANDARD_GRAVITY",
    "quaternion_error",
    "quaternion_from_euler",
    "ramp_altitude",
    "tilt_cosine",
    "wrap_pi",
    "yaw_from_quaternion",
]

STANDARD_GRAVITY = 9.80665


def _triple(value, name: str, allow_inf: bool = False) -> tuple[float, float, float]:
    if isinstance(value, (int, float)):
        values = (float(value),) * 3
    else:
        values = tuple(float(v) for v in value)
    if len(values) != 3 or not all((allow_inf or math.isfinite(v)) and v >= 0.0 for v in values):
        raise ValueError(f"{name} must be one or three numbers >= 0, got {value!r}")
    return values  # type: ignore[return-value]


_sqrt = math.sqrt


def _clamp(v: float, lo: float, hi: float) -> float:
    return lo if v < lo else (hi if v > hi else v)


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
    return math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))


def tilt_cosine(qw: float, qx: float, qy: float, qz: float) -> float:
    """cos(roll) cos(pitch) = R33 of the body-to-NED rotation."""
    nn = qw * qw + qx * qx + qy * qy + qz * qz
    return (qw * qw - qx * qx - qy * qy + qz * qz) / nn


def quaternion_error(q: Sequence[float], q_sp: Sequence[float]) -> tuple[float, float, float, float]:
    """q_e = conj(q) (x) q_sp, normalised (the rotation from q to q_sp in body axes)."""
    aw, ax, ay, az = q
    bw, bx, by, bz = q_sp
    ax, ay, az = -ax, -ay, -az
    w = aw * bw - ax * bx - ay * by - az * bz
    x = aw * bx + bw * ax + ay * bz - az * by
    y = aw * by + bw * ay + az * bx - ax * bz
    z = aw * bz + bw * az + ax * by - ay * bx
    n = math.sqrt(w * w + x * x + y * y + z * z)
    return (w / n, x / n, y / n, z / n)


class AttitudeHold:
    """P attitude controller: w_des = K_att .* 2 sign(q_e,w) vec(q_e) + w_ff.

    ``k_att`` [1/s] one value or (roll, pitch, yaw); ``max_rate`` [rad/s] per-axis bound of
    the output, one value or three.
    """

    def __init__(self, k_att: float | Sequence[float], max_rate: float | Sequence[float] = math.inf):
        self.k_att = _triple(k_att, "k_att")
        self.max_rate = _triple(max_rate, "max_rate", allow_inf=True)

    def update(
        self,
        q: Sequence[float],
        q_sp: Sequence[float],
        rate_ff: Sequence[float] = (0.0, 0.0, 0.0),
    ) -> tuple[float, float, float]:
        """Desired body rates (p, q, r) [rad/s] to turn attitude ``q`` into ``q_sp``."""
        # quaternion_error and _clamp written out (the control cycle's hot path, same operations)
        aw, ax, ay, az = q
        bw, bx, by, bz = q_sp
        ax, ay, az = -ax, -ay, -az
        w = aw * bw - ax * bx - ay * by - az * bz
        x = aw * bx + bw * ax + ay * bz - az * by
        y = aw * by + bw * ay + az * bx - ax * bz
        z = aw * bz + bw * az + ax * by - ay * bx
        n = _sqrt(w * w + x * x + y * y + z * z)
        ew, ex, ey, ez = w / n, x / n, y / n, z / n
        s = 2.0 if ew >= 0.0 else -2.0
        kx, ky, kz = self.k_att
        mx, my, mz = self.max_rate
        fx, fy, fz = rate_ff
        vx = kx * s * ex + fx
        vy = ky * s * ey + fy
        vz = kz * s * ez + fz
        return (
            -mx if vx < -mx else (mx if vx > mx else vx),
            -my if vy < -my else (my if vy > my else vy),
            -mz if vz < -mz else (mz if vz > mz else vz),
        )


class AltitudeHold:
    """Cascaded P altitude and vertical-speed control with mass feed-forward; output T [N].

    Gains ``k_z`` [1/s] (position to speed), ``k_vz`` [1/s] (speed to acceleration); rate
    limits [m/s] and acceleration limits [m/s^2] are magnitudes; ``thrust_min`` and
    ``thrust_max`` [N] bound the output.
    """

    def __init__(
        self,
        k_z: float,
        k_vz: float,
        thrust_min: float,
        thrust_max: float,
        max_climb_rate: float = 2.0,
        max_descent_rate: float = 1.0,
        max_accel_up: float = 4.0,
        max_accel_down: float = 4.0,
        min_tilt_cosine: float = 0.5,
        g: float = STANDARD_GRAVITY,
        k_i: float = 0.0,
        integral_limit: float = 0.5,
    ):
        for name, v in (
            ("k_z", k_z), ("k_vz", k_vz), ("max_climb_rate", max_climb_rate),
            ("max_descent_rate", max_descent_rate), ("max_accel_up", max_accel_up),
            ("max_accel_down", max_accel_down), ("thrust_min", thrust_min),
        ):
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"{name} must be finite and >= 0, got {v!r}")
        if not (thrust_max > thrust_min):
            raise ValueError(f"thrust_max must be > thrust_min, got {thrust_max!r} <= {thrust_min!r}")
        if not (0.0 < min_tilt_cosine <= 1.0):
            raise ValueError(f"min_tilt_cosine must be in (0, 1], got {min_tilt_cosine!r}")
        if max_accel_down >= g:
            raise ValueError("max_accel_down must be below g (the thrust would have to be negative)")
        self.k_z = float(k_z)
        self.k_vz = float(k_vz)
        self.thrust_min = float(thrust_min)
        self.thrust_max = float(thrust_max)
        self.max_climb_rate = float(max_climb_rate)
        self.max_descent_rate = float(max_descent_rate)
        self.max_accel_up = float(max_accel_up)
        self.max_accel_down = float(max_accel_down)
        self.min_tilt_cosine = float(min_tilt_cosine)
        self.g = float(g)
        # Integral of the climb-rate error, as a fraction of the feed-forward thrust: it absorbs a
        # wrong mass (a fallback value, a payload not yet learnt); bounded to +-integral_limit.
        self.k_i = float(k_i)
        self.integral_limit = float(integral_limit)
        self.integral = 0.0
        self.vz_sp = 0.0
        self.az_sp = 0.0

    def reset(self) -> None:
        """Forget the integral (on the ground, on arming)."""
        self.integral = 0.0

    def update(
        self,
        z_sp: float,
        z: float,
        vz: float,
        mass: float,
        tilt_cos: float,
        vz_ff: float = 0.0,
        az_ff: float = 0.0,
        dt: float = 0.0,
    ) -> float:
        """Collective thrust [N] for NED down-position ``z`` [m], down-speed ``vz`` [m/s].

        ``mass`` is the estimate m_hat [kg], ``tilt_cos`` = cos(roll) cos(pitch); ``dt`` [s] advances
        the climb-rate integral (0: no integration):

            T = m_hat (g - az_sp) (1 + I) / c,   I' = k_i (vz - vz_sp) / g
        """
        # _clamp written out (the control cycle's hot path, same operations)
        v = self.k_z * (z_sp - z) + vz_ff
        lo, hi = -self.max_climb_rate, self.max_descent_rate
        vz_sp = lo if v < lo else (hi if v > hi else v)
        v = self.k_vz * (vz_sp - vz) + az_ff
        lo, hi = -self.max_accel_up, self.max_accel_down
        az_sp = lo if v < lo else (hi if v > hi else v)
        self.vz_sp = vz_sp
        self.az_sp = az_sp
        c = tilt_cos if tilt_cos > self.min_tilt_cosine else self.min_tilt_cosine
        g = self.g
        if dt > 0.0 and self.k_i > 0.0:
            lim = self.integral_limit
            v = self.integral + self.k_i * (vz - vz_sp) / g * dt
            self.integral = -lim if v < -lim else (lim if v > lim else v)
        thrust = mass * (g - az_sp) * (1.0 + self.integral) / c
        lo, hi = self.thrust_min, self.thrust_max
        return lo if thrust < lo else (hi if thrust > hi else thrust)


def wrap_pi(angle: float) -> float:
    """Angle wrapped to [-pi, pi)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def advance_yaw(yaw_sp: float, yaw_rate: float, dt: float) -> float:
    """Yaw hold: the heading setpoint moves only while a yaw rate [rad/s] is commanded."""
    return wrap_pi(yaw_sp + yaw_rate * dt)


def ramp_altitude(current_sp: float, target: float, rate: float, dt: float) -> float:
    """Move a setpoint towards ``target`` by at most ``rate * dt`` (rate >= 0, same units/s)."""
    step = abs(rate) * dt
    delta = target - current_sp
    if delta > step:
        return current_sp + step
    if delta < -step:
        return current_sp - step
    return target
