"""Airframes from geometry: rotor positions and spin directions, and the true allocation matrix.

Frames: body FRD (x forward, y right, z down). Every rotor's axis is body -z: it pushes with
F_i = (0, 0, -kn n_i^2) at its position r_i (relative to the centre of mass), so its thrust torque is

    r x F = (r_y F_z - r_z F_y, r_z F_x - r_x F_z, r_x F_y - r_y F_x) = (-r_y T_i, +r_x T_i, 0),

and its reaction (drag) torque about body z is +km T_i for a rotor spinning counter-clockwise seen
from above (the air drags the rotor clockwise-from-above, and pushes the body the same way, which is
+z in FRD since z points down) and -km T_i for a clockwise one.

Quad-plus of thesis fig. 3.1 / eq. 3.13, derived:

    L = l kn (n4^2 - n2^2)   roll  = -r_y T: +L needs r_y < 0 (left) -> rotor 4 at (0, -l, 0),
                                                 -L needs r_y > 0 (right) -> rotor 2 at (0, +l, 0)
    M = l kn (n1^2 - n3^2)   pitch = +r_x T: +M needs r_x > 0 (front) -> rotor 1 at (+l, 0, 0),
                                                 -M needs r_x < 0 (back)  -> rotor 3 at (-l, 0, 0)
    N = km (-n1^2 + n2^2 - n3^2 + n4^2): rotors 2 and 4 give +N -> counter-clockwise,
                                          rotors 1 and 3 give -N -> clockwise.

The thesis writes eq. 3.13's yaw row with km in units of N m/(rad/s)^2; here km is the ratio of
reaction torque to thrust (m, eq. 3.17/3.18 with km = 0.016 m), so the yaw row is +-km*kn.

This module is the truth (the sim) and its tests; the onboard has its own allocation.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

SPINS = ("cw", "ccw")


@dataclass(frozen=True)
class Rotor:
    """One rotor: position (m, body FRD, relative to the vehicle's reference point = empty CoM) and
    spin direction seen from above ('cw' or 'ccw')."""

    position: tuple[float, float, float]
    spin: str

    def __post_init__(self):
        pos = tuple(float(v) for v in self.position)
        if len(pos) != 3 or not all(math.isfinite(v) for v in pos):
            raise ValueError(f"rotor position must be 3 finite numbers, got {self.position!r}")
        if self.spin not in SPINS:
            raise ValueError(f"rotor spin must be 'cw' or 'ccw', got {self.spin!r}")
        object.__setattr__(self, "position", pos)

    @property
    def yaw_sign(self) -> float:
        """+1 for ccw (reaction torque +km T about body z, FRD), -1 for cw."""
        return 1.0 if self.spin == "ccw" else -1.0


def quad_plus(arm_length: float) -> tuple[Rotor, ...]:
    """Thesis fig. 3.1: 1 front (cw), 2 right (ccw), 3 back (cw), 4 left (ccw). Reproduces eq. 3.13."""
    l = float(arm_length)
    return (Rotor((l, 0.0, 0.0), "cw"),
            Rotor((0.0, l, 0.0), "ccw"),
            Rotor((-l, 0.0, 0.0), "cw"),
            Rotor((0.0, -l, 0.0), "ccw"))


def quad_x(arm_length: float) -> tuple[Rotor, ...]:
    """PX4 quad-x order: 1 front-right (ccw), 2 rear-left (ccw), 3 front-left (cw), 4 rear-right (cw).

    `arm_length` is the distance from the centre to each rotor (arms at +-45 deg).
    """
    a = float(arm_length) / math.sqrt(2.0)
    return (Rotor((a, a, 0.0), "ccw"),
            Rotor((-a, -a, 0.0), "ccw"),
            Rotor((a, -a, 0.0), "cw"),
            Rotor((-a, a, 0.0), "cw"))


def hexa_x(arm_length: float) -> tuple[Rotor, ...]:
    """PX4 hexa-x order (x axis between the two front arms, arms every 60 deg starting at +-30 deg):

    1 right (90 deg, cw), 2 left (270 deg, ccw), 3 front-left (330 deg, cw), 4 rear-right (150 deg, ccw),
    5 front-right (30 deg, ccw), 6 rear-left (210 deg, cw). Angles from +x towards +y (right).
    Spin alternates around the circle.
    """
    l = float(arm_length)

    def at(deg, spin):
        a = math.radians(deg)
        return Rotor((l * math.cos(a), l * math.sin(a), 0.0), spin)

    return (at(90, "cw"), at(270, "ccw"), at(330, "cw"), at(150, "ccw"), at(30, "ccw"), at(210, "cw"))


GEOMETRIES = {"quad_plus": quad_plus, "quad_x": quad_x, "hexa_x": hexa_x}


def build_geometry(name: str, arm_length: float) -> tuple[Rotor, ...]:
    try:
        builder = GEOMETRIES[name]
    except KeyError:
        raise ValueError(f"unknown geometry {name!r}; known: {', '.join(GEOMETRIES)}") from None
    return builder(arm_length)


def allocation_matrix(rotors, kn: float, km: float, com=(0.0, 0.0, 0.0)) -> np.ndarray:
    """4 x N matrix A with (L, M, N, T) = A @ (n_1^2, ..., n_N^2).

    L, M, N: body torque about the centre of mass `com` (N m, FRD); T: total thrust (N, positive = up,
    i.e. along body -z). Column i: (-(r_y - c_y) kn, (r_x - c_x) kn, s_i km kn, kn), s_i = +1 for ccw.
    """
    cx, cy, _ = (float(v) for v in com)
    a = np.zeros((4, len(rotors)))
    for i, r in enumerate(rotors):
        x, y, _ = r.position
        a[0, i] = -(y - cy) * kn
        a[1, i] = (x - cx) * kn
        a[2, i] = r.yaw_sign * km * kn
        a[3, i] = kn
    return a
