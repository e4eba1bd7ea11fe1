"""A flight log as the MAVLink stream a PX4 or ArduPilot autopilot would send (no I/O, no clock).

``Replay`` holds a log's samples (identify's LogSamples) and the log's parameters, and answers
what a ground station or companion computer asks an autopilot:

* MAV_CMD_SET_MESSAGE_INTERVAL: ACCEPTED for a message the log can give (sent at the interval
  asked, at most at the log's rate: one message per log sample), UNSUPPORTED for a message that
  autopilot does not send (PX4 >= 1.14: ACTUATOR_CONTROL_TARGET, ESC_TELEMETRY_*; ArduPilot:
  HIGHRES_IMU, ACTUATOR_OUTPUT_STATUS, ESC_STATUS), DENIED for one the log has no data for
  (LOCAL_POSITION_NED, rotor speeds without ESC samples, HIGHRES_IMU without an accelerometer).
* rotor speeds where the log has ESC samples, at most one per interval asked: PX4's ESC_STATUS (one
  message per four rotors, ``index`` 0, 4), ArduPilot's ESC_TELEMETRY_1_TO_4 with ESC_TELEMETRY_5_TO_8
  for rotors 5 to 8 (ArduPilot sends all of them for the one interval).
* the parameter protocol (protocol.param_server) over the log's parameters, plus the
  autopilot's default rate gains and hover thrust where the log lacks them; PARAM_SET is
  accepted, echoed and read back; an unknown name is answered PARAM_ERROR DOES_NOT_EXIST.
* SYSTEM_TIME with each HEARTBEAT: time_boot_ms on the log's clock (1 s at its first sample).
* HEARTBEAT with MAV_AUTOPILOT_PX4 or MAV_AUTOPILOT_ARDUPILOTMEGA, the frame's MAV_TYPE, the armed
  flag as the log has it (``armed``: its arming state; without one, armed while the motors run or
  the vehicle is airborne), MAV_STATE_ACTIVE while airborne; EXTENDED_SYS_STATE's landed_state
  ON_GROUND / IN_AIR from the log's land detector, else from its airborne flags where the thrust
  command is above idle (``landed``). Before the log plays and after its end the state is that of
  its first and its last sample.

What a LogSamples does not hold is not invented: the attitude is sent level (ATTITUDE_QUATERNION
identity, ATTITUDE roll = pitch = 0; its rates are the log's gyro), and no position is sent.
"""

from __future__ import annotations

import math

import numpy as np

from identify.logs.mavlink_messages import pwm_range
from identify.model import LogSamples
from observe.streams import MSG_ID, MSG_NAME
from protocol.dialect import mavlink
from protocol.param_server import ParamServer
from protocol.params import ParamDef

__all__ = ["DEFAULTS", "IDLE_THRUST", "Replay", "armed_state", "landed_state"]

AUTOPILOT_ID = {"px4": mavlink.MAV_AUTOPILOT_PX4, "ardupilot": mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA}
MAV_TYPE_FOR_ROTORS = {3: mavlink.MAV_TYPE_TRICOPTER, 4: mavlink.MAV_TYPE_QUADROTOR, 6: mavlink.MAV_TYPE_HEXAROTOR,
                       8: mavlink.MAV_TYPE_OCTOROTOR}
