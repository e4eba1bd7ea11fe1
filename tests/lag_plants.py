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
    steps, ``delay_steps`` late, quantised to whole RPM, Gaussian noise ``noise`` [rad/s] (one for
    all motors, or one per motor)."""

    def __init__(self, gains, time_constants, dt, esc_period, delay_steps=0, noise=2.0, seed=1):
        self.gains = list(gains)
        self.alpha = [1.0 - math.exp(-dt / t) for t in time_constants]
        self.speeds = [0.0] * len(gains)
        self.esc_period = esc_period
        self.past = [[0.0] * len(gains) for _ in range(delay_steps + 1)]
        self.noise = list(noise) if isinstance(noise, (list, tuple)) else [noise] * len(gains)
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
        return [round((n + s * float(self.rng.normal())) / RPM) * RPM for n, s in zip(old, self.noise)]

    def step(self, commands):
        for i, c in enumerate(commands):
            self.speeds[i] += self.alpha[i] * (self.gains[i] * c - self.speeds[i])
        self.past.insert(0, list(self.speeds))
        self.past.pop()


class RigidAxis:
    """Truth: J w_dot + D w + b = tau, tau = 1 / (1 + T s) tau_cmd; exact discretisation of the
    linear system [w, tau] for a command held over each step (plain floats in the loop)."""

    def __init__(self, J, D, T, dt, bias=0.0):
        from scipy.linalg import expm
        A = np.array([[-D / J, 1.0 / J, -1.0 / J], [0.0, -1.0 / T, 0.0], [0.0, 0.0, 0.0]])
        B = np.array([[0.0], [1.0 / T], [0.0]])
        M = np.zeros((4, 4))
        M[:3, :3] = A
        M[:3, 3:] = B
        E = expm(M * dt)
        self.F = [[float(v) for v in row] for row in E[:3, :3]]
        self.G = [float(v) for v in E[:3, 3]]
        self.x = [0.0, 0.0, float(bias)]           # w, tau, b

    @property
    def rate(self):
        return self.x[0]

    def step(self, tau_cmd):
        F, G, x = self.F, self.G, self.x
        self.x = [F[i][0] * x[0] + F[i][1] * x[1] + F[i][2] * x[2] + G[i] * tau_cmd for i in range(3)]


def calibration_axis(seconds, dt, J, D, T, noise, bias=0.0, seed=0, amplitude=0.8, kp=None, reference=False):
    """One axis flown through the calibration manoeuvre: +-0.8 rad/s doublets (1 s period) through
    a 0.1 s first-order reference, P + feed-forward rate control on the noisy gyro. Yields
    (measured rate, torque command) per step, and with ``reference`` the reference rate too."""
    rng = np.random.default_rng(seed)
    plant = RigidAxis(J, D, T, dt, bias)
    kp = 5.0 * J if kp is None else kp           # rate loop bandwidth 5 rad/s
    a = 1.0 - math.exp(-dt / 0.1)
    ref = 0.0
    for k in range(int(round(seconds / dt))):
        t = k * dt
        target = amplitude * doublet(t, 1.0, 0.5)
        ref_dot = (target - ref) / 0.1
        ref += a * (target - ref)
        meas = plant.rate + noise * float(rng.normal())
        tau = J * ref_dot + D * ref + kp * (ref - meas)
        if reference:
            yield [meas, 0.0, 0.0], [tau, 0.0, 0.0], [ref, 0.0, 0.0]
        else:
            yield [meas, 0.0, 0.0], [tau, 0.0, 0.0]
        plant.step(tau)
