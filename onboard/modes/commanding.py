"""What the GCS (or ``--auto``) can ask of the onboard core: arm, take off, land, calibrate, reset.

``Commanding`` is the part of ``OnboardCore`` whose plain methods answer with a ``Verdict``
(accepted, or refused with a reason; a temporary refusal; in progress).  It knows no protocol:
``onboard.node.commands`` maps MAVLink's commands to these methods and the verdicts to MAV_RESULT.
"""

from __future__ import annotations

import math

from onboard.estimation.kn_calibration import KnCalibration, mass_problem
from onboard.events import Severity
from onboard.modes import flight_modes as flight
from onboard.modes.flight_modes import Verdict
from onboard.rotation import tilt_cosine_unit

_isfinite = math.isfinite


class Commanding:
    """Mixin of ``OnboardCore``: its commands."""

    def arm(self, on: bool) -> Verdict:
        verdict = self.supervisor.arm(on, on_ground=not self.airborne)
        if verdict.accepted and self.supervisor.mode == flight.IDLE:
            self.mrac.reset_tracking()
            self.yaw_sp = None
        return verdict

    def takeoff(self, altitude: float | None = None) -> Verdict:
        """Take off to ``altitude`` m (None: the default take-off altitude)."""
        return self.supervisor.takeoff(self.takeoff_altitude if altitude is None else altitude, self.altitude)

    def land(self) -> Verdict:
        return self.supervisor.land()

    def start_calibration(self) -> Verdict:
        """Start the calibration manoeuvre: accepted, in progress until ``calibration_progress`` is 100."""
        duration = math.inf if self.manoeuvre.repeat else self.manoeuvre.duration
        verdict = self.supervisor.start_calibration(self.t, duration)
        if not verdict.accepted:
            return verdict
        self.drift.release()  # new excitation: let the law learn again
        return Verdict(True, "ARC: calibration manoeuvre started", in_progress=True)

    def stop_calibration(self) -> Verdict:
        return self.supervisor.stop_calibration()

    def calibration_progress(self) -> int:
        sup = self.supervisor
        if not sup.calibrating:
            return 100 if sup.calibrations_done else 0
        return int(100 * self.manoeuvre.progress(sup.calibration_time(self.t)))

    def reset_estimates(self, mask: int) -> Verdict:
        """Reset estimates: bit 0 inertia, 1 mass, 2 motor gains and the learnt motor time constant (0: all)."""
        mask = mask or 7
        p = self.params
        if mask & 1:
            init = [p["ARC_JXX_INIT"], p["ARC_JYY_INIT"], p["ARC_JZZ_INIT"]] + [0.0] * (self.mrac.n_params - 3)
            self.rate_ctrl.set_estimate(init)
            self.mrac.set_damping_estimate((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
            self.mrac.set_held((False, False, False))   # the rate model learns again from nothing
            self.motor_tau_learner.forget_rates()
            self.drift.release()
            self.excitation.reset()
        if mask & 2:
            self.mass.reset(p["MASS_INIT"], p["MASS_P0"])
            self.mass_learned = False
            self.plausibility.reset(p["MASS_INIT"])
        if mask & 4:
            self.motor_gain.reset()
            self.motor_tau_learner.reset()
            if self.motor_tau_auto:
                self.motor_tau = self.motor_tau_learner.best
                self.motor_tau_source = 0
                self.mrac.set_actuator_tau(self.motor_tau)
        return Verdict(True, "ARC: estimates reset")

    def set_controller(self, kind: float) -> Verdict:
        """ARC_CTRL: 0 P, 1 MRAC, 2 composite; refused for now while the rotors saturate."""
        if not (_isfinite(kind) and kind in (0.0, 1.0, 2.0)):
            return Verdict(False, f"controller must be 0, 1 or 2, got {kind}")
        if self.saturated:
            return Verdict(False, "controller switch refused: rotors saturated", temporary=True)
        self.apply_param("ARC_CTRL", int(kind))
        return Verdict(True)

    def start_kn_calibration(self, mass: float, duration: float, apply: bool) -> Verdict:
        """kn calibration (eq. 6.13) in a steady hover with the known ``mass`` [kg] for ``duration`` s;
        ``apply``: store the result as ARC_KN."""
        problem = mass_problem(mass)
        if problem is not None:
            return Verdict(False, problem)
        if self.supervisor.mode != flight.HOVER or self.supervisor.calibrating:
            return Verdict(False, "kn calibration refused: needs a steady hover")
        self.kn_calibration = KnCalibration(mass, self.t, duration, apply)
        return Verdict(True, f"ARC: kn calibration started ({mass:.3f} kg)")

    def _kn_calibration_step(self, speeds) -> None:
        """One sample of the running kn calibration; at its end the result, stored as ARC_KN if asked."""
        cal = self.kn_calibration
        quat = self.quat
        cal.add(tilt_cosine_unit(quat[1], quat[2]), speeds)
        if not cal.finished(self.t):
            return
        self.kn_calibration = None
        kn = cal.result()
        if kn is None:
            self.statustext(Severity.WARNING, "ARC: kn calibration failed: no rotor speeds")
            return
        self.kn_estimate = kn
        self.statustext(Severity.INFO, f"ARC: kn = {kn:.4g} N/(rad/s)^2 (eq. 6.13)")
        if cal.apply:
            self.apply_param("ARC_KN", kn)  # params is the parameter server's table: it persists
