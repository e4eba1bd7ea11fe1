"""The onboard process: wires the vehicle link, the GCS link, parameters, time and persistence to
the pure algorithms (the PX4 ``src/modules`` half of the design; the math lives beside it).

Per HIL_SENSOR (the vehicle link's clock, ``time_usec``):

    gyro, accel, attitude, rotor speeds -> flight modes -> attitude/altitude hold or calibration
    -> w_des -> rate controller (MRAC | P) -> torque, collective thrust (mass feed-forward)
    -> allocation -> motor-gain compensation -> HIL_ACTUATOR_CONTROLS

and, on a schedule in vehicle time, telemetry to the GCS.  The node never reads the wall clock in
control code; it reads it only to measure its own loop utilisation (SYS_STATUS.load).
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass, field

from onboard import flight
from onboard.allocation import Allocator
from onboard.attitude_hold import AltitudeHold, AttitudeHold, quaternion_from_euler
from onboard.baseline import ProportionalRateController
from onboard.excitation import IN_FLIGHT, TEST_STAND
from onboard.links import VehicleLink
from onboard.mass_estimator import MassEstimator, MassMode
from onboard.motor_gain import MotorGainEstimator
from onboard.mrac import RateMRAC
from onboard.persistence import StateStore
from protocol import hil_codec
from protocol.commands import CommandServer
from protocol.dialect import mavlink
from protocol.links import open_link
from protocol.param_server import ParamServer
from protocol.params import PARAMS

G = 9.80665
MSG_HIL_SENSOR = 107
MSG_HIL_STATE_QUATERNION = 115
MSG_ESC_STATUS = 291
MSG_BATTERY_STATUS = 147
LOCKSTEP_FLAG = 1
RPM_TO_RAD_S = 2.0 * math.pi / 60.0

# The fixed collective thrust on the test stand (thesis cases I-III), as a fraction of the
# airframe's maximum: mid-range rotor speeds, far from both speed limits.
TEST_STAND_THRUST_FRACTION = 0.4


@dataclass
class NodeConfig:
    vehicle_link: str = "tcp:127.0.0.1:4560"
    gcs: str | None = "udpout:127.0.0.1:14550"
    airframe_path: str = ""
    state_dir: str | None = None
    auto: bool = False
    test_stand: bool = False
    takeoff_altitude: float = 1.5
    param_overrides: dict = field(default_factory=dict)
    tlog: str | None = None
    system_id: int = 1


class Telemetry:
    """Decimates the GCS stream in vehicle time: message name -> period (s)."""

    DEFAULT_PERIODS = {
        "HEARTBEAT": 1.0, "SYS_STATUS": 0.5, "ATTITUDE": 0.1, "ARC_INERTIA": 0.1, "ARC_MASS": 0.1,
        "ARC_RATE_LOOP": 0.04, "ARC_MONITOR": 0.5, "NAMED_VALUE_FLOAT": 0.5, "BATTERY_STATUS": 1.0,
    }

    def __init__(self, periods=None) -> None:
        self.periods = dict(self.DEFAULT_PERIODS if periods is None else periods)
        self.next_due = {name: 0.0 for name in self.periods}

    def due(self, t: float):
        out = []
        for name, period in self.periods.items():
            if period > 0.0 and t >= self.next_due[name]:
                out.append(name)
                nxt = self.next_due[name] + period
                self.next_due[name] = nxt if nxt > t else t + period
        return out


class OnboardNode:
    """The whole onboard process; ``run`` is the loop, ``on_sensor`` one control cycle."""

    def __init__(self, airframe, config: NodeConfig, log=None) -> None:
        self.airframe = airframe
        self.config = config
        self.log = log or (lambda text: print(text, file=sys.stderr, flush=True))
        self.n_rotors = len(airframe.rotors)
        self.allocator = Allocator(airframe)
        self.max_thrust = self.allocator.max_thrust
        self.store = StateStore(config.state_dir, airframe.name) if config.state_dir else None

        # Parameters: defaults, then saved ones, then the command line.
        self.params = {p.name: p.default for p in PARAMS}
        saved = self.store.load() if self.store else None
        if saved:
            self.params.update({k: v for k, v in saved.get("params", {}).items() if k in self.params})
        for name, value in config.param_overrides.items():
            if name not in self.params:
                raise ValueError(f"unknown parameter {name}")
            self.params[name] = value
        self.param_server = ParamServer(PARAMS, self.params, on_set=self._on_param_set,
                                        system_id=config.system_id, component_id=1, explain=True)
        self.params = self.param_server.values

        # Algorithms.
        p = self.params
        self.mrac = RateMRAC(k_gain=p["ARC_K"], gamma=p["ARC_GAMMA"], ref_tau=p["ARC_REF_TAU"],
                             actuator_tau=p["ARC_MOT_TAU"], n_params=int(p["ARC_PARAMS"]))
        init = [p["ARC_JXX_INIT"], p["ARC_JYY_INIT"], p["ARC_JZZ_INIT"]]
        if saved and saved.get("inertia") and not any(init):
            self.mrac.set_estimate(saved["inertia"][: self.mrac.n_params] if len(saved["inertia"]) >= self.mrac.n_params
                                   else saved["inertia"])
            self.log(f"arc-onboard: resumed inertia estimate {self.mrac.estimate} from {self.store.path}")
        else:
            self.mrac.set_estimate(init)
        self.baseline = ProportionalRateController(p["ARC_P_RATE"])
        self.attitude_hold = AttitudeHold(p["ARC_ATT_P"], max_rate=(4.0, 4.0, 2.0))
        # Thrust limits keep torque headroom at both ends (the allocator gives thrust priority).
        self.altitude_hold = AltitudeHold(p["ARC_ALT_P"], p["ARC_VZ_P"], thrust_min=0.05 * self.max_thrust,
                                          thrust_max=0.85 * self.max_thrust)
        mass0 = saved.get("mass") if saved and saved.get("mass") else p["MASS_INIT"]
        self.mass = MassEstimator(airframe.kn, mode=_mass_mode(p["MASS_MODE"]), initial_mass=mass0,
                                  P0=p["MASS_P0"], R=p["MASS_R"], forgetting=p["MASS_LAMBDA"])
        self.mass_learned = bool(saved and saved.get("mass"))
        self.mass_learning = False
        self.mass_fallback = mass0
        self.motor_gain = MotorGainEstimator(self.n_rotors, airframe.max_speed)
        self.supervisor = flight.FlightSupervisor(test_stand=config.test_stand)
        self.manoeuvre = TEST_STAND if config.test_stand else IN_FLIGHT

        # Commands.
        self.commands = CommandServer()
        self.commands.register(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, self._cmd_arm)
        self.commands.register(mavlink.MAV_CMD_NAV_TAKEOFF, self._cmd_takeoff)
        self.commands.register(mavlink.MAV_CMD_NAV_LAND, self._cmd_land)
        self.commands.register(mavlink.MAV_CMD_DO_AUTOTUNE_ENABLE, self._cmd_calibrate)

        # Vehicle state as last received.
        self.t = 0.0
        self.t_us = None
        self.gyro = (0.0, 0.0, 0.0)
        self.accel = (0.0, 0.0, -G)
        self.quat = (1.0, 0.0, 0.0, 0.0)
        self.have_state = False
        self.altitude = 0.0          # m above the start, up
        self.climb_rate = 0.0        # m/s, up
        self.alt_origin = None
        self.rotor_meas = None       # rad/s from ESC_STATUS
        self.rotor_meas_t = -1.0
        self.battery_voltage = 0.0
        self.battery_current = -1.0
        self.battery_remaining = -1
        self.rotor_cmd = [0.0] * self.n_rotors
        self.controls = [0.0] * 16
        self.rate_des = (0.0, 0.0, 0.0)
        self.torque = (0.0, 0.0, 0.0)
        self.thrust = 0.0
        self.adapting = False
        self.airborne = False
        self.yaw_sp = None
        self.auto_stage = 0 if config.auto else -1
        self.saturated = False
        self.spool = 0.0

        # I/O state.
        self.vehicle = VehicleLink(config.vehicle_link)
        self.reader = hil_codec.FrameReader()
        self.seq = 0
        self.gcs = None
        self.gcs_last_heartbeat = None
        self.telemetry = Telemetry()
        self.cycles = 0
        self.busy_s = 0.0
        self.load_permille = 0
        self.last_save_t = 0.0
        self.mav = mavlink.MAVLink(None, srcSystem=config.system_id, srcComponent=1)

    # ================================================================= parameters
    def _on_param_set(self, name: str, value: float) -> None:
        p = self.params
        p[name] = value
        if name in ("ARC_K", "ARC_GAMMA"):
            self.mrac.set_gains(p["ARC_K"], p["ARC_GAMMA"])
        elif name == "ARC_REF_TAU":
            self.mrac.reference.set_tau(value)
        elif name == "ARC_MOT_TAU":
            self.mrac.set_actuator_tau(value)
        elif name == "ARC_P_RATE":
            self.baseline.set_gains(value)
        elif name == "ARC_ATT_P":
            self.attitude_hold.k_att = (float(value),) * 3
        elif name == "ARC_ALT_P":
            self.altitude_hold.k_z = float(value)
        elif name == "ARC_VZ_P":
            self.altitude_hold.k_vz = float(value)
        elif name == "MASS_LAMBDA":
            self.mass.rls.forgetting = float(value)
        elif name == "MASS_R":
            self.mass.rls.R = float(value)
        elif name == "MASS_MODE":
            self.mass.mode = _mass_mode(value)
        self._save()

    # ================================================================= commands
    def _cmd_arm(self, params, msg):
        verdict = self.supervisor.arm(params[0] >= 0.5, on_ground=not self.airborne)
        if verdict.accepted and self.supervisor.mode == flight.IDLE:
            self.mrac.reset_tracking()
            self.yaw_sp = None
        return self._ack(verdict)

    def _cmd_takeoff(self, params, msg):
        alt = params[6] if params[6] and math.isfinite(params[6]) else self.config.takeoff_altitude
        return self._ack(self.supervisor.takeoff(alt, self.altitude))

    def _cmd_land(self, params, msg):
        return self._ack(self.supervisor.land())

    def _cmd_calibrate(self, params, msg):
        if params[0] >= 0.5:
            verdict = self.supervisor.start_calibration(self.t, self.manoeuvre.duration)
            if verdict.accepted:
                self.calibration_requester = (msg.get_srcSystem(), msg.get_srcComponent())
                return mavlink.MAV_RESULT_IN_PROGRESS, 0, "ARC: calibration manoeuvre started"
            return self._ack(verdict)
        return self._ack(self.supervisor.stop_calibration())

    @staticmethod
    def _ack(verdict):
        if verdict.accepted:
            return mavlink.MAV_RESULT_ACCEPTED, None, ""
        return mavlink.MAV_RESULT_DENIED, None, verdict.reason

    def calibration_progress(self) -> int:
        sup = self.supervisor
        if not sup.calibrating:
            return 100 if sup.calibrations_done else 0
        return int(100 * self.manoeuvre.progress(sup.calibration_time(self.t)))

    # ================================================================= one cycle
    def on_sensor(self, fields) -> None:
        """One control cycle for one HIL_SENSOR (decoded field tuple)."""
        t_us = fields[0]
        if self.t_us is None or t_us <= self.t_us:
            dt = 0.001 if self.t_us is None else 0.0
        else:
            dt = (t_us - self.t_us) * 1e-6
        self.t_us = t_us
        self.t = t = t_us * 1e-6
        if dt <= 0.0:
            return  # a repeated or out-of-order sample: keep the last command
        dt = min(dt, 0.02)
        self.accel = (fields[1], fields[2], fields[3])
        p, q, r = fields[4], fields[5], fields[6]
        if not (math.isfinite(p) and math.isfinite(q) and math.isfinite(r)):
            return  # never feed NaN into the estimates; the previous command stays
        self.gyro = (p, q, r)
        if not self.have_state:
            self.altitude = fields[12] - (self.alt_origin if self.alt_origin is not None else fields[12])
            if self.alt_origin is None:
                self.alt_origin = fields[12]

        sup = self.supervisor
        self._auto_pilot(t)
        self.airborne = (not self.config.test_stand) and self.thrust > 0.0 and (
            self.altitude > 0.05 or (self.altitude > 0.02 and self.climb_rate > 0.1))
        sup.update(t, dt, self.altitude, on_ground=not self.airborne and sup.mode == flight.LANDING
                   and self.altitude < 0.08)

        # ---- high level: w_des and collective thrust
        qw, qx, qy, qz = self.quat
        tilt_cos = 1.0 - 2.0 * (qx * qx + qy * qy)  # cos(phi) cos(theta) = R33
        if self.config.test_stand and sup.armed:
            rate_des = self._calibration_rates(t) if sup.calibrating else (0.0, 0.0, 0.0)
            thrust = TEST_STAND_THRUST_FRACTION * self.max_thrust
        elif sup.mode in (flight.DISARMED, flight.IDLE):
            rate_des = (0.0, 0.0, 0.0)
            thrust = 0.0
            self.yaw_sp = None
        else:
            if self.yaw_sp is None:
                self.yaw_sp = _yaw(self.quat)
            roll_off = pitch_off = 0.0
            ff = [0.0, 0.0, 0.0]
            if sup.calibrating:
                axis, rate, angle = self.manoeuvre.setpoint(sup.calibration_time(t))
                if axis == 0:
                    roll_off, ff[0] = angle, rate
                elif axis == 1:
                    pitch_off, ff[1] = angle, rate
                elif axis == 2:
                    ff[2] = rate
                    self.yaw_sp += rate * dt
            q_sp = quaternion_from_euler(roll_off, pitch_off, self.yaw_sp)
            rate_des = self.attitude_hold.update(self.quat, q_sp, ff)
            thrust = self.altitude_hold.update(-sup.altitude_sp, -self.altitude, -self.climb_rate,
                                               self.mass_for_control(), tilt_cos)
            if sup.mode == flight.TAKEOFF and not self.airborne and not self.mass_learned:
                # The mass is not known on the ground: spool up gently until lift-off, then the
                # mass estimate (learning from the first airborne sample) takes over.
                self.spool = min(self.spool + 0.25 * self.max_thrust * dt, self.altitude_hold.thrust_max)
                thrust = self.spool
            else:
                self.spool = 0.0
            if sup.mode == flight.LANDING and self.altitude < 0.08 and self.climb_rate > -0.05:
                thrust = min(thrust, 0.3 * self.max_thrust)
        self.rate_des = rate_des

        # ---- rate controller
        armed = sup.armed
        self.adapting = adapt = (armed and thrust > self.params["ARC_THR_MIN"]
                                 and (self.airborne or self.config.test_stand)
                                 and int(self.params["ARC_CTRL"]) == 1)
        mrac_torque = self.mrac.update(rate_des[0], rate_des[1], rate_des[2], p, q, r, dt, adapt)
        if int(self.params["ARC_CTRL"]) == 0:
            torque = self.baseline.update(p, q, r, rate_des[0], rate_des[1], rate_des[2])
        else:
            torque = mrac_torque
        if not armed:
            torque = (0.0, 0.0, 0.0)
        self.torque = torque
        self.thrust = thrust

        # ---- allocation and motors
        speeds_meas = self.rotor_meas if (self.rotor_meas is not None and t - self.rotor_meas_t < 0.05) else None
        if armed and thrust > 0.0:
            speeds = self.allocator.allocate(torque[0], torque[1], torque[2], thrust)
            self.saturated = self.allocator.saturated
            cmd = self.motor_gain.compensate(speeds)
        else:
            speeds = [0.0] * self.n_rotors
            cmd = speeds
        lo, hi = self.airframe.min_speed, self.airframe.max_speed
        cmd = [lo if c < lo else hi if c > hi else c for c in cmd] if armed else cmd
        self.rotor_cmd = cmd
        self.motor_gain.predict(cmd, dt, self.params["ARC_MOT_TAU"])
        inv_max = 1.0 / hi
        controls = self.controls
        for i in range(self.n_rotors):
            controls[i] = cmd[i] * inv_max

        # ---- estimators fed by what the motors really do
        if speeds_meas is None:  # no ESC telemetry: the commanded speeds through the motor model (7.2.1)
            gains = self.motor_gain.gains
            speeds_meas = [m * k for m, k in zip(self.motor_gain.model, gains)]
        thrust_applied = self.airframe.kn * sum(n * n for n in speeds_meas)
        self.thrust_applied = thrust_applied
        self.mass_learning = self.mass.update_thrust(thrust_applied, self.quat, self.accel,
                                                     airborne=self.airborne and armed)
        if self.mass_learning:
            self.mass_learned = True

        # ---- telemetry and persistence in vehicle time
        self._telemetry(t)
        if self.store and t - self.last_save_t >= 5.0:
            self._save()

    def mass_for_control(self) -> float:
        """The mass the thrust feed-forward uses: the estimate while plausible, else the last plausible one."""
        if not self.mass_learned:
            return self.mass_fallback
        if self.mass.is_plausible(self.max_thrust):
            self.mass_fallback = self.mass.mass
        return self.mass_fallback

    def _calibration_rates(self, t):
        axis, rate, _angle = self.manoeuvre.setpoint(self.supervisor.calibration_time(t))
        out = [0.0, 0.0, 0.0]
        if axis >= 0:
            out[axis] = rate
        return tuple(out)

    def _auto_pilot(self, t: float) -> None:
        """--auto: arm, take off, calibrate, hover, without a GCS."""
        stage = self.auto_stage
        if stage < 0:
            return
        sup = self.supervisor
        if stage == 0 and t >= 0.5:
            sup.arm(True, on_ground=True)
            self.mrac.reset_tracking()
            if self.config.test_stand:
                sup.start_calibration(t, self.manoeuvre.duration)
                self.auto_stage = 3
            else:
                sup.takeoff(self.config.takeoff_altitude, self.altitude)
                self.auto_stage = 1
        elif stage == 1 and sup.mode == flight.HOVER:
            self.auto_stage = 2
            self._hover_since = t
        elif stage == 2 and t - self._hover_since >= 1.0:
            sup.start_calibration(t, self.manoeuvre.duration)
            self.statustext(mavlink.MAV_SEVERITY_INFO, "ARC: calibration manoeuvre started")
            self.auto_stage = 3

    # ================================================================= vehicle messages
    def on_state(self, msg) -> None:
        q = msg.attitude_quaternion
        if all(math.isfinite(x) for x in q):
            norm = math.sqrt(sum(x * x for x in q)) or 1.0
            self.quat = tuple(x / norm for x in q)
            self.have_state = True
        alt = msg.alt * 1e-3
        if self.alt_origin is None or not self.have_state_alt:
            self.alt_origin = alt
            self.have_state_alt = True
        self.altitude = alt - self.alt_origin
        self.climb_rate = -msg.vz * 1e-2

    have_state_alt = False

    def on_esc(self, msg) -> None:
        if self.rotor_meas is None:
            self.rotor_meas = [0.0] * self.n_rotors
        for k, rpm in enumerate(msg.rpm):
            i = msg.index + k
            if i < self.n_rotors:
                self.rotor_meas[i] = abs(rpm) * RPM_TO_RAD_S
        if msg.index + 4 >= self.n_rotors:
            self.rotor_meas_t = msg.time_usec * 1e-6
            self.motor_gain.update(self.rotor_meas)

    def on_battery(self, msg) -> None:
        cells = [v for v in msg.voltages if v != 65535]
        self.battery_voltage = sum(cells) * 1e-3
        self.battery_current = msg.current_battery * 1e-2 if msg.current_battery >= 0 else -1.0
        self.battery_remaining = msg.battery_remaining

    # ================================================================= GCS
    def statustext(self, severity: int, text: str) -> None:
        self.log(f"arc-onboard: {text}")
        if self.gcs is not None:
            self._gcs_send(self.mav.statustext_encode(severity, text[:50].encode()))

    def _gcs_send(self, msg) -> None:
        try:
            self.gcs.mav.send(msg)
        except OSError:
            pass

    def _telemetry(self, t: float) -> None:
        if self.gcs is None:
            return
        for name in self.telemetry.due(t):
            for msg in self._telemetry_messages(name, t):
                self._gcs_send(msg)

    def _telemetry_messages(self, name: str, t: float):
        mav = self.mav
        t_ms = int(t * 1000.0) & 0xFFFFFFFF
        est = self.mrac.estimate
        if name == "HEARTBEAT":
            base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            if self.supervisor.armed:
                base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
            mav_type = mavlink.MAV_TYPE_HEXAROTOR if self.n_rotors == 6 else (
                mavlink.MAV_TYPE_OCTOROTOR if self.n_rotors == 8 else mavlink.MAV_TYPE_QUADROTOR)
            status = mavlink.MAV_STATE_ACTIVE if self.supervisor.flying else mavlink.MAV_STATE_STANDBY
            return [mav.heartbeat_encode(mav_type, mavlink.MAV_AUTOPILOT_GENERIC, base,
                                         flight.MODE_NUMBER[self.supervisor.mode], status)]
        if name == "SYS_STATUS":
            sensors = 0x7  # 3D gyro, accel, mag
            return [mav.sys_status_encode(sensors, sensors, sensors, self.load_permille,
                                          int(self.battery_voltage * 1000) & 0xFFFF,
                                          int(self.battery_current * 100) if self.battery_current >= 0 else -1,
                                          self.battery_remaining, 0, 0, 0, 0, 0, 0)]
        if name == "ATTITUDE":
            roll, pitch, yaw = _euler(self.quat)
            p, q, r = self.gyro
            return [mav.attitude_encode(t_ms, roll, pitch, yaw, p, q, r)]
        if name == "ARC_INERTIA":
            products = list(est[3:6]) if len(est) == 6 else [0.0, 0.0, 0.0]
            adapting = 0x7 if self.adapting else 0
            return [mav.arc_inertia_encode(t_ms, list(est[:3]), products, [0.0, 0.0, 0.0], 0, adapting,
                                           int(self.params["ARC_CTRL"]), int(self.params["ARC_MOD"]),
                                           self.mrac.n_params)]
        if name == "ARC_MASS":
            m = self.mass
            flags = (1 if self.mass_learning else 0)
            return [mav.arc_mass_encode(t_ms, m.mass, m.variance, self.airframe.kn, self.thrust_applied,
                                        int(self.params["MASS_MODE"]), flags)]
        if name == "ARC_RATE_LOOP":
            return [mav.arc_rate_loop_encode(t_ms, list(self.rate_des), list(self.mrac.model_rate), list(self.gyro),
                                             list(self.torque), self.thrust)]
        if name == "ARC_MONITOR":
            flags = 32 if self.saturated else 0
            return [mav.arc_monitor_encode(t_ms, flags, 0.0, 0.0, 0.0, 0)]
        if name == "NAMED_VALUE_FLOAT":
            out = [mav.named_value_float_encode(t_ms, label.encode(), float(value))
                   for label, value in (("ARC_JXX", est[0]), ("ARC_JYY", est[1]), ("ARC_JZZ", est[2]))]
            if self.mass_learned:
                out.append(mav.named_value_float_encode(t_ms, b"ARC_MASS", float(self.mass.mass)))
            return out
        if name == "BATTERY_STATUS":
            return []
        return []

    def service_gcs(self) -> None:
        """Read everything the GCS sent and answer it; stream pending PARAM_VALUEs."""
        gcs = self.gcs
        if gcs is None:
            return
        for _ in range(100):
            try:
                msg = gcs.recv_msg()
            except (OSError, ValueError):
                break
            if msg is None:
                break
            mtype = msg.get_type()
            if mtype == "BAD_DATA":
                continue
            if mtype == "HEARTBEAT":
                self.gcs_last_heartbeat = time.monotonic()
                continue
            target = getattr(msg, "target_system", None)
            if target not in (None, 0, self.config.system_id):
                continue
            if mtype.startswith("PARAM_"):
                for out in self.param_server.handle(msg):
                    self._gcs_send(out)
            elif mtype in ("COMMAND_LONG", "COMMAND_INT"):
                for out in self.commands.handle(msg):
                    self._gcs_send(out)
        for out in self.param_server.poll(10):
            self._gcs_send(out)
        self._calibration_ack()

    def _calibration_ack(self) -> None:
        """IN_PROGRESS acks with progress while the manoeuvre runs, then the final ACCEPTED (as PX4's autotune)."""
        requester = getattr(self, "calibration_requester", None)
        if requester is None or self.t < getattr(self, "_next_progress_t", 0.0):
            return
        self._next_progress_t = self.t + 1.0
        done = not self.supervisor.calibrating
        result = mavlink.MAV_RESULT_ACCEPTED if done else mavlink.MAV_RESULT_IN_PROGRESS
        for out in self.commands.ack(mavlink.MAV_CMD_DO_AUTOTUNE_ENABLE, result, requester[0], requester[1],
                                     progress=self.calibration_progress(),
                                     reason="ARC: calibration done" if done else ""):
            self._gcs_send(out)
        if done:
            self.calibration_requester = None

    # ================================================================= persistence
    def _save(self) -> None:
        if self.store is None:
            return
        self.last_save_t = self.t
        self.store.save({
            "params": dict(self.params),
            "inertia": list(self.mrac.estimate),
            "mass": self.mass.mass if self.mass_learned else None,
            "mass_variance": self.mass.variance,
        })

    # ================================================================= the loop
    def _send_actuators(self) -> None:
        mode = mavlink.MAV_MODE_FLAG_SAFETY_ARMED if self.supervisor.armed else 0
        frame = hil_codec.encode_hil_actuator_controls(self.seq, self.config.system_id, 1, self.t_us,
                                                       self.controls, mode, LOCKSTEP_FLAG)
        self.seq = (self.seq + 1) & 0xFF
        self.vehicle.send(frame)

    def _send_vehicle_heartbeat(self) -> None:
        msg = self.mav.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_GENERIC, 0, 0, 0)
        self.vehicle.send(msg.pack(self.mav))

    def open_gcs(self) -> None:
        if self.config.gcs:
            self.gcs = open_link(self.config.gcs, self.config.system_id, 1, tlog_path=self.config.tlog)

    def run(self, max_seconds: float | None = None) -> None:
        self.open_gcs()
        last_hb_wall = 0.0
        last_hb_t = -1.0
        wall_start = time.monotonic()
        self.log(f"arc-onboard: airframe {self.airframe.name} ({self.n_rotors} rotors), "
                 f"vehicle link {self.config.vehicle_link}, GCS {self.config.gcs}")
        try:
            while max_seconds is None or time.monotonic() - wall_start < max_seconds:
                if not self.vehicle.connected:
                    if not self.vehicle.connect():
                        self.service_gcs()
                        time.sleep(0.2)
                        continue
                    self.log("arc-onboard: vehicle link up")
                    self._send_vehicle_heartbeat()
                    last_hb_wall = time.monotonic()
                data = self.vehicle.recv(0.05)
                if data == b"":
                    self.log("arc-onboard: vehicle link lost, reconnecting")
                    self.vehicle.close()
                    self._save()
                    continue
                if data is None:
                    now = time.monotonic()
                    if now - last_hb_wall >= 1.0:
                        self._send_vehicle_heartbeat()
                        last_hb_wall = now
                    self.service_gcs()
                    continue
                self.reader.feed(data)
                for msgid, _sys, _comp, payload, _raw in self.reader.frames():
                    if msgid == MSG_HIL_SENSOR:
                        start = time.perf_counter()
                        self.on_sensor(hil_codec.decode_hil_sensor(payload))
                        self._send_actuators()
                        self.cycles += 1
                        self.busy_s += time.perf_counter() - start
                        if self.t - last_hb_t >= 1.0:
                            # Loop utilisation: compute time per vehicle-time second (SYS_STATUS.load).
                            if last_hb_t >= 0.0:
                                self.load_permille = min(1000, int(1000.0 * self.busy_s / (self.t - last_hb_t)))
                            last_hb_t = self.t
                            self.busy_s = 0.0
                            self._send_vehicle_heartbeat()
                        if self.cycles % 10 == 0:
                            self.service_gcs()
                    elif msgid in (MSG_HIL_STATE_QUATERNION, MSG_ESC_STATUS, MSG_BATTERY_STATUS):
                        msg = hil_codec.parse_slow(msgid, payload)
                        if msg is None:
                            continue
                        if msgid == MSG_HIL_STATE_QUATERNION:
                            self.on_state(msg)
                        elif msgid == MSG_ESC_STATUS:
                            self.on_esc(msg)
                        else:
                            self.on_battery(msg)
        finally:
            self._save()
            self.vehicle.close()


def _mass_mode(value) -> MassMode:
    """MASS_MODE: 0 general (eq. 6.7), 1 hover (eq. 6.9)."""
    return MassMode.HOVER if int(value) == 1 else MassMode.GENERAL


def _yaw(q) -> float:
    w, x, y, z = q
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def _euler(q):
    w, x, y, z = q
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    sinp = max(-1.0, min(1.0, 2.0 * (w * y - z * x)))
    pitch = math.asin(sinp)
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, yaw
