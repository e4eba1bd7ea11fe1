"""--auto: arm, take off, calibrate, hover, without a GCS (on the test stand: arm and calibrate)."""

from __future__ import annotations

import math

from onboard.events import Severity
from onboard.modes import flight_modes as flight


class AutoPilot:
    """The stages of --auto, advanced per sample by ``step``."""

    def __init__(self) -> None:
        self.stage = 0
        self._hover_since = 0.0

    def step(self, core, t: float) -> None:
        stage = self.stage
        sup = core.supervisor
        if stage == 0 and t >= 0.5:
            sup.arm(True, on_ground=True)
            core.mrac.reset_tracking()
            if core.test_stand:
                sup.start_calibration(t, _duration(core.manoeuvre))
                self.stage = 3
            else:
                sup.takeoff(core.takeoff_altitude, core.altitude)
                self.stage = 1
        elif stage == 1 and sup.mode == flight.HOVER:
            self.stage = 2
            self._hover_since = t
        elif stage == 2 and t - self._hover_since >= 1.0:
            sup.start_calibration(t, _duration(core.manoeuvre))
            # as the GCS's calibrate command does: a new manoeuvre is new excitation, a monitor
            # trip before it (the take-off transient) must not keep the adaptation frozen
            # through it (a steady error from an unlearnt torque bias kept the automatic release,
            # which waits for good tracking, from ever coming)
            core.drift.release()
            core.statustext(Severity.INFO, "ARC: calibration manoeuvre started")
            self.stage = 3

    @property
    def done(self) -> bool:
        return self.stage >= 3


def _duration(manoeuvre) -> float:
    return math.inf if manoeuvre.repeat else manoeuvre.duration
