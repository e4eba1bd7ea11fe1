"""What the onboard computes per sample: the functional core of the onboard process.

``OnboardCore`` holds the algorithms (reference model, MRAC or P rate control, allocation, motor
gains, mass estimation, attitude/altitude hold, the calibration manoeuvre, flight modes) and the
vehicle state they need.  It does no I/O, reads no clock and knows no protocol: the node
(``onboard.node.process``) feeds it the vehicle link's messages, maps the GCS's commands to its
methods (``onboard.node.commands``; they return a ``Verdict``), encodes its public state as
telemetry (``onboard.node.telemetry``), sends its ``controls`` and the texts it puts in ``outbox``
(``(Severity, text)``).  Time is HIL_SENSOR.time_usec.

One cycle per HIL_SENSOR, in phases (``on_sensor``):

    _accept_sample    time step, accelerometer, gyro (a repeated sample or a NaN gyro ends the cycle)
    _supervise        --auto, airborne, flight modes
    _setpoint         w_des and collective thrust: test stand, ground, or attitude hold
                      (_attitude_setpoint) and altitude hold (take-off spool-up, lift-off mass, landing)
    _rate_control     adaptation gate, rate controller (MRAC | composite | P), monitors
    _actuate          allocation, motor-gain compensation -> controls[i] = n_cmd,i / n_max
    _feed_estimators  thrust applied, mass estimate (gated), kn calibration, the motor time
                      constant (_learn_motor_tau: ESC or rates, the law's T when ARC_MOT_TAU < 0)

The phases keep the cycle lean: what a phase needs comes as arguments or is read once into
locals, per-sample parameters are fields (set in ``apply_param``), and no containers are made per
sample beyond the command lists.
"""

from __future__ import annotations

import dataclasses
import math

from onboard.control.allocation import Allocator
from onboard.control.altitude_hold import AltitudeHold
from onboard.control.attitude_hold import AttitudeHold
from onboard.control.baseline import ProportionalRateController
from onboard.control.motor_gain import MotorGainEstimator
from onboard.control.mrac import RateMRAC
from onboard.control.rate_controller import build_rate_controller, rate_gain, torque_authority
from onboard.estimation.drift_monitor import FLAG_DRIFT, DriftMonitor
from onboard.estimation.excitation_monitor import ExcitationHold, ExcitationMonitor
from onboard.estimation.mass_estimator import MassEstimator, MassMode
from onboard.estimation.mass_plausibility import CHECK_EVERY, MassPlausibility
from onboard.estimation.motor_tau import SOURCE_NAMES, MotorTauLearner
from onboard.estimation.rate_model import trusted_axes
from onboard.events import Severity
from onboard.vehicle_state import VehicleState
from onboard.modes import flight_modes as flight
from onboard.modes.auto_pilot import AutoPilot
from onboard.modes.calibration_manoeuvre import manoeuvre
from onboard.modes.commanding import Commanding
from onboard.rotation import quaternion_from_euler, tilt_cosine_unit, vertical_accel, yaw_from_quaternion

# The hover form of the mass estimator (eq. 6.9) assumes z_ddot = 0: it learns only while the
# measured vertical acceleration is below this (m/s^2).
HOVER_ACCEL_GATE = 0.1
# The excitation and drift monitors evaluate once per MONITOR_PERIOD_S of adapting samples (every
# 4th sample at 1 kHz, every sample at 250 Hz): the excitation monitor accumulates every sample
# (its window sums stay exact), the drift monitor gets the per-axis RMS of the tracking error over
# the period, with the period's length as its dt.  A burst is seen at most 4 ms late.
MONITOR_PERIOD_S = 0.004
# Rotor speeds from ESC_STATUS older than this (s) are not used: the motor model stands in.
ESC_MAX_AGE_S = 0.05
# The fixed collective thrust on the test stand (thesis cases I-III), as a fraction of the
# airframe's maximum: mid-range rotor speeds, far from both speed limits.
TEST_STAND_THRUST_FRACTION = 0.4

_isfinite = math.isfinite
_DISARMED, _IDLE, _TAKEOFF, _LANDING = flight.DISARMED, flight.IDLE, flight.TAKEOFF, flight.LANDING
_HOVER_MASS = MassMode.HOVER
_ZERO3 = (0.0, 0.0, 0.0)
_NO_MEMO = (None, None, None)
_INFO, _NOTICE, _WARNING = Severity.INFO, Severity.NOTICE, Severity.WARNING
RECALIBRATE_CHANGE = 0.25   # a learnt motor T this far (relative) from the law's restarts the manoeuvre
RECALIBRATE_MAX = 2         # restarts per process: the manoeuvre cannot be kept from finishing


