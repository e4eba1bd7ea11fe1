"""First-order reference model of the angular rates (thesis fig. 5.2, "Reference model").

Per axis the reference rate follows the desired rate through a first-order lag

    w_ref_dot = (w_des - w_ref) / tau_ref

integrated exactly over one control step (zero-order hold on ``w_des``), so the model is stable
for any step ``dt`` and matches the continuous model at the sample instants.  ``tau_ref`` encodes
the transient the closed loop should have; it must stay achievable by the actuators (thesis
sec. 4.2.1).

The MRAC law needs both ``w_ref`` and ``w_ref_dot`` (the ``T(w_dot_des)`` part of the regressor
F, eq. 5.19).  ``w_ref_dot`` is returned as the mean acceleration over the step,
(w_ref[k+1] - w_ref[k]) / dt, the acceleration the controller asks the plant for during that step.
(The derivative at the start of the step, (w_des - w_ref)/tau, is larger by the factor
dt / (tau (1 - exp(-dt/tau))) and biased the inertia estimate 0.5 % low at tau = 0.1 s, 1 kHz.)

Pure: plain floats, no clock, no I/O.
"""

from __future__ import annotations

import math


class FirstOrderReference:
    """Three independent first-order reference models, one per body axis."""

    __slots__ = ("tau", "rate_x", "rate_y", "rate_z", "accel_x", "accel_y", "accel_z", "_dt", "_alpha")

    def __init__(self, tau: float) -> None:
        if not tau > 0.0:
            raise ValueError(f"reference model time constant must be > 0 s, got {tau}")
        self.tau = float(tau)
        self._dt = -1.0
        self._alpha = 0.0
        self.reset()

    def reset(self, rate_x: float = 0.0, rate_y: float = 0.0, rate_z: float = 0.0) -> None:
        self.rate_x, self.rate_y, self.rate_z = float(rate_x), float(rate_y), float(rate_z)
        self.accel_x = self.accel_y = self.accel_z = 0.0

    def set_tau(self, tau: float) -> None:
        if not tau > 0.0:
            raise ValueError(f"reference model time constant must be > 0 s, got {tau}")
        self.tau = float(tau)
        self._dt = -1.0  # recompute the discrete pole on the next step

    def step(self, des_x: float, des_y: float, des_z: float, dt: float) -> None:
        """Advance by ``dt`` seconds towards the desired rates (rad/s)."""
        if dt != self._dt:
            self._dt = dt
            self._alpha = 1.0 - math.exp(-dt / self.tau)
        a = self._alpha
        gain = a / dt
        ex = des_x - self.rate_x
        ey = des_y - self.rate_y
        ez = des_z - self.rate_z
        self.accel_x = ex * gain
        self.accel_y = ey * gain
        self.accel_z = ez * gain
        self.rate_x += ex * a
        self.rate_y += ey * a
        self.rate_z += ez * a
