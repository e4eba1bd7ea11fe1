"""Which messages the observer asks a stock autopilot for, at which rates, and what it got (no I/O).

Each need is a list of alternatives in order of preference; the observer asks for the first with
MAV_CMD_SET_MESSAGE_INTERVAL and falls back to the next when the autopilot refuses it.  Rates are
capped at what the autopilot can send: PX4 about 667 Hz a stream (its IMU at IMU_INTEG_RATE),
ArduPilot 0.8 of its main loop rate (SCHED_LOOP_RATE).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from identify.gains import AP_AXIS, PX4_AXIS

__all__ = ["Need", "StreamPlan", "plan", "rate_parameters", "wanted_parameters", "PX4_STREAM_CAP_HZ"]

PX4_STREAM_CAP_HZ = 667.0
AP_LOOP_FRACTION = 0.8

# message ids (common.xml)
MSG_ID = {"HIGHRES_IMU": 105, "SCALED_IMU": 26, "RAW_IMU": 27, "ATTITUDE_QUATERNION": 31, "ATTITUDE": 30,
          "SERVO_OUTPUT_RAW": 36, "ACTUATOR_OUTPUT_STATUS": 375, "ACTUATOR_CONTROL_TARGET": 140,
          "ESC_STATUS": 291, "LOCAL_POSITION_NED": 32, "EXTENDED_SYS_STATE": 245, "ATTITUDE_TARGET": 83,
          "ESC_TELEMETRY_1_TO_4": 11030, "ESC_TELEMETRY_5_TO_8": 11031}    # the last two: ardupilotmega.xml
MSG_NAME = {v: k for k, v in MSG_ID.items()}


@dataclass(frozen=True)
class Need:
    what: str                      # what it is for, as told to the user
    choices: tuple[str, ...]       # message names in order of preference
    fast: bool                     # at the observer's rate (else ``slow_hz``)
    slow_hz: float = 0.0
    required: bool = True          # the identification cannot go without it


_PX4 = (
    Need("gyro (the rate loop's filtered rates)", ("ATTITUDE_QUATERNION", "ATTITUDE"), True),
    Need("IMU (accelerometer)", ("HIGHRES_IMU",), True),
    Need("torque command (PX4 up to 1.13)", ("ACTUATOR_CONTROL_TARGET",), True, required=False),
    Need("motor outputs", ("SERVO_OUTPUT_RAW", "ACTUATOR_OUTPUT_STATUS"), True),
    Need("thrust setpoint", ("ATTITUDE_TARGET",), True),
    Need("land state", ("EXTENDED_SYS_STATE",), True),
    Need("rotor speeds", ("ESC_STATUS",), False, 50.0, required=False),
    Need("position", ("LOCAL_POSITION_NED",), False, 10.0, required=False),
)
_ARDUPILOT = (
    Need("gyro (the rate loop's filtered rates)", ("ATTITUDE_QUATERNION", "ATTITUDE"), True),
    Need("IMU (accelerometer)", ("SCALED_IMU", "RAW_IMU", "HIGHRES_IMU"), True),
    Need("motor outputs", ("SERVO_OUTPUT_RAW",), True),
    Need("thrust setpoint", ("ATTITUDE_TARGET",), True),
    Need("land state", ("EXTENDED_SYS_STATE",), True),
    # one interval for all: ArduPilot sends ESC_TELEMETRY_5_TO_8 (and on) with it, for the ESCs it has
    Need("rotor speeds", ("ESC_TELEMETRY_1_TO_4",), False, 50.0, required=False),
    Need("position", ("LOCAL_POSITION_NED",), False, 10.0, required=False),
)


def rate_parameters(autopilot: str) -> list[tuple[str, int]]:
    """(name, axis) of the autopilot's rate-controller parameters the suggestion covers, in order."""
    if autopilot == "px4":
        return [(PX4_AXIS[a] + k, i) for i, a in enumerate(("roll", "pitch", "yaw")) for k in ("P", "I", "D", "K", "FF")]
    return [(AP_AXIS[a] + k, i) for i, a in enumerate(("roll", "pitch", "yaw"))
            for k in ("P", "I", "D", "FF", "FLTT", "FLTD", "FLTE")]


