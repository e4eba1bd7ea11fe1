"""What the onboard computes per sample: the functional core of the onboard process.

``OnboardCore`` holds the algorithms (reference model, MRAC or P rate control, allocation, motor
gains, mass estimation, attitude/altitude hold, the calibration manoeuvre, flight modes) and the
vehicle state they need.  It does no I/O and reads no clock: the node (``onboard.node.process``) feeds it
the vehicle link's messages, asks it for HIL_ACTUATOR_CONTROLS and telemetry, and sends what it
puts in ``outbox`` (STATUSTEXT events).  Time is HIL_SENSOR.time_usec.

Per HIL_SENSOR:

    gyro, accel, attitude, rotor speeds -> flight modes -> attitude/altitude hold or calibration
    -> w_des -> rate controller (MRAC | P) -> torque, collective thrust (mass feed-forward)
    -> allocation -> motor-gain compensation -> controls[i] = n_cmd,i / n_max
"""

from __future__ import annotations

import dataclasses
import math

from onboard.modes import flight_modes as flight
from onboard.control.allocation import Allocator
from onboard.control.attitude_hold import AltitudeHold, AttitudeHold, quaternion_from_euler
from onboard.estimation.angular_accel import AngularAccelerationKF
from onboard.control.baseline import ProportionalRateController
from onboard.control.composite import CompositeMRAC
from onboard.estimation.drift_monitor import DriftMonitor
from onboard.estimation.excitation_monitor import ExcitationMonitor
from onboard.control.modifications import make_modification
from onboard.estimation.torque_bound import TorqueBound, TorqueCapacity
from onboard.modes.calibration_manoeuvre import manoeuvre
from onboard.estimation.mass_estimator import MassEstimator, MassMode, calibrate_kn
from onboard.control.motor_gain import MotorGainEstimator
from onboard.control.mrac import RateMRAC
from protocol.dialect import mavlink

G = 9.80665
RPM_TO_RAD_S = 2.0 * math.pi / 60.0

# The hover form of the mass estimator (eq. 6.9) assumes z_ddot = 0: it learns only while the
# measured vertical acceleration is below this (m/s^2).
HOVER_ACCEL_GATE = 0.1
# The drift monitor counts an axis as excited while its reference acceleration is above
# EXCITATION_ACCEL (rad/s^2), and for EXCITATION_HOLD_S (s) after.
EXCITATION_ACCEL = 0.2
EXCITATION_HOLD_S = 3.0
# A mass estimate that keeps moving for this long (s) is flagged as drifting (not a payload step).
DRIFT_PERSISTENCE_S = 4.0
# The excitation and drift monitors evaluate once per MONITOR_PERIOD_S of adapting samples (every
# 4th sample at 1 kHz, every sample at 250 Hz): the excitation monitor accumulates every sample
# (its window sums stay exact), the drift monitor gets the per-axis RMS of the tracking error over
# the period, with the period's length as its dt.  A burst is seen at most 4 ms late.
MONITOR_PERIOD_S = 0.004

