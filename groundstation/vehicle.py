"""What the ground station knows about one vehicle: :class:`VehicleState`, fed message by message.

``VehicleState.handle(msg, now)`` updates the state from one MAVLink message of that system id
and returns the discrete events it caused (status text, parameter echoes, command
acknowledgements). Series are ring buffers in vehicle time (``time_boot_ms``); ``now`` is the
ground station's monotonic clock, used for ages. No I/O, no clock, no UI.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

from groundstation.commands import CommandTracker
from groundstation.params import ParamSync
from groundstation.series import Series
from protocol.dialect import mavlink

__all__ = [
    "AXES",
    "CONTROLLER_NAMES",
    "INERTIA_FLAG_NAMES",
    "INERTIA_STATES",
    "MASS_MODE_NAMES",
    "MODE_NAMES",
    "MODIFICATION_NAMES",
    "NOT_VEHICLES",
    "StatusText",
    "VehicleState",
]

MODE_NAMES = {0: "DISARMED", 1: "IDLE", 2: "TAKEOFF", 3: "HOVER", 4: "LANDING"}  # HEARTBEAT.custom_mode
CONTROLLER_NAMES = {0: "P baseline", 1: "MRAC", 2: "composite"}  # ARC_CONTROLLER
MODIFICATION_NAMES = {0: "none", 1: "dead-zone", 2: "sigma", 3: "e-mod", 4: "projection"}  # ARC_MODIFICATION
MASS_MODE_NAMES = {0: "general", 1: "hover"}
# ARC_MONITOR_FLAG bit -> short warning shown to the user
MONITOR_WARNINGS = (
    (mavlink.ARC_MONITOR_FLAG_DRIFT, "drift"),
    (mavlink.ARC_MONITOR_FLAG_BURSTING, "bursting"),
    (mavlink.ARC_MONITOR_FLAG_ADAPTATION_FROZEN, "adaptation frozen"),
    (mavlink.ARC_MONITOR_FLAG_MASS_IMPLAUSIBLE, "mass implausible"),
    (mavlink.ARC_MONITOR_FLAG_TORQUE_BOUND, "torque bound"),
    (mavlink.ARC_MONITOR_FLAG_SATURATED, "saturated"),
    (mavlink.ARC_MONITOR_FLAG_GCS_LOST, "GCS lost"),
    (mavlink.ARC_MONITOR_FLAG_VEHICLE_LINK_LOST, "vehicle link lost"),
)
# ARC_MOTOR_TAU_SOURCE -> name (``watch --json`` motor_tau_source, the Overview)
MOTOR_TAU_SOURCE_NAMES = {
    mavlink.ARC_MOTOR_TAU_SOURCE_PARAMETER: "parameter",
    mavlink.ARC_MOTOR_TAU_SOURCE_ESC: "ESC",
    mavlink.ARC_MOTOR_TAU_SOURCE_RATES: "rates",
}
# ARC_INERTIA_FLAG bit -> name in ``watch --json`` (inertia_flags)
INERTIA_FLAG_NAMES = (
    (mavlink.ARC_INERTIA_FLAG_FROZEN_BY_MONITOR, "frozen_by_monitor"),
    (mavlink.ARC_INERTIA_FLAG_IMPLAUSIBLE, "implausible"),
    (mavlink.ARC_INERTIA_FLAG_ZERO, "zero"),
    (mavlink.ARC_INERTIA_FLAG_STOPPED_BY_USER, "stopped_by_user"),
)
# What VehicleState.inertia_state(axis) returns (or None: not adapting, nothing flagged)
INERTIA_STATES = ("converged", "learning", "frozen", "zero", "implausible", "stopped")
MASS_FLAG_WARNINGS = (
    (mavlink.ARC_MASS_FLAG_IMPLAUSIBLE, "mass implausible"),
    (mavlink.ARC_MASS_FLAG_FALLBACK, "mass fallback"),
)
VEHICLE_TYPES = {
    mavlink.MAV_TYPE_QUADROTOR: "quad",
    mavlink.MAV_TYPE_HEXAROTOR: "hexa",
    mavlink.MAV_TYPE_OCTOROTOR: "octo",
    mavlink.MAV_TYPE_TRICOPTER: "tri",
    mavlink.MAV_TYPE_GENERIC: "generic",
}
SEVERITY_NAMES = {
    0: "EMERGENCY", 1: "ALERT", 2: "CRITICAL", 3: "ERROR", 4: "WARNING", 5: "NOTICE", 6: "INFO", 7: "DEBUG",
}
# Types that are not vehicles: their heartbeats never create a VehicleState.
NOT_VEHICLES = (mavlink.MAV_TYPE_GCS, mavlink.MAV_TYPE_ONBOARD_CONTROLLER)
AXES = ("x", "y", "z")
STEADY_WINDOW_S = 3.0     # an estimate is "steady" when it moved less than STEADY_SPREAD over this window
STEADY_SPREAD = 0.02      # relative (max - min) / |mean|
HEARTBEAT_TIMEOUT_S = 3.0


@dataclass(frozen=True)
class StatusText:
    sysid: int
    severity: int
    text: str
    t: float  # ground-station clock

    @property
    def severity_name(self) -> str:
        return SEVERITY_NAMES.get(self.severity, str(self.severity))


def _finite(x: float) -> float | None:
    return float(x) if isinstance(x, (int, float)) and math.isfinite(x) else None


def _text(raw) -> str:
    if isinstance(raw, (bytes, bytearray)):
        raw = raw.decode("utf-8", errors="replace")
    return str(raw).split("\x00", 1)[0]


class VehicleState:
    """What the ground station knows about one vehicle (one MAVLink system id)."""

    def __init__(self, sysid: int, *, gcs_sysid: int = 255, gcs_compid: int = 190, history: int = 3000) -> None:
        self.sysid = sysid
        self.compid = 1  # the autopilot component, updated from its HEARTBEAT
        # heartbeat
        self.heartbeat_t: float | None = None
        self.heartbeats = 0
        self.vehicle_type: int | None = None
        self.autopilot: int | None = None
        self.base_mode = 0
        self.custom_mode: int | None = None
        self.system_status: int | None = None
        self.t_vehicle = 0.0  # s, latest time_boot_ms seen
        # SYS_STATUS
        self.cpu_load_pct: float | None = None
        self.battery_voltage_v: float | None = None
        self.battery_current_a: float | None = None
        self.battery_remaining_pct: int | None = None
        self.cpu_history = Series(1, 600)
        self.battery_history = Series(3, 600)  # voltage, current, remaining
        # ATTITUDE
        self.attitude: tuple[float, float, float] | None = None  # roll, pitch, yaw, rad
        self.body_rates: tuple[float, float, float] | None = None
        # ARC_INERTIA
        self.inertia: tuple[float, float, float] | None = None
        self.products: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self.excitation: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self.converged_mask = 0
        self.adapting_mask = 0
        self.inertia_flags = 0   # ARC_INERTIA_FLAG; 0 from an onboard without the extension fields
        self.physical_mask = 0   # ARC_AXIS bits of the physical principal moments (0 from such an onboard)
        self.controller: int | None = None
        self.modification: int | None = None
        self.param_count_inertia = 3
        self.inertia_history = Series(6, history)  # Jxx, Jyy, Jzz, Jyz, Jxz, Jxy
        # ARC_ACTUATOR: the motor time constant, the learnt damping D (Nm s/rad) and bias b (Nm) per axis
        self.motor_tau: float | None = None            # s, what the rate law's actuator model uses
        self.motor_tau_estimate: float | None = None   # s, latest identified; None while none
        self.motor_tau_rel_std: float | None = None
        self.motor_tau_source: int | None = None       # ARC_MOTOR_TAU_SOURCE
        self.motor_tau_identified = False
        self.damping: tuple[float, float, float] | None = None
        self.bias: tuple[float, float, float] | None = None
        # ARC_MASS
        self.mass: float | None = None
        self.mass_variance: float | None = None
        self.kn_estimate: float | None = None
        self.mass_thrust: float | None = None
        self.mass_mode: int | None = None
        self.mass_flags = 0
        self.mass_history = Series(2, history)  # mass, variance
        # ARC_RATE_LOOP: rate_des[3], rate_ref[3], rate_meas[3]
        self.rate_history = Series(9, 1500)
        self.torque: tuple[float, float, float] | None = None
        self.thrust_cmd: float | None = None
        # ARC_MONITOR
        self.monitor_flags = 0
        self.torque_bound: float | None = None
        self.torque_available: float | None = None
        self.cycle_us_p99: float | None = None
        self.signing_rejected = 0
        self.monitor_t: float | None = None
        # NAMED_VALUE_FLOAT mirror (generic tools' view of the estimates)
        self.named: dict[str, float] = {}
        # messages, parameters, commands
        self.messages: deque[StatusText] = deque(maxlen=500)
        self.message_count = 0
        self.counts: dict[str, int] = {}
        self.params = ParamSync(sysid, self.compid)
        self.commands = CommandTracker(sysid, self.compid, gcs_sysid=gcs_sysid, gcs_compid=gcs_compid)

    # ----------------------------------------------------------- derived state

    @property
    def armed(self) -> bool:
        return bool(self.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)

    @property
    def mode_name(self) -> str:
        if self.custom_mode is None:
            return "?"
        return MODE_NAMES.get(self.custom_mode, f"mode {self.custom_mode}")

    @property
    def type_name(self) -> str:
        if self.vehicle_type is None:
            return "?"
        return VEHICLE_TYPES.get(self.vehicle_type, f"type {self.vehicle_type}")

    @property
    def controller_name(self) -> str:
        if self.controller is None:
            return "?"
        return CONTROLLER_NAMES.get(self.controller, f"ctrl {self.controller}")

    @property
    def modification_name(self) -> str:
        if self.modification is None:
            return "?"
        return MODIFICATION_NAMES.get(self.modification, f"mod {self.modification}")

    @property
    def adapting(self) -> bool:
        return bool(self.adapting_mask)

    def heartbeat_age(self, now: float) -> float | None:
        return None if self.heartbeat_t is None else now - self.heartbeat_t

    def alive(self, now: float) -> bool:
        age = self.heartbeat_age(now)
        return age is not None and age < HEARTBEAT_TIMEOUT_S

    def inertia_estimate(self) -> tuple[float, float, float] | None:
        """Jxx, Jyy, Jzz from ARC_INERTIA, else from the NAMED_VALUE_FLOAT mirror."""
        if self.inertia is not None:
            return self.inertia
        mirror = tuple(self.named.get(k) for k in ("ARC_JXX", "ARC_JYY", "ARC_JZZ"))
        return mirror if all(v is not None for v in mirror) else None  # type: ignore[return-value]

    def mass_estimate(self) -> float | None:
        return self.mass if self.mass is not None else self.named.get("ARC_MASS")

    def warnings(self) -> list[str]:
        out = [label for bit, label in MONITOR_WARNINGS if self.monitor_flags & bit]
        out += [label for bit, label in MASS_FLAG_WARNINGS if self.mass_flags & bit and label not in out]
        return out

    @property
    def inertia_flag_names(self) -> list[str]:
        """The ARC_INERTIA_FLAG bits set, by name (unknown bits as ``bit_N``)."""
        known = [name for bit, name in INERTIA_FLAG_NAMES if self.inertia_flags & bit]
        spare = self.inertia_flags & ~sum(bit for bit, _ in INERTIA_FLAG_NAMES)
        return known + [f"bit_{n}" for n in range(8) if spare >> n & 1]

    @property
    def frozen(self) -> bool:
        """Adaptation frozen by the drift/bursting monitor (ARC_INERTIA.flags)."""
        return bool(self.inertia_flags & mavlink.ARC_INERTIA_FLAG_FROZEN_BY_MONITOR)

    def inertia_state(self, axis: int) -> str | None:
        """What the vehicle says of the estimate about ``axis``: one of INERTIA_STATES, or None.

        stopped (by the user) > zero (feedback only) > implausible (this axis' moment not
        physical) > frozen (by a monitor) > converged > learning (adapting); None when the axis
        is neither adapting nor converged and nothing is flagged, or before any ARC_INERTIA.
        """
        if self.inertia is None:
            return None
        bit, flags = 1 << axis, self.inertia_flags
        if flags & mavlink.ARC_INERTIA_FLAG_STOPPED_BY_USER:
            return "stopped"
        if flags & mavlink.ARC_INERTIA_FLAG_ZERO:
            return "zero"
        if flags & mavlink.ARC_INERTIA_FLAG_IMPLAUSIBLE and not self.physical_mask & bit:
            return "implausible"
        if flags & mavlink.ARC_INERTIA_FLAG_FROZEN_BY_MONITOR:
            return "frozen"
        if self.converged_mask & bit:
            return "converged"
        if self.adapting_mask & bit:
            return "learning"
        return None

    def converged(self, axis: int) -> bool:
        """The vehicle says the estimate about ``axis`` converged, and nothing flagged overrides it."""
        return self.inertia_state(axis) == "converged"

    def axis_state(self, axis: int) -> str:
        """What the overview shows: :meth:`inertia_state`, else steady (not adapting, and the GCS sees
        the estimate settled), else '' ."""
        state = self.inertia_state(axis)
        if state is None and self.axis_steady(axis):
            return "steady"
        return state or ""

    def axis_steady(self, axis: int) -> bool:
        """The estimate moved less than STEADY_SPREAD (relative) over the last STEADY_WINDOW_S."""
        last = self.inertia_history.last
        if last is None or last[0] - self.inertia_history.data[0][0] < STEADY_WINDOW_S:
            return False
        values = [s[1 + axis] for s in self.inertia_history.since(last[0] - STEADY_WINDOW_S)]
        mean = sum(values) / len(values)
        if mean <= 0.0:
            return False
        return (max(values) - min(values)) / mean < STEADY_SPREAD

    def tracking_error_rms(self, axis: int, window: float = 2.0) -> float | None:
        """RMS of rate_ref - rate_meas about ``axis`` over the last ``window`` s of ARC_RATE_LOOP."""
        last = self.rate_history.last
        if last is None:
            return None
        rows = self.rate_history.since(last[0] - window)
        sq = [(r[4 + axis] - r[7 + axis]) ** 2 for r in rows]
        return math.sqrt(sum(sq) / len(sq))

    # ----------------------------------------------------------- messages in

    def handle(self, msg, now: float) -> list:
        kind = msg.get_type()
        self.counts[kind] = self.counts.get(kind, 0) + 1
        t_ms = getattr(msg, "time_boot_ms", None)
        if t_ms is not None:
            t = t_ms * 1e-3
            if t < self.t_vehicle - 1.0:  # the vehicle restarted: its clock began again
                self._restarted()
            self.t_vehicle = t
        handler = _HANDLERS.get(kind)
        if handler is not None:
            return handler(self, msg, now) or []
        return []

    def _restarted(self) -> None:
        for series in (self.cpu_history, self.battery_history, self.inertia_history, self.mass_history,
                       self.rate_history):
            series.data.clear()

    def _heartbeat(self, msg, now: float):
        self.heartbeat_t = now
        self.heartbeats += 1
        self.compid = msg.get_srcComponent()
        self.params.target_component = self.compid
        self.commands.target_component = self.compid
        self.vehicle_type = msg.type
        self.autopilot = msg.autopilot
        self.base_mode = msg.base_mode
        self.custom_mode = msg.custom_mode
        self.system_status = msg.system_status

    def _sys_status(self, msg, now: float):
        self.cpu_load_pct = msg.load / 10.0
        self.battery_voltage_v = msg.voltage_battery / 1000.0 if msg.voltage_battery != 0xFFFF else None
        self.battery_current_a = msg.current_battery / 100.0 if msg.current_battery >= 0 else None
        self.battery_remaining_pct = msg.battery_remaining if msg.battery_remaining >= 0 else None
        t = self.t_vehicle
        self.cpu_history.append(t, self.cpu_load_pct)
        nan = float("nan")
        self.battery_history.append(
            t,
            nan if self.battery_voltage_v is None else self.battery_voltage_v,
            nan if self.battery_current_a is None else self.battery_current_a,
            nan if self.battery_remaining_pct is None else float(self.battery_remaining_pct),
        )

    def _attitude(self, msg, now: float):
        self.attitude = (msg.roll, msg.pitch, msg.yaw)
        self.body_rates = (msg.rollspeed, msg.pitchspeed, msg.yawspeed)

    def _arc_inertia(self, msg, now: float):
        j = tuple(float(v) for v in msg.inertia)
        prod = tuple(float(v) for v in msg.products)
        if not all(math.isfinite(v) for v in j + prod):
            return
        self.inertia = j  # type: ignore[assignment]
        self.products = prod  # type: ignore[assignment]
        self.excitation = tuple(float(v) for v in msg.excitation)  # type: ignore[assignment]
        self.converged_mask = msg.converged
        self.adapting_mask = msg.adapting
        self.controller = msg.controller
        self.modification = msg.modification
        self.param_count_inertia = msg.param_count
        # extension fields: a frame from an older onboard decodes them as 0 (absent on foreign objects)
        self.inertia_flags = int(getattr(msg, "flags", 0) or 0)
        self.physical_mask = int(getattr(msg, "physical", 0) or 0)
        self.inertia_history.append(self.t_vehicle, *j, *prod)

    def _arc_actuator(self, msg, now: float):
        self.motor_tau = _finite(msg.motor_tau)
        self.motor_tau_estimate = _finite(msg.motor_tau_estimate)
        self.motor_tau_rel_std = _finite(msg.motor_tau_rel_std)
        self.motor_tau_source = msg.motor_tau_source
        self.motor_tau_identified = bool(msg.motor_tau_identified)
        d = tuple(float(v) for v in msg.damping)
        b = tuple(float(v) for v in msg.bias)
        if all(math.isfinite(v) for v in d + b):
            self.damping, self.bias = d, b  # type: ignore[assignment]

    @property
    def motor_tau_source_name(self) -> str | None:
        """"parameter", "ESC" or "rates" (ARC_MOTOR_TAU_SOURCE); None before any ARC_ACTUATOR."""
        if self.motor_tau_source is None:
            return None
        return MOTOR_TAU_SOURCE_NAMES.get(self.motor_tau_source, f"source {self.motor_tau_source}")

    def _arc_mass(self, msg, now: float):
        self.mass_flags = msg.flags
        self.mass_mode = msg.mode
        self.kn_estimate = _finite(msg.kn_estimate)
        self.mass_thrust = _finite(msg.thrust)
        mass, var = _finite(msg.mass), _finite(msg.variance)
        if mass is None:
            return
        self.mass, self.mass_variance = mass, var
        self.mass_history.append(self.t_vehicle, mass, var if var is not None else float("nan"))

    def _arc_rate_loop(self, msg, now: float):
        values = (*msg.rate_des, *msg.rate_ref, *msg.rate_meas)
        self.rate_history.append(self.t_vehicle, *(float(v) for v in values))
        self.torque = tuple(msg.torque)  # type: ignore[assignment]
        self.thrust_cmd = msg.thrust

    def _arc_monitor(self, msg, now: float):
        self.monitor_flags = msg.flags
        self.torque_bound = _finite(msg.torque_bound)
        self.torque_available = _finite(msg.torque_available)
        self.cycle_us_p99 = _finite(msg.cycle_us_p99)
        self.signing_rejected = msg.signing_rejected
        self.monitor_t = now

    def _named_value_float(self, msg, now: float):
        value = _finite(msg.value)
        if value is not None:
            self.named[_text(msg.name)] = value

    def _statustext(self, msg, now: float):
        entry = StatusText(self.sysid, msg.severity, _text(msg.text), now)
        self.messages.append(entry)
        self.message_count += 1
        return [entry]

    def _param(self, msg, now: float):
        return self.params.handle(msg, now)

    def _command_ack(self, msg, now: float):
        return self.commands.handle(msg, now)


_HANDLERS = {
    "HEARTBEAT": VehicleState._heartbeat,
    "SYS_STATUS": VehicleState._sys_status,
    "ATTITUDE": VehicleState._attitude,
    "ARC_INERTIA": VehicleState._arc_inertia,
    "ARC_MASS": VehicleState._arc_mass,
    "ARC_ACTUATOR": VehicleState._arc_actuator,
    "ARC_RATE_LOOP": VehicleState._arc_rate_loop,
    "ARC_MONITOR": VehicleState._arc_monitor,
    "NAMED_VALUE_FLOAT": VehicleState._named_value_float,
    "STATUSTEXT": VehicleState._statustext,
    "PARAM_VALUE": VehicleState._param,
    "PARAM_ERROR": VehicleState._param,
    "COMMAND_ACK": VehicleState._command_ack,
}