# the autopilots' defaults (PX4 1.14 parameter reference, ArduPilot Copter 4.5), for a log without them
DEFAULTS = {
    "px4": {"MC_ROLLRATE_P": 0.15, "MC_ROLLRATE_I": 0.2, "MC_ROLLRATE_D": 0.003, "MC_ROLLRATE_K": 1.0,
            "MC_ROLLRATE_FF": 0.0, "MC_PITCHRATE_P": 0.15, "MC_PITCHRATE_I": 0.2, "MC_PITCHRATE_D": 0.003,
            "MC_PITCHRATE_K": 1.0, "MC_PITCHRATE_FF": 0.0, "MC_YAWRATE_P": 0.2, "MC_YAWRATE_I": 0.1,
            "MC_YAWRATE_D": 0.0, "MC_YAWRATE_K": 1.0, "MC_YAWRATE_FF": 0.0, "MPC_THR_HOVER": 0.5,
            "IMU_INTEG_RATE": 200.0},
    "ardupilot": {"ATC_RAT_RLL_P": 0.135, "ATC_RAT_RLL_I": 0.135, "ATC_RAT_RLL_D": 0.0036, "ATC_RAT_RLL_FF": 0.0,
                  "ATC_RAT_RLL_FLTT": 20.0, "ATC_RAT_RLL_FLTD": 20.0, "ATC_RAT_RLL_FLTE": 0.0,
                  "ATC_RAT_PIT_P": 0.135, "ATC_RAT_PIT_I": 0.135, "ATC_RAT_PIT_D": 0.0036, "ATC_RAT_PIT_FF": 0.0,
                  "ATC_RAT_PIT_FLTT": 20.0, "ATC_RAT_PIT_FLTD": 20.0, "ATC_RAT_PIT_FLTE": 0.0,
                  "ATC_RAT_YAW_P": 0.18, "ATC_RAT_YAW_I": 0.018, "ATC_RAT_YAW_D": 0.0, "ATC_RAT_YAW_FF": 0.0,
                  "ATC_RAT_YAW_FLTT": 20.0, "ATC_RAT_YAW_FLTD": 0.0, "ATC_RAT_YAW_FLTE": 2.5,
                  "MOT_THST_HOVER": 0.35, "MOT_THST_EXPO": 0.65, "SCHED_LOOP_RATE": 400.0},
}
_NOT_SENT = {"px4": {"ACTUATOR_CONTROL_TARGET", "SCALED_IMU", "RAW_IMU", "ESC_TELEMETRY_1_TO_4",
                     "ESC_TELEMETRY_5_TO_8"},
             "ardupilot": {"ACTUATOR_CONTROL_TARGET", "HIGHRES_IMU", "ACTUATOR_OUTPUT_STATUS", "ESC_STATUS"}}
_ESC = ("ESC_STATUS", "ESC_TELEMETRY_1_TO_4")
_LANDED_ON_GROUND, _LANDED_IN_AIR = 1, 2
# a thrust command at or below this (0..1) is idle: the vehicle is on the ground (identify.segments'
# refine_airborne takes the same for its airborne samples, so the land state sent loses none of them)
IDLE_THRUST = 0.05
_RAD_S_TO_RPM = 60.0 / (2.0 * math.pi)
G = 9.80665


def _param_table(params: dict) -> tuple[ParamDef, ...]:
    table = []
    for name, value in sorted(params.items()):
        try:
            table.append(ParamDef(name, "REAL32", float(value), -3.0e38, 3.0e38, "", "from the log"))
        except ValueError:          # a name MAVLink cannot carry, or not a finite number
            continue
    return tuple(table)


