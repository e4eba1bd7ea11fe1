"""Flight modes of the onboard process: arming, take-off, hover, calibration, landing.

A small pure state machine.  Commands (from the GCS or ``--auto``) ask for transitions and get a
verdict back (``Verdict``: accepted, or refused with a reason for COMMAND_ACK/STATUSTEXT); ``update`` advances
the altitude setpoint ramp and the mode from the vehicle's state.  No clock: time is the vehicle
link's ``time_usec`` in seconds.

    DISARMED --arm--> IDLE --takeoff--> TAKEOFF --reached--> HOVER --land--> LANDING --touchdown--> IDLE
                                                   HOVER + calibrate: the calibration manoeuvre runs
"""

from __future__ import annotations

from dataclasses import dataclass

DISARMED, IDLE, TAKEOFF, HOVER, LANDING = "DISARMED", "IDLE", "TAKEOFF", "HOVER", "LANDING"
# HEARTBEAT.custom_mode values (our own numbering, documented in the README).
MODE_NUMBER = {DISARMED: 0, IDLE: 1, TAKEOFF: 2, HOVER: 3, LANDING: 4}


@dataclass
class Verdict:
    """The answer to a command: accepted or refused, with a text (a refusal's reason, or what an
    accepted command started).  ``temporary``: a refusal that may pass when retried (the node
    answers MAV_RESULT_TEMPORARILY_REJECTED); ``in_progress``: accepted and still running, progress
    and the final answer follow (MAV_RESULT_IN_PROGRESS)."""

    accepted: bool
    reason: str = ""
    temporary: bool = False
    in_progress: bool = False


class FlightSupervisor:
    """Mode logic and the altitude setpoint (m above the start point, up positive)."""

    climb_rate = 0.8        # m/s, take-off ramp of the altitude setpoint
    descent_rate = 0.5      # m/s, landing ramp
    reached_margin = 0.1    # m: take-off is done within this of the target
    touchdown_alt = 0.05    # m

    def __init__(self, test_stand: bool = False) -> None:
        self.test_stand = test_stand
        self.mode = DISARMED
        self.altitude_sp = 0.0
        self.takeoff_target = 0.0
        self.calibrating = False
        self.calibration_start = 0.0
        self.calibration_duration = 0.0
        self.calibrations_done = 0

    @property
    def armed(self) -> bool:
        return self.mode != DISARMED

    @property
    def flying(self) -> bool:
        return self.mode in (TAKEOFF, HOVER, LANDING)

    # ---------------------------------------------------------------- commands
    def arm(self, arm: bool, on_ground: bool) -> Verdict:
        if arm:
            if self.mode != DISARMED:
                return Verdict(True)
            self.mode = IDLE
            self.altitude_sp = 0.0
            return Verdict(True)
        if self.mode == DISARMED:
            return Verdict(True)
        if not on_ground and not self.test_stand:
            return Verdict(False, "disarm refused: vehicle is in the air, land first")
        self.mode = DISARMED
        self.calibrating = False
        return Verdict(True)

    def takeoff(self, altitude: float, current_alt: float) -> Verdict:
        if not altitude > 0.0 or altitude > 100.0:
            return Verdict(False, f"take-off altitude must be within 0..100 m, got {altitude}")
        if self.test_stand:
            return Verdict(False, "take-off refused: vehicle is on a test stand")
        if self.mode == DISARMED:
            return Verdict(False, "take-off refused: disarmed, arm first")
        if self.mode in (TAKEOFF, HOVER):
            self.takeoff_target = altitude
            self.mode = TAKEOFF
            return Verdict(True)
        self.takeoff_target = altitude
        self.altitude_sp = max(self.altitude_sp, current_alt)
        self.mode = TAKEOFF
        return Verdict(True)

    def land(self) -> Verdict:
        if self.mode in (DISARMED, IDLE):
            return Verdict(False, "land refused: not flying")
        self.mode = LANDING
        self.calibrating = False
        return Verdict(True)

    def start_calibration(self, t: float, duration: float) -> Verdict:
        if self.test_stand:
            if self.mode == DISARMED:
                return Verdict(False, "calibration refused: disarmed, arm first")
        elif self.mode != HOVER:
            return Verdict(False, f"calibration refused: needs hover, mode is {self.mode}")
        self.calibrating = True
        self.calibration_start = t
        self.calibration_duration = duration
        return Verdict(True)

    def stop_calibration(self) -> Verdict:
        self.calibrating = False
        return Verdict(True)

    def calibration_time(self, t: float) -> float:
        return t - self.calibration_start

    # ---------------------------------------------------------------- update
    def update(self, t: float, dt: float, altitude: float, on_ground: bool) -> None:
        """Advance the setpoint ramp and the mode from the measured altitude (m, up)."""
        if self.calibrating and t - self.calibration_start >= self.calibration_duration:
            self.calibrating = False
            self.calibrations_done += 1
        if self.mode == TAKEOFF:
            self.altitude_sp = min(self.takeoff_target, self.altitude_sp + self.climb_rate * dt)
            if self.altitude_sp >= self.takeoff_target and altitude >= self.takeoff_target - self.reached_margin:
                self.mode = HOVER
        elif self.mode == LANDING:
            self.altitude_sp -= self.descent_rate * dt
            if on_ground or (altitude < self.touchdown_alt and self.altitude_sp < -0.3):
                self.mode = IDLE
                self.altitude_sp = 0.0
