"""High-level controller, altitude part: altitude hold to collective thrust.

The thesis's rate controller takes w_des and a collective thrust from a "high-level controller"
(sec. 2.2, fig. 2.4); its thrust feed-forward uses the mass estimate (fig. 6.1, eq. 6.1).
Frames: world NED, body FRD.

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

from onboard.rotation import G

__all__ = ["AltitudeHold", "ramp_altitude"]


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
        g: float = G,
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


def ramp_altitude(current_sp: float, target: float, rate: float, dt: float) -> float:
    """Move a setpoint towards ``target`` by at most ``rate * dt`` (rate >= 0, same units/s)."""
    step = abs(rate) * dt
    delta = target - current_sp
    if delta > step:
        return current_sp + step
    if delta < -step:
        return current_sp - step
    return target
