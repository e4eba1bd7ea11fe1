"""MAVLink telemetry logs (.tlog) through pymavlink's mavutil, with ARC's dialect.

Two kinds. ARC's own: ARC_RATE_LOOP carries the measured rates and the commanded torque (N m)
and thrust (N) at the telemetry rate (25 Hz on UDP, 10 Hz on a serial link), HEARTBEAT's
system_status says when it flies (MAV_STATE_ACTIVE), ATTITUDE the tilt. An autopilot's:
HIGHRES_IMU (or ATTITUDE_QUATERNION) for the gyro and accelerometer, ACTUATOR_CONTROL_TARGET
(group 0) for the normalised torque command, SERVO_OUTPUT_RAW (PWM 1000-2000 us) or
ACTUATOR_OUTPUT_STATUS for the motors, ESC_STATUS for the rotor speeds, EXTENDED_SYS_STATE for
the land state. Times are the messages' own boot clocks; messages without one (HEARTBEAT,
EXTENDED_SYS_STATE) take the latest boot time before them in the file, as they were sent
between those messages; one before any boot time takes the first. (The record's wall-clock
timestamp is no clock for them: a simulator in lockstep runs its boot clock faster than the
wall clock, and the offset between the two drifts.)
"""

from __future__ import annotations

import os

import numpy as np

from identify.logs.common import NotMultirotor, UnreadableLog
from identify.logs.mavlink_messages import FIELDS, WIDTH, boot_s, heartbeat_boot_times, samples_from_messages

__all__ = ["read_tlog"]

_GCS_TYPE = 6
_MULTIROTOR = {2, 3, 4, 13, 14, 15}
_TYPE_NAME = {1: "fixed_wing", 10: "rover", 11: "boat", 12: "submarine", 19: "vtol", 20: "vtol", 21: "vtol",
              22: "vtol", 23: "vtol"}


def read_tlog(path: str | os.PathLike) -> LogSamples:
    """The tlog's rate-loop samples; raises UnreadableLog, MissingData or NotMultirotor."""
    from protocol.dialect import DIALECT_NAME, use_in_mavutil

    use_in_mavutil()
    from pymavlink import mavutil

    if not os.path.exists(path):
        raise UnreadableLog(f"{path}: no such file")
    try:
        log = mavutil.mavlink_connection(str(path), dialect=DIALECT_NAME, notimestamps=False)
    except Exception as exc:
        raise UnreadableLog(f"{path}: not a readable tlog ({type(exc).__name__}: {exc})") from None
    rows: dict[str, list] = {}
    params: dict[str, float] = {}
    heartbeats = []       # (boot time or None before the first, type, system_status, autopilot)
    bad = 0
    vehicle_sys = None
    first_boot = last_boot = None
    try:
        while True:
            try:
                msg = log.recv_match(blocking=False)
            except Exception:        # a frame the codec cannot take: counted, skipped
                bad += 1
                continue
            if msg is None:
                break
            kind = msg.get_type()
            if kind == "BAD_DATA":
                bad += 1
                continue
            if msg.get_srcComponent() == 190:
                continue
            if kind == "HEARTBEAT":
                if msg.type == _GCS_TYPE:
                    continue
                if vehicle_sys is None:
                    vehicle_sys = msg.get_srcSystem()
                if msg.get_srcSystem() == vehicle_sys:
                    heartbeats.append((last_boot, msg.type, msg.system_status, msg.autopilot))
                continue
            if vehicle_sys is not None and msg.get_srcSystem() != vehicle_sys:
                continue
            if kind == "PARAM_VALUE":
                params[msg.param_id] = float(msg.param_value)
                continue
            boot = boot_s(msg)
            if boot is not None and boot > 0.0:
                last_boot = boot
                first_boot = boot if first_boot is None else first_boot
            elif boot is None:
                boot = last_boot        # no clock of its own (EXTENDED_SYS_STATE): the latest boot time
            rows.setdefault(kind, []).append((boot, msg))
    finally:
        log.close()
    notes = [f"{bad} unreadable bytes or frames skipped"] if bad else []
    if not heartbeats and not rows:
        raise UnreadableLog(f"{path}: no MAVLink messages in the file")
    types = [h[1] for h in heartbeats]
    vtype = int(np.bincount(types).argmax()) if types else None
    if vtype is not None and vtype not in _MULTIROTOR:
        raise NotMultirotor(f"{path}: a {_TYPE_NAME.get(vtype, f'MAV_TYPE {vtype}').replace('_', '-')} log: "
                            "arc-identify models multirotors only")

    stream = {}
    for kind, items in rows.items():
        extract = FIELDS.get(kind)
        if extract is None:
            continue
        items = [(b, m) for b, m in items if b is not None]
        if not items:
            continue
        t = np.array([b for b, _ in items])
        v = np.array([extract(m) for _, m in items], dtype=float).reshape(len(items), WIDTH[kind])
        order = np.argsort(t, kind="stable")
        t, v = t[order], v[order]
        if kind == "ESC_STATUS":
            # four rotors a message: the messages of one report share its time, one per index
            # (0, 4, ...); a repeat is the same index at the same time (a link's duplicate)
            seen = set()
            keep = np.array([not ((b, int(i)) in seen or seen.add((b, int(i)))) for b, i in zip(t, v[:, 4])],
                            dtype=bool)
        else:
            keep = np.concatenate(([True], np.diff(t) > 0.0))
        stream[kind] = (t[keep], v[keep])
    hb = np.array([h[1:] for h in heartbeats], dtype=float).reshape(-1, 3)
    hb = np.column_stack([heartbeat_boot_times([h[0] for h in heartbeats], first_boot), hb])
    return samples_from_messages(stream, hb, params=params, source="tlog", notes=notes, where=str(path))
