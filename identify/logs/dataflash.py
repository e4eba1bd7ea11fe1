"""ArduPilot DataFlash logs (.bin) through pymavlink's DFReader.

The time base is RATE (the rate controller's record: R/P/Y measured rates in deg/s, ROut/POut/
YOut the normalised torque outputs, AOut the throttle). IMU (instance 0: GyrX..Z rad/s, AccX..Z
m/s^2) gives the accelerometer; RCOU (PWM, MOT_PWM_MIN/MAX or 1000-2000 us) the motors; ESC
(Instance, RPM) the rotor speeds; CTUN ThO the collective throttle (ThH ArduPilot's own hover
throttle); EV the arming and landing events (10 armed, 11 disarmed, 18 land complete, 28 not
landed); PARM the parameters (MOT_THST_HOVER, MOT_THST_EXPO, FRAME_CLASS/FRAME_TYPE).
"""

from __future__ import annotations

import math
import os

import numpy as np

from identify.logs.common import MissingData, NotMultirotor, UnreadableLog, hold, interp_columns, median_rate, \
    place_sparse
from identify.model import LogSamples

__all__ = ["read_dataflash"]

_DEG = math.pi / 180.0
_RPM_TO_RAD_S = 2.0 * math.pi / 60.0
_EV_ARMED, _EV_DISARMED, _EV_LANDED, _EV_NOT_LANDED = 10, 11, 18, 28
_TYPES = ["RATE", "IMU", "RCOU", "ESC", "CTUN", "PARM", "EV", "MSG"]


def read_dataflash(path: str | os.PathLike) -> LogSamples:
    """The DataFlash log's rate-loop samples; raises UnreadableLog, MissingData or NotMultirotor."""
    from pymavlink import DFReader

    if not os.path.exists(path):
        raise UnreadableLog(f"{path}: no such file")
    try:
        log = DFReader.DFReader_binary(str(path), zero_time_base=True)
    except Exception as exc:
        raise UnreadableLog(f"{path}: not a readable DataFlash log ({type(exc).__name__}: {exc})") from None
    rows: dict[str, list] = {k: [] for k in _TYPES}
    params: dict[str, float] = {}
    texts = []
    try:
        while True:
            try:
                m = log.recv_match(type=_TYPES)
            except Exception:          # a record cut short at the end of a truncated file
                break
            if m is None:
                break
            kind = m.get_type()
            if kind == "PARM":
                params[m.Name] = float(m.Value)
            elif kind == "MSG":
                texts.append(str(m.Message))
            elif kind == "IMU" and getattr(m, "I", 0) != 0:
                continue
            else:
                rows[kind].append(m)
    finally:
        try:
            log.filehandle.close()
        except Exception:
            pass
    text = " ".join(texts)
    if "ArduPlane" in text and not params.get("Q_ENABLE"):
        raise NotMultirotor(f"{path}: an ArduPlane log: arc-identify models multirotors only")
    if "Rover" in text or "ArduRover" in text or "ArduSub" in text:
        raise NotMultirotor(f"{path}: a {'rover' if 'Rover' in text else 'submarine'} log: "
                            "arc-identify models multirotors only")
    if not rows["RATE"]:
        raise MissingData(f"{path}: no RATE records (the rate controller's output): "
                          "set LOG_BITMASK with ATTITUDE_FAST")

    def us(ms):
        return np.array([m.TimeUS for m in ms], dtype=float) * 1e-6

    rate = rows["RATE"]
    t = us(rate)
    order = np.argsort(t, kind="stable")
    rate = [rate[i] for i in order]
    t = t[order]
    keep = np.concatenate(([True], np.diff(t) > 0.0))
    rate = [m for m, k in zip(rate, keep) if k]
    t = t[keep]
    gyro = np.array([[m.R, m.P, m.Y] for m in rate], dtype=float) * _DEG
    command = np.array([[m.ROut, m.POut, m.YOut] for m in rate], dtype=float)
    thrust = np.array([getattr(m, "AOut", math.nan) for m in rate], dtype=float)
    if rows["CTUN"]:
        tc = us(rows["CTUN"])
        tho = interp_columns(tc, np.array([m.ThO for m in rows["CTUN"]], dtype=float), t)
        thrust = np.where(np.isfinite(tho), tho, thrust)
    accel = np.full((len(t), 3), np.nan)
    if rows["IMU"]:
        ti = us(rows["IMU"])
        accel = interp_columns(ti, np.array([[m.AccX, m.AccY, m.AccZ] for m in rows["IMU"]], dtype=float), t)
    motors = None
    if rows["RCOU"]:
        n = _motor_count(params)
        pwm = np.array([[getattr(m, f"C{i}", 0) for i in range(1, n + 1)] for m in rows["RCOU"]], dtype=float)
        lo = params.get("MOT_PWM_MIN", 0.0) or 1000.0
        hi = params.get("MOT_PWM_MAX", 0.0) or 2000.0
        motors = hold(us(rows["RCOU"]), np.clip((pwm - lo) / (hi - lo), 0.0, 1.0), t)
    esc = None
    if rows["ESC"]:
        n = _motor_count(params)
        te = us(rows["ESC"])
        inst = np.array([m.Instance for m in rows["ESC"]], dtype=int)
        rpm = np.array([m.RPM for m in rows["ESC"]], dtype=float)
        esc = np.full((len(t), n), np.nan)
        for i in range(n):
            sel = inst == i
            if sel.any():
                esc[:, i] = place_sparse(te[sel], np.abs(rpm[sel]) * _RPM_TO_RAD_S, t)
    airborne = np.ones(len(t), dtype=bool)
    source = "derived"
    if rows["EV"]:
        tev = us(rows["EV"])
        ids = np.array([m.Id for m in rows["EV"]], dtype=int)
        armed = _event_state(tev, ids, _EV_ARMED, _EV_DISARMED, t)
        flying = _event_state(tev, ids, _EV_NOT_LANDED, _EV_LANDED, t)
        if (ids == _EV_NOT_LANDED).any():
            airborne = armed & flying
            source = "land_detector"
        elif (ids == _EV_ARMED).any():
            airborne = armed
    hover = None
    if rows["CTUN"] and hasattr(rows["CTUN"][0], "ThH"):
        hover = hold(us(rows["CTUN"]), np.array([m.ThH for m in rows["CTUN"]], dtype=float), t)
    notes = []
    if params.get("MOT_THST_EXPO", 0.0):
        notes.append(f"MOT_THST_EXPO = {params['MOT_THST_EXPO']:g}: the hover throttle assumes a thrust linear "
                     "in the throttle")
    return LogSamples(t_s=t, gyro=gyro, command=command, thrust=thrust, motors=motors, esc_rad_s=esc, accel=accel,
                      airborne=airborne, parameters=params, rate_hz=median_rate(t), source="dataflash",
                      vehicle_type="multirotor", autopilot="ardupilot", hover_estimate=hover,
                      airborne_source=source, notes=tuple(notes))


def _motor_count(params) -> int:
    # FRAME_CLASS: 1 quad, 2 hexa, 3 octa, 4 octaquad, 5 Y6, 7 tri, 12 dodecahexa
    return {1: 4, 2: 6, 3: 8, 4: 8, 5: 6, 7: 3, 12: 12}.get(int(params.get("FRAME_CLASS", 1)), 4)


def _event_state(tev, ids, on, off, t) -> np.ndarray:
    sel = (ids == on) | (ids == off)
    if not sel.any():
        return np.zeros(len(t), dtype=bool)
    state = hold(tev[sel], (ids[sel] == on).astype(float), t)
    return np.nan_to_num(state, nan=0.0) > 0.5
