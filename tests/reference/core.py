"""The reference version of the onboard control cycle: what ``onboard.core.OnboardCore.on_sensor`` computes,
written the straightforward way, against which the fast code is checked (tests/test_core_equivalence.py).

``OnboardCore.on_sensor`` is written for speed: named phases with locals, per-sample parameters as
fields, the attitude hold once per attitude sample, the wrench and sum of squares once per ESC
measurement, allocation in one pass, motor-gain compensation, limits, motor model and controls in
one pass, the mass estimator's general mode written out, the excitation and drift monitors once
per ``MONITOR_PERIOD_S``.  ``ReferenceCore.on_sensor`` is the same cycle in one readable piece: the
parameters read from the table every sample, the straightforward forms of the pieces that were
written out (``allocate_thrusts`` through sqrt, ``quaternion_error`` and ``_clamp``, the mass
measurement then the RLS, the reference MRAC loops of test_bench_equivalence) and its monitors
every sample.  It shares the core's state and its slower parts (commands, the plausibility check,
the kn calibration step, --auto), which the cycle only calls.
"""
import math

from onboard.control.attitude_hold import _clamp, quaternion_error
from onboard.control.composite import CompositeMRAC
from onboard.core import HOVER_ACCEL_GATE, TEST_STAND_THRUST_FRACTION, OnboardCore
from onboard.estimation.excitation_monitor import EXCITATION_ACCEL, EXCITATION_HOLD_S
from onboard.estimation.mass_estimator import MassMode
from onboard.events import Severity
from onboard.modes import flight_modes as flight
from onboard.rotation import quaternion_from_euler, vertical_accel, yaw_from_quaternion
from test_bench_equivalence import reference_mrac_update


# ---------------------------------------------------------------- the straightforward pieces

def reference_attitude(hold, q, q_sp, rate_ff):
    ew, ex, ey, ez = quaternion_error(q, q_sp)
    s = 2.0 if ew >= 0.0 else -2.0
    kx, ky, kz = hold.k_att
    mx, my, mz = hold.max_rate
    fx, fy, fz = rate_ff
    return (_clamp(kx * s * ex + fx, -mx, mx), _clamp(ky * s * ey + fy, -my, my), _clamp(kz * s * ez + fz, -mz, mz))


def reference_altitude(hold, z_sp, z, vz, mass, tilt_cos, vz_ff=0.0, az_ff=0.0, dt=0.0):
    vz_sp = _clamp(hold.k_z * (z_sp - z) + vz_ff, -hold.max_climb_rate, hold.max_descent_rate)
    az_sp = _clamp(hold.k_vz * (vz_sp - vz) + az_ff, -hold.max_accel_up, hold.max_accel_down)
    hold.vz_sp = vz_sp
    hold.az_sp = az_sp
    c = tilt_cos if tilt_cos > hold.min_tilt_cosine else hold.min_tilt_cosine
    if dt > 0.0 and hold.k_i > 0.0:
        lim = hold.integral_limit
        hold.integral = _clamp(hold.integral + hold.k_i * (vz - vz_sp) / hold.g * dt, -lim, lim)
    thrust = mass * (hold.g - az_sp) * (1.0 + hold.integral) / c
    return _clamp(thrust, hold.thrust_min, hold.thrust_max)


def reference_mass_update(est, thrust, attitude, specific_force, airborne):
    if not airborne:
        return False
    sample = est.measurement(thrust, attitude, specific_force)
    if sample is None:
        return False
    y, phi = sample
    if not est.rls.update(phi, y):
        return False
    est.learn_time += est.dt
    est._win_time += est.dt
    if est._win_time >= est.drift_window:
        theta = est.rls.theta
        mass = 1.0 / theta if theta != 0.0 else math.inf
        if math.isfinite(mass) and mass != 0.0 and math.isfinite(est._win_mass):
            est.drift = abs(mass - est._win_mass) / (abs(mass) * est._win_time)
        else:
            est.drift = math.inf
        est._win_mass = mass
        est._win_time = 0.0
    return True


def reference_rate_update(ctrl, des_x, des_y, des_z, p, q, r, dt, adapt):
    if isinstance(ctrl, CompositeMRAC):
        return ctrl.update(des_x, des_y, des_z, p, q, r, dt, adapt)  # its MRAC step: the fast path (tested alone)
    ref = ctrl.reference
    w_ref = [ref.rate_x, ref.rate_y, ref.rate_z]
    w_m = w_ref if ctrl.actuator_tau <= 0.0 else list(ctrl.model_rate)  # what e is taken against
    out = reference_mrac_update(ctrl, des_x, des_y, des_z, p, q, r, dt, adapt)
    ctrl.ref_rate[:] = w_ref
    ctrl.error[:] = [p - w_m[0], q - w_m[1], r - w_m[2]]
    ctrl.torque[:] = out
    return out