class OnboardCore(VehicleState, Commanding):
    """The control cycle and everything it decides; see the module docstring."""

    def __init__(self, airframe, params: dict, saved: dict | None = None, *, test_stand: bool = False,
                 auto: bool = False, takeoff_altitude: float = 1.5) -> None:
        self.airframe = airframe
        self.test_stand = test_stand
        self.takeoff_altitude = takeoff_altitude
        self.params = p = params
        self.outbox = []             # (Severity, text) events, drained by the node
        self.n_rotors = len(airframe.rotors)
        self.load_permille = 0       # set by the node (it measures the loop)
        self._set_kn(p["ARC_KN"])

        # The motor time constant: learnt (ARC_MOT_TAU < 0: the prior or the saved T until
        # identified), else the parameter's.
        self.motor_tau_learner = MotorTauLearner(self.n_rotors, airframe.max_speed)
        if saved and saved.get("motor_tau") and self.motor_tau_learner.restore(saved["motor_tau"]):
            self.statustext(_INFO, f"ARC: resumed motor T {1000.0 * saved['motor_tau']:.0f} ms")
        self.motor_tau_auto = p["ARC_MOT_TAU"] < 0.0
        self.motor_tau = self.motor_tau_learner.best if self.motor_tau_auto else p["ARC_MOT_TAU"]
        self.motor_tau_source = 0    # ARC_MOTOR_TAU_SOURCE of motor_tau: 0 parameter (or prior), 1 ESC, 2 rates
        self.calibration_restarts = 0  # manoeuvres restarted for a new motor T

        # Algorithms.
        self.mrac = RateMRAC(k_gain=self._k_gain(), gamma=p["ARC_GAMMA"], ref_tau=p["ARC_REF_TAU"],
                             actuator_tau=self.motor_tau, n_params=int(p["ARC_PARAMS"]),
                             norm_margin=p["ARC_NORM"], damping=bool(p["ARC_DAMP"]))
        self.mrac.set_damping_bounds(*damping_bounds(self.allocator))
        init = [p["ARC_JXX_INIT"], p["ARC_JYY_INIT"], p["ARC_JZZ_INIT"]]
        if saved and saved.get("inertia") and not any(init):
            self.mrac.set_estimate(saved["inertia"][: self.mrac.n_params] if len(saved["inertia"]) >= self.mrac.n_params
                                   else saved["inertia"])
            self.statustext(_INFO, f"ARC: resumed inertia {_fmt(self.mrac.estimate)}")
        else:
            self.mrac.set_estimate(init)
        self.rate_ctrl = self.mrac
        self._build_rate_controller()
        n = self.mrac.n_params
        self.excitation = ExcitationMonitor(n, j_min=p["ARC_J_MIN"], j_max=p["ARC_J_MAX"])
        self.excitation_hold = ExcitationHold()
        self.drift = DriftMonitor(n, abs_floor=drift_floor(self.allocator))
        self.monitor_trips = 0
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
        self.plausibility = MassPlausibility(mass0)
        self._mass_check_countdown = 0
        self.kn_calibration = None       # a running KnCalibration (eq. 6.13)
        self.kn_estimate = None
        self.motor_gain = MotorGainEstimator(self.n_rotors, airframe.max_speed)
        self.supervisor = flight.FlightSupervisor(test_stand=test_stand)
        self.manoeuvre = manoeuvre(test_stand, p["ARC_CAL_AXES"], p["ARC_CAL_SHAPE"], p["ARC_CAL_LOOP"])
        # Parameters read every sample, as fields.
        self.ctrl_kind = int(p["ARC_CTRL"])
        self.rate_model_on = self._rate_model_wanted()
        self.monitor_mode = int(p["ARC_MON"])
        self.thrust_min_adapt = p["ARC_THR_MIN"]

        self._init_vehicle_state(self.n_rotors)
        self.rotor_cmd = [0.0] * self.n_rotors
        self.controls = [0.0] * 16
        self.rate_des = (0.0, 0.0, 0.0)
        self.torque = (0.0, 0.0, 0.0)
        self.torque_applied = (0.0, 0.0, 0.0)   # N m the rotors are commanded to produce (after the limits)
        self._torque_lagged = [0.0, 0.0, 0.0]    # N m, torque_applied through the motor model's PT1
        self.thrust = 0.0
        self.thrust_applied = 0.0
        self.adapting = False
        self.adapt_gate = False
        self.airborne = False
        self.saturated = False
        self.yaw_sp = None
        self.spool = 0.0
        self.autopilot = AutoPilot() if auto else None
        self._q_sp_key = None        # (roll, pitch, yaw) of the cached attitude setpoint
        self._q_sp = (1.0, 0.0, 0.0, 0.0)
        self._att_memo = _NO_MEMO    # (attitude, setpoint, w_des) of the last attitude-hold update

    # ================================================================= parameters
    def _set_kn(self, kn_override: float) -> None:
        """The thrust constant of allocation: ARC_KN when set (kn calibration), else the airframe's."""
        kn = kn_override if kn_override > 0.0 else self.airframe.kn
        self.kn = kn
        self.allocator = Allocator(dataclasses.replace(self.airframe, kn=kn))
        self.max_thrust = self.allocator.max_thrust
        if hasattr(self, "drift"):
            self.drift.abs_floor = drift_floor(self.allocator)
        if hasattr(self, "mrac"):
            self.mrac.set_damping_bounds(*damping_bounds(self.allocator))
            if self.params["ARC_K"] < 0.0:   # the automatic K follows the torque authority
                self.mrac.set_gains(self._k_gain(), self.params["ARC_GAMMA"])
                self._build_rate_controller()

    def _k_gain(self) -> list:
        """K per axis: ARC_K, or (ARC_K < 0) ARC_K_TIME times the torque authority per axis."""
        p = self.params
        return rate_gain(p["ARC_K"], p["ARC_K_TIME"], torque_authority(self.allocator))

    def _rate_model_wanted(self) -> bool:
        """ARC_EST = 1 applies to the MRAC law with the diagonal model (docs/adaptation.md sec. 8)."""
        p = self.params
        return int(p.get("ARC_EST", 0)) == 1 and int(p["ARC_CTRL"]) == 1 and self.mrac.n_params == 3

    def _mass_kn(self) -> float:
        """The thrust constant of the mass estimator: MASS_KN when set (thesis 6.3 case II), else allocation's."""
        return self.params["MASS_KN"] if self.params["MASS_KN"] > 0.0 else self.kn

    def _build_rate_controller(self) -> None:
        self.rate_ctrl, self.modification, self.torque_bound = build_rate_controller(
            self.params, self.mrac, self.rate_ctrl, self.allocator)

    def apply_param(self, name: str, value: float) -> None:
        """Push an accepted parameter value into the algorithms (the one place that does)."""
        p = self.params
        p[name] = value
        if name in ("ARC_K", "ARC_K_TIME", "ARC_GAMMA"):
            self.mrac.set_gains(self._k_gain(), p["ARC_GAMMA"])
            self._build_rate_controller()
        elif name in ("ARC_CAL_AXES", "ARC_CAL_SHAPE", "ARC_CAL_LOOP"):
            self.manoeuvre = manoeuvre(self.test_stand, p["ARC_CAL_AXES"], p["ARC_CAL_SHAPE"], p["ARC_CAL_LOOP"])
        elif name in ("ARC_CTRL", "ARC_MOD", "ARC_DZ", "ARC_SIGMA", "ARC_J_MIN", "ARC_J_MAX", "ARC_GAMMA_RLS",
                      "ARC_KF_LAG"):
            self.ctrl_kind = int(p["ARC_CTRL"])
            self._build_rate_controller()
            self.excitation.set_bounds(p["ARC_J_MIN"], p["ARC_J_MAX"])
            self._set_rate_model()
        elif name == "ARC_EST":
            self._set_rate_model()
        elif name == "ARC_MON":
            self.monitor_mode = int(value)
        elif name == "ARC_THR_MIN":
            self.thrust_min_adapt = value
        elif name == "ARC_REF_TAU":
            self.mrac.reference.set_tau(value)
        elif name == "ARC_MOT_TAU":
            self.motor_tau_auto = value < 0.0
            learner = self.motor_tau_learner
            self.motor_tau = learner.best if self.motor_tau_auto else value
            self.motor_tau_source = learner.source if self.motor_tau_auto and learner.identified else 0
            self.mrac.set_actuator_tau(self.motor_tau)
        elif name == "ARC_NORM":
            self.mrac.set_norm_margin(value)
        elif name == "ARC_DAMP":
            self.mrac.set_damping(bool(value))
        elif name == "ARC_P_RATE":
            self.baseline.set_gains(value)
        elif name == "ARC_ATT_P":
            self.attitude_hold.k_att = (float(value),) * 3
            self._att_memo = _NO_MEMO
        elif name == "ARC_ALT_P":
            self.altitude_hold.k_z = float(value)
        elif name == "ARC_VZ_P":
            self.altitude_hold.k_vz = float(value)
        elif name == "ARC_VZ_I":
            self.altitude_hold.k_i = float(value)
        elif name == "MASS_LAMBDA":
            self.mass.rls.forgetting = float(value)
        elif name == "MASS_R":
            self.mass.rls.R = float(value)
        elif name == "MASS_MODE":
            self.mass.mode = _mass_mode(value)
        elif name == "ARC_KN":
            self._set_kn(float(value))
            self.altitude_hold.thrust_min = 0.05 * self.max_thrust
            self.altitude_hold.thrust_max = 0.85 * self.max_thrust
            self.mass.kn = self._mass_kn()
        elif name == "MASS_KN":
            self.mass.kn = self._mass_kn()

    # ================================================================= one cycle
    def on_sensor(self, fields) -> None:
        """One control cycle for one HIL_SENSOR (decoded field tuple); the phases in the module docstring."""
        dt = self._accept_sample(fields)
        if dt == 0.0:
            return  # the previous command stays
        airborne = self._supervise(dt)
        mode = self.supervisor.mode
        armed = mode != _DISARMED
        thrust = self._setpoint(dt, mode, armed, airborne)
        speeds_meas = self.rotor_meas
        if speeds_meas is not None and not self.t - self.rotor_meas_t < ESC_MAX_AGE_S:
            speeds_meas = None
        torque = self._rate_control(dt, thrust, armed, airborne, speeds_meas)
        self._actuate(dt, torque, thrust, armed)
        self._feed_estimators(speeds_meas, armed, airborne)

    def _accept_sample(self, fields) -> float:
        """Time, accelerometer, gyro of the sample; its time step (s, at most 20 ms), 0 when it
        must not be used: repeated, out of order, or a gyro that is not finite."""
        t_us = fields[0]
        last_us = self.t_us
        if last_us is None or t_us <= last_us:
            dt = 0.001 if last_us is None else 0.0
        else:
            dt = (t_us - last_us) * 1e-6
        self.t_us = t_us
        self.t = t_us * 1e-6
        if dt <= 0.0:
            return 0.0
        if dt > 0.02:
            dt = 0.02
        self.accel = (fields[1], fields[2], fields[3])
        p, q, r = fields[4], fields[5], fields[6]
        if not (_isfinite(p) and _isfinite(q) and _isfinite(r)):
            return 0.0  # never feed NaN into the estimates
        self.gyro = (p, q, r)
        if not self.have_state:
            self.altitude = fields[12] - (self.alt_origin if self.alt_origin is not None else fields[12])
            if self.alt_origin is None:
                self.alt_origin = fields[12]
        return dt

    def _supervise(self, dt: float) -> bool:
        """--auto, whether the vehicle is airborne (returned), the flight modes' update."""
        t = self.t
        sup = self.supervisor
        was_calibrating = sup.calibrating
        if self.autopilot is not None:
            self.autopilot.step(self, t)
        altitude = self.altitude
        self.airborne = airborne = (not self.test_stand) and self.thrust > 0.0 and (
            altitude > 0.05 or (altitude > 0.02 and self.climb_rate > 0.1))
        sup.update(t, dt, altitude, not airborne and sup.mode == _LANDING and altitude < 0.08)
        if was_calibrating and not sup.calibrating:
            self.statustext(_INFO, "ARC: calibration done")  # the values: ARC_INERTIA
        return airborne

    def _setpoint(self, dt: float, mode, armed: bool, airborne: bool) -> float:
        """w_des (``rate_des``) and the collective thrust [N] (returned): on the test stand the
        manoeuvre at a fixed thrust, nothing on the ground; in flight the attitude hold and the
        altitude hold (mass feed-forward), with a gentle spool-up on take-off until lift-off
        (which measures the mass) and a reduced thrust near touchdown."""
        if self.test_stand and armed:
            sup = self.supervisor
            self.rate_des = self.manoeuvre.rates(sup.calibration_time(self.t)) if sup.calibrating else _ZERO3
            return TEST_STAND_THRUST_FRACTION * self.max_thrust
        if mode == _DISARMED or mode == _IDLE:
            self.rate_des = _ZERO3
            self.yaw_sp = None
            self.altitude_hold.reset()
            return 0.0
        self.rate_des = self._attitude_setpoint(dt)
        on_ground = not airborne
        altitude = self.altitude
        hold = self.altitude_hold
        quat = self.quat
        thrust = hold.update(-self.supervisor.altitude_sp, -altitude, -self.climb_rate, self.mass_for_control(),
                             tilt_cosine_unit(quat[1], quat[2]), 0.0, 0.0, 0.0 if on_ground else dt)
        if mode == _TAKEOFF and on_ground and not self.mass_learned:
            # The mass is not known on the ground: spool up until lift-off, then the mass estimate
            # (learning from the first airborne sample) takes over.
            self.spool = min(self.spool + 0.25 * self.max_thrust * dt, hold.thrust_max)
            thrust = self.spool
        elif self.spool > 0.0:
            self.plausibility.lifted_off(self.thrust_applied, self.accel[2], self.mass_learned)
            self.spool = 0.0
        if mode == _LANDING and altitude < 0.08 and self.climb_rate > -0.05:
            thrust = min(thrust, 0.3 * self.max_thrust)
        return thrust

    def _attitude_setpoint(self, dt: float):
        """w_des from the attitude hold: level at the held yaw, or the in-flight calibration
        manoeuvre's angle and rate feed-forward on one axis."""
        quat = self.quat
        sup = self.supervisor
        if self.yaw_sp is None:
            self.yaw_sp = yaw_from_quaternion(*quat)
        roll_off = pitch_off = 0.0
        if sup.calibrating and self.manoeuvre.shape != "multisine":
            ff = [0.0, 0.0, 0.0]
            axis, rate, angle = self.manoeuvre.setpoint(sup.calibration_time(self.t))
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
        memo = self._att_memo
        if ff is _ZERO3 and quat is memo[0] and q_sp is memo[1]:
            # the attitude arrives at 250 Hz (HIL_STATE_QUATERNION): between two, same inputs, same w_des
            return memo[2]
        rate_des = self.attitude_hold.update(quat, q_sp, ff)
        self._att_memo = (quat, q_sp, rate_des) if ff is _ZERO3 else _NO_MEMO
        return rate_des

    def _rate_control(self, dt: float, thrust: float, armed: bool, airborne: bool, speeds_meas):
        """Torque [Nm] (returned) from the rate controller; the adaptation runs while armed, above
        ARC_THR_MIN and airborne (or on the test stand), and feeds the monitors."""
        p, q, r = self.gyro
        rate_des = self.rate_des
        ctrl_kind = self.ctrl_kind
        gate = armed and thrust > self.thrust_min_adapt and (airborne or self.test_stand)
        self.adapt_gate = gate and ctrl_kind != 0   # the gate alone (the rate model learns while frozen)
        self.adapting = adapt = gate and ctrl_kind != 0 and not (self.monitor_mode == 2 and self.drift.frozen)
        rate_ctrl = self.rate_ctrl
        if ctrl_kind == 2:
            if speeds_meas is None:
                wrench = self.allocator.wrench(self._model_speeds())
            else:  # ESC_STATUS comes at 250 Hz: the wrench of a measurement once, not per sample
                wrench = self._meas_wrench
                if wrench is None:
                    wrench = self._meas_wrench = self.allocator.wrench(speeds_meas)
            rate_ctrl.observe_torque(wrench[0], wrench[1], wrench[2])
        torque = rate_ctrl.update(rate_des[0], rate_des[1], rate_des[2], p, q, r, dt, adapt)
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
                self._monitor(self.monitor_mode)
        elif self._mon_acc[4]:
            self._mon_acc = [0.0, 0.0, 0.0, 0.0, 0]  # adaptation gated off: the next period starts afresh
        if ctrl_kind == 0:
            torque = self.baseline.update(p, q, r, rate_des[0], rate_des[1], rate_des[2])
        if not armed:
            torque = _ZERO3
        self.torque = torque
        self.thrust = thrust
        return torque

    def _actuate(self, dt: float, torque, thrust: float, armed: bool) -> None:
        """Rotor speeds from allocation, motor-gain compensated and limited, the motor model's
        prediction, and the normalised controls (n_cmd,i / n_max)."""
        airframe = self.airframe
        lo, hi = airframe.min_speed, airframe.max_speed
        inv_max = 1.0 / hi
        if armed and thrust > 0.0:
            allocator = self.allocator
            speeds = allocator.allocate(torque[0], torque[1], torque[2], thrust)
            self.saturated = allocator.saturated
            motor_gain = self.motor_gain
            self.rotor_cmd = cmd = motor_gain.command(speeds, lo, hi, dt, self.motor_tau, self.controls, inv_max)
            if self.saturated or motor_gain.clipped:
                # the motors are asked for less than the torque: what they will deliver (the rates
                # fit regresses the rates on it; the commanded torque would read as a smaller J)
                w = allocator.wrench([k * c for k, c in zip(motor_gain.gains, cmd)])
                self.torque_applied = (w[0], w[1], w[2])
            else:
                self.torque_applied = torque
        else:
            self.torque_applied = _ZERO3
            cmd = [0.0] * self.n_rotors
            if armed:
                cmd = [lo if c < lo else hi if c > hi else c for c in cmd]
            self.motor_gain.predict(cmd, dt, self.motor_tau)
            self.rotor_cmd = cmd
            self.controls[:self.n_rotors] = [c * inv_max for c in cmd]

    def _feed_estimators(self, speeds_meas, armed: bool, airborne: bool) -> None:
        """What the rotors really deliver (ESC speeds, else the motor model's, sec. 7.2.1) into the
        applied thrust, the mass estimator (airborne; in hover form only while not accelerating),
        a running kn calibration and the motor time constant."""
        self._learn_motor_tau(speeds_meas, armed)
        if speeds_meas is None:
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
        quat, accel = self.quat, self.accel
        learn = airborne and armed
        if learn and mass.mode is _HOVER_MASS:
            learn = abs(vertical_accel(quat, accel)) < HOVER_ACCEL_GATE
        self.mass_learning = learning = mass.update_thrust(mass.kn * sum_sq, quat, accel, learn)
        if learning:
            self.mass_learned = True
            self._mass_check_countdown -= 1
            if self._mass_check_countdown <= 0:  # the first learnt sample, then every CHECK_EVERY
                self._mass_check_countdown = CHECK_EVERY
                self._check_mass()
        if self.kn_calibration is not None:
            self._kn_calibration_step(speeds_meas)

    # ================================================================= parts of the cycle
    def _learn_motor_tau(self, speeds_meas, armed: bool) -> None:
        """The motor time constant (docs/motor_lag.md): from each new ESC sample when the ESC
        speeds are current, else from the rates while excited (adapting, and calibrating or the
        excitation monitor's verdict); its fit every ESTIMATE_PERIOD_S, and with ARC_MOT_TAU < 0
        the law takes an identified T that differs by more than 5 %, never while calibrating."""
        learner = self.motor_tau_learner
        rate_model = self.rate_model_on
        if speeds_meas is not None:
            fresh = self.esc_fresh
            self.esc_fresh = False
            learner.esc_step(self.t, self.rotor_cmd, speeds_meas if fresh else None)
            if rate_model:
                # (identification, not adaptation: it learns through a monitor's freeze, which
                # otherwise starves it of the very data that would let the law out of it)
                learner.rates.update(self.gyro, self.torque_applied,
                                     self.adapt_gate and (self.supervisor.calibrating or True in self.excitation.excited),
                                     self._square_law_correction(), self.mrac.model_rate)
        else:  # (adapting implies armed)
            # (the instrument, free of the gyro noise: the rate the law asks the vehicle to follow)
            learner.rates.update(self.gyro, self.torque_applied,
                                 (self.adapt_gate if rate_model else self.adapting)
                                 and (self.supervisor.calibrating or True in self.excitation.excited),
                                 self._square_law_correction() if rate_model else _ZERO3, self.mrac.model_rate)
        if rate_model and self.t >= learner.next_rates_evaluation:
            self._apply_rate_model(learner.evaluate_rates(self.t, self.motor_tau))
        if self.t < learner.next_evaluation:
            return
        learner.evaluate(self.t, speeds_meas is not None, rate_model)
        if not self.motor_tau_auto:
            return
        tau = learner.proposal(self.motor_tau)
        if tau is None:
            return
        calibrating = self.supervisor.calibrating
        # Inside the manoeuvre only a large change is taken, and the manoeuvre starts again: what
        # the law learnt so far was filtered with the wrong actuator model (a T 5x off biases J by
        # 5-25 %); a small change waits for the manoeuvre's end.  With the rate model (ARC_EST = 1)
        # its least-squares data do not depend on the law's T (it refits them at the new one), so
        # every change is taken at once and only the first large one restarts the manoeuvre (the
        # axes excited so far may not determine J at the new T). On a restart its axes are handed
        # back to the gradient until the model trusts them at the new T: every axis is flown
        # again. Otherwise a held axis keeps its value until the model sets it at the new T: a T
        # under 25 % off moves J a few per cent, while the gradient on an axis whose doublets are
        # over only drifts (a 3.9 kg quad's roll, held at -1 %, ended +69 % in the yaw window).
        big = abs(tau - self.motor_tau) > RECALIBRATE_CHANGE * self.motor_tau
        if rate_model:
            restart = calibrating and big and self.calibration_restarts < 1
            if restart:
                self.mrac.set_held((False, False, False))
        else:
            restart = calibrating and big and self.calibration_restarts < RECALIBRATE_MAX
            if calibrating and not restart:
                return
        self.motor_tau = tau
        self.motor_tau_source = learner.source
        self.mrac.set_actuator_tau(tau)
        self.statustext(_INFO, f"ARC: motor T {1000.0 * tau:.0f} ms ({SOURCE_NAMES[learner.source]})")
        if restart:
            self.calibration_restarts += 1
            self.supervisor.start_calibration(self.t, self.supervisor.calibration_duration)
            self.statustext(_INFO, "ARC: calibration restarted with the new motor T")

    def _apply_rate_model(self, fits) -> None:
        """The least-squares rate model's trusted axes into the law (ARC_EST = 1): their J, D and b
        set, their gradient stopped (onboard/estimation/rate_model.py)."""
        axes = trusted_axes(fits, self.params["ARC_J_MIN"], self.params["ARC_J_MAX"])
        if not axes:
            return
        mrac = self.mrac
        est, held = list(mrac.estimate), list(mrac.held)
        damping, bias = list(mrac.damping), list(mrac.bias)
        for axis, inertia, d, b in axes:
            est[axis], damping[axis], bias[axis], held[axis] = inertia, d, b, True
        mrac.set_estimate(est)
        if mrac.damp_enabled:
            mrac.set_damping_estimate(damping, bias)
        mrac.set_held(held)
        self.excitation.vouch([axis for axis, *_ in axes])

    def _set_rate_model(self) -> None:
        """ARC_EST, ARC_CTRL changed: the rate model on or off; off hands every axis back to the
        law's gradient, from the values the model left."""
        self.rate_model_on = self._rate_model_wanted()
        if not self.rate_model_on:
            self.mrac.set_held((False, False, False))

    def _model_speeds(self):
        """Rotor speeds the motor model predicts for the commands (gain x unit-gain PT1)."""
        return [m * k for m, k in zip(self.motor_gain.model, self.motor_gain.gains)]

    def _square_law_correction(self):
        """What the motor model predicts beyond the linear lag of the torque command [N m]: the
        wrench of the modelled rotor speeds (lag and square law) minus the command lagged by the
        same PT1 (``ActuatorLagFromRates``'s square-law correction; zero for small swings)."""
        motor_gain = self.motor_gain
        w = self.allocator.wrench([m * k for m, k in zip(motor_gain.model, motor_gain.gains)])
        a = motor_gain.alpha
        lag = self._torque_lagged
        t = self.torque_applied
        lag[0] += a * (t[0] - lag[0])
        lag[1] += a * (t[1] - lag[1])
        lag[2] += a * (t[2] - lag[2])
        return (w[0] - lag[0], w[1] - lag[1], w[2] - lag[2])

    def _monitor(self, mode: int) -> None:
        """Excitation (sec. 5.2) and drift/bursting monitors, once per MONITOR_PERIOD_S (the samples
        since the last call are in ``_mon_acc``; the excitation monitor has accumulated them); mode
        ARC_MON: 1 warn, 2 also freeze the adaptation and restore the last converged estimate."""
        ctrl = self.rate_ctrl
        ref = ctrl.reference
        exc = self.excitation
        exc.suspended = mode == 2 and self.drift.frozen  # a frozen estimate has not converged
        exc.evaluate(ctrl.estimate)
        acc = self._mon_acc
        dt = acc[0]
        inv_n = 1.0 / acc[4]
        rms_x, rms_y, rms_z = math.sqrt(acc[1] * inv_n), math.sqrt(acc[2] * inv_n), math.sqrt(acc[3] * inv_n)
        self._mon_acc = [0.0, 0.0, 0.0, 0.0, 0]
        if mode == 0:
            return
        held = self.mrac.held
        drift = self.drift
        if mode == 2 and drift.frozen and drift.flags & FLAG_DRIFT and held[0] and held[1] and held[2] \
                and self.mrac.n_params == 3:
            # every moment is the rate model's now: the gradient the freeze stops has nothing left
            # to move, and a freeze kept to the end of the flight only hid its convergence (a
            # drawn quad tripped on yaw before its window and showed FROZEN for the last 19 s).
            # A drift trip only: it cannot recur on held moments (the drift rule skips them),
            # while a bursting one would trip again at once, a release and a trip every period
            drift.release()
            self.statustext(_NOTICE, "ARC: adaptation resumed: every axis set by the rate model")
        excited = self.excitation_hold.excited(self.t, ref.accel_x, ref.accel_y, ref.accel_z, exc.excited)
        tripped = drift.update(ctrl.estimate, rms_x, rms_y, rms_z, excited, exc.converged_estimate, dt, held)
        if self.drift.resumed and mode == 2:
            self.statustext(_NOTICE, "ARC: adaptation resumed: new excitation, tracking well")
        if tripped:
            e = ctrl.error
            self.monitor_trips += 1
            self.monitor_trip_t = self.t
            self.monitor_trip_error = math.sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2])
            restore = self.drift.restore_estimate
            if mode == 2 and restore is not None:
                ctrl.set_estimate(restore)
            action = "adaptation frozen, estimate restored" if mode == 2 else "warning only (ARC_MON=1)"
            self.statustext(_WARNING, f"ARC: {self.drift.reason}"[:50])
            self.statustext(_WARNING, f"ARC: {action}")
            if mode == 2:
                self.statustext(_WARNING, self.frozen_notice())

    def frozen_notice(self):
        """While the monitor holds adaptation frozen (ARC_MON 2): what it means and the way out, for
        the node to repeat; None otherwise."""
        if not (self.drift.frozen and int(self.params["ARC_MON"]) == 2):
            return None
        if self.inertia_flags() & 2:
            return "ARC: frozen on implausible inertia: calibrate"
        return "ARC: adaptation frozen; resumes on excitation"

    def inertia_flags(self) -> int:
        """ARC_INERTIA.flags (ARC_INERTIA_FLAG): 1 frozen by a monitor, 2 implausible, 4 zero, 8 stopped."""
        est = self.mrac.estimate
        flags = 1 if self.drift.frozen and int(self.params["ARC_MON"]) == 2 else 0
        if self.excitation.physical_mask(est) != 7:
            flags |= 2
        if est[0] == 0.0 and est[1] == 0.0 and est[2] == 0.0:
            flags |= 4
        if int(self.params["ARC_CTRL"]) == 0:
            flags |= 8
        return flags

    def _check_mass(self) -> None:
        """The plausibility check of the mass estimate (ch. 6, case II); what it reports, said once."""
        report = self.plausibility.check(self.mass, self.mass.kn * self.n_rotors * self.airframe.max_speed ** 2,
                                         self.t, self.params["MASS_INIT"])
        if report is not None:
            self.statustext(*report)

    def mass_for_control(self) -> float:
        """The mass the thrust feed-forward uses (fig. 6.1): the estimate while plausible, else the
        fallback: the last plausible estimate, else the lift-off thrust over g, else MASS_INIT."""
        pl = self.plausibility
        if self.mass_learned and pl.plausible:
            mass = self.mass.mass
            if 0.0 < mass < math.inf:
                return mass
        return pl.fallback

    mass_plausible = property(lambda self: self.plausibility.plausible)
    mass_fallback = property(lambda self: self.plausibility.fallback)
    liftoff_mass = property(lambda self: self.plausibility.liftoff_mass)   # lift-off thrust / g, or None

    # ================================================================= out
    def statustext(self, severity: Severity, text: str) -> None:
        self.outbox.append((severity, text))


