"""A flight with a known rate model, for the log readers' positive cases: three decoupled axes
w' = b u(t - lag) - d w - c at 1 kHz under a P rate loop tracking a multi-sine, the command
through a first-order motor lag T; recorded as an autopilot would (snapshots at a log rate), as a
tlog (HIGHRES_IMU, ACTUATOR_CONTROL_TARGET) and as a DataFlash log (RATE, IMU, CTUN, PARM)."""

from __future__ import annotations

import math
import struct

import numpy as np

from harness.bench.identify import AMPLITUDE, BIAS, DAMPING, EFFECTIVENESS, G, HOVER, TIME_CONSTANT  # noqa: F401
from harness.bench.identify import known_flight as fly

MASS = 0.298                           # kg, with the Hummingbird's airframe (motor outputs)
INERTIA = (5.6e-3, 5.6e-3, 8.9e-3)     # kg m^2: the torque per unit command is b J


def motor_outputs(cmd: np.ndarray, thrust: np.ndarray, airframe) -> np.ndarray:
    """The outputs (speed / max_speed) that give torque b J u and thrust m g u / u_hover (the
    commanded torque, before the motors' lag) on ``airframe`` (onboard.airframe.Airframe)."""
    from onboard.control.allocation import effectiveness_matrix

    B = effectiveness_matrix(airframe)
    wrench = np.column_stack([cmd * np.array(EFFECTIVENESS) * np.array(INERTIA), MASS * G * thrust / HOVER])
    forces = np.clip(np.linalg.solve(B, wrench.T).T, 1e-4, None)
    return np.sqrt(forces / airframe.kn) / airframe.max_speed


def _every(rate_hz: float):
    return int(round(1000.0 / rate_hz))


def esc_speeds(motors: np.ndarray, max_speed: float, dt: float = 0.001) -> np.ndarray:
    """The rotor speeds (rad/s) the motors reach: each output through the PT1 of TIME_CONSTANT."""
    e = math.exp(-dt / TIME_CONSTANT)
    out = np.empty_like(motors)
    y = motors[0] * max_speed
    for k in range(len(motors)):
        out[k] = y
        y = e * y + (1.0 - e) * motors[k] * max_speed
    return out


def write_tlog(path, rate_hz: float, seconds: float = 30.0, airframe=None, torque_command: bool = True,
               esc: bool = False):
    from protocol.dialect import mavlink
    from protocol.tlog import TlogWriter

    t, gyro, cmd, thrust, accel = fly(seconds)
    motors = motor_outputs(cmd, thrust, airframe) if airframe is not None else None
    speeds = esc_speeds(motors, airframe.max_speed) if esc and motors is not None else None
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
            if torque_command:
                w.write(mav.actuator_control_target_encode(t_us, 0, list(cmd[k]) + [thrust[k], 0, 0, 0, 0])
                        .pack(mav), t0 + t_us)
            if speeds is not None:
                rpm = [int(round(n * 60.0 / (2.0 * math.pi))) for n in speeds[k]]
                w.write(mav.esc_status_encode(0, t_us, rpm, [0.0] * 4, [0.0] * 4).pack(mav), t0 + t_us)
            if motors is not None:
                pwm = [int(round(1000 + 1000 * m)) for m in motors[k]] + [0] * 4
                w.write(mav.servo_output_raw_encode(t_us & 0xFFFFFFFF, 0, *pwm).pack(mav), t0 + t_us)


# ------------------------------------------------------------------ DataFlash
_FMT_ID = 128


def _fmt_record(msg_id, name, fmt, columns):
    size = 3 + struct.calcsize("<" + "".join(_CHAR[c] for c in fmt))
    return struct.pack("<BBBBB4s16s64s", 0xA3, 0x95, _FMT_ID, msg_id, size, name.encode(), fmt.encode(),
                       columns.encode())


_CHAR = {"Q": "Q", "f": "f", "B": "B", "N": "16s", "Z": "64s", "n": "4s", "I": "I", "H": "H"}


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
           _fmt_record(134, "CTUN", "Qff", "TimeUS,ThO,ThH"),
           _fmt_record(135, "GPS", "QBBIH", "TimeUS,I,Status,GMS,GWk")]
    out.append(_record(130, "QZ", 1, "ArduCopter V4.5.0"))
    # a GPS time as a real log has: without one DFReader parses every record to find a clock
    out.append(_record(135, "QBBIH", 500, 0, 3, 345_600_000, 2300))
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
