"""High-level controller, attitude part: attitude/yaw hold to body-rate setpoints.

The thesis's rate controller takes w_des from a "high-level controller" (sec. 2.2, fig. 2.4:
the AscTec SDK's default proportional attitude controller); its thrust feed-forward uses the
mass estimate (fig. 6.1, eq. 6.1). Frames: world NED, body FRD; quaternions (w, x, y, z)
rotate body to world (MAVLink's ATTITUDE_QUATERNION convention), Hamilton product.

Attitude (P on the quaternion error, as PX4's AttitudeControl):

    q_e   = q^-1 (x) q_sp                 rotation from the current to the desired body frame,
                                           in body axes
    w_des = K_att .* 2 sign(q_e,w) vec(q_e) + w_ff          (clamped per axis to +-max_rate)

2 vec(q_e) = 2 sin(a/2) u ~ a u for a rotation by a about u; the sign picks the shorter way
round. Yaw hold is the yaw of q_sp (``onboard.rotation.quaternion_from_euler(roll_sp, pitch_sp, yaw_hold)``),
with the held heading moved by a commanded yaw rate (``advance_yaw``).

The altitude hold (thrust) is in ``onboard.control.altitude_hold``.
All per-step code is plain floats.
"""

from __future__ import annotations

import math
from typing import Sequence

__all__ = [
    "AttitudeHold",
    "advance_yaw",
    "quaternion_error",
    "wrap_pi",
]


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


def wrap_pi(angle: float) -> float:
    """Angle wrapped to [-pi, pi)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def advance_yaw(yaw_sp: float, yaw_rate: float, dt: float) -> float:
    """Yaw hold: the heading setpoint moves only while a yaw rate [rad/s] is commanded."""
    return wrap_pi(yaw_sp + yaw_rate * dt)