# The projection's box for the learnt damping and bias (RateMRAC.set_damping_bounds): the damping
# torque at DAMPING_RATE_REF (rad/s) and the bias each at most this fraction of the axis's torque
# authority (sum_j |B_ij| f_max / 2: half the rotors at full thrust, half at none).
DAMPING_RATE_REF = 1.0
DAMPING_AUTHORITY_FRACTION = 0.25
BIAS_AUTHORITY_FRACTION = 0.2


def damping_bounds(allocator) -> tuple[list, list]:
    """(D_max, b_max) per axis (Nm s/rad, Nm) from the allocation's torque authority."""
    authority = [0.5 * allocator.f_max * sum(abs(v) for v in row) for row in allocator.effectiveness[:3]]
    return ([DAMPING_AUTHORITY_FRACTION * a / DAMPING_RATE_REF for a in authority],
            [BIAS_AUTHORITY_FRACTION * a for a in authority])


# The drift monitor's floor on an estimate's scale (DriftMonitor abs_floor: a moment near zero,
# before it is learnt, counts as this large): the inertia a vehicle of this torque authority would
# have at DRIFT_FLOOR_ACCEL rad/s^2 of angular acceleration authority, more than any multirotor
# flies (the Hummingbird has 255, the drawn fleet 110 to 660), so the floor stays below the true
# moments and scales with the vehicle (the Hummingbird keeps the 1.0e-3 kg m^2 it had as a
# constant; a 4 kg octocopter's 0.01 instead of tripping on a 5e-5 move of a 0.09 kg m^2 moment).
DRIFT_FLOOR_ACCEL = 1400.0


def drift_floor(allocator) -> float:
    """kg m^2: the largest per-axis torque authority over DRIFT_FLOOR_ACCEL."""
    return max(torque_authority(allocator)) / DRIFT_FLOOR_ACCEL


def _mass_mode(value) -> MassMode:
    """MASS_MODE: 0 general (eq. 6.7), 1 hover (eq. 6.9)."""
    return MassMode.HOVER if int(value) == 1 else MassMode.GENERAL


def _fmt(values) -> str:
    return "[" + ", ".join(f"{v:.4g}" for v in values) + "]"
