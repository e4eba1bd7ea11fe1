"""MAVLink messages -> LogSamples: the one mapping a tlog and a live autopilot stream share.

A stream is held as columns: per message kind the boot time of each message (s, its own
time_usec / time_boot_ms; NaN for messages without one) and the fields ``FIELDS`` extracts, in
that order. ``read_tlog`` builds the columns from a file, ``observe`` from a live link; both call
``samples_from_messages``.

Units: HIGHRES_IMU rad/s and m/s^2; SCALED_IMU and ArduPilot's RAW_IMU mrad/s and milli-g;
ATTITUDE_QUATERNION / ATTITUDE rad/s (the filtered rates the rate loop uses); SERVO_OUTPUT_RAW
PWM us, normalised with the autopilot's PWM range (PWM_MAIN_MIN/MAX, MOT_PWM_MIN/MAX, else
1000-2000 us); ACTUATOR_OUTPUT_STATUS as sent; EXTENDED_SYS_STATE's landed_state; ATTITUDE_TARGET's
thrust 0..1 and body rates (the rate setpoint, rad/s; ARC_RATE_LOOP's rate_des); ACTUATOR_CONTROL_TARGET
group 0 the normalised torque and thrust.

Rotor speeds: ESC_STATUS (PX4; rpm, four rotors a message from ``index``, its own time_usec), else
ArduPilot's ESC_TELEMETRY_1_TO_4 and ESC_TELEMETRY_5_TO_8 (ardupilotmega.xml: rpm, unsigned, after
ArduPilot's pole-count scaling; no clock of their own: placed at the latest boot time seen, which in
ArduPilot's stream is the sample they go out with).

The rate controller's command: ARC_RATE_LOOP (ARC's torque in N m), else ACTUATOR_CONTROL_TARGET
(PX4 up to 1.13), else rebuilt from the motor outputs with a rotor model (identify.authority:
the same normalisation PX4's torque setpoint and ArduPilot's RATE.*Out have), which is what a
PX4 >= 1.14 or an ArduPilot stream allows.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from identify.authority import normalised_command
from identify.logs.common import MissingData, hold, interp_columns, median_rate, place_sparse, px4_geometry
from identify.model import LogSamples

__all__ = ["ESC_TELEMETRY_FIRST", "FIELDS", "RotorModel", "Stream", "boot_s", "pwm_range",
           "rotor_model_from_params", "samples_from_messages", "stream_columns"]

G = 9.80665
_MAV_STATE_ACTIVE = 4
_LANDED_ON_GROUND = 1
_CLOCK_SLACK_S = 1e-6        # time_boot_ms * 1e-3 and time_usec * 1e-6 of one instant differ in the last bit
_RPM_TO_RAD_S = 2.0 * math.pi / 60.0
AUTOPILOT_NAME = {3: "ardupilot", 12: "px4"}      # MAV_AUTOPILOT_ARDUPILOTMEGA, MAV_AUTOPILOT_PX4


def _servos(m):
    return [getattr(m, f"servo{i}_raw") for i in range(1, 9)]


# kind -> extractor of the columns kept (floats, fixed width)
FIELDS: dict[str, Callable] = {
    "ARC_RATE_LOOP": lambda m: list(m.rate_meas) + list(m.torque) + [m.thrust] + list(m.rate_des),
    "ACTUATOR_CONTROL_TARGET": lambda m: [m.group_mlx] + list(m.controls[:4]),
    "HIGHRES_IMU": lambda m: [m.xgyro, m.ygyro, m.zgyro, m.xacc, m.yacc, m.zacc],
    "SCALED_IMU": lambda m: [m.xgyro, m.ygyro, m.zgyro, m.xacc, m.yacc, m.zacc],
    "RAW_IMU": lambda m: [m.xgyro, m.ygyro, m.zgyro, m.xacc, m.yacc, m.zacc],
    "ATTITUDE_QUATERNION": lambda m: [m.rollspeed, m.pitchspeed, m.yawspeed, m.q1, m.q2, m.q3, m.q4],
    "ATTITUDE": lambda m: [m.rollspeed, m.pitchspeed, m.yawspeed, m.roll, m.pitch],
    "SERVO_OUTPUT_RAW": _servos,
    "ACTUATOR_OUTPUT_STATUS": lambda m: list(m.actuator[:8]) + [m.active],
    "ESC_STATUS": lambda m: list(m.rpm) + [m.index],
    "ESC_TELEMETRY_1_TO_4": lambda m: list(m.rpm),
    "ESC_TELEMETRY_5_TO_8": lambda m: list(m.rpm),
    "EXTENDED_SYS_STATE": lambda m: [m.landed_state],
    "ATTITUDE_TARGET": lambda m: [m.thrust, m.body_roll_rate, m.body_pitch_rate, m.body_yaw_rate],
}
WIDTH = {"ARC_RATE_LOOP": 10, "ACTUATOR_CONTROL_TARGET": 5, "HIGHRES_IMU": 6, "SCALED_IMU": 6, "RAW_IMU": 6,
         "ATTITUDE_QUATERNION": 7, "ATTITUDE": 5, "SERVO_OUTPUT_RAW": 8, "ACTUATOR_OUTPUT_STATUS": 9,
         "ESC_STATUS": 5, "ESC_TELEMETRY_1_TO_4": 4, "ESC_TELEMETRY_5_TO_8": 4, "EXTENDED_SYS_STATE": 1,
         "ATTITUDE_TARGET": 4}
# ArduPilot's ESC telemetry: message -> its first rotor
ESC_TELEMETRY_FIRST = {"ESC_TELEMETRY_1_TO_4": 0, "ESC_TELEMETRY_5_TO_8": 4}

Stream = dict      # kind -> (boot_s (N,), values (N, WIDTH[kind])), boot_s increasing


def boot_s(msg) -> float | None:
    """A message's own boot clock, s (None for messages without one, e.g. HEARTBEAT)."""
    if hasattr(msg, "time_usec"):
        return msg.time_usec * 1e-6
    if hasattr(msg, "time_boot_ms"):
        return msg.time_boot_ms * 1e-3
    return None