def wanted_parameters(autopilot: str) -> list[str]:
    """Parameters the observer reads beyond the rate gains: hover thrust and the output mapping."""
    if autopilot == "px4":
        return ["MPC_THR_HOVER", "THR_MDL_FAC", "PWM_MAIN_MIN", "PWM_MAIN_MAX", "IMU_INTEG_RATE", "IMU_GYRO_RATEMAX",
                "CA_ROTOR_COUNT"]
    return ["MOT_THST_HOVER", "MOT_THST_EXPO", "MOT_PWM_MIN", "MOT_PWM_MAX", "SCHED_LOOP_RATE", "FRAME_CLASS",
            "FRAME_TYPE"]


def rate_cap_hz(autopilot: str, params: dict) -> float:
    """The fastest a stream can come: PX4's per-stream cap (IMU_INTEG_RATE for the IMU aside),
    ArduPilot's 0.8 of SCHED_LOOP_RATE (400 Hz by default)."""
    if autopilot == "px4":
        return PX4_STREAM_CAP_HZ
    return AP_LOOP_FRACTION * float(params.get("SCHED_LOOP_RATE") or 400.0)


@dataclass
class StreamPlan:
    """Where each need stands: the choice being asked for, and the outcome per message."""
    autopilot: str
    rate_hz: float
    needs: tuple[Need, ...]
    choice: list[int] = field(default_factory=list)       # index into each need's choices
    outcome: dict[str, str] = field(default_factory=dict)  # message -> "accepted" | "denied ..." | "no answer"

    def __post_init__(self):
        self.choice = [0] * len(self.needs)

    def interval_us(self, need: Need, params: dict) -> int:
        hz = min(self.rate_hz, rate_cap_hz(self.autopilot, params)) if need.fast else need.slow_hz
        if need.fast and self.autopilot == "px4" and need.choices[0] == "HIGHRES_IMU" and params.get("IMU_INTEG_RATE"):
            hz = min(hz, float(params["IMU_INTEG_RATE"]))
        return int(round(1e6 / hz))

    def next_request(self) -> tuple[int, str] | None:
        """(need index, message) to ask for next, or None when every need has an answer."""
        for i, need in enumerate(self.needs):
            c = self.choice[i]
            if c < len(need.choices) and need.choices[c] not in self.outcome:
                return i, need.choices[c]
        return None

    def answer(self, need_index: int, message: str, outcome: str) -> None:
        """Record the autopilot's answer; a refusal moves that need to its next choice."""
        self.outcome[message] = outcome
        if outcome != "accepted":
            self.choice[need_index] += 1

    def summary(self) -> list[str]:
        """One line per need: what was got, or what was refused and what that costs."""
        lines = []
        for i, need in enumerate(self.needs):
            c = self.choice[i]
            tried = need.choices[:c + 1]
            refused = [f"{m} {self.outcome[m]}" for m in tried if self.outcome.get(m, "accepted") != "accepted"]
            if c < len(need.choices) and self.outcome.get(need.choices[c]) == "accepted":
                got = need.choices[c]
                lines.append(f"{need.what}: {got}" + (f" ({', '.join(refused)})" if refused else ""))
            else:
                lines.append(f"{need.what}: none ({', '.join(refused) or 'not asked'})"
                             + (": cannot identify without it" if need.required else ""))
        return lines


def plan(autopilot: str, rate_hz: float) -> StreamPlan:
    if autopilot not in ("px4", "ardupilot"):
        raise ValueError(f"autopilot must be px4 or ardupilot, not {autopilot!r}")
    if not rate_hz > 0.0:
        raise ValueError(f"rate must be > 0 Hz, got {rate_hz!r}")
    return StreamPlan(autopilot, rate_hz, _PX4 if autopilot == "px4" else _ARDUPILOT)
