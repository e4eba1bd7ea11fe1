"""Baseline proportional rate controller (thesis sec. 2.2 fig. 2.4 and sec. 7.1.2).

The AscTec Simulink SDK's default low-level law, the benchmark the adaptive controller is
compared against: per body axis

    tau = -Kp * (w - w_des)              (L, M, N) = -(Kp_x (p - p_des), Kp_y (q - q_des), Kp_z (r - r_des))

with no model of the inertia. Optionally the torque is clamped per axis to +-tau_max.
Plain floats, no state besides the gains.
"""

from __future__ import annotations

import math
from typing import Sequence

__all__ = ["ProportionalRateController"]


def _triple(value, name: str) -> tuple[float, float, float]:
    if isinstance(value, (int, float)):
        values = (float(value),) * 3
    else:
        values = tuple(float(v) for v in value)
    if len(values) != 3 or not all(math.isfinite(v) and v >= 0.0 for v in values):
        raise ValueError(f"{name} must be one or three finite numbers >= 0, got {value!r}")
    return values  # type: ignore[return-value]


class ProportionalRateController:
    """tau = -Kp (w - w_des) per axis.

    ``kp``: gain [N m / (rad/s)], one value or (x, y, z); ``torque_limit``: optional
    per-axis bound [N m], one value or (x, y, z), None for no bound.
    """

    def __init__(self, kp: float | Sequence[float], torque_limit: float | Sequence[float] | None = None):
        self.kp = _triple(kp, "kp")
        self.torque_limit = None if torque_limit is None else _triple(torque_limit, "torque_limit")

    def set_gains(self, kp: float | Sequence[float]) -> None:
        self.kp = _triple(kp, "kp")

    def update(
        self, p: float, q: float, r: float, p_des: float, q_des: float, r_des: float
    ) -> tuple[float, float, float]:
        """Torque (L, M, N) [N m] for body rates (p, q, r) and desired rates [rad/s]."""
        kx, ky, kz = self.kp
        L = -kx * (p - p_des)
        M = -ky * (q - q_des)
        N = -kz * (r - r_des)
        limit = self.torque_limit
        if limit is not None:
            lx, ly, lz = limit
            L = -lx if L < -lx else (lx if L > lx else L)
            M = -ly if M < -ly else (ly if M > ly else M)
            N = -lz if N < -lz else (lz if N > lz else N)
        return (L, M, N)