@dataclass(frozen=True)
class RotorModel:
    """What a motor output means: the rotors' positions and spins (FRD, m), the moment ratio, and the
    thrust curve: thrust / full thrust = (1 - expo) u + expo u^2 of the output u scaled by ``gain``
    (PX4's THR_MDL_FAC, ArduPilot's MOT_THST_EXPO; an ARC airframe: expo 1, gain its motor gain K,
    one for all rotors or one per rotor, in output order)."""
    rotors: tuple                  # (x, y, z, spin) per rotor, in output order
    km: float
    expo: float = 0.0
    gain: float | tuple = 1.0
    source: str = ""

    def thrust_fraction(self, u: np.ndarray) -> np.ndarray:
        v = np.asarray(self.gain, dtype=float) * np.clip(u, 0.0, 1.0)
        return (1.0 - self.expo) * v + self.expo * v * v


def rotor_model_from_params(params: dict) -> RotorModel | None:
    """PX4's CA_ROTOR* geometry with THR_MDL_FAC, or None."""
    rotors = px4_geometry(params)
    if rotors is None:
        return None
    return RotorModel(tuple(rotors), abs(params.get("CA_ROTOR0_KM", 0.05)), expo=params.get("THR_MDL_FAC", 0.0),
                      source="CA_ROTOR* and THR_MDL_FAC")


def pwm_range(params: dict) -> tuple[float, float]:
    """The PWM (us) of motor output 0 and 1: PX4's PWM_MAIN_MIN/MAX, ArduPilot's MOT_PWM_MIN/MAX, else 1000/2000."""
    for lo_name, hi_name in (("PWM_MAIN_MIN", "PWM_MAIN_MAX"), ("MOT_PWM_MIN", "MOT_PWM_MAX")):
        lo, hi = params.get(lo_name) or 0.0, params.get(hi_name) or 0.0
        if lo > 0.0 and hi > lo:
            return float(lo), float(hi)
    return 1000.0, 2000.0


