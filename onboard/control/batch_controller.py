"""Many onboard controllers at once: ``OnboardCore``'s test-stand cycle vectorised over numpy arrays (N, ...).

For batch sweeps (``harness.sweep``): N copies of the rate controller of ``onboard.core`` on the
thesis's test stand (cases I-III: fixed collective thrust, the calibration manoeuvre of
``onboard.modes.calibration_manoeuvre``, ``--auto`` arming at 0.5 s), each with its own gains and modification
settings, stepped together on (3, N) gyro arrays.  Per sample, as ``OnboardCore.on_sensor``:

    reference model (exact first-order, onboard.control.reference_model)
    -> MRAC with the actuator-aware reference and filtered regressor (onboard.control.mrac, eq. 5.19-5.21)
    -> adaptation eq. 5.20 gated on thrust (sec. 5.4), through the modification of ARC_MOD
       (onboard.control.modifications: none, dead-zone hard or smooth, sigma, e-modification)
    -> allocation with thrust priority and torque scaling (onboard.control.allocation)
    -> motor-gain compensation and the unit-gain motor model, gains learnt from ESC_STATUS
       (onboard.control.motor_gain) -> controls = n_cmd / n_max

Every formula is the scalar module's, operation for operation and in the same order, and the
transcendental coefficients (exp of the poles) are computed with ``math`` as the scalar code does,
so a batch of one follows ``OnboardCore`` to rounding (tests: within 1e-9 over 10 s); the
flight-mode logic that is the same for every vehicle of a batch (arming, manoeuvre time, dt) is
run once, with the scalar ``onboard.modes.flight_modes`` and ``onboard.modes.calibration_manoeuvre`` objects themselves.

Parameters are the ARC_* names of ``protocol.params``; each may be a scalar or an (N,) array
(ARC_PARAMS, ARC_MOD and ARC_CTRL must be the same for the whole batch).  Not vectorised (yet):
in-flight modes (attitude/altitude hold, mass RLS), the projection modification (ARC_MOD 4),
composite adaptation (ARC_CTRL 2) and the drift monitor's freeze (ARC_MON 2; with ARC_MON 0 or 1
the core's excitation and drift monitors only observe, so the control is the same).

Pure: no I/O, no clock; numpy only.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from onboard.estimation.motor_tau import MOTOR_TAU_PRIOR
from onboard.modes import flight_modes as flight
from onboard.control.allocation import Allocator
from onboard.modes.calibration_manoeuvre import TEST_STAND
from onboard.control.modifications import MOD_DEADZONE, MOD_EMOD, MOD_NONE, MOD_SIGMA

__all__ = ["BatchTestStandController", "TEST_STAND_THRUST_FRACTION"]

TEST_STAND_THRUST_FRACTION = 0.4   # as onboard.core
RPM_TO_RAD_S = 2.0 * math.pi / 60.0
AUTO_ARM_TIME = 0.5                # s, OnboardCore._auto_pilot


def _vec(value, n: int, name: str) -> np.ndarray:
    v = np.asarray(value, dtype=float)
    if v.ndim == 0:
        return np.full(n, float(v))
    if v.shape != (n,):
        raise ValueError(f"{name} must be a scalar or have shape ({n},), got {v.shape}")
    return v.astype(float)


def _uniform(value, name: str) -> int:
    v = np.asarray(value)
    if v.ndim and not np.all(v == v.flat[0]):
        raise ValueError(f"{name} must be the same for the whole batch")
    return int(v.flat[0]) if v.ndim else int(v)


class BatchTestStandController:
    """N test-stand controllers; ``on_esc`` and ``on_sensor`` as ``OnboardCore``'s, on arrays."""

    def __init__(self, airframe, params: dict, n: int, *, manoeuvre=TEST_STAND, smooth_deadzone: bool = False,
                 auto: bool = True) -> None:
        self.n = n = int(n)
        self.params = params
        self.airframe = airframe
        self.n_rotors = airframe.n_rotors
        p = params
        kn_override = float(np.asarray(p.get("ARC_KN", 0.0)).flat[0])
        kn = kn_override if kn_override > 0.0 else airframe.kn
        self.allocator = alloc = Allocator(dataclasses.replace(airframe, kn=kn))
        if alloc._t_lo > alloc._t_hi:
            raise ValueError("airframe without a torque-free collective: not supported in batch")
        self.kn = alloc.kn
        self.max_thrust = alloc.max_thrust
        rows = np.array(alloc._rows)                  # (R, 4): dL, dM, dN, c per rotor (B^+)
        self._alloc_d = np.ascontiguousarray(rows[:, :3])
        self._alloc_c = rows[:, 3:4].copy()
        self.n_params = _uniform(p.get("ARC_PARAMS", 3), "ARC_PARAMS")
        if self.n_params not in (3, 6):
            raise ValueError("ARC_PARAMS must be 3 or 6")
        self.ctrl = _uniform(p.get("ARC_CTRL", 1), "ARC_CTRL")
        if self.ctrl not in (0, 1):
            raise NotImplementedError("batch: ARC_CTRL 0 (P) and 1 (MRAC) only")
        self.mod = _uniform(p.get("ARC_MOD", 0), "ARC_MOD")
        if self.mod not in (MOD_NONE, MOD_DEADZONE, MOD_SIGMA, MOD_EMOD):
            raise NotImplementedError("batch: ARC_MOD 0..3 (the projection is not vectorised)")
        self.smooth = bool(smooth_deadzone)
        if _uniform(p.get("ARC_EST", 0), "ARC_EST") != 0:
            raise NotImplementedError("batch: ARC_EST 0 only (the least-squares rate model is not vectorised)")
        if _uniform(p.get("ARC_MON", 0), "ARC_MON") == 2:
            raise NotImplementedError("batch: ARC_MON 2 (freeze on drift) is not vectorised; 0 and 1 only observe")
        self.k_gain = _vec(p["ARC_K"], n, "ARC_K")
        self.gamma = _vec(p["ARC_GAMMA"], n, "ARC_GAMMA")
        self.ref_tau = _vec(p["ARC_REF_TAU"], n, "ARC_REF_TAU")
        # ARC_MOT_TAU < 0 (learn it): the batch does not learn T, it keeps the prior the core starts from
        act_tau = _vec(p["ARC_MOT_TAU"], n, "ARC_MOT_TAU")
        self.act_tau = np.where(act_tau < 0.0, MOTOR_TAU_PRIOR, act_tau)
        self.thr_min = _vec(p["ARC_THR_MIN"], n, "ARC_THR_MIN")
        self.p_rate = _vec(p.get("ARC_P_RATE", 0.05), n, "ARC_P_RATE")
        self.dz = _vec(p.get("ARC_DZ", 0.05), n, "ARC_DZ")
        self.sigma = _vec(p.get("ARC_SIGMA", 0.0), n, "ARC_SIGMA")
        init = [_vec(p.get(name, 0.0), n, name) for name in ("ARC_JXX_INIT", "ARC_JYY_INIT", "ARC_JZZ_INIT")]
        self.estimate = np.zeros((self.n_params, n))
        self.estimate[:3] = init
        self.nominal = np.zeros((self.n_params, n))  # J0 of the sigma / e-modification (zero, as the default)

        self.supervisor = flight.FlightSupervisor(test_stand=True)
        self.manoeuvre = manoeuvre
        self.auto_stage = 0 if auto else -1
        self.t_us = None
        self.t = 0.0
        self._dt = -1.0
        self.thrust = np.zeros(n)
        self.controls = np.zeros((self.n_rotors, n))
        self.adapting = np.zeros(n, dtype=bool)
        self.saturated = np.zeros(n, dtype=bool)
        # motor gain estimator (onboard.control.motor_gain defaults)
        self.mg_max = float(airframe.max_speed)
        self.mg_threshold = 0.1 * self.mg_max
        self.mg_forget = 2.0
        prior = (0.1 * self.mg_max) ** 2
        self.mg_model = np.zeros((self.n_rotors, n))
        self.mg_gains = np.ones((self.n_rotors, n))
        self.mg_snm = np.full((self.n_rotors, n), prior)
        self.mg_smm = np.full((self.n_rotors, n), prior)
        self.mg_elapsed = 0.0
        self.rotor_meas = None
        self.rotor_meas_t = -1.0
        self.reset_tracking()

    # ------------------------------------------------------------------ state
    def reset_tracking(self) -> None:
        """RateMRAC.reset_tracking: reference, model rate, filter states to zero (not the estimate)."""
        n = self.n
        self.ref_rate = np.zeros((3, n))      # the reference model's state w_ref
        self.ref_accel = np.zeros((3, n))
        self.model_rate = np.zeros((3, n))    # w_m = G w_ref
        self.error = np.zeros((3, n))
        self.torque = np.zeros((3, n))
        self.f_filtered = np.zeros((3 * self.n_params, n))
        self._f = np.empty((3 * self.n_params, n))

    def _coefficients(self, dt: float) -> None:
        """The poles' discrete coefficients for this dt, with math.exp as the scalar modules."""
        self._dt = dt
        self.ref_alpha = np.array([1.0 - math.exp(-dt / float(t)) for t in self.ref_tau])
        self.ref_gain = self.ref_alpha / dt
        self.act_alpha = np.array([1.0 if float(t) <= 0.0 else 1.0 - math.exp(-dt / float(t)) for t in self.act_tau])
        self.act_lagged = self.act_alpha < 1.0
        self.act_lead = np.array([dt - float(t) * float(b) for t, b in zip(self.act_tau, self.act_alpha)])
        self.all_lagged = bool(self.act_lagged.all())
        self.mg_a = np.array([1.0 - math.exp(-dt / float(t)) if float(t) > 0.0 else 1.0 for t in self.act_tau])
        if self.mod == MOD_SIGMA:
            self.sigma_decay = np.array([[math.exp(-float(s) * float(g) * dt) for s, g in zip(self.sigma, self.gamma)]])

    # ------------------------------------------------------------------ vehicle messages
    def on_esc(self, rpm, time_usec: int) -> None:
        """ESC_STATUS of every rotor (R, N) in RPM at ``time_usec``: OnboardCore.on_esc + MotorGainEstimator.update."""
        self.rotor_meas = np.abs(np.asarray(rpm, dtype=float)) * RPM_TO_RAD_S
        self.rotor_meas_t = time_usec * 1e-6
        elapsed = self.mg_elapsed
        self.mg_elapsed = 0.0
        beta = math.exp(-elapsed / self.mg_forget)
        m = self.mg_model
        nm = self.rotor_meas
        learn = (m > self.mg_threshold) & np.isfinite(nm)
        snm = np.where(learn, beta * self.mg_snm + nm * m, self.mg_snm)
        smm = np.where(learn, beta * self.mg_smm + m * m, self.mg_smm)
        self.mg_snm, self.mg_smm = snm, smm
        k = snm / smm
        self.mg_gains = np.where(learn, np.minimum(np.maximum(k, 0.5), 1.5), self.mg_gains)

    # ------------------------------------------------------------------ one cycle
    def on_sensor(self, t_us: int, gyro) -> np.ndarray:
        """One control cycle for every vehicle: gyro (3, N) rad/s at ``t_us``; returns controls (R, N)."""
        if self.t_us is None or t_us <= self.t_us:
            dt = 0.001 if self.t_us is None else 0.0
        else:
            dt = (t_us - self.t_us) * 1e-6
        self.t_us = t_us
        self.t = t = t_us * 1e-6
        if dt <= 0.0:
            return self.controls
        dt = min(dt, 0.02)
        if dt != self._dt:
            self._coefficients(dt)
        gyro = np.asarray(gyro, dtype=float)
        p, q, r = gyro[0], gyro[1], gyro[2]
        # (A vehicle whose gyro reads NaN/inf has diverged: the driver flags it; the scalar core would
        # skip the sample, here its arrays just carry the NaN, which never reaches another vehicle.)

        sup = self.supervisor
        if self.auto_stage == 0 and t >= AUTO_ARM_TIME:
            sup.arm(True, on_ground=True)
            self.reset_tracking()
            sup.start_calibration(t, self.manoeuvre.duration)
            self.auto_stage = 3
        sup.update(t, dt, 0.0, on_ground=False)
        armed = sup.armed
        if armed:
            rate_des = [0.0, 0.0, 0.0]
            if sup.calibrating:
                axis, rate, _angle = self.manoeuvre.setpoint(sup.calibration_time(t))
                if axis >= 0:
                    rate_des[axis] = rate
            thrust = TEST_STAND_THRUST_FRACTION * self.max_thrust
        else:
            rate_des = [0.0, 0.0, 0.0]
            thrust = 0.0
        if armed and self.ctrl == 1:
            adapt = thrust > self.thr_min
            adapt = True if adapt.all() else adapt
        else:
            adapt = None
        torque = self._mrac(rate_des, gyro, dt, adapt)
        if self.ctrl == 0:
            kp = self.p_rate
            torque = np.array([-kp * (p - rate_des[0]), -kp * (q - rate_des[1]), -kp * (r - rate_des[2])])
        if not armed:
            torque = np.zeros((3, self.n))
        self.torque = torque
        self.thrust = thrust

        if armed and thrust > 0.0:
            speeds = self._allocate(torque, thrust)
            cmd = np.minimum(speeds / self.mg_gains, self.mg_max)   # MotorGainEstimator.compensate
            lo, hi = self.airframe.min_speed, self.airframe.max_speed
            cmd = np.minimum(np.maximum(cmd, lo), hi)
        else:
            cmd = np.zeros((self.n_rotors, self.n))
        hi = self.airframe.max_speed
        # MotorGainEstimator.predict with the command sent for the next dt
        self.mg_model += self.mg_a * (cmd - self.mg_model)
        self.mg_elapsed += dt
        self.controls = cmd * (1.0 / hi)
        return self.controls

    def _mrac(self, des, gyro, dt, adapt):
        """RateMRAC.update for every vehicle (adapt: None = frozen, else an (N,) mask).

        F (eq. 5.19) is held as a (3 n_params, N) array, row-major as RateMRAC's tuple, so the
        actuator filter and the adaptation sums are a few operations on whole arrays (the same
        operations per element, in the same order, as the scalar loops).
        """
        n = self.n_params
        p, q, r = gyro
        wr = self.ref_rate
        e_ref = np.array(des)[:, None] - wr           # w_des - w_ref
        acc = e_ref * self.ref_gain                    # w_ref_dot, the mean over the step
        self.ref_rate = wr + e_ref * self.ref_alpha
        ax, ay, az = acc
        f = self._f
        if n == 3:
            f[0] = ax
            np.multiply(-r, q, out=f[1])
            np.multiply(q, r, out=f[2])
            np.multiply(r, p, out=f[3])
            f[4] = ay
            np.multiply(-p, r, out=f[5])
            np.multiply(-q, p, out=f[6])
            np.multiply(p, q, out=f[7])
            f[8] = az
        else:
            rows = (ax, -r * q, q * r, q * q - r * r, q * p + az, -r * p + ay,
                    r * p, ay, -p * r, -p * q + az, r * r - p * p, r * q + ax,
                    -q * p, p * q, az, p * r + ay, -q * r + ax, p * p - q * q)
            for i, row in enumerate(rows):
                f[i] = row
        beta = self.act_alpha
        wm = self.model_rate
        if self.all_lagged:
            ff = self.f_filtered
            ff += (f - ff) * beta
            wm_now = wm
        elif not self.act_lagged.any():
            ff = f
            wm_now = wr
        else:
            lag = self.act_lagged
            self.f_filtered = np.where(lag, self.f_filtered + (f - self.f_filtered) * beta, self.f_filtered)
            ff = np.where(lag, self.f_filtered, f)
            wm_now = np.where(lag, wm, wr)
        err = gyro - wm_now
        self.error = err
        ex, ey, ez = err
        j = self.estimate
        tau = -self.k_gain * err                       # -K e
        for c in range(n):                             # + F J_hat, column by column (eq. 5.21)
            tau += f[c::n] * j[c]
        if adapt is not None:
            # J_hat' = -Gamma F_f^T e (eq. 5.20), forward Euler
            step = -self.gamma * (ff[0:n] * ex + ff[n:2 * n] * ey + ff[2 * n:3 * n] * ez) * dt
            new = self._modify(j, step, ex, ey, ez, dt)
            self.estimate = new if adapt is True else np.where(adapt, new, j)
        # advance the actuator-model reference to the next sample, exactly (RateMRAC: the reference
        # rises linearly over the step, so w_m gains beta (w_ref - w_m) + a (dt - tau_m beta))
        lead = self.act_lead
        if self.all_lagged:
            wm += (wr - wm) * beta + acc * lead
        elif self.act_lagged.any():
            self.model_rate = np.where(self.act_lagged, wm + (wr - wm) * beta + acc * lead, wr)
        else:
            self.model_rate = wr
        return tau

    def _modify(self, j, step, ex, ey, ez, dt):
        """The ARC_MOD modification of onboard.control.modifications, per vehicle (J_hat + step for none)."""
        mod = self.mod
        if mod == MOD_NONE:
            return j + step
        if mod == MOD_DEADZONE:
            w = self.dz
            norm = np.sqrt(ex * ex + ey * ey + ez * ez)
            if self.smooth:
                with np.errstate(divide="ignore", invalid="ignore"):
                    s = (norm - w) / w
                s = np.where(s <= 0.0, 0.0, np.where(s >= 1.0, 1.0, s))
                s = np.where(w > 0.0, s, np.where(norm < w, 0.0, 1.0))
            else:
                s = np.where(norm < w, 0.0, 1.0)
            return np.where(s == 0.0, j, np.where(s == 1.0, j + step, j + s * step))
        if mod == MOD_SIGMA:
            j0 = self.nominal
            return j0 + (j - j0) * self.sigma_decay + step
        # e-modification
        rate = self.sigma * np.sqrt(ex * ex + ey * ey + ez * ez)
        kk = -rate * dt
        j0 = self.nominal
        leaked = j0 + (j - j0) * np.exp(kk * self.gamma) + step
        return np.where(rate == 0.0, j + step, leaked)

    def _allocate(self, torque, T: float):
        """Allocator.allocate (thrust priority, torque scaled by the largest feasible alpha), per vehicle.

        Written on (R, N) arrays: delta = D tau for every rotor at once (a matrix product), and
        alpha = min(1, min_i room_i / |delta_i|), which is what the scalar loop's sequence of
        "if room < alpha |d|: alpha = room / |d|" computes (up to the rounding of that comparison,
        one ulp of alpha at a saturation boundary).  The collective T is the same for the batch (the
        test stand's), so f0 = c T and the rooms to the rotor limits are per-rotor constants.
        """
        alloc = self.allocator
        f_min, f_max = alloc.f_min, alloc.f_max
        if not np.isfinite(torque).all():
            torque = np.where(np.isfinite(torque), torque, 0.0)  # a bad torque component becomes 0
        shifted = T < alloc._t_lo or T > alloc._t_hi
        if shifted:
            T = alloc._t_lo if T < alloc._t_lo else alloc._t_hi
        f0 = self._alloc_c * T                        # (R, 1)
        delta = self._alloc_d @ torque                # (R, N)
        room = np.where(delta > 0.0, f_max - f0, f0 - f_min)
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = room / np.abs(delta)              # inf where delta = 0: never the limit
        alpha = np.minimum(ratio.min(axis=0), 1.0)
        alpha = np.maximum(alpha, 0.0)
        self.saturated = shifted | (alpha < 1.0)
        f = np.minimum(np.maximum(f0 + alpha * delta, f_min), f_max)
        return np.sqrt(f / alloc.kn)                  # f >= f_min >= 0