class Replay:
    """The log's stream, one sample at a time; see the module docstring."""

    def __init__(self, samples: LogSamples, persona: str, *, system_id: int = 1, component_id: int = 1,
                 armed: np.ndarray | None = None) -> None:
        if persona not in AUTOPILOT_ID:
            raise ValueError(f"--as must be px4 or ardupilot, not {persona!r}")
        self.s = samples
        self.persona = persona
        self.system_id, self.component_id = system_id, component_id
        params = {k: v for k, v in samples.parameters.items() if isinstance(v, (int, float)) and math.isfinite(v)}
        self.defaulted = sorted(k for k in DEFAULTS[persona] if k not in params)
        params.update({k: DEFAULTS[persona][k] for k in self.defaulted})
        self.params = ParamServer(_param_table(params), system_id=system_id, component_id=component_id)
        self.n = len(samples.t_s)
        self.rate_hz = samples.rate_hz
        self.steps: dict[str, int] = {}          # message -> one every this many samples
        self.motors = samples.motors if samples.motors is not None else None
        self.n_rotors = samples.motors.shape[1] if samples.motors is not None else 4
        self.pwm = pwm_range(params)
        self.boot_us = np.round((samples.t_s - samples.t_s[0]) * 1e6).astype(np.int64) + 1_000_000
        g = samples.gyro
        self._gyro = np.nan_to_num(g)
        self._accel = np.nan_to_num(samples.accel) if np.isfinite(samples.accel).any() else None
        self.landed = landed_state(samples)
        self.armed = armed_state(samples, self.landed) if armed is None else np.asarray(armed, dtype=bool)
        self.armed_source = "the log's arming state" if armed is not None else "the motors and the land state"
        esc = samples.esc_rad_s
        self._esc = None if esc is None or not np.isfinite(esc).any() else esc
        self._esc_seen = np.cumsum(np.isfinite(esc).any(axis=1)) if self._esc is not None else None

    # ------------------------------------------------------------------ what the log can give
    def can_send(self, name: str) -> tuple[bool, str]:
        """(True, "") or (False, why) for a message name."""
        if name in _NOT_SENT[self.persona]:
            return False, f"{self.persona} does not send {name}"
        if name in ("HIGHRES_IMU", "SCALED_IMU", "RAW_IMU") and self._accel is None:
            return False, "the log has no accelerometer"
        if name in ("SERVO_OUTPUT_RAW", "ACTUATOR_OUTPUT_STATUS") and self.motors is None:
            return False, "the log has no motor outputs"
        if name in _ESC and self._esc is None:
            return False, "the log has no rotor speeds"
        if name == "ESC_TELEMETRY_5_TO_8":
            return False, "sent with ESC_TELEMETRY_1_TO_4, for the ESCs the vehicle has"
        if name in ("ATTITUDE_QUATERNION", "ATTITUDE", "ATTITUDE_TARGET", "EXTENDED_SYS_STATE", "HIGHRES_IMU",
                    "SCALED_IMU", "RAW_IMU", "SERVO_OUTPUT_RAW", "ACTUATOR_OUTPUT_STATUS") + _ESC:
            return True, ""
        return False, "the log has no data for it"

    def set_interval(self, msg_id: int, interval_us: float) -> int:
        """MAV_RESULT for MAV_CMD_SET_MESSAGE_INTERVAL (interval -1 stops, 0 the default: off here)."""
        name = MSG_NAME.get(int(msg_id))
        if name is None:
            return mavlink.MAV_RESULT_UNSUPPORTED if int(msg_id) != mavlink.MAVLINK_MSG_ID_HEARTBEAT \
                else mavlink.MAV_RESULT_DENIED
        ok, _why = self.can_send(name)
        if not ok:
            return mavlink.MAV_RESULT_UNSUPPORTED if name in _NOT_SENT[self.persona] else mavlink.MAV_RESULT_DENIED
        if interval_us <= 0:
            self.steps.pop(name, None)
        else:
            self.steps[name] = max(1, int(round(interval_us * 1e-6 * self.rate_hz)))
        return mavlink.MAV_RESULT_ACCEPTED

    def why_not(self, msg_id: int) -> str:
        name = MSG_NAME.get(int(msg_id), f"message {msg_id}")
        return self.can_send(name)[1] if name in MSG_ID else "not a message this replay knows"

    # ------------------------------------------------------------------ messages
    def airborne(self, i: int) -> bool:
        """In the air at log sample ``i`` (before the log: its first sample; after it: its last)."""
        return not self.landed[min(max(i, 0), self.n - 1)]

    def is_armed(self, i: int) -> bool:
        return bool(self.armed[min(max(i, 0), self.n - 1)])

    def heartbeat(self, i: int):
        armed = mavlink.MAV_MODE_FLAG_SAFETY_ARMED if self.is_armed(i) else 0
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | armed
        return mavlink.MAVLink_heartbeat_message(
            MAV_TYPE_FOR_ROTORS.get(self.n_rotors, mavlink.MAV_TYPE_QUADROTOR), AUTOPILOT_ID[self.persona], base, 0,
            mavlink.MAV_STATE_ACTIVE if self.airborne(i) else mavlink.MAV_STATE_STANDBY, 3)

    def system_time(self, i: int):
        """SYSTEM_TIME, sent with each HEARTBEAT as both autopilots do: the boot clock at log sample ``i``
        (the log's time from 1 s at its first sample; no UTC: the log's is not replayed)."""
        return mavlink.MAVLink_system_time_message(0, int(self.boot_us[min(max(i, 0), self.n - 1)] // 1000))

    def state_changes(self) -> str:
        """The log's take-offs, landings, armings and disarmings, for the user: "disarmed, on the ground;
        armed at 0.5 s, in the air at 2.7 s"."""
        t = self.s.t_s - self.s.t_s[0]
        words = [("armed" if self.armed[0] else "disarmed") + ", " + ("on the ground" if self.landed[0] else
                                                                       "in the air")]
        events = []
        for flags, on, off in ((self.armed, "armed", "disarmed"), (~self.landed, "in the air", "on the ground")):
            for k in np.flatnonzero(np.diff(flags.astype(np.int8))) + 1:
                events.append((t[k], f"{on if flags[k] else off} at {t[k]:.1f} s"))
        return "; ".join(words + [", ".join(e for _, e in sorted(events))] if events else words)

    def state_messages(self, i: int) -> list:
        """What goes on while the log is not playing (before it and after its end), with each HEARTBEAT:
        EXTENDED_SYS_STATE if it was asked for (an autopilot keeps streaming it)."""
        return [self._message("EXTENDED_SYS_STATE", min(max(i, 0), self.n - 1))] \
            if "EXTENDED_SYS_STATE" in self.steps else []

    def _esc_due(self, i: int, step: int) -> bool:
        """The log's rotor speeds are sparse: sent where sampled, the first sample in each interval."""
        seen = self._esc_seen
        if not np.isfinite(self._esc[i]).any():
            return False
        start = i - i % step
        return seen[i] - (seen[start - 1] if start > 0 else 0) == 1

    def messages(self, i: int) -> list:
        """The messages due at log sample ``i`` for the intervals asked."""
        out = []
        for name, step in self.steps.items():
            if name in _ESC:
                if self._esc_due(i, step):
                    out.extend(self._esc_messages(name, i))
            elif i % step == 0:
                out.append(self._message(name, i))
        return out

    def _esc_messages(self, name: str, i: int) -> list:
        w = self._esc[i]
        rpm = [int(round(abs(v) * _RAD_S_TO_RPM)) if math.isfinite(v) else 0 for v in w]
        rpm += [0] * (-len(rpm) % 4)
        blocks = range(0, min(len(rpm), 8), 4)
        if name == "ESC_STATUS":
            t_us = int(self.boot_us[i])
            return [mavlink.MAVLink_esc_status_message(b, t_us, rpm[b:b + 4], [0.0] * 4, [0.0] * 4) for b in blocks]
        kinds = (mavlink.MAVLink_esc_telemetry_1_to_4_message, mavlink.MAVLink_esc_telemetry_5_to_8_message)
        return [kinds[b // 4]([0] * 4, [0] * 4, [0] * 4, [0] * 4, [min(r, 0xFFFF) for r in rpm[b:b + 4]], [0] * 4)
                for b in blocks]

    def _message(self, name: str, i: int):
        t_us = int(self.boot_us[i])
        t_ms = t_us // 1000
        g = self._gyro[i]
        if name == "HIGHRES_IMU":
            a = self._accel[i]
            return mavlink.MAVLink_highres_imu_message(t_us, a[0], a[1], a[2], g[0], g[1], g[2], 0, 0, 0, 0, 0, 0, 0,
                                                       0x3F)
        if name in ("SCALED_IMU", "RAW_IMU"):
            a = self._accel[i] / G * 1e3
            gi = [int(round(v * 1e3)) for v in g]
            ai = [int(np.clip(round(v), -32768, 32767)) for v in a]
            if name == "SCALED_IMU":
                return mavlink.MAVLink_scaled_imu_message(t_ms, *ai, *gi, 0, 0, 0)
            return mavlink.MAVLink_raw_imu_message(t_us, *ai, *gi, 0, 0, 0)
        if name == "ATTITUDE_QUATERNION":
            return mavlink.MAVLink_attitude_quaternion_message(t_ms, 1.0, 0.0, 0.0, 0.0, g[0], g[1], g[2])
        if name == "ATTITUDE":
            return mavlink.MAVLink_attitude_message(t_ms, 0.0, 0.0, 0.0, g[0], g[1], g[2])
        if name == "ATTITUDE_TARGET":
            thrust = float(np.nan_to_num(self.s.thrust[i]))
            return mavlink.MAVLink_attitude_target_message(t_ms, 0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, thrust)
        if name == "EXTENDED_SYS_STATE":
            return mavlink.MAVLink_extended_sys_state_message(
                mavlink.MAV_VTOL_STATE_MC, _LANDED_ON_GROUND if self.landed[i] else _LANDED_IN_AIR)
        if name == "SERVO_OUTPUT_RAW":
            lo, hi = self.pwm
            u = np.nan_to_num(self.motors[i])[:8]
            pwm = [int(round(lo + (hi - lo) * v)) for v in u] + [0] * (8 - len(u))
            return mavlink.MAVLink_servo_output_raw_message(t_us & 0xFFFFFFFF, 0, *pwm)
        if name == "ACTUATOR_OUTPUT_STATUS":
            u = list(np.nan_to_num(self.motors[i])[:32])
            return mavlink.MAVLink_actuator_output_status_message(t_us, len(u), u + [0.0] * (32 - len(u)))
        raise KeyError(name)


def landed_state(samples: LogSamples) -> np.ndarray:
    """(N,) on the ground: the log's land detector where it has one, else where its airborne flags
    are off or the thrust command is idle (a log without one counts as airborne throughout)."""
    airborne = np.asarray(samples.airborne, dtype=bool)
    if samples.airborne_source != "land_detector":
        airborne = airborne & (np.nan_to_num(samples.thrust) > IDLE_THRUST)
    return ~airborne


def armed_state(samples: LogSamples, landed: np.ndarray) -> np.ndarray:
    """(N,) armed, for a log without its arming state: airborne, or the motors or the thrust above zero."""
    running = np.nan_to_num(samples.thrust) > 0.0
    if samples.motors is not None:
        running |= (np.nan_to_num(samples.motors) > 0.0).any(axis=1)
    return ~landed | running
