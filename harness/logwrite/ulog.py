"""A recorded flight as a PX4 ULog (.ulg), the topics and parameters PX4's logger writes.

The file format (docs.px4.io, "ULog File Format", version 1): a 16-byte header (magic
``ULog\\x01\\x12\\x35``, version, start timestamp in us), the flag bits message, then the definitions
(format 'F', information 'I', parameter 'P' messages) and the data section (subscriptions 'A',
data 'D', one message per sample, fields packed little-endian in the order of their format).
pyulog writes ULog only back from a file it has parsed (``ULog.write_ulog``), so the definitions
and the data are written here, and read back with pyulog in the tests.

Topics (PX4 names and units):
  sensor_combined            gyro_rad [3] (rad/s), accelerometer_m_s2 [3]: the samples the autopilot received
  vehicle_angular_velocity   xyz [3] rad/s, xyz_derivative [3] rad/s^2 (first difference)
  vehicle_torque_setpoint    xyz [3]: torque command / torque authority (identify.authority), -1..1
  vehicle_thrust_setpoint    xyz [3]: (0, 0, -thrust / (n T_max)), body z up is negative
  vehicle_rates_setpoint     roll, pitch, yaw rad/s
  actuator_motors            control [12]: rotor commands n_cmd / n_max, 0..1 (NaN for unused)
  esc_status                 esc_count, esc[8].esc_rpm (rotor speeds, RPM), at the ESC telemetry's rate
                             (none without it)
  vehicle_attitude           q [4] (w, x, y, z)
  vehicle_local_position     x, y, z, vx, vy, vz (NED, m, m/s)
  vehicle_land_detected      landed (on a change and once a second)
Parameters: CA_ROTOR_COUNT, CA_ROTORi_PX/PY/PZ (m), CA_ROTORi_CT (T_max, N), CA_ROTORi_KM (km, m;
positive for a ccw rotor), MPC_THR_HOVER (the hover thrust of the onboard's mass estimate),
THR_MDL_FAC = 1 (thrust proportional to the command squared), IMU_GYRO_RATEMAX (the sensor rate),
MAV_TYPE (2 quad, 13 hexa, 14 octo), SDLOG_PROFILE.
"""

from __future__ import annotations

import struct

import numpy as np

from harness.logwrite.flight import FlightLog, rpm

MAGIC = b"ULog\x01\x12\x35"
_TYPES = {"uint64_t": "Q", "int32_t": "i", "uint32_t": "I", "uint16_t": "H", "uint8_t": "B", "bool": "?",
          "float": "f", "int8_t": "b"}
MAV_TYPE = {4: 2, 6: 13, 8: 14}


def _msg(kind: str, payload: bytes) -> bytes:
    return struct.pack("<HB", len(payload), ord(kind)) + payload


def _key_value(type_name: str, name: str, value) -> bytes:
    key = f"{type_name} {name}".encode()
    if type_name == "float":
        data = struct.pack("<f", value)
    elif type_name == "int32_t":
        data = struct.pack("<i", int(value))
    else:  # char[N]
        data = value.encode()
    return struct.pack("<B", len(key)) + key + data


class _Topic:
    """One topic's format and its packer (fields flattened: arrays become repeated codes)."""

    def __init__(self, name: str, fields: list[tuple[str, str, int]]):
        self.name = name
        self.fields = fields  # (type, name, array length or 0)
        codes = "".join(_TYPES[t] * (n or 1) for t, _name, n in fields if t in _TYPES)
        self.struct = struct.Struct("<" + codes) if all(t in _TYPES for t, _n, _a in fields) else None

    def format_text(self) -> str:
        return self.name + ":" + "".join(f"{t}[{n}] {f};" if n else f"{t} {f};" for t, f, n in self.fields)


ESC_REPORT = _Topic("esc_report", [("uint64_t", "timestamp", 0), ("int32_t", "esc_rpm", 0),
                                   ("float", "esc_voltage", 0), ("float", "esc_current", 0)])
TOPICS = [
    _Topic("sensor_combined", [("uint64_t", "timestamp", 0), ("float", "gyro_rad", 3),
                               ("uint32_t", "gyro_integral_dt", 0), ("int32_t", "accelerometer_timestamp_relative", 0),
                               ("float", "accelerometer_m_s2", 3), ("uint32_t", "accelerometer_integral_dt", 0)]),
    _Topic("vehicle_angular_velocity", [("uint64_t", "timestamp", 0), ("uint64_t", "timestamp_sample", 0),
                                        ("float", "xyz", 3), ("float", "xyz_derivative", 3)]),
    _Topic("vehicle_torque_setpoint", [("uint64_t", "timestamp", 0), ("uint64_t", "timestamp_sample", 0),
                                       ("float", "xyz", 3)]),
    _Topic("vehicle_thrust_setpoint", [("uint64_t", "timestamp", 0), ("uint64_t", "timestamp_sample", 0),
                                       ("float", "xyz", 3)]),
    _Topic("vehicle_rates_setpoint", [("uint64_t", "timestamp", 0), ("float", "roll", 0), ("float", "pitch", 0),
                                      ("float", "yaw", 0), ("float", "thrust_body", 3)]),
    _Topic("actuator_motors", [("uint64_t", "timestamp", 0), ("uint64_t", "timestamp_sample", 0),
                               ("float", "control", 12), ("uint16_t", "reversible_flags", 0)]),
    _Topic("esc_status", [("uint64_t", "timestamp", 0), ("uint8_t", "esc_count", 0), ("esc_report", "esc", 8)]),
    _Topic("vehicle_attitude", [("uint64_t", "timestamp", 0), ("uint64_t", "timestamp_sample", 0),
                                ("float", "q", 4)]),
    _Topic("vehicle_local_position", [("uint64_t", "timestamp", 0), ("uint64_t", "timestamp_sample", 0),
                                      ("float", "x", 0), ("float", "y", 0), ("float", "z", 0),
                                      ("float", "vx", 0), ("float", "vy", 0), ("float", "vz", 0)]),
    _Topic("vehicle_land_detected", [("uint64_t", "timestamp", 0), ("bool", "landed", 0),
                                     ("bool", "maybe_landed", 0), ("bool", "ground_contact", 0)]),
]


