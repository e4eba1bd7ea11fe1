"""ArduPilot DataFlash logs (.bin) through pymavlink's DFReader.

The time base is RATE (the rate controller's record: R/P/Y measured rates in deg/s, ROut/POut/
YOut the normalised torque outputs, AOut the throttle). IMU (instance 0: GyrX..Z rad/s, AccX..Z
m/s^2) gives the accelerometer; RCOU (PWM, MOT_PWM_MIN/MAX or 1000-2000 us) the motors; ESC
(Instance, RPM) the rotor speeds; CTUN ThO the collective throttle (ThH ArduPilot's own hover
throttle); EV the arming and landing events (10 armed, 11 disarmed, 18 land complete, 28 not
landed); PARM the parameters (MOT_THST_HOVER, MOT_THST_EXPO, FRAME_CLASS/FRAME_TYPE).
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

__all__ = ["read_dataflash"]

_DEG = math.pi / 180.0
_RPM_TO_RAD_S = 2.0 * math.pi / 60.0
_EV_ARMED, _EV_DISARMED, _EV_LANDED, _EV_NOT_LANDED = 10, 11, 18, 28
_TYPES = ["RATE", "IMU", "RCOU", "ESC", "CTUN", "PARM", "EV", "MSG"]


_NUMPY = {"b": "i1", "B": "u1", "M": "u1", "h": "<i2", "H": "<u2", "i": "<i4", "I": "<u4", "f": "<f4", "d": "<f8",
          "q": "<i8", "Q": "<u8", "g": "<f2", "c": "<i2", "C": "<u2", "e": "<i4", "E": "<u4", "L": "<i4",
          "n": "S4", "N": "S16", "Z": "S64", "a": "S64"}
_SCALE = {"c": 0.01, "C": 0.01, "e": 0.01, "E": 0.01, "L": 1e-7}


def _records(log, name: str) -> dict[str, np.ndarray] | None:
    """All records of one type as arrays, decoded with numpy from DFReader's index of offsets and its
    formats (DFReader's own per-record decoding costs ~100 us a record: a 10-minute log would
    take a minute)."""
    mtype = log.name_to_id.get(name)
    if mtype is None or not log.offsets[mtype]:
        return None
    fmt = log.formats[mtype]
    try:
        dtype = np.dtype([(c, _NUMPY[f]) for c, f in zip(fmt.columns, fmt.format)])
    except KeyError:
        return None
    size = dtype.itemsize
    offsets = np.asarray(log.offsets[mtype], dtype=np.int64) + 3
    buf = np.frombuffer(log.data_map, dtype=np.uint8)
    offsets = offsets[offsets + size <= len(buf)]          # a record cut by the end of the file
    if fmt.len - 3 != size or not len(offsets):
        return None
    raw = np.ascontiguousarray(buf[offsets[:, None] + np.arange(size)]).view(dtype).ravel()
    out = {}
    for c, f in zip(fmt.columns, fmt.format):
        v = raw[c]
        out[c] = v.astype(float) * _SCALE[f] if f in _SCALE else v
    return out


def read_dataflash(path: str | os.PathLike) -> LogSamples:
    """The DataFlash log's rate-loop samples; raises UnreadableLog, MissingData or NotMultirotor."""
    from pymavlink import DFReader

    if not os.path.exists(path):
        raise UnreadableLog(f"{path}: no such file")
    chatter = io.StringIO()
    try:
        with contextlib.redirect_stderr(chatter):     # DFReader prints what it skips; it becomes a note
            log = DFReader.DFReader_binary(str(path), zero_time_base=True)
    except Exception as exc:
        raise UnreadableLog(f"{path}: not a readable DataFlash log ({type(exc).__name__}: {exc})") from None
    notes = []
    if chatter.getvalue().strip():
        notes.append("DataFlash: " + chatter.getvalue().strip().splitlines()[0])
    try:
        rows = {k: _records(log, k) for k in _TYPES}
    finally:
        try:
            log.filehandle.close()
        except Exception:
            pass
    params: dict[str, float] = {}
    if rows["PARM"] is not None:
        for n, v in zip(rows["PARM"]["Name"], rows["PARM"]["Value"]):
            params[n.split(b"\0")[0].decode(errors="replace")] = float(v)
    text = " ".join(m.split(b"\0")[0].decode(errors="replace") for m in rows["MSG"]["Message"]) \
        if rows["MSG"] is not None else ""
    if "ArduPlane" in text and not params.get("Q_ENABLE"):
        raise NotMultirotor(f"{path}: an ArduPlane log: arc-identify models multirotors only")
    if "Rover" in text or "ArduSub" in text:
        raise NotMultirotor(f"{path}: a {'rover' if 'Rover' in text else 'submarine'} log: "
                            "arc-identify models multirotors only")
    rate = rows["RATE"]
    if rate is None or len(rate["TimeUS"]) < 2:
        if log.data_len and not any(rows.values()):
            raise UnreadableLog(f"{path}: no complete DataFlash record (truncated or not a DataFlash log)")
        raise MissingData(f"{path}: no RATE records (the rate controller's output): "
                          "set LOG_BITMASK with ATTITUDE_FAST")
    t = rate["TimeUS"].astype(float) * 1e-6
    order = np.argsort(t, kind="stable")
    t = t[order]
    keep = np.concatenate(([True], np.diff(t) > 0.0))
    sel = order[keep]
    t = t[keep]

    def col(r, *names):
        return np.column_stack([r[n].astype(float)[sel] for n in names])

    gyro = col(rate, "R", "P", "Y") * _DEG
    rate_sp = col(rate, "RDes", "PDes", "YDes") * _DEG if all(k in rate for k in ("RDes", "PDes", "YDes")) else None
    command = col(rate, "ROut", "POut", "YOut")
    thrust = col(rate, "AOut")[:, 0] if "AOut" in rate else np.full(len(t), np.nan)

    def us(r):
        return r["TimeUS"].astype(float) * 1e-6

    ctun = rows["CTUN"]
    if ctun is not None and "ThO" in ctun:
        tho = interp_columns(us(ctun), ctun["ThO"].astype(float), t)
        thrust = np.where(np.isfinite(tho), tho, thrust)
    accel = np.full((len(t), 3), np.nan)
    imu = rows["IMU"]
    if imu is not None:
        first = imu["I"] == 0 if "I" in imu else np.ones(len(imu["TimeUS"]), bool)
        ti = us(imu)[first]
        o = np.argsort(ti, kind="stable")
        acc = np.column_stack([imu[k][first][o].astype(float) for k in ("AccX", "AccY", "AccZ")])
        accel = interp_columns(ti[o], acc, t)
    motors = None
    n_mot = _motor_count(params)
    rcou = rows["RCOU"]
    if rcou is not None:
        pwm = np.column_stack([rcou.get(f"C{i}", np.zeros(len(rcou["TimeUS"]))).astype(float)
                               for i in range(1, n_mot + 1)])
        lo = params.get("MOT_PWM_MIN", 0.0) or 1000.0
        hi = params.get("MOT_PWM_MAX", 0.0) or 2000.0
        motors = hold(us(rcou), np.clip((pwm - lo) / (hi - lo), 0.0, 1.0), t)
    esc = None
    er = rows["ESC"]
    if er is not None:
        te, inst, rpm = us(er), er["Instance"].astype(int), er["RPM"].astype(float)
        esc = np.full((len(t), n_mot), np.nan)
        for i in range(n_mot):
            s_ = inst == i
            if s_.any():
                esc[:, i] = place_sparse(te[s_], np.abs(rpm[s_]) * _RPM_TO_RAD_S, t)
    airborne = np.ones(len(t), dtype=bool)
    source = "derived"
    ev = rows["EV"]
    if ev is not None:
        tev, ids = us(ev), ev["Id"].astype(int)
        armed = _event_state(tev, ids, _EV_ARMED, _EV_DISARMED, t)
        flying = _event_state(tev, ids, _EV_NOT_LANDED, _EV_LANDED, t)
        if (ids == _EV_NOT_LANDED).any():
            airborne = armed & flying
            source = "land_detector"
        elif (ids == _EV_ARMED).any():
            airborne = armed
    hover = None
    if ctun is not None and "ThH" in ctun:
        hover = hold(us(ctun), ctun["ThH"].astype(float), t)
    if params.get("MOT_THST_EXPO", 0.0):
        notes.append(f"MOT_THST_EXPO = {params['MOT_THST_EXPO']:g}: the hover throttle assumes a thrust linear "
                     "in the throttle")
    return LogSamples(t_s=t, gyro=gyro, command=command, thrust=thrust, motors=motors, esc_rad_s=esc, accel=accel,
                      airborne=airborne, parameters=params, rate_hz=median_rate(t), source="dataflash",
                      vehicle_type="multirotor", autopilot="ardupilot", hover_estimate=hover,
                      airborne_source=source, notes=tuple(notes), rate_sp=rate_sp)


def _motor_count(params) -> int:
    # FRAME_CLASS: 1 quad, 2 hexa, 3 octa, 4 octaquad, 5 Y6, 7 tri, 12 dodecahexa
    return {1: 4, 2: 6, 3: 8, 4: 8, 5: 6, 7: 3, 12: 12}.get(int(params.get("FRAME_CLASS", 1)), 4)


def _event_state(tev, ids, on, off, t) -> np.ndarray:
    sel = (ids == on) | (ids == off)
    if not sel.any():
        return np.zeros(len(t), dtype=bool)
    state = hold(tev[sel], (ids[sel] == on).astype(float), t)
    return np.nan_to_num(state, nan=0.0) > 0.5
