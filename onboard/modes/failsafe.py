"""Link failsafes of the onboard process, as small pure state machines (time is passed in).

Vehicle link (real-time mode only: in lockstep the simulator waits for us, silence is a pause):
no HIL_SENSOR for ``SILENCE_S`` -> keep sending HIL_ACTUATOR_CONTROLS with a level-hover command
(zero torque, hover thrust m g from the mass estimate, allocated and motor-gain compensated), for
ARC_FS_LAND_S; then land: the thrust ramps down by ``LAND_RAMP`` of hover thrust per second to
zero. Sensor data coming back ends the failsafe (after the landing phase began, the flight
supervisor is in LANDING and finishes the landing closed-loop).

GCS link: no GCS HEARTBEAT for ``GCS_TIMEOUT_S`` after one was seen -> lost (the vehicle keeps
flying what it was doing; STATUSTEXT), regained when one arrives.
"""
from __future__ import annotations

from onboard.rotation import G

SILENCE_S = 0.1        # vehicle link silent this long (wall time) in real-time mode: failsafe
SEND_PERIOD_S = 0.01   # HIL_ACTUATOR_CONTROLS period while the vehicle link is silent
LAND_RAMP = 0.15       # fraction of hover thrust removed per second while landing blind
GCS_TIMEOUT_S = 5.0

NORMAL, HOLD, LAND = "NORMAL", "HOLD", "LAND"


def hover_controls(core, thrust_fraction: float = 1.0, out: list | None = None) -> list:
    """HIL_ACTUATOR_CONTROLS values (16) for zero torque and ``thrust_fraction`` of hover thrust.

    Hover thrust is ``core.mass_for_control() * g``; rotor speeds from ``core.allocator``, through
    ``core.motor_gain.compensate``, clamped to the airframe's speed range (0 when the thrust is 0),
    divided by the maximum speed as ``OnboardCore.controls`` are.
    """
    out = [0.0] * 16 if out is None else out
    airframe = core.airframe
    n = core.n_rotors
    thrust = max(0.0, thrust_fraction) * core.mass_for_control() * G
    if thrust <= 0.0:
        for i in range(n):
            out[i] = 0.0
        return out
    speeds = core.allocator.allocate(0.0, 0.0, 0.0, thrust)
    cmd = core.motor_gain.compensate(speeds)
    lo, hi = airframe.min_speed, airframe.max_speed
    for i in range(n):
        c = cmd[i]
        out[i] = (lo if c < lo else hi if c > hi else c) / hi
    return out


class VehicleLinkFailsafe:
    """NORMAL -> (silent SILENCE_S) HOLD -> (land_after_s later) LAND; a sample -> NORMAL."""

    def __init__(self, land_after_s: float, silence_s: float = SILENCE_S, land_ramp: float = LAND_RAMP) -> None:
        self.land_after_s = land_after_s
        self.silence_s = silence_s
        self.land_ramp = land_ramp
        self.state = NORMAL
        self.last_sample: float | None = None
        self.since = 0.0          # when HOLD began
        self.next_send = 0.0

    @property
    def active(self) -> bool:
        return self.state != NORMAL

    def on_sample(self, now: float) -> str | None:
        """A HIL_SENSOR arrived; returns ``"regained"`` when it ends a failsafe."""
        self.last_sample = now
        if self.state != NORMAL:
            self.state = NORMAL
            return "regained"
        return None

    def timeout(self, now: float) -> float | None:
        """Seconds until something is due (enter HOLD, send the next frame); None while never started."""
        if self.last_sample is None:
            return None
        if self.state == NORMAL:
            return max(0.0, self.last_sample + self.silence_s - now)
        return max(0.0, self.next_send - now)

    def update(self, now: float) -> str | None:
        """Advance the state; returns ``"hold"`` or ``"land"`` when one begins."""
        if self.last_sample is None:
            return None
        silent = now - self.last_sample
        if self.state == NORMAL and silent >= self.silence_s:
            self.state = HOLD
            self.since = now
            self.next_send = now
            return "hold"
        if self.state == HOLD and now - self.since >= self.land_after_s:
            self.state = LAND
            return "land"
        return None

    def thrust_fraction(self, now: float) -> float:
        """Fraction of hover thrust to command now (1 while holding, ramping to 0 while landing)."""
        if self.state == HOLD:
            return 1.0
        if self.state == LAND:
            return max(0.0, 1.0 - self.land_ramp * (now - self.since - self.land_after_s))
        return 1.0

    def send_due(self, now: float) -> bool:
        """True when the next failsafe HIL_ACTUATOR_CONTROLS is due (then schedules the one after)."""
        if self.state == NORMAL or now < self.next_send:
            return False
        nxt = self.next_send + SEND_PERIOD_S
        self.next_send = nxt if nxt > now else now + SEND_PERIOD_S
        return True


class GcsLinkMonitor:
    """Heartbeat watchdog of the GCS link (wall time)."""

    def __init__(self, timeout_s: float = GCS_TIMEOUT_S) -> None:
        self.timeout_s = timeout_s
        self.last: float | None = None
        self.lost = False
        self.heartbeats = 0

    def heartbeat(self, now: float) -> str | None:
        """A GCS HEARTBEAT arrived; returns ``"first"`` or ``"regained"`` when that is news."""
        self.heartbeats += 1
        first = self.last is None
        self.last = now
        if self.lost:
            self.lost = False
            return "regained"
        return "first" if first else None

    def update(self, now: float) -> str | None:
        """Returns ``"lost"`` when the heartbeat has just timed out."""
        if self.last is not None and not self.lost and now - self.last >= self.timeout_s:
            self.lost = True
            return "lost"
        return None
