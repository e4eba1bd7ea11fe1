"""An autopilot reboot, told from its boot clock (no I/O).

Every stream message but a few carries the time since the autopilot booted (``time_boot_ms`` or
``time_usec``; SYSTEM_TIME has it too). ``BootClock`` keeps, per message kind, the latest value
and when it came, and says the autopilot rebooted when

* a kind's clock goes back by more than ``BACKSTEP_S`` (a reordered datagram steps back by a
  sample period, a reboot to about the boot's length), or
* after the link was lost (``link_lost``), a kind's first clock has advanced by less than half
  the time that passed since it was last heard, less ``BACKSTEP_S``: the autopilot rebooted while
  we heard nothing, and has been up less long than the silence (a log replayed at half speed or
  slower would look the same; real time and faster do not). Only after a lost link: a busy
  receiver reads a queue of old messages late, with their receive times all alike.

Clocks that wrap within a flight are left out: SERVO_OUTPUT_RAW's ``time_usec`` is 32-bit
microseconds and wraps every 71.6 minutes.
"""

from __future__ import annotations

__all__ = ["BACKSTEP_S", "BootClock", "Reboot"]

BACKSTEP_S = 1.0
WRAPPING = frozenset({"SERVO_OUTPUT_RAW"})


class Reboot(tuple):
    """(kind, clock before s, clock now s): what told the reboot."""

    __slots__ = ()

    @property
    def words(self) -> str:
        kind, was, now = self
        return f"its {kind} clock went from {was:.1f} s to {now:.1f} s"


class BootClock:
    """The latest boot time per message kind; ``see`` says whether a new one means a reboot."""

    __slots__ = ("latest", "unsure")

    def __init__(self) -> None:
        self.latest: dict[str, tuple[float, float]] = {}    # kind -> (boot s, received s)
        self.unsure: set[str] = set()                       # kinds not heard since the link was lost

    def link_lost(self) -> None:
        """The link went silent: each kind's next clock is checked against the time that passed."""
        self.unsure = set(self.latest)

    def see(self, kind: str, boot_s: float, received_s: float) -> Reboot | None:
        """Record ``kind``'s clock ``boot_s`` received at ``received_s`` (a monotonic clock, s); a
        Reboot if it tells one (the clock is then started afresh from this value), else None."""
        if kind in WRAPPING or boot_s != boot_s:
            return None
        last = self.latest.get(kind)
        self.latest[kind] = (boot_s, received_s)
        if last is None:
            return None
        was, heard = last
        if boot_s < was - BACKSTEP_S:
            return self._restart(kind, was, boot_s, received_s)
        if self.unsure and kind in self.unsure:
            self.unsure.discard(kind)
            if boot_s - was < 0.5 * (received_s - heard) - BACKSTEP_S:
                return self._restart(kind, was, boot_s, received_s)
        return None

    def _restart(self, kind: str, was: float, boot_s: float, received_s: float) -> Reboot:
        self.latest, self.unsure = {kind: (boot_s, received_s)}, set()
        return Reboot((kind, was, boot_s))
