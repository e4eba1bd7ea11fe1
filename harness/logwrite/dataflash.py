"""A recorded flight as an ArduPilot DataFlash log (.bin), read back by pymavlink's DFReader.

Format: every message is ``0xA3 0x95 TYPE`` then its fields packed little-endian; the FMT
message (type 128, itself described first) defines each type: Type (B), Length (B, whole message),
Name (char[4]), Format (char[16], one letter per field: Q uint64, B uint8, H uint16, I uint32, f float,
N char[16], Z char[64]) and Columns (char[64], comma-separated).

Messages, in ArduPilot's names and units:
  MSG   the firmware line ("ArduCopter ...": DFReader tells the vehicle type from it) and the frame
  PARM  FRAME_CLASS (1 quad, 2 hexa, 3 octa), FRAME_TYPE (0 plus, 1 X), MOT_THST_HOVER (hover throttle
        of the onboard's mass estimate), MOT_THST_EXPO = 1 (thrust proportional to throttle squared),
        MOT_PWM_MIN/MAX 1000/2000, MOT_SPIN_MIN 0 / MOT_SPIN_MAX 1, SCHED_LOOP_RATE (the sensor rate)
  IMU   GyrX/Y/Z rad/s, AccX/Y/Z m/s^2 (what the autopilot received)
  RATE  RDes/R/ROut, PDes/P/POut, YDes/Y/YOut: rates in deg/s as ArduPilot logs them, the outputs
        the normalised torque commands (identify.authority), AOut the collective throttle
  RCOU  C1..C8 PWM us = 1000 + 1000 n_cmd / n_max
  ESC   RPM per Instance, at the ESC telemetry's rate (none without it)
  CTUN  ThO throttle output (sqrt of the normalised thrust: MOT_THST_EXPO = 1), ThH hover throttle,
        Alt m, CRt climb rate m/s
  ATT   Roll, Pitch, Yaw deg
  ARM   ArmState (1 armed, 0 disarmed), ArmChecks, Forced, Method: on each arming and disarming
  EV    the events ArduCopter logs with them (AP_Logger's LogEvent): ARMED 10 / DISARMED 11 with each
        ARM, and its land detector's NOT_LANDED 28 on take-off and LAND_COMPLETE_MAYBE 17 then
        LAND_COMPLETE 18 on touch-down (ArduCopter's set_land_complete); a log that starts landed
        has no event for it (Copter starts landed), one that starts in the air a NOT_LANDED first
"""

from __future__ import annotations

import math
import struct

import numpy as np

from harness.logwrite.flight import FlightLog, rpm

HEAD = b"\xa3\x95"
FMT_TYPE = 128
_CODES = {"Q": "Q", "B": "B", "H": "H", "I": "I", "f": "f", "N": "16s", "Z": "64s", "n": "4s", "i": "i"}
FRAME_CLASS = {4: 1, 6: 2, 8: 3}

MESSAGES = [  # (type id, name, format, columns)
    (129, "PARM", "QNf", "TimeUS,Name,Value"),
    (130, "MSG", "QZ", "TimeUS,Message"),
    (131, "IMU", "QBffffff", "TimeUS,I,GyrX,GyrY,GyrZ,AccX,AccY,AccZ"),
    (132, "RATE", "Qffffffffffff", "TimeUS,RDes,R,ROut,PDes,P,POut,YDes,Y,YOut,ADes,A,AOut"),
    (133, "RCOU", "QHHHHHHHH", "TimeUS,C1,C2,C3,C4,C5,C6,C7,C8"),
    (134, "ESC", "QBff", "TimeUS,Instance,RPM,Volt"),
    (135, "CTUN", "Qfffff", "TimeUS,ThI,ThO,ThH,Alt,CRt"),
    (136, "ATT", "Qffffff", "TimeUS,DesRoll,Roll,DesPitch,Pitch,DesYaw,Yaw"),
    (137, "EV", "QB", "TimeUS,Id"),
    (138, "ARM", "QBIBB", "TimeUS,ArmState,ArmChecks,Forced,Method"),
]
# AP_Logger's LogEvent ids
EV_ARMED, EV_DISARMED, EV_LAND_COMPLETE_MAYBE, EV_LAND_COMPLETE, EV_NOT_LANDED = 10, 11, 17, 18, 28
_ARM_CHECKS_ALL = 1               # ARMING_CHECK bit 0: all checks enabled
_ARM_METHOD_MAVLINK = 2           # AP_Arming::Method::MAVLINK
_STRUCTS = {name: (type_id, struct.Struct("<" + "".join(_CODES[c] for c in fmt)))
            for type_id, name, fmt, _cols in MESSAGES}
_FMT_STRUCT = struct.Struct("<BB4s16s64s")


def _fmt_message(type_id: int, name: str, fmt: str, columns: str, length: int) -> bytes:
    return HEAD + bytes([FMT_TYPE]) + _FMT_STRUCT.pack(type_id, length, name.encode(), fmt.encode(), columns.encode())


def _message(name: str, *values) -> bytes:
    type_id, packer = _STRUCTS[name]
    return HEAD + bytes([type_id]) + packer.pack(*values)


def frame_type(flight: FlightLog) -> int:
    """ArduPilot's FRAME_TYPE: 0 plus when a rotor sits on the x axis, else 1 X."""
    return 0 if any(abs(y) < 1e-6 * max(abs(x), 1e-9) for x, y, _z, _s in flight.rotors) else 1


