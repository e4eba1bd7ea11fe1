"""Per-motor steady-state gain estimation and compensation (thesis sec. 3.4, fig. 3.3-3.4).

The thesis models each motor as a first-order lag with gain, n_i(s) = K / (1 + T s) n_cmd,i(s),
and found T = 0.05 s, K = 0.9 on the Hummingbird: a motor reaches only K * n_cmd. With the
measured speeds (ESC_STATUS) the gain of every motor is estimated and divided out.

Model. The class keeps m_i, the response of a unit-gain PT1 to the commands; with the command
held over a step dt (zero-order hold) the exact discretisation is

    m_i(k+1) = m_i(k) + (1 - exp(-dt / T)) (n_cmd,i(k) - m_i(k))          (``predict``)

and the measurement is n_meas,i = K_i m_i + noise. Exponentially forgotten least squares for
K_i (time constant tau_f, the forgetting per sample beta = exp(-elapsed / tau_f), elapsed = the
time ``predict`` advanced since the previous ``update``):

    S_nm,i = beta S_nm,i + n_meas,i m_i,   S_mm,i = beta S_mm,i + m_i^2,
    K_i = S_nm,i / S_mm,i   clamped to [gain_min, gain_max] = [0.5, 1.5]         (``update``)

A motor learns only while m_i is above ``min_fraction`` (10 %) of max_speed: near standstill
the ESC's reading is poor and the ratio carries no information. A small prior
(S_nm = S_mm = prior_weight, i.e. K = 1) makes the first samples move the gain smoothly.
``compensate`` divides the wanted speeds by the gains (n_cmd = n / K), clamped to max_command.

Call order per control step: ``update(n_meas)`` with the speeds measured at this step (m_i is
then the model at the same instant), then ``predict(n_cmd, dt, T)`` with the command sent
for the next dt. Plain floats only.
"""

from __future__ import annotations

import math
from typing import Sequence

__all__ = ["MotorGainEstimator"]


