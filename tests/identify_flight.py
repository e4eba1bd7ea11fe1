"""A flight with a known rate model, for the log readers' positive cases: three decoupled axes
w' = b u(t - lag) - d w - c at 1 kHz under a P rate loop tracking a multi-sine, the command
through a first-order motor lag T; recorded as an autopilot would (snapshots at a log rate), as a
tlog (HIGHRES_IMU, ACTUATOR_CONTROL_TARGET) and as a DataFlash log (RATE, IMU, CTUN, PARM)."""

from __future__ import annotations

import functools
import math
import struct

import numpy as np

G = 9.80665
EFFECTIVENESS = (200.0, 170.0, 60.0)   # rad/s^2 per unit command
DAMPING = (2.0, 2.0, 1.0)              # 1/s
BIAS = (0.5, -0.3, 0.1)                # rad/s^2
TIME_CONSTANT = 0.03                   # s
HOVER = 0.45


@functools.lru_cache(maxsize=4)
def fly(seconds: float = 30.0, seed: int = 1):
    """(t, gyro, command, thrust, accel) at 1 kHz."""
    rng = np.random.default_rng(seed)
    dt = 0.001
    n = int(seconds / dt)
    t = np.arange(n) * dt
    freqs = (0.5, 1.1, 2.3, 3.7, 6.1)
    ref = np.zeros((n, 3))
    for a in range(3):
        for k, f in enumerate(freqs):
            ref[:, a] += 0.6 / (1 + k) ** 0.5 * np.sin(2 * math.pi * f * t + 1.7 * a + k)
    kp = [15.0 / b for b in EFFECTIVENESS]
    w = [0.0, 0.0, 0.0]
    lag = [0.0, 0.0, 0.0]
    e = math.exp(-dt / TIME_CONSTANT)
    gyro = np.zeros((n, 3))
    cmd = np.zeros((n, 3))
    noise = rng.normal(0.0, 0.01, (n, 3))
    for k in range(n):
        for a in range(3):
            meas = w[a] + noise[k, a]
            u = kp[a] * (ref[k, a] - meas) + BIAS[a] / EFFECTIVENESS[a]
            u = max(-1.0, min(1.0, u))
            gyro[k, a] = meas
            cmd[k, a] = u
            lag[a] = e * lag[a] + (1.0 - e) * u       # held over the step (ZOH)
            w[a] += dt * (EFFECTIVENESS[a] * lag[a] - DAMPING[a] * w[a] - BIAS[a])
    thrust = HOVER * (1.0 + 0.05 * np.sin(2 * math.pi * 0.3 * t)) + rng.normal(0.0, 0.002, n)
    accel = np.column_stack([rng.normal(0, 0.2, n), rng.normal(0, 0.2, n),
                             -G * thrust / HOVER + rng.normal(0.0, 0.3, n)])
    return t, gyro, cmd, thrust, accel


def _every(rate_hz: float):
    return int(round(1000.0 / rate_hz))


def write_tlog(path, rate_hz: float, seconds: float = 30.0):
    from protocol.dialect import mavlink
    from protocol.tlog import TlogWriter

    t, gyro, cmd, thrust, accel = fly(seconds)
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    step = _every(rate_hz)
    t0 = 1_700_000_000_000_000
    with TlogWriter(path) as w:
        for k in range(0, len(t), step):
            t_us = int(t[k] * 1e6) + 1000
            if k % 1000 == 0:
                w.write(mav.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 129, 0, 4).pack(mav),
                        t0 + t_us)
                w.write(mav.extended_sys_state_encode(0, mavlink.MAV_LANDED_STATE_IN_AIR).pack(mav), t0 + t_us)
            w.write(mav.highres_imu_encode(t_us, *accel[k], *gyro[k], 0, 0, 0, 0, 0, 0, 20.0, 0x3F).pack(mav), t0 + t_us)
            w.write(mav.actuator_control_target_encode(t_us, 0, list(cmd[k]) + [thrust[k], 0, 0, 0, 0]).pack(mav),
                    t0 + t_us)


# ------------------------------------------------------------------ DataFlash
_FMT_ID = 128


def _fmt_record(msg_id, name, fmt, columns):
    size = 3 + struct.calcsize("<" + "".join(_CHAR[c] for c in fmt))
    return struct.pack("<BBBBB4s16s64s", 0xA3, 0x95, _FMT_ID, msg_id, size, name.encode(), fmt.encode(),
                       columns.encode())


_CHAR = {"Q": "Q", "f": "f", "B": "B", "N": "16s", "Z": "64s", "n": "4s"}


def _record(msg_id, fmt, *values):
    vals = [v.encode() if isinstance(v, str) else v for v in values]
    return struct.pack("<BBB" + "".join(_CHAR[c] for c in fmt), 0xA3, 0x95, msg_id, *vals)


def write_dataflash(path, rate_hz: float, seconds: float = 30.0, events: bool = True):
    t, gyro, cmd, thrust, accel = fly(seconds)
    deg = 180.0 / math.pi
    step = _every(rate_hz)
    out = [_fmt_record(_FMT_ID, "FMT", "BBnNZ", "Type,Length,Name,Format,Columns"),
           _fmt_record(129, "PARM", "QNf", "TimeUS,Name,Value"),
           _fmt_record(130, "MSG", "QZ", "TimeUS,Message"),
           _fmt_record(131, "EV", "QB", "TimeUS,Id"),
           _fmt_record(132, "RATE", "Qffffffffffff", "TimeUS,RDes,R,ROut,PDes,P,POut,YDes,Y,YOut,ADes,A,AOut"),
           _fmt_record(133, "IMU", "QBffffff", "TimeUS,I,GyrX,GyrY,GyrZ,AccX,AccY,AccZ"),
           _fmt_record(134, "CTUN", "Qff", "TimeUS,ThO,ThH")]
    out.append(_record(130, "QZ", 1, "ArduCopter V4.5.0"))
    for name, value in (("FRAME_CLASS", 1.0), ("MOT_THST_HOVER", HOVER), ("MOT_THST_EXPO", 0.0)):
        out.append(_record(129, "QNf", 2, name, value))
    if events:
        out.append(_record(131, "QB", 1000, 10))
        out.append(_record(131, "QB", 2000, 28))
    for k in range(0, len(t), step):
        us = int(t[k] * 1e6) + 1000
        g = gyro[k] * deg
        out.append(_record(132, "Qffffffffffff", us, 0.0, g[0], cmd[k, 0], 0.0, g[1], cmd[k, 1], 0.0, g[2], cmd[k, 2],
                           0.0, 0.0, thrust[k]))
        out.append(_record(133, "QBffffff", us, 0, *gyro[k], *accel[k]))
        out.append(_record(134, "Qff", us, thrust[k], HOVER))
    with open(path, "wb") as f:
        f.write(b"".join(out))