class ReferenceCore(OnboardCore):
    def on_sensor(self, fields) -> None:
        """The control cycle written straightforwardly, in one piece (the monitors every sample)."""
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
        was_calibrating = sup.calibrating
        if self.autopilot is not None:
            self.autopilot.step(self, t)
        self.airborne = (not self.test_stand) and self.thrust > 0.0 and (
            self.altitude > 0.05 or (self.altitude > 0.02 and self.climb_rate > 0.1))
        sup.update(t, dt, self.altitude, on_ground=not self.airborne and sup.mode == flight.LANDING
                   and self.altitude < 0.08)
        if was_calibrating and not sup.calibrating:
            self.statustext(Severity.INFO, "ARC: calibration done")  # the values: ARC_INERTIA

        # ---- high level: w_des and collective thrust
        qw, qx, qy, qz = self.quat
        tilt_cos = 1.0 - 2.0 * (qx * qx + qy * qy)  # cos(phi) cos(theta) = R33
        if self.test_stand and sup.armed:
            rate_des = self.manoeuvre.rates(sup.calibration_time(t)) if sup.calibrating else (0.0, 0.0, 0.0)
            thrust = TEST_STAND_THRUST_FRACTION * self.max_thrust
        elif sup.mode in (flight.DISARMED, flight.IDLE):
            rate_des = (0.0, 0.0, 0.0)
            thrust = 0.0
            self.yaw_sp = None
            self.altitude_hold.reset()
        else:
            if self.yaw_sp is None:
                self.yaw_sp = yaw_from_quaternion(*self.quat)
            roll_off = pitch_off = 0.0
            ff = [0.0, 0.0, 0.0]
            if sup.calibrating and self.manoeuvre.shape != "multisine":
                axis, rate, angle = self.manoeuvre.setpoint(sup.calibration_time(t))
                if axis == 0:
                    roll_off, ff[0] = angle, rate
                elif axis == 1:
                    pitch_off, ff[1] = angle, rate
                elif axis == 2:
                    ff[2] = rate
                    self.yaw_sp += rate * dt
            key = (roll_off, pitch_off, self.yaw_sp)
            if key != self._q_sp_key:  # a hover holds one setpoint: the trigonometry once, not per sample
                self._q_sp_key = key
                self._q_sp = quaternion_from_euler(roll_off, pitch_off, self.yaw_sp)
            q_sp = self._q_sp
            rate_des = reference_attitude(self.attitude_hold, self.quat, q_sp, ff)
            on_ground = not self.airborne
            thrust = reference_altitude(self.altitude_hold, -sup.altitude_sp, -self.altitude, -self.climb_rate,
                                               self.mass_for_control(), tilt_cos, dt=0.0 if on_ground else dt)
            if sup.mode == flight.TAKEOFF and on_ground and not self.mass_learned:
                # The mass is not known on the ground: spool up gently until lift-off, then the
                # mass estimate (learning from the first airborne sample) takes over.
                self.spool = min(self.spool + 0.25 * self.max_thrust * dt, self.altitude_hold.thrust_max)
                thrust = self.spool
            elif self.spool > 0.0:
                # Lift-off: Newton on the thrust the rotors deliver (allocation's kn, measured speeds)
                # and the accelerometer's specific force, m = T / -f_z, measures the mass independently
                # of the mass estimator (and of a wrong kn in it): the fallback until an estimate is plausible.
                pl = self.plausibility
                pl.liftoff_mass = self.thrust_applied / max(-self.accel[2], 1.0)
                if not self.mass_learned or not pl.plausible:
                    pl.fallback = pl.liftoff_mass
                self.spool = 0.0
            if sup.mode == flight.LANDING and self.altitude < 0.08 and self.climb_rate > -0.05:
                thrust = min(thrust, 0.3 * self.max_thrust)
        self.rate_des = rate_des

        # ---- rate controller
        armed = sup.armed
        ctrl_kind = int(self.params["ARC_CTRL"])
        monitor = int(self.params["ARC_MON"])
        gate = armed and thrust > self.params["ARC_THR_MIN"] and (self.airborne or self.test_stand)
        self.adapt_gate = gate and ctrl_kind != 0
        self.adapting = adapt = gate and ctrl_kind != 0 and not (monitor == 2 and self.drift.frozen)
        speeds_meas = self.rotor_meas if (self.rotor_meas is not None and t - self.rotor_meas_t < 0.05) else None
        if ctrl_kind == 2:
            speeds = speeds_meas if speeds_meas is not None else self._model_speeds()
            self.rate_ctrl.observe_torque(*self.allocator.wrench(speeds)[:3])
        rate_ctrl = self.rate_ctrl
        mrac_torque = reference_rate_update(rate_ctrl, rate_des[0], rate_des[1], rate_des[2], p, q, r, dt, adapt)
        if gate and ctrl_kind != 0:
            self._reference_monitor(dt, monitor)
        if ctrl_kind == 0:
            torque = self.baseline.update(p, q, r, rate_des[0], rate_des[1], rate_des[2])
        else:
            torque = mrac_torque
        if not armed:
            torque = (0.0, 0.0, 0.0)
        self.torque = torque
        self.thrust = thrust

        # ---- allocation and motors
        if armed and thrust > 0.0:
            speeds = [math.sqrt(f / self.allocator.kn) if f > 0.0 else 0.0
                      for f in self.allocator.allocate_thrusts(torque[0], torque[1], torque[2], thrust)]
            self.saturated = self.allocator.saturated
            cmd = self.motor_gain.compensate(speeds)
        else:
            speeds = [0.0] * self.n_rotors
            cmd = speeds
        lo, hi = self.airframe.min_speed, self.airframe.max_speed
        unclamped = cmd
        cmd = [lo if c < lo else hi if c > hi else c for c in cmd] if armed else cmd
        self.rotor_cmd = cmd
        # the torque the motors are asked for: the command's unless a limit changed it
        if not (armed and thrust > 0.0):
            self.torque_applied = (0.0, 0.0, 0.0)
        elif self.saturated or cmd != unclamped or any(c >= self.motor_gain.max_command for c in cmd):
            w = self.allocator.wrench([k * c for k, c in zip(self.motor_gain.gains, cmd)])
            self.torque_applied = (w[0], w[1], w[2])
        else:
            self.torque_applied = torque
        self.motor_gain.predict(cmd, dt, self.motor_tau)  # ARC_MOT_TAU, or the learnt T when it is < 0
        inv_max = 1.0 / hi
        self.controls[:self.n_rotors] = [c * inv_max for c in cmd]

        # ---- estimators fed by what the motors really do
        self._learn_motor_tau(speeds_meas, armed)  # the motor time constant (the learner is tested alone)
        if speeds_meas is None:  # no ESC telemetry: the commanded speeds through the motor model (7.2.1)
            speeds_meas = self._model_speeds()
        sum_sq = 0.0
        for n in speeds_meas:
            sum_sq += n * n
        self.thrust_applied = self.kn * sum_sq
        learn = self.airborne and armed
        if learn and self.mass.mode is MassMode.HOVER:
            learn = abs(vertical_accel(self.quat, self.accel)) < HOVER_ACCEL_GATE
        self.mass_learning = reference_mass_update(self.mass, self.mass.kn * sum_sq, self.quat, self.accel, learn)
        if self.mass_learning:
            self.mass_learned = True
            self._mass_check_countdown -= 1
            if self._mass_check_countdown <= 0:  # the first learnt sample, then every 20
                self._mass_check_countdown = 20
                self._check_mass()
        if self.kn_calibration is not None:
            self._kn_calibration_step(speeds_meas)

    def _reference_monitor(self, dt: float, mode: int) -> None:
        """Excitation (sec. 5.2) and drift/bursting monitors; mode ARC_MON: 1 warn, 2 also freeze
        the adaptation and restore the last converged estimate."""
        ctrl = self.rate_ctrl
        ref = ctrl.reference
        rr = ctrl.ref_rate
        exc = self.excitation
        exc.update(rr[0], rr[1], rr[2], ref.accel_x, ref.accel_y, ref.accel_z, ctrl.estimate, dt)
        if mode == 0:
            return
        # "Excited" for the drift check: the windowed PE measure, or a reference acceleration on the
        # axis within the last EXCITATION_HOLD_S (the windowed measure lags the start of a manoeuvre,
        # while the estimate starts learning at once).
        t = self.t
        until = self.excitation_hold.until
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
        if self.drift.update(ctrl.estimate, e[0], e[1], e[2], excited, exc.converged_estimate, dt, self.mrac.held):
            self.monitor_trips += 1
            self.monitor_trip_t = self.t
            self.monitor_trip_error = math.sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2])
            restore = self.drift.restore_estimate
            if mode == 2 and restore is not None:
                ctrl.set_estimate(restore)
            action = "adaptation frozen, estimate restored" if mode == 2 else "warning only (ARC_MON=1)"
            self.statustext(Severity.WARNING, f"ARC: {self.drift.reason}"[:50])
            self.statustext(Severity.WARNING, f"ARC: {action}")