def parameters(flight: FlightLog) -> dict[str, tuple[str, float]]:
    """PX4's parameters of this airframe: name -> (ULog type, value)."""
    out = {"CA_ROTOR_COUNT": ("int32_t", flight.n_rotors),
           "MAV_TYPE": ("int32_t", MAV_TYPE.get(flight.n_rotors, 2)),
           "MPC_THR_HOVER": ("float", flight.hover_thrust_estimate),
           "THR_MDL_FAC": ("float", 1.0),
           "IMU_GYRO_RATEMAX": ("int32_t", int(flight.sensor_rate_hz)),
           "SDLOG_PROFILE": ("int32_t", 1)}
    for i, (x, y, z, spin) in enumerate(flight.rotors):
        out[f"CA_ROTOR{i}_PX"] = ("float", x)
        out[f"CA_ROTOR{i}_PY"] = ("float", y)
        out[f"CA_ROTOR{i}_PZ"] = ("float", z)
        out[f"CA_ROTOR{i}_CT"] = ("float", flight.rotor_thrust_max)
        out[f"CA_ROTOR{i}_KM"] = ("float", flight.km * (1.0 if spin > 0 else -1.0))
    return out


def _rows(flight: FlightLog):
    """(timestamp, topic index, packed payload) for every data message, in time order."""
    d = flight.data
    t = d["t_us"].astype(np.int64)
    dt_us = int(round(1e6 / flight.log_rate_hz))
    gyro = d["gyro"]
    deriv = np.vstack([np.zeros((1, 3)), np.diff(gyro, axis=0) / (np.diff(t)[:, None] * 1e-6)])
    torque = flight.torque_normalised
    thrust = flight.thrust_normalised
    motors = np.full((len(t), 12), np.nan)
    motors[:, :flight.n_rotors] = d["motors"]
    speeds = np.rint(rpm(d["rotor_speed"])).astype(np.int64)
    structs = [topic.struct for topic in TOPICS]
    esc_rows = flight.esc_rows()
    out = []
    for k in range(len(t)):
        ts = int(t[k])
        g, a = gyro[k], d["accel"][k]
        out.append((ts, 0, structs[0].pack(ts, *g, dt_us, 0, *a, dt_us)))
        out.append((ts, 1, structs[1].pack(ts, ts, *g, *deriv[k])))
        out.append((ts, 2, structs[2].pack(ts, ts, *torque[k])))
        out.append((ts, 3, structs[3].pack(ts, ts, 0.0, 0.0, -thrust[k])))
        sp = d["rate_sp"][k]
        out.append((ts, 4, structs[4].pack(ts, *sp, 0.0, 0.0, -thrust[k])))
        out.append((ts, 5, structs[5].pack(ts, ts, *motors[k], 0)))
        if esc_rows[k]:
            esc = struct.pack("<QB", ts, flight.n_rotors)
            for i in range(8):
                r = int(speeds[k, i]) if i < flight.n_rotors else 0
                esc += struct.pack("<Qiff", ts, r, float(d["battery_v"][k]), 0.0)
            out.append((ts, 6, esc))
        out.append((ts, 7, structs[7].pack(ts, ts, *d["q"][k])))
        p, v = d["position"][k], d["velocity"][k]
        out.append((ts, 8, structs[8].pack(ts, ts, *p, *v)))
    landed = d["landed"]
    last_state, last_t = None, None
    for k in range(len(t)):
        ts = int(t[k])
        if landed[k] != last_state or ts - last_t >= 1_000_000:
            out.append((ts, 9, structs[9].pack(ts, bool(landed[k]), bool(landed[k]), bool(landed[k]))))
            last_state, last_t = landed[k], ts
    return out


def write_ulog(flight: FlightLog, path) -> int:
    """Write ``flight`` as a ULog file; returns the number of data messages."""
    start = int(flight.data["t_us"][0]) if len(flight.data["t_us"]) else 0
    parts = [MAGIC, struct.pack("<BQ", 1, start)]
    parts.append(_msg("B", bytes(8) + bytes(8) + bytes(24)))  # flag bits: no compat/incompat flags, no appended data
    parts.append(_msg("F", ESC_REPORT.format_text().encode()))
    for topic in TOPICS:
        parts.append(_msg("F", topic.format_text().encode()))
    for key, kind, value in (("sys_name", "char[3]", "ARC"), ("ver_hw", "char[4]", "SITL"),
                             ("sys_toolchain", "char[3]", "ARC"), ("time_ref_utc", "int32_t", 0)):
        parts.append(_msg("I", _key_value(kind, key, value)))
    for name, (kind, value) in parameters(flight).items():
        parts.append(_msg("P", _key_value(kind, name, value)))
    for msg_id, topic in enumerate(TOPICS):
        parts.append(_msg("A", struct.pack("<BH", 0, msg_id) + topic.name.encode()))
    rows = _rows(flight)
    rows.sort(key=lambda row: row[0])  # stable: within a sample, the topic order above
    for _ts, msg_id, payload in rows:
        parts.append(_msg("D", struct.pack("<H", msg_id) + payload))
    with open(path, "wb") as f:
        f.write(b"".join(parts))
    return len(rows)