def stream_columns(kind: str, boot: np.ndarray, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One kind's rows in time order, a repeated time dropped (a message received twice), for the
    ``Stream``: ESC_STATUS's rows are repeated per block of four rotors at one time_usec, so there a
    repeat is a repeated (time, index)."""
    boot = np.asarray(boot, dtype=float)
    values = np.asarray(values, dtype=float).reshape(len(boot), WIDTH[kind])
    if kind == "ESC_STATUS":
        order = np.lexsort((boot, values[:, 4]))
        b, v = boot[order], values[order]
        keep = np.concatenate(([True], (np.diff(b) > 0.0) | (np.diff(v[:, 4]) != 0.0)))
        b, v = b[keep], v[keep]
        order = np.argsort(b, kind="stable")
        return b[order], v[order]
    order = np.argsort(boot, kind="stable")
    b, v = boot[order], values[order]
    keep = np.concatenate(([True], np.diff(b) > 0.0))
    return b[keep], v[keep]


def _rotor_speeds(stream: Stream, t: np.ndarray, n_motors: int | None) -> np.ndarray | None:
    """(N, rotors) rotor speeds, rad/s, NaN between samples: ESC_STATUS, else ESC_TELEMETRY_*."""
    blocks = []                      # (first rotor, times, rpm (K, 4))
    got = stream.get("ESC_STATUS")
    if got is not None and len(got[0]):
        te, es = got
        first = es[:, 4].astype(int)
        blocks = [(b, te[first == b], es[first == b, :4]) for b in sorted(set(first.tolist()))]
    else:
        for kind, b in ESC_TELEMETRY_FIRST.items():
            got = stream.get(kind)
            if got is not None and len(got[0]):
                # placed at the latest boot time seen, which may be a millisecond clock: from 1 us earlier
                blocks.append((b, got[0] - _CLOCK_SLACK_S, got[1]))
    if not blocks:
        return None
    width = max(b for b, _, _ in blocks) + 4
    if n_motors:
        width = min(width, max(n_motors, 4))
    esc = np.full((len(t), width), np.nan)
    for b, te, rpm in blocks:
        cols = min(4, width - b)
        if cols > 0:
            esc[:, b:b + cols] = place_sparse(te, np.abs(rpm[:, :cols]) * _RPM_TO_RAD_S, t)
    return esc


def heartbeat_boot_times(latest_boot: Sequence[float | None], first_boot: float | None) -> np.ndarray:
    """Boot times of HEARTBEATs (which carry no clock): each the latest boot time seen before it in
    the stream (``latest_boot``, None or NaN before any), one before any the first boot time seen
    (0 without one). A record's or a receive's wall-clock time is no clock for them: a simulator in
    lockstep, or a replay faster than real time, runs its boot clock faster than the wall clock."""
    start = first_boot if first_boot is not None and math.isfinite(first_boot) else 0.0
    return np.array([b if b is not None and math.isfinite(b) else start for b in latest_boot], dtype=float)


def samples_from_messages(stream: Stream, heartbeats: np.ndarray, *,
                          params: dict | None = None, rotor_model: RotorModel | None = None,
                          n_motors: int | None = None, autopilot: str | None = None, source: str = "tlog",
                          notes: Sequence[str] = (), where: str = "stream") -> LogSamples:
    """LogSamples from a MAVLink stream's columns.

    heartbeats: (K, 4) rows of (boot time, type, system_status, autopilot) of the vehicle's
    HEARTBEATs, each placed at the latest boot time before it (``heartbeat_boot_times``); params:
    the autopilot's parameters (PWM range, thrust curve, CA_ROTOR*); ``autopilot`` overrides the
    heartbeats' firmware. Raises MissingData naming what the stream lacks."""
    params = dict(params or {})
    notes = list(notes)

    def series(kind):
        got = stream.get(kind)
        if got is None or len(got[0]) == 0:
            return None, None
        return got

    if autopilot is None:
        pilots = heartbeats[:, 3].astype(int) if len(heartbeats) else []
        autopilot = AUTOPILOT_NAME.get(int(np.bincount(pilots).argmax()), "unknown") if len(pilots) else "unknown"

    # motor outputs, normalised 0..1
    motors_t = motors_v = None
    ts, so = series("SERVO_OUTPUT_RAW")
    if ts is not None:
        used = [j for j in range(so.shape[1]) if np.any(so[:, j] > 0)]
        if n_motors:
            used = used[:n_motors]
        if used:
            lo, hi = pwm_range(params)
            motors_t, motors_v = ts, np.clip((so[:, used] - lo) / (hi - lo), 0.0, 1.0)
    else:
        ta, ao = series("ACTUATOR_OUTPUT_STATUS")
        if ta is not None:
            n = n_motors or max(int(np.max(ao[:, 8])), 1)
            motors_t, motors_v = ta, ao[:, :n]

    gyro = None
    rate_sp = None
    if "ARC_RATE_LOOP" in stream and len(stream["ARC_RATE_LOOP"][0]):
        autopilot = "arc"
        t, rl = stream["ARC_RATE_LOOP"]
        gyro, command, thrust = rl[:, 0:3], rl[:, 3:6], rl[:, 6]
        rate_sp = rl[:, 7:10]
        notes.append("ARC telemetry: the command is the torque in N m and the thrust in N")
    elif series("ACTUATOR_CONTROL_TARGET")[0] is not None:
        t, c = stream["ACTUATOR_CONTROL_TARGET"]
        ok = (c[:, 0] == 0) & np.isfinite(c[:, 1:]).all(axis=1)
        t, command, thrust = t[ok], c[ok, 1:4], c[ok, 4]
    elif motors_t is not None and rotor_model is not None:
        if motors_v.shape[1] != len(rotor_model.rotors):
            raise MissingData(f"{where}: {motors_v.shape[1]} motor outputs but {len(rotor_model.rotors)} rotors "
                              f"in the rotor model ({rotor_model.source})")
        t = motors_t
        fraction = rotor_model.thrust_fraction(motors_v)
        command = normalised_command(fraction, rotor_model.rotors, rotor_model.km)
        thrust = fraction.mean(axis=1)
        notes.append(f"the torque command is rebuilt from the motor outputs ({rotor_model.source})")
    elif motors_t is not None:
        # no rotor model here: the pipeline rebuilds the torque from the motors with its geometry
        t = motors_t
        command = np.full((len(t), 3), np.nan)
        thrust = motors_v.mean(axis=1)
        notes.append("no torque command: it is rebuilt from the motor outputs and the rotor geometry")
    else:
        raise MissingData(f"{where}: no rate-controller command (ARC_RATE_LOOP, ACTUATOR_CONTROL_TARGET or the "
                          "motor outputs SERVO_OUTPUT_RAW / ACTUATOR_OUTPUT_STATUS)")
    if len(t) < 2:
        raise MissingData(f"{where}: fewer than two rate-controller samples")

    tt, target = series("ATTITUDE_TARGET")
    if autopilot != "arc" and tt is not None and len(tt) >= 2 and "ACTUATOR_CONTROL_TARGET" not in stream:
        thrust = interp_columns(tt, target[:, 0], t)
    if rate_sp is None and tt is not None and len(tt) >= 2 and target.shape[1] >= 4:
        rate_sp = interp_columns(tt, target[:, 1:4], t)

    # accelerometer and gyro: the IMU message there is; the gyro from the attitude rates when those
    # come at least as often (PX4's ATTITUDE_QUATERNION carries the rates its rate loop uses)
    accel = np.full((len(t), 3), np.nan)
    imu_t = imu = None
    for kind, gyro_scale, acc_scale in (("HIGHRES_IMU", 1.0, 1.0), ("SCALED_IMU", 1e-3, 1e-3 * G),
                                        ("RAW_IMU", 1e-3, 1e-3 * G)):
        ti, vi = series(kind)
        if ti is not None and len(ti) >= 2:
            imu_t, imu = ti, np.column_stack([vi[:, 0:3] * gyro_scale, vi[:, 3:6] * acc_scale])
            break
    if imu_t is not None:
        accel = interp_columns(imu_t, imu[:, 3:6], t)
    tq, aq = series("ATTITUDE_QUATERNION")
    if tq is None:
        tq, aq = series("ATTITUDE")
    if gyro is None:
        if tq is not None and len(tq) >= 2 and (imu_t is None or len(tq) >= 0.9 * len(imu_t)):
            gyro = interp_columns(tq, aq[:, 0:3], t)
        elif imu_t is not None:
            gyro = interp_columns(imu_t, imu[:, 0:3], t)
        else:
            raise MissingData(f"{where}: no gyro (HIGHRES_IMU, SCALED_IMU, RAW_IMU, ATTITUDE_QUATERNION or ATTITUDE)")

    tilt = None
    ta, att = series("ATTITUDE")
    if ta is not None and len(ta) >= 2:
        ang = interp_columns(ta, att[:, 3:5], t)
        tilt = np.cos(ang[:, 0]) * np.cos(ang[:, 1])

    motors = hold(motors_t, motors_v, t) if motors_t is not None else None
    esc = _rotor_speeds(stream, t, motors_v.shape[1] if motors_v is not None else None)

    # airborne: EXTENDED_SYS_STATE's land state, else the heartbeat's ACTIVE state
    tx, ext = series("EXTENDED_SYS_STATE")
    airborne_source = "derived"
    if tx is not None:
        # placed at the latest boot time seen, which may be a millisecond clock: held from 1 us earlier
        airborne = np.nan_to_num(hold(tx - _CLOCK_SLACK_S, ext[:, 0], t), nan=_LANDED_ON_GROUND) > _LANDED_ON_GROUND
        airborne_source = "land_detector"
    elif len(heartbeats):
        hb_t = heartbeats[:, 0]
        order = np.argsort(hb_t, kind="stable")
        active = hold(hb_t[order], (heartbeats[order, 2] == _MAV_STATE_ACTIVE).astype(float), t)
        airborne = np.nan_to_num(active, nan=0.0) > 0.5
        airborne_source = "land_detector"
    else:
        airborne = np.ones(len(t), dtype=bool)

    if autopilot == "arc" and np.isnan(accel).all() and tilt is not None:
        notes.append("no accelerometer: the hover thrust is the mean over the airborne time (hover form)")
    return LogSamples(t_s=t - t[0], gyro=gyro, command=command, thrust=thrust, motors=motors, esc_rad_s=esc,
                      accel=accel, airborne=airborne, parameters=params, rate_hz=median_rate(t), source=source,
                      vehicle_type="multirotor", autopilot=autopilot, hover_estimate=None,
                      airborne_source=airborne_source, notes=tuple(notes), tilt_cos=tilt, rate_sp=rate_sp)
