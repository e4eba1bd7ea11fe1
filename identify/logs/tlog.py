"""MAVLink telemetry logs (.tlog) through pymavlink's mavutil, with ARC's dialect.

Two kinds. ARC's own: ARC_RATE_LOOP carries the measured rates and the commanded torque (N m)
and thrust (N) at the telemetry rate (25 Hz on UDP, 10 Hz on a serial link), HEARTBEAT's
system_status says when it flies (MAV_STATE_ACTIVE), ATTITUDE the tilt. An autopilot's:
HIGHRES_IMU (or ATTITUDE_QUATERNION) for the gyro and accelerometer, ACTUATOR_CONTROL_TARGET
(group 0) for the normalised torque command, SERVO_OUTPUT_RAW (PWM 1000-2000 us) or
ACTUATOR_OUTPUT_STATUS for the motors, ESC_STATUS for the rotor speeds, EXTENDED_SYS_STATE for
the land state. Times are the messages' own boot clocks; messages without one (HEARTBEAT) are
placed by the record's timestamp mapped onto the boot clock.
"""

from __future__ import annotations

import math
import os

import numpy as np

from identify.logs.common import MissingData, NotMultirotor, UnreadableLog, hold, interp_columns, median_rate, \
    place_sparse
from identify.model import LogSamples

__all__ = ["read_tlog"]

_GCS_TYPE = 6
_MULTIROTOR = {2, 3, 4, 13, 14, 15}
_TYPE_NAME = {1: "fixed_wing", 10: "rover", 11: "boat", 12: "submarine", 19: "vtol", 20: "vtol", 21: "vtol",
              22: "vtol", 23: "vtol"}
_MAV_STATE_ACTIVE = 4
_AUTOPILOT = {3: "ardupilot", 12: "px4"}      # MAV_AUTOPILOT_ARDUPILOTMEGA, MAV_AUTOPILOT_PX4
_LANDED_ON_GROUND = 1
_RPM_TO_RAD_S = 2.0 * math.pi / 60.0
G = 9.80665


