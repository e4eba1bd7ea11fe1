"""Torque authority: what one unit of normalised torque command means in N m, per body axis.

A log records the rate controller's output as a normalised torque command u in -1..1 (PX4's
vehicle_torque_setpoint, ArduPilot's RATE.ROut/POut/YOut). ARC's simulated logs write

    u_axis = tau_cmd,axis / tau_auth,axis

with tau_auth the torque the rotors make about that axis when every rotor on one side of it runs
at full thrust and every rotor on the other side is off:

    tau_auth,x = T_max * sum_i |y_i| / 2        (roll: arms across the x axis)
    tau_auth,y = T_max * sum_i |x_i| / 2        (pitch)
    tau_auth,z = T_max * km * n / 2             (yaw: half the rotors spin each way, reaction km T)

T_max = kn n_max^2 the largest thrust of one rotor (N), positions in body FRD (m), km in m.  From
a log's rotor geometry (PX4's CA_ROTORi_PX/PY/KM/CT: CT is T_max per rotor, KM the moment ratio)
the same numbers follow, so an identified effectiveness b (rad/s^2 per unit command) gives the
inertia J = tau_auth / b.
"""

from __future__ import annotations

from typing import Sequence


def torque_authority(positions: Sequence[Sequence[float]], rotor_thrust_max: float | Sequence[float],
                     km: float | Sequence[float]) -> tuple[float, float, float]:
    """(roll, pitch, yaw) torque in N m of one unit of normalised command; see the module docstring.

    positions: (x, y[, z]) per rotor, m; rotor_thrust_max: T_max per rotor (N), one value or one per
    rotor; km: moment ratio (m), one value or one per rotor."""
    n = len(positions)
    if n == 0:
        raise ValueError("no rotors")
    thrusts = [float(rotor_thrust_max)] * n if isinstance(rotor_thrust_max, (int, float)) else list(rotor_thrust_max)
    kms = [float(km)] * n if isinstance(km, (int, float)) else list(km)
    if len(thrusts) != n or len(kms) != n:
        raise ValueError("one thrust and one km per rotor")
    roll = sum(abs(p[1]) * t for p, t in zip(positions, thrusts)) / 2.0
    pitch = sum(abs(p[0]) * t for p, t in zip(positions, thrusts)) / 2.0
    yaw = sum(abs(k) * t for k, t in zip(kms, thrusts)) / 2.0
    return roll, pitch, yaw


def normalised_command(thrust_fraction, rotors, km: float):
    """(N, 3) normalised torque command from (N, M) rotor thrusts as fractions of full thrust.

    rotors: (x, y, z, spin) per rotor (FRD, m; spin +1 or -1), km the moment ratio (m). Each axis's
    torque over the authority above (T_max cancels, so do the arm length and km on their axes):
    u = B t / (sum |B| / 2), B's rows -y, x and spin km per unit thrust."""
    import numpy as np

    b = np.array([[-r[1] for r in rotors], [r[0] for r in rotors], [r[3] * km for r in rotors]], dtype=float)
    authority = np.abs(b).sum(axis=1) / 2.0
    if np.any(authority <= 0.0):
        raise ValueError("a rotor geometry without authority on some axis")
    return (np.asarray(thrust_fraction, dtype=float) @ b.T) / authority
