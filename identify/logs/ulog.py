"""PX4 ULog (.ulg) through pyulog, PX4's own reader.

The time base is the rate controller's output: ``vehicle_torque_setpoint`` (PX4 >= 1.13) or
``actuator_controls_0`` (the old mixer), at its ``timestamp_sample`` (the gyro sample the command
answered). The gyro is ``vehicle_angular_velocity`` (the rates the controller saw, after PX4's
filters) or ``sensor_combined``; the accelerometer ``sensor_combined``; the motors
``actuator_motors`` (0..1) or ``actuator_outputs`` (PWM, scaled by PWM_MAIN_MIN/MAX); the ESC
speeds ``esc_status`` (RPM); the land detector ``vehicle_land_detected`` (or, without it, the
arming state of ``vehicle_status``); the rate setpoint ``vehicle_rates_setpoint``.
"""

from __future__ import annotations

import contextlib
import io
import math
import os

import numpy as np

from identify.logs.common import MissingData, NotMultirotor, UnreadableLog, hold, interp_columns, median_rate, \
    place_sparse
from identify.model import LogSamples

__all__ = ["read_ulog"]

# PX4 vehicle_status.vehicle_type and MAV_TYPE values
_PX4_VEHICLE_TYPE = {1: "multirotor", 2: "fixed_wing", 3: "rover", 4: "airship"}
_MAV_TYPE_MULTIROTOR = {2, 3, 4, 13, 14, 15}     # quad, coax, heli, hexa, octo, tricopter
_MAV_TYPE_NAME = {1: "fixed_wing", 10: "rover", 11: "boat", 12: "submarine", 19: "vtol", 20: "vtol",
                  21: "vtol", 22: "vtol", 23: "vtol"}
_US = 1e-6
TOPICS = ["vehicle_torque_setpoint", "actuator_controls_0", "vehicle_thrust_setpoint", "vehicle_angular_velocity",
          "sensor_combined", "vehicle_acceleration", "actuator_motors", "actuator_outputs", "esc_status",
          "vehicle_land_detected", "vehicle_status", "hover_thrust_estimate", "vehicle_local_position",
          "vehicle_rates_setpoint"]
_RPM_TO_RAD_S = 2.0 * math.pi / 60.0


def _topic(ulog, name: str):
    for d in ulog.data_list:
        if d.name == name and d.multi_id == 0:
            return d
    for d in ulog.data_list:
        if d.name == name:
            return d
    return None


def _times(d, t0: int) -> np.ndarray:
    ts = d.data.get("timestamp_sample", d.data["timestamp"])
    ts = np.where(ts > 0, ts, d.data["timestamp"])
    return (ts.astype(np.int64) - t0) * _US


def _columns(d, fmt: str, n: int) -> np.ndarray | None:
    names = [fmt.format(i) for i in range(n)]
    if not all(k in d.data for k in names):
        return None
    return np.column_stack([d.data[k].astype(float) for k in names])


def _vehicle_type(ulog, params) -> str:
    status = _topic(ulog, "vehicle_status")
    if status is not None and "vehicle_type" in status.data and len(status.data["vehicle_type"]):
        is_vtol = bool(status.data["is_vtol"][-1]) if "is_vtol" in status.data else False
        vt = int(np.bincount(status.data["vehicle_type"].astype(int)).argmax())
        return "vtol" if is_vtol else _PX4_VEHICLE_TYPE.get(vt, "unknown")
    mav_type = params.get("MAV_TYPE")
    if mav_type is not None:
        mav_type = int(mav_type)
        return "multirotor" if mav_type in _MAV_TYPE_MULTIROTOR else _MAV_TYPE_NAME.get(mav_type, "unknown")
    return "unknown"