_isfinite = math.isfinite
_DISARMED, _IDLE, _TAKEOFF, _LANDING = flight.DISARMED, flight.IDLE, flight.TAKEOFF, flight.LANDING
_HOVER_MASS = MassMode.HOVER
_ZERO3 = (0.0, 0.0, 0.0)
_NO_MEMO = (None, None, None)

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
        self.load_permille = 0       # set by the node (it measures the loop)
        self._set_kn(params["ARC_KN"])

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
        self.rate_ctrl = self.mrac
        self._build_rate_controller()
        n = self.mrac.n_params
        self.excitation = ExcitationMonitor(n)
        self.drift = DriftMonitor(n)
        self.monitor_trips = 0
        self._excited_until = [-1.0, -1.0, -1.0]
        self._mon_acc = [0.0, 0.0, 0.0, 0.0, 0]   # since the last evaluation: dt, sum ex^2, ey^2, ez^2, samples
        self.baseline = ProportionalRateController(p["ARC_P_RATE"])
        self.attitude_hold = AttitudeHold(p["ARC_ATT_P"], max_rate=(4.0, 4.0, 2.0))
        # Thrust limits keep torque headroom at both ends (the allocator gives thrust priority).
        self.altitude_hold = AltitudeHold(p["ARC_ALT_P"], p["ARC_VZ_P"], thrust_min=0.05 * self.max_thrust,
                                          thrust_max=0.85 * self.max_thrust, k_i=p["ARC_VZ_I"])
        mass0 = saved.get("mass") if saved and saved.get("mass") else p["MASS_INIT"]
        self.mass = MassEstimator(self._mass_kn(), mode=_mass_mode(p["MASS_MODE"]), initial_mass=mass0,
                                  P0=p["MASS_P0"], R=p["MASS_R"], forgetting=p["MASS_LAMBDA"])
        self.mass_learned = bool(saved and saved.get("mass"))
        self.mass_learning = False
        self.mass_fallback = mass0       # what the feed-forward uses when the estimate is implausible
        self.mass_plausible = True       # until a check of a learnt estimate says otherwise
        self.mass_problem = None
        self._mass_check_countdown = 0
        self._drift_since = None
        self.liftoff_mass = None         # lift-off thrust / g: a mass measurement independent of kn errors
        self.kn_calibration = None       # running kn calibration (eq. 6.13), see _cmd_kn_calibrate
        self.kn_estimate = None
        self.motor_gain = MotorGainEstimator(self.n_rotors, airframe.max_speed)
        self.supervisor = flight.FlightSupervisor(test_stand=test_stand)
        self.manoeuvre = manoeuvre(test_stand, p["ARC_CAL_AXES"], p["ARC_CAL_SHAPE"], p["ARC_CAL_LOOP"])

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
        self._meas_sum_sq = None     # sum of n^2 and the wrench of rotor_meas (None: not computed since it changed)
        self._meas_wrench = None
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
        self.thrust_applied = 0.0
        self._q_sp_key = None        # (roll, pitch, yaw) of the cached attitude setpoint
        self._q_sp = (1.0, 0.0, 0.0, 0.0)
        self._att_memo = _NO_MEMO      # (attitude, setpoint, w_des) of the last attitude-hold update

    # ================================================================= parameters
    def _set_kn(self, kn_override: float) -> None:
        """The thrust constant of allocation: ARC_KN when set (kn calibration), else the airframe's."""
        kn = kn_override if kn_override > 0.0 else self.airframe.kn
        self.kn = kn
        self.allocator = Allocator(dataclasses.replace(self.airframe, kn=kn))
        self.max_thrust = self.allocator.max_thrust

    def _mass_kn(self) -> float:
        """The thrust constant of the mass estimator: MASS_KN when set (thesis 6.3 case II), else allocation's."""
        return self.params["MASS_KN"] if self.params["MASS_KN"] > 0.0 else self.kn

    def _build_rate_controller(self) -> None:
        """MRAC with the modification ARC_MOD selects (sec. 4.4.2), wrapped in composite adaptation
        (sec. 5.3.5) when ARC_CTRL = 2.  Rebuilt when one of their parameters changes."""
        p = self.params
        mrac = self.mrac
        init = [p["ARC_JXX_INIT"], p["ARC_JYY_INIT"], p["ARC_JZZ_INIT"]] + [0.0] * (mrac.n_params - 3)
        modification = make_modification(int(p["ARC_MOD"]), deadzone=p["ARC_DZ"], sigma=p["ARC_SIGMA"],
                                          nominal=init, gamma=mrac.gamma, j_min=p["ARC_J_MIN"],
                                          j_max=p["ARC_J_MAX"], n_params=mrac.n_params)
        if int(p["ARC_CTRL"]) == 2:
            lag = int(p["ARC_KF_LAG"])
            if not isinstance(self.rate_ctrl, CompositeMRAC) or self.rate_ctrl.kf.lag != lag:
                noise = 0.005  # rad/s, the gyro noise the filter assumes (its R)
                # By default (ARC_KF_LAG = 0) the angular acceleration comes from the causal filter:
                # the instrumental-variable estimator is consistent without the fixed-lag smoother,
                # the regression is not 20 samples late (composite scenario: tracking ratio 0.50
                # against 0.59 with lag 20) and the smoother's backward pass (about 12 us a sample)
                # is saved.  A new lag rebuilds the composite law (its RLS starts afresh).
                self.rate_ctrl = CompositeMRAC(mrac, gamma_rls=p["ARC_GAMMA_RLS"], rls_r=2e-6,
                                               kf=AngularAccelerationKF(r_meas=noise * noise, q_accel=300.0, lag=lag),
                                               modification=modification)
            else:
                self.rate_ctrl.set_modification(modification)
                self.rate_ctrl.set_gamma_rls(p["ARC_GAMMA_RLS"])
        else:
            self.rate_ctrl = mrac
            mrac.modification = modification
        self.modification = modification
        j_lo = max(p["ARC_J_MIN"], 1e-9)
        self.torque_bound = TorqueBound(mrac.k_gain, [max(g, 1e-9) for g in mrac.gamma], [j_lo] * 3,
                                        [max(p["ARC_J_MAX"], 2.0 * j_lo)] * 3, mrac.n_params,
                                        TorqueCapacity.from_allocator(self.allocator), sigma_j_inf=j_lo)

    def apply_param(self, name: str, value: float) -> None:
        """Push an accepted parameter value into the algorithms (the one place that does)."""
        p = self.params
        p[name] = value
        if name in ("ARC_K", "ARC_GAMMA"):
            self.mrac.set_gains(p["ARC_K"], p["ARC_GAMMA"])
            self._build_rate_controller()
        elif name in ("ARC_CAL_AXES", "ARC_CAL_SHAPE", "ARC_CAL_LOOP"):
            self.manoeuvre = manoeuvre(self.test_stand, p["ARC_CAL_AXES"], p["ARC_CAL_SHAPE"], p["ARC_CAL_LOOP"])
        elif name in ("ARC_CTRL", "ARC_MOD", "ARC_DZ", "ARC_SIGMA", "ARC_J_MIN", "ARC_J_MAX", "ARC_GAMMA_RLS",
                      "ARC_KF_LAG"):
            self._build_rate_controller()
        elif name == "ARC_REF_TAU":
            self.mrac.reference.set_tau(value)
        elif name == "ARC_MOT_TAU":
            self.mrac.set_actuator_tau(value)
        elif name == "ARC_P_RATE":
            self.baseline.set_gains(value)
        elif name == "ARC_ATT_P":
            self.attitude_hold.k_att = (float(value),) * 3
            self._att_memo = _NO_MEMO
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
        elif name == "ARC_VZ_I":
            self.altitude_hold.k_i = float(value)
        elif name == "ARC_KN":
            self._set_kn(float(value))
            self.altitude_hold.thrust_min = 0.05 * self.max_thrust
            self.altitude_hold.thrust_max = 0.85 * self.max_thrust
            self.mass.kn = self._mass_kn()
        elif name == "MASS_KN":
            self.mass.kn = self._mass_kn()

    # ================================================================= commands
    def command_handlers(self) -> dict:
        """MAV_CMD -> handler(params7, msg) -> (MAV_RESULT, progress, reason), for the command server."""
        return {
            mavlink.MAV_CMD_COMPONENT_ARM_DISARM: self._cmd_arm,
            mavlink.MAV_CMD_NAV_TAKEOFF: self._cmd_takeoff,
            mavlink.MAV_CMD_NAV_LAND: self._cmd_land,
            mavlink.MAV_CMD_DO_AUTOTUNE_ENABLE: self._cmd_calibrate,
            mavlink.MAV_CMD_ARC_KN_CALIBRATE: self._cmd_kn_calibrate,
            mavlink.MAV_CMD_ARC_RESET_ESTIMATES: self._cmd_reset_estimates,
            mavlink.MAV_CMD_ARC_SET_CONTROLLER: self._cmd_set_controller,
        }

    def _cmd_kn_calibrate(self, params, msg):
        mass, duration, apply = params[0], params[1], params[2]
        if not (math.isfinite(mass) and 0.0 < mass <= 100.0):
            return mavlink.MAV_RESULT_DENIED, None, f"kn calibration: mass must be within 0..100 kg, got {mass}"
        if self.supervisor.mode != flight.HOVER or self.supervisor.calibrating:
            return mavlink.MAV_RESULT_DENIED, None, "kn calibration refused: needs a steady hover"
        duration = duration if math.isfinite(duration) and duration > 0.0 else 5.0
        self.kn_calibration = {"mass": mass, "end": self.t + min(duration, 60.0), "apply": apply >= 0.5,
                               "sum": 0.0, "count": 0}
        return mavlink.MAV_RESULT_ACCEPTED, None, f"ARC: kn calibration started ({mass:.3f} kg)"

    def _kn_calibration_step(self, speeds) -> None:
        cal = self.kn_calibration
        qw, qx, qy, qz = self.quat
        tilt = 1.0 - 2.0 * (qx * qx + qy * qy)
        cal["sum"] += tilt * sum(n * n for n in speeds)
        cal["count"] += 1
        if self.t < cal["end"]:
            return
        self.kn_calibration = None
        if cal["count"] == 0 or cal["sum"] <= 0.0:
            self.statustext(mavlink.MAV_SEVERITY_WARNING, "ARC: kn calibration failed: no rotor speeds")
            return
        kn = calibrate_kn([(cal["sum"] / cal["count"], 1.0)], cal["mass"], G)
        self.kn_estimate = kn
        self.statustext(mavlink.MAV_SEVERITY_INFO, f"ARC: kn = {kn:.4g} N/(rad/s)^2 (eq. 6.13)")
        if cal["apply"]:
            self.apply_param("ARC_KN", kn)  # params is the parameter server's table: it persists

    def _cmd_reset_estimates(self, params, msg):
        what = int(params[0]) if math.isfinite(params[0]) else 0
        what = what or 7
        p = self.params
        if what & 1:
            init = [p["ARC_JXX_INIT"], p["ARC_JYY_INIT"], p["ARC_JZZ_INIT"]] + [0.0] * (self.mrac.n_params - 3)
            self.rate_ctrl.set_estimate(init)
            self.drift.release()
            self.excitation.reset()
        if what & 2:
            self.mass.reset(p["MASS_INIT"], p["MASS_P0"])
            self.mass_learned = False
            self.mass_fallback = p["MASS_INIT"]
        if what & 4:
            self.motor_gain.reset()
        return mavlink.MAV_RESULT_ACCEPTED, None, "ARC: estimates reset"

    def _cmd_set_controller(self, params, msg):
        value = params[0]
        if not (math.isfinite(value) and value in (0.0, 1.0, 2.0)):
            return mavlink.MAV_RESULT_DENIED, None, f"controller must be 0, 1 or 2, got {value}"
        if self.saturated:
            return mavlink.MAV_RESULT_TEMPORARILY_REJECTED, None, "controller switch refused: rotors saturated"
        self.apply_param("ARC_CTRL", int(value))
        return mavlink.MAV_RESULT_ACCEPTED, None, ""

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
            verdict = self.supervisor.start_calibration(self.t, math.inf if self.manoeuvre.repeat else self.manoeuvre.duration)
            if verdict.accepted:
                self.drift.release()  # new excitation: let the law learn again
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
        """One control cycle for one HIL_SENSOR (decoded field tuple).

        The hot path (issue 7): attributes read once into locals, no per-sample containers beyond
        the command lists; the operations on the numbers are those of the straightforward code."""
        t_us = fields[0]
        last_us = self.t_us
        if last_us is None or t_us <= last_us:
            dt = 0.001 if last_us is None else 0.0
        else:
            dt = (t_us - last_us) * 1e-6
        self.t_us = t_us
        self.t = t = t_us * 1e-6
        if dt <= 0.0:
            return  # a repeated or out-of-order sample: keep the last command
        if dt > 0.02:
            dt = 0.02
        self.accel = accel = (fields[1], fields[2], fields[3])
        p, q, r = fields[4], fields[5], fields[6]
        if not (_isfinite(p) and _isfinite(q) and _isfinite(r)):
            return  # never feed NaN into the estimates; the previous command stays
        self.gyro = (p, q, r)
        if not self.have_state:
            self.altitude = fields[12] - (self.alt_origin if self.alt_origin is not None else fields[12])
            if self.alt_origin is None:
                self.alt_origin = fields[12]

        sup = self.supervisor
        was_calibrating = sup.calibrating
        if self.auto_stage >= 0:
            self._auto_pilot(t)
        test_stand = self.test_stand
        altitude = self.altitude
        self.airborne = airborne = (not test_stand) and self.thrust > 0.0 and (
            altitude > 0.05 or (altitude > 0.02 and self.climb_rate > 0.1))
        sup.update(t, dt, altitude, not airborne and sup.mode == _LANDING and altitude < 0.08)
        if was_calibrating and not sup.calibrating:
            self.statustext(mavlink.MAV_SEVERITY_INFO, "ARC: calibration done")  # the values: ARC_INERTIA

        # ---- high level: w_des and collective thrust
        quat = self.quat
        qw, qx, qy, qz = quat
        tilt_cos = 1.0 - 2.0 * (qx * qx + qy * qy)  # cos(phi) cos(theta) = R33
        mode = sup.mode
        armed = sup.armed
        if test_stand and armed:
            rate_des = self._calibration_rates(t) if sup.calibrating else (0.0, 0.0, 0.0)
            thrust = TEST_STAND_THRUST_FRACTION * self.max_thrust
        elif mode == _DISARMED or mode == _IDLE:
            rate_des = (0.0, 0.0, 0.0)
            thrust = 0.0
            self.yaw_sp = None
            self.altitude_hold.reset()
        else:
            if self.yaw_sp is None:
                self.yaw_sp = _yaw(quat)
            roll_off = pitch_off = 0.0
            if sup.calibrating and self.manoeuvre.shape != "multisine":
                ff = [0.0, 0.0, 0.0]
                axis, rate, angle = self.manoeuvre.setpoint(sup.calibration_time(t))
                if axis == 0:
                    roll_off, ff[0] = angle, rate
                elif axis == 1:
                    pitch_off, ff[1] = angle, rate
                elif axis == 2:
                    ff[2] = rate
                    self.yaw_sp += rate * dt
            else:
                ff = _ZERO3
            yaw_sp = self.yaw_sp
            key = self._q_sp_key
            if key is None or roll_off != key[0] or pitch_off != key[1] or yaw_sp != key[2]:
                # a hover holds one setpoint: the trigonometry once, not per sample
                self._q_sp_key = (roll_off, pitch_off, yaw_sp)
                self._q_sp = quaternion_from_euler(roll_off, pitch_off, yaw_sp)
            q_sp = self._q_sp
            if ff is _ZERO3 and quat is self._att_memo[0] and q_sp is self._att_memo[1]:
                # the attitude arrives at 250 Hz (HIL_STATE_QUATERNION): between two, same inputs, same w_des
                rate_des = self._att_memo[2]
            else:
                rate_des = self.attitude_hold.update(quat, q_sp, ff)
                self._att_memo = (quat, q_sp, rate_des) if ff is _ZERO3 else _NO_MEMO
            on_ground = not airborne
            altitude_hold = self.altitude_hold
            thrust = altitude_hold.update(-sup.altitude_sp, -altitude, -self.climb_rate,
                                          self.mass_for_control(), tilt_cos, 0.0, 0.0, 0.0 if on_ground else dt)
            if mode == _TAKEOFF and on_ground and not self.mass_learned:
                # The mass is not known on the ground: spool up gently until lift-off, then the
                # mass estimate (learning from the first airborne sample) takes over.
                self.spool = min(self.spool + 0.25 * self.max_thrust * dt, altitude_hold.thrust_max)
                thrust = self.spool
            elif self.spool > 0.0:
                # Lift-off: Newton on the thrust the rotors deliver (allocation's kn, measured speeds)
                # and the accelerometer's specific force, m = T / -f_z, measures the mass independently
                # of the mass estimator (and of a wrong kn in it): the fallback until an estimate is plausible.
                self.liftoff_mass = self.thrust_applied / max(-accel[2], 1.0)
                if not self.mass_learned or not self.mass_plausible:
                    self.mass_fallback = self.liftoff_mass
                self.spool = 0.0
            if mode == _LANDING and altitude < 0.08 and self.climb_rate > -0.05:
                thrust = min(thrust, 0.3 * self.max_thrust)
        self.rate_des = rate_des

        # ---- rate controller
        params = self.params
        ctrl_kind = int(params["ARC_CTRL"])
        monitor = int(params["ARC_MON"])
        gate = armed and thrust > params["ARC_THR_MIN"] and (airborne or test_stand)
        self.adapting = adapt = gate and ctrl_kind != 0 and not (monitor == 2 and self.drift.frozen)
        speeds_meas = self.rotor_meas
        if speeds_meas is not None and not t - self.rotor_meas_t < 0.05:
            speeds_meas = None
        if ctrl_kind == 2:
            if speeds_meas is None:
                wrench = self.allocator.wrench(self._model_speeds())
            else:  # ESC_STATUS comes at 250 Hz: the wrench of a measurement once, not per sample
                wrench = self._meas_wrench
                if wrench is None:
                    wrench = self._meas_wrench = self.allocator.wrench(speeds_meas)
            self.rate_ctrl.observe_torque(wrench[0], wrench[1], wrench[2])
        torque = self.rate_ctrl.update(rate_des[0], rate_des[1], rate_des[2], p, q, r, dt, adapt)
        if gate and ctrl_kind != 0:
            mrac = self.mrac  # the composite law wraps it: its reference, error and estimate are these
            rr = mrac.ref_rate
            ref = mrac.reference
            self.excitation.accumulate(rr[0], rr[1], rr[2], ref.accel_x, ref.accel_y, ref.accel_z, dt)
            ex, ey, ez = mrac.error
            acc = self._mon_acc
            acc[0] += dt
            acc[1] += ex * ex
            acc[2] += ey * ey
            acc[3] += ez * ez
            acc[4] += 1
            if acc[0] >= MONITOR_PERIOD_S - 1e-9:
                self._monitor(monitor)
        elif self._mon_acc[4]:
            self._mon_acc = [0.0, 0.0, 0.0, 0.0, 0]  # adaptation gated off: the next period starts afresh
        if ctrl_kind == 0:
            torque = self.baseline.update(p, q, r, rate_des[0], rate_des[1], rate_des[2])
        if not armed:
            torque = (0.0, 0.0, 0.0)
        self.torque = torque
        self.thrust = thrust

        # ---- allocation and motors
        airframe = self.airframe
        lo, hi = airframe.min_speed, airframe.max_speed
        inv_max = 1.0 / hi
        if armed and thrust > 0.0:
            allocator = self.allocator
            speeds = allocator.allocate(torque[0], torque[1], torque[2], thrust)
            self.saturated = allocator.saturated
            # motor-gain compensation, the speed limits, the motor model's prediction and the
            # normalised controls (n_cmd,i / n_max) in one pass
            self.rotor_cmd = self.motor_gain.command(speeds, lo, hi, dt, params["ARC_MOT_TAU"],
                                                     self.controls, inv_max)
        else:
            cmd = [0.0] * self.n_rotors
            if armed:
                cmd = [lo if c < lo else hi if c > hi else c for c in cmd]
            self.motor_gain.predict(cmd, dt, params["ARC_MOT_TAU"])
            self.rotor_cmd = cmd
            self.controls[:self.n_rotors] = [c * inv_max for c in cmd]

        # ---- estimators fed by what the motors really do
        if speeds_meas is None:  # no ESC telemetry: the commanded speeds through the motor model (7.2.1)
            speeds_meas = self._model_speeds()
            sum_sq = 0.0
            for n in speeds_meas:
                sum_sq += n * n
        else:  # once per ESC measurement
            sum_sq = self._meas_sum_sq
            if sum_sq is None:
                sum_sq = 0.0
                for n in speeds_meas:
                    sum_sq += n * n
                self._meas_sum_sq = sum_sq
        self.thrust_applied = self.kn * sum_sq
        mass = self.mass
        learn = airborne and armed
        if learn and mass.mode is _HOVER_MASS:
            learn = abs(_vertical_accel(quat, accel)) < HOVER_ACCEL_GATE
        self.mass_learning = learning = mass.update_thrust(mass.kn * sum_sq, quat, accel, learn)
        if learning:
            self.mass_learned = True
            self._mass_check_countdown -= 1
            if self._mass_check_countdown <= 0:  # the first learnt sample, then every 20
                self._mass_check_countdown = 20
                self._check_mass()
        if self.kn_calibration is not None:
            self._kn_calibration_step(speeds_meas)

    def _torque_bound_check(self):
        """Eq. 5.51 from the current error, estimate and manoeuvre against the torque the rotors can
        give at the current thrust: (bound, available) in Nm (telemetry rate, not per step)."""
        e = self.rate_ctrl.error
        eta1 = max(abs(x) for x in self.rate_des) if self.rate_des else 0.0
        if self.supervisor.calibrating:
            eta1 = max(eta1, max(self.manoeuvre.amplitude))
            eta2 = max(2.0 * math.pi * a / per for a, per in zip(self.manoeuvre.amplitude, self.manoeuvre.period))
        else:
            eta2 = eta1 / self.params["ARC_REF_TAU"]
        est = [max(x, 1e-9) if i < 3 else x for i, x in enumerate(self.mrac.estimate)]
        try:
            result = self.torque_bound.check(math.sqrt(sum(x * x for x in e)), est, eta1, eta2, self.thrust)
        except (ValueError, ZeroDivisionError, OverflowError):
            return 0.0, 0.0
        return result.bound, result.available

    def _model_speeds(self):
        """Rotor speeds the motor model predicts for the commands (gain x unit-gain PT1)."""
        return [m * k for m, k in zip(self.motor_gain.model, self.motor_gain.gains)]

    def _monitor(self, mode: int) -> None:
        """Excitation (sec. 5.2) and drift/bursting monitors, once per MONITOR_PERIOD_S (the samples
        since the last call are in ``_mon_acc``; the excitation monitor has accumulated them); mode
        ARC_MON: 1 warn, 2 also freeze the adaptation and restore the last converged estimate."""
        ctrl = self.rate_ctrl
        ref = ctrl.reference
        exc = self.excitation
        exc.evaluate(ctrl.estimate)
        acc = self._mon_acc
        dt = acc[0]
        inv_n = 1.0 / acc[4]
        rms_x, rms_y, rms_z = math.sqrt(acc[1] * inv_n), math.sqrt(acc[2] * inv_n), math.sqrt(acc[3] * inv_n)
        self._mon_acc = [0.0, 0.0, 0.0, 0.0, 0]
        if mode == 0:
            return
        # "Excited" for the drift check: the windowed PE measure, or a reference acceleration on the
        # axis within the last EXCITATION_HOLD_S (the windowed measure lags the start of a manoeuvre,
        # while the estimate starts learning at once).
        t = self.t
        until = self._excited_until
        if abs(ref.accel_x) > EXCITATION_ACCEL:
            until[0] = t + EXCITATION_HOLD_S
        if abs(ref.accel_y) > EXCITATION_ACCEL:
            until[1] = t + EXCITATION_HOLD_S
        if abs(ref.accel_z) > EXCITATION_ACCEL:
            until[2] = t + EXCITATION_HOLD_S
        axes = (t < until[0], t < until[1], t < until[2])
        excited = exc.excited
        if len(excited) == 3:
            excited = [excited[0] or axes[0], excited[1] or axes[1], excited[2] or axes[2]]
        else:
            anyaxis = axes[0] or axes[1] or axes[2]
            excited = [excited[c] or (axes[c] if c < 3 else anyaxis) for c in range(len(excited))]
        e = ctrl.error
        if self.drift.update(ctrl.estimate, rms_x, rms_y, rms_z, excited, exc.converged_estimate, dt):
            self.monitor_trips += 1
            self.monitor_trip_t = self.t
            self.monitor_trip_error = math.sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2])
            restore = self.drift.restore_estimate
            if mode == 2 and restore is not None:
                ctrl.set_estimate(restore)
            action = "adaptation frozen, estimate restored" if mode == 2 else "warning only (ARC_MON=1)"
            self.statustext(mavlink.MAV_SEVERITY_WARNING, f"ARC: {self.drift.reason}"[:50])
            self.statustext(mavlink.MAV_SEVERITY_WARNING, f"ARC: {action}")

    def _check_mass(self) -> None:
        """Plausibility monitor (ch. 6, case II): flag an estimate outside the airframe's physical
        bounds or still drifting, say so once, and keep the feed-forward on the last plausible mass."""
        problem = self.mass.check_plausibility(self.mass.kn * self.n_rotors * self.airframe.max_speed ** 2)
        if problem is not None and "drifting" in problem:
            # A payload change moves the estimate for a few seconds too: only a drift that goes on
            # (thesis sec. 6.3 case II) is implausible.
            if self._drift_since is None:
                self._drift_since = self.t
            if self.t - self._drift_since < DRIFT_PERSISTENCE_S:
                problem = None
        else:
            self._drift_since = None
        if problem is None:
            self.mass_fallback = self.mass.mass
            if self.mass_problem is not None:
                self.statustext(mavlink.MAV_SEVERITY_NOTICE, f"ARC: mass estimate plausible again: {self.mass.mass:.3f} kg")
        elif self.mass_plausible or problem.split(" ")[0] != (self.mass_problem or "").split(" ")[0]:
            if self.liftoff_mass is not None and self.mass_fallback == self.params["MASS_INIT"]:
                self.mass_fallback = self.liftoff_mass
            self.statustext(mavlink.MAV_SEVERITY_WARNING,
                            f"ARC: mass implausible ({problem}); feed-forward on {self.mass_fallback:.3f} kg")
        self.mass_plausible = problem is None
        self.mass_problem = problem

    def mass_for_control(self) -> float:
        """The mass the thrust feed-forward uses (fig. 6.1): the estimate while plausible, else the
        fallback: the last plausible estimate, else the lift-off thrust over g, else MASS_INIT."""
        if self.mass_learned and self.mass_plausible:
            mass = self.mass.mass
            if 0.0 < mass < math.inf:
                return mass
        return self.mass_fallback

    def _calibration_rates(self, t):
        return self.manoeuvre.rates(self.supervisor.calibration_time(t))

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
                sup.start_calibration(t, math.inf if self.manoeuvre.repeat else self.manoeuvre.duration)
                self.auto_stage = 3
            else:
                sup.takeoff(self.takeoff_altitude, self.altitude)
                self.auto_stage = 1
        elif stage == 1 and sup.mode == flight.HOVER:
            self.auto_stage = 2
            self._hover_since = t
        elif stage == 2 and t - self._hover_since >= 1.0:
            sup.start_calibration(t, math.inf if self.manoeuvre.repeat else self.manoeuvre.duration)
            self.statustext(mavlink.MAV_SEVERITY_INFO, "ARC: calibration manoeuvre started")
            self.auto_stage = 3

    # ================================================================= vehicle messages
    def on_state(self, msg) -> None:
        w, x, y, z = msg.attitude_quaternion
        if _isfinite(w) and _isfinite(x) and _isfinite(y) and _isfinite(z):
            norm = math.sqrt(w * w + x * x + y * y + z * z) or 1.0
            self.quat = (w / norm, x / norm, y / norm, z / norm)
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
        self._meas_sum_sq = self._meas_wrench = None
        meas = self.rotor_meas
        n_rotors = self.n_rotors
        i = first = msg.index
        for rpm in msg.rpm:
            if i < n_rotors:
                meas[i] = abs(rpm) * RPM_TO_RAD_S
            i += 1
        if first + 4 >= n_rotors:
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
        """The messages of one telemetry stream (names as in onboard.node.process.Telemetry), encoded with ``mav``."""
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
            exc = self.excitation
            return [mav.arc_inertia_encode(t_ms, [_finite(x) for x in est[:3]], [_finite(x) for x in products],
                                           [_finite(x) for x in exc.axis_excitation], exc.converged_mask,
                                           0x7 if self.adapting else 0, int(self.params["ARC_CTRL"]),
                                           int(self.params["ARC_MOD"]), self.mrac.n_params)]
        if name == "ARC_MASS":
            m = self.mass
            flags = ((1 if self.mass_learning else 0) | (0 if self.mass_plausible or not self.mass_learned else 2)
                     | (4 if self.mass_learned and self.mass_for_control() != m.mass else 0) | (8 if self.kn_calibration else 0))
            kn = self.kn_estimate if self.kn_estimate is not None else m.kn
            return [mav.arc_mass_encode(t_ms, _finite(m.mass), _finite(m.variance), kn, self.thrust_applied,
                                        int(self.params["MASS_MODE"]), flags)]
        if name == "ARC_RATE_LOOP":
            return [mav.arc_rate_loop_encode(t_ms, list(self.rate_des), list(self.mrac.model_rate), list(self.gyro),
                                             list(self.torque), self.thrust)]
        if name == "ARC_MONITOR":
            flags = ((32 if self.saturated else 0) | (0 if self.mass_plausible or not self.mass_learned else 8)
                     | self.drift.flags)
            bound, available = self._torque_bound_check()
            if bound > available:
                flags |= 16
            return [mav.arc_monitor_encode(t_ms, flags, _finite(bound), _finite(available), 0.0, 0)]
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


def _vertical_accel(q, f) -> float:
    """Upward acceleration (m/s^2) from the accelerometer's specific force f (body FRD) and the
    attitude q (body to NED): a_up = -(R f)_z - g."""
    qw, qx, qy, qz = q
    r31 = 2.0 * (qx * qz - qw * qy)
    r32 = 2.0 * (qy * qz + qw * qx)
    r33 = 1.0 - 2.0 * (qx * qx + qy * qy)
    return -(r31 * f[0] + r32 * f[1] + r33 * f[2]) - G


def _finite(value: float) -> float:
    """Telemetry never carries inf/NaN: a degenerate estimate is sent as 0 (its flags say why)."""
    return value if math.isfinite(value) else 0.0


def _fmt(values) -> str:
    return "[" + ", ".join(f"{v:.4g}" for v in values) + "]"
