"""Plain-float plants for the lag-estimator tests: PT1 motors with ESC telemetry, and one rigid axis."""

import math

import numpy as np

RPM = 2.0 * math.pi / 60.0


def doublet(t, period=1.0, start=0.0):
    """+1 for the first half of each period, -1 for the second half (0 before ``start``)."""
    if t < start:
        return 0.0
    return 1.0 if ((t - start) % period) < 0.5 * period else -1.0


def motor_commands(seconds, dt, n_motors=4, hover=500.0, amplitude=40.0, dither=5.0, seed=0):
    """Calibration-like motor commands [rad/s]: hover + roll, pitch and yaw doublets (1 s periods,
    one axis at a time, each motor with its mixer sign) + white controller activity."""
    rng = np.random.default_rng(seed)
    signs = [(1, 1, 1), (-1, 1, -1), (-1, -1, 1), (1, -1, -1)]
    for k in range(int(round(seconds / dt))):
        t = k * dt
        phase = int(t // 3.0) % 3           # 3 s of roll, then pitch, then yaw
        s = doublet(t)
        noise = rng.normal(size=n_motors) * dither
        yield [hover + amplitude * s * signs[i % 4][phase] + float(noise[i]) for i in range(n_motors)]


class Pt1MotorsWithEsc:
    """Truth: n_i = K_i / (1 + T_i s) n_cmd,i (exact ZOH), ESC samples every ``esc_period`` control
    steps, ``delay_steps`` late, quantised to whole RPM, Gaussian noise ``noise`` [rad/s]."""

    def __init__(self, gains, time_constants, dt, esc_period, delay_steps=0, noise=2.0, seed=1):
        self.gains = list(gains)
        self.alpha = [1.0 - math.exp(-dt / t) for t in time_constants]
        self.speeds = [0.0] * len(gains)
        self.esc_period = esc_period
        self.past = [[0.0] * len(gains) for _ in range(delay_steps + 1)]
        self.noise = noise
        self.rng = np.random.default_rng(seed)
        self.k = 0

    def start(self, speeds):
        self.speeds = list(speeds)
        self.past = [list(speeds) for _ in self.past]

    def esc(self):
        """The ESC sample available at this step, or None."""
        self.k += 1
        if (self.k - 1) % self.esc_period:
            return None
        old = self.past[-1]
        return [round((n + self.noise * float(self.rng.normal())) / RPM) * RPM for n in old]

    def step(self, commands):
        for i, c in enumerate(commands):
            self.speeds[i] += self.alpha[i] * (self.gains[i] * c - self.speeds[i])
        self.past.insert(0, list(self.speeds))
        self.past.pop()