def read_ulog(path: str | os.PathLike) -> LogSamples:
    """The ULog's rate-loop samples; raises UnreadableLog, MissingData or NotMultirotor."""
    from pyulog import ULog

    chatter = io.StringIO()
    try:
        with contextlib.redirect_stdout(chatter):     # pyulog prints its warnings; they become notes
            ulog = ULog(str(path), TOPICS)        # only the topics used: parsing is most of the cost
    except FileNotFoundError:
        raise UnreadableLog(f"{path}: no such file") from None
    except Exception as exc:  # pyulog raises bare Exceptions and struct errors on a broken header
        raise UnreadableLog(f"{path}: not a readable ULog ({type(exc).__name__}: {exc})") from None
    notes = []
    corrupt = bool(getattr(ulog, "file_corruption", False)) or "corrupt" in chatter.getvalue().lower()
    if corrupt:
        notes.append("the file is corrupt or truncated: read what could be parsed")
    params = {k: float(v) for k, v in ulog.initial_parameters.items() if isinstance(v, (int, float))}
    vehicle = _vehicle_type(ulog, params)
    if vehicle not in ("multirotor", "unknown"):
        raise NotMultirotor(f"{path}: a {vehicle.replace('_', '-')} log: arc-identify models multirotors only")

    t0 = int(ulog.start_timestamp)
    torque = _topic(ulog, "vehicle_torque_setpoint")
    controls = _topic(ulog, "actuator_controls_0")
    if torque is not None and len(torque.data["timestamp"]) >= 2:
        base = torque
        t = _times(torque, t0)
        command = _columns(torque, "xyz[{}]", 3)
        thr = _topic(ulog, "vehicle_thrust_setpoint")
        thrust = (-interp_columns(_times(thr, t0), thr.data["xyz[2]"], t) if thr is not None
                  else np.full(len(t), np.nan))
    elif controls is not None and len(controls.data["timestamp"]) >= 2:
        base = controls
        t = _times(controls, t0)
        command = _columns(controls, "control[{}]", 3)
        thrust = controls.data["control[3]"].astype(float)
    elif corrupt:
        raise UnreadableLog(f"{path}: corrupt or truncated before the rate controller's data")
    else:
        raise MissingData(f"{path}: no rate-controller output (vehicle_torque_setpoint or actuator_controls_0)")
    order = np.argsort(t, kind="stable")
    t, command, thrust = t[order], command[order], thrust[order]
    keep = np.concatenate(([True], np.diff(t) > 0.0))
    t, command, thrust = t[keep], command[keep], thrust[keep]

    gyro = None
    av = _topic(ulog, "vehicle_angular_velocity")
    if av is not None and len(av.data["timestamp"]) >= 2:
        gyro = interp_columns(_times(av, t0), _columns(av, "xyz[{}]", 3), t)
    sc = _topic(ulog, "sensor_combined")
    if sc is not None and len(sc.data["timestamp"]) >= 2:
        tsc = _times(sc, t0)
        if gyro is None:
            gyro = interp_columns(tsc, _columns(sc, "gyro_rad[{}]", 3), t)
        accel = interp_columns(tsc, _columns(sc, "accelerometer_m_s2[{}]", 3), t)
    else:
        va = _topic(ulog, "vehicle_acceleration")
        accel = (interp_columns(_times(va, t0), _columns(va, "xyz[{}]", 3), t) if va is not None
                 else np.full((len(t), 3), np.nan))
        if va is None:
            notes.append("no accelerometer (sensor_combined or vehicle_acceleration): no hover thrust")
    if gyro is None:
        raise MissingData(f"{path}: no gyro (vehicle_angular_velocity or sensor_combined)")

    n_rotors = int(params.get("CA_ROTOR_COUNT", 0)) or None
    motors = None
    am = _topic(ulog, "actuator_motors")
    ao = _topic(ulog, "actuator_outputs")
    if am is not None:
        cols = _columns(am, "control[{}]", 12 if "control[11]" in am.data else 8)
        used = [j for j in range(cols.shape[1]) if np.isfinite(cols[:, j]).any()]
        n = n_rotors or len(used)
        motors = hold(_times(am, t0), cols[:, :n], t)
    elif ao is not None:
        n = n_rotors or int(np.max(ao.data["noutputs"])) if "noutputs" in ao.data else 4
        n = min(n, 8) if n else 4
        pwm = _columns(ao, "output[{}]", n)
        lo, hi = params.get("PWM_MAIN_MIN", 1000.0), params.get("PWM_MAIN_MAX", 2000.0)
        motors = hold(_times(ao, t0), np.clip((pwm - lo) / (hi - lo), 0.0, 1.0), t)

    esc = None
    es = _topic(ulog, "esc_status")
    if es is not None and len(es.data["timestamp"]) >= 1:
        count = int(np.max(es.data["esc_count"])) if "esc_count" in es.data else 0
        count = count or (n_rotors or 4)
        rpm = _columns(es, "esc[{}].esc_rpm", count)
        if rpm is not None:
            esc = place_sparse(_times(es, t0), np.abs(rpm) * _RPM_TO_RAD_S, t)

    airborne_source = "derived"
    land = _topic(ulog, "vehicle_land_detected")
    status = _topic(ulog, "vehicle_status")
    if land is not None and len(land.data["timestamp"]):
        landed = hold(_times(land, t0), land.data["landed"].astype(float), t)
        airborne = np.nan_to_num(landed, nan=1.0) < 0.5
        airborne_source = "land_detector"
    else:
        airborne = np.ones(len(t), dtype=bool)      # refined from thrust and acceleration (segments)
    if status is not None and "arming_state" in status.data and len(status.data["timestamp"]):
        armed = hold(_times(status, t0), status.data["arming_state"].astype(float), t)
        airborne &= np.nan_to_num(armed, nan=0.0) == 2.0     # ARMING_STATE_ARMED

    hover = None
    hte = _topic(ulog, "hover_thrust_estimate")
    if hte is not None and len(hte.data["timestamp"]):
        valid = hte.data["valid"].astype(bool) if "valid" in hte.data else np.ones(len(hte.data["timestamp"]), bool)
        if valid.any():
            hover = hold(_times(hte, t0)[valid], hte.data["hover_thrust"][valid].astype(float), t)

    rate_sp = None
    rs = _topic(ulog, "vehicle_rates_setpoint")
    if rs is not None and len(rs.data["timestamp"]) >= 2 and all(k in rs.data for k in ("roll", "pitch", "yaw")):
        trs = (rs.data["timestamp"].astype(np.int64) - t0) * _US
        order = np.argsort(trs, kind="stable")
        rate_sp = interp_columns(trs[order], np.column_stack([rs.data[k].astype(float)[order]
                                                              for k in ("roll", "pitch", "yaw")]), t)

    return LogSamples(t_s=t, gyro=gyro, command=command, thrust=thrust, motors=motors, esc_rad_s=esc,
                      accel=accel, airborne=airborne, parameters=params, rate_hz=median_rate(t),
                      source="ulog", vehicle_type=vehicle if vehicle != "unknown" else "multirotor",
                      autopilot="px4", hover_estimate=hover, airborne_source=airborne_source,
                      notes=tuple(notes), rate_sp=rate_sp)