def parameters(flight: FlightLog) -> dict[str, float]:
    hover = flight.hover_thrust_estimate
    return {"FRAME_CLASS": FRAME_CLASS.get(flight.n_rotors, 1), "FRAME_TYPE": frame_type(flight),
            "MOT_THST_HOVER": math.sqrt(max(hover, 0.0)), "MOT_THST_EXPO": 1.0, "MOT_PWM_MIN": 1000,
            "MOT_PWM_MAX": 2000, "MOT_SPIN_MIN": 0.0, "MOT_SPIN_MAX": 1.0, "MOT_SPIN_ARM": 0.0,
            "SCHED_LOOP_RATE": int(flight.sensor_rate_hz)}


def _euler_deg(q):
    w, x, y, z = q
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return math.degrees(roll), math.degrees(pitch), math.degrees(yaw)


def write_dataflash(flight: FlightLog, path) -> int:
    """Write ``flight`` as a DataFlash .bin; returns the number of messages after the FMTs."""
    out = [_fmt_message(FMT_TYPE, "FMT", "BBnNZ", "Type,Length,Name,Format,Columns", 3 + _FMT_STRUCT.size)]
    for type_id, name, fmt, cols in MESSAGES:
        out.append(_fmt_message(type_id, name, fmt, cols, 3 + _STRUCTS[name][1].size))
    d = flight.data
    t = d["t_us"].astype(np.int64)
    t0 = int(t[0]) if len(t) else 0
    count = 0
    frame = {1: "QUAD", 2: "HEXA", 3: "OCTA"}[FRAME_CLASS.get(flight.n_rotors, 1)]
    for text in ("ArduCopter V4.5.0 (ARC simulated flight)", f"Frame: {frame}/{'PLUS' if frame_type(flight) == 0 else 'X'}"):
        out.append(_message("MSG", t0, text.encode()))
        count += 1
    for name, value in parameters(flight).items():
        out.append(_message("PARM", t0, name.encode(), float(value)))
        count += 1
    torque = flight.torque_normalised
    thrust = flight.thrust_normalised
    throttle = np.sqrt(np.clip(thrust, 0.0, None))
    hover_throttle = math.sqrt(max(flight.hover_thrust_estimate, 0.0))
    pwm = np.clip(np.rint(1000.0 + 1000.0 * d["motors"]), 1000, 2000).astype(int)
    speeds = rpm(d["rotor_speed"])
    gyro_deg = np.degrees(d["gyro"])
    sp_deg = np.degrees(d["rate_sp"])
    n = flight.n_rotors
    esc_rows = flight.esc_rows()
    events = _events(d["armed"], d["landed"])
    for k in range(len(t)):
        ts = int(t[k])
        for name, values in events.get(k, ()):
            out.append(_message(name, ts, *values))
            count += 1
        g, a = d["gyro"][k], d["accel"][k]
        out.append(_message("IMU", ts, 0, *g, *a))
        out.append(_message("RATE", ts, sp_deg[k, 0], gyro_deg[k, 0], torque[k, 0], sp_deg[k, 1], gyro_deg[k, 1],
                            torque[k, 1], sp_deg[k, 2], gyro_deg[k, 2], torque[k, 2], 0.0, 0.0, throttle[k]))
        channels = [int(pwm[k, i]) if i < n else 0 for i in range(8)]
        out.append(_message("RCOU", ts, *channels))
        if esc_rows[k]:
            for i in range(n):
                out.append(_message("ESC", ts, i, float(speeds[k, i]), float(d["battery_v"][k])))
            count += n
        out.append(_message("CTUN", ts, throttle[k], throttle[k], hover_throttle, -float(d["position"][k, 2]),
                            -float(d["velocity"][k, 2])))
        out.append(_message("ATT", ts, 0.0, *_interleave(_euler_deg(d["q"][k]))))
        count += 4
    with open(path, "wb") as f:
        f.write(b"".join(out))
    return count


def _events(armed, landed) -> dict[int, list]:
    """Row index -> the ARM and EV messages ArduCopter writes at that row, in its order: arming before
    take-off, touch-down before disarming."""
    out: dict[int, list] = {}
    was_armed, was_landed = False, True                 # before the log: disarmed, on the ground
    for k in range(len(armed)):
        now_armed, now_landed = bool(armed[k]), bool(landed[k])
        rows = out.setdefault(k, [])
        if now_armed and not was_armed:
            rows += [("ARM", (1, _ARM_CHECKS_ALL, 0, _ARM_METHOD_MAVLINK)), ("EV", (EV_ARMED,))]
        if now_landed != was_landed:
            rows += [("EV", (EV_LAND_COMPLETE_MAYBE,)), ("EV", (EV_LAND_COMPLETE,))] if now_landed \
                else [("EV", (EV_NOT_LANDED,))]
        if was_armed and not now_armed:
            rows += [("ARM", (0, 0, 0, _ARM_METHOD_MAVLINK)), ("EV", (EV_DISARMED,))]
        if not rows:
            del out[k]
        was_armed, was_landed = now_armed, now_landed
    return out


def _interleave(euler):
    """(Roll, DesPitch, Pitch, DesYaw, Yaw) after DesRoll: the desired angles are not recorded (0)."""
    roll, pitch, yaw = euler
    return roll, 0.0, pitch, 0.0, yaw
