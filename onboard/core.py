"""What the onboard computes per sample: the functional core of the onboard process.

``OnboardCore`` holds the algorithms (reference model, MRAC or P rate control, allocation, motor
gains, mass estimation, attitude/altitude hold, the calibration manoeuvre, flight modes) and the
vehicle state they need.  It does no I/O and reads no clock: the node (``onboard.node``) feeds it
the vehicle link's messages, asks it for HIL_ACTUATOR_CONTROLS and telemetry, and sends what it
puts in ``outbox`` (STATUSTEXT events).  Time is HIL_SENSOR.time_usec.

Per HIL_SENSOR:

    gyro, accel, attitude, rotor speeds -> flight modes -> attitude/altitude hold or calibration
    -> w_des -> rate controller (MRAC | P) -> torque, collective thrust (mass feed-forward)
    -> allocation -> motor-gain compensation -> controls[i] = n_cmd,i / n_max
"""

from __future__ import annotations

import math

from onboard import flight
from onboard.allocation import Allocator
from onboard.attitude_hold import AltitudeHold, AttitudeHold, quaternion_from_euler
from onboard.baseline import ProportionalRateController
from onboard.excitation import IN_FLIGHT, TEST_STAND
from onboard.mass_estimator import MassEstimator, MassMode
from onboard.motor_gain import MotorGainEstimator
from onboard.mrac import RateMRAC
from protocol.dialect import mavlink

G = 9.80665
RPM_TO_RAD_S = 2.0 * math.pi / 60.0

# The fixed collective thrust on the test stand (thesis cases I-III), as a fraction of the
# airframe's maximum: mid-range rotor speeds, far from both speed limits.
TEST_STAND_THRUST_FRACTION = 0.4


class OnboardCore:
    """The control cycle and everything it decides; see the module docstring."""

    def __init__(self, airframe, params: dict, saved: dict | None = None, *, test_stand: bool = False,
                 auto: bool = False, takeoff_altitude: float = 1.5) -> None:
        self.airframe = airframe
        self.test_stand = test_stand
        self.takeoff_altitude = takeoff_altitude
        self.params = params
        self.outbox = []             # (severity, text) for STATUSTEXT, drained by the node
        self.n_rotors = len(airframe.rotors)
        self.allocator = Allocator(airframe)
        self.max_thrust = self.allocator.max_thrust
        self.load_permille = 0       # set by the node (it measures the loop)

        # Algorithms.
        p = self.params
        self.mrac = RateMRAC(k_gain=p["ARC_K"], gamma=p["ARC_GAMMA"], ref_tau=p["ARC_REF_TAU"],
                             actuator_tau=p["ARC_MOT_TAU"], n_params=int(p["ARC_PARAMS"]))
        init = [p["ARC_JXX_INIT"], p["ARC_JYY_INIT"], p["ARC_JZZ_INIT"]]
        if saved and saved.get("inertia") and not any(init):
            self.mrac.set_estimate(saved["inertia"][: self.mrac.n_params] if len(saved["inertia"]) >= self.mrac.n_params
                                   else saved["inertia"])
            self.statustext(mavlink.MAV_SEVERITY_INFO, f"ARC: resumed inertia {_fmt(self.mrac.estimate)}")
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
        self.supervisor = flight.FlightSupervisor(test_stand=test_stand)
        self.manoeuvre = TEST_STAND if test_stand else IN_FLIGHT

        self.calibration_requester = None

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
        self.auto_stage = 0 if auto else -1
        self.saturated = False
        self.spool = 0.0

    # ================================================================= parameters
    def apply_param(self, name: str, value: float) -> None:
        """Push an accepted parameter value into the algorithms (the one place that does)."""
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

    # ================================================================= commands
    def _cmd_arm(self, params, msg):
        verdict = self.supervisor.arm(params[0] >= 0.5, on_ground=not self.airborne)
        if verdict.accepted and self.supervisor.mode == flight.IDLE:
            self.mrac.reset_tracking()
            self.yaw_sp = None
        return self._ack(verdict)

    def _cmd_takeoff(self, params, msg):
        alt = params[6] if params[6] and math.isfinite(params[6]) else self.takeoff_altitude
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
        self.airborne = (not self.test_stand) and self.thrust > 0.0 and (
            self.altitude > 0.05 or (self.altitude > 0.02 and self.climb_rate > 0.1))
        sup.update(t, dt, self.altitude, on_ground=not self.airborne and sup.mode == flight.LANDING
                   and self.altitude < 0.08)

        # ---- high level: w_des and collective thrust
        qw, qx, qy, qz = self.quat
        tilt_cos = 1.0 - 2.0 * (qx * qx + qy * qy)  # cos(phi) cos(theta) = R33
        if self.test_stand and sup.armed:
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
                                 and (self.airborne or self.test_stand)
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
            if self.test_stand:
                sup.start_calibration(t, self.manoeuvre.duration)
                self.auto_stage = 3
            else:
                sup.takeoff(self.takeoff_altitude, self.altitude)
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
        self.outbox.append((severity, text))

    def snapshot(self) -> dict:
        """What persists: learned estimates (and the node adds the parameters)."""
        return {
            "inertia": list(self.mrac.estimate),
            "mass": self.mass.mass if self.mass_learned else None,
            "mass_variance": self.mass.variance if self.mass_learned else None,
            "motor_gains": list(self.motor_gain.gains),
        }

    def telemetry_messages(self, name: str, mav, t: float | None = None):
        """The messages of one telemetry stream (names as in onboard.node.Telemetry), encoded with ``mav``."""
        t = self.t if t is None else t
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


def _fmt(values) -> str:
    return "[" + ", ".join(f"{v:.4g}" for v in values) + "]"
