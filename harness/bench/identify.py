"""arc-identify's cost: a long airborne log at 250 Hz through the identification (segments, the
rates estimator on both held-out halves, the hover RLS, the held-out predictions).

The log is a flight of known rate model (``known_flight``: three decoupled axes under a P rate
loop tracking a multi-sine, 1 kHz, recorded at 250 Hz), built in memory: what is timed is
``identify.pipeline.identify_samples``, not a reader (docs/identify.md gives the readers' cost).
"""

from __future__ import annotations

import functools
import math
import time

import numpy as np

G = 9.80665
EFFECTIVENESS = (200.0, 170.0, 60.0)   # rad/s^2 per unit command
DAMPING = (2.0, 2.0, 1.0)              # 1/s
BIAS = (0.5, -0.3, 0.1)                # rad/s^2
TIME_CONSTANT = 0.03                   # s
HOVER = 0.45
AMPLITUDE = (0.6, 0.6, 0.15)           # rad/s per sine of the reference (yaw: a quad's yaw authority is small)


@functools.lru_cache(maxsize=4)
def known_flight(seconds: float = 30.0, seed: int = 1):
    """(t, gyro, command, thrust, accel) at 1 kHz: w' = b u_lag - d w - c, u_lag = u / (1 + T s)."""
    rng = np.random.default_rng(seed)
    dt = 0.001
    n = int(seconds / dt)
    t = np.arange(n) * dt
    ref = np.zeros((n, 3))
    for a in range(3):
        for k, f in enumerate((0.5, 1.1, 2.3, 3.7, 6.1)):
            ref[:, a] += AMPLITUDE[a] / (1 + k) ** 0.5 * np.sin(2 * math.pi * f * t + 1.7 * a + k)
    kp = [15.0 / b for b in EFFECTIVENESS]
    w = [0.0, 0.0, 0.0]
    lag = [0.0, 0.0, 0.0]
    e = math.exp(-dt / TIME_CONSTANT)
    gyro = np.zeros((n, 3))
    cmd = np.zeros((n, 3))
    noise = rng.normal(0.0, 0.01, (n, 3))
    refl, noisel = ref.tolist(), noise.tolist()
    g_rows, c_rows = [], []
    for k in range(n):
        gr, cr = [0.0] * 3, [0.0] * 3
        for a in range(3):
            meas = w[a] + noisel[k][a]
            u = kp[a] * (refl[k][a] - meas) + BIAS[a] / EFFECTIVENESS[a]
            u = -1.0 if u < -1.0 else (1.0 if u > 1.0 else u)
            gr[a], cr[a] = meas, u
            lag[a] = e * lag[a] + (1.0 - e) * u       # held over the step (ZOH)
            w[a] += dt * (EFFECTIVENESS[a] * lag[a] - DAMPING[a] * w[a] - BIAS[a])
        g_rows.append(gr)
        c_rows.append(cr)
    gyro, cmd = np.array(g_rows), np.array(c_rows)
    thrust = HOVER * (1.0 + 0.05 * np.sin(2 * math.pi * 0.3 * t)) + rng.normal(0.0, 0.002, n)
    accel = np.column_stack([rng.normal(0, 0.2, n), rng.normal(0, 0.2, n),
                             -G * thrust / HOVER + rng.normal(0.0, 0.3, n)])
    return t, gyro, cmd, thrust, accel


def measure_identify(quick: bool) -> dict:
    """Seconds (wall and CPU) to identify a 10-minute (quick: 1-minute) airborne log at 250 Hz."""
    from identify.model import LogSamples
    from identify.pipeline import identify_samples

    seconds = 60.0 if quick else 600.0
    t, gyro, cmd, thrust, accel = known_flight(seconds)
    k = slice(0, None, 4)
    s = LogSamples(t_s=t[k], gyro=gyro[k], command=cmd[k], thrust=thrust[k], motors=None, esc_rad_s=None,
                   accel=accel[k], airborne=np.ones(len(t[k]), dtype=bool), parameters={}, rate_hz=250.0,
                   source="dataflash", vehicle_type="multirotor", autopilot="ardupilot")
    w0, c0 = time.perf_counter(), time.process_time()
    result = identify_samples(s).result
    wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    roll = result["axes"]["roll"]
    return {"identify_log_s": wall, "identify_detail": {
        "log_minutes": seconds / 60.0, "rate_hz": 250.0, "samples": len(s.t_s), "cpu_s": cpu,
        "per_10_minutes_s": wall * 600.0 / seconds,
        "roll_effectiveness_error_pct": 100.0 * (roll["effectiveness"] / EFFECTIVENESS[0] - 1.0)}}