class MotorGainEstimator:
    """Steady-state gain K_i of each motor from commanded and measured speeds (see module docstring)."""

    def __init__(
        self,
        n_motors: int,
        max_speed: float,
        forgetting_time: float = 2.0,
        min_fraction: float = 0.1,
        gain_min: float = 0.5,
        gain_max: float = 1.5,
        prior_weight: float | None = None,
        max_command: float | None = None,
    ):
        if int(n_motors) != n_motors or n_motors < 1:
            raise ValueError(f"n_motors must be a positive integer, got {n_motors!r}")
        if not (math.isfinite(max_speed) and max_speed > 0.0):
            raise ValueError(f"max_speed must be finite and > 0, got {max_speed!r}")
        if not (math.isfinite(forgetting_time) and forgetting_time > 0.0):
            raise ValueError(f"forgetting_time must be finite and > 0, got {forgetting_time!r}")
        if not (0.0 < gain_min <= 1.0 <= gain_max):
            raise ValueError(f"need 0 < gain_min <= 1 <= gain_max, got {gain_min!r}, {gain_max!r}")
        self.n_motors = int(n_motors)
        self.max_speed = float(max_speed)
        self.forgetting_time = float(forgetting_time)
        self.min_speed_learn = float(min_fraction) * self.max_speed
        self.gain_min = float(gain_min)
        self.gain_max = float(gain_max)
        # default prior: as much information as one sample at 10 % of max speed
        self.prior_weight = (
            float(prior_weight) if prior_weight is not None else (0.1 * self.max_speed) ** 2
        )
        self.max_command = float(max_command) if max_command is not None else self.max_speed
        self.clipped = False
        self.reset()

    def reset(self) -> None:
        """Gains back to 1, model speeds to 0."""
        n = self.n_motors
        w = self.prior_weight
        self.model = [0.0] * n
        self.gains = [1.0] * n
        self._s_nm = [w] * n
        self._s_mm = [w] * n
        self._elapsed = 0.0
        self._beta_elapsed = math.nan  # elapsed time and time constant of the cached forgetting factor
        self._beta_tf = math.nan
        self._beta = 1.0
        self._dt = -1.0
        self._tc = -1.0
        self._a = 0.0

    def restore(self, gains: Sequence[float]) -> None:
        """Start from saved gains (clamped), weighted like the prior: new measurements soon dominate."""
        w = self.prior_weight
        for i, g in enumerate(list(gains)[: self.n_motors]):
            if not math.isfinite(g):
                continue
            g = self.gain_min if g < self.gain_min else (self.gain_max if g > self.gain_max else float(g))
            self.gains[i] = g
            self._s_mm[i] = w
            self._s_nm[i] = w * g

    def predict(self, n_cmd: Sequence[float], dt: float, time_constant: float) -> list[float]:
        """Advance the unit-gain PT1 model by ``dt`` [s] under commands ``n_cmd`` [rad/s]; returns m."""
        if dt != self._dt or time_constant != self._tc:
            self._dt = dt
            self._tc = time_constant
            self._a = 1.0 - math.exp(-dt / time_constant) if time_constant > 0.0 else 1.0
        a = self._a
        model = self.model
        for i in range(self.n_motors):
            c = n_cmd[i]
            if math.isfinite(c):
                model[i] += a * (c - model[i])
        self._elapsed += dt
        return list(model)

    def update(self, n_meas: Sequence[float]) -> None:
        """Learn from speeds measured now [rad/s] (NaN entries are skipped)."""
        elapsed = self._elapsed
        self._elapsed = 0.0
        tf = self.forgetting_time
        if elapsed != self._beta_elapsed or tf != self._beta_tf:  # a fixed rate: one exp, not one per sample
            self._beta_elapsed = elapsed
            self._beta_tf = tf
            self._beta = math.exp(-elapsed / tf)
        beta = self._beta
        isfinite = math.isfinite
        threshold = self.min_speed_learn
        model = self.model
        s_nm = self._s_nm
        s_mm = self._s_mm
        gains = self.gains
        lo = self.gain_min
        hi = self.gain_max
        for i in range(self.n_motors):
            m = model[i]
            n = n_meas[i]
            if m <= threshold or not isfinite(n):
                continue
            s_nm[i] = beta * s_nm[i] + n * m
            s_mm[i] = beta * s_mm[i] + m * m
            k = s_nm[i] / s_mm[i]
            gains[i] = lo if k < lo else (hi if k > hi else k)

    def command(self, n: Sequence[float], lo: float, hi: float, dt: float, time_constant: float,
                controls: list | None = None, scale: float = 1.0) -> list[float]:
        """``compensate(n)``, each command clamped to [lo, hi] (finite), then ``predict`` with those
        commands, in one pass (the control cycle's hot path; the same operations in the same order).
        With ``controls``, also controls[i] = command_i * scale (the normalised actuator outputs).
        ``clipped`` then says whether a command was clamped (the motors will not deliver ``n``)."""
        if dt != self._dt or time_constant != self._tc:
            self._dt = dt
            self._tc = time_constant
            self._a = 1.0 - math.exp(-dt / time_constant) if time_constant > 0.0 else 1.0
        a = self._a
        model = self.model
        top = self.max_command
        out = []
        i = 0
        clipped = False
        for v, k in zip(n, self.gains):
            c = v / k
            if c > top:
                c = top
                clipped = True
            if c < lo:
                c = lo
                clipped = True
            elif c > hi:
                c = hi
                clipped = True
            if c == c:  # finite: the clamp leaves only NaN non-finite
                model[i] += a * (c - model[i])
            out.append(c)
            if controls is not None:
                controls[i] = c * scale
            i += 1
        self._elapsed += dt
        self.clipped = clipped
        return out

    @property
    def alpha(self) -> float:
        """The model's PT1 step factor 1 - exp(-dt / T) of the last ``command``/``predict``."""
        return self._a

    def compensate(self, n: Sequence[float]) -> list[float]:
        """Commands n_cmd,i = n_i / K_i [rad/s] that make the motors reach n_i, at most max_command."""
        top = self.max_command
        out = []
        for v, k in zip(n, self.gains):
            c = v / k
            out.append(top if c > top else c)
        return out