def _boot_s(msg) -> float | None:
    if hasattr(msg, "time_usec"):
        return msg.time_usec * 1e-6
    if hasattr(msg, "time_boot_ms"):
        return msg.time_boot_ms * 1e-3
    return None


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
    heartbeats = []
    pairs = []            # (record time, boot time) to place messages without a boot clock
    bad = 0
    vehicle_sys = None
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
                    heartbeats.append((msg._timestamp, msg.type, msg.system_status, msg.autopilot))
                continue
            if vehicle_sys is not None and msg.get_srcSystem() != vehicle_sys:
                continue
            boot = _boot_s(msg)
            if boot is not None and boot > 0.0:
                pairs.append((msg._timestamp, boot))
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

    # record time -> boot time (offset, median over the messages that carry both)
    if pairs:
        rec, boot = np.array(pairs).T
        offset = float(np.median(boot - rec))
    else:
        offset = 0.0

    def series(kind: str, getter):
        items = rows.get(kind, [])
        if not items:
            return None, None
        t = np.array([b if b is not None else 0.0 for b, _ in items])
        v = np.array([getter(m) for _, m in items], dtype=float)
        order = np.argsort(t, kind="stable")
        t, v = t[order], v[order]
        keep = np.concatenate(([True], np.diff(t) > 0.0))
        return t[keep], v[keep]

    pilots = [h[3] for h in heartbeats]
    autopilot = _AUTOPILOT.get(int(np.bincount(pilots).argmax()), "unknown") if pilots else "unknown"
    if "ARC_RATE_LOOP" in rows:
        autopilot = "arc"
        t, rl = series("ARC_RATE_LOOP", lambda m: list(m.rate_meas) + list(m.torque) + [m.thrust])
        gyro, command, thrust = rl[:, 0:3], rl[:, 3:6], rl[:, 6]
        notes.append("ARC telemetry: the command is the torque in N m and the thrust in N")
    elif "ACTUATOR_CONTROL_TARGET" in rows:
        t, c = series("ACTUATOR_CONTROL_TARGET", lambda m: list(m.controls[:4]) if m.group_mlx == 0 else [math.nan] * 4)
        ok = np.isfinite(c).all(axis=1)
        t, command, thrust = t[ok], c[ok, :3], c[ok, 3]
        gyro = None
    else:
        raise MissingData(f"{path}: no rate-controller command (ARC_RATE_LOOP or ACTUATOR_CONTROL_TARGET)")
    if len(t) < 2:
        raise MissingData(f"{path}: fewer than two rate-controller samples")

    accel = np.full((len(t), 3), np.nan)
    ti, imu = series("HIGHRES_IMU", lambda m: [m.xgyro, m.ygyro, m.zgyro, m.xacc, m.yacc, m.zacc])
    if ti is not None and len(ti) >= 2:
        accel = interp_columns(ti, imu[:, 3:6], t)
        if gyro is None:
            gyro = interp_columns(ti, imu[:, 0:3], t)
    if gyro is None:
        tq, aq = series("ATTITUDE_QUATERNION", lambda m: [m.rollspeed, m.pitchspeed, m.yawspeed])
        if tq is None:
            tq, aq = series("ATTITUDE", lambda m: [m.rollspeed, m.pitchspeed, m.yawspeed])
        if tq is None or len(tq) < 2:
            raise MissingData(f"{path}: no gyro (HIGHRES_IMU, ATTITUDE_QUATERNION or ATTITUDE)")
        gyro = interp_columns(tq, aq, t)

    tilt = None
    ta, att = series("ATTITUDE", lambda m: [m.roll, m.pitch])
    if ta is not None and len(ta) >= 2:
        ang = interp_columns(ta, att, t)
        tilt = np.cos(ang[:, 0]) * np.cos(ang[:, 1])

    motors = None
    ts, so = series("SERVO_OUTPUT_RAW", lambda m: [getattr(m, f"servo{i}_raw") for i in range(1, 9)])
    if ts is not None:
        used = [j for j in range(8) if np.any(so[:, j] > 0)]
        if used:
            motors = hold(ts, np.clip((so[:, used] - 1000.0) / 1000.0, 0.0, 1.0), t)
    else:
        ta2, ao = series("ACTUATOR_OUTPUT_STATUS", lambda m: list(m.actuator[:8]) + [m.active])
        if ta2 is not None:
            n = int(np.max(ao[:, 8]))
            motors = hold(ta2, ao[:, :max(n, 1)], t)

    esc = None
    te, es = series("ESC_STATUS", lambda m: list(m.rpm) + [m.index])
    if te is not None:
        esc = place_sparse(te, np.abs(es[:, :4]) * _RPM_TO_RAD_S, t)

    # airborne: EXTENDED_SYS_STATE's land state, else the heartbeat's ACTIVE state
    source = "derived"
    tx, ext = series("EXTENDED_SYS_STATE", lambda m: [m.landed_state])
    if heartbeats:
        hb = np.array([(h[0] + offset, h[2]) for h in heartbeats])
        active = hold(hb[:, 0], (hb[:, 1] == _MAV_STATE_ACTIVE).astype(float), t)
        airborne = np.nan_to_num(active, nan=0.0) > 0.5
        source = "land_detector"
    else:
        airborne = np.ones(len(t), dtype=bool)
    if tx is not None:
        airborne &= np.nan_to_num(hold(tx, ext[:, 0], t), nan=_LANDED_ON_GROUND) > _LANDED_ON_GROUND

    if autopilot == "arc" and np.isnan(accel).all() and tilt is not None:
        notes.append("no accelerometer: the hover thrust is the mean over the airborne time (hover form)")
    return LogSamples(t_s=t - t[0], gyro=gyro, command=command, thrust=thrust, motors=motors, esc_rad_s=esc,
                      accel=accel, airborne=airborne, parameters={}, rate_hz=median_rate(t), source="tlog",
                      vehicle_type="multirotor", autopilot=autopilot, hover_estimate=None,
                      airborne_source=source, notes=tuple(notes), tilt_cos=tilt)
