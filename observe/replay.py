"""A flight log as the MAVLink stream a PX4 or ArduPilot autopilot would send (no I/O, no clock).

``Replay`` holds a log's samples (identify's LogSamples) and the log's parameters, and answers
what a ground station or companion computer asks an autopilot:

* MAV_CMD_SET_MESSAGE_INTERVAL: ACCEPTED for a message the log can give (sent at the interval
  asked, at most at the log's rate: one message per log sample), UNSUPPORTED for a message that
  autopilot does not send (PX4 >= 1.14: ACTUATOR_CONTROL_TARGET; ArduPilot: HIGHRES_IMU,
  ACTUATOR_OUTPUT_STATUS, ESC_STATUS), DENIED for one the log has no data for (LOCAL_POSITION_NED,
  ESC_STATUS without rotor speeds, HIGHRES_IMU without an accelerometer).
* the parameter protocol (protocol.param_server) over the log's parameters, plus the
  autopilot's default rate gains and hover thrust where the log lacks them; PARAM_SET is
  accepted, echoed and read back; an unknown name is answered PARAM_ERROR DOES_NOT_EXIST.
* HEARTBEAT with MAV_AUTOPILOT_PX4 or MAV_AUTOPILOT_ARDUPILOTMEGA, the frame's MAV_TYPE, armed
  and MAV_STATE_ACTIVE while airborne; EXTENDED_SYS_STATE's landed_state from the log's land state.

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

__all__ = ["DEFAULTS", "Replay"]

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
_NOT_SENT = {"px4": {"ACTUATOR_CONTROL_TARGET", "SCALED_IMU", "RAW_IMU"},
             "ardupilot": {"ACTUATOR_CONTROL_TARGET", "HIGHRES_IMU", "ACTUATOR_OUTPUT_STATUS", "ESC_STATUS"}}
_LANDED_ON_GROUND, _LANDED_IN_AIR = 1, 2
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

    def __init__(self, samples: LogSamples, persona: str, *, system_id: int = 1, component_id: int = 1) -> None:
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

    # ------------------------------------------------------------------ what the log can give
    def can_send(self, name: str) -> tuple[bool, str]:
        """(True, "") or (False, why) for a message name."""
        if name in _NOT_SENT[self.persona]:
            return False, f"{self.persona} does not send {name}"
        if name in ("HIGHRES_IMU", "SCALED_IMU", "RAW_IMU") and self._accel is None:
            return False, "the log has no accelerometer"
        if name in ("SERVO_OUTPUT_RAW", "ACTUATOR_OUTPUT_STATUS") and self.motors is None:
            return False, "the log has no motor outputs"
        if name == "ESC_STATUS" and self.s.esc_rad_s is None:
            return False, "the log has no rotor speeds"
        if name in ("ATTITUDE_QUATERNION", "ATTITUDE", "ATTITUDE_TARGET", "EXTENDED_SYS_STATE", "HIGHRES_IMU",
                    "SCALED_IMU", "RAW_IMU", "SERVO_OUTPUT_RAW", "ACTUATOR_OUTPUT_STATUS", "ESC_STATUS"):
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
        return bool(self.s.airborne[min(i, self.n - 1)])

    def heartbeat(self, i: int):
        flying = self.airborne(i)
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mavlink.MAV_MODE_FLAG_SAFETY_ARMED if flying else 0)
        return mavlink.MAVLink_heartbeat_message(
            MAV_TYPE_FOR_ROTORS.get(self.n_rotors, mavlink.MAV_TYPE_QUADROTOR), AUTOPILOT_ID[self.persona], base, 0,
            mavlink.MAV_STATE_ACTIVE if flying else mavlink.MAV_STATE_STANDBY, 3)

    def messages(self, i: int) -> list:
        """The messages due at log sample ``i`` for the intervals asked."""
        out = []
        for name, step in self.steps.items():
            if name == "ESC_STATUS" and not np.isfinite(self.s.esc_rad_s[i]).any():
                continue                     # the log's rotor speeds are sparse: sent where sampled
            if i % step == 0:
                out.append(self._message(name, i))
        return out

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
                mavlink.MAV_VTOL_STATE_MC, _LANDED_IN_AIR if self.airborne(i) else _LANDED_ON_GROUND)
        if name == "SERVO_OUTPUT_RAW":
            lo, hi = self.pwm
            u = np.nan_to_num(self.motors[i])[:8]
            pwm = [int(round(lo + (hi - lo) * v)) for v in u] + [0] * (8 - len(u))
            return mavlink.MAVLink_servo_output_raw_message(t_us & 0xFFFFFFFF, 0, *pwm)
        if name == "ACTUATOR_OUTPUT_STATUS":
            u = list(np.nan_to_num(self.motors[i])[:32])
            return mavlink.MAVLink_actuator_output_status_message(t_us, len(u), u + [0.0] * (32 - len(u)))
        if name == "ESC_STATUS":
            w = self.s.esc_rad_s[i][:4]
            rpm = [int(round(v * _RAD_S_TO_RPM)) if math.isfinite(v) else 0 for v in w] + [0] * (4 - len(w[:4]))
            return mavlink.MAVLink_esc_status_message(0, t_us, rpm[:4], [0.0] * 4, [0.0] * 4)
        raise KeyError(name)
