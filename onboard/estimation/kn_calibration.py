"""Thrust-constant calibration in hover with a known mass (thesis eq. 6.13).

While a steady hover is held for ``duration`` s, every sample adds cos(phi) cos(theta) sum n_i^2
(R33 of the attitude times the rotor speeds squared); at the end

    kn = m g / mean(cos(phi) cos(theta) sum n_i^2)

No I/O and no clock: the caller passes the vehicle time.
"""

from __future__ import annotations

import math

from onboard.estimation.mass_estimator import calibrate_kn
from onboard.rotation import G

MAX_MASS = 100.0       # kg, the largest calibration mass accepted
DEFAULT_DURATION = 5.0  # s, when none (or a non-positive one) is given
MAX_DURATION = 60.0    # s


def mass_problem(mass: float) -> str | None:
    """Why ``mass`` cannot be a calibration mass, or None."""
    if not (math.isfinite(mass) and 0.0 < mass <= MAX_MASS):
        return f"kn calibration: mass must be within 0..100 kg, got {mass}"
    return None


class KnCalibration:
    """One running calibration: started at ``t``, with the known ``mass`` [kg]; ``apply``: store
    the result as ARC_KN."""

    def __init__(self, mass: float, t: float, duration: float, apply: bool) -> None:
        duration = duration if math.isfinite(duration) and duration > 0.0 else DEFAULT_DURATION
        self.mass = mass
        self.end = t + min(duration, MAX_DURATION)
        self.apply = apply
        self.sum = 0.0
        self.count = 0

    def add(self, tilt_cos: float, speeds) -> None:
        """One sample: R33 of the attitude, the rotor speeds [rad/s]."""
        self.sum += tilt_cos * sum(n * n for n in speeds)
        self.count += 1

    def finished(self, t: float) -> bool:
        return not t < self.end

    def result(self) -> float | None:
        """kn [N/(rad/s)^2] of eq. 6.13, or None when no rotor speeds were seen."""
        if self.count == 0 or self.sum <= 0.0:
            return None
        return calibrate_kn([(self.sum / self.count, 1.0)], self.mass, G)
